"""CLI: help, one-line errors with exit status 2, and smoke runs of the gridworld sweep on the tiny preset."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import unicodedata
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from shiftrl.cli import app
from shiftrl.experiments.gridworld import PRESETS as GRID_PRESETS
from shiftrl.transfer import MAIN_METHODS, METHOD_INFO, METHODS, RECOMMENDED

runner = CliRunner()


def invoke(*args: str) -> tuple[int, str, str]:
    res = runner.invoke(app, list(args))
    return res.exit_code, res.stdout, res.stderr


def test_help_lists_verbs() -> None:
    code, out, _ = invoke("--help")
    assert code == 0
    for verb in (
        "gridworld",
        "highway",
        "transfer",
        "source-data",
        "evaluate",
        "render",
        "report",
        "rerun",
        "methods",
        "config",
    ):
        assert verb in out


def test_gridworld_help_names_the_contract() -> None:
    code, out, _ = invoke("gridworld", "--help")
    assert code == 0
    for flag in ("--layouts", "--source-layout", "--target-layout", "--methods", "--seeds", "--preset", "--out"):
        assert flag in out


def test_main_and_recommended_methods_are_registered_and_described() -> None:
    assert 0 < len(MAIN_METHODS) <= 7 and len(set(MAIN_METHODS)) == len(MAIN_METHODS)
    assert "bc" in MAIN_METHODS and METHODS["bc"].fit == "cloning"  # the free baseline
    assert {m for m, spec in METHODS.items() if spec.fit != "offline-rl"} == {"bc"}
    assert MAIN_METHODS[:4] == ("source", "target", "darc", "ours") and MAIN_METHODS[-1] == RECOMMENDED
    assert all(m in METHODS for m in MAIN_METHODS)
    assert list(METHOD_INFO) == list(METHODS)  # every method has its line, in the registry's order
    for name, info in METHOD_INFO.items():
        assert info.group and info.about and info.origin, name
        assert "\n" not in info.about + info.origin, name


def _method_lines(text: str) -> dict[str, list[str]]:
    """Each method line of ``shiftrl methods`` split into its columns: mark and name, what it is, where from."""
    lines = {}
    for line in text.splitlines():
        name = line[2:].split(" ", 1)[0]
        if line[:2] in ("  ", "* ") and name in METHODS:
            assert name not in lines, name
            lines[name] = re.split(r" {2,}", line.strip())
    return lines


def _display_width(text: str) -> int:
    return sum(not unicodedata.combining(c) for c in text)


def test_methods_lists_the_main_ones_with_the_recommended_marked() -> None:
    code, out, err = invoke("methods")
    assert code == 0, err
    lines = _method_lines(out)
    assert list(lines) == list(MAIN_METHODS)
    assert lines["darc"] == [
        "darc",
        "source rewards + Δr; collects with the learned policy",
        "DARC (Eysenbach et al. 2021)",
    ]
    assert lines["ours"] == [
        "ours",
        "the paper's method: source rewards + Δr, graph collection",
        "paper §4, Algorithms 1-2",
    ]
    info = METHOD_INFO[RECOMMENDED]
    assert lines[RECOMMENDED] == [f"* {RECOMMENDED}", info.about, info.origin]
    assert [m for m, columns in lines.items() if columns[0].startswith("* ")] == [RECOMMENDED]
    # The origins line up as a terminal shows them (an accent such as p̂'s takes no column of its own).
    rows = [line for line in out.splitlines() if _method_lines(line)]
    starts = {
        _display_width(row[: row.rindex(METHOD_INFO[name].origin)]) for row, name in zip(rows, lines, strict=True)
    }
    assert len(starts) == 1
    assert out.endswith(
        "\n\n* recommended: chosen by the rule of docs/method.md (shiftrl.transfer.RECOMMENDED).\n"
        "`shiftrl methods --all` lists every registered method, the ablations too.\n"
    )


def test_methods_all_lists_every_registered_method_grouped() -> None:
    code, out, err = invoke("methods", "--all")
    assert code == 0, err
    lines = _method_lines(out)
    assert list(lines) == list(METHODS)
    for name, columns in lines.items():
        info = METHOD_INFO[name]
        assert columns == [("* " if name == RECOMMENDED else "") + name, info.about, info.origin]
    headings = [line for line in out.splitlines() if line.endswith(":")]
    assert headings == [f"{g}:" for g in dict.fromkeys(i.group for i in METHOD_INFO.values())]
    assert headings[:2] == ["The paper's comparison (§5):", "The paper's ablations of ours:"]
    assert out.count("\n\n") == len(headings)  # a blank line before every group but the first, and the footnote


@pytest.mark.parametrize("verb", ["gridworld", "highway", "transfer"])
def test_every_run_verb_names_the_main_methods_in_at_most_12_help_lines(verb: str) -> None:
    res = runner.invoke(app, [verb, "--help"], env={"COLUMNS": "80", "TERMINAL_WIDTH": "80"})
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80
    first = next(i for i, line in enumerate(lines) if "--methods" in line)
    column = lines[first].index("Comma-separated")
    block = [lines[first]]
    for line in lines[first + 1 :]:  # continuation lines: nothing left of the help column
        if line[1:column].strip():
            break
        block.append(line)
    assert len(block) <= 12, "\n".join(block)
    text = " ".join(line[column:].strip(" │") for line in block)
    assert text == (
        f"Comma-separated methods. The main ones: {', '.join(MAIN_METHODS[:-1])} and {RECOMMENDED} (recommended). "
        "`shiftrl methods` says what each is, `shiftrl methods --all` lists the ablations. "
        f"[default: source, target, darc, {RECOMMENDED}]"
    )
    group = typer.main.get_command(app)
    assert isinstance(group, typer.core.TyperGroup)  # the app has subcommands, so typer builds a group
    (param,) = [p for p in group.commands[verb].params if p.name == "methods"]
    assert param.default == f"source, target, darc, {RECOMMENDED}"


def test_config_describes_every_field() -> None:
    code, out, _ = invoke("config", "gridworld", "--preset", "smoke")
    assert code == 0
    assert "transfer.graph.eta" in out and "transfer.awac.lam" in out and "n_source" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ("--methods", "ours,dqn"),
            f"--methods: unknown method 'dqn' (main methods: {', '.join(MAIN_METHODS)}; "
            f"`shiftrl methods --all` lists all {len(METHODS)})",
        ),
        (("--seeds", "0,x"), "--seeds: expected non-negative integers, got 'x' in '0,x'"),
        (("--seeds", "1,1"), "--seeds: duplicate entries in '1,1'"),
        (("--preset", "huge"), "--preset: unknown preset 'huge' (valid: paper, paper-iql, quick, smoke)"),
        (("--layouts", "nope"), "--layouts: unknown layout pair 'nope' (valid: paper, detour, disjoint, maze, comb)"),
        (("--backend", "slurm"), "--backend: expected local, ray or inline, got 'slurm'"),
        (("--set", "transfer.awac.lamb=0.3"), "unknown key 'transfer.awac.lamb'"),
        (("--set", "transfer.iterations=many"), "transfer.iterations"),
        (("--set", "transfer.method=dqn"), "method: unknown method 'dqn'"),
        (("--set", "transfer.correction.xi=0"), "xi: expected a fraction in (0, 1], got 0"),
        (("--set", "transfer.correction.xi=1.5"), "xi: expected a fraction in (0, 1], got 1.5"),
        (("--set", "transfer.correction.reward=scaled"), "'transfer.correction.reward': expected Literal['eq14', "),
        (("--set", "transfer.correction.source_filter=best"), "'transfer.correction.source_filter': expected Literal"),
        (
            ("--set", "transfer.graph.untried_value=nan"),
            "GraphConfig.untried_value: expected None or a finite value, got nan",
        ),
        (
            ("--set", "transfer.graph.untried_value=inf"),
            "GraphConfig.untried_value: expected None or a finite value, got inf",
        ),
        (("--set", "transfer.graph.policy_support=-1"), "GraphConfig.policy_support: expected a finite value >= 0"),
        (
            ("--set", "transfer.graph.policy_support=5", "--methods", "ours"),
            "GraphConfig.policy_support: expected at most the number of actions (4), got 5.0",
        ),
        (("--set", "transfer.graph.policy_support_when=never"), "'transfer.graph.policy_support_when': expected"),
        (
            ("--set", "transfer.learner_steps_from=horizon", "--set", "transfer.learner_steps_per_iteration=9"),
            "--set transfer.learner_steps_per_iteration: read only at transfer.learner_steps_from=budget, and this "
            "config's is 'horizon' (the default: the step counts follow from the data); add --set",
        ),
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path: Path, args: tuple[str, ...], message: str) -> None:
    code, out, err = invoke("gridworld", "--preset", "smoke", "--out", str(tmp_path / "o"), *args)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert "Traceback" not in out + err
    assert not (tmp_path / "o" / "runs").exists()  # nothing ran, nothing half-written


def test_a_budget_the_runs_would_not_read_is_an_error_also_in_a_config_file(tmp_path: Path) -> None:
    toml = tmp_path / "o.toml"
    toml.write_text("[transfer]\ninitial_learner_steps = 9\n")
    code, _, err = invoke("gridworld", "--preset", "quick", "--config", str(toml), "--out", str(tmp_path / "o"))
    assert code == 2 and err.strip().splitlines() == [
        f"shiftrl: error: {toml}: transfer.initial_learner_steps: read only at transfer.learner_steps_from=budget, "
        "and this config's is 'horizon' (the default: the step counts follow from the data); add --set "
        "transfer.learner_steps_from=budget to use a fixed budget"
    ], err
    assert not (tmp_path / "o").exists()
    assert GRID_PRESETS["quick"].transfer.learner_steps_from == "horizon"
    assert GRID_PRESETS["smoke"].transfer.learner_steps_from == "budget"  # which is why the smoke runs take its budget


def test_a_config_file_then_set_reach_the_saved_config(tmp_path: Path) -> None:
    # the TOML is read once and merged before --set: a --set of the same key wins, the file's other keys stay
    toml = tmp_path / "o.toml"
    toml.write_text("[transfer]\niterations = 1\nsteps_per_iteration = 40\ninitial_learner_steps = 7\n")
    out = tmp_path / "o"
    args = ("--preset", "smoke", "--config", str(toml), "--set", "transfer.steps_per_iteration=30")
    code, _, err = invoke("gridworld", *args, "--methods", "target", "--seeds", "0", "--out", str(out), "-q")
    assert code == 0, err
    transfer = json.loads((out / "config.json").read_text())["sweep"]["config"]["transfer"]
    assert (transfer["iterations"], transfer["steps_per_iteration"], transfer["initial_learner_steps"]) == (1, 30, 7)


def test_layout_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.txt"
    bad.write_text("S..\n.x.\n..G\n")
    ok = tmp_path / "ok.txt"
    ok.write_text("S..\n...\n..G\n")
    code, _, err = invoke("gridworld", "--source-layout", str(bad), "--target-layout", str(ok), "--preset", "smoke")
    assert code == 2 and "unknown character 'x' at row 1, col 1" in err
    code, _, err = invoke("gridworld", "--source-layout", str(tmp_path / "missing.txt"), "--target-layout", str(ok))
    assert code == 2 and "missing.txt: no such file" in err
    code, _, err = invoke("gridworld", "--source-layout", str(ok))
    assert code == 2 and "--source-layout and --target-layout go together" in err


def test_unreachable_goal_and_too_large_layouts_exit_2_and_write_nothing(tmp_path: Path) -> None:
    ok = tmp_path / "ok.txt"
    ok.write_text("S..\n...\n..G\n")
    walled = tmp_path / "walled.txt"
    walled.write_text("S..\n###\n..G\n")
    huge = tmp_path / "huge.txt"
    huge.write_text("S" + "." * 64 + "\n" + ("." * 65 + "\n") * 62 + "G" + "." * 64 + "\n")  # 64x65 cells
    cases = [
        (ok, walled, "target_layout: the target's goal G at (2, 2) cannot be reached from its start S at (0, 0)"),
        (huge, huge, "source_layout: layout: 64x65 = 4160 cells; the one-hot observation allows at most"),
    ]
    for source, target, message in cases:
        out = tmp_path / "o"
        args = ("gridworld", "--source-layout", str(source), "--target-layout", str(target), "--preset", "smoke")
        code, _, err = invoke(*args, "--out", str(out))
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and message in lines[0], err
        assert not out.exists()


def test_report_on_missing_or_foreign_dir(tmp_path: Path) -> None:
    code, _, err = invoke("report", str(tmp_path / "nothing"))
    assert code == 2 and "no such directory" in err
    code, _, err = invoke("report", str(tmp_path))
    assert code == 2 and "config.json: missing" in err


def test_gridworld_smoke_sweep_resume_and_report(tmp_path: Path) -> None:
    out = tmp_path / "gw"
    args = ("gridworld", "--preset", "smoke", "--methods", "source,darc,ours", "--seeds", "0", "--out", str(out))
    code, stdout, err = invoke(*args, "--backend", "inline", "--quiet")
    assert code == 0, err
    records = json.loads((out / "results.json").read_text())
    assert [r["method"] for r in records] == ["source", "darc", "ours"]
    for rec in records:
        for key in (
            "method",
            "seed",
            "final_score",
            "collisions",
            "target_interactions",
            "optimal_score",
            "iterations",
            "longest_collision_run",
            "collisions_per_1k_steps",
            "worst_collisions_per_1k_steps",
        ):
            assert key in rec
        assert rec["optimal_score"] == pytest.approx(8.3)
        assert [it["iteration"] for it in rec["iterations"]] == [0, 1, 2]
        for it in rec["iterations"]:
            assert {"iteration", "target_interactions", "eval_return", "collisions", "longest_collision_run"} <= set(it)
            assert it["collisions_per_1k_steps"] == pytest.approx(10.0 * it["collisions"] if it["iteration"] else 0.0)
        assert rec["longest_collision_run"] == max(it["longest_collision_run"] for it in rec["iterations"])
    assert records[0]["target_interactions"] == 0  # source collects nothing
    assert records[1]["target_interactions"] == 200 and records[2]["target_interactions"] == 200
    for name in ("table.md", "curves.png", "curves.csv", "trajectories.png", "config.json", "timings.json"):
        assert (out / name).is_file(), name
    table = (out / "table.md").read_text()
    assert "BFS target optimum" in table and "| darc |" in table
    assert "longest_collision_run (mean" in table and "worst_collisions_per_1k_steps (mean" in table
    before = {p.name: p.read_bytes() for p in (out / "runs").iterdir()}

    # Rerun: nothing is recomputed, the results are byte-identical.
    results = (out / "results.json").read_bytes()
    code, stdout, err = invoke(*args, "--backend", "inline", "--quiet")
    assert code == 0, err
    assert (out / "results.json").read_bytes() == results
    assert {p.name: p.read_bytes() for p in (out / "runs").iterdir()} == before

    code, stdout, _ = invoke("report", str(out))
    assert code == 0 and "table" in stdout

    # Each run's saved policy, evaluated on its own, scores what its record says.
    for rec in records[1:]:
        (policy,) = (out / "runs").glob(f"{rec['run_id']}.policy.pt")
        code, stdout, err = invoke("evaluate", str(policy), "--json")
        assert code == 0, err
        result = json.loads(stdout)
        assert result["env_kwargs"] == {"layout": "paper:target", "max_steps": 500}
        assert result["return"]["mean"] == pytest.approx(rec["final_score"], abs=1e-9)


def test_a_resume_with_fewer_methods_or_other_seeds_keeps_the_directorys_plan(tmp_path: Path) -> None:
    out = tmp_path / "gw"
    common = ("gridworld", "--preset", "smoke", "--out", str(out), "--backend", "inline", "--quiet")
    code, _, err = invoke(*common, "--methods", "source,darc", "--seeds", "0")
    assert code == 0, err
    before = {p.name: p.read_bytes() for p in (out / "runs").iterdir()}

    code, stdout, err = invoke(*common, "--methods", "ours", "--seeds", "0,1")
    assert code == 0, err
    assert "planned but not computed by this call: 2 of the 4 runs (2 of them finished)" in stdout
    saved = json.loads((out / "config.json").read_text())
    assert (saved["sweep"]["methods"], saved["sweep"]["seeds"]) == (["source", "darc", "ours"], [0, 1])
    records = json.loads((out / "results.json").read_text())
    assert [(r["method"], r["seed"]) for r in records] == [("source", 0), ("darc", 0), ("ours", 0), ("ours", 1)]
    assert [p["run_id"] for p in saved["runs"]] == [r["run_id"] for r in records]  # no source or darc seed 1
    assert {
        name: data for name, data in ((p.name, p.read_bytes()) for p in (out / "runs").iterdir()) if name in before
    } == before  # the earlier runs are kept as they were
    table = (out / "table.md").read_text()
    assert "| source |" in table and "| darc |" in table and "| ours |" in table

    # Another resolved config is another sweep: its plan replaces this one, and stderr says where they differ.
    code, _, err = invoke(*common, "--methods", "ours", "--seeds", "0", "--set", "transfer.awac.lam=0.5")
    assert code == 0, err
    assert (
        f"{out / 'config.json'}: its plan of 4 runs is replaced by this call's: the sweep differs at "
        "config.transfer.awac.lam" in err
    )
    assert [r["method"] for r in json.loads((out / "results.json").read_text())] == ["ours"]


@pytest.mark.parametrize("verb", ["gridworld", "highway", "mujoco", "transfer"])
def test_every_run_verbs_help_says_how_a_rerun_resumes(verb: str) -> None:
    code, out, _ = invoke(verb, "--help")
    assert code == 0
    flat = " ".join(re.sub(r"[│╭╮╰╯─]", " ", out).split())  # rich wraps the help text in a box
    assert "Rerunning into it resumes" in flat and "add their runs to its plan (config.json)" in flat


def test_console_script_runs_in_a_subprocess(tmp_path: Path) -> None:
    """The installed entry point, a real process pool, and an error path without a traceback."""
    out = tmp_path / "gw"
    exe = Path(sys.executable).with_name("shiftrl")
    res = subprocess.run(
        [str(exe), "gridworld", "--preset", "smoke", "--methods", "target", "--seeds", "0,1", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert res.returncode == 0, res.stderr
    assert len(json.loads((out / "results.json").read_text())) == 2
    assert len(list((out / "runs").glob("target-s*.policy.pt"))) == 2  # handed back by the pool's workers
    bad = subprocess.run([str(exe), "gridworld", "--seeds", "-1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and bad.stderr.count("\n") == 1


def test_rerun_checks_a_record_byte_for_byte(tmp_path: Path) -> None:
    out = tmp_path / "o"
    args = ("gridworld", "--preset", "smoke", "--methods", "ours-filtered", "--seeds", "1", "--out", str(out))
    code, _, err = invoke(*args, "--backend", "inline", "--quiet")
    assert code == 0, err
    (run_file,) = (out / "runs").glob("ours-filtered-s1-*.json")
    code, stdout, err = invoke("rerun", str(run_file))
    assert code == 0 and "identical record" in stdout, err
    payload = json.loads(run_file.read_text())
    score = payload["record"]["final_score"]
    payload["record"]["final_score"] = score + 1.0  # a tampered (or stale) record is caught
    run_file.write_text(json.dumps(payload))
    code, _, err = invoke("rerun", str(run_file))
    assert code == 1 and f"  final_score: stored {json.dumps(score + 1.0)}, fresh {json.dumps(score)}\n" in err, err
    code, _, err = invoke("rerun", str(tmp_path / "missing.json"))
    assert code == 2 and err.strip().endswith("no such run file")


def test_record_mismatch_allows_added_metrics_only() -> None:
    from shiftrl.experiments.sweeps import record_mismatch

    stored: dict[str, Any] = {"final_score": 8.3, "iterations": [{"eval_return": 1.0}, {"eval_return": 2.0}]}
    grown = {"final_score": 8.3, "new": 1, "iterations": [{"eval_return": 1.0, "x": 0}, {"eval_return": 2.0, "x": 1}]}
    assert record_mismatch(stored, stored) == (None, [])
    assert record_mismatch(stored, grown) == (None, ["iterations.*.x", "new"])
    changed = {**grown, "iterations": [{"eval_return": 1.0}, {"eval_return": 2.5}]}
    assert record_mismatch(stored, changed)[0] == "iterations.1.eval_return"
    assert record_mismatch(stored, {"iterations": stored["iterations"]})[0] == "final_score"
    assert record_mismatch(stored, {**stored, "iterations": stored["iterations"][:1]})[0] == "iterations.1"


def test_record_differences_lists_every_field_with_both_values() -> None:
    from shiftrl.experiments.sweeps import ABSENT, Difference, record_differences, record_scores

    stored = {
        "final_score": 8.3,
        "collisions": 3,
        "seed": 1,
        "iterations": [{"eval_return": -50.0, "collisions": 0}, {"eval_return": 8.3, "collisions": 3}, {"k": 2}],
    }
    fresh = {
        "final_score": 7.5,
        "collisions": 3.0,  # the same number, not the same bytes in the run file
        "added": True,
        "iterations": [{"eval_return": -50.0, "collisions": 0, "x": 1}, {"eval_return": 7.5, "collisions": 4}],
    }
    assert record_differences(stored, fresh) == (
        [
            Difference("final_score", 8.3, 7.5),
            Difference("collisions", 3, 3.0),
            Difference("seed", 1, ABSENT),
            Difference("iterations.1.eval_return", 8.3, 7.5),
            Difference("iterations.1.collisions", 3, 4),
            Difference("iterations.2", {"k": 2}, ABSENT),
        ],
        ["added", "iterations.*.x"],
    )
    assert record_differences(fresh, stored)[0][-1] == Difference("iterations.2", ABSENT, {"k": 2})
    assert record_differences(stored, stored) == ([], [])
    assert record_differences({"a": [1]}, {"a": {"0": 1}}) == ([Difference("a", [1], {"0": 1})], [])
    assert record_scores(stored) == {"final_score": 8.3, "eval_return": [-50.0, 8.3, None]}
    assert record_scores({"final_score": 1.0}) == {"final_score": 1.0, "eval_return": None}


def _rerun_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, stored: dict[str, object], fresh: dict[str, object]
) -> tuple[int, str, str]:
    from shiftrl.experiments import sweeps

    monkeypatch.setattr(sweeps, "rerun", lambda run_file: (stored, fresh))
    run_file = tmp_path / "ours-s0-abc.json"
    run_file.write_text("{}")
    return invoke("rerun", str(run_file))


def test_rerun_lists_each_differing_field_and_whether_the_scores_agree(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rows = [{"eval_return": -50.0, "collisions": 0}, {"eval_return": 8.3, "collisions": 3}]
    stored = {"final_score": 8.3, "collisions": 3, "worst_collisions_per_1k_steps": 12.5, "iterations": rows}
    fresh = {
        "final_score": 8.3,
        "collisions": 4,
        "worst_collisions_per_1k_steps": 13.0,
        "iterations": [rows[0], {"eval_return": 8.3, "collisions": 4, "graph_vetoed_steps": 2}],
    }
    code, out, err = _rerun_output(tmp_path, monkeypatch, stored, fresh)
    assert (code, out) == (1, "")
    assert err == (
        "ours-s0-abc.json: records differ in 3 field(s):\n"
        "  collisions: stored 3, fresh 4\n"
        "  worst_collisions_per_1k_steps: stored 12.5, fresh 13.0\n"
        "  iterations.1.collisions: stored 3, fresh 4\n"
        "  (today's record also adds iterations.*.graph_vetoed_steps)\n"
        "scores agree: final_score 8.3; eval_return [-50.0, 8.3]\n"
    )

    fresh = {**stored, "final_score": 7.5, "iterations": [rows[0], {"eval_return": 7.5, "collisions": 3}]}
    code, out, err = _rerun_output(tmp_path, monkeypatch, stored, fresh)
    assert (code, out) == (1, "")
    assert err == (
        "ours-s0-abc.json: records differ in 2 field(s):\n"
        "  final_score: stored 8.3, fresh 7.5\n"
        "  iterations.1.eval_return: stored 8.3, fresh 7.5\n"
        "scores differ: final_score stored 8.3, fresh 7.5; eval_return stored [-50.0, 8.3], fresh [-50.0, 7.5]\n"
    )

    code, out, err = _rerun_output(tmp_path, monkeypatch, stored, {**stored, "iterations": rows[:1]})
    assert code == 1
    assert err.splitlines()[1:] == [
        '  iterations.1: stored {"collisions": 3, "eval_return": 8.3}, fresh (absent)',
        "scores differ: final_score stored 8.3, fresh 8.3; eval_return stored [-50.0, 8.3], fresh [-50.0]",
    ]

    code, out, err = _rerun_output(tmp_path, monkeypatch, stored, {**stored, "new": 1})
    assert (code, err) == (0, "")
    assert out == "ours-s0-abc.json: every stored value reproduced exactly (final_score=8.3); today's record adds new\n"
    code, out, _ = _rerun_output(tmp_path, monkeypatch, stored, dict(stored))
    assert (code, out) == (0, "ours-s0-abc.json: identical record (final_score=8.3)\n")


def test_rerun_ignores_the_stability_key_older_records_lack_but_not_a_changed_value(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rows = [{"eval_return": -50.0}, {"eval_return": 8.3}]
    stored = {"final_score": 8.3, "collisions": 3, "iterations": rows}
    fresh = {"final_score": 8.3, "eval_return_last3_std": 29.15, "collisions": 3, "iterations": rows}
    code, out, err = _rerun_output(tmp_path, monkeypatch, stored, fresh)
    assert (code, err) == (0, "")
    assert out.endswith("today's record adds eval_return_last3_std\n")
    code, out, err = _rerun_output(tmp_path, monkeypatch, stored, {**fresh, "collisions": 4})
    assert (code, out) == (1, "")
    assert err.splitlines()[:3] == [
        "ours-s0-abc.json: records differ in 1 field(s):",
        "  collisions: stored 3, fresh 4",
        "  (today's record also adds eval_return_last3_std)",
    ]
    # A stored stability that today's code computes differently is a difference, like any stored value.
    code, _, err = _rerun_output(tmp_path, monkeypatch, {**stored, "eval_return_last3_std": 29.0}, fresh)
    assert code == 1 and "  eval_return_last3_std: stored 29.0, fresh 29.15" in err.splitlines()
    code, out, _ = invoke("rerun", "--help")
    assert code == 0 and "eval_return_last3_std" in out and "not compared" in out
