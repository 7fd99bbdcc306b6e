"""Saved policies: a trained learner on disk, loaded back as something that acts.

A policy file holds everything needed to act (and to resume training) without the run that made it:

* a JSON header — the format tag, the learner's name and config, its seed, the environment's observation and
  action spaces, optionally the environment the policy was trained for (``env_id`` + ``env_kwargs`` for
  ``gym.make``) and free-form metadata (method, seed, run id);
* the learner's :meth:`~shiftrl.learners.LearnerBase.state_dict` (weights, target networks, optimiser state,
  update count and noise generator) and the spaces' bounds as tensors.

It is written with ``torch.save`` into memory and then atomically (temp file + ``os.replace``), so a killed run
never leaves half a policy, and read with ``torch.load(weights_only=True)``, which unpickles tensors and plain
containers only — opening a policy file from someone else cannot run their code.

    >>> policy = load_policy("results/gridworld/runs/ours-s0-1a2b3c4d5e.policy.pt")  # doctest: +SKIP
    >>> policy.act(obs)          # one observation -> one action; a batch (B, *obs_shape) -> (B,) actions
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from shiftrl._io import atomic_write_bytes
from shiftrl.config import from_dict, to_dict
from shiftrl.learners import (
    AWACConfig,
    AWACLearner,
    BCConfig,
    BCLearner,
    IQLConfig,
    IQLLearner,
    LearnerBase,
    OfflineLearner,
    SACConfig,
    SACLearner,
)

__all__ = [
    "POLICY_FORMAT",
    "POLICY_SUFFIX",
    "PolicyFileError",
    "SavedPolicy",
    "check_spaces",
    "load_policy",
    "policy_bytes",
    "save_policy",
]

POLICY_FORMAT = "shiftrl-policy/1"
"""Format tag in every policy file's header; a file with another tag is refused."""

POLICY_SUFFIX = ".policy.pt"
"""File suffix of saved policies (a sweep writes ``runs/<run_id>.policy.pt`` beside ``runs/<run_id>.json``)."""

_LEARNERS: dict[str, tuple[type[LearnerBase], type]] = {
    "awac": (AWACLearner, AWACConfig),
    "iql": (IQLLearner, IQLConfig),
    "bc": (BCLearner, BCConfig),
    "sac": (SACLearner, SACConfig),
}


class PolicyFileError(ValueError):
    """A policy file that cannot be used: missing, truncated, of another format, or of another learner."""


# ------------------------------------------------------------------------------------------------ spaces
def _space_header(space: gym.spaces.Space[Any], name: str) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """A space as (JSON part, tensor part); only what the learners accept (Discrete, Box)."""
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}, {}
    if isinstance(space, gym.spaces.Box):
        # Bounds may be ±inf, which JSON cannot hold: they travel as tensors (float64 keeps every float32 exact).
        tensors = {
            f"{name}.low": torch.from_numpy(np.asarray(space.low, dtype=np.float64).copy()),
            f"{name}.high": torch.from_numpy(np.asarray(space.high, dtype=np.float64).copy()),
        }
        return {"type": "Box", "shape": [int(d) for d in space.shape], "dtype": str(space.dtype)}, tensors
    raise TypeError(f"{name}: only Discrete and Box spaces can be saved, got {type(space).__name__}")


def _space_from(header: Mapping[str, Any], tensors: Mapping[str, Any], name: str) -> gym.spaces.Space[Any]:
    kind = header.get("type")
    if kind == "Discrete":
        return gym.spaces.Discrete(int(header["n"]), start=int(header["start"]))
    if kind == "Box":
        low = np.asarray(tensors[f"{name}.low"].numpy(), dtype=header["dtype"])
        high = np.asarray(tensors[f"{name}.high"].numpy(), dtype=header["dtype"])
        return gym.spaces.Box(low, high, shape=tuple(header["shape"]), dtype=header["dtype"])
    raise ValueError(f"{name}: unknown space type {kind!r}")


def _describe(space: gym.spaces.Space[Any]) -> str:
    if isinstance(space, gym.spaces.Box):
        return f"Box(shape={tuple(space.shape)}, dtype={space.dtype})"
    return str(space)


