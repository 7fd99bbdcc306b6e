"""Algorithm 2 of the paper: domain transfer with a large dynamics shift, and the methods compared against it.

``run_transfer`` is the library entry point: give it source data, a target environment (id or instance),
initial target data and a :class:`TransferConfig`; it returns a :class:`TransferResult` whose ``record`` is the
JSON-able run record of design.md and whose ``learner`` is the trained target policy.

The record: ``method``, ``seed``, ``final_score`` (the last iteration's ``eval_return``),
``eval_return_last3_std`` (the stability: population std of ``eval_return`` over the last 3 iterations, fewer if
the run has fewer — 0 says the final score would have been the same an iteration or two earlier),
``final_crash_rate``, ``collisions`` and the safety of collection (``collisions_per_1k_steps``,
``longest_collision_run``, ``worst_collisions_per_1k_steps``), ``target_interactions`` and ``iterations``, one row
per evaluation (iteration 0 is the policy trained on the initial data). The experiments add their own keys
(MuJoCo: ``final_normalised``, ``eval_normalised_last3_std`` and ``eval_normalised`` per row).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, Literal, get_args

import gymnasium as gym
import numpy as np

from shiftrl._methods import MAIN_METHODS, RECOMMENDED
from shiftrl.behaviour import GraphBehaviourPolicy
from shiftrl.classifiers import EVIDENCE_ONLY, ClassifierConfig, DomainClassifier
from shiftrl.config import added_field
from shiftrl.correction import (
    H2O_CLIP,
    Bounded,
    ByEvidence,
    CorrectedSource,
    CriticWeights,
    Eq14,
    RawRewards,
    RobustEvidence,
    Scorer,
    SourceCorrection,
    SourceCorrector,
    _TargetSupport,  # its home was here: importers of shiftrl.transfer keep working
    correct_source,
    relabel_source,
    target_support,
)
from shiftrl.correction_maths import CorrectionConfig
from shiftrl.data import Policy, TransitionDataset, collect
from shiftrl.envs.pool import EnvPool
from shiftrl.evaluation import LAST_STD_SUFFIX, evaluate, last_iterations_std, longest_run, per_thousand, record_float
from shiftrl.graph import SAFE_COLLECTION, ActionEmbedding, Embedding, GraphConfig, TransitionGraph
from shiftrl.learners import AWACConfig, BCConfig, BCLearner, IQLConfig, OfflineLearner, make_learner

__all__ = [
    "DEFER_EVIDENCE",
    "H2O_CLIP",
    "HORIZON_ITERATION_SHARE",
    "MAIN_METHODS",
    "METHODS",
    "METHOD_INFO",
    "RECOMMENDED",
    "STABILITY_KEY",
    "SUPPORT",
    "Collector",
    "DataUse",
    "Fit",
    "GraphCollector",
    "LearnerStepsFrom",
    "MethodInfo",
    "MethodSpec",
    "PolicyCollector",
    "TargetRatio",
    "TransferConfig",
    "TransferResult",
    "check_policy_support",
    "compose_training_data",
    "correct_source",
    "horizon_learner_steps",
    "learner_steps",
    "make_method_learner",
    "mean_episode_length",
    "relabel_source",
    "run_transfer",
    "target_support",
]


STABILITY_KEY = "eval_return" + LAST_STD_SUFFIX
"""The run record's stability: the population std of ``eval_return`` over the last 3 iterations (fewer if the run
has fewer; :func:`shiftrl.evaluation.last_iterations_std`)."""


def _check_one_of(name: str, value: object, choices: Any) -> None:
    """Raise one line naming the field unless ``value`` is one of the ``Literal`` ``choices``."""
    if value not in get_args(choices):
        raise ValueError(f"{name}: expected one of {', '.join(get_args(choices))}, got {value!r}")


@dataclass(frozen=True)
class DataUse:
    """Which data the learner trains on (Algorithm 2 line 7)."""

    source: bool
    """The (corrected) source transitions."""
    target: bool
    """The target transitions, repeated as ``TransferConfig.target_ratio`` says when the source is used too."""


@dataclass(frozen=True)
class Collector:
    """Who collects in the target (Algorithm 2 line 5): nobody (this base class)."""

    kind: ClassVar[str] = "none"
    """``"none"``, ``"policy"`` or ``"graph"``: the name ``check_policy_support`` and the docs use."""


@dataclass(frozen=True)
class PolicyCollector(Collector):
    """The current learned policy collects."""

    kind: ClassVar[str] = "policy"


@dataclass(frozen=True)
class GraphCollector(Collector):
    """Algorithm 1 collects: the transition graph's greedy policy, with the learned policy as its fallback."""

    overrides: tuple[tuple[str, Any], ...] = ()
    """``(field, value)`` overrides of ``TransferConfig.graph`` for this method (``alpha = 0`` drops eq. 7's
    intrinsic reward, ``min_evidence`` makes the graph defer); build them with :meth:`of`."""

    kind: ClassVar[str] = "graph"

    def __post_init__(self) -> None:
        names = {f.name for f in fields(GraphConfig)}
        unknown = [name for name, _ in self.overrides if name not in names]
        if unknown:
            raise ValueError(f"overrides: {', '.join(unknown)} is not a GraphConfig field")

    @classmethod
    def of(cls, **overrides: Any) -> GraphCollector:
        """The graph collector whose config is ``TransferConfig.graph`` with ``overrides``."""
        return cls(tuple(overrides.items()))

    def config(self, base: GraphConfig) -> GraphConfig:
        """This method's graph config: ``base`` with the overrides (``base`` itself when there are none)."""
        return replace(base, **dict(self.overrides)) if self.overrides else base


