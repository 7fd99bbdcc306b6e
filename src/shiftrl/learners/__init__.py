"""Offline and online learners: AWAC (the paper's), IQL (a second offline method), behaviour cloning (method
``bc``'s, :class:`BCLearner`) and SAC (source data).

Algorithm 2 line 7 updates the policy "with any offline RL method": :func:`make_learner` builds one by name from
the environment's spaces (discrete or continuous variant chosen from ``action_space``); every learner follows the
:class:`OfflineLearner` protocol. :func:`train_online` runs SAC in a source environment and returns the agent
together with every transition it saw.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from shiftrl.learners.awac import AWACConfig, AWACLearner
from shiftrl.learners.bc import BCConfig, BCLearner
from shiftrl.learners.common import Batch, LearnerBase, OfflineLearner, TensorData
from shiftrl.learners.iql import IQLConfig, IQLLearner
from shiftrl.learners.sac import SACConfig, SACLearner, train_online

__all__ = [
    "CONFIGS",
    "LEARNERS",
    "AWACConfig",
    "AWACLearner",
    "BCConfig",
    "BCLearner",
    "Batch",
    "IQLConfig",
    "IQLLearner",
    "LearnerBase",
    "OfflineLearner",
    "SACConfig",
    "SACLearner",
    "TensorData",
    "make_learner",
    "train_online",
]

LEARNERS: dict[str, type[LearnerBase]] = {"awac": AWACLearner, "iql": IQLLearner}
"""Offline learners selectable by name (the transfer pipeline's ``learner`` choice). :class:`BCLearner` is not
one: it is method ``bc``'s, built from the selected learner's actor settings (:meth:`BCConfig.of`)."""

CONFIGS: dict[str, type] = {"awac": AWACConfig, "iql": IQLConfig}
"""The config class of each entry of :data:`LEARNERS`."""


def make_learner(
    name: str,
    observation_space: gym.spaces.Space[Any],
    action_space: gym.spaces.Space[Any],
    config: Any | None = None,
    seed: int = 0,
) -> OfflineLearner:
    """Build the offline learner ``name`` (``"awac"`` or ``"iql"``) for these spaces.

    ``config`` must be an instance of ``CONFIGS[name]`` (None: its defaults). Network initialisation depends on
    ``seed`` only.
    """
    if name not in LEARNERS:
        raise ValueError(f"make_learner: unknown learner {name!r}; valid names are {', '.join(sorted(LEARNERS))}")
    cls = LEARNERS[name]
    if config is not None and not isinstance(config, CONFIGS[name]):
        raise TypeError(f"make_learner: learner {name!r} takes a {CONFIGS[name].__name__}, got {type(config).__name__}")
    learner: OfflineLearner = cls(observation_space, action_space, config, seed)  # type: ignore[call-arg]
    return learner
