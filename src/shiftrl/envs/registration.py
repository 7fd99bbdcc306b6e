"""Gymnasium registration of shiftrl's environments (idempotent, string entry points: nothing imported early)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

__all__ = ["ENV_IDS", "register_envs"]

_SPECS: dict[str, dict[str, Any]] = {
    "shiftrl/GridWorld-v0": {"entry_point": "shiftrl.envs.gridworld:GridWorld", "kwargs": {}},
    "shiftrl/Highway-expressway-v0": {
        "entry_point": "shiftrl.envs.highway:SpeedShiftHighwayEnv",
        "kwargs": {"domain": "expressway"},
    },
    "shiftrl/Highway-cityway-v0": {
        "entry_point": "shiftrl.envs.highway:SpeedShiftHighwayEnv",
        "kwargs": {"domain": "cityway"},
    },
    # Any Gymnasium MuJoCo env with a dynamics shift: gym.make("shiftrl/MuJoCo-v0", env_id="Walker2d-v5", ...).
    # No time limit of its own: the wrapped Gymnasium env keeps its own (1,000 steps for the locomotion tasks).
    "shiftrl/MuJoCo-v0": {"entry_point": "shiftrl.envs.mujoco:make_shifted", "kwargs": {}},
    # Gymnasium's classic-control classes with their dynamics constants as kwargs; Gymnasium's time limits.
    "shiftrl/MountainCarContinuous-v0": {
        "entry_point": "shiftrl.envs.classic:ShiftedMountainCarEnv",
        "kwargs": {},
        "max_episode_steps": 999,
    },
    "shiftrl/Acrobot-v0": {
        "entry_point": "shiftrl.envs.classic:ShiftedAcrobotEnv",
        "kwargs": {},
        "max_episode_steps": 500,
    },
}

ENV_IDS: tuple[str, ...] = tuple(_SPECS)
"""The Gymnasium ids registered by :func:`register_envs`."""


def register_envs() -> None:
    """Register every id in :data:`ENV_IDS`; calling it again is a no-op (no 'overriding' warning)."""
    for env_id, spec in _SPECS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=spec["entry_point"],
                kwargs=dict(spec["kwargs"]),
                max_episode_steps=spec.get("max_episode_steps"),
            )
