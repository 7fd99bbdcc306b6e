"""Importable helpers of tests/test_interrupt.py (child processes import them by module name)."""

from __future__ import annotations

import os
import time
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from shiftrl._lifeline import exit_with_owner

__all__ = ["SlowPolicy", "tethered_sleeper"]


class SlowPolicy:
    """Always action 0, after a pause: keeps EnvPool workers busy in a collect for as long as a test needs.

    Each worker copy touches ``<marker>.<pid>`` at its first call, so a test knows the workers are mid-collect.
    """

    def __init__(self, seconds: float, marker: str) -> None:
        self.seconds = seconds
        self.marker = marker
        self._marked = False

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        if not self._marked:
            Path(f"{self.marker}.{os.getpid()}").touch()
            self._marked = True
        time.sleep(self.seconds)
        return np.zeros(len(observations), dtype=np.int64)


def tethered_sleeper(reader: Connection, ready: Path) -> None:
    """Ties itself to its owner's lifeline, says so through ``ready``, then sleeps far longer than any test."""
    exit_with_owner(reader)
    ready.touch()
    time.sleep(120)
