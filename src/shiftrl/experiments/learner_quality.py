"""The learning-quality bench's records and report (``bench/learner_quality.py``; issue 35).

The bench trains offline learners (shiftrl's AWAC and IQL, and d3rlpy's, at matched sizes) on one task's cached
source dataset and evaluates the deterministic policy in the source env at a few update counts (checkpoints).
This module holds what needs neither d3rlpy nor torch: the score of a checkpoint (:func:`percent_of_dataset`),
the run id, and the report of an output directory (``shiftrl report OUT`` dispatches here when
``OUT/config.json`` names the experiment ``learner_quality``). The directory::

    OUT/config.json          {"sweep": {"experiment": "learner_quality", "invocations": [...]},
                              "runs": [{run_id, seed, config}]}   (the union of every invocation's runs)
    OUT/runs/<run_id>.json   one finished (task, learner, variant, seed): the runner's run-file format
    OUT/timings.json         wall seconds per run and checkpoint (kept out of the records)
    OUT/table.md             % of the dataset's mean return per checkpoint, mean [95% CI] over seeds
    OUT/curves.png, .csv     the same as learning curves, one panel per task

A record (``payload["record"]``) holds ``task, learner, library, algorithm, variant, seed, learner_config``,
``dataset`` (its episode statistics: ``mean_return`` is the mean over the dataset's *complete* episodes,
:func:`shiftrl.evaluation.summarise_episodes`) and ``checkpoints``: per checkpoint ``updates, eval_return,
eval_return_std, percent_of_dataset, normalised`` (D4RL's scale).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shiftrl._io import atomic_write_bytes, atomic_write_csv, atomic_write_text

__all__ = [
    "EXPERIMENT_NAME",
    "LEARNER_NAMES",
    "curve_rows",
    "percent_of_dataset",
    "plot_quality_curves",
    "quality_table",
    "report",
    "run_id",
]

EXPERIMENT_NAME = "learner_quality"
"""``sweep.experiment`` of the bench's ``OUT/config.json``: how ``shiftrl report`` recognises the directory."""

LEARNER_NAMES: tuple[str, ...] = ("shiftrl-awac", "shiftrl-iql", "d3rlpy-awac", "d3rlpy-iql")
"""The bench's learners, ``<library>-<algorithm>``, in the order of tables and legends."""

GOAL_PERCENT = 100.0
"""The issue's goal line: shiftrl's learner at ≥ 100% of the dataset's mean return (drawn in the figure)."""


def percent_of_dataset(mean_return: float, dataset_return: float) -> float:
    """A policy's mean return as a percentage of the dataset's mean episode return: 100·J/J_data.

    Only defined for a positive ``dataset_return`` (the MuJoCo medium datasets' are): with J_data ≤ 0 the ratio
    changes sign or explodes and says nothing, so it raises ``ValueError``; a non-finite input raises too.
    """
    if not (math.isfinite(mean_return) and math.isfinite(dataset_return)):
        raise ValueError(f"percent_of_dataset: expected finite returns, got {mean_return!r} and {dataset_return!r}")
    if dataset_return <= 0.0:
        raise ValueError(f"dataset_return: expected a positive mean episode return, got {dataset_return!r}")
    return 100.0 * mean_return / dataset_return


def run_id(task: str, learner: str, variant: str, seed: int) -> str:
    """``<task>_<learner>_<variant>_s<seed>``, e.g. ``HalfCheetah-v5_shiftrl-awac_default_s0``."""
    return f"{task}_{learner}_{variant}_s{seed}"


# ------------------------------------------------------------------------------------------------- report
def _group_key(rec: Mapping[str, Any]) -> tuple[str, str, str]:
    return str(rec["task"]), str(rec["learner"]), str(rec["variant"])


