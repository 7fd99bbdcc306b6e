"""Algorithm 2 of the paper: domain transfer with a large dynamics shift, and the methods compared against it.

``run_transfer`` is the library entry point: give it source data, a target environment (id or instance),
initial target data and a :class:`TransferConfig`; it returns a :class:`TransferResult` whose ``record`` is the
JSON-able run record of design.md and whose ``learner`` is the trained target policy.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np

from shiftrl._methods import MAIN_METHODS, RECOMMENDED
from shiftrl.behaviour import GraphBehaviourPolicy
from shiftrl.classifiers import ClassifierConfig, DomainClassifier
from shiftrl.corrections import (
    DELTA_SUPPORTS,
    CorrectionConfig,
    correct_delta_reward,
    dynamics_ratio_weights,
    pair_support_mask,
    source_filter_mask,
    support_gated_delta,
)
from shiftrl.data import Policy, TransitionDataset, collect
from shiftrl.envs.pool import EnvPool
from shiftrl.evaluation import evaluate, longest_run, per_thousand
from shiftrl.graph import (
    SAFE_COLLECTION,
    ActionEmbedding,
    Embedding,
    GraphConfig,
    TransitionGraph,
    make_action_embedding,
    make_embedding,
)
from shiftrl.learners import AWACConfig, IQLConfig, OfflineLearner, make_learner
from shiftrl.learners.common import CRITIC_WEIGHT

__all__ = [
    "DEFER_EVIDENCE",
    "H2O_CLIP",
    "MAIN_METHODS",
    "METHODS",
    "METHOD_INFO",
    "RECOMMENDED",
    "SUPPORT",
    "MethodInfo",
    "MethodSpec",
    "TransferConfig",
    "TransferResult",
    "check_policy_support",
    "compose_training_data",
    "correct_source",
    "relabel_source",
    "run_transfer",
    "target_support",
]


@dataclass(frozen=True)
class MethodSpec:
    """What a method uses: which data, whether source rewards get Δr, and who collects in the target."""

    use_source: bool
    use_target: bool
    reward_mod: bool
    collector: str
    """``"none"``, ``"policy"`` (the current learned policy) or ``"graph"`` (Algorithm 1)."""
    graph_filter: bool = True
    """Apply the η filter of Algorithm 1 line 7 (``False``: every source transition enters the graph)."""
    correction: tuple[tuple[str, Any], ...] | None = None
    """None: the paper's use of the classifiers (eq. 14 relabelling if ``reward_mod``, absolute η). A tuple: a
    *bounded* method, which uses ``TransferConfig.correction`` with these ``(field, value)`` overrides (its
    ablations): reward-scale Δr, the learner's source filter and the relative η (:mod:`shiftrl.corrections`)."""

    graph: tuple[tuple[str, Any], ...] = ()
    """``(field, value)`` overrides of ``TransferConfig.graph`` for this method (``alpha = 0`` drops eq. 7's
    intrinsic reward, ``min_evidence`` makes the graph defer)."""
    delta_support: str = "everywhere"
    """Where the paper's relabelling (``reward_mod`` without ``correction``) adds eq. 14's Δr: ``everywhere`` (as
    printed) or ``target-pairs`` (only on source transitions whose pair (φ(s), a) the target data hold, with φ of
    this method's graph config; :func:`shiftrl.corrections.support_gated_delta`)."""

    critic_weights: bool = False
    """Weigh the source transitions' Bellman errors by H2O's clipped dynamics ratio exp(Δr) (:data:`H2O_CLIP`;
    :func:`shiftrl.corrections.dynamics_ratio_weights`) instead of relabelling their rewards."""

    def __post_init__(self) -> None:
        if self.delta_support not in DELTA_SUPPORTS:
            raise ValueError(
                f"delta_support: unknown choice {self.delta_support!r} (valid: {', '.join(DELTA_SUPPORTS)})"
            )

    @property
    def gates_delta_reward(self) -> bool:
        """The paper's relabelling with eq. 14's Δr only on target-supported pairs (``delta_support``)."""
        return self.reward_mod and self.correction is None and self.delta_support == "target-pairs"

    @property
    def needs_classifier(self) -> bool:
        return (
            self.reward_mod
            or self.critic_weights
            or self.correction is not None
            or (self.collector == "graph" and self.graph_filter)
        )

    def correction_config(self, base: CorrectionConfig) -> CorrectionConfig | None:
        """This method's correction config (``base`` with its overrides), or None for the paper's methods."""
        return None if self.correction is None else replace(base, **dict(self.correction))

    def graph_config(self, base: GraphConfig) -> GraphConfig:
        """This method's graph config: ``base`` with its overrides."""
        return replace(base, **dict(self.graph)) if self.graph else base


DEFER_EVIDENCE = 5
"""``GraphConfig.min_evidence`` of ``ours-filtered-defer``: the graph acts only on greedy pairs whose p̂ rests on
at least 5 transitions. Chosen on the quick highway preset (seed 0's collection: greedy pairs with fewer crashed
3–5 times as often per step as the rest) and checked on the gridworld paper layout (docs/method.md,
"Deferring thin greedy choices"); a count, so the same value serves both experiments."""


