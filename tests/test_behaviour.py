"""Tests of shiftrl.behaviour: Algorithm 1's action choice, online graph growth, episode sweeps, collect()."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from shiftrl.behaviour import BehaviourConfig, GraphBehaviourPolicy, policy_supports
from shiftrl.data import ObservingPolicy, TransitionDataset, collect
from shiftrl.graph import ActionEmbedding, CallableEmbedding, GraphConfig, IdentityEmbedding, TransitionGraph

OFF = BehaviourConfig(sampled_update=False, update_visited=False, episode_sweep=False)


class Recorder:
    """A fallback policy that records what it was asked and answers a constant."""

    def __init__(self, action: int | np.ndarray) -> None:
        self.action = action
        self.calls: list[np.ndarray] = []

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        self.calls.append(observations.copy())
        if isinstance(self.action, np.ndarray):
            return np.repeat(self.action[None], len(observations), axis=0)
        return np.full(len(observations), self.action, dtype=np.int64)


def graph_of(transitions: list[tuple[int, int, float, int, bool]], **cfg: Any) -> TransitionGraph:
    g = TransitionGraph(GraphConfig(**{"alpha": 0.0, **cfg}), embedding=IdentityEmbedding())
    for tr in transitions:
        g.add(*tr)
    g.solve()
    return g


def obs(*keys: int) -> np.ndarray:
    return np.array(keys, dtype=np.float32)[:, None]


def test_graph_states_act_greedily_and_others_fall_back() -> None:
    # s0: action 1 is good, action 0 bad; s1: only action 0 recorded (bad); s2 is a leaf; s9 unknown.
    g = graph_of([(0, 0, -1.0, 1, True), (0, 1, 1.0, 2, True), (1, 0, -3.0, 2, True)], untried_value=None)
    fallback = Recorder(2)
    policy = GraphBehaviourPolicy(g, None, fallback, np.random.default_rng(0))
    actions = policy(obs(0, 1, 2, 9, 0))
    np.testing.assert_array_equal(actions, [1, 0, 2, 2, 1])  # s1: the seen action, never the unseen (fallback's) 2
    np.testing.assert_array_equal(policy.last_from_graph, [True, True, False, False, True])
    assert len(fallback.calls) == 1
    np.testing.assert_array_equal(fallback.calls[0], obs(2, 9))  # only the rows the graph cannot serve
    assert (policy.n_steps, policy.n_graph_steps, policy.hit_rate) == (5, 3, 0.6)
    assert isinstance(policy, ObservingPolicy)
    policy.reset_stats()
    assert policy.hit_rate == 0.0


def test_min_evidence_hands_thinly_evidenced_states_to_the_fallback() -> None:
    # s0: the greedy action 1 was seen once; s1: action 0 three times.
    g = graph_of([(0, 0, -1.0, 1, True), (0, 1, 1.0, 2, True)] + [(1, 0, 1.0, 2, True)] * 3, min_evidence=2)
    fallback = Recorder(3)
    policy = GraphBehaviourPolicy(g, None, fallback, np.random.default_rng(0))
    np.testing.assert_array_equal(policy(obs(0, 1)), [3, 0])  # s0: the learner's action, not the next-best 0
    np.testing.assert_array_equal(policy.last_from_graph, [False, True])
    np.testing.assert_array_equal(fallback.calls[0], obs(0))
    assert policy.hit_rate == 0.5


def test_policy_supports_compares_with_a_uniform_choice() -> None:
    probs = np.array([[0.7, 0.1, 0.2], [0.3, 0.3, 0.4], [0.5, 0.5, 0.0], [0.2, 0.2, 0.6]])
    actions = np.array([0, 1, 1, 2])
    # support 1: π(a|s) >= 1/3 (a uniform choice's probability).
    np.testing.assert_array_equal(policy_supports(probs, actions, 1.0), [True, False, True, True])
    np.testing.assert_array_equal(policy_supports(probs, actions, 0.0), [True, True, True, True])
    np.testing.assert_array_equal(policy_supports(probs, actions, 1.2), [True, False, True, True])  # >= 0.4
    np.testing.assert_array_equal(
        policy_supports(probs, np.array([1, 2, 2, 0]), 0.75), [False, True, False, False]
    )  # >= 0.25
    np.testing.assert_array_equal(policy_supports(probs, actions, 3.0), [False, False, False, False])  # only p = 1
    assert policy_supports(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), 1.0).shape == (0,)


@pytest.mark.parametrize(
    ("probs", "actions", "support", "match"),
    [
        (np.full((2, 3), 1 / 3), np.array([0]), 1.0, "expected 2 integer actions"),
        (np.full((2, 3), 1 / 3), np.array([0.0, 1.0]), 1.0, "expected 2 integer actions"),
        (np.full(3, 1 / 3), np.array([0]), 1.0, "shape \\(B, n_actions\\)"),
        (np.array([[0.5, np.nan], [0.5, 0.5]]), np.array([0, 1]), 1.0, "probabilities\\[0\\] contains NaN"),
        (np.full((2, 3), 1 / 3), np.array([0, 3]), 1.0, "actions\\[1\\] = 3 is not a column of 3 actions"),
        (np.full((2, 3), 1 / 3), np.array([0, 1]), 3.5, "support must be in \\[0, 3\\]"),
        (np.full((2, 3), 1 / 3), np.array([0, 1]), -0.1, "support must be in"),
    ],
)
def test_policy_supports_rejects_bad_input(probs: np.ndarray, actions: np.ndarray, support: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        policy_supports(probs, actions, support)


class Proportional(Recorder):
    """A fallback policy with fixed action probabilities, as the learner's policy gives them."""

    action_offset = 0

    def __init__(self, action: int, probabilities: list[float]) -> None:
        super().__init__(action)
        self.probabilities = np.array(probabilities)
        self.asked: list[np.ndarray] = []

    def action_probabilities(self, observations: np.ndarray) -> np.ndarray:
        self.asked.append(observations.copy())
        return np.repeat(self.probabilities[None], len(observations), axis=0)


