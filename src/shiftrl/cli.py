"""The ``shiftrl`` command line: ``gridworld``, ``highway``, ``mujoco``, ``transfer``, ``source-data``, ``evaluate``,
``render``, ``report``, ``rerun``, ``methods``, ``config``.

Errors a user can fix (bad values, bad files, bad layouts) print one line and exit with status 2 — no traceback.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from shiftrl._methods import MAIN_METHODS, RECOMMENDED

__all__ = ["app", "main"]

DEFAULT_METHODS = ", ".join(dict.fromkeys(("source", "target", "darc", RECOMMENDED)))
"""The run verbs' default ``--methods``: the paper's baselines and the recommended method. Spaces after the commas
(``_split`` strips them) let ``--help`` wrap the default at 80 columns, where rich cuts a comma-joined word off."""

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
            raise UserError(
                f"--methods: unknown method {m!r} (main methods: {', '.join(MAIN_METHODS)}; "
                f"`shiftrl methods --all` lists all {len(METHODS)})"
            )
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
    tensorboard: Path | None = None,
) -> dict[str, Any]:
    """The options every experiment sweep takes, parsed and checked."""
    return {
        "tensorboard": tensorboard,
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
        # One line that says how to go on; resuming means typing the same command, so print it.
        again = "rerun the same command" if _command_line is None else shlex.join(_command_line)
        typer.echo(f"shiftrl: interrupted; finished runs are saved, to resume: {again}", err=True)
        raise typer.Exit(130) from None


PresetOpt = Annotated[str, typer.Option(help="Budget preset: paper (the paper's budgets), quick, smoke.")]
GridPresetOpt = Annotated[
    str,
    typer.Option(
        help="Budget preset: paper (the paper's budgets and learner, AWAC at temperature 1 for every method), "
        "paper-iql (the same with IQL as every method's learner; docs/method.md), quick, smoke."
    ),
]
MethodsOpt = Annotated[
    str,
    typer.Option(
        help="Comma-separated methods. The main ones: "
        f"{', '.join(m for m in MAIN_METHODS if m != RECOMMENDED)} and {RECOMMENDED} (recommended). "
        "`shiftrl methods` says what each is, `shiftrl methods --all` lists the ablations."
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
TensorboardOpt = Annotated[
    Path | None,
    typer.Option(
        "--tensorboard",
        help="Also write every run's per-iteration metrics as TensorBoard scalars to DIR/<method>/seed<seed>.",
    ),
]
EnvKwargsOpt = Annotated[
    str | None,
    typer.Option(
        "--env-kwargs",
        help='gym.make keyword arguments: JSON or TOML text, or a .json/.toml file, e.g. \'{"layout": "paper:target"}\'.',
    ),
]
ImportOpt = Annotated[
    list[str] | None,
    typer.Option("--import", help="Module to import first, e.g. one that registers the environment id (repeatable)."),
]


OutOpt = Annotated[
    Path,
    typer.Option(
        help="Output directory. Rerunning into it resumes: finished runs are kept and skipped, and other --methods or "
        "--seeds add their runs to its plan (config.json); another resolved config (a --set, another preset) "
        "replaces the plan."
    ),
]


@app.command()
def gridworld(
    layouts: Annotated[str, typer.Option(help="Built-in layout pair: paper, detour, disjoint, maze, comb.")] = "paper",
    source_layout: Annotated[Path | None, typer.Option(help="Source layout file (with --target-layout).")] = None,
    target_layout: Annotated[Path | None, typer.Option(help="Target layout file (with --source-layout).")] = None,
    methods: MethodsOpt = DEFAULT_METHODS,
    seeds: SeedsOpt = "0,1,2,3,4",
    preset: GridPresetOpt = "paper",
    out: OutOpt = Path("results/gridworld"),
    backend: BackendOpt = "local",
    address: AddressOpt = None,
    workers: WorkersOpt = None,
    set_: SetOpt = None,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    tensorboard: TensorboardOpt = None,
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
        options = _sweep_options(
            preset, methods, seeds, out, backend, address, workers, set_, config, quiet, tensorboard
        )
        gw.sweep(layouts=layouts, layout_texts=texts, **options)

    _run_guarded(go)


@app.command()
def highway(
    methods: MethodsOpt = DEFAULT_METHODS,
    seeds: SeedsOpt = "0,1,2,3,4",
    preset: PresetOpt = "quick",
    out: OutOpt = Path("results/highway"),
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
    tensorboard: TensorboardOpt = None,
) -> None:
    """Figure 4 of the paper: highway-env expressway (fast traffic) → city way (slow traffic).

    The source data (a SAC run in the expressway) is cached on disk by its config and reused. Writes
    OUT/results.json, OUT/table.md and OUT/figure4.png(+.csv); with --budgets, OUT/budget.png(+.csv) instead.
    """
    from shiftrl.experiments import highway as hw

    def go() -> None:
        options = _sweep_options(
            preset, methods, seeds, out, backend, address, workers, set_, config, quiet, tensorboard
        )
        if budgets is None:
            hw.sweep(**options)
            return
        from shiftrl.experiments import highway_budget

        if options.pop("tensorboard") is not None:
            # One TensorBoard run per (method, seed) would mix the budgets; not wired up for this sweep yet.
            raise UserError("--tensorboard: not supported together with --budgets")
        highway_budget.sweep(budgets=_budgets(budgets), **options)

    _run_guarded(go)


@app.command()
def mujoco(
    env: Annotated[
        str | None,
        typer.Option("--env", help="Gymnasium MuJoCo id: HalfCheetah-v5 (default), Hopper-v5, Walker2d-v5, Ant-v5."),
    ] = None,
    shift: Annotated[
        list[str] | None,
        typer.Option(
            "--shift",
            help="The target's dynamics shift, KEY=VALUE (repeatable): gravity=K (gravity × K), friction=K (every "
            "geom's friction × K, the floor's too), body_friction=K (the sliding friction of every geom but the "
            "floor × K), joint_range:JOINT=K (a broken joint: JOINT's range × K about its reference pose), "
            "geom_size:GEOM=K (GEOM's size × K; mass follows). E.g. --shift gravity=0.5 or --shift "
            "joint_range:foot_joint=0.2. Without --shift, the target is the source. ODRL's friction-K tasks: "
            "friction=K for Ant, HalfCheetah and Walker2d (their floor inherits the file's scaled friction), "
            "body_friction=K for Hopper (floor stays 1.0, so by MuJoCo's larger-of-the-pair rule K < 1 changes "
            "only contacts where the body's geom is the larger).",
        ),
    ] = None,
    task: Annotated[
        str | None,
        typer.Option(
            "--task",
            help="One of ODRL's 80 MuJoCo tasks by name, e.g. halfcheetah-gravity-0.5, "
            "walker2d-kinematic-footjnt-hard, hopper-morph-torso-easy: {ant,halfcheetah,hopper,walker2d}-"
            "{friction,gravity}-{0.1,0.5,2.0,5.0}, -kinematic-JOINT-LEVEL, -morph-PART-LEVEL (LEVEL: easy, "
            "medium, hard). Its env and shift build ODRL's model file; normalised scores use ODRL's reference "
            "returns of the task. Not with --env or --shift.",
        ),
    ] = None,
    base_model: Annotated[
        str,
        typer.Option(
            "--base-model",
            help="gymnasium (default: Gymnasium v5's model, on which the cached source data and the committed "
            "records were made) or odrl (ODRL's base model: Walker2d's right foot friction 0.9 instead of 1.9; "
            "Ant, HalfCheetah, Hopper are the same).",
        ),
    ] = "gymnasium",
    methods: MethodsOpt = DEFAULT_METHODS,
    seeds: SeedsOpt = "0,1,2,3,4",
    preset: Annotated[
        str, typer.Option(help="Budget preset: paper (the benchmark), quick (development, minutes a run), smoke.")
    ] = "quick",
    out: OutOpt = Path("results/mujoco"),
    dataset: Annotated[
        str | None, typer.Option(help="Source dataset: medium (default) or medium-replay (D4RL's names).")
    ] = None,
    budgets: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated initial target budgets (random target transitions), e.g. 2000,5000,20000,95000: "
            "run every method at each and plot the final return against the total target interactions "
            "(OUT/budget.png)."
        ),
    ] = None,
    backend: BackendOpt = "local",
    address: AddressOpt = None,
    workers: WorkersOpt = None,
    set_: SetOpt = None,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    tensorboard: TensorboardOpt = None,
) -> None:
    """Continuous control under a dynamics shift: a Gymnasium MuJoCo task (source) and the same task shifted (target).

    The source data are D4RL-style, made here: SAC trained in the source to 1/3 of D4RL's expert return, then its stochastic policy's transitions (medium) or SAC's replay buffer (medium-replay); cached on disk by content id.

    Returns are reported raw and D4RL-normalised; falls (unhealthy terminations while collecting) are the collisions. Writes OUT/results.json, OUT/table.md and OUT/curves.png(+.csv); with --budgets, OUT/budget.png.
    """
    # One line per paragraph above: --help rewraps each paragraph to the terminal but keeps a line break as is.

    def go() -> None:
        from shiftrl.envs.mujoco import check_base_model, check_mujoco_id, parse_shifts
        from shiftrl.experiments import mujoco as mj

        if task is not None:
            if env is not None or shift:
                given = " and ".join(o for o, v in (("--env", env), ("--shift", shift)) if v)
                raise UserError(f"--task: names the env and the shift itself; not together with {given}")
            from shiftrl.envs.odrl import odrl_task

            odrl = odrl_task(task)
            env_id, target_shift = odrl.env_id, odrl.shift
        else:
            env_id = "HalfCheetah-v5" if env is None else env
            check_mujoco_id(env_id)
            target_shift = parse_shifts(shift or [])
        check_base_model(base_model, env_id)
        if dataset is not None and dataset not in ("medium", "medium-replay"):
            raise UserError(f"--dataset: expected medium or medium-replay, got {dataset!r}")
        options = _sweep_options(
            preset, methods, seeds, out, backend, address, workers, set_, config, quiet, tensorboard
        )
        if preset not in mj.PRESETS:
            raise UserError(f"--preset: unknown preset {preset!r} (valid: {', '.join(mj.PRESETS)})")
        from dataclasses import replace

        changes: dict[str, Any] = {"env_id": env_id, "shift": target_shift, "task": task, "base_model": base_model}
        if dataset is not None:
            changes["dataset"] = dataset
        base = replace(mj.PRESETS[preset], **changes)
        if budgets is None:
            mj.sweep(base=base, **options)
            return
        from shiftrl.experiments import mujoco_budget

        if options.pop("tensorboard") is not None:
            raise UserError("--tensorboard: not supported together with --budgets")
        mujoco_budget.sweep(budgets=_budgets(budgets), base=base, **options)

    _run_guarded(go)


@app.command()
def transfer(
    source: Annotated[
        str, typer.Option(help="Source data: a .npz of TransitionDataset.save, or a locally stored Minari dataset id.")
    ],
    target_env: Annotated[str, typer.Option(help="Gymnasium id of the target environment.")],
    initial_target: Annotated[
        str | None, typer.Option(help="Initial target data (file or Minari id); or use --initial-steps.")
    ] = None,
    initial_steps: Annotated[
        int | None, typer.Option(help="Initial target data: this many transitions of a uniformly random policy.")
    ] = None,
    methods: MethodsOpt = DEFAULT_METHODS,
    seeds: SeedsOpt = "0",
    preset: Annotated[
        str, typer.Option(help="Budget preset: default (TransferConfig's defaults), quick, smoke.")
    ] = "default",
    out: OutOpt = Path("results/transfer"),
    env_kwargs: EnvKwargsOpt = None,
    import_: ImportOpt = None,
    backend: BackendOpt = "local",
    address: AddressOpt = None,
    workers: WorkersOpt = None,
    set_: SetOpt = None,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    tensorboard: TensorboardOpt = None,
) -> None:
    """Algorithm 2 on your own data: SOURCE transitions plus a target environment you name.

    Same output as the experiment sweeps — OUT/config.json, OUT/runs/, OUT/results.json, OUT/table.md,
    OUT/curves.png(+.csv) — and every run saves its final policy as OUT/runs/<run_id>.policy.pt, for
    `shiftrl evaluate` and `shiftrl render`. φ of the transition graph is chosen from the observations (identity
    keys when they are integer-valued, K-bins otherwise); override it with --set transfer.graph.embedding=kbins.
    See the fields with `shiftrl config transfer`.
    """
    from shiftrl.experiments import custom

    def go() -> None:
        if (initial_target is None) == (initial_steps is None):
            raise UserError("give exactly one of --initial-target DATA and --initial-steps N")
        if initial_steps is not None and initial_steps <= 0:
            raise UserError(f"--initial-steps: expected a positive integer, got {initial_steps}")
        options = _sweep_options(
            preset, methods, seeds, out, backend, address, workers, set_, config, quiet, tensorboard
        )
        custom.sweep(
            env_id=target_env,
            source=source,
            initial_target=initial_target or "",
            initial_steps=initial_steps or 0,
            env_kwargs=_env_kwargs(env_kwargs),
            imports=import_ or [],
            **options,
        )

    _run_guarded(go)


@app.command("source-data")
def source_data(
    env: Annotated[
        str, typer.Option("--env", help="shiftrl/MountainCarContinuous-v0 or shiftrl/Acrobot-v0 (the source).")
    ],
    out: Annotated[Path, typer.Option(help="The .npz to write (TransitionDataset.save; --source of transfer).")],
    n: Annotated[int, typer.Option("--n", help="Transitions to collect (positive).")] = 100_000,
    epsilon: Annotated[float, typer.Option(help="Probability of a uniformly random action at each step.")] = 0.1,
    seed: Annotated[int, typer.Option(help="Seed of the resets and the policy's draws (non-negative).")] = 0,
    env_kwargs: EnvKwargsOpt = None,
) -> None:
    """Source data for the classic-control development tasks: an ε-noisy energy-pumping controller's transitions.

    The same options write the same file. Prints the complete episodes' mean return, length and goal rate.
    """

    def go() -> None:
        from shiftrl.envs.classic import make_source_dataset
        from shiftrl.evaluation import summarise_episodes

        if out.suffix.lower() != ".npz":
            raise UserError(f"--out: {out}: expected a .npz file name")
        _count(n, "--n")
        if seed < 0:
            raise UserError(f"--seed: expected a non-negative integer, got {seed}")
        data = make_source_dataset(env, n, epsilon, seed, **_env_kwargs(env_kwargs))
        path = data.save(out)
        stats = summarise_episodes(data, data.terminations, rate_key="goal_rate")
        typer.echo(
            f"{path}: {len(data)} transitions; {stats['episodes']} complete episodes, mean return "
            f"{stats['mean_return']:.6g}, mean length {stats['mean_length']:.6g}, goal rate {stats['goal_rate']:.3g}"
        )

    _run_guarded(go)


def _env_kwargs(text: str | None) -> dict[str, Any]:
    """``--env-kwargs``: a JSON/TOML file, or JSON text, or TOML text — always a table of keyword arguments."""
    import tomllib

    if text is None:
        return {}
    path = Path(text)
    if path.suffix.lower() in (".json", ".toml"):
        body = _read_text(path, "--env-kwargs")
        try:
            value = json.loads(body) if path.suffix.lower() == ".json" else tomllib.loads(body)
        except ValueError as exc:
            raise UserError(f"--env-kwargs: {path}: not valid {path.suffix[1:].upper()} ({exc})") from None
    else:
        try:
            value = json.loads(text)
        except ValueError:
            try:
                value = tomllib.loads(text)
            except ValueError:
                raise UserError(f"--env-kwargs: expected a JSON object or TOML table, got {text!r}") from None
    if not isinstance(value, dict):
        raise UserError(f"--env-kwargs: expected a JSON object or TOML table, got {type(value).__name__}")
    return value


def _policy_env(
    policy_path: Path, env: str | None, env_kwargs: str | None, imports: list[str] | None, render_mode: str | None
) -> tuple[Any, Any, str, dict[str, Any]]:
    """Load the policy, make its environment (``--env`` or the one recorded with the policy) and check the spaces."""
    from shiftrl.experiments.custom import import_modules, make_env
    from shiftrl.policies import load_policy

    policy = load_policy(policy_path)
    import_modules(imports or [])
    env_id = env if env is not None else policy.env_id
    if env_id is None:
        raise UserError(f"--env: {policy_path} records no environment; name one with --env ENV_ID")
    if env_kwargs is not None:
        kwargs = _env_kwargs(env_kwargs)
    else:  # the recorded kwargs belong to the recorded id only
        kwargs = dict(policy.env_kwargs) if env_id == policy.env_id else {}
    instance = make_env(env_id, kwargs, render_mode)
    try:
        policy.check_env(instance, f"{policy_path} in {env_id}")
    except ValueError:
        instance.close()
        raise
    return policy, instance, env_id, kwargs


def _count(value: int, flag: str) -> int:
    if value <= 0:
        raise UserError(f"{flag}: expected a positive integer, got {value}")
    return value


PolicyArg = Annotated[Path, typer.Argument(help="A saved policy (OUT/runs/<run_id>.policy.pt).")]
EnvOpt = Annotated[
    str | None, typer.Option("--env", help="Gymnasium id to act in (default: the one recorded with the policy).")
]


@app.command("evaluate")
def evaluate_cmd(
    policy: PolicyArg,
    env: EnvOpt = None,
    env_kwargs: EnvKwargsOpt = None,
    import_: ImportOpt = None,
    episodes: Annotated[int, typer.Option(help="Episodes to run (positive).")] = 10,
    seed: Annotated[int, typer.Option(help="Seed of the episodes' reset seeds (non-negative).")] = 0,
    collision_key: Annotated[
        str | None, typer.Option(help="Info key counted as a crash (default: the one recorded, else 'collision').")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of the table.")] = False,
) -> None:
    """Run a saved policy (deterministic actions) for whole episodes: return, episode length and crash rate, each
    as mean and 95% bootstrap CI. Writes nothing."""

    def go() -> None:
        from shiftrl.render import evaluate_policy

        n = _count(episodes, "--episodes")
        if seed < 0:
            raise UserError(f"--seed: expected a non-negative integer, got {seed}")
        loaded, instance, env_id, kwargs = _policy_env(policy, env, env_kwargs, import_, None)
        key = collision_key or str(loaded.metadata.get("collision_key", "collision"))
        try:
            summary = evaluate_policy(instance, loaded, n, seed, collision_key=key)
        finally:
            instance.close()
        if as_json:
            payload = {"policy": str(policy), "env_id": env_id, "env_kwargs": kwargs, **summary.as_dict()}
            typer.echo(json.dumps(payload, allow_nan=False))
            return
        typer.echo(f"policy          {policy} ({loaded.algorithm}{_describe_run(loaded.metadata)})")
        typer.echo(f"env             {env_id} {json.dumps(kwargs)}")
        typer.echo(f"episodes        {n} (seed {seed})")
        typer.echo(f"return          {_ci_text(summary.episode_return)}")
        typer.echo(f"episode length  {_ci_text(summary.episode_length)}")
        crash = f"info[{key!r}]" if key else "no collision key"
        typer.echo(f"crash rate      {_ci_text(summary.crash_rate)}  ({crash})")

    _run_guarded(go)


def _describe_run(metadata: dict[str, Any]) -> str:
    parts = [str(metadata[k]) for k in ("experiment", "method") if k in metadata]
    if "seed" in metadata:
        parts.append(f"seed {metadata['seed']}")
    return f"; {' '.join(parts)}" if parts else ""


def _ci_text(ci: tuple[float, float, float]) -> str:
    mean, low, high = ci
    if low != low:  # NaN: one episode has no interval
        return f"{mean:.6g} (one episode: no CI)"
    return f"{mean:.6g}  95% CI [{low:.6g}, {high:.6g}]"


@app.command("render")
def render_cmd(
    policy: PolicyArg,
    out: Annotated[Path, typer.Option(help="Video file to write: .gif or .mp4.")],
    env: EnvOpt = None,
    env_kwargs: EnvKwargsOpt = None,
    import_: ImportOpt = None,
    episodes: Annotated[int, typer.Option(help="Episodes to record, one after the other (positive).")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the episodes' reset seeds (non-negative).")] = 0,
    fps: Annotated[float | None, typer.Option(help="Frames per second (default: the environment's).")] = None,
    max_frames: Annotated[int, typer.Option(help="Stop recording after this many frames.")] = 2000,
) -> None:
    """A video of a saved policy acting (deterministically) in an environment made with render_mode="rgb_array".

    For the gridworld each frame shows the path walked so far on the layout. GIFs need only Pillow; MP4s use the
    ffmpeg that the imageio-ffmpeg wheel ships (both in the `video` extra). The file is written atomically.
    """

    def go() -> None:
        import os

        from shiftrl.render import VIDEO_SUFFIXES, render_policy

        if out.suffix.lower() not in VIDEO_SUFFIXES:
            raise UserError(f"--out: {out}: expected a .gif or .mp4 file name")
        n = _count(episodes, "--episodes")
        frames = _count(max_frames, "--max-frames")
        if seed < 0:
            raise UserError(f"--seed: expected a non-negative integer, got {seed}")
        if fps is not None and not fps > 0:
            raise UserError(f"--fps: expected a positive number, got {fps}")
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame-based envs (highway-env) render off-screen
        loaded, instance, _, _ = _policy_env(policy, env, env_kwargs, import_, "rgb_array")
        try:
            path, returns = render_policy(instance, loaded, out, seed=seed, episodes=n, fps=fps, max_frames=frames)
        finally:
            instance.close()
        typer.echo(f"{path}: {n} episode(s), return {', '.join(f'{r:.6g}' for r in returns)}")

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
    docs/runs/ stay checkable. Keys that only today's record has (metrics added since the stored one was written,
    e.g. eval_return_last3_std) are listed, not compared; every key the stored record has must come back byte for
    byte. Exit status 0: identical, or only added keys; 1: the records differ (every differing field is listed
    with its stored and fresh values, and whether the scores — final_score, each iteration's eval_return — agree).
    """

    def go() -> None:
        if not run_file.is_file():
            raise UserError(f"{run_file}: no such run file")
        from shiftrl.experiments.sweeps import record_differences, record_scores
        from shiftrl.experiments.sweeps import rerun as rerun_one

        stored, fresh = rerun_one(run_file)
        if json.dumps(stored, sort_keys=True) == json.dumps(fresh, sort_keys=True):
            typer.echo(f"{run_file.name}: identical record (final_score={fresh.get('final_score')})")
            return
        differences, added = record_differences(stored, fresh)
        if not differences:  # today's code records more metrics; every stored value is reproduced exactly
            typer.echo(
                f"{run_file.name}: every stored value reproduced exactly (final_score={fresh.get('final_score')}); "
                f"today's record adds {', '.join(added)}"
            )
            return
        typer.echo(f"{run_file.name}: records differ in {len(differences)} field(s):", err=True)
        for d in differences:
            typer.echo(f"  {d.path}: stored {_json_text(d.stored)}, fresh {_json_text(d.fresh)}", err=True)
        if added:
            typer.echo(f"  (today's record also adds {', '.join(added)})", err=True)
        stored_scores, fresh_scores = record_scores(stored), record_scores(fresh)
        scores = {key: (_json_text(stored_scores[key]), _json_text(fresh_scores[key])) for key in stored_scores}
        if all(a == b for a, b in scores.values()):
            shown = "; ".join(f"{key} {a}" for key, (a, _) in scores.items())
            typer.echo(f"scores agree: {shown}", err=True)
        else:
            shown = "; ".join(f"{key} stored {a}, fresh {b}" for key, (a, b) in scores.items())
            typer.echo(f"scores differ: {shown}", err=True)
        raise typer.Exit(1)

    _run_guarded(go)


