"""The env kwargs' shared check: a finite number > 0, or one ``ValueError`` naming the kwarg."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["positive_number"]


def positive_number(name: str, value: Any, what: str = "number") -> float:
    """``value`` as a float if it is a finite number > 0 (not a bool), else ``ValueError("{name}: expected a finite
    {what} > 0, got …")``: the one line the CLI prints."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name}: expected a finite {what} > 0, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}: expected a finite {what} > 0, got {value!r}")
    return v
