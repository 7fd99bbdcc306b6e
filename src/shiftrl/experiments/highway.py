"""The highway experiment of §5.2 (Figure 4): expressway (fast traffic) → city way (slow traffic).

One run = one (method, seed) of Algorithm 2 on :class:`~shiftrl.envs.highway.SpeedShiftHighwayEnv`. Its data, the
same for every method of a seed:

* **source** — every transition of a SAC run of ``n_source`` steps in the expressway (§5.2: "we interact 100k
  steps with the source domain and save all transitions", random warm-up included). It is the expensive part, so
  it is cached on disk (:func:`source_data`), keyed by the content hash of its :class:`SourceDataConfig`
  (domains, SAC config, steps, SAC seed). By default the source data is **per seed** (the SAC seed is the run
  seed, so seeds are independent replicates of the whole pipeline); ``source_seed`` makes every seed share one
  SAC run instead.
* **initial target** — ``n_initial_target`` transitions of a uniformly random policy in the city way (its
  collisions are not counted, as in the paper).

Metrics as Figure 4: per iteration the evaluation return of the deterministic policy in the city way
(``eval_return``, with ``eval_crash_rate``) and the collisions during the extra target interactions
(``collisions``, ``collisions_cumulative``); for ours also the graph hit rate (the fraction of collection steps
on which the graph, not the learned policy, chose the action).

Parallelism: the runner executes one run per core; inside a run the target environment is one in-process copy
(``n_envs = 1``, the default, so a sweep never oversubscribes the cores) or an :class:`~shiftrl.envs.pool.EnvPool`
of ``n_envs`` worker processes that collect and evaluate their shares independently (for a single run on an
otherwise idle machine).
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from shiftrl._io import atomic_write_text
from shiftrl.classifiers import ClassifierConfig
from shiftrl.config import config_id
from shiftrl.data import RandomPolicy, TransitionDataset, collect
from shiftrl.envs.highway import kinematics_features
from shiftrl.envs.pool import EnvPool
from shiftrl.envs.vector import make_vector_env
from shiftrl.evaluation import evaluate, record_float, summarise_episodes, summarise_evaluation
from shiftrl.experiments.cache import CACHE_ENV, cache_root, cached_dataset, cached_meta, one_torch_thread
from shiftrl.experiments.runner import ProgressCallback
from shiftrl.experiments.sweeps import Experiment, run_experiment
from shiftrl.graph import BinsStrategy, GraphConfig, KBinsEmbedding
from shiftrl.learners import AWACConfig, SACConfig, train_online
from shiftrl.transfer import STABILITY_KEY, TransferConfig, check_policy_support, run_transfer

__all__ = [
    "CACHE_ENV",
    "EXPERIMENT",
    "PRESETS",
    "SAFETY_METRICS",
    "SOURCE_ENV_ID",
    "TARGET_ENV_ID",
    "DomainsConfig",
    "HighwayConfig",
    "KinematicsEmbedding",
    "SourceDataConfig",
    "cache_dir",
    "make_target_data",
    "reference_scores",
    "report",
    "run_highway",
    "source_data",
    "source_data_config",
    "source_references",
    "sweep",
]

SOURCE_ENV_ID = "shiftrl/Highway-expressway-v0"
TARGET_ENV_ID = "shiftrl/Highway-cityway-v0"

_CACHE_FORMAT = 2
"""Bumped when the way source data are produced changes without a config change (invalidates old entries).
2: the entry's ``.json`` also holds the reference returns (SAC policy and random policy, :func:`source_references`)."""


