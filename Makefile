# Two commands for a fresh machine: `make run` (set up + main job) and `make test` (set up + tests).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-dev
BENCH_STAMP := $(VENV)/.installed-bench
MUTATION_STAMP := $(VENV)/.installed-mutation
export MUJOCO_GL ?= egl
export JAX_PLATFORMS ?= cpu

.PHONY: setup run check test test-all bench mutation lab browser-deps lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e ".[dev,bench]"
	touch $(BENCH_STAMP)

$(MUTATION_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e ".[dev,mutation]"
	touch $(MUTATION_STAMP)

setup: $(STAMP)

## The main job: demonstrations -> train -> Table I -> tray scenario.
run: setup
	$(VENV)/bin/imfo run --out out

## Static checks, run first by `make test` (so by CI): ruff, then mypy over imfo_runtime/ (strict on
## learning/, timing/, demos/, robot/; [tool.mypy] in pyproject.toml; cache in .mypy_cache/).
check: setup
	$(VENV)/bin/ruff check .
	$(PY) -m mypy

## The CI test suite (slow cases excluded; see test-all) in two pytest-xdist workers that steal
## work from each other: 316 s on 2 cores (whole files per worker 340 s; one process 765 s).
TEST_WORKERS ?= 2
test: setup check
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal

## Everything, including slow and browser-driven cases.
test-all: setup browser-deps
	$(PY) -m pytest -q -m ""

## Debian's chromium for the real-browser test (never `playwright install`).
browser-deps:
	@command -v chromium >/dev/null 2>&1 || { \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) \
	  || { echo "chromium missing and could not be installed with apt-get" >&2; exit 1; }; }

bench: $(BENCH_STAMP)
	$(PY) bench/planner.py
	$(PY) bench/gplvm.py
	$(PY) bench/gplvm_scaling.py
	$(PY) bench/gplvm_exact_eval.py
	$(PY) bench/speed_baselines.py
	$(PY) bench/reproduce.py
	$(PY) bench/fastest_feasible.py
	$(PY) bench/generalisation.py
	$(PY) bench/runtime.py
	$(PY) bench/shared_memory.py
	$(PY) bench/retiming.py
	$(PY) bench/correspondence.py --folds 5
	$(PY) bench/extrapolation.py

## Mutation testing of the safety- and score-critical modules (docs/testing.md): mutmut, one
## worker, each group's mutants against its own test files only; prints the kill rate per module
## and every survivor, JSON in out/mutation.json; scratch copies in build/mutation/. Not in `test`.
## `make mutation MUTATION_GROUPS="planner messages"` runs some groups only.
MUTATION_GROUPS ?=
MUTATION_WORKERS ?= 1
mutation: $(MUTATION_STAMP)
	$(PY) bench/mutation.py --max-children $(MUTATION_WORKERS) --out out/mutation.json $(MUTATION_GROUPS)

## JupyterLab on 127.0.0.1 with the workbench notebooks.
lab: setup
	$(VENV)/bin/jupyter lab --ip=127.0.0.1 --no-browser $$( [ "$$(id -u)" = 0 ] && echo --allow-root ) notebooks

lint: setup
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) out build/mutation .pytest_cache .mypy_cache