Fit = Literal["offline-rl", "cloning"]
"""How a method's learner fits its data: ``"offline-rl"`` — the configured offline learner (``TransferConfig.learner``,
AWAC or IQL: rewards, a critic, advantage weights); ``"cloning"`` — behaviour cloning
(:class:`shiftrl.learners.BCLearner`: maximum likelihood of the data actions, every weight 1, no critic) with the
configured learner's actor settings (:meth:`shiftrl.learners.BCConfig.of`)."""


@dataclass(frozen=True)
class MethodSpec:
    """A method as a composition of parts: which data the learner uses, how the classifiers correct the source
    (for the learner and for the graph's η), who collects in the target, and how the learner fits.

    Only the method's name enters a run's config (``TransferConfig.method``), so a part added here changes no
    existing run id."""

    data: DataUse
    """Source and/or target data for the learner."""
    correction: SourceCorrection
    """The use of the classifiers (:mod:`shiftrl.correction`), called once per Algorithm 2 iteration."""
    collector: Collector
    """:class:`Collector` (none), :class:`PolicyCollector` or :class:`GraphCollector`."""
    fit: Fit = "offline-rl"
    """:data:`Fit`: the configured offline learner (every method but ``bc``) or behaviour cloning."""

    def __post_init__(self) -> None:
        _check_one_of("fit", self.fit, Fit)

    @property
    def use_source(self) -> bool:
        return self.data.source

    @property
    def use_target(self) -> bool:
        return self.data.target

    @property
    def needs_classifier(self) -> bool:
        return self.correction.needs_classifier(isinstance(self.collector, GraphCollector))

    def correction_config(self, base: CorrectionConfig) -> CorrectionConfig | None:
        """This method's correction config (``base`` with its ablation), or None for the methods that ignore it."""
        return self.correction.config_for(base) if isinstance(self.correction, Bounded) else None

    def graph_config(self, base: GraphConfig) -> GraphConfig:
        """This method's graph config: ``base`` with its collector's overrides."""
        return self.collector.config(base) if isinstance(self.collector, GraphCollector) else base


DEFER_EVIDENCE = 5
"""``GraphConfig.min_evidence`` of ``ours-filtered-defer``: the graph acts only on greedy pairs whose p̂ rests on
at least 5 transitions. Chosen on the quick highway preset (seed 0's collection: greedy pairs with fewer crashed
3–5 times as often per step as the rest) and checked on the gridworld paper layout (docs/method.md,
"Deferring thin greedy choices"); a count, so the same value serves both experiments."""


SUPPORT = 1.0
"""``GraphConfig.policy_support`` of ``ours-filtered-supported``: the graph acts only with an action the learned
policy gives at least a uniform choice's probability 1/|A|. Not tuned: 1 is the scale-free point at which the
policy stops disfavouring an action (docs/method.md)."""


def _printed(*names: str) -> dict[str, Any]:
    """Graph overrides that set ``names`` back to ``GraphConfig()``'s values, i.e. as printed."""
    printed = GraphConfig()
    return {name: getattr(printed, name) for name in names}


PRINTED_GRAPH = _printed(*SAFE_COLLECTION)
"""The graph overrides of ``ours-printed-graph``: every field of ``shiftrl.graph.SAFE_COLLECTION`` back to
``GraphConfig()``'s value — eq. 7, eq. 8 and Algorithm 1 as printed."""

