"""Behaviour cloning: maximum likelihood of the data actions, max E[log π(a|s)] — the learner of method ``bc``.

The actor of AWAC with every weight 1 and no critic: a categorical policy for discrete actions, a tanh-Gaussian
one for continuous actions, fitted by :func:`shiftrl.learners.losses.weighted_nll` with w = 1. It is what the
source data alone give, with no reward, no value estimate and no correction. :meth:`BCConfig.of` takes the actor
settings (network sizes, learning rate, batch size, log-std bounds) from the configured offline learner's config,
so ``bc`` and the other methods of a comparison train the same actor network with the same budget.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from shiftrl.learners._checks import check_hidden, check_range
from shiftrl.learners.common import Batch, LearnerBase
from shiftrl.learners.losses import atanh_clipped, categorical_entropy, tanh_gaussian_log_prob, weighted_nll
from shiftrl.learners.networks import CategoricalPolicy, TanhGaussianPolicy, softmax_policy

__all__ = ["BCConfig", "BCLearner"]


@dataclass(frozen=True)
class BCConfig:
    """Behaviour-cloning hyper-parameters: the actor's part of an actor-critic config (defaults: AWAC's)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor (ReLU)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the policy."""
    batch_size: int = 256
    """Transitions per update (sampled with replacement by ``fit``)."""
    log_std_min: float = -5.0
    """Lower bound of the tanh-Gaussian policy's log standard deviation (continuous actions only)."""
    log_std_max: float = 2.0
    """Upper bound of the tanh-Gaussian policy's log standard deviation (continuous actions only)."""

    def __post_init__(self) -> None:
        check_hidden(self.hidden_sizes)
        check_range("actor_lr", self.actor_lr, 0.0, float("inf"), True, True)
        if isinstance(self.batch_size, bool) or not isinstance(self.batch_size, int) or self.batch_size <= 0:
            raise ValueError(f"batch_size: expected a positive int, got {self.batch_size!r}")
        if not (self.log_std_min < self.log_std_max):
            raise ValueError(f"log_std_min: must be below log_std_max ({self.log_std_max}), got {self.log_std_min}")

    @classmethod
    def of(cls, learner_config: Any) -> BCConfig:
        """The actor settings of an offline learner's config (``AWACConfig``, ``IQLConfig``): same network, same
        learning rate, same batch size, same log-std bounds."""
        return cls(
            hidden_sizes=tuple(learner_config.hidden_sizes),
            actor_lr=float(learner_config.actor_lr),
            batch_size=int(learner_config.batch_size),
            log_std_min=float(learner_config.log_std_min),
            log_std_max=float(learner_config.log_std_max),
        )


class BCLearner(LearnerBase):
    """Behaviour cloning; the discrete (categorical) or continuous (tanh-Gaussian) actor is chosen from
    ``action_space``. The same :class:`~shiftrl.learners.OfflineLearner` protocol as AWAC and IQL; its only
    network is ``actor``, built first under the seed as theirs is, so it starts from their actor's weights."""

    algorithm: ClassVar[str] = "bc"
    config: BCConfig

    def __init__(
        self,
        observation_space: gym.spaces.Space[Any],
        action_space: gym.spaces.Space[Any],
        config: BCConfig | None = None,
        seed: int = 0,
    ) -> None:
        cfg = BCConfig() if config is None else config
        if not isinstance(cfg, BCConfig):
            raise TypeError(f"config: expected BCConfig, got {type(cfg).__name__}")
        super().__init__(observation_space, action_space, cfg, seed)

    def _build(self) -> None:
        cfg, spec = self.config, self.spec
        if spec.discrete:
            self.actor: CategoricalPolicy | TanhGaussianPolicy = CategoricalPolicy(
                self.obs_dim, spec.n_actions, cfg.hidden_sizes
            )
        else:
            self.actor = TanhGaussianPolicy(
                self.obs_dim, spec.act_dim, cfg.hidden_sizes, cfg.log_std_min, cfg.log_std_max
            )
        self._networks["actor"] = self.actor

    def _param_groups(self) -> list[dict[str, Any]]:
        return [{"params": list(self.actor.parameters()), "lr": self.config.actor_lr}]

    def _polyak_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        return [], []  # no target network

    def _losses(self, batch: Batch, metrics: bool = True) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        named: dict[str, torch.Tensor] = {}
        if self.spec.discrete:
            assert isinstance(self.actor, CategoricalPolicy)
            actions = self._discrete_index(batch.actions)
            probs, log_probs = softmax_policy(self.actor(batch.observations))
            log_prob = log_probs.gather(1, actions.unsqueeze(1)).squeeze(1)
            if metrics:
                named["entropy"] = categorical_entropy(probs.detach(), log_probs.detach()).mean()
        else:
            assert isinstance(self.actor, TanhGaussianPolicy)
            mean, log_std = self.actor(batch.observations.flatten(1))
            log_prob = tanh_gaussian_log_prob(mean, log_std, atanh_clipped(self._to_unit_actions(batch.actions)))
            if metrics:
                named["log_std_mean"] = log_std.detach().mean()
        # Maximum likelihood: AWAC's actor loss with every weight 1 (the data's rewards and weights are unused).
        actor_loss = weighted_nll(log_prob, torch.ones_like(log_prob))
        if not metrics:
            return actor_loss, {}
        return actor_loss, {"actor_loss": actor_loss, **named}

    def _act_tensor(self, obs: torch.Tensor, deterministic: bool, noise: np.random.Generator | None) -> torch.Tensor:
        return self.actor.act(obs, deterministic, noise)
