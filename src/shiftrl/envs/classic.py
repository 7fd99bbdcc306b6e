"""Two low-dimensional development tasks: Gymnasium's continuous MountainCar and Acrobot with shifted dynamics.

* ``shiftrl/MountainCarContinuous-v0`` (kwarg ``power``): ``Continuous_MountainCarEnv`` whose engine constant is
  the kwarg; the velocity update is ``v' = v + a·power − 0.0025·cos(3x)`` (clipped to ±0.07), ``x' = x + v'``.
* ``shiftrl/Acrobot-v0`` (kwargs ``link_mass_1``, ``link_mass_2``, ``link_length_1``, ``link_com_pos_1``,
  ``link_com_pos_2``, ``link_moi``): ``AcrobotEnv`` whose class constants that its equations of motion
  (``_dsdt``) read become instance constants. ``LINK_LENGTH_2`` is not among them: Gymnasium reads it only to
  draw, and the goal test ``−cos θ1 − cos(θ1 + θ2) > 1`` assumes unit lengths whatever the constants say.

Every kwarg defaults to Gymnasium's constant, so the default env is Gymnasium's, step for step; source and
target are the same id with different values. Each keeps the time limit Gymnasium registers (999 and 500
steps). :class:`MountainCarPumpingPolicy` and :class:`AcrobotPumpingPolicy` are ε-noisy energy-pumping
controllers, and :func:`make_source_dataset` collects a reproducible source dataset with them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.acrobot import AcrobotEnv
from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv
from numpy.typing import NDArray

from shiftrl.data.collect import Policy, collect
from shiftrl.data.dataset import TransitionDataset
from shiftrl.envs._checks import positive_number

__all__ = [
    "ACROBOT_ID",
    "CLASSIC_IDS",
    "MOUNTAIN_CAR_ID",
    "TARGET_KWARGS",
    "AcrobotDynamics",
    "AcrobotPumpingPolicy",
    "MountainCarDynamics",
    "MountainCarPumpingPolicy",
    "ShiftedAcrobotEnv",
    "ShiftedMountainCarEnv",
    "make_source_dataset",
    "pumping_policy",
]

MOUNTAIN_CAR_ID = "shiftrl/MountainCarContinuous-v0"
"""Registered id of :class:`ShiftedMountainCarEnv` (999-step time limit, as ``MountainCarContinuous-v0``)."""

ACROBOT_ID = "shiftrl/Acrobot-v0"
"""Registered id of :class:`ShiftedAcrobotEnv` (500-step time limit, as ``Acrobot-v1``)."""

CLASSIC_IDS: tuple[str, ...] = (MOUNTAIN_CAR_ID, ACROBOT_ID)
"""The ids :func:`make_source_dataset` has a heuristic controller for."""

TARGET_KWARGS: dict[str, dict[str, float]] = {MOUNTAIN_CAR_ID: {"power": 0.0006}, ACROBOT_ID: {"link_mass_2": 2.0}}
"""The development tasks' targets (the source is each id's defaults): 40% of the engine power, a second link of
twice the mass. docs/method.md says why these values."""


def _check_fields(config: Any) -> None:
    for name, value in asdict(config).items():
        object.__setattr__(config, name, positive_number(name, value))


@dataclass(frozen=True)
class MountainCarDynamics:
    """The engine constant of the continuous MountainCar (default: Gymnasium's)."""

    power: float = 0.0015
    """Velocity change per step at full throttle (``Continuous_MountainCarEnv.power``); less power, more swings."""

    def __post_init__(self) -> None:
        _check_fields(self)


@dataclass(frozen=True)
class AcrobotDynamics:
    """The constants Acrobot's equations of motion read (defaults: Gymnasium's ``AcrobotEnv`` class constants)."""

    link_mass_1: float = 1.0
    """Mass of the first (upper, unactuated-joint) link [kg] (``LINK_MASS_1``)."""
    link_mass_2: float = 1.0
    """Mass of the second link [kg] (``LINK_MASS_2``)."""
    link_length_1: float = 1.0
    """Length of the first link [m] (``LINK_LENGTH_1``): where the second link hangs from."""
    link_com_pos_1: float = 0.5
    """Distance of the first link's centre of mass from the fixed joint [m] (``LINK_COM_POS_1``)."""
    link_com_pos_2: float = 0.5
    """Distance of the second link's centre of mass from the actuated joint [m] (``LINK_COM_POS_2``)."""
    link_moi: float = 1.0
    """Moment of inertia of each link about its centre of mass (``LINK_MOI``; Gymnasium gives both links one)."""

    def __post_init__(self) -> None:
        _check_fields(self)


class ShiftedMountainCarEnv(Continuous_MountainCarEnv):
    """Gymnasium's ``Continuous_MountainCarEnv`` with the engine ``power`` a validated keyword argument."""

    def __init__(self, render_mode: str | None = None, power: float = 0.0015) -> None:
        dynamics = MountainCarDynamics(power=power)  # validated before Gymnasium builds anything
        super().__init__(render_mode=render_mode)
        self.dynamics = dynamics
        self.power = dynamics.power


class ShiftedAcrobotEnv(AcrobotEnv):
    """Gymnasium's ``AcrobotEnv`` with the constants of its dynamics validated keyword arguments."""

    def __init__(
        self,
        render_mode: str | None = None,
        link_mass_1: float = 1.0,
        link_mass_2: float = 1.0,
        link_length_1: float = 1.0,
        link_com_pos_1: float = 0.5,
        link_com_pos_2: float = 0.5,
        link_moi: float = 1.0,
    ) -> None:
        dynamics = AcrobotDynamics(
            link_mass_1=link_mass_1,
            link_mass_2=link_mass_2,
            link_length_1=link_length_1,
            link_com_pos_1=link_com_pos_1,
            link_com_pos_2=link_com_pos_2,
            link_moi=link_moi,
        )
        super().__init__(render_mode=render_mode)
        self.dynamics = dynamics
        # Instance attributes shadow the class constants that _dsdt reads as self.LINK_*.
        self.LINK_MASS_1 = dynamics.link_mass_1
        self.LINK_MASS_2 = dynamics.link_mass_2
        self.LINK_LENGTH_1 = dynamics.link_length_1
        self.LINK_COM_POS_1 = dynamics.link_com_pos_1
        self.LINK_COM_POS_2 = dynamics.link_com_pos_2
        self.LINK_MOI = dynamics.link_moi


# ---------------------------------------------------------------------------------------- heuristic policies
def _check_epsilon(owner: str, epsilon: float, rng: np.random.Generator | None) -> float:
    if isinstance(epsilon, bool) or not isinstance(epsilon, int | float) or not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"{owner}.epsilon: expected a number in [0, 1], got {epsilon!r}")
    if epsilon > 0.0 and rng is None:
        raise ValueError(f"{owner}.rng: epsilon > 0 needs an explicit generator, got None")
    return float(epsilon)


