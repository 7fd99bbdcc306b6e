"""Roll out a policy in a Gymnasium environment (single or vectorised) and record every transition."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from shiftrl.data.dataset import TransitionDataset

__all__ = [
    "ObservingPolicy",
    "ParallelCollector",
    "Policy",
    "RandomPolicy",
    "ReseedablePolicy",
    "collect",
    "scalar_info_keys",
]


@runtime_checkable
class Policy(Protocol):
    """Maps a batch of observations ``(B, *obs_shape)`` to a batch of actions ``(B,)`` or ``(B, act_dim)``."""

    def __call__(self, observations: np.ndarray, /) -> np.ndarray: ...


@runtime_checkable
class ObservingPolicy(Policy, Protocol):
    """A policy that also sees each executed transition (batched), e.g. to grow a transition graph online."""

    def observe(
        self,
        observations: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_observations: np.ndarray,
        terminations: np.ndarray,
        truncations: np.ndarray,
    ) -> None: ...


@runtime_checkable
class ReseedablePolicy(Policy, Protocol):
    """A stochastic policy whose random draws can be redirected to another generator.

    :class:`~shiftrl.envs.pool.EnvPool` ships a pickled copy of the policy to every worker; without a reseed each
    copy would repeat the same draws.
    """

    def reseed(self, rng: np.random.Generator, /) -> None: ...


@runtime_checkable
class ParallelCollector(Protocol):
    """Environments that collect with workers of their own, e.g. :class:`~shiftrl.envs.pool.EnvPool`.

    :func:`collect` hands such an environment the whole request. The protocol lives here, not the pool: the pool
    runs :func:`collect` in its workers, so the data layer must not import it (imports point one way).
    """

    def collect(
        self, policy: Policy, n_steps: int, rng: np.random.Generator, info_keys: Sequence[str] | None = None, /
    ) -> TransitionDataset: ...


class RandomPolicy:
    """Uniformly random actions from ``action_space``, drawn from an explicit generator."""

    def __init__(self, action_space: gym.spaces.Space[Any], rng: np.random.Generator) -> None:
        if not isinstance(action_space, gym.spaces.Discrete | gym.spaces.Box):
            raise TypeError(f"RandomPolicy: expected a Discrete or Box space, got {type(action_space).__name__}")
        self.action_space = action_space
        self.rng = rng

    def reseed(self, rng: np.random.Generator) -> None:
        """Draw from ``rng`` from now on."""
        self.rng = rng

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        b = len(observations)
        space = self.action_space
        if isinstance(space, gym.spaces.Discrete):
            return self.rng.integers(space.start, space.start + space.n, size=b, dtype=np.int64)
        assert isinstance(space, gym.spaces.Box)
        return self.rng.uniform(space.low, space.high, size=(b, *space.shape)).astype(np.float32)


def scalar_info_keys(info: Mapping[str, Any]) -> tuple[str, ...]:
    """Keys of ``info`` whose values are plain scalars (bool, int, float) — the ones worth a column."""
    return tuple(
        sorted(
            k
            for k, v in info.items()
            if not k.startswith("_") and isinstance(v, bool | int | float | np.bool_ | np.integer | np.floating)
        )
    )


def _seed(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**31 - 1))


def collect(
    env: gym.Env[Any, Any] | gym.vector.VectorEnv[Any, Any, Any] | ParallelCollector,
    policy: Policy,
    n_steps: int,
    rng: np.random.Generator,
    info_keys: Sequence[str] | None = None,
    progress: bool = False,
    reset: bool = True,
) -> TransitionDataset:
    """Run ``policy`` in ``env`` for exactly ``n_steps`` transitions and return them as a dataset.

    ``env`` is a ``gymnasium.Env`` or a ``VectorEnv`` built with ``AutoresetMode.SAME_STEP`` (the final
    observation of an ending episode is then read from ``info["final_obs"]``). The first reset is seeded from
    ``rng``; later resets continue the environment's own seeded generator, so a run is reproducible.
    Info columns: ``info_keys``, or by default every scalar key of the first step's info. Each transition gets an
    episode id (episodes of different sub-environments never share one). If ``policy`` has an ``observe``
    method it is called after every step with the batched transition.
    The budget may cut the last episodes short: those transitions are neither terminated nor truncated.
    ``env`` may also be a :class:`ParallelCollector` such as :class:`~shiftrl.envs.pool.EnvPool`: its workers
    then collect their shares of ``n_steps`` independently, each with a copy of ``policy`` (``progress`` is not
    shown then).
    """
    if n_steps <= 0:
        raise ValueError(f"collect: n_steps must be positive, got {n_steps}")
    if isinstance(env, ParallelCollector):
        return env.collect(policy, n_steps, rng, info_keys)
    vector = isinstance(env, gym.vector.VectorEnv)
    n_envs = env.num_envs if isinstance(env, gym.vector.VectorEnv) else 1
    if vector:
        mode = env.metadata.get("autoreset_mode")
        if mode is not None and str(getattr(mode, "value", mode)) != gym.vector.AutoresetMode.SAME_STEP.value:
            raise ValueError(f"collect: a VectorEnv must use AutoresetMode.SAME_STEP, got {mode}")
    observer = policy if isinstance(policy, ObservingPolicy) else None

    if vector:
        obs, _ = env.reset(seed=_seed(rng))
    else:
        obs1, _ = env.reset(seed=_seed(rng))
        obs = np.asarray(obs1)[None]
    episode = np.arange(n_envs, dtype=np.int64)
    next_episode = n_envs
    rows: dict[str, list[np.ndarray]] = {
        k: [] for k in ("observations", "actions", "rewards", "next_observations", "terminations", "truncations")
    }
    rows["episode_ids"] = []
    keys: tuple[str, ...] | None = tuple(info_keys) if info_keys is not None else None
    info_rows: dict[str, list[np.ndarray]] = {k: [] for k in keys or ()}

    n_iters = -(-n_steps // n_envs)
    bar = None
    if progress:
        from rich.progress import Progress  # lazy: only people at a terminal want it

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task("collecting", total=n_steps)
    try:
        for _ in range(n_iters):
            actions = np.asarray(policy(np.asarray(obs)))
            if vector:
                nxt, rew, term, trunc, info = env.step(actions)
                done = np.logical_or(term, trunc)
                real_next = np.array(nxt, copy=True)
                final_info: dict[str, Any] = info.get("final_info", {})
                if done.any():
                    final_obs = info["final_obs"]
                    for i in np.flatnonzero(done):
                        real_next[i] = final_obs[i]
                step_infos = info
            else:
                nxt1, rew1, term1, trunc1, info1 = env.step(actions[0])
                nxt = np.asarray(nxt1)[None]
                rew, term, trunc = np.array([rew1]), np.array([term1]), np.array([trunc1])
                done = np.logical_or(term, trunc)
                real_next = nxt
                step_infos = {k: np.array([v]) for k, v in info1.items() if not isinstance(v, dict)}
                final_info = {}
            if keys is None:
                if vector:
                    sample = {k: v[0] for k, v in step_infos.items() if isinstance(v, np.ndarray) and v.ndim == 1}
                else:
                    sample = info1
                keys = scalar_info_keys(sample)
                info_rows = {k: [] for k in keys}
            for k in keys:
                if k not in step_infos:
                    raise KeyError(f"collect: info key {k!r} missing from the environment's info at this step")
                col = np.array(step_infos[k], copy=True)
                if final_info and k in final_info:
                    # SAME_STEP autoreset: info[k] of a finished sub-env is the reset's; the step's is in final_info.
                    col[done] = np.asarray(final_info[k])[done]
                info_rows[k].append(col)
            rows["observations"].append(np.asarray(obs))
            rows["actions"].append(actions)
            rows["rewards"].append(np.asarray(rew, dtype=np.float64))
            rows["next_observations"].append(real_next)
            rows["terminations"].append(np.asarray(term, dtype=bool))
            rows["truncations"].append(np.asarray(trunc, dtype=bool))
            rows["episode_ids"].append(episode.copy())
            if observer is not None:
                observer.observe(
                    np.asarray(obs), actions, np.asarray(rew), real_next, np.asarray(term), np.asarray(trunc)
                )
            n_done = int(done.sum())
            if n_done:
                episode[done] = np.arange(next_episode, next_episode + n_done)
                next_episode += n_done
            if vector:
                obs = nxt
            elif done[0]:
                obs1, _ = env.reset()
                obs = np.asarray(obs1)[None]
            else:
                obs = nxt
            if bar is not None:
                bar.update(task, advance=n_envs)
    finally:
        if bar is not None:
            bar.stop()

    # (T, B, ...) stacked step-major, so transitions of one step stay together; then cut to the budget.
    cols = {k: np.concatenate(v)[:n_steps] for k, v in rows.items()}
    infos = {k: np.concatenate(v)[:n_steps] for k, v in info_rows.items()}
    if vector:
        # Sub-environments interleave; group each episode's transitions together (stable keeps time order).
        order = np.argsort(cols["episode_ids"], kind="stable")
        cols = {k: v[order] for k, v in cols.items()}
        infos = {k: v[order] for k, v in infos.items()}
    space = env.single_action_space if isinstance(env, gym.vector.VectorEnv) else env.action_space
    return TransitionDataset(
        **{k: cols[k] for k in rows if k != "episode_ids"},  # type: ignore[arg-type]
        episode_ids=cols["episode_ids"],
        infos=infos,
        action_space=space if isinstance(space, gym.spaces.Discrete | gym.spaces.Box) else None,
    )
