"""``shiftrl transfer``: Algorithm 2 on the user's own source data and target environment.

One run = one (method, seed): the source dataset (a ``.npz`` written by ``TransitionDataset.save`` or a local
Minari dataset id), the initial target data (a second dataset, or ``initial_steps`` transitions of a uniformly
random policy drawn from the seed), and ``gym.make(env_id, **env_kwargs)`` as the target environment. The output
layout is the sweeps' (``config.json``, ``runs/``, ``results.json``, ``table.md``, ``curves.png``), and every run
saves its final policy as ``runs/<run_id>.policy.pt``.

Everything a user can get wrong — an unknown environment id, a module that does not import, a dataset whose
observations or actions do not fit the environment, a Minari id that is not stored locally — is checked by
:func:`prepare` in the calling process, before anything is written.
"""

from __future__ import annotations

import hashlib
import importlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from shiftrl.classifiers import ClassifierConfig
from shiftrl.data import RandomPolicy, TransitionDataset, collect
from shiftrl.experiments.runner import ProgressCallback
from shiftrl.experiments.sweeps import Experiment, run_experiment
from shiftrl.learners import AWACConfig
from shiftrl.transfer import STABILITY_KEY, TransferConfig, check_policy_support, run_transfer

__all__ = [
    "EXPERIMENT",
    "PRESETS",
    "CustomConfig",
    "choose_collision_key",
    "choose_embedding",
    "import_modules",
    "load_data",
    "make_env",
    "prepare",
    "report",
    "run_custom",
    "sweep",
]


@dataclass(frozen=True)
class CustomConfig:
    """One run of ``shiftrl transfer``: where the data and the target environment come from, and Algorithm 2."""

    env_id: str = ""
    """Gymnasium id of the target environment (``gym.make(env_id, **env_kwargs)``)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of ``gym.make`` for the target environment (e.g. the gridworld's ``layout``)."""
    imports: tuple[str, ...] = ()
    """Modules imported before ``gym.make`` (in every worker), e.g. the one that registers ``env_id``."""
    source: str = ""
    """Source data: a ``.npz`` of ``TransitionDataset.save`` or the id of a locally stored Minari dataset."""
    source_sha256: str = ""
    """SHA-256 of the source file (empty for a Minari id): a changed file is a different run, never a resume."""
    initial_target: str = ""
    """Initial target data (file or Minari id, as ``source``); empty: ``initial_steps`` random transitions."""
    initial_target_sha256: str = ""
    """SHA-256 of the initial target file (empty for a Minari id or when ``initial_steps`` is used)."""
    initial_steps: int = 0
    """Transitions of a uniformly random policy in the target environment when ``initial_target`` is empty."""
    transfer: TransferConfig = field(default_factory=TransferConfig)
    """Algorithm 2: method, iterations × extra interactions, learner, classifiers, graph."""

    def __post_init__(self) -> None:
        if self.initial_steps < 0:
            raise ValueError(f"initial_steps: expected a non-negative integer, got {self.initial_steps}")
        if self.initial_target and self.initial_steps:
            raise ValueError("initial_target/initial_steps: give initial target data or a number of steps, not both")

    @property
    def method(self) -> str:
        """The method of this run (names the run id)."""
        return self.transfer.method

    def with_method(self, method: str) -> CustomConfig:
        return replace(self, transfer=replace(self.transfer, method=method))


def _preset(**transfer: Any) -> TransferConfig:
    # Smaller networks than the paper's 2×256 and fewer classifier steps: budgets for a first look, not results.
    transfer.setdefault("awac", AWACConfig(hidden_sizes=(64, 64)))
    transfer.setdefault("classifier", ClassifierConfig(hidden_sizes=(64, 64), steps=1000, update_steps=200))
    return TransferConfig(**transfer)


PRESETS: dict[str, CustomConfig] = {
    "default": CustomConfig(),
    "quick": CustomConfig(
        transfer=_preset(
            iterations=3, steps_per_iteration=500, initial_learner_steps=1500, learner_steps_per_iteration=500
        )
    ),
    "smoke": CustomConfig(
        transfer=_preset(
            iterations=1,
            steps_per_iteration=100,
            initial_learner_steps=50,
            learner_steps_per_iteration=20,
            eval_episodes=2,
            learner_steps_from="budget",  # the plumbing at a tiny fixed budget, not the data's horizon
            awac=AWACConfig(hidden_sizes=(32, 32)),
            classifier=ClassifierConfig(hidden_sizes=(32, 32), steps=50, update_steps=20),
        )
    ),
}
"""``default`` (``TransferConfig``'s defaults: 10 iterations × 1000 steps, 2×256 AWAC), ``quick`` (3 × 500 steps,
2×64 networks) and ``smoke`` (a few seconds; tests)."""


# ------------------------------------------------------------------------------------------- environment
def import_modules(modules: Sequence[str]) -> None:
    """Import each module (e.g. one that registers a Gymnasium id); a missing one is a ``ValueError``."""
    import shiftrl.envs  # noqa: F401 — registers shiftrl's own ids

    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ValueError(f"--import: cannot import {name!r} ({exc})") from None


