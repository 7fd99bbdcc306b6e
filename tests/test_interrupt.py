"""Nothing left behind: a killed or interrupted sweep takes every process it started with it.

Each scenario runs in a child with its own process group (``process_group=0``, as a terminal gives a job), so
``/proc`` tells which processes it started: the fork server, the resource tracker, pool and EnvPool workers
keep that process group. A SIGKILL goes to the main process only — the others must notice on their own.
"""

from __future__ import annotations

import io
import json
import multiprocessing as mp
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from _interrupt_fixtures import tethered_sleeper
from _runner_fixtures import SLEEP_ENV, FixtureConfig, noisy_run
from shiftrl._lifeline import Lifeline
from shiftrl.experiments.runner import grid, run_sweep

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads processes from /proc")

TESTS_DIR = Path(__file__).resolve().parent
CONFIGS = [FixtureConfig(method="ours"), FixtureConfig(method="darc", offset=1.0)]

_SWEEP_SCRIPT = """
import sys
import threading

sys.path.insert(0, {tests!r})
from _runner_fixtures import FixtureConfig, noisy_run
from shiftrl.experiments.runner import grid, run_sweep


def sweep():
    configs = [FixtureConfig(method="ours"), FixtureConfig(method="darc", offset=1.0)]
    run_sweep(noisy_run, grid(configs, list(range({n_seeds}))), {out!r}, backend="local", workers=2, quiet=True)


if __name__ == "__main__":
    try:
        if {in_thread}:  # run_sweep may be called from any thread; the fork server then starts from that thread
            worker = threading.Thread(target=sweep)
            worker.start()
            worker.join()
        else:
            sweep()
    except KeyboardInterrupt:
        sys.exit(130)
"""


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


def _default_sigint() -> None:
    # A shell without job control starts a background job with SIGINT ignored, and its children inherit that
    # (a CI runner launched with `&`, 2026-12-22: both Ctrl-C tests failed so); a terminal's foreground process has
    # the default, which is what these tests stand for.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args: list[str], **env: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        args,
        env={**os.environ, **env},
        process_group=0,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=_default_sigint,
    )


def _wait_for(proc: subprocess.Popen[bytes], what: str, ready: Callable[[], bool], timeout: float = 60.0) -> None:
    """Poll ``ready()`` until true; fail with the child's stderr if it exits first or takes too long."""
    deadline = time.monotonic() + timeout
    while not ready():
        if proc.poll() is not None:
            pytest.fail(f"exited before {what}: {proc.stderr.read().decode() if proc.stderr else ''}")
        if time.monotonic() > deadline:
            _kill_group(proc.pid)
            pytest.fail(f"no {what} within {timeout} s")
        time.sleep(0.05)


def _sweep_processes(pgid: int) -> tuple[int | None, int | None, list[int]]:
    """(fork server, resource tracker, the fork server's children: the pool workers) of a sweep's group."""
    group = _group(pgid)
    server = next((pid for pid, (_, cmd) in group.items() if "multiprocessing.forkserver" in cmd), None)
    tracker = next((pid for pid, (_, cmd) in group.items() if "multiprocessing.resource_tracker" in cmd), None)
    workers = [pid for pid, (ppid, _) in group.items() if server is not None and ppid == server]
    return server, tracker, workers


def _run_files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in (out / "runs").glob("*.json")}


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


