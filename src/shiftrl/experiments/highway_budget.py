"""Where source data should help: the highway experiment over a range of initial target budgets.

The method's promise is the same return from fewer target interactions, collected more safely. This sweep runs
the highway experiment (:mod:`shiftrl.experiments.highway`) once per initial target budget — ``n_initial_target``
uniformly random city-way transitions, then the preset's extra interactions — for every method and seed, in one
sweep directory (one run record per budget × method × seed; the budget is in each run's config and record).

``source`` uses no target data, so its result does not depend on the budget: it runs once (at the smallest
budget) and the report draws it as a horizontal reference line.

Report: ``budget.png`` (+ ``.csv``) — final return against the total target interactions (initial + extra), one
line per method with 95% bootstrap CI bands, and the collisions while collecting beside it — and ``table.md``
(one row per method and budget).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shiftrl.experiments.budget import BudgetReport, budget_report, budget_specs, check_budgets, run_budget_sweep
from shiftrl.experiments.highway import PRESETS, check, run_highway
from shiftrl.experiments.sweeps import Experiment

__all__ = ["EXPERIMENT", "budget_specs", "check_budgets", "report", "sweep"]


def sweep(*, budgets: Sequence[int], **options: Any) -> list[dict[str, Any]]:
    """``shiftrl highway --budgets …``: every budget × method × seed into ``out``, then :func:`report`.

    ``options`` are those of :func:`~shiftrl.experiments.sweeps.run_experiment` (preset, methods, seeds, out, …).
    """
    return run_budget_sweep(EXPERIMENT, budgets, **options)


# -------------------------------------------------------------------------------------------------- report
def report(out: Path) -> dict[str, Path]:
    """``table.md`` (final return, crash rate, collisions per method and budget) and ``budget.png`` (+ CSV)."""
    from shiftrl.experiments.highway import reference_scores

    return budget_report(
        out,
        BudgetReport(
            title="Highway: final return against the target budget",
            figure_title="Highway city way: final return and collisions against the target budget",
            metrics=(
                ("final_score", "final return"),
                ("final_crash_rate", "final crash rate"),
                ("collisions", "collisions"),
            ),
            references=reference_scores,
        ),
    )


EXPERIMENT = Experiment(name="highway-budget", presets=PRESETS, run_fn=run_highway, report=report, check=check)
