"""Algorithm 2 (shiftrl.transfer): the pieces exactly, the whole loop's contract and determinism."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from shiftrl.config import apply_overrides
from shiftrl.correction import Bounded, Eq14, RobustEvidence, SourceCorrector, _TargetSupport
from shiftrl.correction_maths import CorrectionConfig, top_fraction_mask
from shiftrl.data import TransitionDataset
from shiftrl.envs.gridworld import GridWorld
from shiftrl.experiments.gridworld import PRESETS, make_source_data, make_target_data, run_gridworld
from shiftrl.graph import SAFE_COLLECTION, GraphConfig
from shiftrl.learners import LearnerBase
from shiftrl.transfer import (
    DEFER_EVIDENCE,
    METHODS,
    SUPPORT,
    Collector,
    DataUse,
    GraphCollector,
    MethodSpec,
    TransferConfig,
    compose_training_data,
    correct_source,
    horizon_learner_steps,
    learner_steps,
    mean_episode_length,
    relabel_source,
    run_transfer,
    target_support,
)


class StubClassifier:
    """Δr = −(index of the action): exact, known relabelled rewards."""

    def delta_reward(self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
        return -actions.astype(np.float32)

    def prob_target(self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(actions.astype(np.float64)))  # q_SAS = sigmoid(−a): same order as Δr


def tiny(n: int, reward: float) -> TransitionDataset:
    return TransitionDataset(
        observations=np.eye(4, dtype=np.float32)[np.arange(n) % 4],
        actions=np.arange(n) % 3,
        rewards=np.full(n, reward, np.float32),
        next_observations=np.eye(4, dtype=np.float32)[(np.arange(n) + 1) % 4],
        terminations=np.zeros(n, bool),
        truncations=np.zeros(n, bool),
    )


def test_relabel_source_adds_delta_r() -> None:
    src = tiny(5, 1.0)
    out = relabel_source(src, StubClassifier())  # type: ignore[arg-type]
    assert out.rewards.tolist() == [1.0, 0.0, -1.0, 1.0, 0.0]
    assert src.rewards.tolist() == [1.0] * 5  # never mutated


@pytest.mark.parametrize(
    ("method", "n", "rewards"),
    [
        ("source", 3, [1.0, 1.0, 1.0]),
        ("target", 2, [5.0, 5.0]),
        ("darc", 5, [1.0, 0.0, -1.0, 5.0, 5.0]),
        ("ours", 5, [1.0, 0.0, -1.0, 5.0, 5.0]),
        ("ours-no-reward-mod", 5, [1.0, 1.0, 1.0, 5.0, 5.0]),
        # the target holds (s0, a0) and (s1, a1), not (s2, a2): the third source row keeps its reward
        ("ours-supported-dr", 5, [1.0, 0.0, 1.0, 5.0, 5.0]),
        ("darc-supported-dr", 5, [1.0, 0.0, 1.0, 5.0, 5.0]),
        # Δr = 0, −1, −2 less its median −1; the target's rows keep theirs
        ("ours-centred", 5, [2.0, 1.0, 0.0, 5.0, 5.0]),
        ("ours-coverage", 5, [1.0, 0.0, -1.0, 5.0, 5.0]),
        ("ours-dirichlet", 5, [1.0, 0.0, -1.0, 5.0, 5.0]),
    ],
)
def test_training_data_per_method(method: str, n: int, rewards: list[float]) -> None:
    data = compose_training_data(METHODS[method], tiny(3, 1.0), tiny(2, 5.0), StubClassifier())  # type: ignore[arg-type]
    assert len(data) == n and data.rewards.tolist() == rewards


def test_target_support_uses_the_graph_embedding_and_action_bins() -> None:
    source, target = tiny(6, 1.0), tiny(2, 5.0)
    assert target_support(source, target, GraphConfig(embedding="identity")).tolist() == [1, 1, 0, 0, 0, 0]
    # Box actions are binned: the same state with a nearby action counts as supported.
    box = TransitionDataset(
        observations=np.zeros((3, 2), np.float32),
        actions=np.array([[0.0], [0.02], [1.0]], np.float32),
        rewards=np.zeros(3, np.float32),
        next_observations=np.zeros((3, 2), np.float32),
        terminations=np.zeros(3, bool),
        truncations=np.zeros(3, bool),
    )
    cfg = GraphConfig(embedding="kbins", action_n_bins=5)
    assert target_support(box, box.subset(np.array([0])), cfg).tolist() == [True, True, False]


def test_delta_support_must_be_a_known_choice() -> None:
    with pytest.raises(ValueError, match="support: unknown choice 'somewhere'"):
        Eq14(support="somewhere")  # type: ignore[arg-type]


def test_target_ratio_repeats_target_data() -> None:
    data = compose_training_data(METHODS["darc"], tiny(6, 1.0), tiny(2, 5.0), StubClassifier(), target_ratio=0.25)  # type: ignore[arg-type]
    assert len(data) == 8 and (data.rewards == 5.0).sum() == 2  # 0.25 / 0.75 * 6 = 2 target rows
    data = compose_training_data(METHODS["darc"], tiny(6, 1.0), tiny(2, 5.0), StubClassifier(), target_ratio=0.5)  # type: ignore[arg-type]
    assert len(data) == 12 and (data.rewards == 5.0).sum() == 6  # the 2 target rows, each 3 times
    assert np.array_equal(data.observations[6:], np.tile(tiny(2, 5.0).observations, (3, 1)))
    only_target = compose_training_data(METHODS["target"], tiny(6, 1.0), tiny(2, 5.0), None, target_ratio=0.5)
    assert len(only_target) == 2  # nothing to balance against


def test_target_ratio_pair_brings_the_target_level_at_its_pairs() -> None:
    source = TransitionDataset.concat_all([tiny(2, 1.0)] * 5)  # (s0, a0) and (s1, a1), 5 times each
    target = tiny(4, 5.0)  # (s0, a0) and (s1, a1) once each, and two pairs the source never took
    identity = GraphConfig(embedding="identity")
    data = compose_training_data(METHODS["darc"], source, target, StubClassifier(), "pair", graph=identity)  # type: ignore[arg-type]
    assert len(data) == 10 + 5 + 5 + 2 and (data.rewards == 5.0).sum() == 12
    assert np.array_equal(data.observations[10:20], np.repeat(target.observations[:2], 5, axis=0))  # shared
    assert np.array_equal(data.observations[20:], target.observations[2:])  # the union's count elsewhere
    only_target = compose_training_data(METHODS["target"], source, target, None, target_ratio="pair")
    assert len(only_target) == 4


def test_target_ratio_contradicted_brings_the_target_level_only_where_it_disagrees() -> None:
    source = TransitionDataset.concat_all([tiny(2, 1.0)] * 5)  # s0 -a0-> s1 and s1 -a1-> s2, 5 times each
    target = tiny(4, 5.0)
    next_obs = target.next_observations.copy()
    next_obs[0] = np.eye(4, dtype=np.float32)[3]  # at (s0, a0) the target reaches s3, where the source reaches s1
    target = replace(target, next_observations=next_obs)
    identity = GraphConfig(embedding="identity")
    data = compose_training_data(METHODS["darc"], source, target, StubClassifier(), "contradicted", graph=identity)  # type: ignore[arg-type]
    assert len(data) == 10 + 5 + 1 + 2  # (s0, a0) level with the source; (s1, a1) agrees: the union's count
    assert np.array_equal(data.next_observations[10:15], np.repeat(next_obs[:1], 5, axis=0))
    assert np.array_equal(data.observations[15:], target.observations[1:])
    assert TransferConfig(target_ratio="contradicted").target_ratio == "contradicted"


def test_target_ratio_replace_leaves_out_the_source_at_the_targets_pairs() -> None:
    source = TransitionDataset.concat_all([tiny(2, 1.0)] * 3 + [tiny(3, 2.0).subset(np.array([2]))])
    target = tiny(1, 5.0)  # (s0, a0) only
    identity = GraphConfig(embedding="identity")
    # darc relabels the kept rows (Δr = −action: 0 for a0, −1 for a1, −2 for a2) and keeps every row but (s0, a0)'s
    data = compose_training_data(METHODS["darc"], source, target, StubClassifier(), "replace", graph=identity)  # type: ignore[arg-type]
    assert data.actions.tolist() == [1, 1, 1, 2, 0] and data.rewards.tolist() == [0.0, 0.0, 0.0, 0.0, 5.0]
    # A filter sees only what is left: the top half of the 4 remaining rows by Δr (the three −1s before the −2).
    bounded = compose_training_data(
        METHODS["darc-filtered"], source, target, StubClassifier(), "replace", graph=identity
    )  # type: ignore[arg-type]
    assert bounded.actions.tolist()[:-1] == [1, 1] and bounded.actions[-1] == 0
    only_source = compose_training_data(METHODS["source"], source, target, None, "replace", graph=identity)
    assert len(only_source) == len(source)  # nothing to replace it with


def test_target_ratio_must_be_none_pair_or_a_share() -> None:
    for bad in ("pairs", 0.0, 1.0, float("nan"), True):
        with pytest.raises(
            ValueError, match=r"target_ratio: expected None, 'pair', 'contradicted', 'replace' or a number in \(0, 1\)"
        ):
            TransferConfig(target_ratio=bad)  # type: ignore[arg-type]
    assert TransferConfig(target_ratio="pair").target_ratio == "pair"
    assert TransferConfig(target_ratio="replace").target_ratio == "replace"
    assert apply_overrides(TransferConfig(), ["target_ratio=pair"]).target_ratio == "pair"
    assert apply_overrides(TransferConfig(), ["target_ratio=0.5"]).target_ratio == 0.5
    assert apply_overrides(TransferConfig(target_ratio=0.5), ["target_ratio=null"]).target_ratio is None


def test_correct_source_filters_and_bounds_the_rewards() -> None:
    # Source actions 0, 1, 2, 0, 1, 2 → Δr = 0, −1, −2, 0, −1, −2 (mean −1, std √(2/3)); rewards all 1 → σ_r = 0,
    # so "standardized" adds exactly 0; "clipped" centres (1, 0, −1, …) and clips to ± the range 0 → 0 as well.
    src, tgt = tiny(6, 1.0), tiny(2, 5.0)
    stub = StubClassifier()
    out, info = correct_source(src, tgt, stub, CorrectionConfig(xi=0.5))  # type: ignore[arg-type]
    assert out.actions.tolist() == [0, 1, 0]  # the top half by Δr (indices 0, 3, then 1 of the tied −1s), in order
    assert out.rewards.tolist() == [1.0, 1.0, 1.0]
    assert info["relabel_kept"] == 3 and info["relabel_delta_mean"] == -1.0
    # Rewards with a spread: r = 0, 1, 0, 1, 0, 1 (σ_r = 0.5, range 1); Δr standardised = (1, 0, −1, 1, 0, −1)·0.5/σ_Δ
    varied = src.with_rewards(np.tile([0.0, 1.0], 3).astype(np.float32))
    cfg = CorrectionConfig(source_filter="none", reward="standardized")
    out, _ = correct_source(varied, tgt, stub, cfg)  # type: ignore[arg-type]
    z = np.array([1.0, 0.0, -1.0, 1.0, 0.0, -1.0]) / np.sqrt(2.0 / 3.0) * 0.5
    np.testing.assert_allclose(out.rewards, np.tile([0.0, 1.0], 3) + z, rtol=1e-6)
    # eq14 inside the bounded method is the printed relabelling on the kept part.
    out, _ = correct_source(varied, tgt, stub, CorrectionConfig(reward="eq14", source_filter="none"))  # type: ignore[arg-type]
    assert out == relabel_source(varied, stub)  # type: ignore[arg-type]


@pytest.mark.parametrize("reward", ["standardized", "clipped"])
def test_correction_of_the_kept_half_adds_nothing_on_average(reward: str) -> None:
    # Centred over all source transitions, the kept (above-average Δr) half would get a positive bonus per step —
    # a wandering incentive under a step penalty. Centred over the kept ones, it averages to zero.
    src = tiny(12, 1.0).with_rewards(np.tile([-0.1, 10.0, -0.1, -0.1], 3).astype(np.float32))
    out, info = correct_source(src, tiny(2, 5.0), StubClassifier(), CorrectionConfig(reward=reward, xi=0.5))  # type: ignore[arg-type]
    assert info["relabel_kept"] == 6
    assert abs(info["relabel_correction_mean"]) < 1e-12
    kept = np.flatnonzero(top_fraction_mask(-src.actions.astype(np.float64), 0.5))  # four Δr = 0, two Δr = −1
    assert abs(float(out.rewards.mean()) - float(src.rewards[kept].mean())) < 1e-5


def test_correct_source_that_keeps_nothing_is_an_error() -> None:
    # The target's actions 0, 1 score Δr = 0, −1: the 0-quantile threshold is −1; source actions 2, 2 (Δr −2) fail it.
    src = tiny(6, 1.0).subset(np.array([2, 5]))  # actions 2, 2
    cfg = CorrectionConfig(source_filter="target-quantile", target_quantile=0.0)
    with pytest.raises(ValueError, match="keeps no source transition"):
        correct_source(src, tiny(2, 5.0), StubClassifier(), cfg)  # type: ignore[arg-type]


def test_bounded_methods_use_the_correction_config() -> None:
    base = CorrectionConfig()
    assert METHODS["darc"].correction_config(base) is None and METHODS["ours"].correction_config(base) is None
    assert METHODS["ours-filtered"].correction_config(base) == base
    assert METHODS["ours-filtered-no-filter"].correction_config(base) == replace(base, source_filter="none")
    assert METHODS["ours-filtered-eq14"].correction_config(base) == replace(base, reward="eq14")
    assert base.reward == "none"  # the filter alone uses the classifiers' evidence
    assert METHODS["ours-filtered-standardized"].correction_config(base) == replace(base, reward="standardized")
    assert METHODS["ours-filtered-clipped"].correction_config(base) == replace(base, reward="clipped")
    assert METHODS["ours-filtered-absolute-eta"].correction_config(base) == replace(base, graph_eta="absolute")
    assert METHODS["darc-filtered"].collector.kind == "policy" and METHODS["darc-filtered"].needs_classifier
    defer = METHODS["ours-filtered-defer"]
    assert defer.correction_config(base) == base and defer.collector.kind == "graph"
    graph = GraphConfig(alpha=0.5)
    assert defer.graph_config(graph) == replace(graph, min_evidence=DEFER_EVIDENCE) and DEFER_EVIDENCE > 1
    noisy = METHODS["ours-filtered-defer-stochastic"]
    assert noisy.correction_config(base) == base and noisy.collector.kind == "graph"
    assert noisy.graph_config(graph) == replace(graph, min_evidence=DEFER_EVIDENCE, min_evidence_when="stochastic")
    supported = METHODS["ours-filtered-supported"]
    assert supported.correction_config(base) == base and supported.collector.kind == "graph"
    assert supported.graph_config(graph) == replace(
        noisy.graph_config(graph), policy_support=SUPPORT, policy_support_when="stochastic"
    )
    assert SUPPORT == 1.0  # a uniform choice's probability: not a tuned value
    assert METHODS["ours-filtered"].graph_config(graph) is graph
    assert METHODS["ours-no-intrinsic"].graph_config(graph) == replace(graph, alpha=0.0)
    safe = replace(graph, **SAFE_COLLECTION)
    assert METHODS["ours-printed-graph"].graph_config(safe) == graph  # every remedy undone: GraphConfig() as printed
    assert METHODS["ours-no-untried"].graph_config(safe) == replace(safe, untried_value=None)
    assert METHODS["ours-loop-bonus"].graph_config(safe) == replace(safe, self_loop_bonus=True)
    assert METHODS["ours-stale-loops"].graph_config(safe) == replace(
        safe, exact_self_loops=False, backup_before_acting=False
    )
    assert METHODS["ours-count-bonus"].graph_config(safe) == replace(safe, intrinsic_when="always")
    assert safe.intrinsic_when == "stochastic"  # the gridworld default: eq. 7's bonus only where p̂ shows noise
    data = compose_training_data(
        METHODS["ours-filtered"],
        tiny(6, 1.0),
        tiny(2, 5.0),
        StubClassifier(),
        0.5,
        base,  # type: ignore[arg-type]
    )
    assert len(data) == 6 and (data.rewards == 5.0).sum() == 3  # 3 kept source rows, target repeated to half


def test_method_table() -> None:
    assert METHODS["source"].collector.kind == "none" and not METHODS["source"].needs_classifier
    assert METHODS["target"].collector.kind == "policy" and not METHODS["target"].use_source
    assert METHODS["darc"].correction == Eq14() and METHODS["darc"].collector.kind == "policy"
    assert METHODS["ours"].correction == Eq14() and METHODS["ours"].collector.kind == "graph"
    assert METHODS["ours-no-intrinsic"].graph_config(GraphConfig()).alpha == 0.0
    assert not METHODS["ours-no-filter"].correction.graph_filter and METHODS["ours-no-filter"].needs_classifier
    assert METHODS["ours-no-reward-mod"].needs_classifier  # the η filter still needs q_SAS


def test_config_errors() -> None:
    with pytest.raises(ValueError, match=r"method: unknown method 'dqn' \(valid: source, target"):
        TransferConfig(method="dqn")
    with pytest.raises(ValueError, match="steps_per_iteration: expected a positive integer, got 0"):
        TransferConfig(steps_per_iteration=0)
    with pytest.raises(ValueError, match=r"learner: unknown learner 'bc' \(valid: awac, iql\)"):
        TransferConfig(learner="bc")
    with pytest.raises(ValueError, match="interim_eval_episodes: expected None or a positive integer, got 0"):
        TransferConfig(interim_eval_episodes=0)


SMOKE = PRESETS["smoke"]


def test_run_transfer_library_entry_point() -> None:
    """A user's own data and a Gymnasium id: the record follows design.md and the learner acts."""
    import shiftrl.envs  # noqa: F401  (registers the ids)

    source = make_source_data(SMOKE, 0)
    target = make_target_data(SMOKE, 0)
    config = replace(SMOKE.transfer, method="ours")
    result = run_transfer(source, GridWorld("paper:target"), target, config, seed=3)
    rec = result.record
    assert rec["method"] == "ours" and rec["seed"] == 3
    assert rec["target_interactions"] == config.iterations * config.steps_per_iteration
    assert len(result.target_data) == len(target) + rec["target_interactions"]
    assert [it["target_interactions"] for it in rec["iterations"]] == [0, 100, 200]
    assert sum(it["collisions"] for it in rec["iterations"]) == rec["collisions"]
    assert all(0.0 <= it["graph_hit_rate"] <= 1.0 for it in rec["iterations"][1:])
    assert all(it["source_kept"] <= it["source_total"] for it in rec["iterations"][1:])
    assert result.learner.act(target.observations[:3]).shape == (3,)
    json.dumps(rec, allow_nan=False)  # JSON-able as it is


