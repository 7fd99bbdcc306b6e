"""AWAC and IQL updates per second beside d3rlpy 2.8.1's, at MuJoCo sizes, measured side by side in one process.

Sizes: 17-dim observations, 6-dim actions in [-1, 1] (HalfCheetah's), 100k random transitions from a seeded numpy
generator, batch 256, 2×256 ReLU networks for the actor, both critics and (IQL) the value network, twin critics,
Adam at 3e-4 everywhere, γ = 0.99, τ = 0.005; AWAC λ = 1 (d3rlpy's default; it changes no work), IQL expectile 0.7,
β = 3, weights capped at 100. One torch thread for both libraries.

What is timed: blocks of ``--updates`` updates, each with its metrics and with drawing its batch from the 100k rows
by one vectorised index draw — ours through ``fit`` (``TensorData.sample``), d3rlpy's through ``algo.update`` on a
``TransitionMiniBatch`` gathered from the same arrays by numpy fancy indexing. The blocks are interleaved (AWAC
ours, AWAC d3rlpy, IQL ours, IQL d3rlpy; who goes first alternates every round) so that other load on the machine
falls on both alike; the figures are the medians over ``--rounds`` rounds, the ratio the median of the rounds'
paired ratios. Per second of the process's CPU time as well (``cpu_ratio``): on a loaded machine the wall clock
counts the time other processes hold the core, CPU time does not (shared caches and memory still slow both).
d3rlpy's own ``fit`` samples differently — ``ReplayBuffer.sample_transition_batch`` builds the batch from 256 Python
``Transition`` objects — and that cost (timed once, printed, with the rate it would give) is *not* in its figure:
the comparison gives d3rlpy the cheaper sampling.

The work is not the same. FLOPs are counted with ``torch.utils.flop_counter`` over one update (matrix products
only: elementwise ops and the Adam steps are a few percent and not counted). Per update, in network passes over
the batch of 256 (F forward, F+B forward with backward; a 2×256 net on 17–23 inputs is ≈ 37 MFLOP forward):

- AWAC, ours:  critics(s, a) F+B; actor(s') F; target critics(s', a') F; actor(s) F+B; critics(s, ã) F — the
  advantage's Q(s, a) and the policy's mean at s reuse the critic's and the actor's passes. One backward, one Adam
  step over all parameters.
- AWAC, d3rlpy: the same, plus critics(s, a) F again and actor(s) F again (its actor step runs after its critic
  step, so it evaluates Q(s, a) with the updated critic and recomputes π(·|s) inside the weight computation); two
  backward passes, two Adam steps. Its policy's log-std is a parameter, not a head (6 outputs, ours 12).
- IQL, ours: critics(s, a) F+B; target critics(s, a) F; value(s') F; value(s) F+B; actor(s) F+B.
- IQL, d3rlpy: the same, plus target critics(s, a) F and value(s) F again (the actor's weights recompute both);
  two backward passes, two Adam steps.

Ours also evaluates both critics as one batched ensemble (``baddbmm``), d3rlpy as a loop over two modules.

Goal: ≥ 2× d3rlpy for both. The measured figures, with their dates, commits and load, and a profile of what bounds
them, are in docs/results.md ("make bench").

Run:  make bench-d3rlpy   (or .venv-d3rlpy/bin/python bench/learners_d3rlpy.py [--updates 50] [--rounds 15])
d3rlpy pins gymnasium==1.0.0, so it lives in its own venv (``.venv-d3rlpy``, made by that target); ``make bench``
skips this script. Machine of the first figures: 2-core AMD EPYC (Zen 3, AVX2) VM, torch 2.13.0+cpu, one thread.
The last line is ``awac_ours_ups=… awac_d3rlpy_ups=… awac_ratio=… awac_cpu_ratio=… iql_ours_ups=… iql_d3rlpy_ups=…
iql_ratio=… iql_cpu_ratio=… awac_ours_gflop=… awac_d3rlpy_gflop=… iql_ours_gflop=… iql_d3rlpy_gflop=…``.
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from shiftrl.data import TransitionDataset
from shiftrl.learners import AWACConfig, AWACLearner, IQLConfig, IQLLearner, TensorData

try:
    import d3rlpy
    import structlog
    from d3rlpy.dataset import TransitionMiniBatch
    from d3rlpy.models.encoders import VectorEncoderFactory
except ImportError as exc:  # the project's own venv has no d3rlpy
    raise SystemExit(f"{exc}: run `make bench-d3rlpy` (d3rlpy lives in its own venv, .venv-d3rlpy)") from exc

structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))  # d3rlpy's info lines

N_TRANSITIONS = 100_000
OBS_DIM = 17
ACT_DIM = 6
BATCH = 256
HIDDEN = (256, 256)
LR = 3e-4
N_CRITICS = 2
GOAL = 2.0

Arrays = dict[str, np.ndarray]


def random_arrays(rng: np.random.Generator) -> Arrays:
    """100k random transitions; terminations 1%, as float32 0/1 for d3rlpy."""
    return {
        "observations": rng.standard_normal((N_TRANSITIONS, OBS_DIM)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (N_TRANSITIONS, ACT_DIM)).astype(np.float32),
        "rewards": rng.standard_normal(N_TRANSITIONS).astype(np.float32),
        "next_observations": rng.standard_normal((N_TRANSITIONS, OBS_DIM)).astype(np.float32),
        "terminals": (rng.random(N_TRANSITIONS) < 0.01).astype(np.float32),
    }


def ours(name: str, arrays: Arrays) -> tuple[AWACLearner | IQLLearner, TensorData]:
    obs_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
    common: dict[str, Any] = {
        "hidden_sizes": HIDDEN,
        "batch_size": BATCH,
        "n_critics": N_CRITICS,
        "actor_lr": LR,
        "critic_lr": LR,
        "gamma": 0.99,
        "tau": 0.005,
    }
    learner: AWACLearner | IQLLearner
    if name == "awac":
        learner = AWACLearner(obs_space, act_space, AWACConfig(lam=1.0, **common), seed=0)
    else:
        cfg = IQLConfig(value_lr=LR, expectile=0.7, beta=3.0, max_weight=100.0, **common)
        learner = IQLLearner(obs_space, act_space, cfg, seed=0)
    dataset = TransitionDataset(
        observations=arrays["observations"],
        actions=arrays["actions"],
        rewards=arrays["rewards"],
        next_observations=arrays["next_observations"],
        terminations=arrays["terminals"] > 0,
        truncations=np.zeros(N_TRANSITIONS, dtype=bool),
    )
    return learner, TensorData.from_dataset(dataset)


def theirs(name: str) -> Any:
    encoder = VectorEncoderFactory(hidden_units=list(HIDDEN))
    common: dict[str, Any] = {
        "batch_size": BATCH,
        "n_critics": N_CRITICS,
        "actor_learning_rate": LR,
        "critic_learning_rate": LR,
        "actor_encoder_factory": encoder,
        "critic_encoder_factory": encoder,
        "gamma": 0.99,
        "tau": 0.005,
    }
    if name == "awac":
        config: Any = d3rlpy.algos.AWACConfig(lam=1.0, **common)
    else:  # d3rlpy's IQL steps the value network with the critics' optimiser, at critic_learning_rate
        config = d3rlpy.algos.IQLConfig(
            value_encoder_factory=encoder, expectile=0.7, weight_temp=3.0, max_weight=100.0, **common
        )
    algo = config.create(device="cpu:0")
    algo.create_impl((OBS_DIM,), ACT_DIM)
    return algo


def minibatch(arrays: Arrays, rng: np.random.Generator) -> Any:
    """A d3rlpy ``TransitionMiniBatch`` of ``BATCH`` rows drawn with replacement, gathered by fancy indexing."""
    idx = rng.integers(0, N_TRANSITIONS, size=BATCH, dtype=np.int64)
    return TransitionMiniBatch(
        observations=arrays["observations"][idx],
        actions=arrays["actions"][idx],
        rewards=arrays["rewards"][idx, None],
        next_observations=arrays["next_observations"][idx],
        next_actions=arrays["actions"][idx],  # unused by AWAC and IQL
        terminals=arrays["terminals"][idx, None],
        intervals=np.ones((BATCH, 1), np.float32),
        transitions=[],
    )


def native_sampling_ms(arrays: Arrays, repeats: int = 20) -> float:
    """Milliseconds per batch of d3rlpy's own ``fit`` sampler (``ReplayBuffer.sample_transition_batch``)."""
    timeouts = np.zeros(N_TRANSITIONS, np.float32)
    timeouts[999::1000] = 1.0  # episodes of at most 1,000 steps, as in MuJoCo
    timeouts[arrays["terminals"] > 0] = 0.0
    dataset = d3rlpy.dataset.MDPDataset(
        observations=arrays["observations"],
        actions=arrays["actions"],
        rewards=arrays["rewards"][:, None],
        terminals=arrays["terminals"],
        timeouts=timeouts,
    )
    dataset.sample_transition_batch(BATCH)
    start = time.perf_counter()
    for _ in range(repeats):
        dataset.sample_transition_batch(BATCH)
    return 1000.0 * (time.perf_counter() - start) / repeats


