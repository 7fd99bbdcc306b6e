"""The gridworld experiment of §5.1 (Table 1, Figure 1): one run = one (method, seed) of Algorithm 2.

Data, identical for every method of a seed (drawn from generators derived from the seed only):

* **source** — ``n_source`` transitions in the source layout from a behaviour policy that covers the source domain
  broadly: a ``source_random_fraction`` share from uniformly random episodes, the rest from an ε-greedy policy
  around the source-optimal (BFS) policy. The random share reaches corners the expert never visits; the ε-greedy
  share reaches the goal often, so the source data holds both the source-optimal route and the common route.
* **initial target** — ``n_initial_target`` transitions of a uniformly random policy in the target layout (shared
  by all methods; its collisions are not counted, as in the paper).

Metrics as Table 1: ``final_score`` is the evaluation return of the final (deterministic) policy in the target;
``collisions`` counts collisions during the extra target interactions. ``optimal_score`` (BFS target optimum) and
``common_path_score`` (best return on paths free in both domains — the ceiling of a method that only trusts
transitions shared by both domains) are the reference lines.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from shiftrl.classifiers import ClassifierConfig
from shiftrl.data import RandomPolicy, TransitionDataset, collect
from shiftrl.envs.gridworld import (
    BUILTIN_LAYOUTS,
    GridWorld,
    Layout,
    ShortestPathPolicy,
    builtin_layout,
    cell_of,
    common_path_return,
    optimal_return,
    parse_layout,
    shortest_path,
)
from shiftrl.experiments.runner import ProgressCallback
from shiftrl.experiments.sweeps import Experiment, run_experiment
from shiftrl.graph import SAFE_COLLECTION, GraphConfig
from shiftrl.learners import AWACConfig, IQLConfig
from shiftrl.transfer import STABILITY_KEY, TransferConfig, check_policy_support, run_transfer

__all__ = [
    "EXPERIMENT",
    "GRID_AWAC",
    "GRID_IQL",
    "PAPER_TABLE1",
    "PRESETS",
    "SAFETY_METRICS",
    "GridworldConfig",
    "final_path",
    "layouts_of",
    "make_source_data",
    "make_target_data",
    "plot_trajectories",
    "report",
    "run_gridworld",
    "sweep",
    "target_env_kwargs",
]

PAPER_TABLE1: dict[str, dict[str, float]] = {
    "source": {"final_score": -50.0, "collisions": 0.0},
    "target": {"final_score": -50.0, "collisions": 1349.0},
    "darc": {"final_score": 7.3, "collisions": 1487.0},
    "ours": {"final_score": 8.3, "collisions": 294.0},
}
"""The paper's Table 1, printed beside our measurements."""


@dataclass(frozen=True)
class GridworldConfig:
    """One gridworld run: the domains, the data budgets and the Algorithm 2 configuration."""

    layouts: str = "paper"
    """Built-in layout pair (paper, detour, disjoint, maze, comb); ignored when both layout texts are given."""
    source_layout: str = ""
    """Source layout as text (``#`` obstacle, ``S`` start, ``G`` goal, ``.`` free); empty: use ``layouts``."""
    target_layout: str = ""
    """Target layout as text; empty: use ``layouts``."""
    max_steps: int = 500
    """Episode length limit in both domains (§5.1)."""
    n_source: int = 100_000
    """Source transitions (§5.1: 100k)."""
    source_random_fraction: float = 0.5
    """Share of the source data from uniformly random episodes (the rest: ε-greedy around the source optimum)."""
    source_epsilon: float = 0.3
    """ε of the ε-greedy source behaviour policy."""
    n_initial_target: int = 10_000
    """Initial target transitions from a uniformly random policy (§5.1: 10k)."""
    transfer: TransferConfig = field(default_factory=TransferConfig)
    """Algorithm 2: method, iterations × extra interactions, learner, classifiers, graph."""

    def __post_init__(self) -> None:
        if bool(self.source_layout) != bool(self.target_layout):
            raise ValueError("source_layout/target_layout: give both layout texts or neither")
        for name in ("n_source", "n_initial_target", "max_steps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        for name in ("source_random_fraction", "source_epsilon"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: expected a number in [0, 1], got {getattr(self, name)}")
        layouts_of(self)  # a bad layout fails here, with its precise message, not inside a worker

    @property
    def method(self) -> str:
        """The method of this run (names the run id)."""
        return self.transfer.method

    def with_method(self, method: str) -> GridworldConfig:
        return replace(self, transfer=replace(self.transfer, method=method))