def test_interim_evaluations_use_fewer_episodes_the_final_one_all() -> None:
    source = make_source_data(SMOKE, 0)
    target = make_target_data(SMOKE, 0)
    config = replace(SMOKE.transfer, method="target", eval_episodes=3, interim_eval_episodes=1)
    rec = run_transfer(source, GridWorld("paper:target"), target, config, seed=0).record
    assert [it["eval_episodes"] for it in rec["iterations"]] == [1] * config.iterations + [3]
    # Without the field the rows stay as they were (no eval_episodes key: old records rerun byte-identically).
    plain = run_transfer(source, GridWorld("paper:target"), target, replace(config, interim_eval_episodes=None), 0)
    assert all("eval_episodes" not in it for it in plain.record["iterations"])


def _ends(terminations: list[int], truncations: list[int]) -> TransitionDataset:
    data = tiny(len(terminations), 0.0)
    return replace(data, terminations=np.array(terminations, bool), truncations=np.array(truncations, bool))


def test_mean_episode_length_counts_every_end_and_an_unfinished_episode() -> None:
    assert mean_episode_length(_ends([0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 1])) == 3.0  # 6 transitions, 2 ends
    assert mean_episode_length(_ends([0, 1, 0, 0], [0, 0, 0, 0])) == 2.0  # the data stop inside the 2nd episode
    assert mean_episode_length(_ends([0, 0, 0], [0, 0, 0])) == 3.0
    # Episode ids, where present, split the data: 4 transitions in ids 7, 7, 9, 9 are 2 episodes with no end flag.
    ids = replace(_ends([0, 0, 0, 0], [0, 0, 0, 0]), episode_ids=np.array([7, 7, 9, 9]))
    assert mean_episode_length(ids) == 2.0
    empty = TransitionDataset(
        observations=np.zeros((0, 4), np.float32),
        actions=np.zeros(0, np.int64),
        rewards=np.zeros(0, np.float32),
        next_observations=np.zeros((0, 4), np.float32),
        terminations=np.zeros(0, bool),
        truncations=np.zeros(0, bool),
        allow_empty=True,
    )
    with pytest.raises(ValueError, match="the dataset is empty"):
        mean_episode_length(empty)


