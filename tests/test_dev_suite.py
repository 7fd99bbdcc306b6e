"""scripts/dev_suite.sh: every development task dispatched to its sweep, names checked before any run starts."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "dev_suite.sh"


def _fake_shiftrl(tmp_path: Path) -> Path:
    """A stand-in for the CLI that logs its arguments, one call per line, and makes the file `source-data` writes."""
    fake = tmp_path / "fake_shiftrl"
    fake.write_text(
        '#!/usr/bin/env bash\necho "$*" >> "$LOG"\n'
        'if [[ $1 == source-data ]]; then mkdir -p "$(dirname "${@: -1}")"; touch "${@: -1}"; fi\n',
        encoding="utf-8",
    )
    fake.chmod(0o755)
    return fake


def _run(tmp_path: Path, *args: str, **extra: str) -> tuple[subprocess.CompletedProcess[str], list[str]]:
    log = tmp_path / "calls.log"
    env = {k: v for k, v in os.environ.items() if k not in ("METHODS", "WORKERS", "DATA")}
    env.update(SHIFTRL=str(_fake_shiftrl(tmp_path)), LOG=str(log), **extra)
    done = subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, env=env)
    return done, log.read_text(encoding="utf-8").splitlines() if log.exists() else []


def test_every_task_runs_its_sweep_with_all_methods_and_five_seeds(tmp_path: Path) -> None:
    done, calls = _run(tmp_path, str(tmp_path / "out"))
    assert done.returncode == 0, done.stderr
    sweeps = [c for c in calls if not c.startswith("source-data")]
    assert [c.split()[0] for c in sweeps] == ["gridworld"] * 5 + ["transfer"] * 2 + ["highway"] * 3 + ["mujoco"] * 3
    methods = "--methods source,target,darc,darc-filtered,h2o,bc,ours,ours-auto,ours-evidence --seeds 0,1,2,3,4"
    assert all(methods in c for c in sweeps)
    assert [c.split("--out ")[1] for c in sweeps][-1] == str(tmp_path / "out" / "halfcheetah_gravity_0.5")
    assert [c for c in calls if c.startswith("source-data")] == [
        f"source-data --env shiftrl/MountainCarContinuous-v0 --n 100000 --seed 0 --out {tmp_path}/out/data/mountaincar_source.npz",
        f"source-data --env shiftrl/Acrobot-v0 --n 100000 --seed 0 --out {tmp_path}/out/data/acrobot_source.npz",
    ]
    again, calls_again = _run(tmp_path, str(tmp_path / "out"), "acrobot")  # the data exist: not built again
    assert again.returncode == 0 and calls_again[len(calls) :][0].startswith("transfer --source")


def test_an_unknown_task_is_refused_before_any_run(tmp_path: Path) -> None:
    done, calls = _run(tmp_path, str(tmp_path / "out"), "acrobot", "walker2d")
    assert done.returncode == 2 and calls == []
    assert done.stderr.startswith("dev_suite.sh: unknown task 'walker2d' (expected one of: gridworld_paper ")
    assert _run(tmp_path, "--help")[0].returncode == 2


def test_methods_names_the_methods_of_every_sweep(tmp_path: Path) -> None:
    done, calls = _run(tmp_path, str(tmp_path / "out"), "walker2d_footjnt_medium", METHODS="ours-auto,darc")
    assert done.returncode == 0, done.stderr
    assert calls == [
        "mujoco --task walker2d-kinematic-footjnt-medium --preset quick --methods ours-auto,darc --seeds 0,1,2,3,4 "
        f"--workers 2 -q --out {tmp_path}/out/walker2d_footjnt_medium"
    ]
    assert "METHODS=" in _run(tmp_path, "--help")[0].stdout
