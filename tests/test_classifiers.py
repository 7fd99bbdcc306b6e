"""Tests for shiftrl.classifiers: eq. 14 by hand, Δr against known tabular dynamics, errors, persistence."""

from __future__ import annotations

import dataclasses
import io
import re
from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shiftrl.classifiers import ClassifierConfig, DomainClassifier, balanced_accuracy_se, delta_reward_from_logits
from shiftrl.config import field_docs, from_dict, to_dict
from shiftrl.data import TransitionDataset


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread() -> Iterator[None]:
    # These nets are tiny: one thread is fastest, and it avoids OpenMP oversubscription on a shared machine.
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


# --------------------------------------------------------------------------------------------------------
# Eq. 14, pure
# --------------------------------------------------------------------------------------------------------


def test_delta_reward_from_logits_hand_computed() -> None:
    # Column 0 = source, 1 = target. Δr = (z_sas_t − z_sas_s) − (z_sa_t − z_sa_s).
    sa = np.array([[0.0, 0.0], [1.0, 3.0], [2.0, -1.0], [np.log(0.2), np.log(0.8)]])
    sas = np.array([[0.0, 1.0], [0.0, 0.0], [5.0, 2.0], [np.log(0.5), np.log(0.5)]])
    expected = np.array([1.0, -2.0, 0.0, -np.log(4.0)])
    np.testing.assert_allclose(delta_reward_from_logits(sa, sas), expected, rtol=0, atol=1e-12)
    out = delta_reward_from_logits(torch.tensor(sa), torch.tensor(sas))
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.numpy(), expected, rtol=0, atol=1e-12)


def test_delta_reward_from_logits_probabilities_form() -> None:
    # The classifier form of eq. 14: log q_SAS(t)/q_SA(t) − log q_SAS(s)/q_SA(s).
    q_sa = np.array([[0.7, 0.3], [0.5, 0.5]])
    q_sas = np.array([[0.4, 0.6], [0.9, 0.1]])
    # Row 0: log(0.6/0.3) − log(0.4/0.7) = log 3.5; row 1: log(0.1/0.5) − log(0.9/0.5) = log(1/9).
    expected = np.array([np.log(3.5), np.log(1 / 9)])
    np.testing.assert_allclose(delta_reward_from_logits(np.log(q_sa), np.log(q_sas)), expected, atol=1e-12)


def test_eq14_not_eq4_sign() -> None:
    # s' uninformative (q_SAS = q_SA): the true Δr is 0. Eq. 14 gives 0; eq. 4 as printed would give 2× the SA
    # log-odds (here 2 · log 3).
    sa = np.log(np.array([[0.25, 0.75]]))
    assert delta_reward_from_logits(sa, sa.copy())[0] == 0.0
    eq4_as_printed = (sa[0, 1] - sa[0, 0]) + (sa[0, 1] - sa[0, 0])
    assert eq4_as_printed == pytest.approx(2 * np.log(3.0))


finite = st.floats(-30, 30, allow_nan=False, width=64)


@settings(max_examples=50, deadline=None)
@given(
    sa=arrays(np.float64, (5, 2), elements=finite),
    sas=arrays(np.float64, (5, 2), elements=finite),
    shift=arrays(np.float64, (5, 2), elements=finite),
)
def test_delta_reward_from_logits_properties(sa: np.ndarray, sas: np.ndarray, shift: np.ndarray) -> None:
    dr = delta_reward_from_logits(sa, sas)
    # Softmax is invariant to adding a per-row constant to the logits.
    moved = delta_reward_from_logits(sa + shift[:, :1], sas + shift[:, 1:])
    np.testing.assert_allclose(moved, dr, atol=1e-9)
    # Swapping the meaning of source and target negates Δr.
    np.testing.assert_allclose(delta_reward_from_logits(sa[:, ::-1], sas[:, ::-1]), -dr, atol=1e-12)
    # Uninformative next state -> zero modification.
    np.testing.assert_array_equal(delta_reward_from_logits(sa, sa), np.zeros(5))


