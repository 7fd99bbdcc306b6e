"""Highway experiment (§5.2): the smoke sweep through the CLI, the source-data cache, and the φ embedding."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

import shiftrl.experiments.highway as hw
import shiftrl.learners as learners
from shiftrl.cli import app
from shiftrl.config import config_id
from shiftrl.data import TransitionDataset
from shiftrl.learners import SACConfig

TINY = hw.SourceDataConfig(
    domains=hw.DomainsConfig(duration=2),
    sac=SACConfig(hidden_sizes=(8,), learning_starts=10, batch_size=8),
    steps=30,
    seed=3,
    reference_episodes=2,
)


@pytest.fixture
def sac_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Count SAC trainings (each call of ``train_online`` made by the experiment module)."""
    calls: list[int] = []
    real = learners.train_online  # the function behind hw.train_online

    def counting(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(hw, "train_online", counting)
    return calls


def test_smoke_sweep_through_cli(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sac_calls: list[int]) -> None:
    monkeypatch.setenv(hw.CACHE_ENV, str(tmp_path / "cache"))
    out = tmp_path / "out"
    methods = ["--methods", "source,target,darc,ours"]  # the paper's four, whatever the default list is
    args = ["highway", "--preset", "smoke", *methods, "--seeds", "0", "--out", str(out), "--backend", "inline", "-q"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert len(sac_calls) == 1  # one SAC run for the seed, shared by all four methods

    records = json.loads((out / "results.json").read_text())
    assert sorted(r["method"] for r in records) == ["darc", "ours", "source", "target"]
    cfg = hw.PRESETS["smoke"].transfer
    for rec in records:
        assert rec["source_data"]["id"] == records[0]["source_data"]["id"]
        assert len(rec["iterations"]) == cfg.iterations + 1
        for row in rec["iterations"]:
            for key in ("eval_return", "collisions", "eval_crash_rate", "target_interactions"):
                assert key in row
        collects = rec["method"] != "source"
        assert rec["target_interactions"] == (cfg.iterations * cfg.steps_per_iteration if collects else 0)
    ours = next(r for r in records if r["method"] == "ours")
    assert 0.0 <= ours["graph_hit_rate"] <= 1.0
    assert all("graph_hit_rate" in row for row in ours["iterations"][1:])

    table = (out / "table.md").read_text()
    assert "final_score" in table and "collisions" in table and "graph hit rate" in table
    assert (out / "figure4.png").stat().st_size > 0
    csv = (out / "figure4.csv").read_text()
    assert csv.startswith("method,series,iteration,")  # Figure 4 plots against the iteration
    assert ",eval_return," in csv and ",collisions_cumulative," in csv

    # The references of the cached source data are in every record, the table and the return panel's CSV.
    assert {r["references"]["random_cityway"]["episodes"] for r in records} == {2}
    assert "random policy (city way)" in table and "source SAC policy (city way)" in table
    assert "random policy (city way),eval_return,," in csv
    assert "longest_collision_run" in table and "worst_collisions_per_1k_steps" in table  # issue 14's safety

    # A sweep written before the safety metrics existed still rebuilds, without those columns.
    for path in (out / "runs").glob("*.json"):
        payload = json.loads(path.read_text())
        payload["record"].pop("longest_collision_run")
        path.write_text(json.dumps(payload))
    res = CliRunner().invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    old_table = (out / "table.md").read_text()
    assert "final_score" in old_table and "longest_collision_run" not in old_table
    assert "worst_collisions_per_1k_steps" in old_table

    # Rerunning with a new output directory trains no SAC again: the source data come from the cache.
    res = CliRunner().invoke(app, [*args[:-3], "--out", str(tmp_path / "out2"), "--methods", "source", "-q"])
    assert res.exit_code == 0, res.output
    assert len(sac_calls) == 1


def test_cache_reused_rebuilt_on_config_change(tmp_path: Path, sac_calls: list[int]) -> None:
    first = hw.source_data(TINY, tmp_path)
    assert len(sac_calls) == 1 and len(first) == TINY.steps
    assert (tmp_path / f"{config_id(TINY)}.npz").exists()
    assert json.loads((tmp_path / f"{config_id(TINY)}.json").read_text())["steps"] == TINY.steps
    again = hw.source_data(TINY, tmp_path)
    assert len(sac_calls) == 1
    assert again == first

    changed = replace(TINY, steps=TINY.steps + 5)
    assert len(hw.source_data(changed, tmp_path)) == TINY.steps + 5
    assert len(sac_calls) == 2
    other_domain = replace(TINY, domains=hw.DomainsConfig(duration=2, source_speed_mean=32.0))
    hw.source_data(other_domain, tmp_path)
    assert len(sac_calls) == 3


def test_budget_sweep_through_cli(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(hw.CACHE_ENV, str(tmp_path / "cache"))
    out = tmp_path / "budget"
    args = ["highway", "--preset", "smoke", "--seeds", "0", "--methods", "source,target", "--budgets", "100,50"]
    res = CliRunner().invoke(app, [*args, "--out", str(out), "--backend", "inline", "-q"])
    assert res.exit_code == 0, res.output
    records = json.loads((out / "results.json").read_text())
    # source ignores the target data: one run, at the smallest budget; target at both budgets
    assert sorted((r["method"], r["n_initial_target"]) for r in records) == [
        ("source", 50),
        ("target", 50),
        ("target", 100),
    ]
    table = (out / "table.md").read_text()
    assert "| target | 50 | 170 |" in table and "| target | 100 | 220 |" in table  # budget + 2 × 60 extra
    assert (out / "budget.png").stat().st_size > 0
    assert ",final_score,100,220," in (out / "budget.csv").read_text()
    res = CliRunner().invoke(app, ["report", str(out)])
    assert res.exit_code == 0 and "budget" in res.output


@pytest.mark.parametrize("budgets", ["0,100", "50,50", "x"])
def test_bad_budgets_exit_2(tmp_path: Path, budgets: str) -> None:
    res = CliRunner().invoke(app, ["highway", "--preset", "smoke", "--budgets", budgets, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "--budgets" in res.output
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        # The method sets policy_support itself (1.0), so a --set of it applies to a method that does not: ours.
        (["--methods", "ours", "--set", "transfer.graph.policy_support=6"], "at most the number of actions (5), got 6"),
        (
            ["--methods", "ours", "--budgets", "100", "--set", "transfer.graph.policy_support=6"],
            "at most the number of actions (5)",
        ),
    ],
)
def test_a_policy_support_that_cannot_work_exits_2_before_any_run(
    tmp_path: Path, extra: list[str], message: str
) -> None:
    args = ["highway", "--preset", "smoke", "--methods", "ours-filtered-supported", "--out", str(tmp_path / "o")]
    res = CliRunner().invoke(app, args + extra)
    assert res.exit_code == 2 and message in res.output, res.output
    assert "Traceback" not in res.output and not (tmp_path / "o").exists()


def test_references_are_stored_with_the_source_data(tmp_path: Path) -> None:
    hw.source_data(TINY, tmp_path)
    refs = hw.source_references(TINY, tmp_path)
    assert set(refs) == {"sac_expressway", "sac_cityway", "random_cityway"}
    for ref in refs.values():
        assert ref["episodes"] == 2 and 0.0 <= ref["crash_rate"] <= 1.0 and ref["mean_length"] >= 1
    assert hw.source_references(TINY, tmp_path) == refs  # read back from the cache, not recomputed
    (tmp_path / f"{config_id(TINY)}.json").write_text("{}")
    with pytest.raises(ValueError, match="no readable 'references'"):
        hw.source_references(TINY, tmp_path)


def test_source_data_deterministic_and_per_seed() -> None:
    base = hw.PRESETS["quick"]
    assert hw.source_data_config(base.with_method("ours"), 4) == hw.source_data_config(base.with_method("darc"), 4)
    assert hw.source_data_config(replace(base, source_seed=None), 4).seed == 4  # per-seed SAC runs
    assert hw.source_data_config(base, 4).seed == 0  # the presets share one SAC run (§5.2: one source dataset)
    assert hw.PRESETS["paper"].source_seed == 0
    shared = hw.HighwayConfig(source_seed=7)
    assert hw.source_data_config(shared, 1) == hw.source_data_config(shared, 2)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "wrong_length"])
def test_corrupt_cache_is_reported_and_rebuilt(
    tmp_path: Path, sac_calls: list[int], capsys: pytest.CaptureFixture[str], damage: str
) -> None:
    good = hw.source_data(TINY, tmp_path)
    path = tmp_path / f"{config_id(TINY)}.npz"
    if damage == "garbage":
        path.write_bytes(b"not a zip file")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    else:
        good.subset(slice(0, 10)).save(path)
    capsys.readouterr()
    rebuilt = hw.source_data(TINY, tmp_path)
    assert len(sac_calls) == 2
    assert rebuilt == good  # SAC is deterministic given its config
    err = capsys.readouterr().err
    assert "source-data cache" in err and str(path) in err and "rebuilding" in err
    assert TransitionDataset.load(path) == good  # the rebuilt entry replaced the damaged one


def test_concurrent_calls_build_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    real = hw.build_source_data

    def slow(cfg: hw.SourceDataConfig) -> tuple[TransitionDataset, dict[str, dict[str, float]]]:
        calls.append(1)
        time.sleep(0.3)  # keep the lock long enough for the other thread to queue behind it
        return real(cfg)

    monkeypatch.setattr(hw, "build_source_data", slow)
    got: list[TransitionDataset] = []
    threads = [threading.Thread(target=lambda: got.append(hw.source_data(TINY, tmp_path))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and len(got) == 2 and got[0] == got[1]


def _observations(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1.0, 1.0, size=(n, 5, 5)).astype(np.float32)
    obs[:, :, 0] = rng.integers(0, 2, size=(n, 5))  # presence
    obs[:, 0, 0] = 1.0
    obs[:, 0, 2] = rng.integers(0, 3, size=n) * 4.0 / 12.0  # ego on a lane centre (normalised y)
    return obs


def test_embedding_round_trip() -> None:
    obs = _observations(500, 0)
    emb = hw.KinematicsEmbedding(n_bins=4, strategy="quantile").fit(obs)
    keys = emb.keys(obs)
    assert keys.shape == (500,) and keys.dtype == np.int64
    assert 1 < len(np.unique(keys)) < 500  # coarse enough to merge states, fine enough to separate some
    np.testing.assert_array_equal(keys, emb.kbins.keys(emb.features(obs)))

    loaded = hw.KinematicsEmbedding()
    loaded.load_state_dict(emb.state_dict())
    fresh = _observations(200, 1)
    np.testing.assert_array_equal(loaded.keys(fresh), emb.keys(fresh))
    assert loaded.kbins.n_bins == 4 and loaded.lanes_count == 3
    with pytest.raises(ValueError, match="expected an embedding of type 'kinematics', got 'kbins'"):
        loaded.load_state_dict(emb.kbins.state_dict())


def test_initial_target_data_identical_for_every_method() -> None:
    cfg = hw.PRESETS["smoke"]
    datasets = []
    for method in ("target", "ours"):
        c = cfg.with_method(method)
        env = hw._target_env(c, 5)
        try:
            datasets.append(hw.make_target_data(c, 5, env))
        finally:
            env.close()
    assert datasets[0] == datasets[1] and len(datasets[0]) == cfg.n_initial_target
    assert set(datasets[0].infos) == {"crashed"}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_source": 0}, "n_source: expected a positive integer, got 0"),
        ({"n_envs": 0}, "n_envs: expected a positive integer, got 0"),
        ({"source_seed": -1}, "source_seed: expected None or a non-negative integer, got -1"),
        ({"domains": hw.DomainsConfig(duration=5)}, None),
    ],
)
def test_config_validation(kwargs: dict[str, Any], message: str | None) -> None:
    if message is None:
        hw.HighwayConfig(**kwargs)
        return
    with pytest.raises(ValueError, match=message):
        hw.HighwayConfig(**kwargs)


def test_domains_config() -> None:
    with pytest.raises(ValueError, match=r"target_speed_mean: expected a speed in \[10, 40\] m/s"):
        hw.DomainsConfig(target_speed_mean=5.0)
    d = hw.DomainsConfig(continuous_actions=True)
    assert d.env_config("expressway")["other_speed_mean"] == 30.0
    assert d.env_config("cityway") == {
        "other_speed_mean": 20.0,
        "other_speed_std": 2.0,
        "duration": 30,
        "action": {"type": "ContinuousAction"},
    }
    with pytest.raises(ValueError, match="domain: expected 'expressway' or 'cityway', got 'road'"):
        d.env_config("road")


def test_bc_runs_on_the_smoke_preset_and_collects_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(hw.CACHE_ENV, str(tmp_path / "cache"))
    out = tmp_path / "out"
    args = ["highway", "--preset", "smoke", "--methods", "bc", "--seeds", "0", "--out", str(out), "--backend", "inline"]
    res = CliRunner().invoke(app, [*args, "-q"])
    assert res.exit_code == 0, res.output
    (rec,) = json.loads((out / "results.json").read_text())
    cfg = hw.PRESETS["smoke"].transfer
    assert rec["method"] == "bc" and rec["target_interactions"] == 0 and rec["collisions"] == 0
    assert len(rec["iterations"]) == cfg.iterations + 1
    assert set(k for k in rec["iterations"][-1] if k.startswith("learner_")) == {
        "learner_actor_loss",
        "learner_entropy",
    }
    assert "| bc | 1 |" in (out / "table.md").read_text()
