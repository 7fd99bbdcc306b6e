"""Suite-wide settings: one torch thread, so a busy neighbour process on a 2-core machine cannot stall the tests.

Under pytest-xdist (``make unit`` runs ``pytest -n auto --dist loadfile``, see the Makefile):

* the longest test files are handed out first (:data:`LONGEST_FIRST`), so that no worker starts one near the end
  while the others sit idle;
* tests marked ``exclusive`` (wall-clock limits on process teardown) run while no other test does, as they would
  in a plain ``pytest`` run;
* ``$SHIFTRL_CACHE`` is one directory of this run (shared by its workers; the cache's own file locks make a
  concurrent build happen once), never the user's ``~/.cache/shiftrl``, so no run depends on an earlier one.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)

LONGEST_FIRST = (
    "test_learners_behaviour.py",
    "test_transfer.py",
    "test_readme.py",  # one test: the README's examples in subprocesses
    "test_cli.py",
    "test_interrupt.py",  # sleeps, and its sweep tests run alone
    "test_highway_experiment.py",
    "test_runner.py",  # starts a local Ray: long in wall time
    "test_highway_fast_sim.py",
    "test_learner_options.py",
    "test_mujoco_experiment.py",
    "test_docs.py",
    "test_cli_own_data.py",
    "test_cli_classic.py",
    "test_learners_core.py",
    "test_classifiers.py",
    "test_highway_env.py",
    "test_learners_bc.py",
    "test_pool.py",
    "test_policies.py",
    "test_graph.py",
)
"""Test files by decreasing run time (JUnit times of a run under load, 2026-12-22 at `ecc8c2a`, with test_docs and
test_readme as measured alone after `4829ea1` and `dcc404b`); the others keep pytest's order after them. Only
the order changes: a file missing here or renamed runs all the same."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: pytest's order within a file


def _run_dir(factory: pytest.TempPathFactory) -> Path:
    """A directory of this pytest run: under xdist the workers' base temp dirs share their parent."""
    base = factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(autouse=True, scope="module")
def _cache_of_this_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    # Module scope, autouse: set before any module fixture that builds cached data.
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SHIFTRL_CACHE", str(_run_dir(tmp_path_factory) / "shiftrl-cache"))
        yield


def _lock(path: Path, mode: int) -> int:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(fd, mode)
    return fd


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item) -> Iterator[None]:
    """Under xdist, every test holds a shared lock for its setup, call and teardown; an ``exclusive`` one an
    exclusive lock, so it waits for the running tests and the others wait for it. The turnstile stops a stream of
    shared locks from starving an exclusive one."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    run_dir = _run_dir(item.config._tmp_path_factory)  # type: ignore[attr-defined]
    exclusive = item.get_closest_marker("exclusive") is not None
    turnstile = _lock(run_dir / "exclusive.turnstile", fcntl.LOCK_EX)
    try:
        if not exclusive:
            os.close(turnstile)
        gate = _lock(run_dir / "exclusive.gate", fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
    finally:
        if exclusive:
            os.close(turnstile)
    try:
        yield
    finally:
        os.close(gate)
