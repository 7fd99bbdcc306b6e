"""The offline learners' optional improvements (issue 35): LayerNorm critics, a Polyak-averaged acting actor,
dataset observation standardisation, scale-free advantages and IQL's cosine actor learning rate.

Pure functions against hand-computed values; each option's behaviour, checkpoints and policy files; that the
defaults give exactly what the code gave before the options existed; and the CLI's one-line errors.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from shiftrl.cli import app
from shiftrl.data import TransitionDataset
from shiftrl.learners import AWACConfig, Batch, IQLConfig, TensorData, make_learner
from shiftrl.learners.losses import (
    ADVANTAGE_STD_FLOOR,
    cosine_lr_factor,
    normalise_advantages,
    observation_statistics,
    standardise,
)
from shiftrl.learners.networks import EnsembleLayerNorm, EnsembleMLP, tabular_index
from shiftrl.policies import load_policy, policy_bytes, save_policy

TINY = (16, 16)
ALGOS = ("awac", "iql")
KINDS = ("discrete", "continuous")
CONFIG = {"awac": AWACConfig, "iql": IQLConfig}

OPTIONS: dict[str, dict[str, Any]] = {
    "layer_norm": {"critic_layer_norm": True, "layer_norm_eps": 1e-3},
    "actor_polyak": {"actor_polyak": 0.05},
    "observation_normalisation": {"observation_normalisation": "dataset"},
    "advantage_normalisation": {"advantage_normalisation": "std"},
    "cosine": {"actor_lr_schedule": "cosine", "actor_lr_schedule_steps": 30},
}


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread() -> Iterator[None]:
    # Tiny networks: a second OpenMP thread only adds synchronisation on a shared machine. Restored afterwards.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def spaces(kind: str) -> tuple[gym.spaces.Box, gym.spaces.Space[Any]]:
    act: gym.spaces.Space[Any] = (
        gym.spaces.Discrete(3) if kind == "discrete" else gym.spaces.Box(-2.0, 3.0, (2,), np.float32)
    )
    return gym.spaces.Box(-np.inf, np.inf, (4,), np.float32), act


def build(algo: str, kind: str, seed: int = 0, **overrides: Any) -> Any:
    obs, act = spaces(kind)
    cfg = CONFIG[algo](**{"hidden_sizes": TINY, "batch_size": 32, **overrides})
    return make_learner(algo, obs, act, cfg, seed=seed)


def dataset(kind: str, n: int = 200, seed: int = 0, scale: float = 1.0, shift: float = 0.0) -> TransitionDataset:
    rng = np.random.default_rng(seed)
    _, act = spaces(kind)
    actions: np.ndarray = (
        rng.integers(0, 3, n) if kind == "discrete" else rng.uniform(-2.0, 3.0, (n, 2)).astype(np.float32)
    )
    return TransitionDataset(
        observations=(shift + scale * rng.standard_normal((n, 4))).astype(np.float32),
        actions=actions,
        rewards=rng.standard_normal(n).astype(np.float32),
        next_observations=(shift + scale * rng.standard_normal((n, 4))).astype(np.float32),
        terminations=rng.random(n) < 0.1,
        truncations=rng.random(n) < 0.05,
        action_space=act,
    )


def all_tensors(learner: Any) -> dict[str, torch.Tensor]:
    return {f"{m}.{k}": v for m, mod in learner._networks.items() for k, v in mod.state_dict().items()}


def assert_same_tensors(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


# ------------------------------------------------------------------------------------------ pure functions


def test_normalise_advantages_hand_computed() -> None:
    adv = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0])  # population variance (4 + 1 + 0 + 1 + 4)/5 = 2
    torch.testing.assert_close(normalise_advantages(adv, "std"), adv / math.sqrt(2.0), rtol=0, atol=1e-7)
    out = normalise_advantages(torch.tensor([2.0, -2.0, 2.0, -2.0]), "std")  # std 2, not centred
    assert out.tolist() == [1.0, -1.0, 1.0, -1.0]
    # Equal advantages have std 0: divided by the floor, not by 0; one row (unbiased std NaN) the same.
    assert normalise_advantages(torch.tensor([0.5, 0.5]), "std").tolist() == pytest.approx([5e5, 5e5])
    assert normalise_advantages(torch.tensor([3e-6]), "std").tolist() == pytest.approx([3.0])
    assert ADVANTAGE_STD_FLOOR == 1e-6
    same = torch.tensor([1.0, 7.0])
    assert normalise_advantages(same, "none") is same  # the old path: the very same tensor
    with pytest.raises(ValueError, match="'none' or 'std', got 'mad'"):
        normalise_advantages(same, "mad")  # type: ignore[arg-type]


def test_the_default_awac_weights_do_not_depend_on_the_reward_scale() -> None:
    # Rewards × c scale every advantage by c; at the defaults (advantages over their batch std, λ = 1) the actor's
    # weights are the same for the gridworld's, highway's and MuJoCo's reward scales. The legacy λ = 0.1 on
    # advantages in reward units is not.
    learner = build("awac", "discrete")
    legacy = build("awac", "discrete", **LEGACY["awac"])
    assert learner.config.lam == 1.0 and learner.config.advantage_normalisation == "std"
    adv = torch.tensor([0.3, -0.1, 0.05, -0.25, 0.0, 0.2])
    reference = learner._weights(adv)
    for c in (0.01, 10.0, 100.0):
        torch.testing.assert_close(learner._weights(adv * c), reference, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(legacy._weights(adv * 10.0), legacy._weights(adv))


def test_normalise_advantages_detaches_the_spread() -> None:
    adv = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0], requires_grad=True)
    normalise_advantages(adv, "std").sum().backward()  # type: ignore[no-untyped-call]
    assert adv.grad is not None
    torch.testing.assert_close(adv.grad, torch.full((5,), 1.0 / math.sqrt(2.0)))  # no term through the std


def test_cosine_lr_factor_hand_computed() -> None:
    assert cosine_lr_factor(0, 4) == 1.0
    assert cosine_lr_factor(1, 4) == pytest.approx(0.5 + math.sqrt(2.0) / 4.0, abs=1e-15)  # ½(1 + cos π/4)
    assert cosine_lr_factor(2, 4) == pytest.approx(0.5, abs=1e-15)
    assert cosine_lr_factor(3, 4) == pytest.approx(0.5 - math.sqrt(2.0) / 4.0, abs=1e-15)
    assert cosine_lr_factor(4, 4) == 0.0
    assert cosine_lr_factor(1000, 4) == 0.0  # clamped at the horizon, as optax's schedule
    with pytest.raises(ValueError, match="horizon must be positive"):
        cosine_lr_factor(0, 0)
    with pytest.raises(ValueError, match="step must be >= 0"):
        cosine_lr_factor(-1, 4)


def test_observation_statistics_hand_computed() -> None:
    obs = torch.tensor([[0.0, 10.0, -1.0], [2.0, 10.0, 1.0], [4.0, 10.0, 0.0]])
    mean, std = observation_statistics(obs)
    assert mean.tolist() == pytest.approx([2.0, 10.0, 0.0])
    widest = math.sqrt(8.0 / 3.0)  # feature 0: deviations −2, 0, 2
    # Feature 1 is constant: floored at 1e-3 × the widest feature's std; feature 2's sqrt(2/3) is above it.
    assert std.tolist() == pytest.approx([widest, 1e-3 * widest, math.sqrt(2.0 / 3.0)], rel=1e-6)
    assert mean.dtype == std.dtype == torch.float32
    _, std_const = observation_statistics(torch.ones(5, 2))
    assert std_const.tolist() == pytest.approx([1e-6, 1e-6])  # every feature constant: the absolute floor
    shaped_mean, shaped_std = observation_statistics(torch.zeros(3, 2, 5))
    assert shaped_mean.shape == shaped_std.shape == (2, 5)
    out = standardise(torch.tensor([[4.0, 10.0, 2.0]]), mean, std)
    assert out.tolist()[0] == pytest.approx([2.0 / widest, 0.0, 2.0 / math.sqrt(2.0 / 3.0)], rel=1e-6)
    with pytest.raises(ValueError, match="no observations"):
        observation_statistics(torch.zeros(0, 3))


# ------------------------------------------------------------------------------------------ config validation


@pytest.mark.parametrize("cls", [AWACConfig, IQLConfig])
@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("layer_norm_eps", -1.0, r"^layer_norm_eps: expected a number in \(0.0, inf\), got -1.0$"),
        ("layer_norm_eps", 0.0, r"^layer_norm_eps: expected a number in \(0.0, inf\), got 0.0$"),
        ("layer_norm_eps", float("inf"), r"^layer_norm_eps: expected a number in \(0.0, inf\), got inf$"),
        ("layer_norm_eps", float("nan"), r"^layer_norm_eps: expected a number"),
        ("critic_layer_norm", 1, r"^critic_layer_norm: expected true or false, got 1$"),
        ("actor_polyak", 0.0, r"^actor_polyak: expected a number in \(0.0, 1.0\], got 0.0$"),
        ("actor_polyak", 1.5, r"^actor_polyak: expected a number in \(0.0, 1.0\], got 1.5$"),
        ("actor_polyak", -0.1, r"^actor_polyak: expected a number in \(0.0, 1.0\], got -0.1$"),
        ("observation_normalisation", "batch", r"^observation_normalisation: expected one of 'none', 'dataset', "),
        ("advantage_normalisation", "mean_abs", r"^advantage_normalisation: expected one of 'none', 'std', got "),
        ("actor_lr_schedule", "linear", r"^actor_lr_schedule: expected one of 'constant', 'cosine', got 'linear'$"),
        ("actor_lr_schedule_steps", -5, r"^actor_lr_schedule_steps: expected a positive int .*, got -5$"),
        ("actor_lr_schedule_steps", 0, r"^actor_lr_schedule_steps: expected a positive int .*, got 0$"),
        ("actor_lr_schedule_steps", 2.5, r"^actor_lr_schedule_steps: expected a positive int .*, got 2.5$"),
    ],
)
def test_bad_options_are_one_line_errors(cls: type, field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match) as info:
        cls(**{field: value})
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("cls", [AWACConfig, IQLConfig])
def test_cosine_horizon_defaults_to_the_reference(cls: type) -> None:
    assert cls().actor_lr_schedule_steps == 1_000_000  # IQL's reference: 10^6 steps
    cls(actor_lr_schedule="cosine", actor_lr_schedule_steps=10)
    cls(actor_polyak=1.0)


def test_dataset_normalisation_is_rejected_with_tabular_inputs() -> None:
    with pytest.raises(ValueError, match=r"^observation_normalisation: 'dataset' .*tabular_inputs=True") as info:
        AWACConfig(tabular_inputs=True, observation_normalisation="dataset")
    assert "\n" not in str(info.value)
    AWACConfig(tabular_inputs=True, critic_layer_norm=True, actor_polyak=0.5, advantage_normalisation="std")


# ------------------------------------------------------------------------------------------ defaults unchanged

# What the code before these options gave (commit 854595c, same machine and torch): fit(20) from seed 0 on
# dataset(kind), rng default_rng(0): (actor_loss, q1_loss, sum of every state-dict entry in float64). The losses
# are compared to 6 digits, so that another CPU's float rounding does not fail it and any change of behaviour does.
# The AWAC defaults changed on 2026-12-22 (docs/method.md, "The learner's defaults"); these are the values the
# fields had before, with which the learner must still train as it did. IQL's defaults did not change.
LEGACY: dict[str, dict[str, Any]] = {
    "awac": {"lam": 0.1, "critic_layer_norm": False, "actor_polyak": None, "advantage_normalisation": "none"},
    "iql": {},
}
BEFORE = {
    ("awac", "discrete"): (1.0718361020088196, 1.1519623339176177, -10.151378558090073),
    ("awac", "continuous"): (3.144816851615906, 1.121801209449768, -10.140723385917227),
    ("iql", "discrete"): (0.4106300547719002, 1.2284567564725877, -10.342012837543734),
    ("iql", "continuous"): (5.03653085231781, 1.114307054877281, -9.099299101551878),
}


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_legacy_values_give_what_the_code_gave_before(algo: str, kind: str) -> None:
    learner = build(algo, kind, **LEGACY[algo])
    metrics = learner.fit(dataset(kind), 20, np.random.default_rng(0))
    total = sum(float(v.double().sum()) for v in all_tensors(learner).values())
    assert set(learner._networks) == {"actor", "critic", "critic_target"} | ({"value"} if algo == "iql" else set())
    assert "observation_statistics" not in learner.state_dict()
    assert (metrics["actor_loss"], metrics["q1_loss"], total) == pytest.approx(BEFORE[algo, kind], rel=1e-6)


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_neutral_option_values_train_bit_identically_to_the_defaults(algo: str, kind: str) -> None:
    # Off switches with their other fields changed, τ_π = 1 and a cosine whose factor rounds to 1 in float64.
    neutral = {
        "critic_layer_norm": False,
        "layer_norm_eps": 0.5,
        "actor_polyak": 1.0,
        "observation_normalisation": "none",
        "advantage_normalisation": "none",
        "actor_lr_schedule": "cosine",
        "actor_lr_schedule_steps": 10**15,
    }
    a, b = build(algo, kind, **LEGACY[algo]), build(algo, kind, **{**LEGACY[algo], **neutral})
    ma = a.fit(dataset(kind), 50, np.random.default_rng(1))
    mb = b.fit(dataset(kind), 50, np.random.default_rng(1))
    assert ma == mb
    tb = all_tensors(b)
    assert_same_tensors(all_tensors(a), {k: v for k, v in tb.items() if not k.startswith("actor_polyak.")})
    obs = dataset(kind).observations[:7]
    assert np.array_equal(a.act(obs), b.act(obs))


# ------------------------------------------------------------------------------------------ LayerNorm critics


def test_ensemble_layer_norm_normalises_each_member_over_its_features() -> None:
    torch.manual_seed(0)
    norm = EnsembleLayerNorm(2, 5, eps=1e-5)
    x = 3.0 + 2.0 * torch.randn(2, 4, 5)
    out = norm(x)  # initial affine: weight 1, bias 0
    torch.testing.assert_close(out.mean(dim=2), torch.zeros(2, 4), rtol=0, atol=1e-6)
    torch.testing.assert_close(out.var(dim=2, correction=0), torch.ones(2, 4), rtol=0, atol=1e-4)
    with torch.no_grad():
        norm.weight[0].fill_(2.0)
        norm.weight[1].fill_(3.0)
        norm.bias[1].fill_(-1.0)
    scaled = norm(x)  # each member its own affine parameters
    torch.testing.assert_close(scaled[0], 2.0 * out[0])
    torch.testing.assert_close(scaled[1], 3.0 * out[1] - 1.0)
    hand = (x - x.mean(2, keepdim=True)) / torch.sqrt(x.var(2, correction=0, keepdim=True) + 1e-5)
    torch.testing.assert_close(out, hand)


def test_layer_norm_critic_shape_and_normalised_hidden_activation() -> None:
    torch.manual_seed(0)
    critic = EnsembleMLP(3, 6, (8, 8), 2, layer_norm_eps=1e-5)
    assert len(critic.norms) == 2 and critic.norms[0].weight.shape == (3, 1, 8)
    seen: list[tuple[torch.Tensor, torch.Tensor]] = []
    critic.norms[1].register_forward_hook(lambda _m, i, out: seen.append((i[0].detach().clone(), out.detach().clone())))
    x = 5.0 * torch.randn(10, 6)
    assert critic(x).shape == (3, 10, 2)
    pre, hidden = seen[0]  # second hidden layer before and after its LayerNorm (initial affine), before ReLU
    assert hidden.shape == (3, 10, 8)
    torch.testing.assert_close(hidden.mean(dim=2), torch.zeros(3, 10), rtol=0, atol=1e-6)
    # Unit variance up to ε: var(out) = σ²/(σ² + ε) with σ² each member's and row's own variance over features.
    sigma2 = pre.var(dim=2, correction=0)
    assert not torch.allclose(sigma2, torch.ones(3, 10), atol=0.1)  # the normalisation had work to do
    torch.testing.assert_close(hidden.var(dim=2, correction=0), sigma2 / (sigma2 + 1e-5), rtol=1e-5, atol=1e-6)
    plain = EnsembleMLP(3, 6, (8, 8), 2)
    assert set(plain.state_dict()) == {k for k in critic.state_dict() if not k.startswith("norms.")}


def test_layer_norm_tabular_path_matches_the_dense_path() -> None:
    torch.manual_seed(0)
    critic = EnsembleMLP(2, 6, (8, 8), 3, layer_norm_eps=1e-5)
    ids = torch.tensor([4, 1, 4, 0, 1, 5])
    one_hot = torch.nn.functional.one_hot(ids, 6).float()
    torch.testing.assert_close(critic(one_hot, tabular=tabular_index(ids)), critic(one_hot))


@pytest.mark.parametrize("algo", ALGOS)
def test_layer_norm_reaches_every_critic_and_iqls_value(algo: str) -> None:
    learner = build(algo, "continuous", **OPTIONS["layer_norm"])
    assert len(learner.critic.norms) == len(TINY) and len(learner.critic_target.norms) == len(TINY)
    assert learner.critic.norms[0].eps == 1e-3
    if algo == "iql":
        norms = [m for m in learner.value.net if isinstance(m, torch.nn.LayerNorm)]
        assert len(norms) == len(TINY) and norms[0].eps == 1e-3
    assert not any(isinstance(m, torch.nn.LayerNorm) for m in learner.actor.modules())  # critics only
    # LayerNorm draws no random numbers: the linear weights are those of a learner without it.
    plain = build(algo, "continuous")
    for name, value in plain.critic.state_dict().items():
        assert torch.equal(value, learner.critic.state_dict()[name])


def test_layer_norm_on_the_tabular_awac_learner_runs() -> None:
    obs_space = gym.spaces.Box(0.0, 1.0, (6,), np.float32)
    act_space = gym.spaces.Discrete(3)
    cfg = AWACConfig(hidden_sizes=TINY, batch_size=32, tabular_inputs=True, critic_layer_norm=True)
    learner = make_learner("awac", obs_space, act_space, cfg)
    rng = np.random.default_rng(0)
    eye = np.eye(6, dtype=np.float32)
    data = TransitionDataset(
        observations=eye[rng.integers(0, 6, 100)],
        actions=rng.integers(0, 3, 100),
        rewards=rng.standard_normal(100).astype(np.float32),
        next_observations=eye[rng.integers(0, 6, 100)],
        terminations=np.zeros(100, dtype=bool),
        truncations=np.zeros(100, dtype=bool),
    )
    metrics = learner.fit(data, 50, rng)
    assert all(math.isfinite(v) for v in metrics.values())


# ------------------------------------------------------------------------------------------ Polyak actor


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_polyak_actor_with_rate_one_is_the_actor(algo: str, kind: str) -> None:
    learner = build(algo, kind, actor_polyak=1.0)
    learner.fit(dataset(kind), 10, np.random.default_rng(0))
    assert_same_tensors(learner.actor.state_dict(), learner.actor_polyak.state_dict())
    assert learner.acting_actor is learner.actor_polyak


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_polyak_actor_moves_by_its_rate_towards_the_actor(algo: str, kind: str) -> None:
    rate = 0.25
    learner = build(algo, kind, actor_polyak=rate)
    with torch.no_grad():  # a hand-made difference between the two, so that the average has somewhere to go
        for p in learner.actor_polyak.parameters():
            p.add_(0.5)
    before = {k: v.clone() for k, v in learner.actor_polyak.state_dict().items()}
    learner.update(_batch(kind))
    after, actor = learner.actor_polyak.state_dict(), learner.actor.state_dict()
    for k, old in before.items():
        expected = old.double() + rate * (actor[k].double() - old.double())
        torch.testing.assert_close(after[k].double(), expected, rtol=0, atol=1e-7)
        assert not torch.equal(after[k], old)


def _batch(kind: str) -> Batch:
    return TensorData.from_dataset(dataset(kind)).sample(32, np.random.default_rng(0))


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_the_averaged_actor_is_the_one_that_acts(algo: str, kind: str) -> None:
    learner = build(algo, kind, actor_polyak=0.05)
    learner.fit(dataset(kind), 30, np.random.default_rng(0))
    obs = np.array(dataset(kind, seed=3).observations[:20])
    tensor = torch.from_numpy(obs)
    with torch.no_grad():
        if kind == "discrete":
            assert np.array_equal(learner.act(obs), learner.actor_polyak(tensor).argmax(-1).numpy())
            probs = torch.softmax(learner.actor_polyak(tensor), -1).double().numpy()
            np.testing.assert_allclose(learner.action_probabilities(obs), probs, rtol=1e-6)
            assert not np.allclose(learner.action_probabilities(obs), torch.softmax(learner.actor(tensor), -1))
        else:
            mean, _ = learner.actor_polyak(tensor)
            unit = torch.tanh(mean).numpy()
            np.testing.assert_allclose(learner.act(obs), np.clip(unit * 2.5 + 0.5, -2.0, 3.0), rtol=1e-6, atol=1e-6)
            assert not np.allclose(learner.act(obs), np.tanh(learner.actor(tensor)[0].numpy()) * 2.5 + 0.5)
    policy = learner.as_policy()
    assert np.array_equal(policy(obs), learner.act(obs))


# ------------------------------------------------------------------------------------------ observation normalisation


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_act_on_raw_observations_is_the_network_on_standardised_ones(algo: str, kind: str) -> None:
    # The trained actor acts (actor_polyak=None), so that its network is the one compared below.
    learner = build(algo, kind, observation_normalisation="dataset", actor_polyak=None)
    first = dataset(kind, scale=40.0, shift=-7.0)
    obs = np.array(first.observations[:25])
    assert np.array_equal(
        learner.act(obs), build(algo, kind, actor_polyak=None).act(obs)
    )  # before any fit: unchanged inputs
    learner.fit(first, 20, np.random.default_rng(0))
    mean, std = observation_statistics(torch.from_numpy(np.array(first.observations)))
    assert torch.equal(learner._obs_mean, mean) and torch.equal(learner._obs_std, std)
    scaled = standardise(torch.from_numpy(obs), mean, std)
    with torch.no_grad():
        if kind == "discrete":
            assert np.array_equal(learner.act(obs), learner.actor(scaled).argmax(-1).numpy())
        else:
            unit = torch.tanh(learner.actor(scaled)[0]).numpy()
            np.testing.assert_allclose(learner.act(obs), np.clip(unit * 2.5 + 0.5, -2.0, 3.0), rtol=1e-6, atol=1e-6)
    # A later fit on other data keeps the first fit's statistics.
    learner.fit(dataset(kind, seed=5, scale=3.0, shift=100.0), 5, np.random.default_rng(1))
    assert torch.equal(learner._obs_mean, mean) and torch.equal(learner._obs_std, std)


def test_training_sees_standardised_observations_and_next_observations() -> None:
    learner = build("iql", "continuous", observation_normalisation="dataset")
    data = dataset("continuous", scale=50.0, shift=20.0)
    learner.fit(data, 1, np.random.default_rng(0))
    seen: list[torch.Tensor] = []
    learner.value.register_forward_hook(lambda _m, inputs, _o: seen.append(inputs[0].detach().clone()))
    batch = TensorData.from_dataset(data).sample(32, np.random.default_rng(0))
    learner.update(batch)
    mean, std = learner._obs_mean, learner._obs_std
    # IQL's value network sees V(s') first (critic target), then V(s).
    torch.testing.assert_close(seen[0], standardise(batch.next_observations, mean, std))
    torch.testing.assert_close(seen[1], standardise(batch.observations, mean, std))


# ------------------------------------------------------------------------------------------ cosine actor lr


@pytest.mark.parametrize("algo", ALGOS)
def test_cosine_actor_lr_follows_the_schedule_across_fits_and_checkpoints(algo: str) -> None:
    cfg: dict[str, Any] = {"actor_lr_schedule": "cosine", "actor_lr_schedule_steps": 8, "actor_lr": 1e-3}
    learner = build(algo, "continuous", **cfg)
    data = dataset("continuous")
    lrs: list[float] = []
    for _ in range(10):
        learner.fit(data, 1, np.random.default_rng(len(lrs)))
        lrs.append(learner._optimizer.param_groups[0]["lr"])
    expected = [1e-3 * 0.5 * (1 + math.cos(math.pi * min(k, 8) / 8)) for k in range(10)]
    assert lrs == pytest.approx(expected, abs=1e-15)
    assert lrs[0] == 1e-3 and lrs[4] == pytest.approx(5e-4) and lrs[8] == lrs[9] == 0.0
    assert all(g["lr"] == 3e-4 for g in learner._optimizer.param_groups[1:])  # critics (and V) keep theirs
    # The actor no longer moves once its rate is 0; the update counter is restored from a checkpoint.
    before = {k: v.clone() for k, v in learner.actor.state_dict().items()}
    learner.fit(data, 3, np.random.default_rng(0))
    assert_same_tensors(before, learner.actor.state_dict())
    fresh = build(algo, "continuous", **cfg)
    learner_mid = build(algo, "continuous", **cfg)
    learner_mid.fit(data, 3, np.random.default_rng(0))
    fresh.load_state_dict(learner_mid.state_dict())
    fresh.fit(data, 1, np.random.default_rng(0))
    assert fresh._optimizer.param_groups[0]["lr"] == pytest.approx(expected[3], abs=1e-15)


# ------------------------------------------------------------------------------------------ all options


@pytest.mark.parametrize("option", sorted(OPTIONS))
@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_state_dict_round_trip_is_exact(option: str, algo: str, kind: str) -> None:
    learner = build(algo, kind, **OPTIONS[option])
    data = dataset(kind, scale=4.0, shift=2.0)
    learner.fit(data, 15, np.random.default_rng(0))
    state = learner.state_dict()
    if option == "observation_normalisation":
        assert set(state["observation_statistics"]) == {"mean", "std"}
    if option == "actor_polyak":
        assert "actor_polyak" in state["modules"]
    clone = build(algo, kind, seed=9, **OPTIONS[option])
    clone.load_state_dict(state)
    obs = dataset(kind, seed=4).observations[:16]
    assert np.array_equal(learner.act(obs), clone.act(obs))
    rng = np.random.default_rng(2)
    assert np.array_equal(learner.act(obs, False, np.random.default_rng(2)), clone.act(obs, False, rng))
    ma = learner.fit(data, 10, np.random.default_rng(3))
    mb = clone.fit(data, 10, np.random.default_rng(3))
    assert ma == mb
    assert_same_tensors(all_tensors(learner), all_tensors(clone))


@pytest.mark.parametrize("option", sorted(OPTIONS))
@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("kind", KINDS)
def test_a_tiny_fit_runs_without_nan(option: str, algo: str, kind: str) -> None:
    learner = build(algo, kind, **OPTIONS[option])
    metrics = learner.fit(dataset(kind, n=300, scale=10.0), 200, np.random.default_rng(0))
    assert metrics and all(math.isfinite(v) for v in metrics.values())
    assert all(torch.isfinite(v).all() for v in all_tensors(learner).values())


def test_all_options_together_run() -> None:
    every = {k: v for opts in OPTIONS.values() for k, v in opts.items()}
    for algo in ALGOS:
        learner = build(algo, "continuous", **every)
        metrics = learner.fit(dataset("continuous", scale=10.0), 100, np.random.default_rng(0))
        assert all(math.isfinite(v) for v in metrics.values())


# ------------------------------------------------------------------------------------------ policy files


@pytest.mark.parametrize("algo", ALGOS)
def test_policy_file_keeps_the_acting_actor_and_the_statistics(algo: str, tmp_path: Path) -> None:
    learner = build(algo, "continuous", actor_polyak=0.1, observation_normalisation="dataset")
    learner.fit(dataset("continuous", scale=30.0), 25, np.random.default_rng(0))
    path = save_policy(learner, tmp_path / f"{algo}.policy.pt")
    loaded = load_policy(path)
    assert loaded.learner.config == learner.config
    obs = dataset("continuous", seed=7, scale=30.0).observations[:12]
    assert np.array_equal(loaded.act(obs), learner.act(obs))
    assert np.array_equal(loaded(obs), learner.act(obs))
    assert_same_tensors(all_tensors(loaded.learner), all_tensors(learner))


def test_a_policy_file_from_before_the_options_still_loads(tmp_path: Path) -> None:
    # A file written before the options existed has none of their keys in its header's config.
    learner = build("awac", "discrete", **LEGACY["awac"])
    learner.fit(dataset("discrete"), 10, np.random.default_rng(0))
    payload = torch.load(io.BytesIO(policy_bytes(learner)), weights_only=True)
    header = json.loads(payload["header"])
    new = {f.name for f in dataclasses.fields(AWACConfig)} - {
        "hidden_sizes", "gamma", "lam", "weight_normalisation", "max_weight", "actor_lr", "critic_lr", "tau",
        "batch_size", "n_critics", "value_clip", "tabular_inputs", "log_std_min", "log_std_max",
    }  # fmt: skip
    assert new == {
        "critic_layer_norm",
        "layer_norm_eps",
        "actor_polyak",
        "observation_normalisation",
        "advantage_normalisation",
        "actor_lr_schedule",
        "actor_lr_schedule_steps",
    }
    # At their legacy values the added fields are not written (shiftrl.config.added_field), so this header is
    # exactly an old file's: loading it reads every missing key as the legacy value.
    assert not new & set(header["config"])
    payload["header"] = json.dumps(header, sort_keys=True)
    old = tmp_path / "old.policy.pt"
    torch.save(payload, old)
    loaded = load_policy(old)
    assert loaded.learner.config == learner.config
    obs = dataset("discrete", seed=2).observations
    assert np.array_equal(loaded.act(obs), learner.act(obs))


# ------------------------------------------------------------------------------------------ CLI


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("transfer.awac.layer_norm_eps=-1", "transfer.awac: layer_norm_eps: expected a number in (0.0, inf), got -1.0"),
        ("transfer.awac.actor_polyak=1.5", "transfer.awac: actor_polyak: expected a number in (0.0, 1.0], got 1.5"),
        (
            "transfer.awac.observation_normalisation=batch",
            "'transfer.awac.observation_normalisation': expected Literal['none', 'dataset'], got str 'batch'",
        ),
        (
            "transfer.iql.actor_lr_schedule_steps=0",
            "transfer.iql: actor_lr_schedule_steps: expected a positive int (the cosine's horizon), got 0",
        ),
    ],
)
def test_cli_rejects_bad_learner_options_before_any_run(tmp_path: Path, override: str, message: str) -> None:
    out = tmp_path / "o"
    res = CliRunner().invoke(app, ["mujoco", "--preset", "smoke", "--set", override, "--out", str(out)])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], res.stderr
    assert "Traceback" not in res.stdout + res.stderr
    assert not out.exists()  # nothing ran, nothing written
