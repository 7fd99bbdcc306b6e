"""Files a run hands back (its saved policy): written beside the run file, never inside the record."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from _runner_fixtures import FixtureConfig, artifact_run, bad_artifact_run, noisy_run
from shiftrl.experiments.runner import RunSpec, SweepError, run_sweep


def _specs() -> list[RunSpec]:
    return [RunSpec(FixtureConfig(method=m), seed=s) for m in ("ours", "darc") for s in (0, 1)]


def test_artifacts_land_beside_the_run_file_and_leave_the_records_alone(tmp_path: Path) -> None:
    # The local pool's path (bytes pickled back from a worker) is covered by test_cli's console-script test.
    specs = _specs()
    run_sweep(noisy_run, specs, tmp_path / "plain", backend="inline", quiet=True)
    run_sweep(artifact_run, specs, tmp_path / "files", backend="inline", quiet=True)
    # The records (and so results.json) are byte-identical to a run function that hands back nothing.
    assert (tmp_path / "files" / "results.json").read_bytes() == (tmp_path / "plain" / "results.json").read_bytes()
    for spec in specs:
        data = (tmp_path / "files" / "runs" / f"{spec.run_id}.weights.bin").read_bytes()
        assert data == np.random.default_rng(spec.seed).bytes(64)
        assert (tmp_path / "files" / "runs" / f"{spec.run_id}.json").is_file()
    assert not list((tmp_path / "files" / "runs").glob(".*"))  # no temp files left


def test_an_artifact_name_outside_the_runs_directory_fails_the_run(tmp_path: Path) -> None:
    with pytest.raises(SweepError, match=re.escape("artifact name '../escape'")):
        run_sweep(bad_artifact_run, _specs()[:1], tmp_path / "o", backend="inline", quiet=True)
    assert not (tmp_path / "o" / "escape").exists() and not (tmp_path / "escape").exists()
    assert [p.name for p in (tmp_path / "o" / "runs").iterdir()] == []