@pytest.mark.parametrize(("p_greedy", "vetoed"), [(0.1, True), (0.5, False)])
def test_policy_support_leaves_an_action_the_policy_disfavours_to_it(p_greedy: float, vetoed: bool) -> None:
    # s0: the graph's greedy action is 1; the learned policy (3 actions, uniform = 1/3) would take 2.
    transitions = [(0, 0, -1.0, 1, True), (0, 1, 1.0, 2, True), (0, 2, 0.0, 2, True)]
    g = graph_of(transitions, policy_support=1.0)
    fallback = Proportional(2, [0.9 - p_greedy, p_greedy, 0.1])
    policy = GraphBehaviourPolicy(g, None, fallback, np.random.default_rng(0))
    np.testing.assert_array_equal(policy(obs(0, 9)), [2 if vetoed else 1, 2])
    np.testing.assert_array_equal(policy.last_from_graph, [not vetoed, False])
    np.testing.assert_array_equal(fallback.asked[0], obs(0))  # asked about the graph's states only
    assert policy.n_vetoed_steps == int(vetoed) and policy.n_graph_steps == int(not vetoed)
    assert policy.counters()["n_vetoed_steps"] == int(vetoed)
    policy.reset_stats()
    assert policy.n_vetoed_steps == 0


@pytest.mark.parametrize(("when", "noisy", "vetoed"), [("stochastic", False, False), ("stochastic", True, True)])
def test_policy_support_when_stochastic_waits_for_two_outcomes(when: str, noisy: bool, vetoed: bool) -> None:
    transitions = [(0, 0, -1.0, 1, True), (0, 1, 1.0, 2, True)]
    if noisy:  # (s3, 0) has two outcomes: p̂ now looks stochastic somewhere in the graph
        transitions += [(3, 0, 0.0, 1, True), (3, 0, 0.0, 2, True)]
    g = graph_of(transitions, policy_support=1.0, policy_support_when=when)
    assert g.looks_stochastic() == noisy
    policy = GraphBehaviourPolicy(g, None, Proportional(0, [0.95, 0.05]), np.random.default_rng(0))
    np.testing.assert_array_equal(policy(obs(0)), [0 if vetoed else 1])


