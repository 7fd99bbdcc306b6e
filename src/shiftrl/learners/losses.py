"""The learners' equations, one pure function each (tensors in, tensors out, no state).

Shapes: ``B`` batch, ``A`` discrete actions, ``D`` action dimension, ``E`` critic-ensemble members.
References: AWAC — Nair et al. 2020, "Accelerating Online RL with Offline Datasets"; IQL — Kostrikov et al.
2022, "Offline RL with Implicit Q-Learning"; SAC — Haarnoja et al. 2018 (continuous, automatic temperature) and
Christodoulou 2019, "Soft Actor-Critic for Discrete Action Settings".
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch.nn import functional as F

__all__ = [
    "ADVANTAGE_STD_FLOOR",
    "AdvantageNormalisation",
    "WeightNormalisation",
    "advantage_weights",
    "atanh_clipped",
    "categorical_entropy",
    "clip_to_return_bounds",
    "cosine_lr_factor",
    "ensemble_mse",
    "expected_value",
    "expectile_loss",
    "normalise_advantages",
    "observation_statistics",
    "sac_discrete_actor_loss",
    "soft_expected_value",
    "standardise",
    "tanh_gaussian_log_prob",
    "tanh_gaussian_sample",
    "td_target",
    "temperature_loss",
    "weighted_nll",
]

WeightNormalisation = Literal["batch", "none"]
"""How advantage weights are normalised: ``"batch"`` (B·softmax over the batch) or ``"none"`` (raw exp)."""

AdvantageNormalisation = Literal["none", "std"]
"""How advantages are scaled before the temperature: ``"none"`` (reward units) or ``"std"`` (batch spread)."""

ADVANTAGE_STD_FLOOR = 1e-6
"""Smallest batch standard deviation :func:`normalise_advantages` divides by (a batch of equal advantages has 0)."""

_LOG2 = math.log(2.0)


def td_target(
    rewards: torch.Tensor, terminations: torch.Tensor, next_values: torch.Tensor, gamma: float
) -> torch.Tensor:
    """One-step Bellman target y = r + γ·(1 − term)·V(s'), all ``(B,)``.

    Only a termination stops bootstrapping; a truncated transition (time limit) still bootstraps from V(s').
    """
    return rewards + gamma * (1.0 - terminations) * next_values


def clip_to_return_bounds(
    values: torch.Tensor, reward_min: torch.Tensor, reward_max: torch.Tensor, gamma: float
) -> torch.Tensor:
    """Clamp state values to the range every discounted return of bounded rewards lies in.

    With per-step rewards in [r_min, r_max] and γ < 1, any return Σ_t γ^t·r_t of an episode (which may terminate,
    after which every reward is 0) lies in [min(0, r_min)/(1 − γ), max(0, r_max)/(1 − γ)]; so does every true Q
    and V. ``values`` (any shape), ``reward_min`` and ``reward_max`` 0-d tensors. Used on the critic's bootstrap
    value V(s') by ``AWACConfig.value_clip``.
    """
    scale = 1.0 / (1.0 - gamma)
    lo = torch.clamp(reward_min, max=0.0) * scale
    hi = torch.clamp(reward_max, min=0.0) * scale
    return torch.clamp(values, lo, hi)


def expected_value(probs: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """V(s) = Σ_a π(a|s)·Q(s, a) — the exact policy value for discrete actions: ``(B, A), (..., B, A) -> (..., B)``.

    Used for the discrete AWAC critic target (E_{a'~π} Q(s', a')) and its advantage baseline.
    """
    return (probs * q).sum(dim=-1)


def soft_expected_value(
    probs: torch.Tensor, log_probs: torch.Tensor, q: torch.Tensor, alpha: torch.Tensor
) -> torch.Tensor:
    """Soft value V(s) = Σ_a π(a|s)·(Q(s, a) − α·log π(a|s)) (discrete SAC critic target): ``(B, A) -> (B,)``."""
    return (probs * (q - alpha * log_probs)).sum(dim=-1)


def categorical_entropy(probs: torch.Tensor, log_probs: torch.Tensor) -> torch.Tensor:
    """H(π(·|s)) = −Σ_a π(a|s)·log π(a|s): ``(B, A) -> (B,)``."""
    return -(probs * log_probs).sum(dim=-1)


def advantage_weights(
    advantages: torch.Tensor,
    lam: float,
    normalisation: WeightNormalisation = "batch",
    max_weight: float | None = None,
) -> torch.Tensor:
    """AWAC policy weights w ∝ exp(A(s, a)/λ): ``(B,) -> (B,)``.

    ``"batch"``: w = B·softmax(A/λ) over the batch (mean weight 1; computed with log-sum-exp, so it never
    overflows and is invariant to a constant shift of A). ``"none"``: w = exp(A/λ), computed as
    exp(min(A/λ, log max_weight)) so that it cannot overflow. ``max_weight`` (if given) then caps every weight.
    """
    scaled = advantages / lam
    if normalisation == "batch":
        weights = scaled.shape[0] * torch.softmax(scaled, dim=0)
    elif normalisation == "none":
        if max_weight is not None:
            scaled = scaled.clamp(max=math.log(max_weight))
        weights = scaled.exp()
    else:
        raise ValueError(f"advantage_weights: normalisation must be 'batch' or 'none', got {normalisation!r}")
    if max_weight is not None:
        weights = weights.clamp(max=max_weight)
    return weights


def normalise_advantages(
    advantages: torch.Tensor, normalisation: AdvantageNormalisation, floor: float = ADVANTAGE_STD_FLOOR
) -> torch.Tensor:
    """Scale-free advantages A / max(std_B(A), floor) (``"std"``) or A unchanged (``"none"``): ``(B,) -> (B,)``.

    ``"std"`` divides by the batch's population standard deviation (no centring: an advantage of 0 keeps weight
    exp(0) = 1 under IQL's raw exponential, and AWAC's batch softmax is shift-invariant anyway), so that the
    temperature that follows is in units of the batch's advantage spread instead of reward units. The floor keeps a
    batch of (nearly) equal advantages — e.g. a discrete policy that already puts all its mass on the data actions —
    from dividing by 0. The standard deviation is detached: the advantages are regression weights, and no gradient
    may flow through their scale into the critic.
    """
    if normalisation == "none":
        return advantages
    if normalisation == "std":
        spread = advantages.detach().std(dim=0, correction=0).clamp(min=floor)
        return advantages / spread
    raise ValueError(f"normalise_advantages: normalisation must be 'none' or 'std', got {normalisation!r}")


def cosine_lr_factor(step: int, horizon: int) -> float:
    """Cosine learning-rate decay factor ½·(1 + cos(π·min(step, horizon)/horizon)), in [0, 1].

    IQL's reference implementation decays the actor's learning rate this way (``optax.cosine_decay_schedule``
    with α = 0): update ``step`` (0-based) uses lr·factor, so the first update has the full rate, update
    ``horizon`` and every later one rate 0 (the clamp of the reference: the actor then stays where it is).
    """
    if horizon <= 0:
        raise ValueError(f"cosine_lr_factor: horizon must be positive, got {horizon}")
    if step < 0:
        raise ValueError(f"cosine_lr_factor: step must be >= 0, got {step}")
    return 0.5 * (1.0 + math.cos(math.pi * min(step, horizon) / horizon))


def observation_statistics(
    observations: torch.Tensor, relative_floor: float = 1e-3, absolute_floor: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-feature mean and floored standard deviation of ``(N, *obs_shape)`` observations: two ``obs_shape``.

    std_j = max(σ_j, relative_floor·max_k σ_k, absolute_floor), σ the population standard deviation (computed in
    float64, returned as float32). Why a floor: a feature that is constant in the data (a flag, a padded slot, a
    fixed body parameter) has σ = 0, and one that barely varies would turn a small change at acting time — exactly
    what a dynamics shift produces — into a huge network input; the relative floor bounds how much more any
    feature is amplified than the widest one, the absolute floor covers data where every feature is constant.
    """
    if observations.shape[0] == 0:
        raise ValueError("observation_statistics: no observations")
    flat = observations.double()
    mean = flat.mean(dim=0)
    std = flat.std(dim=0, correction=0)
    floor = max(relative_floor * float(std.max()), absolute_floor)
    return mean.float(), std.clamp(min=floor).float()


def standardise(observations: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """(s − mean) / std, broadcast over the batch: ``(B, *obs_shape), obs_shape, obs_shape -> (B, *obs_shape)``."""
    return (observations - mean) / std


def weighted_nll(log_probs: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Advantage-weighted regression loss −mean_B(w·log π(a|s)) (AWAC and IQL policy extraction): ``(B,) -> ()``.

    ``weights`` must be detached by the caller: they are targets, not something to optimise.
    """
    return -(weights * log_probs).mean()


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """IQL value loss L_τ(u) = mean |τ − 1[u < 0]|·u² of u = Q(s, a) − V(s): ``(B,) -> ()``."""
    weight = torch.where(diff < 0, 1.0 - expectile, expectile)
    return (weight * diff.square()).mean()


def ensemble_mse(q: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Per-member mean squared TD error mean_B w·(Q_e(s, a) − y)²: ``(E, B), (B,)[, (B,)] -> (E,)``.

    ``weights`` (None: every w = 1) weigh each transition's Bellman error, e.g. H2O's dynamics ratio on source
    transitions (:func:`shiftrl.correction_maths.dynamics_ratio_weights`)."""
    err = (q - target.unsqueeze(0)).square()
    if weights is None:  # the unweighted path as before, so that older records stay byte-identical
        return err.mean(dim=1)
    return (err * weights.unsqueeze(0)).mean(dim=1)


def atanh_clipped(actions: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """atanh of actions in [-1, 1], clipped to ±(1 − eps) first so that data on the bounds stays finite."""
    return torch.atanh(actions.clamp(-1.0 + eps, 1.0 - eps))


def tanh_gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor, pre_tanh: torch.Tensor) -> torch.Tensor:
    """log π(a|s) of a = tanh(u), u ~ N(mean, exp(log_std)²), given u: ``(B, D) -> (B,)``.

    log π(a|s) = Σ_i [log N(u_i; μ_i, σ_i) − log(1 − tanh(u_i)²)], with the change-of-variables term written as
    2·(log 2 − u − softplus(−2u)), which is exact and stable for large |u|.
    """
    z = (pre_tanh - mean) * torch.exp(-log_std)
    gaussian = -0.5 * z.square() - log_std - 0.5 * math.log(2.0 * math.pi)
    log_det = 2.0 * (_LOG2 - pre_tanh - F.softplus(-2.0 * pre_tanh))
    return (gaussian - log_det).sum(dim=-1)


def tanh_gaussian_sample(
    mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterised sample a = tanh(μ + σ·ε) and its log π(a|s): ``(B, D) -> ((B, D), (B,))``."""
    pre_tanh = mean + log_std.exp() * noise
    return torch.tanh(pre_tanh), tanh_gaussian_log_prob(mean, log_std, pre_tanh)


def sac_discrete_actor_loss(
    probs: torch.Tensor, log_probs: torch.Tensor, q: torch.Tensor, alpha: torch.Tensor
) -> torch.Tensor:
    """Discrete SAC policy loss mean_B Σ_a π(a|s)·(α·log π(a|s) − Q(s, a)), Q detached: ``(B, A) -> ()``."""
    return (probs * (alpha * log_probs - q)).sum(dim=-1).mean()


def temperature_loss(log_alpha: torch.Tensor, entropy: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """SAC temperature loss log α·(H − H̄) with the entropy estimate H detached: ``(B,) -> ()``.

    Its gradient is (H − H̄): α shrinks while the policy is more random than the target entropy H̄, grows otherwise.
    """
    return log_alpha * (entropy.detach() - target_entropy).mean()