def gflop(update: Callable[[], object]) -> float:
    """GFLOP of one call of ``update`` (matrix products, forward and backward)."""
    with FlopCounterMode(display=False) as counter:
        update()
    return counter.get_total_flops() / 1e9


def timed(block: Callable[[int], object], updates: int) -> tuple[float, float]:
    """Updates per second of wall-clock time and per second of this process's CPU time."""
    start, cpu_start = time.perf_counter(), time.process_time()
    block(updates)
    return updates / (time.perf_counter() - start), updates / (time.process_time() - cpu_start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--updates", type=int, default=50, help="updates per timed block")
    parser.add_argument("--rounds", type=int, default=15, help="interleaved rounds; medians over them are printed")
    parser.add_argument("--warmup", type=int, default=30, help="untimed updates of each learner first")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)  # d3rlpy initialises and samples its noise from torch's global generator

    arrays = random_arrays(np.random.default_rng(0))
    names = ("awac", "iql")
    blocks: dict[tuple[str, str], Callable[[int], object]] = {}
    flops: dict[tuple[str, str], float] = {}
    for name in names:
        learner, data = ours(name, arrays)
        algo = theirs(name)
        ours_rng, theirs_rng = np.random.default_rng(1), np.random.default_rng(1)

        def ours_block(n: int, learner: Any = learner, data: TensorData = data, rng: Any = ours_rng) -> object:
            return learner.fit(data, n, rng)

        def theirs_block(n: int, algo: Any = algo, rng: Any = theirs_rng) -> object:
            for _ in range(n):
                algo.update(minibatch(arrays, rng))
            return None

        blocks[name, "ours"], blocks[name, "d3rlpy"] = ours_block, theirs_block
        ours_block(args.warmup)
        theirs_block(args.warmup)
        batch = data.sample(BATCH, np.random.default_rng(2))
        flops[name, "ours"] = gflop(lambda learner=learner, batch=batch: learner.update(batch))
        d3_batch = minibatch(arrays, np.random.default_rng(2))
        flops[name, "d3rlpy"] = gflop(lambda algo=algo, d3_batch=d3_batch: algo.update(d3_batch))

    load_before = os.getloadavg()
    print(
        f"updates/s: batch {BATCH}, {HIDDEN[0]}x{HIDDEN[1]} nets, {OBS_DIM}-dim obs, {ACT_DIM}-dim actions, "
        f"{N_TRANSITIONS} random transitions, {torch.get_num_threads()} torch thread; torch {torch.__version__}, "
        f"d3rlpy {d3rlpy.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    )
    print(f"load average before timing: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}")
    ups: dict[tuple[str, str], list[float]] = {key: [] for key in blocks}
    cpu_ups: dict[tuple[str, str], list[float]] = {key: [] for key in blocks}
    for r in range(args.rounds):
        for name in names:
            order = ("ours", "d3rlpy") if r % 2 == 0 else ("d3rlpy", "ours")
            for who in order:
                wall, cpu = timed(blocks[name, who], args.updates)
                ups[name, who].append(wall)
                cpu_ups[name, who].append(cpu)
    load_after = os.getloadavg()
    print(f"load average after timing:  {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}")

    figures: dict[str, float] = {}
    for name in names:
        mine, other = ups[name, "ours"], ups[name, "d3rlpy"]
        ratio = statistics.median(a / b for a, b in zip(mine, other, strict=True))
        m_ours, m_theirs = statistics.median(mine), statistics.median(other)
        status = "ok" if ratio >= GOAL else "BELOW GOAL"
        print(
            f"  {name:<4} ours {m_ours:6.1f}/s (min {min(mine):.1f}, max {max(mine):.1f})   "
            f"d3rlpy {m_theirs:6.1f}/s (min {min(other):.1f}, max {max(other):.1f})   "
            f"ratio {ratio:.2f}x (of medians {m_ours / m_theirs:.2f}x; goal {GOAL:.1f}x: {status})"
        )
        c_ours, c_theirs = statistics.median(cpu_ups[name, "ours"]), statistics.median(cpu_ups[name, "d3rlpy"])
        print(
            f"       per second of CPU time (other load takes the core, not CPU time): ours {c_ours:.1f}, "
            f"d3rlpy {c_theirs:.1f}, ratio {c_ours / c_theirs:.2f}x"
        )
        f_ours, f_theirs = flops[name, "ours"], flops[name, "d3rlpy"]
        print(
            f"       GFLOP per update: ours {f_ours:.3f}, d3rlpy {f_theirs:.3f} (d3rlpy does {f_theirs / f_ours:.2f}x "
            f"the work); achieved GFLOP/s: ours {f_ours * m_ours:.1f}, d3rlpy {f_theirs * m_theirs:.1f}"
        )
        figures |= {f"{name}_ours_ups": m_ours, f"{name}_d3rlpy_ups": m_theirs, f"{name}_ratio": ratio}
        figures[f"{name}_cpu_ratio"] = c_ours / c_theirs
    sampling_ms = native_sampling_ms(arrays)
    print(
        f"d3rlpy's own fit sampler (ReplayBuffer.sample_transition_batch): {sampling_ms:.1f} ms per batch, not above;"
    )
    for name in names:
        native = 1.0 / (1.0 / figures[f"{name}_d3rlpy_ups"] + sampling_ms / 1000.0)
        print(
            f"  with it, d3rlpy's fit would run {name} at about {native:.1f}/s "
            f"(ours {figures[f'{name}_ours_ups'] / native:.2f}x that; an estimate, not measured side by side)"
        )
    if max(load_before[0], load_after[0]) > 1.5:
        print("note: other processes held the cores; interleaving shares the disturbance, the ratio is the figure")
    figures |= {f"{name}_{who}_gflop": flops[name, who] for name in names for who in ("ours", "d3rlpy")}
    print(" ".join(f"{k}={v:.3f}" if k.endswith("gflop") else f"{k}={v:.2f}" for k, v in figures.items()))


if __name__ == "__main__":
    main()
