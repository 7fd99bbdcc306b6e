"""Eq. 6–8 of the paper as pure functions on flat arrays — the file to hold beside §4.2.

* :func:`empirical_dynamics` — eq. 6, ``p̂(s'|s,a) = N(s,a,s') / Σ_s' N(s,a,s')``;
* :func:`empirical_dynamics_target_first` — eq. 6 from the target counts alone wherever the target data tried
  ``(s, a)`` (``GraphConfig.target_overrides_source``, a departure);
* :func:`intrinsic_reward` — eq. 7, ``r_int = √(Σ_s N(s)) / (1 + N(s))``;
* :func:`bellman_backup` — eq. 8, ``Q(s,a) = Σ_s' p̂ [r̂ + γ · V(s')]`` with no bootstrap through terminal edges;
* :func:`state_values` — the ``max_{a': β(a'|s') > 0} Q(s', a')`` of eq. 8, as printed;
* :func:`state_values_untried` — that max with untried actions valued by a stated prior
  (``GraphConfig.untried_value``, the remedy of docs/method.md "Safe collection");
* :func:`self_loop_backup` — eq. 8 for the pairs that loop back to their own state, solved exactly given the
  state's other actions (``GraphConfig.exact_self_loops``; the same fixed point as eq. 8);
* :func:`pair_evidence` — how many transitions eq. 6's ``p̂(·|s,a)`` rests on, which the greedy choice of
  Algorithm 1 line 17 may require to be large enough (``GraphConfig.min_evidence``, a departure);
* :func:`good_turing_coverage` — the Good–Turing estimate of how much of ``p(·|s,a)``'s mass the outcomes seen
  so far cover, which decides how often the graph acts (``GraphConfig.policy_support_when = "coverage"``, a departure);
* :func:`outcome_concentration`, :func:`dirichlet_coverage` — the same estimate pooled over every pair: the
  concentration of a Dirichlet process fitted to all pairs' outcome counts, and the share of a pair's next outcomes
  it predicts p̂ has already seen (``GraphConfig.policy_support_when = "dirichlet"``, a departure).

Arrays are indexed by dense ids: ``edge_sa`` maps an edge to its state-action pair, ``sa_vertex`` a pair to its
vertex. :class:`shiftrl.graph.TransitionGraph` keeps those arrays and calls these functions.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "bellman_backup",
    "dirichlet_coverage",
    "empirical_dynamics",
    "empirical_dynamics_target_first",
    "good_turing_coverage",
    "intrinsic_reward",
    "outcome_concentration",
    "pair_evidence",
    "self_loop_backup",
    "state_values",
    "state_values_untried",
]


def empirical_dynamics(edge_counts: np.ndarray, edge_sa: np.ndarray, n_sa: int) -> np.ndarray:
    """Eq. 6: ``p̂(s'|s,a) = N(s,a,s') / Σ_s' N(s,a,s')`` for every edge.

    Args:
        edge_counts: ``(E,)`` visit counts ``N(s, a, s')`` (positive).
        edge_sa: ``(E,)`` index in ``[0, n_sa)`` of each edge's state-action pair.
        n_sa: number of state-action pairs.

    Returns:
        ``(E,)`` float64 probabilities; those of one pair sum to 1.
    """
    counts = np.asarray(edge_counts, dtype=np.float64)
    totals = np.bincount(edge_sa, weights=counts, minlength=n_sa)  # (n_sa,) Σ_s' N(s,a,s')
    out: np.ndarray = counts / totals[edge_sa]
    return out


def empirical_dynamics_target_first(
    edge_counts: np.ndarray, edge_target_counts: np.ndarray, edge_sa: np.ndarray, n_sa: int
) -> np.ndarray:
    """Eq. 6 with the target's evidence first: per pair, ``N_T(s,a,s') / N_T(s,a)`` if ``N_T(s,a) > 0``, else eq. 6.

    ``N_T`` counts the target-domain transitions of each edge. A pair the target data never tried keeps eq. 6 as
    printed over all (η-filtered source) counts; a pair it has tried uses only its own outcomes, so an edge seen
    only in the source data (e.g. through a door closed in the target) gets probability 0 there.

    Args:
        edge_counts: ``(E,)`` visit counts ``N(s, a, s')`` (positive), source and target together.
        edge_target_counts: ``(E,)`` target-domain part ``N_T(s, a, s')`` of each count (``0 <= N_T <= N``).
        edge_sa: ``(E,)`` index in ``[0, n_sa)`` of each edge's state-action pair.
        n_sa: number of state-action pairs.

    Returns:
        ``(E,)`` float64 probabilities; those of one pair sum to 1.
    """
    counts = np.asarray(edge_counts, dtype=np.float64)
    target = np.asarray(edge_target_counts, dtype=np.float64)
    totals = np.bincount(edge_sa, weights=counts, minlength=n_sa)  # (n_sa,) N(s, a)
    target_totals = np.bincount(edge_sa, weights=target, minlength=n_sa)  # (n_sa,) N_T(s, a)
    return _target_first_ratio(counts, target, totals[edge_sa], target_totals[edge_sa])


def _target_first_ratio(
    counts: np.ndarray, target_counts: np.ndarray, pair_totals: np.ndarray, pair_target_totals: np.ndarray
) -> np.ndarray:
    """Per edge (all ``(E,)``, pair totals gathered per edge): ``N_T/N_T(s,a)`` where ``N_T(s,a) > 0``, else ``N/N(s,a)``."""
    use_target = pair_target_totals > 0
    # Select numerator and denominator before dividing: no 0/0 for pairs without target counts.
    out: np.ndarray = np.where(use_target, target_counts, counts) / np.where(
        use_target, pair_target_totals, pair_totals
    )
    return out


def pair_evidence(pair_counts: np.ndarray, pair_target_counts: np.ndarray, target_first: bool) -> np.ndarray:
    """The number of transitions eq. 6's ``p̂(·|s,a)`` of each pair is estimated from.

    That is ``N(s,a)`` for eq. 6 as printed; with the target's evidence first
    (:func:`empirical_dynamics_target_first`) it is ``N_T(s,a)`` where the target tried the pair and ``N(s,a)``
    elsewhere — the denominator of the ratio that p̂ actually uses.

    Args:
        pair_counts: ``(P,)`` ``N(s, a)``, source and target together (positive for a recorded pair).
        pair_target_counts: ``(P,)`` target-domain part ``N_T(s, a)`` (``0 <= N_T <= N``).
        target_first: whether p̂ uses the target's counts alone where there are any (``target_overrides_source``).

    Returns:
        ``(P,)`` int64 counts.
    """
    counts = np.asarray(pair_counts, dtype=np.int64)
    if not target_first:
        return counts.copy()
    target = np.asarray(pair_target_counts, dtype=np.int64)
    out: np.ndarray = np.where(target > 0, target, counts)
    return out


def pair_outcomes(edge_probs: np.ndarray, edge_sa: np.ndarray, n_sa: int) -> np.ndarray:
    """How many outcomes ``(φ(s'), terminal)`` eq. 6's ``p̂(·|s,a)`` gives positive probability, per pair.

    A pair with one outcome looks deterministic to the graph; ``GraphConfig.min_evidence_when = "stochastic"``
    applies ``min_evidence`` only once some pair has two or more.

    Args:
        edge_probs: ``(E,)`` ``p̂`` of each edge (:func:`empirical_dynamics` or
            :func:`empirical_dynamics_target_first`).
        edge_sa: ``(E,)`` index in ``[0, n_sa)`` of each edge's pair.
        n_sa: number of pairs.

    Returns:
        ``(n_sa,)`` int64 counts.
    """
    probs = np.asarray(edge_probs, dtype=np.float64)
    out: np.ndarray = np.bincount(np.asarray(edge_sa)[probs > 0], minlength=n_sa).astype(np.int64)
    return out


def good_turing_coverage(pair_counts: np.ndarray, pair_singletons: np.ndarray) -> np.ndarray:
    """Good–Turing coverage of each pair's sample: ``c(s,a) = 1 − n₁(s,a) / N(s,a)``.

    Not a paper equation: Good's (1953) estimate of the *missing mass* — the probability that the next
    transition from ``(s, a)`` lands on an outcome ``(φ(s'), terminal)`` never seen from it — is ``n₁/N``, the
    share of the pair's ``N`` transitions whose outcome was seen exactly once; ``c`` is its complement, the
    estimated probability that the next outcome is one p̂ (eq. 6) already has. ``c = 1`` for a pair with a single
    outcome seen twice or more, ``c = 0`` for a pair seen once (or whose every outcome was seen once: on K-bins of
    a continuous state, a p̂ spread over many cells). ``GraphConfig.policy_support_when = "coverage"`` lets the graph act
    at a known state with probability ``c + (1 − c)·s`` (``s``: the learned policy supports the graph's action).

    Args:
        pair_counts: ``(P,)`` ``N(s, a)`` of each pair, ``>= 1``.
        pair_singletons: ``(P,)`` ``n₁(s, a)``: how many of the pair's outcomes have count exactly 1
            (``0 <= n₁ <= N``).

    Returns:
        ``(P,)`` float64 in ``[0, 1]``.
    """
    n = np.asarray(pair_counts, dtype=np.int64)
    n1 = np.asarray(pair_singletons, dtype=np.int64)
    if n.shape != n1.shape or n.ndim != 1:
        raise ValueError(f"good_turing_coverage: expected two (P,) arrays, got shapes {n.shape} and {n1.shape}")
    bad = np.flatnonzero((n < 1) | (n1 < 0) | (n1 > n))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"good_turing_coverage: pair {i} has N = {int(n[i])} and n1 = {int(n1[i])}; expected 0 <= n1 <= N, N >= 1"
        )
    out: np.ndarray = 1.0 - n1 / n
    return out


def outcome_concentration(pair_counts: np.ndarray, pair_outcomes: np.ndarray) -> float:
    """The maximum-likelihood concentration α̂ of a Dirichlet process over every pair's outcomes.

    Not a paper equation. Model: each pair's outcomes ``(φ(s'), terminal)`` are draws from a Dirichlet process
    with one concentration α shared by all pairs, so the ``(i+1)``-th transition of a pair lands on an outcome
    not seen before with probability ``α/(α + i)``. A pair with ``N`` transitions and ``d`` distinct outcomes has
    likelihood ``α^d Γ(α)/Γ(α + N)`` (Ewens' sampling formula, up to factors free of α), so α̂ solves
    ``Σ d / α = Σ_p [ψ(α + N_p) − ψ(α)]``, whose root is unique. Pairs seen once carry no evidence (both sides
    gain ``1/α``) and are left out. Where no repeated pair shows a second outcome — deterministic dynamics under
    a φ that separates states — α̂ = 0; where no repeated pair shows an outcome twice, α̂ = ∞.

    Why pooled: :func:`good_turing_coverage` can say nothing about a pair seen once (its one outcome is a
    singleton, so ``c = 0``), yet the graph's other pairs say how often a pair's next transition is new: never
    in the gridworld, often on K-bins of a continuous state.

    Args:
        pair_counts: ``(P,)`` ``N(s, a)`` of each pair, ``>= 1``.
        pair_outcomes: ``(P,)`` the number of distinct outcomes of each pair (``1 <= d <= N``).

    Returns:
        α̂ in ``[0, inf]``.
    """
    from scipy.special import digamma  # lazy: only this departure needs it

    n = np.asarray(pair_counts, dtype=np.int64)
    d = np.asarray(pair_outcomes, dtype=np.int64)
    if n.shape != d.shape or n.ndim != 1:
        raise ValueError(f"outcome_concentration: expected two (P,) arrays, got shapes {n.shape} and {d.shape}")
    bad = np.flatnonzero((d < 1) | (d > n))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"outcome_concentration: pair {i} has N = {int(n[i])} and {int(d[i])} outcomes; expected 1 <= outcomes <= N"
        )
    repeated = n >= 2
    n, d = n[repeated].astype(np.float64), d[repeated].astype(np.float64)
    if not (d >= 2).any():
        return 0.0
    if (d == n).all():
        return math.inf
    total = float(d.sum())

    def excess(log_alpha: float) -> float:  # Σd/α − Σ[ψ(α+N) − ψ(α)]: decreasing in α, > 0 below the root
        alpha = math.exp(log_alpha)
        return total / alpha - float(np.sum(digamma(alpha + n) - digamma(alpha)))

    lo, hi = math.log(1e-12), math.log(1e12)
    for _ in range(100):  # bisection in log α: deterministic to the last bit, and the root is bracketed
        mid = 0.5 * (lo + hi)
        if excess(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def dirichlet_coverage(pair_counts: np.ndarray, concentration: float) -> np.ndarray:
    """The Dirichlet process's coverage of each pair's outcomes: ``c(s,a) = N(s,a) / (N(s,a) + α̂)``.

    Not a paper equation. Under :func:`outcome_concentration`'s model, the next transition from a pair with ``N``
    transitions lands on an outcome already seen with probability ``N/(N + α)``, whatever their split. ``c = 1``
    for every pair where ``α̂ = 0`` (the gridworld's graphs: the graph acts as in the paper), ``c = 0`` where
    ``α̂ = ∞``. ``GraphConfig.policy_support_when = "dirichlet"`` lets the graph act at a known state with
    probability ``c + (1 − c)·s``, as ``"coverage"`` does with :func:`good_turing_coverage`.

    Args:
        pair_counts: ``(P,)`` ``N(s, a)`` of each pair, ``>= 1``.
        concentration: α̂ ``>= 0`` (``inf`` allowed).

    Returns:
        ``(P,)`` float64 in ``[0, 1]``.
    """
    n = np.asarray(pair_counts, dtype=np.int64)
    if n.ndim != 1 or (n < 1).any():
        raise ValueError(f"dirichlet_coverage: expected (P,) counts >= 1, got shape {n.shape}")
    if not (concentration >= 0.0):  # also NaN
        raise ValueError(f"dirichlet_coverage: concentration: expected a value >= 0, got {concentration!r}")
    if math.isinf(concentration):
        return np.zeros(len(n))
    out: np.ndarray = n / (n + concentration)
    return out


def intrinsic_reward(visit_counts: np.ndarray, total_visits: float | None = None) -> np.ndarray:
    """Eq. 7's count bonus ``r_int(s) = √(Σ_s N(s)) / (1 + N(s))`` for each state.

    Args:
        visit_counts: ``(V,)`` counts ``N(s)``.
        total_visits: ``Σ_s N(s)`` over the whole graph, for when ``visit_counts`` is a subset; defaults to
            ``visit_counts.sum()``.

    Returns:
        ``(V,)`` float64 bonuses.
    """
    counts = np.asarray(visit_counts, dtype=np.float64)
    total = float(counts.sum()) if total_visits is None else float(total_visits)
    out: np.ndarray = math.sqrt(total) / (1.0 + counts)
    return out


def bellman_backup(
    next_values: np.ndarray,
    edge_sa: np.ndarray,
    edge_dst: np.ndarray,
    edge_prob: np.ndarray,
    edge_reward: np.ndarray,
    edge_terminal: np.ndarray,
    gamma: float,
    n_sa: int,
) -> np.ndarray:
    """Eq. 8: ``Q(s,a) = Σ_s' p̂(s'|s,a) [r̂(s,a,s') + γ · (1 − terminal) · V(s')]``, all pairs at once.

    Args:
        next_values: ``(V,)`` ``V(s') = max_{a' seen at s'} Q(s', a')`` (see :func:`state_values`).
        edge_sa: ``(E,)`` pair index in ``[0, n_sa)`` of each edge.
        edge_dst: ``(E,)`` vertex index of each edge's next state.
        edge_prob: ``(E,)`` ``p̂`` of eq. 6.
        edge_reward: ``(E,)`` ``r̂`` of eq. 7.
        edge_terminal: ``(E,)`` bool; a terminal edge does not bootstrap.
        gamma: discount γ.
        n_sa: number of pairs (a pair with no edge gets 0).

    Returns:
        ``(n_sa,)`` float64 backed-up ``Q``.
    """
    bootstrap = np.where(edge_terminal, 0.0, next_values[edge_dst])  # (E,)
    target = edge_reward + gamma * bootstrap
    out: np.ndarray = np.bincount(edge_sa, weights=edge_prob * target, minlength=n_sa)
    return out


def self_loop_backup(
    base: np.ndarray, p_self: np.ndarray, owner: np.ndarray, other_value: np.ndarray, gamma: float
) -> np.ndarray:
    """Eq. 8 for the pairs of a state that loop back to it, solved exactly given the state's other actions.

    Split eq. 8 at the self-loops: a pair ``l`` with ``p̂(s|s,l) = p_l > 0`` has ``Q_l = c_l + γ p_l V(s)``, where
    ``c_l = Σ_{s' ≠ s} p̂ [r̂ + γ V(s')] + p_l r̂(s,l,s)`` (terminal edges contribute their reward only), and
    ``V(s) = max(M, max_l Q_l)`` with ``M`` the best of the actions at ``s`` that do not loop. The unique solution
    of these equations is

        V*(s) = max(M, max_l c_l / (1 − γ p_l)),   Q_l = c_l + γ p_l V*(s).

    (If ``M`` is the max, no ``Q_l`` exceeds it; if a loop ``k`` is, ``V* = c_k / (1 − γ p_k)``, staying forever.)
    A plain backup with the stored ``V(s)`` instead lowers a stale self-loop value by only a factor ``γ p_l`` per
    update, so a greedy policy repeats a bump into a wall until that decay brings it below ``M`` (docs/method.md,
    "Safe collection"). Both have eq. 8's fixed point.

    Args:
        base: ``(L,)`` ``c_l`` of each looping pair.
        p_self: ``(L,)`` ``p_l`` in ``(0, 1]``: ``p̂`` of its non-terminal edges back to its own state.
        owner: ``(L,)`` index into ``other_value`` of each pair's state.
        other_value: ``(S,)`` ``M`` of each state: the max of ``Q`` over its actions that do not loop (and of the
            untried prior where one applies), ``−inf`` where there is none.
        gamma: discount γ < 1.

    Returns:
        ``(L,)`` float64 ``Q_l``.
    """
    c = np.asarray(base, dtype=np.float64)
    ps = np.asarray(p_self, dtype=np.float64)
    v_star = np.array(other_value, dtype=np.float64)
    np.maximum.at(v_star, owner, c / (1.0 - gamma * ps))  # (S,) V*(s)
    out: np.ndarray = c + gamma * ps * v_star[owner]
    return out


def state_values(q: np.ndarray, sa_vertex: np.ndarray, n_vertices: int, leaf_value: float = 0.0) -> np.ndarray:
    """``V(s) = max_{a: β(a|s) > 0} Q(s, a)``: the max of eq. 8 over the actions recorded at each vertex.

    Args:
        q: ``(n_sa,)`` ``Q`` of each recorded pair.
        sa_vertex: ``(n_sa,)`` vertex index of each pair.
        n_vertices: number of vertices.
        leaf_value: value of a vertex with no recorded action.

    Returns:
        ``(n_vertices,)`` float64 values.
    """
    best = np.full(n_vertices, -np.inf)
    np.maximum.at(best, sa_vertex, q)
    has_action = np.bincount(sa_vertex, minlength=n_vertices) > 0
    out: np.ndarray = np.where(has_action, best, leaf_value)
    return out


def state_values_untried(
    q: np.ndarray,
    sa_vertex: np.ndarray,
    n_vertices: int,
    n_actions: int,
    untried_value: float,
    leaf_value: float = 0.0,
) -> np.ndarray:
    """Eq. 8's max with untried actions as edges to an unknown outcome worth ``untried_value`` (the remedy).

    ``V(s) = max(max_{a recorded at s} Q(s, a), u)`` at a vertex with fewer than ``n_actions`` recorded actions,
    :func:`state_values` elsewhere; a vertex with no recorded action keeps ``leaf_value`` (the learned policy acts
    there, Algorithm 1 line 19).

    Args:
        q: ``(n_sa,)`` ``Q`` of each recorded pair.
        sa_vertex: ``(n_sa,)`` vertex index of each pair (a vertex's pairs have distinct actions).
        n_vertices: number of vertices.
        n_actions: size of the action vocabulary (actions recorded anywhere in the graph).
        untried_value: ``u``, the prior Q of an untried action.
        leaf_value: value of a vertex with no recorded action.

    Returns:
        ``(n_vertices,)`` float64 values.
    """
    values = state_values(q, sa_vertex, n_vertices, leaf_value)
    n_recorded = np.bincount(sa_vertex, minlength=n_vertices)
    has_untried = (n_recorded > 0) & (n_recorded < n_actions)
    out: np.ndarray = np.where(has_untried, np.maximum(values, untried_value), values)
    return out
