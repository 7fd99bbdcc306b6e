"""Nothing left behind: a killed or interrupted sweep takes every process it started with it.

Each scenario runs in a child with its own process group (``process_group=0``, as a terminal gives a job), so
``/proc`` tells which processes it started: the fork server, the resource tracker, pool and EnvPool workers
keep that process group. A SIGKILL goes to the main process only — the others must notice on their own.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _interrupt_fixtures import tethered_sleeper
from shiftrl._lifeline import Lifeline

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads processes from /proc")


def _group(pgid: int) -> dict[int, tuple[int, str]]:
    """The live processes of process group ``pgid``: pid -> (parent pid, command line). Zombies are dead."""
    found: dict[int, tuple[int, str]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:  # ended while we looked
            continue
        state, ppid, pgrp = text[text.rindex(")") + 2 :].split()[:3]
        if int(pgrp) == pgid and state not in ("Z", "X"):
            found[int(stat.parent.name)] = (int(ppid), cmdline.replace(b"\0", b" ").decode(errors="replace"))
    return found


def _gone_within(pgid: int, seconds: float) -> tuple[float, dict[int, tuple[int, str]]]:
    """Seconds until no process of the group is alive (or ``seconds``), and what is left then."""
    start = time.monotonic()
    while True:
        left = _group(pgid)
        elapsed = time.monotonic() - start
        if not left or elapsed > seconds:
            return elapsed, left
        time.sleep(0.05)


def _kill_group(pgid: int) -> None:
    """Cleanup after a failed check: nothing of a test may outlive it."""
    for pid in _group(pgid):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


# --------------------------------------------------------------------------------------------------------
# The mechanisms on their own
# --------------------------------------------------------------------------------------------------------


def test_parent_death_signal_ends_the_child() -> None:
    # The parent starts a child that asks for SIGKILL at its parent's death, reports the child's pid, and waits.
    child = (
        "from shiftrl._lifeline import set_parent_death_signal; import time; "
        "assert set_parent_death_signal(); print('armed', flush=True); time.sleep(120)"
    )
    parent = (
        "import subprocess, sys, time; "
        f"c = subprocess.Popen([sys.executable, '-c', {child!r}], stdout=subprocess.PIPE); "
        "assert c.stdout.readline() == b'armed\\n'; print(c.pid, flush=True); time.sleep(120)"
    )
    proc = subprocess.Popen([sys.executable, "-c", parent], process_group=0, stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        child_pid = int(proc.stdout.readline())
        assert child_pid in _group(proc.pid)
        proc.kill()
        proc.wait()
        elapsed, left = _gone_within(proc.pid, 5.0)
        assert not left, f"still alive {elapsed:.1f} s after its parent's SIGKILL: {left}"
    finally:
        _kill_group(proc.pid)


def test_a_cut_lifeline_ends_the_child(tmp_path: Path) -> None:
    # spawn: a child that shares nothing with this process but the lifeline's read end (no parent-death signal).
    ctx = mp.get_context("spawn")
    lifeline = Lifeline(ctx)
    ready = tmp_path / "ready"
    child = ctx.Process(target=tethered_sleeper, args=(lifeline.reader, ready))
    child.start()
    try:
        deadline = time.monotonic() + 30
        while not ready.exists() and time.monotonic() < deadline and child.is_alive():
            time.sleep(0.02)
        assert ready.exists() and child.is_alive()
        start = time.monotonic()
        lifeline.close()  # what the kernel does to the owner's end when the owner dies
        child.join(timeout=5)
        assert child.exitcode == -signal.SIGKILL, f"exit code {child.exitcode}"
        assert time.monotonic() - start < 2
    finally:
        if child.is_alive():
            child.kill()
        lifeline.close()