# ------------------------------------------------------------------------------------------------- configs
@dataclass(frozen=True)
class DomainsConfig:
    """The expressway/city-way pair: the other vehicles' speed distributions and what both domains share."""

    source_speed_mean: float = 30.0
    """Mean [m/s] of the other vehicles' initial and target speeds in the source (expressway)."""
    target_speed_mean: float = 20.0
    """Mean [m/s] of the other vehicles' speeds in the target (city way)."""
    speed_std: float = 2.0
    """Std [m/s] of the other vehicles' speeds in both domains."""
    duration: int = 30
    """Episode length [s] in both domains (at the 5 Hz policy frequency: 5 × duration steps, then truncation)."""
    continuous_actions: bool = False
    """ContinuousAction (steering, acceleration) instead of DiscreteMetaAction (5 meta-actions)."""

    def __post_init__(self) -> None:
        for name in ("source_speed_mean", "target_speed_mean"):
            if not 10.0 <= getattr(self, name) <= 40.0:
                raise ValueError(
                    f"{name}: expected a speed in [10, 40] m/s (the speed clip), got {getattr(self, name)}"
                )
        if not 0.0 <= self.speed_std <= 10.0:
            raise ValueError(f"speed_std: expected a std in [0, 10] m/s, got {self.speed_std}")
        if self.duration < 1:
            raise ValueError(f"duration: expected a positive integer number of seconds, got {self.duration}")

    def env_config(self, domain: str) -> dict[str, Any]:
        """The ``SpeedShiftHighwayEnv`` config overrides of ``domain`` (``"expressway"`` or ``"cityway"``)."""
        if domain not in ("expressway", "cityway"):
            raise ValueError(f"domain: expected 'expressway' or 'cityway', got {domain!r}")
        mean = self.source_speed_mean if domain == "expressway" else self.target_speed_mean
        action = "ContinuousAction" if self.continuous_actions else "DiscreteMetaAction"
        return {
            "other_speed_mean": float(mean),
            "other_speed_std": float(self.speed_std),
            "duration": int(self.duration),
            "action": {"type": action},
        }


@dataclass(frozen=True)
class SourceDataConfig:
    """Everything the source dataset depends on; its :func:`~shiftrl.config.config_id` is the cache key."""

    domains: DomainsConfig = field(default_factory=DomainsConfig)
    """The domains (the source data come from the expressway)."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC hyper-parameters of the source run."""
    steps: int = 100_000
    """SAC environment steps = source transitions (every one is kept)."""
    seed: int = 0
    """Seed of the SAC run (environment resets, actions, network init)."""
    reference_episodes: int = 100
    """Episodes of the reference evaluations stored with the data: the trained SAC policy in both domains and a
    uniformly random policy in the city way (the report's reference lines)."""
    cache_format: int = _CACHE_FORMAT
    """Version of the way source data are produced (part of the key: a new version never reads an old entry)."""

    def __post_init__(self) -> None:
        if self.steps <= 0:
            raise ValueError(f"steps: expected a positive integer, got {self.steps}")
        if self.seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {self.seed}")
        if self.reference_episodes <= 0:
            raise ValueError(f"reference_episodes: expected a positive integer, got {self.reference_episodes}")


