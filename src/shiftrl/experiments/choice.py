"""The recommended method's rule applied to committed records: ``shiftrl report docs/runs/<choice>``.

A *choice directory* holds no runs of its own. Its ``config.json`` names the candidates, the baselines and the
development tasks, each task as the sweep directories (siblings of the choice directory) whose records it pools;
the report applies the rule of docs/method.md ("The recommended method: the rule that chooses it") and writes
``table.md``:

* a candidate **holds** on a task if its mean ``metric`` is at least the lower end of the 95% bootstrap CI of the
  best baseline's mean (the baseline with the highest mean);
* the recommended candidate holds on the most tasks; between candidates that hold on as many, the one with the
  fewest mean collisions on more of the tasks (both measured) wins.

Records of one method and seed found in two sweeps of a task must agree on the metric (the sweeps then repeat a
run); otherwise the report refuses to pool them. ``same_as`` maps a candidate to the method whose records it
takes on a task (a run shown to be step for step the other's; the table says so).

``config.json``::

    {"sweep": {"experiment": "choice"},
     "candidates": ["ours", "ours-auto"], "baselines": ["source", "target", "darc"],
     "tasks": [{"name": "gridworld paper", "sweeps": ["gridworld_s14_paper", "gridworld_auto_paper"],
                "metric": "final_score",        # optional (default final_score)
                "where": {"n_initial_target": 200},  # optional: only records with these values ...
                "budget_free": ["source"],      # ... except these methods' (one budget-free run)
                "same_as": {"ours-auto": "ours-filtered-supported"}}]}  # optional
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["ChoiceTask", "TaskResult", "choose", "load_choice", "report"]

COLLISIONS = "collisions"
"""The record field compared between candidates that hold on as many tasks (falls, on MuJoCo)."""


@dataclass(frozen=True)
class ChoiceTask:
    """One development task: the sweeps whose records it pools, and which of their records count."""

    name: str
    sweeps: tuple[str, ...]
    metric: str = "final_score"
    where: Mapping[str, Any] = field(default_factory=dict)
    budget_free: tuple[str, ...] = ()
    same_as: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Summary:
    """Mean and 95% CI of a method's metric and its mean collisions over the pooled seeds."""

    n: int
    mean: float
    low: float | None
    high: float | None
    collisions: float | None


@dataclass(frozen=True)
class TaskResult:
    """The rule on one task."""

    task: ChoiceTask
    best_baseline: str | None
    baselines: Mapping[str, Summary]
    candidates: Mapping[str, Summary | None]
    holds: Mapping[str, bool]


