"""The numbers a reference line and a dataset's episode statistics are reported with, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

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


def test_last_iterations_std_is_the_population_std_of_the_last_three() -> None:
    from shiftrl.evaluation import last_iterations_std

    # [0, 2, 4]: mean 2, squared deviations 4, 0, 4 -> variance 8/3 (ddof 0); the 9 before them is left out.
    assert last_iterations_std([9.0, 0.0, 2.0, 4.0]) == pytest.approx(np.sqrt(8.0 / 3.0), abs=1e-15)
    assert last_iterations_std([2.0, 4.0]) == 1.0  # fewer than 3: all of them, mean 3
    assert last_iterations_std([7.0]) == 0.0
    assert last_iterations_std([1.0, 5.0, 5.0, 5.0]) == 0.0
    assert last_iterations_std([0.0, 3.0, 1.0], n=2) == 1.0
    for bad in ([], [1.0, float("nan")]):
        with pytest.raises(ValueError, match="last_iterations_std"):
            last_iterations_std(bad)
    with pytest.raises(ValueError, match=r"^n: expected a positive integer, got 0$"):
        last_iterations_std([1.0], n=0)
