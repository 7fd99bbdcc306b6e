"""The learning-quality bench (bench/learner_quality.py) and its report (shiftrl.experiments.learner_quality).

In the project's venv, without d3rlpy: d3rlpy's learners are tested only where d3rlpy is installed (.venv-d3rlpy).
The runs are tiny: a synthetic Walker2d-shaped dataset of 500 transitions, 20 and 40 updates, one episode (a
barely trained Walker2d falls within a few dozen steps, so an evaluation is quick).
"""

from __future__ import annotations

import importlib.util
import io
import json
import math
import sys
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pytest

from shiftrl.data import TransitionDataset
from shiftrl.evaluation import record_float
from shiftrl.experiments import learner_quality as lq
from shiftrl.experiments.mujoco import PRESETS, d4rl_normalised
from shiftrl.experiments.sweeps import rebuild_report
from shiftrl.report import format_ci, mean_ci

matplotlib.use("Agg")

pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[1]
HAS_D3RLPY = importlib.util.find_spec("d3rlpy") is not None
TASK = "Walker2d-v5"


def _bench() -> Any:
    """bench/learner_quality.py as a module (bench/ is not a package)."""
    name = "bench_learner_quality"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / "learner_quality.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def synthetic(n: int = 500, episode: int = 100, seed: int = 0) -> TransitionDataset:
    """Walker2d's shapes (17-dim observations, 6-dim actions in [-1, 1]); rewards in [0, 1), episodes of 100."""
    rng = np.random.default_rng(seed)
    truncations = np.zeros(n, dtype=bool)
    truncations[episode - 1 :: episode] = True
    return TransitionDataset(
        observations=rng.standard_normal((n, 17)).astype(np.float32),
        actions=rng.uniform(-1, 1, (n, 6)).astype(np.float32),
        rewards=rng.uniform(0, 1, n).astype(np.float32),
        next_observations=rng.standard_normal((n, 17)).astype(np.float32),
        terminations=np.zeros(n, dtype=bool),
        truncations=truncations,
    )


def tiny(**kwargs: Any) -> Any:
    settings = {
        "tasks": (TASK,),
        "learners": ("shiftrl-awac",),
        "seeds": (0,),
        "checkpoints": (20, 40),
        "episodes": 1,
        "preset": "smoke",
    }
    return _bench().BenchSettings(**(settings | kwargs))


def run(settings: Any, out: Path) -> tuple[list[dict[str, Any]], str]:
    stream = io.StringIO()
    records = _bench().run_bench(settings, out, datasets={TASK: (synthetic(), "synthetic")}, stream=stream)
    return records, stream.getvalue()


# ------------------------------------------------------------------------------------------- the score
def test_percent_of_dataset_by_hand() -> None:
    assert lq.percent_of_dataset(1500.0, 3000.0) == 50.0
    assert lq.percent_of_dataset(4500.0, 3000.0) == 150.0
    assert lq.percent_of_dataset(-300.0, 1200.0) == -25.0
    assert lq.percent_of_dataset(0.0, 7.0) == 0.0


@pytest.mark.parametrize("dataset_return", [0.0, -10.0])
def test_percent_of_dataset_needs_a_positive_dataset_return(dataset_return: float) -> None:
    with pytest.raises(ValueError, match="dataset_return: expected a positive"):
        lq.percent_of_dataset(100.0, dataset_return)


def test_percent_of_dataset_raises_on_nan() -> None:
    with pytest.raises(ValueError, match="finite"):
        lq.percent_of_dataset(math.nan, 100.0)


