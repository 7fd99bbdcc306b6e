"""Policy evaluation: run whole episodes, report returns and collisions (bookkeeping, kept out of the maths)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from shiftrl.data.collect import Policy
from shiftrl.data.dataset import TransitionDataset

__all__ = [
    "LAST_ITERATIONS",
    "LAST_STD_SUFFIX",
    "EvalResult",
    "ParallelEvaluator",
    "evaluate",
    "last_iterations_std",
    "longest_run",
    "per_thousand",
    "record_float",
    "summarise_episodes",
    "summarise_evaluation",
]


@dataclass(frozen=True)
class EvalResult:
    """Per-episode outcomes of :func:`evaluate` (arrays of length ``n_episodes``)."""

    returns: np.ndarray
    lengths: np.ndarray
    collisions: np.ndarray
    """Steps per episode whose ``info[collision_key]`` was true."""

    @property
    def mean_return(self) -> float:
        return float(self.returns.mean())

    @property
    def crash_rate(self) -> float:
        """Fraction of episodes with at least one collision."""
        return float((self.collisions > 0).mean())

    def __repr__(self) -> str:
        return (
            f"EvalResult(n={len(self.returns)}, mean_return={self.mean_return:.3f}, "
            f"mean_length={self.lengths.mean():.1f}, crash_rate={self.crash_rate:.3f})"
        )


@runtime_checkable
class ParallelEvaluator(Protocol):
    """Environments that evaluate with workers of their own, e.g. :class:`~shiftrl.envs.pool.EnvPool`.

    As :class:`shiftrl.data.ParallelCollector`: defined here so that this module never imports the pool.
    """

    def evaluate(
        self, policy: Policy, n_episodes: int, rng: np.random.Generator, collision_key: str, max_steps: int, /
    ) -> EvalResult: ...


def longest_run(flags: np.ndarray, episode_ids: np.ndarray) -> int:
    """Longest run of consecutive True ``flags`` within one episode (the safety metric of issue 14).

    A run ends at a False flag or where ``episode_ids`` changes between neighbours, so two episodes' collisions
    never join. Vectorised: the start of the current run is a running maximum of the break positions.

    Args:
        flags: ``(N,)`` bool, e.g. the ``collision`` info column of collected transitions in time order.
        episode_ids: ``(N,)`` episode id of each transition (transitions of one episode contiguous).

    Returns:
        The longest run's length (0 when no flag is set or ``N == 0``).
    """
    f = np.asarray(flags, dtype=bool)
    ep = np.asarray(episode_ids)
    if f.ndim != 1 or ep.shape != f.shape:
        raise ValueError(f"longest_run: expected flags and episode_ids of one shape (N,), got {f.shape}, {ep.shape}")
    if not f.any():
        return 0
    idx = np.arange(len(f), dtype=np.int64)
    new_episode = np.r_[True, ep[1:] != ep[:-1]]
    # Position of the last transition that is not part of the run ending at i: i itself where the flag is off,
    # i - 1 where a flagged transition opens an episode.
    breaks = np.where(~f, idx, np.where(new_episode, idx - 1, -1))
    start = np.maximum.accumulate(breaks)
    return int(np.max(np.where(f, idx - start, 0)))


LAST_ITERATIONS = 3
"""How many last iterations :func:`last_iterations_std` spreads over (the record's ``eval_return_last3_std``)."""

LAST_STD_SUFFIX = f"_last{LAST_ITERATIONS}_std"
"""A record key ``<y>_last3_std`` holds :func:`last_iterations_std` of its iterations' ``<y>`` values (a report
derives it from ``iterations`` where a record predates the key)."""


def last_iterations_std(values: Sequence[float], n: int = LAST_ITERATIONS) -> float:
    """Population standard deviation (``np.std``, ddof 0) of the last ``min(n, len(values))`` of ``values``.

    The stability of a run: applied to its per-iteration evaluation returns it says how far the final score could
    have moved had the run stopped an iteration earlier or later (0 for a run whose last returns agree, and for a
    run of one iteration).
    """
    if n < 1:
        raise ValueError(f"n: expected a positive integer, got {n}")
    if len(values) == 0:
        raise ValueError("last_iterations_std: expected at least one value, got none")
    tail = np.asarray(values[-n:], dtype=np.float64)
    if not np.isfinite(tail).all():
        raise ValueError(f"last_iterations_std: expected finite values, got {tail.tolist()}")
    return float(np.std(tail))


def per_thousand(count: int, steps: int) -> float:
    """``1000 · count / steps``: e.g. collisions per 1,000 target interactions (0 when ``steps`` is 0)."""
    if count < 0 or steps < 0:
        raise ValueError(f"per_thousand: expected count >= 0 and steps >= 0, got count={count}, steps={steps}")
    return 1000.0 * count / steps if steps else 0.0


def evaluate(
    env: gym.Env[Any, Any] | gym.vector.VectorEnv[Any, Any, Any] | ParallelEvaluator,
    policy: Policy,
    n_episodes: int,
    rng: np.random.Generator,
    collision_key: str = "collision",
    max_steps: int = 100_000,
) -> EvalResult:
    """Run ``n_episodes`` full episodes of ``policy``; a ``VectorEnv`` (SAME_STEP autoreset) runs them in parallel.

    With ``B`` sub-environments, sub-environment ``i`` runs a fixed quota of episodes (``n // B``, one more for the
    first ``n % B``). A fixed quota matters: keeping "the first n episodes to finish" would favour short episodes,
    and in driving tasks short episodes are the crashes. An :class:`~shiftrl.envs.pool.EnvPool` gives the same
    quotas to its workers, which run them independently with copies of ``policy`` (any
    :class:`ParallelEvaluator` gets the whole request).
    """
    if n_episodes <= 0:
        raise ValueError(f"evaluate: n_episodes must be positive, got {n_episodes}")
    if isinstance(env, ParallelEvaluator):
        return env.evaluate(policy, n_episodes, rng, collision_key, max_steps)
    vector = isinstance(env, gym.vector.VectorEnv)
    b = env.num_envs if isinstance(env, gym.vector.VectorEnv) else 1
    quota = np.full(b, n_episodes // b) + (np.arange(b) < n_episodes % b)
    results: list[list[tuple[float, int, int]]] = [[] for _ in range(b)]
    ret = np.zeros(b)
    length = np.zeros(b, dtype=np.int64)
    hits = np.zeros(b, dtype=np.int64)

    if vector:
        obs, _ = env.reset(seed=int(rng.integers(0, 2**31 - 1)))
    else:
        o, _ = env.reset(seed=int(rng.integers(0, 2**31 - 1)))
        obs = np.asarray(o)[None]
    for _ in range(max_steps):
        if all(len(r) >= q for r, q in zip(results, quota, strict=True)):
            break
        actions = np.asarray(policy(np.asarray(obs)))
        if vector:
            obs, rew, term, trunc, info = env.step(actions)
            flag = np.asarray(info.get(collision_key, np.zeros(b, dtype=bool)), dtype=bool).copy()
            final = info.get("final_info", {})
            done = np.logical_or(term, trunc)
            if collision_key in final:
                flag[done] = np.asarray(final[collision_key], dtype=bool)[done]
        else:
            o, r1, t1, u1, info1 = env.step(actions[0])
            rew, term, trunc = np.array([r1]), np.array([t1]), np.array([u1])
            flag = np.array([bool(info1.get(collision_key, False))])
            done = np.logical_or(term, trunc)
            if done[0]:
                o, _ = env.reset()
            obs = np.asarray(o)[None]
        ret += np.asarray(rew, dtype=np.float64)
        length += 1
        hits += flag
        for i in np.flatnonzero(done):
            if len(results[i]) < quota[i]:
                results[i].append((float(ret[i]), int(length[i]), int(hits[i])))
            ret[i], length[i], hits[i] = 0.0, 0, 0
    else:
        raise RuntimeError(f"evaluate: {n_episodes} episodes did not finish within {max_steps} steps")
    flat = [row for per_env in results for row in per_env]
    arr = np.array(flat, dtype=np.float64).reshape(-1, 3)
    return EvalResult(returns=arr[:, 0], lengths=arr[:, 1].astype(np.int64), collisions=arr[:, 2].astype(np.int64))


def record_float(x: float) -> float:
    """``x`` at 10 significant digits, as records and caches store it: short in JSON, and a rerun that computes
    the same float writes the same text (records are compared byte for byte)."""
    return float(f"{x:.10g}")


def summarise_evaluation(
    result: EvalResult, rate_key: str = "crash_rate", normalise: Callable[[float], float] | None = None
) -> dict[str, float]:
    """A reference line's numbers: episodes, mean return and its standard deviation, mean length, and under
    ``rate_key`` the share of episodes with a collision (highway's crashes, MuJoCo's falls). ``normalise`` adds
    ``normalised``, the mean return on a benchmark's scale (D4RL's), computed from the unrounded mean."""
    out = {
        "episodes": len(result.returns),
        "mean_return": record_float(result.mean_return),
        "return_std": record_float(float(result.returns.std())),
    }
    if normalise is not None:
        out["normalised"] = record_float(normalise(result.mean_return))
    return {**out, "mean_length": record_float(float(result.lengths.mean())), rate_key: record_float(result.crash_rate)}


def summarise_episodes(
    data: TransitionDataset,
    flags: np.ndarray,
    rate_key: str = "crash_rate",
    normalise: Callable[[float], float] | None = None,
) -> dict[str, float]:
    """A dataset's episodes: their number, mean return, mean length and under ``rate_key`` the share of episodes
    with a flagged step (``flags``: one bool per transition), over complete episodes only: a trailing episode cut
    by the dataset's end has no return yet. All zeros when no episode is complete. ``normalise`` as
    :func:`summarise_evaluation`'s."""
    bounds = data.episode_boundaries()
    ends = bounds[1:] - 1
    complete = data.terminations[ends] | data.truncations[ends]
    extra = ["normalised"] if normalise is not None else []
    if not complete.any():
        return dict.fromkeys(["episodes", "mean_return", *extra, "mean_length", rate_key], 0.0) | {"episodes": 0}
    returns = np.add.reduceat(data.rewards.astype(np.float64), bounds[:-1])[complete]
    flagged = np.add.reduceat(np.asarray(flags, dtype=np.int64), bounds[:-1])[complete] > 0
    mean = float(returns.mean())
    out: dict[str, float] = {"episodes": int(complete.sum()), "mean_return": record_float(mean)}
    if normalise is not None:
        out["normalised"] = record_float(normalise(mean))
    return {
        **out,
        "mean_length": record_float(float(np.diff(bounds)[complete].mean())),
        rate_key: record_float(float(flagged.mean())),
    }