def make_env(env_id: str, env_kwargs: Mapping[str, Any], render_mode: str | None = None) -> gym.Env[Any, Any]:
    """``gym.make(env_id, **env_kwargs)`` with one-line errors for an unknown id or bad keyword arguments."""
    if not env_id:
        raise ValueError("--env: no environment id given")
    kwargs: dict[str, Any] = dict(env_kwargs)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    try:
        env: gym.Env[Any, Any] = gym.make(env_id, **kwargs)
    except gym.error.Error as exc:  # unknown id, namespace or version
        raise ValueError(f"--env: unknown environment id {env_id!r} ({str(exc).splitlines()[0]})") from None
    except TypeError as exc:
        raise ValueError(f"--env-kwargs: {env_id} does not accept {dict(env_kwargs)} ({exc})") from None
    return env


# ----------------------------------------------------------------------------------------------- datasets
def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _local_minari_ids() -> list[str]:
    try:
        import minari
    except ImportError:
        return []
    return sorted(minari.list_local_datasets())


def load_data(spec: str, env: gym.Env[Any, Any], where: str) -> TransitionDataset:
    """A dataset from a ``.npz`` file or a local Minari id, checked against ``env``'s spaces (``where`` names it)."""
    if Path(spec).is_file():
        data = TransitionDataset.load(spec)
    else:
        local = _local_minari_ids()
        if spec not in local:
            shown = ", ".join(local) if local else "none"
            raise ValueError(
                f"{where}: {spec!r} is neither a file nor a locally stored Minari dataset (local: {shown})"
            )
        from shiftrl.data.minari import from_minari

        data = from_minari(spec)
    check_dataset(data, env, f"{where} {spec}")
    return data


def check_dataset(data: TransitionDataset, env: gym.Env[Any, Any], where: str) -> None:
    """Raise one ``ValueError`` if ``data``'s observations or actions do not fit ``env``'s spaces."""
    obs_space, act_space = env.observation_space, env.action_space
    want = tuple(getattr(obs_space, "shape", None) or ())
    if data.obs_shape != want:
        raise ValueError(f"{where}: observations have shape {data.obs_shape}, the environment's are {want}")
    if isinstance(act_space, gym.spaces.Discrete):
        if not data.is_discrete:
            raise ValueError(f"{where}: actions are continuous {data.action_shape}, the environment's are {act_space}")
        lo, hi = int(act_space.start), int(act_space.start + act_space.n)
        bad = np.flatnonzero((data.actions < lo) | (data.actions >= hi))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{where}: action {int(data.actions[i])} at index {i} is outside {act_space}")
    elif isinstance(act_space, gym.spaces.Box):
        if data.is_discrete or data.action_shape != tuple(act_space.shape):
            kind = "discrete" if data.is_discrete else f"of shape {data.action_shape}"
            raise ValueError(f"{where}: actions are {kind}, the environment's are Box{tuple(act_space.shape)}")
    else:
        raise ValueError(f"{where}: the environment's action space {act_space} is neither Discrete nor Box")


def choose_embedding(data: TransitionDataset, env: gym.Env[Any, Any]) -> Literal["identity", "kbins"]:
    """φ from the observation space: exact keys for integer-valued observations, K-bins otherwise.

    Integer-valued means an integer dtype, or float observations that are all whole numbers (one-hot cells,
    grid coordinates): there, identity keys are the states themselves, and binning would merge distinct ones.
    """
    space = env.observation_space
    if isinstance(space, gym.spaces.Box) and np.issubdtype(space.dtype, np.integer):
        return "identity"
    both = np.concatenate([data.observations.reshape(len(data), -1), data.next_observations.reshape(len(data), -1)])
    return "identity" if bool(np.all(both == np.round(both))) else "kbins"


# ------------------------------------------------------------------------------------------------ one run
def _streams(seed: int) -> list[np.random.Generator]:
    # The initial data of a seed must not depend on the method that uses it.
    return [np.random.default_rng(s) for s in np.random.SeedSequence([seed, 0xC057]).spawn(2)]


def choose_collision_key(env: gym.Env[Any, Any]) -> str:
    """The info key counted as a collision: ``collision`` or ``crashed`` (highway-env) if one step's info has it,
    else ``""`` (the environment reports no collisions). Probes one random step from ``reset(seed=0)``."""
    env.reset(seed=0)
    env.action_space.seed(0)
    _, _, _, _, info = env.step(env.action_space.sample())
    return next((key for key in ("collision", "crashed") if key in info), "")


def _initial_target(config: CustomConfig, env: gym.Env[Any, Any], seed: int) -> TransitionDataset:
    if config.initial_target:
        return load_data(config.initial_target, env, "--initial-target")
    rng_env, rng_policy = _streams(seed)
    policy = RandomPolicy(env.action_space, rng_policy)
    key = config.transfer.collision_key
    return collect(env, policy, config.initial_steps, rng_env, info_keys=(key,) if key else ())


