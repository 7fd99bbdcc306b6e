"""Learner plumbing: registry, configs, tensor sampling, seeding, checkpoints, NaN guard, act, fit, train_online."""

from __future__ import annotations

import dataclasses
import io
import math
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from shiftrl import config as cfgmod
from shiftrl.data import TransitionDataset, collect
from shiftrl.learners import (
    CONFIGS,
    LEARNERS,
    AWACConfig,
    AWACLearner,
    Batch,
    IQLConfig,
    IQLLearner,
    LearnerBase,
    OfflineLearner,
    SACConfig,
    SACLearner,
    TensorData,
    make_learner,
    train_online,
)

TINY = (16, 16)
ALGOS = ("awac", "iql", "sac")
KINDS = ("discrete", "continuous")


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread() -> Iterator[None]:
    # Tiny networks: a second OpenMP thread only adds synchronisation, and on a shared 2-core machine a busy
    # neighbour makes every parallel region wait (measured: 800 → 12 updates/s). Restored afterwards.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def tiny_config(algo: str, **overrides: Any) -> Any:
    cls = {"awac": AWACConfig, "iql": IQLConfig, "sac": SACConfig}[algo]
    return cls(**{"hidden_sizes": TINY, "batch_size": 32, **overrides})


def spaces(kind: str, obs_shape: tuple[int, ...] = (4,)) -> tuple[gym.spaces.Box, gym.spaces.Space[Any]]:
    obs = gym.spaces.Box(-np.inf, np.inf, obs_shape, np.float32)
    act: gym.spaces.Space[Any] = (
        gym.spaces.Discrete(3) if kind == "discrete" else gym.spaces.Box(-2.0, 3.0, (2,), np.float32)
    )
    return obs, act


def build(algo: str, kind: str, seed: int = 0, obs_shape: tuple[int, ...] = (4,), **overrides: Any) -> Any:
    obs, act = spaces(kind, obs_shape)
    if algo == "sac":
        return SACLearner(obs, act, tiny_config("sac", **overrides), seed=seed)
    return make_learner(algo, obs, act, tiny_config(algo, **overrides), seed=seed)


def random_dataset(kind: str, n: int = 200, obs_shape: tuple[int, ...] = (4,), seed: int = 0) -> TransitionDataset:
    rng = np.random.default_rng(seed)
    _, act = spaces(kind, obs_shape)
    actions: np.ndarray = (
        rng.integers(0, 3, n) if kind == "discrete" else rng.uniform(-2.0, 3.0, (n, 2)).astype(np.float32)
    )
    return TransitionDataset(
        observations=rng.standard_normal((n, *obs_shape)).astype(np.float32),
        actions=actions,
        rewards=rng.standard_normal(n).astype(np.float32),
        next_observations=rng.standard_normal((n, *obs_shape)).astype(np.float32),
        terminations=rng.random(n) < 0.1,
        truncations=rng.random(n) < 0.05,
        action_space=act,
    )


def all_tensors(learner: Any) -> dict[str, torch.Tensor]:
    return {f"{m}.{k}": v for m, mod in learner._networks.items() for k, v in mod.state_dict().items()}


# ------------------------------------------------------------------------------------------ registry & configs


def test_registry_names_and_configs() -> None:
    assert set(LEARNERS) == {"awac", "iql"} == set(CONFIGS)
    assert LEARNERS["awac"] is AWACLearner and CONFIGS["awac"] is AWACConfig
    assert LEARNERS["iql"] is IQLLearner and CONFIGS["iql"] is IQLConfig


def test_make_learner_unknown_name_lists_valid_names() -> None:
    obs, act = spaces("discrete")
    with pytest.raises(ValueError, match=r"unknown learner 'cql'.*awac, iql"):
        make_learner("cql", obs, act)


def test_make_learner_rejects_a_config_of_another_learner() -> None:
    obs, act = spaces("discrete")
    with pytest.raises(TypeError, match="IQLConfig"):
        make_learner("iql", obs, act, AWACConfig())