H2O_CLIP = (1e-5, 1.0)
"""[low, high] of ``h2o``'s dynamics-ratio weights: the clip of H2O's authors' code (``clip_dynamics_ratio_min``
/ ``_max``). High = 1: a source transition never weighs more than a target one."""


SUPPORT = 1.0
"""``GraphConfig.policy_support`` of ``ours-filtered-supported``: the graph acts only with an action the learned
policy gives at least a uniform choice's probability 1/|A|. Not tuned: 1 is the scale-free point at which the
policy stops disfavouring an action (docs/method.md)."""


def _printed(*fields: str) -> tuple[tuple[str, Any], ...]:
    """Graph overrides that set ``fields`` back to ``GraphConfig()``'s values, i.e. as printed."""
    printed = GraphConfig()
    return tuple((name, getattr(printed, name)) for name in fields)


PRINTED_GRAPH = _printed(*SAFE_COLLECTION)
"""The graph overrides of ``ours-printed-graph``: every field of ``shiftrl.graph.SAFE_COLLECTION`` back to
``GraphConfig()``'s value — eq. 7, eq. 8 and Algorithm 1 as printed."""

METHODS: dict[str, MethodSpec] = {
    "source": MethodSpec(use_source=True, use_target=False, reward_mod=False, collector="none"),
    "target": MethodSpec(use_source=False, use_target=True, reward_mod=False, collector="policy"),
    "darc": MethodSpec(use_source=True, use_target=True, reward_mod=True, collector="policy"),
    "ours": MethodSpec(use_source=True, use_target=True, reward_mod=True, collector="graph"),
    "ours-no-intrinsic": MethodSpec(True, True, reward_mod=True, collector="graph", graph=(("alpha", 0.0),)),
    "ours-no-filter": MethodSpec(True, True, reward_mod=True, collector="graph", graph_filter=False),
    "ours-no-reward-mod": MethodSpec(True, True, reward_mod=False, collector="graph"),
    # The safe-collection remedies (GraphConfig, docs/method.md "Safe collection") undone, together and one by one;
    # where a preset keeps eq. 7-8 and Algorithm 1 as printed (highway), these equal ours.
    "ours-printed-graph": MethodSpec(True, True, reward_mod=True, collector="graph", graph=PRINTED_GRAPH),
    "ours-no-untried": MethodSpec(True, True, reward_mod=True, collector="graph", graph=_printed("untried_value")),
    "ours-loop-bonus": MethodSpec(True, True, reward_mod=True, collector="graph", graph=_printed("self_loop_bonus")),
    "ours-stale-loops": MethodSpec(
        True, True, reward_mod=True, collector="graph", graph=_printed("exact_self_loops", "backup_before_acting")
    ),
    "ours-count-bonus": MethodSpec(True, True, reward_mod=True, collector="graph", graph=_printed("intrinsic_when")),
    # Bounded uses of the classifiers (beyond the paper; docs/method.md): `TransferConfig.correction`.
    "ours-filtered": MethodSpec(True, True, reward_mod=True, collector="graph", correction=()),
    "ours-filtered-no-filter": MethodSpec(
        True, True, reward_mod=True, collector="graph", correction=(("source_filter", "none"),)
    ),
    "ours-filtered-eq14": MethodSpec(True, True, reward_mod=True, collector="graph", correction=(("reward", "eq14"),)),
    "ours-filtered-standardized": MethodSpec(
        True, True, reward_mod=True, collector="graph", correction=(("reward", "standardized"),)
    ),
    "ours-filtered-clipped": MethodSpec(
        True, True, reward_mod=True, collector="graph", correction=(("reward", "clipped"),)
    ),
    "ours-filtered-absolute-eta": MethodSpec(
        True, True, reward_mod=True, collector="graph", correction=(("graph_eta", "absolute"),)
    ),
    "darc-filtered": MethodSpec(True, True, reward_mod=True, collector="policy", correction=()),
    # H2O (Niu et al., NeurIPS 2022): the classifiers' dynamics ratio weighs the source Bellman errors (H2O_CLIP);
    # raw source rewards, collection by the learned policy. Without H2O's CQL-style value penalty: every method here
    # shares one learner (AWAC), so the comparison isolates how each uses the classifiers' evidence.
    "h2o": MethodSpec(True, True, reward_mod=False, collector="policy", critic_weights=True),
    # The graph defers to the learned policy where its greedy pair rests on too few transitions (GraphConfig.min_evidence).
    "ours-filtered-defer": MethodSpec(
        True, True, reward_mod=True, collector="graph", correction=(), graph=(("min_evidence", DEFER_EVIDENCE),)
    ),
    # ... only where its p̂ shows noise (GraphConfig.min_evidence_when = "stochastic").
    "ours-filtered-defer-stochastic": MethodSpec(
        True,
        True,
        reward_mod=True,
        collector="graph",
        correction=(),
        graph=(("min_evidence", DEFER_EVIDENCE), ("min_evidence_when", "stochastic")),
    ),
    # ... and, there, also where the learned policy does not support the graph's action (GraphConfig.policy_support).
    "ours-filtered-supported": MethodSpec(
        True,
        True,
        reward_mod=True,
        collector="graph",
        correction=(),
        graph=(
            ("min_evidence", DEFER_EVIDENCE),
            ("min_evidence_when", "stochastic"),
            ("policy_support", SUPPORT),
            ("policy_support_when", "stochastic"),
        ),
    ),
    # Eq. 14's Δr only where the target data hold (φ(s), a) (docs/method.md, "Δr only where the target identifies
    # it"); darc-supported-dr is the same change to the baseline, so that the two can be compared fairly.
    "ours-supported-dr": MethodSpec(True, True, reward_mod=True, collector="graph", delta_support="target-pairs"),
    "darc-supported-dr": MethodSpec(True, True, reward_mod=True, collector="policy", delta_support="target-pairs"),
}
"""The methods of §5 (Source, Target, DARC, Ours), three ablations of ours, and ``ours-filtered`` — ours with the
bounded corrections of :mod:`shiftrl.corrections` — with its ablations (each removes or replaces one part;
``darc-filtered`` collects with the learned policy instead of the graph), ``ours-filtered-defer``, whose graph
leaves thinly evidenced greedy choices to the learned policy (``GraphConfig.min_evidence``), and
``ours-filtered-defer-stochastic``, which does so only while the graph's dynamics look stochastic
(``GraphConfig.min_evidence_when``), and ``ours-filtered-supported``, which then also leaves to the learned policy
the greedy actions that policy does not support (``GraphConfig.policy_support``), and ``ours-supported-dr`` /
``darc-supported-dr``, which add eq. 14's Δr only where the target data hold the pair (``MethodSpec.delta_support``)."""


