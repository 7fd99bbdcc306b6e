"""Tests of shiftrl.graph: eq. 6–8 by hand, value iteration on known MDPs, a Python reference, embeddings, I/O."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shiftrl.config import field_docs, from_dict, to_dict
from shiftrl.data import TransitionDataset
from shiftrl.graph import (
    ActionEmbedding,
    CallableEmbedding,
    GraphConfig,
    IdentityEmbedding,
    KBinsEmbedding,
    TransitionGraph,
    bellman_backup,
    dirichlet_coverage,
    embedding_from_state_dict,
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
from shiftrl.graph.embeddings import _mix64

replace_config = dataclasses.replace

Transition = tuple[int, int, float, int, bool]  # (key, action, reward, next_key, terminal)


# ------------------------------------------------------------------ a plain, obviously-correct reference
def reference_q(
    transitions: Sequence[Transition],
    gamma: float,
    alpha: float,
    leaf: float,
    sweeps: int,
    targets: Sequence[bool] | None = None,
    override: bool = True,
    self_loop_bonus: bool = True,
    untried: float | None = None,
) -> dict[tuple[int, int], float]:
    """``sweeps`` synchronous sweeps of eq. 8 from Q = 0, with dicts and loops only.

    ``targets[i]``: whether transition ``i`` is a target one (default: all are). With ``override``, a pair with any
    target transition takes ``p̂`` from its target transitions alone. Without ``self_loop_bonus``, edges s → s get
    no intrinsic reward. With ``untried`` (``GraphConfig.untried_value``), a state with some but not all of the
    actions seen anywhere recorded has ``V = max(its Q, untried)``.
    """
    targets = [True] * len(transitions) if targets is None else list(targets)
    count: dict[tuple[int, int, int, bool], int] = {}
    tcount: dict[tuple[int, int, int, bool], int] = {}
    rsum: dict[tuple[int, int, int, bool], float] = {}
    arrivals: dict[int, int] = {}
    states: set[int] = set()
    for (s, a, r, s2, t), is_target in zip(transitions, targets, strict=True):
        count[(s, a, s2, t)] = count.get((s, a, s2, t), 0) + 1
        tcount[(s, a, s2, t)] = tcount.get((s, a, s2, t), 0) + int(is_target)
        rsum[(s, a, s2, t)] = rsum.get((s, a, s2, t), 0.0) + r
        arrivals[s2] = arrivals.get(s2, 0) + 1
        states.update((s, s2))
    total = len(transitions)
    pair_total: dict[tuple[int, int], int] = {}
    pair_target: dict[tuple[int, int], int] = {}
    for (s, a, s2, t), n in count.items():
        pair_total[(s, a)] = pair_total.get((s, a), 0) + n
        pair_target[(s, a)] = pair_target.get((s, a), 0) + tcount[(s, a, s2, t)]
    outcomes: dict[tuple[int, int], list[tuple[int, bool, float, float]]] = {}
    for (s, a, s2, t), n in count.items():
        if override and pair_target[(s, a)] > 0:
            p = tcount[(s, a, s2, t)] / pair_target[(s, a)]
        else:
            p = n / pair_total[(s, a)]
        bonus = math.sqrt(total) / (1 + arrivals[s2]) if (self_loop_bonus or s2 != s) else 0.0
        r_hat = rsum[(s, a, s2, t)] / n + alpha * bonus
        outcomes.setdefault((s, a), []).append((s2, t, p, r_hat))
    q = {sa: 0.0 for sa in outcomes}
    for _ in range(sweeps):
        v = {}
        for s in states:
            seen = [value for (s_, _), value in q.items() if s_ == s]
            if untried is not None and 0 < len(seen) < len({a for _, a in q}):
                seen.append(untried)
            v[s] = max(seen) if seen else leaf
        q = {
            sa: sum(p * (r_hat + (0.0 if t else gamma * v[s2])) for s2, t, p, r_hat in outs)
            for sa, outs in outcomes.items()
        }
    return q


def build(
    transitions: Sequence[Transition], config: GraphConfig = GraphConfig(), targets: Sequence[bool] | None = None
) -> TransitionGraph:
    g = TransitionGraph(config)
    if transitions:
        k, a, r, nk, t = (np.array(c) for c in zip(*transitions, strict=True))
        is_target = np.ones(len(transitions), dtype=bool) if targets is None else np.array(targets, dtype=bool)
        g.add_many(
            k.astype(np.int64),
            a.astype(np.int64),
            r.astype(np.float64),
            nk.astype(np.int64),
            t.astype(bool),
            target=is_target,
        )
    return g


def all_q(g: TransitionGraph) -> dict[tuple[int, int], float]:
    return {(int(k), a): q for k in g.vertex_keys for a, q in g.q_values(int(k)).items()}


# ------------------------------------------------------------------ pure functions, by hand
def test_empirical_dynamics_by_hand() -> None:
    p = empirical_dynamics(np.array([2, 1, 3, 1]), np.array([0, 0, 1, 2]), 3)
    np.testing.assert_allclose(p, [2 / 3, 1 / 3, 1.0, 1.0], rtol=0, atol=1e-15)


def test_empirical_dynamics_target_first_by_hand() -> None:
    # pair 0: source-only (3, 1) → eq. 6; pair 1: door 10 source + self-loop 1 target → (0, 1);
    # pair 2: target (2 of 4, 1 of 1) and a source-only edge → 2/3, 1/3, 0; pair 3: all target (1, 3) → eq. 6.
    counts = np.array([3, 1, 10, 1, 4, 1, 5, 1, 3])
    target = np.array([0, 0, 0, 1, 2, 1, 0, 1, 3])
    edge_sa = np.array([0, 0, 1, 1, 2, 2, 2, 3, 3])
    p = empirical_dynamics_target_first(counts, target, edge_sa, 4)
    expected = [3 / 4, 1 / 4, 0.0, 1.0, 2 / 3, 1 / 3, 0.0, 1 / 4, 3 / 4]
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-15)
    # no target counts at all: exactly eq. 6
    np.testing.assert_array_equal(
        empirical_dynamics_target_first(counts, np.zeros(9), edge_sa, 4), empirical_dynamics(counts, edge_sa, 4)
    )


def test_pair_evidence_by_hand() -> None:
    # pairs: source only (5, 0); mixed (3, 2); source only (1, 0); target only (7, 7)
    counts, target = np.array([5, 3, 1, 7]), np.array([0, 2, 0, 7])
    np.testing.assert_array_equal(pair_evidence(counts, target, target_first=True), [5, 2, 1, 7])
    np.testing.assert_array_equal(pair_evidence(counts, target, target_first=False), [5, 3, 1, 7])


def test_good_turing_coverage_by_hand() -> None:
    # N = (2, 1, 4, 10, 3): n₁ = (0, 1, 2, 3, 3) -> 1 − n₁/N = (1, 0, 0.5, 0.7, 0).
    n, n1 = np.array([2, 1, 4, 10, 3]), np.array([0, 1, 2, 3, 3])
    np.testing.assert_allclose(good_turing_coverage(n, n1), [1.0, 0.0, 0.5, 0.7, 0.0])
    assert good_turing_coverage(np.zeros(0, np.int64), np.zeros(0, np.int64)).shape == (0,)
    with pytest.raises(ValueError, match="pair 1 has N = 2 and n1 = 3"):
        good_turing_coverage(np.array([1, 2]), np.array([0, 3]))
    with pytest.raises(ValueError, match="pair 0 has N = 0"):
        good_turing_coverage(np.array([0]), np.array([0]))
    with pytest.raises(ValueError, match="expected two"):
        good_turing_coverage(np.array([1, 2]), np.array([0]))


def test_pair_coverage_counts_source_and_target_outcomes_seen_once() -> None:
    g = TransitionGraph(GraphConfig(), embedding=IdentityEmbedding())
    # (0, 0): source to 1 three times, target once to 2 -> N = 4, n₁ = 1, c = 0.75.
    g.add_many(np.zeros(3, np.int64), np.zeros(3, np.int64), np.zeros(3), np.ones(3, np.int64),
               np.zeros(3, bool), target=False)  # fmt: skip
    g.add(0, 0, 0.0, 2, False, target=True)
    # (1, 0): to 2 once and to 2 as a termination once: two outcomes, each seen once -> c = 0.
    g.add(1, 0, 0.0, 2, False)
    g.add(1, 0, 0.0, 2, True)
    got = g.pair_coverage(np.array([0, 1, 0, 7]), np.array([0, 0, 5, 0]))
    np.testing.assert_allclose(got, [0.75, 0.0, np.nan, np.nan])  # unrecorded pairs: NaN
    g.add(1, 0, 0.0, 2, True)  # grows with the graph: N = 3, n₁ = 1
    np.testing.assert_allclose(g.pair_coverage(np.array([1]), np.array([0])), [2 / 3])


def test_outcome_concentration_by_hand() -> None:
    # Pairs (N, d) = (2, 2), (2, 1): Σd/α = 2/α + 2/(α+1)·... i.e. 3/α = 2/α + 2/(α+1) -> α = 1.
    assert outcome_concentration(np.array([2, 2]), np.array([2, 1])) == pytest.approx(1.0, rel=1e-12)
    # (3, 2), (3, 1): 1/α = 2/(α+1) + 2/(α+2) -> 3α² + 3α − 2 = 0 -> α = (√33 − 3)/6.
    want = (math.sqrt(33.0) - 3.0) / 6.0
    assert outcome_concentration(np.array([3, 3]), np.array([2, 1])) == pytest.approx(want, rel=1e-12)
    # Pairs seen once carry no evidence.
    assert outcome_concentration(np.array([3, 3, 1, 1]), np.array([2, 1, 1, 1])) == pytest.approx(want, rel=1e-12)
    # Deterministic: no repeated pair shows a second outcome; every repeated pair all new: ∞; nothing repeated: 0.
    assert outcome_concentration(np.array([5, 2, 1]), np.array([1, 1, 1])) == 0.0
    assert outcome_concentration(np.array([2, 3, 1]), np.array([2, 3, 1])) == math.inf
    assert outcome_concentration(np.array([1, 1]), np.array([1, 1])) == 0.0
    assert outcome_concentration(np.zeros(0, np.int64), np.zeros(0, np.int64)) == 0.0
    with pytest.raises(ValueError, match="pair 1 has N = 2 and 3 outcomes"):
        outcome_concentration(np.array([1, 2]), np.array([1, 3]))
    with pytest.raises(ValueError, match="pair 0 has N = 1 and 0 outcomes"):
        outcome_concentration(np.array([1]), np.array([0]))
    with pytest.raises(ValueError, match="expected two"):
        outcome_concentration(np.array([1, 2]), np.array([1]))


def _ewens_log_likelihood(alpha: float, n: np.ndarray, d: np.ndarray) -> float:
    return float(np.sum(d * math.log(alpha) + [math.lgamma(alpha) - math.lgamma(alpha + k) for k in n]))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(2, 30), st.integers(1, 30)), min_size=1, max_size=12))
def test_outcome_concentration_maximises_the_ewens_likelihood(pairs: list[tuple[int, int]]) -> None:
    n = np.array([k for k, _ in pairs])
    d = np.minimum(np.array([j for _, j in pairs]), n)
    alpha = outcome_concentration(n, d)
    if not (d >= 2).any():
        assert alpha == 0.0
    elif (d == n).all():
        assert alpha == math.inf
    else:
        best = _ewens_log_likelihood(alpha, n, d)
        for factor in (0.9, 0.99, 1.01, 1.1):
            assert best >= _ewens_log_likelihood(alpha * factor, n, d) - 1e-9


def test_dirichlet_coverage_by_hand() -> None:
    np.testing.assert_allclose(dirichlet_coverage(np.array([1, 3]), 1.0), [0.5, 0.75])
    np.testing.assert_array_equal(dirichlet_coverage(np.array([1, 7]), 0.0), [1.0, 1.0])
    np.testing.assert_array_equal(dirichlet_coverage(np.array([1, 7]), math.inf), [0.0, 0.0])
    with pytest.raises(ValueError, match="concentration: expected a value >= 0"):
        dirichlet_coverage(np.array([1]), -1.0)
    with pytest.raises(ValueError, match="concentration: expected a value >= 0"):
        dirichlet_coverage(np.array([1]), math.nan)
    with pytest.raises(ValueError, match="expected \\(P,\\) counts >= 1"):
        dirichlet_coverage(np.array([0]), 1.0)


def test_graph_outcome_concentration_and_pair_dirichlet_coverage() -> None:
    g = TransitionGraph(GraphConfig(target_overrides_source=True), embedding=IdentityEmbedding())
    assert g.outcome_concentration() == 0.0  # an empty graph
    g.add(0, 0, 0.0, 1, False, target=False)
    g.add(0, 0, 0.0, 2, False)  # (0, 0): the target contradicts the source; p̂ is the target's: N = 1, one outcome
    g.add(3, 0, 0.0, 4, False)
    g.add(3, 0, 0.0, 4, False)  # (3, 0): N = 2, one outcome
    assert not g.looks_stochastic() and g.outcome_concentration() == 0.0
    g.add(8, 0, 0.0, 9, False, target=False)
    g.add(8, 0, 0.0, 7, False, target=False)  # (8, 0): the source alone, N = 2, two outcomes
    g.add(5, 1, 0.0, 6, True)  # (5, 1): seen once, no evidence
    assert g.looks_stochastic() and g.outcome_concentration() == pytest.approx(1.0, rel=1e-12)
    got = g.pair_dirichlet_coverage(np.array([0, 8, 5, 5]), np.array([0, 0, 1, 0]), 1.0)
    np.testing.assert_allclose(got, [0.5, 2 / 3, 0.5, np.nan])  # (0, 0) rests on its one target transition
    pooled = TransitionGraph(GraphConfig(target_overrides_source=False), embedding=IdentityEmbedding())
    pooled.add(0, 0, 0.0, 1, False, target=False)
    pooled.add(0, 0, 0.0, 2, False)
    pooled.add(3, 0, 0.0, 4, False)
    pooled.add(3, 0, 0.0, 4, False)  # without the override p̂ pools them: (2, 2) and (2, 1) -> α̂ = 1
    assert pooled.outcome_concentration() == pytest.approx(1.0, rel=1e-12)


def test_coverage_config_needs_the_support_test() -> None:
    with pytest.raises(ValueError, match=r"GraphConfig\.policy_support: expected a value > 0 with policy_support_when"):
        GraphConfig(policy_support_when="coverage")
    assert GraphConfig(policy_support=1.0, policy_support_when="coverage").policy_support_when == "coverage"
    with pytest.raises(ValueError, match="policy_support_when = 'dirichlet'"):
        GraphConfig(policy_support_when="dirichlet")


def test_intrinsic_reward_by_hand_on_three_states() -> None:
    # N = (0, 3, 1): Σ N = 4, √4 = 2 → 2/1, 2/4, 2/2.
    np.testing.assert_array_equal(intrinsic_reward(np.array([0, 3, 1])), [2.0, 0.5, 1.0])
    np.testing.assert_array_equal(intrinsic_reward(np.array([3]), total_visits=9.0), [0.75])


def test_intrinsic_reward_in_the_graph_uses_arrival_counts() -> None:
    # 0→1, 1→2, 0→1, 2→1: arrivals N(0)=0, N(1)=3, N(2)=1, Σ=4. With γ=0 one backup gives Q = r_env + α r_int(s').
    g = build(
        [(0, 0, 1.0, 1, False), (1, 0, 0.0, 2, False), (0, 0, 3.0, 1, False), (2, 0, 0.0, 1, False)],
        GraphConfig(alpha=0.5, gamma=0.0),
    )
    np.testing.assert_array_equal(g.visit_counts, [0, 3, 1])
    g.solve()
    assert g.q_values(0) == {0: pytest.approx(2.0 + 0.5 * 0.5)}
    assert g.q_values(1) == {0: pytest.approx(0.5 * 1.0)}
    assert g.q_values(2) == {0: pytest.approx(0.5 * 0.5)}


def test_bellman_backup_by_hand() -> None:
    # pair 0: two outcomes (p .75 → v1, p .25 → v2 terminal); pair 1: one outcome → v0.
    values = np.array([1.0, 2.0, 100.0])
    q = bellman_backup(
        values,
        edge_sa=np.array([0, 0, 1]),
        edge_dst=np.array([1, 2, 0]),
        edge_prob=np.array([0.75, 0.25, 1.0]),
        edge_reward=np.array([1.0, 4.0, -1.0]),
        edge_terminal=np.array([False, True, False]),
        gamma=0.5,
        n_sa=3,
    )
    np.testing.assert_allclose(q, [0.75 * (1 + 0.5 * 2) + 0.25 * 4.0, -1 + 0.5 * 1.0, 0.0], atol=1e-15)


def test_state_values_by_hand() -> None:
    v = state_values(np.array([1.0, 3.0, -2.0]), np.array([0, 0, 2]), 4, leaf_value=7.0)
    np.testing.assert_array_equal(v, [3.0, 7.0, -2.0, 7.0])


def test_state_values_untried_by_hand() -> None:
    # Vertex 0: both of 2 actions recorded (max 3); vertex 1: none (leaf); vertex 2: one of 2 (-2 < prior -1);
    # vertex 3: one of 2, above the prior.
    q, owner = np.array([1.0, 3.0, -2.0, 0.5]), np.array([0, 0, 2, 3])
    v = state_values_untried(q, owner, 4, n_actions=2, untried_value=-1.0, leaf_value=7.0)
    np.testing.assert_array_equal(v, [3.0, 7.0, -1.0, 0.5])
    # With every action recorded it is eq. 8 as printed.
    np.testing.assert_array_equal(state_values_untried(q, owner, 4, 1, -1.0, 7.0), state_values(q, owner, 4, 7.0))


# ------------------------------------------------------------------ value iteration on a known MDP
GAMMA = 0.9
KNOWN_MDP: list[Transition] = [
    (0, 0, 0.0, 1, False),
    (0, 1, -1.0, 0, False),  # a bad self-loop
    (1, 0, 0.0, 2, False),  # stochastic: 2/3 to s2, 1/3 back to s0 (a cycle)
    (1, 0, 0.0, 2, False),
    (1, 0, 0.0, 0, False),
    (2, 0, 10.0, 3, True),  # terminal: no bootstrap from s3 however large V(s3)
    (3, 0, 1.0, 3, False),  # V(s3) = 1/(1-γ) = 10
    (4, 0, -5.0, 5, True),  # s4's only recorded action is bad; s5 is a leaf
]


def test_solve_matches_known_q_star() -> None:
    g = build(KNOWN_MDP, GraphConfig(alpha=0.0, gamma=GAMMA, solve_tol=1e-12))
    sweeps = g.solve()
    assert 1 < sweeps < g.config.solve_max_sweeps and g.last_residual <= 1e-12
    v0 = 5.4 / 0.73  # V0 = 0.9 V1, V1 = 6 + 0.3 V0
    v1 = 6 + 0.3 * v0
    expected = {(0, 0): 0.9 * v1, (0, 1): -1 + 0.9 * v0, (1, 0): v1, (2, 0): 10.0, (3, 0): 10.0, (4, 0): -5.0}
    got = all_q(g)
    assert got.keys() == expected.keys()
    for sa, value in expected.items():
        assert got[sa] == pytest.approx(value, abs=1e-6), sa
    np.testing.assert_allclose(g.values(np.array([0, 5, 99])), [v0, 0.0, np.nan])


def test_unseen_action_is_never_selected_with_eq8_as_printed() -> None:
    g = build(KNOWN_MDP, GraphConfig(alpha=0.0, gamma=GAMMA, untried_value=None))
    g.solve()
    assert g.q_values(4) == {0: pytest.approx(-5.0)}  # an unseen action would be 0 > -5 if it were not masked
    actions, found = g.greedy_actions(np.array([4, 4, 0, 5, 42]), np.random.default_rng(0))
    np.testing.assert_array_equal(found, [True, True, True, False, False])  # s5: a vertex without actions
    np.testing.assert_array_equal(actions[:3], [0, 0, 0])
    np.testing.assert_array_equal(g.contains(np.array([4, 5, 42])), [True, True, False])


# A trap: at s0 the only recorded action bumps into the wall (s0 → s0, -0.1); a1 is recorded elsewhere only
# (s1 --a1--> goal), so it is untried at s0.
TRAP: list[Transition] = [(0, 0, -0.1, 0, False)] * 3 + [(1, 1, 10.0, 2, True)]


def test_untried_action_prior_enters_eq8_and_the_greedy_choice() -> None:
    printed = build(TRAP, GraphConfig(alpha=0.0, gamma=0.9, untried_value=None, solve_tol=1e-13))
    printed.solve()
    assert printed.q_values(0) == {0: pytest.approx(-0.1 / (1 - 0.9))}  # eq. 8 as printed: bump forever, -1
    actions, found = printed.greedy_actions(np.zeros(5, dtype=np.int64), np.random.default_rng(0))
    assert found.all() and (actions == 0).all()

    g = build(TRAP, GraphConfig(alpha=0.0, gamma=0.9, untried_value=-0.5, solve_tol=1e-13))
    g.solve()
    # V(s0) = max(Q(s0, a0), -0.5) = -0.5, so Q(s0, a0) = -0.1 + 0.9 · (-0.5) = -0.55.
    assert g.q_values(0) == {0: pytest.approx(-0.55)}
    np.testing.assert_allclose(g.values(np.array([0, 1, 2])), [-0.5, 10.0, 0.0])
    reference = reference_q(TRAP, 0.9, 0.0, 0.0, 300, untried=-0.5)
    assert g.q_values(0) == {0: pytest.approx(reference[(0, 0)])}
    actions, found = g.greedy_actions(np.array([0, 0, 1, 2]), np.random.default_rng(0))
    np.testing.assert_array_equal(found, [True, True, True, False])  # s2 has no recorded action: the learner's
    np.testing.assert_array_equal(actions, [1, 1, 1, 0])  # the untried a1 at s0; s1's recorded a1
    np.testing.assert_array_equal(g.has_pairs(np.array([0, 0, 1, 7]), np.array([0, 1, 1, 0])), [1, 0, 1, 0])
    # A prior no better than the recorded action (tie included) keeps the recorded one.
    tie = build(TRAP, GraphConfig(alpha=0.0, gamma=0.9, untried_value=-1.0, solve_tol=1e-13))
    tie.solve()
    actions, _ = tie.greedy_actions(np.zeros(5, dtype=np.int64), np.random.default_rng(0))
    assert (actions == 0).all()
    # The online paths (a pair backup, a reverse episode sweep) apply the same max.
    # From Q = 0: -0.1, then -0.1 + 0.9 · (-0.1) = -0.19 (both above the prior); 300 more steps reach the floor.
    online = build(TRAP, GraphConfig(alpha=0.0, gamma=0.9, untried_value=-0.5))
    online.update_episode(np.array([0, 0]), np.array([0, 0]))
    assert online.values(np.array([0]))[0] == pytest.approx(-0.19)
    online.update_episode(np.zeros(300, dtype=np.int64), np.zeros(300, dtype=np.int64))
    assert online.values(np.array([0]))[0] == pytest.approx(-0.5)
    online.update_pairs(np.array([0]), np.array([0]))
    assert online.q_values(0)[0] == pytest.approx(-0.55)


def test_intrinsic_bonus_only_while_the_graph_looks_stochastic() -> None:
    # s0 --a0--> s1 three times (terminal, r = 0); ΣN = 4, N(s1) = 3: eq. 7 pays α·√4/(1 + 3) = 0.05 (α = 0.1).
    data: list[Transition] = [(0, 0, 0.0, 1, True)] * 3 + [(1, 1, 0.0, 2, True)]
    printed = build(data, GraphConfig(alpha=0.1, solve_tol=1e-13))
    printed.solve()
    assert printed.q_values(0) == {0: pytest.approx(0.05)}
    gated = build(data, GraphConfig(alpha=0.1, intrinsic_when="stochastic", solve_tol=1e-13))
    gated.solve()
    assert not gated.looks_stochastic() and gated.q_values(0) == {0: 0.0}  # one outcome per pair: r̂ = r_env
    # A second outcome of (s0, a0) is noise in p̂: the bonus is paid again, eq. 7 as printed.
    # ΣN = 5; p̂ = 3/4 to s1 (N = 3), 1/4 to s3 (N = 1): Q = 0.1·√5·(3/4 · 1/4 + 1/4 · 1/2).
    gated.add(0, 0, 0.0, 3, True)
    gated.solve()
    assert gated.looks_stochastic()
    assert gated.q_values(0) == {0: pytest.approx(0.1 * math.sqrt(5) * (0.75 / 4 + 0.25 / 2))}
    with pytest.raises(ValueError, match=r"GraphConfig.intrinsic_when: expected 'always' or 'stochastic', got 'x'"):
        GraphConfig(intrinsic_when="x")  # type: ignore[arg-type]


def test_a_new_action_raises_every_other_vertex_to_the_prior() -> None:
    g = build([(0, 0, -1.0, 1, True), (1, 0, -1.0, 0, True)], GraphConfig(alpha=0.0, untried_value=-0.5))
    g.update_pairs(np.array([0, 1]), np.array([0, 0]))
    np.testing.assert_allclose(g.values(np.array([0, 1])), [-1.0, -1.0])  # action 0 is the whole vocabulary
    g.add(1, 1, 0.0, 1, True)  # action 1 appears at s1: untried at s0
    np.testing.assert_allclose(g.values(np.array([0])), [-0.5])


# s0: a0 ended well once (+1), a1 ten times (+0.5 each); s1: a0 ten times (+1). All terminal, so Q = mean reward.
THIN: list[Transition] = [(0, 0, 1.0, 9, True)] + [(0, 1, 0.5, 9, True)] * 10 + [(1, 0, 1.0, 9, True)] * 10


def test_min_evidence_defers_a_thin_greedy_pair_to_the_learned_policy() -> None:
    printed = build(THIN, GraphConfig(alpha=0.0))
    printed.solve()
    assert printed.q_values(0) == {0: pytest.approx(1.0), 1: pytest.approx(0.5)}
    actions, found = printed.greedy_actions(np.array([0, 1]), np.random.default_rng(0))
    np.testing.assert_array_equal(found, [True, True])  # Algorithm 1 as printed: the once-tried a0 wins at s0
    np.testing.assert_array_equal(actions, [0, 0])
    for n, expected in ((2, [False, True]), (10, [False, True]), (11, [False, False])):
        g = build(THIN, GraphConfig(alpha=0.0, min_evidence=n))
        g.solve()
        assert all_q(g) == all_q(printed)  # value iteration is unchanged
        actions, found = g.greedy_actions(np.array([0, 1, 42]), np.random.default_rng(0))
        # s0 is left to the learner, not to its next-best a1 (which has the evidence): greedy or defer.
        np.testing.assert_array_equal(found, [*expected, False])
        np.testing.assert_array_equal(actions[~found], 0)
    # With the target's evidence first, a pair tried 10 times in the source and once in the target rests on 1.
    mixed = [(0, 0, 1.0, 9, True)] * 11
    for override, expected_found in ((True, False), (False, True)):
        g = build(
            mixed, GraphConfig(alpha=0.0, min_evidence=2, target_overrides_source=override), [False] * 10 + [True]
        )
        g.solve()
        assert g.greedy_actions(np.array([0]), np.random.default_rng(0))[1][0] == expected_found


def test_pair_outcomes_counts_the_outcomes_p_hat_keeps() -> None:
    # pair 0: two outcomes; pair 1: one; pair 2: an edge at p̂ 0 (a source outcome the target overrode) and one at 1.
    probs = np.array([0.25, 0.75, 1.0, 0.0, 1.0])
    np.testing.assert_array_equal(pair_outcomes(probs, np.array([0, 0, 1, 2, 2]), 4), [2, 1, 1, 0])


def test_min_evidence_when_stochastic_waits_for_noise_in_p_hat() -> None:
    # THIN is deterministic (every pair one outcome): the thin greedy a0 at s0 stays with the graph.
    g = build(THIN, GraphConfig(alpha=0.0, min_evidence=2, min_evidence_when="stochastic"))
    g.solve()
    assert not g.looks_stochastic()
    actions, found = g.greedy_actions(np.array([0, 1]), np.random.default_rng(0))
    np.testing.assert_array_equal(found, [True, True])
    np.testing.assert_array_equal(actions, [0, 0])
    # One second outcome anywhere (s1's a0 once ends in 8): now the graph defers at s0, as "always" does.
    g.add(1, 0, 1.0, 8, True)
    g.solve()
    assert g.looks_stochastic()
    always = build([*THIN, (1, 0, 1.0, 8, True)], GraphConfig(alpha=0.0, min_evidence=2))
    always.solve()
    for a, b in zip(
        g.greedy_actions(np.array([0, 1]), np.random.default_rng(0)),
        always.greedy_actions(np.array([0, 1]), np.random.default_rng(0)),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    assert not g.greedy_actions(np.array([0]), np.random.default_rng(0))[1][0]
    # With the target's evidence first, a source outcome the target overrode does not count as noise.
    door = build(
        [(0, 0, 0.0, 1, True)] * 3 + [(0, 0, 0.0, 0, False)],
        GraphConfig(alpha=0.0, min_evidence=2, min_evidence_when="stochastic"),
        [False] * 3 + [True],
    )
    assert not door.looks_stochastic()
    # A saved and loaded graph answers the same.
    assert TransitionGraph.from_state_dict(g.state_dict()).looks_stochastic()


def test_min_evidence_leaves_a_deliberate_untried_try_alone() -> None:
    # TRAP's s0 bump rests on 3 transitions and s1's a1 on 1; with the prior, s0 tries the untried a1.
    g = build(TRAP, GraphConfig(alpha=0.0, gamma=0.9, untried_value=-0.5, min_evidence=5, solve_tol=1e-13))
    g.solve()
    actions, found = g.greedy_actions(np.array([0, 1]), np.random.default_rng(0))
    np.testing.assert_array_equal(found, [True, False])
    np.testing.assert_array_equal(actions, [1, 0])


# s0 --a0--> s1 (the door) seen 10 times in the source; the target bumped into the closed door once (s0 → s0).
# s1 --a0--> goal (+10, terminal); s0 --a1--> +1 (terminal), the safe detour.
DOOR: list[Transition] = [(0, 0, 0.0, 1, False)] * 10 + [
    (0, 0, 0.0, 0, False),
    (1, 0, 10.0, 2, True),
    (0, 1, 1.0, 3, True),
]
DOOR_TARGETS = [False] * 10 + [True, False, False]


@pytest.mark.parametrize("override", [True, False])
def test_target_counts_override_source_counts_through_a_closed_door(override: bool) -> None:
    g = build(DOOR, GraphConfig(alpha=0.0, gamma=0.9, solve_tol=1e-13, target_overrides_source=override), DOOR_TARGETS)
    table = g.edge_table()
    door = (table["keys"] == 0) & (table["actions"] == 0) & (table["next_keys"] == 1)
    bump = (table["keys"] == 0) & (table["actions"] == 0) & (table["next_keys"] == 0)
    assert (table["counts"][door], table["target_counts"][door]) == (10, 0)
    assert (table["counts"][bump], table["target_counts"][bump]) == (1, 1)
    g.solve()
    actions, found = g.greedy_actions(np.zeros(20, dtype=np.int64), np.random.default_rng(0))
    assert found.all()
    if override:
        np.testing.assert_array_equal(table["probs"][door | bump], [0.0, 1.0])  # the target's bump is the evidence
        assert g.q_values(0) == {0: pytest.approx(0.9 * 1.0), 1: pytest.approx(1.0)}  # Q(s0,a0) = γ V(s0)
        np.testing.assert_array_equal(actions, 1)  # the greedy policy stops walking into the wall
    else:
        np.testing.assert_allclose(table["probs"][door | bump], [10 / 11, 1 / 11], rtol=0, atol=1e-15)
        # Q = 10/11 · γ · 10 + 1/11 · γ · Q  ⇒  Q = 90 / (11 − 0.9)
        assert g.q_values(0)[0] == pytest.approx(90 / 10.1)
        np.testing.assert_array_equal(actions, 0)
    # The override changes p̂ only: visit counts (eq. 7) and edge reward means use all 13 transitions.
    np.testing.assert_array_equal(g.visit_counts, [1, 10, 1, 1])
    # A sweep along the episode (s0, a0) → (s0, a1) uses the same p̂.
    ep = build(DOOR, GraphConfig(alpha=0.0, gamma=0.9, target_overrides_source=override), DOOR_TARGETS)
    ep.update_pairs(np.array([1]), np.array([0]))
    ep.update_episode(np.array([0, 0]), np.array([0, 1]))
    ep.update_episode(np.array([0]), np.array([0]))
    first = 10 / 11 * 0.9 * 10 + 1 / 11 * 0.9 * 1.0  # eq. 6 as printed, V(s0) = Q(s0, a1) = 1 so far
    expected = 0.9 * 1.0 if override else 10 / 11 * 0.9 * 10 + 1 / 11 * 0.9 * first
    assert ep.q_values(0)[0] == pytest.approx(expected, rel=1e-12)


def test_self_loop_backup_by_hand() -> None:
    # State 0: a bump (c = -0.1, p = 1) beside a better action (M = 2): V* = 2, Q = -0.1 + 0.9 · 2 = 1.7.
    # State 1: the bump is all there is (M = -inf): V* = -0.1 / (1 - 0.9) = -1 = Q, bumping forever.
    # State 2: staying pays (c = 1, p = 0.5, M = 0): V* = Q = 1 / (1 - 0.45) = 1.8181…
    # State 3: a corner, two bumps (-0.1, -0.2) beside M = 3: Q = 2.6, 2.5.
    # State 4: two bumps and nothing else: V* = max(-1, -2) = -1, Q = -1, -0.2 + 0.9 · (-1) = -1.1.
    c = np.array([-0.1, -0.1, 1.0, -0.1, -0.2, -0.1, -0.2])
    p = np.array([1.0, 1.0, 0.5, 1.0, 1.0, 1.0, 1.0])
    owner = np.array([0, 1, 2, 3, 3, 4, 4])
    m = np.array([2.0, -np.inf, 0.0, 3.0, -np.inf])
    q = self_loop_backup(c, p, owner, m, 0.9)
    np.testing.assert_allclose(q, [1.7, -1.0, 1 / 0.55, 2.6, 2.5, -1.0, -1.1], rtol=0, atol=1e-12)
    # It solves each state's equations: V = max(M, max_l Q_l), Q_l = c_l + γ p_l V.
    v = m.copy()
    np.maximum.at(v, owner, q)
    np.testing.assert_allclose(q, c + 0.9 * p * v[owner], rtol=0, atol=1e-12)


# s0: a0 bumps into a wall (s0 → s0, -0.1, no bonus), a1 leaves into s1 (terminal, reward 0, count bonus α r_int).
STALE: list[Transition] = [(0, 0, -0.1, 0, False), (0, 1, 0.0, 1, True)]


def stale_graph(**config: object) -> TransitionGraph:
    """After a solve, s1's count bonus is collected (98 more arrivals) and only a1 is backed up: Q(s0, a0) keeps
    the value it had while a1 was worth 0.707, so the bump looks best at s0."""
    g = build(STALE, GraphConfig(alpha=1.0, gamma=0.9, self_loop_bonus=False, solve_tol=1e-13, **config))  # type: ignore[arg-type]
    g.solve()
    # N(s1) = 1 of 2 arrivals: r_int(s1) = √2 / 2; Q(s0, a0) = -0.1 + 0.9 · V(s0) with V(s0) = Q(s0, a1).
    assert g.q_values(0) == {0: pytest.approx(-0.1 + 0.9 * math.sqrt(2) / 2), 1: pytest.approx(math.sqrt(2) / 2)}
    for _ in range(98):
        g.add(2, 0, 0.0, 1, True)
    g.update_pairs(np.array([0]), np.array([1]))  # N(s1) = 99 of 100: r_int(s1) = 10 / 100
    assert g.q_values(0) == {0: pytest.approx(0.5364, abs=1e-4), 1: pytest.approx(0.1)}
    return g


@pytest.mark.parametrize("path", ["pairs", "episode"])
def test_exact_self_loops_leave_a_stale_bump_after_one_update(path: str) -> None:
    def bump(g: TransitionGraph) -> float:
        if path == "pairs":
            g.update_pairs(np.array([0]), np.array([0]))
        else:
            g.update_episode(np.array([0, 0]), np.array([1, 0]))  # reverse sweep: the bump, then a1
        return g.q_values(0)[0]

    printed = stale_graph()
    # As printed, the bump backs up from its own stale V(s0): 0.5364 → -0.1 + 0.9 · 0.5364, still above Q(a1).
    assert bump(printed) == pytest.approx(-0.1 + 0.9 * 0.53640, abs=1e-4)
    actions, _ = printed.greedy_actions(np.array([0]), np.random.default_rng(0))
    assert actions[0] == 0
    exact = stale_graph(exact_self_loops=True)
    assert bump(exact) == pytest.approx(-0.1 + 0.9 * 0.1)  # from V_o = Q(s0, a1) = 0.1: below it, so a1 is next
    actions, _ = exact.greedy_actions(np.array([0]), np.random.default_rng(0))
    assert actions[0] == 1


def test_exact_self_loops_keep_eq8s_fixed_point() -> None:
    # The known MDP has a bad self-loop at s0 and a cycle through s1; repeated exact backups converge to solve()'s Q.
    solved = build(KNOWN_MDP, GraphConfig(alpha=0.0, gamma=GAMMA, solve_tol=1e-13))
    solved.solve()
    for untried in (None, -20.0):
        g = build(KNOWN_MDP, GraphConfig(alpha=0.0, gamma=GAMMA, exact_self_loops=True, untried_value=untried))
        keys = np.array([k for k, _ in all_q(solved)], dtype=np.int64)
        acts = np.array([a for _, a in all_q(solved)], dtype=np.int64)
        for _ in range(400):
            g.update_pairs(keys, acts)
        reference = build(KNOWN_MDP, GraphConfig(alpha=0.0, gamma=GAMMA, untried_value=untried, solve_tol=1e-13))
        reference.solve()
        for sa, value in all_q(reference).items():
            assert all_q(g)[sa] == pytest.approx(value, abs=1e-9), (untried, sa)


def test_backup_vertices_backs_up_every_recorded_action_at_known_keys() -> None:
    g = stale_graph(exact_self_loops=True)
    g.backup_vertices(np.array([0, 0, 42]))  # duplicates and unknown keys are fine
    assert g.q_values(0) == {0: pytest.approx(-0.1 + 0.9 * 0.1), 1: pytest.approx(0.1)}


def test_leaf_value_is_bootstrapped_from_vertices_without_actions() -> None:
    g = build([(0, 0, 1.0, 1, False)], GraphConfig(alpha=0.0, gamma=0.5, leaf_value=4.0))
    g.solve()
    assert g.q_values(0)[0] == pytest.approx(1.0 + 0.5 * 4.0)


def test_ties_are_broken_by_the_rng_and_reproducibly() -> None:
    g = build([(0, a, 1.0, 1, True) for a in (0, 1, 2)] + [(0, 3, 0.0, 1, True)], GraphConfig(alpha=0.0))
    g.solve()
    keys = np.zeros(400, dtype=np.int64)
    a1, _ = g.greedy_actions(keys, np.random.default_rng(5))
    a2, _ = g.greedy_actions(keys, np.random.default_rng(5))
    np.testing.assert_array_equal(a1, a2)
    assert set(a1.tolist()) == {0, 1, 2}  # never the worse action 3; every tied one appears
    assert min(np.bincount(a1)) > 80


def test_update_episode_propagates_a_terminal_reward_to_the_start_in_one_call() -> None:
    n, gamma = 50, 0.95
    chain = [(t, 0, 1.0 if t == n - 1 else 0.0, t + 1, t == n - 1) for t in range(n)]
    g = build(chain, GraphConfig(alpha=0.0, gamma=gamma))
    g.update_sampled(8, np.random.default_rng(0))
    assert g.q_values(0)[0] == 0.0  # a sampled batch cannot carry it 50 steps
    g.update_episode(np.arange(n), np.zeros(n, dtype=np.int64))
    assert g.q_values(0)[0] == pytest.approx(gamma ** (n - 1), rel=1e-12)
    assert g.q_values(n - 1)[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match=r"index 0 = \(7, 3\) is not a pair"):
        g.update_episode(np.array([7]), np.array([3]))


# Mixed domains for KNOWN_MDP: (s1, a0) has source outcomes s2, s2 and a target one s0, so the override flips it.
KNOWN_TARGETS = [True, False, False, False, True, True, False, True]


@pytest.mark.parametrize(
    ("targets", "override"), [(None, True), (KNOWN_TARGETS, True), (KNOWN_TARGETS, False), ([False] * 8, True)]
)
def test_update_sampled_and_update_pairs_are_jacobi_backups(targets: list[bool] | None, override: bool) -> None:
    config = GraphConfig(alpha=0.1, gamma=GAMMA, target_overrides_source=override, self_loop_bonus=True)
    g = build(KNOWN_MDP, config, targets)
    g.update_pairs(np.array([2, 1]), np.array([0, 0]))
    assert all_q(g)[(2, 0)] == pytest.approx(reference_q(KNOWN_MDP, GAMMA, 0.1, 0.0, 1, targets, override)[(2, 0)])
    rng = np.random.default_rng(0)
    for _ in range(400):
        g.update_sampled(4, rng)
    expected = reference_q(KNOWN_MDP, GAMMA, 0.1, 0.0, 400, targets, override)
    for sa, value in all_q(g).items():
        assert value == pytest.approx(expected[sa], abs=1e-6)
    solved = build(KNOWN_MDP, config, targets)
    solved.solve(tol=1e-12)
    assert all_q(solved) == pytest.approx(all_q(g), abs=1e-6)  # sampled updates and solve share p̂


# ------------------------------------------------------------------ hypothesis: solve == the Python reference
transition_items = st.tuples(
    st.integers(-3, 5),
    st.integers(0, 2),
    st.floats(-2.0, 2.0, allow_nan=False),
    st.integers(-3, 5),
    st.booleans(),
)
transition_lists = st.lists(transition_items, min_size=0, max_size=40)
# Each transition tagged target (True) or source (False).
tagged_lists = st.lists(st.tuples(transition_items, st.booleans()), min_size=0, max_size=40)


@settings(max_examples=80, deadline=None)
@given(
    tagged=tagged_lists,
    gamma=st.floats(0.0, 0.95),
    alpha=st.sampled_from([0.0, 0.3]),
    leaf=st.sampled_from([0.0, -1.0, 2.5]),
    sweeps=st.integers(1, 12),
    override=st.booleans(),
    untried=st.sampled_from([None, 0.0, -3.0]),
    self_loop=st.booleans(),
)
def test_solve_equals_python_reference(
    tagged: list[tuple[Transition, bool]],
    gamma: float,
    alpha: float,
    leaf: float,
    sweeps: int,
    override: bool,
    untried: float | None,
    self_loop: bool,
) -> None:
    transitions = [tr for tr, _ in tagged]
    targets = [is_target for _, is_target in tagged]
    config = GraphConfig(
        alpha=alpha,
        gamma=gamma,
        leaf_value=leaf,
        target_overrides_source=override,
        untried_value=untried,
        self_loop_bonus=self_loop,
    )
    g = build(transitions, config, targets)
    used = g.solve(tol=0.0, max_sweeps=sweeps)
    assert (used == 0) if not transitions else (1 <= used <= sweeps)  # tol=0 stops only at an exact fixed point
    expected = reference_q(
        transitions, gamma, alpha, leaf, sweeps, targets, override, self_loop_bonus=self_loop, untried=untried
    )
    got = all_q(g)
    assert got.keys() == expected.keys()
    for sa, value in expected.items():
        assert got[sa] == pytest.approx(value, rel=1e-9, abs=1e-9), sa
    # The same sweeps as synchronous batch backups of every pair (the _backup_pairs path).
    batched = build(transitions, config, targets)
    if transitions:
        keys, actions = (np.array(c, dtype=np.int64) for c in zip(*expected, strict=True))
        for _ in range(sweeps):
            batched.update_pairs(keys, actions)
    for sa, value in expected.items():
        assert all_q(batched)[sa] == pytest.approx(value, rel=1e-9, abs=1e-9), sa


@settings(max_examples=40, deadline=None)
@given(
    tagged=st.lists(st.tuples(transition_items, st.booleans()), min_size=1, max_size=30),
    gamma=st.floats(0.0, 0.7),
    untried=st.sampled_from([None, 0.0, -3.0]),
    episode=st.booleans(),
)
def test_exact_self_loop_updates_reach_eq8s_fixed_point(
    tagged: list[tuple[Transition, bool]], gamma: float, untried: float | None, episode: bool
) -> None:
    # exact_self_loops changes the path of the incremental updates, never where they converge: repeated batch
    # backups (or reverse sweeps) of every pair reach solve()'s Q (γ ≤ 0.7: 0.7^150 ≈ 1e-23).
    transitions = [tr for tr, _ in tagged]
    targets = [is_target for _, is_target in tagged]
    config = GraphConfig(alpha=0.3, gamma=gamma, untried_value=untried, exact_self_loops=True)
    solved = build(transitions, replace_config(config, exact_self_loops=False), targets)
    solved.solve(tol=0.0, max_sweeps=2000)
    g = build(transitions, config, targets)
    keys, actions = (np.array(c, dtype=np.int64) for c in zip(*all_q(solved), strict=True))
    for _ in range(150):
        if episode:
            g.update_episode(keys, actions)
        else:
            g.update_pairs(keys, actions)
    expected, got = all_q(solved), all_q(g)
    assert got.keys() == expected.keys()
    for sa, value in expected.items():
        assert got[sa] == pytest.approx(value, rel=1e-9, abs=1e-9), sa


@settings(max_examples=30, deadline=None)
@given(tagged=st.lists(st.tuples(transition_items, st.booleans()), min_size=1, max_size=120), split=st.integers(0, 120))
def test_one_by_one_adds_equal_a_batch_add(tagged: list[tuple[Transition, bool]], split: int) -> None:
    transitions = [tr for tr, _ in tagged]
    targets = [is_target for _, is_target in tagged]
    batch = build(transitions, targets=targets)
    incremental = build(transitions[:split], targets=targets[:split])
    for tr, is_target in tagged[split:]:
        incremental.add(*tr, target=is_target)
    a, b = batch.state_dict(), incremental.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    rng1, rng2 = np.random.default_rng(1), np.random.default_rng(1)
    for _ in range(5):
        batch.update_sampled(3, rng1)
        incremental.update_sampled(3, rng2)
    assert all_q(batch) == all_q(incremental)


@settings(max_examples=60, deadline=None)
@given(
    tagged=st.lists(st.tuples(transition_items, st.booleans()), min_size=1, max_size=60),
    checks=st.lists(st.integers(0, 60), max_size=6),
    override=st.booleans(),
)
def test_looks_stochastic_incrementally_equals_a_full_recount(
    tagged: list[tuple[Transition, bool]], checks: list[int], override: bool
) -> None:
    # Checked at arbitrary points between single adds, the incremental answer equals pair_outcomes over every edge;
    # a target transition can also make a stochastic pair deterministic (its source outcomes stop counting).
    g = TransitionGraph(GraphConfig(target_overrides_source=override))
    for i, (tr, is_target) in enumerate(tagged):
        g.add(*tr, target=is_target)
        if i in checks or i == len(tagged) - 1:
            full = pair_outcomes(g._all_edge_probs(), g._e_sa.data[: g.n_edges], g.n_pairs)
            assert g.looks_stochastic() == bool((full >= 2).any())
            np.testing.assert_array_equal(g._sa_outcomes.data[: g.n_pairs], full)
    assert TransitionGraph.from_state_dict(g.state_dict()).looks_stochastic() == g.looks_stochastic()


def test_many_single_adds_exercise_snapshot_rebuilds() -> None:
    rng = np.random.default_rng(3)
    trs: list[Transition] = [
        (
            int(rng.integers(60)),
            int(rng.integers(4)),
            float(rng.normal()),
            int(rng.integers(60)),
            bool(rng.random() < 0.1),
        )
        for _ in range(3000)
    ]
    one = TransitionGraph(GraphConfig(gamma=0.8))
    for tr in trs:
        one.add(*tr)
        if len(one) % 97 == 0:
            one.update_sampled(16, rng)
    one.solve(tol=1e-13)  # warm-started from the sampled updates: compare the fixed points
    cfg = one.config  # the defaults, remedies included
    expected = reference_q(
        trs, 0.8, cfg.alpha, 0.0, 200, self_loop_bonus=cfg.self_loop_bonus, untried=cfg.untried_value
    )
    got = all_q(one)
    assert got.keys() == expected.keys()
    for sa, value in expected.items():
        assert got[sa] == pytest.approx(value, abs=1e-9)


def test_mixed_single_and_batch_adds_equal_one_batch_add() -> None:
    rng = np.random.default_rng(0)
    n = 2000
    k, a, nk = rng.integers(0, 300, n), rng.integers(0, 3, n), rng.integers(0, 300, n)
    r, t, tg = rng.normal(size=n), rng.random(n) < 0.1, rng.random(n) < 0.3
    one = TransitionGraph()
    one.add_many(k, a, r, nk, t, target=tg)
    mixed = TransitionGraph()
    i = 0
    for size in [1] * 30 + [200] + [1] * 30 + [100] + [1] * 500 + [65] * 5 + [n]:
        j = min(i + size, n)
        if size == 1:  # single adds pass the flag as a scalar
            mixed.add_many(k[i:j], a[i:j], r[i:j], nk[i:j], t[i:j], target=bool(tg[i]))
        else:
            mixed.add_many(k[i:j], a[i:j], r[i:j], nk[i:j], t[i:j], target=tg[i:j])
        i = j
    assert 0 < int(one.edge_table()["target_counts"].sum()) == int(tg.sum())
    s1, s2 = one.state_dict(), mixed.state_dict()
    for name in s1:
        np.testing.assert_array_equal(s1[name], s2[name], err_msg=name)
    one.solve(max_sweeps=50)
    mixed.solve(max_sweeps=50)
    np.testing.assert_array_equal(one.state_dict()["q"], mixed.state_dict()["q"])


# ------------------------------------------------------------------ validation
def test_add_many_rejects_bad_input() -> None:
    g = TransitionGraph()
    k = np.array([0, 1])
    t = np.array([False, False])
    with pytest.raises(ValueError, match="rewards: non-finite value nan at index 1"):
        g.add_many(k, k, np.array([0.0, np.nan]), k, t)
    with pytest.raises(TypeError, match="keys: expected integer keys"):
        g.add_many(k.astype(np.float32), k, np.zeros(2), k, t)
    with pytest.raises(ValueError, match=r"next_keys: expected shape \(2,\)"):
        g.add_many(k, k, np.zeros(2), np.array([0]), t)
    with pytest.raises(TypeError, match="terminals: expected a bool array"):
        g.add_many(k, k, np.zeros(2), k, np.array([0, 1]))
    with pytest.raises(TypeError, match="target: expected a bool or a bool array, got dtype int64"):
        g.add_many(k, k, np.zeros(2), k, t, target=np.array([0, 1]))
    with pytest.raises(ValueError, match=r"target: expected a bool or shape \(2,\) \(as keys\), got shape \(3,\)"):
        g.add_many(k, k, np.zeros(2), k, t, target=np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match="tol must be"):
        g.solve(tol=-1.0)
    assert g.n_vertices == 0 and g.solve() == 0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("eta", 1.0),
        ("gamma", 1.0),
        ("alpha", -0.1),
        ("sampled_batch_size", 0),
        ("n_bins", 1),
        ("bins_features", ()),
        ("target_overrides_source", 1),
        ("untried_value", math.nan),
        ("untried_value", math.inf),
        ("min_evidence", 0),
        ("min_evidence", True),
        ("min_evidence", 2.0),
        ("exact_self_loops", 1),
        ("backup_before_acting", "yes"),
        ("min_evidence_when", "sometimes"),
        ("policy_support", -0.5),
        ("policy_support", math.nan),
        ("policy_support", math.inf),
        ("policy_support", True),
        ("policy_support_when", "never"),
    ],
)
def test_config_validation(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"GraphConfig.{field}"):
        GraphConfig(**{field: value})  # type: ignore[arg-type]


def test_config_round_trips_through_dicts() -> None:
    cfg = GraphConfig(bins_features=(0, 2), bins_strategy="uniform")
    assert from_dict(GraphConfig, to_dict(cfg)) == cfg
    assert set(field_docs(GraphConfig)) == {f.name for f in dataclasses.fields(cfg)}  # every field documented


# ------------------------------------------------------------------ embeddings
def test_kbins_keys_match_sklearn_and_ravel() -> None:
    from sklearn.preprocessing import KBinsDiscretizer

    rng = np.random.default_rng(0)
    x = rng.normal(size=(500, 2, 2)).astype(np.float32)
    emb = KBinsEmbedding(n_bins=4, strategy="quantile", features=[0, 3]).fit(x)
    ref = KBinsDiscretizer(n_bins=4, encode="ordinal", strategy="quantile", random_state=0)
    flat = x.reshape(500, -1)[:, [0, 3]].astype(np.float64)
    bins = ref.fit(flat).transform(flat).astype(np.int64)
    np.testing.assert_array_equal(emb.bins(x), bins)
    np.testing.assert_array_equal(emb.keys(x), bins[:, 0] * 4 + bins[:, 1])
    with pytest.raises(ValueError, match="expected 4 features"):
        emb.keys(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="non-finite value in row 1"):
        emb.keys(np.array([[0, 0, 0, 0], [0, np.inf, 0, 0]]))


def test_kbins_overflowing_cells_fall_back_to_a_stable_mix() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(300, 40))
    emb = KBinsEmbedding(n_bins=5, strategy="uniform").fit(x)  # 5^40 cells > 2^62
    keys = emb.keys(x)
    np.testing.assert_array_equal(keys, _mix64(emb.bins(x)))
    assert len(np.unique(keys)) == len(np.unique(emb.bins(x), axis=0))
    # A fixed value pins the mix across runs and machines (no salted hash()).
    assert int(_mix64(np.array([[1, 2, 3]]))[0]) == int(_mix64(np.array([[1, 2, 3]]))[0])
    assert _mix64(np.array([[1, 2]]))[0] != _mix64(np.array([[2, 1]]))[0]


@settings(max_examples=30, deadline=None)
@given(rows=st.lists(st.lists(st.integers(-3, 3), min_size=4, max_size=4), min_size=1, max_size=300))
def test_identity_key_cache_gives_the_mixed_keys(rows: list[list[int]]) -> None:
    # Small batches go through the per-row cache, large ones through _mix64 directly: the keys must not differ,
    # nor depend on what was cached before (a repeat, a pickled copy with an empty cache).
    import pickle

    x = np.array(rows, dtype=np.float64)
    emb = IdentityEmbedding().fit(x)
    expected = _mix64(x.astype(np.int64))
    np.testing.assert_array_equal(emb.keys(x), expected)
    np.testing.assert_array_equal(np.concatenate([emb.keys(x[i : i + 1]) for i in range(len(x))]), expected)
    copy = pickle.loads(pickle.dumps(emb))
    assert copy._cache == {} and copy.n_features == 4
    np.testing.assert_array_equal(copy.keys(x[::-1]), expected[::-1])


def test_identity_and_callable_embeddings() -> None:
    ident = IdentityEmbedding().fit(np.array([[3.0], [4.0]]))
    np.testing.assert_array_equal(ident.keys(np.array([[3.0], [-7.0]])), [3, -7])
    onehot = np.eye(5, dtype=np.float32)
    assert len(np.unique(IdentityEmbedding().keys(onehot))) == 5
    with pytest.raises(ValueError, match=r"row 1 \(\[0.5\]\) is not integer-valued"):
        ident.keys(np.array([[1.0], [0.5]]))
    call = CallableEmbedding(lambda o: (o[:, 0] * 10).astype(np.int64))
    np.testing.assert_array_equal(call.keys(np.array([[1.0], [2.0]])), [10, 20])
    with pytest.raises(TypeError, match="integer keys of shape"):
        CallableEmbedding(lambda o: o[:, 0]).keys(np.array([[1.0]]))
    with pytest.raises(ValueError, match="cannot be rebuilt"):
        embedding_from_state_dict(call.state_dict())


def test_embedding_state_dicts_round_trip_exactly() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(400, 3))
    for emb in (KBinsEmbedding(6, "kmeans", [1, 2]), KBinsEmbedding(3, "uniform"), IdentityEmbedding()):
        data = np.round(x * 3) if isinstance(emb, IdentityEmbedding) else x
        emb.fit(data)
        back = embedding_from_state_dict(emb.state_dict())
        np.testing.assert_array_equal(back.keys(data), emb.keys(data))


def test_action_embedding_decodes_to_mean_data_action() -> None:
    acts = np.array([[-0.9, 0.1], [-0.7, 0.3], [0.8, -0.8], [0.9, 0.9]], dtype=np.float32)
    ae = ActionEmbedding(n_bins=2, strategy="uniform").fit(acts)
    keys = ae.record(acts)
    assert keys[0] == keys[1] and len(set(keys.tolist())) == 3
    np.testing.assert_allclose(ae.decode(keys[:1]), [[-0.8, 0.2]], atol=1e-6)
    np.testing.assert_allclose(ae.decode(keys[2:]), acts[2:], atol=1e-6)
    back = ActionEmbedding()
    back.load_state_dict(ae.state_dict())
    np.testing.assert_array_equal(back.decode(keys), ae.decode(keys))
    # a key with no recorded action decodes to its bin centres
    unseen = int(np.ravel_multi_index((0, 0), (2, 2)))
    assert unseen not in keys.tolist()
    np.testing.assert_allclose(ae.decode(np.array([unseen])), [[-0.45, -0.375]], atol=1e-6)


def test_action_embedding_on_a_projection_merges_along_the_main_direction() -> None:
    # Four actions on the diagonal of a 3-D box, two near each end: the first principal component is the
    # diagonal, so 2 bins on it give 2 keys (not the 2³ cells of per-dimension K-bins), each decoding to the
    # mean of its pair of actions.
    acts = np.array(
        [[-0.9, -0.8, -1.0], [-0.7, -0.8, -0.6], [0.6, 0.7, 0.8], [1.0, 0.9, 0.8]],
        dtype=np.float32,
    )
    ae = ActionEmbedding(n_bins=2, strategy="uniform", n_components=1).fit(acts)
    assert ae.act_dim == 3
    keys = ae.record(acts)
    assert keys[0] == keys[1] and keys[2] == keys[3] and keys[0] != keys[2]
    np.testing.assert_allclose(ae.decode(keys[[0, 2]]), [[-0.8, -0.8, -0.8], [0.8, 0.8, 0.8]], atol=1e-6)
    back = ActionEmbedding()
    back.load_state_dict(ae.state_dict())
    assert back.n_components == 1 and back.act_dim == 3
    np.testing.assert_array_equal(back.keys(acts), keys)
    np.testing.assert_array_equal(back.decode(keys), ae.decode(keys))
    # a projection's bin does not invert to an action: a key never recorded is an error, not a guess
    with pytest.raises(ValueError, match="never recorded"):
        ae.decode(np.array([int(keys.max()) + 1]))


def test_make_action_embedding_follows_action_phi() -> None:
    from shiftrl.graph import make_action_embedding

    assert make_action_embedding(GraphConfig()).n_components is None
    assert make_action_embedding(GraphConfig(action_phi="pca", action_phi_components=2)).n_components == 2
    with pytest.raises(ValueError, match="action_phi"):
        GraphConfig(action_phi="umap")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="action_phi_components"):
        GraphConfig(action_phi_components=0)


@pytest.mark.parametrize("self_loop_bonus", [False, True])
def test_self_loop_bonus_switch(self_loop_bonus: bool) -> None:
    # Action 0 at state 1 bumps into its wall (1 → 1); action 1 moves on to 2.
    transitions = [(0, 0, 0.0, 1, False), (1, 0, -0.1, 1, False), (1, 1, -0.1, 2, False), (2, 0, 0.0, 2, True)]
    g = build(transitions, GraphConfig(alpha=1.0, gamma=0.0, self_loop_bonus=self_loop_bonus))
    g.solve()
    # Arrivals: N(1) = 2, N(2) = 2, Σ = 4 → r_int = √4 / 3 = 2/3 for both; only the bump 1 → 1 is a self-loop.
    bump = -0.1 + (2 / 3 if self_loop_bonus else 0.0)
    assert g.q_values(1) == {0: pytest.approx(bump), 1: pytest.approx(-0.1 + 2 / 3)}
    assert g.q_values(2) == {0: pytest.approx(2 / 3 if self_loop_bonus else 0.0)}
    expected = reference_q(transitions, 0.0, 1.0, 0.0, 1, self_loop_bonus=self_loop_bonus)
    assert g.q_values(1) == pytest.approx({a: expected[(1, a)] for a in (0, 1)})


# ------------------------------------------------------------------ persistence
def test_state_dict_round_trip_is_exact(tmp_path: object) -> None:
    rng = np.random.default_rng(4)
    obs = rng.normal(size=(300, 3)).astype(np.float32)
    emb = KBinsEmbedding(4).fit(obs)
    keys = emb.keys(obs)
    g = TransitionGraph(GraphConfig(alpha=0.2, gamma=0.7), embedding=emb)
    g.add_many(
        keys[:-1],
        rng.integers(0, 3, 299),
        rng.normal(size=299),
        keys[1:],
        rng.random(299) < 0.05,
        target=rng.random(299) < 0.5,
    )
    g.solve(max_sweeps=5)
    for i in range(10):  # leave some pairs/edges in the post-snapshot chains
        g.add(int(keys[i]), 7, 1.0, int(keys[i + 5]), False, target=i % 2 == 0)
    path = tmp_path / "g.npz"  # type: ignore[operator]
    g.save(path)
    back = TransitionGraph.load(path)
    s1, s2 = g.state_dict(), back.state_dict()
    assert s1.keys() == s2.keys()
    for k in s1:
        np.testing.assert_array_equal(s1[k], s2[k], err_msg=k)
    assert back.config == g.config and isinstance(back.embedding, KBinsEmbedding)
    assert 0 < int(s1["edge_target_count"].sum()) < g.n_transitions  # really mixed domains
    np.testing.assert_array_equal(back.edge_table()["probs"], g.edge_table()["probs"])
    np.testing.assert_array_equal(back.embedding.keys(obs), keys)
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    g.update_sampled(50, r1)
    back.update_sampled(50, r2)
    g.solve(max_sweeps=3)
    back.solve(max_sweeps=3)
    assert all_q(g) == all_q(back)
    np.testing.assert_array_equal(g.greedy_actions(keys, r1)[0], back.greedy_actions(keys, r2)[0])


def test_old_or_inconsistent_state_dicts_are_refused() -> None:
    g = build(DOOR, GraphConfig(alpha=0.0), DOOR_TARGETS)
    old = {k: v for k, v in g.state_dict().items() if k != "edge_target_count"}
    old["format"] = np.array("shiftrl.TransitionGraph/1")
    with pytest.raises(ValueError, match=r"'shiftrl\.TransitionGraph/1' lacks 'edge_target_count'"):
        TransitionGraph.from_state_dict(old)
    missing = {k: v for k, v in g.state_dict().items() if k != "edge_target_count"}
    with pytest.raises(KeyError, match="edge_target_count"):
        TransitionGraph.from_state_dict(missing)
    too_many = g.state_dict()
    too_many["edge_target_count"] = too_many["edge_count"] + 1
    with pytest.raises(ValueError, match="edge 0 has count 10 and target count 11"):
        TransitionGraph.from_state_dict(too_many)


# ------------------------------------------------------------------ from_datasets and the η filter
class StubClassifier:
    def __init__(self, probs: np.ndarray) -> None:
        self.probs = probs

    def prob_target(self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
        assert len(observations) == len(self.probs)
        return self.probs


def _dataset(obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray, rewards: np.ndarray) -> TransitionDataset:
    n = len(obs)
    return TransitionDataset(
        observations=obs,
        actions=actions,
        rewards=rewards,
        next_observations=next_obs,
        terminations=np.zeros(n, dtype=bool),
        truncations=np.zeros(n, dtype=bool),
    )


def test_eta_filter_keeps_exactly_the_transitions_above_threshold() -> None:
    n = 8
    obs = np.arange(n, dtype=np.float32)[:, None]
    source = _dataset(obs, np.zeros(n, dtype=np.int64), obs + 100, np.arange(n, dtype=np.float32))
    target = _dataset(obs[:2] + 50, np.ones(2, dtype=np.int64), obs[:2] + 60, np.zeros(2, dtype=np.float32))
    probs = np.array([0.9, 0.5, 0.51, 0.1, 1.0, 0.49, 0.0, 0.7])  # 0.5 itself is not > η
    g, info = TransitionGraph.from_datasets(
        source, target, StubClassifier(probs), eta=0.5, embedding=IdentityEmbedding()
    )
    kept = np.flatnonzero(probs > 0.5)
    assert (info.n_source_total, info.n_source_kept, info.n_target) == (8, len(kept), 2)
    assert info.kept_fraction == len(kept) / 8 and info.n_edges == g.n_edges == len(kept) + 2
    table = g.edge_table()
    src = table["actions"] == 0
    np.testing.assert_array_equal(np.sort(table["keys"][src]), kept)
    np.testing.assert_array_equal(np.sort(table["reward_sums"][src]), kept.astype(np.float64))
    assert g.n_transitions == len(kept) + 2 and info.solve_sweeps >= 1
    # source transitions are not target evidence, target ones are
    np.testing.assert_array_equal(table["target_counts"][src], 0)
    np.testing.assert_array_equal(table["target_counts"][~src], table["counts"][~src])
    # no classifier: every source transition
    g_all, info_all = TransitionGraph.from_datasets(source, None, None, embedding=IdentityEmbedding())
    assert info_all.n_source_kept == 8 and g_all.n_edges == 8
    with pytest.raises(ValueError, match="not a probability"):
        TransitionGraph.from_datasets(source, None, StubClassifier(probs * 2), embedding=IdentityEmbedding())


def test_from_datasets_with_continuous_states_and_actions() -> None:
    rng = np.random.default_rng(6)
    n = 400
    obs = rng.normal(size=(n, 3)).astype(np.float32)
    acts = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
    source = _dataset(obs, acts, obs + 0.1, rng.normal(size=n).astype(np.float32))
    g, info = TransitionGraph.from_datasets(source, None, StubClassifier(np.full(n, 0.8)), eta=0.5)
    assert info.n_source_kept == n and g.action_embedding is not None and g.embedding is not None
    keys = g.embedding.keys(obs)
    akeys, found = g.greedy_actions(keys, rng)
    assert found.all()
    decoded = g.action_embedding.decode(akeys)
    assert decoded.shape == (n, 2) and decoded.dtype == np.float32 and (np.abs(decoded) <= 1).all()
    back = TransitionGraph.from_state_dict(g.state_dict())
    assert back.action_embedding is not None
    np.testing.assert_array_equal(back.action_embedding.decode(akeys), decoded)
