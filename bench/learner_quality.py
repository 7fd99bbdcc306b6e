"""Learning quality beside d3rlpy 2.8.1: AWAC and IQL of both libraries on each MuJoCo task's source dataset.

For each task (``--tasks``; its cached ``medium`` source dataset of the MuJoCo ``--preset``, the data every
MuJoCo run of that task learns from), learner (``--learners``: ``shiftrl-awac``, ``shiftrl-iql``,
``d3rlpy-awac``, ``d3rlpy-iql``) and seed (``--seeds``), ONE run trains up to the largest of ``--checkpoints``
updates and evaluates its deterministic policy in the source env at each checkpoint (``--episodes`` episodes).
The score: the evaluation's mean return as a % of the dataset's mean episode return (over its complete
episodes), and on D4RL's normalised scale. The issue's goal: at 17.5k updates (the paper preset's learner budget)
shiftrl's learner at ≥ 100% and at least d3rlpy's AWAC and IQL.

What is the same for both libraries, per seed: the batches — indices drawn uniformly with replacement from one
numpy generator seeded by the seed alone, so shiftrl's ``fit`` and d3rlpy's ``update`` see the same rows in the
same order — and the evaluation episodes (one generator per seed, re-created at every checkpoint: every learner
and checkpoint is evaluated from the same start states). The configs: shiftrl's learners use the preset's
``transfer.awac`` / ``transfer.iql`` (the configs of the MuJoCo runs); d3rlpy's take the matched fields of those
(2×256 ReLU encoders, batch, Adam learning rates, γ, τ, twin critics; AWAC λ; IQL expectile, β = weight_temp and
max weight), as in bench/learners_d3rlpy.py. Not matched, d3rlpy's own: its AWAC sums rather than averages the
weighted log-likelihood (Adam makes the scale moot) and caps no weight; its IQL steps V with the critics'
optimiser; its policies' log-std bounds. One torch thread per process.

``--set awac.FIELD=VALUE`` / ``--set iql.FIELD=VALUE`` (repeatable; values parsed as ``shiftrl``'s ``--set``)
change shiftrl's learners, labelled ``--variant NAME`` so variants sit beside each other in one ``--out``. A field
that d3rlpy's learners also take (the matched ones above) changes theirs as well; any other field with d3rlpy
learners selected is an error (their run would be labelled a variant it is not).

Resumable: each (task, learner, variant, seed) is ``OUT/runs/<run_id>.json`` (the runner's run-file format,
written atomically when the run ends); a rerun skips finished runs and refuses a variant name already used for
another config. Wall seconds go to ``OUT/timings.json``, so the records are byte-identical on a rerun. Then
``OUT/table.md`` and ``OUT/curves.png`` (+ ``.csv``): ``shiftrl report OUT`` rebuilds them from the records.

Run:  make bench-quality [OUT=results/bench-quality]   (the full spec, in the d3rlpy venv ``.venv-d3rlpy``)
      .venv-d3rlpy/bin/python bench/learner_quality.py --tasks HalfCheetah-v5 --checkpoints 5000,10000,17500
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import importlib.util
import itertools
import json
import logging
import multiprocessing as mp
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

import numpy as np

from shiftrl._io import atomic_write_text
from shiftrl.config import apply_overrides, config_id, parse_override, to_dict
from shiftrl.data import TransitionDataset
from shiftrl.experiments import learner_quality as lq
from shiftrl.experiments.cache import file_lock
from shiftrl.experiments.mujoco import PRESETS, d4rl_normalised, source_data, source_data_config
from shiftrl.report import RUN_FILE_FORMAT, read_run_file

DEFAULT_TASKS = ("HalfCheetah-v5", "Walker2d-v5")
DEFAULT_CHECKPOINTS = (5000, 10000, 17500, 50000)
SAMPLE_TAG = 0xBA7C  # the batch-index stream of a seed
EVAL_TAG = 0xE7A1  # the evaluation episodes' stream of a seed
DATASET_RETURN = "mean over the dataset's complete episodes (shiftrl.evaluation.summarise_episodes)"

# Fields of shiftrl's configs that d3rlpy's learners take too: name in d3rlpy's config (None: built from it).
D3RLPY_MATCHED: Mapping[str, Mapping[str, str | None]] = {
    "awac": {
        "hidden_sizes": None,
        "gamma": "gamma",
        "tau": "tau",
        "batch_size": "batch_size",
        "n_critics": "n_critics",
        "actor_lr": "actor_learning_rate",
        "critic_lr": "critic_learning_rate",
        "lam": "lam",
    },
    "iql": {
        "hidden_sizes": None,
        "gamma": "gamma",
        "tau": "tau",
        "batch_size": "batch_size",
        "n_critics": "n_critics",
        "actor_lr": "actor_learning_rate",
        "critic_lr": "critic_learning_rate",
        "value_lr": None,  # d3rlpy steps V with the critics' optimiser: must equal critic_lr
        "expectile": "expectile",
        "beta": "weight_temp",
        "max_weight": "max_weight",
    },
}


# ------------------------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class BenchSettings:
    """What one invocation of the bench measures."""

    tasks: tuple[str, ...] = DEFAULT_TASKS
    """Gymnasium MuJoCo ids (source envs, no shift)."""
    learners: tuple[str, ...] = lq.LEARNER_NAMES
    """``<library>-<algorithm>`` names of :data:`shiftrl.experiments.learner_quality.LEARNER_NAMES`."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Run seeds (network initialisation, batches, evaluation episodes)."""
    checkpoints: tuple[int, ...] = DEFAULT_CHECKPOINTS
    """Update counts at which the policy is evaluated (increasing); a run trains to the last."""
    episodes: int = 10
    """Deterministic evaluation episodes per checkpoint."""
    preset: str = "paper"
    """MuJoCo preset of the source data and the learners' configs."""
    variant: str = "default"
    """Label of the learners' configs (with ``overrides``)."""
    overrides: tuple[str, ...] = ()
    """``awac.FIELD=VALUE`` / ``iql.FIELD=VALUE`` applied to the preset's learner configs."""
    workers: int = 1
    """Runs in parallel processes."""

    def __post_init__(self) -> None:
        if not self.tasks:
            raise ValueError("tasks: expected at least one task, got none")
        unknown = [name for name in self.learners if name not in lq.LEARNER_NAMES]
        if unknown or not self.learners:
            raise ValueError(f"learners: expected names from {', '.join(lq.LEARNER_NAMES)}, got {self.learners}")
        if not self.seeds or any(s < 0 for s in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: expected distinct non-negative integers, got {self.seeds}")
        steps = self.checkpoints
        if not steps or steps[0] <= 0 or any(b <= a for a, b in itertools.pairwise(steps)):
            raise ValueError(f"checkpoints: expected increasing positive update counts, got {steps}")
        if self.episodes <= 0:
            raise ValueError(f"episodes: expected a positive integer, got {self.episodes}")
        if self.preset not in PRESETS:
            raise ValueError(f"preset: expected one of {', '.join(PRESETS)}, got {self.preset!r}")
        if not self.variant or not all(c.isalnum() or c in "._" for c in self.variant):
            raise ValueError(f"variant: expected a label of letters, digits, '.' and '_', got {self.variant!r}")
        if self.workers <= 0:
            raise ValueError(f"workers: expected a positive integer, got {self.workers}")
        for text in self.overrides:
            key, _ = parse_override(text)
            if key.split(".")[0] not in ("awac", "iql") or "." not in key:
                raise ValueError(f"overrides: expected awac.FIELD=VALUE or iql.FIELD=VALUE, got {text!r}")
        learner_configs(self)  # unknown fields and invalid values fail here, before any run
        for learner in self.learners:
            library, algorithm = learner.split("-")
            if library == "d3rlpy":
                check_d3rlpy_overrides(algorithm, self.overrides, learner_configs(self)[algorithm])


def learner_configs(settings: BenchSettings) -> dict[str, Any]:
    """``{"awac": AWACConfig, "iql": IQLConfig}``: the preset's ``transfer.awac`` / ``.iql`` with the overrides
    (parsed and checked as the CLI's ``--set``: unknown fields and bad values are one-line ``ValueError``s)."""
    transfer = apply_overrides(PRESETS[settings.preset].transfer, settings.overrides)
    return {"awac": transfer.awac, "iql": transfer.iql}


def check_d3rlpy_overrides(algorithm: str, overrides: Sequence[str], config: Any) -> None:
    """d3rlpy's learners take only the matched fields: any other overridden field of ``algorithm`` is an error."""
    for text in overrides:
        group, _, field_name = parse_override(text)[0].partition(".")
        if group == algorithm and field_name.split(".")[0] not in D3RLPY_MATCHED[algorithm]:
            raise ValueError(
                f"overrides: {algorithm}.{field_name} has no d3rlpy counterpart; run d3rlpy-{algorithm} without "
                f"it (matched fields: {', '.join(D3RLPY_MATCHED[algorithm])})"
            )
    if algorithm == "iql" and config.value_lr != config.critic_lr:
        raise ValueError(
            f"overrides: d3rlpy's IQL steps V at the critics' learning rate; iql.value_lr={config.value_lr} differs "
            f"from iql.critic_lr={config.critic_lr}"
        )


def d3rlpy_kwargs(algorithm: str, config: Any) -> dict[str, Any]:
    """d3rlpy's config fields matched from shiftrl's ``config`` (JSON-able; encoders as ``hidden_units``)."""
    out: dict[str, Any] = {"hidden_units": list(config.hidden_sizes)}
    for ours, theirs in D3RLPY_MATCHED[algorithm].items():
        if theirs is not None:
            out[theirs] = getattr(config, ours)
    return out


def run_config(settings: BenchSettings, task: str, learner: str, dataset_id: str) -> dict[str, Any]:
    """A run's full config (the run file's ``config``: a rerun whose config differs is not the same run)."""
    library, algorithm = learner.split("-")
    cfg = learner_configs(settings)[algorithm]
    learner_config = to_dict(cfg) if library == "shiftrl" else d3rlpy_kwargs(algorithm, cfg)
    return {
        "task": task,
        "learner": learner,
        "library": library,
        "algorithm": algorithm,
        "variant": settings.variant,
        "learner_config": learner_config,
        "preset": settings.preset,
        "dataset_id": dataset_id,
        "checkpoints": list(settings.checkpoints),
        "episodes": settings.episodes,
    }


# ---------------------------------------------------------------------------------------------------- data
def dataset_stats(data: TransitionDataset, task: str, dataset_id: str) -> dict[str, Any]:
    """The dataset's episode statistics as the MuJoCo records' ``source_data.episodes`` (plus size, id, and how
    its mean return is computed)."""
    from shiftrl.evaluation import summarise_episodes

    stats = summarise_episodes(data, data.terminations, "fall_rate", functools.partial(d4rl_normalised, task))
    return {"id": dataset_id, "transitions": len(data), **stats, "mean_return_of": DATASET_RETURN}


def load_source(task: str, preset: str) -> tuple[TransitionDataset, str]:
    """The task's cached source dataset of ``preset`` (built if missing, under the cache's file lock) and its id."""
    cfg = source_data_config(replace(PRESETS[preset], env_id=task), 0)
    return source_data(cfg), config_id(cfg)


# ----------------------------------------------------------------------------------------------- learners
class ShiftrlTrainer:
    """shiftrl's learner, trained through its own ``fit``."""

    def __init__(self, algorithm: str, config: Any, env: Any, data: TransitionDataset, seed: int) -> None:
        from shiftrl.learners import TensorData, make_learner

        self.learner = make_learner(algorithm, env.observation_space, env.action_space, config, seed=seed)
        self.data = TensorData.from_dataset(data)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, SAMPLE_TAG]))

    def train(self, updates: int) -> None:
        self.learner.fit(self.data, updates, self.rng)  # raises on NaN/inf losses

    def policy(self) -> Callable[[np.ndarray], np.ndarray]:
        return self.learner.as_policy(True)


