"""Continuous control under a dynamics shift: Gymnasium MuJoCo locomotion with ODRL's shifts.

The source is a Gymnasium MuJoCo task as it ships (``HalfCheetah-v5``, ``Walker2d-v5``, …); the target is the same
id with a shift (:mod:`shiftrl.envs.mujoco`: gravity, friction, broken joints, limb sizes). One run = one (method,
seed) of Algorithm 2. Its data, the same for every method of a seed:

* **source** — D4RL's form, made here (D4RL's and Minari's hosted datasets cannot be downloaded on this machine):

  - ``medium``: SAC trained in the source until its deterministic policy reaches **1/3 of D4RL's expert
    reference return** (D4RL's own definition of "medium": "a policy trained to approximately 1/3 the
    performance of the expert"), evaluated every ``sac_eval_every`` steps on ``sac_eval_episodes`` episodes and
    capped at ``sac_max_steps``; then ``n_source`` transitions of that policy, *stochastic* (D4RL: 1M; here a
    documented smaller N, see :data:`PRESETS`).
  - ``medium-replay``: every transition SAC saw up to that point (its replay buffer, random warm-up included).

  Both are cached by content id (:mod:`shiftrl.experiments.cache`, ``$SHIFTRL_CACHE/mujoco``): the SAC run once
  per (env, SAC config, stopping rule, seed), each dataset once per its config.
* **initial target** — ``n_initial_target`` transitions of a uniformly random policy in the target (its falls are
  not counted, as the gridworld's and highway's initial collisions are not).

Returns are reported raw and D4RL-normalised, 100·(J − J_random)/(J_expert − J_random), with D4RL's reference
scores (:data:`D4RL_REFERENCES`; D4RL ``infos.py``, measured on the v2 envs of mujoco-py; Gymnasium's v5 envs are
close but not identical, so a normalised score here is comparable in scale, not to the digit). Each record also
holds reference returns measured here: a random policy and the SAC policy, each in the source and in the target.

Falls are the collisions of this benchmark: the unhealthy terminations (``info["fall"]``) while collecting in the
target (Hopper, Walker2d, Ant; HalfCheetah cannot fall), counted per record, per iteration and as the longest run.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from shiftrl._io import atomic_write_text
from shiftrl.classifiers import ClassifierConfig
from shiftrl.config import ADDED_FIELD, config_id, to_dict
from shiftrl.data import RandomPolicy, TransitionDataset, collect
from shiftrl.envs.mujoco import FALL_KEY, MUJOCO_ENV_ID, MuJoCoShift, check_base_model, check_mujoco_id
from shiftrl.evaluation import (
    LAST_STD_SUFFIX,
    evaluate,
    last_iterations_std,
    record_float,
    summarise_episodes,
    summarise_evaluation,
)
from shiftrl.experiments.cache import cache_root, cached_dataset, cached_meta, file_lock, one_torch_thread
from shiftrl.experiments.runner import ProgressCallback
from shiftrl.experiments.sweeps import Experiment, run_experiment
from shiftrl.graph import GraphConfig, ProjectionEmbedding
from shiftrl.learners import AWACConfig, SACConfig, train_online
from shiftrl.transfer import TransferConfig, check_policy_support, run_transfer

__all__ = [
    "D4RL_REFERENCES",
    "EXPERIMENT",
    "NORMALISED_STABILITY_KEY",
    "PRESETS",
    "MuJoCoConfig",
    "SACRunConfig",
    "SourceDataConfig",
    "cache_dir",
    "d4rl_normalised",
    "make_target_data",
    "report",
    "run_mujoco",
    "sac_run",
    "source_data",
    "source_data_config",
    "sweep",
]

D4RL_REFERENCES: Mapping[str, tuple[float, float]] = {
    "HalfCheetah": (-280.178953, 12135.0),
    "Hopper": (-20.272305, 3234.3),
    "Walker2d": (1.629008, 4592.3),
    "Ant": (-325.6, 3879.7),
}
"""(J_random, J_expert) per task: D4RL's ``REF_MIN_SCORE`` / ``REF_MAX_SCORE`` (d4rl/infos.py)."""

_LOG = logging.getLogger("shiftrl.mujoco")

_CACHE_FORMAT = 1
"""Bumped when the way source data are produced changes without a config change (invalidates old entries)."""


def _task(env_id: str) -> str:
    return env_id.split("-", 1)[0]


NORMALISED_STABILITY_KEY = "eval_normalised" + LAST_STD_SUFFIX
"""The record's normalised stability: ``eval_return_last3_std`` on D4RL's scale, of the rows' ``eval_normalised``."""


