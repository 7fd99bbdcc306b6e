"""Importable helpers of tests/test_interrupt.py (child processes import them by module name)."""

from __future__ import annotations

import time
from multiprocessing.connection import Connection
from pathlib import Path

from shiftrl._lifeline import exit_with_owner

__all__ = ["tethered_sleeper"]


def tethered_sleeper(reader: Connection, ready: Path) -> None:
    """Ties itself to its owner's lifeline, says so through ``ready``, then sleeps far longer than any test."""
    exit_with_owner(reader)
    ready.touch()
    time.sleep(120)
