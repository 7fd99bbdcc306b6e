"""One setting's default chosen between its variants by a stated rule: ``shiftrl report docs/runs/<dir>``.

A *variant choice directory* holds no runs of its own, like a choice directory (:mod:`shiftrl.experiments.choice`).
Its ``config.json`` names a setting (a config key every method reads, such as ``transfer.target_ratio``), the
variants compared (the first is the incumbent, today's default), the methods whose results the setting changes, and
per development task the sweep directories (siblings of this directory) that hold each variant's records. The
report applies the rule and writes ``table.md`` and ``variants.png`` (each method's mean and CI under every variant,
side by side):

* in each (task, method) cell a variant **loses** if its mean ``metric`` is below the lower end of the 95% bootstrap
  CI of another variant's mean, or **collides** if its mean collisions exceed the upper end of another variant's
  CI of mean collisions (a cell is lost once, by the first condition it fails);
* the chosen variant loses the fewest cells; between variants that lose as few, the incumbent, then the first
  listed.

A cell where a variant has no record counts as lost by that variant (``no record``), so a variant cannot win by
having been run on fewer tasks. The table gives no verdict while any variant lacks a record or has fewer seeds in
a cell than its sweeps' ``config.json`` plan (``n=2 of 5``): partial sweeps can be committed as they run.

``config.json``::

    {"sweep": {"experiment": "variant_choice"},
     "setting": "transfer.target_ratio", "variants": ["0.5", "null"],   # the first: the incumbent
     "methods": ["darc", "ours"],
     "tasks": [{"name": "MountainCar", "sweeps": {"0.5": ["mc"], "null": ["mc_union"]},
                "metric": "final_score"}]}                               # optional (default final_score)
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shiftrl.experiments.choice import (
    ChoiceTask,
    Summary,
    collisions_upper_bound,
    lower_bound,
    pool_records,
    required_field,
    summarise,
)

__all__ = [
    "Cell",
    "VariantChoice",
    "VariantTask",
    "cell_verdicts",
    "choose_variant",
    "load_variant_choice",
    "planned_seeds",
    "report",
]


@dataclass(frozen=True)
class VariantTask:
    """One development task: per variant, the sweep directories whose records it pools."""

    name: str
    sweeps: Mapping[str, tuple[str, ...]]
    metric: str = "final_score"


@dataclass(frozen=True)
class VariantChoice:
    """The setting, its variants (the first is the incumbent), the methods compared and the tasks."""

    setting: str
    variants: tuple[str, ...]
    methods: tuple[str, ...]
    tasks: tuple[VariantTask, ...]


def load_variant_choice(out: Path) -> VariantChoice:
    """The variant choice of the directory ``out`` (``out/config.json``), checked field by field."""
    path = Path(out) / "config.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    setting = str(required_field(data, "setting", str, str(path)))
    variants = tuple(str(v) for v in required_field(data, "variants", list, str(path)))
    methods = tuple(str(m) for m in required_field(data, "methods", list, str(path)))
    if len(variants) < 2 or len(set(variants)) != len(variants):
        raise ValueError(f"{path}.variants: expected at least two distinct variants, got {list(variants)}")
    if not methods:
        raise ValueError(f"{path}.methods: expected at least one method")
    tasks = []
    for i, raw in enumerate(required_field(data, "tasks", list, str(path))):
        where = f"{path}: tasks[{i}]"
        sweeps = required_field(raw, "sweeps", dict, where)
        if set(sweeps) != set(variants):
            raise ValueError(f"{where}.sweeps: expected one entry per variant {list(variants)}, got {list(sweeps)}")
        tasks.append(
            VariantTask(
                name=str(required_field(raw, "name", str, where)),
                sweeps={v: tuple(str(s) for s in sweeps[v]) for v in variants},
                metric=str(raw.get("metric", "final_score")),
            )
        )
    if not tasks:
        raise ValueError(f"{path}.tasks: expected at least one task")
    return VariantChoice(setting, variants, methods, tuple(tasks))


def cell_verdicts(summaries: Mapping[str, Summary | None]) -> dict[str, str | None]:
    """Per variant, the first condition it fails in one (task, method) cell: ``no record``, ``loses`` (its mean is
    below another variant's lower CI bound), ``collides`` (its mean collisions are above another variant's upper CI
    bound); None where it fails none."""
    out: dict[str, str | None] = {}
    for v, s in summaries.items():
        others = [o for w, o in summaries.items() if w != v and o is not None]
        if s is None:
            out[v] = "no record"
        elif any(s.mean < lower_bound(o) for o in others):
            out[v] = "loses"
        elif s.collisions is not None and any(
            (bound := collisions_upper_bound(o)) is not None and s.collisions > bound for o in others
        ):
            out[v] = "collides"
        else:
            out[v] = None
    return out


@dataclass(frozen=True)
class Cell:
    """One (task, method) cell: each variant's summary and verdict."""

    task: str
    method: str
    metric: str
    summaries: Mapping[str, Summary | None]
    verdicts: Mapping[str, str | None]
    planned: Mapping[str, int | None] | None = None
    """Per variant, the seeds its sweeps plan for this method (their ``config.json``); None where none says."""

    def partial(self, variant: str) -> bool:
        """Whether ``variant`` has records here but fewer seeds than its sweeps plan (a sweep under way)."""
        s, n = self.summaries[variant], (self.planned or {}).get(variant)
        return s is not None and n is not None and s.n < n


