"""What the gridworld and highway sweeps share: preset resolution, the (method × seed) grid, reports."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shiftrl.config import apply_overrides, load_overrides_toml, merge, parse_override, to_dict
from shiftrl.experiments.runner import RunSpec, run_sweep

__all__ = [
    "ABSENT",
    "Difference",
    "Experiment",
    "presets_of",
    "rebuild_report",
    "record_differences",
    "record_mismatch",
    "record_scores",
    "register_experiment",
    "rerun",
    "run_experiment",
]


@dataclass(frozen=True)
class Experiment:
    """An experiment's parts: presets, the run function and its report."""

    name: str
    presets: Mapping[str, Any]
    """Preset name → frozen config (with a ``with_method`` method and a ``method`` property)."""
    run_fn: Callable[..., dict[str, Any]]
    """Module-level ``run_fn(config, seed[, progress]) -> record``."""
    report: Callable[[Path], dict[str, Path]]
    """Rebuild ``table.md`` and the figures of a sweep directory."""
    check: Callable[[Any], None] | None = None
    """``check(config)`` raises ``ValueError`` for a run config that cannot run, before any run of a sweep starts."""


_EXPERIMENTS: dict[str, str] = {
    "gridworld": "shiftrl.experiments.gridworld",
    "highway": "shiftrl.experiments.highway",
    "highway-budget": "shiftrl.experiments.highway_budget",
    "transfer": "shiftrl.experiments.custom",
    "mujoco": "shiftrl.experiments.mujoco",
    "mujoco-budget": "shiftrl.experiments.mujoco_budget",
}


def register_experiment(name: str, module: str) -> None:
    """Make ``name`` known to :func:`presets_of` / :func:`rebuild_report` (module exposes ``EXPERIMENT``)."""
    _EXPERIMENTS[name] = module


def _experiment(name: str) -> Experiment:
    import importlib

    if name not in _EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r} (valid: {', '.join(_EXPERIMENTS)})")
    exp: Experiment = importlib.import_module(_EXPERIMENTS[name]).EXPERIMENT
    return exp


def presets_of(name: str) -> Mapping[str, Any]:
    """The presets of experiment ``name``."""
    return _experiment(name).presets


_BUDGET_FIELDS = ("transfer.initial_learner_steps", "transfer.learner_steps_per_iteration")


def _keys(tree: Mapping[str, Any], prefix: str = "") -> list[str]:
    out: list[str] = []
    for name, value in tree.items():
        out += _keys(value, f"{prefix}{name}.") if isinstance(value, Mapping) else [f"{prefix}{name}"]
    return out


def _check_budget_keys(
    config: Any, overrides: Sequence[str], config_file: str | Path | None, file_tree: Mapping[str, Any]
) -> None:
    """A learner step budget the runs would not read is an error, not a silent no-op: at ``learner_steps_from =
    "horizon"`` (the default) the step counts come from the data. ``file_tree`` is ``config_file``'s overrides,
    read once by the caller."""
    transfer = getattr(config, "transfer", None)
    if transfer is None or getattr(transfer, "learner_steps_from", "budget") == "budget":
        return
    named = [(key, f"--set {key}") for key, _ in map(parse_override, overrides)]
    if config_file is not None:
        named += [(key, f"{config_file}: {key}") for key in _keys(file_tree)]
    for key, where in named:
        if key in _BUDGET_FIELDS:
            raise ValueError(
                f"{where}: read only at transfer.learner_steps_from=budget, and this config's is "
                f"{transfer.learner_steps_from!r} (the default: the step counts follow from the data); "
                "add --set transfer.learner_steps_from=budget to use a fixed budget"
            )


_GRID_KEYS = ("methods", "seeds", "overrides")
"""Sweep-config keys that may differ between calls of one sweep: the grid asked for, and how its config was typed."""


