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

import csv
import io
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from shiftrl._io import atomic_write_bytes, atomic_write_text
from shiftrl.experiments.highway import PRESETS, HighwayConfig, check, run_highway
from shiftrl.experiments.runner import RunSpec
from shiftrl.experiments.sweeps import Experiment, run_experiment
from shiftrl.transfer import METHODS

__all__ = ["EXPERIMENT", "budget_specs", "check_budgets", "report", "sweep"]


def check_budgets(budgets: Sequence[int]) -> list[int]:
    """Distinct positive budgets in increasing order; one clear error otherwise."""
    if not budgets:
        raise ValueError("--budgets: expected at least one initial target budget")
    for b in budgets:
        if isinstance(b, bool) or not isinstance(b, int) or b <= 0:
            raise ValueError(f"--budgets: expected positive integers (initial target transitions), got {b!r}")
    if len(set(budgets)) != len(budgets):
        raise ValueError(f"--budgets: duplicate entries in {list(budgets)}")
    return sorted(budgets)


def budget_specs(
    config: HighwayConfig, budgets: Sequence[int], methods: Sequence[str], seeds: Sequence[int]
) -> list[RunSpec]:
    """Every (budget, method, seed) run; methods that use no target data run at the smallest budget only."""
    budgets = check_budgets(budgets)
    specs: list[RunSpec] = []
    for budget in budgets:
        for method in methods:
            if not METHODS[method].use_target and budget != budgets[0]:
                continue  # the budget does not reach a method that ignores the target data
            cfg = replace(config.with_method(method), n_initial_target=budget)
            specs.extend(RunSpec(config=cfg, seed=s) for s in seeds)
    return specs


def sweep(*, budgets: Sequence[int], **options: Any) -> list[dict[str, Any]]:
    """``shiftrl highway --budgets …``: every budget × method × seed into ``out``, then :func:`report`.

    ``options`` are those of :func:`~shiftrl.experiments.sweeps.run_experiment` (preset, methods, seeds, out, …).
    """
    sizes = check_budgets(budgets)
    return run_experiment(
        EXPERIMENT,
        expand=lambda config, methods, seeds: budget_specs(config, sizes, methods, seeds),
        sweep_extra={"budgets": sizes},
        **options,
    )


# -------------------------------------------------------------------------------------------------- report
def _budget(rec: dict[str, Any]) -> int:
    if "n_initial_target" not in rec:
        raise ValueError(f"record {rec.get('run_id', '?')}: no 'n_initial_target' (not a budget-sweep run)")
    return int(rec["n_initial_target"])


def _points(records: list[dict[str, Any]], metric: str) -> list[dict[str, Any]]:
    """Per (method, budget): the total target interactions and the mean [95% CI] of ``metric`` over seeds."""
    from shiftrl.report import mean_ci, methods_in_order

    rows = []
    for method in methods_in_order(records):
        recs = [r for r in records if r["method"] == method]
        for budget in sorted({_budget(r) for r in recs}):
            group = [r for r in recs if _budget(r) == budget]
            mean, low, high = mean_ci([float(r[metric]) for r in group])
            uses_target = METHODS[method].use_target if method in METHODS else True
            total = budget + int(np.mean([r["target_interactions"] for r in group])) if uses_target else 0
            rows.append(
                {"method": method, "budget": budget, "total": total, "n": len(group), "mean": mean, "low": low,
                 "high": high, "uses_target": uses_target}
            )  # fmt: skip
    return rows


def report(out: Path) -> dict[str, Path]:
    """``table.md`` (final return, crash rate, collisions per method and budget) and ``budget.png`` (+ CSV)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullLocator

    from shiftrl.experiments.highway import reference_scores
    from shiftrl.report import format_numbers, load_records, png_bytes

    out = Path(out)
    records = load_records(out)
    if not records:
        raise ValueError(f"no finished runs in {out / 'runs'}")
    metrics = ("final_score", "final_crash_rate", "collisions")
    points = {m: _points(records, m) for m in metrics}

    lines = [
        "# Highway: final return against the target budget",
        "",
        f"{len(records)} runs; mean [95% bootstrap CI] over seeds. Budget = initial random target transitions; "
        "total = budget + extra interactions collected by the method (source uses no target data).",
        "",
        "| method | budget | total target interactions | n | final return | final crash rate | collisions |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for i, p in enumerate(points["final_score"]):
        cells = [p["method"], str(p["budget"]) if p["uses_target"] else "—", str(p["total"]), str(p["n"])]
        for m in metrics:
            q = points[m][i]
            m_txt, lo_txt, hi_txt = format_numbers(q["mean"], q["low"], q["high"])
            cells.append(m_txt if lo_txt == "—" else f"{m_txt} [{lo_txt}, {hi_txt}]")
        lines.append("| " + " | ".join(cells) + " |")
    refs = reference_scores(records)
    for label, ref in refs.items():
        lines.append(
            f"| {label} | — | — | | {format_numbers(ref['final_score'])[0]} | {format_numbers(ref['final_crash_rate'])[0]} | — |"
        )
    written = {"table": atomic_write_text(out / "table.md", "\n".join(lines) + "\n")}

    fig = Figure(figsize=(9.6, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["method", "series", "budget", "total_target_interactions", "n", "mean", "ci_low", "ci_high"])
    methods = list(dict.fromkeys(p["method"] for p in points["final_score"]))
    for ax, metric, label in zip(
        axes, ("final_score", "collisions"), ("final return", "collisions (extra)"), strict=True
    ):
        for j, method in enumerate(methods):
            pts = [p for p in points[metric] if p["method"] == method]
            for p in pts:
                writer.writerow([method, metric, p["budget"], p["total"], p["n"], p["mean"], p["low"], p["high"]])
            color = f"C{j % 10}"
            if not pts[0]["uses_target"]:
                ax.axhline(pts[0]["mean"], color=color, linestyle="--", linewidth=1, label=f"{method} (no target data)")
                continue
            xs = np.array([p["total"] for p in pts], dtype=float)
            mean = np.array([p["mean"] for p in pts])
            low, high = np.array([p["low"] for p in pts]), np.array([p["high"] for p in pts])
            ax.plot(xs, mean, color=color, marker="o", markersize=3, label=method)
            band = np.isfinite(low) & np.isfinite(high)
            if band.any():
                ax.fill_between(xs, low, high, where=band, color=color, alpha=0.2, linewidth=0)
        if metric == "final_score":
            for k, (name, ref) in enumerate(refs.items()):
                ax.axhline(ref["final_score"], color="0.4", linestyle=(":", "-.")[k % 2], linewidth=1, label=name)
        ax.set_xscale("log")
        # Ticks at the measured totals: within one decade the log axis would label every minor tick in
        # scientific notation, which overprints (two budgets 200 and 1000 gave unreadable 2.7×10³ … 3.5×10³).
        totals = sorted({p["total"] for p in points[metric] if p["uses_target"]})
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticks(totals, [f"{t:,}" for t in totals])
        ax.set_xlabel("total target interactions (initial + extra)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="x-small")
    fig.suptitle("Highway city way: final return and collisions against the target budget")
    written["budget"] = atomic_write_bytes(out / "budget.png", png_bytes(fig))
    written["budget_csv"] = atomic_write_text(out / "budget.csv", buffer.getvalue())
    return written


EXPERIMENT = Experiment(name="highway-budget", presets=PRESETS, run_fn=run_highway, report=report, check=check)