# ------------------------------------------------------------------------------------------- the table
def fake_record(learner: str, seed: int, percents: dict[int, float], variant: str = "default") -> dict[str, Any]:
    library, algorithm = learner.split("-")
    rows = [
        {"updates": u, "eval_return": 10.0 * p, "eval_return_std": 1.0, "percent_of_dataset": p, "normalised": p / 2}
        for u, p in percents.items()
    ]
    return {
        "run_id": lq.run_id(TASK, learner, variant, seed),
        "task": TASK,
        "learner": learner,
        "library": library,
        "algorithm": algorithm,
        "variant": variant,
        "seed": seed,
        "learner_config": {},
        "dataset": {"id": "abc", "transitions": 500, "episodes": 5, "mean_return": 1000.0, "normalised": 21.7},
        "eval_episodes": 10,
        "checkpoints": rows,
    }


def fake_records() -> list[dict[str, Any]]:
    # Listed out of order: the table sorts learners as LEARNER_NAMES, the default variant first.
    return [
        fake_record("d3rlpy-awac", 0, {5000: 80.0, 10000: 90.0}),
        fake_record("shiftrl-awac", 1, {5000: 70.0, 10000: 110.0}, variant="ln"),
        fake_record("shiftrl-awac", 0, {5000: 90.0, 10000: 100.0}),
        fake_record("shiftrl-awac", 1, {5000: 110.0}),  # seed 1 stopped before 10k
    ]


def test_table_rows_cells_and_order() -> None:
    lines = lq.quality_table(fake_records()).splitlines()
    assert lines[0] == "| task | learner | variant | n | 5,000 updates | 10,000 updates |"
    rows = [line.split(" | ") for line in lines[2:]]
    assert [(r[1], r[2], r[3]) for r in rows] == [
        ("shiftrl-awac", "default", "2"),
        ("shiftrl-awac", "ln", "1"),
        ("d3rlpy-awac", "default", "1"),
    ]
    mean, low, high = mean_ci([90.0, 110.0])
    assert mean == 100.0
    assert rows[0][4] == format_ci(mean, low, high)
    assert rows[0][5].rstrip(" |") == "100"  # one seed reached 10k: its value, no interval
    assert rows[1][4:] == ["70", "110 |"]
    assert rows[2][4:] == ["80", "90 |"]


def test_table_of_another_metric() -> None:
    lines = lq.quality_table(fake_records(), "normalised").splitlines()
    assert lines[3].endswith("| 35 | 55 |")  # shiftrl-awac ln: half of 70 and 110


def test_curve_rows_pool_seeds_per_checkpoint() -> None:
    rows = lq.curve_rows(fake_records())
    first = rows[0]
    assert (first["learner"], first["variant"], first["updates"], first["n"], first["mean"]) == (
        "shiftrl-awac",
        "default",
        5000,
        2,
        100.0,
    )
    assert [(r["learner"], r["updates"], r["n"]) for r in rows[1:]] == [
        ("shiftrl-awac", 10000, 1),
        ("shiftrl-awac", 5000, 1),
        ("shiftrl-awac", 10000, 1),
        ("d3rlpy-awac", 5000, 1),
        ("d3rlpy-awac", 10000, 1),
    ]
    assert math.isnan(rows[1]["ci_low"])


def write_fake_dir(out: Path) -> None:
    runs = out / "runs"
    runs.mkdir(parents=True)
    plan = []
    for rec in fake_records():
        rid, cfg = rec["run_id"], {"learner": rec["learner"], "variant": rec["variant"]}
        payload = {"format": "shiftrl-run/1", "run_id": rid, "seed": rec["seed"], "config": cfg, "record": rec}
        (runs / f"{rid}.json").write_text(json.dumps(payload), encoding="utf-8")
        plan.append({"run_id": rid, "seed": rec["seed"], "config": cfg})
    sweep = {"experiment": lq.EXPERIMENT_NAME, "invocations": []}
    (out / "config.json").write_text(json.dumps({"sweep": sweep, "runs": plan}), encoding="utf-8")


