"""Learners solve small problems with known answers.

Offline: data from a *random* behaviour policy on a gridworld with the paper's reward scheme (−0.1 per step,
+10 on reaching the goal, termination there, γ = 0.99); the learned greedy action must be optimal (per exact value
iteration on the true MDP) in every state. Continuous: on a 1-D point mass the learned action points to the goal.
Online: SAC balances CartPole and steers the point mass.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from shiftrl.data import TransitionDataset
from shiftrl.learners import AWACConfig, IQLConfig, SACConfig, make_learner, train_online

SMALL = {"hidden_sizes": (64, 64), "actor_lr": 1e-3, "critic_lr": 1e-3, "tau": 0.02}


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread() -> Iterator[None]:
    # Small networks: one thread is fastest, and immune to a busy neighbour on a shared machine.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# ------------------------------------------------------------------------------------------ tabular gridworld


@dataclasses.dataclass(frozen=True)
class Grid:
    next_state: np.ndarray  # (S, 4) int
    reward: np.ndarray  # (S, 4) float
    terminal: np.ndarray  # (S, 4) bool
    goal: int
    optimal: list[set[int]]  # optimal actions per state (ties allowed)


def make_grid(height: int, width: int, walls: set[tuple[int, int]], goal: tuple[int, int], gamma: float) -> Grid:
    cells = [(r, c) for r in range(height) for c in range(width) if (r, c) not in walls]
    index = {cell: i for i, cell in enumerate(cells)}
    moves = [(-1, 0), (0, 1), (1, 0), (0, -1)]  # up, right, down, left
    n = len(cells)
    nxt = np.zeros((n, 4), np.int64)
    rew = np.full((n, 4), -0.1)
    term = np.zeros((n, 4), bool)
    for (r, c), i in index.items():
        for a, (dr, dc) in enumerate(moves):
            rr, cc = r + dr, c + dc
            if not (0 <= rr < height and 0 <= cc < width) or (rr, cc) in walls:
                rr, cc = r, c  # bump: stay
            nxt[i, a] = index[(rr, cc)]
            if (rr, cc) == goal:
                rew[i, a], term[i, a] = 10.0, True
    q = np.zeros((n, 4))
    for _ in range(2000):  # exact value iteration on the true MDP
        q = rew + gamma * (~term) * q.max(axis=1)[nxt]
    optimal = [set(np.flatnonzero(np.isclose(q[s], q[s].max(), atol=1e-6)).tolist()) for s in range(n)]
    return Grid(nxt, rew, term, index[goal], optimal)


def random_walk_data(grid: Grid, n_steps: int, rng: np.random.Generator, max_len: int = 50) -> TransitionDataset:
    """Uniformly random actions from random start cells, 50 walkers stepped together (vectorised)."""
    n_states = len(grid.next_state)
    walkers = 50
    s = rng.integers(0, n_states, walkers)
    t = np.zeros(walkers, np.int64)
    cols: list[tuple[np.ndarray, ...]] = []
    for _ in range(n_steps // walkers):
        s = np.where(s == grid.goal, (grid.goal + 1) % n_states, s)  # never start on the goal
        a = rng.integers(0, 4, walkers)
        s2, term = grid.next_state[s, a], grid.terminal[s, a]
        t += 1
        trunc = (t >= max_len) & ~term
        cols.append((s.copy(), a, grid.reward[s, a], s2, term, trunc))
        reset = term | trunc
        s = np.where(reset, rng.integers(0, n_states, walkers), s2)
        t[reset] = 0
    obs, act, rew, nobs, term, trunc = (np.concatenate(c) for c in zip(*cols, strict=True))
    eye = np.eye(n_states, dtype=np.float32)
    return TransitionDataset(
        observations=eye[obs],
        actions=act,
        rewards=rew,
        next_observations=eye[nobs],
        terminations=term,
        truncations=trunc,
    )


def wrong_states(learner: Any, grid: Grid) -> list[int]:
    n = len(grid.next_state)
    states = [s for s in range(n) if s != grid.goal]
    actions = learner.act(np.eye(n, dtype=np.float32)[states])
    return [s for s, a in zip(states, actions, strict=True) if int(a) not in grid.optimal[s]]


GRID_WALLS = {(2, 0), (2, 1), (2, 2)}  # the goal (4, 0) is behind a wall: optimal paths go round it on the right


@pytest.mark.parametrize(
    ("name", "config"),
    [
        ("awac", AWACConfig(**SMALL)),  # type: ignore[arg-type]
        ("awac", AWACConfig(**SMALL, tabular_inputs=True)),  # type: ignore[arg-type]
        ("iql", IQLConfig(**SMALL, value_lr=1e-3)),  # type: ignore[arg-type]
    ],
    ids=["awac", "awac-tabular", "iql"],
)
def test_discrete_offline_learner_finds_the_optimal_action_in_every_state(name: str, config: Any) -> None:
    grid = make_grid(5, 5, GRID_WALLS, goal=(4, 0), gamma=config.gamma)
    rng = np.random.default_rng(0)
    data = random_walk_data(grid, 5000, rng)
    n = len(grid.next_state)
    learner = make_learner(name, gym.spaces.Box(0, 1, (n,), np.float32), gym.spaces.Discrete(4), config, seed=0)
    learner.fit(data, 1500, rng)
    assert wrong_states(learner, grid) == []


def test_discrete_awac_defaults_solve_a_chain() -> None:
    """The unmodified AWACConfig (2×256, lr 3e-4, τ = 0.005, LayerNorm critics, advantages over their batch std at
    λ = 1, a Polyak actor) on a 7-cell chain, goal at the right end."""
    grid = make_grid(1, 7, set(), goal=(0, 6), gamma=0.99)
    rng = np.random.default_rng(1)
    data = random_walk_data(grid, 3000, rng, max_len=30)
    learner = make_learner("awac", gym.spaces.Box(0, 1, (7,), np.float32), gym.spaces.Discrete(4), seed=1)
    learner.fit(data, 1200, rng)
    assert wrong_states(learner, grid) == []


# ------------------------------------------------------------------------------------------ 1-D point mass

GOAL = 0.3


def point_mass_data(n: int, rng: np.random.Generator) -> TransitionDataset:
    """x' = clip(x + 0.25·a, −1, 1), r = −|x' − 0.3|; uniformly random states and actions."""
    x = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    x2 = np.clip(x + 0.25 * a, -1, 1)
    return TransitionDataset(
        observations=x,
        actions=a,
        rewards=-np.abs(x2[:, 0] - GOAL),
        next_observations=x2,
        terminations=np.zeros(n, bool),
        truncations=np.zeros(n, bool),
    )


def assert_moves_towards_goal(actions: np.ndarray, xs: np.ndarray) -> None:
    left, right = xs < GOAL - 0.2, xs > GOAL + 0.2
    assert (actions[left] > 0.3).all(), actions[left]
    assert (actions[right] < -0.3).all(), actions[right]


@pytest.mark.parametrize(
    ("name", "config"),
    [
        ("awac", AWACConfig(**SMALL, gamma=0.9)),  # type: ignore[arg-type]
        ("iql", IQLConfig(**SMALL, value_lr=1e-3, gamma=0.9)),  # type: ignore[arg-type]
    ],
)
def test_continuous_offline_learner_moves_towards_the_goal(name: str, config: Any) -> None:
    rng = np.random.default_rng(0)
    box = gym.spaces.Box(-1, 1, (1,), np.float32)
    learner = make_learner(name, box, box, config, seed=0)
    learner.fit(point_mass_data(5000, rng), 1000, rng)
    xs = np.linspace(-1, 1, 21, dtype=np.float32)
    assert_moves_towards_goal(learner.act(xs[:, None])[:, 0], xs)


# ------------------------------------------------------------------------------------------ online SAC


class PointMass(gym.Env[np.ndarray, np.ndarray]):
    """The point mass above as an environment: random start in [-1, 1], 20-step episodes (time limit)."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (1,), np.float32)
        self.x, self.t = 0.0, 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-1, 1)), 0
        return np.array([self.x], np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.x = float(np.clip(self.x + 0.25 * float(np.asarray(action)[0]), -1, 1))
        self.t += 1
        return np.array([self.x], np.float32), -abs(self.x - GOAL), False, self.t >= 20, {}


def greedy_returns(env: gym.Env[Any, Any], learner: Any, episodes: int, seed: int) -> list[float]:
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            action = learner.act(np.asarray(obs, np.float32)[None])[0]
            obs, reward, terminated, truncated, _ = env.step(action if action.ndim else int(action))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


SAC_SMALL = SACConfig(
    hidden_sizes=(64, 64), actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, tau=0.01, batch_size=128, learning_starts=500
)


def test_discrete_sac_balances_cartpole() -> None:
    """4000 steps (≈7 s): greedy return ≥ 100 on 5 episodes (a random policy scores ≈ 22, the cap is 500)."""
    env = gym.make("CartPole-v1")
    learner, data = train_online(env, 4000, np.random.default_rng(0), SAC_SMALL, seed=0)
    assert len(data) == 4000
    assert np.mean(greedy_returns(env, learner, 5, seed=100)) >= 100.0


def test_continuous_sac_steers_the_point_mass() -> None:
    """1500 steps: the greedy policy heads for the goal; episodes late in training beat the random warm-up ones."""
    cfg = dataclasses.replace(SAC_SMALL, learning_starts=200, gamma=0.9)
    learner, data = train_online(PointMass(), 1500, np.random.default_rng(0), cfg, seed=0)
    xs = np.linspace(-1, 1, 21, dtype=np.float32)
    assert_moves_towards_goal(learner.act(xs[:, None])[:, 0], xs)
    returns = [float(ep.rewards.sum()) for ep in data.episodes()]
    assert np.mean(returns[-10:]) > np.mean(returns[:10]) + 3.0
    assert np.mean(greedy_returns(PointMass(), learner, 5, seed=7)) > -4.0
