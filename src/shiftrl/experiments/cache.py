"""The on-disk cache of expensive, deterministic inputs (source datasets made by SAC), keyed by content id.

An entry is ``<directory>/<config_id(cfg)>.npz`` with the config beside it as ``.json`` (plus whatever metadata
the builder returns, e.g. reference returns). Used by the highway and MuJoCo experiments, whose source data take
minutes to hours to make and are the same for every method of a seed.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from shiftrl._io import atomic_write_text
from shiftrl.config import config_id, to_dict
from shiftrl.data import TransitionDataset

__all__ = ["CACHE_ENV", "cache_root", "cached_dataset", "cached_meta", "file_lock", "one_torch_thread"]

CACHE_ENV = "SHIFTRL_CACHE"
"""Environment variable naming the cache root (default ``~/.cache/shiftrl``)."""


def cache_root() -> Path:
    """``$SHIFTRL_CACHE`` (default ``~/.cache/shiftrl``); each experiment caches in a folder of its own below it."""
    root = os.environ.get(CACHE_ENV) or str(Path.home() / ".cache" / "shiftrl")
    return Path(root).expanduser()


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Torch on one thread inside, the caller's thread count restored after.

    For builders of cached data: the thread count changes float reduction order, and a cache entry must be the
    same whether a sweep worker (one thread) or a script on an idle machine builds it.
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``path``: concurrent builders of one entry build it once.

    Runs of one seed may execute at the same time in different workers: the first builds, the others wait and
    then read its file (the kernel releases the lock even if the holder dies).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def cached_dataset(
    cfg: Any,
    directory: Path,
    build: Callable[[], tuple[TransitionDataset, Mapping[str, Any]]],
    check: Callable[[TransitionDataset, Path], None],
) -> TransitionDataset:
    """The dataset of ``cfg``: read from ``directory``, or built (``build() -> (data, metadata)``) and cached.

    ``check(data, path)`` raises ``ValueError`` when a stored file does not match ``cfg``; such a file (or one
    that cannot be read) is reported on stderr and rebuilt. Both files are written atomically.
    """
    key = config_id(cfg)
    path = directory / f"{key}.npz"
    with file_lock(directory / f".{key}.lock"):
        if path.exists():
            try:
                data = TransitionDataset.load(path)
                check(data, path)
                return data
            except ValueError as exc:
                print(f"shiftrl: source-data cache {exc}; rebuilding", file=sys.stderr, flush=True)
        data, extra = build()
        data.save(path)
        meta = {**to_dict(cfg), **dict(extra)}
        atomic_write_text(directory / f"{key}.json", json.dumps(meta, indent=2, sort_keys=True) + "\n")
        return data


def cached_meta(cfg: Any, directory: Path, key: str, ensure: Callable[[], object]) -> Any:
    """``key`` of the metadata stored beside the dataset of ``cfg`` (``ensure()`` builds the entry if missing)."""
    meta = directory / f"{config_id(cfg)}.json"
    if not meta.exists():
        ensure()
    try:
        return json.loads(meta.read_text(encoding="utf-8"))[key]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{meta}: no readable {key!r} ({exc}); delete the entry to rebuild it") from exc