def check_spaces(
    observation_space: gym.spaces.Space[Any],
    action_space: gym.spaces.Space[Any],
    env: Any,
    where: str,
) -> None:
    """Raise one ``ValueError`` naming ``where`` if ``env``'s spaces differ from the given ones.

    Observations must have the same shape; actions the same kind and size (Discrete n and start, Box shape and
    bounds): a policy or a dataset for another environment would otherwise fail deep inside a network, or — worse
    — silently act with the wrong meaning.
    """
    env_obs, env_act = _env_spaces(env)
    if tuple(getattr(env_obs, "shape", ()) or ()) != tuple(getattr(observation_space, "shape", ()) or ()):
        raise ValueError(
            f"{where}: observation shape {tuple(observation_space.shape or ())} does not match the environment's "
            f"{_describe(env_obs)}"
        )
    same = False
    if isinstance(action_space, gym.spaces.Discrete) and isinstance(env_act, gym.spaces.Discrete):
        same = int(action_space.n) == int(env_act.n) and int(action_space.start) == int(env_act.start)
    elif isinstance(action_space, gym.spaces.Box) and isinstance(env_act, gym.spaces.Box):
        same = (
            action_space.shape == env_act.shape
            and np.array_equal(np.asarray(action_space.low, np.float64), np.asarray(env_act.low, np.float64))
            and np.array_equal(np.asarray(action_space.high, np.float64), np.asarray(env_act.high, np.float64))
        )
    if not same:
        raise ValueError(
            f"{where}: action space {_describe(action_space)} does not match the environment's {_describe(env_act)}"
        )


def _env_spaces(env: Any) -> tuple[gym.spaces.Space[Any], gym.spaces.Space[Any]]:
    if hasattr(env, "single_observation_space"):
        return env.single_observation_space, env.single_action_space
    return env.observation_space, env.action_space


