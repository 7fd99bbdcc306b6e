"""Vectorised environments for parallel collection and evaluation (Gymnasium ``VectorEnv``, SAME_STEP autoreset).

Stepping highway-env is the bottleneck of the highway experiment (pure-Python traffic simulation), so collection
(:func:`shiftrl.data.collect`) and evaluation (:func:`shiftrl.evaluation.evaluate`) run ``n_envs`` copies of the
environment in worker processes. Both readers expect ``AutoresetMode.SAME_STEP``: when a sub-environment's episode
ends, the returned observation is already the next episode's first one and the true final observation is in
``info["final_obs"]`` (its step info in ``info["final_info"]``).
"""

from __future__ import annotations

import functools
import importlib
from typing import Any

import gymnasium as gym
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv, VectorEnv

__all__ = ["make_vector_env"]


def _make_seeded_env(env_id: str, env_kwargs: dict[str, Any], seed: int) -> gym.Env[Any, Any]:
    """Build one sub-environment and seed it (reset generator and action space) with ``seed``.

    Module-level (not a lambda) so that it pickles for every multiprocessing start method; it imports
    ``shiftrl.envs`` so that shiftrl's ids are registered in spawned workers too.
    """
    importlib.import_module("shiftrl.envs")
    env = gym.make(env_id, **env_kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    env.observation_space.seed(seed)
    return env


def _check_copies_args(owner: str, count_name: str, count: Any, seed: Any, env_kwargs: Any) -> None:
    """The argument checks shared by :func:`make_vector_env` and :class:`~shiftrl.envs.pool.EnvPool`."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"{owner}: {count_name} must be an int >= 1, got {count!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{owner}: seed must be an int >= 0, got {seed!r}")
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise TypeError(f"{owner}: env_kwargs must be a dict or None, got {type(env_kwargs).__name__}")


def make_vector_env(
    env_id: str,
    n_envs: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    asynchronous: bool = True,
    *,
    context: str | None = None,
) -> VectorEnv[Any, Any, Any]:
    """``n_envs`` copies of ``env_id`` as one ``VectorEnv`` with ``AutoresetMode.SAME_STEP``.

    Sub-environment ``i`` is seeded with ``seed + i`` (its reset generator and action space), the same convention
    as ``VectorEnv.reset(seed=seed)``, so results do not depend on ``asynchronous``. With ``n_envs == 1`` or
    ``asynchronous=False`` the copies run in this process (``SyncVectorEnv``: no start-up cost, easy debugging);
    otherwise each runs in its own worker process (``AsyncVectorEnv``; ``context`` is the multiprocessing start
    method, ``None`` = the platform default). ``env_kwargs`` go to ``gymnasium.make`` (e.g. ``{"config": {...}}``).
    Close the returned env when done (e.g. ``with contextlib.closing(...)``) to stop the workers.
    """
    _check_copies_args("make_vector_env", "n_envs", n_envs, seed, env_kwargs)
    importlib.import_module("shiftrl.envs")
    try:
        gym.spec(env_id)
    except gym.error.Error as e:  # fail here, with the id, rather than as a broken pipe from a worker
        raise ValueError(f"make_vector_env: unknown environment id {env_id!r}: {e}") from e

    kwargs = dict(env_kwargs or {})
    env_fns = [functools.partial(_make_seeded_env, env_id, kwargs, seed + i) for i in range(n_envs)]
    venv: VectorEnv[Any, Any, Any]
    if asynchronous and n_envs > 1:
        venv = AsyncVectorEnv(env_fns, autoreset_mode=AutoresetMode.SAME_STEP, context=context)
    else:
        venv = SyncVectorEnv(env_fns, autoreset_mode=AutoresetMode.SAME_STEP)
    venv.action_space.seed(seed)
    venv.single_action_space.seed(seed)
    return venv
