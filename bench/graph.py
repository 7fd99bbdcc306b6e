"""Speed of the transition graph and the graph behaviour policy (issue 4).

Figures:
* full-sweep edge updates per second of ``TransitionGraph.solve`` on a random graph of 50k vertices, 5 actions,
  ~150k edges, and the ratio against a plain Python dict implementation of the same sweep, in the same run;
* seconds to build a graph from 100k transitions (``from_datasets``: K-bins fit, keys, ``add_many``; no solve);
* milliseconds per behaviour-policy step (act + add + visited/sampled update, episode sweep every 100 steps), and
  the same with ``GraphConfig.policy_support_when = "coverage"`` (the greedy pair's coverage and the learned policy's
  support looked up every step).

Run: ``.venv/bin/python bench/graph.py`` — the last line is ``key=value`` figures.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from shiftrl.behaviour import GraphBehaviourPolicy
from shiftrl.data import TransitionDataset
from shiftrl.graph import GraphConfig, KBinsEmbedding, TransitionGraph

N_VERTICES, N_ACTIONS, N_TRANSITIONS = 50_000, 5, 150_000


def random_graph(rng: np.random.Generator, config: GraphConfig) -> TransitionGraph:
    g = TransitionGraph(config)
    g.add_many(
        rng.integers(0, N_VERTICES, N_TRANSITIONS),
        rng.integers(0, N_ACTIONS, N_TRANSITIONS),
        rng.normal(size=N_TRANSITIONS),
        rng.integers(0, N_VERTICES, N_TRANSITIONS),
        rng.random(N_TRANSITIONS) < 0.05,
    )
    return g


def dict_reference(
    g: TransitionGraph, gamma: float, alpha: float, sweeps: int
) -> tuple[dict[tuple[int, int], float], float]:
    """The same synchronous sweeps with dicts of lists and Python loops; returns (Q, seconds)."""
    t = g.edge_table()
    arrivals: dict[int, int] = {}
    for s2, n in zip(t["next_keys"].tolist(), t["counts"].tolist(), strict=True):
        arrivals[s2] = arrivals.get(s2, 0) + n
    total = sum(arrivals.values())
    pair_total: dict[tuple[int, int], int] = {}
    for s, a, n in zip(t["keys"].tolist(), t["actions"].tolist(), t["counts"].tolist(), strict=True):
        pair_total[(s, a)] = pair_total.get((s, a), 0) + n
    outcomes: dict[tuple[int, int], list[tuple[int, bool, float, float]]] = {}
    rows = zip(
        *(t[k].tolist() for k in ("keys", "actions", "next_keys", "terminals", "counts", "reward_sums")), strict=True
    )
    for s, a, s2, term, n, rsum in rows:
        r_hat = rsum / n + alpha * total**0.5 / (1 + arrivals[s2])
        outcomes.setdefault((s, a), []).append((s2, term, n / pair_total[(s, a)], r_hat))
    q = {sa: 0.0 for sa in outcomes}
    start = time.perf_counter()
    for _ in range(sweeps):
        v: dict[int, float] = {}
        for (s, _), value in q.items():
            if value > v.get(s, -np.inf):
                v[s] = value
        new_q = {}
        for sa, outs in outcomes.items():
            acc = 0.0
            for s2, term, p, r_hat in outs:
                acc += p * (r_hat if term else r_hat + gamma * v.get(s2, 0.0))
            new_q[sa] = acc
        q = new_q
    return q, time.perf_counter() - start


def bench_solve(rng: np.random.Generator) -> tuple[float, float]:
    config = GraphConfig(gamma=0.99, alpha=0.01)
    g = random_graph(rng, config)
    print(f"random graph: {g.n_vertices} vertices, {g.n_pairs} pairs, {g.n_edges} edges")
    # Correctness check and the reference's speed: 3 sweeps from Q = 0 on both.
    ref_q, ref_s = dict_reference(g, config.gamma, config.alpha, 3)
    g.solve(tol=0.0, max_sweeps=3)
    got = {(int(k), a): q for k in g.vertex_keys for a, q in g.q_values(int(k)).items()}
    err = max(abs(got[sa] - value) for sa, value in ref_q.items())
    assert err < 1e-9, f"solve disagrees with the dict reference by {err}"
    ref_rate = 3 * g.n_edges / ref_s
    sweeps = 200
    g.solve(tol=0.0, max_sweeps=2)  # warm caches (snapshot, scipy import)
    start = time.perf_counter()
    used = g.solve(tol=0.0, max_sweeps=sweeps)
    elapsed = time.perf_counter() - start
    rate = used * g.n_edges / elapsed
    print(
        f"solve: {used} sweeps in {elapsed:.3f} s = {rate / 1e6:.1f} M edge-updates/s (max |dQ| {g.last_residual:.2e})"
    )
    print(f"dict reference: 3 sweeps in {ref_s:.3f} s = {ref_rate / 1e6:.2f} M edge-updates/s; max |diff| {err:.1e}")
    return rate, rate / ref_rate


def synthetic_dataset(rng: np.random.Generator, n: int, obs_dim: int = 6) -> TransitionDataset:
    obs = rng.normal(size=(n, obs_dim)).astype(np.float32)
    nxt = (obs + 0.3 * rng.normal(size=obs.shape)).astype(np.float32)
    return TransitionDataset(
        observations=obs,
        actions=rng.integers(0, N_ACTIONS, n),
        rewards=rng.normal(size=n).astype(np.float32),
        next_observations=nxt,
        terminations=rng.random(n) < 0.01,
        truncations=np.zeros(n, dtype=bool),
    )


def bench_build_and_step(rng: np.random.Generator) -> tuple[float, float, float]:
    data = synthetic_dataset(rng, 100_000)
    config = GraphConfig(n_bins=6)
    TransitionGraph.from_datasets(data.subset(np.arange(2000)), None, None, config=config, solve=False)  # warm-up
    start = time.perf_counter()
    g, info = TransitionGraph.from_datasets(data, None, None, embedding=KBinsEmbedding(6), config=config, solve=False)
    build_s = time.perf_counter() - start
    print(f"build from {len(data)} transitions: {build_s:.3f} s ({info.n_vertices} vertices, {info.n_edges} edges)")
    start = time.perf_counter()
    sweeps = g.solve()
    print(f"  its solve to tol {config.solve_tol}: {sweeps} sweeps, {time.perf_counter() - start:.3f} s")

    n_steps = 3000
    observations = data.observations[rng.integers(0, len(data), n_steps + 1)]
    policy = GraphBehaviourPolicy(g, None, RandomFallback(1), np.random.default_rng(2))
    step_ms = steps_ms(policy, observations)
    print(f"behaviour step: {step_ms:.3f} ms (hit rate {policy.hit_rate:.2f}, batch {config.sampled_batch_size})")
    covered = replace(config, policy_support=1.0, policy_support_when="coverage")
    g, _ = TransitionGraph.from_datasets(data, None, None, embedding=KBinsEmbedding(6), config=covered)
    policy = GraphBehaviourPolicy(g, None, RandomFallback(1), np.random.default_rng(2))
    coverage_ms = steps_ms(policy, observations)
    print(
        f"  with policy_support_when='coverage': {coverage_ms:.3f} ms (hit rate {policy.hit_rate:.2f}, mean coverage "
        f"{policy.mean_coverage:.2f}, vetoed {policy.n_vetoed_steps} of {policy.n_steps})"
    )
    return build_s, step_ms, coverage_ms


class RandomFallback:
    """A learned-policy stand-in: uniform random actions, and random π(·|s) rows for ``policy_support``."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        return self.rng.integers(0, N_ACTIONS, len(observations))

    def action_probabilities(self, observations: np.ndarray) -> np.ndarray:
        return self.rng.dirichlet(np.ones(N_ACTIONS), len(observations))


def steps_ms(policy: GraphBehaviourPolicy, observations: np.ndarray) -> float:
    """Milliseconds per step of one sub-environment walking ``observations`` (an episode ends every 100 steps)."""
    start = time.perf_counter()
    for t in range(len(observations) - 1):
        o, o2 = observations[t : t + 1], observations[t + 1 : t + 2]
        a = policy(o)
        end = np.array([t % 100 == 99])
        policy.observe(o, a, np.array([0.1]), o2, np.array([False]), end)
    return (time.perf_counter() - start) / (len(observations) - 1) * 1e3


def main() -> None:
    rng = np.random.default_rng(0)
    rate, ratio = bench_solve(rng)
    build_s, step_ms, coverage_ms = bench_build_and_step(rng)
    print(
        f"edge_updates_per_s={rate:.4g} ratio_vs_dict={ratio:.1f} build_s_100k={build_s:.3f} step_ms={step_ms:.3f} "
        f"step_ms_coverage={coverage_ms:.3f}"
    )


if __name__ == "__main__":
    main()
