"""TransitionGraph: the graph of eq. 5 with Q(s, a) solved by eq. 8 (paper §4.2, Algorithm 1 lines 5–11, 22–23).

It stores everything in growable numpy columns (amortised O(1) ``add``, vectorised ``add_many``) and offers three
ways to run eq. 8: :meth:`~TransitionGraph.solve` (full synchronous sweeps as one sparse mat-vec each),
:meth:`~TransitionGraph.update_sampled` (the experience-replay-style batch of Alg. 1 l. 23) and
:meth:`~TransitionGraph.update_episode` (one reverse sweep along a finished episode, as EBU does). The maths is in
:mod:`shiftrl.graph.equations`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

import numpy as np

from shiftrl._io import atomic_save_npz
from shiftrl.correction_maths import relative_eta
from shiftrl.graph.config import GraphConfig
from shiftrl.graph.embeddings import (
    ActionEmbedding,
    Embedding,
    _scalar,
    embedding_from_state_dict,
    make_action_embedding,
    make_embedding,
)
from shiftrl.graph.equations import (
    _target_first_ratio,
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
from shiftrl.graph.storage import _LOW32, _MAX_ID, _Adjacency, _as_int64, _Column, _KeyIndex

if TYPE_CHECKING:
    from shiftrl.data import TransitionDataset

__all__ = ["GraphBuildInfo", "SupportsProbTarget", "TransitionGraph"]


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
    eta: float | None = None
    """The η the filter used (after ``keep_at_least``); None without a classifier."""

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
        # looks_stochastic(), kept incrementally: per pair the number of outcomes p̂ gives positive probability, as
        # of the last check; which pairs changed since; and how many pairs have two or more.
        self._sa_outcomes = _Column(np.int64)
        self._sa_changed = _Column(np.bool_, fill=False)
        self._n_stochastic_pairs = 0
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

    def looks_stochastic(self) -> bool:
        """Whether p̂ (eq. 6 as this graph uses it) gives some recorded pair two or more outcomes.

        False for a graph of deterministic dynamics under a φ that separates states, however few transitions
        each pair rests on; ``GraphConfig.min_evidence_when = "stochastic"`` applies ``min_evidence`` only when
        True. Incremental: only the pairs that gained a transition since the last call are recounted.
        """
        changed = np.flatnonzero(self._sa_changed.data[: self.n_pairs])
        if changed.size:
            owner, edges = self._pair_edges.children(changed)
            outcomes = pair_outcomes(self._edge_probs(edges, changed[owner]), owner, len(changed))
            before = self._sa_outcomes.data[changed]
            self._n_stochastic_pairs += int((outcomes >= 2).sum()) - int((before >= 2).sum())
            self._sa_outcomes.data[changed] = outcomes
            self._sa_changed.data[changed] = False
        return self._n_stochastic_pairs > 0

    def rule_applies(self, when: Literal["always", "stochastic"]) -> bool:
        """Whether a rule gated by a ``GraphConfig.*_when`` value applies now: ``"always"``, or ``"stochastic"`` only
        while :meth:`looks_stochastic` (``min_evidence_when``, ``policy_support_when``, ``intrinsic_when``)."""
        return when == "always" or self.looks_stochastic()

    def greedy_actions(self, keys: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``argmax`` of Q over the recorded actions at each key (Algorithm 1, line 17), ties broken by ``rng``.

        Returns:
            ``(actions, found)``: int64 action keys ``(B,)`` (0 where not found) and bool ``(B,)``, False where
            the key is not a vertex or has no recorded action, or where the greedy action's p̂ rests on fewer
            than ``config.min_evidence`` transitions (the learned policy must act there; with
            ``config.min_evidence_when == "stochastic"``, only while :meth:`looks_stochastic`).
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
        if self.config.min_evidence > 1 and self.rule_applies(self.config.min_evidence_when):
            # GraphConfig.min_evidence: a greedy pair whose p̂ rests on too few transitions leaves the state to the
            # learned policy (found False), as an unknown state would; an untried pick below overrides this.
            evidence = pair_evidence(
                self._sa_count.data[winners], self._sa_tcount.data[winners], self.config.target_overrides_source
            )
            weak = hit_rows[evidence < self.config.min_evidence]
            found[weak] = False
            actions[weak] = 0
        u = self.config.untried_value
        if u is not None:
            # The remedy (GraphConfig.untried_value): where every recorded action is worth less than the prior of
            # an untried one, try one of those, uniformly (ties with a recorded action keep the recorded one).
            n_act = self._actions.n
            n_rec = np.bincount(owner, minlength=len(rows))
            # Rows whose vertex has no recorded action stay with the learned policy (found is False there).
            explore = np.flatnonzero((n_rec > 0) & (n_rec < n_act) & (u > best + self.config.tie_tolerance))
            if explore.size:
                recorded = np.zeros((len(rows), n_act), dtype=bool)
                recorded[owner, self._sa_action.data[pairs]] = True
                pick = rng.random((len(explore), n_act))
                pick[recorded[explore]] = -1.0
                actions[rows[explore]] = self._actions.keys[np.argmax(pick, axis=1)]
                found[rows[explore]] = True  # a deliberate try is exempt from min_evidence
        return actions, found

    def pair_coverage(self, keys: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Good–Turing coverage ``1 − n₁/N`` of each ``(φ(s), a)``'s outcomes, float64 ``(B,)`` (NaN where the
        pair is not recorded); :func:`~shiftrl.graph.good_turing_coverage`.

        ``N`` and ``n₁`` are over all the pair's transitions, source and target (the counts ``N(s, a, s')``):
        the question is whether the outcomes seen so far cover the next one, and with the target override a
        pair the target tried once keeps the source's evidence of where it leads. Computed on demand from the
        stored edge counts of the asked pairs only (one gather of their edges), so building the graph costs
        nothing more and only ``policy_support_when = "coverage"`` pays.
        """
        sa = self._lookup_pairs(keys, actions)[2]
        out = np.full(len(sa), np.nan)
        rows = np.flatnonzero(sa >= 0)
        if rows.size:
            owner, edges = self._pair_edges.children(sa[rows])
            singles = np.bincount(owner, weights=self._e_count.data[edges] == 1, minlength=len(rows))
            out[rows] = good_turing_coverage(self._sa_count.data[sa[rows]], singles.astype(np.int64))
        return out

    def outcome_concentration(self) -> float:
        """α̂ of a Dirichlet process fitted to every recorded pair's outcomes under p̂ as this graph uses it
        (:func:`~shiftrl.graph.outcome_concentration`).

        Each pair contributes the transitions p̂ rests on and the outcomes p̂ gives positive probability
        (:func:`~shiftrl.graph.pair_evidence`, :func:`~shiftrl.graph.pair_outcomes`): with the target override,
        the target's where the target tried the pair. So α̂ = 0 exactly where :meth:`looks_stochastic` is False, a
        pair the target contradicts included, and α̂ measures how often the dynamics p̂ stands for give a
        repeated pair a new outcome.
        """
        p = self.n_pairs
        if p == 0:
            return 0.0
        pairs = np.arange(p, dtype=np.int64)
        owner, edges = self._pair_edges.children(pairs)
        outcomes = pair_outcomes(self._edge_probs(edges, owner), owner, p)
        evidence = pair_evidence(self._sa_count.data[:p], self._sa_tcount.data[:p], self.config.target_overrides_source)
        return outcome_concentration(evidence, outcomes)

    def pair_dirichlet_coverage(self, keys: np.ndarray, actions: np.ndarray, concentration: float) -> np.ndarray:
        """:func:`~shiftrl.graph.dirichlet_coverage` ``N/(N + α)`` of each ``(φ(s), a)``, float64 ``(B,)`` (NaN where
        the pair is not recorded). ``N`` is the transitions p̂ rests on (:func:`~shiftrl.graph.pair_evidence`) and
        ``concentration`` is α, usually :meth:`outcome_concentration`."""
        sa = self._lookup_pairs(keys, actions)[2]
        out = np.full(len(sa), np.nan)
        rows = np.flatnonzero(sa >= 0)
        if rows.size:
            pairs = sa[rows]
            evidence = pair_evidence(
                self._sa_count.data[pairs], self._sa_tcount.data[pairs], self.config.target_overrides_source
            )
            out[rows] = dirichlet_coverage(evidence, concentration)
        return out

    def has_pairs(self, keys: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Whether each ``(φ(s), a)`` is a recorded pair of the graph, bool ``(B,)``."""
        out: np.ndarray = self._lookup_pairs(keys, actions)[2] >= 0
        return out

    def _lookup_pairs(self, keys: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Checked int64 keys and actions and each pair's id (−1 where ``(φ(s), a)`` is not recorded)."""
        k = _as_int64("keys", keys)
        a = _as_int64("actions", actions)
        if a.shape != k.shape:
            raise ValueError(f"actions: expected shape {k.shape} (as keys), got {a.shape}")
        v = self._vertices.lookup(k)
        aid = self._actions.lookup(a)
        sa = np.where((v >= 0) & (aid >= 0), self._pairs.lookup((np.maximum(v, 0) << 32) | np.maximum(aid, 0)), -1)
        return k, a, sa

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
            for pcol in (
                self._sa_vertex,
                self._sa_action,
                self._sa_count,
                self._sa_tcount,
                self._q,
                self._sa_outcomes,
                self._sa_changed,
            ):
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
        self._sa_changed.data[sa] = True
        if self.config.untried_value is not None and n_actions_before and self._actions.n > n_actions_before:
            # A new action is untried at every other vertex: every V may rise to the prior.
            self._refresh_values(np.arange(self.n_vertices, dtype=np.int64))
        elif self._pairs.n > n_pairs_before:
            self._refresh_values(np.unique(self._sa_vertex.data[n_pairs_before : self._pairs.n]))

    # ---------------------------------------------------------------- eq. 6–8 on the stored graph
    def _edge_rewards(self, edges: np.ndarray) -> np.ndarray:
        """``r̂`` (eq. 7) of the given edges from the current counts (no bonus on self-loops if so configured)."""
        mean_env: np.ndarray = self._e_rsum.data[edges] / self._e_count.data[edges]
        if not self.rule_applies(self.config.intrinsic_when):
            return mean_env  # GraphConfig.intrinsic_when: a graph with one outcome per pair pays no novelty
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

    def _loop_parts(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(c, p_self)`` of :func:`self_loop_backup` for ``pairs``: eq. 8 with their non-terminal edges back to
        their own vertex left out of the bootstrap, and those edges' total ``p̂`` (0 for a pair that does not loop)."""
        owner, edges = self._pair_edges.children(pairs)
        prob = self._edge_probs(edges, pairs[owner])  # eq. 6 on the gathered edges
        dst, term = self._e_dst.data[edges], self._e_term.data[edges]
        loop = ~term & (dst == self._sa_vertex.data[pairs[owner]])
        base = bellman_backup(
            self._v_value.data, owner, dst, prob, self._edge_rewards(edges), term | loop, self.config.gamma, len(pairs)
        )
        return base, np.bincount(owner, weights=prob * loop, minlength=len(pairs))

    def _solve_loops(self, vertices: np.ndarray) -> None:
        """``GraphConfig.exact_self_loops``: every looping pair at ``vertices`` (unique int64) set by
        :func:`self_loop_backup` from the stored ``Q`` of the vertex's other actions; ``V`` is refreshed after."""
        owner, pairs = self._vertex_pairs.children(vertices)
        base, p_self = self._loop_parts(pairs)
        loops = p_self > 0
        others = np.full(len(vertices), -np.inf)
        np.maximum.at(others, owner[~loops], self._q.data[pairs[~loops]])
        floor = self._untried_floor(np.bincount(owner, minlength=len(vertices)))
        if floor is not None:
            others = np.maximum(others, floor)
        self._q.data[pairs[loops]] = self_loop_backup(
            base[loops], p_self[loops], owner[loops], others, self.config.gamma
        )

    def _backup_pairs(self, pairs: np.ndarray) -> None:
        """One synchronous eq. 8 backup of ``pairs`` (unique int64), then their vertices' ``V``.

        With ``GraphConfig.exact_self_loops`` the pairs that loop are solved after the others, together with the
        looping pairs of the same vertices (:meth:`_solve_loops`), so they see their siblings' new values.
        """
        if self.config.exact_self_loops:
            base, p_self = self._loop_parts(pairs)
            straight = p_self == 0
            self._q.data[pairs[straight]] = base[straight]
            if not straight.all():
                self._solve_loops(np.unique(self._sa_vertex.data[pairs[~straight]]))
            self._refresh_values(np.unique(self._sa_vertex.data[pairs]))
            return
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

    def backup_vertices(self, keys: np.ndarray) -> None:
        """One synchronous eq. 8 backup of every recorded action at the given keys' vertices (unknown keys are
        skipped) — ``GraphConfig.backup_before_acting`` calls it just before the greedy choice."""
        v = self._vertices.lookup(_as_int64("keys", keys))
        v = np.unique(v[v >= 0])
        if v.size:
            _, pairs = self._vertex_pairs.children(v)
            if pairs.size:
                self._backup_pairs(pairs)

    def _pair_ids(self, keys: np.ndarray, actions: np.ndarray) -> np.ndarray:
        k, a, sa = self._lookup_pairs(keys, actions)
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
        exact = self.config.exact_self_loops
        if exact:
            # Self-loop edges are solved by _solve_loops (see _backup_pairs); they do not bootstrap here.
            loop = (boot > 0) & (dst == self._sa_vertex.data[uniq[owner]])
            loops = np.bincount(owner, weights=prob * loop, minlength=len(uniq)) > 0  # (len(uniq),) p_self > 0
            boot = np.where(loop, 0.0, boot)
        for j in inv[::-1].tolist():
            lo, hi = bounds[j], bounds[j + 1]
            w = vinv[j]
            if exact and loops[j]:
                self._solve_loops(verts[w : w + 1])
            else:
                q[uniq[j]] = float(np.sum(prob[lo:hi] * (reward[lo:hi] + boot[lo:hi] * values[dst[lo:hi]])))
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
        keep_at_least: float | None = None,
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
            keep_at_least: ξ_g ∈ (0, 1]: lower η to the relative η of :func:`shiftrl.correction_maths.relative_eta`, so
                that at least this share of the source transitions passes (None: η as given, Algorithm 1 line 7).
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
            if keep_at_least is not None:
                eta = relative_eta(prob, eta, keep_at_least)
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
            eta=None if classifier is None else eta,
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
        for scol in (self._sa_outcomes, self._sa_changed):
            scol.reserve(n_sa)
        self._sa_changed.data[:n_sa] = True  # looks_stochastic() counts every loaded pair on its first call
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