def test_shiftrl_report_dispatches_to_the_bench_report(tmp_path: Path) -> None:
    write_fake_dir(tmp_path)
    written = rebuild_report(tmp_path)
    assert set(written) == {"table", "curves", "curves_csv"}
    text = (tmp_path / "table.md").read_text(encoding="utf-8")
    assert lq.quality_table(fake_records()) in text
    assert "- Walker2d-v5: 500 transitions, 5 complete episodes, mean return 1000" in text
    assert (tmp_path / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv_lines = (tmp_path / "curves.csv").read_text(encoding="utf-8").splitlines()
    assert csv_lines[0] == "task,learner,variant,updates,n,mean,ci_low,ci_high"
    assert csv_lines[2] == "Walker2d-v5,shiftrl-awac,default,10000,1,100.0,,"
    # Regenerating gives the same bytes (records in docs/runs are checked against their committed report).
    before = {name: path.read_bytes() for name, path in written.items()}
    assert {name: path.read_bytes() for name, path in rebuild_report(tmp_path).items()} == before


def test_report_without_finished_runs_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "runs").mkdir()
    sweep = {"experiment": lq.EXPERIMENT_NAME, "invocations": []}
    (tmp_path / "config.json").write_text(json.dumps({"sweep": sweep, "runs": []}), encoding="utf-8")
    with pytest.raises(ValueError, match="no finished runs"):
        rebuild_report(tmp_path)


