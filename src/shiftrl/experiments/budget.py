"""Budget sweeps: an experiment run once per initial target budget, and the figure of return against budget.

The method's promise is the same return from fewer target interactions, collected more safely. A budget sweep
runs an experiment once per initial target budget — ``n_initial_target`` uniformly random target transitions,
then the preset's extra interactions — for every method and seed, in one sweep directory (one run record per
budget × method × seed; the budget is in each run's config and record). Used by ``shiftrl highway --budgets``
(:mod:`shiftrl.experiments.highway_budget`) and ``shiftrl mujoco --budgets``
(:mod:`shiftrl.experiments.mujoco_budget`).

A method that uses no target data (``source``) does not depend on the budget: it runs once (at the smallest
budget) and the report draws it as a horizontal reference line.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from shiftrl._io import atomic_write_bytes, atomic_write_csv, atomic_write_text
from shiftrl.experiments.runner import RunSpec
from shiftrl.transfer import METHODS

__all__ = ["BudgetReport", "budget_report", "budget_specs", "check_budgets", "run_budget_sweep"]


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


def budget_specs(config: Any, budgets: Sequence[int], methods: Sequence[str], seeds: Sequence[int]) -> list[RunSpec]:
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


def run_budget_sweep(experiment: Any, budgets: Sequence[int], **options: Any) -> list[dict[str, Any]]:
    """Every budget × method × seed of ``experiment`` (an :class:`~shiftrl.experiments.sweeps.Experiment`) into
    ``options["out"]``, then its report; ``options`` are those of ``run_experiment`` (preset, methods, seeds, …)."""
    from shiftrl.experiments.sweeps import run_experiment

    sizes = check_budgets(budgets)
    return run_experiment(
        experiment,
        expand=lambda config, methods, seeds: budget_specs(config, sizes, methods, seeds),
        sweep_extra={"budgets": sizes},
        **options,
    )


@dataclass(frozen=True)
class BudgetReport:
    """What a budget report shows: its titles, metrics (column, label) and reference rows/lines."""

    title: str
    """Heading of ``table.md``."""
    figure_title: str
    """Title of ``budget.png``."""
    metrics: tuple[tuple[str, str], ...]
    """(record key, column label) of every table column; the first is the left panel's y."""
    collisions: tuple[str, str] = ("collisions", "collisions (extra)")
    """(record key, y label) of the right panel."""
    references: Callable[[list[dict[str, Any]]], Mapping[str, Mapping[str, float]]] | None = None
    """Reference rows (label → {metric: value}); drawn as horizontal lines in the left panel."""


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


def budget_report(out: Path, spec: BudgetReport) -> dict[str, Path]:
    """``table.md`` (one row per method and budget) and ``budget.png`` (+ CSV): the first metric and the
    collisions against the total target interactions, one line per method with 95% bootstrap CI bands."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullLocator

    from shiftrl.report import format_numbers, load_records, png_bytes

    out = Path(out)
    records = load_records(out)
    if not records:
        raise ValueError(f"no finished runs in {out / 'runs'}")
    metrics = tuple(m for m, _ in spec.metrics)
    first, (right, right_label) = metrics[0], spec.collisions
    points = {m: _points(records, m) for m in dict.fromkeys((*metrics, right))}

    lines = [
        f"# {spec.title}",
        "",
        f"{len(records)} runs; mean [95% bootstrap CI] over seeds. Budget = initial random target transitions; "
        "total = budget + extra interactions collected by the method (source uses no target data).",
        "",
        "| method | budget | total target interactions | n | " + " | ".join(label for _, label in spec.metrics) + " |",
        "|---|---:|---:|---:|" + "---:|" * len(metrics),
    ]
    for i, p in enumerate(points[first]):
        cells = [p["method"], str(p["budget"]) if p["uses_target"] else "—", str(p["total"]), str(p["n"])]
        for m in metrics:
            q = points[m][i]
            m_txt, lo_txt, hi_txt = format_numbers(q["mean"], q["low"], q["high"])
            cells.append(m_txt if lo_txt == "—" else f"{m_txt} [{lo_txt}, {hi_txt}]")
        lines.append("| " + " | ".join(cells) + " |")
    refs = spec.references(records) if spec.references is not None else {}
    for label, ref in refs.items():
        values = [format_numbers(ref[m])[0] if m in ref else "—" for m in metrics]
        lines.append(f"| {label} | — | — | | " + " | ".join(values) + " |")
    written = {"table": atomic_write_text(out / "table.md", "\n".join(lines) + "\n")}

    fig = Figure(figsize=(9.6, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    table: list[list[object]] = [
        ["method", "series", "budget", "total_target_interactions", "n", "mean", "ci_low", "ci_high"]
    ]
    methods = list(dict.fromkeys(p["method"] for p in points[first]))
    for ax, metric, label in zip(axes, (first, right), (spec.metrics[0][1], right_label), strict=True):
        for j, method in enumerate(methods):
            pts = [p for p in points[metric] if p["method"] == method]
            table += [[method, metric, p["budget"], p["total"], p["n"], p["mean"], p["low"], p["high"]] for p in pts]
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
        if metric == first:
            for k, (name, ref) in enumerate((n, r) for n, r in refs.items() if first in r):
                ax.axhline(ref[first], color="0.4", linestyle=(":", "-.")[k % 2], linewidth=1, label=name)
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
    fig.suptitle(spec.figure_title)
    written["budget"] = atomic_write_bytes(out / "budget.png", png_bytes(fig))
    written["budget_csv"] = atomic_write_csv(out / "budget.csv", table)
    return written
