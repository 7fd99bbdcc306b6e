"""Behaviour cloning (method ``bc``): the learner recovers a deterministic behaviour policy, takes the configured
learner's actor settings, saves and loads; the method runs on the gridworld smoke preset and collects nothing."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from shiftrl.cli import app
from shiftrl.data import TransitionDataset
from shiftrl.learners import AWACConfig, AWACLearner, BCConfig, BCLearner, IQLConfig
from shiftrl.policies import load_policy, policy_bytes
from shiftrl.transfer import METHODS, TransferConfig, make_method_learner

SMALL = BCConfig(hidden_sizes=(32,), actor_lr=1e-2, batch_size=32)


def _dataset(observations: np.ndarray, actions: np.ndarray, rng: np.random.Generator) -> TransitionDataset:
    n = len(observations)
    return TransitionDataset(
        observations=observations,
        actions=actions,
        rewards=rng.normal(size=n).astype(np.float32),  # never read: cloning fits the actions only
        next_observations=observations[rng.permutation(n)],
        terminations=np.zeros(n, dtype=bool),
        truncations=np.zeros(n, dtype=bool),
    )


def test_bc_recovers_a_deterministic_discrete_behaviour_policy() -> None:
    rng = np.random.default_rng(0)
    states = np.eye(6, dtype=np.float32)
    behaviour = np.array([2, 0, 1, 1, 3, 0])  # a(s), Discrete(4)
    which = rng.integers(0, 6, size=120)
    data = _dataset(states[which], behaviour[which], rng)
    learner = BCLearner(gym.spaces.Box(0.0, 1.0, (6,)), gym.spaces.Discrete(4), SMALL, seed=1)
    first = learner.fit(data, 1, np.random.default_rng(1))
    last = learner.fit(data, 300, np.random.default_rng(2))
    assert set(last) == {"actor_loss", "entropy"}
    assert last["actor_loss"] < 0.05 < np.log(4) - 0.3 < first["actor_loss"]
    np.testing.assert_array_equal(learner.act(states), behaviour)
    assert learner.action_probabilities(states)[np.arange(6), behaviour].min() > 0.9


def test_bc_recovers_a_deterministic_box_behaviour_policy() -> None:
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1.0, 1.0, size=(400, 2)).astype(np.float32)
    actions = np.stack([0.5 * obs[:, 0], 0.8 * obs[:, 1] - 0.1], axis=1).astype(np.float32)
    space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    learner = BCLearner(gym.spaces.Box(-1.0, 1.0, (2,)), space, BCConfig(hidden_sizes=(64, 64), actor_lr=3e-3), 0)
    metrics = learner.fit(_dataset(obs, actions, rng), 1500, np.random.default_rng(3))
    assert set(metrics) == {"actor_loss", "log_std_mean"}
    test = rng.uniform(-0.9, 0.9, size=(50, 2)).astype(np.float32)
    want = np.stack([0.5 * test[:, 0], 0.8 * test[:, 1] - 0.1], axis=1)
    assert np.abs(learner.act(test) - want).max() < 0.1


def test_bc_takes_the_configured_learners_actor_settings() -> None:
    awac = AWACConfig(hidden_sizes=(16, 8), actor_lr=1e-3, critic_lr=5e-4, batch_size=64, log_std_min=-4.0)
    assert BCConfig.of(awac) == BCConfig(hidden_sizes=(16, 8), actor_lr=1e-3, batch_size=64, log_std_min=-4.0)
    assert BCConfig.of(IQLConfig(actor_lr=2e-4, batch_size=128)) == BCConfig(actor_lr=2e-4, batch_size=128)
    obs, act = gym.spaces.Box(0.0, 1.0, (5,)), gym.spaces.Discrete(3)
    learner = make_method_learner(TransferConfig(method="bc", awac=awac), obs, act, seed=4)
    assert isinstance(learner, BCLearner) and learner.algorithm == "bc" and learner.config == BCConfig.of(awac)
    # Built first under the same seed, its actor starts where AWAC's does: the two differ only in how they fit.
    other = AWACLearner(obs, act, awac, seed=4)
    for (name, a), (_, b) in zip(learner.actor.state_dict().items(), other.actor.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    assert isinstance(make_method_learner(TransferConfig(method="source", awac=awac), obs, act, 4), AWACLearner)
    spec = METHODS["bc"]
    assert (spec.fit, spec.collector.kind, spec.data.source, spec.data.target) == ("cloning", "none", True, False)
    assert not spec.needs_classifier


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("hidden_sizes", (), "hidden_sizes: expected a non-empty tuple of layer widths, got ()"),
        ("actor_lr", 0.0, "actor_lr: expected a number in (0.0, inf), got 0.0"),
        ("batch_size", 0, "batch_size: expected a positive int, got 0"),
        ("log_std_min", 3.0, "log_std_min: must be below log_std_max (2.0), got 3.0"),
    ],
)
def test_bc_config_errors_name_the_field(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError) as info:
        BCConfig(**{field: value})  # type: ignore[arg-type]
    assert str(info.value) == message


def test_a_bc_policy_file_loads_and_acts_the_same() -> None:
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1.0, 1.0, size=(64, 3)).astype(np.float32)
    actions = np.clip(obs[:, :1], -1, 1).astype(np.float32)
    learner = BCLearner(gym.spaces.Box(-1.0, 1.0, (3,)), gym.spaces.Box(-1.0, 1.0, (1,)), SMALL, seed=2)
    learner.fit(_dataset(obs, actions, rng), 20, np.random.default_rng(0))
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "bc.policy.pt"
        file.write_bytes(policy_bytes(learner, metadata={"method": "bc"}))
        saved = load_policy(file, algorithm="bc")
    assert saved.algorithm == "bc" and saved.learner.config == SMALL and saved.metadata == {"method": "bc"}
    np.testing.assert_array_equal(saved.act(obs), learner.act(obs))
    assert saved.learner.n_updates == 20


def test_bc_runs_on_the_gridworld_smoke_preset_collects_nothing_and_its_policy_evaluates(tmp_path: Path) -> None:
    out = tmp_path / "gw"
    runner = CliRunner()
    args = ["gridworld", "--preset", "smoke", "--methods", "bc,source", "--seeds", "0", "--out", str(out)]
    res = runner.invoke(app, [*args, "--backend", "inline", "--quiet"])
    assert res.exit_code == 0, res.output
    bc, source = json.loads((out / "results.json").read_text())
    assert bc["method"] == "bc" and bc["target_interactions"] == 0 and bc["collisions"] == 0
    assert all(row["target_interactions"] == 0 for row in bc["iterations"])
    assert "learner_actor_loss" in bc["iterations"][-1] and "learner_q1_loss" not in bc["iterations"][-1]
    assert "learner_q1_loss" in source["iterations"][-1]  # the same budget, another fit
    assert len(bc["iterations"]) == len(source["iterations"])
    assert "eval_return_last3_std" in bc and "| bc | 1 |" in (out / "table.md").read_text()
    (policy,) = (out / "runs").glob(f"{bc['run_id']}.policy.pt")
    res = runner.invoke(app, ["evaluate", str(policy), "--json"])
    assert res.exit_code == 0, res.output
    result = json.loads(res.stdout)
    assert result["return"]["mean"] == pytest.approx(bc["final_score"], abs=1e-9)
