"""Domain classifiers and the reward modification Δr (paper §4.1, eq. 2, 3, 14; Appendix A.1).

Two classifiers tell target transitions from source ones:

* ``q_SA(target | s, a)`` and
* ``q_SAS(target | s, a, s')``,

both trained by minimising the cross-entropy of eq. 2 on class-balanced batches (half source, half target, so
the domain priors are equal and cancel in eq. 12–14). Following DARC (Eysenbach et al., 2021), the SAS logits
are the SA logits plus a residual network on ``(s, a, s')``::

    sas_logits = sa_logits + residual(s, a, s')

so the SA log-odds cancel exactly in eq. 14 and Δr is the residual's log-odds. Bayes' rule (eq. 12–13) turns the
two classifiers into the dynamics log-ratio of eq. 3::

    Δr(s, a, s') = log p_target(s'|s,a) − log p_source(s'|s,a)
                 = log q_SAS(t|s,a,s')/q_SAS(s|s,a,s') − log q_SA(t|s,a)/q_SA(s|s,a)     (eq. 14)

Inputs: observations are flattened to vectors and standardised with statistics frozen at the first training
call; discrete actions enter one-hot, Box actions raw, scaled to [−1, 1] by the space bounds where finite.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, overload

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from scipy.special import expit
from torch import nn

from shiftrl._optim import LeanAdam
from shiftrl.data import TransitionDataset
from shiftrl.data.dataset import check_discrete_actions

__all__ = ["EVIDENCE_ONLY", "ClassifierConfig", "DomainClassifier", "balanced_accuracy_se", "delta_reward_from_logits"]

_STATE_FORMAT = "shiftrl.DomainClassifier/1"

EVIDENCE_ONLY = ("acc_sa_se",)
"""Diagnostics of :meth:`DomainClassifier.fit` / ``update`` that a run reads (``RobustEvidence``) but does not
write among its ``classifier_*`` columns, so the records of the runs before them stay byte-identical."""
_SOURCE, _TARGET = 0, 1
"""Class indices: logits column 0 is the source domain, column 1 the target domain."""


# --------------------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClassifierConfig:
    """Hyper-parameters of the domain classifiers q_SA and q_SAS (paper §4.1)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """ReLU hidden layer widths of each network (the SA network and the SAS residual); 2×256 as the paper's nets."""

    lr: float = 3e-4
    """Adam(W) learning rate shared by both classifiers."""

    noise_std: float = 0.1
    """Std of Gaussian noise added to the (standardised) classifier inputs during training only, as DARC does.

    It smooths the classifiers so the log-odds of unseen or barely seen transitions stay finite instead of
    saturating; 0 disables it."""

    batch_size: int = 512
    """Transitions per training step, class-balanced: batch_size/2 source and batch_size/2 target (must be even)."""

    steps: int = 5000
    """Default number of gradient steps for :meth:`DomainClassifier.fit` (the first training, Alg. 2 line 4, k=0)."""

    update_steps: int = 1000
    """Default number of gradient steps for :meth:`DomainClassifier.update` (warm-started continuation, k>0)."""

    clip: tuple[float, float] = (-10.0, 10.0)
    """Range [low, high] Δr is clipped to.

    Δr is unbounded: a source-only transition (p_target = 0) has Δr = −∞ and its learned log-odds keep
    growing with training. ±10 nats (a likelihood ratio of e^−10 ≈ 4.5e−5) already means "impossible in the
    target" while keeping the relabelled rewards on a scale the value function can learn from."""

    holdout_fraction: float = 0.1
    """Fraction of each domain's transitions held out of training and used for the returned diagnostics."""

    max_eval: int = 20000
    """Largest number of held-out transitions per domain scored for the diagnostics (keeps them cheap)."""

    weight_decay: float = 0.0
    """Decoupled (AdamW) weight decay; 0 is plain Adam — input noise is the main regulariser."""

    normalize_observations: bool = True
    """Standardise observation features (s and s' share the statistics) with a per-feature mean/std computed
    class-balanced on the training data of the first training call, then frozen so warm starts see the same
    input scale."""

    def __post_init__(self) -> None:
        hidden = tuple(self.hidden_sizes)
        object.__setattr__(self, "hidden_sizes", hidden)
        object.__setattr__(self, "clip", tuple(self.clip))
        if not hidden or any(isinstance(h, bool) or not isinstance(h, int) or h <= 0 for h in hidden):
            raise ValueError(f"hidden_sizes: expected a non-empty tuple of positive ints, got {self.hidden_sizes!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr: expected a finite positive float, got {self.lr!r}")
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"noise_std: expected a finite float >= 0, got {self.noise_std!r}")
        if isinstance(self.batch_size, bool) or self.batch_size < 2 or self.batch_size % 2:
            raise ValueError(
                f"batch_size: expected an even int >= 2 (half source, half target), got {self.batch_size!r}"
            )
        for name in ("steps", "update_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: expected an int >= 0, got {value!r}")
        if len(self.clip) != 2:
            raise ValueError(f"clip: expected (low, high), got {self.clip!r}")
        low, high = self.clip
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"clip: expected finite low < high, got {self.clip!r}")
        if not (0.0 <= self.holdout_fraction < 1.0):
            raise ValueError(f"holdout_fraction: expected a float in [0, 1), got {self.holdout_fraction!r}")
        if isinstance(self.max_eval, bool) or self.max_eval < 1:
            raise ValueError(f"max_eval: expected an int >= 1, got {self.max_eval!r}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay: expected a finite float >= 0, got {self.weight_decay!r}")


