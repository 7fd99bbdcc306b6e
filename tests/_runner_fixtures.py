"""Tiny importable run functions for the runner and report tests (workers import them by module name)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

__all__ = ["SLEEP_ENV", "FixtureConfig", "artifact_run", "bad_artifact_run", "failing_run", "nan_run", "noisy_run"]

SLEEP_ENV = "SHIFTRL_FIXTURE_SLEEP"
"""Seconds to sleep per iteration (read from the environment, so it is not part of the config or run id):
lets a SIGKILL land mid-sweep without changing any result."""


@dataclass(frozen=True)
class FixtureConfig:
    method: str = "ours"
    """Method name written into the record (the report groups by it)."""
    iterations: int = 3
    """Number of iterations in the record."""
    budget: int = 100
    """Target interactions per iteration."""
    offset: float = 0.0
    """Added to every return, so methods differ."""


def noisy_run(config: FixtureConfig, seed: int, progress: Any = None) -> dict[str, Any]:
    """A deterministic function of (config, seed) drawing from numpy and torch generators."""
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    weights = torch.randn(16, 16, generator=gen, dtype=torch.float64)
    iterations = []
    cumulative = 0
    sleep = float(os.environ.get(SLEEP_ENV, "0"))
    for it in range(config.iterations):
        time.sleep(sleep)
        x = torch.randn(16, generator=gen, dtype=torch.float64)
        eval_return = float(rng.normal(config.offset, 1.0)) + float((weights @ x).sum()) * 1e-3
        collisions = int(rng.integers(0, 5))
        cumulative += collisions
        iterations.append(
            {
                "iteration": it,
                "target_interactions": (it + 1) * config.budget,
                "eval_return": eval_return,
                "collisions": collisions,
                "collisions_cumulative": cumulative,
            }
        )
        if progress is not None:
            progress(it + 1, config.iterations)
    return {
        "method": config.method,
        "seed": seed,
        "final_score": iterations[-1]["eval_return"],
        "collisions": cumulative,
        "target_interactions": config.iterations * config.budget,
        "iterations": iterations,
    }


def failing_run(config: FixtureConfig, seed: int) -> dict[str, Any]:
    """Like :func:`noisy_run` but raises for odd seeds."""
    if seed % 2 == 1:
        raise ValueError(f"seed {seed} is odd")
    return noisy_run(config, seed)


def nan_run(config: FixtureConfig, seed: int) -> dict[str, Any]:
    """Returns a record with a NaN score (not JSON-able: the runner must refuse it)."""
    record = noisy_run(config, seed)
    record["final_score"] = float("nan")
    return record


def artifact_run(
    config: FixtureConfig, seed: int, progress: Any = None, artifacts: dict[str, bytes] | None = None
) -> dict[str, Any]:
    """:func:`noisy_run` that also hands back a file (``weights.bin``: bytes that depend on the seed)."""
    record = noisy_run(config, seed, progress)
    if artifacts is not None:
        artifacts["weights.bin"] = np.random.default_rng(seed).bytes(64)
    return record


def bad_artifact_run(config: FixtureConfig, seed: int, artifacts: dict[str, Any] | None = None) -> dict[str, Any]:
    """Hands back an artifact under a name that would escape the runs directory."""
    if artifacts is not None:
        artifacts["../escape"] = b"x"
    return noisy_run(config, seed)
