"""`TransitionDataset`: a frozen, validated table of transitions with Gymnasium/Minari field names."""

from __future__ import annotations

import itertools
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from shiftrl._io import atomic_save_npz

__all__ = ["FORMAT_VERSION", "TransitionDataset", "check_discrete_actions"]

FORMAT_VERSION = 1
"""Version of the ``.npz`` layout written by :meth:`TransitionDataset.save`."""

_CORE = ("observations", "actions", "rewards", "next_observations", "terminations", "truncations")
_MAGIC = "shiftrl.TransitionDataset"


def _readonly(array: np.ndarray) -> np.ndarray:
    # Own a contiguous copy, then freeze it: a dataset is a value, and callers keep their arrays.
    out = np.array(array, copy=True, order="C")
    out.flags.writeable = False
    return out


def _float_rewards(rewards: np.ndarray, n: int) -> np.ndarray:
    """Checked rewards: numeric ``(n,)`` and finite, as float32 (not copied when already float32)."""
    if rewards.ndim != 1 or rewards.dtype.kind not in "fiub":
        raise ValueError(f"rewards: expected a numeric array of shape ({n},), got {rewards.dtype} {rewards.shape}")
    out = rewards.astype(np.float32, copy=False)
    _first_nonfinite("rewards", out)
    return out


def _frozen(array: np.ndarray) -> np.ndarray:
    # A new array (or a view of a frozen one) made by a dataset operation: C-contiguous and read-only, in place.
    out = np.ascontiguousarray(array)
    out.flags.writeable = False
    return out


def check_discrete_actions(actions: np.ndarray, space: gym.spaces.Discrete, prefix: str = "") -> None:
    """Raise ``ValueError`` unless ``actions`` are integers of shape ``(N,)`` inside ``space``.

    The message names the first bad index and value; ``prefix`` says where the actions came from.
    """
    n = len(actions)
    if actions.ndim != 1 or actions.dtype.kind not in "iu":
        raise ValueError(
            f"{prefix}actions: expected integer actions of shape ({n},) for {space}, got {actions.dtype} {actions.shape}"
        )
    low, high = int(space.start), int(space.start + space.n)
    bad = np.flatnonzero((actions < low) | (actions >= high))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{prefix}actions: value {int(actions[i])} at index {i} is outside {space} (expected {low}..{high - 1})"
        )


def _first_nonfinite(name: str, array: np.ndarray) -> None:
    if array.dtype.kind != "f":
        return
    bad = ~np.isfinite(array)
    if bad.any():
        flat = int(np.flatnonzero(bad.reshape(len(array), -1).any(axis=1))[0])
        value = array[flat]
        raise ValueError(f"{name}: non-finite value at index {flat} (got {value!r}); expected finite numbers")


