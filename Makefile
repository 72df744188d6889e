# The README's two commands. Each sets up its own venv (.venv) and installs what it needs.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test venv bench clean

$(STAMP): setup.py package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/stable-ds-demo --out report

test: $(STAMP)
	$(VENV)/bin/ruff check .
	MPLBACKEND=Agg $(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder test

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) benchmarks/fit_time.py

clean:
	rm -rf $(VENV) build install log report *.egg-info
