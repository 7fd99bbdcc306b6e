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
# bench/learner_quality.py also evaluates in MuJoCo, imports the project's MuJoCo experiment and draws figures: the
# d3rlpy venv gets those packages at the main venv's versions (imageio: gymnasium's MuJoCo envs import it), and
# gymnasium 1.4.0 over d3rlpy's pin (the project's vector envs need >= 1.1; d3rlpy uses only gymnasium's spaces
# and TimeLimit, unchanged since 1.0), so that its policies are evaluated in the envs that made the source data.
QUALITY_STAMP := $(D3RLPY_VENV)/.quality-installed
OUT ?= results/bench-quality
# Not --no-compile: a fresh clone's first local Ray (tests/test_runner.py), its modules not yet compiled, missed
# Ray's 30 s start-up limit with it (2026-12-22, load average 7); compiling at install is the safe side.
PIP_FLAGS ?= --quiet --disable-pip-version-check
# `make unit` spreads the tests over the cores (pytest-xdist), whole files per worker so that module fixtures are
# built once; tests/conftest.py hands out the longest files first. `pytest tests/test_x.py` stays a plain,
# single-process run (no worker start-up, -s and --pdb as usual): -n is not in pyproject's addopts.
PYTEST_WORKERS ?= auto
PYTEST_XDIST ?= -n $(PYTEST_WORKERS) --maxprocesses 8 --dist loadfile --no-loadscope-reorder

.PHONY: setup demo test lint typecheck unit bench bench-d3rlpy bench-quality clean

# torch==2.13.0 goes in first and alone, by pip: on this machine that is the CPU wheel on local disk (uv does not
# look there); letting another package pull an unpinned torch would download a multi-GB CUDA build. The rest goes
# in by uv, which keeps the installed torch (it satisfies every range) and installs the same versions as pip
# (constraints.txt fixes every one; the two venvs' `pip freeze` agree) in about half pip's time, downloads in
# parallel. --compile-bytecode, as pip does: see PIP_FLAGS.
$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install $(PIP_FLAGS) --upgrade pip
	$(BIN)/python -m pip install $(PIP_FLAGS) torch==2.13.0
	$(BIN)/python -m pip install $(PIP_FLAGS) -c constraints.txt uv
	$(BIN)/uv pip install --quiet --python $(BIN)/python --compile-bytecode -c constraints.txt \
		-e '.[ray,mujoco,minari,video,tensorboard,dev]'
	@touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/shiftrl gridworld --preset paper --methods source,target,darc,ours --out results/gridworld

lint: setup
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench

typecheck: setup
	$(BIN)/mypy src tests

unit: setup
	$(BIN)/pytest $(PYTEST_XDIST)

test: lint typecheck unit

bench: setup
	for b in $(filter-out bench/learners_d3rlpy.py bench/learner_quality.py,$(wildcard bench/*.py)); do echo "== $$b"; $(BIN)/python $$b || exit 1; done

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

$(QUALITY_STAMP): $(D3RLPY_STAMP)
	$(D3RLPY_VENV)/bin/python -m pip install --quiet torch==2.13.0 gymnasium==1.4.0 mujoco==4.2.0 imageio==2.38.2 matplotlib==3.11.2
	@touch $(QUALITY_STAMP)

# The full spec (HalfCheetah-v5 and Walker2d-v5, 4 learners, 3 seeds, checkpoints to 50k updates): hours on one
# core; resumable, so an interrupted run continues where it stopped. `make bench` skips it.
bench-quality: $(QUALITY_STAMP)
	$(D3RLPY_VENV)/bin/python bench/learner_quality.py --out $(OUT)

clean:
	rm -rf $(VENV) $(D3RLPY_VENV) .mypy_cache .ruff_cache .pytest_cache