@dataclass(frozen=True, repr=False, eq=False)
class TransitionDataset:
    """A batch of transitions ``(s, a, r, s')`` with separate termination and truncation flags.

    All columns have the same length ``N``. ``observations`` and ``next_observations`` are float32
    ``(N, *obs_shape)``; ``actions`` are int64 ``(N,)`` for discrete spaces or float32 ``(N, act_dim)`` for
    continuous ones; ``rewards`` float32 ``(N,)``; ``terminations``/``truncations`` bool ``(N,)`` — never merged:
    a termination stops bootstrapping, a truncation does not. ``episode_ids`` (int64) and ``infos`` columns
    (e.g. ``collision``) are optional.

    Arrays are copied and made read-only at construction; every operation returns a new dataset.

    Args:
        action_space: when given, actions are checked against it (dtype, shape, range).
        allow_empty: an empty dataset is an error unless this is set — empty data is nearly always a bug upstream.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    episode_ids: np.ndarray | None = None
    infos: Mapping[str, np.ndarray] = field(default_factory=dict)
    action_space: gym.spaces.Space[Any] | None = field(default=None, compare=False)
    allow_empty: bool = field(default=False, compare=False)

    _FORMAT_VERSION: ClassVar[int] = FORMAT_VERSION

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen dataclass: normalise fields once, here
        obs = np.asarray(self.observations)
        nobs = np.asarray(self.next_observations)
        if obs.ndim < 1:
            raise ValueError(f"observations: expected an array of shape (N, ...), got a scalar {obs!r}")
        n = len(obs)
        columns: dict[str, np.ndarray] = {
            "observations": obs,
            "actions": np.asarray(self.actions),
            "rewards": np.asarray(self.rewards),
            "next_observations": nobs,
            "terminations": np.asarray(self.terminations),
            "truncations": np.asarray(self.truncations),
        }
        if self.episode_ids is not None:
            columns["episode_ids"] = np.asarray(self.episode_ids)
        for key, value in self.infos.items():
            columns[f"infos[{key!r}]"] = np.asarray(value)
        for name, col in columns.items():
            if col.ndim == 0 or len(col) != n:
                got = "a scalar" if col.ndim == 0 else f"length {len(col)}"
                raise ValueError(f"{name}: expected length {n} (as observations), got {got}")
        if n == 0 and not self.allow_empty:
            raise ValueError("dataset is empty (0 transitions); pass allow_empty=True if that is intended")
        if obs.shape != nobs.shape:
            raise ValueError(f"next_observations: expected shape {obs.shape} (as observations), got {nobs.shape}")
        if obs.dtype != nobs.dtype:
            raise ValueError(f"next_observations: expected dtype {obs.dtype} (as observations), got {nobs.dtype}")
        for name in ("observations", "next_observations"):
            if columns[name].dtype.kind not in "fiub":
                raise TypeError(f"{name}: expected a numeric array, got dtype {columns[name].dtype}")
        obs = obs.astype(np.float32, copy=False)
        nobs = nobs.astype(np.float32, copy=False)
        _first_nonfinite("observations", obs)
        _first_nonfinite("next_observations", nobs)

        rewards = _float_rewards(columns["rewards"], n)

        actions = self._check_actions(columns["actions"], n)
        flags = {}
        for name in ("terminations", "truncations"):
            col = columns[name]
            if col.ndim != 1:
                raise ValueError(f"{name}: expected shape ({n},), got {col.shape}")
            if col.dtype != np.bool_:
                if col.dtype.kind not in "iu" or not np.isin(col, (0, 1)).all():
                    raise TypeError(f"{name}: expected booleans, got dtype {col.dtype}")
            flags[name] = col.astype(np.bool_, copy=False)

        episode_ids = None
        if self.episode_ids is not None:
            ep = columns["episode_ids"]
            if ep.ndim != 1 or ep.dtype.kind not in "iu":
                raise TypeError(f"episode_ids: expected integers of shape ({n},), got {ep.dtype} {ep.shape}")
            episode_ids = _readonly(ep.astype(np.int64, copy=False))

        infos: dict[str, np.ndarray] = {}
        for key, value in self.infos.items():
            col = np.asarray(value)
            if col.dtype == object:
                raise TypeError(f"infos[{key!r}]: expected a numeric or boolean column, got dtype object")
            _first_nonfinite(f"infos[{key!r}]", col)
            infos[key] = _readonly(col)

        set_(self, "observations", _readonly(obs))
        set_(self, "next_observations", _readonly(nobs))
        set_(self, "actions", _readonly(actions))
        set_(self, "rewards", _readonly(rewards))
        set_(self, "terminations", _readonly(flags["terminations"]))
        set_(self, "truncations", _readonly(flags["truncations"]))
        set_(self, "episode_ids", episode_ids)
        set_(self, "infos", dict(sorted(infos.items())))

    def _check_actions(self, actions: np.ndarray, n: int) -> np.ndarray:
        space = self.action_space
        if isinstance(space, gym.spaces.Discrete):
            check_discrete_actions(actions, space)
        elif isinstance(space, gym.spaces.Box):
            if actions.shape[1:] != space.shape:
                raise ValueError(
                    f"actions: expected shape ({n}, {', '.join(map(str, space.shape))}), got {actions.shape}"
                )
            _first_nonfinite("actions", actions.astype(np.float64))
            outside = (actions < space.low - 1e-6) | (actions > space.high + 1e-6)
            bad = np.flatnonzero(outside.reshape(n, -1).any(axis=1))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"actions: {actions[i].tolist()} at index {i} is outside the action space {space}")
        elif space is not None:
            raise TypeError(f"action_space: only Discrete and Box are supported, got {type(space).__name__}")
        if actions.dtype.kind in "iub" and actions.ndim == 1:
            return actions.astype(np.int64, copy=False)
        if actions.dtype.kind in "fiu":
            if actions.ndim == 1:
                actions = actions[:, None]  # (N,) continuous -> (N, 1)
            out = actions.astype(np.float32, copy=False)
            _first_nonfinite("actions", out)
            return out
        raise TypeError(f"actions: expected integer or float actions, got dtype {actions.dtype}")

    # ------------------------------------------------------------------ views
    def __len__(self) -> int:
        return len(self.observations)

    @property
    def is_discrete(self) -> bool:
        """True when actions are integer indices (shape ``(N,)``)."""
        return self.actions.dtype == np.int64

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return tuple(self.observations.shape[1:])

    @property
    def action_shape(self) -> tuple[int, ...]:
        return tuple(self.actions.shape[1:])

    def __repr__(self) -> str:
        def desc(a: np.ndarray) -> str:
            return f"{a.dtype}{list(a.shape)}"

        parts = [f"n={len(self)}"] + [f"{name}={desc(getattr(self, name))}" for name in _CORE]
        if self.episode_ids is not None:
            n_ep = len(np.unique(self.episode_ids))
            parts.append(f"episode_ids={desc(self.episode_ids)} ({n_ep} episodes)")
        if self.infos:
            parts.append("infos={" + ", ".join(f"{k}: {desc(v)}" for k, v in self.infos.items()) + "}")
        return "TransitionDataset(" + ", ".join(parts) + ")"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TransitionDataset):
            return NotImplemented
        if (self.episode_ids is None) != (other.episode_ids is None) or self.infos.keys() != other.infos.keys():
            return False
        pairs = [(getattr(self, k), getattr(other, k)) for k in _CORE]
        if self.episode_ids is not None and other.episode_ids is not None:
            pairs.append((self.episode_ids, other.episode_ids))
        pairs += [(self.infos[k], other.infos[k]) for k in self.infos]
        return all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in pairs)

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def _derived(
        cls,
        columns: Mapping[str, np.ndarray],
        episode_ids: np.ndarray | None,
        infos: Mapping[str, np.ndarray],
    ) -> TransitionDataset:
        """A dataset from columns that dataset operations derived from valid datasets (concatenated, indexed or
        reused): the checks and copies of construction are skipped, because every value already passed them —
        re-checking 100k one-hot rows on every concatenation cost ~0.3 s per Algorithm 2 iteration. The arrays
        must be new or views of frozen arrays: they are frozen in place, never copied."""
        out = object.__new__(cls)
        set_ = object.__setattr__
        for k in _CORE:
            set_(out, k, _frozen(columns[k]))
        set_(out, "episode_ids", None if episode_ids is None else _frozen(episode_ids))
        set_(out, "infos", {k: _frozen(v) for k, v in sorted(infos.items())})
        set_(out, "action_space", None)
        set_(out, "allow_empty", True)
        return out

    def _columns(self) -> dict[str, Any]:
        cols: dict[str, Any] = {k: getattr(self, k) for k in _CORE}
        cols["episode_ids"] = self.episode_ids
        cols["infos"] = dict(self.infos)
        return cols

    # ------------------------------------------------------------- operations
    def subset(self, indices: np.ndarray | Sequence[int] | slice) -> TransitionDataset:
        """The transitions at ``indices`` (an index array, a boolean mask or a slice), as a new dataset."""
        idx = indices if isinstance(indices, slice) else np.asarray(indices)
        if isinstance(idx, np.ndarray):
            if idx.dtype == np.bool_:
                if idx.shape != (len(self),):
                    raise ValueError(f"subset: boolean mask must have shape ({len(self)},), got {idx.shape}")
            elif idx.dtype.kind not in "iu":
                raise TypeError(f"subset: expected integer indices or a boolean mask, got dtype {idx.dtype}")
            elif idx.size and (idx.max() >= len(self) or idx.min() < -len(self)):
                bad = int(idx[(idx >= len(self)) | (idx < -len(self))][0])
                raise IndexError(f"subset: index {bad} out of range for a dataset of {len(self)} transitions")
        cols = self._columns()
        return TransitionDataset._derived(
            {k: cols[k][idx] for k in _CORE},
            None if self.episode_ids is None else self.episode_ids[idx],
            {k: v[idx] for k, v in self.infos.items()},
        )

    def sample(self, batch_size: int, rng: np.random.Generator) -> TransitionDataset:
        """``batch_size`` transitions drawn uniformly with replacement (one vectorised draw from ``rng``)."""
        if batch_size <= 0:
            raise ValueError(f"sample: batch_size must be positive, got {batch_size}")
        if len(self) == 0:
            raise ValueError("sample: cannot sample from an empty dataset")
        return self.subset(rng.integers(0, len(self), size=batch_size))

    def with_rewards(self, rewards: np.ndarray) -> TransitionDataset:
        """A copy with ``rewards`` replaced (e.g. the relabelled source rewards r + Δr)."""
        rewards = np.asarray(rewards)
        if rewards.shape != (len(self),):
            raise ValueError(f"with_rewards: expected shape ({len(self)},), got {rewards.shape}")
        cols = self._columns()
        # The caller keeps its array (copied); the other columns are shared.
        cols["rewards"] = _readonly(_float_rewards(rewards, len(self)))
        return TransitionDataset._derived(cols, cols["episode_ids"], cols["infos"])

    def with_infos(self, **columns: np.ndarray) -> TransitionDataset:
        """A copy with info columns added or replaced."""
        cols = self._columns()
        cols["infos"] = {**cols["infos"], **columns}
        return TransitionDataset(**cols, allow_empty=True)  # type: ignore[arg-type]

    def concat(self, *others: TransitionDataset) -> TransitionDataset:
        """This dataset followed by ``others``; see :meth:`concat_all`."""
        return TransitionDataset.concat_all([self, *others])

    @staticmethod
    def concat_all(datasets: Sequence[TransitionDataset]) -> TransitionDataset:
        """Concatenate datasets with the same observation/action layout.

        Episode ids are kept only when every part has them, and are offset so that episodes of different parts
        never share an id. Info columns are kept where all parts have them.
        """
        if not datasets:
            raise ValueError("concat: expected at least one dataset, got none")
        first = datasets[0]
        for i, d in enumerate(datasets[1:], start=1):
            if d.obs_shape != first.obs_shape:
                raise ValueError(f"concat: dataset {i} has observation shape {d.obs_shape}, expected {first.obs_shape}")
            if d.actions.dtype != first.actions.dtype or d.action_shape != first.action_shape:
                raise ValueError(
                    f"concat: dataset {i} has actions {d.actions.dtype}{list(d.action_shape)}, "
                    f"expected {first.actions.dtype}{list(first.action_shape)}"
                )
        cols = {k: np.concatenate([getattr(d, k) for d in datasets]) for k in _CORE}
        episode_ids = None
        if all(d.episode_ids is not None for d in datasets):
            parts, offset = [], 0
            for d in datasets:
                assert d.episode_ids is not None
                parts.append(d.episode_ids + offset)
                if len(d.episode_ids):
                    offset = int(parts[-1].max()) + 1
            episode_ids = np.concatenate(parts)
        keys = set(first.infos).intersection(*(d.infos for d in datasets[1:]))
        infos = {k: np.concatenate([d.infos[k] for d in datasets]) for k in sorted(keys)}
        return TransitionDataset._derived(cols, episode_ids, infos)

    def episode_boundaries(self) -> np.ndarray:
        """Start index of every episode, plus ``len(self)`` at the end (int64).

        Episodes are runs of equal ``episode_ids`` when present, otherwise runs ending at a termination or truncation.
        """
        n = len(self)
        if n == 0:
            return np.zeros(1, dtype=np.int64)
        if self.episode_ids is not None:
            starts = np.flatnonzero(np.diff(self.episode_ids) != 0) + 1
        else:
            ends = np.flatnonzero(self.terminations | self.truncations)
            starts = ends[ends < n - 1] + 1
        return np.concatenate([[0], starts, [n]]).astype(np.int64)

    def episodes(self) -> Iterator[TransitionDataset]:
        """Iterate over episodes (contiguous runs; see :meth:`episode_boundaries`)."""
        bounds = self.episode_boundaries()
        for start, stop in itertools.pairwise(bounds):
            yield self.subset(slice(int(start), int(stop)))

    # ------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        """Write to ``path`` (``.npz``, compressed, atomic: temp file + ``os.replace``)."""
        arrays: dict[str, np.ndarray] = {
            "__format__": np.array(_MAGIC),
            "__version__": np.array(FORMAT_VERSION, dtype=np.int64),
        }
        arrays.update({k: getattr(self, k) for k in _CORE})
        if self.episode_ids is not None:
            arrays["episode_ids"] = self.episode_ids
        for key, value in self.infos.items():
            arrays[f"infos/{key}"] = value
        return atomic_save_npz(path, **arrays)

    @classmethod
    def load(cls, path: str | Path, action_space: gym.spaces.Space[Any] | None = None) -> TransitionDataset:
        """Read a file written by :meth:`save`; a truncated, foreign or newer file raises ``ValueError``."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                files = set(npz.files)
                if "__format__" not in files or str(npz["__format__"]) != _MAGIC:
                    raise ValueError(f"{path}: not a shiftrl TransitionDataset file (no '{_MAGIC}' header)")
                version = int(npz["__version__"])
                if version > FORMAT_VERSION:
                    raise ValueError(
                        f"{path}: format version {version} is newer than this shiftrl reads ({FORMAT_VERSION})"
                    )
                missing = [k for k in _CORE if k not in files]
                if missing:
                    raise ValueError(f"{path}: missing field(s) {', '.join(missing)}")
                cols = {k: npz[k] for k in _CORE}
                episode_ids = npz["episode_ids"] if "episode_ids" in files else None
                infos = {k.split("/", 1)[1]: npz[k] for k in sorted(files) if k.startswith("infos/")}
        except FileNotFoundError:
            raise
        except (zipfile.BadZipFile, EOFError, OSError, KeyError) as exc:
            raise ValueError(f"{path}: corrupt or truncated dataset file ({type(exc).__name__}: {exc})") from None
        except ValueError as exc:
            if str(exc).startswith(str(path)):
                raise
            raise ValueError(f"{path}: corrupt or unreadable dataset file ({exc})") from None
        return cls(**cols, episode_ids=episode_ids, infos=infos, action_space=action_space, allow_empty=True)
