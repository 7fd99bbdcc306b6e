"""Transition graph over embedded states and its value iteration (paper §4.2, eq. 5–8, Algorithm 1 l. 5–11).

The graph ``G = (V, E)`` of eq. 5 has one vertex per state key ``φ(s)`` and one edge per distinct
``(φ(s), a, φ(s'), terminal)``. Each edge keeps its visit count ``N(s, a, s')``, the part ``N_T(s, a, s')`` of it
that came from the target domain, and the summed environment reward; each vertex keeps ``N(s)`` and the greedy
value ``V(s) = max_{a seen at s} Q(s, a)``; each state-action pair ``(s, a)`` that the data took keeps ``Q(s, a)``.
Actions never taken at ``s`` have no entry at all, which is the ``a': β_source(a'|s') > 0`` constraint of eq. 8 —
they are never chosen and never bootstrapped from.

Pure functions, one per equation:

* :func:`empirical_dynamics` — eq. 6, ``p̂(s'|s,a) = N(s,a,s') / Σ_s' N(s,a,s')``;
* :func:`empirical_dynamics_target_first` — eq. 6 from the target counts alone wherever the target data tried
  ``(s, a)`` (``GraphConfig.target_overrides_source``);
* :func:`intrinsic_reward` — eq. 7, ``r_int = √(Σ_s N(s)) / (1 + N(s))``;
* :func:`bellman_backup` — eq. 8, ``Q(s,a) = Σ_s' p̂ [r̂ + γ · V(s')]`` with no bootstrap through terminal edges;
* :func:`state_values` — the ``max_{a': β(a'|s') > 0} Q(s', a')`` of eq. 8.

:class:`TransitionGraph` stores everything in growable numpy columns (amortised O(1) ``add``, vectorised
``add_many``) and offers three ways to run eq. 8: :meth:`~TransitionGraph.solve` (full synchronous sweeps as one
sparse mat-vec each), :meth:`~TransitionGraph.update_sampled` (the experience-replay-style batch of Alg. 1 l. 23)
and :meth:`~TransitionGraph.update_episode` (one reverse sweep along a finished episode, as EBU does).

The embeddings ``φ`` (:class:`IdentityEmbedding`, :class:`KBinsEmbedding`, :class:`CallableEmbedding`) map
observation batches to int64 keys; :class:`ActionEmbedding` K-bins continuous actions the same way ("merge
similar actions and states") and maps a chosen key back to a real action (the mean data action of that bin).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np

from shiftrl._io import atomic_save_npz

if TYPE_CHECKING:
    from shiftrl.data import TransitionDataset

__all__ = [
    "ActionEmbedding",
    "CallableEmbedding",
    "Embedding",
    "GraphBuildInfo",
    "GraphConfig",
    "IdentityEmbedding",
    "KBinsEmbedding",
    "SupportsProbTarget",
    "TransitionGraph",
    "bellman_backup",
    "embedding_from_state_dict",
    "empirical_dynamics",
    "empirical_dynamics_target_first",
    "intrinsic_reward",
    "make_action_embedding",
    "make_embedding",
    "state_values",
    "state_values_untried",
]

BinsStrategy = Literal["uniform", "quantile", "kmeans"]

# Packed 64-bit codes identify pairs and edges: (sa_id << 32) | (dst << 1) | terminal, (vertex << 32) | action_id.
_MAX_ID = 2**31 - 1
_LOW32 = np.int64(0xFFFFFFFF)
# Batches up to this size are looked up / linked one by one; larger ones rebuild the sorted snapshots.
_SMALL = 64
# A parent whose post-snapshot child chain grows beyond this triggers a snapshot rebuild (bounds chain walks).
_MAX_CHAIN = 16


# ============================================================================================ configuration
@dataclass(frozen=True)
class GraphConfig:
    """Hyper-parameters of the transition graph and its value iteration (paper §4.2)."""

    eta: float = 0.5
    """Threshold η on q_SAS(target|s,a,s'): a source transition enters the graph only if it is strictly above η
    (Algorithm 1, line 7)."""

    alpha: float = 0.01
    """Weight α of the count-based intrinsic reward in r̂ = r_env + α·r_int (eq. 7). The paper gives no value;
    r_int is √(#transitions)/(1+N(s')), i.e. ~150 for a once-visited state among 100k, so α must be small."""

    gamma: float = 0.99
    """Discount γ of the graph's value iteration (eq. 8); strictly below 1 so cycles converge."""

    target_overrides_source: bool = True
    """Eq. 6 per (s, a): if the target data holds any transition of (φ(s), a), p̂ uses only the target counts
    N_T(s,a,s')/N_T(s,a); otherwise all counts (eq. 6 as printed). False: eq. 6 as printed everywhere. Why: the η
    filter admits source transitions the classifier wrongly believes; where the target has tried (s, a), its own
    outcome is the evidence."""

    self_loop_bonus: bool = False
    """Pay eq. 7's count bonus also on edges with φ(s') = φ(s) (True: eq. 7 as printed). False (the default): a
    transition that stays where it is — a collision that changes nothing — earns no novelty. Why: value iteration
    turns the bonus of a rarely visited state s into ≈ α·r_int(s)/(1 − γ) for an action that loops at s
    (bumping into a wall), so the greedy graph policy repeats the bump until the count catches up (gridworld paper
    preset, ours: 54.2 → 32.4 collisions, same score; highway quick: within seed noise — docs/results*.md)."""

    leaf_value: float = 0.0
    """V(s') bootstrapped from a non-terminal edge into a vertex with no recorded action (a state the data reached
    but never left): 0 is the paper's Q initialisation; a positive value makes the frontier optimistic."""

    untried_value: float | None = 0.0
    """Q of an action that the graph knows (recorded at some vertex) but that was never taken at this vertex: an
    edge to an unknown outcome, with this stated prior as its value, entering eq. 8's max and the greedy choice
    (ties go to recorded actions). None: eq. 8 as printed (max over recorded actions only; an untried action is
    never chosen). Why: when the only recorded action at a state bumps into a wall, eq. 8 as printed repeats it
    until the episode ends (maze seed 1: 3,045 collisions at one cell); with a prior, the graph tries another
    action once every recorded one is worth less, and each untried (s, a) can be tried at most once before it is
    recorded. The default 0 is the paper's initial Q and the leaf_value default: an unknown outcome is valued
    like a state the data never left."""

    sampled_batch_size: int = 64
    """(s, a) pairs drawn uniformly (with replacement) for the per-step sampled update (Algorithm 1, line 23)."""

    solve_tol: float = 1e-6
    """Full value iteration stops once a sweep changes no Q(s, a) by more than this (sup norm); with 0 it stops
    only at an exact fixed point or after solve_max_sweeps."""

    solve_max_sweeps: int = 10_000
    """Upper bound on synchronous full sweeps per solve() (Algorithm 1, line 11)."""

    tie_tolerance: float = 1e-9
    """Q values within this of the best at a state count as tied; ties are broken uniformly by the seeded rng."""

    embedding: Literal["kbins", "identity"] = "kbins"
    """State embedding φ built by make_embedding: K-bins discretisation (continuous observations) or identity
    keys (integer-valued / one-hot observations)."""

    n_bins: int = 10
    """K of the K-bins state embedding: bins per observation feature."""

    bins_strategy: BinsStrategy = "quantile"
    """scikit-learn KBinsDiscretizer strategy of the state embedding."""

    bins_features: tuple[int, ...] | None = None
    """Indices of the flattened observation features the state embedding bins; None bins every feature."""

    action_n_bins: int = 5
    """Bins per action dimension of the continuous-action embedding (Box action spaces only)."""

    action_bins_strategy: BinsStrategy = "uniform"
    """KBinsDiscretizer strategy of the continuous-action embedding."""

    random_state: int = 0
    """Seed of the K-bins fits (quantile subsampling, k-means initialisation)."""

    def __post_init__(self) -> None:
        checks: list[tuple[str, bool, str]] = [
            ("eta", 0.0 <= self.eta < 1.0, "a probability in [0, 1)"),
            ("alpha", math.isfinite(self.alpha) and self.alpha >= 0.0, "a finite value >= 0"),
            ("gamma", 0.0 <= self.gamma < 1.0, "a discount in [0, 1)"),
            ("target_overrides_source", isinstance(self.target_overrides_source, bool), "a bool"),
            ("self_loop_bonus", isinstance(self.self_loop_bonus, bool), "a bool"),
            ("leaf_value", math.isfinite(self.leaf_value), "a finite value"),
            (
                "untried_value",
                self.untried_value is None
                or (not isinstance(self.untried_value, bool) and math.isfinite(self.untried_value)),
                "None or a finite value",
            ),
            ("sampled_batch_size", self.sampled_batch_size >= 1, "an integer >= 1"),
            ("solve_tol", math.isfinite(self.solve_tol) and self.solve_tol >= 0.0, "a finite value >= 0"),
            ("solve_max_sweeps", self.solve_max_sweeps >= 1, "an integer >= 1"),
            ("tie_tolerance", math.isfinite(self.tie_tolerance) and self.tie_tolerance >= 0.0, "a value >= 0"),
            ("embedding", self.embedding in ("kbins", "identity"), "'kbins' or 'identity'"),
            ("n_bins", self.n_bins >= 2, "an integer >= 2"),
            ("bins_strategy", self.bins_strategy in ("uniform", "quantile", "kmeans"), "a KBins strategy"),
            ("action_n_bins", self.action_n_bins >= 2, "an integer >= 2"),
            ("action_bins_strategy", self.action_bins_strategy in ("uniform", "quantile", "kmeans"), "a strategy"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ValueError(f"GraphConfig.{name}: expected {expected}, got {getattr(self, name)!r}")
        if self.bins_features is not None:
            if len(self.bins_features) == 0 or any(i < 0 for i in self.bins_features):
                raise ValueError(
                    f"GraphConfig.bins_features: expected None or non-empty non-negative indices, "
                    f"got {self.bins_features!r}"
                )
            if len(set(self.bins_features)) != len(self.bins_features):
                raise ValueError(f"GraphConfig.bins_features: indices repeat in {self.bins_features!r}")


# ============================================================================================ pure equations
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


# ============================================================================================ embeddings
def _mix64(columns: np.ndarray) -> np.ndarray:
    """Stable 64-bit mix of the rows of an int64 ``(N, D)`` array (splitmix64 rounds, never Python's ``hash``).

    Used when exact ``ravel_multi_index`` keys would overflow int64. Distinct rows collide with probability
    ~n²/2⁶⁵ (1e-10 for 50k states).
    """
    h = np.full(len(columns), 0x243F6A8885A308D3, dtype=np.uint64)
    for j in range(columns.shape[1]):  # loop over features only; each round is vectorised over rows
        h ^= columns[:, j].astype(np.int64).view(np.uint64)
        h += np.uint64(0x9E3779B97F4A7C15)
        h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    out: np.ndarray = h.view(np.int64)
    return out


def _flat_features(name: str, observations: np.ndarray) -> np.ndarray:
    """Observations ``(N, *shape)`` → finite float64 ``(N, D)``, or one precise error."""
    x = np.asarray(observations)
    if x.ndim < 1:
        raise ValueError(f"{name}: expected a batch of shape (N, ...), got a scalar")
    if x.dtype.kind not in "fiub":
        raise TypeError(f"{name}: expected a numeric array, got dtype {x.dtype}")
    flat = x.reshape(len(x), -1).astype(np.float64)  # (N, D)
    bad = np.flatnonzero(~np.isfinite(flat).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}: non-finite value in row {i} ({flat[i].tolist()}); expected finite numbers")
    return flat


def _check_n_features(name: str, expected: int | None, got: int) -> None:
    if expected is not None and expected != got:
        raise ValueError(f"{name}: expected {expected} features per row (as fitted), got {got}")


def _scalar(state: Mapping[str, np.ndarray], key: str) -> Any:
    if key not in state:
        raise KeyError(f"state dict: missing entry {key!r}")
    return np.asarray(state[key]).item()


def _expect_type(state: Mapping[str, np.ndarray], expected: str) -> None:
    got = _scalar(state, "type")
    if got != expected:
        raise ValueError(f"state dict: expected an embedding of type {expected!r}, got {got!r}")


@runtime_checkable
class Embedding(Protocol):
    """φ: maps a batch of observations ``(N, *obs_shape)`` to int64 keys ``(N,)`` (graph vertices)."""

    def fit(self, observations: np.ndarray) -> Embedding: ...

    def keys(self, observations: np.ndarray) -> np.ndarray: ...

    def state_dict(self) -> dict[str, np.ndarray]: ...

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None: ...


class IdentityEmbedding:
    """Exact keys for integer-valued observations (cell indices, coordinates, one-hot vectors).

    One feature: the key is the value itself. Several: a stable 64-bit mix of the integer row (:func:`_mix64`).
    Non-integral values are an error — K-bins them instead.
    """

    def __init__(self) -> None:
        self.n_features: int | None = None

    def fit(self, observations: np.ndarray) -> IdentityEmbedding:
        """Record the feature count (checked by later :meth:`keys` calls); there is nothing else to learn."""
        self.n_features = _flat_features("observations", observations).shape[1]
        return self

    def keys(self, observations: np.ndarray) -> np.ndarray:
        x = _flat_features("observations", observations)
        _check_n_features("observations", self.n_features, x.shape[1])
        bad = np.flatnonzero(((x != np.round(x)) | (np.abs(x) >= 2.0**53)).any(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"observations: row {i} ({x[i].tolist()}) is not integer-valued; IdentityEmbedding needs "
                "integer features (use KBinsEmbedding for continuous ones)"
            )
        ints = x.astype(np.int64)  # (N, D)
        out: np.ndarray = ints[:, 0].copy() if ints.shape[1] == 1 else _mix64(ints)
        return out

    def state_dict(self) -> dict[str, np.ndarray]:
        return {
            "type": np.array("identity"),
            "n_features": np.array(-1 if self.n_features is None else self.n_features),
        }

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _expect_type(state, "identity")
        n = int(_scalar(state, "n_features"))
        self.n_features = None if n < 0 else n


class KBinsEmbedding:
    """K-bins discretisation (scikit-learn ``KBinsDiscretizer``, ordinal) of chosen features, then one key per cell.

    Bin edges come from ``KBinsDiscretizer.fit``; :meth:`keys` applies them itself (``searchsorted`` on the
    inner edges, exactly as scikit-learn's ``transform``), so a loaded state gives bit-identical keys. The key is
    ``np.ravel_multi_index`` of the bin indices over the fitted ``n_bins_`` — exact — unless that product
    overflows int64, when a stable 64-bit mix replaces it.
    """

    def __init__(
        self,
        n_bins: int = 10,
        strategy: BinsStrategy = "quantile",
        features: Sequence[int] | None = None,
        random_state: int = 0,
    ) -> None:
        if n_bins < 2:
            raise ValueError(f"KBinsEmbedding.n_bins: expected an integer >= 2, got {n_bins}")
        if strategy not in ("uniform", "quantile", "kmeans"):
            raise ValueError(f"KBinsEmbedding.strategy: expected 'uniform', 'quantile' or 'kmeans', got {strategy!r}")
        self.n_bins = int(n_bins)
        self.strategy: BinsStrategy = strategy
        self.features: tuple[int, ...] | None = None if features is None else tuple(int(i) for i in features)
        if self.features is not None and (not self.features or min(self.features) < 0):
            raise ValueError(f"KBinsEmbedding.features: expected non-empty non-negative indices, got {features!r}")
        self.random_state = int(random_state)
        self.n_features_in: int | None = None
        self.bin_edges: list[np.ndarray] = []
        self.n_bins_: np.ndarray = np.zeros(0, dtype=np.int64)

    @property
    def is_fitted(self) -> bool:
        return self.n_features_in is not None

    def _select(self, x: np.ndarray) -> np.ndarray:
        if self.features is None:
            return x
        if max(self.features) >= x.shape[1]:
            raise ValueError(
                f"KBinsEmbedding.features: index {max(self.features)} out of range for {x.shape[1]} features"
            )
        return x[:, list(self.features)]

    def fit(self, observations: np.ndarray) -> KBinsEmbedding:
        from sklearn.preprocessing import KBinsDiscretizer  # lazy: sklearn import is slow

        x = _flat_features("observations", observations)
        if len(x) == 0:
            raise ValueError("KBinsEmbedding.fit: got 0 observations; expected at least one")
        sel = self._select(x)
        disc = KBinsDiscretizer(
            n_bins=self.n_bins, encode="ordinal", strategy=self.strategy, random_state=self.random_state
        )
        with warnings.catch_warnings():
            # Constant features and collapsed bins are expected (e.g. a lane index): sklearn then drops bins,
            # which the fitted n_bins_ already reflects, so its warnings carry no information for us.
            warnings.simplefilter("ignore")
            disc.fit(sel)
        self.bin_edges = [np.asarray(e, dtype=np.float64) for e in disc.bin_edges_]
        self.n_bins_ = np.asarray(disc.n_bins_, dtype=np.int64)
        self.n_features_in = x.shape[1]
        return self

    def bins(self, observations: np.ndarray) -> np.ndarray:
        """Ordinal bin index of every selected feature, int64 ``(N, d)``."""
        if self.n_features_in is None:
            raise RuntimeError("KBinsEmbedding: call fit(observations) before keys()/bins()")
        x = _flat_features("observations", observations)
        _check_n_features("observations", self.n_features_in, x.shape[1])
        sel = self._select(x)
        out = np.empty(sel.shape, dtype=np.int64)
        for j, edges in enumerate(self.bin_edges):  # per feature; vectorised over rows
            out[:, j] = np.searchsorted(edges[1:-1], sel[:, j], side="right")
        return out

    def keys(self, observations: np.ndarray) -> np.ndarray:
        b = self.bins(observations)
        if math.prod(int(k) for k in self.n_bins_) < 2**62:
            out: np.ndarray = np.ravel_multi_index(tuple(b.T), tuple(int(k) for k in self.n_bins_)).astype(np.int64)
            return out
        return _mix64(b)

    def bin_centres(self, bins: np.ndarray) -> np.ndarray:
        """Midpoint of each selected feature's bin, float64 ``(N, d)`` (outer bins: their finite edge)."""
        out = np.empty(bins.shape, dtype=np.float64)
        for j, edges in enumerate(self.bin_edges):
            lo, hi = edges[bins[:, j]], edges[bins[:, j] + 1]
            out[:, j] = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), np.where(np.isfinite(lo), lo, hi))
        return out

    def state_dict(self) -> dict[str, np.ndarray]:
        lengths = np.array([len(e) for e in self.bin_edges], dtype=np.int64)
        return {
            "type": np.array("kbins"),
            "n_bins": np.array(self.n_bins),
            "strategy": np.array(self.strategy),
            "features": np.array(self.features if self.features is not None else [], dtype=np.int64),
            "has_features": np.array(self.features is not None),
            "random_state": np.array(self.random_state),
            "n_features_in": np.array(-1 if self.n_features_in is None else self.n_features_in),
            "n_bins_": self.n_bins_.copy(),
            "edge_lengths": lengths,
            "edges": np.concatenate(self.bin_edges) if self.bin_edges else np.zeros(0),
        }

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _expect_type(state, "kbins")
        self.n_bins = int(_scalar(state, "n_bins"))
        strategy = str(_scalar(state, "strategy"))
        if strategy not in ("uniform", "quantile", "kmeans"):
            raise ValueError(f"state dict: unknown K-bins strategy {strategy!r}")
        self.strategy = strategy  # type: ignore[assignment]
        self.features = (
            tuple(int(i) for i in np.asarray(state["features"])) if bool(_scalar(state, "has_features")) else None
        )
        self.random_state = int(_scalar(state, "random_state"))
        n_in = int(_scalar(state, "n_features_in"))
        self.n_features_in = None if n_in < 0 else n_in
        self.n_bins_ = np.asarray(state["n_bins_"], dtype=np.int64).copy()
        lengths = np.asarray(state["edge_lengths"], dtype=np.int64)
        flat = np.asarray(state["edges"], dtype=np.float64)
        if int(lengths.sum()) != len(flat) or len(lengths) != len(self.n_bins_):
            raise ValueError("state dict: K-bins edges do not match their lengths / n_bins_")
        self.bin_edges = [e.copy() for e in np.split(flat, np.cumsum(lengths)[:-1])] if len(lengths) else []


class CallableEmbedding:
    """Any function ``observations (N, ...) -> int keys (N,)`` as an embedding (nothing to fit or save)."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray]) -> None:
        self.fn = fn

    def fit(self, observations: np.ndarray) -> CallableEmbedding:
        return self

    def keys(self, observations: np.ndarray) -> np.ndarray:
        n = len(observations)
        out = np.asarray(self.fn(observations))
        if out.shape != (n,) or out.dtype.kind not in "iu":
            raise TypeError(
                f"CallableEmbedding: fn must return integer keys of shape ({n},), got {out.dtype} {out.shape}"
            )
        return out.astype(np.int64)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"type": np.array("callable")}

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _expect_type(state, "callable")


def embedding_from_state_dict(state: Mapping[str, np.ndarray]) -> Embedding:
    """Rebuild an :class:`IdentityEmbedding` or :class:`KBinsEmbedding` from its ``state_dict()``."""
    kind = _scalar(state, "type")
    emb: Embedding
    if kind == "identity":
        emb = IdentityEmbedding()
    elif kind == "kbins":
        emb = KBinsEmbedding()
    elif kind == "callable":
        raise ValueError(
            "state dict: a CallableEmbedding cannot be rebuilt from a state dict; construct it with the same "
            "function and pass it in"
        )
    else:
        raise ValueError(f"state dict: unknown embedding type {kind!r}")
    emb.load_state_dict(state)
    return emb


class ActionEmbedding:
    """K-bins keys for continuous actions, and the way back: a key decodes to the mean data action of its bin.

    :meth:`record` accumulates the actions seen per key (the graph builder records the actions behind its
    edges, the behaviour policy every executed action), so :meth:`decode` returns an action that was really
    taken, averaged over its bin; a key never recorded decodes to its bin centres.
    """

    def __init__(self, n_bins: int = 5, strategy: BinsStrategy = "uniform", random_state: int = 0) -> None:
        self.bins = KBinsEmbedding(n_bins=n_bins, strategy=strategy, random_state=random_state)
        self._index = _KeyIndex()
        self._sums = np.zeros((0, 0))  # (n_keys, act_dim) float64
        self._counts = np.zeros(0, dtype=np.int64)

    @property
    def act_dim(self) -> int | None:
        return self.bins.n_features_in

    def fit(self, actions: np.ndarray) -> ActionEmbedding:
        """Fit the bins on ``(N, act_dim)`` actions and forget every recorded representative."""
        self.bins.fit(actions)
        self._index = _KeyIndex()
        self._sums = np.zeros((0, self.bins.n_features_in or 0))
        self._counts = np.zeros(0, dtype=np.int64)
        return self

    def keys(self, actions: np.ndarray) -> np.ndarray:
        return self.bins.keys(actions)

    def record(self, actions: np.ndarray) -> np.ndarray:
        """Add ``actions`` to their bins' running means; returns their keys."""
        x = _flat_features("actions", actions)
        keys = self.bins.keys(x)
        before = self._index.n
        rows = self._index.add(keys)
        if self._index.n > before:
            grow = self._index.n - before
            self._sums = np.concatenate([self._sums, np.zeros((grow, x.shape[1]))])
            self._counts = np.concatenate([self._counts, np.zeros(grow, dtype=np.int64)])
        np.add.at(self._sums, rows, x)
        np.add.at(self._counts, rows, 1)
        return keys

    def decode(self, keys: np.ndarray) -> np.ndarray:
        """Keys ``(B,)`` → float32 actions ``(B, act_dim)``: mean recorded action per key, else bin centres."""
        k = _as_int64("action keys", keys)
        rows = self._index.lookup(k)
        out = np.empty((len(k), self.bins.n_features_in or 0), dtype=np.float64)
        hit = rows >= 0
        out[hit] = self._sums[rows[hit]] / self._counts[rows[hit], None]
        if not hit.all():
            out[~hit] = self._centres(k[~hit])
        return out.astype(np.float32)

    def _centres(self, keys: np.ndarray) -> np.ndarray:
        dims = tuple(int(n) for n in self.bins.n_bins_)
        if math.prod(dims) >= 2**62:
            raise ValueError(f"ActionEmbedding.decode: key {int(keys[0])} was never recorded and is not invertible")
        if ((keys < 0) | (keys >= math.prod(dims))).any():
            bad = int(keys[(keys < 0) | (keys >= math.prod(dims))][0])
            raise ValueError(f"ActionEmbedding.decode: key {bad} is outside the {dims} action bins")
        bins = np.stack(np.unravel_index(keys, dims), axis=1).astype(np.int64)  # (B, act_dim)
        return self.bins.bin_centres(bins)

    def state_dict(self) -> dict[str, np.ndarray]:
        state = {f"bins.{k}": v for k, v in self.bins.state_dict().items()}
        state.update(
            type=np.array("action_kbins"),
            rep_keys=self._index.keys.copy(),
            rep_sums=self._sums.copy(),
            rep_counts=self._counts.copy(),
        )
        return state

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _expect_type(state, "action_kbins")
        self.bins.load_state_dict({k[5:]: v for k, v in state.items() if k.startswith("bins.")})
        self._index = _KeyIndex()
        self._index.add(np.asarray(state["rep_keys"], dtype=np.int64))
        self._sums = np.asarray(state["rep_sums"], dtype=np.float64).reshape(self._index.n, -1).copy()
        self._counts = np.asarray(state["rep_counts"], dtype=np.int64).copy()


def make_embedding(config: GraphConfig) -> Embedding:
    """The state embedding φ that ``config`` names (unfitted)."""
    if config.embedding == "identity":
        return IdentityEmbedding()
    return KBinsEmbedding(config.n_bins, config.bins_strategy, config.bins_features, config.random_state)


def make_action_embedding(config: GraphConfig) -> ActionEmbedding:
    """The continuous-action embedding that ``config`` names (unfitted)."""
    return ActionEmbedding(config.action_n_bins, config.action_bins_strategy, config.random_state)


# ============================================================================================ storage helpers
def _as_int64(name: str, values: Any) -> np.ndarray:
    x = np.asarray(values)
    if x.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {x.shape}")
    if x.dtype.kind not in "iu":
        raise TypeError(f"{name}: expected integer keys (int64), got dtype {x.dtype}")
    return x.astype(np.int64, copy=False)


class _Column:
    """A growable 1-D numpy column: capacity doubles, unused slots hold ``fill``."""

    __slots__ = ("data", "fill")

    def __init__(self, dtype: type[Any], fill: Any = 0) -> None:
        self.fill = fill
        self.data: np.ndarray = np.full(16, fill, dtype=dtype)

    def reserve(self, n: int) -> None:
        if n > len(self.data):
            new = np.full(max(n, 2 * len(self.data)), self.fill, dtype=self.data.dtype)
            new[: len(self.data)] = self.data
            self.data = new


class _KeyIndex:
    """int64 key → dense id in insertion order.

    Lookup goes through a sorted snapshot (``searchsorted``, O(log n), vectorised) plus a small dict of the keys
    inserted since the snapshot; the snapshot is rebuilt once the dict outgrows ``max(_SMALL, n/8)``, so
    insertion stays amortised O(log n) and per-step single inserts never re-sort.
    """

    def __init__(self) -> None:
        self._keys = _Column(np.int64)
        self.n = 0
        self._snap_keys = np.zeros(0, dtype=np.int64)
        self._snap_ids = np.zeros(0, dtype=np.int64)
        self._recent: dict[int, int] = {}

    @property
    def keys(self) -> np.ndarray:
        """Keys in id order (a view)."""
        return self._keys.data[: self.n]

    def _rebuild(self) -> None:
        keys = self.keys
        order = np.argsort(keys, kind="stable")
        self._snap_keys = keys[order]
        self._snap_ids = order.astype(np.int64)
        self._recent.clear()

    def get(self, key: int) -> int:
        hit = self._recent.get(key)
        if hit is not None:
            return hit
        pos = int(np.searchsorted(self._snap_keys, key))
        if pos < len(self._snap_keys) and int(self._snap_keys[pos]) == key:
            return int(self._snap_ids[pos])
        return -1

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """Ids of ``keys`` (int64 ``(m,)``), -1 where absent."""
        ids = np.full(len(keys), -1, dtype=np.int64)
        if len(self._snap_keys):
            pos = np.minimum(np.searchsorted(self._snap_keys, keys), len(self._snap_keys) - 1)
            hit = self._snap_keys[pos] == keys
            ids[hit] = self._snap_ids[pos[hit]]
        if self._recent:
            misses = np.flatnonzero(ids < 0)
            if len(misses) > _SMALL:  # too many to ask the dict one by one: fold it into the snapshot
                self._rebuild()
                return self.lookup(keys)
            for i in misses.tolist():
                ids[i] = self._recent.get(int(keys[i]), -1)
        return ids

    def add(self, keys: np.ndarray) -> np.ndarray:
        """Ids of ``keys``, inserting absent ones (in order of first appearance, so ids are deterministic)."""
        ids = self.lookup(keys)
        missing = ids < 0
        if not missing.any():
            return ids
        uniq, first, inverse = np.unique(keys[missing], return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")  # new keys by first appearance
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        new_ids = self.n + rank  # (n_new,) id of each uniq key
        self._keys.reserve(self.n + len(uniq))
        self._keys.data[self.n : self.n + len(uniq)] = uniq[order]
        self.n += len(uniq)
        ids[missing] = new_ids[inverse.reshape(-1)]
        if len(uniq) > _SMALL or len(self._recent) + len(uniq) > max(_SMALL, len(self._snap_keys) // 8):
            self._rebuild()
        else:
            self._recent.update(zip(uniq.tolist(), new_ids.tolist(), strict=True))
        return ids


class _Adjacency:
    """Parent → children lists for children appended with consecutive ids (pairs of a vertex, edges of a pair).

    A CSR snapshot (children sorted by parent) serves most children; those appended since are chained per parent
    (``head``/``next``), so a per-step append is O(1). The snapshot is rebuilt when the chains outgrow
    ``max(_SMALL, n/4)`` children in total or ``_MAX_CHAIN`` for one parent.
    """

    def __init__(self) -> None:
        self._parent = _Column(np.int64)
        self.n = 0
        self._snap_n = 0
        self._snap_children = np.zeros(0, dtype=np.int64)
        self._snap_start = np.zeros(1, dtype=np.int64)
        self._head = _Column(np.int64, fill=-1)
        self._next = _Column(np.int64, fill=-1)
        self._chain = _Column(np.int64, fill=0)
        self._max_chain = 0

    def append(self, parents: np.ndarray) -> None:
        m = len(parents)
        if m == 0:
            return
        self._parent.reserve(self.n + m)
        self._parent.data[self.n : self.n + m] = parents
        first = self.n
        self.n += m
        if m > _SMALL or self.n - self._snap_n > max(_SMALL, self._snap_n // 4):
            self._rebuild()
            return
        top = int(parents.max()) + 1
        self._head.reserve(top)
        self._chain.reserve(top)
        self._next.reserve(self.n)
        head, nxt, chain = self._head.data, self._next.data, self._chain.data
        for child, parent in enumerate(parents.tolist(), start=first):  # at most _SMALL links
            nxt[child] = head[parent]
            head[parent] = child
            chain[parent] += 1
            self._max_chain = max(self._max_chain, int(chain[parent]))
        if self._max_chain > _MAX_CHAIN:
            self._rebuild()

    def _rebuild(self) -> None:
        parents = self._parent.data[: self.n]
        self._snap_children = np.argsort(parents, kind="stable").astype(np.int64)
        counts = np.bincount(parents, minlength=int(parents.max()) + 1 if self.n else 0)
        self._snap_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._snap_n = self.n
        self._head.data[:] = -1
        self._chain.data[:] = 0
        self._max_chain = 0

    def grouped(self) -> tuple[np.ndarray, np.ndarray]:
        """All children sorted by parent (then id) and the CSR offsets ``(n_parents_seen + 1,)``."""
        if self._snap_n != self.n:
            self._rebuild()
        return self._snap_children, self._snap_start

    def children(self, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Children of each parent: ``(owner, child)`` with ``owner`` indexing ``parents``, sorted by (owner, id)."""
        b = len(parents)
        n_snap_parents = len(self._snap_start) - 1
        if n_snap_parents:
            in_snap = parents < n_snap_parents
            p = np.where(in_snap, parents, 0)
            starts = np.where(in_snap, self._snap_start[p], 0)
            lens = np.where(in_snap, self._snap_start[p + 1] - starts, 0)
        else:
            starts = lens = np.zeros(b, dtype=np.int64)
        total = int(lens.sum())
        owner = np.repeat(np.arange(b, dtype=np.int64), lens)
        # Flat positions into the CSR children: each owner's run starts at its CSR start.
        pos = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(lens) - lens, lens) + np.repeat(starts, lens)
        child = self._snap_children[pos]
        if self.n == self._snap_n:
            return owner, child
        extra_owner: list[np.ndarray] = []
        extra_child: list[np.ndarray] = []
        heads = self._head.data
        cur = np.where(parents < len(heads), heads[np.minimum(parents, len(heads) - 1)], -1)
        at = np.arange(b, dtype=np.int64)
        while True:  # at most _MAX_CHAIN rounds, each vectorised over the batch
            live = cur >= 0
            if not live.any():
                break
            cur, at = cur[live], at[live]
            extra_owner.append(at)
            extra_child.append(cur)
            cur = self._next.data[cur]
        if not extra_owner:
            return owner, child
        owner = np.concatenate([owner, *extra_owner])
        child = np.concatenate([child, *extra_child])
        order = np.lexsort((child, owner))  # canonical order, whatever the internal layout
        return owner[order], child[order]


# ============================================================================================ the graph
@runtime_checkable
class SupportsProbTarget(Protocol):
    """Anything giving ``q_SAS(target | s, a, s')`` per transition, e.g. ``shiftrl.classifiers.DomainClassifier``."""

    def prob_target(
        self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray
    ) -> np.ndarray: ...


@dataclass(frozen=True)
class GraphBuildInfo:
    """What :meth:`TransitionGraph.from_datasets` put into the graph."""

    n_source_total: int
    """Source transitions offered to the η filter."""
    n_source_kept: int
    """Source transitions with q_SAS(target|s,a,s') > η, added to the graph (Algorithm 1, lines 6–10)."""
    n_target: int
    """Target transitions added (all of them)."""
    n_vertices: int
    """Vertices of the built graph."""
    n_edges: int
    """Edges of the built graph."""
    solve_sweeps: int
    """Value-iteration sweeps of the initial solve (0 when not solved)."""

    @property
    def kept_fraction(self) -> float:
        return self.n_source_kept / self.n_source_total if self.n_source_total else 0.0


class TransitionGraph:
    """The graph of eq. 5 with Q(s, a) solved by eq. 8 (see the module docstring).

    Identity: a vertex per distinct key ``φ(s)``; a pair per distinct ``(φ(s), a)``; an edge per distinct
    ``(φ(s), a, φ(s'), terminal)``. Keeping the terminal flag in the edge's identity means a (merged) next state
    reached both by a termination and by an ordinary step becomes two outcomes of eq. 6 rather than one edge
    with an ambiguous flag. Truncations are not terminal: they bootstrap like any other step.

    Rewards (eq. 7): ``r̂(s,a,s') = mean r_env(s,a,s') + α · √(Σ_s N(s)) / (1 + N(s'))`` where ``N(s)`` counts the
    recorded transitions *arriving* at ``s`` (so ``Σ_s N(s)`` is the number of recorded transitions). The
    paper writes ``N(s)``; we take the count of the edge's *next* state because (i) the bonus should make
    ``argmax_a Q(s, a)`` prefer actions leading to rarely visited states — a bonus of ``s`` itself is the same for
    every action at ``s`` and cannot steer the choice there; (ii) arrival counts include every state the data
    reached, so a terminal state (a collision, the goal) sees its bonus decay with each arrival instead of
    staying maximal forever, as it would with departure counts. ``r̂`` is recomputed from the current counts
    at every backup.

    Dynamics (eq. 6): with ``config.target_overrides_source`` (the default), a pair that the target data has tried
    gets ``p̂`` from its target transitions alone (:func:`empirical_dynamics_target_first`) — a source outcome the
    target never produced there (a door closed in the target) gets probability 0 — and a pair only the source
    tried keeps eq. 6 over its counts. Rewards and visit counts (eq. 7) always use all transitions.

    Limits: fewer than 2³¹ vertices and pairs.
    """

    def __init__(
        self,
        config: GraphConfig = GraphConfig(),
        embedding: Embedding | None = None,
        action_embedding: ActionEmbedding | None = None,
    ) -> None:
        self._reset(config, embedding, action_embedding)

    def _reset(
        self, config: GraphConfig, embedding: Embedding | None, action_embedding: ActionEmbedding | None
    ) -> None:
        self.config = config
        self.embedding = embedding
        """The φ that produced this graph's keys, if known (saved with the graph)."""
        self.action_embedding = action_embedding
        """The continuous-action embedding behind the action keys, if any (saved with the graph)."""
        self._vertices = _KeyIndex()
        self._actions = _KeyIndex()
        self._pairs = _KeyIndex()
        self._edges = _KeyIndex()
        self._v_visits = _Column(np.int64)  # N(s): arrivals
        self._v_value = _Column(np.float64, fill=config.leaf_value)  # V(s)
        self._sa_vertex = _Column(np.int64)
        self._sa_action = _Column(np.int64)  # dense action id
        self._sa_count = _Column(np.int64)  # Σ_s' N(s, a, s')
        self._sa_tcount = _Column(np.int64)  # Σ_s' N_T(s, a, s'): target-domain transitions of the pair
        self._q = _Column(np.float64)
        self._e_sa = _Column(np.int64)
        self._e_dst = _Column(np.int64)
        self._e_term = _Column(np.bool_, fill=False)
        self._e_count = _Column(np.int64)
        self._e_tcount = _Column(np.int64)  # N_T(s, a, s') <= N(s, a, s')
        self._e_rsum = _Column(np.float64)
        self._vertex_pairs = _Adjacency()
        self._pair_edges = _Adjacency()
        self._n_transitions = 0
        self.last_residual = math.inf
        """Sup-norm Q change of the last sweep of :meth:`solve`."""

    # ---------------------------------------------------------------- sizes and views
    @property
    def n_vertices(self) -> int:
        return self._vertices.n

    @property
    def n_edges(self) -> int:
        return self._edges.n

    @property
    def n_pairs(self) -> int:
        """Number of recorded state-action pairs (entries of Q)."""
        return self._pairs.n

    @property
    def n_transitions(self) -> int:
        """Transitions added so far (``Σ_s N(s)``)."""
        return self._n_transitions

    def __len__(self) -> int:
        return self._n_transitions

    def __repr__(self) -> str:
        return (
            f"TransitionGraph(n_vertices={self.n_vertices}, n_pairs={self.n_pairs}, n_edges={self.n_edges}, "
            f"n_transitions={self.n_transitions})"
        )

    @property
    def vertex_keys(self) -> np.ndarray:
        """Key ``φ(s)`` of every vertex, in vertex-id order (copy)."""
        return self._vertices.keys.copy()

    @property
    def visit_counts(self) -> np.ndarray:
        """``N(s)`` of every vertex (arrivals), in vertex-id order (copy)."""
        return self._v_visits.data[: self.n_vertices].copy()

    def edge_table(self) -> dict[str, np.ndarray]:
        """Every edge as columns (copies), in edge-id order.

        ``keys``, ``actions``, ``next_keys``, ``terminals``, ``counts`` (``N``), ``target_counts`` (``N_T``),
        ``reward_sums`` and ``probs`` (``p̂`` of eq. 6, with the target override if the config turns it on).
        """
        e = self.n_edges
        sa = self._e_sa.data[:e]
        vkeys = self._vertices.keys
        return {
            "keys": vkeys[self._sa_vertex.data[sa]].copy(),
            "actions": self._actions.keys[self._sa_action.data[sa]].copy(),
            "next_keys": vkeys[self._e_dst.data[:e]].copy(),
            "terminals": self._e_term.data[:e].copy(),
            "counts": self._e_count.data[:e].copy(),
            "target_counts": self._e_tcount.data[:e].copy(),
            "reward_sums": self._e_rsum.data[:e].copy(),
            "probs": self._all_edge_probs(),
        }

    def contains(self, keys: np.ndarray) -> np.ndarray:
        """Whether each key ``φ(s)`` is a vertex, bool ``(B,)``."""
        return self._vertices.lookup(_as_int64("keys", keys)) >= 0

    def values(self, keys: np.ndarray) -> np.ndarray:
        """``V(s)`` per key (``leaf_value`` for a vertex without actions, NaN for an unknown key)."""
        v = self._vertices.lookup(_as_int64("keys", keys))
        return np.where(v >= 0, self._v_value.data[np.maximum(v, 0)], np.nan)

    def q_values(self, key: int) -> dict[int, float]:
        """``{action key: Q(φ(s), a)}`` over the actions recorded at vertex ``key`` (empty if none / unknown)."""
        v = self._vertices.get(int(key))
        if v < 0:
            return {}
        _, pairs = self._vertex_pairs.children(np.array([v], dtype=np.int64))
        actions = self._actions.keys[self._sa_action.data[pairs]]
        return dict(zip(actions.tolist(), self._q.data[pairs].tolist(), strict=True))

    def greedy_actions(self, keys: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``argmax`` of Q over the recorded actions at each key (Algorithm 1, line 17), ties broken by ``rng``.

        Returns:
            ``(actions, found)``: int64 action keys ``(B,)`` (0 where not found) and bool ``(B,)``, False where
            the key is not a vertex or has no recorded action (the learned policy must act there).
        """
        k = _as_int64("keys", keys)
        b = len(k)
        v = self._vertices.lookup(k)
        rows = np.flatnonzero(v >= 0)
        owner, pairs = self._vertex_pairs.children(v[rows])
        actions = np.zeros(b, dtype=np.int64)
        found = np.zeros(b, dtype=bool)
        if len(pairs) == 0:
            return actions, found
        q = self._q.data[pairs]
        best = np.full(len(rows), -np.inf)
        np.maximum.at(best, owner, q)
        tied = q >= best[owner] - self.config.tie_tolerance
        draw = rng.random(len(pairs))
        draw[~tied] = -1.0
        order = np.lexsort((draw, owner))  # by owner, then draw: the last of each owner wins
        last = np.flatnonzero(np.r_[owner[order][1:] != owner[order][:-1], True])
        winners = pairs[order[last]]
        hit_rows = rows[owner[order[last]]]
        actions[hit_rows] = self._actions.keys[self._sa_action.data[winners]]
        found[hit_rows] = True
        u = self.config.untried_value
        if u is not None:
            # The remedy (GraphConfig.untried_value): where every recorded action is worth less than the prior of
            # an untried one, try one of those, uniformly (ties with a recorded action keep the recorded one).
            n_act = self._actions.n
            n_rec = np.bincount(owner, minlength=len(rows))
            explore = np.flatnonzero((n_rec < n_act) & (u > best + self.config.tie_tolerance))
            if explore.size:
                recorded = np.zeros((len(rows), n_act), dtype=bool)
                recorded[owner, self._sa_action.data[pairs]] = True
                pick = rng.random((len(explore), n_act))
                pick[recorded[explore]] = -1.0
                actions[rows[explore]] = self._actions.keys[np.argmax(pick, axis=1)]
        return actions, found

    def has_pairs(self, keys: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Whether each ``(φ(s), a)`` is a recorded pair of the graph, bool ``(B,)``."""
        k = _as_int64("keys", keys)
        a = _as_int64("actions", actions)
        if a.shape != k.shape:
            raise ValueError(f"actions: expected shape {k.shape} (as keys), got {a.shape}")
        v = self._vertices.lookup(k)
        aid = self._actions.lookup(a)
        codes = (np.maximum(v, 0) << 32) | np.maximum(aid, 0)
        out: np.ndarray = (v >= 0) & (aid >= 0) & (self._pairs.lookup(codes) >= 0)
        return out

    # ---------------------------------------------------------------- building
    def add(self, key: int, action: int, reward: float, next_key: int, terminal: bool, *, target: bool = True) -> None:
        """Add one transition (Algorithm 1, line 22): ``N(s, a, s') += 1`` and the reward to its edge.

        ``target``: whether it is a target-domain transition (then ``N_T(s, a, s') += 1`` too); see
        :meth:`add_many`.
        """
        self.add_many(
            np.array([key], dtype=np.int64),
            np.array([action], dtype=np.int64),
            np.array([reward], dtype=np.float64),
            np.array([next_key], dtype=np.int64),
            np.array([bool(terminal)]),
            target=target,
        )

    def add_many(
        self,
        keys: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_keys: np.ndarray,
        terminals: np.ndarray,
        *,
        target: bool | np.bool_ | np.ndarray = True,
    ) -> None:
        """Add a batch of transitions ``(φ(s), a, r, φ(s'), terminal)`` (all 1-D, same length), vectorised.

        ``target`` says which transitions are target-domain ones (a bool for the whole batch, or a bool ``(N,)``
        array); they also count in ``N_T`` (:func:`empirical_dynamics_target_first`). The default True fits the
        online additions of Algorithm 1, line 22 (the behaviour policy collects in the target); source data must
        be added with ``target=False``, as :meth:`from_datasets` does for its η-filtered source chunk. A graph
        whose transitions are all of one domain gives eq. 6 as printed either way.

        New pairs start at ``Q = 0`` (as the paper initialises them); their vertex's ``V`` is refreshed.
        """
        k = _as_int64("keys", keys)
        a = _as_int64("actions", actions)
        nk = _as_int64("next_keys", next_keys)
        r = np.asarray(rewards)
        t = np.asarray(terminals)
        n = len(k)
        for name, col in (("actions", a), ("rewards", r), ("next_keys", nk), ("terminals", t)):
            if col.shape != (n,):
                raise ValueError(f"{name}: expected shape ({n},) (as keys), got {col.shape}")
        if r.dtype.kind not in "fiu":
            raise TypeError(f"rewards: expected a numeric array, got dtype {r.dtype}")
        r = r.astype(np.float64)
        bad = np.flatnonzero(~np.isfinite(r))
        if bad.size:
            raise ValueError(f"rewards: non-finite value {r[bad[0]]} at index {int(bad[0])}; expected finite numbers")
        if t.dtype != np.bool_:
            raise TypeError(f"terminals: expected a bool array, got dtype {t.dtype}")
        is_target = np.asarray(target)
        if is_target.dtype != np.bool_:
            raise TypeError(f"target: expected a bool or a bool array, got dtype {is_target.dtype}")
        if is_target.shape not in ((), (n,)):
            raise ValueError(f"target: expected a bool or shape ({n},) (as keys), got shape {is_target.shape}")
        if n == 0:
            return

        # Vertices: interleave (s_i, s'_i) so new ids follow the order states appear in.
        vid = self._vertices.add(np.stack([k, nk], axis=1).reshape(-1)).reshape(n, 2)  # (N, 2)
        src, dst = vid[:, 0], vid[:, 1]
        nv = self._vertices.n
        if nv > _MAX_ID:
            raise OverflowError(f"TransitionGraph: more than {_MAX_ID} vertices")
        self._v_visits.reserve(nv)
        self._v_value.reserve(nv)
        n_actions_before = self._actions.n
        aid = self._actions.add(a)

        n_pairs_before = self._pairs.n
        sa = self._pairs.add((src << 32) | aid)
        if self._pairs.n > n_pairs_before:
            codes = self._pairs.keys[n_pairs_before:]
            if self._pairs.n > _MAX_ID:
                raise OverflowError(f"TransitionGraph: more than {_MAX_ID} state-action pairs")
            m = self._pairs.n
            for pcol in (self._sa_vertex, self._sa_action, self._sa_count, self._sa_tcount, self._q):
                pcol.reserve(m)
            self._sa_vertex.data[n_pairs_before:m] = codes >> 32
            self._sa_action.data[n_pairs_before:m] = codes & _LOW32
            self._vertex_pairs.append(codes >> 32)

        n_edges_before = self._edges.n
        e = self._edges.add((sa << 32) | (dst << 1) | t.astype(np.int64))
        if self._edges.n > n_edges_before:
            codes = self._edges.keys[n_edges_before:]
            m = self._edges.n
            for ecol in (self._e_sa, self._e_dst, self._e_term, self._e_count, self._e_tcount, self._e_rsum):
                ecol.reserve(m)
            self._e_sa.data[n_edges_before:m] = codes >> 32
            self._e_dst.data[n_edges_before:m] = (codes >> 1) & np.int64(_MAX_ID)
            self._e_term.data[n_edges_before:m] = (codes & 1).astype(bool)
            self._pair_edges.append(codes >> 32)

        np.add.at(self._e_count.data, e, 1)
        np.add.at(self._e_rsum.data, e, r)
        np.add.at(self._sa_count.data, sa, 1)
        if is_target.ndim == 0:
            if is_target:
                np.add.at(self._e_tcount.data, e, 1)
                np.add.at(self._sa_tcount.data, sa, 1)
        elif is_target.any():
            np.add.at(self._e_tcount.data, e[is_target], 1)
            np.add.at(self._sa_tcount.data, sa[is_target], 1)
        np.add.at(self._v_visits.data, dst, 1)
        self._n_transitions += n
        if self.config.untried_value is not None and n_actions_before and self._actions.n > n_actions_before:
            # A new action is untried at every other vertex: every V may rise to the prior.
            self._refresh_values(np.arange(self.n_vertices, dtype=np.int64))
        elif self._pairs.n > n_pairs_before:
            self._refresh_values(np.unique(self._sa_vertex.data[n_pairs_before : self._pairs.n]))

    # ---------------------------------------------------------------- eq. 6–8 on the stored graph
    def _edge_rewards(self, edges: np.ndarray) -> np.ndarray:
        """``r̂`` (eq. 7) of the given edges from the current counts (no bonus on self-loops if so configured)."""
        mean_env = self._e_rsum.data[edges] / self._e_count.data[edges]
        dst = self._e_dst.data[edges]
        bonus = intrinsic_reward(self._v_visits.data[dst], total_visits=self._n_transitions)
        if not self.config.self_loop_bonus:
            bonus = np.where(self._sa_vertex.data[self._e_sa.data[edges]] == dst, 0.0, bonus)
        out: np.ndarray = mean_env + self.config.alpha * bonus
        return out

    def _edge_probs(self, edges: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        """``p̂`` (eq. 6, with the target override when configured) of ``edges`` whose pairs are ``pairs``.

        Uses the stored per-pair totals, so only the gathered edges are touched; equal to
        :func:`empirical_dynamics_target_first` / :func:`empirical_dynamics` on the whole graph.
        """
        counts, totals = self._e_count.data[edges], self._sa_count.data[pairs]
        if not self.config.target_overrides_source:
            out: np.ndarray = counts / totals
            return out
        return _target_first_ratio(counts, self._e_tcount.data[edges], totals, self._sa_tcount.data[pairs])

    def _all_edge_probs(self) -> np.ndarray:
        """``p̂`` of every edge from the pure eq. 6 functions, ``(E,)``."""
        n_e = self.n_edges
        e_sa, counts = self._e_sa.data[:n_e], self._e_count.data[:n_e]
        if self.config.target_overrides_source:
            return empirical_dynamics_target_first(counts, self._e_tcount.data[:n_e], e_sa, self.n_pairs)
        return empirical_dynamics(counts, e_sa, self.n_pairs)

    def _refresh_values(self, vertices: np.ndarray) -> None:
        """Re-establish ``V(s) = max_a Q(s, a)`` at ``vertices`` (unique int64)."""
        owner, pairs = self._vertex_pairs.children(vertices)
        cfg = self.config
        if cfg.untried_value is None:
            best = state_values(self._q.data[pairs], owner, len(vertices), cfg.leaf_value)
        else:
            best = state_values_untried(
                self._q.data[pairs], owner, len(vertices), self._actions.n, cfg.untried_value, cfg.leaf_value
            )
        self._v_value.data[vertices] = best

    def _untried_floor(self, n_recorded: np.ndarray) -> np.ndarray | None:
        """Per vertex with ``n_recorded`` (> 0) actions: the untried prior where an action is untried, else −inf."""
        u = self.config.untried_value
        if u is None:
            return None
        out: np.ndarray = np.where(n_recorded < self._actions.n, u, -np.inf)
        return out

    def _backup_pairs(self, pairs: np.ndarray) -> None:
        """One synchronous eq. 8 backup of ``pairs`` (unique int64), then their vertices' ``V``."""
        owner, edges = self._pair_edges.children(pairs)
        prob = self._edge_probs(edges, pairs[owner])  # eq. 6 on the gathered edges
        q = bellman_backup(
            self._v_value.data,
            owner,
            self._e_dst.data[edges],
            prob,
            self._edge_rewards(edges),
            self._e_term.data[edges],
            self.config.gamma,
            len(pairs),
        )
        self._q.data[pairs] = q
        self._refresh_values(np.unique(self._sa_vertex.data[pairs]))

    def _pair_ids(self, keys: np.ndarray, actions: np.ndarray) -> np.ndarray:
        k = _as_int64("keys", keys)
        a = _as_int64("actions", actions)
        if a.shape != k.shape:
            raise ValueError(f"actions: expected shape {k.shape} (as keys), got {a.shape}")
        v = self._vertices.lookup(k)
        aid = self._actions.lookup(a)
        sa = np.where((v >= 0) & (aid >= 0), self._pairs.lookup((np.maximum(v, 0) << 32) | np.maximum(aid, 0)), -1)
        bad = np.flatnonzero(sa < 0)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"(key, action) at index {i} = ({int(k[i])}, {int(a[i])}) is not a pair of the graph")
        return sa

    def solve(self, tol: float | None = None, max_sweeps: int | None = None) -> int:
        """Value iteration (eq. 8) by full synchronous sweeps until ``max |ΔQ| <= tol``; returns sweeps run.

        Eq. 8 regrouped so the constant part is computed once: each sweep is ``Q = b + M V`` with
        ``b = Σ_s' p̂ r̂`` (plus ``γ p̂ · leaf_value`` for edges into vertices without actions) and the sparse
        ``M = γ p̂ (1 − terminal)`` (pairs × vertices that have actions), then ``V = max`` over each vertex's pairs.
        Pairs are laid out by (slot, vertex) — slot ``j`` holding every vertex's ``j``-th pair — so that max is a
        handful of contiguous elementwise maxima (one per slot) instead of a per-vertex segmented reduction.
        Warm-starts from the current Q.
        """
        import scipy.sparse as sp  # lazy: only a solve needs it

        tol = self.config.solve_tol if tol is None else float(tol)
        max_sweeps = self.config.solve_max_sweeps if max_sweeps is None else int(max_sweeps)
        if not (math.isfinite(tol) and tol >= 0.0):
            raise ValueError(f"solve: tol must be a finite value >= 0, got {tol}")
        if max_sweeps < 1:
            raise ValueError(f"solve: max_sweeps must be >= 1, got {max_sweeps}")
        n_sa, n_v, n_e = self.n_pairs, self.n_vertices, self.n_edges
        if n_sa == 0:
            self.last_residual = 0.0
            return 0
        cfg = self.config

        # Layout: pairs sorted by (slot within their vertex, vertex).
        grouped, start = self._vertex_pairs.grouped()  # pairs grouped by vertex, CSR offsets per vertex id
        counts = np.diff(start)  # (n_parents,) pairs per vertex
        vertex_of = np.repeat(np.arange(len(counts), dtype=np.int64), counts)  # (n_sa,) for `grouped`
        slot = np.arange(n_sa, dtype=np.int64) - start[vertex_of]
        perm = np.lexsort((vertex_of, slot))
        layout = grouped[perm]  # (n_sa,) pair id at each layout position
        position = np.empty(n_sa, dtype=np.int64)
        position[layout] = np.arange(n_sa)
        active = np.flatnonzero(counts > 0)  # vertices with at least one pair, ascending
        compact = np.full(n_v, -1, dtype=np.int64)
        compact[active] = np.arange(len(active))
        block = np.concatenate([[0], np.cumsum(np.bincount(slot))])  # slot j occupies block[j]:block[j+1]
        slot_vertices = [compact[vertex_of[perm[block[j] : block[j + 1]]]] for j in range(1, len(block) - 1)]

        e_sa, e_dst = self._e_sa.data[:n_e], self._e_dst.data[:n_e]
        prob = self._all_edge_probs()
        rows = position[e_sa]
        cols = compact[e_dst]
        boot = ~self._e_term.data[:n_e]
        to_active, to_leaf = boot & (cols >= 0), boot & (cols < 0)
        reward = self._edge_rewards(np.arange(n_e)) + np.where(to_leaf, cfg.gamma * cfg.leaf_value, 0.0)
        base = np.bincount(rows, weights=prob * reward, minlength=n_sa)  # (n_sa,) in layout order
        m = sp.csr_matrix((cfg.gamma * prob[to_active], (rows[to_active], cols[to_active])), shape=(n_sa, len(active)))
        q = self._q.data[layout]
        values = self._v_value.data[active]  # (n_active,) V of the vertices with actions
        floor = self._untried_floor(counts[active])  # GraphConfig.untried_value: eq. 8's max over untried ones too
        delta = math.inf
        sweeps = 0
        for sweeps in range(1, max_sweeps + 1):  # noqa: B007 - the count is the return value
            q_new = base + m @ values
            values = q_new[: block[1]].copy()  # slot 0: every active vertex, in compact order
            for j, idx in enumerate(slot_vertices, start=1):
                values[idx] = np.maximum(values[idx], q_new[block[j] : block[j + 1]])
            if floor is not None:
                values = np.maximum(values, floor)
            delta = float(np.max(np.abs(q_new - q)))
            q = q_new
            if delta <= tol:
                break
        self._q.data[layout] = q
        self._v_value.data[active] = values
        self.last_residual = delta
        return sweeps

    def update_pairs(self, keys: np.ndarray, actions: np.ndarray) -> None:
        """One synchronous eq. 8 backup of the given ``(φ(s), a)`` pairs (each must be in the graph)."""
        sa = self._pair_ids(keys, actions)
        if len(sa):
            self._backup_pairs(np.unique(sa))

    def update_sampled(
        self,
        batch_size: int,
        rng: np.random.Generator,
        *,
        keys: np.ndarray | None = None,
        actions: np.ndarray | None = None,
    ) -> None:
        """Eq. 8 on ``batch_size`` pairs drawn uniformly with replacement (Algorithm 1, line 23).

        ``keys``/``actions``, when given, name pairs backed up in the same synchronous batch (e.g. the step just
        taken), which costs one batch instead of two.
        """
        if batch_size < 1:
            raise ValueError(f"update_sampled: batch_size must be >= 1, got {batch_size}")
        if self.n_pairs == 0:
            return
        batch = rng.integers(0, self.n_pairs, size=batch_size)
        if keys is not None or actions is not None:
            if keys is None or actions is None:
                raise ValueError("update_sampled: give both keys and actions, or neither")
            batch = np.concatenate([batch, self._pair_ids(keys, actions)])
        self._backup_pairs(np.unique(batch))

    def update_episode(self, keys: np.ndarray, actions: np.ndarray) -> None:
        """One reverse sweep of eq. 8 along an episode ``(φ(s_t), a_t)_{t<T}`` (EBU-style).

        Pairs are backed up from the last step to the first, each using the ``V`` its successor just received,
        so a reward at the end reaches ``s_0`` in one call. Sequential by nature; edge data for the whole episode
        is gathered once.
        """
        sa = self._pair_ids(keys, actions)
        if len(sa) == 0:
            return
        uniq, inv = np.unique(sa, return_inverse=True)
        owner, edges = self._pair_edges.children(uniq)
        bounds = np.searchsorted(owner, np.arange(len(uniq) + 1))  # edges of uniq[j]: bounds[j]:bounds[j+1]
        prob = self._edge_probs(edges, uniq[owner])
        reward = self._edge_rewards(edges)
        boot = np.where(self._e_term.data[edges], 0.0, self.config.gamma)
        dst = self._e_dst.data[edges]
        verts, vinv = np.unique(self._sa_vertex.data[uniq], return_inverse=True)
        vowner, vpairs = self._vertex_pairs.children(verts)
        vbounds = np.searchsorted(vowner, np.arange(len(verts) + 1))
        floor = self._untried_floor(np.diff(vbounds))
        floors = np.full(len(verts), -np.inf) if floor is None else floor
        q, values = self._q.data, self._v_value.data
        for j in inv[::-1].tolist():
            lo, hi = bounds[j], bounds[j + 1]
            q[uniq[j]] = float(np.sum(prob[lo:hi] * (reward[lo:hi] + boot[lo:hi] * values[dst[lo:hi]])))
            w = vinv[j]
            values[verts[w]] = max(q[vpairs[vbounds[w] : vbounds[w + 1]]].max(), floors[w])

    # ---------------------------------------------------------------- construction from data
    @classmethod
    def from_datasets(
        cls,
        source: TransitionDataset,
        target: TransitionDataset | None,
        classifier: SupportsProbTarget | None,
        eta: float | None = None,
        embedding: Embedding | None = None,
        action_embedding: ActionEmbedding | None = None,
        config: GraphConfig = GraphConfig(),
        *,
        fit_embedding: bool = True,
        solve: bool = True,
    ) -> tuple[TransitionGraph, GraphBuildInfo]:
        """Algorithm 1, lines 5–11: source transitions with ``q_SAS(target|s,a,s') > η`` plus every target one.

        The source ones are added with ``target=False``, the target ones with ``target=True`` (see
        ``GraphConfig.target_overrides_source``).

        Args:
            source: source-domain data.
            target: target-domain data so far (all of it enters the graph), or None.
            classifier: gives ``q_SAS``; None keeps every source transition (no η filter).
            eta: threshold η (default ``config.eta``).
            embedding: φ (default :func:`make_embedding`); fitted here on all source and target observations and
                next observations unless ``fit_embedding`` is False.
            action_embedding: for Box actions (default :func:`make_action_embedding`); fitted on all actions
                unless ``fit_embedding`` is False; records the actions of the graph's transitions. Discrete actions
                are their own keys and need none.
            config: the graph's config.
            fit_embedding: fit the embeddings here (False keeps keys stable across rebuilds).
            solve: run :meth:`solve` (line 11) before returning.
        """
        eta = config.eta if eta is None else float(eta)
        if not 0.0 <= eta < 1.0:
            raise ValueError(f"from_datasets: eta must be a probability in [0, 1), got {eta}")
        parts = [source] if target is None else [source, target]
        if target is not None:
            if target.obs_shape != source.obs_shape:
                raise ValueError(f"target: observation shape {target.obs_shape} != source's {source.obs_shape}")
            if target.is_discrete != source.is_discrete or target.action_shape != source.action_shape:
                raise ValueError(
                    f"target: actions {target.actions.dtype}{target.action_shape} do not match the source's "
                    f"{source.actions.dtype}{source.action_shape}"
                )
        if classifier is None:
            keep = np.ones(len(source), dtype=bool)
        else:
            prob = np.asarray(classifier.prob_target(source.observations, source.actions, source.next_observations))
            if prob.shape != (len(source),):
                raise ValueError(f"classifier.prob_target: expected shape ({len(source)},), got {prob.shape}")
            bad = np.flatnonzero(~np.isfinite(prob) | (prob < 0.0) | (prob > 1.0))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"classifier.prob_target: value {prob[i]} at index {i} is not a probability")
            keep = prob > eta
        kept = np.flatnonzero(keep)

        embedding = make_embedding(config) if embedding is None else embedding
        if fit_embedding:
            embedding.fit(np.concatenate([x for d in parts for x in (d.observations, d.next_observations)]))
        if not source.is_discrete:
            action_embedding = make_action_embedding(config) if action_embedding is None else action_embedding
            if fit_embedding:
                action_embedding.fit(np.concatenate([d.actions for d in parts]))

        graph = cls(config, embedding=embedding, action_embedding=action_embedding if not source.is_discrete else None)
        # Source transitions do not count in N_T (eq. 6's target override); target ones do.
        chunks = [(source, kept, False)] + ([] if target is None else [(target, np.arange(len(target)), True)])
        for data, idx, is_target in chunks:
            if len(idx) == 0:
                continue
            acts = data.actions[idx]
            if data.is_discrete:
                akeys = acts
            else:
                assert action_embedding is not None
                akeys = action_embedding.record(acts)
            graph.add_many(
                embedding.keys(data.observations[idx]),
                akeys,
                data.rewards[idx],
                embedding.keys(data.next_observations[idx]),
                data.terminations[idx],
                target=is_target,
            )
        sweeps = graph.solve() if solve else 0
        info = GraphBuildInfo(
            n_source_total=len(source),
            n_source_kept=len(kept),
            n_target=0 if target is None else len(target),
            n_vertices=graph.n_vertices,
            n_edges=graph.n_edges,
            solve_sweeps=sweeps,
        )
        return graph, info

    # ---------------------------------------------------------------- persistence
    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything needed for an exact copy (flat name → array; ``.npz``-ready, no pickles)."""
        n_sa, n_e = self.n_pairs, self.n_edges
        state: dict[str, np.ndarray] = {
            "format": np.array(_FORMAT),
            "config": np.array(_config_json(self.config)),
            "vertex_keys": self._vertices.keys.copy(),
            "action_keys": self._actions.keys.copy(),
            "pair_vertex": self._sa_vertex.data[:n_sa].copy(),
            "pair_action": self._sa_action.data[:n_sa].copy(),
            "q": self._q.data[:n_sa].copy(),
            "edge_pair": self._e_sa.data[:n_e].copy(),
            "edge_dst": self._e_dst.data[:n_e].copy(),
            "edge_terminal": self._e_term.data[:n_e].copy(),
            "edge_count": self._e_count.data[:n_e].copy(),
            "edge_target_count": self._e_tcount.data[:n_e].copy(),
            "edge_reward_sum": self._e_rsum.data[:n_e].copy(),
            "last_residual": np.array(self.last_residual),
        }
        if self.embedding is not None:
            state.update({f"embedding.{k}": v for k, v in self.embedding.state_dict().items()})
        if self.action_embedding is not None:
            state.update({f"action_embedding.{k}": v for k, v in self.action_embedding.state_dict().items()})
        return state

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        """Replace this graph (config, embeddings included) by ``state`` from :meth:`state_dict`.

        A saved :class:`CallableEmbedding` cannot be rebuilt: keep one attached to this graph before loading.
        """
        fmt = _scalar(state, "format")
        if fmt == "shiftrl.TransitionGraph/1":
            # Version 1 did not record which transitions came from the target: guessing N_T would silently
            # change eq. 6, so refuse.
            raise ValueError(
                "state dict: format 'shiftrl.TransitionGraph/1' lacks 'edge_target_count' (the per-edge target "
                f"counts N_T of eq. 6's target override, format {_FORMAT!r}); rebuild the graph from its datasets"
            )
        if fmt != _FORMAT:
            raise ValueError(f"state dict: not a TransitionGraph state (format {fmt!r}, expected {_FORMAT!r})")
        from shiftrl.config import from_dict

        config = from_dict(GraphConfig, json.loads(str(_scalar(state, "config"))))
        emb_state = {k[10:]: v for k, v in state.items() if k.startswith("embedding.")}
        act_state = {k[17:]: v for k, v in state.items() if k.startswith("action_embedding.")}
        embedding = self.embedding
        if emb_state:
            if embedding is not None and _scalar(emb_state, "type") == embedding.state_dict()["type"].item():
                embedding.load_state_dict(emb_state)
            else:
                embedding = embedding_from_state_dict(emb_state)
        action_embedding = None
        if act_state:
            action_embedding = self.action_embedding or ActionEmbedding()
            action_embedding.load_state_dict(act_state)

        missing = [k for k in _STATE_ARRAYS if k not in state]
        if missing:
            raise KeyError(f"state dict: missing entries {missing}")
        self._reset(config, embedding, action_embedding)
        self._restore({k: np.asarray(state[k]) for k in _STATE_ARRAYS})
        self.last_residual = float(_scalar(state, "last_residual"))

    def _restore(self, s: Mapping[str, np.ndarray]) -> None:
        vkeys, akeys = s["vertex_keys"].astype(np.int64), s["action_keys"].astype(np.int64)
        pv, pa, q = s["pair_vertex"].astype(np.int64), s["pair_action"].astype(np.int64), s["q"].astype(np.float64)
        esa, edst = s["edge_pair"].astype(np.int64), s["edge_dst"].astype(np.int64)
        eterm, ecount, ersum = s["edge_terminal"].astype(bool), s["edge_count"].astype(np.int64), s["edge_reward_sum"]
        etcount = s["edge_target_count"].astype(np.int64)
        nv, n_sa, n_e = len(vkeys), len(pv), len(esa)
        edge_lengths = (len(edst), len(eterm), len(ecount), len(etcount), len(ersum))
        if not (len(pa) == len(q) == n_sa and all(m == n_e for m in edge_lengths)):
            raise ValueError("state dict: pair / edge columns have inconsistent lengths")
        bad = np.flatnonzero((ecount < 1) | (etcount < 0) | (etcount > ecount))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"state dict: edge {i} has count {int(ecount[i])} and target count {int(etcount[i])}; expected "
                "1 <= count and 0 <= target count <= count"
            )
        if (n_sa and (pv.max() >= nv or pa.max() >= len(akeys))) or (n_e and (esa.max() >= n_sa or edst.max() >= nv)):
            raise ValueError("state dict: an index points past the stored vertices / actions / pairs")
        if len(np.unique(vkeys)) != nv or len(np.unique(akeys)) != len(akeys):
            raise ValueError("state dict: vertex or action keys repeat")
        self._vertices.add(vkeys)
        self._actions.add(akeys)
        self._pairs.add((pv << 32) | pa)
        self._edges.add((esa << 32) | (edst << 1) | eterm.astype(np.int64))
        if self._pairs.n != n_sa or self._edges.n != n_e:
            raise ValueError("state dict: pairs or edges repeat")
        for col, values in (
            (self._sa_vertex, pv),
            (self._sa_action, pa),
            (self._q, q),
            (self._e_sa, esa),
            (self._e_dst, edst),
            (self._e_term, eterm),
            (self._e_count, ecount),
            (self._e_tcount, etcount),
            (self._e_rsum, ersum.astype(np.float64)),
        ):
            col.reserve(len(values))
            col.data[: len(values)] = values
        for vcol in (self._v_visits, self._v_value):
            vcol.reserve(nv)
        for pcount, ecounts in ((self._sa_count, ecount), (self._sa_tcount, etcount)):
            pcount.reserve(n_sa)
            pcount.data[:n_sa] = np.bincount(esa, weights=ecounts, minlength=n_sa).astype(np.int64)
        self._v_visits.data[:nv] = np.bincount(edst, weights=ecount, minlength=nv).astype(np.int64)
        self._n_transitions = int(ecount.sum())
        self._vertex_pairs.append(pv)
        self._pair_edges.append(esa)
        self._refresh_values(np.arange(nv, dtype=np.int64))

    @classmethod
    def from_state_dict(cls, state: Mapping[str, np.ndarray], embedding: Embedding | None = None) -> TransitionGraph:
        """A new graph from :meth:`state_dict` (pass ``embedding`` when the saved one is a callable)."""
        graph = cls(embedding=embedding)
        graph.load_state_dict(state)
        return graph

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Atomically write :meth:`state_dict` as a compressed ``.npz``."""
        return atomic_save_npz(path, **self.state_dict())

    @classmethod
    def load(cls, path: str | os.PathLike[str], embedding: Embedding | None = None) -> TransitionGraph:
        """Read a graph written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as npz:
            state = {k: npz[k] for k in npz.files}
        return cls.from_state_dict(state, embedding=embedding)


_FORMAT = "shiftrl.TransitionGraph/2"

_STATE_ARRAYS = (
    "vertex_keys",
    "action_keys",
    "pair_vertex",
    "pair_action",
    "q",
    "edge_pair",
    "edge_dst",
    "edge_terminal",
    "edge_count",
    "edge_target_count",
    "edge_reward_sum",
)


def _config_json(config: GraphConfig) -> str:
    from shiftrl.config import to_dict

    return json.dumps(to_dict(config), sort_keys=True)