class D3rlpyTrainer:
    """d3rlpy's learner, stepped by ``algo.update`` on batches drawn as :meth:`TensorData.sample` draws them."""

    def __init__(self, algorithm: str, kwargs: Mapping[str, Any], env: Any, data: TransitionDataset, seed: int):
        import d3rlpy
        import structlog
        import torch
        from d3rlpy.models.encoders import VectorEncoderFactory

        structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
        torch.manual_seed(seed)  # d3rlpy initialises and samples its noise from torch's global generator
        settings = dict(kwargs)
        encoder = VectorEncoderFactory(hidden_units=list(settings.pop("hidden_units")))
        common = {"actor_encoder_factory": encoder, "critic_encoder_factory": encoder, **settings}
        if algorithm == "awac":
            config: Any = d3rlpy.algos.AWACConfig(**common)
        else:
            config = d3rlpy.algos.IQLConfig(value_encoder_factory=encoder, **common)
        self.algo = config.create(device="cpu:0")
        self.algo.create_impl(tuple(env.observation_space.shape), int(env.action_space.shape[0]))
        self.batch_size = int(settings["batch_size"])
        self.arrays = {
            "observations": np.ascontiguousarray(data.observations, np.float32),
            "actions": np.ascontiguousarray(data.actions, np.float32),
            "rewards": np.ascontiguousarray(data.rewards, np.float32)[:, None],
            "next_observations": np.ascontiguousarray(data.next_observations, np.float32),
            "terminals": data.terminations.astype(np.float32)[:, None],  # truncations bootstrap, as in ours
        }
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, SAMPLE_TAG]))

    def train(self, updates: int) -> None:
        from d3rlpy.dataset import TransitionMiniBatch

        a, n = self.arrays, len(self.arrays["observations"])
        metrics: dict[str, float] = {}
        for _ in range(updates):
            idx = self.rng.integers(0, n, size=self.batch_size, dtype=np.int64)
            batch = TransitionMiniBatch(
                observations=a["observations"][idx],
                actions=a["actions"][idx],
                rewards=a["rewards"][idx],
                next_observations=a["next_observations"][idx],
                next_actions=a["actions"][idx],  # unused by AWAC and IQL
                terminals=a["terminals"][idx],
                intervals=np.ones((self.batch_size, 1), np.float32),
                transitions=[],
            )
            metrics = self.algo.update(batch)
        bad = {k: v for k, v in metrics.items() if not np.isfinite(v)}
        if bad:
            raise FloatingPointError(f"d3rlpy update: non-finite metrics {bad}")

    def policy(self) -> Callable[[np.ndarray], np.ndarray]:
        return lambda obs: self.algo.predict(np.asarray(obs, np.float32))


