"""Graph-enhanced behaviour policy for target-domain data collection (paper §4.2, Algorithm 1, lines 13–24).

At a state whose key ``φ(s)`` is a vertex of the transition graph with at least one recorded action, the policy
acts greedily on the graph's ``Q`` over those recorded actions only (line 17) — an action the data never took
there is never tried, which is what makes collection safe. Anywhere else the learned policy acts (line 19).
Every executed transition is added to the graph (line 22), a sampled batch of pairs is backed up after every
step (line 23), and a finished episode gets one reverse sweep (EBU-style) so a sparse final reward reaches its
first state at once.

The policy follows the ``shiftrl.data`` Policy protocol: ``policy(observations)`` maps a batch ``(B, ...)`` to
actions, and :meth:`GraphBehaviourPolicy.observe` takes the batched transition ``collect`` just executed. With a
vector environment each sub-environment's episode is tracked separately.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shiftrl.graph import ActionEmbedding, Embedding, TransitionGraph

__all__ = ["BehaviourConfig", "GraphBehaviourPolicy", "density_supports", "policy_supports"]


def policy_supports(probabilities: np.ndarray, actions: np.ndarray, support: float) -> np.ndarray:
    """Whether the learned policy supports each action: ``π(a_i | s_i) ≥ support / |A|`` (``GraphConfig.policy_support``).

    Not a paper equation: the check by which the graph leaves a state to the learned policy when that policy gives
    the graph's greedy action less than ``support`` times a uniform choice's probability.

    Args:
        probabilities: ``(B, |A|)`` rows of π(·|s), each a distribution.
        actions: ``(B,)`` integer column indices into ``probabilities``.
        support: the threshold relative to uniform, ``0 <= support <= |A|`` (0 supports every action).

    Returns:
        bool ``(B,)``.
    """
    p = np.asarray(probabilities)
    a = np.asarray(actions)
    if p.ndim != 2 or p.shape[1] < 1 or p.dtype.kind != "f":
        raise ValueError(
            f"policy_supports: expected float probabilities of shape (B, n_actions), got {p.dtype} {p.shape}"
        )
    if a.shape != (len(p),) or a.dtype.kind not in "iu":
        raise ValueError(f"policy_supports: expected {len(p)} integer actions (one per row), got {a.dtype} {a.shape}")
    if not np.isfinite(p).all():
        row = int(np.flatnonzero(~np.isfinite(p).all(axis=1))[0])
        raise ValueError(f"policy_supports: probabilities[{row}] contains NaN/inf")
    n = p.shape[1]
    if not (math.isfinite(support) and 0.0 <= support <= n):
        raise ValueError(f"policy_supports: support must be in [0, {n}] for {n} actions, got {support!r}")
    if len(a) and (a.min() < 0 or a.max() >= n):
        bad = int(np.flatnonzero((a < 0) | (a >= n))[0])
        raise ValueError(f"policy_supports: actions[{bad}] = {int(a[bad])} is not a column of {n} actions")
    chosen = p[np.arange(len(p)), a]  # (B,) π(a_i | s_i)
    out: np.ndarray = chosen >= support / n
    return out


def density_supports(log_density: np.ndarray, act_dim: int, support: float) -> np.ndarray:
    """Continuous actions: whether ``π(a_i|s_i) ≥ support × 2^−D``, the density of a uniform choice in [-1, 1]^D.

    The counterpart of :func:`policy_supports` for a Box: the learned policy supports an action when it gives it at
    least ``support`` times the density of a uniform choice (``log_density`` is log π in the tanh policy's unit
    box, :meth:`~shiftrl.learners.common.LearnerBase.action_log_density`, where the uniform density is 2^−D
    whatever the Box's bounds). ``support = 0`` supports every action.

    Args:
        log_density: ``(B,)`` log π(a_i | s_i).
        act_dim: D, the action dimension.
        support: the threshold relative to uniform, ``>= 0``.

    Returns:
        bool ``(B,)``.
    """
    d = np.asarray(log_density, dtype=np.float64)
    if d.ndim != 1:
        raise ValueError(f"density_supports: expected log densities of shape (B,), got {d.shape}")
    if np.isnan(d).any():
        raise ValueError(f"density_supports: log_density[{int(np.flatnonzero(np.isnan(d))[0])}] is NaN")
    if isinstance(act_dim, bool) or not isinstance(act_dim, int) or act_dim < 1:
        raise ValueError(f"density_supports: act_dim must be a positive int, got {act_dim!r}")
    if not (math.isfinite(support) and support >= 0.0):
        raise ValueError(f"density_supports: support must be a finite value >= 0, got {support!r}")
    if support == 0.0:
        return np.ones(len(d), dtype=bool)
    out: np.ndarray = d >= math.log(support) - act_dim * math.log(2.0)
    return out


@dataclass(frozen=True)
class BehaviourConfig:
    """Switches of the graph-enhanced behaviour policy (Algorithm 1); all on is the paper's method."""

    learn_online: bool = True
    """Add every executed target transition to the graph (Algorithm 1, line 22); off freezes the graph."""

    sampled_update: bool = True
    """After every step, back up graph.config.sampled_batch_size uniformly drawn pairs with eq. 8 (line 23)."""

    update_visited: bool = True
    """After every step, also back up the pairs just executed, so a fresh pair does not keep its Q = 0 start."""

    episode_sweep: bool = True
    """When an episode ends (termination or truncation), back up its pairs once in reverse order (EBU-style)."""


class GraphBehaviourPolicy:
    """Greedy on the graph's Q where the graph knows the state, the learned ``fallback_policy`` elsewhere.

    Args:
        graph: the transition graph (grown in place by :meth:`observe`).
        embedding: φ mapping observations to the graph's keys (None: ``graph.embedding``).
        fallback_policy: the learned policy ``π_θ``: observations ``(b, ...)`` → actions ``(b,)`` / ``(b, act_dim)``.
            With ``graph.config.policy_support > 0`` it must also have ``action_probabilities(observations)`` →
            ``(b, n_actions)`` (column ``j`` is action ``action_offset + j``; ``action_offset`` defaults to 0).
        rng: breaks ties between equally valued actions and draws the sampled updates.
        action_embedding: for Box actions — turns executed actions into keys and a chosen key back into an
            action (None: ``graph.action_embedding``; both None means discrete actions, which are their own keys).
        config: which parts of Algorithm 1 run.
    """

    def __init__(
        self,
        graph: TransitionGraph,
        embedding: Embedding | None,
        fallback_policy: Callable[[np.ndarray], np.ndarray],
        rng: np.random.Generator,
        action_embedding: ActionEmbedding | None = None,
        config: BehaviourConfig = BehaviourConfig(),
    ) -> None:
        embedding = graph.embedding if embedding is None else embedding
        if embedding is None:
            raise ValueError("GraphBehaviourPolicy: no embedding given and the graph carries none")
        self.graph = graph
        self.embedding = embedding
        self.fallback_policy = fallback_policy
        self.rng = rng
        self.action_embedding = graph.action_embedding if action_embedding is None else action_embedding
        self.config = config
        self._probabilities: Callable[[np.ndarray], np.ndarray] | None = None
        self._log_density: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
        self._action_offset = 0
        if graph.config.policy_support > 0 and self.action_embedding is not None:
            # Box actions: the learned policy's density of the graph's action against a uniform choice's.
            log_density = getattr(fallback_policy, "action_log_density", None)
            if not callable(log_density):
                raise ValueError(
                    "GraphConfig.policy_support > 0 with Box actions needs a fallback policy with "
                    "action_log_density(observations, actions) -> (B,) (e.g. LearnerBase.as_policy()), got "
                    f"{type(fallback_policy).__name__}"
                )
            self._log_density = log_density
        elif graph.config.policy_support > 0:
            # GraphConfig.policy_support asks the learned policy for π(a|s): discrete actions and a policy that says.
            probabilities = getattr(fallback_policy, "action_probabilities", None)
            if not callable(probabilities):
                raise ValueError(
                    "GraphConfig.policy_support > 0 needs a fallback policy with "
                    "action_probabilities(observations) -> (B, n_actions) (e.g. LearnerBase.as_policy()), got "
                    f"{type(fallback_policy).__name__}"
                )
            self._probabilities = probabilities
            self._action_offset = int(getattr(fallback_policy, "action_offset", 0))
        # GraphConfig.policy_support_when = "dirichlet": α̂ of the graph this collection starts from, fixed for the
        # collection (one fit per behaviour policy, and every worker copy carries the same value).
        self.concentration = graph.outcome_concentration() if graph.config.policy_support_when == "dirichlet" else None
        self._n_steps = 0
        self._n_vetoed_steps = 0
        self._n_graph_steps = 0
        self._n_untried_steps = 0
        # GraphConfig.policy_support_when = "coverage": steps at a recorded greedy pair, their summed coverage, and steps
        # whose greedy action the learned policy did not support (whatever the draw then decided).
        self._n_covered_steps = 0
        self._coverage_sum = 0.0
        self._n_unsupported_steps = 0
        self._last_obs: np.ndarray | None = None
        self._last_keys = np.zeros(0, dtype=np.int64)
        self._last_from_graph = np.zeros(0, dtype=bool)
        # Per sub-environment: the (key, action key) pairs of its current episode, for the reverse sweep.
        self._episodes: list[tuple[list[int], list[int]]] | None = None

    # ---------------------------------------------------------------- statistics
    @property
    def n_steps(self) -> int:
        """Actions chosen so far (one per sub-environment per call)."""
        return self._n_steps

    @property
    def n_graph_steps(self) -> int:
        """Actions of those chosen greedily on the graph."""
        return self._n_graph_steps

    @property
    def n_untried_steps(self) -> int:
        """Graph actions that were untried at their state (``GraphConfig.untried_value``); each such (s, a) is
        recorded once executed, so this is at most the number of untried pairs the collection met."""
        return self._n_untried_steps

    @property
    def n_vetoed_steps(self) -> int:
        """Steps on which the graph knew the state but the learned policy did not support its greedy action
        (``GraphConfig.policy_support``), so the learned policy acted; with ``policy_support_when = "coverage"``, those on
        which the draw of probability ``c`` then also went to the learned policy."""
        return self._n_vetoed_steps

    @property
    def n_unsupported_steps(self) -> int:
        """``policy_support_when = "coverage"``: steps whose greedy action the learned policy did not support (``s = 0``);
        of these, :attr:`n_vetoed_steps` went to the learned policy and the rest to the graph (drawn with
        probability ``c``)."""
        return self._n_unsupported_steps

    @property
    def n_covered_steps(self) -> int:
        """``policy_support_when = "coverage"``: steps at a known state whose greedy pair is recorded (untried picks are
        not), over which :attr:`mean_coverage` averages."""
        return self._n_covered_steps

    @property
    def mean_coverage(self) -> float:
        """``policy_support_when = "coverage"``: mean Good–Turing coverage ``c`` of the greedy pairs over the steps at a
        recorded greedy pair (NaN before any such step)."""
        return self._coverage_sum / self._n_covered_steps if self._n_covered_steps else math.nan

    @property
    def hit_rate(self) -> float:
        """Fraction of steps served by the graph (0 before any step)."""
        return self._n_graph_steps / self._n_steps if self._n_steps else 0.0

    @property
    def last_from_graph(self) -> np.ndarray:
        """Bool ``(B,)``: which actions of the last call came from the graph (copy)."""
        return self._last_from_graph.copy()

    def reset_stats(self) -> None:
        """Zero the step counters (e.g. between collection iterations)."""
        self._n_steps = 0
        self._n_graph_steps = 0
        self._n_untried_steps = 0
        self._n_vetoed_steps = 0
        self._n_covered_steps = 0
        self._coverage_sum = 0.0
        self._n_unsupported_steps = 0

    def reset_episodes(self) -> None:
        """Forget the episodes in progress (call when the environments are reset from outside)."""
        self._episodes = None

    # ---------------------------------------------------------------- copies in worker processes
    def reseed(self, rng: np.random.Generator) -> None:
        """Draw ties and sampled updates from a child of ``rng``, and reseed the fallback policy if it can be.

        :class:`~shiftrl.envs.pool.EnvPool` calls this on each worker's copy so that copies draw differently.
        """
        own, fallback = rng.spawn(2)
        self.rng = own
        reseed = getattr(self.fallback_policy, "reseed", None)
        if callable(reseed):
            reseed(fallback)
        self.reset_episodes()

    def counters(self) -> dict[str, float]:
        """The step counters, for summing a worker copy's back into this policy (:meth:`add_counters`)."""
        return {
            "n_steps": self._n_steps,
            "n_graph_steps": self._n_graph_steps,
            "n_untried_steps": self._n_untried_steps,
            "n_vetoed_steps": self._n_vetoed_steps,
            "n_covered_steps": self._n_covered_steps,
            "coverage_sum": self._coverage_sum,
            "n_unsupported_steps": self._n_unsupported_steps,
        }

    def add_counters(self, counters: dict[str, float]) -> None:
        """Add a worker copy's :meth:`counters` to this policy's (so :attr:`hit_rate` covers every worker)."""
        self._n_steps += int(counters["n_steps"])
        self._n_graph_steps += int(counters["n_graph_steps"])
        self._n_untried_steps += int(counters.get("n_untried_steps", 0))
        self._n_vetoed_steps += int(counters.get("n_vetoed_steps", 0))
        self._n_covered_steps += int(counters.get("n_covered_steps", 0))
        self._coverage_sum += float(counters.get("coverage_sum", 0.0))
        self._n_unsupported_steps += int(counters.get("n_unsupported_steps", 0))

    # ---------------------------------------------------------------- acting
    def _keys(self, observations: np.ndarray) -> np.ndarray:
        keys = np.asarray(self.embedding.keys(observations))
        if keys.shape != (len(observations),) or keys.dtype.kind not in "iu":
            raise TypeError(f"embedding.keys: expected int64 keys of shape ({len(observations)},), got {keys.shape}")
        return keys.astype(np.int64, copy=False)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """Algorithm 1, lines 16–20, for a batch ``(B, *obs_shape)``."""
        obs = np.asarray(observations)
        if obs.ndim < 1:
            raise ValueError("GraphBehaviourPolicy: expected a batch of observations (B, ...), got a scalar")
        b = len(obs)
        keys = self._keys(obs)
        if self.graph.config.backup_before_acting and self.config.learn_online:
            self.graph.backup_vertices(keys)  # act on fresh values (GraphConfig.backup_before_acting)
        greedy, found = self.graph.greedy_actions(keys, self.rng)
        veto_when = self.graph.config.policy_support_when
        if veto_when not in ("always", "stochastic"):  # "coverage", "dirichlet": per greedy pair, no global veto
            if found.any():
                self._act_by_coverage(obs, keys, greedy, found)
            global_veto = False
        else:  # asked only where a veto can apply, so looks_stochastic() runs exactly where it always did
            can_veto = self._probabilities is not None or (
                self._log_density is not None and self.action_embedding is not None
            )
            global_veto = can_veto and bool(found.any()) and self.graph.rule_applies(veto_when)
        if self._probabilities is not None and global_veto:
            # GraphConfig.policy_support: the learned policy vetoes greedy actions it gives too little probability.
            rows = np.flatnonzero(found)
            probs = np.asarray(self._probabilities(obs[rows]))
            supported = policy_supports(probs, greedy[rows] - self._action_offset, self.graph.config.policy_support)
            vetoed = rows[~supported]
            found[vetoed] = False
            greedy[vetoed] = 0
            self._n_vetoed_steps += len(vetoed)
        if self._log_density is not None and self.action_embedding is not None and global_veto:
            # The same veto for Box actions: the graph's decoded action against the policy's density there.
            rows = np.flatnonzero(found)
            proposed = self.action_embedding.decode(greedy[rows])
            log_density = np.asarray(self._log_density(obs[rows], proposed))
            supported = density_supports(log_density, proposed.shape[1], self.graph.config.policy_support)
            vetoed = rows[~supported]
            found[vetoed] = False
            self._n_vetoed_steps += len(vetoed)
        if self.graph.config.untried_value is not None and found.any():
            # Steps on which the graph chose an action it had never recorded there (GraphConfig.untried_value).
            self._n_untried_steps += int((found & ~self.graph.has_pairs(keys, greedy)).sum())
        fallback_rows = np.flatnonzero(~found)
        fallback = None
        if fallback_rows.size:
            fallback = np.asarray(self.fallback_policy(obs[fallback_rows]))
        if self.action_embedding is None:
            actions = greedy
            if fallback is not None:
                if fallback.shape != (len(fallback_rows),) or fallback.dtype.kind not in "iu":
                    raise TypeError(
                        f"fallback_policy: expected integer actions of shape ({len(fallback_rows)},), got "
                        f"{fallback.dtype} {fallback.shape}"
                    )
                actions[fallback_rows] = fallback
        else:
            dim = self.action_embedding.act_dim
            if dim is None:
                raise RuntimeError("GraphBehaviourPolicy: the action embedding is not fitted")
            actions = np.empty((b, dim), dtype=np.float32)
            if found.any():
                actions[found] = self.action_embedding.decode(greedy[found])
            if fallback is not None:
                n_fb = len(fallback_rows)
                if fallback.shape != (n_fb, dim) and not (dim == 1 and fallback.shape == (n_fb,)):
                    raise ValueError(
                        f"fallback_policy: expected actions of shape ({n_fb}, {dim}), got {fallback.shape}"
                    )
                actions[fallback_rows] = fallback.reshape(n_fb, dim)
        self._n_steps += b
        self._n_graph_steps += int(found.sum())
        self._last_obs = obs.copy()
        self._last_keys = keys
        self._last_from_graph = found
        return actions

    def _supports(self, obs: np.ndarray, greedy: np.ndarray) -> np.ndarray:
        """``GraphConfig.policy_support``'s test of the graph's actions ``greedy`` (keys) at ``obs``, bool ``(b,)``."""
        support = self.graph.config.policy_support
        if self._log_density is not None and self.action_embedding is not None:
            proposed = self.action_embedding.decode(greedy)
            return density_supports(np.asarray(self._log_density(obs, proposed)), proposed.shape[1], support)
        if self._probabilities is None:
            raise RuntimeError("GraphBehaviourPolicy: policy_support needs the learned policy's probabilities")
        return policy_supports(np.asarray(self._probabilities(obs)), greedy - self._action_offset, support)

    def _act_by_coverage(self, obs: np.ndarray, keys: np.ndarray, greedy: np.ndarray, found: np.ndarray) -> None:
        """``GraphConfig.policy_support_when = "coverage"`` or ``"dirichlet"``: keep each found row with probability
        ``c + (1 − c)·s`` (``c``: Good–Turing or the pooled Dirichlet coverage of the greedy pair).

        ``found`` and ``greedy`` are changed in place (a row handed to the learned policy gets found False). An
        untried pick (no recorded pair) has ``c = 1``: a deliberate try, exempt as from ``min_evidence``.
        """
        rows = np.flatnonzero(found)
        if self.concentration is not None:
            cover = self.graph.pair_dirichlet_coverage(keys[rows], greedy[rows], self.concentration)
        else:
            cover = self.graph.pair_coverage(keys[rows], greedy[rows])
        recorded = ~np.isnan(cover)
        cover = np.where(recorded, cover, 1.0)
        supported = self._supports(obs[rows], greedy[rows])
        # One seeded draw per found row, whatever its probability, so the stream does not depend on the values.
        keep = self.rng.random(len(rows)) < cover + (1.0 - cover) * supported
        handed = rows[~keep]
        found[handed] = False
        greedy[handed] = 0
        self._n_covered_steps += int(recorded.sum())
        self._coverage_sum += float(cover[recorded].sum())
        self._n_unsupported_steps += int((~supported).sum())
        self._n_vetoed_steps += len(handed)

    # ---------------------------------------------------------------- learning
    def observe(
        self,
        observations: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_observations: np.ndarray,
        terminations: np.ndarray,
        truncations: np.ndarray,
    ) -> None:
        """Algorithm 1, lines 22–23, for the batch of transitions just executed (one per sub-environment)."""
        if not self.config.learn_online:
            return
        obs = np.asarray(observations)
        b = len(obs)
        term = np.asarray(terminations)
        trunc = np.asarray(truncations)
        for name, col in (("terminations", term), ("truncations", trunc)):
            if col.shape != (b,) or col.dtype.kind not in "bui":
                raise ValueError(f"{name}: expected {b} flags (as observations), got {col.dtype} {col.shape}")
        term, trunc = term.astype(bool), trunc.astype(bool)
        same = self._last_obs is not None and self._last_obs.shape == obs.shape and np.array_equal(self._last_obs, obs)
        keys = self._last_keys if same else self._keys(obs)
        next_keys = self._keys(np.asarray(next_observations))
        acts = np.asarray(actions)
        if self.action_embedding is None:
            if acts.shape != (b,) or acts.dtype.kind not in "iu":
                raise TypeError(f"actions: expected {b} integer actions, got {acts.dtype} {acts.shape}")
            action_keys = acts.astype(np.int64)
        else:
            action_keys = self.action_embedding.record(acts.reshape(b, -1))
        # Collected in the target domain: these counts override the source's in eq. 6 (target_overrides_source).
        self.graph.add_many(keys, action_keys, np.asarray(rewards), next_keys, term, target=True)

        if self._episodes is None:
            self._episodes = [([], []) for _ in range(b)]
        elif len(self._episodes) != b:
            raise ValueError(f"observe: got {b} transitions, expected one per sub-environment ({len(self._episodes)})")
        for i, (k, a) in enumerate(zip(keys.tolist(), action_keys.tolist(), strict=True)):
            self._episodes[i][0].append(k)
            self._episodes[i][1].append(a)

        for i in np.flatnonzero(term | trunc).tolist():
            ep_keys, ep_actions = self._episodes[i]
            if self.config.episode_sweep:
                self.graph.update_episode(np.array(ep_keys, dtype=np.int64), np.array(ep_actions, dtype=np.int64))
            self._episodes[i] = ([], [])
        if self.config.sampled_update and self.config.update_visited:
            # One synchronous batch: the sampled pairs (line 23) plus the ones just executed.
            self.graph.update_sampled(self.graph.config.sampled_batch_size, self.rng, keys=keys, actions=action_keys)
        elif self.config.sampled_update:
            self.graph.update_sampled(self.graph.config.sampled_batch_size, self.rng)
        elif self.config.update_visited:
            self.graph.update_pairs(keys, action_keys)
