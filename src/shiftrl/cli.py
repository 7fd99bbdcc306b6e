"""The ``shiftrl`` command line: ``gridworld``, ``highway``, ``report`` and ``config`` verbs.

Errors a user can fix (bad values, bad files, bad layouts) print one line and exit with status 2 — no traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

__all__ = ["app", "main"]

app = typer.Typer(
    name="shiftrl",
    help=(
        "Offline RL transfer under a large dynamics shift: reward-corrected source data (DARC-style Δr) plus a "
        "source-informed transition graph that collects a small target budget safely."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


class UserError(Exception):
    """A problem with the user's input: reported as one line, exit status 2."""


def _fail(message: str) -> None:
    typer.echo(f"shiftrl: error: {message}", err=True)
    raise typer.Exit(2)


def _split(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",")]
    if not text.strip() or any(not t for t in items):
        raise UserError(f"--{what}: expected a comma-separated list, got {text!r}")
    if len(set(items)) != len(items):
        raise UserError(f"--{what}: duplicate entries in {text!r}")
    return items


def _seeds(text: str) -> list[int]:
    out = []
    for item in _split(text, "seeds"):
        if not item.isdigit():
            raise UserError(f"--seeds: expected non-negative integers, got {item!r} in {text!r}")
        out.append(int(item))
    return out


def _budgets(text: str) -> list[int]:
    out = []
    for item in _split(text, "budgets"):
        if not item.isdigit() or int(item) == 0:
            raise UserError(f"--budgets: expected positive integers, got {item!r} in {text!r}")
        out.append(int(item))
    return out


def _methods(text: str) -> list[str]:
    from shiftrl.transfer import METHODS

    methods = _split(text, "methods")
    for m in methods:
        if m not in METHODS:
            raise UserError(f"--methods: unknown method {m!r} (valid: {', '.join(METHODS)})")
    return methods


def _backend(value: str) -> str:
    if value not in ("local", "ray", "inline"):
        raise UserError(f"--backend: expected local, ray or inline, got {value!r}")
    return value


def _sweep_options(
    preset: str,
    methods: str,
    seeds: str,
    out: Path,
    backend: str,
    address: str | None,
    workers: int | None,
    overrides: list[str] | None,
    config_file: Path | None,
    quiet: bool,
) -> dict[str, Any]:
    """The options every experiment sweep takes, parsed and checked."""
    return {
        "preset": preset,
        "methods": _methods(methods),
        "seeds": _seeds(seeds),
        "out": out,
        "backend": _backend(backend),
        "address": address,
        "workers": workers,
        "overrides": overrides or [],
        "config_file": config_file,
        "quiet": quiet,
    }