def _json_text(value: Any) -> str:
    from shiftrl.experiments.sweeps import ABSENT

    # The values as the run file spells them, so that 1 and 1.0 (which differ byte for byte) look different.
    return "(absent)" if value is ABSENT else json.dumps(value, sort_keys=True)


@app.command("methods")
def methods_cmd(
    all_: Annotated[bool, typer.Option("--all", help="Every registered method, the ablations too, grouped.")] = False,
) -> None:
    """The main methods, one line each: what it is and where it comes from; * marks the recommended one."""
    import unicodedata

    from shiftrl.transfer import METHOD_INFO, METHODS

    def shown(text: str) -> int:  # the columns a terminal gives it: p̂'s accent is a character but takes none
        return sum(not unicodedata.combining(c) for c in text)

    names = list(METHODS) if all_ else list(MAIN_METHODS)
    width = max(len(m) for m in names)
    about = max(shown(METHOD_INFO[m].about) for m in names)
    group = None
    for name in names:
        info = METHOD_INFO[name]
        if all_ and info.group != group:
            if group is not None:
                typer.echo()
            typer.echo(f"{info.group}:")
            group = info.group
        mark = "*" if name == RECOMMENDED else " "
        padding = " " * (about - shown(info.about))
        typer.echo(f"{mark} {name:<{width}}  {info.about}{padding}  {info.origin}")
    typer.echo("\n* recommended: chosen by the rule of docs/method.md (shiftrl.transfer.RECOMMENDED).")
    if not all_:
        typer.echo("`shiftrl methods --all` lists every registered method, the ablations too.")


