"""What every learner shares: tensor batches, the dataset-as-tensors sampler, the protocol and the training loop.

A learner never touches a :class:`~shiftrl.data.TransitionDataset` inside its update: :meth:`LearnerBase.fit`
moves the dataset once into contiguous torch tensors (:class:`TensorData`) and every update samples a
:class:`Batch` from them with one vectorised index draw. All randomness is explicit: batch indices come from the
``numpy`` generator passed to ``fit`` / ``sample``; the noise an update itself needs (e.g. policy samples for a
critic target) comes from a ``torch.Generator`` owned by the learner and seeded from its ``seed``.
"""

from __future__ import annotations

import copy
import math
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from shiftrl._optim import LeanAdam
from shiftrl.data import TransitionDataset
from shiftrl.learners.losses import cosine_lr_factor, observation_statistics, standardise

if TYPE_CHECKING:
    from shiftrl.learners.networks import CategoricalPolicy, TanhGaussianPolicy

__all__ = [
    "CRITIC_WEIGHT",
    "METRICS_WINDOW",
    "ActionSpec",
    "Batch",
    "LearnerBase",
    "LearnerPolicy",
    "OfflineLearner",
    "TensorData",
    "action_spec",
    "observation_shape",
    "seeded_init",
]

METRICS_WINDOW = 100
"""``fit`` returns the mean of each metric over this many last updates (or all of them, if fewer)."""


class Batch(NamedTuple):
    """A batch of transitions as torch tensors (``B`` rows).

    ``observations``/``next_observations`` float32 ``(B, *obs_shape)``; ``actions`` int64 ``(B,)`` (discrete) or
    float32 ``(B, act_dim)`` in the environment's units (continuous); ``rewards`` float32 ``(B,)``;
    ``terminations`` float32 ``(B,)`` in {0, 1} (a termination stops bootstrapping); ``truncations`` float32
    ``(B,)`` or ``None`` (carried for completeness: a truncation does *not* stop bootstrapping, so no loss uses it).
    ``observation_index``/``next_observation_index``: int64 ``(B,)`` position of the 1 of each one-hot observation,
    or ``None`` (only a :class:`TensorData` built with ``one_hot_index=True`` from one-hot data carries them).
    ``weights``: float32 ``(B,)`` weights of the critic's Bellman errors, or ``None`` (all 1; :data:`CRITIC_WEIGHT`).
    """

    observations: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_observations: torch.Tensor
    terminations: torch.Tensor
    truncations: torch.Tensor | None = None
    observation_index: torch.Tensor | None = None
    next_observation_index: torch.Tensor | None = None
    weights: torch.Tensor | None = None


CRITIC_WEIGHT = "critic_weight"
"""Info column of a :class:`~shiftrl.data.TransitionDataset` that :class:`TensorData` carries as ``Batch.weights``:
a per-transition weight of the critic's Bellman error (H2O; absent: every weight 1)."""


