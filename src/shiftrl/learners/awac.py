"""AWAC (Nair et al. 2020) for discrete and continuous actions — the paper's offline learner (Alg. 2 line 7).

Critic: an ensemble of ``n_critics`` Q networks (twin by default) regressed on
y = r + γ·(1 − term)·E_{a'~π(·|s')} min_e Q̄_e(s', a'), with Polyak-averaged targets Q̄. Discrete actions use the
exact expectation Σ_a' π(a'|s') min_e Q̄_e(s', a'); continuous actions use one reparameterised sample.

Actor: weighted maximum likelihood of the data actions, max E[w·log π(a|s)] with
w ∝ exp(A(s, a)/λ) and A(s, a) = min_e Q_e(s, a) − V(s), V(s) = Σ_a π(a|s) min_e Q_e(s, a) (discrete, exact) or
min_e Q_e(s, ã), ã ~ π(·|s) (continuous, one sample). Discrete policy: categorical; continuous: tanh-Gaussian.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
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
    WeightNormalisation,
    advantage_weights,
    atanh_clipped,
    categorical_entropy,
    clip_to_return_bounds,
    ensemble_mse,
    expected_value,
    normalise_advantages,
    tanh_gaussian_log_prob,
    td_target,
    weighted_nll,
)
from shiftrl.learners.networks import CategoricalPolicy, TanhGaussianPolicy, softmax_policy, tabular_index

__all__ = ["AWACConfig", "AWACLearner"]


@dataclass(frozen=True)
class AWACConfig:
    """AWAC hyper-parameters (defaults: the paper's 2×256 ReLU networks; learning rates and τ as in d3rlpy/rlkit).

    Advantage weights: w = B·softmax_batch(A/λ), capped at ``max_weight``. Why batch normalisation: exp(A/λ)
    on its own overflows or vanishes as soon as |A|/λ is large (Q scales with the reward scale and the horizon
    1/(1 − γ)), and its mean drifts over training, which silently rescales the actor's learning rate. The batch
    softmax is exactly exp(A/λ) divided by its batch mean — the same *relative* weights within a batch, so the
    actor still moves towards π ∝ β·exp(A/λ), only with a per-batch step-size factor — but computed with
    log-sum-exp (never overflows, shift-invariant in A) and with mean 1, so the actor's step size does not depend
    on λ or the reward scale (this is rlkit's and d3rlpy's default). The cap (``max_weight``; weights have mean 1,
    so it limits one transition to max_weight/B of a batch) stops a single over-estimated Q value from
    dominating a step. Set ``weight_normalisation="none"`` for the raw exp(A/λ)
    (then computed as exp(min(A/λ, log max_weight))).
    """

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of every critic (ReLU)."""
    gamma: float = 0.99
    """Discount factor γ of the critic target."""
    lam: float = 1.0
    """Temperature λ of the advantage weights exp(A/λ): smaller is greedier (→ argmax Q), larger closer to behaviour
    cloning. Only A/λ matters; with ``advantage_normalisation="std"`` (the default) A is in units of its batch
    standard deviation, so one λ serves every reward scale (docs/method.md, "The learner's defaults"). Before
    the default changed (2026-12-22) A was in reward units and λ was 0.1 here, on highway and in
    ``shiftrl transfer``, and 1.0 in the gridworld and MuJoCo presets."""
    weight_normalisation: WeightNormalisation = "batch"
    """``"batch"``: w = B·softmax(A/λ) over the batch (mean 1); ``"none"``: w = exp(A/λ). See the class docstring."""
    max_weight: float | None = 100.0
    """Cap on every advantage weight (None: no cap); with ``"batch"`` it bounds one transition's share of a batch."""
    actor_lr: float = 3e-4
    """Adam learning rate of the policy."""
    critic_lr: float = 3e-4
    """Adam learning rate of the Q networks."""
    tau: float = 0.005
    """Polyak rate of the target critics: Q̄ ← (1 − τ)·Q̄ + τ·Q after every update."""
    batch_size: int = 256
    """Transitions per update (sampled with replacement by ``fit``)."""
    n_critics: int = 2
    """Q networks in the ensemble (2 = twin Q); targets and advantages use their minimum."""
    value_clip: bool = False
    """Clamp the critic's bootstrap value V(s') to [min(0, r_min)/(1 − γ), max(0, r_max)/(1 − γ)], the range of
    every discounted return of the rewards seen in training so far (running min/max over the batches). Off: the
    critic target as in AWAC. Why: on data that mix two domains the greedy policy's E_π Q̄(s', ·) can rest on
    over-estimated actions and the critic grows without bound — highway's filtered source + target data drove the
    mean Q to 260–1,156 against a bound of 100 (docs/method.md, "The learner's critic on mixed-domain data"); the
    clamp cannot fix a wrong ranking of actions, only stop the runaway."""
    tabular_inputs: bool = False
    """Discrete actions and one-hot observations (a tabular state, e.g. a gridworld cell): evaluate actor and
    critics once per distinct state of a batch, the first layer as a row lookup. The same networks, losses and
    gradients, summed in another order, so results agree with the dense path up to float rounding, not bit for
    bit; 1.36× as many updates per second on the paper layout's 100 cells, 1.32× on maze's 144 (bench/tabular.py).
    Data that are not all one-hot use the dense path. Off by default so that records made before it rerun
    byte-identically; the gridworld presets turn it on."""
    log_std_min: float = -5.0
    """Lower bound of the tanh-Gaussian policy's log standard deviation (continuous actions only)."""
    log_std_max: float = 2.0
    """Upper bound of the tanh-Gaussian policy's log standard deviation (continuous actions only)."""
    critic_layer_norm: bool = added_field(True, legacy=False)
    """LayerNorm after every hidden linear layer of every critic (Linear → LayerNorm → ReLU, per-member
    affine parameters), as in RLPD's and ReBRAC's critics. Why (their argument): normalised features bound how far
    Q can extrapolate beyond the data, which is meant to stop the critic's values from growing between iterations.
    On by default since 2026-12-22 (docs/method.md, "The learner's defaults"); off: the critics before, bit for
    bit."""
    layer_norm_eps: float = added_field(1e-5)
    """The LayerNorm's ε (> 0, finite), added to the variance before the square root (``torch.nn.LayerNorm``'s
    default); used only with ``critic_layer_norm``."""
    actor_polyak: float | None = added_field(0.005, legacy=None)
    """Polyak rate τ_π in (0, 1] of an averaged actor copy π̄ ← (1 − τ_π)·π̄ + τ_π·π after every update; π̄ then acts
    (``act``, ``as_policy``: evaluation and collection) and is saved with the learner, while π keeps training.
    Why: a weighted regression actor can jump between modes from one iteration to the next; the average
    smooths those jumps. Default 0.005 (the critics' τ) since 2026-12-22; None: the trained actor acts, as
    before (τ_π = 1 acts with a copy equal to it)."""
    observation_normalisation: Literal["none", "dataset"] = added_field("none")
    """``"dataset"``: standardise observations and next observations (s − mean)/std inside the learner, for
    training and acting (``act`` takes raw observations), with the per-feature mean and std of the observations
    given to the *first* ``fit`` (std floored: :func:`~shiftrl.learners.losses.observation_statistics`), fixed
    afterwards so that later fits on grown data do not shift the inputs under the trained networks; stored in
    ``state_dict``. Why: features of very different scales (MuJoCo velocities against angles) share one first
    layer. ``"none"``: raw observations, as before. Not with
    ``tabular_inputs``: the one-hot lookup needs the raw one-hot rows (rejected, not silently ignored)."""
    advantage_normalisation: AdvantageNormalisation = added_field("std", legacy="none")
    """``"std"``: divide each batch's advantages by their batch standard deviation (floored, detached:
    :func:`~shiftrl.learners.losses.normalise_advantages`) before the temperature, so that λ is in units of
    the batch's advantage spread instead of reward units and one value can serve benchmarks of different reward
    scales; the default since 2026-12-22. ``"none"``: advantages in reward units, as before."""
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
        if self.tabular_inputs and self.observation_normalisation == "dataset":
            raise ValueError(
                "observation_normalisation: 'dataset' standardises the one-hot rows that tabular_inputs=True looks "
                "up by position; expected 'none' with tabular_inputs, got 'dataset'"
            )
        check_range("lam", self.lam, 0.0, float("inf"), True, True)
        if self.weight_normalisation not in ("batch", "none"):
            raise ValueError(f"weight_normalisation: expected 'batch' or 'none', got {self.weight_normalisation!r}")
        if self.max_weight is not None:
            check_range("max_weight", self.max_weight, 0.0, float("inf"), True, True)


class AWACLearner(LearnerBase):
    """AWAC; the discrete (categorical) or continuous (tanh-Gaussian) variant is chosen from ``action_space``."""

    algorithm: ClassVar[str] = "awac"
    config: AWACConfig

    def __init__(
        self,
        observation_space: gym.spaces.Space[Any],
        action_space: gym.spaces.Space[Any],
        config: AWACConfig | None = None,
        seed: int = 0,
    ) -> None:
        cfg = AWACConfig() if config is None else config
        if not isinstance(cfg, AWACConfig):
            raise TypeError(f"config: expected AWACConfig, got {type(cfg).__name__}")
        super().__init__(observation_space, action_space, cfg, seed)

    def _build(self) -> None:
        self._build_actor_critics()
        # Running reward range of the training batches (for ``value_clip``): empty until the first batch.
        self._reward_min = torch.tensor(math.inf)
        self._reward_max = torch.tensor(-math.inf)

    def _bootstrap(self, next_values: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """V(s') for the critic target: as is, or clamped to the return bounds (``value_clip``)."""
        if not self.config.value_clip:
            return next_values
        # Tensors, not floats: no device sync per update. The range only widens, so it is the training data's.
        self._reward_min = torch.minimum(self._reward_min, rewards.min())
        self._reward_max = torch.maximum(self._reward_max, rewards.max())
        return clip_to_return_bounds(next_values, self._reward_min, self._reward_max, self.config.gamma)

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state["reward_range"] = [float(self._reward_min), float(self._reward_max)]
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        super().load_state_dict(state)
        lo, hi = state.get("reward_range", (math.inf, -math.inf))  # checkpoints before value_clip have none
        self._reward_min, self._reward_max = torch.tensor(float(lo)), torch.tensor(float(hi))

    def _param_groups(self) -> list[dict[str, Any]]:
        return [
            {"params": list(self.actor.parameters()), "lr": self.config.actor_lr},
            {"params": list(self.critic.parameters()), "lr": self.config.critic_lr},
        ]

    def _uses_tabular_inputs(self) -> bool:
        return self.spec.discrete and self.config.tabular_inputs

    def _polyak_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        return list(self.critic.parameters()), list(self.critic_target.parameters())

    def _losses(self, batch: Batch, metrics: bool = True) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        if self.spec.discrete:
            return self._losses_discrete(batch, metrics)
        return self._losses_continuous(batch)

    def _weights(self, advantages: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        scaled = normalise_advantages(advantages, cfg.advantage_normalisation)
        return advantage_weights(scaled, cfg.lam, cfg.weight_normalisation, cfg.max_weight)

    def _losses_discrete(self, batch: Batch, metrics: bool = True) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        assert isinstance(self.actor, CategoricalPolicy)
        cfg = self.config
        actions = self._discrete_index(batch.actions)
        n, b = cfg.n_critics, actions.shape[0]
        here = there = None  # TabularIndex of s and s' when the batch carries one-hot state ids
        if cfg.tabular_inputs and batch.observation_index is not None and batch.next_observation_index is not None:
            here, there = tabular_index(batch.observation_index), tabular_index(batch.next_observation_index)
        q_all = self.critic(batch.observations, tabular=here)  # (E, B, A)
        with torch.no_grad():
            next_probs, _ = softmax_policy(self.actor(batch.next_observations, tabular=there))
            q_next = self.critic_target(batch.next_observations, tabular=there).amin(dim=0)  # (B, A)
            next_v = self._bootstrap(expected_value(next_probs, q_next), batch.rewards)
            target = td_target(batch.rewards, batch.terminations, next_v, cfg.gamma)
        q_taken = q_all.gather(2, actions.view(1, b, 1).expand(n, b, 1)).squeeze(2)  # (E, B)
        critic_losses = ensemble_mse(q_taken, target, batch.weights)  # (E,)

        probs, log_probs = softmax_policy(self.actor(batch.observations, tabular=here))
        with torch.no_grad():
            q_min = q_all.detach().amin(dim=0)  # (B, A)
            adv = q_min.gather(1, actions.unsqueeze(1)).squeeze(1) - expected_value(probs.detach(), q_min)
            weights = self._weights(adv)
        actor_loss = weighted_nll(log_probs.gather(1, actions.unsqueeze(1)).squeeze(1), weights)
        total = critic_losses.sum() + actor_loss
        if not metrics:
            return total, {}

        named = {f"q{i + 1}_loss": critic_losses[i] for i in range(n)}
        named["actor_loss"] = actor_loss
        named["q_mean"] = q_taken.detach().mean()
        named["weight_max"] = weights.max()
        named["entropy"] = categorical_entropy(probs.detach(), log_probs.detach()).mean()
        return total, named

    def _losses_continuous(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        assert isinstance(self.actor, TanhGaussianPolicy)
        cfg = self.config
        obs = batch.observations.flatten(1)
        next_obs = batch.next_observations.flatten(1)
        unit_actions = self._to_unit_actions(batch.actions)
        noise = torch.randn((2, *unit_actions.shape), generator=self._generator)  # (2, B, D): s' and s samples

        q_data = self.critic(torch.cat([obs, unit_actions], dim=1)).squeeze(2)  # (E, B)
        with torch.no_grad():
            mean_n, log_std_n = self.actor(next_obs)
            next_actions = torch.tanh(mean_n + log_std_n.exp() * noise[0])
            q_next = self.critic_target(torch.cat([next_obs, next_actions], dim=1)).squeeze(2).amin(dim=0)
            target = td_target(batch.rewards, batch.terminations, self._bootstrap(q_next, batch.rewards), cfg.gamma)
        critic_losses = ensemble_mse(q_data, target, batch.weights)

        mean, log_std = self.actor(obs)
        log_prob = tanh_gaussian_log_prob(mean, log_std, atanh_clipped(unit_actions))
        with torch.no_grad():
            policy_actions = torch.tanh(mean + log_std.exp() * noise[1])
            v = self.critic(torch.cat([obs, policy_actions], dim=1)).squeeze(2).amin(dim=0)
            weights = self._weights(q_data.detach().amin(dim=0) - v)
        actor_loss = weighted_nll(log_prob, weights)

        metrics = {f"q{i + 1}_loss": critic_losses[i] for i in range(cfg.n_critics)}
        metrics["actor_loss"] = actor_loss
        metrics["q_mean"] = q_data.detach().mean()
        metrics["weight_max"] = weights.max()
        metrics["log_std_mean"] = log_std.detach().mean()
        return critic_losses.sum() + actor_loss, metrics

    def _act_tensor(self, obs: torch.Tensor, deterministic: bool, noise: np.random.Generator | None) -> torch.Tensor:
        return self.acting_actor.act(obs, deterministic, noise)

    def q_values(self, observations: np.ndarray) -> np.ndarray:
        """min_e Q_e(s, ·) for a batch (discrete only): float32 ``(B, n_actions)`` — handy for inspection."""
        if not self.spec.discrete:
            raise ValueError("AWACLearner.q_values: only defined for discrete actions")
        with torch.no_grad():
            q: np.ndarray = self.critic(self._obs_tensor(observations)).amin(dim=0).numpy()
        return q
