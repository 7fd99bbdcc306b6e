"""The source correction as one part: how a method turns the domain classifiers into learner data and a graph η.

A method's use of the classifiers is one frozen :class:`SourceCorrection` — :class:`RawRewards`, :class:`Eq14`
(the paper's relabelling, optionally only on target-supported pairs), :class:`Bounded` (this project's filter and
reward corrections, relative η) or :class:`CriticWeights` (H2O). Algorithm 2 makes one :class:`SourceCorrector`
per run and calls it ONCE per iteration, right after line 4 has (re)trained the classifiers; the call scores the
source data once (eq. 14's Δr, and q_SAS only if something needs it) and returns a :class:`CorrectedSource`,
which gives

* the graph builder its η filter (:attr:`CorrectedSource.graph_scores`, :attr:`CorrectedSource.keep_at_least`;
  Algorithm 1 line 7), and
* after line 5's collection, the learner's source data and the relabelling's diagnostics
  (:meth:`CorrectedSource.learner_source`; line 6).

The second step takes the target data *after* the collection, because the support gate and the target-quantile
filter read them; the classifiers do not change in between, so Δr of the call serves both. The array arithmetic
stays in the pure functions of :mod:`shiftrl.correction_maths`; this module feeds them. It knows nothing of
:mod:`shiftrl.transfer` (imports flow transfer → correction → correction_maths).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import ClassVar, Literal, Protocol

import numpy as np

from shiftrl.correction_maths import (
    DELTA_CENTRES,
    DELTA_SUPPORTS,
    CorrectionConfig,
    DeltaCentre,
    DeltaSupport,
    GraphEta,
    RewardCorrection,
    SourceFilter,
    contradicted_pairs,
    correct_delta_reward,
    delta_within_reward_scale,
    dynamics_ratio_weights,
    median_centred_delta,
    pair_parity_repeats,
    pair_support_mask,
    source_filter_mask,
    sticky_evidence_choice,
    support_gated_delta,
)
from shiftrl.data import TransitionDataset
from shiftrl.graph import ActionEmbedding, Embedding, GraphConfig, make_action_embedding, make_embedding
from shiftrl.learners.common import CRITIC_WEIGHT

__all__ = [
    "EVIDENCE_ACCURACY",
    "EVIDENCE_Z",
    "H2O_CLIP",
    "Bounded",
    "ByEvidence",
    "CorrectedSource",
    "CriticWeights",
    "Eq14",
    "RawRewards",
    "RobustEvidence",
    "Scorer",
    "SourceCorrection",
    "SourceCorrector",
    "correct_source",
    "relabel_source",
    "target_pair_repeats",
    "target_support",
]

EVIDENCE_ACCURACY = 0.9
"""``ByEvidence.threshold``: at or above this held-out balanced accuracy of q_SA(target | s, a), the two domains'
(s, a) occupancies barely overlap (fewer than 1 held-out pair in 10 is mistaken for the other domain's), eq. 14's
ratio of the two classifiers' odds is then estimated where one domain has almost no data, and the bounded
correction is used instead. Stated before the runs that test it, from the accuracies already recorded: 0.63–0.86
on the five gridworld layouts (where eq. 14 works), 0.999–1.000 on highway and 0.97–1.00 on the MuJoCo development
tasks (where eq. 14's Δr is −7 to −8 nats per step; docs/method.md, "Choosing the correction from the
classifiers' evidence")."""

EVIDENCE_Z = 2.0
"""``RobustEvidence.z``: the choice switches only when q_SA's accuracy lies more than 2 σ from the threshold
(:func:`shiftrl.correction_maths.sticky_evidence_choice`). Not tuned: the conventional two-sided 95% level."""

H2O_CLIP = (1e-5, 1.0)
"""[low, high] of ``h2o``'s dynamics-ratio weights: the clip of H2O's authors' code (``clip_dynamics_ratio_min``
/ ``_max``). High = 1: a source transition never weighs more than a target one."""


class Scorer(Protocol):
    """What a correction asks of the domain classifiers (``shiftrl.classifiers.DomainClassifier``)."""

    def delta_reward(self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
        """Eq. 14's Δr per transition."""
        ...

    def prob_target(self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
        """q_SAS(target | s, a, s') per transition."""
        ...


def _score(kind: str, data: TransitionDataset, classifier: Scorer) -> np.ndarray:
    args = (data.observations, data.actions, data.next_observations)
    return classifier.delta_reward(*args) if kind == "delta_r" else classifier.prob_target(*args)


# ------------------------------------------------------------------------------------------------ the parts
@dataclass(frozen=True, kw_only=True)
class SourceCorrection:
    """The use of the classifiers shared by every correction: Algorithm 1 line 7's η filter of the graph."""

    graph_filter: bool = True
    """Filter the source transitions entering the graph by q_SAS > η (``False``: all enter, as ``ours-no-filter``)."""

    uses_delta: ClassVar[bool] = False
    """Whether the learner's source data need eq. 14's Δr (then the per-iteration call computes it)."""

    def needs_classifier(self, builds_graph: bool) -> bool:
        """Whether a method with this correction trains the classifiers (``builds_graph``: its collector's)."""
        return self.uses_delta or (builds_graph and self.graph_filter)

    def resolve(self, base: CorrectionConfig) -> SourceCorrection:
        """This correction with the run's :class:`CorrectionConfig` filled in (only :class:`Bounded` reads it)."""
        return self

    def choose(
        self, evidence: Mapping[str, float], history: Sequence[Mapping[str, float]] = ()
    ) -> tuple[SourceCorrection, dict[str, float]]:
        """The correction this iteration uses, given the classifiers' held-out diagnostics (``history``: those of
        the earlier iterations, oldest first), and what to record of the choice (only :class:`ByEvidence` and
        :class:`RobustEvidence` choose; every other correction is itself, recording nothing)."""
        return self, {}

    def delta_info(self, delta: np.ndarray | None) -> dict[str, float]:
        """What this (choosing) correction records of eq. 14's Δr every iteration, whatever it chose."""
        return {}

    reads_delta_scale: ClassVar[bool] = False
    """Whether :meth:`choose` reads eq. 14's scale against the rewards (``delta_abs_median`` and
    ``reward_abs_mean`` in its evidence: :class:`RobustEvidence`)."""

    @property
    def keep_at_least(self) -> float | None:
        """ξ_g of the relative η (None: Algorithm 1's absolute η)."""
        return None

    @property
    def support_gated(self) -> bool:
        """Whether Δr is added only on source pairs the target data hold (needs the run's support index)."""
        return False

    def correct(
        self,
        source: TransitionDataset,
        delta: np.ndarray | None,
        target: TransitionDataset,
        scores: _SourceScores,
        supported: np.ndarray | None,
    ) -> tuple[TransitionDataset, dict[str, float]]:
        """Line 6: the learner's source data and diagnostics (``delta`` is Δr on ``source`` if ``uses_delta``)."""
        return source, {}

    def weigh_target(self, target: TransitionDataset) -> TransitionDataset:
        """The target part of the learner's data (only :class:`CriticWeights` marks it)."""
        return target


@dataclass(frozen=True, kw_only=True)
class RawRewards(SourceCorrection):
    """Source rewards as they are: the learner's data use no classifier (``source``, ``ours-no-reward-mod``)."""


@dataclass(frozen=True, kw_only=True)
class Eq14(SourceCorrection):
    """The paper's relabelling r + Δr of eq. 3/14 (§4.1, Algorithm 2 line 6) and the absolute η."""

    support: DeltaSupport = "everywhere"
    """Where Δr is added: ``everywhere`` (as printed) or ``target-pairs`` (only on source transitions whose pair
    (φ(s), a) the target data hold, with φ of the method's graph config; :func:`support_gated_delta`)."""
    centre: DeltaCentre = "none"
    """What Δr is centred on before it is added: ``none`` (as printed) or ``median``, Δr − median(Δr) over the
    source transitions (:func:`shiftrl.correction_maths.median_centred_delta`; records ``relabel_delta_median``).
    Why: where q_SA separates the domains, almost every source transition gets the same large negative Δr, whose
    constant part pays the learner to end the episode (docs/method.md, "A robust choice of the correction")."""

    uses_delta: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if self.support not in DELTA_SUPPORTS:
            raise ValueError(f"support: unknown choice {self.support!r} (valid: {', '.join(DELTA_SUPPORTS)})")
        if self.centre not in DELTA_CENTRES:
            raise ValueError(f"centre: unknown choice {self.centre!r} (valid: {', '.join(DELTA_CENTRES)})")

    @property
    def support_gated(self) -> bool:
        return self.support == "target-pairs"

    def correct(
        self,
        source: TransitionDataset,
        delta: np.ndarray | None,
        target: TransitionDataset,
        scores: _SourceScores,
        supported: np.ndarray | None,
    ) -> tuple[TransitionDataset, dict[str, float]]:
        assert delta is not None  # uses_delta: the call computed it
        info: dict[str, float] = {}
        if self.centre == "median":
            centred, median = median_centred_delta(delta)
            delta, info["relabel_delta_median"] = centred.astype(np.float32), median
        if not self.support_gated:
            return _relabelled(source, delta, None), info
        if supported is None:
            raise ValueError("supported: a correction with support='target-pairs' needs the run's support index")
        return _relabelled(source, delta, supported), {**info, "relabel_supported": float(supported.mean())}


@dataclass(frozen=True, kw_only=True)
class Bounded(SourceCorrection):
    """This project's bounded use of the classifiers (docs/method.md, "Bounded uses"): the run's
    :class:`CorrectionConfig` with this method's ablation — a filter of the learner's source data, a reward-scale
    Δr over the kept transitions, and the relative η."""

    reward: RewardCorrection | None = None
    """The ablation's ``CorrectionConfig.reward`` (None: the run's)."""
    source_filter: SourceFilter | None = None
    """The ablation's ``CorrectionConfig.source_filter`` (None: the run's)."""
    graph_eta: GraphEta | None = None
    """The ablation's ``CorrectionConfig.graph_eta`` (None: the run's)."""
    config: CorrectionConfig | None = None
    """The resolved config (:meth:`resolve` sets it from the run's; None before)."""

    uses_delta: ClassVar[bool] = True

    def config_for(self, base: CorrectionConfig) -> CorrectionConfig:
        """``base`` with this ablation's fields."""
        return replace(
            base,
            reward=base.reward if self.reward is None else self.reward,
            source_filter=base.source_filter if self.source_filter is None else self.source_filter,
            graph_eta=base.graph_eta if self.graph_eta is None else self.graph_eta,
        )

    def resolve(self, base: CorrectionConfig) -> Bounded:
        return replace(self, config=self.config_for(base))

    @property
    def _config(self) -> CorrectionConfig:
        if self.config is None:
            raise ValueError("Bounded: resolve(run's CorrectionConfig) first")
        return self.config

    @property
    def keep_at_least(self) -> float | None:
        # The relative η: keep at least the top ξ_g of the source by q_SAS.
        return self._config.graph_xi if self._config.graph_eta == "relative" else None

    def correct(
        self,
        source: TransitionDataset,
        delta: np.ndarray | None,
        target: TransitionDataset,
        scores: _SourceScores,
        supported: np.ndarray | None,
    ) -> tuple[TransitionDataset, dict[str, float]]:
        assert delta is not None  # uses_delta: the call computed it
        return _bounded(source, delta, target, scores, self._config)


@dataclass(frozen=True, kw_only=True)
class CriticWeights(SourceCorrection):
    """H2O (Niu et al. 2022): raw source rewards; the source Bellman errors weighed by clip(exp(Δr))."""

    clip: tuple[float, float] = H2O_CLIP
    """[low, high] of the weights (:func:`dynamics_ratio_weights`)."""

    uses_delta: ClassVar[bool] = True

    def correct(
        self,
        source: TransitionDataset,
        delta: np.ndarray | None,
        target: TransitionDataset,
        scores: _SourceScores,
        supported: np.ndarray | None,
    ) -> tuple[TransitionDataset, dict[str, float]]:
        assert delta is not None  # uses_delta: the call computed it
        weights = dynamics_ratio_weights(delta, *self.clip)
        out = source.with_infos(**{CRITIC_WEIGHT: weights.astype(np.float32)})
        return out, {"critic_weight_mean": float(weights.mean()), "critic_weight_min": float(weights.min())}

    def weigh_target(self, target: TransitionDataset) -> TransitionDataset:
        # Target transitions count fully (and concat keeps only the info columns both parts share).
        return target.with_infos(**{CRITIC_WEIGHT: np.ones(len(target), dtype=np.float32)})


@dataclass(frozen=True, kw_only=True)
class ByEvidence(SourceCorrection):
    """Eq. 14 where the classifiers' evidence supports it, the bounded correction where it does not: chosen each
    iteration from q_SA's held-out balanced accuracy (``acc_sa`` of
    :meth:`shiftrl.classifiers.DomainClassifier.fit` / ``update``).

    Eq. 14 is a difference of two log-odds, log q_SAS/(1 − q_SAS) − log q_SA/(1 − q_SA). It estimates the
    dynamics ratio p_T(s'|s,a)/p_S(s'|s,a) only where both domains visit (s, a): where q_SA separates them, both
    odds saturate, their difference is set by extrapolation, and it comes out at several nats per step (highway,
    MuJoCo). q_SA's held-out accuracy measures that overlap with no reference to rewards or to a task, so the
    choice is scale-free: below ``threshold`` the ``overlapping`` correction (eq. 14 as printed), at or above it
    the ``separated`` one (:class:`Bounded`: a filter by Δr's rank, which saturation does not break). Each
    iteration records ``relabel_eq14`` (1 if eq. 14 was used) and ``relabel_acc_sa``.
    """

    threshold: float = EVIDENCE_ACCURACY
    """q_SA held-out balanced accuracy at or above which ``separated`` is used (:data:`EVIDENCE_ACCURACY`)."""
    overlapping: SourceCorrection = field(default_factory=Eq14)
    """The correction where the domains' (s, a) overlap (accuracy below ``threshold``): eq. 14 as printed."""
    separated: SourceCorrection = field(default_factory=Bounded)
    """The correction where q_SA separates the domains: :class:`Bounded` (the run's :class:`CorrectionConfig`)."""

    uses_delta: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if not (0.5 < self.threshold <= 1.0):
            raise ValueError(f"threshold: expected a balanced accuracy in (0.5, 1], got {self.threshold!r}")
        for name in ("overlapping", "separated"):
            if isinstance(getattr(self, name), ByEvidence):
                raise ValueError(f"{name}: expected a correction that does not choose itself, got ByEvidence")

    def needs_classifier(self, builds_graph: bool) -> bool:
        return True  # the choice reads the classifiers' accuracy

    def resolve(self, base: CorrectionConfig) -> ByEvidence:
        return replace(self, overlapping=self.overlapping.resolve(base), separated=self.separated.resolve(base))

    @property
    def support_gated(self) -> bool:
        return self.overlapping.support_gated or self.separated.support_gated

    def choose(
        self, evidence: Mapping[str, float], history: Sequence[Mapping[str, float]] = ()
    ) -> tuple[SourceCorrection, dict[str, float]]:
        if "acc_sa" not in evidence:
            raise ValueError("ByEvidence: needs the classifiers' held-out diagnostics (acc_sa), got none")
        acc = float(evidence["acc_sa"])
        if not np.isfinite(acc):
            raise ValueError(f"ByEvidence: acc_sa is {acc!r}, expected a finite accuracy")
        use_eq14 = acc < self.threshold
        chosen = self.overlapping if use_eq14 else self.separated
        return chosen, {"relabel_eq14": float(use_eq14), "relabel_acc_sa": acc}


@dataclass(frozen=True, kw_only=True)
class RobustEvidence(ByEvidence):
    """:class:`ByEvidence` made robust to noisy evidence: the choice switches only when q_SA's held-out accuracy
    is decisively on the other side of ``threshold``, and eq. 14's branch is median-centred.

    Per iteration, :func:`shiftrl.correction_maths.sticky_evidence_choice` over this run's accuracies so far: the
    first iteration takes the point estimate; later ones switch only where ``|acc − threshold| > z·σ``, σ
    combining the held-out standard error (``acc_sa_se``) and the accuracy's variation between iterations, and
    otherwise keep the previous choice (docs/method.md, "A robust choice of the correction"). Eq. 14 is used only
    where, besides, its typical |Δr| stays within the per-step reward's scale
    (:func:`shiftrl.correction_maths.delta_within_reward_scale`): a Δr larger than the reward would decide on its own
    what the learner optimises, whatever q_SA's accuracy says. Records every iteration ``relabel_eq14``,
    ``relabel_acc_sa``, ``relabel_acc_sa_se``, ``relabel_acc_sa_sigma``, ``relabel_delta_abs_median``,
    ``relabel_reward_abs_mean``, ``relabel_delta_within`` and ``relabel_delta_median`` (eq. 14's median Δr over
    the source, whichever correction was chosen).
    """

    reads_delta_scale: ClassVar[bool] = True

    z: float = EVIDENCE_Z
    """σ the accuracy must clear to switch (:data:`EVIDENCE_Z`)."""
    overlapping: SourceCorrection = field(default_factory=lambda: Eq14(centre="median"))
    """The correction where the domains' (s, a) overlap: eq. 14 less its median over the source."""
    guard: Literal["always", "undecided"] = "always"
    """When the reward-scale guard applies. ``"always"``: in every iteration (``ours-evidence``). ``"undecided"``:
    only in an iteration whose accuracy lies within ``z``·σ of ``threshold``, where the accuracy alone does not
    decide; where it is decisively below, eq. 14 is used whatever its scale (``ours-robust``; docs/method.md, "The
    reward-scale guard only where the accuracy is undecided"). Each iteration then also records
    ``relabel_acc_decisive``."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.z, bool) or not isinstance(self.z, int | float) or not (np.isfinite(self.z) and self.z > 0):
            raise ValueError(f"z: expected a finite value > 0, got {self.z!r}")
        if self.guard not in ("always", "undecided"):
            raise ValueError(f"guard: expected 'always' or 'undecided', got {self.guard!r}")

    def resolve(self, base: CorrectionConfig) -> RobustEvidence:
        return replace(self, overlapping=self.overlapping.resolve(base), separated=self.separated.resolve(base))

    def choose(
        self, evidence: Mapping[str, float], history: Sequence[Mapping[str, float]] = ()
    ) -> tuple[SourceCorrection, dict[str, float]]:
        rows = [*history, evidence]
        for i, row in enumerate(rows):
            for key in ("acc_sa", "acc_sa_se"):
                if key not in row or not np.isfinite(float(row[key])):
                    got = row.get(key, "none")
                    raise ValueError(f"RobustEvidence: needs a finite {key} in every iteration's diagnostics, "
                                     f"iteration {i} has {got!r}")  # fmt: skip
        acc = np.array([float(row["acc_sa"]) for row in rows])
        se = np.array([float(row["acc_sa_se"]) for row in rows])
        use, sigma = sticky_evidence_choice(acc, se, self.threshold, self.z)
        info = {
            "relabel_acc_sa": float(acc[-1]),
            "relabel_acc_sa_se": float(se[-1]),
            "relabel_acc_sa_sigma": float(sigma[-1]),
        }
        within = True
        if "delta_abs_median" in evidence:  # SourceCorrector adds it where the classifiers give a Δr
            delta_scale, reward_scale = float(evidence["delta_abs_median"]), float(evidence["reward_abs_mean"])
            within = delta_scale <= reward_scale
            info.update(
                relabel_delta_abs_median=delta_scale,
                relabel_reward_abs_mean=reward_scale,
                relabel_delta_within=float(within),
            )
        if self.guard == "undecided":
            # The accuracy decides alone where it is decisive: the same test as the sticky choice's switch.
            decisive = bool(abs(acc[-1] - self.threshold) > self.z * sigma[-1])
            info["relabel_acc_decisive"] = float(decisive)
            within = within or decisive
        use_eq14 = bool(use[-1]) and within
        chosen = self.overlapping if use_eq14 else self.separated
        return chosen, {"relabel_eq14": float(use_eq14), **info}

    def delta_info(self, delta: np.ndarray | None) -> dict[str, float]:
        return {} if delta is None else {"relabel_delta_median": float(np.median(delta))}


# ------------------------------------------------------------------------------------------- the arithmetic
def _delta_on(source: TransitionDataset, classifier: Scorer) -> np.ndarray:
    """Eq. 14's Δr on every source transition."""
    return classifier.delta_reward(source.observations, source.actions, source.next_observations)


def _relabelled(source: TransitionDataset, delta: np.ndarray, supported: np.ndarray | None) -> TransitionDataset:
    if supported is not None:
        delta = support_gated_delta(delta, supported).astype(np.float32)
    return source.with_rewards(source.rewards + delta)


def _bounded(
    source: TransitionDataset,
    delta: np.ndarray,
    target: TransitionDataset,
    scores: _SourceScores,
    correction: CorrectionConfig,
) -> tuple[TransitionDataset, dict[str, float]]:
    """:func:`correct_source` on a Δr already computed (``scores`` gives q_SAS on the source and the target's)."""
    if correction.source_filter == "none":
        kept = np.arange(len(source))
    else:
        score = delta if correction.filter_score == "delta_r" else scores.prob_target_source()
        # Only the target-quantile filter looks at the target data's scores.
        target_score = (
            _score(correction.filter_score, target, scores.classifier)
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


def relabel_source(
    source: TransitionDataset, classifier: Scorer, supported: np.ndarray | None = None
) -> TransitionDataset:
    """Algorithm 2 line 6: source transitions with rewards r + Δr (eq. 3, estimated by eq. 14).

    ``supported`` (bool, one per source transition; see :func:`target_support`) adds Δr only where it is True.
    """
    delta = classifier.delta_reward(source.observations, source.actions, source.next_observations)
    return _relabelled(source, delta, supported)


def correct_source(
    source: TransitionDataset,
    target: TransitionDataset,
    classifier: Scorer,
    correction: CorrectionConfig,
) -> tuple[TransitionDataset, dict[str, float]]:
    """Algorithm 2 line 6 for the bounded methods: the kept source transitions with r + corrected Δr.

    First the learner's filter keeps the source transitions that look most plausible in the target, then Δr
    (eq. 14) is corrected over the *kept* ones (:mod:`shiftrl.correction_maths`). The order matters: centred over all
    source transitions, the correction of the kept — above-average — half would be positive on average, a constant
    bonus per step that turns wandering into the optimum in a task with a step penalty (gridworld: every seed
    scored −50 that way); centred over the kept ones it adds nothing on average. Returns the data and diagnostics:
    ``relabel_kept`` (transitions kept), ``relabel_delta_mean`` (mean eq. 14 Δr over all source transitions) and
    ``relabel_correction_{mean,min,max}`` (of what was added to the kept rewards).
    """
    delta = classifier.delta_reward(source.observations, source.actions, source.next_observations)
    return _bounded(source, delta, target, _SourceScores(source, classifier), correction)


# ----------------------------------------------------------------------------------------- support index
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


def target_pair_repeats(source: TransitionDataset, target: TransitionDataset, graph: GraphConfig) -> np.ndarray:
    """(N_target,) int64: how often each target transition enters the learner's data so that the target counts as
    much as the source at every pair (φ(s), a) the target data hold (:func:`pair_parity_repeats`).

    φ and the action bins as in :func:`target_support`.
    """
    return _TargetSupport(source, target, graph).repeats(target)


class _TargetSupport:
    """:func:`target_support` and :func:`target_pair_repeats` for one run, whose source is fixed and whose target
    data only grow by appending.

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
        self._source_rows: np.ndarray | None = None  # (φ(s), a, φ(s')) rows, on first use ("contradicted" only)
        self._target_next = np.zeros(0, dtype=np.int64)
        self._source = source

    def _key(self, target: TransitionDataset) -> None:
        n = len(self.target_keys)
        if len(target) < n:
            raise ValueError(f"target: expected at least the {n} transitions seen before, got {len(target)}")
        if len(target) > n:  # only the appended rows are new
            added = target.subset(np.arange(n, len(target)))
            self.target_keys = np.concatenate([self.target_keys, _pair_keys(added, self.embedding, self.actions)])

    def _next_keys(self, target: TransitionDataset) -> tuple[np.ndarray, np.ndarray]:
        """(N_source, 3) and (N_target, 3) int64 rows (φ(s), a, φ(s')), the target's keyed as :meth:`_key` does."""
        self._key(target)
        if self._source_rows is None:  # the source is fixed: its rows are stacked once
            next_keys = self.embedding.keys(self._source.next_observations).astype(np.int64)
            self._source_rows = np.column_stack([self.source_keys, next_keys])
        n = len(self._target_next)
        if len(target) > n:
            added = self.embedding.keys(target.next_observations[n:]).astype(np.int64)
            self._target_next = np.concatenate([self._target_next, added])
        return self._source_rows, np.column_stack([self.target_keys, self._target_next])

    def __call__(self, target: TransitionDataset) -> np.ndarray:
        """(N_source,) bool: the source transitions whose pair the target data hold."""
        self._key(target)
        return pair_support_mask(self.source_keys, self.target_keys)

    def repeats(self, target: TransitionDataset) -> np.ndarray:
        """(N_target,) int64: each target transition's count in the learner's data (:func:`pair_parity_repeats`)."""
        self._key(target)
        return pair_parity_repeats(self.target_keys, self.source_keys)

    def contradicted_repeats(self, target: TransitionDataset) -> np.ndarray:
        """(N_target,) int64: :meth:`repeats` at the pairs where the target contradicts the source
        (:func:`contradicted_pairs`), 1 (the union's count) elsewhere."""
        source, rows = self._next_keys(target)
        return np.where(contradicted_pairs(rows, source), self.repeats(target), 1).astype(np.int64)


# ------------------------------------------------------------------------------------ one call per iteration
class _SourceScores:
    """The classifiers' q_SAS on the source, computed on first use and then reused (the graph and a q_SAS filter
    both read it); also the graph builder's stand-in classifier (``SupportsProbTarget``) for the same source."""

    def __init__(self, source: TransitionDataset, classifier: Scorer) -> None:
        self.source, self.classifier = source, classifier
        self._prob: np.ndarray | None = None
        self._parent: _SourceScores | None = None  # set by restricted()
        self._keep: np.ndarray | None = None

    def prob_target_source(self) -> np.ndarray:
        if self._prob is None:
            if self._parent is not None and self._keep is not None:
                self._prob = self._parent.prob_target_source()[self._keep]
            else:
                self._prob = _score("q_sas", self.source, self.classifier)
        return self._prob

    def prob_target(self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
        if observations is not self.source.observations:  # a stand-in for this source only
            raise ValueError("prob_target: these scores are of the run's source data only")
        return self.prob_target_source()

    def restricted(self, keep: np.ndarray, source: TransitionDataset) -> _SourceScores:
        """The same scores on ``source`` = this source's rows where ``keep`` (computed here, then indexed: a row's
        score never depends on which other rows are scored with it)."""
        out = _SourceScores(source, self.classifier)
        out._parent, out._keep = self, keep
        return out


class CorrectedSource:
    """What one :class:`SourceCorrector` call returns: the η filter for the graph (line 5) and, once the collection
    has grown the target data, the learner's source data (line 6)."""

    def __init__(
        self,
        correction: SourceCorrection,
        source: TransitionDataset,
        classifier: Scorer | None,
        support: _TargetSupport | None,
        delta: np.ndarray | None = None,
    ) -> None:
        self.correction, self.source, self.support = correction, source, support
        self.choice: dict[str, float] = {}  # what SourceCorrector recorded of a ByEvidence choice
        self.scores = _SourceScores(source, classifier) if classifier is not None else None
        # Eq. 14's Δr on the source: once per call, for whatever of the learner's correction needs it (``delta``:
        # already computed by SourceCorrector for a choice that reads it).
        self.delta: np.ndarray | None = delta
        if delta is None and correction.uses_delta and classifier is not None:
            self.delta = _delta_on(source, classifier)

    @property
    def graph_scores(self) -> _SourceScores | None:
        """q_SAS for Algorithm 1 line 7's filter (None: every source transition enters the graph)."""
        return self.scores if self.correction.graph_filter else None

    @property
    def keep_at_least(self) -> float | None:
        """ξ_g for ``TransitionGraph.from_datasets`` (None: the absolute η as printed)."""
        return self.correction.keep_at_least

    def learner_source(
        self, target: TransitionDataset, keep: np.ndarray | None = None
    ) -> tuple[TransitionDataset, dict[str, float]]:
        """Line 6: the learner's source data and the relabelling's diagnostics, against the target data so far.

        ``keep`` (bool, one per source transition): the rows the correction sees at all (None: every row;
        ``TransferConfig.target_ratio = "replace"`` leaves out those at pairs the target data hold).
        """
        source, delta, scores = self.source, self.delta, self.scores
        supported = self.support(target) if self.support is not None and scores is not None else None
        if keep is not None:
            source = source.subset(np.flatnonzero(keep))
            delta = None if delta is None else delta[keep]
            supported = None if supported is None else supported[keep]
            scores = None if scores is None else scores.restricted(keep, source)
        if scores is None:  # a method without classifiers trains on the source as it is
            return source, {}
        data, info = self.correction.correct(source, delta, target, scores, supported)
        return data, {**info, **self.choice}


class SourceCorrector:
    """A method's :class:`SourceCorrection` for one run: call it once per Algorithm 2 iteration.

    ``graph`` names φ for a support-gated correction; the index of the source's pairs is built once, on the source
    and the initial target data (:class:`_TargetSupport`).
    """

    def __init__(
        self,
        correction: SourceCorrection,
        base: CorrectionConfig,
        source: TransitionDataset,
        target: TransitionDataset,
        graph: GraphConfig,
    ) -> None:
        self.correction, self.source = correction.resolve(base), source
        self.support = _TargetSupport(source, target, graph) if self.correction.support_gated else None
        self.history: list[dict[str, float]] = []  # the distinct evidence of the earlier calls, oldest first

    def __call__(self, classifier: Scorer | None, evidence: Mapping[str, float] | None = None) -> CorrectedSource:
        """This iteration's corrected source; ``evidence`` is the classifiers' latest held-out diagnostics (the
        dict ``DomainClassifier.fit`` / ``update`` returned), which a :class:`ByEvidence` correction reads."""
        current = {} if evidence is None else dict(evidence)
        # Algorithm 2 reuses line 4's diagnostics when it did not retrain (iteration 1): the same evidence once.
        history = self.history[:-1] if self.history and self.history[-1] == current else self.history
        delta = None
        if self.correction.reads_delta_scale and classifier is not None:
            delta = _delta_on(self.source, classifier)
            _, delta_scale, reward_scale = delta_within_reward_scale(delta, self.source.rewards)
            correction, choice = self.correction.choose(
                {**current, "delta_abs_median": delta_scale, "reward_abs_mean": reward_scale}, history
            )
        else:
            correction, choice = self.correction.choose(current, history)
        corrected = CorrectedSource(correction, self.source, classifier, self.support, delta)
        corrected.choice = {**choice, **self.correction.delta_info(corrected.delta)}
        if not self.history or self.history[-1] != current:
            self.history.append(current)
        return corrected
