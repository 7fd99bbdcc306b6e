"""Growable array storage behind :class:`shiftrl.graph.TransitionGraph`: columns, key indexes and adjacency lists.

Everything is numpy: amortised O(1) appends, vectorised batch lookups against sorted snapshots plus a small
unsorted tail, and per-parent child lists that are rebuilt into CSR form when they grow.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__: list[str] = []  # internal to the graph package

# Packed 64-bit codes identify pairs and edges: (sa_id << 32) | (dst << 1) | terminal, (vertex << 32) | action_id.
_MAX_ID = 2**31 - 1
_LOW32 = np.int64(0xFFFFFFFF)
# Batches up to this size are looked up / linked one by one; larger ones rebuild the sorted snapshots.
_SMALL = 64
# A parent whose post-snapshot child chain grows beyond this triggers a snapshot rebuild (bounds chain walks).
_MAX_CHAIN = 16


def _as_int64(name: str, values: Any) -> np.ndarray:
    x = np.asarray(values)
    if x.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {x.shape}")
    if x.dtype.kind not in "iu":
        raise TypeError(f"{name}: expected integer keys (int64), got dtype {x.dtype}")
    return x.astype(np.int64, copy=False)


class _Column:
    """A growable 1-D numpy column: capacity doubles, unused slots hold ``fill``."""

    __slots__ = ("data", "fill")

    def __init__(self, dtype: type[Any], fill: Any = 0) -> None:
        self.fill = fill
        self.data: np.ndarray = np.full(16, fill, dtype=dtype)

    def reserve(self, n: int) -> None:
        if n > len(self.data):
            new = np.full(max(n, 2 * len(self.data)), self.fill, dtype=self.data.dtype)
            new[: len(self.data)] = self.data
            self.data = new


class _KeyIndex:
    """int64 key → dense id in insertion order.

    Lookup goes through a sorted snapshot (``searchsorted``, O(log n), vectorised) plus a small dict of the keys
    inserted since the snapshot; the snapshot is rebuilt once the dict outgrows ``max(_SMALL, n/8)``, so
    insertion stays amortised O(log n) and per-step single inserts never re-sort.
    """

    def __init__(self) -> None:
        self._keys = _Column(np.int64)
        self.n = 0
        self._snap_keys = np.zeros(0, dtype=np.int64)
        self._snap_ids = np.zeros(0, dtype=np.int64)
        self._recent: dict[int, int] = {}

    @property
    def keys(self) -> np.ndarray:
        """Keys in id order (a view)."""
        return self._keys.data[: self.n]

    def _rebuild(self) -> None:
        keys = self.keys
        order = np.argsort(keys, kind="stable")
        self._snap_keys = keys[order]
        self._snap_ids = order.astype(np.int64)
        self._recent.clear()

    def get(self, key: int) -> int:
        hit = self._recent.get(key)
        if hit is not None:
            return hit
        pos = int(np.searchsorted(self._snap_keys, key))
        if pos < len(self._snap_keys) and int(self._snap_keys[pos]) == key:
            return int(self._snap_ids[pos])
        return -1

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """Ids of ``keys`` (int64 ``(m,)``), -1 where absent."""
        ids = np.full(len(keys), -1, dtype=np.int64)
        if len(self._snap_keys):
            pos = np.minimum(np.searchsorted(self._snap_keys, keys), len(self._snap_keys) - 1)
            hit = self._snap_keys[pos] == keys
            ids[hit] = self._snap_ids[pos[hit]]
        if self._recent:
            misses = np.flatnonzero(ids < 0)
            if len(misses) > _SMALL:  # too many to ask the dict one by one: fold it into the snapshot
                self._rebuild()
                return self.lookup(keys)
            for i in misses.tolist():
                ids[i] = self._recent.get(int(keys[i]), -1)
        return ids

    def add(self, keys: np.ndarray) -> np.ndarray:
        """Ids of ``keys``, inserting absent ones (in order of first appearance, so ids are deterministic)."""
        ids = self.lookup(keys)
        missing = ids < 0
        if not missing.any():
            return ids
        uniq, first, inverse = np.unique(keys[missing], return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")  # new keys by first appearance
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        new_ids = self.n + rank  # (n_new,) id of each uniq key
        self._keys.reserve(self.n + len(uniq))
        self._keys.data[self.n : self.n + len(uniq)] = uniq[order]
        self.n += len(uniq)
        ids[missing] = new_ids[inverse.reshape(-1)]
        if len(uniq) > _SMALL or len(self._recent) + len(uniq) > max(_SMALL, len(self._snap_keys) // 8):
            self._rebuild()
        else:
            self._recent.update(zip(uniq.tolist(), new_ids.tolist(), strict=True))
        return ids


class _Adjacency:
    """Parent → children lists for children appended with consecutive ids (pairs of a vertex, edges of a pair).

    A CSR snapshot (children sorted by parent) serves most children; those appended since are chained per parent
    (``head``/``next``), so a per-step append is O(1). The snapshot is rebuilt when the chains outgrow
    ``max(_SMALL, n/4)`` children in total or ``_MAX_CHAIN`` for one parent.
    """

    def __init__(self) -> None:
        self._parent = _Column(np.int64)
        self.n = 0
        self._snap_n = 0
        self._snap_children = np.zeros(0, dtype=np.int64)
        self._snap_start = np.zeros(1, dtype=np.int64)
        self._head = _Column(np.int64, fill=-1)
        self._next = _Column(np.int64, fill=-1)
        self._chain = _Column(np.int64, fill=0)
        self._max_chain = 0

    def append(self, parents: np.ndarray) -> None:
        m = len(parents)
        if m == 0:
            return
        self._parent.reserve(self.n + m)
        self._parent.data[self.n : self.n + m] = parents
        first = self.n
        self.n += m
        if m > _SMALL or self.n - self._snap_n > max(_SMALL, self._snap_n // 4):
            self._rebuild()
            return
        top = int(parents.max()) + 1
        self._head.reserve(top)
        self._chain.reserve(top)
        self._next.reserve(self.n)
        head, nxt, chain = self._head.data, self._next.data, self._chain.data
        for child, parent in enumerate(parents.tolist(), start=first):  # at most _SMALL links
            nxt[child] = head[parent]
            head[parent] = child
            chain[parent] += 1
            self._max_chain = max(self._max_chain, int(chain[parent]))
        if self._max_chain > _MAX_CHAIN:
            self._rebuild()

    def _rebuild(self) -> None:
        parents = self._parent.data[: self.n]
        self._snap_children = np.argsort(parents, kind="stable").astype(np.int64)
        counts = np.bincount(parents, minlength=int(parents.max()) + 1 if self.n else 0)
        self._snap_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._snap_n = self.n
        self._head.data[:] = -1
        self._chain.data[:] = 0
        self._max_chain = 0

    def grouped(self) -> tuple[np.ndarray, np.ndarray]:
        """All children sorted by parent (then id) and the CSR offsets ``(n_parents_seen + 1,)``."""
        if self._snap_n != self.n:
            self._rebuild()
        return self._snap_children, self._snap_start

    def children(self, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Children of each parent: ``(owner, child)`` with ``owner`` indexing ``parents``, sorted by (owner, id)."""
        b = len(parents)
        n_snap_parents = len(self._snap_start) - 1
        if n_snap_parents:
            in_snap = parents < n_snap_parents
            p = np.where(in_snap, parents, 0)
            starts = np.where(in_snap, self._snap_start[p], 0)
            lens = np.where(in_snap, self._snap_start[p + 1] - starts, 0)
        else:
            starts = lens = np.zeros(b, dtype=np.int64)
        total = int(lens.sum())
        owner = np.repeat(np.arange(b, dtype=np.int64), lens)
        # Flat positions into the CSR children: each owner's run starts at its CSR start.
        pos = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(lens) - lens, lens) + np.repeat(starts, lens)
        child = self._snap_children[pos]
        if self.n == self._snap_n:
            return owner, child
        extra_owner: list[np.ndarray] = []
        extra_child: list[np.ndarray] = []
        heads = self._head.data
        cur = np.where(parents < len(heads), heads[np.minimum(parents, len(heads) - 1)], -1)
        at = np.arange(b, dtype=np.int64)
        while True:  # at most _MAX_CHAIN rounds, each vectorised over the batch
            live = cur >= 0
            if not live.any():
                break
            cur, at = cur[live], at[live]
            extra_owner.append(at)
            extra_child.append(cur)
            cur = self._next.data[cur]
        if not extra_owner:
            return owner, child
        owner = np.concatenate([owner, *extra_owner])
        child = np.concatenate([child, *extra_child])
        order = np.lexsort((child, owner))  # canonical order, whatever the internal layout
        return owner[order], child[order]