@dataclass(frozen=True)
class MethodInfo:
    """One line about a method for ``shiftrl methods``: its group, what it is and where it comes from."""

    group: str
    """Heading it is listed under by ``shiftrl methods --all``."""
    about: str
    """What it is, in a few words."""
    origin: str
    """Where it comes from: a section of the paper, a prior method, or this project's docs/method.md."""


_PAPER = "The paper's comparison (§5)"
_ABLATION = "The paper's ablations of ours"
_SAFE = "ours with this project's safe-collection remedies undone"
_BOUNDED = "This project's bounded uses of the classifiers"
_DEFER = "ours-filtered whose graph leaves some choices to the learned policy"
_GATED = "This project's Δr only where the target data identify it"
_PUBLISHED = "Published off-dynamics baselines added to the comparison"


def _here(section: str) -> str:
    # The start of the docs/method.md heading that explains the method (the rest of a heading names the config).
    return f"this project: docs/method.md § {section}"


_SAFETY, _BOUNDS, _THIN = _here("Safe collection"), _here("Bounded uses"), _here("Deferring thin greedy choices")
_WHERE = _here("Δr only where the target data identify it")

METHOD_INFO: dict[str, MethodInfo] = {
    "source": MethodInfo(_PAPER, "the learner on source data, raw rewards; collects nothing", "paper §5, baseline"),
    "target": MethodInfo(_PAPER, "the learner on target data only; collects with its policy", "paper §5, baseline"),
    "darc": MethodInfo(_PAPER, "source rewards + Δr; collects with the learned policy", "DARC (Eysenbach et al. 2021)"),
    "ours": MethodInfo(_PAPER, "the paper's method: source rewards + Δr, graph collection", "paper §4, Algorithms 1-2"),
    "ours-no-intrinsic": MethodInfo(_ABLATION, "ours without eq. 7's count bonus (α = 0)", "paper §4.2, eq. 7"),
    "ours-no-filter": MethodInfo(_ABLATION, "ours with every source transition in the graph (η = 0)", "paper §4.2"),
    "ours-no-reward-mod": MethodInfo(_ABLATION, "ours with raw source rewards (no Δr)", "paper §4.1"),
    "ours-printed-graph": MethodInfo(_SAFE, "ours with eq. 7-8 and Algorithm 1 as printed", _SAFETY),
    "ours-no-untried": MethodInfo(_SAFE, "ours without the untried-action prior u = 0", _SAFETY),
    "ours-loop-bonus": MethodInfo(_SAFE, "ours paying the count bonus on self-loops", _SAFETY),
    "ours-stale-loops": MethodInfo(_SAFE, "ours without exact self-loops or the backup before acting", _SAFETY),
    "ours-count-bonus": MethodInfo(
        _SAFE, "ours paying eq. 7's bonus in a deterministic graph too", _here("No count bonus")
    ),
    "ours-filtered": MethodInfo(
        _BOUNDED, "ours; learner data: top 50% of source by Δr, raw rewards", "IGDF (Wen et al. 2024) + " + _BOUNDS
    ),
    "ours-filtered-no-filter": MethodInfo(_BOUNDED, "ours-filtered with all source transitions", _BOUNDS),
    "ours-filtered-eq14": MethodInfo(_BOUNDED, "ours-filtered adding eq. 14's Δr to the kept rewards", _BOUNDS),
    "ours-filtered-standardized": MethodInfo(_BOUNDED, "ours-filtered adding a standardized Δr", _BOUNDS),
    "ours-filtered-clipped": MethodInfo(_BOUNDED, "ours-filtered adding a centred, clipped Δr", _BOUNDS),
    "ours-filtered-absolute-eta": MethodInfo(_BOUNDED, "ours-filtered with the printed graph η = 0.5", _BOUNDS),
    "darc-filtered": MethodInfo(_BOUNDED, "ours-filtered collecting with the learned policy", _BOUNDS),
    "h2o": MethodInfo(
        _PUBLISHED, "source Bellman errors weighted by the clipped dynamics ratio exp(Δr)", "H2O (Niu et al. 2022)"
    ),
    "ours-filtered-defer": MethodInfo(_DEFER, "ours-filtered; greedy pairs with < 5 samples go to the policy", _THIN),
    "ours-filtered-defer-stochastic": MethodInfo(
        _DEFER, "ours-filtered-defer, only while the graph's p̂ shows noise", _THIN
    ),
    "ours-filtered-supported": MethodInfo(
        _DEFER, "ours-filtered; where p̂ is noisy the policy can veto the graph", _here("Leaving to the learned policy")
    ),
    "ours-supported-dr": MethodInfo(_GATED, "ours adding Δr only where the target data hold (φ(s), a)", _WHERE),
    "darc-supported-dr": MethodInfo(_GATED, "darc adding Δr only where the target data hold (φ(s), a)", _WHERE),
}
"""One line per method of :data:`METHODS`, in its order, for ``shiftrl methods`` (a new method needs one here)."""


