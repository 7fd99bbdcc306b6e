"""The numbers a reference line and a dataset's episode statistics are reported with, against hand-computed values."""

from __future__ import annotations

import numpy as np

from shiftrl.data.dataset import TransitionDataset
from shiftrl.evaluation import EvalResult, summarise_episodes, summarise_evaluation


def _dataset() -> TransitionDataset:
    # Three episodes: [1, 2] truncated, [3] terminated, [4, 5, 6] cut by the dataset's end (incomplete).
    n = 6
    return TransitionDataset(
        observations=np.zeros((n, 1), np.float32),
        actions=np.zeros(n, np.int64),
        rewards=np.array([1, 2, 3, 4, 5, 6], np.float32),
        next_observations=np.zeros((n, 1), np.float32),
        terminations=np.array([0, 0, 1, 0, 0, 0], bool),
        truncations=np.array([0, 1, 0, 0, 0, 0], bool),
    )


def test_summarise_episodes_counts_complete_episodes_only() -> None:
    data = _dataset()
    # Complete: returns 3 and 3, lengths 2 and 1; the second is flagged (its termination).
    assert summarise_episodes(data, data.terminations, "fall_rate") == {
        "episodes": 2,
        "mean_return": 3.0,
        "mean_length": 1.5,
        "fall_rate": 0.5,
    }
    # A flag anywhere in an episode flags it; flags in the incomplete episode do not count.
    flags = np.array([1, 0, 0, 0, 1, 0], bool)
    assert summarise_episodes(data, flags)["crash_rate"] == 0.5


def test_summarise_episodes_without_a_complete_episode_is_zeros() -> None:
    data = _dataset().subset(slice(3, 6))
    assert summarise_episodes(data, data.terminations) == {
        "episodes": 0,
        "mean_return": 0.0,
        "mean_length": 0.0,
        "crash_rate": 0.0,
    }


def test_summarise_evaluation_rounds_to_ten_digits() -> None:
    res = EvalResult(returns=np.array([1.0, 2.0, 4.0]), lengths=np.array([10, 20, 30]), collisions=np.array([0, 2, 0]))
    # std of [1, 2, 4] = sqrt(14/9) = 1.247219128924647 -> 1.247219129 at 10 significant digits; mean 7/3.
    assert summarise_evaluation(res, "fall_rate") == {
        "episodes": 3,
        "mean_return": 2.333333333,
        "return_std": 1.247219129,
        "mean_length": 20.0,
        "fall_rate": 0.3333333333,
    }