def test_delta_reward_from_logits_errors() -> None:
    good = np.zeros((3, 2))
    with pytest.raises(
        ValueError, match=re.escape("sa_logits: expected shape (N, 2) (column 0 = source, 1 = target), got (3, 3)")
    ):
        delta_reward_from_logits(np.zeros((3, 3)), good)
    with pytest.raises(ValueError, match=re.escape("sas_logits: expected shape (3, 2) (as sa_logits), got (4, 2)")):
        delta_reward_from_logits(good, np.zeros((4, 2)))
    bad = good.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match=re.escape("sas_logits: contains NaN or inf; expected finite logits")):
        delta_reward_from_logits(good, bad)
    with pytest.raises(TypeError, match="both as torch tensors"):
        delta_reward_from_logits(good, torch.zeros(3, 2))  # type: ignore[call-overload]


# --------------------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------------------


def test_config_docs_and_json_round_trip() -> None:
    docs = field_docs(ClassifierConfig)
    assert set(docs) == {f.name for f in dataclasses.fields(ClassifierConfig)}
    assert all(docs.values())
    cfg = ClassifierConfig(hidden_sizes=(32, 16), clip=(-5.0, 3.0))
    assert from_dict(ClassifierConfig, to_dict(cfg)) == cfg
    assert ClassifierConfig().batch_size == 512 and ClassifierConfig().clip == (-10.0, 10.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"batch_size": 511}, "batch_size: expected an even int >= 2 (half source, half target), got 511"),
        ({"clip": (1.0, -1.0)}, "clip: expected finite low < high, got (1.0, -1.0)"),
        ({"hidden_sizes": ()}, "hidden_sizes: expected a non-empty tuple of positive ints, got ()"),
        ({"holdout_fraction": 1.0}, "holdout_fraction: expected a float in [0, 1), got 1.0"),
        ({"lr": 0.0}, "lr: expected a finite positive float, got 0.0"),
        ({"noise_std": -0.1}, "noise_std: expected a finite float >= 0, got -0.1"),
        ({"steps": -1}, "steps: expected an int >= 0, got -1"),
    ],
)
def test_config_validation(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        ClassifierConfig(**kwargs)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------------------
# Synthetic tabular domains with known dynamics
# --------------------------------------------------------------------------------------------------------

S, A = 8, 2
EYE = np.eye(S, dtype=np.float32)
SMALL = ClassifierConfig(hidden_sizes=(64, 64), steps=2000)


def tabular_dynamics() -> tuple[np.ndarray, np.ndarray]:
    """p_source, p_target of shape (S, A, S).

    Action 0: same support, probabilities swapped (0.7/0.3 vs 0.3/0.7): Δr = ±log(7/3).
    Action 1: s+2 shared (0.5 vs 0.6), s+3 source-only, s+5 target-only.
    """
    ps = np.zeros((S, A, S))
    pt = np.zeros((S, A, S))
    for s in range(S):
        ps[s, 0, (s + 1) % S], ps[s, 0, s] = 0.7, 0.3
        pt[s, 0, (s + 1) % S], pt[s, 0, s] = 0.3, 0.7
        ps[s, 1, (s + 2) % S], ps[s, 1, (s + 3) % S] = 0.5, 0.5
        pt[s, 1, (s + 2) % S], pt[s, 1, (s + 5) % S] = 0.6, 0.4
    np.testing.assert_allclose(ps.sum(-1), 1.0)
    np.testing.assert_allclose(pt.sum(-1), 1.0)
    return ps, pt


def draw(p: np.ndarray, sa_weights: np.ndarray, n: int, rng: np.random.Generator) -> TransitionDataset:
    """n transitions: (s, a) ~ sa_weights, s' ~ p(·|s, a); one-hot state observations."""
    flat = rng.choice(S * A, size=n, p=(sa_weights / sa_weights.sum()).ravel())
    s, a = flat // A, flat % A
    s2 = (rng.random((n, 1)) > p[s, a].cumsum(axis=1)).sum(axis=1)  # inverse-CDF sampling, vectorised
    return TransitionDataset(
        observations=EYE[s],
        actions=a,
        rewards=np.zeros(n, np.float32),
        next_observations=EYE[s2],
        terminations=np.zeros(n, bool),
        truncations=np.zeros(n, bool),
        action_space=gym.spaces.Discrete(A),
    )


def tabular_data(seed: int) -> tuple[TransitionDataset, TransitionDataset]:
    ps, pt = tabular_dynamics()
    rng = np.random.default_rng(seed)
    # Different (s, a) visitation in the two domains, so q_SA ≠ 1/2 and the SA term of eq. 14 matters.
    source = draw(ps, np.ones((S, A)), 30_000, rng)
    target = draw(pt, (1.0 + np.arange(S))[:, None] * np.array([1.0, 2.0]), 15_000, rng)
    return source, target


def all_triples() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s, a, s2 = (g.ravel() for g in np.meshgrid(np.arange(S), np.arange(A), np.arange(S), indexing="ij"))
    return s, a, s2


@pytest.fixture(scope="module")
def trained() -> tuple[DomainClassifier, dict[str, float]]:
    source, target = tabular_data(seed=0)
    clf = DomainClassifier(S, gym.spaces.Discrete(A), SMALL, seed=0)
    diag = clf.fit(source, target, np.random.default_rng(1))
    return clf, diag


def test_delta_reward_matches_true_log_ratio(trained: tuple[DomainClassifier, dict[str, float]]) -> None:
    clf, _ = trained
    ps, pt = tabular_dynamics()
    s, a, s2 = all_triples()
    dr = clf.delta_reward(EYE[s], a, EYE[s2])
    p_s, p_t = ps[s, a, s2], pt[s, a, s2]
    shared = (p_s >= 0.1) & (p_t >= 0.1)
    assert shared.sum() == 2 * S + S  # action 0: two shared next states; action 1: one
    true = np.log(p_t[shared]) - np.log(p_s[shared])
    assert np.abs(dr[shared] - true).mean() <= 0.3
    source_only = (p_s > 0) & (p_t == 0)
    assert source_only.sum() == S
    assert (dr[source_only] <= -3.0).all()


def test_delta_reward_sign(trained: tuple[DomainClassifier, dict[str, float]]) -> None:
    clf, _ = trained
    # From state 4, action 0: s'=4 has p_target 0.7 > p_source 0.3 -> Δr > 0; s'=5 the reverse -> Δr < 0.
    more_likely_in_target = clf.delta_reward(EYE[[4]], np.array([0]), EYE[[4]])
    less_likely_in_target = clf.delta_reward(EYE[[4]], np.array([0]), EYE[[5]])
    assert more_likely_in_target[0] > 0 > less_likely_in_target[0]
    # Action 1, s'=s+2: 0.6 vs 0.5 -> small positive (true log 1.2 ≈ 0.18) on average over states.
    s = np.arange(S)
    assert clf.delta_reward(EYE[s], np.ones(S, np.int64), EYE[(s + 2) % S]).mean() > 0


def test_prob_target_on_domain_only_transitions(trained: tuple[DomainClassifier, dict[str, float]]) -> None:
    clf, _ = trained
    ps, pt = tabular_dynamics()
    s, a, s2 = all_triples()
    q = clf.prob_target(EYE[s], a, EYE[s2])
    assert q.shape == (S * A * S,) and q.dtype == np.float64
    p_s, p_t = ps[s, a, s2], pt[s, a, s2]
    assert (q[(p_t > 0) & (p_s == 0)] > 0.9).all()
    assert (q[(p_s > 0) & (p_t == 0)] < 0.1).all()


def test_diagnostics(trained: tuple[DomainClassifier, dict[str, float]]) -> None:
    _, diag = trained
    for key in ("loss_sa", "loss_sas", "acc_sa", "acc_sas", "n_train", "n_holdout_source", "n_holdout_target"):
        assert key in diag and np.isfinite(diag[key])
    assert all(isinstance(v, float) for v in diag.values())
    # s' carries most of the domain information: the SAS head beats the SA head, both beat chance.
    assert diag["loss_sas"] < diag["loss_sa"] < np.log(2)
    assert diag["acc_sas"] > diag["acc_sa"] > 0.5
    assert diag["n_train"] + diag["n_holdout_source"] + diag["n_holdout_target"] == 45_000
    assert 0.05 * 30_000 < diag["n_holdout_source"] < 0.15 * 30_000
    assert diag["delta_reward_mean_target"] > 0 > diag["delta_reward_mean_source"]
    assert diag["total_steps"] == 2000.0
    # acc_sa's standard error: positive, and below the binomial bound ½√(¼/n_S + ¼/n_T) of the scored counts.
    n_s, n_t = (min(diag[f"n_holdout_{d}"], ClassifierConfig().max_eval) for d in ("source", "target"))
    assert 0.0 < diag["acc_sa_se"] <= 0.5 * (0.25 / n_s + 0.25 / n_t) ** 0.5


def test_delta_reward_is_eq14_of_logits_and_clipped(trained: tuple[DomainClassifier, dict[str, float]]) -> None:
    clf, _ = trained
    s, a, s2 = all_triples()
    sa, sas = clf.logits(EYE[s], a, EYE[s2])
    dr = clf.delta_reward(EYE[s], a, EYE[s2])
    assert dr.dtype == np.float32 and dr.shape == (S * A * S,)
    lo, hi = clf.config.clip
    np.testing.assert_allclose(dr, np.clip(delta_reward_from_logits(sa, sas), lo, hi), atol=1e-4)
    # The same weights under a tight clip saturate exactly at the bounds.
    tight = DomainClassifier(S, gym.spaces.Discrete(A), dataclasses.replace(SMALL, clip=(-2.0, 1.5)), seed=0)
    tight.load_state_dict(clf.state_dict())
    dr_tight = tight.delta_reward(EYE[s], a, EYE[s2])
    assert dr_tight.min() == -2.0 and dr_tight.max() == 1.5
    # Batching does not change the result (up to BLAS rounding, which depends on the batch size).
    np.testing.assert_allclose(clf.delta_reward(EYE[s], a, EYE[s2], batch_size=7), dr, atol=1e-5)


def test_untrained_classifier_is_neutral() -> None:
    clf = DomainClassifier(S, gym.spaces.Discrete(A), SMALL, seed=3)
    s, a, s2 = all_triples()
    np.testing.assert_array_equal(clf.delta_reward(EYE[s], a, EYE[s2]), np.zeros(S * A * S, np.float32))
    np.testing.assert_array_equal(clf.prob_target(EYE[s], a, EYE[s2]), np.full(S * A * S, 0.5))
    source, target = tabular_data(seed=5)
    diag = clf.fit(source, target, np.random.default_rng(0), steps=0)
    assert diag["loss_sa"] == pytest.approx(np.log(2)) and diag["steps"] == 0.0
    np.testing.assert_array_equal(clf.delta_reward(EYE[s], a, EYE[s2]), np.zeros(S * A * S, np.float32))


# --------------------------------------------------------------------------------------------------------
# Reproducibility, warm start, persistence
# --------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_data() -> tuple[TransitionDataset, TransitionDataset]:
    source, target = tabular_data(seed=7)
    return source.subset(slice(0, 3000)), target.subset(slice(0, 1000))


def quick(seed: int = 0) -> DomainClassifier:
    return DomainClassifier(
        S, gym.spaces.Discrete(A), ClassifierConfig(hidden_sizes=(16,), batch_size=64, update_steps=40), seed
    )


def test_same_seed_same_outputs(small_data: tuple[TransitionDataset, TransitionDataset]) -> None:
    source, target = small_data
    s, a, s2 = all_triples()
    runs = []
    for seed in (0, 0, 1):
        clf = quick(seed)
        diag = clf.fit(source, target, np.random.default_rng(11), steps=100)
        runs.append((clf.delta_reward(EYE[s], a, EYE[s2]), clf.prob_target(EYE[s], a, EYE[s2]), diag))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2]
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_state_dict_round_trip(small_data: tuple[TransitionDataset, TransitionDataset]) -> None:
    source, target = small_data
    s, a, s2 = all_triples()
    clf = quick()
    clf.fit(source, target, np.random.default_rng(0), steps=50)
    buffer = io.BytesIO()
    torch.save(clf.state_dict(), buffer)
    buffer.seek(0)
    restored = quick(seed=99)  # different init, overwritten by the load
    restored.load_state_dict(torch.load(buffer, weights_only=True))
    np.testing.assert_array_equal(restored.delta_reward(EYE[s], a, EYE[s2]), clf.delta_reward(EYE[s], a, EYE[s2]))
    np.testing.assert_array_equal(restored.prob_target(EYE[s], a, EYE[s2]), clf.prob_target(EYE[s], a, EYE[s2]))
    # Optimiser, noise generator and hold-out split come along: continued training is identical too.
    d1 = clf.update(source, target, np.random.default_rng(5), steps=30)
    d2 = restored.update(source, target, np.random.default_rng(5), steps=30)
    assert d1 == d2
    np.testing.assert_array_equal(restored.delta_reward(EYE[s], a, EYE[s2]), clf.delta_reward(EYE[s], a, EYE[s2]))


