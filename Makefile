# The two commands of the README: `make demo` and `make test`. Both set everything up first (idempotent).
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.shiftrl-installed
# bench/learners_d3rlpy.py runs beside d3rlpy 2.8.1, which pins gymnasium==1.0.0 (the project needs >= 1.1): it gets
# its own venv so that the project's packages stay as they are.
D3RLPY_VENV ?= .venv-d3rlpy
D3RLPY_STAMP := $(D3RLPY_VENV)/.d3rlpy-installed
# Not --no-compile: a fresh clone's first local Ray (tests/test_runner.py), its modules not yet compiled, missed
# Ray's 30 s start-up limit with it (2026-12-22, load average 7); compiling at install is the safe side.
PIP_FLAGS ?= --quiet --disable-pip-version-check
# `make unit` spreads the tests over the cores (pytest-xdist), whole files per worker so that module fixtures are
# built once; tests/conftest.py hands out the longest files first. `pytest tests/test_x.py` stays a plain,
# single-process run (no worker start-up, -s and --pdb as usual): -n is not in pyproject's addopts.
PYTEST_WORKERS ?= auto
PYTEST_XDIST ?= -n $(PYTEST_WORKERS) --maxprocesses 8 --dist loadfile --no-loadscope-reorder

.PHONY: setup demo test lint typecheck unit bench bench-d3rlpy clean

# torch==2.13.0 goes in first and alone: on this machine that is the CPU wheel on local disk; letting another
# package pull an unpinned torch would download a multi-GB CUDA build.
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install $(PIP_FLAGS) --upgrade pip
	$(BIN)/python -m pip install $(PIP_FLAGS) torch==2.13.0
	$(BIN)/python -m pip install $(PIP_FLAGS) -e '.[ray,mujoco,minari,video,tensorboard,dev]'
	@touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/shiftrl gridworld --preset paper --methods source,target,darc,ours --out results/gridworld

lint: setup
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench

typecheck: setup
	$(BIN)/mypy src

unit: setup
	$(BIN)/pytest $(PYTEST_XDIST)

test: lint typecheck unit

bench: setup
	for b in $(filter-out bench/learners_d3rlpy.py,$(wildcard bench/*.py)); do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# torch==2.13.0 first and alone, then again beside d3rlpy so pip keeps it; the project without its dependencies (the
# learners need only numpy, torch and gymnasium, which d3rlpy brings).
$(D3RLPY_STAMP): pyproject.toml
	@test -x $(D3RLPY_VENV)/bin/python || $(PYTHON) -m venv $(D3RLPY_VENV)
	$(D3RLPY_VENV)/bin/python -m pip install $(PIP_FLAGS) --upgrade pip
	$(D3RLPY_VENV)/bin/python -m pip install $(PIP_FLAGS) torch==2.13.0
	$(D3RLPY_VENV)/bin/python -m pip install $(PIP_FLAGS) torch==2.13.0 d3rlpy==2.8.1
	$(D3RLPY_VENV)/bin/python -m pip install $(PIP_FLAGS) --no-deps -e .
	@touch $(D3RLPY_STAMP)

bench-d3rlpy: $(D3RLPY_STAMP)
	$(D3RLPY_VENV)/bin/python bench/learners_d3rlpy.py

clean:
	rm -rf $(VENV) $(D3RLPY_VENV) .mypy_cache .ruff_cache .pytest_cache