def balanced_accuracy_se(accuracies: Sequence[float], counts: Sequence[int]) -> float:
    """Standard error of a balanced accuracy ``(a_S + a_T) / 2`` from its two domains' held-out samples.

    Not a paper equation: each domain's accuracy is a binomial proportion over its ``n`` scored transitions, so
    ``SE = ½ √(a_S(1 − a_S)/n_S + a_T(1 − a_T)/n_T)`` (``acc_sa_se`` of :meth:`DomainClassifier.fit`, which
    ``RobustEvidence`` reads). It measures the held-out sample's noise only, not the classifier's from one
    training to the next.

    Args:
        accuracies: ``(a_S, a_T)``, each in ``[0, 1]``.
        counts: ``(n_S, n_T)`` scored transitions, each ``>= 1``.
    """
    if len(accuracies) != 2 or len(counts) != 2:
        raise ValueError(f"balanced_accuracy_se: expected two domains, got {len(accuracies)} and {len(counts)}")
    variance = 0.0
    for a, n in zip(accuracies, counts, strict=True):
        if not (0.0 <= a <= 1.0) or n < 1:
            raise ValueError(f"balanced_accuracy_se: expected an accuracy in [0, 1] over n >= 1, got {a!r} over {n!r}")
        variance += a * (1.0 - a) / n
    return 0.5 * math.sqrt(variance)


# --------------------------------------------------------------------------------------------------------
# Eq. 14
# --------------------------------------------------------------------------------------------------------


def _check_logits(name: str, shape: tuple[int, ...], finite: bool) -> None:
    if len(shape) != 2 or shape[1] != 2:
        raise ValueError(f"{name}: expected shape (N, 2) (column 0 = source, 1 = target), got {shape}")
    if not finite:
        raise ValueError(f"{name}: contains NaN or inf; expected finite logits")