_BOTH, _SOURCE, _TARGET = DataUse(source=True, target=True), DataUse(True, False), DataUse(False, True)
_POLICY = PolicyCollector()
_THIN_GRAPH: dict[str, Any] = {"min_evidence": DEFER_EVIDENCE}
_NOISY_GRAPH: dict[str, Any] = {**_THIN_GRAPH, "min_evidence_when": "stochastic"}
_VETO_GRAPH: dict[str, Any] = {**_NOISY_GRAPH, "policy_support": SUPPORT, "policy_support_when": "stochastic"}
# Where the graph acts, from each greedy pair's Good–Turing coverage and the learned policy's support of it.
_COVERAGE_GRAPH: dict[str, Any] = {"policy_support": SUPPORT, "policy_support_when": "coverage"}
# ... with the coverage pooled over the pairs (a Dirichlet process's N/(N + α̂)), which a pair seen once can have.
_DIRICHLET_GRAPH: dict[str, Any] = {"policy_support": SUPPORT, "policy_support_when": "dirichlet"}
# Box actions only: K-bins of the actions' first 2 principal components, at their quantiles (as the state φ bins
# its components), instead of K-bins of every action dimension (docs/method.md, "A φ for continuous actions").
_CONTINUOUS_ACTIONS: dict[str, Any] = {
    "action_phi": "pca",
    "action_phi_components": 2,
    "action_bins_strategy": "quantile",
}


def _ours(correction: SourceCorrection | None = None, **graph: Any) -> MethodSpec:
    """Both data, graph collection with ``graph`` overrides; ``correction`` default: eq. 14 as printed."""
    return MethodSpec(_BOTH, Eq14() if correction is None else correction, GraphCollector.of(**graph))


def _darc(correction: SourceCorrection) -> MethodSpec:
    return MethodSpec(_BOTH, correction, _POLICY)


METHODS: dict[str, MethodSpec] = {
    "source": MethodSpec(_SOURCE, RawRewards(), Collector()),
    "target": MethodSpec(_TARGET, RawRewards(), _POLICY),
    "darc": _darc(Eq14()),
    "ours": _ours(),
    "ours-no-intrinsic": _ours(alpha=0.0),
    "ours-no-filter": _ours(Eq14(graph_filter=False)),
    "ours-no-reward-mod": _ours(RawRewards()),
    # The safe-collection remedies (GraphConfig, docs/method.md "Safe collection") undone, together and one by one;
    # where a preset keeps eq. 7-8 and Algorithm 1 as printed (highway), these equal ours.
    "ours-printed-graph": _ours(**PRINTED_GRAPH),
    "ours-no-untried": _ours(**_printed("untried_value")),
    "ours-loop-bonus": _ours(**_printed("self_loop_bonus")),
    "ours-stale-loops": _ours(**_printed("exact_self_loops", "backup_before_acting")),
    "ours-count-bonus": _ours(**_printed("intrinsic_when")),
    # Bounded uses of the classifiers (beyond the paper; docs/method.md): `TransferConfig.correction`.
    "ours-filtered": _ours(Bounded()),
    "ours-filtered-no-filter": _ours(Bounded(source_filter="none")),
    "ours-filtered-eq14": _ours(Bounded(reward="eq14")),
    "ours-filtered-standardized": _ours(Bounded(reward="standardized")),
    "ours-filtered-clipped": _ours(Bounded(reward="clipped")),
    "ours-filtered-absolute-eta": _ours(Bounded(graph_eta="absolute")),
    "darc-filtered": _darc(Bounded()),
    # H2O (Niu et al., NeurIPS 2022): the classifiers' dynamics ratio weighs the source Bellman errors (H2O_CLIP);
    # raw source rewards, collection by the learned policy. Without H2O's CQL-style value penalty: every method here
    # shares one learner (AWAC), so the comparison isolates how each uses the classifiers' evidence.
    "h2o": _darc(CriticWeights()),
    # The graph defers to the learned policy where its greedy pair rests on too few transitions (GraphConfig.min_evidence).
    "ours-filtered-defer": _ours(Bounded(), **_THIN_GRAPH),
    # ... only where its p̂ shows noise (GraphConfig.min_evidence_when = "stochastic").
    "ours-filtered-defer-stochastic": _ours(Bounded(), **_NOISY_GRAPH),
    # ... and, there, also where the learned policy does not support the graph's action (GraphConfig.policy_support).
    "ours-filtered-supported": _ours(Bounded(), **_VETO_GRAPH),
    # ... with the correction chosen each iteration from the classifiers' evidence: eq. 14 where q_SA's held-out
    # accuracy shows the domains' (s, a) overlap, ours-filtered-supported's bounded correction where it does not.
    # Its graph merges continuous actions by projection (no effect on discrete actions).
    "ours-auto": _ours(ByEvidence(), **_VETO_GRAPH, **_CONTINUOUS_ACTIONS),
    # The same two parts made robust to noisy evidence (issue 34): eq. 14 (median-centred) or the bounded
    # correction, switching only on decisive evidence (RobustEvidence); the graph acts with probability
    # c + (1 − c)·s from its greedy pair's Good–Turing coverage c, with no global switch (GraphConfig.policy_support_when = "coverage").
    "ours-evidence": _ours(RobustEvidence(), **_COVERAGE_GRAPH, **_CONTINUOUS_ACTIONS),
    # ours-evidence with the guard only where q_SA's accuracy is undecided, eq. 14 as printed where it is used, and
    # the graph acting by the coverage pooled over its pairs (docs/method.md, "The reward-scale guard only where").
    "ours-robust": _ours(
        RobustEvidence(overlapping=Eq14(), guard="undecided"), **_DIRICHLET_GRAPH, **_CONTINUOUS_ACTIONS
    ),
    # ours with one of ours-evidence's parts each, to tell which part changes a result: its median-centred eq. 14,
    # or its graph that acts by its p̂'s coverage.
    "ours-centred": _ours(Eq14(centre="median")),
    "ours-coverage": _ours(**_COVERAGE_GRAPH),
    # ... and that graph with the coverage pooled over its pairs, the remedy for where ours-coverage loses (comb).
    "ours-dirichlet": _ours(**_DIRICHLET_GRAPH),
    # Eq. 14's Δr only where the target data hold (φ(s), a) (docs/method.md, "Δr only where the target identifies
    # it"); darc-supported-dr is the same change to the baseline, so that the two can be compared fairly.
    "ours-supported-dr": _ours(Eq14(support="target-pairs")),
    "darc-supported-dr": _darc(Eq14(support="target-pairs")),
    # Behaviour cloning of the source data: what a user has before any transfer (no reward, critic or target data).
    "bc": MethodSpec(_SOURCE, RawRewards(), Collector(), fit="cloning"),
}
"""The methods of §5 (Source, Target, DARC, Ours), three ablations of ours, and ``ours-filtered`` — ours with the
bounded corrections of :mod:`shiftrl.correction_maths` — with its ablations (each removes or replaces one part;
``darc-filtered`` collects with the learned policy instead of the graph), ``ours-filtered-defer``, whose graph
leaves thinly evidenced greedy choices to the learned policy (``GraphConfig.min_evidence``), and
``ours-filtered-defer-stochastic``, which does so only while the graph's dynamics look stochastic
(``GraphConfig.min_evidence_when``), and ``ours-filtered-supported``, which then also leaves to the learned policy
the greedy actions that policy does not support (``GraphConfig.policy_support``), ``ours-supported-dr`` /
``darc-supported-dr``, which add eq. 14's Δr only where the target data hold the pair (``Eq14.support``), and
``h2o`` (:class:`shiftrl.correction.CriticWeights`), ``ours-auto`` (the correction chosen from q_SA's held-out
accuracy, :class:`shiftrl.correction.ByEvidence`), ``ours-evidence`` (that choice made robust to noisy evidence,
:class:`shiftrl.correction.RobustEvidence`, with a graph that acts by its p̂'s coverage,
``GraphConfig.policy_support_when = "coverage"``) and ``bc``, behaviour cloning of the source data. Each is a
:class:`MethodSpec` of four parts."""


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
_EVIDENCE = "The correction chosen from the classifiers' evidence"
_PARTS = "ours-evidence's parts and a remedy of one, each alone on ours (diagnostic ablations)"
_GATED = "This project's Δr only where the target data identify it"
_PUBLISHED = "Published off-dynamics baselines added to the comparison"
_FREE = "The free baseline: the source data alone"


