"""Reports of a sweep: tables (mean and 95% bootstrap CI over seeds, per method) and learning-curve figures.

Reads the sweep directory written by :mod:`shiftrl.experiments.runner` — whatever runs have finished, so a
partial sweep is already readable — and writes ``OUT/table.md`` and figures (PNG, with the plotted data as
a CSV of the same stem beside it). Figures use matplotlib's Agg canvas directly (no pyplot global state).

Run records follow design.md: ``method, seed, final_score, collisions, target_interactions`` and
``iterations`` — a list of dicts with ``iteration, target_interactions, eval_return, collisions``
(experiments may add keys such as ``optimal_score`` or ``eval_crash_rate``). Any numeric key can be a
table metric or a curve; a curve key ``<k>_cumulative`` that a record lacks is the running sum of ``<k>``, and a
table metric ``<k>_last3_std`` that a record lacks (one written before the key existed) is the std of ``<k>`` over
its last 3 iterations (:func:`shiftrl.evaluation.last_iterations_std`), as today's records store it.

The experiments add their own figures with :func:`plot_curves` or through ``build_report(extra=...)``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import sys
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shiftrl._io import atomic_write_bytes, atomic_write_csv, atomic_write_text
from shiftrl.evaluation import LAST_STD_SUFFIX, last_iterations_std, record_float

__all__ = [
    "RUN_FILE_FORMAT",
    "CurveFigure",
    "build_report",
    "csv_value",
    "curve_points",
    "format_ci",
    "format_numbers",
    "load_records",
    "mean_ci",
    "mean_references",
    "methods_in_order",
    "plot_curves",
    "png_bytes",
    "read_run_file",
    "summarize",
    "table_markdown",
]

RUN_FILE_FORMAT = "shiftrl-run/1"
"""The ``format`` tag of ``OUT/runs/<run_id>.json`` (written by the runner, read here)."""

CONFIDENCE = 0.95
"""Confidence level of every interval in tables and figure bands."""

_N_RESAMPLES = 9999
_BOOTSTRAP_SEED = 0  # a fixed seed: the same records always give the same table, byte for byte


# --------------------------------------------------------------------------------------------------------
# Reading a sweep directory
# --------------------------------------------------------------------------------------------------------


def read_run_file(
    path: Path, *, seed: int | None = None, config: Mapping[str, Any] | None = None
) -> tuple[dict[str, Any] | None, str | None]:
    """Read one run file: ``(payload, None)`` if valid, else ``(None, reason)``.

    A file is valid if it is JSON with the :data:`RUN_FILE_FORMAT` tag, its ``run_id`` matches its file
    name and its record carries that id; if ``seed``/``config`` (the config as a dict) are given, they
    must match the file's too — otherwise the file is *foreign* (written for another run).
    """
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return None, f"corrupt (not valid JSON: {str(exc).splitlines()[0]})"
    if not isinstance(payload, dict) or payload.get("format") != RUN_FILE_FORMAT:
        return None, f"foreign (not a {RUN_FILE_FORMAT} run file)"
    record, cfg = payload.get("record"), payload.get("config")
    if not isinstance(record, dict) or not isinstance(cfg, dict):
        return None, "corrupt (missing record or config)"
    if payload.get("run_id") != path.stem:
        return None, f"foreign (written for run {payload.get('run_id')!r})"
    if record.get("run_id") != path.stem:
        return None, "corrupt (record does not carry its run id)"
    if seed is not None and payload.get("seed") != seed:
        return None, f"foreign (written for seed {payload.get('seed')!r}, expected {seed})"
    if config is not None and cfg != config:
        return None, "foreign (written for a different config)"
    return payload, None


def _print_skip(path: Path, reason: str) -> None:
    print(f"{path}: {reason}; skipped", file=sys.stderr, flush=True)


def load_records(
    out_dir: str | Path, *, on_skip: Callable[[Path, str], None] | None = _print_skip
) -> list[dict[str, Any]]:
    """Records of every finished run in ``out_dir/runs``, in the sweep's planned order.

    With ``OUT/config.json`` (written by the runner) only the planned runs are read, in spec order, each
    checked against its planned config and seed; without it every run file is read, sorted by name.
    Invalid files are passed to ``on_skip(path, reason)`` (default: one line on stderr) and left out.
    """
    out = Path(out_dir)
    runs_dir = out / "runs"
    if not out.is_dir():
        raise ValueError(f"{out} is not a directory")
    plan_path = out / "config.json"
    records: list[dict[str, Any]] = []
    if plan_path.exists():
        try:
            plan = json.loads(plan_path.read_text(encoding="utf-8"))["runs"]
            entries = [(str(p["run_id"]), int(p["seed"]), dict(p["config"])) for p in plan]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{plan_path} is not a sweep config ({exc!r})") from None
        for run_id, seed, config in entries:
            path = runs_dir / f"{run_id}.json"
            if not path.exists():
                continue  # not finished (yet)
            payload, reason = read_run_file(path, seed=seed, config=config)
            if payload is None:
                if on_skip is not None:
                    on_skip(path, reason or "invalid")
                continue
            records.append(payload["record"])
        return records
    for path in sorted(runs_dir.glob("*.json")):
        payload, reason = read_run_file(path)
        if payload is None:
            if on_skip is not None:
                on_skip(path, reason or "invalid")
            continue
        records.append(payload["record"])
    return records


# --------------------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------------------


def mean_ci(
    values: Sequence[float] | np.ndarray, *, confidence: float = CONFIDENCE, seed: int = _BOOTSTRAP_SEED
) -> tuple[float, float, float]:
    """Mean and bootstrap confidence interval ``(mean, low, high)`` of the mean of ``values``.

    ``scipy.stats.bootstrap`` (BCa, 9999 resamples, seeded: deterministic). One value has no interval:
    ``(v, nan, nan)``; identical values have a zero-width one ``(v, v, v)``. If BCa is undefined
    (degenerate jackknife) the percentile interval is used.
    """
    from scipy import stats

    x = np.asarray(values, dtype=np.float64).reshape(-1)  # (n,)
    if x.size == 0:
        raise ValueError("mean_ci needs at least one value, got none")
    if not np.all(np.isfinite(x)):
        bad = int(np.flatnonzero(~np.isfinite(x))[0])
        raise ValueError(f"mean_ci got a non-finite value {float(x[bad])!r} at index {bad}")
    mean = float(np.mean(x))
    if x.size == 1:
        return mean, math.nan, math.nan
    if np.all(x == x[0]):
        return mean, mean, mean
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            # Degenerate-data warnings are handled by the percentile fallback below, not shown.
            warnings.simplefilter("ignore")
            res = stats.bootstrap(
                (x,),
                np.mean,
                confidence_level=confidence,
                n_resamples=_N_RESAMPLES,
                method=method,
                rng=np.random.default_rng(seed),
            )
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(low) and math.isfinite(high):
            return mean, low, high
    return mean, math.nan, math.nan


def methods_in_order(records: Iterable[Mapping[str, Any]], methods: Sequence[str] | None = None) -> list[str]:
    """Methods in ``methods`` order (those present), else in order of first appearance in ``records``."""
    seen: list[str] = []
    for rec in records:
        m = str(rec.get("method", "?"))
        if m not in seen:
            seen.append(m)
    if methods is None:
        return seen
    return [m for m in methods if m in seen] + [m for m in seen if m not in methods]


def _derived_stability(rec: Mapping[str, Any], metric: str) -> float | None:
    """``<y>_last3_std`` of a record that predates the key, from its iterations' ``<y>`` (None: not derivable).

    The same function on the same recorded values as :mod:`shiftrl.transfer` uses, so a derived value equals
    the one today's code would have stored."""
    if not metric.endswith(LAST_STD_SUFFIX) or not isinstance(rec.get("iterations"), list):
        return None
    y = metric.removesuffix(LAST_STD_SUFFIX)
    values: list[float] = []
    for row in rec["iterations"]:
        v = row.get(y) if isinstance(row, Mapping) else None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return None
        values.append(float(v))
    return record_float(last_iterations_std(values)) if values else None