@overload
def delta_reward_from_logits(sa_logits: np.ndarray, sas_logits: np.ndarray) -> np.ndarray: ...
@overload
def delta_reward_from_logits(sa_logits: torch.Tensor, sas_logits: torch.Tensor) -> torch.Tensor: ...
def delta_reward_from_logits(
    sa_logits: np.ndarray | torch.Tensor, sas_logits: np.ndarray | torch.Tensor
) -> np.ndarray | torch.Tensor:
    """Δr of eq. 14 from the two classifiers' logits (unclipped).

    ``Δr = log q_SAS(t|s,a,s')/q_SAS(s|s,a,s') − log q_SA(t|s,a)/q_SA(s|s,a)``, with logits of shape ``(N, 2)``:
    column 0 = source, column 1 = target. It estimates eq. 3, ``log p_target(s'|s,a) − log p_source(s'|s,a)``:
    by Bayes (eq. 12–13), ``p_domain(s'|s,a) ∝ q_SAS(domain|s,a,s') / q_SA(domain|s,a)`` with the same constant
    ``p(s'|s,a)`` for both domains, so the log-ratio is the SAS log-odds *minus* the SA log-odds.

    Eq. 4 as printed writes the SA term as ``− log q_SA(source)/q_SA(target)``, i.e. it *adds* the SA log-odds;
    that contradicts eq. 3, 12–13 and 14 (and DARC). A sanity check: when ``s'`` carries no domain information
    (equal dynamics), q_SAS = q_SA and the true Δr is 0; eq. 14 gives 0, eq. 4 gives twice the SA log-odds.

    ``log q(t) − log q(s)`` equals the logit difference ``z_t − z_s`` exactly (log_softmax subtracts the same
    log-sum-exp from both), so it is computed that way: no cancellation between two large log-probabilities.
    Returns an array/tensor of shape ``(N,)`` of the same kind as the inputs.
    """
    if isinstance(sa_logits, torch.Tensor) and isinstance(sas_logits, torch.Tensor):
        _check_logits("sa_logits", tuple(sa_logits.shape), bool(torch.isfinite(sa_logits).all()))
        _check_logits("sas_logits", tuple(sas_logits.shape), bool(torch.isfinite(sas_logits).all()))
        if sa_logits.shape != sas_logits.shape:
            raise ValueError(
                f"sas_logits: expected shape {tuple(sa_logits.shape)} (as sa_logits), got {tuple(sas_logits.shape)}"
            )
        if not sa_logits.is_floating_point():
            sa_logits = sa_logits.double()
        if not sas_logits.is_floating_point():
            sas_logits = sas_logits.double()
        return (sas_logits[:, _TARGET] - sas_logits[:, _SOURCE]) - (sa_logits[:, _TARGET] - sa_logits[:, _SOURCE])
    if isinstance(sa_logits, torch.Tensor) or isinstance(sas_logits, torch.Tensor):
        raise TypeError(
            "delta_reward_from_logits: expected both logits as numpy arrays or both as torch tensors, got "
            f"{type(sa_logits).__name__} and {type(sas_logits).__name__}"
        )
    sa = np.asarray(sa_logits)
    sas = np.asarray(sas_logits)
    for name, arr in (("sa_logits", sa), ("sas_logits", sas)):
        if arr.dtype.kind not in "fiu":
            raise TypeError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    if sa.dtype.kind != "f":
        sa = sa.astype(np.float64)
    if sas.dtype.kind != "f":
        sas = sas.astype(np.float64)
    _check_logits("sa_logits", sa.shape, bool(np.isfinite(sa).all()))
    _check_logits("sas_logits", sas.shape, bool(np.isfinite(sas).all()))
    if sa.shape != sas.shape:
        raise ValueError(f"sas_logits: expected shape {sa.shape} (as sa_logits), got {sas.shape}")
    out: np.ndarray = (sas[:, _TARGET] - sas[:, _SOURCE]) - (sa[:, _TARGET] - sa[:, _SOURCE])
    return out


# --------------------------------------------------------------------------------------------------------
# Networks
# --------------------------------------------------------------------------------------------------------


def _mlp(in_dim: int, hidden_sizes: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = in_dim
    for h in hidden_sizes:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    head = nn.Linear(width, 2)
    # A zero output layer makes the untrained classifier neutral: q = 1/2 everywhere, so Δr ≡ 0 and
    # prob_target ≡ 0.5 until data says otherwise. Gradients still reach it (dL/dW = hᵀδ ≠ 0).
    nn.init.zeros_(head.weight)
    nn.init.zeros_(head.bias)
    layers.append(head)
    return nn.Sequential(*layers)


def _first_bad_row(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask.reshape(len(mask), -1).any(axis=1))[0])


# --------------------------------------------------------------------------------------------------------
# DomainClassifier
# --------------------------------------------------------------------------------------------------------