def test_load_state_dict_rejects_other_layout(small_data: tuple[TransitionDataset, TransitionDataset]) -> None:
    state = quick().state_dict()
    other = DomainClassifier(S, gym.spaces.Discrete(A), ClassifierConfig(hidden_sizes=(32,)), seed=0)
    with pytest.raises(ValueError, match=re.escape("state: hidden_sizes is [16], this classifier has [32]")):
        other.load_state_dict(state)
    with pytest.raises(ValueError, match=re.escape("state: observation_dim is 8, this classifier has 9")):
        DomainClassifier(9, gym.spaces.Discrete(A), ClassifierConfig(hidden_sizes=(16,))).load_state_dict(state)


def test_update_warm_starts_on_grown_target(small_data: tuple[TransitionDataset, TransitionDataset]) -> None:
    source, target = small_data
    clf = quick()
    first = clf.fit(source, target.subset(slice(0, 600)), np.random.default_rng(0), steps=60)
    state = clf.state_dict()
    second = clf.update(source, target, np.random.default_rng(1))
    assert second["steps"] == clf.config.update_steps
    assert second["total_steps"] == 60 + clf.config.update_steps
    assert second["n_train_target"] + second["n_holdout_target"] == 1000
    # Standardisation statistics are frozen at the first call (warm-started weights keep their input scale).
    np.testing.assert_array_equal(clf.state_dict()["obs_mean"], state["obs_mean"])
    # The hold-out split is prefix-stable: transitions held out before stay held out as the data grows.
    old, new = clf._holdout_mask(600, 1), clf._holdout_mask(1000, 1)
    np.testing.assert_array_equal(new[:600], old)
    assert first["n_holdout_target"] == old.sum() and second["n_holdout_target"] == new.sum()