@dataclass(frozen=True)
class TransferConfig:
    """Budgets and parts of one Algorithm 2 run. Every method of a comparison uses the same values."""

    method: str = "ours"
    """One of: source, target, darc, ours, ours-no-intrinsic, ours-no-filter, ours-no-reward-mod,
    ours-printed-graph, ours-no-untried, ours-loop-bonus, ours-stale-loops, ours-count-bonus, ours-filtered,
    ours-filtered-no-filter, ours-filtered-eq14, ours-filtered-standardized, ours-filtered-clipped,
    ours-filtered-absolute-eta, darc-filtered, ours-filtered-defer, ours-filtered-defer-stochastic,
    ours-filtered-supported, ours-supported-dr, darc-supported-dr, h2o."""
    iterations: int = 10
    """Data-collection iterations K (Algorithm 2 line 3)."""
    steps_per_iteration: int = 1000
    """Extra target interactions collected per iteration."""
    learner: str = "awac"
    """Offline learner (Algorithm 2 line 7): a name from ``shiftrl.learners.LEARNERS``."""
    awac: AWACConfig = field(default_factory=AWACConfig)
    """AWAC hyper-parameters (used when ``learner == "awac"``; the paper's learner)."""
    iql: IQLConfig = field(default_factory=IQLConfig)
    """IQL hyper-parameters (used when ``learner == "iql"``)."""
    initial_learner_steps: int = 5000
    """Gradient steps on the initial data, before the first collection (so every method collects with a trained policy)."""
    learner_steps_per_iteration: int = 2000
    """Gradient steps after each iteration's collection (training continues from the previous weights)."""
    classifier: ClassifierConfig = field(default_factory=ClassifierConfig)
    """Domain classifiers q_SA, q_SAS (eq. 2)."""
    graph: GraphConfig = field(default_factory=GraphConfig)
    """Transition graph, η filter, intrinsic reward weight α and value iteration (eq. 5–8)."""
    correction: CorrectionConfig = field(default_factory=CorrectionConfig)
    """Bounded uses of the classifiers by ``ours-filtered`` / ``darc-filtered`` and their ablations (reward-scale
    Δr, source filter, relative η); the paper's methods ignore it."""
    target_ratio: float | None = 0.5
    """Share of the learner's training data that is target data when a method uses both (None: the plain union,
    where 100k source transitions outweigh a few thousand target ones). Target transitions are repeated
    cyclically to reach the share. Why: where the dynamics differ, the source and the target disagree about the
    same (s, a); weighted by raw counts the source wins and the learner never trusts the target's evidence."""
    collect_deterministic: bool = False
    """Collect with the learned policy's mode instead of sampling from it (same for every method)."""
    eval_episodes: int = 10
    """Evaluation episodes of the deterministic policy after every iteration (the final one always uses these)."""
    interim_eval_episodes: int | None = None
    """Evaluation episodes after iterations 0 … K−1 (None: ``eval_episodes``). Fewer make the learning curves
    noisier and leave the final score as it is; in highway's paper preset the 11 × 100 evaluation episodes were
    45% of a run's time (docs/results.md)."""
    collision_key: str = "collision"
    """Info key counted as a collision (``collision`` in the gridworld, ``crashed`` in highway-env; empty: the
    environment reports none, and every collision count is 0)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method: unknown method {self.method!r} (valid: {', '.join(METHODS)})")
        for name in ("steps_per_iteration", "eval_episodes"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if self.interim_eval_episodes is not None and self.interim_eval_episodes <= 0:
            raise ValueError(
                f"interim_eval_episodes: expected None or a positive integer, got {self.interim_eval_episodes}"
            )
        if self.target_ratio is not None and not 0.0 < self.target_ratio < 1.0:
            raise ValueError(f"target_ratio: expected None or a number in (0, 1), got {self.target_ratio}")
        for name in ("iterations", "initial_learner_steps", "learner_steps_per_iteration"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {getattr(self, name)}")
        if self.learner not in ("awac", "iql"):
            raise ValueError(f"learner: unknown learner {self.learner!r} (valid: awac, iql)")

    @property
    def spec(self) -> MethodSpec:
        return METHODS[self.method]

    @property
    def learner_config(self) -> AWACConfig | IQLConfig:
        """The selected learner's config."""
        return self.awac if self.learner == "awac" else self.iql