def _planned_grid(
    out: Path, sweep: Mapping[str, Any], methods: Sequence[str], seeds: Sequence[int]
) -> tuple[list[str], list[int], set[str]]:
    """``(methods, seeds, run ids)`` that ``out/config.json`` already plans for this sweep, this call's methods and
    seeds appended (the run ids: the earlier plan's only; empty when there is none to keep).

    Why: a resume that names fewer methods or seeds (say, a few seeds of one method) used to rewrite the plan to
    them, and ``shiftrl report`` then left the directory's other finished runs out of its table. The plans are
    merged only when the earlier sweep is this one (same experiment, preset, grid parameters and resolved
    config, ``sweep``); otherwise this call's plan replaces it, with one line on stderr saying why.
    """
    mine: tuple[list[str], list[int], set[str]] = (list(methods), list(seeds), set())
    path = out / "config.json"
    try:
        text = json.loads(path.read_text(encoding="utf-8"))
        earlier, runs = text.get("sweep"), {str(r["run_id"]) for r in text.get("runs", [])}
    except (OSError, ValueError, AttributeError, KeyError, TypeError):
        return mine  # no plan yet, or not a readable one: the runner writes this call's
    if not isinstance(earlier, dict):
        return mine
    rest = {k: v for k, v in earlier.items() if k not in _GRID_KEYS}
    now = json.loads(json.dumps(dict(sweep)))  # as the file holds it: tuples are lists there
    if rest != now:
        differences, added = record_differences(rest, now)
        where = differences[0].path if differences else (added[0] if added else "?")
        print(
            f"{path}: its plan of {len(runs)} runs is replaced by this call's: the sweep differs at {where.rstrip('.')}",
            file=sys.stderr,
            flush=True,
        )
        return mine
    old_methods, old_seeds = earlier.get("methods"), earlier.get("seeds")
    if not (isinstance(old_methods, list) and isinstance(old_seeds, list)):
        return mine
    planned_methods = [str(m) for m in old_methods] + [m for m in methods if m not in old_methods]
    planned_seeds = [int(x) for x in old_seeds] + [x for x in seeds if x not in old_seeds]
    return planned_methods, planned_seeds, runs