@dataclass(frozen=True)
class HighwayConfig:
    """One highway run: the domains, the source SAC run, the data budgets and the Algorithm 2 configuration."""

    domains: DomainsConfig = field(default_factory=DomainsConfig)
    """Expressway (source) and city way (target)."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC of the source run (§5.2: SAC; the paper's 2×256 networks)."""
    n_source: int = 100_000
    """SAC steps in the expressway; all of its transitions are the source data (§5.2: 100k)."""
    source_seed: int | None = None
    """None: each run seed trains its own SAC (seed = run seed; seeds are independent replicates). An integer: every
    seed shares the source data of the SAC run with this seed."""
    n_initial_target: int = 10_000
    """Initial city-way transitions from a uniformly random policy (§5.2: 10k)."""
    reference_episodes: int = 100
    """Episodes of each reference evaluation stored with the source data (the SAC policy in both domains, a
    random policy in the city way): the report's reference lines."""
    n_envs: int = 1
    """Target environment copies per run for collection and evaluation; > 1 runs them in that many worker
    processes (EnvPool), each collecting / evaluating its share with a copy of the policy. Keep 1 when a sweep
    already runs one run per core."""
    transfer: TransferConfig = field(default_factory=lambda: TransferConfig(collision_key="crashed"))
    """Algorithm 2: method, iterations × extra interactions, learner, classifiers, graph (φ: K-bins of
    ``kinematics_features`` with ``graph.n_bins``/``graph.bins_strategy``; ``graph.bins_features`` indexes those
    features)."""

    def __post_init__(self) -> None:
        for name in ("n_source", "n_initial_target", "n_envs", "reference_episodes"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if self.source_seed is not None and self.source_seed < 0:
            raise ValueError(f"source_seed: expected None or a non-negative integer, got {self.source_seed}")
        if self.transfer.collision_key != "crashed":
            raise ValueError(
                f"transfer.collision_key: highway-env reports collisions in 'crashed', got {self.transfer.collision_key!r}"
            )

    @property
    def method(self) -> str:
        """The method of this run (names the run id)."""
        return self.transfer.method

    def with_method(self, method: str) -> HighwayConfig:
        return replace(self, transfer=replace(self.transfer, method=method))


def source_data_config(config: HighwayConfig, seed: int) -> SourceDataConfig:
    """The source data a run of ``seed`` uses (the same for every method of that seed)."""
    sac_seed = seed if config.source_seed is None else config.source_seed
    return SourceDataConfig(
        domains=config.domains,
        sac=config.sac,
        steps=config.n_source,
        seed=sac_seed,
        reference_episodes=config.reference_episodes,
    )


# ------------------------------------------------------------------------------------------- source cache
def cache_dir() -> Path:
    """Where source datasets are cached: ``$SHIFTRL_CACHE/highway`` (default ``~/.cache/shiftrl/highway``)."""
    return cache_root() / "highway"


def _check_cached(data: TransitionDataset, cfg: SourceDataConfig, path: Path) -> None:
    if len(data) != cfg.steps:
        raise ValueError(f"{path}: holds {len(data)} transitions, expected {cfg.steps}")
    if data.obs_shape != (5, 5):
        raise ValueError(f"{path}: observation shape {data.obs_shape}, expected (5, 5) Kinematics")
    if data.is_discrete == cfg.domains.continuous_actions:
        raise ValueError(f"{path}: action type does not match continuous_actions={cfg.domains.continuous_actions}")
    if "crashed" not in data.infos:
        raise ValueError(f"{path}: no 'crashed' info column")


def _reference(
    env_id: str, cfg: SourceDataConfig, domain: str, policy: Any, rng: np.random.Generator
) -> dict[str, float]:
    env = gym.make(env_id, config=cfg.domains.env_config(domain))
    try:
        return summarise_evaluation(evaluate(env, policy, cfg.reference_episodes, rng, "crashed"))
    finally:
        env.close()


def build_source_data(cfg: SourceDataConfig) -> tuple[TransitionDataset, dict[str, dict[str, float]]]:
    """Train SAC in the expressway for ``cfg.steps`` steps; return every transition it saw and the references.

    The references (``cfg.reference_episodes`` episodes each, deterministic SAC policy): ``sac_expressway`` (how
    well SAC drives where it was trained), ``sac_cityway`` (the same policy in the target domain — what a policy
    that ignores the shift gets) and ``random_cityway`` (a uniformly random policy in the target). No caching.
    """
    with one_torch_thread():
        with contextlib.closing(gym.make(SOURCE_ENV_ID, config=cfg.domains.env_config("expressway"))) as env:
            rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0x5AC]))
            sac, data = train_online(env, cfg.steps, rng, config=cfg.sac, seed=cfg.seed, progress=False)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence([cfg.seed, 0x5AC, 1]).spawn(5)]
        with contextlib.closing(gym.make(TARGET_ENV_ID, config=cfg.domains.env_config("cityway"))) as probe:
            random_policy = RandomPolicy(probe.action_space, rngs[3])
        references = {
            "sac_expressway": _reference(SOURCE_ENV_ID, cfg, "expressway", sac.as_policy(True, rngs[0]), rngs[1]),
            "sac_cityway": _reference(TARGET_ENV_ID, cfg, "cityway", sac.as_policy(True, rngs[0]), rngs[2]),
            "random_cityway": _reference(TARGET_ENV_ID, cfg, "cityway", random_policy, rngs[4]),
        }
    return data, references


def source_references(cfg: SourceDataConfig, directory: Path | None = None) -> dict[str, dict[str, float]]:
    """The reference returns stored with the source data of ``cfg`` (built with the data if missing)."""
    directory = cache_dir() if directory is None else Path(directory)
    return dict(cached_meta(cfg, directory, "references", lambda: source_data(cfg, directory)))


def source_data(cfg: SourceDataConfig, directory: Path | None = None) -> TransitionDataset:
    """The source dataset of ``cfg``: read from the cache, or built by SAC and cached (atomically) if missing.

    The entry is ``<directory>/<config_id(cfg)>.npz`` (default directory: :func:`cache_dir`) with the config
    beside it as ``.json``; a file that cannot be read or does not match ``cfg`` is reported on stderr and rebuilt.
    A file lock makes concurrent calls for the same ``cfg`` build it once (:mod:`shiftrl.experiments.cache`).
    """
    directory = cache_dir() if directory is None else Path(directory)

    def build() -> tuple[TransitionDataset, dict[str, Any]]:
        data, references = build_source_data(cfg)
        return data, {"references": references}

    return cached_dataset(cfg, directory, build, lambda data, path: _check_cached(data, cfg, path))