@dataclass
class TransferResult:
    """What :func:`run_transfer` returns: the JSON-able ``record``, wall ``timings`` and the trained parts."""

    record: dict[str, Any]
    timings: dict[str, float]
    learner: OfflineLearner
    target_data: TransitionDataset
    classifier: DomainClassifier | None = None
    graph: TransitionGraph | None = None


# ---------------------------------------------------------------------------------------------- pieces
def relabel_source(
    source: TransitionDataset, classifier: DomainClassifier, supported: np.ndarray | None = None
) -> TransitionDataset:
    """Algorithm 2 line 6: source transitions with rewards r + Δr (eq. 3, estimated by eq. 14).

    ``supported`` (bool, one per source transition; see :func:`target_support`) adds Δr only where it is True.
    """
    delta = classifier.delta_reward(source.observations, source.actions, source.next_observations)
    if supported is not None:
        delta = support_gated_delta(delta, supported).astype(np.float32)
    return source.with_rewards(source.rewards + delta)


def _pair_keys(data: TransitionDataset, embedding: Embedding, actions: ActionEmbedding | None) -> np.ndarray:
    """(N, 2) int64: φ(s) key and action key of every transition (Discrete actions are their own key)."""
    state = embedding.keys(data.observations)
    action = data.actions.astype(np.int64) if actions is None else actions.keys(data.actions)
    return np.stack([state, action.reshape(-1)], axis=1)


def target_support(source: TransitionDataset, target: TransitionDataset, graph: GraphConfig) -> np.ndarray:
    """(N_source,) bool: the source transitions whose pair (φ(s), a) occurs in the target data.

    φ is the embedding ``graph`` names (identity keys, or K-bins fitted here on the source's observations and
    next observations and the target's observations); Box actions are binned the same way.
    """
    return _TargetSupport(source, target, graph)(target)


class _TargetSupport:
    """:func:`target_support` for one run, whose source is fixed and whose target data only grow by appending.

    φ (and the action bins) are fitted once, on the source and the initial target data, so the source's keys are
    computed once — hashing 100k one-hot rows of 693 cells takes seconds, and a run relabels 11 times — and each
    call keys only the target rows added since the previous one. With identity keys (the gridworld) this equals
    :func:`target_support` exactly; with K-bins the bins are the initial data's.
    """

    def __init__(self, source: TransitionDataset, target: TransitionDataset, graph: GraphConfig) -> None:
        self.embedding = make_embedding(graph)
        self.embedding.fit(np.concatenate([source.observations, source.next_observations, target.observations]))
        self.actions = None
        if not source.is_discrete:
            self.actions = make_action_embedding(graph).fit(np.concatenate([source.actions, target.actions]))
        self.source_keys = _pair_keys(source, self.embedding, self.actions)
        self.target_keys = np.zeros((0, 2), dtype=np.int64)

    def __call__(self, target: TransitionDataset) -> np.ndarray:
        n = len(self.target_keys)
        if len(target) < n:
            raise ValueError(f"target: expected at least the {n} transitions seen before, got {len(target)}")
        if len(target) > n:  # only the appended rows are new
            added = target.subset(np.arange(n, len(target)))
            self.target_keys = np.concatenate([self.target_keys, _pair_keys(added, self.embedding, self.actions)])
        return pair_support_mask(self.source_keys, self.target_keys)


def _scores(kind: str, data: TransitionDataset, classifier: DomainClassifier) -> np.ndarray:
    args = (data.observations, data.actions, data.next_observations)
    return classifier.delta_reward(*args) if kind == "delta_r" else classifier.prob_target(*args)


def correct_source(
    source: TransitionDataset,
    target: TransitionDataset,
    classifier: DomainClassifier,
    correction: CorrectionConfig,
) -> tuple[TransitionDataset, dict[str, float]]:
    """Algorithm 2 line 6 for the bounded methods: the kept source transitions with r + corrected Δr.

    First the learner's filter keeps the source transitions that look most plausible in the target, then Δr
    (eq. 14) is corrected over the *kept* ones (:mod:`shiftrl.corrections`). The order matters: centred over all
    source transitions, the correction of the kept — above-average — half would be positive on average, a constant
    bonus per step that turns wandering into the optimum in a task with a step penalty (gridworld: every seed
    scored −50 that way); centred over the kept ones it adds nothing on average. Returns the data and diagnostics:
    ``relabel_kept`` (transitions kept), ``relabel_delta_mean`` (mean eq. 14 Δr over all source transitions) and
    ``relabel_correction_{mean,min,max}`` (of what was added to the kept rewards).
    """
    delta = classifier.delta_reward(source.observations, source.actions, source.next_observations)
    if correction.source_filter == "none":
        kept = np.arange(len(source))
    else:
        score = delta if correction.filter_score == "delta_r" else _scores("q_sas", source, classifier)
        # Only the target-quantile filter looks at the target data's scores.
        target_score = (
            _scores(correction.filter_score, target, classifier)
            if correction.source_filter == "target-quantile"
            else None
        )
        mask = source_filter_mask(
            correction.source_filter, score, target_score, xi=correction.xi, quantile=correction.target_quantile
        )
        kept = np.flatnonzero(mask)
    kept_source = source.subset(kept)
    added = correct_delta_reward(correction.reward, delta[kept], kept_source.rewards)
    out = kept_source.with_rewards(kept_source.rewards + added.astype(np.float32))
    info = {
        "relabel_kept": float(len(kept)),
        "relabel_delta_mean": float(delta.mean()),
        "relabel_correction_mean": float(added.mean()),
        "relabel_correction_min": float(added.min()),
        "relabel_correction_max": float(added.max()),
    }
    return out, info