@pytest.mark.parametrize("algo", ["awac", "iql"])
@pytest.mark.parametrize("kind", KINDS)
def test_make_learner_picks_variant_from_action_space(algo: str, kind: str) -> None:
    learner = build(algo, kind)
    assert isinstance(learner, OfflineLearner) and isinstance(learner, LearnerBase)
    assert learner.spec.discrete == (kind == "discrete")
    assert type(learner.actor).__name__ == ("CategoricalPolicy" if kind == "discrete" else "TanhGaussianPolicy")


def test_unsupported_spaces_raise_precise_errors() -> None:
    box = gym.spaces.Box(-1, 1, (3,), np.float32)
    with pytest.raises(TypeError, match=r"observation_space: expected gymnasium.spaces.Box"):
        make_learner("awac", gym.spaces.Discrete(4), gym.spaces.Discrete(2))
    with pytest.raises(TypeError, match=r"action_space: expected gymnasium.spaces.Discrete or Box"):
        make_learner("awac", box, gym.spaces.MultiBinary(3))
    with pytest.raises(ValueError, match="Box bounds must be finite"):
        make_learner("awac", box, gym.spaces.Box(-np.inf, np.inf, (2,), np.float32))
    with pytest.raises(ValueError, match="must be 1-D"):
        make_learner("awac", box, gym.spaces.Box(-1, 1, (2, 2), np.float32))