# ---------------------------------------------------------------------------------------------- φ embedding
class KinematicsEmbedding:
    """φ for Kinematics observations: K-bins of :func:`~shiftrl.envs.highway.kinematics_features` (8 features).

    ``keys(obs) = KBinsEmbedding.keys(kinematics_features(obs))``: ego lane and speed, gap and relative speed of
    the nearest vehicle ahead in each lane. ``features`` indexes those 8 columns (None: all of them).
    """

    def __init__(
        self,
        n_bins: int = 10,
        strategy: BinsStrategy = "quantile",
        features: Sequence[int] | None = None,
        random_state: int = 0,
        lanes_count: int = 3,
    ) -> None:
        if lanes_count < 1:
            raise ValueError(f"KinematicsEmbedding.lanes_count: expected an integer >= 1, got {lanes_count}")
        self.lanes_count = int(lanes_count)
        self.kbins = KBinsEmbedding(n_bins, strategy, features, random_state)

    def features(self, observations: np.ndarray) -> np.ndarray:
        """The ``(N, 2 + 2 × lanes)`` driving features φ bins."""
        return kinematics_features(np.asarray(observations), self.lanes_count)

    def fit(self, observations: np.ndarray) -> KinematicsEmbedding:
        self.kbins.fit(self.features(observations))
        return self

    def keys(self, observations: np.ndarray) -> np.ndarray:
        return self.kbins.keys(self.features(observations))

    def state_dict(self) -> dict[str, np.ndarray]:
        state = {f"kbins/{k}": v for k, v in self.kbins.state_dict().items()}
        state.update(type=np.array("kinematics"), lanes_count=np.array(self.lanes_count))
        return state

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        kind = str(np.asarray(state.get("type", "")))
        if kind != "kinematics":
            raise ValueError(f"state dict: expected an embedding of type 'kinematics', got {kind!r}")
        self.lanes_count = int(np.asarray(state["lanes_count"]))
        self.kbins.load_state_dict({k.split("/", 1)[1]: v for k, v in state.items() if k.startswith("kbins/")})


def _embedding(graph: GraphConfig) -> KinematicsEmbedding:
    return KinematicsEmbedding(graph.n_bins, graph.bins_strategy, graph.bins_features, graph.random_state)


# ------------------------------------------------------------------------------------------------- one run
def _streams(seed: int) -> list[np.random.Generator]:
    # Independent streams per purpose: the data of a seed must not depend on the method that uses it.
    return [np.random.default_rng(s) for s in np.random.SeedSequence([seed, 0x41647]).spawn(2)]


def _target_env(config: HighwayConfig, seed: int) -> gym.vector.VectorEnv[Any, Any, Any] | EnvPool:
    kwargs = {"config": config.domains.env_config("cityway")}
    if config.n_envs > 1:
        return EnvPool(TARGET_ENV_ID, config.n_envs, seed, kwargs)
    return make_vector_env(TARGET_ENV_ID, 1, seed, kwargs, asynchronous=False)


def make_target_data(
    config: HighwayConfig, seed: int, env: gym.vector.VectorEnv[Any, Any, Any] | EnvPool
) -> TransitionDataset:
    """The initial target dataset of a seed: a uniformly random policy in the city way (``env``)."""
    rng_env, rng_policy = _streams(seed)
    policy = RandomPolicy(env.single_action_space, rng_policy)
    return collect(env, policy, config.n_initial_target, rng_env, info_keys=(config.transfer.collision_key,))


def _episode_stats(data: TransitionDataset) -> dict[str, float]:
    """Mean return, length and crash share over the complete episodes of ``data``."""
    return summarise_episodes(data, data.infos["crashed"])


