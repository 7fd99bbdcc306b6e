"""SAC with automatic entropy tuning — the online learner that produces source data (paper §5.2).

Continuous actions: Haarnoja et al. 2018 (tanh-Gaussian policy, twin Q, reparameterised actor loss).
Discrete actions: Christodoulou 2019 (exact expectations over the categorical policy instead of samples).
Temperature: α is learned so that the policy's entropy tracks a target H̄ (``SACConfig.target_entropy``).

:func:`train_online` runs SAC in an environment and returns the agent and *every* transition it saw (random
warm-up included) as a :class:`~shiftrl.data.TransitionDataset` — the paper's "interact 100k steps with the
source domain and save all transitions as our source offline data".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from shiftrl.data import TransitionDataset, scalar_info_keys
from shiftrl.learners._checks import check_common, check_range
from shiftrl.learners.common import Batch, LearnerBase, TensorData, action_spec, observation_shape
from shiftrl.learners.losses import (
    categorical_entropy,
    ensemble_mse,
    sac_discrete_actor_loss,
    soft_expected_value,
    tanh_gaussian_sample,
    td_target,
    temperature_loss,
)
from shiftrl.learners.networks import softmax_policy

__all__ = ["SACConfig", "SACLearner", "train_online"]


@dataclass(frozen=True)
class SACConfig:
    """SAC hyper-parameters (defaults: Haarnoja et al. 2018 on the paper's 2×256 networks)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of every critic (ReLU)."""
    gamma: float = 0.99
    """Discount factor γ."""
    actor_lr: float = 3e-4
    """Adam learning rate of the policy."""
    critic_lr: float = 3e-4
    """Adam learning rate of the Q networks."""
    alpha_lr: float = 3e-4
    """Adam learning rate of log α (the entropy temperature)."""
    initial_alpha: float = 0.2
    """Initial entropy temperature α."""
    target_entropy: float | None = None
    """Target policy entropy H̄ for tuning α; None: −act_dim (continuous) or ``discrete_entropy_ratio``·log(n_actions)."""
    discrete_entropy_ratio: float = 0.5
    """Default discrete target entropy as a fraction of the maximum log(n_actions) (0.98, the original choice, keeps
    the policy near-uniform for a long time; 0.5 still explores but lets the policy commit)."""
    tau: float = 0.005
    """Polyak rate of the target critics: Q̄ ← (1 − τ)·Q̄ + τ·Q after every update."""
    batch_size: int = 256
    """Transitions per update, sampled with replacement from everything seen so far."""
    n_critics: int = 2
    """Q networks in the ensemble (2 = twin Q); targets and the actor use their minimum."""
    log_std_min: float = -5.0
    """Lower bound of the tanh-Gaussian policy's log standard deviation (continuous actions only)."""
    log_std_max: float = 2.0
    """Upper bound of the tanh-Gaussian policy's log standard deviation (continuous actions only)."""
    learning_starts: int = 1000
    """``train_online``: environment steps with uniformly random actions before the first update."""
    train_every: int = 1
    """``train_online``: environment steps between rounds of updates."""
    gradient_steps: int = 1
    """``train_online``: updates per round."""

    def __post_init__(self) -> None:
        check_common(self)
        check_range("alpha_lr", self.alpha_lr, 0.0, float("inf"), True, True)
        check_range("initial_alpha", self.initial_alpha, 0.0, float("inf"), True, True)
        check_range("discrete_entropy_ratio", self.discrete_entropy_ratio, 0.0, 1.0, False, False)
        if self.target_entropy is not None:
            check_range("target_entropy", self.target_entropy, -float("inf"), float("inf"), True, True)
        for name in ("learning_starts", "train_every", "gradient_steps"):
            value = getattr(self, name)
            minimum = 0 if name == "learning_starts" else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"{name}: expected an int >= {minimum}, got {value!r}")


class _Temperature(nn.Module):
    """Holds log α as a parameter (so it is checkpointed and optimised like any network)."""

    def __init__(self, initial_alpha: float) -> None:
        super().__init__()
        self.log_alpha = nn.Parameter(torch.tensor(math.log(initial_alpha), dtype=torch.float32))


