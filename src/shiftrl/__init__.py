"""shiftrl: offline RL transfer under a large dynamics shift."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

__all__ = ["__version__", "load_policy"]

if TYPE_CHECKING:
    from shiftrl.policies import load_policy


def __getattr__(name: str) -> Any:
    # Lazy: ``import shiftrl`` must stay cheap (pool workers set thread limits before torch loads).
    if name == "load_policy":
        from shiftrl.policies import load_policy

        return load_policy
    raise AttributeError(f"module 'shiftrl' has no attribute {name!r}")