def run_highway(
    config: HighwayConfig,
    seed: int,
    progress: ProgressCallback | None = None,
    artifacts: dict[str, bytes] | None = None,
) -> dict[str, Any]:
    """One (method, seed) run: the seed's (cached) source data and random target data, then Algorithm 2.

    With ``artifacts`` (the runner's dict), the final policy goes in ``artifacts["policy.pt"]``.
    """
    src_cfg = source_data_config(config, seed)
    source = source_data(src_cfg)
    total = config.transfer.iterations + 1

    def tick(row: dict[str, Any]) -> None:
        if progress is not None:
            progress(int(row["iteration"]) + 1, total)

    with contextlib.closing(_target_env(config, seed)) as env:
        target = make_target_data(config, seed, env)
        embedding = _embedding(config.transfer.graph)
        result = run_transfer(source, env, target, config.transfer, seed, embedding=embedding, on_iteration=tick)
    record = result.record
    hits = [row["graph_hit_rate"] for row in record["iterations"] if "graph_hit_rate" in row]
    if hits:
        record["graph_hit_rate"] = record_float(float(np.mean(hits)))
    n_source = len(source)
    last = slice(n_source - n_source // 5, n_source)  # SAC's last 20%: what the trained source policy does
    record["source_data"] = {
        "id": config_id(src_cfg),
        "sac_seed": src_cfg.seed,
        "transitions": n_source,
        "all": _episode_stats(source),
        "last_20pct": _episode_stats(source.subset(last)),
    }
    record["n_initial_target"] = config.n_initial_target
    record["initial_target"] = _episode_stats(target.subset(slice(0, config.n_initial_target)))
    record["references"] = source_references(src_cfg)
    if artifacts is not None:
        from shiftrl.policies import policy_bytes

        artifacts["policy.pt"] = policy_bytes(
            result.learner,
            env_id=TARGET_ENV_ID,
            env_kwargs={"config": config.domains.env_config("cityway")},
            metadata={
                "experiment": "highway",
                "method": config.method,
                "seed": seed,
                "collision_key": config.transfer.collision_key,
            },
        )
    return record


# ------------------------------------------------------------------------------------------------ presets
def _transfer(**kwargs: Any) -> TransferConfig:
    kwargs.setdefault("collision_key", "crashed")
    # Per-step env reward is in [0, 1]; r_int of a once-visited state among ~10⁴ transitions is ~10²: α = 1e-3
    # makes novelty a tie-breaker (~0.1) instead of the objective. 4 quantile bins on 8 features keep graph hits
    # frequent (10 bins: ~10⁸ cells for ~10⁴ transitions).
    kwargs.setdefault("graph", GraphConfig(n_bins=4, alpha=1e-3))
    return TransferConfig(**kwargs)


PRESETS: dict[str, HighwayConfig] = {
    "paper": HighwayConfig(
        source_seed=0,
        transfer=_transfer(
            iterations=10,
            steps_per_iteration=1000,
            eval_episodes=100,
            interim_eval_episodes=20,
            initial_learner_steps=20_000,
            learner_steps_per_iteration=2000,
        ),
    ),
    "quick": HighwayConfig(
        sac=SACConfig(learning_starts=1000),
        n_source=10_000,
        source_seed=0,
        n_initial_target=2_000,
        transfer=_transfer(
            iterations=5,
            steps_per_iteration=500,
            eval_episodes=20,
            initial_learner_steps=10_000,
            learner_steps_per_iteration=2000,
            classifier=ClassifierConfig(steps=1000, update_steps=200),
        ),
    ),
    "smoke": HighwayConfig(
        domains=DomainsConfig(duration=4),
        sac=SACConfig(hidden_sizes=(32, 32), learning_starts=100, batch_size=32),
        n_source=300,
        n_initial_target=200,
        reference_episodes=2,
        transfer=_transfer(
            iterations=2,
            steps_per_iteration=60,
            eval_episodes=1,
            initial_learner_steps=20,
            learner_steps_per_iteration=10,
            learner_steps_from="budget",  # the plumbing at a tiny fixed budget, not the data's horizon
            classifier=ClassifierConfig(hidden_sizes=(32, 32), batch_size=64, steps=30, update_steps=10),
            awac=AWACConfig(hidden_sizes=(32, 32), batch_size=32),
        ),
    ),
}
"""``paper`` (§5.2 budgets; one run takes 6–9 min on a core, so source, target, darc, ours and ours-filtered × 5
seeds take about 1 h 50 min on 2 cores, the shared 100k-step SAC run included), ``quick`` (the same shape,
smaller: a run takes ~3 min) and ``smoke`` (CLI tests: 4-second episodes, tiny networks). Measured in
docs/results.md."""


# -------------------------------------------------------------------------------------------------- report
def _graph_section(records: list[dict[str, Any]], out: Path) -> dict[str, Path]:
    """Append the graph statistics of the graph-collecting methods (hit rate, size, kept source share) to table.md."""
    from shiftrl.report import mean_ci

    rows = []
    for method in dict.fromkeys(r["method"] for r in records):
        recs = [r for r in records if r["method"] == method and "graph_hit_rate" in r]
        if not recs:
            continue
        cells = [method, str(len(recs))]
        per_iter = [[row for row in r["iterations"] if "graph_hit_rate" in row] for r in recs]
        for values in (
            [r["graph_hit_rate"] for r in recs],
            [float(np.mean([row["graph_vertices"] for row in it])) for it in per_iter],
            [float(np.mean([row["source_kept"] / max(row["source_total"], 1) for row in it])) for it in per_iter],
        ):
            mean, low, high = mean_ci(values)
            cells.append(f"{mean:.3g}" + (f" [{low:.3g}, {high:.3g}]" if np.isfinite(low) else ""))
        rows.append("| " + " | ".join(cells) + " |")
    if not rows:
        return {}
    table = out / "table.md"
    text = table.read_text(encoding="utf-8")
    text += (
        "\n## Transition graph (Algorithm 1)\n\nPer run: mean over iterations; then mean [95% CI] over seeds.\n\n"
        "| method | n | graph hit rate | vertices | source kept (q_SAS > η) |\n|---|---:|---:|---:|---:|\n"
        + "\n".join(rows)
        + "\n"
    )
    atomic_write_text(table, text)
    return {}


_REFERENCE_LABELS = {
    "sac_cityway": "source SAC policy (city way)",
    "random_cityway": "random policy (city way)",
}
"""The reference returns of :func:`build_source_data` shown in the report, with their labels."""


def reference_scores(records: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean over the distinct source datasets of the records of each reference (return and crash rate)."""
    from shiftrl.report import mean_references

    return mean_references(records, _REFERENCE_LABELS, {"final_score": "mean_return", "final_crash_rate": "crash_rate"})


SAFETY_METRICS: tuple[str, ...] = ("longest_collision_run", "worst_collisions_per_1k_steps")
"""The safety-of-collection columns (issue 14): the longest run of consecutive collisions within one episode and
the worst iteration's collisions per 1,000 steps."""


def _table_metrics(records: list[dict[str, Any]]) -> tuple[str, ...]:
    # Records written before the safety metrics existed (docs/runs/highway_quick_*) lack them: show the columns
    # only when every record of the sweep has them, rather than refusing to rebuild an old table.
    safety = tuple(m for m in SAFETY_METRICS if all(m in r for r in records))
    return ("final_score", STABILITY_KEY, "final_crash_rate", "collisions", *safety)


def report(out: Path) -> dict[str, Path]:
    """``table.md`` (final return, crash rate, collisions and their safety metrics, mean ± 95% CI; graph hit
    rates) and Figure 4.

    The source SAC policy's and a random policy's returns in the city way appear as rows of the table and as
    reference lines in the return panel.
    """
    from shiftrl.report import CurveFigure, build_report

    return build_report(
        out,
        metrics=_table_metrics,
        extra_rows=reference_scores,
        figures=(CurveFigure(name="figure4", x="iteration", ys=("eval_return", "collisions_cumulative")),),
        extra=(_graph_section,),
        title="Highway: expressway → city way (Figure 4)",
        reference_lines=lambda recs: {
            "eval_return": {label: ref["final_score"] for label, ref in reference_scores(recs).items()}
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
    """``shiftrl highway``: every method × seed, then the report.

    The source data of a seed is built by the first run that needs it (runs are ordered method-major, so the
    first workers build different seeds in parallel) and read from the cache by every other run.
    """
    return run_experiment(EXPERIMENT, preset=preset, methods=methods, seeds=seeds, out=out, **kwargs)


def check(config: HighwayConfig) -> None:
    """Fail before any run where ``config`` cannot run (``GraphConfig.policy_support`` and the action space)."""
    from highway_env.envs.common.action import DiscreteMetaAction

    n_meta = len(DiscreteMetaAction.ACTIONS_ALL)  # the action space of "DiscreteMetaAction" (5)
    space = gym.spaces.Box(-1.0, 1.0, (2,)) if config.domains.continuous_actions else gym.spaces.Discrete(n_meta)
    check_policy_support(config.transfer, space)


EXPERIMENT = Experiment(name="highway", presets=PRESETS, run_fn=run_highway, report=report, check=check)
