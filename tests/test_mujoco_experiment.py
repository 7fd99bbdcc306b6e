"""The MuJoCo experiment: normalised scores, φ by projection, H2O's weights, the CLI on the smoke preset."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

pytest.importorskip("mujoco")

from gymnasium.envs.mujoco.mujoco_env import MujocoEnv  # after the skip: it imports mujoco

from shiftrl.cli import app
from shiftrl.correction_maths import dynamics_ratio_weights
from shiftrl.data import TransitionDataset
from shiftrl.experiments import mujoco as mj
from shiftrl.graph import ProjectionEmbedding, embedding_from_state_dict
from shiftrl.learners.common import CRITIC_WEIGHT, TensorData
from shiftrl.learners.losses import ensemble_mse
from shiftrl.transfer import H2O_CLIP, METHODS, compose_training_data

runner = CliRunner()


# ------------------------------------------------------------------------------------------ pure functions
def test_d4rl_normalised_exact_values() -> None:
    assert mj.d4rl_normalised("HalfCheetah-v5", -280.178953) == 0.0
    assert mj.d4rl_normalised("HalfCheetah-v5", 12135.0) == pytest.approx(100.0)
    assert mj.d4rl_normalised("Walker2d-v5", (1.629008 + 4592.3) / 2) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="D4RL has no reference scores for 'Swimmer-v5'"):
        mj.d4rl_normalised("Swimmer-v5", 1.0)


def test_sac_stops_at_a_third_of_the_expert() -> None:
    assert mj.SACRunConfig(env_id="HalfCheetah-v5").stop_return == pytest.approx(4045.0)
    assert mj.SACRunConfig(env_id="Walker2d-v5").stop_return == pytest.approx(4592.3 / 3)


def test_dynamics_ratio_weights_exact_values() -> None:
    delta = np.array([0.0, -1.0, 2.0, -30.0])
    w = dynamics_ratio_weights(delta, 1e-5, 1.0)
    np.testing.assert_allclose(w, [1.0, np.exp(-1.0), 1.0, 1e-5])
    with pytest.raises(ValueError, match="not finite"):
        dynamics_ratio_weights(np.array([np.nan]), 1e-5, 1.0)
    with pytest.raises(ValueError, match="expected a clip 0 < low <= high"):
        dynamics_ratio_weights(delta, 0.0, 1.0)


def test_weighted_ensemble_mse_exact_values() -> None:
    q = torch.tensor([[1.0, 2.0], [0.0, 4.0]])
    y = torch.tensor([0.0, 2.0])
    np.testing.assert_allclose(ensemble_mse(q, y).numpy(), [0.5, 2.0])
    np.testing.assert_allclose(ensemble_mse(q, y, torch.tensor([0.5, 1.0])).numpy(), [0.25, 2.0])


# -------------------------------------------------------------------------------------------------------- φ
def test_projection_embedding_repeats_keys_where_raw_kbins_cannot() -> None:
    """17-dimensional states: K-bins of every feature gives (almost) one key per state, the projection few."""
    from shiftrl.graph import KBinsEmbedding

    rng = np.random.default_rng(0)
    latent = rng.normal(size=(5000, 3))
    obs = latent @ rng.normal(size=(3, 17)) + 0.05 * rng.normal(size=(5000, 17))
    raw = KBinsEmbedding(n_bins=6).fit(obs).keys(obs)
    pca = ProjectionEmbedding(n_components=3, n_bins=6).fit(obs)
    keys = pca.keys(obs)
    assert len(np.unique(raw)) > 4000
    assert len(np.unique(keys)) <= 6**3
    back = embedding_from_state_dict(pca.state_dict())
    np.testing.assert_array_equal(back.keys(obs), keys)  # a saved φ gives the same keys


@settings(max_examples=20, deadline=None)
@given(st.integers(1, 5), st.integers(0, 2**31 - 1))
def test_projection_components_are_orthonormal_with_fixed_signs(k: int, seed: int) -> None:
    obs = np.random.default_rng(seed).normal(size=(200, 6)) * np.arange(1, 7)
    emb = ProjectionEmbedding(n_components=k, n_bins=3).fit(obs)
    c = emb.components
    np.testing.assert_allclose(c @ c.T, np.eye(k), atol=1e-9)
    assert (c[np.arange(k), np.abs(c).argmax(axis=1)] > 0).all()


# -------------------------------------------------------------------------------------------------- H2O
class _Classifier:
    """A stand-in with a known Δr: log ratio = −|a| (the larger the action, the less plausible in the target)."""

    def delta_reward(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
        return np.asarray(-np.abs(actions).sum(axis=1))


def _data(n: int, rng: np.random.Generator) -> TransitionDataset:
    return TransitionDataset(
        observations=rng.normal(size=(n, 3)).astype(np.float32),
        actions=rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        rewards=np.ones(n, dtype=np.float32),
        next_observations=rng.normal(size=(n, 3)).astype(np.float32),
        terminations=np.zeros(n, dtype=bool),
        truncations=np.zeros(n, dtype=bool),
    )


def test_h2o_weighs_source_bellman_errors_by_the_clipped_ratio_and_keeps_rewards() -> None:
    rng = np.random.default_rng(0)
    source, target = _data(50, rng), _data(10, rng)
    data = compose_training_data(METHODS["h2o"], source, target, _Classifier(), target_ratio=0.5)  # type: ignore[arg-type]
    weights = data.infos[CRITIC_WEIGHT]
    expected = np.clip(np.exp(-np.abs(source.actions).sum(axis=1)), *H2O_CLIP)
    np.testing.assert_allclose(weights[:50], expected, rtol=1e-6)
    np.testing.assert_array_equal(weights[50:], 1.0)  # target transitions count fully
    np.testing.assert_array_equal(data.rewards, 1.0)  # no relabelling
    batch = TensorData.from_dataset(data).gather(torch.arange(len(data)))
    assert batch.weights is not None
    np.testing.assert_allclose(batch.weights.numpy(), weights)
    darc = compose_training_data(METHODS["darc"], source, target, _Classifier(), target_ratio=0.5)  # type: ignore[arg-type]
    assert CRITIC_WEIGHT not in darc.infos
    assert TensorData.from_dataset(darc).gather(torch.arange(3)).weights is None


# ------------------------------------------------------------------------------------------------------ CLI
@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("SHIFTRL_CACHE", str(tmp_path / "cache"))
    return tmp_path


def test_cli_smoke_run_writes_records_table_and_figures(cache: Path) -> None:
    out = cache / "out"
    args = ["mujoco", "--env", "Hopper-v5", "--shift", "gravity=0.5", "--preset", "smoke", "--seeds", "0"]
    args += ["--methods", "target,h2o,ours", "--out", str(out), "--backend", "inline", "--quiet"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    records = json.loads((out / "results.json").read_text())
    assert [r["method"] for r in records] == ["target", "h2o", "ours"]
    ours = records[2]
    assert ours["shift"] == "gravity=0.5" and ours["env_id"] == "Hopper-v5"
    assert 0.0 <= ours["graph_hit_rate"] <= 1.0 and ours["graph_vertices"] > 0
    assert ours["falls"] == ours["collisions"]
    assert ours["final_normalised"] == pytest.approx(mj.d4rl_normalised("Hopper-v5", ours["final_score"]), rel=1e-9)
    assert set(ours["references"]) == {"sac_source", "random_source", "sac_target", "random_target"}
    assert "delta_r_mean" in ours["correction"]
    assert records[1]["iterations"][-1]["critic_weight_mean"] <= 1.0
    table = (out / "table.md").read_text()
    assert "Hopper-v5, target shift gravity=0.5" in table and "graph hit rate" in table
    assert (out / "curves.png").stat().st_size > 0
    # The policy file remakes the shifted target env exactly.
    policy = next((out / "runs").glob("ours-s0-*.policy.pt"))
    from shiftrl.policies import load_policy

    saved = load_policy(policy)
    env = gym.make(saved.env_id, **saved.env_kwargs)  # type: ignore[arg-type]
    assert isinstance(env.unwrapped, MujocoEnv)
    assert env.unwrapped.model.opt.gravity[2] == pytest.approx(-9.81 * 0.5)
    env.close()


def test_cli_smoke_run_of_ours_auto_records_its_choice_and_bins_actions_by_pca(cache: Path) -> None:
    from shiftrl.graph import GraphConfig
    from shiftrl.transfer import METHODS

    graph = METHODS["ours-auto"].graph_config(GraphConfig())
    assert (graph.action_phi, graph.action_phi_components, graph.action_bins_strategy) == ("pca", 2, "quantile")
    out = cache / "out"
    args = ["mujoco", "--env", "Hopper-v5", "--shift", "gravity=0.5", "--preset", "smoke", "--seeds", "0"]
    args += ["--methods", "ours-auto", "--out", str(out), "--backend", "inline", "--quiet"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    (record,) = json.loads((out / "results.json").read_text())
    assert 0.0 <= record["graph_hit_rate"] <= 1.0 and record["graph_vertices"] > 0
    rows = [r for r in record["iterations"] if "relabel_eq14" in r]
    assert len(rows) == len(record["iterations"])
    assert all(r["relabel_eq14"] == float(r["classifier_acc_sa"] < 0.9) for r in rows)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--env", "CartPole-v1"], "--env: 'CartPole-v1' is not a MuJoCo env"),
        (["--shift", "joint_range:knee=0.5"], "joint_range:knee: HalfCheetah-v5 has no joint 'knee'"),
        (["--shift", "geom_size:wing=2"], "geom_size:wing: HalfCheetah-v5 has no geom 'wing'"),
        (["--shift", "gravity=0"], "--shift gravity: expected a finite scale > 0, got 0.0"),
        (["--shift", "gravity=inf"], "--shift gravity: expected a finite scale > 0, got inf"),
        (["--shift", "wind=2"], "--shift: unknown key 'wind'"),
        (["--budgets", "0,1000"], "--budgets: expected positive integers, got '0'"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2_and_nothing_written(cache: Path, extra: list[str], message: str) -> None:
    out = cache / "out"
    result = runner.invoke(app, ["mujoco", "--preset", "smoke", "--out", str(out), *extra])
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not out.exists()


def test_action_log_density_is_the_tanh_gaussian_density_in_the_unit_box() -> None:
    """Hand check: a = tanh(u), u ~ N(μ, σ²) → log π(a) = log N(atanh a; μ, σ) − log(1 − a²), per dimension."""
    from shiftrl.learners import AWACConfig, AWACLearner, make_learner

    space = gym.spaces.Box(low=np.array([-2.0], np.float32), high=np.array([2.0], np.float32), dtype=np.float32)
    obs_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    learner = make_learner("awac", obs_space, space, AWACConfig(hidden_sizes=(8,)), seed=0)
    assert isinstance(learner, AWACLearner)
    obs = np.zeros((1, 3), dtype=np.float32)
    with torch.no_grad():
        mean, log_std = learner.actor(torch.zeros(1, 3))
    mu, sigma = float(mean[0, 0]), float(np.exp(log_std[0, 0]))
    a_env = np.array([[1.0]], dtype=np.float32)  # unit action 0.5 in a [-2, 2] Box
    u = np.arctanh(0.5)
    expected = -0.5 * ((u - mu) / sigma) ** 2 - np.log(sigma) - 0.5 * np.log(2 * np.pi) - np.log(1 - 0.25)
    assert learner.action_log_density(obs, a_env)[0] == pytest.approx(expected, rel=1e-5)
    discrete = make_learner("awac", obs_space, gym.spaces.Discrete(3), AWACConfig(hidden_sizes=(8,)), seed=0)
    assert isinstance(discrete, AWACLearner)
    with pytest.raises(ValueError, match="only defined for continuous actions"):
        discrete.action_log_density(obs, np.zeros(1))


def test_the_graph_vetoes_box_actions_the_policy_does_not_support(cache: Path) -> None:
    """A support no density reaches (1,000 × uniform): the learned policy vetoes every graph action it is asked."""
    out = cache / "out"
    args = ["mujoco", "--env", "Hopper-v5", "--preset", "smoke", "--seeds", "0", "--methods", "ours"]
    args += ["--out", str(out), "--backend", "inline", "--quiet", "--set", "transfer.graph.policy_support=1000"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    (record,) = json.loads((out / "results.json").read_text())
    rows = [r for r in record["iterations"] if "graph_vetoed_steps" in r]
    assert rows and sum(r["graph_vetoed_steps"] for r in rows) > 0
    assert all(r["graph_hit_rate"] == 0.0 for r in rows)  # a vetoed step counts as a miss: the policy acted


def test_cli_budget_sweep_plots_return_and_falls_against_the_budget(cache: Path) -> None:
    out = cache / "budget"
    args = ["mujoco", "--env", "Hopper-v5", "--preset", "smoke", "--seeds", "0", "--methods", "source,target"]
    args += ["--budgets", "100,300", "--out", str(out), "--backend", "inline", "--quiet"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    records = json.loads((out / "results.json").read_text())
    # source uses no target data: it runs once, at the smallest budget.
    assert sorted((r["method"], r["n_initial_target"]) for r in records) == [
        ("source", 100),
        ("target", 100),
        ("target", 300),
    ]
    table = (out / "table.md").read_text()
    assert "| final return (normalised) | final return | falls |" in table
    assert "| target | 300 |" in table and "SAC policy (target)" in table
    assert (out / "budget.png").stat().st_size > 0 and (out / "budget.csv").exists()


def test_target_references_are_the_same_dict_whether_built_or_read_from_the_cache(cache: Path) -> None:
    """A record's bytes must not depend on whether its run built the cache entry (key order included)."""
    from shiftrl.envs.mujoco import MuJoCoShift

    cfg = mj.source_data_config(mj.PRESETS["smoke"], 0)
    built = mj.target_references(cfg, MuJoCoShift(gravity=0.5))
    read = mj.target_references(cfg, MuJoCoShift(gravity=0.5))
    assert json.dumps(built) == json.dumps(read)


def test_cli_smoke_run_of_bc_clones_box_actions_and_collects_nothing(cache: Path) -> None:
    out = cache / "out"
    args = ["mujoco", "--env", "Hopper-v5", "--shift", "gravity=0.5", "--preset", "smoke", "--seeds", "0"]
    args += ["--methods", "bc", "--out", str(out), "--backend", "inline", "--quiet"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    (rec,) = json.loads((out / "results.json").read_text())
    assert rec["method"] == "bc" and rec["target_interactions"] == 0 and rec["falls"] == 0
    assert {k for k in rec["iterations"][-1] if k.startswith("learner_")} == {
        "learner_actor_loss",
        "learner_log_std_mean",
    }
    normalised = [row["eval_normalised"] for row in rec["iterations"]][-3:]
    assert rec["eval_normalised_last3_std"] == pytest.approx(float(np.std(normalised)), rel=1e-9)
    assert "eval_normalised_last3_std (mean" in (out / "table.md").read_text()
    from shiftrl.policies import load_policy

    (policy,) = (out / "runs").glob("bc-s0-*.policy.pt")
    assert load_policy(policy).algorithm == "bc"