def _groups(records: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str, str], list[Mapping[str, Any]]]:
    """Records per (task, learner, variant): tasks in order of first appearance, then learners in
    :data:`LEARNER_NAMES` order, then variants with ``default`` first."""
    tasks: list[str] = []
    for rec in records:
        if rec["task"] not in tasks:
            tasks.append(str(rec["task"]))

    def order(key: tuple[str, str, str]) -> tuple[int, int, int, str]:
        task, learner, variant = key
        rank = LEARNER_NAMES.index(learner) if learner in LEARNER_NAMES else len(LEARNER_NAMES)
        return tasks.index(task), rank, variant != "default", variant

    grouped: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for rec in records:
        grouped.setdefault(_group_key(rec), []).append(rec)
    return {key: sorted(grouped[key], key=lambda r: int(r["seed"])) for key in sorted(grouped, key=order)}


def _at(rec: Mapping[str, Any], updates: int, metric: str) -> float | None:
    for row in rec["checkpoints"]:
        if int(row["updates"]) == updates:
            value = float(row[metric])
            if not math.isfinite(value):
                raise ValueError(f"run {rec.get('run_id', '?')}: {metric} at {updates} updates is {value!r}")
            return value
    return None


def _checkpoints(records: Sequence[Mapping[str, Any]]) -> list[int]:
    return sorted({int(row["updates"]) for rec in records for row in rec["checkpoints"]})


def _ci_cell(values: Sequence[float]) -> str:
    from shiftrl.report import format_ci, mean_ci

    if not values:
        return "—"
    mean, low, high = mean_ci(values)
    return format_ci(mean, low if math.isfinite(low) else None, high if math.isfinite(high) else None)


def quality_table(records: Sequence[Mapping[str, Any]], metric: str = "percent_of_dataset") -> str:
    """A Markdown table: one row per (task, learner, variant), per checkpoint the mean [95% bootstrap CI] of
    ``metric`` over the seeds that reached it (``n`` is the number of seeds of the row)."""
    if not records:
        raise ValueError("quality_table needs at least one record")
    steps = _checkpoints(records)
    header = ["task", "learner", "variant", "n", *(f"{u:,} updates" for u in steps)]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * (len(header) - 3)) + "|"]
    for (task, learner, variant), recs in _groups(records).items():
        cells = [task, learner, variant, str(len(recs))]
        for u in steps:
            values = [v for v in (_at(r, u, metric) for r in recs) if v is not None]
            cells.append(_ci_cell(values))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _dataset_lines(records: Sequence[Mapping[str, Any]]) -> list[str]:
    from shiftrl.report import format_numbers

    seen: dict[str, Mapping[str, Any]] = {}
    for rec in records:
        seen.setdefault(str(rec["task"]), rec["dataset"])
    lines = []
    for task, data in seen.items():
        ret, norm = format_numbers(float(data["mean_return"]), float(data["normalised"]))
        lines.append(
            f"- {task}: {data['transitions']:,} transitions, {data['episodes']} complete episodes, mean return "
            f"{ret} (D4RL-normalised {norm}); dataset {data['id']}"
        )
    return lines


