"""Environments: the gridworld pair, the highway expressway/city-way pair and shifted MuJoCo tasks.

Importing this package registers ``shiftrl/GridWorld-v0``, ``shiftrl/Highway-expressway-v0``,
``shiftrl/Highway-cityway-v0`` and ``shiftrl/MuJoCo-v0`` (:mod:`shiftrl.envs.mujoco`) with Gymnasium (idempotently; the modules themselves load lazily).
"""

from shiftrl.envs.registration import ENV_IDS, register_envs

register_envs()

__all__ = ["ENV_IDS", "register_envs"]