def test_policy_support_needs_a_policy_that_gives_probabilities() -> None:
    g = graph_of([(0, 1, 1.0, 2, True)], policy_support=1.0)
    with pytest.raises(ValueError, match="needs a fallback policy with action_probabilities"):
        GraphBehaviourPolicy(g, None, Recorder(0), np.random.default_rng(0))


@pytest.mark.parametrize(("fresh", "expected"), [(False, 0), (True, 1)])
def test_backup_before_acting_does_not_bump_on_a_stale_value(fresh: bool, expected: int) -> None:
    # s0: a0 bumps (self-loop, -0.1), a1 leaves for s1; s1's count bonus was collected after the solve, so the
    # stored Q(s0, a0) is stale and above Q(s0, a1). A fresh exact backup shows the bump for what it is.
    g = graph_of(
        [(0, 0, -0.1, 0, False), (0, 1, 0.0, 1, True)],
        alpha=1.0,
        self_loop_bonus=False,
        exact_self_loops=True,
        backup_before_acting=fresh,
    )
    for _ in range(98):
        g.add(2, 0, 0.0, 1, True)
    g.update_pairs(np.array([0]), np.array([1]))
    assert g.q_values(0)[0] > g.q_values(0)[1]
    policy = GraphBehaviourPolicy(g, None, Recorder(3), np.random.default_rng(0))
    assert policy(obs(0))[0] == expected


