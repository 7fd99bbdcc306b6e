"""AWAC updates per second on the gridworld's shapes: the dense path against the tabular path, in one run.

Shapes: the gridworld presets' learner (``GRID_AWAC``: 2×64 networks, batch 256, twin critics, λ = 1), one-hot
observations of a layout's cells (paper: 10×10 = 100; maze: 12×12 = 144), 110k transitions (the paper preset's
source + target data at the last iteration), states drawn uniformly, 1 torch thread (the runner's setting: one run
per core). Both paths include sampling, exactly as ``fit`` runs them. Also times ``torch.optim.Adam.step`` against
:class:`shiftrl._optim.LeanAdam` on the same learner's parameters (the two give bit-identical weights).

Reference: the dense path (``tabular_inputs=False``), measured in the same run. Goal: tabular ≥ 1.15× dense.

Run:  .venv/bin/python bench/tabular.py [--updates 1000] [--repeats 3]
The last line is ``tabular_speedup_100=… tabular_speedup_144=… lean_adam_speedup=…``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import gymnasium as gym
import numpy as np
import torch

from shiftrl._optim import LeanAdam
from shiftrl.data import TransitionDataset
from shiftrl.experiments.gridworld import GRID_AWAC
from shiftrl.learners import AWACLearner, TensorData

N_TRANSITIONS = 110_000
GOAL = 1.15


def one_hot_data(n_cells: int, rng: np.random.Generator) -> TransitionDataset:
    eye = np.eye(n_cells, dtype=np.float32)
    return TransitionDataset(
        observations=eye[rng.integers(0, n_cells, N_TRANSITIONS)],
        actions=rng.integers(0, 4, N_TRANSITIONS),
        rewards=np.full(N_TRANSITIONS, -0.1, np.float32),
        next_observations=eye[rng.integers(0, n_cells, N_TRANSITIONS)],
        terminations=rng.random(N_TRANSITIONS) < 0.01,
        truncations=np.zeros(N_TRANSITIONS, dtype=bool),
    )


def learner(n_cells: int, tabular: bool) -> AWACLearner:
    cfg = dataclasses.replace(GRID_AWAC, tabular_inputs=tabular)
    return AWACLearner(gym.spaces.Box(0, 1, (n_cells,), np.float32), gym.spaces.Discrete(4), cfg, seed=0)


def updates_per_second(n_cells: int, tabular: bool, updates: int, repeats: int) -> float:
    rng = np.random.default_rng(0)
    data = TensorData.from_dataset(one_hot_data(n_cells, rng), one_hot_index=tabular)
    agent = learner(n_cells, tabular)
    agent.fit(data, 50, rng)  # warm-up: allocator, Adam state
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        agent.fit(data, updates, rng)
        best = max(best, updates / (time.perf_counter() - start))
    return best


def steps_per_second(lean: bool, steps: int, repeats: int) -> float:
    agent = learner(100, False)
    params = [p for g in agent._optimizer.param_groups for p in g["params"]]
    for p in params:
        p.grad = torch.zeros_like(p)
    plain = agent._optimizer
    wrapper = LeanAdam(plain)
    step = wrapper.step if lean else plain.step
    step()  # creates the optimiser state
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            step()
        best = max(best, steps / (time.perf_counter() - start))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--updates", type=int, default=1000, help="timed updates per repeat")
    parser.add_argument("--repeats", type=int, default=3, help="repeats; the best (least disturbed) one is kept")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"AWAC updates/s, GRID_AWAC, {N_TRANSITIONS} one-hot transitions, 1 thread")
    print(f"1-min load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    ratios: dict[int, float] = {}
    for n_cells in (100, 144):
        dense = updates_per_second(n_cells, False, args.updates, args.repeats)
        tab = updates_per_second(n_cells, True, args.updates, args.repeats)
        ratios[n_cells] = tab / dense
        status = "ok" if ratios[n_cells] >= GOAL else "BELOW GOAL"
        print(
            f"  {n_cells} cells: dense {dense:7.1f}/s, tabular {tab:7.1f}/s, "
            f"{ratios[n_cells]:.2f}x (goal {GOAL:.2f}x: {status})",
            flush=True,
        )
    plain = steps_per_second(False, 20 * args.updates // 10, args.repeats)
    lean = steps_per_second(True, 20 * args.updates // 10, args.repeats)
    print(f"  Adam steps/s on its 12 tensors: Adam.step {plain:8.1f}, LeanAdam {lean:8.1f}, {lean / plain:.2f}x")
    print(f"1-min load average after: {os.getloadavg()[0]:.2f}")
    print(
        f"tabular_speedup_100={ratios[100]:.2f} tabular_speedup_144={ratios[144]:.2f} lean_adam_speedup={lean / plain:.2f}"
    )


if __name__ == "__main__":
    main()
