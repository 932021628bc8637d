# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python

# What each target installs: the demo needs only the figure's matplotlib; the tests need
# every optional part (python-control, fmpy, matplotlib, dask[distributed]) and pytest with
# hypothesis.
EXTRAS_demo := plot
EXTRAS_test := test,plot,control

# The install is not editable: the stamp depends on every file pip copies into the venv (the
# package's sources and templates, not their __pycache__), so a changed source reinstalls.
SOURCES := pyproject.toml $(shell find dobc_sym templates -name __pycache__ -prune -o -type f -print)

.PHONY: demo test bench clean tools
.PRECIOUS: $(VENV)/.installed-%

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed-%: $(SOURCES) $(VENV)/bin/python
	$(PY) -m pip install --quiet --upgrade pip setuptools wheel
	rm -rf build    # setuptools' in-tree build/lib would keep a module the sources deleted
	$(PY) -m pip install --quiet ".[$(EXTRAS_$*)]"
	touch $@

demo: $(VENV)/.installed-demo
	$(PY) -m dobc_sym derive examples/duffing.toml
	mkdir -p out
	$(PY) -m dobc_sym simulate examples/duffing.toml --plot out/duffing.png --json out/duffing.json
	cat out/duffing.json
	@echo "figure: out/duffing.png"

# The C tests compile with gcc and clang and run valgrind; the report tests open the HTML page
# in headless chromium and compile the .tex with pdflatex (texlive-latex-base, ~25 s to install,
# without its recommends). Install what is missing (as root, from the system packages); where
# that is not possible the tests skip those checks and say so.  Each entry: COMMAND:PACKAGE.
TOOLS := gcc:gcc clang:clang valgrind:valgrind chromium:chromium pdflatex:texlive-latex-base
NO_RECOMMENDS := texlive-latex-base

tools:
	@for tp in $(TOOLS); do \
	  t=$${tp%%:*}; p=$${tp#*:}; opt=; \
	  case " $(NO_RECOMMENDS) " in *" $$p "*) opt=--no-install-recommends;; esac; \
	  command -v $$t >/dev/null 2>&1 && continue; \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing $$p (for $$t)"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	      $$opt $$p >/dev/null) \
	      || echo "could not install $$p: the tests that need $$t will be skipped"; \
	  else echo "$$t is missing and cannot be installed here: its tests will be skipped"; fi; \
	done

# The README's screenshot: the Duffing report as headless chromium shows it
docs/report.png: $(VENV)/.installed-demo tools templates/report/report.html.j2 templates/report/report.css
	mkdir -p out
	SOURCE_DATE_EPOCH=1700000000 $(PY) -m dobc_sym report examples/duffing.toml -o out/duffing-report.html
	$(PY) tests/support/chromium.py out/duffing-report.html docs/report.png 900 1400

# The README's figure of the disturbance models (#22): both observers on the same loads
docs/disturbance_models.png: $(VENV)/.installed-demo docs/disturbance_models.py
	$(PY) docs/disturbance_models.py docs/disturbance_models.png

test: $(VENV)/.installed-test tools
	$(PY) -m pytest -q

bench: $(VENV)/.installed-test
	$(PY) bench/derive_scaling.py
	$(PY) bench/certify.py
	$(PY) bench/casadi_backend.py
	$(PY) bench/simulate.py
	$(PY) bench/c_step.py
	$(PY) bench/report.py
	$(PY) bench/sweep.py
	$(PY) bench/cold_start.py

clean:
	rm -rf $(VENV) build *.egg-info
