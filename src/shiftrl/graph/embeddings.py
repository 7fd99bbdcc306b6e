"""State and action embeddings φ: observation batches → int64 vertex keys (paper §4.2, "K-bins discretization").

:class:`IdentityEmbedding` (integer-valued / one-hot observations), :class:`KBinsEmbedding` (continuous ones),
:class:`CallableEmbedding` (any function), and :class:`ActionEmbedding`, which K-bins continuous actions the same
way ("merge similar actions and states") and maps a chosen key back to a real action (the mean data action of
that bin).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from shiftrl.graph.config import BinsStrategy, GraphConfig
from shiftrl.graph.storage import _as_int64, _KeyIndex

__all__ = [
    "ActionEmbedding",
    "CallableEmbedding",
    "Embedding",
    "IdentityEmbedding",
    "KBinsEmbedding",
    "ProjectionEmbedding",
    "embedding_from_state_dict",
    "make_action_embedding",
    "make_embedding",
]


def _mix64(columns: np.ndarray) -> np.ndarray:
    """Stable 64-bit mix of the rows of an int64 ``(N, D)`` array (splitmix64 rounds, never Python's ``hash``).

    Used when exact ``ravel_multi_index`` keys would overflow int64. Distinct rows collide with probability
    ~n²/2⁶⁵ (1e-10 for 50k states).
    """
    h = np.full(len(columns), 0x243F6A8885A308D3, dtype=np.uint64)
    for j in range(columns.shape[1]):  # loop over features only; each round is vectorised over rows
        h ^= columns[:, j].astype(np.int64).view(np.uint64)
        h += np.uint64(0x9E3779B97F4A7C15)
        h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    out: np.ndarray = h.view(np.int64)
    return out


def _flat_features(name: str, observations: np.ndarray) -> np.ndarray:
    """Observations ``(N, *shape)`` → finite float64 ``(N, D)``, or one precise error."""
    x = np.asarray(observations)
    if x.ndim < 1:
        raise ValueError(f"{name}: expected a batch of shape (N, ...), got a scalar")
    if x.dtype.kind not in "fiub":
        raise TypeError(f"{name}: expected a numeric array, got dtype {x.dtype}")
    flat = x.reshape(len(x), -1).astype(np.float64)  # (N, D)
    bad = np.flatnonzero(~np.isfinite(flat).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}: non-finite value in row {i} ({flat[i].tolist()}); expected finite numbers")
    return flat


def _check_n_features(name: str, expected: int | None, got: int) -> None:
    if expected is not None and expected != got:
        raise ValueError(f"{name}: expected {expected} features per row (as fitted), got {got}")


def _scalar(state: Mapping[str, np.ndarray], key: str) -> Any:
    if key not in state:
        raise KeyError(f"state dict: missing entry {key!r}")
    return np.asarray(state[key]).item()


def _expect_type(state: Mapping[str, np.ndarray], expected: str) -> None:
    got = _scalar(state, "type")
    if got != expected:
        raise ValueError(f"state dict: expected an embedding of type {expected!r}, got {got!r}")


@runtime_checkable
class Embedding(Protocol):
    """φ: maps a batch of observations ``(N, *obs_shape)`` to int64 keys ``(N,)`` (graph vertices)."""

    def fit(self, observations: np.ndarray) -> Embedding: ...

    def keys(self, observations: np.ndarray) -> np.ndarray: ...

    def state_dict(self) -> dict[str, np.ndarray]: ...

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None: ...


class IdentityEmbedding:
    """Exact keys for integer-valued observations (cell indices, coordinates, one-hot vectors).

    One feature: the key is the value itself. Several: a stable 64-bit mix of the integer row (:func:`_mix64`).
    Non-integral values are an error — K-bins them instead.
    """

    _CACHE_ROWS = 256
    """Batches up to this size (the behaviour policy's per-step calls) look their rows up in a cache of keys
    already mixed; larger ones (whole datasets) are mixed directly. :func:`_mix64` costs a handful of numpy calls
    per *feature*, ~1.3 ms for one 100-cell one-hot row and ~9 ms for the 693 cells of ``comb`` — most of a
    gridworld collection step before the cache (profiled before ``ce69afb``, 2026-12-15). The keys are the same
    either way."""

    _CACHE_LIMIT = 1 << 20
    """The cache is emptied when it holds more rows than this (it only ever saves time)."""

    def __init__(self) -> None:
        self.n_features: int | None = None
        self._cache: dict[bytes, int] = {}

    def __getstate__(self) -> dict[str, object]:
        # Copies sent to worker processes start with an empty cache.
        return {"n_features": self.n_features}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.n_features = state["n_features"]  # type: ignore[assignment]
        self._cache = {}

    def fit(self, observations: np.ndarray) -> IdentityEmbedding:
        """Record the feature count (checked by later :meth:`keys` calls); there is nothing else to learn."""
        self.n_features = _flat_features("observations", observations).shape[1]
        return self

    def keys(self, observations: np.ndarray) -> np.ndarray:
        x = _flat_features("observations", observations)
        _check_n_features("observations", self.n_features, x.shape[1])
        bad = np.flatnonzero(((x != np.round(x)) | (np.abs(x) >= 2.0**53)).any(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"observations: row {i} ({x[i].tolist()}) is not integer-valued; IdentityEmbedding needs "
                "integer features (use KBinsEmbedding for continuous ones)"
            )
        ints = x.astype(np.int64)  # (N, D)
        if ints.shape[1] == 1:
            single: np.ndarray = ints[:, 0].copy()
            return single
        if len(ints) > self._CACHE_ROWS:
            return _mix64(ints)
        rows = [row.tobytes() for row in ints]
        cache = self._cache
        missing = [i for i, row in enumerate(rows) if row not in cache]
        if missing:
            if len(cache) + len(missing) > self._CACHE_LIMIT:
                cache.clear()
            for i, key in zip(missing, _mix64(ints[missing]).tolist(), strict=True):
                cache[rows[i]] = key
        out = np.fromiter((cache[row] for row in rows), dtype=np.int64, count=len(rows))
        return out

    def state_dict(self) -> dict[str, np.ndarray]:
        return {
            "type": np.array("identity"),
            "n_features": np.array(-1 if self.n_features is None else self.n_features),
        }

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _expect_type(state, "identity")
        n = int(_scalar(state, "n_features"))
        self.n_features = None if n < 0 else n


class KBinsEmbedding:
    """K-bins discretisation (scikit-learn ``KBinsDiscretizer``, ordinal) of chosen features, then one key per cell.

    Bin edges come from ``KBinsDiscretizer.fit``; :meth:`keys` applies them itself (``searchsorted`` on the
    inner edges, exactly as scikit-learn's ``transform``), so a loaded state gives bit-identical keys. The key is
    ``np.ravel_multi_index`` of the bin indices over the fitted ``n_bins_`` — exact — unless that product
    overflows int64, when a stable 64-bit mix replaces it.
    """

    def __init__(
        self,
        n_bins: int = 10,
        strategy: BinsStrategy = "quantile",
        features: Sequence[int] | None = None,
        random_state: int = 0,
    ) -> None:
        if n_bins < 2:
            raise ValueError(f"KBinsEmbedding.n_bins: expected an integer >= 2, got {n_bins}")
        if strategy not in ("uniform", "quantile", "kmeans"):
            raise ValueError(f"KBinsEmbedding.strategy: expected 'uniform', 'quantile' or 'kmeans', got {strategy!r}")
        self.n_bins = int(n_bins)
        self.strategy: BinsStrategy = strategy
        self.features: tuple[int, ...] | None = None if features is None else tuple(int(i) for i in features)
        if self.features is not None and (not self.features or min(self.features) < 0):
            raise ValueError(f"KBinsEmbedding.features: expected non-empty non-negative indices, got {features!r}")
        self.random_state = int(random_state)
        self.n_features_in: int | None = None
        self.bin_edges: list[np.ndarray] = []
        self.n_bins_: np.ndarray = np.zeros(0, dtype=np.int64)

    @property
    def is_fitted(self) -> bool:
        return self.n_features_in is not None

    def _select(self, x: np.ndarray) -> np.ndarray:
        if self.features is None:
            return x
        if max(self.features) >= x.shape[1]:
            raise ValueError(
                f"KBinsEmbedding.features: index {max(self.features)} out of range for {x.shape[1]} features"
            )
        return x[:, list(self.features)]

    def fit(self, observations: np.ndarray) -> KBinsEmbedding:
        from sklearn.preprocessing import KBinsDiscretizer  # lazy: sklearn import is slow

        x = _flat_features("observations", observations)
        if len(x) == 0:
            raise ValueError("KBinsEmbedding.fit: got 0 observations; expected at least one")
        sel = self._select(x)
        disc = KBinsDiscretizer(
            n_bins=self.n_bins, encode="ordinal", strategy=self.strategy, random_state=self.random_state
        )
        with warnings.catch_warnings():
            # Constant features and collapsed bins are expected (e.g. a lane index): sklearn then drops bins,
            # which the fitted n_bins_ already reflects, so its warnings carry no information for us.
            warnings.simplefilter("ignore")
            disc.fit(sel)
        self.bin_edges = [np.asarray(e, dtype=np.float64) for e in disc.bin_edges_]
        self.n_bins_ = np.asarray(disc.n_bins_, dtype=np.int64)
        self.n_features_in = x.shape[1]
        return self

    def bins(self, observations: np.ndarray) -> np.ndarray:
        """Ordinal bin index of every selected feature, int64 ``(N, d)``."""
        if self.n_features_in is None:
            raise RuntimeError("KBinsEmbedding: call fit(observations) before keys()/bins()")
        x = _flat_features("observations", observations)
        _check_n_features("observations", self.n_features_in, x.shape[1])
        sel = self._select(x)
        out = np.empty(sel.shape, dtype=np.int64)
        for j, edges in enumerate(self.bin_edges):  # per feature; vectorised over rows
            out[:, j] = np.searchsorted(edges[1:-1], sel[:, j], side="right")
        return out

    def keys(self, observations: np.ndarray) -> np.ndarray:
        b = self.bins(observations)
        if math.prod(int(k) for k in self.n_bins_) < 2**62:
            out: np.ndarray = np.ravel_multi_index(tuple(b.T), tuple(int(k) for k in self.n_bins_)).astype(np.int64)
            return out
        return _mix64(b)

    def bin_centres(self, bins: np.ndarray) -> np.ndarray:
        """Midpoint of each selected feature's bin, float64 ``(N, d)`` (outer bins: their finite edge)."""
        out = np.empty(bins.shape, dtype=np.float64)
        for j, edges in enumerate(self.bin_edges):
            lo, hi = edges[bins[:, j]], edges[bins[:, j] + 1]
            out[:, j] = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), np.where(np.isfinite(lo), lo, hi))
        return out

    def state_dict(self) -> dict[str, np.ndarray]:
        lengths = np.array([len(e) for e in self.bin_edges], dtype=np.int64)
        return {
            "type": np.array("kbins"),
            "n_bins": np.array(self.n_bins),
            "strategy": np.array(self.strategy),
            "features": np.array(self.features if self.features is not None else [], dtype=np.int64),
            "has_features": np.array(self.features is not None),
            "random_state": np.array(self.random_state),
            "n_features_in": np.array(-1 if self.n_features_in is None else self.n_features_in),
            "n_bins_": self.n_bins_.copy(),
            "edge_lengths": lengths,
            "edges": np.concatenate(self.bin_edges) if self.bin_edges else np.zeros(0),
        }

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _expect_type(state, "kbins")
        self.n_bins = int(_scalar(state, "n_bins"))
        strategy = str(_scalar(state, "strategy"))
        if strategy not in ("uniform", "quantile", "kmeans"):
            raise ValueError(f"state dict: unknown K-bins strategy {strategy!r}")
        self.strategy = strategy  # type: ignore[assignment]
        self.features = (
            tuple(int(i) for i in np.asarray(state["features"])) if bool(_scalar(state, "has_features")) else None
        )
        self.random_state = int(_scalar(state, "random_state"))
        n_in = int(_scalar(state, "n_features_in"))
        self.n_features_in = None if n_in < 0 else n_in
        self.n_bins_ = np.asarray(state["n_bins_"], dtype=np.int64).copy()
        lengths = np.asarray(state["edge_lengths"], dtype=np.int64)
        flat = np.asarray(state["edges"], dtype=np.float64)
        if int(lengths.sum()) != len(flat) or len(lengths) != len(self.n_bins_):
            raise ValueError("state dict: K-bins edges do not match their lengths / n_bins_")
        self.bin_edges = [e.copy() for e in np.split(flat, np.cumsum(lengths)[:-1])] if len(lengths) else []


class ProjectionEmbedding:
    """φ for many continuous features: K-bins of the first principal components of the standardised observations.

    K-bins of every raw feature gives K^d cells — 10¹⁷ for a 17-dimensional MuJoCo state — so a key essentially
    never repeats and the transition graph cannot act anywhere. Projecting first on the ``n_components``
    directions of largest variance (after scaling every feature to unit variance, so that no unit dominates) keeps
    K^n_components cells in the directions where the data actually vary.

    ``fit`` computes the mean, the scale and the components by an SVD (each component's sign is fixed so that its
    largest-magnitude loading is positive: an SVD's signs are arbitrary and could differ between LAPACK builds),
    then fits :class:`KBinsEmbedding` on the projections.
    """

    def __init__(
        self, n_components: int = 3, n_bins: int = 10, strategy: BinsStrategy = "quantile", random_state: int = 0
    ) -> None:
        if isinstance(n_components, bool) or not isinstance(n_components, int) or n_components < 1:
            raise ValueError(f"ProjectionEmbedding.n_components: expected an integer >= 1, got {n_components!r}")
        self.n_components = int(n_components)
        self.kbins = KBinsEmbedding(n_bins, strategy, None, random_state)
        self.mean = np.zeros(0)
        self.scale = np.zeros(0)
        self.components = np.zeros((0, 0))

    def project(self, observations: np.ndarray) -> np.ndarray:
        """``(N, n_components)`` coordinates of ``observations`` on the fitted components."""
        if not len(self.components):
            raise RuntimeError("ProjectionEmbedding: call fit(observations) before keys()/project()")
        x = _flat_features("observations", observations)
        _check_n_features("observations", len(self.mean), x.shape[1])
        out: np.ndarray = ((x - self.mean) / self.scale) @ self.components.T
        return out

    def fit(self, observations: np.ndarray) -> ProjectionEmbedding:
        x = _flat_features("observations", observations).astype(np.float64)
        if len(x) < 2:
            raise ValueError(f"ProjectionEmbedding.fit: expected at least 2 observations, got {len(x)}")
        if not np.isfinite(x).all():
            raise ValueError("ProjectionEmbedding.fit: observations hold NaN or inf")
        k = min(self.n_components, x.shape[1])
        self.mean = x.mean(axis=0)
        std = x.std(axis=0)
        self.scale = np.where(std > 0, std, 1.0)  # a constant feature carries no variance to project
        _, _, vt = np.linalg.svd((x - self.mean) / self.scale, full_matrices=False)
        comps = vt[:k]
        signs = np.sign(comps[np.arange(k), np.abs(comps).argmax(axis=1)])
        self.components = comps * signs[:, None]
        self.kbins.fit(self.project(x))
        return self

    def keys(self, observations: np.ndarray) -> np.ndarray:
        return self.kbins.keys(self.project(observations))

    def state_dict(self) -> dict[str, np.ndarray]:
        state = {f"kbins/{k}": v for k, v in self.kbins.state_dict().items()}
        state.update(
            type=np.array("pca"),
            n_components=np.array(self.n_components),
            mean=self.mean.copy(),
            scale=self.scale.copy(),
            components=self.components.copy(),
        )
        return state

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _expect_type(state, "pca")
        self.n_components = int(_scalar(state, "n_components"))
        self.mean = np.asarray(state["mean"], dtype=np.float64).copy()
        self.scale = np.asarray(state["scale"], dtype=np.float64).copy()
        self.components = np.asarray(state["components"], dtype=np.float64).reshape(-1, len(self.mean)).copy()
        self.kbins.load_state_dict({k.split("/", 1)[1]: v for k, v in state.items() if k.startswith("kbins/")})


class CallableEmbedding:
    """Any function ``observations (N, ...) -> int keys (N,)`` as an embedding (nothing to fit or save)."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray]) -> None:
        self.fn = fn

    def fit(self, observations: np.ndarray) -> CallableEmbedding:
        return self

    def keys(self, observations: np.ndarray) -> np.ndarray:
        n = len(observations)
        out = np.asarray(self.fn(observations))
        if out.shape != (n,) or out.dtype.kind not in "iu":
            raise TypeError(
                f"CallableEmbedding: fn must return integer keys of shape ({n},), got {out.dtype} {out.shape}"
            )
        return out.astype(np.int64)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"type": np.array("callable")}

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _expect_type(state, "callable")


def embedding_from_state_dict(state: Mapping[str, np.ndarray]) -> Embedding:
    """Rebuild an :class:`IdentityEmbedding` or :class:`KBinsEmbedding` from its ``state_dict()``."""
    kind = _scalar(state, "type")
    emb: Embedding
    if kind == "identity":
        emb = IdentityEmbedding()
    elif kind == "kbins":
        emb = KBinsEmbedding()
    elif kind == "pca":
        emb = ProjectionEmbedding()
    elif kind == "callable":
        raise ValueError(
            "state dict: a CallableEmbedding cannot be rebuilt from a state dict; construct it with the same "
            "function and pass it in"
        )
    else:
        raise ValueError(f"state dict: unknown embedding type {kind!r}")
    emb.load_state_dict(state)
    return emb


class ActionEmbedding:
    """K-bins keys for continuous actions, and the way back: a key decodes to the mean data action of its bin.

    :meth:`record` accumulates the actions seen per key (the graph builder records the actions behind its
    edges, the behaviour policy every executed action), so :meth:`decode` returns an action that was really
    taken, averaged over its bin; a key never recorded decodes to its bin centres.
    """

    def __init__(
        self,
        n_bins: int = 5,
        strategy: BinsStrategy = "uniform",
        random_state: int = 0,
        n_components: int | None = None,
    ) -> None:
        # n_components: K-bins of that many principal components of the actions (ProjectionEmbedding) instead of
        # K-bins of every action dimension. Why: K^act_dim cells (729 for 6 dimensions at K = 3) leave most
        # (φ(s), a) pairs with one or two samples, and eq. 8's max then picks the thin pairs (GraphConfig.action_phi).
        self.n_components = n_components
        self.bins: KBinsEmbedding | ProjectionEmbedding = (
            KBinsEmbedding(n_bins=n_bins, strategy=strategy, random_state=random_state)
            if n_components is None
            else ProjectionEmbedding(n_components, n_bins, strategy, random_state)
        )
        self._act_dim: int | None = None
        self._index = _KeyIndex()
        self._sums = np.zeros((0, 0))  # (n_keys, act_dim) float64
        self._counts = np.zeros(0, dtype=np.int64)

    @property
    def act_dim(self) -> int | None:
        return self._act_dim

    def fit(self, actions: np.ndarray) -> ActionEmbedding:
        """Fit the bins on ``(N, act_dim)`` actions and forget every recorded representative."""
        x = _flat_features("actions", actions)
        self.bins.fit(x)
        self._act_dim = x.shape[1]
        self._index = _KeyIndex()
        self._sums = np.zeros((0, self._act_dim))
        self._counts = np.zeros(0, dtype=np.int64)
        return self

    def keys(self, actions: np.ndarray) -> np.ndarray:
        return self.bins.keys(actions)

    def record(self, actions: np.ndarray) -> np.ndarray:
        """Add ``actions`` to their bins' running means; returns their keys."""
        x = _flat_features("actions", actions)
        keys = self.bins.keys(x)
        before = self._index.n
        rows = self._index.add(keys)
        if self._index.n > before:
            grow = self._index.n - before
            self._sums = np.concatenate([self._sums, np.zeros((grow, x.shape[1]))])
            self._counts = np.concatenate([self._counts, np.zeros(grow, dtype=np.int64)])
        np.add.at(self._sums, rows, x)
        np.add.at(self._counts, rows, 1)
        return keys

    def decode(self, keys: np.ndarray) -> np.ndarray:
        """Keys ``(B,)`` → float32 actions ``(B, act_dim)``: mean recorded action per key, else bin centres."""
        k = _as_int64("action keys", keys)
        rows = self._index.lookup(k)
        out = np.empty((len(k), self._act_dim or 0), dtype=np.float64)
        hit = rows >= 0
        out[hit] = self._sums[rows[hit]] / self._counts[rows[hit], None]
        if not hit.all():
            out[~hit] = self._centres(k[~hit])
        return out.astype(np.float32)

    def _centres(self, keys: np.ndarray) -> np.ndarray:
        if not isinstance(self.bins, KBinsEmbedding):
            raise ValueError(
                f"ActionEmbedding.decode: key {int(keys[0])} was never recorded, and a projection's bins do not "
                "invert to an action"
            )
        dims = tuple(int(n) for n in self.bins.n_bins_)
        if math.prod(dims) >= 2**62:
            raise ValueError(f"ActionEmbedding.decode: key {int(keys[0])} was never recorded and is not invertible")
        if ((keys < 0) | (keys >= math.prod(dims))).any():
            bad = int(keys[(keys < 0) | (keys >= math.prod(dims))][0])
            raise ValueError(f"ActionEmbedding.decode: key {bad} is outside the {dims} action bins")
        bins = np.stack(np.unravel_index(keys, dims), axis=1).astype(np.int64)  # (B, act_dim)
        return self.bins.bin_centres(bins)

    def state_dict(self) -> dict[str, np.ndarray]:
        state = {f"bins.{k}": v for k, v in self.bins.state_dict().items()}
        state.update(
            type=np.array("action_kbins" if self.n_components is None else "action_pca"),
            act_dim=np.array(-1 if self._act_dim is None else self._act_dim),
            rep_keys=self._index.keys.copy(),
            rep_sums=self._sums.copy(),
            rep_counts=self._counts.copy(),
        )
        return state

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        kind = _scalar(state, "type")
        if kind not in ("action_kbins", "action_pca"):
            raise ValueError(f"state dict: expected an 'action_kbins' or 'action_pca' state, got {kind!r}")
        bins_state = {k[5:]: v for k, v in state.items() if k.startswith("bins.")}
        if kind == "action_pca":
            self.bins = ProjectionEmbedding()
            self.n_components = int(_scalar(bins_state, "n_components"))
        else:
            self.bins = KBinsEmbedding()
            self.n_components = None
        self.bins.load_state_dict(bins_state)
        act_dim = int(_scalar(state, "act_dim")) if "act_dim" in state else -1
        # States saved before act_dim was stored: the K-bins know their input width.
        if act_dim < 0 and isinstance(self.bins, KBinsEmbedding):
            act_dim = -1 if self.bins.n_features_in is None else int(self.bins.n_features_in)
        self._act_dim = None if act_dim < 0 else act_dim
        self._index = _KeyIndex()
        self._index.add(np.asarray(state["rep_keys"], dtype=np.int64))
        self._sums = np.asarray(state["rep_sums"], dtype=np.float64).reshape(self._index.n, -1).copy()
        self._counts = np.asarray(state["rep_counts"], dtype=np.int64).copy()


def make_embedding(config: GraphConfig) -> Embedding:
    """The state embedding φ that ``config`` names (unfitted)."""
    if config.embedding == "identity":
        return IdentityEmbedding()
    return KBinsEmbedding(config.n_bins, config.bins_strategy, config.bins_features, config.random_state)


def make_action_embedding(config: GraphConfig) -> ActionEmbedding:
    """The continuous-action embedding that ``config`` names (unfitted)."""
    if config.action_phi == "pca":
        return ActionEmbedding(
            config.action_n_bins, config.action_bins_strategy, config.random_state, config.action_phi_components
        )
    return ActionEmbedding(config.action_n_bins, config.action_bins_strategy, config.random_state)
