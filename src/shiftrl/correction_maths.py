"""Bounded uses of the domain classifiers' evidence: source-data filters, reward-scale Δr, a relative η.

Eq. 14 as printed (``DomainClassifier.delta_reward``) is unbounded: where a *single state* reveals the domain —
highway's Kinematics shows the other vehicles' speeds — both classifiers separate the domains perfectly and Δr is
several nats per step against rewards in [0, 1] (docs/method.md, "Bounded uses of the classifiers"). On relabelled
source data, ending an episode early then becomes the learner's best response, and the absolute threshold η of
Algorithm 1 line 7 keeps no source transition at all. This module holds the bounded alternatives, each one pure
function:

* :func:`top_fraction_mask` — keep the top ξ of the source transitions by a classifier score and leave the rest
  out of the learner's data (IGDF, Wen et al., ICML 2024, keeps the top ξ = 50 % by its contrastive score).
* :func:`target_quantile_mask` — keep the source transitions that score at least as high as the ``p``-quantile of
  the same score on *target* transitions (a threshold set by the score's distribution on real target data, so
  it is scale-free like ξ).
* :func:`standardized_delta_reward` — Δr centred and rescaled to the source rewards' spread, then clipped to the
  per-step reward range (a reward correction on the reward's scale, in the spirit of DARA's clipped Δr).
* :func:`clipped_delta_reward` — Δr centred and clipped to ± the per-step reward range.
* :func:`pair_support_mask` and :func:`support_gated_delta` — eq. 3's Δr only where the target data can identify
  it: on source transitions whose pair (φ(s), a) the target data also hold, 0 elsewhere (method
  ``ours-supported-dr``; why below).
* :func:`pair_parity_repeats` — how often each target transition enters the learner's data so that the target
  counts as much as the source at every (φ(s), a) pair the target data hold (``TransferConfig.target_ratio =
  "pair"``).
* :func:`contradicted_pairs` — which target transitions sit at a pair (φ(s), a) where the target data show a
  successor φ(s') that the source's transitions there never reach (``TransferConfig.target_ratio =
  "contradicted"`` brings the target level with the source only at those pairs).
* :func:`dynamics_ratio_weights` — H2O's weights of the source Bellman errors: the dynamics ratio
  p_target(s'|s,a)/p_source(s'|s,a) = exp(Δr), clipped (Niu et al., NeurIPS 2022; method ``h2o``).
* :func:`median_centred_delta` — eq. 14's Δr less its median over the source transitions (``Eq14.centre``).
* :func:`delta_within_reward_scale` — whether eq. 14's typical |Δr| stays within the per-step reward's scale
  (``RobustEvidence`` uses eq. 14 only then).
* :func:`sticky_evidence_choice` — eq. 14 or the bounded correction, chosen from q_SA's held-out accuracy only
  where the evidence is decisive given its noise, else kept (``RobustEvidence``).
* :func:`relative_eta` — η for the graph that never keeps *fewer* than the top ξ_g of the source transitions
  by q_SAS: ``min(η, quantile_{1−ξ_g}(q_SAS on source))``.

Why centring: a Δr that is the same for every source transition carries no per-transition evidence about which
transitions are plausible in the target; it only shifts every source reward by a constant, and in an episodic task
with terminations a constant negative shift rewards ending the episode. Both reward corrections therefore map a
constant Δr to no change at all, and keep the *ordering* of Δr (which transition is less plausible) intact.

Why a support gate: eq. 3 is ``log p_target(s'|s,a) − log p_source(s'|s,a)``; at a pair (s, a) the target data
never took, nothing about p_target(·|s,a) has been observed, and eq. 14's classifiers extrapolate. On the large
layout ``comb`` 62% of the source transitions sit at such pairs, with a mean Δr of −2.2 against −0.4 on the
supported ones (seed 0, final classifiers; docs/method.md, "Δr only where the target data identify it") —
though the dynamics there are the same in both domains. The gate reads an unobserved pair as "no evidence of a
shift" (Δr = 0, the source's own reward): the source's knowledge is kept where nothing contradicts it, and the
collection that later visits the pair turns the correction on.

The functions know nothing of datasets or classifiers: :mod:`shiftrl.transfer` feeds them arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = [
    "DELTA_CENTRES",
    "DELTA_SUPPORTS",
    "FILTER_SCORES",
    "GRAPH_ETAS",
    "REWARD_CORRECTIONS",
    "SOURCE_FILTERS",
    "CorrectionConfig",
    "clipped_delta_reward",
    "contradicted_pairs",
    "correct_delta_reward",
    "delta_within_reward_scale",
    "dynamics_ratio_weights",
    "median_centred_delta",
    "pair_parity_repeats",
    "pair_support_mask",
    "relative_eta",
    "source_filter_mask",
    "standardized_delta_reward",
    "sticky_evidence_choice",
    "support_gated_delta",
    "target_quantile_mask",
    "top_fraction_mask",
]

RewardCorrection = Literal["eq14", "standardized", "clipped", "none"]
SourceFilter = Literal["none", "top-fraction", "target-quantile"]
FilterScore = Literal["delta_r", "q_sas"]
GraphEta = Literal["absolute", "relative"]
DeltaSupport = Literal["everywhere", "target-pairs"]

REWARD_CORRECTIONS: tuple[str, ...] = ("eq14", "standardized", "clipped", "none")
SOURCE_FILTERS: tuple[str, ...] = ("none", "top-fraction", "target-quantile")
FILTER_SCORES: tuple[str, ...] = ("delta_r", "q_sas")
GRAPH_ETAS: tuple[str, ...] = ("absolute", "relative")
DELTA_SUPPORTS: tuple[str, ...] = ("everywhere", "target-pairs")
"""Where eq. 14's Δr is added to source rewards: ``everywhere`` (the paper) or ``target-pairs`` (gated)."""
DeltaCentre = Literal["none", "median"]
DELTA_CENTRES: tuple[str, ...] = ("none", "median")
"""What eq. 14's Δr is centred on before it is added: ``none`` (the paper) or its ``median`` over the source."""


