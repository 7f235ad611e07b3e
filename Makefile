# The two commands of the README: `make demo` and `make test`. Each creates .venv if it
# is missing and installs the project (exact pins from pyproject.toml) before running.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
# torch with its default 2 threads spin-waits on these 2-core machines.
export OMP_NUM_THREADS ?= 1

.PHONY: install demo test lint benchmark clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) scripts/demo.py

test: $(STAMP)
	$(PY) -m ruff check cf_overtake scripts tests
	$(PY) -m pytest tests

benchmark: $(STAMP)
	$(PY) scripts/benchmark.py mpc --json outputs/benchmark_mpc.json

clean:
	rm -rf outputs .pytest_cache .ruff_cache