def planned_seeds(directories: Sequence[Path], method: str) -> int | None:
    """The seeds the sweeps in ``directories`` plan for ``method`` together (``sweep.methods`` and ``sweep.seeds``
    of each ``config.json``), or None if none of them names it: a sweep under way has fewer records than this."""
    seeds: set[int] = set()
    for directory in directories:
        path = directory / "config.json"
        if not path.is_file():
            continue
        sweep = json.loads(path.read_text(encoding="utf-8")).get("sweep", {})
        if method in sweep.get("methods", ()):
            seeds.update(int(s) for s in sweep.get("seeds", ()))
    return len(seeds) or None


def choose_variant(choice: VariantChoice, root: Path) -> tuple[list[Cell], dict[str, int], str]:
    """Every cell's verdicts, the cells each variant loses, and the chosen variant (fewest lost; ties: the
    incumbent, then the first listed)."""
    cells = []
    for task in choice.tasks:
        pooled = {
            v: pool_records(ChoiceTask(task.name, task.sweeps[v], task.metric), root, set(choice.methods))
            for v in choice.variants
        }
        for m in choice.methods:
            summaries = {
                v: summarise(pooled[v][m], task.metric, collision_ci=True) if m in pooled[v] else None
                for v in choice.variants
            }
            planned = {v: planned_seeds([root / d for d in task.sweeps[v]], m) for v in choice.variants}
            cells.append(Cell(task.name, m, task.metric, summaries, cell_verdicts(summaries), planned))
    lost = {v: sum(c.verdicts[v] is not None for c in cells) for v in choice.variants}
    fewest = min(lost.values())
    chosen = next(v for v in choice.variants if lost[v] == fewest)  # the incumbent comes first
    return cells, lost, chosen


def table(choice: VariantChoice, cells: Sequence[Cell], lost: Mapping[str, int], chosen: str) -> str:
    """Per (task, method): each variant's mean [CI], n, collisions and verdict; then the cells each one loses."""
    from shiftrl.report import format_ci, format_numbers

    header = ["task", "method", *(f"{choice.setting} = {v}" for v in choice.variants)]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * len(choice.variants)) + "|"]
    for c in cells:
        row = [c.task, c.method]
        for v in choice.variants:
            s = c.summaries[v]
            if s is None:
                row.append("no record")
                continue
            coll = "" if s.collisions is None else f", {format_numbers(s.collisions)[0]} coll."
            mark = c.verdicts[v]
            n = f"n={s.n} of {(c.planned or {})[v]}" if c.partial(v) else f"n={s.n}"
            row.append(f"{format_ci(s.mean, s.low, s.high)} {n}{coll}" + (f": **{mark}**" if mark else ""))
        lines.append("| " + " | ".join(row) + " |")
    lines.append(
        "| " + " | ".join(["**cells lost**", "", *(f"{lost[v]} of {len(cells)}" for v in choice.variants)]) + " |"
    )
    verdict = f"Chosen by the rule: **{choice.setting} = {chosen}**."
    missing = sum(s is None for c in cells for s in c.summaries.values())
    partial = sum(c.partial(v) for c in cells for v in choice.variants)
    if missing or partial:  # a rule whose runs are under way: say so where the verdict stands
        pairs = len(cells) * len(choice.variants)
        why = [f"{missing} of {pairs} (cell, variant) pairs have no record"] if missing else []
        more = f"{partial} more" if missing else f"{partial} of {pairs} (cell, variant) pairs"
        why += [f"{more} have fewer seeds than their sweeps plan"] if partial else []
        verdict = f"Not a verdict yet: {' and '.join(why)}. With the records so far: {choice.setting} = {chosen}."
    return "\n".join(lines) + f"\n\n{verdict}\n"


