"""The recommended method's rule applied to committed records: ``shiftrl report docs/runs/<choice>``.

A *choice directory* holds no runs of its own. Its ``config.json`` names the candidates, the baselines and the
development tasks, each task as the sweep directories (siblings of the choice directory) whose records it pools;
the report applies the rule of docs/method.md ("The recommended method: the rule that chooses it") and writes
``table.md``, and ``choice.png`` (one panel per task: every method's mean and CI against the bar a candidate must
reach) with its data in ``choice.csv``:

* a candidate **holds** on a task if its mean ``metric`` is at least the lower end of the 95% bootstrap CI of the
  best baseline's mean (the baseline with the highest mean);
* with ``floor`` (a method, ``"ours"`` for the paper's method as printed) a candidate must also reach the lower
  end of that method's CI on the task;
* with ``collecting`` (the methods that collect target data) a candidate's mean collisions must be at most each
  other collecting method's mean collisions, or inside that method's 95% CI, i.e. at most its upper end;
* the recommended candidate holds on the most tasks; between candidates that hold on as many, the one with the
  fewest mean collisions on more of the tasks (both measured) wins.

A candidate that fails a condition is marked by the first one it fails (``below``, ``below floor``, ``collides``).

Records of one method and seed found in two sweeps of a task must agree on the metric (the sweeps then repeat a
run); otherwise the report refuses to pool them. ``same_as`` maps a candidate to the method whose records it
takes on a task (a run shown to be step for step the other's; the table says so). ``only`` reads some methods
alone from a sweep: the baselines that do not depend on a setting, from a sweep whose other methods ran at another
value of it.

``config.json``::

    {"sweep": {"experiment": "choice"},
     "candidates": ["ours", "ours-auto"], "baselines": ["source", "target", "darc"],
     "floor": "ours",                           # optional: also at least this method's lower CI bound
     "collecting": ["target", "darc", "ours"],  # optional: collisions at most each one's upper CI bound
     "suite_size": 14,                          # optional: the rule's tasks; fewer listed give no verdict
     "tasks": [{"name": "gridworld paper", "sweeps": ["gridworld_s14_paper", "gridworld_auto_paper"],
                "metric": "final_score",        # optional (default final_score)
                "where": {"n_initial_target": 200},  # optional: only records with these values ...
                "budget_free": ["source"],      # ... except these methods' (one budget-free run)
                "same_as": {"ours-auto": "ours-filtered-supported"},  # optional
                "only": {"gridworld_s14_paper": ["source", "target"]}}]}  # optional: these methods' records alone
"""

from __future__ import annotations

import json
import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "ChoiceConfig",
    "ChoiceTask",
    "FigureRow",
    "Rule",
    "Summary",
    "TaskResult",
    "choose",
    "collisions_upper_bound",
    "figure_rows",
    "load_choice",
    "load_config",
    "load_rule",
    "lower_bound",
    "plot_choice",
    "pool_records",
    "report",
    "required_field",
    "summarise",
]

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
    only: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """sweep → the methods whose records are read from it (absent: every method's)."""


@dataclass(frozen=True)
class Summary:
    """Mean and 95% CI of a method's metric and its mean collisions over the pooled seeds."""

    n: int
    mean: float
    low: float | None
    high: float | None
    collisions: float | None
    collisions_high: float | None = None
    """Upper end of the 95% CI of the mean collisions (None: not measured, or one seed)."""


@dataclass(frozen=True)
class TaskResult:
    """The rule on one task."""

    task: ChoiceTask
    best_baseline: str | None
    baselines: Mapping[str, Summary]
    candidates: Mapping[str, Summary | None]
    holds: Mapping[str, bool]
    failed: Mapping[str, str] = field(default_factory=dict)
    """Candidate → the first condition it fails on this task (``below``, ``below floor``, ``collides``,
    ``no record``); candidates that hold are absent."""
    others: Mapping[str, Summary] = field(default_factory=dict)
    """The floor method and the collecting methods that are neither baselines nor candidates."""


