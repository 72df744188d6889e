# The README's two commands. Each sets up its own venv (.venv) and installs what it needs.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test venv bytecode bench clean

$(STAMP): setup.py package.xml $(wildcard stable_ds_ros/learning/_*.c stable_ds_ros/learning/_*.h)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	rm -f stable_ds_ros/learning/_*.so  # a failed (optional) rebuild must not leave an old one
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

# An editable install leaves the package's modules uncompiled, and with PYTHONDONTWRITEBYTECODE
# set (as on these machines) every process would compile them again: 0.3 s of each
# stable-ds-learn. compileall writes what is missing or stale (quick when nothing is).
bytecode: $(STAMP)
	$(PY) -m compileall -q stable_ds_ros

venv: $(STAMP) bytecode

demo: $(STAMP) bytecode
	MPLBACKEND=Agg $(VENV)/bin/stable-ds-demo --out report

test: $(STAMP) bytecode
	$(VENV)/bin/ruff check .
	MPLBACKEND=Agg $(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder test

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) benchmarks/fit_time.py

clean:
	rm -rf $(VENV) build install log report *.egg-info stable_ds_ros/learning/_*.so