@app.command("config")
def show_config(
    experiment: Annotated[str, typer.Argument(help="gridworld, highway, mujoco or transfer.")] = "gridworld",
    preset: Annotated[
        str | None, typer.Option(help="Preset to show (default: paper, or the first one the experiment has).")
    ] = None,
) -> None:
    """Print every config field of an experiment preset: name, type, value and what it means."""

    def go() -> None:
        from shiftrl.config import describe
        from shiftrl.experiments.sweeps import presets_of

        presets = presets_of(experiment)
        name = preset if preset is not None else ("paper" if "paper" in presets else next(iter(presets)))
        if name not in presets:
            raise UserError(f"--preset: unknown preset {preset!r} for {experiment} (valid: {', '.join(presets)})")
        typer.echo(describe(presets[name]))

    _run_guarded(go)


def _read_text(path: Path, flag: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{flag}: {path}: no such file") from None
    except (IsADirectoryError, UnicodeDecodeError, PermissionError) as exc:
        raise UserError(f"{flag}: {path}: cannot read a layout ({type(exc).__name__})") from None


_command_line: list[str] | None = None
"""The command as typed, set by :func:`main` (``None`` when the app is called otherwise, e.g. by a test runner)."""


def main() -> None:
    """Console entry point (``shiftrl``)."""
    global _command_line
    _command_line = [*_program(), *sys.argv[1:]]
    app(prog_name="shiftrl")


def _program() -> list[str]:
    """How this program was started: ``shiftrl`` when that name finds it on the PATH, else its path, or
    ``python -m shiftrl.cli`` (this interpreter) for the module."""
    if sys.argv[0].endswith(".py"):
        return [sys.executable, "-m", "shiftrl.cli"]
    found = shutil.which("shiftrl")
    try:
        if found is not None and os.path.samefile(found, sys.argv[0]):
            return ["shiftrl"]
    except OSError:  # argv[0] names no file
        pass
    return [sys.argv[0]]


if __name__ == "__main__":  # pragma: no cover
    main()
