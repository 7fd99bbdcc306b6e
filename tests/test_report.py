"""Tests of shiftrl.report: bootstrap summaries, Markdown tables, curve figures and sweep reports."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from _runner_fixtures import FixtureConfig, noisy_run
from shiftrl.experiments.runner import grid, run_sweep
from shiftrl.report import (
    CurveFigure,
    build_report,
    csv_value,
    curve_points,
    load_records,
    mean_ci,
    methods_in_order,
    plot_curves,
    summarize,
    table_markdown,
)


def _record(
    method: str, seed: int, final: float, collisions: int, returns: list[float], hits: list[int]
) -> dict[str, Any]:
    return {
        "run_id": f"{method}-s{seed}",
        "method": method,
        "seed": seed,
        "final_score": final,
        "collisions": collisions,
        "target_interactions": 100 * len(returns),
        "iterations": [
            {"iteration": i, "target_interactions": 100 * (i + 1), "eval_return": r, "collisions": c}
            for i, (r, c) in enumerate(zip(returns, hits, strict=True))
        ],
    }


RECORDS = [
    _record("source", 0, -50.0, 0, [-50.0, -50.0], [0, 0]),
    _record("ours", 0, 8.3, 294, [1.0, 8.3], [200, 94]),
    _record("ours", 1, 8.3, 294, [3.0, 8.3], [100, 194]),
]


# --------------------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------------------


def test_mean_ci_matches_scipy_bca_exactly() -> None:
    x = [1.0, 2.5, 2.0, 7.0, 3.0]
    mean, low, high = mean_ci(x)
    expected = stats.bootstrap(
        (np.array(x),), np.mean, confidence_level=0.95, n_resamples=9999, method="BCa", rng=np.random.default_rng(0)
    )
    assert mean == pytest.approx(3.1, abs=1e-15)
    assert (low, high) == (expected.confidence_interval.low, expected.confidence_interval.high)
    assert mean_ci(x) == (mean, low, high)  # seeded: deterministic


def test_mean_ci_degenerate_cases() -> None:
    one = mean_ci([4.0])
    assert one[0] == 4.0 and math.isnan(one[1]) and math.isnan(one[2])
    assert mean_ci([2.5, 2.5, 2.5]) == (2.5, 2.5, 2.5)
    with pytest.raises(ValueError, match="at least one value"):
        mean_ci([])
    with pytest.raises(ValueError, match="non-finite value nan at index 1"):
        mean_ci([1.0, float("nan")])


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(min_value=-1e6, max_value=1e6), min_size=2, max_size=8))
def test_mean_ci_interval_is_finite_and_ordered(x: list[float]) -> None:
    _, low, high = mean_ci(x)
    assert math.isfinite(low) and math.isfinite(high)
    assert low <= high
    assert min(x) - 1e-6 <= low and high <= max(x) + 1e-6


def test_summarize_groups_by_method_in_order_of_appearance() -> None:
    rows = summarize(RECORDS, "final_score")
    assert rows == [
        {
            "method": "source",
            "metric": "final_score",
            "n": 1,
            "mean": -50.0,
            "std": None,
            "ci_low": None,
            "ci_high": None,
        },
        {"method": "ours", "metric": "final_score", "n": 2, "mean": 8.3, "std": 0.0, "ci_low": 8.3, "ci_high": 8.3},
    ]
    assert [r["method"] for r in summarize(RECORDS, "collisions", methods=["ours", "source"])] == ["ours", "source"]
    assert methods_in_order(RECORDS, ["darc", "ours"]) == ["ours", "source"]


def test_summarize_bad_metrics_are_precise_errors() -> None:
    with pytest.raises(ValueError, match=r"^record 0 \(run source-s0\) has no metric 'crash_rate'$"):
        summarize(RECORDS, "crash_rate")
    bad = [*RECORDS, {**RECORDS[1], "run_id": "x", "final_score": float("inf")}]
    with pytest.raises(ValueError, match=r"record 3 \(run x\): metric 'final_score' is inf"):
        summarize(bad)
    with pytest.raises(ValueError, match="must be a number, got str"):
        summarize([{**RECORDS[0], "final_score": "8"}])


# --------------------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------------------


def test_table_markdown_with_paper_reference_and_extra_rows() -> None:
    table = table_markdown(
        RECORDS,
        reference={"ours": {"final_score": 8.3, "collisions": 294}, "source": {"final_score": -50}},
        extra_rows={"optimal": {"final_score": 8.5}},
    )
    assert table == (
        "| method | n | final_score (mean [95% CI]) | final_score (paper) | collisions (mean [95% CI]) "
        "| collisions (paper) |\n"
        "|---|---:|---:|---:|---:|---:|\n"
        "| source | 1 | -50 | -50 | 0 | — |\n"
        "| ours | 2 | 8.300 [8.300, 8.300] | 8.300 | 294 [294, 294] | 294 |\n"
        "| optimal |  | 8.500 |  | — |  |\n"
    )


def test_table_markdown_shows_a_paper_column_only_where_the_paper_has_a_number() -> None:
    records = [{**r, "longest_collision_run": 3} for r in RECORDS]
    metrics = ("final_score", "longest_collision_run", "collisions")
    table = table_markdown(records, metrics, reference={"ours": {"final_score": 8.3}}, extra_rows={"optimal": {}})
    assert table == (
        "| method | n | final_score (mean [95% CI]) | final_score (paper) | longest_collision_run (mean [95% CI]) "
        "| collisions (mean [95% CI]) |\n"
        "|---|---:|---:|---:|---:|---:|\n"
        "| source | 1 | -50 | — | 3 | 0 |\n"
        "| ours | 2 | 8.300 [8.300, 8.300] | 8.300 | 3 [3, 3] | 294 [294, 294] |\n"
        "| optimal |  | — |  | — | — |\n"
    )
    # The paper's numbers are for methods this table does not show: no paper column at all.
    only_source = [r for r in records if r["method"] == "source"]
    plain = table_markdown(only_source, metrics)
    assert table_markdown(only_source, metrics, reference={"ours": {"final_score": 8.3, "collisions": 294}}) == plain
    assert plain.splitlines()[0] == (
        "| method | n | final_score (mean [95% CI]) | longest_collision_run (mean [95% CI]) | collisions (mean [95% CI]) |"
    )


def test_table_markdown_without_reference_and_with_varied_seeds() -> None:
    records = [{"method": "darc", "final_score": v, "run_id": str(i)} for i, v in enumerate([1.0, 2.0, 4.0])]
    _, low, high = mean_ci([1.0, 2.0, 4.0])
    table = table_markdown(records, metrics=("final_score",))
    assert table.splitlines()[2] == f"| darc | 3 | 2.333 [{low:.3f}, {high:.3f}] |"
    with pytest.raises(ValueError, match="at least one record"):
        table_markdown([])


# --------------------------------------------------------------------------------------------------------
# Curves
# --------------------------------------------------------------------------------------------------------


def test_curve_points_pool_runs_per_x_and_derive_cumulative_sums() -> None:
    pts = curve_points(RECORDS, "target_interactions", "collisions_cumulative")
    assert [(p["method"], p["x"], p["n"], p["mean"]) for p in pts] == [
        ("source", 100.0, 1, 0.0),
        ("source", 200.0, 1, 0.0),
        ("ours", 100.0, 2, 150.0),
        ("ours", 200.0, 2, 294.0),
    ]
    assert math.isnan(pts[0]["ci_low"])
    ret = curve_points(RECORDS, "target_interactions", "eval_return")
    assert ret[2]["mean"] == 2.0 and ret[3]["mean"] == 8.3
    with pytest.raises(ValueError, match=r"record 0 \(run source-s0\) iteration 0 has no 'eval_crash_rate'"):
        curve_points(RECORDS, "target_interactions", "eval_crash_rate")


def test_plot_curves_writes_png_and_csv_of_the_plotted_data(tmp_path: Path) -> None:
    png = plot_curves(RECORDS, tmp_path / "fig" / "curves.png", title="toy")
    assert png == tmp_path / "fig" / "curves.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.reader(io.StringIO((tmp_path / "fig" / "curves.csv").read_text())))
    assert rows[0] == ["method", "series", "target_interactions", "n", "mean", "ci_low", "ci_high"]
    assert rows[1] == ["source", "eval_return", "100.0", "1", "-50.0", "", ""]
    assert ["ours", "collisions_cumulative", "200.0", "2", "294.0", "294.0", "294.0"] in rows
    assert len(rows) == 1 + 2 * 4
    first = png.read_bytes()
    plot_curves(RECORDS, png, title="toy")
    assert png.read_bytes() == first  # same data → same bytes
    with pytest.raises(ValueError, match=r"must end in \.png"):
        plot_curves(RECORDS, tmp_path / "x.jpg")


# --------------------------------------------------------------------------------------------------------
# Reports of a sweep directory
# --------------------------------------------------------------------------------------------------------


def _sweep(out: Path) -> None:
    specs = grid([FixtureConfig(method="ours"), FixtureConfig(method="darc", offset=1.0)], [0, 1, 2])
    run_sweep(noisy_run, specs, out, backend="inline", stream=io.StringIO())


def test_build_report_from_a_sweep(tmp_path: Path) -> None:
    _sweep(tmp_path)

    def extra(records: list[dict[str, Any]], out: Path) -> dict[str, Path]:
        return {"crash": plot_curves(records, out / "crash.png", ys=("collisions",))}

    written = build_report(
        tmp_path,
        reference={"ours": {"final_score": 8.3}},
        figures=(CurveFigure(), CurveFigure(name="returns", ys=("eval_return",), title="Returns")),
        extra=(extra,),
    )
    assert set(written) == {"table", "curves", "curves_csv", "returns", "returns_csv", "crash"}
    assert all(p.exists() for p in written.values())
    text = (tmp_path / "table.md").read_text()
    assert "6 of 6 planned runs finished" in text
    assert "| ours | 3 |" in text and "| darc | 3 |" in text
    assert text.index("| ours |") < text.index("| darc |")  # spec order
    results = json.loads((tmp_path / "results.json").read_text())
    assert load_records(tmp_path) == results


def test_build_report_of_a_partial_sweep_skips_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _sweep(tmp_path)
    runs = sorted((tmp_path / "runs").glob("darc-*.json"))
    runs[0].unlink()  # not finished yet
    runs[1].write_text("{", encoding="utf-8")  # killed mid-write by something that is not atomic
    capsys.readouterr()
    build_report(tmp_path)
    assert capsys.readouterr().err.startswith(f"{runs[1]}: corrupt (not valid JSON")
    text = (tmp_path / "table.md").read_text()
    assert "4 of 6 planned runs finished" in text
    assert "| darc | 1 |" in text


def test_load_records_without_config_json_reads_every_run_file_sorted(tmp_path: Path) -> None:
    _sweep(tmp_path)
    (tmp_path / "config.json").unlink()
    records = load_records(tmp_path)
    assert [r["run_id"] for r in records] == sorted(r["run_id"] for r in records)
    assert len(records) == 6


def test_build_report_without_finished_runs_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "runs").mkdir()
    with pytest.raises(ValueError, match="no finished runs in"):
        build_report(tmp_path)
    with pytest.raises(ValueError, match="is not a directory"):
        build_report(tmp_path / "missing")


def test_the_stability_column_reads_the_record_or_derives_it_from_older_records_iterations() -> None:
    older = [  # written before eval_return_last3_std existed: the table derives it from the iterations
        _record("source", 0, -50.0, 0, [-50.0, -50.0], [0, 0]),
        _record("ours", 0, 4.0, 3, [-50.0, 0.0, 2.0, 4.0], [0, 1, 1, 1]),  # last 3: std sqrt(8/3) = 1.633
    ]
    today = {**_record("darc", 0, 10.0, 2, [0.0, 10.0], [1, 1]), "eval_return_last3_std": 0.5}  # stored: as is
    table = table_markdown([*older, today], ("final_score", "eval_return_last3_std"))
    assert table.splitlines()[0] == (
        "| method | n | final_score (mean [95% CI]) | eval_return_last3_std (mean [95% CI]) |"
    )
    assert table.splitlines()[2:] == [
        "| source | 1 | -50 | 0 |",
        "| ours | 1 | 4 | 1.633 |",
        "| darc | 1 | 10 | 0.5000 |",
    ]
    # Only a <key>_last3_std is derived, and only from numbers.
    with pytest.raises(ValueError, match="has no metric 'final_normalised'"):
        summarize(older, "final_normalised")
    with pytest.raises(ValueError, match="has no metric 'eval_normalised_last3_std'"):
        summarize(older, "eval_normalised_last3_std")


def test_build_report_of_a_sweep_shows_the_stability_column(tmp_path: Path) -> None:
    from shiftrl.report import format_ci

    _sweep(tmp_path)  # the fixture's records have no eval_return_last3_std: the column is derived
    build_report(tmp_path, metrics=("final_score", "eval_return_last3_std"))
    records = load_records(tmp_path)
    by_hand = [{**r, "x": float(f"{np.std([it['eval_return'] for it in r['iterations']][-3:]):.10g}")} for r in records]
    lines = (tmp_path / "table.md").read_text().splitlines()
    assert "| eval_return_last3_std (mean [95% CI]) |" in lines[4]
    for row in summarize(by_hand, "x"):
        assert row["mean"] > 0
        line = next(x for x in lines if x.startswith(f"| {row['method']} | 3 |"))
        assert line.endswith(f" | {format_ci(row['mean'], row['ci_low'], row['ci_high'])} |")


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_csv_value_reads_back_exactly_and_leaves_non_finite_empty(v: float) -> None:
    cell = csv_value(v)
    if math.isfinite(v):
        assert float(cell) == v and math.copysign(1.0, float(cell)) == math.copysign(1.0, v)
    else:
        assert cell == ""