def test_horizon_learner_steps_hand_computed() -> None:
    assert horizon_learner_steps(0.99, 0.005, 103.08) == 20_000  # Acrobot's source data: H = 1/(1 − γ) = 100
    assert horizon_learner_steps(0.99, 0.005, 30.0) == 6_000  # short episodes: H = 30
    assert horizon_learner_steps(0.9, 0.01, 1000.0) == 1_000
    assert horizon_learner_steps(0.5, 0.3, 1.0) == 4  # ⌈1/0.3⌉
    for args, field_ in [((1.0, 0.005, 10.0), "gamma"), ((0.99, 0.0, 10.0), "tau"), ((0.99, 0.1, 0.5), "episode")]:
        with pytest.raises(ValueError, match=f"^{field_}"):
            horizon_learner_steps(*args)
    with pytest.raises(ValueError, match="learner_steps_from: expected one of budget, horizon, got 'epochs'"):
        TransferConfig(learner_steps_from="epochs")  # type: ignore[arg-type]


def test_horizon_steps_follow_from_the_data_and_are_recorded() -> None:
    source = make_source_data(SMOKE, 0)
    target = make_target_data(SMOKE, 0)
    budget = replace(SMOKE.transfer, method="target")
    assert learner_steps(budget, source) == (budget.initial_learner_steps, budget.learner_steps_per_iteration)
    # γ = 0.8 and τ = 0.5: H = min(5, the source's mean episode length) = 5 steps, ⌈5/0.5⌉ = 10, then ⌈10/4⌉ = 3.
    config = replace(budget, learner_steps_from="horizon", awac=replace(budget.awac, gamma=0.8, tau=0.5))
    assert mean_episode_length(source) >= 5.0 and learner_steps(config, source) == (10, 3)
    result = run_transfer(source, GridWorld("paper:target"), target, config, seed=0)
    rec = result.record
    assert (rec["learner_steps_initial"], rec["learner_steps_per_iteration"]) == (10, 3)
    assert isinstance(result.learner, LearnerBase)
    assert result.learner.n_updates == 10 + 3 * config.iterations  # the budget fields are not read
    plain = run_transfer(source, GridWorld("paper:target"), target, budget, seed=0).record
    assert "learner_steps_initial" not in plain  # "budget": the record as before (old runs rerun byte-identically)