def run_experiment(
    exp: Experiment,
    *,
    preset: str,
    methods: Sequence[str],
    seeds: Sequence[int],
    out: Path,
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    overrides: Sequence[str] = (),
    config_file: Path | None = None,
    quiet: bool = False,
    base: Any = None,
    tensorboard: Path | None = None,
    expand: Callable[[Any, Sequence[str], Sequence[int]], list[RunSpec]] | None = None,
    sweep_extra: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Resolve the preset (TOML file, then ``--set`` overrides), run every method × seed, write the report.

    The same resolved config — data, budgets, learner, classifier and graph — is used for every method; only
    ``transfer.method`` differs between runs of a sweep. With ``tensorboard``, every run's per-iteration metrics
    are also written there as TensorBoard scalars, as each run finishes (resumed runs: at the end). ``expand``
    (``expand(config, methods, seeds) -> specs``) replaces the method × seed grid, e.g. by a grid over budgets;
    ``sweep_extra`` adds its parameters to the sweep config.
    """
    if preset not in exp.presets:
        raise ValueError(f"--preset: unknown preset {preset!r} (valid: {', '.join(exp.presets)})")
    if tensorboard is not None:
        from shiftrl.experiments import tensorboard as tb

        tb.check_tensorboard()
    # config.resolve's pipeline, with the TOML tree kept for the budget-key check instead of read a second time
    file_tree = load_overrides_toml(config_file) if config_file is not None else {}
    config = apply_overrides(merge(base if base is not None else exp.presets[preset], file_tree), overrides)
    _check_budget_keys(config, overrides, config_file, file_tree)
    same_sweep = {"experiment": exp.name, "preset": preset, **dict(sweep_extra or {}), "config": to_dict(config)}
    planned_methods, planned_seeds, earlier_runs = _planned_grid(out, same_sweep, methods, seeds)

    def grid(ms: Sequence[str], ss: Sequence[int]) -> list[RunSpec]:
        if expand is not None:
            return expand(config, ms, ss)
        return [RunSpec(config=config.with_method(m), seed=s) for m in ms for s in ss]

    specs, computed = grid(methods, seeds), None
    if earlier_runs:  # this sweep's earlier runs stay planned beside this call's (in grid order), not recomputed
        computed = {spec.run_id for spec in specs}
        specs = [s for s in grid(planned_methods, planned_seeds) if s.run_id in computed or s.run_id in earlier_runs]
    if exp.check is not None:
        for spec in specs:
            try:
                exp.check(spec.config)
            except ValueError as exc:  # name the method: the default --methods may hold one the user did not type
                raise ValueError(f"method {spec.config.method!r} cannot run here: {exc}") from None
    sweep_config = {
        "experiment": exp.name,
        "preset": preset,
        **dict(sweep_extra or {}),
        "methods": planned_methods,
        "seeds": planned_seeds,
        "overrides": list(overrides),
        "config": same_sweep["config"],
    }
    logged: set[str] = set()

    def log_run(spec: RunSpec, record: dict[str, Any]) -> None:
        if tensorboard is not None:
            tb.write_run(tensorboard, record)
            logged.add(spec.run_id)

    records = run_sweep(
        exp.run_fn,
        specs,
        out,
        backend=backend,
        address=address,
        workers=workers,
        sweep_config=sweep_config,
        quiet=quiet,
        on_record=log_run if tensorboard is not None else None,
        compute=computed,
    )
    if tensorboard is not None:
        for record in records:
            if record["run_id"] not in logged:
                tb.write_run(tensorboard, record)
    written = exp.report(out)
    table = written.get("table")
    if table is not None and not quiet:
        print(Path(table).read_text(encoding="utf-8"))
    return records


def rebuild_report(out: Path, runs_root: Path | None = None) -> dict[str, Path]:
    """``shiftrl report OUT``: find the sweep's experiment in ``OUT/config.json`` and rebuild its report.

    ``runs_root``: where a rule's directory (``choice``, ``variant_choice``) finds the sweeps it reads (default:
    beside ``OUT``); the other experiments read their own runs only.
    """
    path = out / "config.json"
    try:
        sweep = json.loads(path.read_text(encoding="utf-8")).get("sweep") or {}
    except FileNotFoundError:
        raise ValueError(f"{path}: missing — is {out} a shiftrl sweep directory?") from None
    except (ValueError, AttributeError) as exc:
        raise ValueError(f"{path}: not a readable sweep config ({exc})") from None
    name = sweep.get("experiment") if isinstance(sweep, dict) else None
    if not isinstance(name, str):
        raise ValueError(f"{path}: no 'experiment' recorded in the sweep config")
    if name == "choice":  # no runs of its own: the recommended method's rule on other sweeps' records
        from shiftrl.experiments.choice import report

        return report(out, runs_root)
    if name == "variant_choice":  # no runs of its own: one setting's default chosen between variants' sweeps
        from shiftrl.experiments import variant_choice

        return variant_choice.report(out, runs_root)
    if name == "learner_quality":  # bench/learner_quality.py's records: learners on source data, no sweep spec
        from shiftrl.experiments import learner_quality

        return learner_quality.report(out)
    return _experiment(name).report(out)


def rerun(run_file: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``shiftrl rerun RUN_FILE``: run one finished run again from its own file; return (stored, fresh) records.

    The run file (``OUT/runs/<run_id>.json``) holds the run's full resolved config and seed; the experiment is
    the one named in ``OUT/config.json``. The config is rebuilt from the file, not from today's presets, so a
    committed record stays reproducible after defaults change.
    """
    from shiftrl.config import from_dict
    from shiftrl.experiments.runner import execute_run
    from shiftrl.report import read_run_file

    run_file = Path(run_file)
    payload, reason = read_run_file(run_file)
    if payload is None:
        raise ValueError(f"{run_file}: {reason}")
    sweep_path = run_file.parent.parent / "config.json"
    try:
        name = json.loads(sweep_path.read_text(encoding="utf-8"))["sweep"]["experiment"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{sweep_path}: no sweep config naming the experiment ({exc})") from None
    exp = _experiment(str(name))
    cls = type(next(iter(exp.presets.values())))
    config = from_dict(cls, payload["config"])
    result = execute_run(exp.run_fn, config, int(payload["seed"]), str(payload["run_id"]))
    if not result["ok"]:
        raise RuntimeError(f"{run_file}: the rerun failed: {result['error']}")
    return dict(payload["record"]), dict(result["record"])


class _Absent:
    """The value of a key or list entry that one of two compared records does not have."""

    def __repr__(self) -> str:
        return "(absent)"


ABSENT: Any = _Absent()
"""``Difference.stored`` / ``.fresh`` where that record has no value at the path."""


@dataclass(frozen=True)
class Difference:
    """One field in which a fresh record differs from the stored one."""

    path: str
    """Key path, list indices included: ``final_score``, ``iterations.3.collisions``."""
    stored: Any
    """The stored value (:data:`ABSENT` if the stored record has none there)."""
    fresh: Any
    """The fresh value (:data:`ABSENT` if the fresh record has none there)."""


def record_differences(stored: Any, fresh: Any) -> tuple[list[Difference], list[str]]:
    """Compare a stored record with a fresh one: ``(every differing field, keys only the fresh has)``.

    Every value of ``stored`` must be equal in ``fresh`` (recursively, lists element by element, values as their
    JSON text, so 1 and 1.0 differ as they would in the file); keys that only ``fresh`` has — metrics added to
    the record since the stored one was written — are listed (list indices as ``*``), not differences. List
    entries beyond the shorter list are differences with :data:`ABSENT` on the side that lacks them.
    """
    differences: list[Difference] = []
    added: set[str] = set()
    _compare(stored, fresh, "", differences, added)
    return differences, sorted(added)


def _compare(stored: Any, fresh: Any, path: str, differences: list[Difference], added: set[str]) -> None:
    if isinstance(stored, dict) and isinstance(fresh, dict):
        added.update(f"{path}{k}" for k in fresh if k not in stored)
        for key, value in stored.items():
            _compare(value, fresh[key] if key in fresh else ABSENT, f"{path}{key}.", differences, added)
        return
    if isinstance(stored, list) and isinstance(fresh, list):
        for i in range(max(len(stored), len(fresh))):
            more: set[str] = set()
            a = stored[i] if i < len(stored) else ABSENT
            b = fresh[i] if i < len(fresh) else ABSENT
            _compare(a, b, f"{path}{i}.", differences, more)
            # One entry per added key, not per row: every iteration row gains the same new metric.
            added.update(m.replace(f"{path}{i}.", f"{path}*.", 1) for m in more)
        return
    if stored is ABSENT or fresh is ABSENT or json.dumps(stored) != json.dumps(fresh):
        differences.append(Difference(path.rstrip(".") or "(value)", stored, fresh))


def record_mismatch(stored: Any, fresh: Any) -> tuple[str | None, list[str]]:
    """``(first differing key path or None, keys only the fresh has)``: :func:`record_differences`, first only."""
    differences, added = record_differences(stored, fresh)
    return (differences[0].path if differences else None), added


def record_scores(record: Mapping[str, Any]) -> dict[str, Any]:
    """A record's scores: ``{"final_score": ..., "eval_return": [one per iteration]}`` (None where missing).

    The rest of a record (collisions, diagnostics) can differ while the policy's evaluations do not; comparing
    these says which of the two a mismatch is.
    """
    rows = record.get("iterations")
    returns = [r.get("eval_return") if isinstance(r, dict) else None for r in rows] if isinstance(rows, list) else None
    return {"final_score": record.get("final_score"), "eval_return": returns}