def layouts_of(config: GridworldConfig) -> tuple[Layout, Layout]:
    """The (source, target) layouts a config describes; the target's goal must be reachable from its start."""
    if config.source_layout:
        source, target = (
            _parse_field(name, text)
            for name, text in (("source_layout", config.source_layout), ("target_layout", config.target_layout))
        )
        for attr in ("height", "width", "start", "goal"):
            if getattr(source, attr) != getattr(target, attr):
                raise ValueError(
                    f"layouts: source and target differ in {attr} ({getattr(source, attr)} vs {getattr(target, attr)})"
                )
        field = "target_layout"
    else:
        source, target = builtin_layout(config.layouts)
        field = "layouts"
    if shortest_path(target) is None:
        # No optimum to compare with and no way to learn one: every method would score −50 by construction.
        raise ValueError(
            f"{field}: the target's goal G at {target.goal} cannot be reached from its start S at {target.start}; "
            "expected a target layout with a free path from S to G"
        )
    return source, target


def _parse_field(name: str, text: str) -> Layout:
    try:
        return parse_layout(text)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


def _streams(seed: int) -> list[np.random.Generator]:
    # Independent streams per purpose: the data of a seed must not depend on the method that uses it.
    return [np.random.default_rng(s) for s in np.random.SeedSequence([seed, 0x5EED]).spawn(4)]


def make_source_data(config: GridworldConfig, seed: int) -> TransitionDataset:
    """The source dataset of a seed: random episodes + ε-greedy episodes around the source optimum."""
    source, _ = layouts_of(config)
    env = GridWorld(source, max_steps=config.max_steps)
    rng_env, rng_policy = _streams(seed)[:2]
    n_random = round(config.n_source * config.source_random_fraction)
    parts = []
    if n_random:
        parts.append(collect(env, RandomPolicy(env.action_space, rng_policy), n_random, rng_env))
    if config.n_source - n_random:
        expert = ShortestPathPolicy(source, epsilon=config.source_epsilon, rng=rng_policy)
        parts.append(collect(env, expert, config.n_source - n_random, rng_env))
    return TransitionDataset.concat_all(parts)


# The source data of the last (config, seed) this process built. Every method of a sweep uses the same source data
# per seed (they depend on the layouts, budgets and seed only), and the runner hands a worker the runs of one seed
# one after another, so a worker builds each seed's 100k transitions once instead of once per method. A dataset is
# immutable (read-only arrays), so sharing it between runs cannot leak one run's changes into another.
_SOURCE_CACHE: dict[tuple[Any, ...], TransitionDataset] = {}


def _source_data(config: GridworldConfig, seed: int) -> TransitionDataset:
    """:func:`make_source_data`, remembered for the last (data fields, seed) of this process."""
    key = (
        config.layouts,
        config.source_layout,
        config.target_layout,
        config.max_steps,
        config.n_source,
        config.source_random_fraction,
        config.source_epsilon,
        int(seed),
    )
    if key not in _SOURCE_CACHE:
        _SOURCE_CACHE.clear()  # one entry: a comb dataset alone is half a gigabyte
        _SOURCE_CACHE[key] = make_source_data(config, seed)
    return _SOURCE_CACHE[key]


def make_target_data(config: GridworldConfig, seed: int) -> TransitionDataset:
    """The initial target dataset of a seed: a uniformly random policy in the target layout."""
    _, target = layouts_of(config)
    env = GridWorld(target, max_steps=config.max_steps)
    rng_env, rng_policy = _streams(seed)[2:]
    return collect(env, RandomPolicy(env.action_space, rng_policy), config.n_initial_target, rng_env)