def _here(section: str) -> str:
    # The start of the docs/method.md heading that explains the method (the rest of a heading names the config).
    return f"this project: docs/method.md § {section}"


_SAFETY, _BOUNDS, _THIN = _here("Safe collection"), _here("Bounded uses"), _here("Deferring thin greedy choices")
_WHERE = _here("Δr only where the target data identify it")
_ROBUST = _here("A robust choice of the correction")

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
    "ours-auto": MethodInfo(
        _EVIDENCE,
        "ours: eq. 14 if q_SA's held-out accuracy < 0.9, else the top-50% filter",
        _here("Choosing the correction from the classifiers' evidence"),
    ),
    "ours-evidence": MethodInfo(
        _EVIDENCE,
        "ours-auto, robust: sticky choice, median-centred eq. 14, graph acts by its p̂'s coverage",
        _ROBUST,
    ),
    "ours-robust": MethodInfo(
        _EVIDENCE,
        "ours-evidence: eq. 14 as printed, guarded only while undecided; pooled coverage",
        _here("The reward-scale guard only where the accuracy is undecided"),
    ),
    "ours-centred": MethodInfo(_PARTS, "ours with eq. 14 less its median over the source (ours-evidence's)", _ROBUST),
    "ours-coverage": MethodInfo(_PARTS, "ours whose graph acts by its p̂'s coverage (ours-evidence's)", _ROBUST),
    "ours-dirichlet": MethodInfo(
        _PARTS, "ours-coverage with the coverage pooled over the graph's pairs", _here("The graph's coverage pooled")
    ),
    "ours-supported-dr": MethodInfo(_GATED, "ours adding Δr only where the target data hold (φ(s), a)", _WHERE),
    "darc-supported-dr": MethodInfo(_GATED, "darc adding Δr only where the target data hold (φ(s), a)", _WHERE),
    "bc": MethodInfo(_FREE, "behaviour cloning of the source actions; collects nothing", "standard baseline"),
}
"""One line per method of :data:`METHODS`, in its order, for ``shiftrl methods`` (a new method needs one here)."""