def test_the_same_seed_gives_the_same_actions() -> None:
    g = graph_of([(0, a, 1.0, 1, True) for a in range(4)])
    runs = [GraphBehaviourPolicy(g, None, Recorder(0), np.random.default_rng(3))(obs(*[0] * 50)) for _ in range(2)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert len(set(runs[0].tolist())) > 1  # ties really are broken at random


def test_observe_grows_the_graph_and_keeps_truncations_non_terminal() -> None:
    g = graph_of([(0, 0, 0.0, 1, False)])
    policy = GraphBehaviourPolicy(g, None, Recorder(1), np.random.default_rng(0), config=OFF)
    policy.observe(obs(1), np.array([1]), np.array([0.5]), obs(2), np.array([False]), np.array([True]))
    policy.observe(obs(2), np.array([1]), np.array([1.0]), obs(3), np.array([True]), np.array([False]))
    table = g.edge_table()
    assert g.n_edges == 3 and g.n_transitions == 3
    order = np.argsort(table["keys"])
    np.testing.assert_array_equal(table["terminals"][order], [False, False, True])  # the truncation bootstraps
    assert policy(obs(1))[0] == 1  # the newly learned pair now serves s1


def test_episode_sweeps_follow_each_sub_environment() -> None:
    # Two envs walk disjoint chains (env 0: 0→1→2→3, env 1: 10→11→...); env 0 terminates with reward 1 first.
    gamma = 0.9
    g = TransitionGraph(GraphConfig(alpha=0.0, gamma=gamma), embedding=IdentityEmbedding())
    policy = GraphBehaviourPolicy(
        g,
        None,
        Recorder(0),
        np.random.default_rng(0),
        config=BehaviourConfig(sampled_update=False, update_visited=False),
    )
    for t in range(3):
        done0 = t == 2
        policy.observe(
            obs(t, 10 + t),
            np.array([0, 0]),
            np.array([1.0 if done0 else 0.0, 5.0]),
            obs(t + 1, 11 + t),
            np.array([done0, False]),
            np.array([False, False]),
        )
    assert g.q_values(0)[0] == pytest.approx(gamma**2)  # the reverse sweep reached env 0's first state
    assert g.q_values(2)[0] == pytest.approx(1.0)
    assert all(g.q_values(10 + t)[0] == 0.0 for t in range(3))  # env 1's episode is still running: untouched
    policy.observe(
        obs(0, 13),
        np.array([0, 0]),
        np.array([1.0, 5.0]),
        obs(1, 14),
        np.array([False, True]),
        np.array([False, False]),
    )
    assert g.q_values(10)[0] == pytest.approx(5.0 * (1 + gamma + gamma**2 + gamma**3))
    with pytest.raises(ValueError, match="one per sub-environment"):
        policy.observe(obs(0), np.array([0]), np.array([0.0]), obs(1), np.array([False]), np.array([False]))


def test_sampled_and_visited_updates_run_every_step() -> None:
    g = graph_of([(0, 0, 0.0, 1, False), (1, 0, 2.0, 2, True)])
    g2 = graph_of([(0, 0, 0.0, 1, False), (1, 0, 2.0, 2, True)])
    a = GraphBehaviourPolicy(g, None, Recorder(0), np.random.default_rng(0))
    b = GraphBehaviourPolicy(g2, None, Recorder(0), np.random.default_rng(0), config=OFF)
    for p in (a, b):
        p.observe(obs(5), np.array([0]), np.array([3.0]), obs(6), np.array([False]), np.array([False]))
    assert g.q_values(5)[0] == pytest.approx(3.0)  # backed up right away (update_visited)
    assert g2.q_values(5)[0] == 0.0  # left at its initial 0


@pytest.mark.parametrize("override", [True, False])
def test_bumping_into_a_door_closed_in_the_target_turns_the_policy_away(override: bool) -> None:
    # Source: s0 --a0--> s1 (a door) 10 times, s1 --a0--> +10 terminal; s0 --a1--> +1 terminal (the detour).
    # In the target the door is closed: a0 at s0 bumps into the wall (s0 → s0). Every bump is observed online.
    g = TransitionGraph(
        GraphConfig(alpha=0.0, gamma=0.9, target_overrides_source=override), embedding=IdentityEmbedding()
    )
    for tr in [(0, 0, 0.0, 1, False)] * 10 + [(1, 0, 10.0, 2, True), (0, 1, 1.0, 3, True)]:
        g.add(*tr, target=False)
    g.solve()
    policy = GraphBehaviourPolicy(g, None, Recorder(0), np.random.default_rng(0))
    bumps = 0
    while bumps < 60 and policy(obs(0))[0] == 0:
        policy.observe(obs(0), np.array([0]), np.array([0.0]), obs(0), np.array([False]), np.array([False]))
        bumps += 1
    table = g.edge_table()
    door, bump = table["next_keys"] == 1, (table["keys"] == 0) & (table["next_keys"] == 0)
    assert table["target_counts"][door | bump].tolist() == [0, bumps]  # online transitions are target ones
    if override:
        # p̂(door) = 0 from the first bump; each step's backup of the visited pair then makes Q(s0, a0) = γ V(s0),
        # which decays from 9 until it drops below Q(s0, a1) = 1: 0.9^20 · 9 > 1 > 0.9^21 · 9.
        assert table["probs"][door | bump].tolist() == [0.0, 1.0]
        assert bumps == 21
    else:
        # Eq. 6 as printed: after 60 bumps p̂(door) = 10/70 still keeps Q(s0, a0) ≈ 5.7 > 1, the measured failure.
        assert bumps == 60 and table["probs"][door].tolist() == [pytest.approx(10 / 70)]


def test_continuous_actions_decode_to_data_actions() -> None:
    data_actions = np.array([[0.9, -0.9], [0.8, -0.7], [-0.9, 0.9]], dtype=np.float32)
    ae = ActionEmbedding(n_bins=2).fit(data_actions)
    keys = ae.record(data_actions)
    g = TransitionGraph(GraphConfig(alpha=0.0), embedding=IdentityEmbedding(), action_embedding=ae)
    g.add_many(np.array([0, 0, 0]), keys, np.array([1.0, 1.0, -1.0]), np.array([1, 1, 1]), np.ones(3, dtype=bool))
    g.solve()
    fallback = Recorder(np.array([0.1, 0.2], dtype=np.float32))
    policy = GraphBehaviourPolicy(g, None, fallback, np.random.default_rng(0))
    actions = policy(obs(0, 7))
    assert actions.dtype == np.float32 and actions.shape == (2, 2)
    np.testing.assert_allclose(actions, [[0.85, -0.8], [0.1, 0.2]], atol=1e-6)  # mean of the good bin's actions
    policy.observe(obs(7), np.array([[0.1, 0.2]]), np.array([0.0]), obs(8), np.array([False]), np.array([False]))
    assert g.contains(np.array([7]))[0] and g.n_transitions == 4


def test_bad_fallback_and_embedding_outputs_are_errors() -> None:
    g = graph_of([(0, 0, 0.0, 1, True)])
    bad = GraphBehaviourPolicy(g, None, lambda o: np.zeros(len(o)), np.random.default_rng(0))
    with pytest.raises(TypeError, match="fallback_policy: expected integer actions"):
        bad(obs(5))
    weird = GraphBehaviourPolicy(
        g, CallableEmbedding(lambda o: o[:, 0].astype(np.int64)), Recorder(0), np.random.default_rng(0)
    )
    assert weird(obs(0))[0] == 0
    with pytest.raises(ValueError, match="no embedding"):
        GraphBehaviourPolicy(TransitionGraph(), None, Recorder(0), np.random.default_rng(0))


# ------------------------------------------------------------------ with collect() on a tiny corridor
class Corridor(gym.Env[np.ndarray, np.int64]):
    """Positions 0..n-1, start at 0; action 1 moves right, 0 left; reaching n-1 terminates with reward 1."""

    def __init__(self, n: int = 6, max_steps: int = 15) -> None:
        self.n, self.max_steps = n, max_steps
        self.observation_space = gym.spaces.Box(0, n, shape=(1,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.pos = 0
        self.t = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return np.array([self.pos], dtype=np.float32), {}

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.pos = int(np.clip(self.pos + (1 if int(action) == 1 else -1), 0, self.n - 1))
        self.t += 1
        done = self.pos == self.n - 1
        return np.array([self.pos], dtype=np.float32), float(done), done, self.t >= self.max_steps and not done, {}


def test_collect_with_the_graph_policy_reaches_the_goal_and_learns() -> None:
    # Source knowledge: right-moves along the first half only; the learned policy is a random walker.
    src = [(p, 1, 0.0, p + 1, False) for p in range(3)] + [(p, 0, 0.0, max(p - 1, 0), False) for p in range(3)]
    g = graph_of(src, alpha=0.05, gamma=0.95)
    rng = np.random.default_rng(0)
    walker = lambda o: rng.integers(0, 2, size=len(o))  # noqa: E731
    policy = GraphBehaviourPolicy(g, IdentityEmbedding(), walker, np.random.default_rng(1))
    data = collect(Corridor(), policy, 300, np.random.default_rng(2))
    assert isinstance(data, TransitionDataset) and len(data) == 300
    assert data.terminations.sum() > 0 and 0.0 < policy.hit_rate <= 1.0
    assert g.n_transitions == len(src) + 300
    # After collection the graph knows the way to the goal from the start.
    qs = g.q_values(4)
    assert max(qs, key=qs.__getitem__) == 1


def test_collect_on_a_vector_env() -> None:
    g = graph_of([(0, 1, 0.0, 1, False)])
    envs = gym.vector.SyncVectorEnv([Corridor for _ in range(3)], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    rng = np.random.default_rng(0)
    policy = GraphBehaviourPolicy(
        g, IdentityEmbedding(), lambda o: rng.integers(0, 2, size=len(o)), np.random.default_rng(1)
    )
    data = collect(envs, policy, 90, np.random.default_rng(2))
    assert len(data) == 90 and g.n_transitions == 91 and policy.n_steps == 90
    envs.close()


@pytest.mark.parametrize("untried_value", [None, 0.0])
def test_a_trapped_agent_escapes_with_the_untried_action_prior(untried_value: float | None) -> None:
    # Maze seed 1 in miniature: at the start cell the graph's only recorded action ("up") bumps into the border;
    # the other three actions are known elsewhere (the cell below), never tried here.
    from shiftrl.envs.gridworld import GridWorld, one_hot_cells
    from shiftrl.evaluation import longest_run

    env = GridWorld("S..\n...\n..G", max_steps=40)

    def cell(r: int, c: int) -> np.ndarray:
        return one_hot_cells(np.array([[r, c]]), 3, 3)

    emb = IdentityEmbedding().fit(cell(0, 0))

    def key(r: int, c: int) -> int:
        return int(emb.keys(cell(r, c))[0])

    g = TransitionGraph(GraphConfig(alpha=0.0, untried_value=untried_value), embedding=emb)
    g.add(key(0, 0), 0, -0.1, key(0, 0), False)  # up at the start: a collision
    for a, nxt in ((1, (2, 0)), (2, (1, 0)), (3, (1, 1))):
        g.add(key(1, 0), a, -0.1, key(*nxt), False)
    g.solve()
    policy = GraphBehaviourPolicy(g, None, Recorder(3), np.random.default_rng(0))
    data = collect(env, policy, 40, np.random.default_rng(1), info_keys=("collision",))
    collisions = np.asarray(data.infos["collision"])
    run = longest_run(collisions, np.asarray(data.episode_ids))
    if untried_value is None:  # eq. 8 as printed: the bump is repeated for the whole episode
        assert run == 40 and policy.n_untried_steps == 0
    else:  # every recorded action is worth less than the prior: the graph tries the others, each at most once
        assert run <= 2 and policy.n_untried_steps >= 1
        # An untried (s, a) is recorded once executed, so it is never "untried" twice.
        assert policy.n_untried_steps <= g.n_pairs - 4
        assert data.terminations.any()  # and the episode reaches the goal


def test_density_supports_exact_values() -> None:
    from shiftrl.behaviour import density_supports

    # D = 2: a uniform choice in [-1, 1]² has density 1/4 (log −1.386); support 1 asks at least that.
    log_d = np.log(np.array([0.25, 0.2499, 1.0, 0.1]))
    np.testing.assert_array_equal(density_supports(log_d, 2, 1.0), [True, False, True, False])
    np.testing.assert_array_equal(density_supports(log_d, 2, 0.4), [True, True, True, True])
    np.testing.assert_array_equal(density_supports(log_d, 2, 0.0), [True] * 4)
    np.testing.assert_array_equal(density_supports(np.array([-np.inf]), 1, 1.0), [False])
    with pytest.raises(ValueError, match="is NaN"):
        density_supports(np.array([np.nan]), 2, 1.0)
    with pytest.raises(ValueError, match="support must be a finite value >= 0"):
        density_supports(log_d, 2, -1.0)


def test_box_policy_support_needs_a_policy_with_densities() -> None:
    from shiftrl.graph import ActionEmbedding, GraphConfig, KBinsEmbedding, TransitionGraph

    rng = np.random.default_rng(0)
    obs = rng.normal(size=(40, 2)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(40, 1)).astype(np.float32)
    g = TransitionGraph(
        GraphConfig(policy_support=1.0), KBinsEmbedding(n_bins=2).fit(obs), ActionEmbedding(n_bins=2).fit(act)
    )
    with pytest.raises(ValueError, match="with Box actions needs a fallback policy with action_log_density"):
        GraphBehaviourPolicy(g, None, lambda o: np.zeros((len(o), 1), np.float32), rng)


# ------------------------------------------------------------------ GraphConfig.policy_support_when = "coverage"
def coverage_graph(transitions: list[tuple[int, int, float, int, bool]]) -> TransitionGraph:
    return graph_of(transitions, policy_support=1.0, policy_support_when="coverage")


# s0's other action 0 is bad (Q = −1), so the greedy action is 1 whatever its outcomes.
BAD = (0, 0, -1.0, 1, True)


def test_coverage_a_deterministic_pair_seen_twice_always_acts() -> None:
    g = coverage_graph([BAD, (0, 1, 1.0, 2, True), (0, 1, 1.0, 2, True)])  # (s0, 1): N = 2, n₁ = 0, c = 1
    fallback = Proportional(0, [0.95, 0.05])  # π(1|s0) = 0.05 < 1/2: the policy does not support the graph
    policy = GraphBehaviourPolicy(g, None, fallback, np.random.default_rng(0))
    actions = policy(obs(*[0] * 200))
    np.testing.assert_array_equal(actions, [1] * 200)
    assert (policy.n_graph_steps, policy.n_unsupported_steps, policy.n_vetoed_steps) == (200, 200, 0)
    assert (policy.n_covered_steps, policy.mean_coverage) == (200, 1.0)


@pytest.mark.parametrize(("p_greedy", "graph_acts"), [(0.05, False), (0.5, True)])
def test_coverage_a_pair_seen_once_acts_only_where_the_policy_supports_it(p_greedy: float, graph_acts: bool) -> None:
    g = coverage_graph([BAD, (0, 1, 1.0, 2, True)])  # (s0, 1): N = 1, n₁ = 1, c = 0
    policy = GraphBehaviourPolicy(g, None, Proportional(0, [1 - p_greedy, p_greedy]), np.random.default_rng(0))
    np.testing.assert_array_equal(policy(obs(*[0] * 100, 9)), [1 if graph_acts else 0] * 100 + [0])  # s9 unknown
    assert policy.n_graph_steps == (100 if graph_acts else 0)
    assert policy.n_vetoed_steps == (0 if graph_acts else 100) and policy.mean_coverage == 0.0


def test_coverage_a_half_covered_pair_acts_on_half_of_the_unsupported_draws() -> None:
    # (s0, 1): outcomes s2 twice, s3 once, s4 once: N = 4, n₁ = 2, c = 1 − 2/4 = 0.5; s = 0 (π(1|s0) = 0.05).
    g = coverage_graph([BAD] + [(0, 1, 1.0, k, True) for k in (2, 2, 3, 4)])
    np.testing.assert_allclose(g.pair_coverage(np.array([0, 0, 9]), np.array([1, 0, 1])), [0.5, 0.0, np.nan])
    policy = GraphBehaviourPolicy(g, None, Proportional(0, [0.95, 0.05]), np.random.default_rng(0))
    n = 4000
    from_graph = policy(obs(*[0] * n)) == 1
    # Binomial(4000, 0.5): σ = 31.6; the seeded count lies within 4σ, and each row's draw decides it.
    assert abs(int(from_graph.sum()) - n // 2) < 4 * 31.6
    assert policy.n_graph_steps == int(from_graph.sum()) and policy.n_vetoed_steps == n - int(from_graph.sum())
    assert (policy.n_unsupported_steps, policy.mean_coverage) == (n, 0.5)
    counters = policy.counters()
    assert counters["coverage_sum"] == 0.5 * n and counters["n_covered_steps"] == n
    twin = GraphBehaviourPolicy(g, None, Proportional(0, [0.95, 0.05]), np.random.default_rng(0))
    twin.add_counters(counters)
    assert (twin.mean_coverage, twin.n_unsupported_steps) == (0.5, n)
    # The same seed gives the same draws.
    again = GraphBehaviourPolicy(g, None, Proportional(0, [0.95, 0.05]), np.random.default_rng(0))
    np.testing.assert_array_equal(again(obs(*[0] * n)) == 1, from_graph)
    policy.reset_stats()
    assert math.isnan(policy.mean_coverage) and policy.n_unsupported_steps == 0


def test_dirichlet_coverage_lets_a_deterministic_graph_act_on_a_pair_seen_once() -> None:
    # (s0, 1) seen once: Good–Turing's c = 0 (the test above), but no repeated pair shows a second outcome
    # (s5's pair: to s6 twice), so α̂ = 0 and c = 1: the graph acts although the policy does not support it.
    transitions = [BAD, (0, 1, 1.0, 2, True), (5, 0, 0.0, 6, False), (5, 0, 0.0, 6, False)]
    g = graph_of(transitions, policy_support=1.0, policy_support_when="dirichlet")
    policy = GraphBehaviourPolicy(g, None, Proportional(0, [0.95, 0.05]), np.random.default_rng(0))
    assert policy.concentration == 0.0
    np.testing.assert_array_equal(policy(obs(*[0] * 100)), [1] * 100)
    assert (policy.n_graph_steps, policy.n_unsupported_steps, policy.n_vetoed_steps) == (100, 100, 0)
    assert policy.mean_coverage == 1.0


def test_dirichlet_coverage_in_a_noisy_graph_acts_on_a_share_of_the_unsupported_draws() -> None:
    # Repeated pairs: s5's to s6 and s7 (two outcomes), s8's to s9 twice (one): α̂ = 1, so (s0, 1), seen once,
    # has c = 1/(1 + 1) = 0.5 and the graph takes about half of the steps the policy does not support.
    noisy = [(5, 0, 0.0, 6, False), (5, 0, 0.0, 7, False), (8, 0, 0.0, 9, False), (8, 0, 0.0, 9, False)]
    g = graph_of([BAD, (0, 1, 1.0, 2, True), *noisy], policy_support=1.0, policy_support_when="dirichlet")
    policy = GraphBehaviourPolicy(g, None, Proportional(0, [0.95, 0.05]), np.random.default_rng(0))
    assert policy.concentration == pytest.approx(1.0, rel=1e-12)
    n = 4000
    from_graph = policy(obs(*[0] * n)) == 1
    assert abs(int(from_graph.sum()) - n // 2) < 4 * 31.6  # Binomial(4000, 0.5), within 4σ
    assert policy.mean_coverage == pytest.approx(0.5) and policy.n_vetoed_steps == n - int(from_graph.sum())


def test_coverage_exempts_an_untried_pick_as_a_deliberate_try() -> None:
    # s0 knows only action 0 (bad, Q = −1 < u = 0); action 1 is known elsewhere, so the graph tries it at s0.
    g = graph_of([BAD, (5, 1, 0.0, 6, True)], policy_support=1.0, policy_support_when="coverage", untried_value=0.0)
    policy = GraphBehaviourPolicy(g, None, Proportional(0, [0.95, 0.05]), np.random.default_rng(0))
    np.testing.assert_array_equal(policy(obs(0, 0, 0)), [1, 1, 1])  # c = 1 for an untried pick: no veto
    assert policy.n_untried_steps == 3 and policy.n_covered_steps == 0 and policy.n_vetoed_steps == 0


def test_coverage_with_box_actions_asks_the_policy_for_its_density() -> None:
    from shiftrl.graph import KBinsEmbedding

    class Dense:
        """A Box fallback: acts 0.5, and gives every proposed action the log density ``log_density``."""

        def __init__(self, log_density: float) -> None:
            self.log_density = log_density

        def __call__(self, o: np.ndarray) -> np.ndarray:
            return np.full((len(o), 1), 0.5, np.float32)

        def action_log_density(self, o: np.ndarray, a: np.ndarray) -> np.ndarray:
            return np.full(len(o), self.log_density)

    x = np.array([[0.0], [1.0]], dtype=np.float32)
    acts = np.array([[-1.0], [1.0]], dtype=np.float32)
    emb, act_emb = KBinsEmbedding(n_bins=2).fit(x), ActionEmbedding(n_bins=2).fit(acts)
    g = TransitionGraph(GraphConfig(alpha=0.0, policy_support=1.0, policy_support_when="coverage"), emb, act_emb)
    keys, akeys = emb.keys(x), act_emb.record(np.array([[-1.0], [-1.0]], dtype=np.float32))
    g.add_many(keys[:1], akeys[:1], np.array([1.0]), keys[1:], np.array([True]))  # seen once: c = 0
    g.solve()
    graph_action = act_emb.decode(akeys[:1])
    assert float(graph_action[0, 0]) < 0.0  # the graph's action differs from the fallback's 0.5
    # A uniform choice on [-1, 1] has density 1/2: 0.1 does not support the graph's action, 0.6 does.
    for log_density, supported in ((np.log(0.1), False), (np.log(0.6), True)):
        policy = GraphBehaviourPolicy(g, None, Dense(log_density), np.random.default_rng(0))
        np.testing.assert_array_equal(policy(x[:1]), graph_action if supported else [[0.5]])
        assert policy.n_graph_steps == int(supported) and policy.n_unsupported_steps == int(not supported)