def final_path(policy: Any, layout: Layout, max_steps: int) -> list[list[int]]:
    """Cells ``[row, col]`` visited by the deterministic policy from the start (Figure 1's drawn paths)."""
    env = GridWorld(layout, max_steps=max_steps)
    obs, _ = env.reset(seed=0)
    cells = [list(layout.start)]
    for _ in range(max_steps):
        obs, _, terminated, truncated, _ = env.step(int(policy(obs[None])[0]))
        cells.append(cell_of(obs[None], layout.width)[0].tolist())
        if terminated or truncated:
            break
    return cells


def target_env_kwargs(config: GridworldConfig) -> dict[str, Any]:
    """``gym.make("shiftrl/GridWorld-v0", **kwargs)`` of a config's target domain (what its policies act in)."""
    layout = config.target_layout if config.source_layout else f"{config.layouts}:target"
    return {"layout": layout, "max_steps": config.max_steps}


def run_gridworld(
    config: GridworldConfig,
    seed: int,
    progress: ProgressCallback | None = None,
    artifacts: dict[str, bytes] | None = None,
) -> dict[str, Any]:
    """One (method, seed) run: build the seed's data, run Algorithm 2, add the gridworld's reference scores.

    With ``artifacts`` (the runner's dict), the final policy goes in ``artifacts["policy.pt"]``.
    """
    source_layout, target_layout = layouts_of(config)
    source = _source_data(config, seed)
    target = make_target_data(config, seed)
    env = GridWorld(target_layout, max_steps=config.max_steps)
    total = config.transfer.iterations + 1

    def tick(row: dict[str, Any]) -> None:
        if progress is not None:
            progress(int(row["iteration"]) + 1, total)

    result = run_transfer(source, env, target, config.transfer, seed, on_iteration=tick)
    record = result.record
    record["optimal_score"] = optimal_return(target_layout, max_steps=config.max_steps)
    record["common_path_score"] = common_path_return(source_layout, target_layout, max_steps=config.max_steps)
    record["source_optimal_score"] = optimal_return(source_layout, max_steps=config.max_steps)
    record["final_path"] = final_path(result.learner.as_policy(True), target_layout, config.max_steps)
    if artifacts is not None:
        from shiftrl.policies import policy_bytes

        artifacts["policy.pt"] = policy_bytes(
            result.learner,
            env_id="shiftrl/GridWorld-v0",
            env_kwargs=target_env_kwargs(config),
            metadata={
                "experiment": "gridworld",
                "method": config.method,
                "seed": seed,
                "collision_key": config.transfer.collision_key,
            },
        )
    return record


# ------------------------------------------------------------------------------------------------ presets
GRID_CLASSIFIER = ClassifierConfig(hidden_sizes=(64, 64), lr=1e-3, steps=2000, update_steps=300, clip=(-10.0, 0.0))
"""Domain classifiers for the gridworld, shared by every method that uses them.

Small networks: a one-hot of ≤ 144 cells needs no 2×256 MLP. The clip's upper bound is 0 because the gridworld's
source dynamics are deterministic: p_source(s'|s,a) = 1 on every source transition, so the true
Δr = log p_target(s'|s,a) ≤ 0. Positive estimates are pure estimation noise — and at a step penalty of −0.1,
noise of +0.2 on two neighbouring cells is a reward loop the learner happily exploits (measured: 22% of shared
transitions got Δr > 0.1 with the symmetric clip, and DARC's final policy oscillated between two cells).
"""


GRID_AWAC = AWACConfig(hidden_sizes=(64, 64), tabular_inputs=True)
"""AWAC for the gridworld, the learner of every method of the AWAC presets: 2×64 networks, with the one-hot cells
evaluated by lookup (``tabular_inputs``: the same networks and gradients up to float rounding; 1.32–1.36× as many
updates per second, bench/tabular.py; docs/results.md, "make bench"). Everything else is
:class:`~shiftrl.learners.AWACConfig`'s defaults, the same as on highway and MuJoCo.

Before the learner's defaults became scale-free (2026-12-22: advantages in units of their batch std) this preset
set λ = 1 against the then default 0.1, decided on every shipped layout (docs/method.md, "AWAC's temperature on the
gridworld"); the records made then keep their configs and run ids.
"""