TargetRatio = float | Literal["pair", "contradicted", "replace"] | None
"""``TransferConfig.target_ratio``: None (the union), a share in (0, 1), ``"pair"`` (parity per (φ(s), a)),
``"contradicted"`` (parity only where the target contradicts the source) or ``"replace"`` (the target in place of
the source at its pairs)."""
PAIR_RATIOS = ("pair", "contradicted", "replace")
"""The values of ``target_ratio`` that read the run's index of (φ(s), a) pairs."""
LearnerStepsFrom = Literal["budget", "horizon"]
"""Where a run's learner step counts come from (:attr:`TransferConfig.learner_steps_from`)."""

HORIZON_ITERATION_SHARE = 0.25
"""The steps after each collection, as a share of the initial ``"horizon"`` steps: the learner continues from its
weights, but a relabel can change every source reward (eq. 14 ↔ bounded), so its values must move again. A quarter
is what one Acrobot probe needed (docs/method.md, "How many learner updates"); a budget, not a derived constant."""


def mean_episode_length(data: TransitionDataset) -> float:
    """Transitions per episode in ``data``, episodes as :meth:`TransitionDataset.episode_boundaries` splits them (by
    ``episode_ids`` when present, else at terminations and truncations; an unfinished last episode counts)."""
    if len(data) == 0:
        raise ValueError("mean_episode_length: the dataset is empty")
    return len(data) / (len(data.episode_boundaries()) - 1)