@pytest.mark.parametrize(
    ("cls", "field", "value", "match"),
    [
        (AWACConfig, "gamma", 1.0, r"gamma: expected a number in \[0.0, 1.0\)"),
        (AWACConfig, "lam", 0.0, "lam"),
        (AWACConfig, "hidden_sizes", (), "hidden_sizes"),
        (AWACConfig, "hidden_sizes", (64, 0), r"hidden_sizes\[1\]"),
        (AWACConfig, "weight_normalisation", "whiten", "weight_normalisation"),
        (AWACConfig, "batch_size", 0, "batch_size"),
        (AWACConfig, "tau", 0.0, "tau"),
        (AWACConfig, "actor_lr", float("nan"), "actor_lr"),
        (AWACConfig, "log_std_min", 3.0, "log_std_min"),
        (IQLConfig, "expectile", 1.0, "expectile"),
        (IQLConfig, "beta", -1.0, "beta"),
        (SACConfig, "learning_starts", -1, "learning_starts"),
        (SACConfig, "discrete_entropy_ratio", 1.5, "discrete_entropy_ratio"),
        (SACConfig, "gradient_steps", 0, "gradient_steps"),
    ],
)
def test_config_validation(cls: type, field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        cls(**{field: value})


@pytest.mark.parametrize("cls", [AWACConfig, IQLConfig, SACConfig])
def test_configs_are_json_able_and_documented(cls: type) -> None:
    cfg = cls()
    assert cfgmod.from_dict(cls, cfgmod.to_dict(cfg)) == cfg
    docs = cfgmod.field_docs(cls)
    assert {f.name for f in dataclasses.fields(cls)} <= set(docs)
    assert all(docs[f.name].strip() for f in dataclasses.fields(cls))
    assert cfg.hidden_sizes == (256, 256) and cfg.batch_size == 256


def test_awac_config_documents_the_weight_choice() -> None:
    doc = AWACConfig.__doc__ or ""
    assert "softmax" in doc and "max_weight" in doc and "why" in doc.lower()


# ------------------------------------------------------------------------------------------ TensorData


@pytest.mark.parametrize("kind", KINDS)
def test_tensor_data_sample_is_one_gather_at_rng_indices(kind: str) -> None:
    ds = random_dataset(kind)
    data = TensorData.from_dataset(ds)
    assert data.observations.is_contiguous() and data.observations.dtype == torch.float32
    assert data.terminations.dtype == torch.float32 and len(data) == len(ds)
    batch = data.sample(64, np.random.default_rng(7))
    idx = np.random.default_rng(7).integers(0, len(ds), size=64)
    assert isinstance(batch, Batch)
    np.testing.assert_array_equal(batch.observations.numpy(), ds.observations[idx])
    np.testing.assert_array_equal(batch.actions.numpy(), ds.actions[idx])
    np.testing.assert_array_equal(batch.rewards.numpy(), ds.rewards[idx])
    np.testing.assert_array_equal(batch.next_observations.numpy(), ds.next_observations[idx])
    np.testing.assert_array_equal(batch.terminations.numpy(), ds.terminations[idx].astype(np.float32))
    assert batch.truncations is not None
    np.testing.assert_array_equal(batch.truncations.numpy(), ds.truncations[idx].astype(np.float32))


def test_tensor_data_errors() -> None:
    data = TensorData.from_dataset(random_dataset("discrete"))
    with pytest.raises(ValueError, match="batch_size must be positive"):
        data.sample(0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rewards has 3 rows, expected 200"):
        TensorData(
            data.observations,
            data.actions,
            data.rewards[:3],
            data.next_observations,
            data.terminations,
            data.truncations,
        )


# ------------------------------------------------------------------------------------------ seeding & checkpoints


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_same_seed_gives_identical_parameters_after_updates(algo: str, kind: str) -> None:
    ds = random_dataset(kind)
    a, b = build(algo, kind, seed=3), build(algo, kind, seed=3)
    a.fit(ds, 15, np.random.default_rng(11))
    b.fit(ds, 15, np.random.default_rng(11))
    ta, tb = all_tensors(a), all_tensors(b)
    assert ta.keys() == tb.keys()
    for k in ta:
        assert torch.equal(ta[k], tb[k]), k
    other = build(algo, kind, seed=4)
    assert not torch.equal(
        all_tensors(other)["actor.net.0.weight"], all_tensors(build(algo, kind, seed=3))["actor.net.0.weight"]
    )


def test_init_does_not_touch_the_global_torch_rng() -> None:
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    build("awac", "continuous").fit(random_dataset("continuous"), 3, np.random.default_rng(0))
    assert torch.equal(before, torch.random.get_rng_state())


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_state_dict_round_trip_gives_identical_actions_and_training(algo: str, kind: str) -> None:
    ds = random_dataset(kind)
    src = build(algo, kind, seed=0)
    src.fit(ds, 10, np.random.default_rng(0))
    buffer = io.BytesIO()
    torch.save(src.state_dict(), buffer)
    buffer.seek(0)
    dst = build(algo, kind, seed=99)
    dst.load_state_dict(torch.load(buffer, weights_only=False))
    obs = ds.observations[:20]
    np.testing.assert_array_equal(src.act(obs), dst.act(obs))
    np.testing.assert_array_equal(
        src.act(obs, deterministic=False, rng=np.random.default_rng(5)),
        dst.act(obs, deterministic=False, rng=np.random.default_rng(5)),
    )
    assert dst.n_updates == src.n_updates == 10
    # Optimiser moments and the update-noise generator are restored too: training continues identically.
    src.fit(ds, 5, np.random.default_rng(1))
    dst.fit(ds, 5, np.random.default_rng(1))
    for k, v in all_tensors(src).items():
        assert torch.equal(v, all_tensors(dst)[k]), k


def test_state_dict_is_a_copy() -> None:
    learner = build("awac", "discrete")
    state = learner.state_dict()
    snapshot = state["modules"]["actor"]["net.0.weight"].clone()
    learner.fit(random_dataset("discrete"), 3, np.random.default_rng(0))
    assert torch.equal(state["modules"]["actor"]["net.0.weight"], snapshot)


def test_load_state_dict_rejects_another_algorithm_or_shape() -> None:
    awac = build("awac", "discrete")
    with pytest.raises(ValueError, match="algorithm is 'iql', expected 'awac'"):
        awac.load_state_dict(build("iql", "discrete").state_dict())
    with pytest.raises(ValueError, match="obs_shape"):
        awac.load_state_dict(build("awac", "discrete", obs_shape=(5,)).state_dict())


# ------------------------------------------------------------------------------------------ NaN guard


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_nan_loss_raises_with_name_and_step_and_leaves_weights(algo: str, kind: str) -> None:
    learner = build(algo, kind)
    data = TensorData.from_dataset(random_dataset(kind))
    rng = np.random.default_rng(0)
    for _ in range(3):
        learner.update(data.sample(32, rng))
    batch = data.sample(32, rng)
    bad = batch._replace(rewards=batch.rewards.clone().index_fill_(0, torch.tensor([5]), math.nan))
    before = all_tensors(learner)
    with pytest.raises(FloatingPointError, match=r"loss 'q1_loss' became nan at update step 3"):
        learner.update(bad)
    for k, v in all_tensors(learner).items():
        assert torch.equal(v, before[k]), k
    assert learner.n_updates == 3


def test_inf_loss_is_caught_too() -> None:
    learner = build("iql", "discrete")
    batch = TensorData.from_dataset(random_dataset("discrete")).sample(32, np.random.default_rng(0))
    with pytest.raises(FloatingPointError, match="became inf at update step 0"):
        learner.update(batch._replace(rewards=torch.full_like(batch.rewards, 3e38)))


# ------------------------------------------------------------------------------------------ act / policies


@pytest.mark.parametrize("algo", ALGOS)
def test_act_discrete_batch_in_batch_out(algo: str) -> None:
    learner = build(algo, "discrete")
    obs = np.zeros((7, 4), np.float32)
    out = learner.act(obs)
    assert out.shape == (7,) and out.dtype == np.int64 and set(out.tolist()) <= {0, 1, 2}
    sampled = learner.act(obs, deterministic=False, rng=np.random.default_rng(0))
    assert sampled.shape == (7,) and sampled.dtype == np.int64


@pytest.mark.parametrize("algo", ALGOS)
def test_action_probabilities_are_the_policy_act_samples_from(algo: str) -> None:
    learner = build(algo, "discrete")
    obs = np.random.default_rng(1).standard_normal((64, 4)).astype(np.float32)
    probs = learner.action_probabilities(obs)
    assert probs.shape == (64, 3) and probs.dtype == np.float64
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(learner.act(obs), probs.argmax(axis=1))  # the mode
    with torch.no_grad():
        logits = learner.actor(torch.from_numpy(obs)).double()
    np.testing.assert_allclose(probs, torch.softmax(logits, dim=-1).numpy(), rtol=1e-6)
    policy = learner.as_policy(False, np.random.default_rng(0))
    np.testing.assert_array_equal(policy.action_probabilities(obs), probs)
    assert policy.action_offset == 0
    with pytest.raises(ValueError, match="only defined for discrete actions"):
        build(algo, "continuous").action_probabilities(obs)


@pytest.mark.parametrize("algo", ALGOS)
def test_act_continuous_is_in_env_units_and_bounds(algo: str) -> None:
    learner = build(algo, "continuous")
    obs = np.random.default_rng(0).standard_normal((50, 4)).astype(np.float32) * 100
    for out in (learner.act(obs), learner.act(obs, deterministic=False, rng=np.random.default_rng(0))):
        assert out.shape == (50, 2) and out.dtype == np.float32
        assert (out >= -2.0).all() and (out <= 3.0).all()
    # tanh(mean) in [-1, 1] maps affinely onto [low, high]: action = tanh·2.5 + 0.5.
    with torch.no_grad():
        mean, _ = learner.actor(torch.from_numpy(obs[:3]))
    np.testing.assert_allclose(learner.act(obs[:3]), np.tanh(mean.numpy()) * 2.5 + 0.5, rtol=1e-5, atol=1e-6)


def test_act_validates_input() -> None:
    learner = build("awac", "discrete")
    with pytest.raises(ValueError, match=r"batch of shape \(B, 4\), got \(4,\)"):
        learner.act(np.zeros(4, np.float32))
    with pytest.raises(ValueError, match="observation 1 contains NaN"):
        learner.act(np.array([[0, 0, 0, 0], [0, np.nan, 0, 0]], np.float32))
    with pytest.raises(ValueError, match=r"deterministic=False needs an np.random.Generator"):
        learner.act(np.zeros((1, 4), np.float32), deterministic=False)
    with pytest.raises(ValueError, match="deterministic=False needs"):
        learner.as_policy(deterministic=False)


def test_discrete_space_with_start_offset() -> None:
    obs = gym.spaces.Box(-1, 1, (2,), np.float32)
    learner = make_learner("awac", obs, gym.spaces.Discrete(3, start=1), tiny_config("awac"))
    rng = np.random.default_rng(0)
    ds = TransitionDataset(
        observations=rng.standard_normal((64, 2)).astype(np.float32),
        actions=rng.integers(1, 4, 64),
        rewards=np.zeros(64, np.float32),
        next_observations=rng.standard_normal((64, 2)).astype(np.float32),
        terminations=np.zeros(64, bool),
        truncations=np.zeros(64, bool),
    )
    learner.fit(ds, 3, rng)
    assert set(learner.act(ds.observations).tolist()) <= {1, 2, 3}
    outside = TransitionDataset(
        observations=ds.observations[:1],
        actions=np.array([0]),
        rewards=np.zeros(1),
        next_observations=ds.observations[:1],
        terminations=np.zeros(1, bool),
        truncations=np.zeros(1, bool),
    )
    with pytest.raises(ValueError, match=r"dataset action 0 at index 0 is outside 1..3"):
        learner.fit(outside, 1, rng)


@pytest.mark.parametrize("algo", ["awac", "iql"])
def test_multi_dimensional_observations_are_flattened(algo: str) -> None:
    learner = build(algo, "discrete", obs_shape=(5, 5))
    ds = random_dataset("discrete", obs_shape=(5, 5))
    metrics = learner.fit(ds, 5, np.random.default_rng(0))
    assert metrics and all(math.isfinite(v) for v in metrics.values())
    assert learner.act(ds.observations[:9]).shape == (9,)


def test_as_policy_works_with_collect_and_tracks_current_weights() -> None:
    env = gym.make("CartPole-v1")
    learner = make_learner("awac", env.observation_space, env.action_space, tiny_config("awac"))
    policy = learner.as_policy()
    ds = collect(env, policy, 30, np.random.default_rng(0))
    assert len(ds) == 30 and ds.is_discrete
    obs = ds.observations
    before = policy(obs)
    np.testing.assert_array_equal(before, learner.act(obs))
    learner.load_state_dict(
        make_learner("awac", env.observation_space, env.action_space, tiny_config("awac"), seed=5).state_dict()
    )
    np.testing.assert_array_equal(policy(obs), learner.act(obs))  # same callable, new weights


# ------------------------------------------------------------------------------------------ fit


def test_fit_continues_and_returns_window_means() -> None:
    learner = build("awac", "discrete")
    ds = random_dataset("discrete")
    first = learner.fit(ds, 4, np.random.default_rng(0))
    assert {"q1_loss", "q2_loss", "actor_loss", "q_mean", "weight_max", "entropy"} <= set(first)
    learner.fit(ds.concat(random_dataset("discrete", seed=1)), 6, np.random.default_rng(1))  # a grown dataset
    assert learner.n_updates == 10
    assert learner.fit(ds, 0, np.random.default_rng(0)) == {}


def test_fit_rejects_mismatched_data_and_bad_arguments() -> None:
    learner = build("awac", "discrete")
    with pytest.raises(ValueError, match=r"observations have shape \(5,\), expected \(4,\)"):
        learner.fit(random_dataset("discrete", obs_shape=(5,)), 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="actions are the wrong kind"):
        learner.fit(random_dataset("continuous"), 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="steps must be a non-negative int"):
        learner.fit(random_dataset("discrete"), -1, np.random.default_rng(0))
    with pytest.raises(TypeError, match=r"rng must be a numpy.random.Generator"):
        learner.fit(random_dataset("discrete"), 1, 0)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------ termination vs truncation


@pytest.mark.parametrize("algo", ["awac", "iql"])
@pytest.mark.parametrize("terminal", [True, False])
def test_terminations_stop_bootstrapping_truncations_do_not(algo: str, terminal: bool) -> None:
    """Two states: A →(r=0) B, and B →(r=1) B forever. γ = 0.5, so Q(B, ·) = 2.

    If A → B is a termination, Q(A, ·) = 0; if it is a truncation (time limit), Q(A, ·) = γ·2 = 1.
    """
    a, b = [1.0, 0.0], [0.0, 1.0]
    n = 64
    obs = np.array([a, b] * (n // 2), np.float32)
    nobs = np.array([b, b] * (n // 2), np.float32)
    is_a = obs[:, 0] == 1.0
    ds = TransitionDataset(
        observations=obs,
        actions=np.tile([0, 0, 1, 1], n // 4),  # (A, 0), (B, 0), (A, 1), (B, 1), ...
        rewards=np.where(is_a, 0.0, 1.0).astype(np.float32),
        next_observations=nobs,
        terminations=is_a & terminal,
        truncations=is_a & (not terminal),
    )
    cfg = tiny_config(algo, gamma=0.5, tau=0.1, critic_lr=3e-3, actor_lr=3e-3, batch_size=64)
    if algo == "iql":
        cfg = dataclasses.replace(cfg, value_lr=3e-3)
    learner = make_learner(algo, gym.spaces.Box(0, 1, (2,), np.float32), gym.spaces.Discrete(2), cfg)
    learner.fit(ds, 600, np.random.default_rng(0))
    with torch.no_grad():
        q = learner.critic(torch.tensor([a, b])).amin(dim=0).numpy()  # type: ignore[attr-defined]
    np.testing.assert_allclose(q[1], [2.0, 2.0], atol=0.1)
    np.testing.assert_allclose(q[0], [0.0, 0.0] if terminal else [1.0, 1.0], atol=0.1)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("value_clip", [False, True])
def test_awac_value_clip_bounds_the_bootstrap_value(kind: str, value_clip: bool) -> None:
    """A target critic that says Q ≡ 1000 against rewards in [0, 1] (γ = 0.5, bound 2).

    With the online critic's output layer zeroed, the first update's critic loss is exactly mean(y²) with
    y = r + γ·(1 − term)·V(s'): V(s') = 1000 unclipped, 2 = max(0, r_max)/(1 − γ) clipped.
    """
    n = 32
    rng = np.random.default_rng(0)
    ds = random_dataset(kind, n=n).with_rewards(np.tile(np.array([0.0, 1.0], np.float32), n // 2))
    learner = build("awac", kind, gamma=0.5, batch_size=n, value_clip=value_clip)
    with torch.no_grad():
        for critic, bias in ((learner.critic, 0.0), (learner.critic_target, 1000.0)):
            critic.layers[-1].weight.zero_()
            critic.layers[-1].bias.fill_(bias)
    data = TensorData.from_dataset(ds)
    batch = data.sample(n, rng)
    v_next = 2.0 if value_clip else 1000.0
    expected = float(((batch.rewards.double() + 0.5 * (1.0 - batch.terminations.double()) * v_next) ** 2).mean())
    metrics = learner.update(batch)
    assert metrics["q1_loss"] == pytest.approx(expected, rel=1e-6)
    if value_clip:  # the running reward range is part of the checkpoint
        state = learner.state_dict()
        assert state["reward_range"] == [0.0, 1.0]
        fresh = build("awac", kind, gamma=0.5, batch_size=n, value_clip=True)
        fresh.load_state_dict(state)
        assert fresh.state_dict()["reward_range"] == [0.0, 1.0]


# ------------------------------------------------------------------------------------------ train_online plumbing


class TinyChain(gym.Env[np.ndarray, np.int64]):
    """Three cells; action 1 moves right, 0 left; the right end terminates; 10-step time limit."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(0, 1, (3,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.pos = 0
        self.t = 0

    def _obs(self) -> np.ndarray:
        out = np.zeros(3, np.float32)
        out[self.pos] = 1.0
        return out

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return self._obs(), {}

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.pos = min(2, max(0, self.pos + (1 if int(action) == 1 else -1)))
        self.t += 1
        done = self.pos == 2
        info = {"crashed": False, "position": self.pos, "nested": {"skip": 1}}
        return self._obs(), 1.0 if done else -0.1, done, self.t >= 10 and not done, info


def test_train_online_returns_every_transition_with_episodes_and_infos() -> None:
    cfg = SACConfig(hidden_sizes=TINY, batch_size=16, learning_starts=20)
    learner, ds = train_online(TinyChain(), 60, np.random.default_rng(0), cfg, seed=0)
    assert isinstance(learner, SACLearner) and learner.n_updates == 40
    assert len(ds) == 60 and ds.is_discrete and ds.episode_ids is not None
    assert set(ds.infos) == {"crashed", "position"}  # scalar info keys only
    np.testing.assert_array_equal(ds.infos["position"], ds.next_observations.argmax(axis=1))
    # Episodes: ids increase by one after each termination or truncation, and only then.
    ends = ds.terminations | ds.truncations
    np.testing.assert_array_equal(np.diff(ds.episode_ids), ends[:-1].astype(np.int64))
    # Within an episode, each observation is the previous next_observation.
    same_ep = np.diff(ds.episode_ids) == 0
    np.testing.assert_array_equal(ds.observations[1:][same_ep], ds.next_observations[:-1][same_ep])
    assert callable(learner.as_policy()) and learner.act(ds.observations[:2]).shape == (2,)


def test_train_online_is_reproducible() -> None:
    cfg = SACConfig(hidden_sizes=TINY, batch_size=16, learning_starts=10)
    _, d1 = train_online(TinyChain(), 40, np.random.default_rng(3), cfg, seed=1)
    _, d2 = train_online(TinyChain(), 40, np.random.default_rng(3), cfg, seed=1)
    assert d1 == d2


def test_train_online_validates_arguments() -> None:
    with pytest.raises(ValueError, match="steps must be a positive int"):
        train_online(TinyChain(), 0, np.random.default_rng(0))
    with pytest.raises(TypeError, match=r"rng must be a numpy.random.Generator"):
        train_online(TinyChain(), 5, 0)  # type: ignore[arg-type]


@pytest.mark.parametrize("algo", ALGOS)
def test_nan_inside_fit_is_named_outside_the_metrics_window_too(algo: str) -> None:
    # fit computes diagnostics only for its last METRICS_WINDOW updates; before that it checks the summed loss and,
    # when that is not finite, names the first non-finite loss exactly as update() does.
    learner = build(algo, "discrete")
    data = TensorData.from_dataset(random_dataset("discrete"))
    data.rewards[:] = math.nan  # every batch is bad: the very first update must raise
    with pytest.raises(FloatingPointError, match=r"loss 'q1_loss' became nan at update step 0"):
        learner.fit(data, 500, np.random.default_rng(0))
    assert learner.n_updates == 0


def test_fit_returns_the_same_metrics_as_updates_that_all_compute_them() -> None:
    a, b = build("awac", "discrete"), build("awac", "discrete")
    data = TensorData.from_dataset(random_dataset("discrete"))
    fitted = a.fit(data, 150, np.random.default_rng(0))
    rng = np.random.default_rng(0)
    window = [b.update(data.sample(b.config.batch_size, rng)) for _ in range(150)][-100:]
    assert fitted == {k: float(np.mean([m[k] for m in window])) for k in window[-1]}
    for k, v in a.state_dict()["modules"]["critic"].items():
        assert torch.equal(v, b.state_dict()["modules"]["critic"][k]), k
