"""Tests of the experiment runner: run ids, determinism, backends, resume after SIGKILL, corrupt files."""

from __future__ import annotations

import fcntl
import io
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from _runner_fixtures import SLEEP_ENV, FixtureConfig, failing_run, nan_run, noisy_run
from shiftrl.config import config_id, to_dict
from shiftrl.experiments.runner import RunSpec, SweepError, execute_run, grid, load_run_file, run_sweep

TESTS_DIR = Path(__file__).resolve().parent

CONFIGS = [FixtureConfig(method="ours"), FixtureConfig(method="darc", offset=1.0)]


def _specs(seeds: range = range(3)) -> list[RunSpec]:
    return grid(CONFIGS, list(seeds))


def _sweep(out: Path, specs: list[RunSpec] | None = None, **kwargs: Any) -> list[dict[str, Any]]:
    kwargs.setdefault("backend", "inline")
    kwargs.setdefault("stream", io.StringIO())
    return run_sweep(noisy_run, _specs() if specs is None else specs, out, **kwargs)


# --------------------------------------------------------------------------------------------------------
# Specs and ids
# --------------------------------------------------------------------------------------------------------


def test_run_id_is_derived_from_content_only() -> None:
    spec = RunSpec(FixtureConfig(method="ours"), 3)
    assert spec.run_id == f"ours-s3-{config_id(FixtureConfig(method='ours'))[:10]}"
    assert RunSpec(FixtureConfig(method="ours"), 3).run_id == spec.run_id
    assert RunSpec(FixtureConfig(method="ours"), 4).run_id != spec.run_id
    assert RunSpec(FixtureConfig(method="ours", budget=7), 3).run_id != spec.run_id
    assert RunSpec(FixtureConfig(method="a b/c"), 0).run_id.startswith("a_b_c-s0-")


def test_run_spec_validation() -> None:
    @dataclass
    class Mutable:
        x: int = 1

    with pytest.raises(TypeError, match="must be a frozen dataclass, Mutable is not frozen"):
        RunSpec(Mutable(), 0)
    with pytest.raises(TypeError, match="must be a dataclass instance, got dict"):
        RunSpec({"a": 1}, 0)
    with pytest.raises(ValueError, match="non-negative int, got -1"):
        RunSpec(FixtureConfig(), -1)
    with pytest.raises(ValueError, match="non-negative int, got True"):
        RunSpec(FixtureConfig(), True)


def test_grid_is_config_major() -> None:
    assert [(s.config.method, s.seed) for s in grid(CONFIGS, [0, 1])] == [
        ("ours", 0),
        ("ours", 1),
        ("darc", 0),
        ("darc", 1),
    ]


def test_sweep_argument_errors(tmp_path: Path) -> None:
    spec = RunSpec(FixtureConfig(), 0)
    with pytest.raises(ValueError, match=r"specs\[1\] duplicates specs\[0\] \(run id ours-s0-"):
        run_sweep(noisy_run, [spec, spec], tmp_path)
    with pytest.raises(ValueError, match="unknown backend 'dask' \\(valid: local, ray, inline\\)"):
        run_sweep(noisy_run, [spec], tmp_path, backend="dask")
    with pytest.raises(ValueError, match="address is only used by the ray backend"):
        run_sweep(noisy_run, [spec], tmp_path, address="auto")
    with pytest.raises(ValueError, match="workers must be a positive int, got 0"):
        run_sweep(noisy_run, [spec], tmp_path, workers=0)
    with pytest.raises(TypeError, match=r"specs\[0\] must be a RunSpec"):
        run_sweep(noisy_run, [(FixtureConfig(), 0)], tmp_path)  # type: ignore[list-item]


# --------------------------------------------------------------------------------------------------------
# Determinism and layout
# --------------------------------------------------------------------------------------------------------


def test_same_config_and_seed_give_byte_identical_records() -> None:
    a = execute_run(noisy_run, FixtureConfig(), 5, "r")
    b = execute_run(noisy_run, FixtureConfig(), 5, "r")
    assert a["ok"] and b["ok"]
    assert json.dumps(a["record"]).encode() == json.dumps(b["record"]).encode()
    c = execute_run(noisy_run, FixtureConfig(), 6, "r")
    assert c["record"]["final_score"] != a["record"]["final_score"]