def _batch(owner: str, observations: NDArray[Any], dim: int) -> NDArray[Any]:
    obs = np.asarray(observations)
    if obs.ndim != 2 or obs.shape[1] != dim:
        raise ValueError(f"{owner}: expected observations of shape (B, {dim}), got {obs.shape}")
    return obs


class MountainCarPumpingPolicy:
    """Full throttle in the direction of the velocity (``a = +1`` if ``v ≥ 0`` else ``−1``): every step adds the
    most energy an action can, so each swing climbs higher. With probability ``epsilon`` an action is instead
    uniform in [−1, 1], from the explicit ``rng``."""

    def __init__(self, epsilon: float = 0.0, rng: np.random.Generator | None = None) -> None:
        self.epsilon = _check_epsilon("MountainCarPumpingPolicy", epsilon, rng)
        self.rng = rng

    def reseed(self, rng: np.random.Generator) -> None:
        """Draw from ``rng`` from now on."""
        self.rng = rng

    def __call__(self, observations: NDArray[Any]) -> NDArray[np.float32]:
        obs = _batch("MountainCarPumpingPolicy", observations, 2)
        actions = np.where(obs[:, 1] >= 0.0, 1.0, -1.0)
        if self.epsilon > 0.0:
            assert self.rng is not None
            explore = self.rng.random(len(obs)) < self.epsilon
            actions = np.where(explore, self.rng.uniform(-1.0, 1.0, size=len(obs)), actions)
        return actions.astype(np.float32)[:, None]


class AcrobotPumpingPolicy:
    """Torque in the direction of the actuated joint's velocity (action 2, +1 N·m, if ``dθ2 > 0``, else action 0,
    −1 N·m): the motor's power τ·dθ2 is then never negative, so the swing gains energy every step. With
    probability ``epsilon`` an action is instead uniform over {0, 1, 2}, from the explicit ``rng``."""

    def __init__(self, epsilon: float = 0.0, rng: np.random.Generator | None = None) -> None:
        self.epsilon = _check_epsilon("AcrobotPumpingPolicy", epsilon, rng)
        self.rng = rng

    def reseed(self, rng: np.random.Generator) -> None:
        """Draw from ``rng`` from now on."""
        self.rng = rng

    def __call__(self, observations: NDArray[Any]) -> NDArray[np.int64]:
        obs = _batch("AcrobotPumpingPolicy", observations, 6)
        actions = np.where(obs[:, 5] > 0.0, 2, 0).astype(np.int64)
        if self.epsilon > 0.0:
            assert self.rng is not None
            explore = self.rng.random(len(obs)) < self.epsilon
            actions = np.where(explore, self.rng.integers(0, 3, size=len(obs), dtype=np.int64), actions)
        return actions


def pumping_policy(env_id: str, epsilon: float, rng: np.random.Generator | None) -> Policy:
    """The heuristic controller of ``env_id`` (one of :data:`CLASSIC_IDS`)."""
    if env_id == MOUNTAIN_CAR_ID:
        return MountainCarPumpingPolicy(epsilon, rng)
    if env_id == ACROBOT_ID:
        return AcrobotPumpingPolicy(epsilon, rng)
    raise ValueError(f"env_id: expected one of {', '.join(CLASSIC_IDS)}, got {env_id!r}")


def make_source_dataset(
    env_id: str, n: int, epsilon: float = 0.1, seed: int = 0, **env_kwargs: Any
) -> TransitionDataset:
    """``n`` transitions of the ε-noisy pumping controller in ``gym.make(env_id, **env_kwargs)``.

    The same arguments give the same dataset: the env's resets and the policy's draws come from two generators
    spawned from ``seed``.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    import shiftrl.envs  # noqa: F401 — registers the ids (a no-op once imported)

    rng_env, rng_policy = (np.random.default_rng(s) for s in np.random.SeedSequence([seed, 0xC1A5]).spawn(2))
    policy = pumping_policy(env_id, epsilon, rng_policy)
    env = gym.make(env_id, **env_kwargs)
    try:
        return collect(env, policy, n, rng_env, info_keys=())
    finally:
        env.close()