def test_collisions_count_only_extra_interactions() -> None:
    source = make_source_data(SMOKE, 0)
    target = make_target_data(SMOKE, 0)
    assert target.infos["collision"].sum() > 0  # the initial random data collides, and is not counted
    result = run_transfer(source, GridWorld("paper:target"), target, replace(SMOKE.transfer, method="source"), 0)
    assert result.record["collisions"] == 0 and result.record["target_interactions"] == 0


def test_same_seed_same_record_other_seed_differs() -> None:
    a = run_gridworld(SMOKE.with_method("darc"), 1)
    b = run_gridworld(SMOKE.with_method("darc"), 1)
    c = run_gridworld(SMOKE.with_method("darc"), 2)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert json.dumps(a, sort_keys=True) != json.dumps(c, sort_keys=True)


def test_a_graph_override_method_is_its_base_method_with_the_override_set() -> None:
    # ours-filtered-defer is ours-filtered with graph.min_evidence = DEFER_EVIDENCE, nothing else: the records
    # match except for the method's name (so a sweep with --set transfer.graph.min_evidence=5 measures it too).
    named = run_gridworld(SMOKE.with_method("ours-filtered-defer"), 1)
    graph = replace(SMOKE.transfer.graph, min_evidence=DEFER_EVIDENCE)
    overridden = run_gridworld(replace(SMOKE, transfer=replace(SMOKE.transfer, method="ours-filtered", graph=graph)), 1)
    assert named.pop("method") == "ours-filtered-defer" and overridden.pop("method") == "ours-filtered"
    assert json.dumps(named, sort_keys=True) == json.dumps(overridden, sort_keys=True)
    printed = run_gridworld(SMOKE.with_method("ours-filtered"), 1)
    hits = [[row["graph_hit_rate"] for row in r["iterations"] if "graph_hit_rate" in row] for r in (named, printed)]
    assert hits[0] != hits[1]  # the override changes who acts, so the test can fail


