# The two commands of the README: `make demo` and `make test`. Both set everything up first (idempotent).
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.shiftrl-installed

.PHONY: setup demo test lint typecheck unit bench clean

# torch==2.13.0 goes in first and alone: on this machine that is the CPU wheel on local disk; letting another
# package pull an unpinned torch would download a multi-GB CUDA build.
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[ray,minari,video,tensorboard,dev]'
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
	$(BIN)/pytest

test: lint typecheck unit

bench: setup
	for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
