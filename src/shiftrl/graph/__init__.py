"""Transition graph over embedded states and its value iteration (paper §4.2, eq. 5–8, Algorithm 1 l. 5–11).

The graph ``G = (V, E)`` of eq. 5 has one vertex per state key ``φ(s)`` and one edge per distinct
``(φ(s), a, φ(s'), terminal)``. Each edge keeps its visit count ``N(s, a, s')``, the part ``N_T(s, a, s')`` of it
that came from the target domain, and the summed environment reward; each vertex keeps ``N(s)`` and the greedy
value ``V(s) = max_{a seen at s} Q(s, a)``; each state-action pair ``(s, a)`` that the data took keeps ``Q(s, a)``.
Actions never taken at ``s`` have no entry at all, which is the ``a': β_source(a'|s') > 0`` constraint of eq. 8 —
as printed they are never chosen and never bootstrapped from; ``GraphConfig.untried_value`` (a remedy the gridworld
presets use, docs/method.md "Safe collection") values them by a stated prior instead.

One file per concept:

* :mod:`shiftrl.graph.equations` — eq. 6–8 as pure functions (hold it beside the paper);
* :mod:`shiftrl.graph.config` — :class:`GraphConfig`;
* :mod:`shiftrl.graph.embeddings` — φ for states and actions;
* :mod:`shiftrl.graph.storage` — the growable numpy columns, key indexes and adjacency lists;
* :mod:`shiftrl.graph.transition_graph` — :class:`TransitionGraph`, which joins them.

Pure functions, one per equation:

* :func:`empirical_dynamics` — eq. 6, ``p̂(s'|s,a) = N(s,a,s') / Σ_s' N(s,a,s')``;
* :func:`empirical_dynamics_target_first` — eq. 6 from the target counts alone wherever the target data tried
  ``(s, a)`` (``GraphConfig.target_overrides_source``);
* :func:`intrinsic_reward` — eq. 7, ``r_int = √(Σ_s N(s)) / (1 + N(s))``;
* :func:`bellman_backup` — eq. 8, ``Q(s,a) = Σ_s' p̂ [r̂ + γ · V(s')]`` with no bootstrap through terminal edges;
* :func:`state_values` — the ``max_{a': β(a'|s') > 0} Q(s', a')`` of eq. 8;
* :func:`state_values_untried` — that max with untried actions at the prior ``GraphConfig.untried_value``;
* :func:`pair_evidence`, :func:`pair_outcomes` — how many transitions and outcomes p̂ of a pair rests on
  (``GraphConfig.min_evidence``);
* :func:`good_turing_coverage` — the Good–Turing share of a pair's next outcomes that p̂ has already seen
  (``GraphConfig.policy_support_when = "coverage"``);
* :func:`outcome_concentration`, :func:`dirichlet_coverage` — that share pooled over the pairs by a Dirichlet
  process (``GraphConfig.policy_support_when = "dirichlet"``);
* :func:`self_loop_backup` — eq. 8 solved exactly for a pair that loops back to its own state
  (``GraphConfig.exact_self_loops``).

:class:`TransitionGraph` stores everything in growable numpy columns (amortised O(1) ``add``, vectorised
``add_many``) and offers three ways to run eq. 8: :meth:`~TransitionGraph.solve` (full synchronous sweeps as one
sparse mat-vec each), :meth:`~TransitionGraph.update_sampled` (the experience-replay-style batch of Alg. 1 l. 23)
and :meth:`~TransitionGraph.update_episode` (one reverse sweep along a finished episode, as EBU does).

The embeddings ``φ`` (:class:`IdentityEmbedding`, :class:`KBinsEmbedding`, :class:`CallableEmbedding`) map
observation batches to int64 keys; :class:`ActionEmbedding` K-bins continuous actions the same way ("merge
similar actions and states") and maps a chosen key back to a real action (the mean data action of that bin).
"""

from shiftrl.graph.config import SAFE_COLLECTION, BinsStrategy, GraphConfig
from shiftrl.graph.embeddings import (
    ActionEmbedding,
    CallableEmbedding,
    Embedding,
    IdentityEmbedding,
    KBinsEmbedding,
    ProjectionEmbedding,
    embedding_from_state_dict,
    make_action_embedding,
    make_embedding,
)
from shiftrl.graph.equations import (
    bellman_backup,
    dirichlet_coverage,
    empirical_dynamics,
    empirical_dynamics_target_first,
    good_turing_coverage,
    intrinsic_reward,
    outcome_concentration,
    pair_evidence,
    pair_outcomes,
    self_loop_backup,
    state_values,
    state_values_untried,
)
from shiftrl.graph.transition_graph import GraphBuildInfo, SupportsProbTarget, TransitionGraph

__all__ = [
    "SAFE_COLLECTION",
    "ActionEmbedding",
    "BinsStrategy",
    "CallableEmbedding",
    "Embedding",
    "GraphBuildInfo",
    "GraphConfig",
    "IdentityEmbedding",
    "KBinsEmbedding",
    "ProjectionEmbedding",
    "SupportsProbTarget",
    "TransitionGraph",
    "bellman_backup",
    "dirichlet_coverage",
    "embedding_from_state_dict",
    "empirical_dynamics",
    "empirical_dynamics_target_first",
    "good_turing_coverage",
    "intrinsic_reward",
    "make_action_embedding",
    "make_embedding",
    "outcome_concentration",
    "pair_evidence",
    "pair_outcomes",
    "self_loop_backup",
    "state_values",
    "state_values_untried",
]