class TensorData:
    """A transition table held as contiguous torch tensors, sampled with one vectorised gather per column.

    Build it with :meth:`from_dataset` (copies once). Sampling draws ``batch_size`` indices with replacement from
    the numpy generator (``rng.integers``), wraps them without copying (``torch.from_numpy``) and gathers every
    column with ``index_select`` — no per-transition Python.

    Columns may be longer than the valid prefix (``size``): the online SAC buffer preallocates its columns and
    grows ``size`` as transitions arrive; only rows ``< size`` are ever sampled.

    ``observation_index``/``next_observation_index`` (optional, int64 ``(N,)``): the position of the 1 of every
    one-hot observation, for learners that evaluate tabular states by lookup (``AWACConfig.tabular_inputs``).
    """

    __slots__ = (
        "actions",
        "next_observation_index",
        "next_observations",
        "observation_index",
        "observations",
        "rewards",
        "size",
        "terminations",
        "truncations",
        "weights",
    )

    def __init__(
        self,
        observations: torch.Tensor,
        actions: torch.Tensor,
        rewards: torch.Tensor,
        next_observations: torch.Tensor,
        terminations: torch.Tensor,
        truncations: torch.Tensor,
        size: int | None = None,
        observation_index: torch.Tensor | None = None,
        next_observation_index: torch.Tensor | None = None,
        weights: torch.Tensor | None = None,
    ) -> None:
        capacity = len(observations)
        for name, col in (
            ("actions", actions),
            ("rewards", rewards),
            ("next_observations", next_observations),
            ("terminations", terminations),
            ("truncations", truncations),
            ("observation_index", observation_index),
            ("next_observation_index", next_observation_index),
            ("weights", weights),
        ):
            if col is not None and len(col) != capacity:
                raise ValueError(f"TensorData: {name} has {len(col)} rows, expected {capacity} (as observations)")
        if (observation_index is None) != (next_observation_index is None):
            raise ValueError("TensorData: observation_index and next_observation_index come together (or neither)")
        self.observation_index = observation_index
        self.next_observation_index = next_observation_index
        self.weights = weights
        self.observations = observations
        self.actions = actions
        self.rewards = rewards
        self.next_observations = next_observations
        self.terminations = terminations
        self.truncations = truncations
        self.size = capacity if size is None else size
        if not 0 <= self.size <= capacity:
            raise ValueError(f"TensorData: size must be in [0, {capacity}], got {self.size}")

    @classmethod
    def from_dataset(cls, dataset: TransitionDataset, one_hot_index: bool = False) -> TensorData:
        """Copy ``dataset`` into contiguous tensors (flags become float32 0/1 so losses can multiply by them).

        ``one_hot_index``: also store the position of the 1 of every observation and next observation when *all*
        of them are one-hot (no index columns otherwise; the check is one vectorised pass).
        """
        if len(dataset) == 0:
            raise ValueError("TensorData: the dataset is empty (0 transitions); a learner needs data to fit")
        obs_index = next_index = weights = None
        if CRITIC_WEIGHT in dataset.infos:
            weights = torch.from_numpy(np.ascontiguousarray(dataset.infos[CRITIC_WEIGHT], dtype=np.float32).copy())
        if one_hot_index:
            from shiftrl.learners.networks import one_hot_index as positions

            obs_pos, next_pos = positions(dataset.observations), positions(dataset.next_observations)
            if obs_pos is not None and next_pos is not None:
                obs_index, next_index = torch.from_numpy(obs_pos), torch.from_numpy(next_pos)
        return cls(
            observations=torch.from_numpy(np.ascontiguousarray(dataset.observations, dtype=np.float32).copy()),
            actions=torch.from_numpy(np.array(dataset.actions, copy=True)),
            rewards=torch.from_numpy(np.ascontiguousarray(dataset.rewards, dtype=np.float32).copy()),
            next_observations=torch.from_numpy(
                np.ascontiguousarray(dataset.next_observations, dtype=np.float32).copy()
            ),
            terminations=torch.from_numpy(dataset.terminations.astype(np.float32)),
            truncations=torch.from_numpy(dataset.truncations.astype(np.float32)),
            observation_index=obs_index,
            next_observation_index=next_index,
            weights=weights,
        )

    def __len__(self) -> int:
        return self.size

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return tuple(self.observations.shape[1:])

    @property
    def is_discrete(self) -> bool:
        return self.actions.dtype == torch.int64

    def gather(self, indices: torch.Tensor) -> Batch:
        """The rows at ``indices`` (int64 tensor) as a :class:`Batch`."""
        return Batch(
            observations=self.observations.index_select(0, indices),
            actions=self.actions.index_select(0, indices),
            rewards=self.rewards.index_select(0, indices),
            next_observations=self.next_observations.index_select(0, indices),
            terminations=self.terminations.index_select(0, indices),
            truncations=self.truncations.index_select(0, indices),
            observation_index=None
            if self.observation_index is None
            else self.observation_index.index_select(0, indices),
            next_observation_index=(
                None if self.next_observation_index is None else self.next_observation_index.index_select(0, indices)
            ),
            weights=None if self.weights is None else self.weights.index_select(0, indices),
        )

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` rows drawn uniformly with replacement; the indices come from ``rng.integers``."""
        if batch_size <= 0:
            raise ValueError(f"TensorData.sample: batch_size must be positive, got {batch_size}")
        if self.size == 0:
            raise ValueError("TensorData.sample: cannot sample from an empty table")
        idx = rng.integers(0, self.size, size=batch_size, dtype=np.int64)
        return self.gather(torch.from_numpy(idx))


@runtime_checkable
class OfflineLearner(Protocol):
    """What Algorithm 2 (line 7, "any offline RL method") needs from a learner."""

    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step on ``batch``; returns the step's losses and diagnostics as floats."""
        ...

    def act(
        self, observations: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Actions for a batch of observations ``(B, *obs_shape)``: int64 ``(B,)`` or float32 ``(B, act_dim)``."""
        ...

    def fit(
        self, dataset: TransitionDataset, steps: int, rng: np.random.Generator, progress: bool = False
    ) -> dict[str, float]:
        """``steps`` updates on batches from ``dataset``, continuing from the current weights."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: weights, optimiser state, update count, noise generator."""
        ...

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state_dict`."""
        ...

    def as_policy(
        self, deterministic: bool = True, rng: np.random.Generator | None = None
    ) -> Callable[[np.ndarray], np.ndarray]:
        """A :class:`shiftrl.data.Policy` (batch of observations → batch of actions) backed by this learner."""
        ...


# ------------------------------------------------------------------------------------------------ spaces


@dataclass(frozen=True)
class ActionSpec:
    """The action space reduced to what the networks need."""

    discrete: bool
    """True for ``Discrete(n)``: the networks output one value per action."""
    n_actions: int
    """Number of discrete actions (0 for continuous)."""
    start: int
    """``Discrete.start``: environment action = network index + start (0 for continuous)."""
    act_dim: int
    """Continuous action dimension (0 for discrete)."""
    low: np.ndarray
    """Continuous lower bounds, float32 ``(act_dim,)`` (empty for discrete)."""
    high: np.ndarray
    """Continuous upper bounds, float32 ``(act_dim,)`` (empty for discrete)."""


def action_spec(space: gym.spaces.Space[Any]) -> ActionSpec:
    """Validate ``space`` (``Discrete`` or a bounded 1-D ``Box``) and describe it."""
    empty = np.zeros(0, dtype=np.float32)
    if isinstance(space, gym.spaces.Discrete):
        if int(space.n) < 2:
            raise ValueError(f"action_space: a Discrete space needs at least 2 actions, got {space}")
        return ActionSpec(True, int(space.n), int(space.start), 0, empty, empty)
    if isinstance(space, gym.spaces.Box):
        if len(space.shape) != 1:
            raise ValueError(f"action_space: a Box action space must be 1-D (act_dim,), got shape {space.shape}")
        low = np.asarray(space.low, dtype=np.float32)
        high = np.asarray(space.high, dtype=np.float32)
        if not (np.isfinite(low).all() and np.isfinite(high).all()):
            raise ValueError(f"action_space: Box bounds must be finite (a tanh policy needs them), got {space}")
        if not (high > low).all():
            raise ValueError(f"action_space: Box needs high > low in every dimension, got {space}")
        return ActionSpec(False, 0, 0, int(space.shape[0]), low, high)
    raise TypeError(f"action_space: expected gymnasium.spaces.Discrete or Box, got {type(space).__name__}")


def observation_shape(space: gym.spaces.Space[Any]) -> tuple[int, ...]:
    """Shape of one observation of a ``Box`` space (any rank; networks flatten it)."""
    if not isinstance(space, gym.spaces.Box):
        raise TypeError(
            f"observation_space: expected gymnasium.spaces.Box (e.g. one-hot or kinematics features), "
            f"got {type(space).__name__}"
        )
    if len(space.shape) == 0:
        raise ValueError("observation_space: expected a Box with at least one dimension, got shape ()")
    return tuple(int(d) for d in space.shape)


@contextmanager
def seeded_init(seed: int) -> Iterator[None]:
    """Build modules inside this block: their initial weights depend on ``seed`` only, global RNG untouched."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