GRID_IQL = IQLConfig(hidden_sizes=(64, 64))
"""IQL at its own defaults (τ = 0.7, β = 3) on the presets' 2×64 networks: the learner of the ``paper-iql`` preset.

A named choice, not the default: the presets keep the paper's AWAC. Measured side by side (docs/method.md, "IQL as
a named choice of learner") — on ``comb`` ``ours-filtered-supported`` reaches the optimum in 5 of 5 seeds with IQL
(3 with AWAC), but darc and ``ours``, whose learners see every source transition with r + Δr, do worse with it
(darc on ``maze`` 0 of 5 against 3 of 5, on ``paper`` −15.7 against 7.5), and on the development layouts IQL
improves no method; so it does not become the default.
"""


def _preset(**transfer: Any) -> TransferConfig:
    # The gridworld is tabular: identity keys for φ, and 2×64 networks (a one-hot of ≤ 144 cells; the paper
    # specifies 2×256 only for highway). Shared by every method of a sweep. The graph collects with the
    # safe-collection remedies (ours-printed-graph is Algorithm 1 as printed): chosen on every shipped layout.
    transfer.setdefault("graph", GraphConfig(embedding="identity", **SAFE_COLLECTION))
    transfer.setdefault("awac", GRID_AWAC)
    transfer.setdefault("classifier", GRID_CLASSIFIER)
    transfer.setdefault("initial_learner_steps", 3000)
    transfer.setdefault("learner_steps_per_iteration", 1000)
    # One evaluation episode: the gridworld's dynamics and start are deterministic and the evaluated policy is
    # greedy, so every episode repeats the first one exactly (each of the 1,540 evaluation rows of the records
    # committed in da4e795 has a return std of 0); nine more copies only cost time — a failing policy's episode is
    # 500 steps.
    transfer.setdefault("eval_episodes", 1)
    return TransferConfig(**transfer)


PRESETS: dict[str, GridworldConfig] = {
    "paper": GridworldConfig(transfer=_preset()),
    "paper-iql": GridworldConfig(transfer=_preset(learner="iql", iql=GRID_IQL)),
    "quick": GridworldConfig(
        n_source=20_000,
        n_initial_target=2_000,
        transfer=_preset(
            iterations=3, steps_per_iteration=500, initial_learner_steps=1500, learner_steps_per_iteration=500
        ),
    ),
    "smoke": GridworldConfig(
        n_source=2_000,
        n_initial_target=500,
        transfer=_preset(
            iterations=2,
            steps_per_iteration=100,
            initial_learner_steps=50,
            learner_steps_per_iteration=20,
            eval_episodes=1,
            learner_steps_from="budget",  # the plumbing at a tiny fixed budget, not the data's horizon
            classifier=ClassifierConfig(hidden_sizes=(32, 32), steps=50, update_steps=20),
            awac=replace(GRID_AWAC, hidden_sizes=(32, 32)),
        ),
    ),
}
"""``paper`` (§5.1 budgets), ``paper-iql`` (the same with IQL as every method's learner, :data:`GRID_IQL`),
``quick`` (a small version, about a minute per run) and ``smoke`` (CLI tests)."""


# -------------------------------------------------------------------------------------------------- report
SAFETY_METRICS: tuple[str, ...] = (
    "final_score",
    STABILITY_KEY,
    "collisions",
    "longest_collision_run",
    "worst_collisions_per_1k_steps",
)
"""Record metrics of the gridworld table: Table 1's two (the score followed by its std over the last 3 iterations,
the run's stability), then the safety of collection (issue 14) — the longest run of consecutive collisions within
one episode and the worst iteration's collisions per 1,000 steps."""