def curve_rows(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (task, learner, variant) and checkpoint: ``{task, learner, variant, updates, n, mean, ci_low,
    ci_high}`` of the % of the dataset's mean return over seeds (CI NaN for one seed)."""
    from shiftrl.report import mean_ci

    rows: list[dict[str, Any]] = []
    for (task, learner, variant), recs in _groups(records).items():
        for u in _checkpoints(recs):
            values = [v for v in (_at(r, u, "percent_of_dataset") for r in recs) if v is not None]
            mean, low, high = mean_ci(values)
            row = {"task": task, "learner": learner, "variant": variant, "updates": u, "n": len(values)}
            rows.append(row | {"mean": mean, "ci_low": low, "ci_high": high})
    return rows


def _label(learner: str, variant: str) -> str:
    return learner if variant == "default" else f"{learner} [{variant}]"


def plot_quality_curves(records: Sequence[Mapping[str, Any]], out_png: Path) -> Path:
    """Learning curves: % of the dataset's mean return against updates, one panel per task, one line per
    (learner, variant) with its 95% CI band over seeds, and the 100% line. Writes the PNG and the plotted data
    as CSV beside it (same stem), both atomically; returns the PNG's path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from shiftrl.report import csv_value, png_bytes

    rows = curve_rows(records)
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    # One colour per (algorithm, variant), the same in every panel; d3rlpy's line dashed beside shiftrl's solid one.
    hues = list(dict.fromkeys((r["learner"].split("-")[-1], r["variant"]) for r in rows))
    fig = Figure(figsize=(max(6.4, 5.6 * len(tasks)), 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(tasks), squeeze=False)[0]
    for ax, task in zip(axes, tasks, strict=True):
        ax.axhline(GOAL_PERCENT, color="0.3", linestyle=":", linewidth=1.2, label="dataset's mean return (100%)")
        for key in dict.fromkeys((r["learner"], r["variant"]) for r in rows if r["task"] == task):
            pts = [r for r in rows if r["task"] == task and (r["learner"], r["variant"]) == key]
            xs = np.array([p["updates"] for p in pts], dtype=np.float64)
            mean = np.array([p["mean"] for p in pts])
            low, high = np.array([p["ci_low"] for p in pts]), np.array([p["ci_high"] for p in pts])
            color = f"C{hues.index((key[0].split('-')[-1], key[1])) % 10}"
            style = "--" if key[0].startswith("d3rlpy") else "-"
            ax.plot(xs, mean, color=color, linestyle=style, marker="o", markersize=4, label=_label(*key))
            band = np.isfinite(low) & np.isfinite(high)
            if band.any():
                ax.fill_between(xs, low, high, where=band, color=color, alpha=0.15, linewidth=0)
        ax.set_title(task)
        ax.set_xlabel("gradient updates")
        ax.set_ylabel("return, % of the dataset's mean return")
        ax.set_xlim(left=0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    fig.suptitle("Offline learners on the source dataset (mean, 95% CI over seeds)", fontsize="medium")
    atomic_write_bytes(out_png, png_bytes(fig))

    table: list[list[object]] = [["task", "learner", "variant", "updates", "n", "mean", "ci_low", "ci_high"]]
    for r in rows:
        stats = [csv_value(r[k]) for k in ("mean", "ci_low", "ci_high")]
        table.append([r["task"], r["learner"], r["variant"], r["updates"], r["n"], *stats])
    atomic_write_csv(out_png.with_suffix(".csv"), table)
    return out_png


def report(out: Path) -> dict[str, Path]:
    """``shiftrl report OUT`` of a bench directory: ``table.md`` and ``curves.png`` (+ ``.csv``) from the records
    of ``OUT/runs`` (whatever has finished). Raises ``ValueError`` if none has."""
    from shiftrl.report import CONFIDENCE, load_records

    out = Path(out)
    records = load_records(out)
    if not records:
        raise ValueError(f"no finished runs in {out / 'runs'}")
    pct = quality_table(records)
    norm = quality_table(records, "normalised")
    text = (
        "# Learning quality: offline learners on the source dataset\n\n"
        f"{len(records)} runs. Each cell: the deterministic policy's mean evaluation return in the source env as a "
        f"% of the dataset's mean episode return, mean [{CONFIDENCE:.0%} bootstrap CI] over seeds.\n\n"
        f"{pct}\n## D4RL-normalised score\n\n{norm}\n## Datasets\n\n"
        "Mean return over each dataset's complete episodes (the 100% above):\n\n"
        + "\n".join(_dataset_lines(records))
        + "\n"
    )
    written = {"table": atomic_write_text(out / "table.md", text)}
    png = plot_quality_curves(records, out / "curves.png")
    return written | {"curves": png, "curves_csv": png.with_suffix(".csv")}