def test_defer_stochastic_is_ours_filtered_on_a_deterministic_gridworld() -> None:
    # The gridworld's dynamics are deterministic and its φ separates cells, so p̂ never shows two outcomes and
    # min_evidence_when = "stochastic" never defers: the record is ours-filtered's (ours-filtered-defer's is not).
    noisy = run_gridworld(SMOKE.with_method("ours-filtered-defer-stochastic"), 1)
    plain = run_gridworld(SMOKE.with_method("ours-filtered"), 1)
    defer = run_gridworld(SMOKE.with_method("ours-filtered-defer"), 1)
    for record in (noisy, plain, defer):
        record.pop("method")
    assert json.dumps(noisy, sort_keys=True) == json.dumps(plain, sort_keys=True)
    assert json.dumps(noisy, sort_keys=True) != json.dumps(defer, sort_keys=True)


def test_supported_is_ours_filtered_on_a_deterministic_gridworld() -> None:
    # No pair of the gridworld graph has two outcomes, so policy_support_when = "stochastic" never asks the
    # learned policy: the record is ours-filtered's, with a zero veto count beside it.
    supported = run_gridworld(SMOKE.with_method("ours-filtered-supported"), 1)
    plain = run_gridworld(SMOKE.with_method("ours-filtered"), 1)
    collecting = supported["iterations"][1:]
    assert collecting and all(row.pop("graph_vetoed_steps") == 0 for row in collecting)
    for record in (supported, plain):
        record.pop("method")
    assert json.dumps(supported, sort_keys=True) == json.dumps(plain, sort_keys=True)


def test_every_method_sees_the_same_data() -> None:
    assert make_source_data(SMOKE, 4) == make_source_data(SMOKE.with_method("target"), 4)
    assert make_target_data(SMOKE, 4) == make_target_data(SMOKE.with_method("darc"), 4)
    assert make_source_data(SMOKE, 4) != make_source_data(SMOKE, 5)


def test_iql_is_accepted_by_the_pipeline() -> None:
    cfg = replace(SMOKE.transfer, method="ours", learner="iql")
    rec = run_transfer(make_source_data(SMOKE, 0), "shiftrl/GridWorld-v0", make_target_data(SMOKE, 0), cfg, 0).record
    assert rec["target_interactions"] == 200