@dataclass(frozen=True)
class Rule:
    """What a candidate must reach on every task, beyond the best baseline's lower CI bound."""

    floor: str | None = None
    """A method whose lower CI bound a candidate must also reach (the paper's method as printed: ``"ours"``)."""
    collecting: tuple[str, ...] = ()
    """Methods that collect target data: a candidate's mean collisions may exceed none of their upper CI
    bounds (or means, with one seed)."""


def required_field(data: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    """``data[key]``, checked to be a ``kind``: one line naming ``where.key`` otherwise."""
    if key not in data:
        raise ValueError(f"{where}: missing field {key!r}")
    value = data[key]
    if not isinstance(value, kind):
        raise ValueError(f"{where}.{key}: expected {kind.__name__}, got {value!r}")
    return value


@dataclass(frozen=True)
class ChoiceConfig:
    """A choice directory's ``config.json``, read and checked once."""

    candidates: tuple[str, ...]
    """The methods the rule chooses between."""
    baselines: tuple[str, ...]
    """The methods whose best lower CI bound a candidate must reach."""
    tasks: tuple[ChoiceTask, ...]
    """The development tasks, each the sweeps whose records it pools."""
    rule: Rule = Rule()
    """The optional ``floor`` and ``collecting`` conditions."""
    suite_size: int | None = None
    """How many development tasks the rule names: the table gives no verdict while fewer are listed."""


def _only(raw: Mapping[str, Any], sweeps: tuple[str, ...], where: str) -> dict[str, tuple[str, ...]]:
    """A task's optional ``only``: each key one of its ``sweeps``, each value a list of method names."""
    only = raw.get("only", {})
    if not isinstance(only, dict):
        raise ValueError(f"{where}.only: expected an object of sweep: [methods], got {only!r}")
    for sweep, methods in only.items():
        if sweep not in sweeps:
            raise ValueError(f"{where}.only: {sweep!r} is not one of the task's sweeps {list(sweeps)}")
        if not isinstance(methods, list) or not all(isinstance(m, str) for m in methods):
            raise ValueError(f"{where}.only.{sweep}: expected a list of method names, got {methods!r}")
    return {str(k): tuple(v) for k, v in only.items()}


def load_config(out: Path) -> ChoiceConfig:
    """The choice directory ``out``'s ``config.json``; a field of the wrong kind is one line naming it."""
    path = Path(out) / "config.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    candidates = tuple(str(m) for m in required_field(data, "candidates", list, str(path)))
    baselines = tuple(str(m) for m in required_field(data, "baselines", list, str(path)))
    tasks = []
    for i, raw in enumerate(required_field(data, "tasks", list, str(path))):
        where = f"{path}: tasks[{i}]"
        name = str(required_field(raw, "name", str, where))  # checked in this order: name, then sweeps
        sweeps = tuple(str(s) for s in required_field(raw, "sweeps", list, where))
        tasks.append(
            ChoiceTask(
                name=name,
                sweeps=sweeps,
                metric=str(raw.get("metric", "final_score")),
                where=dict(raw.get("where", {})),
                budget_free=tuple(str(m) for m in raw.get("budget_free", ())),
                same_as={str(k): str(v) for k, v in dict(raw.get("same_as", {})).items()},
                only=_only(raw, sweeps, where),
            )
        )
    if not candidates or not tasks:
        raise ValueError(f"{path}: expected at least one candidate and one task")
    floor = data.get("floor")
    if floor is not None and not isinstance(floor, str):
        raise ValueError(f"{path}.floor: expected a method name, got {floor!r}")
    collecting = data.get("collecting", [])
    if not isinstance(collecting, list) or not all(isinstance(m, str) for m in collecting):
        raise ValueError(f"{path}.collecting: expected a list of method names, got {collecting!r}")
    size = data.get("suite_size")
    if size is not None and (not isinstance(size, int) or isinstance(size, bool) or size < 1):
        raise ValueError(f"{path}.suite_size: expected a positive number of tasks, got {size!r}")
    return ChoiceConfig(candidates, baselines, tuple(tasks), Rule(floor, tuple(collecting)), size)


def load_choice(out: Path) -> tuple[list[str], list[str], list[ChoiceTask]]:
    """Candidates, baselines and tasks of the choice directory ``out`` (:func:`load_config`)."""
    config = load_config(out)
    return list(config.candidates), list(config.baselines), list(config.tasks)


def load_rule(out: Path) -> Rule:
    """The optional ``floor`` and ``collecting`` of the choice directory ``out`` (absent: the rule without them)."""
    return load_config(out).rule


def pool_records(task: ChoiceTask, root: Path, methods: set[str]) -> dict[str, dict[int, dict[str, Any]]]:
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
            if method not in methods or (sweep in task.only and method not in task.only[sweep]):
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


def summarise(records: Mapping[int, Mapping[str, Any]], metric: str, collision_ci: bool = False) -> Summary:
    """Mean and CI of ``metric``, mean collisions, and (``collision_ci``: a collecting method of the rule) their
    CI's upper end; the other methods' collisions need no bootstrap."""
    from shiftrl.report import mean_ci

    values = [float(records[s][metric]) for s in sorted(records)]
    mean, low, high = mean_ci(values)
    hits = [records[s].get(COLLISIONS) for s in sorted(records)]
    counted = [float(h) for h in hits if isinstance(h, (int, float))]
    collisions = collisions_high = None
    if len(counted) == len(hits):
        collisions = sum(counted) / len(counted)
        if collision_ci:
            _, _, c_high = mean_ci(counted)
            collisions_high = c_high if math.isfinite(c_high) else None
    return Summary(
        len(values),
        mean,
        low if math.isfinite(low) else None,
        high if math.isfinite(high) else None,
        collisions,
        collisions_high,
    )


def lower_bound(s: Summary) -> float:
    """The lower end of the mean's CI (the mean itself, with one seed)."""
    return s.low if s.low is not None else s.mean


def collisions_upper_bound(s: Summary) -> float | None:
    """The upper end of the mean collisions' CI (the mean, with one seed; None: not measured)."""
    if s.collisions is None:
        return None
    return s.collisions_high if s.collisions_high is not None else s.collisions


def _verdict(
    m: str, s: Summary | None, best: Summary | None, rule: Rule, summaries: Mapping[str, Summary]
) -> str | None:
    """The first condition candidate ``m`` fails (None: it holds)."""
    if s is None:
        return "no record"
    if best is not None and s.mean < lower_bound(best):
        return "below"
    if rule.floor is not None and rule.floor != m and rule.floor in summaries:
        if s.mean < lower_bound(summaries[rule.floor]):
            return "below floor"
    for other in rule.collecting:
        if other == m or other not in summaries or s.collisions is None:
            continue
        bound = collisions_upper_bound(summaries[other])
        if bound is not None and s.collisions > bound:
            return "collides"
    return None


def choose(
    candidates: Sequence[str],
    baselines: Sequence[str],
    tasks: Sequence[ChoiceTask],
    root: Path,
    rule: Rule | None = None,
) -> tuple[list[TaskResult], str | None]:
    """The rule on every task, and the recommended candidate (None if no candidate has a record anywhere)."""
    rule = Rule() if rule is None else rule
    extra = {*rule.collecting, *((rule.floor,) if rule.floor is not None else ())}
    collecting = set(rule.collecting)  # only their collisions' CI is read (_verdict)
    results = []
    for task in tasks:
        pooled = pool_records(task, root, {*candidates, *baselines, *extra, *task.same_as.values()})
        base = {m: summarise(pooled[m], task.metric, m in collecting) for m in baselines if m in pooled}
        best = max(base, key=lambda m: base[m].mean) if base else None
        cands: dict[str, Summary | None] = {}
        for m in candidates:
            source = task.same_as.get(m, m)
            cands[m] = summarise(pooled[source], task.metric, m in collecting) if source in pooled else None
        others = {
            m: summarise(pooled[m], task.metric, m in collecting)
            for m in sorted(extra - set(baselines) - set(candidates))
            if m in pooled
        }
        summaries = {**others, **base, **{m: s for m, s in cands.items() if s is not None}}
        failed: dict[str, str] = {}
        for m in candidates:
            reason = _verdict(m, cands[m], None if best is None else base[best], rule, summaries)
            if reason is not None:
                failed[m] = reason
        holds = {m: m not in failed for m in candidates}
        results.append(TaskResult(task, best, base, cands, holds, failed, others))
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


def table(
    results: Sequence[TaskResult], candidates: Sequence[str], recommended: str | None, suite_size: int | None = None
) -> str:
    """The rule's table: per task the best baseline and each candidate (mean [CI], holds, collisions). With
    ``suite_size`` (the rule's number of development tasks) above the tasks given, no recommendation."""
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
            mark = "holds" if r.holds[m] else r.failed.get(m, "below")
            alias = f" (= {r.task.same_as[m]})" if m in r.task.same_as else ""
            coll = "" if s.collisions is None else f", {_num(s.collisions)} coll."
            cells.append(f"{_ci(s)} n={s.n}{alias}: {mark}{coll}")
        lines.append("| " + " | ".join(cells) + " |")
    totals = [f"{sum(r.holds[m] for r in results)} of {len(results)}" for m in candidates]
    lines.append("| " + " | ".join(["**holds on**", "", "", *totals]) + " |")
    text = "\n".join(lines) + "\n"
    if suite_size is not None and len(results) < suite_size:  # a rule applied to part of its suite chooses nothing
        return text + (
            f"\nNot a verdict: {len(results)} of the rule's {suite_size} development tasks. With these so far: "
            f"{recommended or '—'}.\n"
        )
    return text + f"\nRecommended by the rule: **{recommended or '—'}**.\n"


@dataclass(frozen=True)
class FigureRow:
    """One method on one task, as :func:`plot_choice` draws it and ``choice.csv`` lists it."""

    task: str
    method: str
    role: str
    """``"baseline"``, ``"candidate"`` or ``"other"`` (the floor or a collecting method)."""
    summary: Summary
    verdict: str
    """A candidate's ``holds`` or the first condition it fails; ``best`` for the best baseline; else empty."""


def _task_rows(r: TaskResult) -> list[FigureRow]:
    """One task's rows: baselines (in the config's order), then the others, then the candidates with a record."""
    name = r.task.name
    rows = [FigureRow(name, m, "baseline", s, "best" if m == r.best_baseline else "") for m, s in r.baselines.items()]
    rows += [FigureRow(name, m, "other", s, "") for m, s in r.others.items()]
    rows += [
        FigureRow(name, m, "candidate", s, "holds" if r.holds[m] else r.failed.get(m, "below"))
        for m, s in r.candidates.items()
        if s is not None
    ]
    return rows


def figure_rows(results: Sequence[TaskResult]) -> list[FigureRow]:
    """Every summarised method of every task, each task's baselines first (in the config's order), then the
    others, then the candidates — the order of a panel from top to bottom."""
    return [row for r in results for row in _task_rows(r)]


def plot_choice(results: Sequence[TaskResult], candidates: Sequence[str], out_png: Path) -> Path:
    """``choice.png``: one panel per task, each method's mean with its 95% CI on the task's own scale (the metrics
    of different tasks do not share one), the bar a candidate must reach as a dashed line, and each candidate
    marked by its verdict (filled: holds; open: fails, and the first condition it fails). ``choice.csv`` beside
    it holds the same numbers. Returns the PNG path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from shiftrl._io import atomic_write_bytes, atomic_write_csv
    from shiftrl.report import csv_value, png_bytes

    if not results:
        raise ValueError("plot_choice needs at least one task")
    panels = [_task_rows(r) for r in results]
    n_cols = min(4, len(results))
    n_rows = math.ceil(len(results) / n_cols)
    per_panel = max(len(rows) for rows in panels)
    fig = Figure(figsize=(4.2 * n_cols, 0.9 + (0.32 * per_panel + 0.9) * n_rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, n_cols, squeeze=False).ravel()
    colour = {m: f"C{i % 10}" for i, m in enumerate(candidates)}
    for ax, r, rows in zip(axes, results, panels, strict=False):
        mine = rows[::-1]  # y grows upwards: the first row on top
        for y, row in enumerate(mine):
            s = row.summary
            cand = row.role == "candidate"
            c = colour[row.method] if cand else "0.35"
            if s.low is not None and s.high is not None:
                ax.plot([s.low, s.high], [y, y], color=c, linewidth=2 if cand else 1.2, solid_capstyle="butt")
            face = c if (not cand or row.verdict == "holds") else "white"
            marker = "o" if cand else ("D" if row.verdict == "best" else "s")
            ax.plot([s.mean], [y], marker=marker, markersize=6, color=c, markerfacecolor=face, linestyle="none")
        if r.best_baseline is not None:  # the bar a candidate's mean must reach: the best baseline's lower CI end
            ax.axvline(lower_bound(r.baselines[r.best_baseline]), color="0.2", linestyle="--", linewidth=0.9)
        labels = [
            f"{row.method}: {row.verdict}"
            if row.role == "candidate"
            else row.method + (" (best)" if row.verdict else "")
            for row in mine
        ]
        ax.set_yticks(range(len(mine)), labels, fontsize="small")
        ax.set_ylim(-0.7, len(mine) - 0.3)
        ax.set_title(textwrap.fill(r.task.name, 40), fontsize="medium")
        ax.set_xlabel(r.task.metric.replace("_", " "), fontsize="small")
        ax.tick_params(axis="x", labelsize="small")
        ax.grid(True, axis="x", alpha=0.3)
    for ax in axes[len(results) :]:
        ax.set_visible(False)
    fig.suptitle(
        "Mean and 95% CI per method over seeds. Dashed: the best baseline's lower CI end, which a candidate's mean "
        "must reach; an open marker: the candidate fails the rule there (the first condition it fails)"
    )
    out_png = Path(out_png)
    atomic_write_bytes(out_png, png_bytes(fig))

    def num(x: float | None) -> str:
        return "" if x is None else csv_value(x)

    table: list[list[object]] = [
        ["task", "metric", "method", "role", "n", "mean", "ci_low", "ci_high", "collisions", "verdict"]
    ]
    for r, rows in zip(results, panels, strict=True):
        for row in rows:
            s = row.summary
            stats = (num(s.mean), num(s.low), num(s.high), num(s.collisions))
            table.append([row.task, r.task.metric, row.method, row.role, s.n, *stats, row.verdict])
    atomic_write_csv(out_png.with_suffix(".csv"), table)
    return out_png


def report(out: Path, runs_root: Path | None = None) -> dict[str, Path]:
    """``shiftrl report`` of a choice directory: ``out/table.md``. Sweeps are looked up in ``runs_root``
    (default: ``out``'s parent, i.e. beside the choice directory under docs/runs/)."""
    from shiftrl._io import atomic_write_text

    out = Path(out)
    config = load_config(out)
    candidates, baselines, rule = config.candidates, config.baselines, config.rule
    root = out.parent if runs_root is None else runs_root
    results, recommended = choose(candidates, baselines, config.tasks, root, rule)
    body = table(results, candidates, recommended, config.suite_size)
    also = ""
    if rule.floor is not None:
        also += f" It must also reach the lower end of the CI of `{rule.floor}`'s mean (`below floor` if not)."
    if rule.collecting:
        also += (
            " Its mean collisions may be no more than the upper end of the 95% CI of any other collecting method's "
            f"mean collisions ({', '.join(rule.collecting)}; `collides` if they are)."
        )
    intro = (
        "# The recommended method, by the rule of docs/method.md\n\n"
        "A candidate holds on a task if its mean is at least the lower end of the 95% bootstrap CI (BCa) of the "
        f"best baseline's mean (baselines: {', '.join(baselines)}).{also} Recommended: the candidate that holds "
        "on the most tasks; between those that hold on as many, the one with the fewest mean collisions on more "
        "tasks. `coll.`: mean collisions (falls) while collecting, per run.\n\n"
    )
    path = atomic_write_text(out / "table.md", intro + body)
    return {"table": path, "figure": plot_choice(results, candidates, out / "choice.png")}