class DomainClassifier:
    """q_SA(target|s,a) and q_SAS(target|s,a,s') with the DARC residual parametrisation (paper §4.1).

    Args:
        observation_dim: flattened observation size (e.g. 25 for highway's (5, 5) kinematics).
        action_space: a ``gymnasium.spaces.Discrete`` (actions enter one-hot) or ``Box`` (raw, scaled to
            [−1, 1] by the bounds where both are finite).
        config: hyper-parameters.
        seed: seeds network initialisation and the training input noise (a private ``torch.Generator``);
            batch indices come from the ``np.random.Generator`` passed to :meth:`fit` / :meth:`update`.
    """

    def __init__(
        self,
        observation_dim: int,
        action_space: gym.spaces.Space[Any],
        config: ClassifierConfig = ClassifierConfig(),
        seed: int = 0,
    ) -> None:
        if isinstance(observation_dim, bool) or not isinstance(observation_dim, int) or observation_dim <= 0:
            raise ValueError(f"observation_dim: expected a positive int, got {observation_dim!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: expected an int >= 0, got {seed!r}")
        if isinstance(action_space, gym.spaces.Discrete):
            action_dim = int(action_space.n)
            self._box_low = self._box_scale = self._box_scaled = None
        elif isinstance(action_space, gym.spaces.Box):
            low = np.asarray(action_space.low, dtype=np.float64).reshape(-1)
            high = np.asarray(action_space.high, dtype=np.float64).reshape(-1)
            action_dim = int(low.size)
            scaled = np.isfinite(low) & np.isfinite(high) & (high > low)
            # Scaled dims map [low, high] -> [-1, 1]; unbounded dims pass through raw (low 0, scale 1).
            self._box_scaled = scaled
            self._box_low = np.where(scaled, low, 0.0)
            self._box_scale = np.where(scaled, 2.0 / np.where(scaled, high - low, 1.0), 1.0)
        else:
            raise TypeError(
                f"action_space: DomainClassifier supports Discrete and Box spaces, got {type(action_space).__name__}"
            )
        self.observation_dim = observation_dim
        self.action_space = action_space
        self.action_dim = action_dim
        self.config = config
        self.seed = seed
        self._sa_dim = observation_dim + action_dim
        self._in_dim = 2 * observation_dim + action_dim  # features are [s, a, s']

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.sa_net = _mlp(self._sa_dim, config.hidden_sizes)
            self.residual_net = _mlp(self._in_dim, config.hidden_sizes)
        # foreach: the multi-tensor kernels compute the same elementwise update as the default per-tensor loop
        # (bit-identical weights, tests/test_optim.py) in a few calls instead of ~10 per tensor.
        self._optimizer = torch.optim.AdamW(
            [*self.sa_net.parameters(), *self.residual_net.parameters()],
            lr=config.lr,
            weight_decay=config.weight_decay,
            foreach=True,
        )
        self._adam = LeanAdam(self._optimizer)
        # A distinct stream from the init seed, so the noise is not correlated with the initial weights.
        self._generator = torch.Generator().manual_seed(seed + 0x9E3779B9)
        self._obs_mean = np.zeros(observation_dim, dtype=np.float32)
        self._obs_std = np.ones(observation_dim, dtype=np.float32)
        self._stats_fitted = False
        self._holdout_key: int | None = None
        self._total_steps = 0

    # ------------------------------------------------------------------ input checks and features
    def _check_arrays(
        self, where: str, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Validate a batch and return (obs (N, d), actions, next_obs (N, d)) as float32 / raw actions."""
        obs = np.asarray(observations)
        nobs = np.asarray(next_observations)
        act = np.asarray(actions)
        if obs.ndim < 1:
            raise ValueError(f"{where}observations: expected an array of shape (N, ...), got a scalar")
        if obs.dtype.kind not in "fiub" or nobs.dtype.kind not in "fiub":
            raise TypeError(
                f"{where}observations/next_observations: expected numeric arrays, got {obs.dtype} and {nobs.dtype}"
            )
        n = len(obs)
        size = int(np.prod(obs.shape[1:], dtype=np.int64))
        if size != self.observation_dim:
            raise ValueError(
                f"{where}observations: expected {self.observation_dim} values per transition (observation_dim), "
                f"got shape {obs.shape}"
            )
        if nobs.shape != obs.shape:
            raise ValueError(
                f"{where}next_observations: expected shape {obs.shape} (as observations), got {nobs.shape}"
            )
        if act.ndim < 1 or len(act) != n:
            raise ValueError(f"{where}actions: expected length {n} (as observations), got shape {act.shape}")
        obs2 = obs.reshape(n, size).astype(np.float32, copy=False)  # (N, *obs_shape) -> (N, d)
        nobs2 = nobs.reshape(n, size).astype(np.float32, copy=False)
        for name, arr in (("observations", obs2), ("next_observations", nobs2)):
            bad = ~np.isfinite(arr)
            if bad.any():
                i = _first_bad_row(bad)
                raise ValueError(f"{where}{name}: non-finite value (NaN or inf) at index {i}; expected finite numbers")
        space = self.action_space
        if isinstance(space, gym.spaces.Discrete):
            check_discrete_actions(act, space, where)
        else:
            if act.dtype.kind not in "fiu":
                raise TypeError(f"{where}actions: expected numeric actions for {space}, got dtype {act.dtype}")
            act = act.reshape(n, -1)  # (N, *act_shape) or (N,) -> (N, act_dim)
            if act.shape[1] != self.action_dim:
                raise ValueError(
                    f"{where}actions: expected {self.action_dim} values per transition for {space}, "
                    f"got shape {np.asarray(actions).shape}"
                )
            bad = ~np.isfinite(act)
            if bad.any():
                i = _first_bad_row(bad)
                raise ValueError(f"{where}actions: non-finite value (NaN or inf) at index {i}; expected finite numbers")
        return obs2, act, nobs2

    def _features(self, obs: np.ndarray, act: np.ndarray, nobs: np.ndarray) -> np.ndarray:
        """Checked arrays -> float32 features ``[norm(s), a_feat, norm(s')]`` of shape (N, 2d + action_dim)."""
        n, d = obs.shape
        out = np.empty((n, self._in_dim), dtype=np.float32)
        np.subtract(obs, self._obs_mean, out=out[:, :d])
        out[:, :d] /= self._obs_std
        np.subtract(nobs, self._obs_mean, out=out[:, d + self.action_dim :])
        out[:, d + self.action_dim :] /= self._obs_std
        a_view = out[:, d : d + self.action_dim]
        if isinstance(self.action_space, gym.spaces.Discrete):
            a_view[:] = 0.0
            a_view[np.arange(n), act - int(self.action_space.start)] = 1.0  # one-hot
        else:
            assert self._box_low is not None and self._box_scale is not None and self._box_scaled is not None
            scaled = (act.astype(np.float64) - self._box_low) * self._box_scale
            a_view[:] = np.where(self._box_scaled, scaled - 1.0, act)
        return out

    def _check_pair(self, source: TransitionDataset, target: TransitionDataset) -> None:
        for name, ds in (("source", source), ("target", target)):
            if not isinstance(ds, TransitionDataset):
                raise TypeError(f"{name}: expected a TransitionDataset, got {type(ds).__name__}")
            if len(ds) == 0:
                raise ValueError(f"{name} dataset is empty: the domain classifiers need at least one {name} transition")
        if source.obs_shape != target.obs_shape:
            raise ValueError(
                f"source and target observation shapes differ: source {source.obs_shape} vs target {target.obs_shape}"
            )
        if source.is_discrete != target.is_discrete or source.action_shape != target.action_shape:
            raise ValueError(
                f"source and target actions differ: source {source.actions.dtype}{list(source.action_shape)} vs "
                f"target {target.actions.dtype}{list(target.action_shape)}"
            )

    # ------------------------------------------------------------------ forward passes
    def _logits(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Clean (noise-free) logits (sa (B, 2), sas (B, 2)) from features x (B, in_dim)."""
        sa: torch.Tensor = self.sa_net(x[:, : self._sa_dim])
        return sa, sa + self.residual_net(x)

    def _batched(
        self,
        observations: np.ndarray,
        actions: np.ndarray,
        next_observations: np.ndarray,
        batch_size: int,
        fn: Callable[[torch.Tensor], np.ndarray],
    ) -> list[np.ndarray]:
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size: expected a positive int, got {batch_size!r}")
        obs, act, nobs = self._check_arrays("", observations, actions, next_observations)
        parts: list[np.ndarray] = []
        # Chunks bound memory: features and activations exist for batch_size rows at a time only.
        with torch.inference_mode():
            for start in range(0, len(obs), batch_size):
                stop = start + batch_size
                x = torch.from_numpy(self._features(obs[start:stop], act[start:stop], nobs[start:stop]))
                parts.append(fn(x))
        return parts

    def logits(
        self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray, batch_size: int = 65536
    ) -> tuple[np.ndarray, np.ndarray]:
        """Clean logits ``(sa_logits, sas_logits)``, each float32 (N, 2), column 0 = source, 1 = target."""

        def both(x: torch.Tensor) -> np.ndarray:
            sa, sas = self._logits(x)
            return torch.cat([sa, sas], dim=1).numpy()  # (B, 4)

        parts = self._batched(observations, actions, next_observations, batch_size, both)
        out = np.concatenate(parts) if parts else np.zeros((0, 4), np.float32)
        return out[:, :2].copy(), out[:, 2:].copy()

    def delta_reward(
        self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray, batch_size: int = 65536
    ) -> np.ndarray:
        """Δr(s, a, s') of eq. 3 via eq. 14, clipped to ``config.clip``; float32 (N,).

        With ``sas_logits = sa_logits + residual``, eq. 14 (:func:`delta_reward_from_logits`) reduces exactly to
        the residual's log-odds, so only the residual network is evaluated (half the cost).
        """
        low, high = self.config.clip

        def dr(x: torch.Tensor) -> np.ndarray:
            res: torch.Tensor = self.residual_net(x)
            return (res[:, _TARGET] - res[:, _SOURCE]).clamp_(low, high).numpy()

        parts = self._batched(observations, actions, next_observations, batch_size, dr)
        return np.concatenate(parts) if parts else np.zeros(0, np.float32)

    def prob_target(
        self, observations: np.ndarray, actions: np.ndarray, next_observations: np.ndarray, batch_size: int = 65536
    ) -> np.ndarray:
        """q_SAS(target | s, a, s') as float64 (N,): the graph's η filter (Algorithm 1, line 7)."""

        def log_odds(x: torch.Tensor) -> np.ndarray:
            _, sas = self._logits(x)
            return (sas[:, _TARGET] - sas[:, _SOURCE]).numpy()

        parts = self._batched(observations, actions, next_observations, batch_size, log_odds)
        z = np.concatenate(parts).astype(np.float64) if parts else np.zeros(0)
        out: np.ndarray = expit(z)  # softmax over 2 classes = sigmoid of the log-odds
        return out

    # ------------------------------------------------------------------ training
    def fit(
        self,
        source: TransitionDataset,
        target: TransitionDataset,
        rng: np.random.Generator,
        steps: int | None = None,
        progress: bool = False,
    ) -> dict[str, float]:
        """Train both classifiers on eq. 2 for ``steps`` (default ``config.steps``) from the current weights.

        Each step draws ``batch_size/2`` source and ``batch_size/2`` target training transitions (with
        replacement, indices from ``rng``), adds Gaussian input noise and minimises the cross-entropy of both
        heads (``F.cross_entropy`` = log_softmax + NLL, stable for large logits). A fraction
        ``holdout_fraction`` of each domain is held out of training.

        Returns diagnostics (all floats), computed without noise on the held-out transitions (at most
        ``max_eval`` per domain), class-balanced so chance level is loss ln 2 ≈ 0.693 / accuracy 0.5:
        ``loss_sa``, ``loss_sas`` (mean cross-entropy averaged over the two domains, = eq. 2 / 2), ``acc_sa``,
        ``acc_sas`` (balanced accuracy), ``acc_sa_se`` (its standard error from the scored counts,
        :func:`balanced_accuracy_se`), ``delta_reward_mean_{source,target}``,
        ``prob_target_mean_{source,target}``, ``n_holdout_{source,target}``, ``n_train_{source,target}``,
        ``n_train``, ``steps``, ``total_steps`` and ``train_loss_{sa,sas}`` (noisy training loss over the last
        ≤ 100 steps; NaN when ``steps == 0``). A domain with nothing held out (tiny data) is scored on its
        training transitions.

        The hold-out membership of transition ``i`` is a fixed function of ``i`` (drawn once from ``rng`` at the
        first training call, then remembered): when the target dataset grows by appending, as in Algorithm 2,
        old held-out transitions stay held out and trained ones stay trained, so warm-started diagnostics
        remain honest.
        """
        return self._train(source, target, rng, self.config.steps if steps is None else steps, progress, "fit")

    def update(
        self,
        source: TransitionDataset,
        target: TransitionDataset,
        rng: np.random.Generator,
        steps: int | None = None,
        progress: bool = False,
    ) -> dict[str, float]:
        """Continue training for ``steps`` (default ``config.update_steps``) on the grown data (Alg. 2, line 4).

        Warm start, not retraining: each iteration adds only a small amount of target data (1k transitions
        on top of 10k+ in the paper's highway setup), so the decision boundary moves little and continuing
        from the current weights (and Adam state) reaches the same accuracy in a fraction of ``steps`` —
        this runs every iteration. It also keeps Δr stable between iterations, so the offline learner, which
        itself continues training, is not handed a freshly re-randomised reward for the source data.
        The input standardisation and hold-out assignment of the first call are kept.
        """
        steps = self.config.update_steps if steps is None else steps
        return self._train(source, target, rng, steps, progress, "update")

    def _holdout_mask(self, n: int, domain: int) -> np.ndarray:
        assert self._holdout_key is not None
        # Generator.random(n) is prefix-stable (one draw per element, in order), so index i's membership does
        # not depend on n: appended data never reshuffles the split.
        u = np.random.default_rng([self._holdout_key, domain]).random(n)
        mask = u < self.config.holdout_fraction
        if mask.all():  # tiny data: keep everything for training rather than train on nothing
            mask[:] = False
        return mask

    def _fit_stats(self, src_obs: np.ndarray, tgt_obs: np.ndarray) -> None:
        # Class-balanced, as the batches are: each domain weighs 1/2 whatever its size.
        s = src_obs.astype(np.float64)
        t = tgt_obs.astype(np.float64)
        mean = 0.5 * (s.mean(axis=0) + t.mean(axis=0))
        second = 0.5 * ((s * s).mean(axis=0) + (t * t).mean(axis=0))
        std = np.sqrt(np.maximum(second - mean * mean, 0.0))
        # Constant features keep unit scale: dividing by ~0 would blow up any later deviation.
        std = np.where(std < 1e-6, 1.0, std)
        self._obs_mean = mean.astype(np.float32)
        self._obs_std = std.astype(np.float32)
        self._stats_fitted = True

    def _train(
        self,
        source: TransitionDataset,
        target: TransitionDataset,
        rng: np.random.Generator,
        steps: int,
        progress: bool,
        label: str,
    ) -> dict[str, float]:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ValueError(f"steps: expected an int >= 0, got {steps!r}")
        self._check_pair(source, target)
        src = self._check_arrays("source.", source.observations, source.actions, source.next_observations)
        tgt = self._check_arrays("target.", target.observations, target.actions, target.next_observations)
        if self._holdout_key is None:
            self._holdout_key = int(rng.integers(0, 2**63 - 1))
        src_hold = self._holdout_mask(len(source), _SOURCE)
        tgt_hold = self._holdout_mask(len(target), _TARGET)
        if self.config.normalize_observations and not self._stats_fitted:
            self._fit_stats(src[0][~src_hold], tgt[0][~tgt_hold])

        x_src = self._features(*src)
        x_tgt = self._features(*tgt)
        n_src, n_tgt = int((~src_hold).sum()), int((~tgt_hold).sum())
        # One table [source train; target train] so a batch is a single gather.
        x_train = torch.from_numpy(np.concatenate([x_src[~src_hold], x_tgt[~tgt_hold]]))
        half = self.config.batch_size // 2
        labels = torch.cat([torch.full((half,), _SOURCE), torch.full((half,), _TARGET)])
        noise_std = self.config.noise_std
        self.sa_net.train()
        self.residual_net.train()
        window = min(steps, 100)
        loss_sum = torch.zeros(2)
        chunk = 1000
        bar = _progress_bar(label, steps) if progress else None
        try:
            for begin in range(0, steps, chunk):
                m = min(chunk, steps - begin)
                # (m, batch) row indices into x_train: source rows first, then target rows.
                idx = np.concatenate(
                    [rng.integers(0, n_src, size=(m, half)), n_src + rng.integers(0, n_tgt, size=(m, half))], axis=1
                )
                idx_t = torch.from_numpy(idx)
                for j in range(m):
                    x = x_train[idx_t[j]]  # (batch, in_dim)
                    if noise_std > 0:
                        # Independent noise for the two heads, as in DARC.
                        eps = torch.randn((len(x), self._in_dim + self._sa_dim), generator=self._generator)
                        x_sas = x + noise_std * eps[:, : self._in_dim]
                        x_sa = x[:, : self._sa_dim] + noise_std * eps[:, self._in_dim :]
                    else:
                        x_sas, x_sa = x, x[:, : self._sa_dim]
                    sa_logits = self.sa_net(x_sa)
                    sas_logits = sa_logits + self.residual_net(x_sas)
                    loss_sa = F.cross_entropy(sa_logits, labels)
                    loss_sas = F.cross_entropy(sas_logits, labels)
                    self._adam.zero_grad()
                    torch.autograd.backward(loss_sa + loss_sas)
                    self._adam.step()
                    if begin + j >= steps - window:
                        loss_sum += torch.stack([loss_sa.detach(), loss_sas.detach()])
                if bar is not None:
                    bar[0].advance(bar[1], m)
        finally:
            if bar is not None:
                bar[0].stop()
            self.sa_net.eval()
            self.residual_net.eval()
        self._total_steps += steps

        diag = self._diagnostics(x_src, x_tgt, src_hold, tgt_hold)
        diag.update(
            steps=float(steps),
            total_steps=float(self._total_steps),
            n_train_source=float(n_src),
            n_train_target=float(n_tgt),
            n_train=float(n_src + n_tgt),
            train_loss_sa=float(loss_sum[0]) / window if window else math.nan,
            train_loss_sas=float(loss_sum[1]) / window if window else math.nan,
        )
        return diag

    def _diagnostics(
        self, x_src: np.ndarray, x_tgt: np.ndarray, src_hold: np.ndarray, tgt_hold: np.ndarray
    ) -> dict[str, float]:
        """Held-out losses/accuracies of both heads and Δr / q_SAS means per domain (see :meth:`fit`)."""
        cap = self.config.max_eval
        low, high = self.config.clip
        out: dict[str, float] = {}
        per_domain: dict[str, list[float]] = {"loss_sa": [], "loss_sas": [], "acc_sa": [], "acc_sas": []}
        scored: list[int] = []  # held-out transitions scored per domain (at most max_eval)
        with torch.inference_mode():
            for name, x, hold, label in (("source", x_src, src_hold, _SOURCE), ("target", x_tgt, tgt_hold, _TARGET)):
                rows = np.flatnonzero(hold) if hold.any() else np.arange(len(x))
                xe = torch.from_numpy(x[rows[:cap]])
                scored.append(len(xe))
                sa, sas = self._logits(xe)
                y = torch.full((len(xe),), label)
                for head, logits in (("sa", sa), ("sas", sas)):
                    per_domain[f"loss_{head}"].append(float(F.cross_entropy(logits, y)))
                    per_domain[f"acc_{head}"].append(float((logits.argmax(dim=1) == label).double().mean()))
                res = sas - sa
                dr = (res[:, _TARGET] - res[:, _SOURCE]).clamp(low, high)
                out[f"delta_reward_mean_{name}"] = float(dr.double().mean())
                out[f"prob_target_mean_{name}"] = float(
                    torch.sigmoid(sas[:, _TARGET] - sas[:, _SOURCE]).double().mean()
                )
                out[f"n_holdout_{name}"] = float(hold.sum())
        main = {key: 0.5 * (values[0] + values[1]) for key, values in per_domain.items()}
        main["acc_sa_se"] = balanced_accuracy_se(per_domain["acc_sa"], scored)
        return {**main, **out}

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to reproduce outputs *and* continued training: weights, Adam state, the noise
        generator, input statistics, hold-out key and step count. Loadable with ``torch.load(weights_only=True)``."""
        return {
            "format": _STATE_FORMAT,
            "observation_dim": self.observation_dim,
            "action_dim": self.action_dim,
            "action_space": str(self.action_space),
            "hidden_sizes": list(self.config.hidden_sizes),
            "sa_net": {k: v.detach().clone() for k, v in self.sa_net.state_dict().items()},
            "residual_net": {k: v.detach().clone() for k, v in self.residual_net.state_dict().items()},
            "optimizer": self._optimizer.state_dict(),
            "generator": self._generator.get_state(),
            "obs_mean": torch.from_numpy(self._obs_mean.copy()),
            "obs_std": torch.from_numpy(self._obs_std.copy()),
            "stats_fitted": self._stats_fitted,
            "holdout_key": -1 if self._holdout_key is None else self._holdout_key,
            "total_steps": self._total_steps,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`; the network layout (observation/action dims, hidden sizes) must match."""
        if state.get("format") != _STATE_FORMAT:
            raise ValueError(f"state: expected format {_STATE_FORMAT!r}, got {state.get('format')!r}")
        expected = {
            "observation_dim": self.observation_dim,
            "action_dim": self.action_dim,
            "hidden_sizes": list(self.config.hidden_sizes),
        }
        for key, value in expected.items():
            got = list(state[key]) if key == "hidden_sizes" else state[key]
            if got != value:
                raise ValueError(f"state: {key} is {got}, this classifier has {value}")
        self.sa_net.load_state_dict(state["sa_net"])
        self.residual_net.load_state_dict(state["residual_net"])
        self._optimizer.load_state_dict(state["optimizer"])
        self._adam.invalidate()
        for group in self._optimizer.param_groups:  # this classifier's config wins over the saved one
            group["lr"] = self.config.lr
            group["weight_decay"] = self.config.weight_decay
        self._generator.set_state(state["generator"])
        self._obs_mean = state["obs_mean"].numpy().astype(np.float32).copy()
        self._obs_std = state["obs_std"].numpy().astype(np.float32).copy()
        self._stats_fitted = bool(state["stats_fitted"])
        holdout_key = int(state["holdout_key"])
        self._holdout_key = None if holdout_key < 0 else holdout_key
        self._total_steps = int(state["total_steps"])


def _progress_bar(label: str, total: int) -> tuple[Any, Any]:
    from rich.progress import Progress

    bar = Progress(transient=True)
    task = bar.add_task(f"classifiers {label}", total=total)
    bar.start()
    return bar, task
