"""Environments: the gridworld pair, the highway expressway/city-way pair, shifted MuJoCo tasks and two shifted
classic-control tasks.

Importing this package registers ``shiftrl/GridWorld-v0``, ``shiftrl/Highway-expressway-v0``,
``shiftrl/Highway-cityway-v0``, ``shiftrl/MuJoCo-v0`` (:mod:`shiftrl.envs.mujoco`),
``shiftrl/MountainCarContinuous-v0`` and ``shiftrl/Acrobot-v0`` (:mod:`shiftrl.envs.classic`) with Gymnasium
(idempotently; the modules themselves load lazily).
"""

from shiftrl.envs.registration import ENV_IDS, register_envs

register_envs()

__all__ = ["ENV_IDS", "register_envs"]