# ------------------------------------------------------------------------------------------------ checks
def _scores(name: str, values: np.ndarray, *, allow_empty: bool = False) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array of per-transition values, got shape {arr.shape}")
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    if not allow_empty and arr.size == 0:
        raise ValueError(f"{name}: expected at least one value, got an empty array")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{name}: value {arr[bad[0]]} at index {int(bad[0])} is not finite (NaN or inf)")
    return arr.astype(np.float64, copy=False)


def _fraction(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (0.0 < float(value) <= 1.0):
        raise ValueError(f"{name}: expected a fraction in (0, 1], got {value!r}")
    return float(value)


def _probability(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (0.0 <= float(value) <= 1.0):
        raise ValueError(f"{name}: expected a quantile level in [0, 1], got {value!r}")
    return float(value)


def _check_kept(mask: np.ndarray, what: str) -> np.ndarray:
    if not mask.any():
        raise ValueError(f"{what} keeps no source transition; the learner would get no source data")
    return mask


# ------------------------------------------------------------------------------------------ critic weights
def dynamics_ratio_weights(delta: np.ndarray, low: float, high: float) -> np.ndarray:
    """H2O's dynamics-aware weights ω = clip(exp(Δr), low, high) of the source transitions' Bellman errors.

    Δr of eq. 3/14 is log p_target(s'|s,a) − log p_source(s'|s,a), so exp(Δr) is H2O's dynamics ratio
    (Niu et al., NeurIPS 2022, eq. 5; estimated, as there, by the two domain classifiers). A transition the
    target's dynamics make unlikely then barely trains the critic, instead of being relabelled with a penalty.

    Args:
        delta: (N,) Δr per source transition.
        low, high: the clip, 0 < low <= high (H2O's code: [1e-5, 1]: a source transition never counts more than a
            target one).

    Returns float64 (N,) weights in [low, high]. Computed as exp(clip(Δr, log low, log high)), which never
    overflows.
    """
    d = _scores("delta", delta)
    if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low <= high):
        raise ValueError(f"dynamics_ratio_weights: expected a clip 0 < low <= high, got ({low!r}, {high!r})")
    out: np.ndarray = np.exp(np.clip(d, math.log(low), math.log(high)))
    return out


# ----------------------------------------------------------------------------------------- source filters
def top_fraction_mask(scores: np.ndarray, xi: float) -> np.ndarray:
    """Keep the ``ceil(ξ·N)`` source transitions with the highest score (IGDF-style data filter).

    Args:
        scores: (N,) per-transition plausibility in the target (higher = more plausible), e.g. Δr of eq. 14.
        xi: the kept fraction ξ ∈ (0, 1].

    Returns a bool mask (N,) with exactly ``ceil(ξ·N)`` True entries. Ties at the boundary are broken by index
    (the earlier transition is kept), so the mask is a deterministic function of ``scores``. Scale-free: any
    strictly increasing transform of ``scores`` gives the same mask.
    """
    s = _scores("scores", scores)
    xi = _fraction("xi", xi)
    k = math.ceil(xi * len(s) - 1e-9)  # ξ·N exact up to float rounding (0.3 · 10 = 3.0000000000000004)
    order = np.argsort(-s, kind="stable")  # (N,) highest first; stable: equal scores keep index order
    mask = np.zeros(len(s), dtype=bool)
    mask[order[:k]] = True
    return mask


def target_quantile_mask(scores: np.ndarray, target_scores: np.ndarray, quantile: float) -> np.ndarray:
    """Keep the source transitions scoring at least the ``quantile``-level of the same score on target data.

    ``keep_i = scores_i ≥ Q_p(target_scores)``, with ``Q_p`` numpy's linear-interpolation quantile. With
    ``p = 0.05``: keep a source transition if it looks at least as target-like as all but the 5 % least
    target-like *real* target transitions. Raises if nothing would be kept (a filter that empties the source
    data is an error, not an empty dataset).
    """
    s = _scores("scores", scores)
    t = _scores("target_scores", target_scores)
    threshold = float(np.quantile(t, _probability("quantile", quantile)))
    return _check_kept(s >= threshold, f"target-quantile filter (threshold {threshold:.6g} at quantile {quantile})")


def source_filter_mask(
    kind: str, scores: np.ndarray, target_scores: np.ndarray | None, *, xi: float, quantile: float
) -> np.ndarray:
    """The learner's source-data mask of filter ``kind`` (one of :data:`SOURCE_FILTERS`)."""
    if kind == "none":
        return np.ones(len(_scores("scores", scores, allow_empty=True)), dtype=bool)
    if kind == "top-fraction":
        return top_fraction_mask(scores, xi)
    if kind == "target-quantile":
        if target_scores is None:
            raise ValueError("target-quantile filter: needs the scores of the target transitions")
        return target_quantile_mask(scores, target_scores, quantile)
    raise ValueError(f"source_filter: unknown filter {kind!r} (valid: {', '.join(SOURCE_FILTERS)})")


# ------------------------------------------------------------------------------------ reward corrections
def _reward_range(rewards: np.ndarray) -> tuple[float, float]:
    r = _scores("rewards", rewards)
    return float(r.std()), float(r.max() - r.min())


def standardized_delta_reward(delta: np.ndarray, rewards: np.ndarray) -> np.ndarray:
    """Δr on the reward's scale: ``clip(σ_r · (Δr − mean Δr) / σ_Δr, −w, w)``.

    ``σ_r`` and ``w = max r − min r`` are the standard deviation and the range of the (source) rewards ``rewards``,
    ``σ_Δr`` the standard deviation of ``delta``. A Δr that is the same for every transition (σ_Δr = 0) becomes
    exactly 0; otherwise the result has the rewards' spread and lies in [−w, w], whatever the scale of eq. 14.
    Returns float64 (N,).
    """
    d = _scores("delta", delta)
    sigma_r, width = _reward_range(rewards)
    if len(np.asarray(rewards)) != len(d):
        raise ValueError(f"rewards: expected {len(d)} values (as delta), got {len(np.asarray(rewards))}")
    centred = d - d.mean()
    sigma_d = float(d.std())
    # Below this relative spread Δr is constant up to float32 rounding of the classifier's output.
    if sigma_d <= 1e-12 * max(1.0, float(np.abs(d).max())):
        return np.zeros_like(d)
    out: np.ndarray = np.clip(centred * (sigma_r / sigma_d), -width, width)
    return out


def clipped_delta_reward(delta: np.ndarray, rewards: np.ndarray) -> np.ndarray:
    """Δr centred on its mean and clipped to ± the per-step reward range: ``clip(Δr − mean Δr, −w, w)``.

    ``w = max r − min r`` of ``rewards``. Unlike :func:`standardized_delta_reward` it keeps Δr's own units (nats)
    inside the range, so small differences stay as eq. 14 estimates them. A constant Δr becomes exactly 0.
    """
    d = _scores("delta", delta)
    _, width = _reward_range(rewards)
    if len(np.asarray(rewards)) != len(d):
        raise ValueError(f"rewards: expected {len(d)} values (as delta), got {len(np.asarray(rewards))}")
    centred = d - d.mean()
    if float(np.abs(centred).max()) <= 1e-12 * max(1.0, float(np.abs(d).max())):
        return np.zeros_like(d)
    out: np.ndarray = np.clip(centred, -width, width)
    return out


def correct_delta_reward(kind: str, delta: np.ndarray, rewards: np.ndarray) -> np.ndarray:
    """The reward correction ``kind`` (one of :data:`REWARD_CORRECTIONS`) of the eq. 14 estimate ``delta``.

    ``eq14``: Δr as estimated (the paper); ``standardized`` / ``clipped``: the bounded versions above; ``none``:
    no correction (raw source rewards). Returns float64 (N,).
    """
    if kind == "eq14":
        return _scores("delta", delta, allow_empty=True).copy()
    if kind == "none":
        return np.zeros(len(_scores("delta", delta, allow_empty=True)))
    if kind == "standardized":
        return standardized_delta_reward(delta, rewards)
    if kind == "clipped":
        return clipped_delta_reward(delta, rewards)
    raise ValueError(f"reward: unknown reward correction {kind!r} (valid: {', '.join(REWARD_CORRECTIONS)})")


def median_centred_delta(delta: np.ndarray) -> tuple[np.ndarray, float]:
    """Eq. 14's Δr less its median over the source transitions: ``(Δr − median Δr, median Δr)``; float64 (N,).

    Where almost every source transition is penalised (a q_SA that separates the domains: Δr ≈ −5.6 nats per
    step against a reward of +1 per step), the constant part pays the learner to end the episode; the median
    removes it, and a transition less plausible in the target than the typical one is still penalised. Where
    most source transitions are as plausible in the target as in the source (most Δr ≈ 0), the median is ≈ 0
    and this is eq. 14. The median, not the mean: a tail of very implausible transitions (Δr at the clip, −10)
    does not shift the typical one's correction away from 0.
    """
    d = _scores("delta", delta)
    median = float(np.median(d))
    out: np.ndarray = d - median
    return out, median


def delta_within_reward_scale(delta: np.ndarray, rewards: np.ndarray) -> tuple[bool, float, float]:
    """Whether eq. 14's Δr refines the source rewards rather than replacing them: ``median |Δr| ≤ mean |r|``.

    Not a paper equation. Eq. 14 is added to the per-step reward, so where the typical source transition's
    |Δr| exceeds the typical per-step reward, Δr, not the task, decides what the learner optimises: a Δr of −5.6
    nats against a reward of +1 per step pays the learner to end the episode, and centring Δr removes only its
    constant part, not a spread of several nats against rewards of 1. The median of |Δr| and the mean of |r|
    (not the median: a sparse reward, 0 on most steps, still has a scale) are taken over every source
    transition, so the statistic has little sampling noise.

    Args:
        delta: ``(N,)`` eq. 14's Δr on the source transitions.
        rewards: ``(N,)`` their rewards.

    Returns:
        ``(within, median |Δr|, mean |r|)``.
    """
    d = _scores("delta", delta)
    r = _scores("rewards", rewards)
    if d.shape != r.shape:
        raise ValueError(f"rewards: expected {len(d)} values (as delta), got {len(r)}")
    delta_scale, reward_scale = float(np.median(np.abs(d))), float(np.mean(np.abs(r)))
    return delta_scale <= reward_scale, delta_scale, reward_scale


def sticky_evidence_choice(
    accuracies: np.ndarray, standard_errors: np.ndarray, threshold: float, z: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Per iteration, whether to use eq. 14 (q_SA's accuracy below ``threshold``), deciding only on decisive evidence.

    Not a paper equation. Iteration 0 takes the point estimate, ``a_0 < threshold``. Iteration ``k > 0`` switches
    only if ``|a_k − threshold| > z · σ_k`` and keeps the previous choice otherwise, where
    ``σ_k² = SE_k² + ½ · mean_{j ≤ k} (a_j − a_{j−1})²``: the held-out sample's variance (``SE_k``, from the
    scored counts) plus the von Neumann estimate of the accuracy's variance from one training to the next (half
    the mean squared successive difference, which a steady trend barely inflates). The second term matters: with
    10⁴ held-out pairs SE is ≈ 0.003, but a warm-started q_SA moves by several hundredths between iterations.
    An accuracy alternating ``threshold ± d`` gives ``σ ≥ √2·d``, so ``|a − threshold| = d < z·σ`` and it
    never flips at ``z ≥ 1/√2``.

    Args:
        accuracies: ``(K,)`` q_SA held-out balanced accuracies, one per iteration so far, in order.
        standard_errors: ``(K,)`` their held-out standard errors (``>= 0``).
        threshold: the accuracy at or above which the bounded correction is used.
        z: how many σ the evidence must clear to switch (``> 0``).

    Returns:
        ``(use_eq14, sigma)``: bool ``(K,)`` and float64 ``(K,)``.
    """
    a = _scores("accuracies", accuracies)
    se = _scores("standard_errors", standard_errors)
    if se.shape != a.shape or (se < 0).any():
        raise ValueError(f"standard_errors: expected {len(a)} values >= 0 (as accuracies), got {se.tolist()}")
    if not (math.isfinite(z) and z > 0.0):
        raise ValueError(f"z: expected a finite value > 0, got {z!r}")
    squared_steps = np.concatenate([[0.0], np.cumsum(np.diff(a) ** 2)])  # (K,) Σ_{j≤k} (a_j − a_{j−1})²
    refit = np.where(np.arange(len(a)) > 0, squared_steps / np.maximum(2 * np.arange(len(a)), 1), 0.0)
    sigma: np.ndarray = np.sqrt(se**2 + refit)
    use = np.zeros(len(a), dtype=bool)
    for k in range(len(a)):
        below = bool(a[k] < threshold)
        use[k] = below if k == 0 or abs(a[k] - threshold) > z * sigma[k] else use[k - 1]
    return use, sigma


# ------------------------------------------------------------------------------------------- support gate
_KEY_COLUMNS = {2: "(state key, action key)", 3: "(state key, action key, next-state key)"}


def _key_rows(name: str, rows: np.ndarray, columns: int) -> np.ndarray:
    arr = np.asarray(rows)
    if arr.ndim != 2 or arr.shape[1] != columns:
        raise ValueError(f"{name}: expected shape (N, {columns}) of {_KEY_COLUMNS[columns]} rows, got {arr.shape}")
    if arr.dtype.kind not in "iu":
        raise TypeError(f"{name}: expected integer keys, got dtype {arr.dtype}")
    return arr.astype(np.int64, copy=False)


def _pairs(name: str, pairs: np.ndarray) -> np.ndarray:
    return _key_rows(name, pairs, 2)


def _pair_codes(p: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One int64 code per row of ``p`` and of ``r``, equal exactly where the rows are equal.

    Each column is coded by a 1-D ``np.unique`` over both sets (far faster than a row-wise
    ``np.unique(axis=0)``), and the two codes combine into one int64 per row.
    """
    both = np.concatenate([p, r])  # (N + M, 2)
    state = np.unique(both[:, 0], return_inverse=True)[1].reshape(-1).astype(np.int64)
    action = np.unique(both[:, 1], return_inverse=True)[1].reshape(-1).astype(np.int64)
    codes = state * (int(action.max()) + 1) + action  # < (N + M)², no overflow below 3·10⁹ rows
    return codes[: len(p)], codes[len(p) :]


def pair_support_mask(pairs: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Which rows of ``pairs`` occur among the rows of ``reference``: ``(N, 2), (M, 2) -> (N,)`` bool.

    A row is a pair (φ(s) key, action key) — of a source transition in ``pairs``, of the target data in
    ``reference``. Vectorised: the rows are coded to one int64 each and ``np.isin`` looks them up. An empty
    ``reference`` supports nothing.
    """
    p, r = _pairs("pairs", pairs), _pairs("reference", reference)
    if len(p) == 0 or len(r) == 0:
        return np.zeros(len(p), dtype=bool)
    codes_p, codes_r = _pair_codes(p, r)
    out: np.ndarray = np.isin(codes_p, codes_r)
    return out


def pair_parity_repeats(target_pairs: np.ndarray, source_pairs: np.ndarray) -> np.ndarray:
    """How often each target transition enters the learner's data so that, at every pair the target data hold,
    the target's transitions count as much as the source's: ``(M, 2), (N, 2) -> (M,)`` int64, each ≥ 1.

    With n_T(p) and n_S(p) the target's and the source's transitions at the pair p = (φ(s), a) of a target
    transition, ``r = max(1, ⌊n_S(p) / n_T(p) + ½⌋)``, so that ``r · n_T(p) ≈ n_S(p)``. Where the source never took
    the pair (n_S = 0) or has fewer transitions there than the target, r = 1: the target's data count as often as
    they were seen, as in the plain union. (``TransferConfig.target_ratio = "pair"``; why in docs/method.md,
    "The target share of the batch".)
    """
    t, s = _pairs("target_pairs", target_pairs), _pairs("source_pairs", source_pairs)
    if len(t) == 0:
        return np.zeros(0, dtype=np.int64)
    if len(s) == 0:
        return np.ones(len(t), dtype=np.int64)
    codes_t, codes_s = _pair_codes(t, s)
    # Codes reach (N + M)²: number the distinct pairs 0 … P−1 before counting them.
    index = np.unique(np.concatenate([codes_t, codes_s]), return_inverse=True)[1].reshape(-1)
    at_t, at_s = index[: len(t)], index[len(t) :]
    n_pairs = int(index.max()) + 1
    n_target = np.bincount(at_t, minlength=n_pairs)[at_t]  # n_T(p) of each target row, ≥ 1
    n_source = np.bincount(at_s, minlength=n_pairs)[at_t]  # n_S(p) of each target row
    out: np.ndarray = np.maximum(1, np.floor(n_source / n_target + 0.5)).astype(np.int64)
    return out


def contradicted_pairs(target_transitions: np.ndarray, source_transitions: np.ndarray) -> np.ndarray:
    """Which target transitions sit at a pair where the target contradicts the source: ``(M, 3), (N, 3) -> (M,)``
    bool, rows (φ(s), a, φ(s')) keys.

    A pair p = (φ(s), a) is contradicted if the source took it and some target transition at p reaches a successor
    key φ(s') that no source transition at p reaches. Every target transition at such a pair is marked, the ones
    that agree with the source too: at p the target's whole empirical p(·|p) is the evidence. Where the source never
    took p, or every target successor at p is one the source also shows, nothing is marked — there the two domains
    do not disagree under φ, whatever the counts. (``TransferConfig.target_ratio = "contradicted"``; why in
    docs/method.md, "Parity only where the target contradicts the source".)
    """
    t = _key_rows("target_transitions", target_transitions, 3)
    s = _key_rows("source_transitions", source_transitions, 3)
    if len(t) == 0 or len(s) == 0:
        return np.zeros(len(t), dtype=bool)
    codes_t, codes_s = _pair_codes(t[:, :2], s[:, :2])
    # Renumber pairs and successors 0 … P−1 and 0 … Q−1, so that pair · Q + successor stays below (N + M)².
    pair = np.unique(np.concatenate([codes_t, codes_s]), return_inverse=True)[1].reshape(-1).astype(np.int64)
    succ = np.unique(np.concatenate([t[:, 2], s[:, 2]]), return_inverse=True)[1].reshape(-1).astype(np.int64)
    full = pair * (int(succ.max()) + 1) + succ
    pair_t, pair_s = pair[: len(t)], pair[len(t) :]
    novel = ~np.isin(full[: len(t)], full[len(t) :]) & np.isin(pair_t, pair_s)
    n_pairs = int(pair.max()) + 1
    out: np.ndarray = np.bincount(pair_t, weights=novel, minlength=n_pairs)[pair_t] > 0
    return out


def support_gated_delta(delta: np.ndarray, supported: np.ndarray) -> np.ndarray:
    """Eq. 3's Δr where the target data identify it: ``Δr̃ = 1[(φ(s), a) ∈ D_target] · Δr``; float64 (N,).

    ``supported`` is :func:`pair_support_mask` of the source transitions against the target data. Where the
    target never took (s, a), p_target(·|s,a) is unobserved and eq. 14 extrapolates; there the source reward stays
    as it is (see the module docstring). With every pair supported this is eq. 14 exactly.
    """
    d = _scores("delta", delta, allow_empty=True)
    mask = np.asarray(supported)
    if mask.dtype != np.bool_ or mask.shape != d.shape:
        raise ValueError(
            f"supported: expected a bool array of shape {d.shape} (as delta), got {mask.dtype} {mask.shape}"
        )
    out: np.ndarray = np.where(mask, d, 0.0)
    return out


# -------------------------------------------------------------------------------------------- graph η
def relative_eta(prob_source: np.ndarray, eta: float, xi: float) -> float:
    """η for Algorithm 1 line 7 that keeps at least the top ξ_g of the source transitions by q_SAS.

    ``η_rel = min(η, Q_{1−ξ_g}(q_SAS on source))`` (numpy's "lower" quantile, so it is one of the scores): a
    transition enters the graph if ``q_SAS > η_rel``. Where the printed filter already keeps a ξ_g share or more,
    nothing changes; where a shift the state reveals pushes every q_SAS on source data towards 0 — the printed
    η = 0.5 then keeps none — the graph still receives the source transitions the classifier finds most
    target-like. Because the comparison is strict, transitions tied at the threshold are left out.
    """
    p = _scores("prob_source", prob_source)
    if (p < 0).any() or (p > 1).any():
        i = int(np.flatnonzero((p < 0) | (p > 1))[0])
        raise ValueError(f"prob_source: value {p[i]} at index {i} is not a probability")
    if not (isinstance(eta, int | float) and 0.0 <= float(eta) < 1.0):
        raise ValueError(f"eta: expected a probability in [0, 1), got {eta!r}")
    xi = _fraction("graph_xi", xi)
    # The graph keeps q_SAS > η (strict), so the level is the score just below the top ξ_g: the (1 − ξ_g)
    # "lower" quantile. ξ_g = 1 asks for every transition: level 0 (q_SAS exactly 0 is still left out).
    level = float(np.quantile(p, 1.0 - xi, method="lower")) if xi < 1.0 else 0.0
    return min(float(eta), level)


# -------------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class CorrectionConfig:
    """How the bounded methods (``ours-filtered``, ``darc-filtered`` and their ablations) use the classifiers.

    ``darc``, ``ours`` and the paper's ablations ignore this config: they always use eq. 14 as printed and the
    absolute η. The same defaults serve the gridworld and the highway experiment.
    """

    reward: RewardCorrection = "none"
    """Correction added to the kept source rewards: ``none`` (raw source rewards: the filter alone uses the
    classifiers' evidence), ``eq14`` (as printed), ``standardized`` (Δr centred on the kept transitions, scaled to
    their rewards' std and clipped to their range) or ``clipped`` (Δr centred, clipped to ± the reward range).
    Why ``none``: on the gridworld a centred correction of the kept — all plausible — transitions is classifier
    noise, and any positive part of it is a per-step bonus against the −0.1 step penalty: ours-filtered with
    ``standardized`` scored −50 in each of the 4 seeds run on the gridworld paper layout (docs/method.md, "Bounded
    uses of the classifiers")."""
    source_filter: SourceFilter = "top-fraction"
    """Which source transitions the learner sees: ``none`` (all), ``top-fraction`` (the top ``xi`` by
    ``filter_score``; IGDF) or ``target-quantile`` (those scoring ≥ the ``target_quantile`` of the score on the
    target data)."""
    xi: float = 0.5
    """ξ ∈ (0, 1]: share of the source transitions kept by the ``top-fraction`` filter (IGDF's default 0.5)."""
    target_quantile: float = 0.05
    """Quantile level p ∈ [0, 1] of the target data's scores used as threshold by the ``target-quantile`` filter."""
    filter_score: FilterScore = "delta_r"
    """Score that ranks the source transitions for the learner's filter: ``delta_r`` (eq. 14 — how plausible s'
    is after (s, a) in the target, the dynamics evidence) or ``q_sas`` (q_SAS(target|s,a,s'), which also counts
    how target-like the state is)."""
    graph_eta: GraphEta = "relative"
    """η of Algorithm 1 line 7: ``absolute`` (``graph.eta`` as printed) or ``relative``
    (``min(graph.eta, quantile_{1−graph_xi} of q_SAS on the source data)``, see :func:`relative_eta`)."""
    graph_xi: float = 0.5
    """ξ_g ∈ (0, 1]: the relative η keeps at least this share of the source transitions in the graph."""

    def __post_init__(self) -> None:
        choices = (
            ("reward", REWARD_CORRECTIONS),
            ("source_filter", SOURCE_FILTERS),
            ("filter_score", FILTER_SCORES),
            ("graph_eta", GRAPH_ETAS),
        )
        for name, valid in choices:
            if getattr(self, name) not in valid:
                raise ValueError(f"{name}: unknown choice {getattr(self, name)!r} (valid: {', '.join(valid)})")
        _fraction("xi", self.xi)
        _fraction("graph_xi", self.graph_xi)
        _probability("target_quantile", self.target_quantile)
