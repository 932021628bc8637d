# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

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

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) bench/derive_scaling.py
	$(PY) bench/certify.py
	$(PY) bench/casadi_backend.py
	$(PY) bench/simulate.py

clean:
	rm -rf $(VENV) build *.egg-info