def horizon_learner_steps(gamma: float, tau: float, episode_length: float) -> int:
    """⌈H/τ⌉ with H = min(1/(1 − γ), ``episode_length``): gradient steps for a reward to reach the start of the
    data's effective horizon through a Polyak target critic, which moves a share τ towards the trained one per
    step (one step of bootstrapping per ~1/τ steps). γ = 0.99, τ = 0.005 and episodes of ≥ 100 steps give 20,000.
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma: expected a number in [0, 1), got {gamma}")
    if not 0.0 < tau <= 1.0:
        raise ValueError(f"tau: expected a number in (0, 1], got {tau}")
    if not episode_length >= 1.0:
        raise ValueError(f"episode_length: expected a number >= 1, got {episode_length}")
    horizon = min(1.0 / (1.0 - gamma), float(episode_length))
    return math.ceil(horizon / tau - 1e-9)  # the ε: 100/0.005 is 20000.000000000004 in floats


def learner_steps(config: TransferConfig, source: TransitionDataset) -> tuple[int, int]:
    """(steps on the initial data, steps after each collection) of a run with ``config`` on ``source``."""
    if config.learner_steps_from == "budget":
        return config.initial_learner_steps, config.learner_steps_per_iteration
    learner = config.learner_config
    initial = horizon_learner_steps(learner.gamma, learner.tau, mean_episode_length(source))
    return initial, math.ceil(HORIZON_ITERATION_SHARE * initial)


@dataclass(frozen=True)
class TransferConfig:
    """Budgets and parts of one Algorithm 2 run. Every method of a comparison uses the same values."""

    method: str = "ours"
    """One of: source, bc, target, darc, ours, ours-no-intrinsic, ours-no-filter, ours-no-reward-mod,
    ours-printed-graph, ours-no-untried, ours-loop-bonus, ours-stale-loops, ours-count-bonus, ours-filtered,
    ours-filtered-no-filter, ours-filtered-eq14, ours-filtered-standardized, ours-filtered-clipped,
    ours-filtered-absolute-eta, darc-filtered, ours-filtered-defer, ours-filtered-defer-stochastic,
    ours-filtered-supported, ours-auto, ours-evidence, ours-robust, ours-centred, ours-coverage, ours-dirichlet,
    ours-supported-dr, darc-supported-dr, h2o."""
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
    """Gradient steps on the initial data, before the first collection (so every method collects with a trained
    policy). Read only when ``learner_steps_from == "budget"``."""
    learner_steps_per_iteration: int = 2000
    """Gradient steps after each iteration's collection (training continues from the previous weights). Read only
    when ``learner_steps_from == "budget"``."""
    learner_steps_from: LearnerStepsFrom = added_field("horizon", legacy="budget")
    """Where the learner's step counts come from. ``"horizon"`` (the default since 2026-12-22): the data and the
    learner's γ and τ (:func:`horizon_learner_steps`): ⌈H/τ⌉ steps on the initial data and a quarter of that after
    each collection, with H = min(1/(1 − γ), the source data's mean episode length); the record states the counts
    used. ``"budget"``: the two fields above (every record made before the default changed, and the smoke presets,
    which test the plumbing). The same counts for every method of a comparison. Why: a Polyak target critic moves
    by τ per step, so a reward needs about 1/τ steps per step of bootstrapping; on Acrobot the quick preset's
    budget of 1,500 + 500 steps left the critics' Q at a seventh of the returns and every method that trains on
    target data at −500 (docs/method.md, "How many learner updates")."""
    classifier: ClassifierConfig = field(default_factory=ClassifierConfig)
    """Domain classifiers q_SA, q_SAS (eq. 2)."""
    graph: GraphConfig = field(default_factory=GraphConfig)
    """Transition graph, η filter, intrinsic reward weight α and value iteration (eq. 5–8)."""
    correction: CorrectionConfig = field(default_factory=CorrectionConfig)
    """Bounded uses of the classifiers by ``ours-filtered`` / ``darc-filtered`` and their ablations (reward-scale
    Δr, source filter, relative η); the paper's methods ignore it."""
    target_ratio: TargetRatio = "contradicted"
    """How much target data weigh in the learner's training data when a method uses both. ``"contradicted"`` (the
    default): at the pairs (φ(s), a) where some target transition reaches a successor φ(s') that the source's
    transitions there never reach (:func:`shiftrl.correction_maths.contradicted_pairs`), the target's transitions
    repeated until they count as much as the source's there; the union elsewhere (φ as ``graph`` names it, the same
    for every method). ``"pair"``: that parity at every pair the target data hold
    (:func:`shiftrl.correction_maths.pair_parity_repeats`), the union elsewhere. None: the plain union of
    Algorithm 2, where the target transitions count as often as they were seen. A number in (0, 1): that share of
    the data, target transitions repeated cyclically to reach it; 0.5 makes the target outvote the source where the
    two disagree about the same (s, a), and it also makes a few thousand random target transitions half of every
    batch. ``"replace"``: the source's transitions at the pairs the target data hold left out of the learner's data
    (before the method's correction), the union elsewhere: where the target has taken (s, a), its own outcomes are
    the learner's evidence. The default was 0.5 until the rule of docs/method.md ("The target share of the batch")
    chose the union (docs/runs/target_ratio_choice), the union until the rule of "The target per (φ(s), a) pair"
    chose ``"pair"`` (docs/runs/target_ratio_pair_choice; "Parity only where the target contradicts the source"
    kept it, docs/runs/target_ratio_contradicted_choice), and ``"pair"`` until the rule of "The target share under
    issue 35's 'no table gets worse'" chose ``"contradicted"``: at ``"pair"`` the paper's method loses the
    gridworld's optimum on two layouts."""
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
        ratio = self.target_ratio
        expected = "expected None, 'pair', 'contradicted', 'replace' or a number in (0, 1)"
        if isinstance(ratio, str) or isinstance(ratio, bool):
            if ratio not in PAIR_RATIOS:
                raise ValueError(f"target_ratio: {expected}, got {ratio!r}")
        elif ratio is not None and not (math.isfinite(ratio) and 0.0 < ratio < 1.0):
            raise ValueError(f"target_ratio: {expected}, got {ratio!r}")
        for name in ("iterations", "initial_learner_steps", "learner_steps_per_iteration"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {getattr(self, name)}")
        _check_one_of("learner_steps_from", self.learner_steps_from, LearnerStepsFrom)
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
def compose_training_data(
    spec: MethodSpec,
    source: TransitionDataset,
    target: TransitionDataset,
    classifier: Scorer | None,
    target_ratio: TargetRatio = None,
    correction: CorrectionConfig | None = None,
    graph: GraphConfig | None = None,
    evidence: dict[str, float] | None = None,
) -> TransitionDataset:
    """The offline learner's data for a method: (corrected) source and/or target transitions.

    With both and a numeric ``target_ratio``, target transitions are repeated cyclically so that they make up that
    share of the result (``round(ratio / (1 − ratio) · n_source)`` rows, counting the source transitions the method
    keeps; never fewer than the target data itself); with ``"pair"``, each is repeated as
    :func:`shiftrl.correction.target_pair_repeats` says, against the whole source; with ``"contradicted"``, the
    same but only at the pairs where the target contradicts the source; with ``"replace"``, the source
    transitions at pairs the target data hold (:func:`target_support`) are left out. ``correction`` is the run's :class:`CorrectionConfig` that a
    :class:`shiftrl.correction.Bounded` method reads (default ``CorrectionConfig()``). ``graph`` names φ for a
    support-gated method (default ``GraphConfig()``). ``evidence`` is the classifiers' held-out diagnostics, which
    a :class:`shiftrl.correction.ByEvidence` method reads.
    """
    corrector = SourceCorrector(
        spec.correction, correction or CorrectionConfig(), source, target, graph or GraphConfig()
    )
    uses_pairs = target_ratio in PAIR_RATIOS and spec.data.source and spec.data.target
    pairs = _TargetSupport(source, target, graph or GraphConfig()) if uses_pairs else None
    return _training_data(spec, corrector(classifier, evidence), target, target_ratio, pairs)[0]


def _training_data(
    spec: MethodSpec,
    corrected: CorrectedSource,
    target: TransitionDataset,
    target_ratio: TargetRatio,
    pairs: _TargetSupport | None = None,
) -> tuple[TransitionDataset, dict[str, float]]:
    """Lines 6–7's data from this iteration's corrected source, and the correction's diagnostics (``pairs``: the
    run's index of (φ(s), a) pairs, which ``target_ratio = "pair"`` reads)."""
    parts: list[TransitionDataset] = []
    info: dict[str, float] = {}
    n_source = 0
    if spec.data.source:
        keep = None
        if spec.data.target and target_ratio == "replace":
            if pairs is None:
                raise ValueError("target_ratio 'replace': expected the run's index of (φ(s), a) pairs, got None")
            keep = ~pairs(target)  # the target's own transitions are the evidence at its pairs
        source, info = corrected.learner_source(target, keep)
        if keep is not None:
            info["source_replaced"] = float(1.0 - keep.mean())
        n_source = len(source)
        parts.append(source)
    if spec.data.target:
        if spec.data.source and target_ratio in ("pair", "contradicted"):
            if pairs is None:
                raise ValueError(
                    f"target_ratio {target_ratio!r}: expected the run's index of (φ(s), a) pairs, got None"
                )
            repeats = pairs.repeats(target) if target_ratio == "pair" else pairs.contradicted_repeats(target)
            info["target_repeated"] = float(repeats.sum()) / max(1, len(target))
            target = target.subset(np.repeat(np.arange(len(target)), repeats))
        elif spec.data.source and isinstance(target_ratio, float | int):
            n = max(len(target), round(target_ratio / (1.0 - target_ratio) * n_source))
            target = target.subset(np.resize(np.arange(len(target)), n))
        parts.append(corrected.correction.weigh_target(target))
    return TransitionDataset.concat_all(parts), info


def make_method_learner(
    config: TransferConfig, observation_space: gym.spaces.Space[Any], action_space: gym.spaces.Space[Any], seed: int
) -> OfflineLearner:
    """The learner of ``config``'s method: the configured offline learner, or for a cloning method (``bc``)
    behaviour cloning with that learner's actor settings (network, learning rate, batch size)."""
    if config.spec.fit == "cloning":
        return BCLearner(observation_space, action_space, BCConfig.of(config.learner_config), seed)
    return make_learner(config.learner, observation_space, action_space, config.learner_config, seed=seed)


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
    if not isinstance(spec.collector, GraphCollector) or graph.policy_support == 0:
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
    learner = make_method_learner(config, obs_space, act_space, seed)
    n_obs = int(np.prod(source.obs_shape))
    classifier = DomainClassifier(n_obs, act_space, config.classifier, seed=seed) if spec.needs_classifier else None
    check_policy_support(config, act_space)
    graph_cfg = spec.graph_config(config.graph)
    target, graph, log = initial_target, None, _RunLog(config, seed)
    correct = SourceCorrector(spec.correction, config.correction, source, target, graph_cfg)
    # φ of the base graph config, not the method's: every method's target data weigh the same.
    uses_pairs = config.target_ratio in PAIR_RATIOS and spec.data.source and spec.data.target
    pairs = _TargetSupport(source, target, config.graph) if uses_pairs else None
    initial_steps, iteration_steps = learner_steps(config, source)
    if config.learner_steps_from != "budget":  # only then: older records stay byte-identical
        log.extra["learner_steps_initial"] = initial_steps
        log.extra["learner_steps_per_iteration"] = iteration_steps

    def train(corrected: CorrectedSource, steps: int) -> dict[str, float]:  # lines 6–7
        data, log.relabel = _training_data(spec, corrected, target, config.target_ratio, pairs)
        return learner.fit(data, steps, rng)

    with clock("classifiers"):  # Algorithm 2 line 4, on the initial data
        log.classifier = classifier.fit(source, target, rng) if classifier is not None else {}
        corrected = correct(classifier, log.classifier)
    with clock("learner"):  # every method collects with a policy trained on what it has
        train(corrected, initial_steps)
    log.evaluation(0, learner, eval_env_, rng, clock, on_iteration)
    for k in range(1, config.iterations + 1):  # line 3
        with clock("classifiers"):
            if classifier is not None and k > 1:  # line 4: continue training on the grown target data
                log.classifier = classifier.update(source, target, rng)
            # The iteration's one use of the classifiers: Δr (and q_SAS) on the source, for lines 5 and 6.
            corrected = correct(classifier, log.classifier)
        with clock("collect"):  # line 5: Algorithm 1 (graph) or the current learned policy
            policy: Policy | None = None
            if isinstance(spec.collector, GraphCollector):  # Algorithm 1: filtered source + all target data
                graph, log.graph_info = TransitionGraph.from_datasets(
                    source, target, corrected.graph_scores, None, embedding, action_embedding,
                    config=graph_cfg, keep_at_least=corrected.keep_at_least,
                )  # fmt: skip
                log.graph_eta = log.graph_info.eta if corrected.keep_at_least is not None else None
                policy = GraphBehaviourPolicy(
                    graph, None, learner.as_policy(config.collect_deterministic, rng), rng,
                    action_embedding=graph.action_embedding,
                )  # fmt: skip
            elif isinstance(spec.collector, PolicyCollector):
                policy = learner.as_policy(config.collect_deterministic, rng)
            if policy is not None:
                keys = (config.collision_key,) if config.collision_key else ()
                new = collect(env, policy, config.steps_per_iteration, rng, info_keys=keys)
                target = target.concat(new)
                log.collected(new, config.collision_key, policy)
        with clock("learner"):  # lines 6–7: the corrected source and the grown target data, train offline
            log.learner = train(corrected, iteration_steps)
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
        self.extra: dict[str, Any] = {}
        """Record fields of options that are off by default (written only when set)."""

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
            "collisions_per_1k_steps": record_float(per_thousand(hits, len(new))),
            "longest_collision_run": run,
        }
        if isinstance(policy, GraphBehaviourPolicy):
            self.pending["graph_hit_rate"] = record_float(policy.hit_rate)
            self.pending["graph_untried_steps"] = policy.n_untried_steps
            if policy.graph.config.policy_support > 0:  # only then: older records stay byte-identical
                self.pending["graph_vetoed_steps"] = policy.n_vetoed_steps
            if policy.concentration is not None:  # "dirichlet" only: c of a pair seen once, 1/(1 + α̂), finite
                self.pending["graph_coverage_once"] = record_float(1.0 / (1.0 + policy.concentration))
            if policy.graph.config.policy_support_when in ("coverage", "dirichlet"):  # only then, likewise
                self.pending["graph_steps"] = policy.n_graph_steps
                self.pending["graph_unsupported_steps"] = policy.n_unsupported_steps
                self.pending["graph_coverage_steps"] = policy.n_covered_steps
                if policy.n_covered_steps:  # the mean is undefined without a step at a recorded greedy pair
                    self.pending["graph_coverage_mean"] = record_float(policy.mean_coverage)
        if self.graph_info is not None:
            self.pending["source_kept"] = int(self.graph_info.n_source_kept)
            self.pending["source_total"] = int(self.graph_info.n_source_total)
            self.pending["graph_vertices"] = int(self.graph_info.n_vertices)
            self.pending["graph_edges"] = int(self.graph_info.n_edges)
        if self.graph_eta is not None:
            self.pending["graph_eta"] = record_float(self.graph_eta)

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
            "eval_return": record_float(res.mean_return),
            "eval_return_std": record_float(float(res.returns.std())),
            "eval_crash_rate": record_float(res.crash_rate),
            "collisions": self.pending.get("collisions", 0),
            "collisions_cumulative": self.collisions_total,
            "collisions_per_1k_steps": self.pending.get("collisions_per_1k_steps", 0.0),
            "longest_collision_run": self.pending.get("longest_collision_run", 0),
        }
        if interim is not None:  # only then does the count vary by row (older records stay byte-identical)
            row["eval_episodes"] = n_episodes
        row.update({k2: v for k2, v in self.pending.items() if k2 not in row})
        row.update(
            {
                f"classifier_{k2}": record_float(v)
                for k2, v in sorted(self.classifier.items())
                if k2 not in EVIDENCE_ONLY
            }
        )
        row.update({f"learner_{k2}": record_float(v) for k2, v in sorted(self.learner.items())})
        row.update({k2: record_float(v) for k2, v in sorted(self.relabel.items())})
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
            STABILITY_KEY: record_float(last_iterations_std([row["eval_return"] for row in self.iterations])),
            "final_crash_rate": last["eval_crash_rate"],
            "collisions": self.collisions_total,
            "collisions_per_1k_steps": record_float(per_thousand(self.collisions_total, self.interactions)),
            "longest_collision_run": self.longest_run,
            "worst_collisions_per_1k_steps": max(
                (row.get("collisions_per_1k_steps", 0.0) for row in self.iterations), default=0.0
            ),
            "target_interactions": self.interactions,
            **self.extra,
            "iterations": self.iterations,
        }