def compose_training_data(
    spec: MethodSpec,
    source: TransitionDataset,
    target: TransitionDataset,
    classifier: DomainClassifier | None,
    target_ratio: float | None = None,
    correction: CorrectionConfig | None = None,
    graph: GraphConfig | None = None,
) -> TransitionDataset:
    """The offline learner's data for a method: (relabelled) source and/or target transitions.

    With both and a ``target_ratio``, target transitions are repeated cyclically so that they make up that share
    of the result (``round(ratio / (1 − ratio) · n_source)`` rows, counting the source transitions the method
    keeps; never fewer than the target data itself). ``correction`` (the method's bounded correction, see
    :meth:`MethodSpec.correction_config`) replaces the eq. 14 relabelling by :func:`correct_source`. ``graph``
    names φ for a method whose ``delta_support`` is ``target-pairs`` (default ``GraphConfig()``).
    """
    support = _TargetSupport(source, target, graph or GraphConfig()) if spec.gates_delta_reward else None
    return _training_data(spec, source, target, classifier, target_ratio, correction, support)[0]


def _training_data(
    spec: MethodSpec,
    source: TransitionDataset,
    target: TransitionDataset,
    classifier: DomainClassifier | None,
    target_ratio: float | None,
    correction: CorrectionConfig | None,
    support: _TargetSupport | None = None,
) -> tuple[TransitionDataset, dict[str, float]]:
    """Lines 6–7's data and the relabelling's diagnostics; ``support`` is required when the spec gates Δr."""
    parts: list[TransitionDataset] = []
    info: dict[str, float] = {}
    if spec.use_source:
        if correction is not None and classifier is not None:
            source, info = correct_source(source, target, classifier, correction)
        elif spec.gates_delta_reward and classifier is not None:
            if support is None:
                raise ValueError("support: a method with delta_support='target-pairs' needs the run's support index")
            supported = support(target)
            source = relabel_source(source, classifier, supported)
            info = {"relabel_supported": float(supported.mean())}
        elif spec.reward_mod and classifier is not None:
            source = relabel_source(source, classifier)
        if spec.critic_weights and classifier is not None:
            delta = classifier.delta_reward(source.observations, source.actions, source.next_observations)
            weights = dynamics_ratio_weights(delta, *H2O_CLIP)
            source = source.with_infos(**{CRITIC_WEIGHT: weights.astype(np.float32)})
            info = {"critic_weight_mean": float(weights.mean()), "critic_weight_min": float(weights.min())}
        parts.append(source)
    if spec.use_target:
        if spec.use_source and target_ratio is not None:
            n = max(len(target), round(target_ratio / (1.0 - target_ratio) * len(source)))
            target = target.subset(np.resize(np.arange(len(target)), n))
        if spec.critic_weights:  # target transitions count fully (and concat keeps only shared info columns)
            target = target.with_infos(**{CRITIC_WEIGHT: np.ones(len(target), dtype=np.float32)})
        parts.append(target)
    return TransitionDataset.concat_all(parts), info


def _make_env(env: gym.Env[Any, Any] | gym.vector.VectorEnv[Any, Any, Any] | EnvPool | str) -> Any:
    return gym.make(env) if isinstance(env, str) else env


def _spaces(env: Any) -> tuple[gym.spaces.Space[Any], gym.spaces.Space[Any]]:
    if isinstance(env, gym.vector.VectorEnv | EnvPool):
        return env.single_observation_space, env.single_action_space
    return env.observation_space, env.action_space


def check_policy_support(config: TransferConfig, action_space: gym.spaces.Space[Any]) -> None:
    """Raise ``ValueError`` unless ``config``'s method can apply its ``GraphConfig.policy_support`` to ``action_space``.

    Called by :func:`run_transfer` and, before any run starts, by the sweeps (so a bad value exits with one line).
    """
    spec = METHODS[config.method]
    graph = spec.graph_config(config.graph)
    if spec.collector != "graph" or graph.policy_support == 0:
        return
    if isinstance(action_space, gym.spaces.Box):
        return  # π(a|s) is a density there, compared with a uniform choice's (behaviour.density_supports)
    if not isinstance(action_space, gym.spaces.Discrete):
        raise ValueError(
            f"GraphConfig.policy_support: needs Discrete or Box actions (π(a|s) against a uniform choice), "
            f"got {action_space}"
        )
    n = int(action_space.n)
    if graph.policy_support > n:
        raise ValueError(
            f"GraphConfig.policy_support: expected at most the number of actions ({n}), got "
            f"{graph.policy_support!r} (π(a|s) >= {graph.policy_support!r}/{n} supports no action)"
        )


