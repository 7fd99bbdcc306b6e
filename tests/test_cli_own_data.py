"""``shiftrl transfer`` / ``evaluate`` / ``render`` and ``--tensorboard``: smoke runs on tiny budgets, every bad
input as one line with exit status 2 and nothing written."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import shiftrl.envs  # noqa: F401 — registers shiftrl/GridWorld-v0
from shiftrl.cli import app
from shiftrl.data import RandomPolicy, TransitionDataset, collect
from shiftrl.envs.gridworld import GridWorld, ShortestPathPolicy, builtin_layout

runner = CliRunner()
GRID = ("--target-env", "shiftrl/GridWorld-v0", "--env-kwargs", '{"layout": "paper:target"}')


def invoke(*args: str | Path) -> tuple[int, str, str]:
    res = runner.invoke(app, [str(a) for a in args])
    return res.exit_code, res.stdout, res.stderr


def _save(env_id: str, n: int, path: Path, **kwargs: Any) -> Path:
    env = gym.make(env_id, **kwargs)
    collect(env, RandomPolicy(env.action_space, np.random.default_rng(0)), n, np.random.default_rng(1)).save(path)
    return path


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("data")
    return {
        "grid": _save("shiftrl/GridWorld-v0", 2000, root / "grid.npz", layout="paper:source"),
        "grid_target": _save("shiftrl/GridWorld-v0", 300, root / "grid_target.npz", layout="paper:target"),
        "pendulum": _save("Pendulum-v1", 600, root / "pendulum.npz"),
    }


@pytest.fixture(scope="module")
def sweep(data: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "out"
    code, _, err = invoke(
        "transfer", "--source", data["grid"], *GRID, "--initial-steps", "300", "--methods", "target,ours",
        "--preset", "smoke", "--out", out, "--backend", "inline", "--quiet", "--tensorboard", out / "tb",
    )  # fmt: skip
    assert code == 0, err
    return out


def _policy(out: Path, method: str) -> Path:
    (path,) = (out / "runs").glob(f"{method}-s0-*.policy.pt")
    return path


def test_transfer_writes_the_sweep_layout_with_a_policy_per_run(sweep: Path) -> None:
    for name in ("config.json", "results.json", "table.md", "curves.png", "curves.csv", "timings.json"):
        assert (sweep / name).is_file(), name
    records = json.loads((sweep / "results.json").read_text())
    assert [r["method"] for r in records] == ["target", "ours"]
    assert all(r["initial_target_transitions"] == 300 and r["target_interactions"] == 100 for r in records)
    config = json.loads((sweep / "config.json").read_text())["sweep"]
    assert config["experiment"] == "transfer" and config["config"]["env_kwargs"] == {"layout": "paper:target"}
    assert config["config"]["transfer"]["graph"]["embedding"] == "identity"  # one-hot observations: exact keys
    assert config["config"]["transfer"]["collision_key"] == "collision"  # found in the gridworld's info
    assert len(config["config"]["source_sha256"]) == 64
    for method in ("target", "ours"):
        assert _policy(sweep, method).stat().st_size > 0
    code, out, _ = invoke("report", sweep)
    assert code == 0 and "table" in out


def test_config_describes_the_transfer_fields() -> None:
    code, out, err = invoke("config", "transfer")
    assert code == 0, err
    assert "env_kwargs" in out and "initial_steps" in out and "transfer.graph.embedding" in out


def test_tensorboard_has_the_records_scalars(sweep: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    records = {r["method"]: r for r in json.loads((sweep / "results.json").read_text())}
    for method, record in records.items():
        (events,) = (sweep / "tb" / method / "seed0").glob("events.out.tfevents.*")
        acc = EventAccumulator(str(events.parent))
        acc.Reload()
        tags = acc.Tags()["scalars"]
        assert "run/eval_return" in tags and "run/collisions_cumulative" in tags
        assert any(t.startswith("learner/") for t in tags)
        got = [(e.step, e.value) for e in acc.Scalars("run/eval_return")]
        want = [(row["iteration"], row["eval_return"]) for row in record["iterations"]]
        assert [s for s, _ in got] == [s for s, _ in want]
        np.testing.assert_allclose([v for _, v in got], [v for _, v in want], rtol=1e-6)


def test_evaluate_reproduces_the_records_final_score(sweep: Path) -> None:
    record = next(r for r in json.loads((sweep / "results.json").read_text()) if r["method"] == "ours")
    code, out, err = invoke("evaluate", _policy(sweep, "ours"), "--episodes", "3", "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["env_id"] == "shiftrl/GridWorld-v0" and result["episodes"] == 3
    assert result["return"]["mean"] == pytest.approx(record["final_score"], abs=1e-9)
    assert result["crash_rate"]["mean"] == record["final_crash_rate"]
    # The same environment named explicitly, and the human-readable table.
    code, out, err = invoke("evaluate", _policy(sweep, "ours"), "--env", "shiftrl/GridWorld-v0", "--env-kwargs",
                            'layout = "paper:target"')  # fmt: skip
    assert code == 0, err
    assert re.search(r"^return\s+-?\d", out, re.M) and "95% CI" in out and "crash rate" in out


def test_render_writes_a_gif_and_an_mp4(sweep: Path, tmp_path: Path) -> None:
    import imageio.v3 as iio

    for name in ("walk.gif", "walk.mp4"):
        code, out, err = invoke("render", _policy(sweep, "target"), "--out", tmp_path / name, "--max-frames", "40")
        assert code == 0, err
        assert f"{name}: 1 episode(s)" in out
        frames = iio.imread(tmp_path / name, index=None)
        assert frames.ndim == 4 and frames.shape[-1] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.gif", "walk.mp4"]  # no temp files left


def test_gridworld_frames_show_the_path_walked_so_far() -> None:
    from shiftrl.render import _PATH_COLOUR, episode_frames

    _, target = builtin_layout("paper")
    env = gym.make("shiftrl/GridWorld-v0", layout="paper:target", render_mode="rgb_array")
    frames, returns = episode_frames(env, ShortestPathPolicy(target), seed=0)
    assert returns[0] == pytest.approx(8.3)
    assert len(frames) == 17 + 1  # 17 steps to the goal (10 − 17·0.1 = 8.3), plus the start
    px = GridWorld.cell_pixels
    tints = [0.35 * np.array(c, float) + 0.65 * _PATH_COLOUR for c in ((245, 245, 245), (170, 200, 240))]  # free, S
    tinted = [sum(int(np.all(np.abs(f - t) <= 1, axis=2).sum()) for t in tints) for f in frames]
    assert tinted == [i * px * px for i in range(len(frames))]  # one more visited cell behind the agent per step


def test_transfer_with_box_actions(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "pend"
    code, _, err = invoke("transfer", "--source", data["pendulum"], "--target-env", "Pendulum-v1", "--initial-steps",
                          "200", "--methods", "darc,bc", "--preset", "smoke", "--out", out, "--backend", "inline", "-q")  # fmt: skip
    assert code == 0, err
    config = json.loads((out / "config.json").read_text())["sweep"]["config"]
    assert config["transfer"]["graph"]["embedding"] == "kbins" and config["transfer"]["collision_key"] == ""
    code, text, err = invoke("evaluate", _policy(out, "darc"), "--episodes", "2", "--json")
    assert code == 0, err
    assert json.loads(text)["episode_length"]["mean"] == 200
    # bc, the free baseline, clones the source's Box actions with the same learner budget and collects nothing.
    bc = next(r for r in json.loads((out / "results.json").read_text()) if r["method"] == "bc")
    assert bc["target_interactions"] == 0 and "learner_log_std_mean" in bc["iterations"][-1]
    code, text, err = invoke("evaluate", _policy(out, "bc"), "--episodes", "2", "--json")
    assert code == 0, err
    assert json.loads(text)["episode_length"]["mean"] == 200


# ------------------------------------------------------------------------------------------------ bad input
def _foreign_policy(sweep: Path, tmp_path: Path) -> Path:
    payload = torch.load(_policy(sweep, "ours"), weights_only=True)
    header = json.loads(payload["header"])
    header["algorithm"] = "dqn"
    payload["header"] = json.dumps(header)
    torch.save(payload, tmp_path / "dqn.policy.pt")
    return tmp_path / "dqn.policy.pt"


def _one_line_exit_2(args: list[Any], message: str, tmp_path: Path) -> None:
    code, out, err = invoke(*args)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert "Traceback" not in out + err
    assert not (tmp_path / "o").exists()  # nothing written


def test_bad_transfer_inputs(data: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    n = 50
    rng = np.random.default_rng(0)
    TransitionDataset(
        observations=rng.normal(size=(n, 4)).astype(np.float32),
        actions=rng.uniform(-1, 1, size=(n, 1)).astype(np.float32),
        rewards=np.zeros(n, np.float32),
        next_observations=rng.normal(size=(n, 4)).astype(np.float32),
        terminations=np.zeros(n, bool),
        truncations=np.zeros(n, bool),
    ).save(tmp_path / "box_actions.npz")
    out = ("--out", tmp_path / "o", "--preset", "smoke", "--backend", "inline")
    src = ("--source", data["grid"])
    cases: list[tuple[list[Any], str]] = [
        ([*src, "--target-env", "Nope-v0", "--initial-steps", "10"], "--env: unknown environment id 'Nope-v0'"),
        (
            [*src, "--target-env", "CartPole-v1", "--initial-steps", "10"],
            "--source " + str(data["grid"]) + ": observations have shape (100,), the environment's are (4,)",
        ),
        (
            ["--source", tmp_path / "box_actions.npz", "--target-env", "CartPole-v1", "--initial-steps", "10"],
            "actions are continuous (1,), the environment's are Discrete(2)",
        ),
        (
            ["--source", "nobody/nothing-v0", *GRID, "--initial-steps", "10"],
            "--source: 'nobody/nothing-v0' is neither a file nor a locally stored Minari dataset",
        ),
        ([*src, *GRID, "--initial-target", tmp_path / "missing.npz"], "--initial-target: '"),
        ([*src, *GRID, "--initial-target", data["pendulum"]], "observations have shape (3,), the environment's"),
        ([*src, *GRID], "give exactly one of --initial-target DATA and --initial-steps N"),
        ([*src, *GRID, "--initial-steps", "5", "--initial-target", data["grid"]], "give exactly one of"),
        ([*src, *GRID, "--initial-steps", "0"], "--initial-steps: expected a positive integer, got 0"),
        ([*src, *GRID, "--initial-steps", "5", "--import", "no_such_module_x"], "--import: cannot import"),
        ([*src, *GRID[:2], "--env-kwargs", "{not json", "--initial-steps", "5"], "--env-kwargs: expected a JSON"),
        ([*src, *GRID[:2], "--env-kwargs", '{"colour": 1}', "--initial-steps", "5"], "--env-kwargs: shiftrl/Grid"),
        ([*src, *GRID, "--initial-steps", "5", "--set", "transfer.lamb=1"], "unknown key 'transfer.lamb'"),
        ([*src, *GRID, "--initial-steps", "5", "--preset", "huge"], "--preset: unknown preset 'huge'"),
    ]
    for args, message in cases:
        _one_line_exit_2(["transfer", *out, *args], message, tmp_path)


def test_a_method_whose_parts_cannot_serve_the_env_is_refused_before_any_run(
    data: dict[str, Path], tmp_path: Path
) -> None:
    """A support threshold above the gridworld's 4 actions supports no action: one line, exit 2, no output
    directory (this used to start the run, fail inside it and exit 1)."""
    args = ["transfer", "--source", data["grid"], *GRID, "--initial-steps", "10", "--methods", "ours"]
    _one_line_exit_2(
        [*args, "--set", "transfer.graph.policy_support=5", "--preset", "smoke", "--out", tmp_path / "o"],
        "method 'ours' cannot run here: GraphConfig.policy_support: expected at most the number of actions (4)",
        tmp_path,
    )


def test_the_recommended_method_serves_box_actions(data: dict[str, Path], tmp_path: Path) -> None:
    """The default method list, the recommended method included, runs on Pendulum's Box actions."""
    out = tmp_path / "pend"
    code, _, err = invoke("transfer", "--source", data["pendulum"], "--target-env", "Pendulum-v1", "--initial-steps",
                          "200", "--preset", "smoke", "--seeds", "0", "--out", out, "--backend", "inline", "-q")  # fmt: skip
    assert code == 0, err
    assert (out / "results.json").exists()


