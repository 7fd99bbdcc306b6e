"""EnvPool: independent workers for collect() and evaluate(): shares, reseeding, determinism, counters, errors."""

from __future__ import annotations

import json
import os
import signal
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from shiftrl.behaviour import GraphBehaviourPolicy
from shiftrl.data import RandomPolicy, TransitionDataset, collect
from shiftrl.envs.pool import EnvPool, EnvPoolError
from shiftrl.evaluation import evaluate
from shiftrl.experiments.gridworld import PRESETS, make_source_data, make_target_data
from shiftrl.graph import TransitionGraph
from shiftrl.transfer import run_transfer

GRID = "shiftrl/GridWorld-v0"
KW: dict[str, Any] = {"layout": "paper:target", "max_steps": 30}


@pytest.fixture(scope="module")
def pool() -> Iterator[EnvPool]:
    with EnvPool(GRID, 2, seed=0, env_kwargs=KW) as p:
        yield p


class Failing:
    def __call__(self, observations: np.ndarray) -> np.ndarray:
        raise RuntimeError("boom in the policy")


def test_collect_splits_the_budget_and_renumbers_episodes(pool: EnvPool) -> None:
    policy = RandomPolicy(pool.single_action_space, np.random.default_rng(0))
    data = collect(pool, policy, 101, np.random.default_rng(1), info_keys=("collision",))
    assert len(data) == 101 and set(data.infos) == {"collision"}
    assert data.episode_ids is not None
    first, second = data.subset(slice(0, 51)), data.subset(slice(51, 101))  # worker 0 gets the extra step
    assert first.episode_ids is not None and second.episode_ids is not None
    assert first.episode_ids.max() < second.episode_ids.min()  # episodes of different workers never share an id
    # Each worker's share is a contiguous rollout: s' of a step is s of the next within an episode.
    for part in (first, second):
        assert part.episode_ids is not None
        same = part.episode_ids[1:] == part.episode_ids[:-1]
        np.testing.assert_array_equal(part.next_observations[:-1][same], part.observations[1:][same])


def test_workers_draw_differently_and_reruns_are_identical(pool: EnvPool) -> None:
    policy = RandomPolicy(pool.single_action_space, np.random.default_rng(0))
    a = collect(pool, policy, 60, np.random.default_rng(5))
    b = collect(pool, policy, 60, np.random.default_rng(5))
    assert a == b  # same rng → same data (the workers' env generators are reseeded from it at each reset)
    assert not np.array_equal(a.actions[:30], a.actions[30:])  # reseeded copies do not repeat each other
    with EnvPool(GRID, 2, seed=0, env_kwargs=KW) as fresh:
        assert collect(fresh, policy, 60, np.random.default_rng(5)) == a


def test_evaluate_gives_each_worker_a_fixed_quota(pool: EnvPool) -> None:
    policy = RandomPolicy(pool.single_action_space, np.random.default_rng(0))
    res = evaluate(pool, policy, 5, np.random.default_rng(2))
    assert len(res.returns) == 5 and res.lengths.max() <= 30
    again = evaluate(pool, policy, 5, np.random.default_rng(2))
    np.testing.assert_array_equal(res.returns, again.returns)
    assert len(evaluate(pool, policy, 1, np.random.default_rng(2)).returns) == 1  # an idle worker is skipped


def test_graph_policy_counters_are_summed_over_workers(pool: EnvPool) -> None:
    source = make_source_data(PRESETS["smoke"], 0)
    graph, _ = TransitionGraph.from_datasets(source, None, None, config=PRESETS["smoke"].transfer.graph)
    fallback = RandomPolicy(pool.single_action_space, np.random.default_rng(3))
    policy = GraphBehaviourPolicy(graph, None, fallback, np.random.default_rng(4))
    before = graph.n_transitions
    collect(pool, policy, 40, np.random.default_rng(6))
    assert policy.n_steps == 40 and 0 < policy.n_graph_steps <= 40
    collect(pool, policy, 20, np.random.default_rng(7))
    assert policy.n_steps == 60  # only each call's own steps come back, not the copy's earlier counts
    assert graph.n_transitions == before  # the workers' copies learned; the caller's graph is untouched


def test_run_transfer_accepts_a_pool_and_is_reproducible() -> None:
    smoke = PRESETS["smoke"]
    cfg = replace(smoke.transfer, method="ours")
    records = []
    for _ in range(2):
        with EnvPool(GRID, 2, seed=0, env_kwargs={"layout": "paper:target"}) as p:
            records.append(run_transfer(make_source_data(smoke, 0), p, make_target_data(smoke, 0), cfg, seed=1).record)
    assert json.dumps(records[0], sort_keys=True) == json.dumps(records[1], sort_keys=True)
    assert records[0]["target_interactions"] == cfg.iterations * cfg.steps_per_iteration
    assert all(0.0 <= it["graph_hit_rate"] <= 1.0 for it in records[0]["iterations"][1:])


def test_a_worker_exception_is_reported_and_the_pool_keeps_working(pool: EnvPool) -> None:
    with pytest.raises(EnvPoolError, match="worker 0: RuntimeError: boom in the policy"):
        collect(pool, Failing(), 10, np.random.default_rng(0))
    policy = RandomPolicy(pool.single_action_space, np.random.default_rng(0))
    assert len(collect(pool, policy, 10, np.random.default_rng(0))) == 10


def test_an_unpicklable_policy_is_a_type_error(pool: EnvPool) -> None:
    with pytest.raises(TypeError, match="the policy must pickle to reach the workers"):
        collect(pool, lambda obs: np.zeros(len(obs), np.int64), 10, np.random.default_rng(0))


def test_a_dead_worker_is_reported() -> None:
    p = EnvPool(GRID, 2, seed=0, env_kwargs=KW)
    try:
        os.kill(p.pids[1], signal.SIGKILL)
        p._procs[1].join(timeout=5)
        policy = RandomPolicy(p.single_action_space, np.random.default_rng(0))
        with pytest.raises(EnvPoolError, match=r"worker 1 died \(exit code -9\)"):
            collect(p, policy, 10, np.random.default_rng(0))
    finally:
        p.close()
    with pytest.raises(EnvPoolError, match="the pool is closed"):
        collect(p, policy, 10, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("args", "kwargs", "error", "message"),
    [
        ((GRID, 0, 0), {}, ValueError, "n_workers must be an int >= 1, got 0"),
        ((GRID, 2, -1), {}, ValueError, "seed must be an int >= 0, got -1"),
        ((GRID, 2, 0), {"env_kwargs": [1]}, TypeError, "env_kwargs must be a dict or None, got list"),
        (("shiftrl/Nope-v0", 2, 0), {}, ValueError, "cannot make environment 'shiftrl/Nope-v0'"),
    ],
)
def test_bad_arguments(args: tuple[Any, ...], kwargs: dict[str, Any], error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        EnvPool(*args, **kwargs)


def test_dataset_type_survives(pool: EnvPool) -> None:
    data = collect(pool, RandomPolicy(pool.single_action_space, np.random.default_rng(0)), 8, np.random.default_rng(0))
    assert isinstance(data, TransitionDataset) and data.actions.dtype == np.int64
