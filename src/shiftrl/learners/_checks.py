"""Field validation shared by the learner configs (precise one-line ``ValueError``s)."""

from __future__ import annotations

from typing import Any

__all__ = ["check_common", "check_hidden", "check_options", "check_range"]


def check_hidden(hidden_sizes: tuple[int, ...]) -> None:
    """A non-empty tuple of positive layer widths."""
    if not isinstance(hidden_sizes, tuple) or not hidden_sizes:
        raise ValueError(f"hidden_sizes: expected a non-empty tuple of layer widths, got {hidden_sizes!r}")
    for i, h in enumerate(hidden_sizes):
        if isinstance(h, bool) or not isinstance(h, int) or h <= 0:
            raise ValueError(f"hidden_sizes[{i}]: expected a positive int, got {h!r}")


def check_range(name: str, value: float, low: float, high: float, low_open: bool, high_open: bool) -> None:
    """``value`` must be a real number in the interval (open/closed ends as given); else one ``ValueError``."""
    lb, hb = ("(" if low_open else "["), (")" if high_open else "]")
    if isinstance(value, bool) or not isinstance(value, int | float) or value != value:  # value != value: NaN
        raise ValueError(f"{name}: expected a number in {lb}{low}, {high}{hb}, got {value!r}")
    ok_low = value > low if low_open else value >= low
    ok_high = value < high if high_open else value <= high
    if not (ok_low and ok_high):
        raise ValueError(f"{name}: expected a number in {lb}{low}, {high}{hb}, got {value!r}")


def check_common(cfg: Any) -> None:
    """Checks shared by the actor-critic configs (fields with the same names and meanings)."""
    check_hidden(cfg.hidden_sizes)
    check_range("gamma", cfg.gamma, 0.0, 1.0, False, True)
    check_range("tau", cfg.tau, 0.0, 1.0, True, False)
    for name in ("actor_lr", "critic_lr"):
        check_range(name, getattr(cfg, name), 0.0, float("inf"), True, True)
    if isinstance(cfg.batch_size, bool) or not isinstance(cfg.batch_size, int) or cfg.batch_size <= 0:
        raise ValueError(f"batch_size: expected a positive int, got {cfg.batch_size!r}")
    if isinstance(cfg.n_critics, bool) or not isinstance(cfg.n_critics, int) or cfg.n_critics < 1:
        raise ValueError(f"n_critics: expected an int >= 1, got {cfg.n_critics!r}")
    if not (cfg.log_std_min < cfg.log_std_max):
        raise ValueError(f"log_std_min: must be below log_std_max ({cfg.log_std_max}), got {cfg.log_std_min}")


def _check_choice(name: str, value: Any, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ValueError(f"{name}: expected one of {', '.join(repr(v) for v in valid)}, got {value!r}")


def check_options(cfg: Any) -> None:
    """Checks of the offline learners' optional improvements (AWAC and IQL: same names, same meanings)."""
    if not isinstance(cfg.critic_layer_norm, bool):
        raise ValueError(f"critic_layer_norm: expected true or false, got {cfg.critic_layer_norm!r}")
    check_range("layer_norm_eps", cfg.layer_norm_eps, 0.0, float("inf"), True, True)
    if cfg.actor_polyak is not None:
        check_range("actor_polyak", cfg.actor_polyak, 0.0, 1.0, True, False)
    _check_choice("observation_normalisation", cfg.observation_normalisation, ("none", "dataset"))
    _check_choice("advantage_normalisation", cfg.advantage_normalisation, ("none", "std"))
    _check_choice("actor_lr_schedule", cfg.actor_lr_schedule, ("constant", "cosine"))
    steps = cfg.actor_lr_schedule_steps
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise ValueError(f"actor_lr_schedule_steps: expected a positive int (the cosine's horizon), got {steps!r}")
