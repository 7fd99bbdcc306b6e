"""The MuJoCo experiment over a range of target budgets (``shiftrl mujoco --budgets``).

One run per initial target budget × method × seed (:mod:`shiftrl.experiments.budget`): ``n_initial_target``
random target transitions plus the preset's K collection iterations. The report plots the final D4RL-normalised
return against the total target interactions, with the falls while collecting beside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shiftrl.experiments.budget import BudgetReport, budget_report, run_budget_sweep
from shiftrl.experiments.mujoco import PRESETS, check, reference_scores, run_mujoco
from shiftrl.experiments.sweeps import Experiment

__all__ = ["EXPERIMENT", "report", "sweep"]


def sweep(*, budgets: Sequence[int], **options: Any) -> list[dict[str, Any]]:
    """Every budget × method × seed into ``out``, then :func:`report` (options as ``run_experiment``'s)."""
    return run_budget_sweep(EXPERIMENT, budgets, **options)


def report(out: Path) -> dict[str, Path]:
    """``table.md`` (normalised and raw return, falls per method and budget) and ``budget.png`` (+ CSV)."""
    return budget_report(
        out,
        BudgetReport(
            title="MuJoCo: final return against the target budget",
            figure_title="MuJoCo target: final normalised return and falls against the target budget",
            metrics=(
                ("final_normalised", "final return (normalised)"),
                ("final_score", "final return"),
                ("falls", "falls"),
            ),
            collisions=("falls", "falls while collecting"),
            references=reference_scores,
        ),
    )


EXPERIMENT = Experiment(name="mujoco-budget", presets=PRESETS, run_fn=run_mujoco, report=report, check=check)
