"""GraphConfig: the hyper-parameters of the transition graph, its value iteration and the safe-collection remedies."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

__all__ = ["SAFE_COLLECTION", "BinsStrategy", "GraphConfig"]

BinsStrategy = Literal["uniform", "quantile", "kmeans"]
"""scikit-learn KBinsDiscretizer strategies."""


@dataclass(frozen=True)
class GraphConfig:
    """Hyper-parameters of the transition graph and its value iteration (paper §4.2)."""

    eta: float = 0.5
    """Threshold η on q_SAS(target|s,a,s'): a source transition enters the graph only if it is strictly above η
    (Algorithm 1, line 7)."""

    alpha: float = 0.01
    """Weight α of the count-based intrinsic reward in r̂ = r_env + α·r_int (eq. 7). The paper gives no value;
    r_int is √(#transitions)/(1+N(s')), i.e. ~150 for a once-visited state among 100k, so α must be small."""

    intrinsic_when: Literal["always", "stochastic"] = "always"
    """When eq. 7's count bonus is paid. ``"always"`` (the default): eq. 7 as printed. ``"stochastic"``: only while
    the graph's p̂ gives some pair two or more outcomes (:meth:`~shiftrl.graph.TransitionGraph.looks_stochastic`,
    the gate of ``min_evidence_when``); in a graph where every pair has one outcome, r̂ = r_env. Why: where every
    recorded pair has a single outcome, a visited pair's outcome is known, and visiting its state again teaches
    nothing; what is unknown is the untried actions, which ``untried_value`` values. The bonus then pays the agent
    to walk back into rarely visited but fully known places — on the ``comb`` layout, dead-end teeth near S — and
    at ``α·√(ΣN)/(1 + N)`` ≈ 3.3/(1 + N) per step with 110k transitions it outweighs the −0.1 step cost and every
    untried action (``ours`` at α = 0.01 never got past column 25 of 33 on seed 0; with no bonus the graph tried
    every reachable pair in two iterations and found the goal; docs/method.md, "No count bonus where p̂ has no
    noise")."""

    gamma: float = 0.99
    """Discount γ of the graph's value iteration (eq. 8); strictly below 1 so cycles converge."""

    target_overrides_source: bool = True
    """Eq. 6 per (s, a): if the target data holds any transition of (φ(s), a), p̂ uses only the target counts
    N_T(s,a,s')/N_T(s,a); otherwise all counts (eq. 6 as printed). False: eq. 6 as printed everywhere. Why: the η
    filter admits source transitions the classifier wrongly believes; where the target has tried (s, a), its own
    outcome is the evidence."""

    self_loop_bonus: bool = True
    """Pay eq. 7's count bonus also on edges with φ(s') = φ(s) (True, the default: eq. 7 as printed). False: a
    transition that stays where it is — a collision that changes nothing — earns no novelty (issue 14's remedy,
    part of :data:`SAFE_COLLECTION`, which the gridworld presets use). Why: value iteration
    turns the bonus of a rarely visited state s into ≈ α·r_int(s)/(1 − γ) for an action that loops at s
    (bumping into a wall), so the greedy graph policy repeats the bump until the count catches up (gridworld paper
    preset, ours: 54.2 → 32.4 collisions, same score; highway quick: within seed noise — docs/results*.md)."""

    leaf_value: float = 0.0
    """V(s') bootstrapped from a non-terminal edge into a vertex with no recorded action (a state the data reached
    but never left): 0 is the paper's Q initialisation; a positive value makes the frontier optimistic."""

    untried_value: float | None = None
    """Q of an action that the graph knows (recorded at some vertex) but that was never taken at this vertex: an
    edge to an unknown outcome, with this stated prior as its value, entering eq. 8's max and the greedy choice
    (ties go to recorded actions). None (the default): eq. 8 as printed (max over recorded actions only; an
    untried action is never chosen); 0.0 in :data:`SAFE_COLLECTION`, which the gridworld presets use. Why: when
    the only recorded action at a state bumps into a wall, eq. 8 as printed repeats it
    until the episode ends (maze seed 1: 3,045 collisions at one cell); with a prior, the graph tries another
    action once every recorded one is worth less, and each untried (s, a) can be tried at most once before it is
    recorded. 0 is the paper's initial Q and the leaf_value default: an unknown outcome is valued like a state the
    data never left."""

    min_evidence: int = 1
    """The graph acts at φ(s) only if p̂ of its greedy action rests on at least this many transitions
    (:func:`~shiftrl.graph.pair_evidence`: N_T(s, a) where the target tried the pair, else N(s, a)); where it
    rests on fewer, the learned policy acts, as at an unknown state (Algorithm 1, line 19). 1 (the default): any
    recorded action, Algorithm 1 as printed. Why: eq. 8's max over actions prefers the pair whose few samples
    happened to end well (an action tried twice without a crash beats one tried fifty times with one), and on a
    coarse φ those few samples come from other situations merged into the vertex (highway quick, seed 0: greedy
    pairs with N < 5 crashed 1.4–1.9% of the steps, the others 0.4%, the learned policy 0.3%;
    docs/method.md, "Deferring thin greedy choices"). Value iteration is unchanged; only who acts changes. An
    untried action chosen through untried_value is exempt: that is a deliberate try, not a noisy estimate."""

    min_evidence_when: Literal["always", "stochastic"] = "always"
    """When ``min_evidence`` applies. ``"always"`` (the default; ``ours-filtered-defer``). ``"stochastic"``:
    only while the graph's dynamics look stochastic, i.e. p̂ (eq. 6, as the graph uses it) gives at least one pair
    two or more outcomes (:func:`~shiftrl.graph.pair_outcomes`); in a graph where every pair has a single outcome,
    min_evidence is 1. Why: the threshold guards against the winner's curse of a max over noisy p̂. Where the data
    show no noise at all (deterministic dynamics and a φ that separates states, as in the gridworld), one
    transition is the whole of p̂ and there is no curse; deferring there only hands the state to a learned policy
    that may be worse — on the gridworld paper layout the learned policy of iteration 1 bumps into walls the graph
    knows (ours-filtered-defer: 13.0 collisions, ours: 0; docs/method.md, "Deferring thin greedy choices")."""

    policy_support: float = 0.0
    """The graph acts at φ(s) only with an action the learned policy supports there: π(a|s) ≥ policy_support / |A|
    (:func:`~shiftrl.behaviour.policy_supports`); where the learned policy gives the graph's greedy action less
    probability, the learned policy acts, as at an unknown state (Algorithm 1, line 19). 0 (the default): no such
    check, Algorithm 1 as printed. 1: the action must be at least as likely under π as under a uniform choice — the
    policy must not actively disfavour it. Discrete actions only (a density has no scale-free threshold). Why: a
    vertex of a coarse φ merges situations, and its p̂ is the average over them; the graph then picks the action
    that is safest on average, while the learned policy, which sees the whole observation, knows which action is
    unsafe in this one (highway paper preset: a graph step crashed 2.7 times as often as a learned-policy step at
    every evidence level, so min_evidence cannot remove it; docs/method.md, "Leaving to the learned policy what it
    does not support"). Value iteration is unchanged; only who acts changes."""

    policy_support_when: Literal["always", "stochastic", "coverage", "dirichlet"] = "always"
    """When ``policy_support`` applies: ``"always"`` or, as for ``min_evidence_when``, only while p̂ gives some pair
    two or more outcomes (:meth:`~shiftrl.graph.TransitionGraph.looks_stochastic`). Why ``"stochastic"``: a pair
    with two outcomes is the data's evidence that φ merges situations (or that the world is noisy); where every
    pair has one outcome, the vertex's statistics are the state's own and the graph knows walls the learned policy
    may not (gridworld, iteration 1).

    ``"coverage"``: per step and per greedy pair, in proportion to what its p̂ has not seen. The graph's greedy
    pair ``(φ(s), a*)`` acts with probability ``c + (1 − c)·s`` and the learned policy otherwise, where ``c`` is the
    Good–Turing coverage of the pair's outcomes (:func:`~shiftrl.graph.good_turing_coverage` on its counts
    N(s, a, s'), source and target) and ``s`` is 1 if the learned policy supports ``a*`` (the ``policy_support``
    test, which must then be > 0), else 0; the draw is from the behaviour policy's seeded rng. An untried action
    chosen through ``untried_value`` is exempt (``c = 1``), as from ``min_evidence``. Why: ``"stochastic"`` is one
    flag for the whole graph, and on K-bins of a continuous state some pair always shows two outcomes, so the veto
    then applies everywhere, also where p̂ is well covered (docs/method.md, "A robust choice of the correction,
    and a graph that acts by its p̂'s coverage"). A value of this field rather than a new field, so that no
    committed run's config, and hence no run id, changes.

    ``"dirichlet"``: as ``"coverage"``, with ``c = N/(N + α̂)`` (:func:`~shiftrl.graph.dirichlet_coverage`), where
    α̂ is the concentration of a Dirichlet process fitted to every pair's outcomes under p̂ when the collection's
    behaviour policy is built (:meth:`~shiftrl.graph.TransitionGraph.outcome_concentration`). Why: Good–Turing
    gives a pair seen once ``c = 0`` whatever the rest of the graph shows, so in a deterministic graph the
    frontier, where the data stop, is left to the learned policy; the pooled estimate is ``c = 1`` there (α̂ = 0)
    and stays below 1 for a pair seen once where the graph's repeated pairs often show new outcomes (docs/method.md,
    "The graph's coverage pooled over its pairs")."""

    exact_self_loops: bool = False
    """How the incremental updates of eq. 8 (the step's pair, the sampled batch of Algorithm 1 line 23, the
    episode's reverse sweep) back up a pair with an edge back to its own state. False (the default): the plain
    backup as printed, ``Q ← Σ p̂ [r̂ + γ V(s')]`` with the stored ``V(s) = max Q``. True: that pair's own equation
    solved exactly given the state's other actions (:func:`~shiftrl.graph.self_loop_backup`); the full solve and
    its fixed point are unchanged. Why: when the count bonus of the cells around a wall is used up, the stored
    ``V(s)`` is the stale value of the bump itself, and the plain backup lowers it by only ~1% per bump, so the
    greedy graph bumps 5–10 times in a row before moving on (gridworld paper layout, seed 3: 115 collisions, all of
    them at target-confirmed self-loops; docs/method.md, "Safe collection")."""

    backup_before_acting: bool = False
    """Back up the recorded actions of each state the graph is about to act at (eq. 8, with
    ``exact_self_loops`` if set) just before the greedy choice of Algorithm 1 line 17. False (the default):
    act on the stored Q, as printed. True: act on Q one backup fresher; a pair whose successors' values fell since
    its last update (the count bonus there was collected meanwhile) is not chosen on its stale value. Costs one
    batch backup of a handful of pairs per step."""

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

    action_phi: Literal["kbins", "pca"] = "kbins"
    """How the continuous-action embedding merges similar actions (Box action spaces only). ``"kbins"`` (the
    default): ``action_n_bins`` bins per action dimension, the paper's K-bins. ``"pca"``: ``action_n_bins`` bins
    on each of the first ``action_phi_components`` principal components of the standardised actions
    (:class:`~shiftrl.graph.ProjectionEmbedding`). Why: K-bins on every dimension has K^act_dim cells (729 for
    HalfCheetah's 6 at K = 3), so at a vertex most recorded actions rest on one or two transitions; eq. 8's max
    then picks a thin pair and ``min_evidence`` defers nearly every step to the learned policy (MuJoCo quick
    preset: graph hit rate 0.017; docs/method.md, "A φ for continuous actions")."""

    action_phi_components: int = 2
    """Principal components of the actions binned by ``action_phi = "pca"``."""

    random_state: int = 0
    """Seed of the K-bins fits (quantile subsampling, k-means initialisation)."""

    def __post_init__(self) -> None:
        checks: list[tuple[str, bool, str]] = [
            ("eta", 0.0 <= self.eta < 1.0, "a probability in [0, 1)"),
            ("alpha", math.isfinite(self.alpha) and self.alpha >= 0.0, "a finite value >= 0"),
            ("gamma", 0.0 <= self.gamma < 1.0, "a discount in [0, 1)"),
            ("intrinsic_when", self.intrinsic_when in ("always", "stochastic"), "'always' or 'stochastic'"),
            ("target_overrides_source", isinstance(self.target_overrides_source, bool), "a bool"),
            ("self_loop_bonus", isinstance(self.self_loop_bonus, bool), "a bool"),
            ("exact_self_loops", isinstance(self.exact_self_loops, bool), "a bool"),
            ("backup_before_acting", isinstance(self.backup_before_acting, bool), "a bool"),
            ("leaf_value", math.isfinite(self.leaf_value), "a finite value"),
            (
                "untried_value",
                self.untried_value is None
                or (not isinstance(self.untried_value, bool) and math.isfinite(self.untried_value)),
                "None or a finite value",
            ),
            (
                "min_evidence",
                isinstance(self.min_evidence, int)
                and not isinstance(self.min_evidence, bool)
                and self.min_evidence >= 1,
                "an integer >= 1",
            ),
            ("min_evidence_when", self.min_evidence_when in ("always", "stochastic"), "'always' or 'stochastic'"),
            (
                "policy_support",
                not isinstance(self.policy_support, bool)
                and isinstance(self.policy_support, (int, float))
                and math.isfinite(self.policy_support)
                and self.policy_support >= 0.0,
                "a finite value >= 0",
            ),
            (
                "policy_support_when",
                self.policy_support_when in ("always", "stochastic", "coverage", "dirichlet"),
                "'always', 'stochastic', 'coverage' or 'dirichlet'",
            ),
            ("action_phi", self.action_phi in ("kbins", "pca"), "'kbins' or 'pca'"),
            (
                "action_phi_components",
                isinstance(self.action_phi_components, int)
                and not isinstance(self.action_phi_components, bool)
                and self.action_phi_components >= 1,
                "an integer >= 1",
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
        if self.policy_support_when in ("coverage", "dirichlet") and self.policy_support == 0:
            raise ValueError(
                f"GraphConfig.policy_support: expected a value > 0 with policy_support_when = "
                f"{self.policy_support_when!r} (its test is s), got {self.policy_support!r}"
            )
        if self.bins_features is not None:
            if len(self.bins_features) == 0 or any(i < 0 for i in self.bins_features):
                raise ValueError(
                    f"GraphConfig.bins_features: expected None or non-empty non-negative indices, "
                    f"got {self.bins_features!r}"
                )
            if len(set(self.bins_features)) != len(self.bins_features):
                raise ValueError(f"GraphConfig.bins_features: indices repeat in {self.bins_features!r}")


SAFE_COLLECTION: Mapping[str, Any] = MappingProxyType(
    {
        "untried_value": 0.0,
        "self_loop_bonus": False,
        "exact_self_loops": True,
        "backup_before_acting": True,
        "intrinsic_when": "stochastic",
    }
)
"""The safe-collection remedies of docs/method.md as :class:`GraphConfig` overrides (``replace(cfg, **SAFE_COLLECTION)``).

The gridworld presets use them (chosen on the shipped layouts paper, detour, disjoint and maze, and
``intrinsic_when`` on all five with comb: docs/method.md, "Safe collection"). ``GraphConfig()`` itself
keeps eq. 7, eq. 8 and Algorithm 1 as printed, so that a stored config that predates a field means what it meant
when it ran; the highway presets keep them as printed too: on highway's quick preset the remedies changed nothing
measurable, and they were not run at its paper preset (docs/method.md, "Safe collection")."""