# -------------------------------------------------------------------------------------------------- write
def policy_bytes(
    learner: OfflineLearner,
    *,
    env_id: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> bytes:
    """The policy file of ``learner`` as bytes (what :func:`save_policy` writes).

    ``env_id`` / ``env_kwargs`` name the environment the policy is for (``gym.make(env_id, **env_kwargs)``);
    ``shiftrl evaluate`` and ``shiftrl render`` use them when no ``--env`` is given. ``metadata`` and
    ``env_kwargs`` must be JSON-able.
    """
    if not isinstance(learner, LearnerBase) or learner.algorithm not in _LEARNERS:
        raise TypeError(f"policy_bytes: expected an AWAC, IQL, BC or SAC learner, got {type(learner).__name__}")
    obs_header, obs_tensors = _space_header(learner.observation_space, "observation_space")
    act_header, act_tensors = _space_header(learner.action_space, "action_space")
    header = {
        "format": POLICY_FORMAT,
        "algorithm": learner.algorithm,
        "config": to_dict(learner.config),
        "seed": learner.seed,
        "observation_space": obs_header,
        "action_space": act_header,
        "env_id": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "metadata": dict(metadata or {}),
    }
    try:
        header_text = json.dumps(header, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"policy_bytes: env_kwargs and metadata must be JSON-able ({exc})") from None
    payload = {"header": header_text, "spaces": {**obs_tensors, **act_tensors}, "state": learner.state_dict()}
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return buffer.getvalue()


def save_policy(
    learner: OfflineLearner,
    path: str | os.PathLike[str],
    *,
    env_id: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``learner`` to ``path`` atomically (temp file + ``os.replace``); see :func:`policy_bytes`."""
    return atomic_write_bytes(path, policy_bytes(learner, env_id=env_id, env_kwargs=env_kwargs, metadata=metadata))


# --------------------------------------------------------------------------------------------------- read
@dataclass
class SavedPolicy:
    """A policy loaded by :func:`load_policy`: the rebuilt learner, its spaces and where it came from.

    Callable as a :class:`shiftrl.data.Policy` (a batch of observations → a batch of deterministic actions), so
    it plugs into :func:`shiftrl.evaluation.evaluate` and :func:`shiftrl.data.collect` directly.
    """

    learner: LearnerBase
    """The learner with the saved weights (its optimiser state too: ``learner.fit`` continues training)."""
    path: Path
    """The file it was read from."""
    env_id: str | None = None
    """The Gymnasium id the policy was trained for, if the writer recorded it."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of ``gym.make(env_id, ...)`` recorded with it (e.g. the gridworld's target layout)."""
    metadata: dict[str, Any] = field(default_factory=dict)
    """Free-form facts from the writer (method, seed, run id)."""

    @property
    def algorithm(self) -> str:
        return self.learner.algorithm

    @property
    def observation_space(self) -> gym.spaces.Space[Any]:
        return self.learner.observation_space

    @property
    def action_space(self) -> gym.spaces.Space[Any]:
        return self.learner.action_space

    def act(
        self, observations: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Actions for one observation (``obs_shape`` → one action) or a batch (``(B, *obs_shape)`` → ``(B, ...)``).

        ``deterministic=False`` samples from the policy with noise from ``rng`` (required then).
        """
        obs = np.asarray(observations)
        if obs.shape == self.learner.obs_shape:
            actions: np.ndarray = self.learner.act(obs[None], deterministic, rng)[0]
            return actions
        return self.learner.act(obs, deterministic, rng)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        return self.learner.act(np.asarray(observations), True, None)

    def check_env(self, env: Any, where: str = "policy") -> None:
        """Raise ``ValueError`` if ``env``'s spaces are not the ones this policy was trained on."""
        check_spaces(self.observation_space, self.action_space, env, where)

    def __repr__(self) -> str:
        return f"SavedPolicy({self.learner!r}, env_id={self.env_id!r}, path={str(self.path)!r})"


def load_policy(path: str | os.PathLike[str], *, algorithm: str | None = None) -> SavedPolicy:
    """Read a policy file written by :func:`save_policy` (or by a sweep, ``runs/<run_id>.policy.pt``).

    ``algorithm`` (``"awac"``, ``"iql"``, ``"bc"``, ``"sac"``), when given, must be the file's learner. A missing,
    truncated or foreign file, or one of another learner, raises :class:`PolicyFileError` with one line that
    names the file and what is wrong.
    """
    p = Path(path)
    if algorithm is not None and algorithm not in _LEARNERS:
        raise ValueError(f"load_policy: unknown algorithm {algorithm!r} (valid: {', '.join(_LEARNERS)})")
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise PolicyFileError(f"{p}: no such policy file") from None
    except (IsADirectoryError, PermissionError) as exc:
        raise PolicyFileError(f"{p}: cannot read a policy file ({type(exc).__name__})") from None
    if not raw.startswith(b"PK"):
        raise PolicyFileError(f"{p}: not a shiftrl policy file (expected a {POLICY_SUFFIX} written by shiftrl)")
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            names = archive.namelist()
            bad = archive.testzip()
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        # A policy file is a zip whose central directory comes last: a cut-off file loses it first.
        raise PolicyFileError(f"{p}: truncated or corrupt policy file ({exc})") from None
    if not any(name.endswith("/data.pkl") for name in names):  # e.g. a .npz dataset, also a zip
        raise PolicyFileError(f"{p}: not a shiftrl policy file (a zip archive, but not one written by torch.save)")
    if bad is not None:
        raise PolicyFileError(f"{p}: corrupt policy file (bad checksum in {bad})")
    try:
        payload = torch.load(io.BytesIO(raw), weights_only=True, map_location="cpu")
    except Exception as exc:  # weights_only refuses anything but tensors and plain containers
        first = str(exc).splitlines()[0][:200] if str(exc) else ""
        raise PolicyFileError(f"{p}: not a shiftrl policy file ({type(exc).__name__}: {first})") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("header"), str):
        raise PolicyFileError(f"{p}: not a shiftrl policy file (no header)")
    try:
        header = json.loads(payload["header"])
    except ValueError:
        raise PolicyFileError(f"{p}: not a shiftrl policy file (unreadable header)") from None
    if not isinstance(header, dict) or header.get("format") != POLICY_FORMAT:
        got = header.get("format") if isinstance(header, dict) else None
        raise PolicyFileError(f"{p}: policy format {got!r}, expected {POLICY_FORMAT!r}")
    name = header.get("algorithm")
    if name not in _LEARNERS:
        raise PolicyFileError(f"{p}: policy of an unknown learner {name!r} (valid: {', '.join(_LEARNERS)})")
    if algorithm is not None and name != algorithm:
        raise PolicyFileError(f"{p}: a {name} policy, expected a {algorithm} policy")
    cls, config_cls = _LEARNERS[name]
    try:
        config: Any = from_dict(config_cls, header["config"])
        obs_space = _space_from(header["observation_space"], payload["spaces"], "observation_space")
        act_space = _space_from(header["action_space"], payload["spaces"], "action_space")
        learner = cls(obs_space, act_space, config, int(header["seed"]))  # type: ignore[call-arg]
        learner.load_state_dict(payload["state"])
    except (KeyError, ValueError, TypeError, RuntimeError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise PolicyFileError(f"{p}: inconsistent {name} policy file ({str(msg).splitlines()[0]})") from None
    return SavedPolicy(
        learner=learner,
        path=p,
        env_id=header.get("env_id"),
        env_kwargs=dict(header.get("env_kwargs") or {}),
        metadata=dict(header.get("metadata") or {}),
    )