def d4rl_normalised(env_id: str, value: float) -> float:
    """D4RL's normalised score 100·(J − J_random)/(J_expert − J_random) of return ``value`` in ``env_id``."""
    task = _task(env_id)
    if task not in D4RL_REFERENCES:
        raise ValueError(f"env_id: D4RL has no reference scores for {env_id!r} (known: {', '.join(D4RL_REFERENCES)})")
    lo, hi = D4RL_REFERENCES[task]
    return 100.0 * (float(value) - lo) / (hi - lo)


# ------------------------------------------------------------------------------------------------- configs
@dataclass(frozen=True)
class SACRunConfig:
    """The SAC run behind a source dataset; its :func:`~shiftrl.config.config_id` is the run's cache key."""

    env_id: str = "HalfCheetah-v5"
    """Gymnasium MuJoCo id of the source (no shift)."""
    sac: SACConfig = field(default_factory=lambda: SACConfig(learning_starts=5000))
    """SAC hyper-parameters (2×256, Haarnoja et al. 2018; 5,000 random warm-up steps as is usual on MuJoCo)."""
    expert_fraction: float = 1.0 / 3.0
    """Stop once the deterministic policy's mean return reaches this fraction of D4RL's expert reference
    (D4RL's "medium": about 1/3 of the expert)."""
    max_steps: int = 300_000
    """Cap on SAC's environment steps (a run that stops here keeps its last policy and says so)."""
    eval_every: int = 10_000
    """Environment steps between the stopping rule's evaluations."""
    eval_episodes: int = 5
    """Episodes of each of those evaluations."""
    seed: int = 0
    """Seed of the SAC run (resets, actions, network init)."""
    cache_format: int = _CACHE_FORMAT
    """Version of the way the run is made (part of the key)."""
    base_model: str = field(default="gymnasium", metadata=ADDED_FIELD)
    """``gymnasium`` (Gymnasium v5's model as it ships) or ``odrl`` (ODRL's base model; only Walker2d differs)."""

    def __post_init__(self) -> None:
        check_mujoco_id(self.env_id)
        check_base_model(self.base_model, self.env_id)
        if not 0.0 < self.expert_fraction <= 1.0:
            raise ValueError(f"expert_fraction: expected a fraction in (0, 1], got {self.expert_fraction}")
        for name in ("max_steps", "eval_every", "eval_episodes"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if self.seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {self.seed}")

    @property
    def stop_return(self) -> float:
        """The return at which SAC stops: ``expert_fraction`` × D4RL's expert reference."""
        return self.expert_fraction * D4RL_REFERENCES[_task(self.env_id)][1]

    def env_kwargs(self) -> dict[str, Any]:
        """``gym.make(MUJOCO_ENV_ID, **kwargs)`` of the source (no shift)."""
        return _source_kwargs(self.env_id, self.base_model)


def _source_kwargs(env_id: str, base_model: str) -> dict[str, Any]:
    # base_model only when it is not the default: the policy files and records of before keep their env kwargs.
    return {"env_id": env_id} | ({} if base_model == "gymnasium" else {"base_model": base_model})


@dataclass(frozen=True)
class SourceDataConfig:
    """Everything a source dataset depends on; its :func:`~shiftrl.config.config_id` is the cache key."""

    run: SACRunConfig = field(default_factory=SACRunConfig)
    """The SAC run."""
    kind: Literal["medium", "medium-replay"] = "medium"
    """``medium``: ``n_transitions`` of the stopped SAC policy, stochastic; ``medium-replay``: SAC's buffer."""
    n_transitions: int = 100_000
    """Transitions of a ``medium`` dataset (unused by ``medium-replay``, which holds what SAC saw)."""
    reference_episodes: int = 10
    """Episodes of the source reference evaluations (random and SAC policy, deterministic SAC)."""

    def __post_init__(self) -> None:
        if self.kind not in ("medium", "medium-replay"):
            raise ValueError(f"kind: expected 'medium' or 'medium-replay', got {self.kind!r}")
        for name in ("n_transitions", "reference_episodes"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")


@dataclass(frozen=True)
class MuJoCoConfig:
    """One MuJoCo run: the task and its shift, the source data, the target budget and Algorithm 2's parts."""

    env_id: str = "HalfCheetah-v5"
    """Gymnasium MuJoCo id; the source is the env as it ships, the target the same id with ``shift``."""
    shift: MuJoCoShift = field(default_factory=MuJoCoShift)
    """The target's dynamics shift (:class:`~shiftrl.envs.mujoco.MuJoCoShift`)."""
    dataset: Literal["medium", "medium-replay"] = "medium"
    """Source dataset kind (D4RL's names)."""
    sac: SACConfig = field(default_factory=lambda: SACConfig(learning_starts=5000))
    """SAC of the source data."""
    sac_expert_fraction: float = 1.0 / 3.0
    """SAC stops at this fraction of D4RL's expert return (D4RL's medium: 1/3)."""
    sac_max_steps: int = 300_000
    """Cap on SAC's environment steps."""
    sac_eval_every: int = 10_000
    """Environment steps between SAC's stopping evaluations."""
    sac_eval_episodes: int = 5
    """Episodes per stopping evaluation."""
    n_source: int = 100_000
    """Transitions of the ``medium`` dataset."""
    source_seed: int | None = 0
    """An integer: every run seed shares the source data of the SAC run with this seed (one SAC run per task, as
    one D4RL dataset per task). None: each run seed trains its own SAC."""
    n_initial_target: int = 5_000
    """Initial target transitions of a uniformly random policy (Algorithm 2's initial target data)."""
    reference_episodes: int = 10
    """Episodes of each reference evaluation (random and SAC policy, in the source and in the target)."""
    source_eval_episodes: int = 5
    """Episodes of the final policy in the *source* env (is the learner the bottleneck? compare with the
    dataset's own mean return)."""
    phi: Literal["pca", "kbins"] = "pca"
    """φ of the transition graph: ``pca`` (K-bins of the first ``phi_components`` principal components of the
    standardised observations) or ``kbins`` (K-bins of every raw feature, as for highway). Why a projection:
    K-bins of 17 raw features have 10¹⁷ cells and a key essentially never repeats (docs/method.md)."""
    phi_components: int = 3
    """Principal components binned by the ``pca`` φ."""
    transfer: TransferConfig = field(
        default_factory=lambda: TransferConfig(collision_key=FALL_KEY, graph=GraphConfig(n_bins=6, alpha=1e-3))
    )
    """Algorithm 2: method, iterations × extra interactions, learner, classifiers, graph (``graph.n_bins`` bins per
    component of φ; ``graph.action_n_bins`` per action dimension)."""
    task: str | None = field(default=None, metadata=ADDED_FIELD)
    """ODRL's task name (``shiftrl mujoco --task``, :mod:`shiftrl.envs.odrl`): ``env_id`` and ``shift`` must be
    its own, and every normalised score uses ODRL's reference returns of it. None: D4RL's references."""
    base_model: str = field(default="gymnasium", metadata=ADDED_FIELD)
    """Model of source and target: ``gymnasium`` (Gymnasium v5's, the default: the source data cached and the
    records committed were made on it) or ``odrl`` (ODRL's base model: Walker2d's right foot friction 0.9, not 1.9)."""

    def __post_init__(self) -> None:
        check_mujoco_id(self.env_id)
        check_base_model(self.base_model, self.env_id)
        if self.task is not None:
            from shiftrl.envs.odrl import odrl_task

            odrl = odrl_task(self.task)
            if (odrl.env_id, odrl.shift) != (self.env_id, self.shift):
                raise ValueError(
                    f"task: {self.task!r} is {odrl.env_id} with shift {odrl.shift.label()}, "
                    f"got env_id {self.env_id} with shift {self.shift.label()}"
                )
        if _task(self.env_id) not in D4RL_REFERENCES:
            raise ValueError(f"env_id: D4RL has no reference scores for {self.env_id!r} (known: Hopper, Walker2d, …)")
        for name in (
            "sac_max_steps",
            "sac_eval_every",
            "sac_eval_episodes",
            "n_source",
            "n_initial_target",
            "reference_episodes",
            "source_eval_episodes",
            "phi_components",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if self.source_seed is not None and self.source_seed < 0:
            raise ValueError(f"source_seed: expected None or a non-negative integer, got {self.source_seed}")
        if self.transfer.collision_key != FALL_KEY:
            raise ValueError(
                f"transfer.collision_key: falls are reported in {FALL_KEY!r}, got {self.transfer.collision_key!r}"
            )
        if self.phi not in ("pca", "kbins"):
            raise ValueError(f"phi: expected 'pca' or 'kbins', got {self.phi!r}")

    @property
    def method(self) -> str:
        """The method of this run (names the run id)."""
        return self.transfer.method

    def with_method(self, method: str) -> MuJoCoConfig:
        return replace(self, transfer=replace(self.transfer, method=method))

    def target_kwargs(self) -> dict[str, Any]:
        """``gym.make(MUJOCO_ENV_ID, **kwargs)`` of the target."""
        return {**_source_kwargs(self.env_id, self.base_model), **self.shift.to_kwargs()}

    def normalised(self, value: float) -> float:
        """The normalised score of return ``value``: ODRL's references of ``task`` if given, else D4RL's."""
        if self.task is None:
            return d4rl_normalised(self.env_id, value)
        from shiftrl.envs.odrl import odrl_task

        return odrl_task(self.task).normalised(value)


def source_data_config(config: MuJoCoConfig, seed: int) -> SourceDataConfig:
    """The source data a run of ``seed`` uses (the same for every method of that seed)."""
    run = SACRunConfig(
        env_id=config.env_id,
        sac=config.sac,
        expert_fraction=config.sac_expert_fraction,
        max_steps=config.sac_max_steps,
        eval_every=config.sac_eval_every,
        eval_episodes=config.sac_eval_episodes,
        seed=seed if config.source_seed is None else config.source_seed,
        base_model=config.base_model,
    )
    return SourceDataConfig(
        run=run, kind=config.dataset, n_transitions=config.n_source, reference_episodes=config.reference_episodes
    )


# ------------------------------------------------------------------------------------------- source data
def cache_dir() -> Path:
    """Where MuJoCo source data are cached: ``$SHIFTRL_CACHE/mujoco`` (default ``~/.cache/shiftrl/mujoco``)."""
    return cache_root() / "mujoco"


def _reference(
    env: gym.Env[Any, Any], env_id: str, policy: Any, episodes: int, rng: np.random.Generator
) -> dict[str, float]:
    res = evaluate(env, policy, episodes, rng, FALL_KEY)
    return summarise_evaluation(res, "fall_rate", functools.partial(d4rl_normalised, env_id))


def _sac_files(run: SACRunConfig, directory: Path) -> tuple[Path, Path, Path]:
    key = config_id(run)
    return directory / f"sac-{key}.npz", directory / f"sac-{key}.policy.pt", directory / f"sac-{key}.json"


def _build_sac_run(run: SACRunConfig) -> tuple[Any, TransitionDataset, dict[str, Any]]:
    history: list[dict[str, float]] = []
    eval_rng = np.random.default_rng(np.random.SeedSequence([run.seed, 0x5AC, 2]))
    with (
        one_torch_thread(),
        contextlib.closing(gym.make(MUJOCO_ENV_ID, **run.env_kwargs())) as env,
        contextlib.closing(gym.make(MUJOCO_ENV_ID, **run.env_kwargs())) as eval_env,
    ):

        def stop(learner: Any, t: int) -> bool:
            if t % run.eval_every:
                return False
            res = evaluate(eval_env, learner.as_policy(True, eval_rng), run.eval_episodes, eval_rng, FALL_KEY)
            history.append({"step": t, "mean_return": record_float(res.mean_return)})
            _LOG.info("SAC %s seed %d: step %d, return %.1f (stops at %.1f)", run.env_id, run.seed, t,
                      res.mean_return, run.stop_return)  # fmt: skip
            return res.mean_return >= run.stop_return

        rng = np.random.default_rng(np.random.SeedSequence([run.seed, 0x5AC]))
        sac, replay = train_online(
            env, run.max_steps, rng, config=run.sac, seed=run.seed, stop=stop, check_every=run.eval_every
        )
    reached = bool(history) and history[-1]["mean_return"] >= run.stop_return
    meta = {"steps": len(replay), "reached": reached, "stop_return": record_float(run.stop_return), "history": history}
    return sac, replay, meta


def sac_run(run: SACRunConfig, directory: Path | None = None) -> tuple[Any, TransitionDataset, dict[str, Any]]:
    """The SAC run of ``run``: (policy learner, every transition it saw, metadata), built once and cached.

    The metadata: ``steps`` (environment steps until it stopped), ``reached`` (whether the stopping return was
    reached before ``max_steps``), ``stop_return`` and the evaluation ``history``.
    """
    from shiftrl.policies import load_policy, policy_bytes

    directory = cache_dir() if directory is None else Path(directory)
    data_path, policy_path, meta_path = _sac_files(run, directory)
    with file_lock(directory / f".{data_path.stem}.lock"):
        if data_path.exists() and policy_path.exists() and meta_path.exists():
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
            return load_policy(policy_path), TransitionDataset.load(data_path), meta["sac"]
        sac, replay, meta = _build_sac_run(run)
        replay.save(data_path)
        from shiftrl._io import atomic_write_bytes

        atomic_write_bytes(policy_path, policy_bytes(sac, env_id=MUJOCO_ENV_ID, env_kwargs=run.env_kwargs()))
        atomic_write_text(meta_path, json.dumps({**to_dict(run), "sac": meta}, indent=2, sort_keys=True) + "\n")
        return load_policy(policy_path), replay, meta


def _check_cached(data: TransitionDataset, cfg: SourceDataConfig, path: Path) -> None:
    if cfg.kind == "medium" and len(data) != cfg.n_transitions:
        raise ValueError(f"{path}: holds {len(data)} transitions, expected {cfg.n_transitions}")
    if data.is_discrete:
        raise ValueError(f"{path}: discrete actions, expected a MuJoCo Box action space")
    if FALL_KEY not in data.infos:
        raise ValueError(f"{path}: no {FALL_KEY!r} info column")


def _build_source_data(cfg: SourceDataConfig, directory: Path) -> tuple[TransitionDataset, dict[str, Any]]:
    policy, replay, meta = sac_run(cfg.run, directory)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence([cfg.run.seed, 0xD4, 1]).spawn(4)]
    if cfg.kind == "medium-replay":
        data = replay
    else:
        with contextlib.closing(gym.make(MUJOCO_ENV_ID, **cfg.run.env_kwargs())) as env:
            data = collect(
                env, policy.learner.as_policy(False, rngs[0]), cfg.n_transitions, rngs[1], info_keys=(FALL_KEY,)
            )
    with contextlib.closing(gym.make(MUJOCO_ENV_ID, **cfg.run.env_kwargs())) as env:
        references = {
            "sac_source": _reference(
                env, cfg.run.env_id, policy.learner.as_policy(True, rngs[2]), cfg.reference_episodes, rngs[2]
            ),
            "random_source": _reference(
                env, cfg.run.env_id, RandomPolicy(env.action_space, rngs[3]), cfg.reference_episodes, rngs[3]
            ),
        }
    return data, {"references": references, "sac": meta}


def source_data(cfg: SourceDataConfig, directory: Path | None = None) -> TransitionDataset:
    """The source dataset of ``cfg``, from the cache or built (SAC run included) and cached atomically."""
    directory = cache_dir() if directory is None else Path(directory)
    return cached_dataset(
        cfg, directory, lambda: _build_source_data(cfg, directory), lambda d, p: _check_cached(d, cfg, p)
    )


def source_meta(cfg: SourceDataConfig, directory: Path | None = None) -> dict[str, Any]:
    """The references and SAC metadata stored with the source data of ``cfg`` (built with the data if missing)."""
    directory = cache_dir() if directory is None else Path(directory)
    ensure = lambda: source_data(cfg, directory)  # noqa: E731
    return {
        "references": cached_meta(cfg, directory, "references", ensure),
        "sac": cached_meta(cfg, directory, "sac", ensure),
    }


def target_references(cfg: SourceDataConfig, shift: MuJoCoShift, directory: Path | None = None) -> dict[str, Any]:
    """The random and SAC policies' returns in the target (cached by source config and shift)."""
    from shiftrl.policies import load_policy

    directory = cache_dir() if directory is None else Path(directory)
    key = config_id(cfg)[:12] + "-" + config_id(shift)[:12]
    path = directory / f"target-references-{key}.json"
    with file_lock(directory / f".target-references-{key}.lock"):
        if path.exists():
            return dict(json.loads(path.read_text(encoding="utf-8"))["references"])
        _, policy_path, _ = _sac_files(cfg.run, directory)
        source_data(cfg, directory)  # the SAC policy exists after this
        policy = load_policy(policy_path)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence([cfg.run.seed, 0xD4, 2]).spawn(2)]
        kwargs = {**cfg.run.env_kwargs(), **shift.to_kwargs()}
        with contextlib.closing(gym.make(MUJOCO_ENV_ID, **kwargs)) as env:
            refs = {
                "sac_target": _reference(
                    env, cfg.run.env_id, policy.learner.as_policy(True, rngs[0]), cfg.reference_episodes, rngs[0]
                ),
                "random_target": _reference(
                    env, cfg.run.env_id, RandomPolicy(env.action_space, rngs[1]), cfg.reference_episodes, rngs[1]
                ),
            }
        text = json.dumps({"shift": to_dict(shift), "references": refs}, indent=2, sort_keys=True) + "\n"
        atomic_write_text(path, text)
        # As read back from the cache (keys sorted): a record must not depend on whether this run built the entry.
        return dict(json.loads(text)["references"])


# ------------------------------------------------------------------------------------------------- one run
def _streams(seed: int) -> list[np.random.Generator]:
    # Independent streams per purpose: the data of a seed must not depend on the method that uses it.
    return [np.random.default_rng(s) for s in np.random.SeedSequence([seed, 0x4D4A]).spawn(3)]


def _target_env(config: MuJoCoConfig) -> gym.Env[Any, Any]:
    return gym.make(MUJOCO_ENV_ID, **config.target_kwargs())


def make_target_data(config: MuJoCoConfig, seed: int, env: gym.Env[Any, Any]) -> TransitionDataset:
    """The initial target dataset of a seed: a uniformly random policy in the target (``env``)."""
    rng_env, rng_policy, _ = _streams(seed)
    return collect(
        env, RandomPolicy(env.action_space, rng_policy), config.n_initial_target, rng_env, info_keys=(FALL_KEY,)
    )


def _embedding(config: MuJoCoConfig) -> Any:
    graph = config.transfer.graph
    if config.phi == "pca":
        return ProjectionEmbedding(config.phi_components, graph.n_bins, graph.bins_strategy, graph.random_state)
    from shiftrl.graph import KBinsEmbedding

    return KBinsEmbedding(graph.n_bins, graph.bins_strategy, graph.bins_features, graph.random_state)


def _episode_stats(data: TransitionDataset, config: MuJoCoConfig) -> dict[str, float]:
    """Mean return (raw and normalised), length and fall share over the complete episodes of ``data`` (a fall
    is an unhealthy termination)."""
    return summarise_episodes(data, data.terminations, "fall_rate", config.normalised)


def _renormalised(references: Mapping[str, Any], config: MuJoCoConfig) -> dict[str, Any]:
    """The cached references (normalised by D4RL's scores) with ``normalised`` from the task's references."""
    if config.task is None:
        return dict(references)
    return {k: {**v, "normalised": record_float(config.normalised(v["mean_return"]))} for k, v in references.items()}


def _correction_diagnostics(result: Any, source: TransitionDataset) -> dict[str, float]:
    """Eq. 14's Δr of the final classifiers on the source data (the printed method's correction, as it comes out)."""
    if result.classifier is None:
        return {}
    delta = np.asarray(
        result.classifier.delta_reward(source.observations, source.actions, source.next_observations), dtype=np.float64
    )
    return {
        "delta_r_mean": record_float(float(delta.mean())),
        "delta_r_std": record_float(float(delta.std())),
        "delta_r_min": record_float(float(delta.min())),
        "delta_r_max": record_float(float(delta.max())),
        "source_reward_mean": record_float(float(source.rewards.mean())),
    }


def run_mujoco(
    config: MuJoCoConfig,
    seed: int,
    progress: ProgressCallback | None = None,
    artifacts: dict[str, bytes] | None = None,
) -> dict[str, Any]:
    """One (method, seed) run: the seed's (cached) source data and random target data, then Algorithm 2.

    The record adds to Algorithm 2's: ``final_normalised`` (D4RL-normalised final return),
    ``eval_normalised_last3_std`` (its stability, as ``eval_return_last3_std``) and ``eval_normalised`` per iteration, ``falls`` (= ``collisions``), ``source_env_return`` (the final policy in
    the source env), the source data's statistics, the references, eq. 14's Δr on the source data
    (``correction``), and for graph collectors the mean ``graph_hit_rate`` and the states the graph holds.
    With ``artifacts`` (the runner's dict), the final policy goes in ``artifacts["policy.pt"]``.
    """
    src_cfg = source_data_config(config, seed)
    source = source_data(src_cfg)
    meta = source_meta(src_cfg)
    total = config.transfer.iterations + 1

    def tick(row: dict[str, Any]) -> None:
        row["eval_normalised"] = record_float(config.normalised(row["eval_return"]))
        if progress is not None:
            progress(int(row["iteration"]) + 1, total)

    with contextlib.closing(_target_env(config)) as env:
        target = make_target_data(config, seed, env)
        result = run_transfer(
            source, env, target, config.transfer, seed, embedding=_embedding(config), on_iteration=tick
        )
    record = result.record
    record["final_normalised"] = record_float(config.normalised(record["final_score"]))
    record[NORMALISED_STABILITY_KEY] = record_float(
        last_iterations_std([row["eval_normalised"] for row in record["iterations"]])
    )
    record["falls"] = record["collisions"]
    hits = [row["graph_hit_rate"] for row in record["iterations"] if "graph_hit_rate" in row]
    if hits:
        record["graph_hit_rate"] = record_float(float(np.mean(hits)))
        record["graph_vertices"] = record_float(
            float(np.mean([r["graph_vertices"] for r in record["iterations"] if "graph_vertices" in r]))
        )
        kept = [r["source_kept"] / max(r["source_total"], 1) for r in record["iterations"] if "source_kept" in r]
        record["source_kept_share"] = record_float(float(np.mean(kept)))
    _, _, rng_eval = _streams(seed)
    with contextlib.closing(gym.make(MUJOCO_ENV_ID, **src_cfg.run.env_kwargs())) as src_env:
        res = evaluate(
            src_env, result.learner.as_policy(True, rng_eval), config.source_eval_episodes, rng_eval, FALL_KEY
        )
    record["source_env_return"] = record_float(res.mean_return)
    record["source_env_normalised"] = record_float(config.normalised(res.mean_return))
    record["correction"] = _correction_diagnostics(result, source)
    record["source_data"] = {
        "id": config_id(src_cfg),
        "kind": src_cfg.kind,
        "sac_seed": src_cfg.run.seed,
        "sac_steps": meta["sac"]["steps"],
        "sac_reached_stop_return": meta["sac"]["reached"],
        "transitions": len(source),
        "episodes": _episode_stats(source, config),
    }
    record["n_initial_target"] = config.n_initial_target
    record["initial_target"] = _episode_stats(target.subset(slice(0, config.n_initial_target)), config)
    record["references"] = _renormalised({**meta["references"], **target_references(src_cfg, config.shift)}, config)
    record["env_id"] = config.env_id
    record["shift"] = config.shift.label()
    if config.task is not None:  # records without a task keep their keys
        record["task"] = config.task
    if config.task is not None or config.base_model != "gymnasium":
        record["base_model"] = config.base_model
    if artifacts is not None:
        from shiftrl.policies import policy_bytes

        artifacts["policy.pt"] = policy_bytes(
            result.learner,
            env_id=MUJOCO_ENV_ID,
            env_kwargs=config.target_kwargs(),
            metadata={"experiment": "mujoco", "method": config.method, "seed": seed, "collision_key": FALL_KEY},
        )
    return record


# ------------------------------------------------------------------------------------------------ presets
MUJOCO_AWAC = AWACConfig()
"""AWAC on MuJoCo: :class:`~shiftrl.learners.AWACConfig`'s defaults (2×256 networks, batch 256, the field's sizes;
since 2026-12-22 advantages in units of their batch std at λ = 1, the same on every benchmark). Before, this
preset set λ = 1, the AWAC paper's and d3rlpy's MuJoCo value, on advantages in reward units."""


def _transfer(**kwargs: Any) -> TransferConfig:
    kwargs.setdefault("collision_key", FALL_KEY)
    kwargs.setdefault("awac", MUJOCO_AWAC)
    # φ: 6 quantile bins on each of 3 principal components (216 cells; measured hit rates in docs/results.md);
    # α = 1e-3 keeps eq. 7's count bonus a tie-breaker against per-step rewards of ~1–10 (as on highway).
    kwargs.setdefault("graph", GraphConfig(n_bins=6, alpha=1e-3, action_n_bins=3))
    return TransferConfig(**kwargs)


PRESETS: dict[str, MuJoCoConfig] = {
    "paper": MuJoCoConfig(
        n_source=100_000,
        n_initial_target=5_000,
        transfer=_transfer(
            iterations=5,
            steps_per_iteration=1000,
            initial_learner_steps=10_000,
            learner_steps_per_iteration=1500,
            eval_episodes=10,
            interim_eval_episodes=3,
            classifier=ClassifierConfig(steps=3000, update_steps=500),
        ),
    ),
    "quick": MuJoCoConfig(
        n_source=20_000,
        n_initial_target=2_000,
        reference_episodes=5,
        source_eval_episodes=2,
        transfer=_transfer(
            iterations=3,
            steps_per_iteration=500,
            initial_learner_steps=3000,
            learner_steps_per_iteration=1000,
            eval_episodes=3,
            interim_eval_episodes=1,
            classifier=ClassifierConfig(steps=1000, update_steps=200),
        ),
    ),
    "smoke": MuJoCoConfig(
        sac=SACConfig(hidden_sizes=(32, 32), batch_size=32, learning_starts=100),
        sac_max_steps=400,
        sac_eval_every=200,
        sac_eval_episodes=1,
        n_source=300,
        n_initial_target=200,
        reference_episodes=1,
        source_eval_episodes=1,
        transfer=_transfer(
            iterations=2,
            steps_per_iteration=60,
            initial_learner_steps=20,
            learner_steps_per_iteration=10,
            eval_episodes=1,
            learner_steps_from="budget",  # the plumbing at a tiny fixed budget, not the data's horizon
            classifier=ClassifierConfig(hidden_sizes=(32, 32), batch_size=64, steps=30, update_steps=10),
            awac=AWACConfig(hidden_sizes=(32, 32), batch_size=32),
        ),
    ),
}
"""``paper`` (the benchmark: 100k source transitions of the medium policy, 5k random target transitions plus
5 × 1,000 collected = 10k target interactions, 17.5k AWAC updates; sized so that a development task's main
methods × 5 seeds fit in 90 minutes on 2 cores, docs/results.md), ``quick`` (development: the same shape,
~6k updates, about 2 minutes a run) and ``smoke`` (CLI tests: tiny networks and a 400-step SAC). Every preset
shares one SAC run per task (the same :class:`SACRunConfig`) except ``smoke``."""


# -------------------------------------------------------------------------------------------------- report
_REFERENCE_LABELS = {
    "sac_source": "SAC policy (source)",
    "sac_target": "SAC policy (target)",
    "random_target": "random policy (target)",
}
"""The reference returns shown in the report, with their labels."""


def reference_scores(records: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean over the distinct source datasets of the records of each reference (return, normalised, falls)."""
    from shiftrl.report import mean_references

    return mean_references(
        records,
        _REFERENCE_LABELS,
        {"final_score": "mean_return", "final_normalised": "normalised", "final_crash_rate": "fall_rate"},
    )


def _dataset_rows(records: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    rows = reference_scores(records)
    per_source = {r["source_data"]["id"]: r["source_data"] for r in records if "source_data" in r}
    if per_source:
        stats = [s["episodes"] for s in per_source.values()]
        rows["source dataset (its episodes)"] = {
            "final_score": float(np.mean([s["mean_return"] for s in stats])),
            "final_normalised": float(np.mean([s["normalised"] for s in stats])),
            "final_crash_rate": float(np.mean([s["fall_rate"] for s in stats])),
        }
    return rows


TABLE_METRICS: tuple[str, ...] = (
    "final_normalised",
    NORMALISED_STABILITY_KEY,
    "final_score",
    "falls",
    "longest_collision_run",
    "source_env_normalised",
)
"""The table's columns: final return (D4RL-normalised, its std over the last 3 iterations, and raw) in the
target, falls while collecting (and their longest run within one episode), and the final policy's normalised
return in the source env."""


def _method_section(records: list[dict[str, Any]], out: Path) -> dict[str, Path]:
    """Append per method: Δr of eq. 14 on the source (final classifiers), and the graph's hit rate and size."""
    from shiftrl.report import mean_ci, methods_in_order

    def cell(values: list[float]) -> str:
        mean, low, high = mean_ci(values)
        return f"{mean:.3g}" + (f" [{low:.3g}, {high:.3g}]" if np.isfinite(low) else "")

    rows = []
    for method in methods_in_order(records):
        recs = [r for r in records if r["method"] == method]
        corr = [r["correction"] for r in recs if r.get("correction")]
        graph = [r for r in recs if "graph_hit_rate" in r]
        if not corr and not graph:
            continue
        cells = [method, str(len(recs))]
        cells.append(cell([c["delta_r_mean"] for c in corr]) if corr else "—")
        cells.append(cell([c["delta_r_std"] for c in corr]) if corr else "—")
        for key in ("graph_hit_rate", "graph_vertices", "source_kept_share"):
            cells.append(cell([float(r[key]) for r in graph]) if graph else "—")
        rows.append("| " + " | ".join(cells) + " |")
    if not rows:
        return {}
    table = out / "table.md"
    text = table.read_text(encoding="utf-8")
    text += (
        "\n## Source correction and transition graph\n\nPer run: eq. 14's Δr over the source data with the final "
        "classifiers; the graph's hit rate (share of collection steps on which the graph chose the action), its vertices "
        "(states φ(s)) and the source share kept by η, means over iterations. Then mean [95% CI] over seeds.\n\n"
        "| method | n | Δr mean | Δr std | graph hit rate | graph vertices | source kept |\n"
        "|---|---:|---:|---:|---:|---:|---:|\n" + "\n".join(rows) + "\n"
    )
    atomic_write_text(table, text)
    return {}


def report(out: Path) -> dict[str, Path]:
    """``table.md`` (normalised and raw final return, falls, source-env return; reference rows; Δr and graph
    statistics) and ``curves.png`` (normalised return with the reference lines, cumulative falls)."""
    from shiftrl.report import CurveFigure, build_report, load_records

    records = load_records(Path(out))
    title = "MuJoCo under a dynamics shift"
    if records:
        title = f"MuJoCo: {records[0].get('env_id', '?')}, target shift {records[0].get('shift', '?')}"
    return build_report(
        out,
        metrics=TABLE_METRICS,
        extra_rows=_dataset_rows,
        figures=(CurveFigure(name="curves", x="target_interactions", ys=("eval_normalised", "collisions_cumulative")),),
        extra=(_method_section,),
        title=title,
        reference_lines=lambda recs: {
            "eval_normalised": {label: ref["final_normalised"] for label, ref in reference_scores(recs).items()}
        },
    )


def sweep(
    *,
    preset: str,
    methods: Sequence[str],
    seeds: Sequence[int],
    out: Path,
    **kwargs: Any,
) -> list[dict[str, Any]]:
    """``shiftrl mujoco``: every method × seed, then the report (the shared SAC run is built by the first run)."""
    return run_experiment(EXPERIMENT, preset=preset, methods=methods, seeds=seeds, out=out, **kwargs)


def check(config: MuJoCoConfig) -> None:
    """Fail before any run where ``config`` cannot run: the env and its shift's names, and the method's parts."""
    with contextlib.closing(_target_env(config)) as env:  # unknown joints/geoms raise here, naming the field
        check_policy_support(config.transfer, env.action_space)


EXPERIMENT = Experiment(name="mujoco", presets=PRESETS, run_fn=run_mujoco, report=report, check=check)