def plot_trajectories(records: list[dict[str, Any]], out: Path) -> dict[str, Path]:
    """Figure 1 in spirit: the source map, the target map, and each method's final greedy path on the target map.

    One path per method (its lowest seed), so the picture stays readable; the table has the statistics.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    config = _sweep_base_config(out)
    source, target = layouts_of(config)
    by_method: dict[str, dict[str, Any]] = {}
    for rec in sorted(records, key=lambda r: r["seed"]):
        by_method.setdefault(rec["method"], rec)
    methods = list(by_method)
    n = 2 + len(methods)
    fig, axes = plt.subplots(1, n, figsize=(2.6 * n, 2.9), squeeze=False)
    for ax, (title, layout) in zip(axes[0][:2], (("source", source), ("target", target)), strict=True):
        _draw_map(ax, layout, title)
    for ax, method in zip(axes[0][2:], methods, strict=True):
        rec = by_method[method]
        _draw_map(ax, target, f"{method} (seed {rec['seed']}): {rec['final_score']:.1f}")
        path = np.asarray(rec.get("final_path", []), dtype=float).reshape(-1, 2)
        if len(path):
            ax.plot(path[:, 1], path[:, 0], "-", color="tab:red", lw=2)
            ax.plot(path[-1, 1], path[-1, 0], "o", color="tab:red", ms=5)
    fig.tight_layout()
    png = out / "trajectories.png"
    import io

    from shiftrl._io import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(png, buf.getvalue())
    return {"trajectories": png}


def _draw_map(ax: Any, layout: Layout, title: str) -> None:
    img = np.where(np.asarray(layout.obstacle_mask), 0.25, 0.97)
    ax.imshow(img, cmap="gray", vmin=0, vmax=1)
    ax.plot(layout.start[1], layout.start[0], "s", color="tab:blue", ms=7)
    ax.plot(layout.goal[1], layout.goal[0], "*", color="tab:green", ms=11)
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def _sweep_base_config(out: Path) -> GridworldConfig:
    from shiftrl.config import from_dict

    sweep = json.loads((out / "config.json").read_text(encoding="utf-8"))["sweep"]
    return from_dict(GridworldConfig, sweep["config"])


def report(out: Path) -> dict[str, Path]:
    """``table.md`` (mean ± 95% CI beside the paper's Table 1 and the BFS ceilings), curves and trajectories."""
    from shiftrl.report import CurveFigure, build_report

    config = _sweep_base_config(out)
    source, target = layouts_of(config)
    ceilings = {
        "BFS target optimum": {"final_score": optimal_return(target, max_steps=config.max_steps)},
        "BFS common-path optimum": {"final_score": common_path_return(source, target, max_steps=config.max_steps)},
    }
    is_paper = not config.source_layout and config.layouts == "paper"
    return build_report(
        out,
        metrics=SAFETY_METRICS,
        reference=PAPER_TABLE1 if is_paper else None,
        extra_rows=ceilings,
        figures=(
            CurveFigure(
                name="curves", x="iteration", ys=("eval_return", "collisions_cumulative", "collisions_per_1k_steps")
            ),
        ),
        extra=(plot_trajectories,),
        title=f"Gridworld ({config.layouts if not config.source_layout else 'custom layouts'})",
    )


def sweep(
    *,
    preset: str,
    methods: Sequence[str],
    seeds: Sequence[int],
    out: Path,
    layouts: str = "paper",
    layout_texts: tuple[str, str] | None = None,
    **kwargs: Any,
) -> list[dict[str, Any]]:
    """``shiftrl gridworld``: every method × seed on one layout pair, then the report."""
    if preset not in PRESETS:
        raise ValueError(f"--preset: unknown preset {preset!r} (valid: {', '.join(PRESETS)})")
    base = PRESETS[preset]
    if layout_texts is not None:
        base = replace(base, source_layout=layout_texts[0], target_layout=layout_texts[1])
    else:
        if layouts not in BUILTIN_LAYOUTS:
            raise ValueError(f"--layouts: unknown layout pair {layouts!r} (valid: {', '.join(BUILTIN_LAYOUTS)})")
        base = replace(base, layouts=layouts)
    return run_experiment(EXPERIMENT, preset=preset, methods=methods, seeds=seeds, out=out, base=base, **kwargs)


def check(config: GridworldConfig) -> None:
    """Fail before any run where ``config`` cannot run (the grid's 4 actions and ``GraphConfig.policy_support``)."""
    check_policy_support(config.transfer, gym.spaces.Discrete(4))


EXPERIMENT = Experiment(name="gridworld", presets=PRESETS, run_fn=run_gridworld, report=report, check=check)