def prepare(config: CustomConfig) -> tuple[TransitionDataset, gym.Env[Any, Any]]:
    """Check a config before anything is written: imports, the environment, the datasets against its spaces."""
    import_modules(config.imports)
    env = make_env(config.env_id, config.env_kwargs)
    source = load_data(config.source, env, "--source")
    if not config.initial_target and config.initial_steps <= 0:
        raise ValueError("--initial-target/--initial-steps: give initial target data or a positive number of steps")
    if config.initial_target:
        load_data(config.initial_target, env, "--initial-target")
    return source, env


def run_custom(
    config: CustomConfig,
    seed: int,
    progress: ProgressCallback | None = None,
    artifacts: dict[str, bytes] | None = None,
) -> dict[str, Any]:
    """One (method, seed) run of ``shiftrl transfer``; the final policy goes in ``artifacts["policy.pt"]``."""
    import_modules(config.imports)
    env = make_env(config.env_id, config.env_kwargs)
    source = load_data(config.source, env, "--source")
    initial = _initial_target(config, env, seed)
    total = config.transfer.iterations + 1

    def tick(row: dict[str, Any]) -> None:
        if progress is not None:
            progress(int(row["iteration"]) + 1, total)

    try:
        result = run_transfer(source, env, initial, config.transfer, seed, on_iteration=tick)
    finally:
        env.close()
    record = result.record
    record["source_transitions"] = len(source)
    record["initial_target_transitions"] = len(initial)
    if artifacts is not None:
        from shiftrl.policies import policy_bytes

        artifacts["policy.pt"] = policy_bytes(
            result.learner,
            env_id=config.env_id,
            env_kwargs=config.env_kwargs,
            metadata={
                "experiment": "transfer",
                "method": config.method,
                "seed": seed,
                "collision_key": config.transfer.collision_key,
                "imports": list(config.imports),
            },
        )
    return record


# ------------------------------------------------------------------------------------------------- report
def report(out: Path) -> dict[str, Path]:
    """``table.md`` (mean ± 95% CI per method) and ``curves.png`` (+ ``.csv``) against the iteration."""
    from shiftrl.report import CurveFigure, build_report

    return build_report(
        out,
        metrics=("final_score", STABILITY_KEY, "collisions"),
        figures=(CurveFigure(name="curves", x="iteration", ys=("eval_return", "collisions_cumulative")),),
        title="Transfer (your data)",
    )


def sweep(
    *,
    preset: str,
    methods: Sequence[str],
    seeds: Sequence[int],
    out: Path,
    env_id: str,
    source: str,
    initial_target: str = "",
    initial_steps: int = 0,
    env_kwargs: Mapping[str, Any] | None = None,
    imports: Sequence[str] = (),
    overrides: Sequence[str] = (),
    config_file: Path | None = None,
    **kwargs: Any,
) -> list[dict[str, Any]]:
    """``shiftrl transfer``: every method × seed on the user's data and environment, then the report.

    φ defaults to :func:`choose_embedding` of the source data and the collision key to
    :func:`choose_collision_key` of the environment; ``--set transfer.graph.embedding=...`` and
    ``--set transfer.collision_key=...`` (or the TOML file) override them: both apply on top of the base config.
    """
    from shiftrl.config import resolve

    if preset not in PRESETS:
        raise ValueError(f"--preset: unknown preset {preset!r} (valid: {', '.join(PRESETS)})")
    base = replace(
        PRESETS[preset],
        env_id=env_id,
        env_kwargs=dict(env_kwargs or {}),
        imports=tuple(imports),
        source=source,
        initial_target=initial_target,
        initial_steps=initial_steps,
    )
    data, env = prepare(base)
    try:
        embedding, key = choose_embedding(data, env), choose_collision_key(env)
    finally:
        env.close()
    space = env.action_space
    graph = replace(base.transfer.graph, embedding=embedding)
    base = replace(base, transfer=replace(base.transfer, graph=graph, collision_key=key))
    base = replace(
        base,
        source_sha256=_sha256(Path(source)) if Path(source).is_file() else "",
        initial_target_sha256=_sha256(Path(initial_target))
        if initial_target and Path(initial_target).is_file()
        else "",
    )
    resolve(base, file=config_file, overrides=overrides)  # a bad override fails here, before anything is written
    # EXPERIMENT has no check of its own: the action space is the user's environment's, known only from here on.
    # Bound to it, run_experiment refuses a method that cannot serve it (policy support on Box actions) before
    # any run, instead of every such run failing inside run_transfer.
    experiment = replace(EXPERIMENT, check=lambda config: check_policy_support(config.transfer, space))
    return run_experiment(
        experiment,
        preset=preset,
        methods=methods,
        seeds=seeds,
        out=out,
        base=base,
        overrides=overrides,
        config_file=config_file,
        **kwargs,
    )


EXPERIMENT = Experiment(name="transfer", presets=PRESETS, run_fn=run_custom, report=report)