def plot(choice: VariantChoice, cells: Sequence[Cell], out_png: Path) -> Path:
    """One panel per task: each method's mean and 95% CI under every variant, side by side (a lost cell's marker
    hollow). Written atomically; returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from shiftrl._io import atomic_write_bytes
    from shiftrl.report import png_bytes

    tasks = list(dict.fromkeys(c.task for c in cells))
    fig = Figure(figsize=(3.6 * len(tasks), 0.45 * len(choice.methods) + 1.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(tasks), squeeze=False, sharey=True)[0]
    offsets = np.linspace(-0.2, 0.2, len(choice.variants))
    for ax, task in zip(axes, tasks, strict=True):
        rows = [c for c in cells if c.task == task]
        for row, cell in enumerate(rows):
            for j, variant in enumerate(choice.variants):
                s = cell.summaries[variant]
                if s is None:
                    continue
                y = row + offsets[j]
                ax.plot([lower_bound(s), s.mean if s.high is None else s.high], [y, y], color=f"C{j}", linewidth=1.5)
                lost = cell.verdicts[variant] is not None
                ax.plot(s.mean, y, "o", color=f"C{j}", markerfacecolor="white" if lost else f"C{j}", markersize=5)
        ax.set_title(task, fontsize="medium")
        ax.set_xlabel(rows[0].metric.replace("_", " "))
        ax.grid(True, axis="x", alpha=0.3)
    axes[0].set_yticks(range(len(choice.methods)), list(choice.methods))
    axes[0].invert_yaxis()
    for j, variant in enumerate(choice.variants):  # legend entries of their own: a row's marker may be hollow
        axes[0].plot([], [], "o-", color=f"C{j}", markersize=5, label=f"{choice.setting} = {variant}")
    axes[0].legend(loc="best", fontsize="small")
    fig.suptitle("mean and 95% CI; hollow: the cell is lost", fontsize="small")
    atomic_write_bytes(out_png, png_bytes(fig))
    return out_png


def report(out: Path, runs_root: Path | None = None) -> dict[str, Path]:
    """``shiftrl report`` of a variant choice directory: ``out/table.md``. Sweeps are looked up in ``runs_root``
    (default: ``out``'s parent, beside the directory under docs/runs/)."""
    from shiftrl._io import atomic_write_text

    out = Path(out)
    choice = load_variant_choice(out)
    root = out.parent if runs_root is None else runs_root
    cells, lost, chosen = choose_variant(choice, root)
    intro = (
        f"# `{choice.setting}`: the default chosen between {', '.join(choice.variants)} by a stated rule\n\n"
        "In each (task, method) cell a variant **loses** if its mean is below the lower end of the 95% bootstrap "
        "CI (BCa) of another variant's mean, and **collides** if its mean collisions are above the upper end of "
        "another variant's CI of mean collisions. The chosen variant loses the fewest cells; a tie keeps the "
        f"incumbent ({choice.variants[0]}). `coll.`: mean collisions (falls) while collecting, per run.\n\n"
    )
    path = atomic_write_text(out / "table.md", intro + table(choice, cells, lost, chosen))
    return {"table": path, "figure": plot(choice, cells, out / "variants.png")}
