"""The recommended method's rule on committed records (shiftrl.experiments.choice): hand-made sweeps, exact outcomes."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import pytest

from shiftrl.experiments.choice import (
    ChoiceConfig,
    ChoiceTask,
    Rule,
    choose,
    load_choice,
    load_config,
    load_rule,
    report,
)
from shiftrl.experiments.sweeps import rebuild_report
from shiftrl.report import RUN_FILE_FORMAT, mean_ci


def _sweep(root: Path, name: str, runs: dict[str, list[tuple[float, float]]], **extra: object) -> None:
    """A sweep directory of ``runs``: method → [(final_score, collisions) per seed 0, 1, ...]."""
    directory = root / name / "runs"
    directory.mkdir(parents=True)
    for method, values in runs.items():
        for seed, (score, collisions) in enumerate(values):
            run_id = f"{method}-s{seed}-x"
            record = {"run_id": run_id, "method": method, "seed": seed, "final_score": score}
            record.update(collisions=collisions, **extra)
            payload = {"format": RUN_FILE_FORMAT, "run_id": run_id, "seed": seed, "config": {}, "record": record}
            (directory / f"{run_id}.json").write_text(json.dumps(payload), encoding="utf-8")


def _choice(root: Path, tasks: Sequence[Mapping[str, object]], candidates: list[str] | None = None) -> Path:
    out = root / "choice"
    out.mkdir()
    config = {
        "sweep": {"experiment": "choice"},
        "candidates": candidates or ["a", "b"],
        "baselines": ["target", "source"],
        "tasks": tasks,
    }
    (out / "config.json").write_text(json.dumps(config), encoding="utf-8")
    return out


def test_a_candidate_holds_at_the_best_baselines_lower_ci_and_the_most_held_tasks_win(tmp_path: Path) -> None:
    target = [(1.0, 10.0), (2.0, 12.0), (3.0, 14.0)]
    _, low, _ = mean_ci([1.0, 2.0, 3.0])  # the best baseline's lower CI bound on task one
    _sweep(tmp_path, "one", {"target": target, "source": [(0.0, 0.0)] * 3, "a": [(low, 5.0)] * 3})
    _sweep(tmp_path, "one_b", {"b": [(low - 1e-6, 1.0)] * 3})
    _sweep(tmp_path, "two", {"target": [(5.0, 3.0)] * 2, "a": [(5.0, 4.0)] * 2, "b": [(5.0, 2.0)] * 2})
    out = _choice(tmp_path, [{"name": "one", "sweeps": ["one", "one_b"]}, {"name": "two", "sweeps": ["two"]}])
    results, recommended = choose(*load_choice(out), tmp_path)
    assert results[0].best_baseline == "target"
    assert results[0].holds == {"a": True, "b": False}  # exactly at the bound holds; a hair below does not
    assert results[1].holds == {"a": True, "b": True}  # a zero-width CI: equal to the baseline holds
    assert results[0].candidates["a"].collisions == 5.0  # type: ignore[union-attr]
    assert recommended == "a"  # 2 tasks against 1, although b collides less on both


def test_a_tie_goes_to_fewer_collisions_and_a_missing_record_counts_against(tmp_path: Path) -> None:
    _sweep(tmp_path, "one", {"target": [(1.0, 9.0)] * 2, "a": [(2.0, 7.0)] * 2, "b": [(2.0, 3.0)] * 2})
    _sweep(tmp_path, "two", {"target": [(1.0, 9.0)] * 2, "a": [(2.0, 1.0)] * 2, "b": [(2.0, 2.0)] * 2})
    _sweep(tmp_path, "three", {"target": [(1.0, 9.0)] * 2, "b": [(2.0, 2.0)] * 2, "c": [(9.0, 0.0)] * 2})
    tasks = [{"name": n, "sweeps": [n]} for n in ("one", "two", "three")]
    results, recommended = choose(*load_choice(_choice(tmp_path, tasks, ["a", "b", "c"])), tmp_path)
    assert [r.holds for r in results] == [
        {"a": True, "b": True, "c": False},
        {"a": True, "b": True, "c": False},
        {"a": False, "b": True, "c": True},
    ]
    assert recommended == "b"  # holds on 3; a has no record on task three


def test_same_as_filters_and_budget_free_runs(tmp_path: Path) -> None:
    _sweep(tmp_path, "budget_200", {"target": [(1.0, 5.0)] * 2, "b": [(3.0, 1.0)] * 2}, n_initial_target=200)
    _sweep(tmp_path, "budget_1000", {"target": [(4.0, 5.0)] * 2, "b": [(3.5, 1.0)] * 2}, n_initial_target=1000)
    _sweep(tmp_path, "free", {"source": [(2.0, 0.0)] * 2}, n_initial_target=200)
    task = {"sweeps": ["budget_200", "budget_1000", "free"], "budget_free": ["source"], "same_as": {"a": "b"}}
    tasks = [{"name": f"budget {n}", "where": {"n_initial_target": n}, **task} for n in (200, 1000)]
    out = _choice(tmp_path, tasks)
    results, _ = choose(*load_choice(out), tmp_path)
    assert results[0].best_baseline == "source" and results[0].baselines["target"].mean == 1.0
    assert results[1].best_baseline == "target" and results[1].baselines["target"].mean == 4.0
    assert results[1].holds == {"a": False, "b": False}
    assert results[0].candidates["a"] == results[0].candidates["b"]  # a takes b's records
    text = (Path(report(out, runs_root=tmp_path)["table"])).read_text(encoding="utf-8")
    assert "| budget 200 | final_score | source 2 [2, 2], 0 coll. |" in text
    assert "(= b): holds" in text and "Recommended by the rule: **a**." in text  # tie, fewer collisions: equal


def test_repeated_runs_must_agree_and_shiftrl_report_dispatches(tmp_path: Path) -> None:
    _sweep(tmp_path, "one", {"target": [(1.0, 0.0)], "a": [(2.0, 0.0)]})
    _sweep(tmp_path, "again", {"a": [(2.5, 0.0)]})
    out = _choice(tmp_path, [{"name": "one", "sweeps": ["one", "again"]}])
    with pytest.raises(ValueError, match="a seed 0 is in one and again with different final_score"):
        choose(*load_choice(out), tmp_path)
    (tmp_path / "again" / "runs" / "a-s0-x.json").unlink()
    assert rebuild_report(out)["table"].is_file()  # `shiftrl report` finds the choice by its config


def test_the_floor_and_the_collecting_methods_collisions_bound_a_candidate(tmp_path: Path) -> None:
    ours = [(4.0, 3.0), (5.0, 5.0), (6.0, 7.0)]
    _, ours_low, _ = mean_ci([4.0, 5.0, 6.0])
    _, _, coll_high = mean_ci([3.0, 5.0, 7.0])  # ours' collisions' upper CI bound
    _sweep(
        tmp_path,
        "one",
        {
            "target": [(1.0, 9.0)] * 3,
            "ours": ours,
            "a": [(ours_low, coll_high)] * 3,  # exactly at both bounds: holds
            "b": [(ours_low - 1e-6, 0.0)] * 3,  # above the best baseline, a hair below ours' CI
            "c": [(9.0, coll_high + 1e-6)] * 3,  # the best score, but collides more than ours' upper bound
        },
    )
    out = _choice(tmp_path, [{"name": "one", "sweeps": ["one"]}], ["a", "b", "c"])
    config = json.loads((out / "config.json").read_text(encoding="utf-8"))
    (out / "config.json").write_text(json.dumps({**config, "floor": "ours", "collecting": ["target", "ours"]}))
    results, recommended = choose(*load_choice(out), tmp_path, load_rule(out))
    assert results[0].holds == {"a": True, "b": False, "c": False}
    assert results[0].failed == {"b": "below floor", "c": "collides"}
    assert results[0].others["ours"].collisions == 5.0 and recommended == "a"
    old, _ = choose(*load_choice(out), tmp_path)  # without the rule's additions all three hold
    assert old[0].holds == {"a": True, "b": True, "c": True}
    text = Path(report(out, runs_root=tmp_path)["table"]).read_text(encoding="utf-8")
    assert ": below floor" in text and ": collides" in text and "lower end of the CI of `ours`'s mean" in text


def test_the_report_draws_every_task_and_lists_its_numbers_beside_the_figure(tmp_path: Path) -> None:
    _sweep(tmp_path, "one", {"target": [(1.0, 9.0), (3.0, 11.0)], "source": [(0.0, 0.0)] * 2, "a": [(4.0, 1.0)] * 2})
    _sweep(tmp_path, "two", {"source": [(5.0, 0.0)], "b": [(2.0, 3.0)]})
    out = _choice(tmp_path, [{"name": "one", "sweeps": ["one"]}, {"name": "two, again", "sweeps": ["two"]}])
    written = report(out, runs_root=tmp_path)
    png = written["figure"].read_bytes()
    assert written["figure"] == out / "choice.png" and png.startswith(b"\x89PNG")
    _, low, high = mean_ci([1.0, 3.0])
    assert (out / "choice.csv").read_text(encoding="utf-8").splitlines() == [
        "task,metric,method,role,n,mean,ci_low,ci_high,collisions,verdict",
        f"one,final_score,target,baseline,2,2.0,{low!r},{high!r},10.0,best",
        "one,final_score,source,baseline,2,0.0,0.0,0.0,0.0,",
        "one,final_score,a,candidate,2,4.0,4.0,4.0,1.0,holds",  # b has no record on task one: not drawn
        '"two, again",final_score,source,baseline,1,5.0,,,0.0,best',  # one seed: no CI
        '"two, again",final_score,b,candidate,1,2.0,,,3.0,below',
    ]
    assert report(out, runs_root=tmp_path)["figure"].read_bytes() == png  # the same records, the same bytes


def test_a_malformed_rule_is_one_line(tmp_path: Path) -> None:
    out = _choice(tmp_path, [{"name": "one", "sweeps": ["one"]}])
    config = json.loads((out / "config.json").read_text(encoding="utf-8"))
    (out / "config.json").write_text(json.dumps({**config, "collecting": "ours"}))
    with pytest.raises(ValueError, match=r"collecting: expected a list of method names, got 'ours'"):
        load_rule(out)


def test_a_choice_on_part_of_its_suite_gives_no_verdict(tmp_path: Path) -> None:
    _sweep(tmp_path, "one", {"target": [(1.0, 0.0)] * 2, "a": [(2.0, 0.0)] * 2})
    out = _choice(tmp_path, [{"name": "one", "sweeps": ["one"]}])
    config = json.loads((out / "config.json").read_text(encoding="utf-8"))
    (out / "config.json").write_text(json.dumps({**config, "suite_size": 3}))
    text = Path(report(out, runs_root=tmp_path)["table"]).read_text(encoding="utf-8")
    assert "Not a verdict: 1 of the rule's 3 development tasks. With these so far: a." in text
    assert "Recommended by the rule" not in text
    (out / "config.json").write_text(json.dumps({**config, "suite_size": 1}))
    assert "Recommended by the rule: **a**." in Path(report(out, runs_root=tmp_path)["table"]).read_text("utf-8")
    for bad in (0, "14", True):
        (out / "config.json").write_text(json.dumps({**config, "suite_size": bad}))
        with pytest.raises(ValueError, match=r"config.json.suite_size: expected a positive number of tasks, got"):
            report(out, runs_root=tmp_path)


def test_load_config_reads_every_field_of_the_choice_directory(tmp_path: Path) -> None:
    task = {"name": "one", "sweeps": ["one", "one_b"], "where": {"n": 2}, "same_as": {"a": "x"}}
    out = _choice(tmp_path, [task])
    config = json.loads((out / "config.json").read_text(encoding="utf-8"))
    extra = {"floor": "ours", "collecting": ["target", "a"], "suite_size": 4}
    (out / "config.json").write_text(json.dumps({**config, **extra}), encoding="utf-8")
    expected_task = ChoiceTask("one", ("one", "one_b"), where={"n": 2}, same_as={"a": "x"})
    rule = Rule("ours", ("target", "a"))
    assert load_config(out) == ChoiceConfig(("a", "b"), ("target", "source"), (expected_task,), rule, 4)
    assert load_choice(out) == (["a", "b"], ["target", "source"], [expected_task]) and load_rule(out) == rule


def test_only_reads_the_named_methods_of_a_sweep(tmp_path: Path) -> None:
    _sweep(tmp_path, "old", {"target": [(1.0, 4.0)] * 2, "a": [(9.0, 0.0)] * 2, "b": [(9.0, 0.0)] * 2})
    _sweep(tmp_path, "new", {"a": [(0.5, 0.0)] * 2, "b": [(2.0, 0.0)] * 2})
    out = _choice(tmp_path, [{"name": "one", "sweeps": ["new", "old"], "only": {"old": ["target"]}}])
    results, recommended = choose(*load_choice(out), tmp_path)  # without only, a's records would disagree
    assert results[0].candidates["a"].mean == 0.5 and results[0].baselines["target"].mean == 1.0  # type: ignore[union-attr]
    assert results[0].holds == {"a": False, "b": True} and recommended == "b"
    assert load_config(out).tasks[0].only == {"old": ("target",)}
    config = json.loads((out / "config.json").read_text(encoding="utf-8"))
    for only, message in (
        ({"other": ["target"]}, r"tasks\[0\]\.only: 'other' is not one of the task's sweeps"),
        ({"old": "target"}, r"tasks\[0\]\.only\.old: expected a list of method names, got 'target'"),
        (["old"], r"tasks\[0\]\.only: expected an object of sweep: \[methods\], got \['old'\]"),
    ):
        bad = {**config, "tasks": [{**config["tasks"][0], "only": only}]}
        (out / "config.json").write_text(json.dumps(bad), encoding="utf-8")
        with pytest.raises(ValueError, match=message):
            load_config(out)
