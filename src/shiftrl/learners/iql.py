"""IQL (Kostrikov et al. 2022) for discrete and continuous actions — the second offline learner.

IQL never queries Q at actions outside the data, which makes it a useful contrast to AWAC (whose critic evaluates
the current policy):

- value:  V ← argmin E[L_τ(min_e Q̄_e(s, a) − V(s))], the τ-expectile of Q over the data actions (τ → 1: max);
- critic: Q_e ← argmin E[(Q_e(s, a) − (r + γ·(1 − term)·V(s')))²];
- actor:  max E[w·log π(a|s)], w = min(exp(β·(min_e Q̄_e(s, a) − V(s))), max_weight) (advantage-weighted regression).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
import torch

from shiftrl.config import added_field
from shiftrl.learners._checks import check_common, check_options, check_range
from shiftrl.learners.common import Batch, LearnerBase
from shiftrl.learners.losses import (
    AdvantageNormalisation,
    advantage_weights,
    atanh_clipped,
    categorical_entropy,
    ensemble_mse,
    expectile_loss,
    normalise_advantages,
    tanh_gaussian_log_prob,
    td_target,
    weighted_nll,
)
from shiftrl.learners.networks import MLP, CategoricalPolicy, TanhGaussianPolicy, softmax_policy

__all__ = ["IQLConfig", "IQLLearner"]


@dataclass(frozen=True)
class IQLConfig:
    """IQL hyper-parameters (defaults: the IQL paper's locomotion settings, on the paper's 2×256 networks).

    Policy weights are the raw exp(β·A) capped at ``max_weight`` (IQL's own choice: A = Q̄ − V is centred by
    construction of the expectile value, so it needs no batch normalisation; the cap stops a few large
    advantages from turning the regression into an argmax over a handful of transitions).
    """

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor, the value network and every critic (ReLU)."""
    gamma: float = 0.99
    """Discount factor γ of the critic target."""
    expectile: float = 0.7
    """Expectile τ of the value loss, in (0.5, 1): 0.5 is the behaviour value (SARSA), → 1 approaches max_a Q."""
    beta: float = 3.0
    """Inverse temperature β of the policy weights exp(β·A); larger is greedier."""
    max_weight: float = 100.0
    """Cap on every policy weight exp(β·A)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the policy."""
    critic_lr: float = 3e-4
    """Adam learning rate of the Q networks."""
    value_lr: float = 3e-4
    """Adam learning rate of the value network V."""
    tau: float = 0.005
    """Polyak rate of the target critics: Q̄ ← (1 − τ)·Q̄ + τ·Q after every update."""
    batch_size: int = 256
    """Transitions per update (sampled with replacement by ``fit``)."""
    n_critics: int = 2
    """Q networks in the ensemble (2 = twin Q); the value and policy targets use their minimum."""
    log_std_min: float = -5.0
    """Lower bound of the tanh-Gaussian policy's log standard deviation (continuous actions only)."""
    log_std_max: float = 2.0
    """Upper bound of the tanh-Gaussian policy's log standard deviation (continuous actions only)."""
    critic_layer_norm: bool = added_field(False)
    """LayerNorm after every hidden linear layer of every critic and of the value network V (Linear → LayerNorm →
    ReLU, per-member affine parameters), as in RLPD's and ReBRAC's critics. Why (their argument): normalised
    features bound how far Q can extrapolate beyond the data, which is meant to stop the critic's values from
    growing between iterations. Off: today's critics, bit for bit."""
    layer_norm_eps: float = added_field(1e-5)
    """The LayerNorm's ε (> 0, finite), added to the variance before the square root (``torch.nn.LayerNorm``'s
    default); used only with ``critic_layer_norm``."""
    actor_polyak: float | None = added_field(None)
    """Polyak rate τ_π in (0, 1] of an averaged actor copy π̄ ← (1 − τ_π)·π̄ + τ_π·π after every update; π̄ then acts
    (``act``, ``as_policy``: evaluation and collection) and is saved with the learner, while π keeps training.
    Why: a weighted regression actor can jump between modes from one iteration to the next; the average
    smooths those jumps. None: the trained actor acts (τ_π = 1 acts with a copy equal to it)."""
    observation_normalisation: Literal["none", "dataset"] = added_field("none")
    """``"dataset"``: standardise observations and next observations (s − mean)/std inside the learner, for
    training and acting (``act`` takes raw observations), with the per-feature mean and std of the observations
    given to the *first* ``fit`` (std floored: :func:`~shiftrl.learners.losses.observation_statistics`), fixed
    afterwards so that later fits on grown data do not shift the inputs under the trained networks; stored in
    ``state_dict``. Why: features of very different scales (MuJoCo velocities against angles) share one first
    layer. ``"none"``: raw observations, as before."""
    advantage_normalisation: AdvantageNormalisation = added_field("none")
    """``"std"``: divide each batch's advantages by their batch standard deviation (floored, detached:
    :func:`~shiftrl.learners.losses.normalise_advantages`) before the temperature, so that 1/β is in units of
    the batch's advantage spread instead of reward units and one value can serve benchmarks of different reward
    scales. ``"none"``: advantages in reward units, as before."""
    actor_lr_schedule: Literal["constant", "cosine"] = added_field("constant")
    """``"cosine"``: the actor's learning rate decays as actor_lr·½(1 + cos(π·min(t, T)/T)) over the learner's
    update count t (which carries over between ``fit`` calls and is saved in ``state_dict``), T =
    ``actor_lr_schedule_steps``, and stays 0 after T — IQL's reference implementation
    (``optax.cosine_decay_schedule``). ``"constant"``: actor_lr throughout, as before."""
    actor_lr_schedule_steps: int = added_field(1_000_000)
    """Horizon T (updates, > 0) of the cosine actor learning-rate schedule; ignored with ``"constant"``. The
    default is the reference's (its 10⁶ training steps); set it to the run's total number of updates, which the
    learner cannot know. A positive default, not "unset", so that ``--set`` overrides work in either order."""

    def __post_init__(self) -> None:
        check_common(self)
        check_options(self)
        check_range("expectile", self.expectile, 0.0, 1.0, True, True)
        check_range("beta", self.beta, 0.0, float("inf"), True, True)
        check_range("max_weight", self.max_weight, 0.0, float("inf"), True, True)
        check_range("value_lr", self.value_lr, 0.0, float("inf"), True, True)