def _run_guarded(fn: Any, *args: Any, **kwargs: Any) -> Any:
    """Call ``fn``; user-facing errors become one line and exit status 2."""
    try:
        return fn(*args, **kwargs)
    except UserError as exc:
        _fail(str(exc))
    except (ValueError, TypeError, KeyError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        _fail(f"{msg}")
    except Exception as exc:
        from shiftrl.experiments.runner import SweepError

        if not isinstance(exc, SweepError):
            raise
        # Some runs failed: everything else is saved; say which, point at the tracebacks, no traceback here.
        typer.echo(f"shiftrl: {exc}", err=True)
        raise typer.Exit(1) from None
    except KeyboardInterrupt:
        typer.echo("shiftrl: interrupted; finished runs are saved, rerun the same command to resume", err=True)
        raise typer.Exit(130) from None


PresetOpt = Annotated[str, typer.Option(help="Budget preset: paper (the paper's budgets), quick, smoke.")]
MethodsOpt = Annotated[
    str,
    typer.Option(
        help="Comma-separated methods: source, target, darc, ours; the paper's ablations ours-no-intrinsic, "
        "ours-no-filter, ours-no-reward-mod; the bounded method ours-filtered with its ablations darc-filtered, "
        "ours-filtered-no-filter, ours-filtered-eq14, ours-filtered-standardized, ours-filtered-clipped, "
        "ours-filtered-absolute-eta "
        "(docs/method.md)."
    ),
]
SeedsOpt = Annotated[str, typer.Option(help="Comma-separated seeds (non-negative integers).")]
BackendOpt = Annotated[str, typer.Option(help="Where runs execute: local (process pool), ray, inline.")]
AddressOpt = Annotated[str | None, typer.Option(help="Ray cluster address (with --backend ray).")]
WorkersOpt = Annotated[int | None, typer.Option(help="Parallel runs (default: one per core).", min=1)]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override a config field, e.g. --set transfer.iterations=3 (repeatable; see `shiftrl config`).",
    ),
]
ConfigOpt = Annotated[Path | None, typer.Option("--config", help="TOML file of config overrides (before --set).")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Plain log lines instead of a live display.")]


@app.command()
def gridworld(
    layouts: Annotated[str, typer.Option(help="Built-in layout pair: paper, detour, disjoint, maze.")] = "paper",
    source_layout: Annotated[Path | None, typer.Option(help="Source layout file (with --target-layout).")] = None,
    target_layout: Annotated[Path | None, typer.Option(help="Target layout file (with --source-layout).")] = None,
    methods: MethodsOpt = "source,target,darc,ours",
    seeds: SeedsOpt = "0,1,2,3,4",
    preset: PresetOpt = "paper",
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("results/gridworld"),
    backend: BackendOpt = "local",
    address: AddressOpt = None,
    workers: WorkersOpt = None,
    set_: SetOpt = None,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Table 1 of the paper: gridworld source → target transfer, every method on the same data and budgets.

    Writes OUT/results.json (one record per method × seed), OUT/table.md, OUT/curves.png(+.csv) and
    OUT/trajectories.png; finished runs are kept, so rerunning the same command resumes.
    """
    from shiftrl.experiments import gridworld as gw

    def go() -> None:
        if (source_layout is None) != (target_layout is None):
            raise UserError("--source-layout and --target-layout go together")
        texts = None
        if source_layout is not None and target_layout is not None:
            texts = (_read_text(source_layout, "--source-layout"), _read_text(target_layout, "--target-layout"))
        options = _sweep_options(preset, methods, seeds, out, backend, address, workers, set_, config, quiet)
        gw.sweep(layouts=layouts, layout_texts=texts, **options)

    _run_guarded(go)


@app.command()
def highway(
    methods: MethodsOpt = "source,target,darc,ours",
    seeds: SeedsOpt = "0,1,2,3,4",
    preset: PresetOpt = "quick",
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("results/highway"),
    backend: BackendOpt = "local",
    address: AddressOpt = None,
    workers: WorkersOpt = None,
    set_: SetOpt = None,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    budgets: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated initial target budgets (random city-way transitions), e.g. 200,1000,2000,10000: "
            "run every method at each and plot the final return against the total target interactions "
            "(OUT/budget.png)."
        ),
    ] = None,
) -> None:
    """Figure 4 of the paper: highway-env expressway (fast traffic) → city way (slow traffic).

    The source data (a SAC run in the expressway) is cached on disk by its config and reused. Writes
    OUT/results.json, OUT/table.md and OUT/figure4.png(+.csv); with --budgets, OUT/budget.png(+.csv) instead.
    """
    from shiftrl.experiments import highway as hw

    def go() -> None:
        options = _sweep_options(preset, methods, seeds, out, backend, address, workers, set_, config, quiet)
        if budgets is None:
            hw.sweep(**options)
            return
        from shiftrl.experiments import highway_budget

        highway_budget.sweep(budgets=_budgets(budgets), **options)

    _run_guarded(go)


@app.command()
def report(out: Annotated[Path, typer.Argument(help="A sweep's output directory.")]) -> None:
    """Rebuild table.md and the figures of OUT from whatever runs have finished (a partial sweep is readable)."""

    def go() -> None:
        if not out.is_dir():
            raise UserError(f"{out}: no such directory")
        from shiftrl.experiments.sweeps import rebuild_report

        for name, path in rebuild_report(out).items():
            typer.echo(f"{name}: {path}")

    _run_guarded(go)


@app.command()
def rerun(
    run_file: Annotated[Path, typer.Argument(help="A finished run's file, OUT/runs/<run_id>.json.")],
) -> None:
    """Run one (method, seed) of a sweep again from its run file and check the record is byte-identical.

    The config and seed come from the file itself (not from today's presets), so the records committed under
    docs/runs/ stay checkable. Exit status 0: identical; 1: the records differ (the first differing key is named).
    """

    def go() -> None:
        if not run_file.is_file():
            raise UserError(f"{run_file}: no such run file")
        import json

        from shiftrl.experiments.sweeps import rerun as rerun_one

        stored, fresh = rerun_one(run_file)
        same = json.dumps(stored, sort_keys=True) == json.dumps(fresh, sort_keys=True)
        if same:
            typer.echo(f"{run_file.name}: identical record (final_score={fresh.get('final_score')})")
            return
        diff = next((k for k in sorted(set(stored) | set(fresh)) if stored.get(k) != fresh.get(k)), "?")
        typer.echo(f"{run_file.name}: records differ (first differing key: {diff!r})", err=True)
        raise typer.Exit(1)

    _run_guarded(go)


@app.command("config")
def show_config(
    experiment: Annotated[str, typer.Argument(help="gridworld or highway.")] = "gridworld",
    preset: PresetOpt = "paper",
) -> None:
    """Print every config field of an experiment preset: name, type, value and what it means."""

    def go() -> None:
        from shiftrl.config import describe
        from shiftrl.experiments.sweeps import presets_of

        presets = presets_of(experiment)
        if preset not in presets:
            raise UserError(f"--preset: unknown preset {preset!r} for {experiment} (valid: {', '.join(presets)})")
        typer.echo(describe(presets[preset]))

    _run_guarded(go)


def _read_text(path: Path, flag: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{flag}: {path}: no such file") from None
    except (IsADirectoryError, UnicodeDecodeError, PermissionError) as exc:
        raise UserError(f"{flag}: {path}: cannot read a layout ({type(exc).__name__})") from None


def main() -> None:
    """Console entry point (``shiftrl``)."""
    app(prog_name="shiftrl")


if __name__ == "__main__":  # pragma: no cover
    main()