def _metric_value(rec: Mapping[str, Any], metric: str, index: int) -> float:
    if metric not in rec:
        derived = _derived_stability(rec, metric)
        if derived is not None:
            return derived
        raise ValueError(f"record {index} (run {rec.get('run_id', '?')}) has no metric {metric!r}")
    value = rec[metric]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(
            f"record {index} (run {rec.get('run_id', '?')}): metric {metric!r} must be a number, "
            f"got {type(value).__name__}"
        )
    if not math.isfinite(value):
        raise ValueError(f"record {index} (run {rec.get('run_id', '?')}): metric {metric!r} is {value!r}")
    return float(value)


def summarize(
    records: Sequence[Mapping[str, Any]], metric: str = "final_score", *, methods: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """Per method: ``{method, metric, n, mean, std, ci_low, ci_high}`` over its runs (seeds).

    ``std`` is the sample standard deviation (``None`` for one run); ``ci_low``/``ci_high`` bound the 95%
    bootstrap CI of the mean (``None`` for one run). Methods in :func:`methods_in_order` order.
    """
    values: dict[str, list[float]] = {}
    for i, rec in enumerate(records):
        values.setdefault(str(rec.get("method", "?")), []).append(_metric_value(rec, metric, i))
    rows: list[dict[str, Any]] = []
    for method in methods_in_order(records, methods):
        x = values[method]
        mean, low, high = mean_ci(x)
        rows.append(
            {
                "method": method,
                "metric": metric,
                "n": len(x),
                "mean": mean,
                "std": float(np.std(x, ddof=1)) if len(x) > 1 else None,
                "ci_low": low if math.isfinite(low) else None,
                "ci_high": high if math.isfinite(high) else None,
            }
        )
    return rows


# --------------------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------------------


def format_numbers(*xs: float | None) -> list[str]:
    """Numbers formatted with one shared precision (so a mean and its CI line up).

    All integers → integers; otherwise about 4 significant digits of the first value (the mean), never an
    exponent. Missing or non-finite values → '—'.
    """
    finite = [x for x in xs if x is not None and math.isfinite(x)]
    if finite and all(x == int(x) and abs(x) < 1e15 for x in finite):
        return [str(int(x)) if x is not None and math.isfinite(x) else "—" for x in xs]
    lead = finite[0] if finite else 0.0
    magnitude = math.floor(math.log10(abs(lead))) if lead != 0 else 0
    decimals = min(max(0, 3 - magnitude), 6)
    return [f"{x:.{decimals}f}" if x is not None and math.isfinite(x) else "—" for x in xs]


def format_ci(mean: float, low: float | None, high: float | None) -> str:
    """A table cell ``mean [low, high]``, the three at one precision (:func:`format_numbers`); the mean alone
    when there is no interval (a single seed)."""
    if low is None or high is None:
        return format_numbers(mean)[0]
    m, lo, hi = format_numbers(mean, low, high)
    return f"{m} [{lo}, {hi}]"


def _cell(row: Mapping[str, Any]) -> str:
    return format_ci(row["mean"], row["ci_low"], row["ci_high"])


def table_markdown(
    records: Sequence[Mapping[str, Any]],
    metrics: Sequence[str] = ("final_score", "collisions"),
    reference: Mapping[str, Mapping[str, float]] | None = None,
    extra_rows: Mapping[str, Mapping[str, float]] | None = None,
    *,
    methods: Sequence[str] | None = None,
    reference_label: str = "paper",
) -> str:
    """A Markdown table: one row per method, per metric the mean [95% CI] over seeds.

    ``reference`` (``{method: {metric: value}}``, e.g. the paper's Table 1) adds a ``<metric>
    (<reference_label>)`` column after each metric it has a value for, for at least one of the table's methods;
    ``extra_rows`` (same shape) appends fixed rows such as an oracle's score, with ``n`` left blank.
    """
    if not records:
        raise ValueError("table_markdown needs at least one record")
    summaries = {metric: {row["method"]: row for row in summarize(records, metric)} for metric in metrics}
    order = methods_in_order(records, methods)
    # A reference column where the reference has no number for any row would be a column of dashes.
    refs = reference or {}
    referenced = {m for m in metrics if any(refs.get(method, {}).get(m) is not None for method in order)}
    header = ["method", "n"]
    for metric in metrics:
        header.append(f"{metric} (mean [{CONFIDENCE:.0%} CI])")
        if metric in referenced:
            header.append(f"{metric} ({reference_label})")
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    for method in order:
        n = summaries[metrics[0]][method]["n"] if metrics else sum(r.get("method") == method for r in records)
        cells = [method, str(n)]
        for metric in metrics:
            cells.append(_cell(summaries[metric][method]))
            if metric in referenced:
                cells.append(format_numbers(refs.get(method, {}).get(metric))[0])
        lines.append("| " + " | ".join(cells) + " |")
    for name, values in (extra_rows or {}).items():
        cells = [name, ""]
        for metric in metrics:
            cells.append(format_numbers(values.get(metric))[0])
            if metric in referenced:
                cells.append("")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------------------
# Curves
# --------------------------------------------------------------------------------------------------------


def _iteration_series(rec: Mapping[str, Any], x: str, y: str, index: int) -> list[tuple[float, float]]:
    iterations = rec.get("iterations")
    if not isinstance(iterations, list):
        raise ValueError(f"record {index} (run {rec.get('run_id', '?')}) has no 'iterations' list")
    base = y.removesuffix("_cumulative")
    derive = y.endswith("_cumulative") and any(y not in it for it in iterations)
    points: list[tuple[float, float]] = []
    running = 0.0
    for j, it in enumerate(iterations):
        where = f"record {index} (run {rec.get('run_id', '?')}) iteration {j}"
        xv = _metric_value(it, x, index) if x in it else None
        if xv is None:
            raise ValueError(f"{where} has no {x!r}")
        if derive:
            if base not in it:
                raise ValueError(f"{where} has neither {y!r} nor {base!r}")
            running += _metric_value(it, base, index)
            points.append((xv, running))
        else:
            if y not in it:
                raise ValueError(f"{where} has no {y!r}")
            points.append((xv, _metric_value(it, y, index)))
    return points


def curve_points(
    records: Sequence[Mapping[str, Any]], x: str, y: str, *, methods: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """Per method and x value: ``{method, x, n, mean, ci_low, ci_high}`` of ``y`` over runs (sorted by x).

    Runs are pooled at equal x values, so a partial sweep (fewer seeds at late iterations) still plots.
    Missing CIs (one run) are NaN.
    """
    pooled: dict[str, dict[float, list[float]]] = {}
    for i, rec in enumerate(records):
        by_x = pooled.setdefault(str(rec.get("method", "?")), {})
        for xv, yv in _iteration_series(rec, x, y, i):
            by_x.setdefault(xv, []).append(yv)
    out: list[dict[str, Any]] = []
    for method in methods_in_order(records, methods):
        for xv in sorted(pooled[method]):
            ys = pooled[method][xv]
            mean, low, high = mean_ci(ys)
            out.append({"method": method, "x": xv, "n": len(ys), "mean": mean, "ci_low": low, "ci_high": high})
    return out


def png_bytes(fig: Any) -> bytes:
    """A matplotlib figure as PNG bytes, reproducible: the same figure gives the same bytes."""
    buffer = io.BytesIO()
    # No Software metadata: the same data gives the same PNG bytes across matplotlib versions.
    fig.savefig(buffer, format="png", dpi=120, metadata={"Software": None})
    return buffer.getvalue()


def csv_value(v: float) -> str:
    """One CSV cell of a figure's numbers: ``repr`` of the float, so it reads back exactly; empty where not finite."""
    return "" if not math.isfinite(v) else repr(float(v))


def plot_curves(
    records: Sequence[Mapping[str, Any]],
    out_png: str | Path,
    x: str = "target_interactions",
    ys: Sequence[str] = ("eval_return", "collisions_cumulative"),
    title: str | None = None,
    *,
    methods: Sequence[str] | None = None,
    reference_lines: Mapping[str, Mapping[str, float]] | None = None,
) -> Path:
    """One panel per ``ys`` key: mean over runs with a 95% CI band, one line per method, against ``x``.

    ``reference_lines`` (``{y: {label: value}}``) draws labelled horizontal dashed lines in the panel of ``y``
    (e.g. the return of the source SAC policy and of a random policy in the target).
    Writes the PNG and, beside it, the plotted data as CSV (same stem, columns ``method, series, <x>, n,
    mean, ci_low, ci_high``; a reference line is a row with an empty ``x``); both atomically. Returns the PNG path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not records:
        raise ValueError("plot_curves needs at least one record")
    if not ys:
        raise ValueError("plot_curves needs at least one y key")
    out_png = Path(out_png)
    if out_png.suffix.lower() != ".png":
        raise ValueError(f"out_png must end in .png, got {out_png.name!r}")
    order = methods_in_order(records, methods)
    series = {y: curve_points(records, x, y, methods=order) for y in ys}

    fig = Figure(figsize=(4.8 * len(ys), 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(ys), squeeze=False)[0]
    colors = [f"C{i % 10}" for i in range(len(order))]  # fixed colour per method across panels
    for ax, y in zip(axes, ys, strict=True):
        for method, color in zip(order, colors, strict=True):
            pts = [p for p in series[y] if p["method"] == method]
            xs = np.array([p["x"] for p in pts])
            mean = np.array([p["mean"] for p in pts])
            low = np.array([p["ci_low"] for p in pts])
            high = np.array([p["ci_high"] for p in pts])
            ax.plot(xs, mean, color=color, label=method, marker="o" if len(xs) < 30 else None, markersize=3)
            band = np.isfinite(low) & np.isfinite(high)
            if band.any():
                ax.fill_between(xs, low, high, where=band, color=color, alpha=0.2, linewidth=0)
        for j, (label, value) in enumerate((reference_lines or {}).get(y, {}).items()):
            ax.axhline(value, color="0.4", linestyle=("--", ":", "-.")[j % 3], linewidth=1, label=label)
        ax.set_xlabel(x.replace("_", " "))
        ax.set_ylabel(y.replace("_", " "))
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    atomic_write_bytes(out_png, png_bytes(fig))

    table: list[list[object]] = [["method", "series", x, "n", "mean", "ci_low", "ci_high"]]
    for y in ys:
        table += [
            [p["method"], y, csv_value(p["x"]), p["n"], *(csv_value(p[k]) for k in ("mean", "ci_low", "ci_high"))]
            for p in series[y]
        ]
        table += [[label, y, "", "", csv_value(v), "", ""] for label, v in (reference_lines or {}).get(y, {}).items()]
    atomic_write_csv(out_png.with_suffix(".csv"), table)
    return out_png


# --------------------------------------------------------------------------------------------------------
# The report of a sweep directory
# --------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CurveFigure:
    """One learning-curve figure of a report."""

    name: str = "curves"
    """File stem: writes ``OUT/<name>.png`` and ``OUT/<name>.csv``."""
    x: str = "target_interactions"
    """Iteration key on the x axis."""
    ys: tuple[str, ...] = ("eval_return", "collisions_cumulative")
    """Iteration keys, one panel each (``<k>_cumulative`` = running sum of ``<k>`` if not recorded)."""
    title: str | None = None
    """Figure title (none if ``None``)."""

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name or self.name.startswith("."):
            raise ValueError(f"CurveFigure.name must be a plain file stem, got {self.name!r}")
        if not self.ys:
            raise ValueError("CurveFigure.ys must name at least one iteration key")


ExtraFigure = Callable[[list[dict[str, Any]], Path], Mapping[str, Path]]
"""``extra(records, out_dir) -> {name: path}``: an experiment-specific figure/table added to a report."""


def build_report(
    out_dir: str | Path,
    *,
    metrics: Sequence[str] | Callable[[list[dict[str, Any]]], Sequence[str]] = ("final_score", "collisions"),
    reference: Mapping[str, Mapping[str, float]] | None = None,
    extra_rows: Mapping[str, Mapping[str, float]]
    | Callable[[list[dict[str, Any]]], Mapping[str, Mapping[str, float]]]
    | None = None,
    figures: Sequence[CurveFigure] = (CurveFigure(),),
    extra: Sequence[ExtraFigure] = (),
    methods: Sequence[str] | None = None,
    title: str | None = None,
    reference_lines: Callable[[list[dict[str, Any]]], Mapping[str, Mapping[str, float]]] | None = None,
) -> dict[str, Path]:
    """Rebuild ``OUT/table.md`` and the figures from whatever runs of ``out_dir`` have finished.

    ``reference_lines(records)`` gives every figure's horizontal reference lines (see :func:`plot_curves`);
    ``extra_rows`` and ``metrics`` may be callables of the records too, for rows computed from them or columns
    that only some sweeps' records carry.

    Returns ``{name: path}`` of every file written (``table``, ``<figure>``, ``<figure>_csv``, and whatever
    the ``extra`` callables return). ``results.json`` is left alone (the runner owns it). Raises
    ``ValueError`` if no run has finished.
    """
    out = Path(out_dir)
    records = load_records(out)
    if not records:
        raise ValueError(f"no finished runs in {out / 'runs'}")
    planned = _planned_runs(out)
    heading = title or f"Results: {out.name}"
    status = f"{len(records)} of {planned} planned runs finished" if planned else f"{len(records)} runs"
    rows = extra_rows(records) if callable(extra_rows) else extra_rows
    columns = metrics(records) if callable(metrics) else metrics
    table = table_markdown(records, columns, reference, rows, methods=methods)
    text = (
        f"# {heading}\n\n{status}; mean over seeds with the {CONFIDENCE:.0%} bootstrap CI of the mean "
        f"(scipy.stats.bootstrap, BCa).\n\n{table}"
    )
    written: dict[str, Path] = {"table": atomic_write_text(out / "table.md", text)}
    for fig in figures:
        lines = reference_lines(records) if reference_lines is not None else None
        png = plot_curves(
            records, out / f"{fig.name}.png", fig.x, fig.ys, fig.title, methods=methods, reference_lines=lines
        )
        written[fig.name] = png
        written[f"{fig.name}_csv"] = png.with_suffix(".csv")
    for add in extra:
        written.update(add(records, out))
    return written


def _planned_runs(out: Path) -> int | None:
    try:
        return len(json.loads((out / "config.json").read_text(encoding="utf-8"))["runs"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def mean_references(
    records: list[dict[str, Any]], labels: Mapping[str, str], fields: Mapping[str, str]
) -> dict[str, dict[str, float]]:
    """Reference rows of a report: each reference of ``labels`` (record key → row label), averaged over the distinct
    source datasets of ``records`` (``record["source_data"]["id"]``; every record of one dataset holds the same
    references). ``fields`` maps a row's metric to the reference's key, e.g. ``{"final_score": "mean_return"}``."""
    per_source = {r["source_data"]["id"]: r["references"] for r in records if "references" in r}
    out: dict[str, dict[str, float]] = {}
    for key, label in labels.items():
        refs = [refs[key] for refs in per_source.values() if key in refs]
        if refs:
            out[label] = {metric: float(np.mean([ref[field] for ref in refs])) for metric, field in fields.items()}
    return out
