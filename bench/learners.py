"""Updates per second of the offline learners (and SAC) on the issue's reference shapes.

Shapes: batch 256, 2×256 ReLU networks, 25-dim observations, 100k transitions, 2 torch threads; discrete runs use
5 actions (highway's meta-actions), continuous runs 2-dim actions. Sampling is included in every timed update
(``fit`` draws each batch from the 100k-row table), exactly like d3rlpy's figures in the issue.

Reference (d3rlpy 2.8.1, same shapes, sampling included): AWAC (continuous) 74 updates/s, DQN 175/s,
DiscreteCQL 129/s. Goals: continuous AWAC ≥ 1.5 × 74 = 111/s; discrete AWAC ≥ 175/s.

Run:  .venv/bin/python bench/learners.py [--updates 300] [--repeats 5]
The last line is ``awac_discrete_ups=… awac_continuous_ups=… second_discrete_ups=… second_continuous_ups=…``.

Options: ``--obs-dim 17 --act-dim 6`` for MuJoCo shapes (HalfCheetah/Walker2d), ``--only awac_continuous`` for
one run, and ``--set FIELD=VALUE`` (repeatable) for a field of the offline learners' configs (AWACConfig and
IQLConfig, e.g. ``--set critic_layer_norm=true --set actor_polyak=0.005``).
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np
import torch

from shiftrl.config import apply_overrides
from shiftrl.data import TransitionDataset
from shiftrl.learners import CONFIGS, SACLearner, TensorData, make_learner

N_TRANSITIONS = 100_000
OBS_DIM = 25
N_ACTIONS = 5
ACT_DIM = 2
D3RLPY = {"awac_continuous": 74.0, "dqn": 175.0, "discrete_cql": 129.0}


def make_dataset(discrete: bool, rng: np.random.Generator, obs_dim: int, act_dim: int) -> TransitionDataset:
    obs = rng.standard_normal((N_TRANSITIONS, obs_dim)).astype(np.float32)
    nobs = rng.standard_normal((N_TRANSITIONS, obs_dim)).astype(np.float32)
    if discrete:
        actions: np.ndarray = rng.integers(0, N_ACTIONS, N_TRANSITIONS)
    else:
        actions = rng.uniform(-1, 1, (N_TRANSITIONS, act_dim)).astype(np.float32)
    return TransitionDataset(
        observations=obs,
        actions=actions,
        rewards=rng.standard_normal(N_TRANSITIONS).astype(np.float32),
        next_observations=nobs,
        terminations=rng.random(N_TRANSITIONS) < 0.01,
        truncations=np.zeros(N_TRANSITIONS, dtype=bool),
    )


def updates_per_second(
    name: str,
    discrete: bool,
    updates: int,
    repeats: int,
    obs_dim: int = OBS_DIM,
    act_dim: int = ACT_DIM,
    overrides: tuple[str, ...] = (),
) -> float:
    rng = np.random.default_rng(0)
    obs_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    act_space = gym.spaces.Discrete(N_ACTIONS) if discrete else gym.spaces.Box(-1, 1, (act_dim,), np.float32)
    data = TensorData.from_dataset(make_dataset(discrete, rng, obs_dim, act_dim))
    if name == "sac":
        learner = SACLearner(obs_space, act_space)
    else:
        learner = make_learner(name, obs_space, act_space, apply_overrides(CONFIGS[name](), list(overrides)))
    learner.fit(data, 50, rng)  # warm-up: allocator, Adam state
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        learner.fit(data, updates, rng)
        best = max(best, updates / (time.perf_counter() - start))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--updates", type=int, default=300, help="timed updates per repeat")
    parser.add_argument("--repeats", type=int, default=5, help="repeats; the best (least disturbed) one is kept")
    parser.add_argument("--obs-dim", type=int, default=OBS_DIM, help="observation dimension (MuJoCo: 17)")
    parser.add_argument("--act-dim", type=int, default=ACT_DIM, help="continuous action dimension (MuJoCo: 6)")
    parser.add_argument("--only", action="append", default=[], help="run only these keys (repeatable)")
    parser.add_argument("--set", action="append", default=[], help="FIELD=VALUE of the AWAC/IQL config")
    args = parser.parse_args()
    torch.set_num_threads(2)

    runs = {
        "awac_discrete": ("awac", True),
        "awac_continuous": ("awac", False),
        "second_discrete": ("iql", True),
        "second_continuous": ("iql", False),
        "sac_discrete": ("sac", True),
        "sac_continuous": ("sac", False),
    }
    refs = {
        "awac_discrete": ("d3rlpy DQN", D3RLPY["dqn"], 1.0),
        "awac_continuous": ("d3rlpy AWAC", D3RLPY["awac_continuous"], 1.5),
        "second_discrete": ("d3rlpy DiscreteCQL", D3RLPY["discrete_cql"], 1.0),
    }
    unknown = sorted(set(args.only) - set(runs))
    if unknown:
        parser.error(f"--only: unknown key(s) {', '.join(unknown)} (valid: {', '.join(runs)})")
    if args.only:
        runs = {k: v for k, v in runs.items() if k in args.only}
    overrides = tuple(args.set)
    ups: dict[str, float] = {}
    load_before = os.getloadavg()[0]
    print(
        f"updates/s, batch 256, 2x256 nets, {args.obs_dim}-dim obs, {args.act_dim}-dim continuous actions, "
        f"{N_TRANSITIONS} transitions, 2 threads; options: {', '.join(overrides) or 'defaults'}"
    )
    print(f"1-min load average before: {load_before:.2f} on {os.cpu_count()} cores")
    for key, (name, discrete) in runs.items():
        ups[key] = updates_per_second(
            name, discrete, args.updates, args.repeats, args.obs_dim, args.act_dim, () if name == "sac" else overrides
        )
        line = f"  {key:<18} ({name:>4}) {ups[key]:8.1f} updates/s"
        if key in refs:
            ref_name, ref, goal = refs[key]
            status = "ok" if ups[key] >= goal * ref else "BELOW GOAL"
            line += f"   {ups[key] / ref:5.2f}x {ref_name} ({ref:.0f}/s; goal {goal:.1f}x: {status})"
        print(line, flush=True)
    load_after = os.getloadavg()[0]
    print(f"1-min load average after: {load_after:.2f}")
    if max(load_before, load_after) > 1.5:
        # Two OpenMP threads stall whenever another process holds a core; the figures then understate the code.
        print("warning: the machine was busy; 2-thread figures are unreliable under contention (rerun when idle)")
    keys = ("awac_discrete", "awac_continuous", "second_discrete", "second_continuous")
    print(" ".join(f"{k}_ups={ups[k]:.1f}" for k in keys if k in ups))


if __name__ == "__main__":
    main()