# -------------------------------------------------------------------------------------------- Algorithm 2
def run_transfer(
    source: TransitionDataset | Any,
    target_env: gym.Env[Any, Any] | gym.vector.VectorEnv[Any, Any, Any] | EnvPool | str,
    initial_target: TransitionDataset,
    config: TransferConfig,
    seed: int,
    *,
    eval_env: gym.Env[Any, Any] | gym.vector.VectorEnv[Any, Any, Any] | EnvPool | str | None = None,
    embedding: Embedding | None = None,
    action_embedding: ActionEmbedding | None = None,
    on_iteration: Callable[[dict[str, Any]], None] | None = None,
) -> TransferResult:
    """Algorithm 2: train classifiers, collect with Algorithm 1 (or the learned policy), relabel, train offline.

    ``embedding`` is φ of the transition graph (default: the one ``config.graph`` names — identity keys for
    one-hot/discrete observations, K-bins for continuous ones); it is fitted on source + target observations
    whenever the graph is rebuilt. ``eval_env`` defaults to ``target_env``. ``source`` may also be a Minari
    dataset (a ``MinariDataset`` or a local dataset id), read with :func:`shiftrl.data.minari.from_minari`.
    """
    if not isinstance(source, TransitionDataset):
        from shiftrl.data.minari import from_minari  # lazy: Minari is an optional extra

        source = from_minari(source)
    spec, rng, clock = config.spec, np.random.default_rng(seed), _Clock()
    env, eval_env_ = _make_env(target_env), _make_env(eval_env if eval_env is not None else target_env)
    obs_space, act_space = _spaces(env)
    learner = make_learner(config.learner, obs_space, act_space, config.learner_config, seed=seed)
    n_obs = int(np.prod(source.obs_shape))
    classifier = DomainClassifier(n_obs, act_space, config.classifier, seed=seed) if spec.needs_classifier else None
    check_policy_support(config, act_space)
    graph_cfg = spec.graph_config(config.graph)
    correction = spec.correction_config(config.correction)
    target, graph, log = initial_target, None, _RunLog(config, seed)
    # φ keys of the source, computed once per run for a method that gates Δr.
    support = _TargetSupport(source, target, graph_cfg) if spec.gates_delta_reward else None

    def training_data() -> TransitionDataset:  # lines 6–7's data, relabelled with the current classifiers
        data, log.relabel = _training_data(spec, source, target, classifier, config.target_ratio, correction, support)
        return data

    with clock("classifiers"):  # Algorithm 2 line 4, on the initial data
        log.classifier = classifier.fit(source, target, rng) if classifier is not None else {}
    with clock("learner"):  # every method collects with a policy trained on what it has
        learner.fit(training_data(), config.initial_learner_steps, rng)
    log.evaluation(0, learner, eval_env_, rng, clock, on_iteration)
    for k in range(1, config.iterations + 1):  # Algorithm 2 line 3
        if classifier is not None and k > 1:
            with clock("classifiers"):  # line 4: continue training on the grown target data
                log.classifier = classifier.update(source, target, rng)
        with clock("collect"):  # line 5: Algorithm 1 (graph) or the current learned policy
            policy: Policy | None = None
            if spec.collector == "graph":  # Algorithm 1: build the graph from filtered source + all target data
                # The relative η of a bounded method: keep at least the top ξ_g of source by q_SAS (None: printed η).
                xi_g = correction.graph_xi if correction is not None and correction.graph_eta == "relative" else None
                graph, log.graph_info = TransitionGraph.from_datasets(
                    source, target, classifier if spec.graph_filter else None, None, embedding, action_embedding,
                    config=graph_cfg, keep_at_least=xi_g,
                )  # fmt: skip
                log.graph_eta = log.graph_info.eta if xi_g is not None else None
                policy = GraphBehaviourPolicy(
                    graph, None, learner.as_policy(config.collect_deterministic, rng), rng,
                    action_embedding=graph.action_embedding,
                )  # fmt: skip
            elif spec.collector == "policy":
                policy = learner.as_policy(config.collect_deterministic, rng)
            if policy is not None:
                keys = (config.collision_key,) if config.collision_key else ()
                new = collect(env, policy, config.steps_per_iteration, rng, info_keys=keys)
                target = target.concat(new)
                log.collected(new, config.collision_key, policy)
        with clock("learner"):  # lines 6–7: relabel source rewards with the current classifiers, train offline
            log.learner = learner.fit(training_data(), config.learner_steps_per_iteration, rng)
        log.evaluation(k, learner, eval_env_, rng, clock, on_iteration)
    return TransferResult(log.record(), clock.totals, learner, target, classifier, graph)