def _field(data: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    if key not in data:
        raise ValueError(f"{where}: missing field {key!r}")
    value = data[key]
    if not isinstance(value, kind):
        raise ValueError(f"{where}.{key}: expected {kind.__name__}, got {value!r}")
    return value


def load_choice(out: Path) -> tuple[list[str], list[str], list[ChoiceTask]]:
    """Candidates, baselines and tasks of the choice directory ``out`` (``out/config.json``)."""
    path = Path(out) / "config.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    candidates = [str(m) for m in _field(data, "candidates", list, str(path))]
    baselines = [str(m) for m in _field(data, "baselines", list, str(path))]
    tasks = []
    for i, raw in enumerate(_field(data, "tasks", list, str(path))):
        where = f"{path}: tasks[{i}]"
        tasks.append(
            ChoiceTask(
                name=str(_field(raw, "name", str, where)),
                sweeps=tuple(str(s) for s in _field(raw, "sweeps", list, where)),
                metric=str(raw.get("metric", "final_score")),
                where=dict(raw.get("where", {})),
                budget_free=tuple(str(m) for m in raw.get("budget_free", ())),
                same_as={str(k): str(v) for k, v in dict(raw.get("same_as", {})).items()},
            )
        )
    if not candidates or not tasks:
        raise ValueError(f"{path}: expected at least one candidate and one task")
    return candidates, baselines, tasks


def _pooled(task: ChoiceTask, root: Path, methods: set[str]) -> dict[str, dict[int, dict[str, Any]]]:
    """method → seed → record of ``methods``, over the task's sweeps (a repeated run must agree on the metric);
    other methods' records are not read (a sweep may hold a variant under an ablation's name)."""
    from shiftrl.report import load_records

    out: dict[str, dict[int, dict[str, Any]]] = {}
    origin: dict[tuple[str, int], str] = {}
    for sweep in task.sweeps:
        directory = root / sweep
        if not directory.is_dir():
            raise ValueError(f"task {task.name!r}: no sweep directory {directory}")
        for rec in load_records(directory):
            method, seed = str(rec["method"]), int(rec["seed"])
            if method not in methods:
                continue
            if method not in task.budget_free and any(rec.get(k) != v for k, v in task.where.items()):
                continue
            seen = out.setdefault(method, {})
            if seed in seen and seen[seed].get(task.metric) != rec.get(task.metric):
                raise ValueError(
                    f"task {task.name!r}: {method} seed {seed} is in {origin[(method, seed)]} and {sweep} with "
                    f"different {task.metric} ({seen[seed].get(task.metric)} and {rec.get(task.metric)})"
                )
            seen.setdefault(seed, rec)
            origin.setdefault((method, seed), sweep)
    return out


def _summary(records: Mapping[int, Mapping[str, Any]], metric: str) -> Summary:
    from shiftrl.report import mean_ci

    values = [float(records[s][metric]) for s in sorted(records)]
    mean, low, high = mean_ci(values)
    hits = [records[s].get(COLLISIONS) for s in sorted(records)]
    counted = [float(h) for h in hits if isinstance(h, (int, float))]
    collisions = sum(counted) / len(counted) if len(counted) == len(hits) else None
    return Summary(
        len(values), mean, low if math.isfinite(low) else None, high if math.isfinite(high) else None, collisions
    )


def choose(
    candidates: Sequence[str], baselines: Sequence[str], tasks: Sequence[ChoiceTask], root: Path
) -> tuple[list[TaskResult], str | None]:
    """The rule on every task, and the recommended candidate (None if no candidate has a record anywhere)."""
    results = []
    for task in tasks:
        pooled = _pooled(task, root, {*candidates, *baselines, *task.same_as.values()})
        base = {m: _summary(pooled[m], task.metric) for m in baselines if m in pooled}
        best = max(base, key=lambda m: base[m].mean) if base else None
        cands: dict[str, Summary | None] = {}
        holds: dict[str, bool] = {}
        for m in candidates:
            source = task.same_as.get(m, m)
            cands[m] = _summary(pooled[source], task.metric) if source in pooled else None
            s = cands[m]
            if s is None:
                holds[m] = False
            elif best is None:
                holds[m] = True
            else:
                b = base[best]
                floor = b.low if b.low is not None else b.mean
                holds[m] = s.mean >= floor
        results.append(TaskResult(task, best, base, cands, holds))
    held = {m: sum(r.holds[m] for r in results) for m in candidates}
    if not any(any(r.candidates[m] is not None for r in results) for m in candidates):
        return results, None
    top = max(held.values())
    tied = [m for m in candidates if held[m] == top]

    # Per task, the tied candidates' mean collisions, where every one of them has a record that counts them.
    measured: list[dict[str, float]] = []
    for r in results:
        coll = {c: s.collisions for c in tied if (s := r.candidates[c]) is not None and s.collisions is not None}
        if len(coll) == len(tied):
            measured.append(coll)

    def fewer(m: str) -> int:  # tasks where m collides least among the tied candidates
        return sum(coll[m] == min(coll.values()) for coll in measured)

    return results, max(tied, key=fewer)


def _num(x: float | None) -> str:
    from shiftrl.report import format_numbers

    return format_numbers(x)[0]


def _ci(s: Summary) -> str:
    from shiftrl.report import format_ci

    return format_ci(s.mean, s.low, s.high)


def table(results: Sequence[TaskResult], candidates: Sequence[str], recommended: str | None) -> str:
    """The rule's table: per task the best baseline and each candidate (mean [CI], holds, collisions)."""
    header = ["task", "metric", "best baseline", *candidates]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * len(candidates)) + "|"]
    for r in results:
        best = "—" if r.best_baseline is None else f"{r.best_baseline} {_ci(r.baselines[r.best_baseline])}"
        if r.best_baseline is not None and r.baselines[r.best_baseline].collisions is not None:
            best += f", {_num(r.baselines[r.best_baseline].collisions)} coll."
        cells = [r.task.name, r.task.metric, best]
        for m in candidates:
            s = r.candidates[m]
            if s is None:
                cells.append("no record")
                continue
            mark = "holds" if r.holds[m] else "below"
            alias = f" (= {r.task.same_as[m]})" if m in r.task.same_as else ""
            coll = "" if s.collisions is None else f", {_num(s.collisions)} coll."
            cells.append(f"{_ci(s)} n={s.n}{alias}: {mark}{coll}")
        lines.append("| " + " | ".join(cells) + " |")
    totals = [f"{sum(r.holds[m] for r in results)} of {len(results)}" for m in candidates]
    lines.append("| " + " | ".join(["**holds on**", "", "", *totals]) + " |")
    text = "\n".join(lines) + "\n"
    return text + f"\nRecommended by the rule: **{recommended or '—'}**.\n"


def report(out: Path, runs_root: Path | None = None) -> dict[str, Path]:
    """``shiftrl report`` of a choice directory: ``out/table.md``. Sweeps are looked up in ``runs_root``
    (default: ``out``'s parent, i.e. beside the choice directory under docs/runs/)."""
    from shiftrl._io import atomic_write_text

    out = Path(out)
    candidates, baselines, tasks = load_choice(out)
    results, recommended = choose(candidates, baselines, tasks, out.parent if runs_root is None else runs_root)
    body = table(results, candidates, recommended)
    intro = (
        "# The recommended method, by the rule of docs/method.md\n\n"
        "A candidate holds on a task if its mean is at least the lower end of the 95% bootstrap CI (BCa) of the "
        f"best baseline's mean (baselines: {', '.join(baselines)}). Recommended: the candidate that holds on the "
        "most tasks; between those that hold on as many, the one with the fewest mean collisions on more tasks. "
        "`coll.`: mean collisions (falls) while collecting, per run.\n\n"
    )
    path = atomic_write_text(out / "table.md", intro + body)
    return {"table": path}