class SACLearner(LearnerBase):
    """SAC; the discrete or continuous variant is chosen from ``action_space``.

    It implements the :class:`~shiftrl.learners.OfflineLearner` protocol too (``fit`` on a fixed dataset works,
    though SAC is not an offline method); :func:`train_online` is its intended use.
    """

    algorithm: ClassVar[str] = "sac"
    config: SACConfig

    def __init__(
        self,
        observation_space: gym.spaces.Space[Any],
        action_space: gym.spaces.Space[Any],
        config: SACConfig | None = None,
        seed: int = 0,
    ) -> None:
        cfg = SACConfig() if config is None else config
        if not isinstance(cfg, SACConfig):
            raise TypeError(f"config: expected SACConfig, got {type(cfg).__name__}")
        super().__init__(observation_space, action_space, cfg, seed)
        if cfg.target_entropy is not None:
            self.target_entropy = float(cfg.target_entropy)
        elif self.spec.discrete:
            self.target_entropy = cfg.discrete_entropy_ratio * math.log(self.spec.n_actions)
        else:
            self.target_entropy = -float(self.spec.act_dim)

    def _build(self) -> None:
        self._build_actor_critics()
        self.temperature = _Temperature(self.config.initial_alpha)
        self._networks["temperature"] = self.temperature

    def _param_groups(self) -> list[dict[str, Any]]:
        return [
            {"params": list(self.actor.parameters()), "lr": self.config.actor_lr},
            {"params": list(self.critic.parameters()), "lr": self.config.critic_lr},
            {"params": list(self.temperature.parameters()), "lr": self.config.alpha_lr},
        ]

    def _polyak_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        return list(self.critic.parameters()), list(self.critic_target.parameters())

    @property
    def alpha(self) -> float:
        """Current entropy temperature α."""
        return float(self.temperature.log_alpha.detach().exp())

    def _losses(self, batch: Batch, with_metrics: bool = True) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        if self.spec.discrete:
            return self._losses_discrete(batch)
        return self._losses_continuous(batch)

    def _losses_discrete(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg = self.config
        log_alpha = self.temperature.log_alpha
        alpha = log_alpha.detach().exp()
        actions = self._discrete_index(batch.actions)
        n, b = cfg.n_critics, actions.shape[0]
        q_all = self.critic(batch.observations)  # (E, B, A)
        with torch.no_grad():
            next_probs, next_log_probs = softmax_policy(self.actor(batch.next_observations))
            q_next = self.critic_target(batch.next_observations).amin(dim=0)
            next_v = soft_expected_value(next_probs, next_log_probs, q_next, alpha)
            target = td_target(batch.rewards, batch.terminations, next_v, cfg.gamma)
        q_taken = q_all.gather(2, actions.view(1, b, 1).expand(n, b, 1)).squeeze(2)
        critic_losses = ensemble_mse(q_taken, target)

        probs, log_probs = softmax_policy(self.actor(batch.observations))
        actor_loss = sac_discrete_actor_loss(probs, log_probs, q_all.detach().amin(dim=0), alpha)
        entropy = categorical_entropy(probs, log_probs)
        alpha_loss = temperature_loss(log_alpha, entropy, self.target_entropy)

        metrics = {f"q{i + 1}_loss": critic_losses[i] for i in range(n)}
        metrics.update(actor_loss=actor_loss, alpha_loss=alpha_loss, alpha=alpha, entropy=entropy.detach().mean())
        metrics["q_mean"] = q_taken.detach().mean()
        return critic_losses.sum() + actor_loss + alpha_loss, metrics

    def _losses_continuous(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg = self.config
        log_alpha = self.temperature.log_alpha
        alpha = log_alpha.detach().exp()
        obs = batch.observations.flatten(1)
        next_obs = batch.next_observations.flatten(1)
        unit_actions = self._to_unit_actions(batch.actions)
        noise = torch.randn((2, *unit_actions.shape), generator=self._generator)

        q_data = self.critic(torch.cat([obs, unit_actions], dim=1)).squeeze(2)  # (E, B)
        with torch.no_grad():
            mean_n, log_std_n = self.actor(next_obs)
            next_actions, next_log_prob = tanh_gaussian_sample(mean_n, log_std_n, noise[0])
            q_next = self.critic_target(torch.cat([next_obs, next_actions], dim=1)).squeeze(2).amin(dim=0)
            target = td_target(batch.rewards, batch.terminations, q_next - alpha * next_log_prob, cfg.gamma)
        critic_losses = ensemble_mse(q_data, target)

        mean, log_std = self.actor(obs)
        policy_actions, log_prob = tanh_gaussian_sample(mean, log_std, noise[1])
        # Critic weights detached: the actor's gradient flows through the action only, never into Q.
        q_pi = self.critic(torch.cat([obs, policy_actions], dim=1), detach_params=True).squeeze(2).amin(dim=0)
        actor_loss = (alpha * log_prob - q_pi).mean()
        alpha_loss = temperature_loss(log_alpha, -log_prob, self.target_entropy)

        metrics = {f"q{i + 1}_loss": critic_losses[i] for i in range(cfg.n_critics)}
        metrics.update(actor_loss=actor_loss, alpha_loss=alpha_loss, alpha=alpha, entropy=-log_prob.detach().mean())
        metrics["q_mean"] = q_data.detach().mean()
        return critic_losses.sum() + actor_loss + alpha_loss, metrics

    def _act_tensor(self, obs: torch.Tensor, deterministic: bool, noise: np.random.Generator | None) -> torch.Tensor:
        return self.actor.act(obs, deterministic, noise)


class _OnlineBuffer:
    """Preallocated numpy columns for every transition of a run, with zero-copy torch views for sampling."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], discrete: bool, act_dim: int) -> None:
        self.observations = np.zeros((capacity, *obs_shape), dtype=np.float32)
        self.next_observations = np.zeros((capacity, *obs_shape), dtype=np.float32)
        self.actions = (
            np.zeros(capacity, dtype=np.int64) if discrete else np.zeros((capacity, act_dim), dtype=np.float32)
        )
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.terminations = np.zeros(capacity, dtype=np.float32)
        self.truncations = np.zeros(capacity, dtype=np.float32)
        self.episode_ids = np.zeros(capacity, dtype=np.int64)
        # torch.from_numpy shares memory: rows written to the numpy columns are visible to the sampler at once.
        self.table = TensorData(
            torch.from_numpy(self.observations),
            torch.from_numpy(self.actions),
            torch.from_numpy(self.rewards),
            torch.from_numpy(self.next_observations),
            torch.from_numpy(self.terminations),
            torch.from_numpy(self.truncations),
            size=0,
        )


def _check_finite_step(t: int, obs: np.ndarray, reward: float) -> None:
    if not np.isfinite(obs).all():
        raise ValueError(f"train_online: the environment returned a NaN/inf observation at step {t}")
    if not math.isfinite(reward):
        raise ValueError(f"train_online: the environment returned reward {reward} at step {t}")


def train_online(
    env: gym.Env[Any, Any],
    steps: int,
    rng: np.random.Generator,
    config: SACConfig = SACConfig(),
    seed: int = 0,
    progress: bool = False,
    stop: Callable[[SACLearner, int], bool] | None = None,
    check_every: int = 0,
) -> tuple[SACLearner, TransitionDataset]:
    """Train SAC for ``steps`` environment steps; return the agent and every transition seen.

    ``stop(learner, t)`` (with ``check_every > 0``): called after every ``check_every``-th step t past the random
    warm-up; True ends training there, and the dataset then holds the ``t`` transitions seen so far (how the
    MuJoCo experiment stops SAC at a stated return).

    The first ``config.learning_starts`` actions are uniformly random; afterwards actions are sampled from the
    current policy and, every ``train_every`` steps, ``gradient_steps`` updates are made on batches drawn from all
    transitions so far. Randomness: the first reset is seeded from ``rng`` (later resets continue the env's own
    generator), random actions, policy samples and batch indices come from ``rng``; network init and update noise
    from ``seed``. The dataset has ``episode_ids`` and one info column per scalar key of the first step's info
    (e.g. highway's ``crashed``). The budget may cut the last episode short (neither terminated nor truncated).
    Use ``learner.as_policy()`` for the trained policy.
    """
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps <= 0:
        raise ValueError(f"train_online: steps must be a positive int, got {steps!r}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"train_online: rng must be a numpy.random.Generator, got {type(rng).__name__}")
    steps = int(steps)
    if stop is not None and (isinstance(check_every, bool) or not isinstance(check_every, int) or check_every <= 0):
        raise ValueError(f"train_online: check_every must be a positive int when stop is given, got {check_every!r}")
    obs_shape = observation_shape(env.observation_space)
    spec = action_spec(env.action_space)
    learner = SACLearner(env.observation_space, env.action_space, config, seed)
    buf = _OnlineBuffer(steps, obs_shape, spec.discrete, spec.act_dim)
    info_keys: tuple[str, ...] | None = None
    info_rows: dict[str, list[Any]] = {}

    bar = None
    if progress:
        from rich.progress import Progress  # lazy: only a terminal user wants it

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task("SAC", total=steps)
    try:
        obs_raw, _ = env.reset(seed=int(rng.integers(0, 2**31 - 1)))
        obs = np.asarray(obs_raw, dtype=np.float32)
        episode = 0
        for t in range(steps):
            if obs.shape != obs_shape:
                raise ValueError(f"train_online: observation at step {t} has shape {obs.shape}, expected {obs_shape}")
            if t < config.learning_starts:
                if spec.discrete:
                    action: Any = int(rng.integers(spec.start, spec.start + spec.n_actions))
                else:
                    action = rng.uniform(spec.low, spec.high).astype(np.float32)
            else:
                chosen = learner.act(obs[None], deterministic=False, rng=rng)[0]
                action = int(chosen) if spec.discrete else chosen
            next_raw, reward, terminated, truncated, info = env.step(action)
            next_obs = np.asarray(next_raw, dtype=np.float32)
            _check_finite_step(t, next_obs, float(reward))

            buf.observations[t] = obs
            buf.actions[t] = action
            buf.rewards[t] = reward
            buf.next_observations[t] = next_obs
            buf.terminations[t] = float(terminated)
            buf.truncations[t] = float(truncated)
            buf.episode_ids[t] = episode
            buf.table.size = t + 1
            if info_keys is None:
                info_keys = scalar_info_keys(info)
                info_rows = {k: [] for k in info_keys}
            for k in info_keys:
                if k not in info:
                    raise KeyError(f"train_online: info key {k!r} missing from the environment's info at step {t}")
                info_rows[k].append(info[k])

            if t + 1 > config.learning_starts and (t + 1) % config.train_every == 0:
                for _ in range(config.gradient_steps):
                    learner.update(buf.table.sample(config.batch_size, rng))

            if terminated or truncated:
                obs_raw, _ = env.reset()
                obs = np.asarray(obs_raw, dtype=np.float32)
                episode += 1
            else:
                obs = next_obs
            if bar is not None and (t + 1) % 100 == 0:
                bar.update(task, completed=t + 1)
            if (
                stop is not None
                and t + 1 > config.learning_starts
                and (t + 1) % check_every == 0
                and stop(learner, t + 1)
            ):
                break
    finally:
        if bar is not None:
            bar.stop()

    n = buf.table.size  # every step, unless ``stop`` ended training early
    dataset = TransitionDataset(
        observations=buf.observations[:n],
        actions=buf.actions[:n],
        rewards=buf.rewards[:n],
        next_observations=buf.next_observations[:n],
        terminations=buf.terminations[:n].astype(bool),
        truncations=buf.truncations[:n].astype(bool),
        episode_ids=buf.episode_ids[:n],
        infos={k: np.asarray(v) for k, v in info_rows.items()},
        action_space=env.action_space,
    )
    return learner, dataset