# --------------------------------------------------------------------------------------------------------
# Inputs: encodings and errors
# --------------------------------------------------------------------------------------------------------


def random_dataset(
    n: int,
    obs_shape: tuple[int, ...],
    space: gym.spaces.Discrete | gym.spaces.Box,
    rng: np.random.Generator,
) -> TransitionDataset:
    obs = rng.normal(size=(n, *obs_shape)).astype(np.float32)
    if isinstance(space, gym.spaces.Discrete):
        actions = rng.integers(0, int(space.n), size=n)
    else:
        actions = rng.uniform(-1, 1, size=(n, *tuple(space.shape))).astype(np.float32)
    return TransitionDataset(
        observations=obs,
        actions=actions,
        rewards=np.zeros(n, np.float32),
        next_observations=obs + 0.1,
        terminations=np.zeros(n, bool),
        truncations=np.zeros(n, bool),
    )


def test_multidimensional_observations_and_box_actions() -> None:
    rng = np.random.default_rng(0)
    space = gym.spaces.Box(
        low=np.array([-1.0, -np.inf], np.float32), high=np.array([1.0, np.inf], np.float32), dtype=np.float32
    )
    source = random_dataset(300, (5, 5), space, rng)
    target = random_dataset(100, (5, 5), space, rng)
    clf = DomainClassifier(25, space, ClassifierConfig(hidden_sizes=(8,), batch_size=32), seed=0)
    diag = clf.fit(source, target, rng, steps=5)
    assert np.isfinite(diag["loss_sas"])
    dr = clf.delta_reward(source.observations, source.actions, source.next_observations)
    assert dr.shape == (300,) and dr.dtype == np.float32
    # Finite bounds scale to [-1, 1]; the unbounded dimension passes through raw.
    obs = np.zeros((3, 25), np.float32)
    act = np.array([[-1.0, 7.0], [0.0, -3.0], [1.0, 0.5]])
    features = clf._features(obs, act, obs)
    np.testing.assert_allclose(features[:, 25:27], [[-1.0, 7.0], [0.0, -3.0], [1.0, 0.5]])
    box = gym.spaces.Box(low=0.0, high=4.0, shape=(1,))
    scaled = DomainClassifier(2, box, seed=0)._features(
        np.zeros((3, 2), np.float32), np.array([[0.0], [1.0], [4.0]]), np.zeros((3, 2), np.float32)
    )
    np.testing.assert_allclose(scaled[:, 2], [-1.0, -0.5, 1.0])


