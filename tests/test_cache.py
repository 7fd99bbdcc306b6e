"""The cache of built source data: one entry per content id, built once, and built on one torch thread."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shiftrl.data import TransitionDataset
from shiftrl.experiments.cache import cached_dataset, one_torch_thread

torch = pytest.importorskip("torch")


def test_one_torch_thread_sets_one_and_restores_the_callers_count() -> None:
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with one_torch_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        with pytest.raises(RuntimeError), one_torch_thread():
            raise RuntimeError("a builder that fails")
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def _data(n: int) -> TransitionDataset:
    return TransitionDataset(
        observations=np.arange(n, dtype=np.float32)[:, None],
        actions=np.zeros(n, np.int64),
        rewards=np.ones(n, np.float32),
        next_observations=np.arange(1, n + 1, dtype=np.float32)[:, None],
        terminations=np.zeros(n, bool),
        truncations=np.eye(1, n, n - 1, dtype=bool)[0],
    )


def test_cached_dataset_is_built_once_and_a_bad_file_is_rebuilt(tmp_path: Path) -> None:
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Cfg:
        n: int = 4

    builds: list[int] = []

    def build() -> tuple[TransitionDataset, dict[str, object]]:
        builds.append(1)
        return _data(Cfg.n), {"note": "built"}

    def check(data: TransitionDataset, path: Path) -> None:
        if len(data) != Cfg.n:
            raise ValueError(f"{path}: holds {len(data)} transitions")

    first = cached_dataset(Cfg(), tmp_path, build, check)
    second = cached_dataset(Cfg(), tmp_path, build, check)
    assert builds == [1]
    assert second == first
    (npz,) = tmp_path.glob("*.npz")
    _data(2).save(npz)  # a file that does not match its config
    assert cached_dataset(Cfg(), tmp_path, build, check) == first
    assert builds == [1, 1]
