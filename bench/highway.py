"""Bench: highway env steps/s with random actions, stock vs fast simulation, one process vs ``n`` workers.

    .venv/bin/python bench/highway.py [--steps 3000] [--n-envs 2] [--rounds 3] [--env-id shiftrl/Highway-cityway-v0]

In one process the bench compares, in interleaved rounds (so that load from other processes hits all alike),
highway-env's stock traffic simulation (``fast_simulation: False``: the code path of every record before
``3bcb1fd``) with shiftrl's exact fast one (:class:`shiftrl.envs.highway.FastRoad` & co., the default; bit-identical
output), both with the FastKinematicObservation, and the fully stock env (stock simulation, pandas Kinematics
observation) for reference. Ratios are taken within each round (CPU time per step) and the median is reported.

The parallel figure is :class:`shiftrl.envs.pool.EnvPool` (what ``HighwayConfig.n_envs > 1`` uses): each worker
collects its share of the steps independently through :func:`shiftrl.data.collect`. For comparison the bench also
measures Gymnasium's ``AsyncVectorEnv`` (lock-step: every vector step waits for the slowest sub-env). Wall-clock
figures are noisy on a shared machine, so the bench also reads the workers' CPU times. The last line is
``steps_per_s_1proc=<float> steps_per_s_parallel=<float> speedup=<float> steps_per_s_1proc_stock_sim=<float>
steps_per_s_1proc_fast_sim=<float> sim_speedup=<float>``: the first three with the default config (fast
simulation and observation, wall clock), ``sim_speedup`` the median per-round CPU-time ratio stock / fast simulation.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import gymnasium as gym
import numpy as np

import shiftrl.envs  # noqa: F401  (registers the ids)
from shiftrl.data import RandomPolicy, collect
from shiftrl.envs.pool import EnvPool
from shiftrl.envs.vector import make_vector_env


def steps_per_s_single(env_id: str, n_steps: int, seed: int, config: dict[str, Any]) -> tuple[float, float]:
    """Plain single-env loop in this process, resetting at episode ends (what collect() does without a VectorEnv).

    Returns (steps/s, CPU ms per step).
    """
    env = gym.make(env_id, config=config)
    rng = np.random.default_rng(seed)
    n_actions = int(env.action_space.n)
    env.reset(seed=seed)
    for _ in range(20):  # warm-up: lazy imports, first-call caches
        env.step(int(rng.integers(n_actions)))
    env.reset(seed=seed)
    cpu0 = time.process_time()
    start = time.perf_counter()
    for _ in range(n_steps):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(n_actions)))
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    cpu_ms = (time.process_time() - cpu0) / n_steps * 1e3
    env.close()
    return n_steps / elapsed, cpu_ms


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a live process (Linux /proc), to separate contention from overhead."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def steps_per_s_vector(
    env_id: str, n_envs: int, n_steps: int, seed: int, config: dict[str, Any]
) -> tuple[float, float, float]:
    """``n_envs`` AsyncVectorEnv workers (SAME_STEP autoreset); counts every sub-environment step.

    Returns (steps/s, worker CPU ms per sub-env step, parent CPU ms per vector step).
    """
    venv = make_vector_env(env_id, n_envs, seed, {"config": config}, asynchronous=True)
    rng = np.random.default_rng(seed)
    n_actions = int(venv.single_action_space.n)
    venv.reset(seed=seed)
    for _ in range(20):
        venv.step(rng.integers(n_actions, size=n_envs))
    n_iters = max(1, n_steps // n_envs)
    pids = [p.pid for p in getattr(venv, "processes", [])]
    cpu0 = [_cpu_seconds(pid) for pid in pids]
    parent0 = time.process_time()
    start = time.perf_counter()
    for _ in range(n_iters):
        venv.step(rng.integers(n_actions, size=n_envs))
    elapsed = time.perf_counter() - start
    parent_ms = (time.process_time() - parent0) / n_iters * 1e3
    worker_ms = max((_cpu_seconds(p) - c for p, c in zip(pids, cpu0, strict=True)), default=float("nan"))
    venv.close()
    return n_iters * n_envs / elapsed, worker_ms / n_iters * 1e3, parent_ms


def steps_per_s_pool(
    env_id: str, n_workers: int, n_steps: int, seed: int, config: dict[str, Any]
) -> tuple[float, float]:
    """``n_workers`` EnvPool workers collecting ``n_steps`` in total with a random policy.

    Returns (steps/s, busiest worker's CPU ms per step of its share).
    """
    with EnvPool(env_id, n_workers, seed, {"config": config}) as pool:
        policy = RandomPolicy(pool.single_action_space, np.random.default_rng(seed))
        rng = np.random.default_rng(seed + 1)
        collect(pool, policy, 20 * n_workers, rng)  # warm-up: worker imports, first-call caches
        cpu0 = [_cpu_seconds(pid) for pid in pool.pids]
        start = time.perf_counter()
        data = collect(pool, policy, n_steps, rng)
        elapsed = time.perf_counter() - start
        worker_s = max(_cpu_seconds(p) - c for p, c in zip(pool.pids, cpu0, strict=True))
    return len(data) / elapsed, worker_s / (n_steps / n_workers) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="environment steps per measurement")
    parser.add_argument("--n-envs", type=int, default=2, help="worker processes")
    parser.add_argument("--env-id", default="shiftrl/Highway-cityway-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rounds", type=int, default=3, help="interleaved stock/fast rounds in one process")
    args = parser.parse_args()
    print(f"cpus={os.cpu_count()} env={args.env_id} steps={args.steps} n_envs={args.n_envs}")

    configs = {
        "stock": {"fast_simulation": False, "fast_observation": False},  # highway-env all the way (pandas)
        "stock_sim": {"fast_simulation": False, "fast_observation": True},  # the default before 3bcb1fd
        "fast_sim": {"fast_simulation": True, "fast_observation": True},  # the default now
    }
    rates: dict[str, list[float]] = {name: [] for name in configs}
    cpu: dict[str, list[float]] = {name: [] for name in configs}
    for _ in range(args.rounds):
        for name, config in configs.items():
            rate, ms = steps_per_s_single(args.env_id, args.steps, args.seed, config)
            rates[name].append(rate)
            cpu[name].append(ms)
    sim_ratio = statistics.median(s / f for s, f in zip(cpu["stock_sim"], cpu["fast_sim"], strict=True))
    total_ratio = statistics.median(s / f for s, f in zip(cpu["stock"], cpu["fast_sim"], strict=True))
    stock_sim, one = max(rates["stock_sim"]), max(rates["fast_sim"])
    labels = {
        "stock": "stock simulation + pandas observation",
        "stock_sim": "stock simulation + FastKinematicObs",
        "fast_sim": "fast simulation + FastKinematicObs",
    }
    for name, label in labels.items():
        print(
            f"1 process, {label:38s} {max(rates[name]):8.1f} steps/s  "
            f"(best of {args.rounds}; CPU ms/step {' '.join(f'{m:.2f}' for m in cpu[name])})"
        )
    print(
        f"fast vs stock simulation: {sim_ratio:.2f}x less CPU per step (median of {args.rounds} rounds); "
        f"vs the fully stock env {total_ratio:.2f}x"
    )
    vec, worker_ms, parent_ms = steps_per_s_vector(
        args.env_id, args.n_envs, args.steps, args.seed, {"fast_observation": True}
    )
    print(
        f"{args.n_envs} AsyncVectorEnv workers (lock-step):     {vec:8.1f} steps/s  ({vec / one:.2f}x; busiest "
        f"worker {worker_ms:.2f} ms CPU per sub-env step, parent {parent_ms:.2f} ms per vector step)"
    )
    par, pool_ms = steps_per_s_pool(args.env_id, args.n_envs, args.steps, args.seed, {"fast_observation": True})
    print(
        f"{args.n_envs} EnvPool workers (independent):       {par:8.1f} steps/s  ({par / one:.2f}x; busiest "
        f"worker {pool_ms:.2f} ms CPU per step; load average now {os.getloadavg()[0]:.2f})"
    )
    print(f"{args.n_envs} EnvPool workers vs 1 process of the stock simulation: {par / stock_sim:.2f}x")
    print(
        f"steps_per_s_1proc={one:.1f} steps_per_s_parallel={par:.1f} speedup={par / one:.3f} "
        f"steps_per_s_1proc_stock_sim={stock_sim:.1f} steps_per_s_1proc_fast_sim={one:.1f} sim_speedup={sim_ratio:.3f}"
    )


if __name__ == "__main__":
    main()
