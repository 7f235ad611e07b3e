# The two commands of the README: `make demo` and `make test`. Each creates .venv if it
# is missing and installs the exact versions of requirements.lock, then the project.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
# torch with its default 2 threads spin-waits on these 2-core machines.
export OMP_NUM_THREADS ?= 1

.PHONY: install demo test test-fast lint format benchmark lock clean

$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps -e ".[ray]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) scripts/demo.py

# Two pytest-xdist workers: our machines and CI have 2 cores (the tests run single-threaded).
test: lint
	$(PY) -m pytest tests -n 2

# Everything but the tests marked slow (< 60 s).
test-fast: $(STAMP)
	$(PY) -m pytest tests -n 2 -m "not slow and not hardware"

lint: $(STAMP)
	$(PY) -m ruff check cf_overtake scripts tests
	$(PY) -m ruff format --check cf_overtake scripts tests

benchmark: $(STAMP)
	$(PY) scripts/benchmark.py mpc --json outputs/benchmark_mpc.json

# Re-pin requirements.lock from the current .venv (after changing a range).
lock: $(STAMP)
	head -4 requirements.lock > requirements.lock.tmp
	$(PY) -m pip freeze --exclude-editable | sed 's/^torch==\(.*\)+cpu$$/torch==\1/' >> requirements.lock.tmp
	mv requirements.lock.tmp requirements.lock

clean:
	rm -rf outputs .pytest_cache .ruff_cache