def test_sweep_layout_and_byte_identical_outputs(tmp_path: Path) -> None:
    records = _sweep(tmp_path / "a", sweep_config={"note": "demo"})
    _sweep(tmp_path / "b", sweep_config={"note": "demo"})
    out = tmp_path / "a"
    specs = _specs()
    assert [r["run_id"] for r in records] == [s.run_id for s in specs]
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(f"{s.run_id}.json" for s in specs)
    for name in ("results.json", "config.json"):
        assert (out / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    for spec in specs:  # the record inside each run file is byte-identical too (wall time is outside it)
        a = json.loads((out / "runs" / f"{spec.run_id}.json").read_text())
        b = json.loads((tmp_path / "b" / "runs" / f"{spec.run_id}.json").read_text())
        assert json.dumps(a["record"]) == json.dumps(b["record"])
        assert a["config"] == to_dict(spec.config) and a["seed"] == spec.seed
    assert json.loads((out / "results.json").read_text()) == records
    config = json.loads((out / "config.json").read_text())
    assert config["sweep"] == {"note": "demo"}
    assert [r["run_id"] for r in config["runs"]] == [s.run_id for s in specs]
    timings = json.loads((out / "timings.json").read_text())
    assert list(timings) == [s.run_id for s in specs]
    assert all(isinstance(v, float) for v in timings.values())
    assert records[0]["iterations"][0]["iteration"] == 0


def test_local_and_inline_backends_give_identical_results(tmp_path: Path) -> None:
    specs = _specs(range(2))
    _sweep(tmp_path / "inline", specs)
    # progress=True also drives the per-iteration display through the workers' progress queue.
    _sweep(tmp_path / "local", specs, backend="local", workers=2, progress=True)
    reference = (tmp_path / "inline" / "results.json").read_bytes()
    assert (tmp_path / "local" / "results.json").read_bytes() == reference


# Only the Ray part runs alone: the local pool above has no wall-clock limit, and an exclusive test idles the other
# xdist worker for as long as it runs.
@pytest.mark.exclusive  # Ray gives its raylet 30 s to start: under xdist no other test runs beside it
def test_ray_and_inline_backends_give_identical_results(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    specs = _specs(range(2))
    _sweep(tmp_path / "inline", specs)
    _sweep(tmp_path / "ray", specs, backend="ray", workers=2)
    reference = (tmp_path / "inline" / "results.json").read_bytes()
    assert (tmp_path / "ray" / "results.json").read_bytes() == reference


# --------------------------------------------------------------------------------------------------------
# Resume
# --------------------------------------------------------------------------------------------------------

_SWEEP_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from _runner_fixtures import FixtureConfig, noisy_run
from shiftrl.experiments.runner import grid, run_sweep

if __name__ == "__main__":
    configs = [FixtureConfig(method="ours"), FixtureConfig(method="darc", offset=1.0)]
    run_sweep(noisy_run, grid(configs, list(range({n_seeds}))), {out!r}, backend="local", workers=2, quiet=True)
"""


def test_specs_not_to_compute_stay_planned_and_their_records_are_read(tmp_path: Path) -> None:
    specs = _specs(range(2))  # ours s0, ours s1, darc s0, darc s1
    ours = [s.run_id for s in specs if s.config.method == "ours"]
    darc = [s.run_id for s in specs if s.config.method == "darc"]
    stream = io.StringIO()
    first = _sweep(tmp_path, specs, compute=ours, stream=stream)
    assert [r["run_id"] for r in first] == ours  # darc is planned, not run
    assert "planned but not computed by this call: 2 of the 4 runs (0 of them finished)" in stream.getvalue()
    assert [p["run_id"] for p in json.loads((tmp_path / "config.json").read_text())["runs"]] == [
        s.run_id for s in specs
    ]
    assert sorted(p.stem for p in (tmp_path / "runs").glob("*.json")) == sorted(ours)

    stream = io.StringIO()
    second = _sweep(tmp_path, specs, compute=darc, stream=stream)
    assert [r["run_id"] for r in second] == [s.run_id for s in specs]  # the earlier runs are read, in spec order
    assert "(2 of them finished)" in stream.getvalue() and "2 computed now" in stream.getvalue()
    assert second == _sweep(tmp_path / "all", specs)  # the same records as one sweep of all four

    (tmp_path / "runs" / f"{ours[0]}.json").write_text("{not json")
    stream = io.StringIO()
    with pytest.MonkeyPatch.context() as mp:
        err = io.StringIO()
        mp.setattr(sys, "stderr", err)
        third = _sweep(tmp_path, specs, compute=darc, stream=stream)
    assert f"{ours[0]}.json: " in err.getvalue() and "left out (not this call's to compute)" in err.getvalue()
    assert [r["run_id"] for r in third] == [ours[1], *darc]  # not recomputed by a call that does not compute it
    with pytest.raises(ValueError, match=r"compute: 1 run id\(s\) are not among the specs, e.g. 'nope'"):
        _sweep(tmp_path, specs, compute=["nope"])


def test_resume_after_sigkill_gives_identical_results(tmp_path: Path) -> None:
    n_seeds = 6
    specs = _specs(range(n_seeds))
    reference = tmp_path / "reference"
    _sweep(reference, specs)

    out = tmp_path / "killed"
    script = tmp_path / "sweep.py"
    script.write_text(_SWEEP_SCRIPT.format(tests=str(TESTS_DIR), n_seeds=n_seeds, out=str(out)), encoding="utf-8")
    env = {**os.environ, SLEEP_ENV: "0.1"}
    # Own process group: the SIGKILL reaches the sweep and its pool workers, as a crash or `kill -9` would.
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        env=env,
        process_group=0,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 120
        while len(list((out / "runs").glob("*.json"))) < 3:
            if proc.poll() is not None:
                pytest.fail(f"sweep exited early: {proc.stderr.read().decode() if proc.stderr else ''}")
            if time.monotonic() > deadline:
                pytest.fail("sweep made no progress")
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL

    before = {p.name: p.read_bytes() for p in (out / "runs").glob("*.json")}
    assert 3 <= len(before) < len(specs), "the kill must land mid-sweep"
    assert not (out / "results.json").exists()

    new: list[str] = []
    # The rerun resumes inline: all backends give identical records (tested above), and it keeps this fast.
    records = run_sweep(
        noisy_run,
        specs,
        out,
        backend="inline",
        stream=io.StringIO(),
        on_record=lambda s, r: new.append(s.run_id),
    )
    # Nothing finished was recomputed or lost ...
    assert sorted(new) == sorted(s.run_id for s in specs if f"{s.run_id}.json" not in before)
    for name, data in before.items():
        assert (out / "runs" / name).read_bytes() == data
    # ... and the result is exactly that of an uninterrupted sweep.
    assert (out / "results.json").read_bytes() == (reference / "results.json").read_bytes()
    assert [r["run_id"] for r in records] == [s.run_id for s in specs]
    assert not list((out / "runs").glob(".*.tmp"))


def test_rerun_skips_finished_runs(tmp_path: Path) -> None:
    _sweep(tmp_path)
    before = (tmp_path / "results.json").read_bytes()
    new: list[str] = []
    stream = io.StringIO()
    _sweep(tmp_path, on_record=lambda s, r: new.append(s.run_id), stream=stream)
    assert new == []
    assert "resuming: 6 of 6 runs already finished" in stream.getvalue()
    assert (tmp_path / "results.json").read_bytes() == before
    # Extending the sweep with more seeds only computes the new runs.
    _sweep(tmp_path, _specs(range(4)), on_record=lambda s, r: new.append(s.run_id))
    assert sorted(new) == sorted(s.run_id for s in _specs(range(4)) if s.seed == 3)


def test_run_files_say_when_and_with_which_code_and_a_resume_counts_other_code(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from shiftrl import __version__
    from shiftrl.experiments import runner

    monkeypatch.setattr(runner, "code_provenance", lambda: {"shiftrl": __version__, "commit": "a" * 40})
    _sweep(tmp_path)
    files = sorted((tmp_path / "runs").glob("*.json"))
    payload = json.loads(files[0].read_text())
    assert payload["code"] == {"shiftrl": __version__, "commit": "a" * 40}
    assert time.strptime(payload["finished"], "%Y-%m-%dT%H:%M:%SZ")
    for path, commit in zip(files[:3], ["b" * 40 + "+dirty", "b" * 40 + "+dirty", None], strict=True):
        edited = json.loads(path.read_text())
        edited.pop("code") if commit is None else edited["code"].update(commit=commit)
        path.write_text(json.dumps(edited))
    stream = io.StringIO()
    _sweep(tmp_path, stream=stream)
    assert (
        "resuming: 6 of 6 runs already finished in "
        f"{tmp_path} (3 of them made at other code: bbbbbbb+dirty, unrecorded)" in stream.getvalue()
    )
    monkeypatch.setattr(runner, "code_provenance", lambda: {"shiftrl": __version__, "commit": ""})
    stream = io.StringIO()
    _sweep(tmp_path, stream=stream)  # this process's commit unknown: nothing to compare
    assert f"runs already finished in {tmp_path}\n" in stream.getvalue()


def test_run_files_name_the_code_read_when_the_sweep_started(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A commit made while a sweep runs (here: each read of HEAD gives a new one) is not what its runs ran."""
    from shiftrl import __version__
    from shiftrl.experiments import runner

    reads: list[str] = []
    seen_by_runs: list[int] = []

    def head() -> dict[str, str]:
        reads.append(f"{len(reads):040d}")
        return {"shiftrl": __version__, "commit": reads[-1]}

    def run(config: FixtureConfig, seed: int) -> dict[str, Any]:
        seen_by_runs.append(len(reads))
        return noisy_run(config, seed)

    monkeypatch.setattr(runner, "code_provenance", head)
    run_sweep(run, _specs(range(2)), tmp_path, backend="inline", stream=io.StringIO())
    assert seen_by_runs == [1, 1, 1, 1]  # read once, before the first run
    commits = {json.loads(p.read_text())["code"]["commit"] for p in (tmp_path / "runs").glob("*.json")}
    assert commits == {reads[0]}


def test_run_files_say_on_what_platform_with_every_numerical_packages_version(tmp_path: Path) -> None:
    import platform
    from importlib import metadata

    from shiftrl.experiments.runner import PLATFORM_PACKAGES, platform_provenance

    _sweep(tmp_path)
    payload = json.loads(sorted((tmp_path / "runs").glob("*.json"))[0].read_text())
    assert payload["platform"] == platform_provenance()
    assert set(payload["platform"]) == {"python", "machine", "cpu", "cpu_vector", *PLATFORM_PACKAGES}
    assert payload["platform"]["python"] == platform.python_version()
    assert payload["platform"]["numpy"] == metadata.version("numpy") and payload["platform"]["cpu"]


def test_code_provenance_names_this_checkouts_commit() -> None:
    import shiftrl
    from shiftrl.experiments.runner import code_provenance

    package = Path(shiftrl.__file__).resolve().parent
    head = subprocess.run(["git", "-C", str(package), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    assert code_provenance()["commit"].removesuffix("+dirty") == head.stdout.strip()


def test_corrupt_and_foreign_run_files_are_reported_and_recomputed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _sweep(tmp_path)
    reference = (tmp_path / "results.json").read_bytes()
    specs = _specs()
    runs = tmp_path / "runs"
    truncated, foreign, other_format, wrong_seed = (runs / f"{s.run_id}.json" for s in specs[:4])
    truncated.write_bytes(truncated.read_bytes()[:50])
    foreign.write_bytes((runs / f"{specs[5].run_id}.json").read_bytes())  # another run's file under this name
    other_format.write_text(json.dumps({"format": "something-else"}), encoding="utf-8")
    payload = json.loads(wrong_seed.read_text())
    payload["seed"] = 99
    wrong_seed.write_text(json.dumps(payload), encoding="utf-8")
    capsys.readouterr()

    new: list[str] = []
    _sweep(tmp_path, on_record=lambda s, r: new.append(s.run_id))
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 4
    assert err[0].startswith(f"{truncated}: corrupt (not valid JSON: ")
    assert err[0].endswith("); recomputing")
    assert err[1:] == [
        f"{foreign}: foreign (written for run {specs[5].run_id!r}); recomputing",
        f"{other_format}: foreign (not a shiftrl-run/1 run file); recomputing",
        f"{wrong_seed}: foreign (written for seed 99, expected {specs[3].seed}); recomputing",
    ]
    # Recomputed seed by seed (the runs of one seed share a worker's cached data), methods in order within a seed.
    assert new == [s.run_id for s in sorted(specs[:4], key=lambda s: s.seed)]
    assert (tmp_path / "results.json").read_bytes() == reference
    for spec in specs:
        assert load_run_file(runs / f"{spec.run_id}.json", spec)[1] is None


def test_run_file_written_for_a_different_config_is_foreign(tmp_path: Path) -> None:
    _sweep(tmp_path)
    spec = _specs()[0]
    path = tmp_path / "runs" / f"{spec.run_id}.json"
    payload = json.loads(path.read_text())
    payload["config"]["budget"] = 1
    path.write_text(json.dumps(payload), encoding="utf-8")
    assert load_run_file(path, spec) == (None, "foreign (written for a different config)")


# --------------------------------------------------------------------------------------------------------
# Failures, progress, locking
# --------------------------------------------------------------------------------------------------------


def test_failed_runs_are_reported_after_the_others_finish(tmp_path: Path) -> None:
    specs = grid([FixtureConfig()], [0, 1, 2, 3])
    with pytest.raises(SweepError) as info:
        run_sweep(failing_run, specs, tmp_path, backend="inline", stream=io.StringIO())
    message = str(info.value)
    assert message.startswith("2 of 4 runs failed:")
    assert f"{specs[1].run_id}: ValueError: seed 1 is odd" in message
    assert f"{specs[3].run_id}: ValueError: seed 3 is odd" in message
    results = json.loads((tmp_path / "results.json").read_text())
    assert [r["seed"] for r in results] == [0, 2]
    assert "Traceback" in (tmp_path / "errors" / f"{specs[1].run_id}.txt").read_text()
    # Once fixed, a rerun computes only the failed runs and clears their error files.
    new: list[int] = []
    run_sweep(
        noisy_run, specs, tmp_path, backend="inline", stream=io.StringIO(), on_record=lambda s, r: new.append(s.seed)
    )
    assert new == [1, 3]
    assert not list((tmp_path / "errors").iterdir())


def test_non_json_record_is_a_failed_run(tmp_path: Path) -> None:
    with pytest.raises(SweepError, match="record is not JSON-able"):
        run_sweep(nan_run, [RunSpec(FixtureConfig(), 0)], tmp_path, backend="inline", stream=io.StringIO())


def test_plain_progress_lines(tmp_path: Path) -> None:
    stream = io.StringIO()
    _sweep(tmp_path, progress=False, stream=stream)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 7
    assert lines[-1] == f"6 of 6 runs finished (6 computed now, 0 failed) in {lines[-1].split(' in ')[1]}"
    assert lines[-1].endswith(f"-> {tmp_path / 'results.json'}")
    assert lines[0].startswith(f"[1/6] {_specs()[0].run_id} done in ")
    assert "final_score=" in lines[0]


def test_plain_lines_say_the_time_left_at_the_rate_so_far(monkeypatch: pytest.MonkeyPatch) -> None:
    from shiftrl.experiments import runner

    # The display's start, then one reading per finished run; a second display starts at 0 again.
    clock = iter([0.0, 3600.0, 3700.0, 3720.0, 3725.0, 0.0, 10.0])
    monkeypatch.setattr(time, "perf_counter", lambda: next(clock))  # the module the runner reads it from
    stream = io.StringIO()
    display = runner._Display(10, 2, rich_display=False, stream=stream, to_compute=4)
    ok = {"ok": True, "seconds": 1.0, "record": {}}
    for i in range(4):
        display.run_done(f"r{i}", ok)
    short = runner._Display(2, 0, rich_display=False, stream=stream)  # to_compute: all but the resumed
    short.run_done("s0", ok)
    assert stream.getvalue().splitlines() == [
        "[3/10] r0 done in 1.0s, about 3 h 0 min left",  # 3,600 s a run, 3 to go; the 2 resumed count for nothing
        "[4/10] r1 done in 1.0s, about 1 h 2 min left",  # 3,700 s for 2, 2 to go: 3,700 s
        "[5/10] r2 done in 1.0s, about 21 min left",  # 3,720 s for 3, 1 to go: 1,240 s
        "[6/10] r3 done in 1.0s",
        "[1/2] s0 done in 1.0s, under a minute left",
    ]


def test_rich_progress_with_iterations(tmp_path: Path) -> None:
    stream = io.StringIO()
    records = _sweep(tmp_path, progress=True, stream=stream)
    assert len(records) == 6
    assert "runs" in stream.getvalue()
    # quiet wins over progress=True: plain lines only.
    quiet_stream = io.StringIO()
    _sweep(tmp_path / "q", progress=True, quiet=True, stream=quiet_stream)
    assert quiet_stream.getvalue().splitlines()[0].startswith("[1/6] ")


def test_concurrent_sweep_in_same_directory_is_refused(tmp_path: Path) -> None:
    tmp_path.mkdir(exist_ok=True)
    with (tmp_path / ".lock").open("w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(SweepError, match="another sweep is already running in"):
            _sweep(tmp_path)


def test_the_fork_servers_preload_starts_no_thread() -> None:
    """Forking is safe only from a process whose imports started no thread beyond torch's own (``_pool_context``):
    the modules preloaded into the fork server, torch._dynamo among them, must leave the thread count as it is."""
    from shiftrl.experiments.runner import _PRELOAD

    code = (
        "import importlib, os, sys; import torch\n"
        "before = len(os.listdir('/proc/self/task'))\n"
        "for name in sys.argv[1:]: importlib.import_module(name)\n"
        "print(before, len(os.listdir('/proc/self/task')))"
    )
    if not Path("/proc/self/task").is_dir():
        pytest.skip("no /proc: thread count not readable here")
    out = subprocess.run([sys.executable, "-c", code, *_PRELOAD], capture_output=True, text=True, check=True)
    before, after = map(int, out.stdout.split())
    assert after == before, f"preloading {_PRELOAD} started {after - before} thread(s)"