# ---------------------------------------------------------------------------------------- the settings
def test_set_overrides_reach_the_learner_configs() -> None:
    bench = _bench()
    argv = ["--set", "awac.lam=0.3", "--set", "iql.hidden_sizes=[64, 64]", "--variant", "v1"]
    settings, out = bench.parse_settings([*argv, "--learners", "shiftrl-awac,shiftrl-iql", "--out", "somewhere"])
    configs = bench.learner_configs(settings)
    assert configs["awac"].lam == 0.3
    assert configs["iql"].hidden_sizes == (64, 64)
    assert configs["awac"].hidden_sizes == PRESETS["paper"].transfer.awac.hidden_sizes
    assert (settings.variant, out) == ("v1", Path("somewhere"))
    assert settings.checkpoints == (5000, 10000, 17500, 50000) and settings.seeds == (0, 1, 2)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--set", "awac.lamb=1"], "unknown key 'awac.lamb'"),
        (["--set", "awac.lam=-1"], "lam"),
        (["--set", "iterations=3"], "expected awac.FIELD=VALUE or iql.FIELD=VALUE"),
        (["--set", "awac.weight_normalisation=none"], "awac.weight_normalisation has no d3rlpy counterpart"),
        (["--set", "iql.value_lr=0.001"], "d3rlpy's IQL steps V at the critics' learning rate"),
        (["--checkpoints", "100,50"], "checkpoints: expected increasing"),
        (["--learners", "shiftrl-sac"], "learners: expected names"),
        (["--variant", "a/b"], "variant: expected a label"),
    ],
)
def test_bad_settings_are_one_line_errors(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _bench().main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_a_shiftrl_only_field_is_fine_without_d3rlpy_learners() -> None:
    settings, _ = _bench().parse_settings(["--set", "awac.weight_normalisation=none", "--learners", "shiftrl-awac"])
    assert _bench().learner_configs(settings)["awac"].weight_normalisation == "none"


@pytest.mark.skipif(HAS_D3RLPY, reason="d3rlpy is installed here")
def test_d3rlpy_learners_need_d3rlpy(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="d3rlpy is not installed here"):
        run(tiny(learners=("d3rlpy-awac",)), tmp_path)


# -------------------------------------------------------------------------------------------- the runs
def test_end_to_end_records_and_resume(tmp_path: Path) -> None:
    learners = ("shiftrl-awac", "shiftrl-iql", *(("d3rlpy-awac", "d3rlpy-iql") if HAS_D3RLPY else ()))
    records, log = run(tiny(learners=learners), tmp_path)
    assert "0 of" in log and len(records) == len(learners)
    data = synthetic()
    dataset_return = float(np.add.reduceat(data.rewards.astype(np.float64), np.arange(0, 500, 100)).mean())
    for rec in records:
        assert rec["dataset"]["mean_return"] == record_float(dataset_return)
        assert rec["dataset"]["episodes"] == 5 and rec["dataset"]["id"] == "synthetic"
        assert [row["updates"] for row in rec["checkpoints"]] == [20, 40]
        for row in rec["checkpoints"]:
            # Both stored at 10 significant digits: equal to the recomputed ratio up to that rounding.
            assert math.isclose(row["percent_of_dataset"], 100.0 * row["eval_return"] / dataset_return, rel_tol=1e-8)
            assert math.isclose(row["normalised"], d4rl_normalised(TASK, row["eval_return"]), rel_tol=1e-9)
    shiftrl = next(r for r in records if r["learner"] == "shiftrl-awac")
    assert shiftrl["learner_config"]["hidden_sizes"] == list(PRESETS["smoke"].transfer.awac.hidden_sizes)
    timings = json.loads((tmp_path / "timings.json").read_text(encoding="utf-8"))
    assert set(timings) == {r["run_id"] for r in records}
    assert all(len(t["train_seconds"]) == 2 and t["total_seconds"] > 0 for t in timings.values())
    config = json.loads((tmp_path / "config.json").read_text(encoding="utf-8"))
    assert config["sweep"]["experiment"] == lq.EXPERIMENT_NAME
    assert config["sweep"]["invocations"][0]["settings"]["checkpoints"] == [20, 40]
    assert (tmp_path / "table.md").is_file() and (tmp_path / "curves.png").is_file()

    # A rerun skips every finished run and leaves its file as it was.
    files = {p: p.read_bytes() for p in (tmp_path / "runs").glob("*.json")}
    records_again, log = run(tiny(learners=learners), tmp_path)
    assert records_again == [] and f"{len(learners)} of {len(learners)} runs finished before; 0 to run" in log
    assert {p: p.read_bytes() for p in files} == files
    assert len(json.loads((tmp_path / "config.json").read_text(encoding="utf-8"))["sweep"]["invocations"]) == 2


def test_rerun_is_byte_identical_and_a_corrupt_record_is_recomputed(tmp_path: Path) -> None:
    run(tiny(), tmp_path / "a")
    path = tmp_path / "a" / "runs" / f"{lq.run_id(TASK, 'shiftrl-awac', 'default', 0)}.json"
    original = path.read_bytes()
    path.write_text("{not json", encoding="utf-8")
    records, log = run(tiny(), tmp_path / "a")
    assert "corrupt" in log and len(records) == 1
    assert path.read_bytes() == original


def test_a_variant_sits_beside_the_default_and_its_name_is_its_config(tmp_path: Path) -> None:
    run(tiny(), tmp_path)
    run(tiny(variant="lam03", overrides=("awac.lam=0.3",)), tmp_path)
    names = sorted(p.name for p in (tmp_path / "runs").glob("*.json"))
    assert names == [f"{TASK}_shiftrl-awac_default_s0.json", f"{TASK}_shiftrl-awac_lam03_s0.json"]
    table = (tmp_path / "table.md").read_text(encoding="utf-8")
    assert "| shiftrl-awac | default | 1 |" in table and "| shiftrl-awac | lam03 | 1 |" in table
    with pytest.raises(ValueError, match="another config"):
        run(tiny(variant="lam03", overrides=("awac.lam=0.5",)), tmp_path)


def test_a_dataset_without_a_positive_mean_return_is_refused(tmp_path: Path) -> None:
    data = synthetic()
    negative = TransitionDataset(
        observations=data.observations,
        actions=data.actions,
        rewards=-data.rewards,
        next_observations=data.next_observations,
        terminations=data.terminations,
        truncations=data.truncations,
    )
    with pytest.raises(ValueError, match="positive mean episode return"):
        _bench().run_bench(tiny(), tmp_path, datasets={TASK: (negative, "negative")}, stream=io.StringIO())