# ------------------------------------------------------------------------------------------ bookkeeping
class _Clock:
    """Wall time per phase; kept out of the run record so records stay byte-identical across reruns."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}

    def __call__(self, name: str) -> _Timer:
        return _Timer(self, name)


class _Timer:
    def __init__(self, clock: _Clock, name: str) -> None:
        self.clock, self.name = clock, name

    def __enter__(self) -> None:
        self.start = time.perf_counter()

    def __exit__(self, *exc: object) -> None:
        self.clock.totals[self.name] = self.clock.totals.get(self.name, 0.0) + time.perf_counter() - self.start


def _round(x: float) -> float:
    # Records are compared byte for byte; 10 significant digits keep them readable and stable.
    return float(f"{x:.10g}")


class _RunLog:
    """Accumulates the per-iteration metrics of a run into the record of design.md."""

    def __init__(self, config: TransferConfig, seed: int) -> None:
        self.config, self.seed = config, seed
        self.iterations: list[dict[str, Any]] = []
        self.interactions = 0
        self.collisions_total = 0
        self.longest_run = 0
        self.pending: dict[str, Any] = {}
        self.classifier: dict[str, float] = {}
        self.learner: dict[str, float] = {}
        self.relabel: dict[str, float] = {}
        self.graph_info: Any = None
        self.graph_eta: float | None = None

    def collected(self, new: TransitionDataset, key: str, policy: Any) -> None:
        flags = np.asarray(new.infos[key], dtype=bool) if key in new.infos else np.zeros(len(new), dtype=bool)
        hits = int(flags.sum())
        self.interactions += len(new)
        self.collisions_total += hits
        # Safety (issue 14): the rate, and the longest streak of collisions within one episode — a behaviour
        # policy that bumps into the same wall hundreds of times in a row is what the total alone hides.
        episodes = new.episode_ids if new.episode_ids is not None else np.zeros(len(new), dtype=np.int64)
        run = longest_run(flags, episodes)
        self.longest_run = max(self.longest_run, run)
        self.pending = {
            "collisions": hits,
            "collisions_per_1k_steps": _round(per_thousand(hits, len(new))),
            "longest_collision_run": run,
        }
        if isinstance(policy, GraphBehaviourPolicy):
            self.pending["graph_hit_rate"] = _round(policy.hit_rate)
            self.pending["graph_untried_steps"] = policy.n_untried_steps
            if policy.graph.config.policy_support > 0:  # only then: older records stay byte-identical
                self.pending["graph_vetoed_steps"] = policy.n_vetoed_steps
        if self.graph_info is not None:
            self.pending["source_kept"] = int(self.graph_info.n_source_kept)
            self.pending["source_total"] = int(self.graph_info.n_source_total)
            self.pending["graph_vertices"] = int(self.graph_info.n_vertices)
            self.pending["graph_edges"] = int(self.graph_info.n_edges)
        if self.graph_eta is not None:
            self.pending["graph_eta"] = _round(self.graph_eta)

    def evaluation(
        self,
        k: int,
        learner: OfflineLearner,
        env: Any,
        rng: np.random.Generator,
        clock: _Clock,
        on_iteration: Callable[[dict[str, Any]], None] | None,
    ) -> None:
        cfg = self.config
        interim = cfg.interim_eval_episodes
        n_episodes = cfg.eval_episodes if interim is None or k == cfg.iterations else interim
        with clock("evaluate"):
            res = evaluate(env, learner.as_policy(True, rng), n_episodes, rng, cfg.collision_key)
        row: dict[str, Any] = {
            "iteration": k,
            "target_interactions": self.interactions,
            "eval_return": _round(res.mean_return),
            "eval_return_std": _round(float(res.returns.std())),
            "eval_crash_rate": _round(res.crash_rate),
            "collisions": self.pending.get("collisions", 0),
            "collisions_cumulative": self.collisions_total,
            "collisions_per_1k_steps": self.pending.get("collisions_per_1k_steps", 0.0),
            "longest_collision_run": self.pending.get("longest_collision_run", 0),
        }
        if interim is not None:  # only then does the count vary by row (older records stay byte-identical)
            row["eval_episodes"] = n_episodes
        row.update({k2: v for k2, v in self.pending.items() if k2 not in row})
        row.update({f"classifier_{k2}": _round(v) for k2, v in sorted(self.classifier.items())})
        row.update({f"learner_{k2}": _round(v) for k2, v in sorted(self.learner.items())})
        row.update({k2: _round(v) for k2, v in sorted(self.relabel.items())})
        self.pending = {}
        self.iterations.append(row)
        if on_iteration is not None:
            on_iteration(row)

    def record(self) -> dict[str, Any]:
        last = self.iterations[-1]
        return {
            "method": self.config.method,
            "seed": self.seed,
            "final_score": last["eval_return"],
            "final_crash_rate": last["eval_crash_rate"],
            "collisions": self.collisions_total,
            "collisions_per_1k_steps": _round(per_thousand(self.collisions_total, self.interactions)),
            "longest_collision_run": self.longest_run,
            "worst_collisions_per_1k_steps": max(
                (row.get("collisions_per_1k_steps", 0.0) for row in self.iterations), default=0.0
            ),
            "target_interactions": self.interactions,
            "iterations": self.iterations,
        }