class IQLLearner(LearnerBase):
    """IQL; the discrete (categorical) or continuous (tanh-Gaussian) variant is chosen from ``action_space``."""

    algorithm: ClassVar[str] = "iql"
    config: IQLConfig

    def __init__(
        self,
        observation_space: gym.spaces.Space[Any],
        action_space: gym.spaces.Space[Any],
        config: IQLConfig | None = None,
        seed: int = 0,
    ) -> None:
        cfg = IQLConfig() if config is None else config
        if not isinstance(cfg, IQLConfig):
            raise TypeError(f"config: expected IQLConfig, got {type(cfg).__name__}")
        super().__init__(observation_space, action_space, cfg, seed)

    def _build(self) -> None:
        self._build_actor_critics()
        self.value = MLP(self.obs_dim, self.config.hidden_sizes, 1, self._layer_norm_eps())
        self._networks["value"] = self.value

    def _param_groups(self) -> list[dict[str, Any]]:
        return [
            {"params": list(self.actor.parameters()), "lr": self.config.actor_lr},
            {"params": list(self.critic.parameters()), "lr": self.config.critic_lr},
            {"params": list(self.value.parameters()), "lr": self.config.value_lr},
        ]

    def _polyak_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        return list(self.critic.parameters()), list(self.critic_target.parameters())

    def _losses(self, batch: Batch, with_metrics: bool = True) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg = self.config
        n = cfg.n_critics
        if self.spec.discrete:
            actions = self._discrete_index(batch.actions)
            b = actions.shape[0]
            index = actions.view(1, b, 1).expand(n, b, 1)
            q_data = self.critic(batch.observations).gather(2, index).squeeze(2)  # (E, B)
            with torch.no_grad():
                q_target = self.critic_target(batch.observations).gather(2, index).squeeze(2).amin(dim=0)  # (B,)
        else:
            obs = batch.observations.flatten(1)
            critic_in = torch.cat([obs, self._to_unit_actions(batch.actions)], dim=1)
            q_data = self.critic(critic_in).squeeze(2)
            with torch.no_grad():
                q_target = self.critic_target(critic_in).squeeze(2).amin(dim=0)

        with torch.no_grad():
            next_v = self.value(batch.next_observations).squeeze(1)
            target = td_target(batch.rewards, batch.terminations, next_v, cfg.gamma)
        critic_losses = ensemble_mse(q_data, target, batch.weights)

        v = self.value(batch.observations).squeeze(1)
        value_loss = expectile_loss(q_target - v, cfg.expectile)
        # exp(β·A) = exp(A/λ) with λ = 1/β; "none": IQL uses the raw, capped exponential.
        adv = normalise_advantages(q_target - v.detach(), cfg.advantage_normalisation)
        weights = advantage_weights(adv, 1.0 / cfg.beta, "none", cfg.max_weight)

        metrics: dict[str, torch.Tensor]
        if self.spec.discrete:
            assert isinstance(self.actor, CategoricalPolicy)
            probs, log_probs = softmax_policy(self.actor(batch.observations))
            actor_loss = weighted_nll(log_probs.gather(1, actions.unsqueeze(1)).squeeze(1), weights)
            extra = {"entropy": categorical_entropy(probs.detach(), log_probs.detach()).mean()}
        else:
            assert isinstance(self.actor, TanhGaussianPolicy)
            mean, log_std = self.actor(batch.observations)
            unit = self._to_unit_actions(batch.actions)
            actor_loss = weighted_nll(tanh_gaussian_log_prob(mean, log_std, atanh_clipped(unit)), weights)
            extra = {"log_std_mean": log_std.detach().mean()}

        metrics = {f"q{i + 1}_loss": critic_losses[i] for i in range(n)}
        metrics["value_loss"] = value_loss
        metrics["actor_loss"] = actor_loss
        metrics["q_mean"] = q_data.detach().mean()
        metrics["v_mean"] = v.detach().mean()
        metrics["weight_max"] = weights.max()
        metrics.update(extra)
        return critic_losses.sum() + value_loss + actor_loss, metrics

    def _act_tensor(self, obs: torch.Tensor, deterministic: bool, noise: np.random.Generator | None) -> torch.Tensor:
        return self.acting_actor.act(obs, deterministic, noise)
