"""``shiftrl source-data`` and ``shiftrl transfer`` on the classic-control development tasks: smoke runs of every
main method on tiny budgets, bad env kwargs as one line with exit status 2 and nothing written."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from shiftrl.cli import app
from shiftrl.data import TransitionDataset
from shiftrl.envs.classic import ACROBOT_ID, MOUNTAIN_CAR_ID, TARGET_KWARGS

runner = CliRunner()


def invoke(*args: Any) -> tuple[int, str, str]:
    res = runner.invoke(app, [str(a) for a in args])
    return res.exit_code, res.stdout, res.stderr


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("classic")
    out = {}
    for env_id in (MOUNTAIN_CAR_ID, ACROBOT_ID):
        path = root / f"{env_id.split('/')[1]}.npz"
        code, text, err = invoke("source-data", "--env", env_id, "--n", 1500, "--seed", 1, "--out", path)
        assert code == 0, err
        assert text.startswith(f"{path}: 1500 transitions;") and "goal rate 1" in text
        out[env_id] = path
    return out


def test_source_data_writes_the_same_data_for_the_same_command(sources: dict[str, Path], tmp_path: Path) -> None:
    again = tmp_path / "again.npz"
    code, _, err = invoke("source-data", "--env", ACROBOT_ID, "--n", 1500, "--seed", 1, "--out", again)
    assert code == 0, err
    a, b = TransitionDataset.load(sources[ACROBOT_ID]), TransitionDataset.load(again)
    for key in ("observations", "actions", "rewards", "next_observations", "terminations", "truncations"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


@pytest.mark.parametrize("env_id", [MOUNTAIN_CAR_ID, ACROBOT_ID])
def test_transfer_smoke_runs_every_main_method(env_id: str, sources: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "out"
    methods = ["source", "target", "darc", "ours", "ours-auto"]
    code, _, err = invoke(
        "transfer", "--source", sources[env_id], "--target-env", env_id, "--env-kwargs",
        json.dumps(TARGET_KWARGS[env_id]), "--initial-steps", 200, "--preset", "smoke", "--methods",
        ",".join(methods), "--seeds", 0, "--out", out, "--backend", "inline", "-q",
        "--set", "transfer.eval_episodes=1", "--set", "transfer.steps_per_iteration=50",
    )  # fmt: skip
    assert code == 0, err
    records = json.loads((out / "results.json").read_text())
    assert [r["method"] for r in records] == methods
    assert all(np.isfinite(r["final_score"]) for r in records)
    assert [r["target_interactions"] for r in records] == [0, 50, 50, 50, 50]  # source collects nothing
    config = json.loads((out / "config.json").read_text())["sweep"]["config"]
    assert config["env_kwargs"] == TARGET_KWARGS[env_id]
    assert config["transfer"]["graph"]["embedding"] == "kbins"  # continuous observations: K-bins keys


def _one_line_exit_2(args: list[Any], message: str, out: Path) -> None:
    code, text, err = invoke(*args)
    assert code == 2, (text, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert "Traceback" not in text + err
    assert not out.exists()  # nothing written


def test_bad_env_kwargs_fail_before_anything_is_written(sources: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "o"
    cases = [
        (MOUNTAIN_CAR_ID, '{"power": 0}', "power: expected a finite number > 0, got 0"),
        (MOUNTAIN_CAR_ID, '{"power": -0.001}', "power: expected a finite number > 0, got -0.001"),
        (MOUNTAIN_CAR_ID, '{"power": NaN}', "power: expected a finite number > 0, got nan"),
        (MOUNTAIN_CAR_ID, "power = inf", "power: expected a finite number > 0, got inf"),  # TOML
        (MOUNTAIN_CAR_ID, '{"power": "0.001"}', "power: expected a finite number > 0, got '0.001'"),
        (MOUNTAIN_CAR_ID, '{"goal_velocity": 0.1}', "--env-kwargs: shiftrl/MountainCarContinuous-v0 does not accept"),
        (ACROBOT_ID, '{"link_mass_2": -2}', "link_mass_2: expected a finite number > 0, got -2"),
        (ACROBOT_ID, '{"link_moi": null}', "link_moi: expected a finite number > 0, got None"),
        (ACROBOT_ID, '{"link_length_1": true}', "link_length_1: expected a finite number > 0, got True"),
    ]
    for env_id, kwargs, message in cases:
        args = ["transfer", "--source", sources[env_id], "--target-env", env_id, "--env-kwargs", kwargs]
        _one_line_exit_2([*args, "--initial-steps", 10, "--preset", "smoke", "--out", out], message, out)
    npz = tmp_path / "s.npz"
    data_cases: list[tuple[list[Any], str]] = [
        (["--env", ACROBOT_ID, "--env-kwargs", '{"link_com_pos_2": 0}'], "link_com_pos_2: expected a finite number"),
        (["--env", "CartPole-v1"], "env_id: expected one of shiftrl/MountainCarContinuous-v0, shiftrl/Acrobot-v0"),
        (["--env", ACROBOT_ID, "--n", 0], "--n: expected a positive integer, got 0"),
        (["--env", ACROBOT_ID, "--epsilon", 2], "AcrobotPumpingPolicy.epsilon: expected a number in [0, 1], got 2.0"),
    ]
    for data_args, message in data_cases:
        _one_line_exit_2(["source-data", *data_args, "--out", npz], message, npz)
    _one_line_exit_2(["source-data", "--env", ACROBOT_ID, "--out", tmp_path / "s.csv"], "expected a .npz", npz)