def test_a_tied_fork_server_dies_with_its_starter_even_with_children_left() -> None:
    # The fork server otherwise outlives its starter while any of its children does: here one that sleeps, ties
    # to nothing, and so keeps the fork server's "alive" pipe open.
    script = (
        "import time\n"
        "from multiprocessing import forkserver\n"
        "from shiftrl.experiments.runner import _pool_context\n"
        "ctx = _pool_context()\n"
        "p = ctx.Process(target=time.sleep, args=(120,))\n"
        "p.start()\n"
        "print(forkserver._forkserver._forkserver_pid, p.pid, flush=True)\n"
        "time.sleep(120)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], process_group=0, stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        server, sleeper = map(int, proc.stdout.readline().split())
        assert {server, sleeper} <= set(_group(proc.pid))
        proc.kill()
        proc.wait()
        start = time.monotonic()
        while server in _group(proc.pid) and time.monotonic() - start < 5:
            time.sleep(0.05)
        assert server not in _group(proc.pid), "the fork server outlived the process that started it"
    finally:
        _kill_group(proc.pid)


def test_tie_fork_server_arms_nothing_outside_a_fork_server() -> None:
    # Importing it anywhere else must not tie that process to its parent (prctl 2: PR_GET_PDEATHSIG, 0 = none).
    code = (
        "import ctypes, shiftrl._tie_fork_server; sig = ctypes.c_int(-1); "
        "ctypes.CDLL(None).prctl(2, ctypes.byref(sig), 0, 0, 0); print(sig.value)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "0"


# --------------------------------------------------------------------------------------------------------
# Whole sweeps
# --------------------------------------------------------------------------------------------------------


@pytest.mark.exclusive  # its limits are seconds of wall time: under xdist no other test runs beside it
@pytest.mark.parametrize("in_thread", [False, True], ids=["main-thread", "other-thread"])
def test_sigkill_of_a_sweep_leaves_no_process(tmp_path: Path, in_thread: bool) -> None:
    out = tmp_path / "out"
    script = tmp_path / "sweep.py"
    script.write_text(_SWEEP_SCRIPT.format(tests=str(TESTS_DIR), n_seeds=6, out=str(out), in_thread=in_thread))
    proc = _start([sys.executable, str(script)], **{SLEEP_ENV: "0.3"})
    try:
        _wait_for(proc, "a finished run", lambda: len(_run_files(out)) >= 1)
        server, tracker, workers = _sweep_processes(proc.pid)
        assert server is not None and tracker is not None and len(workers) == 2, _group(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)  # the main process only: the others must notice it is gone
        proc.wait()
        elapsed, left = _gone_within(proc.pid, 10.0)
        print(f"\nSIGKILL ({'other' if in_thread else 'main'} thread): no process left after {elapsed:.2f} s")
        assert not left, f"alive {elapsed:.1f} s after the sweep's SIGKILL: {left}"
        assert len(_run_files(out)) < 2 * 6, "the kill must land mid-sweep"
    finally:
        _kill_group(proc.pid)


# fork: the workers inherit the lifeline's write end and must close it; the others are passed the read end only.
@pytest.mark.parametrize("context", ["forkserver", "spawn", "fork"])
def test_sigkill_of_an_envpool_owner_leaves_no_worker(tmp_path: Path, context: str) -> None:
    marker = tmp_path / "collecting"
    script = (
        "import sys\n"
        "import numpy as np\n"
        f"sys.path.insert(0, {str(TESTS_DIR)!r})\n"
        "from _interrupt_fixtures import SlowPolicy\n"
        "from shiftrl.data import collect\n"
        "from shiftrl.envs.pool import EnvPool\n"
        "kwargs = {'layout': 'paper:target', 'max_steps': 30}\n"
        f"pool = EnvPool('shiftrl/GridWorld-v0', 2, seed=0, env_kwargs=kwargs, context={context!r})\n"
        f"collect(pool, SlowPolicy(0.01, {str(marker)!r}), 1_000_000, np.random.default_rng(0))\n"
    )
    proc = _start([sys.executable, "-c", script])
    try:
        # Both workers inside the collect: idle ones would see their request pipe close and leave anyway.
        _wait_for(proc, "two collecting workers", lambda: len(list(tmp_path.glob("collecting.*"))) == 2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        elapsed, left = _gone_within(proc.pid, 10.0)
        print(f"\nSIGKILL of an EnvPool owner ({context}): no process left after {elapsed:.2f} s")
        assert not left, f"alive {elapsed:.1f} s after the owner's SIGKILL: {left}"
    finally:
        _kill_group(proc.pid)


@pytest.mark.exclusive
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_stop_signal_ends_a_sweep_keeps_its_runs_and_a_resume_gives_the_same_results(
    tmp_path: Path, stop: signal.Signals
) -> None:
    n_seeds = 4
    specs = grid(CONFIGS, list(range(n_seeds)))
    reference = tmp_path / "reference"
    run_sweep(noisy_run, specs, reference, backend="inline", stream=io.StringIO())

    out = tmp_path / "out"
    script = tmp_path / "sweep.py"
    script.write_text(_SWEEP_SCRIPT.format(tests=str(TESTS_DIR), n_seeds=n_seeds, out=str(out), in_thread=False))
    # 3 iterations of 2 s: the runs in progress have seconds to go when the interrupt lands, so waiting shows.
    proc = _start([sys.executable, str(script)], **{SLEEP_ENV: "2"})
    try:
        _wait_for(proc, "a finished run", lambda: len(_run_files(out)) >= 1)
        _, _, workers = _sweep_processes(proc.pid)
        assert len(workers) == 2
        before = _run_files(out)
        start = time.monotonic()
        # SIGINT to the group is what a terminal's Ctrl-C does; SIGTERM to the group, what `kill -- -PGID` does.
        os.killpg(proc.pid, stop)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the sweep was still running 10 s after {stop.name}")
        stopped = time.monotonic() - start
        elapsed, left = _gone_within(proc.pid, 5.0)
        print(f"\n{stop.name}: main exited after {stopped:.2f} s, no process left after {stopped + elapsed:.2f} s")
        assert not left, f"alive {stopped + elapsed:.1f} s after {stop.name}: {left}"
        assert proc.returncode == 130
        assert stopped < 3, f"took {stopped:.1f} s to stop: it waited for the running runs"
        stderr = proc.stderr.read().decode() if proc.stderr else ""
        assert "Traceback" not in stderr, stderr
    finally:
        _kill_group(proc.pid)

    after = _run_files(out)
    assert len(after) < len(specs), "the interrupt must land mid-sweep"
    assert all(after.get(name) == data for name, data in before.items()), "a finished run was lost or changed"
    # The summaries hold exactly the runs finished before the interrupt (a resume rewrites them whole).
    timings = json.loads((out / "timings.json").read_text())
    assert sorted(f"{rid}.json" for rid in timings) == sorted(after)
    assert len(json.loads((out / "results.json").read_text())) == len(after)
    assert not list((out / "runs").glob(".*.tmp"))
    new: list[str] = []
    run_sweep(
        noisy_run, specs, out, backend="inline", stream=io.StringIO(), on_record=lambda s, r: new.append(s.run_id)
    )
    assert sorted(new) == sorted(s.run_id for s in specs if f"{s.run_id}.json" not in after)
    assert (out / "results.json").read_bytes() == (reference / "results.json").read_bytes()


@pytest.mark.exclusive
def test_ctrl_c_stops_a_cli_sweep_with_a_resume_line(tmp_path: Path) -> None:
    out = tmp_path / "gw"
    exe = Path(sys.executable).with_name("shiftrl")
    seeds = ",".join(str(s) for s in range(8))
    args = [str(exe), "gridworld", "--preset", "smoke", "--methods", "target", "--seeds", seeds, "--out", str(out)]
    proc = _start([*args, "--workers", "2", "--quiet"])
    try:
        _wait_for(proc, "a finished run", lambda: len(_run_files(out)) >= 1)
        before = _run_files(out)
        start = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pytest.fail("the sweep was still running 10 s after SIGINT")
        stopped = time.monotonic() - start
        elapsed, left = _gone_within(proc.pid, 5.0)
        print(f"\nSIGINT (CLI): main exited after {stopped:.2f} s, no process left after {stopped + elapsed:.2f} s")
        assert not left, f"alive {stopped + elapsed:.1f} s after SIGINT: {left}"
        assert proc.returncode == 130
        assert stopped < 3, f"took {stopped:.1f} s to stop"
        stderr = proc.stderr.read().decode() if proc.stderr else ""
    finally:
        _kill_group(proc.pid)
    # One line, no traceback, and the command to run again (as typed, with its arguments).
    assert stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert "interrupted" in stderr and stderr.rstrip().endswith(shlex.join([*args[1:], "--workers", "2", "--quiet"]))
    after = _run_files(out)
    assert len(after) < 8 and all(after.get(name) == data for name, data in before.items())


def test_the_resume_line_names_the_program_as_it_was_started(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from shiftrl import cli

    program = tmp_path / "shiftrl"
    program.write_text("#!/bin/sh\n")
    program.chmod(0o755)
    monkeypatch.setattr(sys, "argv", [str(program), "gridworld"])
    monkeypatch.setenv("PATH", str(tmp_path))
    assert cli._program() == ["shiftrl"]  # the name finds this very program
    monkeypatch.setenv("PATH", str(tmp_path / "elsewhere"))
    assert cli._program() == [str(program)]
    monkeypatch.setattr(sys, "argv", [str(Path(cli.__file__)), "gridworld"])  # python -m shiftrl.cli
    assert cli._program() == [sys.executable, "-m", "shiftrl.cli"]