def test_discrete_actions_enter_one_hot() -> None:
    clf = DomainClassifier(2, gym.spaces.Discrete(3, start=1), seed=0)
    features = clf._features(np.zeros((2, 2), np.float32), np.array([1, 3]), np.ones((2, 2), np.float32))
    np.testing.assert_array_equal(features, [[0, 0, 1, 0, 0, 1, 1], [0, 0, 0, 0, 1, 1, 1]])


def test_mismatched_observation_shapes() -> None:
    rng = np.random.default_rng(0)
    space = gym.spaces.Discrete(5)
    source = random_dataset(50, (25,), space, rng)
    target = random_dataset(50, (5, 5), space, rng)
    clf = DomainClassifier(25, space, seed=0)
    with pytest.raises(
        ValueError, match=re.escape("source and target observation shapes differ: source (25,) vs target (5, 5)")
    ):
        clf.fit(source, target, rng, steps=1)
    with pytest.raises(
        ValueError,
        match=re.escape("observations: expected 25 values per transition (observation_dim), got shape (4, 24)"),
    ):
        clf.delta_reward(np.zeros((4, 24)), np.zeros(4, np.int64), np.zeros((4, 24)))
    wrong_dim = DomainClassifier(24, space, seed=0)
    with pytest.raises(
        ValueError,
        match=re.escape("source.observations: expected 24 values per transition (observation_dim), got shape (50, 25)"),
    ):
        wrong_dim.fit(source, random_dataset(50, (25,), space, rng), rng, steps=1)


