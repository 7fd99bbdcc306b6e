"""make_vector_env: SAME_STEP autoreset, seeding, sync/async equivalence, and use by collect()."""

from __future__ import annotations

from contextlib import closing
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

import shiftrl.envs  # noqa: F401  (registers the ids)
from shiftrl.envs.vector import make_vector_env

ENV_ID = "shiftrl/Highway-cityway-v0"
# 2 s episodes at 5 Hz = 10 steps, fewer vehicles: every test sees episode ends within a few dozen steps.
KWARGS: dict[str, Any] = {"config": {"duration": 2, "vehicles_count": 10}}
EPISODE_STEPS = 10


def _actions(n_steps: int, n_envs: int) -> np.ndarray:
    return np.random.default_rng(123).integers(0, 5, size=(n_steps, n_envs))


def _rollout(venv: gym.vector.VectorEnv[Any, Any, Any], actions: np.ndarray, seed: int) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {"obs": [], "rew": [], "term": [], "trunc": [], "final": []}
    obs, _ = venv.reset(seed=seed)
    out["obs"].append(obs)
    for a in actions:
        obs, rew, term, trunc, info = venv.step(a)
        done = term | trunc
        out["obs"].append(obs)
        out["rew"].append(rew)
        out["term"].append(term)
        out["trunc"].append(trunc)
        out["final"].append([info["final_obs"][i] if d else None for i, d in enumerate(done)])
    return out


@pytest.mark.parametrize(
    ("n_envs", "asynchronous", "cls"),
    [(1, True, SyncVectorEnv), (2, False, SyncVectorEnv), (2, True, AsyncVectorEnv)],
)
def test_kind_and_autoreset_mode(n_envs: int, asynchronous: bool, cls: type) -> None:
    with closing(make_vector_env(ENV_ID, n_envs, seed=0, env_kwargs=KWARGS, asynchronous=asynchronous)) as venv:
        assert type(venv) is cls
        assert venv.num_envs == n_envs
        assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        assert venv.single_observation_space.shape == (5, 5)
        assert isinstance(venv.single_action_space, gym.spaces.Discrete)


def test_sub_env_i_is_seeded_with_seed_plus_i() -> None:
    with closing(make_vector_env(ENV_ID, 2, seed=7, env_kwargs=KWARGS, asynchronous=False)) as venv:
        obs, _ = venv.reset()  # no seed: each sub-env continues the generator it was seeded with
    for i in range(2):
        env = gym.make(ENV_ID, **KWARGS)
        env.reset(seed=7 + i)
        expected, _ = env.reset()
        np.testing.assert_array_equal(obs[i], expected)
        env.close()


def test_same_step_autoreset_matches_single_envs() -> None:
    """A sub-env's transitions equal a plain env's; at an episode end, obs is the reset, final_obs the last."""
    actions = _actions(EPISODE_STEPS + 3, 2)
    with closing(make_vector_env(ENV_ID, 2, seed=0, env_kwargs=KWARGS, asynchronous=False)) as venv:
        got = _rollout(venv, actions, seed=11)
    for i in range(2):
        env = gym.make(ENV_ID, **KWARGS)
        obs, _ = env.reset(seed=11 + i)
        np.testing.assert_array_equal(got["obs"][0][i], obs)
        ended = False
        for t, a in enumerate(actions[:, i]):
            obs, rew, term, trunc, _ = env.step(int(a))
            assert got["rew"][t][i] == rew and got["term"][t][i] == term and got["trunc"][t][i] == trunc
            if term or trunc:
                np.testing.assert_array_equal(got["final"][t][i], obs)
                obs, _ = env.reset()
                ended = True
            else:
                assert got["final"][t][i] is None
            np.testing.assert_array_equal(got["obs"][t + 1][i], obs)
        assert ended
        env.close()


def test_async_equals_sync() -> None:
    actions = _actions(EPISODE_STEPS + 3, 2)
    with closing(make_vector_env(ENV_ID, 2, seed=3, env_kwargs=KWARGS, asynchronous=False)) as venv:
        sync = _rollout(venv, actions, seed=5)
    with closing(make_vector_env(ENV_ID, 2, seed=3, env_kwargs=KWARGS, asynchronous=True)) as venv:
        asyn = _rollout(venv, actions, seed=5)
    for key in ("obs", "rew", "term", "trunc"):
        np.testing.assert_array_equal(np.array(sync[key]), np.array(asyn[key]))
    assert any(f is not None for row in sync["final"] for f in row)
    for row_s, row_a in zip(sync["final"], asyn["final"], strict=True):
        for fs, fa in zip(row_s, row_a, strict=True):
            assert (fs is None) == (fa is None)
            if fs is not None:
                np.testing.assert_array_equal(fs, fa)


def test_collect_reads_final_obs() -> None:
    from shiftrl.data import RandomPolicy, collect

    rng = np.random.default_rng(0)
    with closing(make_vector_env(ENV_ID, 2, seed=0, env_kwargs=KWARGS, asynchronous=True)) as venv:
        ds = collect(venv, RandomPolicy(venv.single_action_space, rng), 2 * (EPISODE_STEPS + 2), rng)
    assert len(ds) == 2 * (EPISODE_STEPS + 2)
    assert ds.observations.shape[1:] == (5, 5)
    assert "crashed" in ds.infos
    ends = ds.terminations | ds.truncations
    assert ends.any()
    # Within an episode, each next observation is the following observation (the final one comes from final_obs).
    assert ds.episode_ids is not None
    same_episode = ds.episode_ids[1:] == ds.episode_ids[:-1]
    np.testing.assert_array_equal(ds.next_observations[:-1][same_episode], ds.observations[1:][same_episode])
    assert not np.any(ends[:-1] & same_episode)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"n_envs": 0}, ValueError, "n_envs must be an int >= 1, got 0"),
        ({"seed": -1}, ValueError, "seed must be an int >= 0, got -1"),
        ({"env_id": "shiftrl/Nope-v0"}, ValueError, "unknown environment id 'shiftrl/Nope-v0'"),
        ({"env_kwargs": [1]}, TypeError, "env_kwargs must be a dict"),
    ],
)
def test_bad_arguments(kwargs: dict[str, Any], error: type[Exception], match: str) -> None:
    args: dict[str, Any] = {"env_id": ENV_ID, "n_envs": 2, "seed": 0, **kwargs}
    with pytest.raises(error, match=match):
        make_vector_env(**args)
