# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean tools

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml $(VENV)/bin/python
	$(PY) -m pip install --quiet --upgrade pip setuptools wheel
	$(PY) -m pip install --quiet ".[test,plot,control]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m dobc_sym derive examples/duffing.toml
	mkdir -p out
	$(PY) -m dobc_sym simulate examples/duffing.toml --plot out/duffing.png --json out/duffing.json
	cat out/duffing.json
	@echo "figure: out/duffing.png"

# The C tests compile with gcc and clang and run valgrind: install what is missing (as root,
# from the system packages); where that is not possible the tests skip clang/valgrind and say so.
tools:
	@for t in gcc clang valgrind; do \
	  command -v $$t >/dev/null 2>&1 && continue; \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing $$t"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$t >/dev/null) \
	      || echo "could not install $$t: its tests will be skipped"; \
	  else echo "$$t is missing and cannot be installed here: its tests will be skipped"; fi; \
	done

test: $(STAMP) tools
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) bench/derive_scaling.py
	$(PY) bench/certify.py
	$(PY) bench/casadi_backend.py
	$(PY) bench/simulate.py
	$(PY) bench/c_step.py

clean:
	rm -rf $(VENV) build *.egg-info
