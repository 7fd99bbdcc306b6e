"""The bounded uses of the classifiers' evidence (shiftrl.correction_maths): hand-computed cases."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shiftrl.correction_maths import (
    CorrectionConfig,
    clipped_delta_reward,
    contradicted_pairs,
    correct_delta_reward,
    delta_within_reward_scale,
    median_centred_delta,
    pair_parity_repeats,
    pair_support_mask,
    relative_eta,
    source_filter_mask,
    standardized_delta_reward,
    sticky_evidence_choice,
    support_gated_delta,
    target_quantile_mask,
    top_fraction_mask,
)


def key_rows(columns: int, max_rows: int, bound: int) -> st.SearchStrategy[np.ndarray]:
    """Up to ``max_rows`` rows of ``columns`` integer keys in [−bound, bound]: few values, so rows repeat."""
    return arrays(np.int64, st.tuples(st.integers(0, max_rows), st.just(columns)), elements=st.integers(-bound, bound))


# A perfectly separable toy pair: the classifiers are certain, so eq. 14 gives huge log-ratios (−40 … −10 nats)
# against rewards in [0, 1].
TOY_DELTA = np.array([-40.0, -30.0, -20.0, -10.0])
TOY_REWARDS = np.array([0.0, 0.5, 1.0, 0.5])


# --------------------------------------------------------------------------------------------- filters
def test_top_fraction_keeps_the_known_top_set() -> None:
    scores = np.array([0.3, -1.0, 2.0, 0.3, 5.0, -7.0])
    # ξ = 0.5 of 6 → 3 kept: 5.0 (index 4), 2.0 (index 2), and the first of the tied 0.3s (index 0).
    np.testing.assert_array_equal(top_fraction_mask(scores, 0.5), [True, False, True, False, True, False])
    # ξ = 0.3 of 10 = 3 exactly (not 4 from 3.0000000000000004).
    assert top_fraction_mask(np.arange(10.0), 0.3).sum() == 3
    np.testing.assert_array_equal(np.flatnonzero(top_fraction_mask(np.arange(10.0), 0.3)), [7, 8, 9])
    # ceil: ξ = 0.25 of 6 → 2 kept; ξ = 1 keeps all.
    np.testing.assert_array_equal(np.flatnonzero(top_fraction_mask(scores, 0.25)), [2, 4])
    assert top_fraction_mask(scores, 1.0).all()


@given(arrays(np.int64, st.integers(1, 60), elements=st.integers(-50, 50)), st.floats(0.01, 1.0))
@settings(max_examples=60, deadline=None)
def test_top_fraction_is_scale_free_and_keeps_the_largest(scores: np.ndarray, xi: float) -> None:
    scores = scores.astype(np.float64)
    mask = top_fraction_mask(scores, xi)
    assert mask.sum() == np.ceil(xi * len(scores) - 1e-9)
    assert scores[mask].min() >= scores[~mask].max(initial=-np.inf)
    # A strictly increasing transform (what a probability is to its log-odds) changes nothing.
    np.testing.assert_array_equal(top_fraction_mask(np.exp(scores / 10.0), xi), mask)


def test_target_quantile_threshold() -> None:
    target = np.array([1.0, 2.0, 3.0, 4.0, 5.0])  # quantile 0.25 (linear) = 2.0
    source = np.array([0.5, 2.0, 1.9, 9.0])
    np.testing.assert_array_equal(target_quantile_mask(source, target, 0.25), [False, True, False, True])
    np.testing.assert_array_equal(target_quantile_mask(source, target, 1.0), [False, False, False, True])


def test_target_quantile_that_keeps_nothing_is_an_error() -> None:
    with pytest.raises(ValueError, match="keeps no source transition"):
        target_quantile_mask(np.array([-9.0, -8.0]), np.array([1.0, 2.0]), 0.05)


def test_source_filter_mask_dispatch_and_bad_names() -> None:
    s = np.array([1.0, 3.0, 2.0, 0.0])
    np.testing.assert_array_equal(source_filter_mask("none", s, None, xi=0.5, quantile=0.1), [True] * 4)
    np.testing.assert_array_equal(source_filter_mask("top-fraction", s, None, xi=0.5, quantile=0.1), [0, 1, 1, 0])
    with pytest.raises(ValueError, match="unknown filter 'best'"):
        source_filter_mask("best", s, None, xi=0.5, quantile=0.1)
    with pytest.raises(ValueError, match="needs the scores of the target"):
        source_filter_mask("target-quantile", s, None, xi=0.5, quantile=0.1)


@pytest.mark.parametrize("xi", [0.0, -0.1, 1.5, float("nan"), True])
def test_xi_outside_unit_interval_is_rejected(xi: float) -> None:
    with pytest.raises(ValueError, match=r"xi: expected a fraction in \(0, 1\]"):
        top_fraction_mask(np.ones(3), xi)
    with pytest.raises(ValueError, match=r"xi: expected a fraction in \(0, 1\]"):
        CorrectionConfig(xi=xi)


@pytest.mark.parametrize("bad", [np.array([1.0, np.nan]), np.array([np.inf, 0.0])])
def test_non_finite_scores_are_rejected(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"scores: value .* at index \d is not finite"):
        top_fraction_mask(bad, 0.5)


def test_shapes_and_empty_inputs() -> None:
    with pytest.raises(ValueError, match=r"expected a 1-D array .* got shape \(2, 2\)"):
        top_fraction_mask(np.ones((2, 2)), 0.5)
    with pytest.raises(ValueError, match="empty"):
        top_fraction_mask(np.zeros(0), 0.5)


# ------------------------------------------------------------------------------------- reward corrections
@pytest.mark.parametrize("fn", [standardized_delta_reward, clipped_delta_reward])
def test_constant_delta_means_no_change_at_all(fn: object) -> None:
    # No per-transition evidence: the same Δr everywhere (also a huge one) must not change any reward.
    for value in (-4.8, 0.0, 10.0, -1e6):
        out = fn(np.full(5, value), np.array([0.0, 1.0, 0.2, 0.7, 0.3]))  # type: ignore[operator]
        np.testing.assert_array_equal(out, np.zeros(5))
    # Float32 rounding of an otherwise constant classifier output is still constant.
    out = fn(np.full(4, -4.8, np.float32), np.array([0.0, 1.0, 0.0, 1.0]))  # type: ignore[operator]
    np.testing.assert_array_equal(out, np.zeros(4))


def test_standardized_hand_computed() -> None:
    # Δr: mean −25, std √125 = 11.1803…; rewards: std √0.125 = 0.35355…, range w = 1.
    # (Δr − mean)/std·σ_r = [−15, −5, 5, 15]/11.1803·0.35355 = [−0.4743, −0.1581, 0.1581, 0.4743]
    out = standardized_delta_reward(TOY_DELTA, TOY_REWARDS)
    expected = np.array([-15.0, -5.0, 5.0, 15.0]) / np.sqrt(125.0) * np.sqrt(0.125)
    np.testing.assert_allclose(out, expected, rtol=1e-12)
    assert np.abs(out).max() <= 1.0  # within the per-step reward range, although eq. 14 is −40 … −10
    # Outliers are clipped to ± the range: one wild value among many equal ones.
    wild = standardized_delta_reward(np.array([0.0] * 9 + [-100.0]), np.array([0.0, 1.0] * 5))
    assert wild.min() == -1.0 and np.all(wild[:9] > 0)


def test_clipped_hand_computed() -> None:
    # Δr − mean = [−15, −5, 5, 15], clipped to ± w = ±1.
    np.testing.assert_array_equal(clipped_delta_reward(TOY_DELTA, TOY_REWARDS), [-1.0, -1.0, 1.0, 1.0])
    np.testing.assert_allclose(
        clipped_delta_reward(np.array([-0.2, 0.0, 0.2]), np.array([0.0, 1.0, 0.5])), [-0.2, 0.0, 0.2], atol=1e-15
    )


def test_toy_pair_eq14_huge_bounded_in_range() -> None:
    eq14 = correct_delta_reward("eq14", TOY_DELTA, TOY_REWARDS)
    np.testing.assert_array_equal(eq14, TOY_DELTA)  # the printed estimate, untouched
    assert eq14.min() < -10 * (TOY_REWARDS.max() - TOY_REWARDS.min())
    for kind in ("standardized", "clipped"):
        out = correct_delta_reward(kind, TOY_DELTA, TOY_REWARDS)
        assert np.all(np.abs(out) <= 1.0), kind
        assert np.all(np.diff(out) >= 0), kind  # the ordering of the evidence is kept
    np.testing.assert_array_equal(correct_delta_reward("none", TOY_DELTA, TOY_REWARDS), np.zeros(4))
    with pytest.raises(ValueError, match="unknown reward correction 'scaled'"):
        correct_delta_reward("scaled", TOY_DELTA, TOY_REWARDS)


def test_reward_correction_length_mismatch() -> None:
    with pytest.raises(ValueError, match=r"rewards: expected 4 values \(as delta\), got 3"):
        standardized_delta_reward(TOY_DELTA, TOY_REWARDS[:3])


# ---------------------------------------------------------------------------------------------- graph η
def test_relative_eta_keeps_the_top_share_when_the_printed_eta_keeps_none() -> None:
    prob = np.array([1e-9, 3e-6, 2e-7, 5e-8, 1e-5, 4e-9])  # perfectly separable: every q_SAS ≈ 0
    eta = relative_eta(prob, 0.5, 0.5)
    assert eta == 5e-8  # the 3rd smallest: "> η" keeps the 3 largest
    np.testing.assert_array_equal(prob > eta, [False, True, True, False, True, False])
    assert (prob > 0.5).sum() == 0  # the printed η keeps none


def test_relative_eta_never_keeps_less_than_the_printed_eta() -> None:
    prob = np.array([0.9, 0.8, 0.95, 0.7, 0.1])
    assert relative_eta(prob, 0.5, 0.5) == 0.5  # the printed η already keeps 4 of 5 ≥ half
    assert relative_eta(prob, 0.5, 1.0) == 0.0  # ξ_g = 1: everything with q_SAS > 0
    with pytest.raises(ValueError, match="graph_xi"):
        relative_eta(prob, 0.5, 0.0)
    with pytest.raises(ValueError, match="not a probability"):
        relative_eta(np.array([0.2, 1.5]), 0.5, 0.5)
    with pytest.raises(ValueError, match="eta: expected a probability"):
        relative_eta(prob, 1.0, 0.5)


def test_config_rejects_unknown_names() -> None:
    with pytest.raises(ValueError, match="reward: unknown choice 'scaled'"):
        CorrectionConfig(reward="scaled")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="source_filter: unknown choice"):
        CorrectionConfig(source_filter="top")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="graph_eta: unknown choice"):
        CorrectionConfig(graph_eta="quantile")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="target_quantile"):
        CorrectionConfig(target_quantile=1.5)


# ------------------------------------------------------------------------------------------- support gate
def test_pair_support_mask_hand_computed() -> None:
    pairs = np.array([[3, 0], [3, 1], [7, 0], [3, 0], [-5, 2]])
    reference = np.array([[3, 0], [7, 1], [-5, 2], [-5, 2]])
    assert pair_support_mask(pairs, reference).tolist() == [True, False, False, True, True]


def test_pair_support_mask_of_empty_inputs() -> None:
    assert pair_support_mask(np.zeros((2, 2), np.int64), np.zeros((0, 2), np.int64)).tolist() == [False, False]
    assert pair_support_mask(np.zeros((0, 2), np.int64), np.ones((3, 2), np.int64)).shape == (0,)


@pytest.mark.parametrize(
    ("function", "first", "second"),
    [(pair_support_mask, "pairs", "reference"), (pair_parity_repeats, "target_pairs", "source_pairs")],
)
def test_pair_functions_name_a_bad_input(function: Any, first: str, second: str) -> None:
    with pytest.raises(ValueError, match=rf"^{first}: expected shape \(N, 2\).*got \(2, 3\)"):
        function(np.zeros((2, 3), np.int64), np.zeros((1, 2), np.int64))
    with pytest.raises(ValueError, match=rf"^{first}: expected shape \(N, 2\).*got \(3,\)"):
        function(np.zeros(3, np.int64), np.zeros((1, 2), np.int64))
    with pytest.raises(TypeError, match=f"^{second}: expected integer keys, got dtype float64"):
        function(np.zeros((1, 2), np.int64), np.zeros((1, 2)))


@settings(max_examples=50, deadline=None)
@given(
    key_rows(2, 30, 3),
    key_rows(2, 30, 3),
)
def test_pair_support_mask_matches_a_set_lookup(pairs: np.ndarray, reference: np.ndarray) -> None:
    seen = {tuple(row) for row in reference.tolist()}
    assert pair_support_mask(pairs, reference).tolist() == [tuple(row) in seen for row in pairs.tolist()]


def test_pair_parity_repeats_hand_computed() -> None:
    target = np.array([[0, 0], [1, 1], [0, 0], [2, 2]])
    source = np.array([[0, 0]] * 7 + [[1, 1]] + [[3, 3]] * 4)
    # (0, 0): n_S 7, n_T 2 → ⌊3.5 + ½⌋ = 4; (1, 1): 1 / 1 → 1; (2, 2): the source never took it → 1.
    assert pair_parity_repeats(target, source).tolist() == [4, 1, 4, 1]
    # The source has fewer than the target at (0, 0): the union's count, never fewer.
    assert pair_parity_repeats(np.array([[0, 0]] * 3), np.array([[0, 0]])).tolist() == [1, 1, 1]
    # Large keys (φ's hashes are full int64) are coded before they are counted.
    big = np.array([[2**62, -(2**61)], [2**62, -(2**61)]])
    assert pair_parity_repeats(big[:1], np.concatenate([big, big])).tolist() == [4]


def test_contradicted_pairs_hand_computed() -> None:
    source = np.array([[0, 0, 1]] * 3 + [[0, 0, 2], [1, 1, 2], [1, 0, 3]])
    target = np.array([[0, 0, 2], [1, 1, 5], [1, 1, 2], [2, 2, 2], [1, 0, 3], [0, 0, 1]])
    # (0, 0): both successors 2 and 1 are the source's → agrees. (1, 1): 5 is new → both of its rows are marked,
    # the one reaching the source's 2 too. (2, 2): the source never took it. (1, 0): the same successor.
    assert contradicted_pairs(target, source).tolist() == [False, True, True, False, False, False]
    # A successor the source reaches only from another pair still contradicts at this one.
    assert contradicted_pairs(np.array([[1, 0, 1]]), source).tolist() == [True]
    big = np.array([[2**62, -(2**61), 2**62]])
    assert contradicted_pairs(big, big).tolist() == [False]
    assert contradicted_pairs(big, big + np.array([0, 0, 1])).tolist() == [True]


def test_contradicted_pairs_of_empty_and_bad_inputs() -> None:
    assert contradicted_pairs(np.zeros((0, 3), np.int64), np.ones((3, 3), np.int64)).shape == (0,)
    assert contradicted_pairs(np.ones((2, 3), np.int64), np.zeros((0, 3), np.int64)).tolist() == [False, False]
    with pytest.raises(ValueError, match=r"^target_transitions: expected shape \(N, 3\).*got \(2, 2\)"):
        contradicted_pairs(np.zeros((2, 2), np.int64), np.zeros((1, 3), np.int64))
    with pytest.raises(TypeError, match=r"^source_transitions: expected integer keys, got dtype float64"):
        contradicted_pairs(np.zeros((1, 3), np.int64), np.zeros((1, 3)))


@settings(max_examples=50, deadline=None)
@given(
    key_rows(3, 30, 2),
    key_rows(3, 60, 2),
)
def test_contradicted_pairs_matches_a_set_lookup(target: np.ndarray, source: np.ndarray) -> None:
    seen = {tuple(row) for row in source.tolist()}
    source_pairs = {row[:2] for row in seen}
    novel_pairs = {
        tuple(row[:2]) for row in target.tolist() if tuple(row) not in seen and tuple(row[:2]) in source_pairs
    }
    assert contradicted_pairs(target, source).tolist() == [tuple(row[:2]) in novel_pairs for row in target.tolist()]


def test_pair_parity_repeats_of_empty_inputs() -> None:
    assert pair_parity_repeats(np.zeros((0, 2), np.int64), np.ones((3, 2), np.int64)).shape == (0,)
    assert pair_parity_repeats(np.ones((2, 2), np.int64), np.zeros((0, 2), np.int64)).tolist() == [1, 1]


@settings(max_examples=50, deadline=None)
@given(
    key_rows(2, 30, 2),
    key_rows(2, 60, 2),
)
def test_pair_parity_repeats_brings_each_pair_level(target: np.ndarray, source: np.ndarray) -> None:
    repeats = pair_parity_repeats(target, source)
    rows_t, rows_s = [tuple(r) for r in target.tolist()], [tuple(r) for r in source.tolist()]
    for pair in set(rows_t):
        at = [i for i, row in enumerate(rows_t) if row == pair]
        n_t, n_s = len(at), rows_s.count(pair)
        assert len({int(repeats[i]) for i in at}) == 1  # one count per pair
        r = int(repeats[at[0]])
        assert r >= 1
        if n_s > n_t:  # brought level with the source, to within half a target transition per row
            assert abs(r * n_t - n_s) <= n_t / 2
        else:
            assert r == 1


def test_support_gated_delta_hand_computed() -> None:
    delta = np.array([-7.5, -0.25, 0.0, -2.0])
    out = support_gated_delta(delta, np.array([True, False, True, False]))
    assert out.tolist() == [-7.5, 0.0, 0.0, 0.0]
    assert support_gated_delta(delta, np.ones(4, bool)).tolist() == delta.tolist()  # all supported: eq. 14


def test_support_gated_delta_rejects_bad_masks_and_nan() -> None:
    with pytest.raises(ValueError, match=r"supported: expected a bool array of shape \(2,\)"):
        support_gated_delta(np.zeros(2), np.ones(3, bool))
    with pytest.raises(ValueError, match=r"supported: expected a bool array"):
        support_gated_delta(np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match="delta: value nan at index 1 is not finite"):
        support_gated_delta(np.array([0.0, np.nan]), np.ones(2, bool))


# ------------------------------------------------------------------------------- robust choice of the correction
def test_median_centred_delta_by_hand() -> None:
    # median of (−6, −5.5, −5.6, 0, −10) is −5.6: the constant penalty goes, the order stays.
    centred, median = median_centred_delta(np.array([-6.0, -5.5, -5.6, 0.0, -10.0]))
    assert median == -5.6
    np.testing.assert_allclose(centred, [-0.4, 0.1, 0.0, 5.6, -4.4], atol=1e-12)
    assert float(np.median(centred)) == 0.0
    # Mostly plausible transitions (Δr ≈ 0): the median is 0 and nothing changes.
    centred, median = median_centred_delta(np.array([0.0, 0.0, -3.0, 0.0]))
    assert median == 0.0 and centred.tolist() == [0.0, 0.0, -3.0, 0.0]
    with pytest.raises(ValueError, match="not finite"):
        median_centred_delta(np.array([0.0, np.nan]))


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, st.integers(1, 40), elements=st.floats(-10, 10)))
def test_median_centred_delta_has_median_zero(delta: np.ndarray) -> None:
    centred, median = median_centred_delta(delta)
    assert abs(float(np.median(centred))) <= 1e-9 and np.array_equal(np.argsort(centred), np.argsort(delta - median))


def test_sticky_choice_does_not_flip_on_an_accuracy_oscillating_around_the_threshold() -> None:
    # 0.88 / 0.92 around 0.9 with SE 0.01: σ_k² = 0.01² + ½·mean(0.04²) = 0.0001 + 0.0008 -> σ = 0.03 from k = 1;
    # |acc − 0.9| = 0.02 < 2σ = 0.06, so every iteration keeps the first choice (0.88 < 0.9: eq. 14).
    acc = np.array([0.88, 0.92, 0.88, 0.92, 0.88])
    use, sigma = sticky_evidence_choice(acc, np.full(5, 0.01), 0.9)
    assert use.tolist() == [True] * 5
    np.testing.assert_allclose(sigma, [0.01, 0.03, 0.03, 0.03, 0.03])
    use, _ = sticky_evidence_choice(acc[::-1][1:], np.full(4, 0.01), 0.9)  # starts at 0.92: the filter throughout
    assert use.tolist() == [False] * 4


def test_sticky_choice_switches_on_decisive_evidence() -> None:
    # SE 0: k = 1 has σ = 0 and 0.95 >= 0.9 stays; k = 2: σ² = ½·(0 + 0.25²)/2 = 0.015625, σ = 0.125.
    acc, se = np.array([0.95, 0.95, 0.70]), np.zeros(3)
    use, sigma = sticky_evidence_choice(acc, se, 0.9)
    np.testing.assert_allclose(sigma, [0.0, 0.0, 0.125])
    assert use.tolist() == [False, False, False]  # |0.70 − 0.9| = 0.2 < 2σ = 0.25: not decisive
    use, _ = sticky_evidence_choice(acc, se, 0.9, z=1.0)
    assert use.tolist() == [False, False, True]  # 0.2 > 1σ: decisive, eq. 14
    # A point estimate on the threshold itself is "not below": the bounded correction, as ByEvidence.
    assert sticky_evidence_choice(np.array([0.9]), np.array([0.0]), 0.9)[0].tolist() == [False]


def test_sticky_choice_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="standard_errors: expected 2 values >= 0"):
        sticky_evidence_choice(np.array([0.9, 0.8]), np.array([0.1]), 0.9)
    with pytest.raises(ValueError, match="standard_errors: expected 1 values >= 0"):
        sticky_evidence_choice(np.array([0.9]), np.array([-0.1]), 0.9)
    with pytest.raises(ValueError, match="z: expected a finite value > 0"):
        sticky_evidence_choice(np.array([0.9]), np.array([0.0]), 0.9, z=0.0)
    with pytest.raises(ValueError, match="accuracies: value nan"):
        sticky_evidence_choice(np.array([np.nan]), np.array([0.0]), 0.9)


def test_delta_within_reward_scale_hand_computed() -> None:
    # median |Δr| of (3, 4, 0.5, 2) is 2.5; mean |r| of (1, 1, 0, 1) is 0.75: Δr outweighs the reward.
    delta, rewards = np.array([-3.0, -4.0, 0.5, -2.0]), np.array([1.0, 1.0, 0.0, -1.0])
    assert delta_within_reward_scale(delta, rewards) == (False, 2.5, 0.75)
    # The gridworld's shape: most Δr near 0, a few large penalties, rewards -0.1 and one +10.
    within, d, r = delta_within_reward_scale(np.array([0.0, -0.02, 0.01, -6.0]), np.array([-0.1, -0.1, -0.1, 10.0]))
    assert within and d == 0.015 and r == pytest.approx(2.575)
    with pytest.raises(ValueError, match="rewards: expected 4 values"):
        delta_within_reward_scale(delta, rewards[:3])
    with pytest.raises(ValueError, match="delta: value nan at index 1"):
        delta_within_reward_scale(np.array([0.0, np.nan, 1.0, 2.0]), rewards)