def test_bad_evaluate_and_render_inputs(sweep: Path, data: dict[str, Path], tmp_path: Path) -> None:
    policy = _policy(sweep, "ours")
    raw = policy.read_bytes()
    (tmp_path / "cut.policy.pt").write_bytes(raw[: len(raw) // 2])
    foreign = _foreign_policy(sweep, tmp_path)
    for verb, extra in (("evaluate", []), ("render", ["--out", tmp_path / "o" / "v.gif"])):
        cases: list[tuple[list[Any], str]] = [
            ([tmp_path / "cut.policy.pt"], "cut.policy.pt: truncated or corrupt policy file"),
            ([data["grid"]], "grid.npz: not a shiftrl policy file"),
            ([foreign], "dqn.policy.pt: policy of an unknown learner 'dqn'"),
            ([tmp_path / "none.pt"], "none.pt: no such policy file"),
            ([policy, "--episodes", "0"], "--episodes: expected a positive integer, got 0"),
            ([policy, "--episodes", "-2"], "--episodes: expected a positive integer, got -2"),
            ([policy, "--env", "CartPole-v1"], "in CartPole-v1: observation shape (100,) does not match"),
            ([policy, "--env", "Nope-v0"], "--env: unknown environment id 'Nope-v0'"),
        ]
        for args, message in cases:
            _one_line_exit_2([verb, *args, *extra], message, tmp_path)
    _one_line_exit_2(["render", policy, "--out", tmp_path / "o" / "v.avi"], "expected a .gif or .mp4", tmp_path)