# ------------------------------------------------------------------------------------------------ base
class LearnerPolicy:
    """The :class:`shiftrl.data.Policy` of :meth:`LearnerBase.as_policy`: ``learner.act`` with fixed arguments.

    A class rather than a closure so that it pickles (with the learner's weights at that moment) to the workers
    of :class:`~shiftrl.envs.pool.EnvPool`; in this process it always acts with the learner's *current* weights.
    """

    def __init__(self, learner: LearnerBase, deterministic: bool, rng: np.random.Generator | None) -> None:
        self.learner = learner
        self.deterministic = deterministic
        self.rng = rng

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        return self.learner.act(observations, deterministic=self.deterministic, rng=self.rng)

    def reseed(self, rng: np.random.Generator) -> None:
        """Draw the sampling noise from ``rng`` from now on (a deterministic policy draws nothing)."""
        self.rng = rng

    @property
    def action_offset(self) -> int:
        """The environment action of :meth:`action_probabilities`' column 0 (``Discrete.start``)."""
        return self.learner.spec.start

    def action_probabilities(self, observations: np.ndarray) -> np.ndarray:
        """π(a|s) ``(B, n_actions)`` with the learner's current weights (:meth:`LearnerBase.action_probabilities`)."""
        return self.learner.action_probabilities(observations)

    def action_log_density(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """log π(a|s) ``(B,)`` of continuous actions (:meth:`LearnerBase.action_log_density`)."""
        return self.learner.action_log_density(observations, actions)

    def __repr__(self) -> str:
        return f"LearnerPolicy({type(self.learner).__name__}, deterministic={self.deterministic})"


class LearnerBase(ABC):
    """Shared machinery: validation, one-sync metrics with NaN/inf checks, ``fit``, policies, checkpoints.

    Subclasses build their networks in ``_build`` (called under :func:`seeded_init`), register them in
    ``self._networks`` (name → module; includes target networks) and compute every loss of one update in
    ``_losses``. The base class then checks all metrics for finiteness *before* any weight changes, runs a single
    backward pass of the summed losses (the actor/critic/temperature graphs are disjoint — each loss only reaches
    its own parameters — so this equals separate backward passes), one optimiser step and the Polyak update.
    """

    algorithm: ClassVar[str]
    """Registry name (``"awac"``, ``"iql"``, ``"sac"``); stored in checkpoints."""

    def __init__(
        self,
        observation_space: gym.spaces.Space[Any],
        action_space: gym.spaces.Space[Any],
        config: Any,
        seed: int,
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise TypeError(f"seed: expected an int, got {type(seed).__name__}")
        self.config = config
        self.seed = int(seed)
        self.obs_shape = observation_shape(observation_space)
        self.obs_dim = int(np.prod(self.obs_shape))
        self.spec = action_spec(action_space)
        self.observation_space = observation_space
        self.action_space = action_space
        # Affine map between environment units and the tanh policy's [-1, 1] (continuous only).
        self._act_mid = torch.from_numpy((self.spec.high + self.spec.low) / 2)
        self._act_half = torch.from_numpy((self.spec.high - self.spec.low) / 2)
        self._generator = torch.Generator().manual_seed(self.seed)
        self._step = 0
        self._networks: dict[str, nn.Module] = {}
        # Observation standardisation (``observation_normalisation="dataset"``): fixed by the first ``fit``.
        self._obs_mean: torch.Tensor | None = None
        self._obs_std: torch.Tensor | None = None
        with seeded_init(self.seed):
            self._build()
        self._optimizer = self._make_optimizer()
        self._adam = LeanAdam(self._optimizer)
        self._online_params, self._target_params = self._polyak_pairs()
        self._actor_params: list[torch.Tensor] = []
        self._actor_avg_params: list[torch.Tensor] = []
        if "actor_polyak" in self._networks:
            self._actor_params = list(self.actor.parameters())
            self._actor_avg_params = list(self._networks["actor_polyak"].parameters())

    # ----------------------------------------------------------------- to implement
    @abstractmethod
    def _build(self) -> None:
        """Create networks (under the seeded RNG) and register them in ``self._networks``."""

    def _build_actor_critics(self) -> None:
        """The actor and the critic ensemble with its frozen target copy, shared by AWAC, IQL and SAC.

        Discrete: a categorical actor and critics Q(s, ·) with one output per action; continuous: a tanh-Gaussian
        actor and critics Q(s, a). Built in this order (actor, critics, target) so initialisation is fixed by the seed.
        """
        from shiftrl.learners.networks import CategoricalPolicy, EnsembleMLP, TanhGaussianPolicy

        cfg, spec = self.config, self.spec
        if spec.discrete:
            self.actor: CategoricalPolicy | TanhGaussianPolicy = CategoricalPolicy(
                self.obs_dim, spec.n_actions, cfg.hidden_sizes
            )
            critic_in, critic_out = self.obs_dim, spec.n_actions
        else:
            self.actor = TanhGaussianPolicy(
                self.obs_dim, spec.act_dim, cfg.hidden_sizes, cfg.log_std_min, cfg.log_std_max
            )
            critic_in, critic_out = self.obs_dim + spec.act_dim, 1
        eps = self._layer_norm_eps()
        self.critic = EnsembleMLP(cfg.n_critics, critic_in, cfg.hidden_sizes, critic_out, eps)
        self.critic_target = EnsembleMLP(cfg.n_critics, critic_in, cfg.hidden_sizes, critic_out, eps)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self._networks.update({"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target})
        if self._actor_polyak() is not None:
            # A copy, not a new draw: the seeded initialisation of everything built after it stays the same.
            self.actor_polyak: CategoricalPolicy | TanhGaussianPolicy = copy.deepcopy(self.actor).requires_grad_(False)
            self._networks["actor_polyak"] = self.actor_polyak

    def _layer_norm_eps(self) -> float | None:
        """The critics' (and IQL's value network's) LayerNorm epsilon, or None without ``critic_layer_norm``."""
        return float(self.config.layer_norm_eps) if getattr(self.config, "critic_layer_norm", False) else None

    def _actor_polyak(self) -> float | None:
        """Polyak rate of the acting actor copy (``actor_polyak``), or None: the trained actor acts."""
        rate = getattr(self.config, "actor_polyak", None)
        return None if rate is None else float(rate)

    @property
    def acting_actor(self) -> CategoricalPolicy | TanhGaussianPolicy:
        """The actor behind :meth:`act`, :meth:`as_policy` and the policy's probabilities/densities: the
        Polyak-averaged copy when ``actor_polyak`` is set, else the trained actor itself."""
        return self.actor_polyak if "actor_polyak" in self._networks else self.actor

    @abstractmethod
    def _param_groups(self) -> list[dict[str, Any]]:
        """Adam parameter groups (``params``, ``lr``) — one optimiser, one step, for all networks."""

    @abstractmethod
    def _polyak_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """(online, target) parameter lists for the Polyak average (may be empty)."""

    @abstractmethod
    def _losses(self, batch: Batch, metrics: bool = True) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(sum of losses to minimise, metrics as 0-d tensors) for one batch; must not change any weight.

        ``metrics=False``: the caller only needs the sum, and a learner may skip its diagnostics."""

    @abstractmethod
    def _act_tensor(self, obs: torch.Tensor, deterministic: bool, noise: np.random.Generator | None) -> torch.Tensor:
        """Actions in network units (indices, or [-1, 1] for continuous) for flat-or-shaped ``obs``."""

    # ----------------------------------------------------------------- public API
    def __repr__(self) -> str:
        spec = self.spec
        kind = f"discrete, n_actions={spec.n_actions}" if spec.discrete else f"continuous, act_dim={spec.act_dim}"
        return f"{type(self).__name__}({kind}, obs_shape={self.obs_shape}, seed={self.seed}, updates={self._step})"

    @property
    def n_updates(self) -> int:
        """Number of updates done so far (the step number in NaN errors)."""
        return self._step

    def _make_optimizer(self) -> torch.optim.Adam:
        # One Adam over every network (one param group each): a single step call per update. fused=True runs
        # the whole step as one kernel per group; measured ~10% more updates/s than foreach=True here.
        return torch.optim.Adam(self._param_groups(), fused=True)

    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step on ``batch``; raises ``FloatingPointError`` (before touching weights) on NaN/inf."""
        return self._update(batch, metrics=True)

    def _update(self, batch: Batch, metrics: bool) -> dict[str, float]:
        """:meth:`update`; with ``metrics=False`` (``fit``, outside its metrics window) the diagnostics are neither
        computed nor returned and the finiteness check reads the summed loss only; the gradient step is the same.
        """
        if self._obs_mean is not None:
            batch = self._standardised(batch)
        if getattr(self.config, "actor_lr_schedule", "constant") == "cosine":
            # Group 0 is the actor in every learner; LeanAdam reads the group's lr at each step.
            factor = cosine_lr_factor(self._step, int(self.config.actor_lr_schedule_steps))
            self._optimizer.param_groups[0]["lr"] = float(self.config.actor_lr) * factor
        total, named = self._losses(batch, metrics)
        if metrics:
            values = self._checked_values(named)  # the one sync per update
        else:
            values = {}
            if not math.isfinite(float(total.detach())):  # the one sync per update
                self._checked_values(self._losses(batch)[1])  # a non-finite sum has a non-finite part: name it
                raise FloatingPointError(
                    f"{type(self).__name__}: the summed loss became {float(total.detach())} at update step {self._step}"
                )
        self._adam.zero_grad()
        total.backward()  # type: ignore[no-untyped-call]
        self._adam.step()
        if self._online_params:
            with torch.no_grad():
                torch._foreach_lerp_(self._target_params, self._online_params, self._tau())
        if self._actor_params:
            with torch.no_grad():
                torch._foreach_lerp_(self._actor_avg_params, self._actor_params, float(self.config.actor_polyak))
        self._step += 1
        return values

    def _checked_values(self, named: dict[str, torch.Tensor]) -> dict[str, float]:
        """The metrics as floats (one sync); the precise ``FloatingPointError`` for the first non-finite one."""
        values = dict(zip(named, torch.stack([v.detach().float() for v in named.values()]).tolist(), strict=True))
        for name, value in values.items():
            if not math.isfinite(value):
                kind = "loss" if name.endswith("loss") else "metric"
                raise FloatingPointError(
                    f"{type(self).__name__}: {kind} {name!r} became {value} at update step {self._step}; "
                    f"weights are left as they were before this step (check the data for extreme rewards or "
                    f"observations, or lower the learning rates)"
                )
        return values

    def _standardised(self, batch: Batch) -> Batch:
        """``batch`` with observations and next observations standardised by the fixed dataset statistics."""
        assert self._obs_mean is not None and self._obs_std is not None
        return batch._replace(
            observations=standardise(batch.observations, self._obs_mean, self._obs_std),
            next_observations=standardise(batch.next_observations, self._obs_mean, self._obs_std),
        )

    def _fix_observation_statistics(self, data: TensorData) -> None:
        """On the first ``fit`` with ``observation_normalisation="dataset"``: the statistics of its observations.

        Fixed afterwards: later fits on grown data would otherwise shift the inputs under the trained networks."""
        if self._obs_mean is None and getattr(self.config, "observation_normalisation", "none") == "dataset":
            self._obs_mean, self._obs_std = observation_statistics(data.observations[: len(data)])

    def _tau(self) -> float:
        return float(self.config.tau)

    def _uses_tabular_inputs(self) -> bool:
        """Whether ``fit`` should give batches one-hot state ids (learners with a tabular path override this)."""
        return False

    def check_dataset(self, dataset: TransitionDataset | TensorData) -> None:
        """Raise a precise ``ValueError`` when ``dataset`` does not match this learner's spaces."""
        if dataset.obs_shape != self.obs_shape:
            raise ValueError(
                f"{type(self).__name__}: dataset observations have shape {dataset.obs_shape}, "
                f"expected {self.obs_shape} (the learner's observation_space)"
            )
        if dataset.is_discrete != self.spec.discrete:
            want = "discrete (int64 (N,))" if self.spec.discrete else f"continuous (float32 (N, {self.spec.act_dim}))"
            raise ValueError(f"{type(self).__name__}: dataset actions are the wrong kind; expected {want}")
        actions = dataset.actions
        if self.spec.discrete:
            arr = actions.numpy() if isinstance(actions, torch.Tensor) else np.asarray(actions)
            arr = arr[: len(dataset)]
            lo, hi = self.spec.start, self.spec.start + self.spec.n_actions
            bad = np.flatnonzero((arr < lo) | (arr >= hi))
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"{type(self).__name__}: dataset action {int(arr[i])} at index {i} is outside {lo}..{hi - 1}"
                )
        elif tuple(actions.shape[1:]) != (self.spec.act_dim,):
            raise ValueError(
                f"{type(self).__name__}: dataset actions have shape (N, {', '.join(map(str, actions.shape[1:]))}), "
                f"expected (N, {self.spec.act_dim})"
            )

    def fit(
        self,
        dataset: TransitionDataset | TensorData,
        steps: int,
        rng: np.random.Generator,
        progress: bool = False,
    ) -> dict[str, float]:
        """Run ``steps`` updates on batches sampled from ``dataset``, continuing from the current weights.

        Algorithm 2 calls this once per data-collection iteration with the grown dataset; weights, optimiser
        moments and the update counter carry over. Returns the mean of each metric over the last
        :data:`METRICS_WINDOW` updates (an empty dict when ``steps == 0``).
        """
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 0:
            raise ValueError(f"fit: steps must be a non-negative int, got {steps!r}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"fit: rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.check_dataset(dataset)
        data = (
            dataset
            if isinstance(dataset, TensorData)
            else TensorData.from_dataset(dataset, one_hot_index=self._uses_tabular_inputs())
        )
        self._fix_observation_statistics(data)
        batch_size = int(self.config.batch_size)
        window: deque[dict[str, float]] = deque(maxlen=METRICS_WINDOW)
        bar = None
        if progress:
            from rich.progress import Progress  # lazy: only a terminal user wants it

            bar = Progress(transient=True)
            bar.start()
            task = bar.add_task(f"{self.algorithm} updates", total=int(steps))
        try:
            first_logged = int(steps) - METRICS_WINDOW  # only the last updates' metrics are returned
            for i in range(int(steps)):
                step_metrics = self._update(data.sample(batch_size, rng), metrics=i >= first_logged)
                if step_metrics:
                    window.append(step_metrics)
                if bar is not None and (i + 1) % 100 == 0:
                    bar.update(task, completed=i + 1)
        finally:
            if bar is not None:
                bar.stop()
        if not window:
            return {}
        return {k: float(np.mean([m[k] for m in window])) for k in window[-1]}

    def _obs_tensor(self, observations: np.ndarray) -> torch.Tensor:
        obs = np.asarray(observations)
        if obs.shape[1:] != self.obs_shape or obs.ndim != len(self.obs_shape) + 1:
            raise ValueError(
                f"{type(self).__name__}.act: observations must be a batch of shape (B, "
                f"{', '.join(map(str, self.obs_shape))}), got {obs.shape}"
            )
        if obs.dtype.kind not in "fiub":
            raise TypeError(f"{type(self).__name__}.act: observations must be numeric, got dtype {obs.dtype}")
        arr = np.ascontiguousarray(obs, dtype=np.float32)
        if not arr.flags.writeable:  # datasets hand out read-only arrays; torch wants to own writable memory
            arr = arr.copy()
        # numpy's check: on the one-row batches of a rollout torch.isfinite costs more than the policy's forward.
        if not np.isfinite(arr).all():
            row = int(np.flatnonzero(~np.isfinite(arr.reshape(len(arr), -1)).all(1))[0])
            raise ValueError(f"{type(self).__name__}.act: observation {row} contains NaN/inf")
        tensor = torch.from_numpy(arr)
        if self._obs_mean is not None and self._obs_std is not None:  # the networks see standardised inputs
            return standardise(tensor, self._obs_mean, self._obs_std)
        return tensor

    def act(
        self, observations: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Actions for a batch ``(B, *obs_shape)``: int64 ``(B,)`` (discrete) or float32 ``(B, act_dim)``.

        ``deterministic`` picks the policy's mode (argmax / tanh of the mean); otherwise actions are sampled with
        noise drawn from ``rng`` (required then, so that rollouts are reproducible). ``observations`` are raw
        (the learner standardises them itself under ``observation_normalisation``); the acting actor is
        :attr:`acting_actor`.
        """
        if not deterministic and not isinstance(rng, np.random.Generator):
            raise ValueError(f"{type(self).__name__}.act: deterministic=False needs an np.random.Generator rng")
        obs = self._obs_tensor(observations)
        with torch.no_grad():
            out = self._act_tensor(obs, deterministic, None if deterministic else rng)
        if self.spec.discrete:
            indices: np.ndarray = out.numpy().astype(np.int64) + self.spec.start
            return indices
        actions: np.ndarray = (out * self._act_half + self._act_mid).numpy()
        # Rounding in the affine map may overshoot a bound by an ulp; datasets check actions against the space.
        clipped: np.ndarray = np.clip(actions, self.spec.low, self.spec.high).astype(np.float32)
        return clipped

    def action_probabilities(self, observations: np.ndarray) -> np.ndarray:
        """π(a|s) of a discrete policy for a batch ``(B, *obs_shape)``: float64 ``(B, n_actions)``, rows summing to 1.

        Column ``j`` is the environment action ``Discrete.start + j``. Draws no randomness. Continuous actions
        have densities, not probabilities, and raise ``ValueError``.
        """
        from shiftrl.learners.networks import CategoricalPolicy, softmax_policy

        actor = self.acting_actor
        if not self.spec.discrete or not isinstance(actor, CategoricalPolicy):
            raise ValueError(f"{type(self).__name__}.action_probabilities: only defined for discrete actions")
        obs = self._obs_tensor(observations)
        with torch.no_grad():
            probs, _ = softmax_policy(actor(obs))
        out: np.ndarray = probs.double().numpy()
        return out

    def action_log_density(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """log π(a|s) of a continuous policy in the tanh policy's unit box [-1, 1]^D: float64 ``(B,)``.

        ``actions`` are in the environment's units; the density is that of the squashed action u = (a − mid)/half
        (a uniform choice has log density −D·log 2 there, whatever the Box's bounds). Draws no randomness.
        Discrete actions have probabilities (:meth:`action_probabilities`) and raise ``ValueError``.
        """
        from shiftrl.learners.losses import atanh_clipped, tanh_gaussian_log_prob
        from shiftrl.learners.networks import TanhGaussianPolicy

        actor = self.acting_actor
        if self.spec.discrete or not isinstance(actor, TanhGaussianPolicy):
            raise ValueError(f"{type(self).__name__}.action_log_density: only defined for continuous actions")
        obs = self._obs_tensor(observations)
        act = torch.as_tensor(np.asarray(actions, dtype=np.float32)).reshape(len(obs), self.spec.act_dim)
        with torch.no_grad():
            mean, log_std = actor(obs.flatten(1))
            log_prob = tanh_gaussian_log_prob(mean, log_std, atanh_clipped(self._to_unit_actions(act)))
        return np.asarray(log_prob.numpy(), dtype=np.float64)

    def as_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None) -> LearnerPolicy:
        """A policy callable (batch → batch) that always uses this learner's *current* weights."""
        if not deterministic and not isinstance(rng, np.random.Generator):
            raise ValueError(f"{type(self).__name__}.as_policy: deterministic=False needs an np.random.Generator rng")
        return LearnerPolicy(self, deterministic, rng)

    # ----------------------------------------------------------------- helpers for subclasses
    def _to_unit_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Environment-unit continuous actions → [-1, 1] (the tanh policy's range)."""
        return (actions - self._act_mid) / self._act_half

    def _discrete_index(self, actions: torch.Tensor) -> torch.Tensor:
        return actions - self.spec.start if self.spec.start else actions

    # ----------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """A deep copy of weights (incl. targets), optimiser state, update count and the noise generator."""
        state: dict[str, Any] = {
            "algorithm": self.algorithm,
            "obs_shape": list(self.obs_shape),
            "discrete": self.spec.discrete,
            "action_dim": self.spec.n_actions if self.spec.discrete else self.spec.act_dim,
            "modules": {k: copy.deepcopy(m.state_dict()) for k, m in self._networks.items()},
            "optimizer": copy.deepcopy(self._optimizer.state_dict()),
            "step": self._step,
            "generator": self._generator.get_state().clone(),
        }
        if self._obs_mean is not None and self._obs_std is not None:  # absent otherwise: older files stay the same
            state["observation_statistics"] = {"mean": self._obs_mean.clone(), "std": self._obs_std.clone()}
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`; a checkpoint of another algorithm or shape raises ``ValueError``."""
        expected = {
            "algorithm": self.algorithm,
            "obs_shape": list(self.obs_shape),
            "discrete": self.spec.discrete,
            "action_dim": self.spec.n_actions if self.spec.discrete else self.spec.act_dim,
        }
        for key, want in expected.items():
            if key not in state:
                raise ValueError(f"{type(self).__name__}.load_state_dict: checkpoint has no {key!r} entry")
            got = (
                list(state[key]) if isinstance(state[key], Sequence) and not isinstance(state[key], str) else state[key]
            )
            if got != want:
                raise ValueError(
                    f"{type(self).__name__}.load_state_dict: checkpoint {key} is {got!r}, expected {want!r}"
                )
        modules = state["modules"]
        if set(modules) != set(self._networks):
            raise ValueError(
                f"{type(self).__name__}.load_state_dict: checkpoint networks {sorted(modules)}, "
                f"expected {sorted(self._networks)}"
            )
        for key, module in self._networks.items():
            module.load_state_dict(modules[key])
        self._optimizer.load_state_dict(state["optimizer"])
        self._adam.invalidate()
        self._step = int(state["step"])
        self._generator.set_state(state["generator"])
        stats = state.get("observation_statistics")  # checkpoints before observation_normalisation have none
        self._obs_mean = None if stats is None else stats["mean"].clone()
        self._obs_std = None if stats is None else stats["std"].clone()