def test_run_transfer_reads_a_minari_source(tmp_path: object, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("minari")
    pytest.importorskip("h5py")
    from shiftrl.data.minari import to_minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    source = make_source_data(SMOKE, 0)
    to_minari(source, GridWorld("paper:source"), "shiftrl/gridworld-source-v0")
    cfg = replace(SMOKE.transfer, method="darc", iterations=1)
    rec = run_transfer("shiftrl/gridworld-source-v0", GridWorld("paper:target"), make_target_data(SMOKE, 0), cfg, 0)
    assert rec.record["target_interactions"] == 100


def test_supported_dr_logs_its_support_and_changes_only_the_relabelling() -> None:
    gated = run_gridworld(SMOKE.with_method("ours-supported-dr"), 1)
    printed = run_gridworld(SMOKE.with_method("ours"), 1)
    shares = [row["relabel_supported"] for row in gated["iterations"]]
    assert all(0.0 < s < 1.0 for s in shares)  # the smoke source reaches cells the 500 target steps do not
    assert shares == sorted(shares)  # the target data only grow, so the supported share cannot shrink
    assert "relabel_supported" not in printed["iterations"][0]  # the printed methods' records are unchanged
    # The learner saw other rewards (the collection may coincide on so small a run).
    assert [r["learner_q_mean"] for r in gated["iterations"][1:]] != [
        r["learner_q_mean"] for r in printed["iterations"][1:]
    ]


def test_supported_dr_equals_eq14_where_the_target_holds_every_source_pair() -> None:
    source = tiny(4, 1.0)
    target = source.with_rewards(np.full(4, 5.0, np.float32))  # the same (s, a) pairs: all supported
    spec = METHODS["ours-supported-dr"]
    gated = compose_training_data(spec, source, target, StubClassifier(), graph=GraphConfig(embedding="identity"))  # type: ignore[arg-type]
    plain = compose_training_data(METHODS["ours"], source, target, StubClassifier())  # type: ignore[arg-type]
    assert gated == plain


def test_run_cached_support_equals_target_support_as_the_target_grows() -> None:
    source, target = make_source_data(SMOKE, 0), make_target_data(SMOKE, 0)
    graph = GraphConfig(embedding="identity")
    cached = _TargetSupport(source, target.subset(np.arange(100)), graph)
    for n in (100, 300, len(target)):
        grown = target.subset(np.arange(n))
        assert np.array_equal(cached(grown), target_support(source, grown, graph))
        fresh = _TargetSupport(source, target.subset(np.arange(100)), graph)
        assert np.array_equal(cached.contradicted_repeats(grown), fresh.contradicted_repeats(grown))
    with pytest.raises(ValueError, match=r"target: expected at least the \d+ transitions seen before, got 10"):
        cached(target.subset(np.arange(10)))


class CountingClassifier(StubClassifier):
    """:class:`StubClassifier` that counts its calls on the source data, per score."""

    def __init__(self, source: TransitionDataset) -> None:
        self.source, self.calls = source, {"delta_reward": 0, "prob_target": 0}

    def _count(self, name: str, observations: np.ndarray) -> None:
        self.calls[name] += observations is self.source.observations

    def delta_reward(self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
        self._count("delta_reward", observations)
        return super().delta_reward(observations, actions, next_observations)

    def prob_target(self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
        self._count("prob_target", observations)
        return super().prob_target(observations, actions, next_observations)


@pytest.mark.parametrize("method", ["ours", "ours-filtered", "ours-supported-dr", "h2o"])
def test_one_correction_call_scores_the_source_once_for_the_learner_and_the_graph(method: str) -> None:
    source, target = tiny(6, 1.0), tiny(2, 5.0)
    spec = METHODS[method]
    # A q_SAS filter reads the source's q_SAS too: it must share the graph's.
    base = CorrectionConfig(filter_score="q_sas")
    corrector = SourceCorrector(spec.correction, base, source, target, GraphConfig(embedding="identity"))
    counting = CountingClassifier(source)
    corrected = corrector(counting)  # type: ignore[arg-type]
    if spec.collector.kind == "graph" and corrected.graph_scores is not None:  # what from_datasets reads
        corrected.graph_scores.prob_target(source.observations, source.actions, source.next_observations)
    corrected.learner_source(target.concat(tiny(3, 5.0)))  # after the collection: the grown target data
    assert counting.calls["delta_reward"] == 1
    assert counting.calls["prob_target"] == (spec.collector.kind == "graph" or isinstance(spec.correction, Bounded))


@pytest.mark.parametrize(
    "method", ["ours-filtered", "darc", "ours-supported-dr", "h2o", "source", "ours-auto", "ours-evidence"]
)
def test_run_transfer_calls_the_correction_once_per_iteration(method: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from shiftrl.classifiers import DomainClassifier

    calls: list[int] = []  # per correction call, the Δr computations on the source since the previous call
    deltas = [0]
    call, delta_reward = SourceCorrector.__call__, DomainClassifier.delta_reward

    def counted_call(self: SourceCorrector, classifier: object, evidence: object = None) -> object:
        calls.append(deltas[0])
        deltas[0] = 0
        return call(self, classifier, evidence)  # type: ignore[arg-type]

    def counted_delta(
        self: DomainClassifier, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray
    ) -> np.ndarray:
        deltas[0] += len(observations) == len(source)
        return delta_reward(self, observations, actions, next_observations)

    monkeypatch.setattr(SourceCorrector, "__call__", counted_call)
    monkeypatch.setattr(DomainClassifier, "delta_reward", counted_delta)
    cfg = replace(SMOKE.transfer, method=method, iterations=2)
    source = make_source_data(SMOKE, 0)
    run_transfer(source, GridWorld("paper:target"), make_target_data(SMOKE, 0), cfg, 0)
    calls.append(deltas[0])
    assert len(calls) == 1 + cfg.iterations + 1  # the initial training, then once per iteration
    expected = 0 if method == "source" else 1  # one Δr per call, made by the call itself
    assert calls[1:] == [expected] * (cfg.iterations + 1)


@pytest.mark.parametrize(
    ("acc_sa", "like"),
    [(0.62, "ours"), (0.8999, "ours"), (0.9, "ours-filtered-supported"), (1.0, "ours-filtered-supported")],
)
def test_ours_auto_uses_eq14_below_the_accuracy_threshold_and_the_filter_from_it(acc_sa: float, like: str) -> None:
    source, target, stub = tiny(6, 1.0), tiny(2, 5.0), StubClassifier()
    evidence = {"acc_sa": acc_sa, "acc_sas": 0.99}
    auto = compose_training_data(METHODS["ours-auto"], source, target, stub, evidence=evidence)  # type: ignore[arg-type]
    same = compose_training_data(METHODS[like], source, target, stub)  # type: ignore[arg-type]
    assert auto.rewards.tolist() == same.rewards.tolist() and len(auto) == len(same)
    np.testing.assert_array_equal(auto.observations, same.observations)
    # eq. 14 as printed: 6 source rows + 2 target rows, Δr = −a added; the filter keeps the top half by Δr.
    assert len(auto) == (8 if like == "ours" else 5)


def test_ours_auto_records_its_choice_and_needs_the_evidence() -> None:
    from shiftrl.correction import EVIDENCE_ACCURACY, ByEvidence

    source, target = tiny(6, 1.0), tiny(2, 5.0)
    spec = METHODS["ours-auto"]
    corrector = SourceCorrector(spec.correction, CorrectionConfig(), source, target, GraphConfig(embedding="identity"))
    for acc, eq14 in ((0.7, 1.0), (EVIDENCE_ACCURACY, 0.0)):
        corrected = corrector(StubClassifier(), {"acc_sa": acc})  # type: ignore[arg-type]
        assert isinstance(corrected.correction, Eq14 if eq14 else Bounded)
        assert corrected.keep_at_least is (None if eq14 else CorrectionConfig().graph_xi)
        _, info = corrected.learner_source(target)
        assert info["relabel_eq14"] == eq14 and info["relabel_acc_sa"] == acc
    with pytest.raises(ValueError, match="acc_sa"):
        corrector(StubClassifier())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="finite"):
        corrector(StubClassifier(), {"acc_sa": float("nan")})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="threshold"):
        ByEvidence(threshold=0.5)
    with pytest.raises(ValueError, match="separated"):
        ByEvidence(separated=ByEvidence())


def test_ours_auto_run_records_the_choice_from_the_recorded_accuracy() -> None:
    cfg = replace(SMOKE.transfer, method="ours-auto", iterations=2)
    result = run_transfer(make_source_data(SMOKE, 0), GridWorld("paper:target"), make_target_data(SMOKE, 0), cfg, 0)
    rows = [r for r in result.record["iterations"] if "relabel_eq14" in r]
    assert len(rows) == cfg.iterations + 1
    for row in rows:
        assert row["relabel_acc_sa"] == row["classifier_acc_sa"]
        assert row["relabel_eq14"] == float(row["classifier_acc_sa"] < 0.9)


# ------------------------------------------------------------------------------------ ours-evidence (issue 34)
def test_eq14_median_centred_adds_delta_less_its_median() -> None:
    source, target = tiny(6, 1.0), tiny(2, 5.0)
    # StubClassifier: Δr = −a with actions 0,1,2,0,1,2: median −1, so Δr − median = 1, 0, −1, 1, 0, −1.
    spec = MethodSpec(DataUse(True, False), Eq14(centre="median"), Collector())
    corrector = SourceCorrector(spec.correction, CorrectionConfig(), source, target, GraphConfig())
    data, info = corrector(StubClassifier()).learner_source(target)  # type: ignore[arg-type]
    assert data.rewards.tolist() == [2.0, 1.0, 0.0, 2.0, 1.0, 0.0] and info == {"relabel_delta_median": -1.0}
    with pytest.raises(ValueError, match="centre: unknown choice 'mean'"):
        Eq14(centre="mean")  # type: ignore[arg-type]


def test_the_ablations_of_ours_evidence_take_one_of_its_parts_each() -> None:
    ours, evidence = METHODS["ours"], METHODS["ours-evidence"]
    centred, coverage = METHODS["ours-centred"], METHODS["ours-coverage"]
    assert isinstance(evidence.correction, RobustEvidence)
    assert centred.correction == evidence.correction.overlapping == Eq14(centre="median")
    assert centred.collector == ours.collector and coverage.correction == ours.correction == Eq14()
    assert isinstance(coverage.collector, GraphCollector) and isinstance(evidence.collector, GraphCollector)
    assert dict(coverage.collector.overrides)["policy_support_when"] == "coverage"
    # ours-evidence's graph is the same but for the action φ, which only Box actions read
    assert {k: v for k, v in evidence.collector.overrides if not k.startswith("action_")} == dict(
        coverage.collector.overrides
    )
    # ours-dirichlet is ours-coverage with the coverage pooled over the pairs, nothing else
    dirichlet = METHODS["ours-dirichlet"]
    assert dirichlet.correction == Eq14() and isinstance(dirichlet.collector, GraphCollector)
    assert dict(dirichlet.collector.overrides) == {
        **dict(coverage.collector.overrides),
        "policy_support_when": "dirichlet",
    }


def test_ours_evidence_keeps_its_choice_while_the_accuracy_oscillates_within_its_noise() -> None:
    from shiftrl.correction import RobustEvidence

    source, target = tiny(6, 1.0), tiny(2, 5.0)
    spec = METHODS["ours-evidence"]
    assert isinstance(spec.correction, RobustEvidence)
    corrector = SourceCorrector(spec.correction, CorrectionConfig(), source, target, GraphConfig(embedding="identity"))
    choices = []
    for k, acc in enumerate([0.92, 0.92, 0.88, 0.92, 0.88, 0.92]):
        evidence = {"acc_sa": acc, "acc_sa_se": 0.02, "total_steps": float(k)}
        if k == 1:  # Algorithm 2's iteration 1 reuses line 4's diagnostics: counted once
            evidence["total_steps"] = 0.0
        corrected = corrector(StubClassifier(), evidence)  # type: ignore[arg-type]
        _, info = corrected.learner_source(target)
        choices.append(info["relabel_eq14"])
        assert isinstance(corrected.correction, Bounded) and info["relabel_acc_sa"] == acc
        assert info["relabel_acc_sa_se"] == 0.02 and info["relabel_delta_median"] == -1.0
    assert choices == [0.0] * 6 and len(corrector.history) == 5
    # ByEvidence on the same accuracies flips at every 0.88.
    flips = SourceCorrector(METHODS["ours-auto"].correction, CorrectionConfig(), source, target, GraphConfig())
    eq14 = [flips.correction.choose({"acc_sa": a})[1]["relabel_eq14"] for a in (0.92, 0.88, 0.92)]
    assert eq14 == [0.0, 1.0, 0.0]
    with pytest.raises(ValueError, match="needs a finite acc_sa_se in every iteration's diagnostics, iteration 0"):
        fresh = SourceCorrector(spec.correction, CorrectionConfig(), source, target, GraphConfig())
        fresh(StubClassifier(), {"acc_sa": 0.5})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="z: expected a finite value > 0"):
        RobustEvidence(z=-1.0)


def test_ours_evidence_runs_and_records_its_evidence_and_its_collection() -> None:
    cfg = replace(SMOKE.transfer, method="ours-evidence", iterations=2)
    result = run_transfer(make_source_data(SMOKE, 0), GridWorld("paper:target"), make_target_data(SMOKE, 0), cfg, 0)
    rows = result.record["iterations"]
    for row in rows:
        assert row["relabel_acc_sa"] == row["classifier_acc_sa"] and "classifier_acc_sa_se" not in row
        assert row["relabel_acc_sa_sigma"] >= row["relabel_acc_sa_se"] > 0 and "relabel_delta_median" in row
    assert rows[0]["relabel_eq14"] == float(rows[0]["relabel_acc_sa"] < 0.9)
    for row in rows[1:]:
        steps = cfg.steps_per_iteration
        assert row["graph_steps"] == round(row["graph_hit_rate"] * steps)
        assert 0 <= row["graph_vetoed_steps"] <= row["graph_unsupported_steps"] <= steps
        assert 0.0 <= row["graph_coverage_mean"] <= 1.0 and 0 < row["graph_coverage_steps"] <= steps
    # The older methods' records keep their keys: no coverage columns, no SE column.
    auto = run_transfer(
        make_source_data(SMOKE, 0), GridWorld("paper:target"), make_target_data(SMOKE, 0),
        replace(cfg, method="ours-auto", iterations=1), 0,
    )  # fmt: skip
    keys = set().union(*(row.keys() for row in auto.record["iterations"]))
    assert not any(k.startswith(("graph_coverage", "graph_unsupported")) or k.endswith("_se") for k in keys)


def test_ours_dirichlet_records_the_coverage_of_a_pair_seen_once() -> None:
    cfg = replace(SMOKE.transfer, method="ours-dirichlet", iterations=1)
    result = run_transfer(make_source_data(SMOKE, 0), GridWorld("paper:target"), make_target_data(SMOKE, 0), cfg, 0)
    row = result.record["iterations"][1]
    # The gridworld's dynamics are deterministic and φ separates its cells: α̂ = 0, so every pair has c = 1.
    assert row["graph_coverage_once"] == 1.0 and row["graph_coverage_mean"] == 1.0
    assert row["graph_vetoed_steps"] == 0 and row["graph_steps"] == round(
        row["graph_hit_rate"] * cfg.steps_per_iteration
    )
    assert "graph_coverage_once" not in result.record["iterations"][0]


def _log_with_returns(returns: list[float]) -> dict[str, object]:
    from shiftrl.transfer import _RunLog

    log = _RunLog(TransferConfig(method="source"), 0)
    log.iterations = [{"iteration": k, "eval_return": r, "eval_crash_rate": 0.0} for k, r in enumerate(returns)]
    return log.record()


def test_the_record_holds_the_std_of_the_last_three_evaluation_returns() -> None:
    from shiftrl.transfer import STABILITY_KEY

    assert STABILITY_KEY == "eval_return_last3_std"
    # last 3 of [-50, 6, 8, 10]: mean 8, deviations -2, 0, 2 -> population variance 8/3, std 1.632993161855...
    record = _log_with_returns([-50.0, 6.0, 8.0, 10.0])
    assert record[STABILITY_KEY] == 1.632993162  # 10 significant digits, as every record float
    assert _log_with_returns([-50.0, 8.3])[STABILITY_KEY] == 29.15  # fewer than 3: both, mean -20.85
    assert _log_with_returns([4.0])[STABILITY_KEY] == 0.0
    assert _log_with_returns([1.0, 3.0, 3.0, 3.0])[STABILITY_KEY] == 0.0


@pytest.mark.parametrize(("reward", "eq14"), [(0.5, 0.0), (2.0, 1.0)])
def test_ours_evidence_uses_eq14_only_where_its_delta_stays_within_the_reward_scale(reward: float, eq14: float) -> None:
    # StubClassifier: Δr = −a for actions 0, 1, 2, 0, 1, 2, so median |Δr| = 1; the accuracy alone says eq. 14.
    source, target = tiny(6, reward), tiny(2, 5.0)
    corrector = SourceCorrector(METHODS["ours-evidence"].correction, CorrectionConfig(), source, target, GraphConfig())
    corrected = corrector(StubClassifier(), {"acc_sa": 0.7, "acc_sa_se": 0.01})  # type: ignore[arg-type]
    _, info = corrected.learner_source(target)
    assert info["relabel_eq14"] == eq14 and info["relabel_delta_within"] == eq14
    assert info["relabel_delta_abs_median"] == 1.0 and info["relabel_reward_abs_mean"] == reward
    assert isinstance(corrected.correction, Eq14 if eq14 else Bounded)


@pytest.mark.parametrize(
    ("acc", "se", "decisive", "eq14"),
    [
        (0.7, 0.01, 1.0, 1.0),  # 0.2 below 0.9 at σ = 0.01: decisive, so eq. 14 although |Δr| exceeds |r|
        (0.89, 0.01, 0.0, 0.0),  # 0.01 below at σ = 0.01: undecided, so the guard applies and chooses Bounded
        (0.99, 0.01, 1.0, 0.0),  # decisively above: the bounded correction, guard or not
    ],
)
def test_ours_robust_applies_the_guard_only_where_the_accuracy_is_undecided(
    acc: float, se: float, decisive: float, eq14: float
) -> None:
    # StubClassifier: median |Δr| = 1 against mean |r| 0.5, so ours-evidence's guard would refuse eq. 14 here.
    source, target = tiny(6, 0.5), tiny(2, 5.0)
    spec = METHODS["ours-robust"]
    corrector = SourceCorrector(spec.correction, CorrectionConfig(), source, target, GraphConfig())
    corrected = corrector(StubClassifier(), {"acc_sa": acc, "acc_sa_se": se})  # type: ignore[arg-type]
    data, info = corrected.learner_source(target)
    assert info["relabel_acc_decisive"] == decisive and info["relabel_delta_within"] == 0.0
    assert info["relabel_eq14"] == eq14 and isinstance(corrected.correction, Eq14 if eq14 else Bounded)
    if eq14:  # eq. 14 as printed: Δr = 0, −1, −2 added, not centred
        assert data.rewards.tolist() == [0.5, -0.5, -1.5, 0.5, -0.5, -1.5]
    # ours-evidence on the same evidence keeps its guard in every iteration and records no decisiveness.
    evidence = SourceCorrector(METHODS["ours-evidence"].correction, CorrectionConfig(), source, target, GraphConfig())
    _, info = evidence(StubClassifier(), {"acc_sa": acc, "acc_sa_se": se}).learner_source(target)  # type: ignore[arg-type]
    assert info["relabel_eq14"] == 0.0 and "relabel_acc_decisive" not in info
    with pytest.raises(ValueError, match="guard: expected 'always' or 'undecided', got 'never'"):
        RobustEvidence(guard="never")  # type: ignore[arg-type]


def test_ours_robust_is_ours_evidence_with_its_three_changes() -> None:
    evidence, robust = METHODS["ours-evidence"], METHODS["ours-robust"]
    assert isinstance(evidence.correction, RobustEvidence) and isinstance(robust.correction, RobustEvidence)
    assert robust.correction == replace(evidence.correction, overlapping=Eq14(), guard="undecided")
    assert isinstance(robust.collector, GraphCollector) and isinstance(evidence.collector, GraphCollector)
    assert dict(robust.collector.overrides) == {
        **dict(evidence.collector.overrides),
        "policy_support_when": "dirichlet",
    }
    assert robust.data == evidence.data
    cfg = replace(SMOKE.transfer, method="ours-robust", iterations=1)
    result = run_transfer(make_source_data(SMOKE, 0), GridWorld("paper:target"), make_target_data(SMOKE, 0), cfg, 0)
    rows = result.record["iterations"]
    assert all("relabel_acc_decisive" in row for row in rows) and "graph_coverage_once" in rows[1]