# ------------------------------------------------------------------------------------------------- one run
def run_one(
    config: Mapping[str, Any], seed: int, data: TransitionDataset, stats: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Train one (task, learner, variant, seed) to its last checkpoint, evaluating at each: (record, timings)."""
    import contextlib

    import gymnasium as gym
    import torch

    from shiftrl.envs.mujoco import FALL_KEY, MUJOCO_ENV_ID
    from shiftrl.evaluation import evaluate, record_float
    from shiftrl.learners import CONFIGS

    torch.set_num_threads(1)
    task, algorithm, library = str(config["task"]), str(config["algorithm"]), str(config["library"])
    rows, train_seconds, eval_seconds = [], [], []
    with contextlib.closing(gym.make(MUJOCO_ENV_ID, env_id=task)) as env:
        trainer: ShiftrlTrainer | D3rlpyTrainer
        if library == "shiftrl":
            from shiftrl.config import from_dict

            cfg = from_dict(CONFIGS[algorithm], config["learner_config"])
            trainer = ShiftrlTrainer(algorithm, cfg, env, data, seed)
        else:
            trainer = D3rlpyTrainer(algorithm, config["learner_config"], env, data, seed)
        done, trained = 0, 0.0
        for updates in config["checkpoints"]:
            start = time.perf_counter()
            trainer.train(int(updates) - done)
            trained += time.perf_counter() - start
            done = int(updates)
            start = time.perf_counter()
            rng = np.random.default_rng(np.random.SeedSequence([seed, EVAL_TAG]))  # the same episodes every time
            res = evaluate(env, trainer.policy(), int(config["episodes"]), rng, FALL_KEY)
            eval_seconds.append(round(time.perf_counter() - start, 3))
            train_seconds.append(round(trained, 3))
            mean = res.mean_return
            rows.append(
                {
                    "updates": done,
                    "eval_return": record_float(mean),
                    "eval_return_std": record_float(float(res.returns.std())),
                    "percent_of_dataset": record_float(lq.percent_of_dataset(mean, float(stats["mean_return"]))),
                    "normalised": record_float(d4rl_normalised(task, mean)),
                }
            )
    rid = lq.run_id(task, str(config["learner"]), str(config["variant"]), seed)
    record = {
        "run_id": rid,
        "task": task,
        "learner": config["learner"],
        "library": library,
        "algorithm": algorithm,
        "variant": config["variant"],
        "seed": seed,
        "learner_config": config["learner_config"],
        "dataset": dict(stats),
        "eval_episodes": config["episodes"],
        "checkpoints": rows,
    }
    timings = {"train_seconds": train_seconds, "eval_seconds": eval_seconds}
    return record, timings


def _run_in_worker(
    config: Mapping[str, Any], seed: int, data: TransitionDataset, stats: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any], float]:
    start = time.perf_counter()
    record, timings = run_one(config, seed, data, stats)
    return record, timings, time.perf_counter() - start


# --------------------------------------------------------------------------------------------------- bench
def _dumps(obj: Any) -> str:
    return json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def _git_commit() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src", "bench"], cwd=here, capture_output=True,
                               text=True, check=True)  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def _versions() -> dict[str, str]:
    import gymnasium
    import torch

    out = {"python": platform.python_version(), "torch": torch.__version__, "gymnasium": gymnasium.__version__}
    if importlib.util.find_spec("d3rlpy") is not None:
        import d3rlpy

        out["d3rlpy"] = d3rlpy.__version__
    return out


def _machine() -> str:
    try:
        lines = Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines()
        model = next(line.split(":", 1)[1].strip() for line in lines if line.startswith("model name"))
    except (OSError, StopIteration):
        model = platform.processor() or platform.machine()
    return f"{model}, {os.cpu_count()} cores"


def _plan(out: Path, new: list[dict[str, Any]], invocation: dict[str, Any]) -> None:
    """Merge this invocation's runs into ``OUT/config.json`` (the union of every invocation's runs)."""
    path = out / "config.json"
    sweep: dict[str, Any] = {"experiment": lq.EXPERIMENT_NAME, "invocations": []}
    runs: list[dict[str, Any]] = []
    if path.exists():
        old = json.loads(path.read_text(encoding="utf-8"))
        if (old.get("sweep") or {}).get("experiment") != lq.EXPERIMENT_NAME:
            raise ValueError(f"{path}: not a {lq.EXPERIMENT_NAME} directory; choose another --out")
        sweep, runs = old["sweep"], list(old["runs"])
    known = {r["run_id"]: r for r in runs}
    for entry in new:
        old_entry = known.get(entry["run_id"])
        if old_entry is None:
            runs.append(entry)
        elif old_entry["config"] != entry["config"]:
            raise ValueError(
                f"{entry['run_id']}: {out} already holds this run with another config (variant "
                f"{entry['config']['variant']!r}); give the new settings another --variant"
            )
    sweep["invocations"] = [*sweep["invocations"], invocation]
    atomic_write_text(path, _dumps({"sweep": sweep, "runs": runs}))


def _save(out: Path, config: Mapping[str, Any], seed: int, record: dict[str, Any], timings: dict[str, Any]) -> None:
    rid = record["run_id"]
    payload = {"format": RUN_FILE_FORMAT, "run_id": rid, "seed": seed, "config": config, "record": record}
    atomic_write_text(out / "runs" / f"{rid}.json", _dumps(payload))
    path = out / "timings.json"
    table = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    table[rid] = timings
    atomic_write_text(path, _dumps(dict(sorted(table.items()))))


def _line(record: Mapping[str, Any], seconds: float) -> str:
    cells = ", ".join(f"{r['updates']}: {r['percent_of_dataset']:.1f}%" for r in record["checkpoints"])
    return f"{record['run_id']}: {cells} of the dataset's return ({seconds:.0f} s)"


def run_bench(
    settings: BenchSettings,
    out: Path,
    datasets: Mapping[str, tuple[TransitionDataset, str]] | None = None,
    stream: IO[str] | None = None,
) -> list[dict[str, Any]]:
    """Every planned run not finished yet in ``out``, then the report; returns this invocation's records.

    ``datasets`` (``{task: (dataset, id)}``) replaces the cached source data (tests use synthetic ones).
    """
    stream = sys.stdout if stream is None else stream
    if any(name.startswith("d3rlpy") for name in settings.learners) and importlib.util.find_spec("d3rlpy") is None:
        raise ValueError("learners: d3rlpy is not installed here; run the bench in .venv-d3rlpy (make bench-quality)")
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    with file_lock(out / ".lock"):  # one bench at a time per directory (config.json and timings.json merge)
        data: dict[str, tuple[TransitionDataset, dict[str, Any]]] = {}
        for task in settings.tasks:
            dataset, dataset_id = datasets[task] if datasets is not None else load_source(task, settings.preset)
            stats = dataset_stats(dataset, task, dataset_id)
            if not stats["episodes"] or stats["mean_return"] <= 0:  # the % scale needs a positive mean return
                raise ValueError(
                    f"{task}: dataset {dataset_id} has {stats['episodes']} complete episodes of mean return "
                    f"{stats['mean_return']}; the bench scores against a positive mean episode return"
                )
            data[task] = dataset, stats
        # Seed by seed: an interrupted bench has compared every learner on the same seeds.
        jobs = [
            (run_config(settings, task, learner, data[task][1]["id"]), seed)
            for task in settings.tasks
            for seed in settings.seeds
            for learner in settings.learners
        ]
        planned = [{"run_id": _rid(cfg, seed), "seed": seed, "config": cfg} for cfg, seed in jobs]
        invocation = {
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "git_commit": _git_commit(),
            "settings": to_dict(settings),
            "learner_configs": {name: to_dict(cfg) for name, cfg in learner_configs(settings).items()},
            "versions": _versions(),
            "machine": _machine(),
        }
        _plan(out, planned, invocation)
        pending = []
        for cfg, seed in jobs:
            path = out / "runs" / f"{_rid(cfg, seed)}.json"
            if path.exists():
                payload, reason = read_run_file(path, seed=seed, config=cfg)
                if payload is not None:
                    continue
                print(f"{path}: {reason}; recomputed", file=stream, flush=True)
            pending.append((cfg, seed))
        print(f"{len(jobs) - len(pending)} of {len(jobs)} runs finished before; {len(pending)} to run", file=stream)
        records: list[dict[str, Any]] = []

        def finish(cfg: Mapping[str, Any], seed: int, result: tuple[dict[str, Any], dict[str, Any], float]) -> None:
            record, timings, seconds = result
            _save(out, cfg, seed, record, timings | {"total_seconds": round(seconds, 3)})
            records.append(record)
            print(_line(record, seconds), file=stream, flush=True)

        if settings.workers == 1 or len(pending) <= 1:
            for cfg, seed in pending:
                finish(cfg, seed, _run_in_worker(cfg, seed, *data[str(cfg["task"])]))
        else:
            # spawn, never fork: torch's threads and the parent's state must not leak into the workers.
            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(max_workers=settings.workers, mp_context=ctx) as pool:
                futures: dict[Future[Any], tuple[Mapping[str, Any], int]] = {
                    pool.submit(_run_in_worker, cfg, seed, *data[str(cfg["task"])]): (cfg, seed)
                    for cfg, seed in pending
                }
                remaining = set(futures)
                while remaining:
                    finished, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                    for future in finished:
                        finish(*futures[future], future.result())
        for name, path in lq.report(out).items():
            print(f"{name}: {path}", file=stream)
    return records


def _rid(cfg: Mapping[str, Any], seed: int) -> str:
    return lq.run_id(str(cfg["task"]), str(cfg["learner"]), str(cfg["variant"]), seed)


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def parse_settings(argv: Sequence[str] | None = None) -> tuple[BenchSettings, Path]:
    """The bench's settings from the command line (``ValueError`` on an invalid one)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    default = BenchSettings.__dataclass_fields__
    parser.add_argument("--tasks", type=_names, default=DEFAULT_TASKS, help="comma-separated MuJoCo ids")
    parser.add_argument("--learners", type=_names, default=lq.LEARNER_NAMES, help="comma-separated learners")
    parser.add_argument("--seeds", type=_ints, default=default["seeds"].default, help="comma-separated seeds")
    parser.add_argument("--checkpoints", type=_ints, default=DEFAULT_CHECKPOINTS, help="comma-separated updates")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes per checkpoint")
    parser.add_argument("--preset", default="paper", help="MuJoCo preset of the source data and learner configs")
    parser.add_argument("--variant", default="default", help="label of the learner configs (with --set)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="awac.FIELD=VALUE")
    parser.add_argument("--workers", type=int, default=1, help="runs in parallel processes")
    parser.add_argument("--out", type=Path, default=Path("results/bench-quality"), help="output directory")
    args = parser.parse_args(argv)
    fields = {f.name for f in dataclasses.fields(BenchSettings)}
    values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in vars(args).items() if k in fields}
    return BenchSettings(**values), args.out


def main(argv: Sequence[str] | None = None) -> None:
    try:
        settings, out = parse_settings(argv)
        run_bench(settings, out)
    except ValueError as exc:  # a setting, a foreign directory: one line, before any run starts
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