def test_nan_observations() -> None:
    clf = DomainClassifier(3, gym.spaces.Discrete(2), seed=0)
    obs = np.zeros((4, 3), np.float32)
    bad = obs.copy()
    bad[2, 1] = np.nan
    message = "observations: non-finite value (NaN or inf) at index 2; expected finite numbers"
    with pytest.raises(ValueError, match=re.escape(message)):
        clf.delta_reward(bad, np.zeros(4, np.int64), obs)
    with pytest.raises(ValueError, match=re.escape("next_" + message)):
        clf.prob_target(obs, np.zeros(4, np.int64), bad)


def test_empty_target() -> None:
    rng = np.random.default_rng(0)
    space = gym.spaces.Discrete(2)
    source = random_dataset(20, (3,), space, rng)
    empty = source.subset(np.zeros(0, np.int64))
    clf = DomainClassifier(3, space, seed=0)
    with pytest.raises(
        ValueError,
        match=re.escape("target dataset is empty: the domain classifiers need at least one target transition"),
    ):
        clf.fit(source, empty, rng)


def test_bad_actions_and_spaces() -> None:
    clf = DomainClassifier(2, gym.spaces.Discrete(3), seed=0)
    obs = np.zeros((3, 2), np.float32)
    with pytest.raises(
        ValueError, match=re.escape("actions: value 3 at index 1 is outside Discrete(3) (expected 0..2)")
    ):
        clf.delta_reward(obs, np.array([0, 3, 1]), obs)
    with pytest.raises(ValueError, match=re.escape("actions: expected integer actions of shape (3,) for Discrete(3)")):
        clf.delta_reward(obs, np.zeros(3, np.float32), obs)
    with pytest.raises(ValueError, match=re.escape("actions: expected length 3 (as observations), got shape (2,)")):
        clf.delta_reward(obs, np.zeros(2, np.int64), obs)
    with pytest.raises(TypeError, match="supports Discrete and Box spaces, got MultiBinary"):
        DomainClassifier(2, gym.spaces.MultiBinary(3))
    with pytest.raises(ValueError, match=re.escape("observation_dim: expected a positive int, got 0")):
        DomainClassifier(0, gym.spaces.Discrete(3))


def test_balanced_accuracy_se_by_hand() -> None:
    # ½ √(0.9·0.1/100 + 0.8·0.2/400) = ½ √(0.0009 + 0.0004) = ½ √0.0013
    assert balanced_accuracy_se([0.9, 0.8], [100, 400]) == pytest.approx(0.5 * 0.0013**0.5, rel=1e-12)
    assert balanced_accuracy_se([1.0, 0.0], [5, 7]) == 0.0
    with pytest.raises(ValueError, match="expected an accuracy in"):
        balanced_accuracy_se([1.2, 0.5], [10, 10])
    with pytest.raises(ValueError, match="over n >= 1"):
        balanced_accuracy_se([0.5, 0.5], [10, 0])
    with pytest.raises(ValueError, match="two domains"):
        balanced_accuracy_se([0.5], [10])
