"""One setting's default chosen between variants (shiftrl.experiments.variant_choice): hand-made sweeps, exact outcomes."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import pytest

from shiftrl.experiments.choice import Summary
from shiftrl.experiments.sweeps import rebuild_report
from shiftrl.experiments.variant_choice import cell_verdicts, choose_variant, load_variant_choice
from shiftrl.report import RUN_FILE_FORMAT, mean_ci


def _sweep(root: Path, name: str, runs: dict[str, list[tuple[float, float]]]) -> None:
    """A sweep directory of ``runs``: method → [(final_score, collisions) per seed 0, 1, ...]."""
    directory = root / name / "runs"
    directory.mkdir(parents=True, exist_ok=True)
    for method, values in runs.items():
        for seed, (score, collisions) in enumerate(values):
            run_id = f"{method}-s{seed}-x"
            record = {"run_id": run_id, "method": method, "seed": seed, "final_score": score, "collisions": collisions}
            payload = {"format": RUN_FILE_FORMAT, "run_id": run_id, "seed": seed, "config": {}, "record": record}
            (directory / f"{run_id}.json").write_text(json.dumps(payload), encoding="utf-8")


def _config(root: Path, tasks: Sequence[Mapping[str, object]], **extra: object) -> Path:
    out = root / "share_choice"
    out.mkdir()
    config = {
        "sweep": {"experiment": "variant_choice"},
        "setting": "transfer.target_ratio",
        "variants": ["0.5", "null"],
        "methods": ["darc", "ours"],
        "tasks": tasks,
        **extra,
    }
    (out / "config.json").write_text(json.dumps(config), encoding="utf-8")
    return out


def test_a_cell_is_lost_below_the_other_variants_lower_ci_or_above_its_collisions() -> None:
    def s(mean: float, low: float, collisions: float | None = None, high: float | None = None) -> Summary:
        return Summary(5, mean, low, mean + 1.0, collisions, high)

    assert cell_verdicts({"a": s(1.0, 0.5), "b": s(2.0, 1.0)}) == {"a": None, "b": None}  # exactly at the bound
    assert cell_verdicts({"a": s(0.99, 0.5), "b": s(2.0, 1.0)}) == {"a": "loses", "b": None}
    both = cell_verdicts({"a": s(2.0, 1.0, collisions=9.0), "b": s(2.0, 1.0, collisions=3.0, high=8.0)})
    assert both == {"a": "collides", "b": None}
    assert cell_verdicts({"a": None, "b": s(0.0, -1.0)}) == {"a": "no record", "b": None}
    assert cell_verdicts({"a": s(0.0, -1.0, collisions=1.0), "b": s(9.0, 8.0)}) == {"a": "loses", "b": None}


def test_the_variant_losing_fewer_cells_is_chosen_and_a_tie_keeps_the_incumbent(tmp_path: Path) -> None:
    _, low, _ = mean_ci([1.0, 2.0, 3.0])
    _sweep(tmp_path, "one_half", {"darc": [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)], "ours": [(5.0, 0.0)] * 3})
    _sweep(tmp_path, "one_union", {"darc": [(low - 1e-6, 0.0)] * 3, "ours": [(5.0, 0.0)] * 3})
    _sweep(tmp_path, "two_half", {"darc": [(0.0, 0.0)] * 3})
    _sweep(tmp_path, "two_union", {"darc": [(0.0, 0.0)] * 3, "ours": [(1.0, 0.0)] * 3})
    tasks = [
        {"name": "one", "sweeps": {"0.5": ["one_half"], "null": ["one_union"]}},
        {"name": "two", "sweeps": {"0.5": ["two_half"], "null": ["two_union"]}},
    ]
    cells, lost, chosen = choose_variant(load_variant_choice(_config(tmp_path, tasks)), tmp_path)
    assert [(c.task, c.method, dict(c.verdicts)) for c in cells] == [
        ("one", "darc", {"0.5": None, "null": "loses"}),
        ("one", "ours", {"0.5": None, "null": None}),
        ("two", "darc", {"0.5": None, "null": None}),
        ("two", "ours", {"0.5": "no record", "null": None}),  # a variant cannot win by running less
    ]
    assert lost == {"0.5": 1, "null": 1} and chosen == "0.5"  # the tie keeps the incumbent
    written = rebuild_report(tmp_path / "share_choice")
    assert written["figure"].read_bytes().startswith(b"\x89PNG")
    table = written["table"].read_text(encoding="utf-8")
    assert "| **cells lost** |  | 1 of 4 | 1 of 4 |" in table
    # One (cell, variant) pair has no record: the rule's runs are not all in, and the table says so.
    assert "Not a verdict yet: 1 of 8 (cell, variant) pairs have no record." in table
    assert "With the records so far: transfer.target_ratio = 0.5." in table and "Chosen by the rule" not in table
    _sweep(tmp_path, "two_half", {"darc": [(0.0, 0.0)] * 3, "ours": [(1.0, 0.0)] * 3})  # now complete
    table = rebuild_report(tmp_path / "share_choice")["table"].read_text(encoding="utf-8")
    assert "Chosen by the rule: **transfer.target_ratio = 0.5**." in table and "Not a verdict" not in table


def test_a_sweep_under_way_is_marked_and_gives_no_verdict(tmp_path: Path) -> None:
    _sweep(tmp_path, "one_half", {"darc": [(1.0, 0.0)] * 3, "ours": [(5.0, 0.0)] * 3})
    _sweep(tmp_path, "one_union", {"darc": [(1.0, 0.0)] * 2, "ours": [(5.0, 0.0)] * 3})
    runs = [{"run_id": f"{m}-s{i}-x", "seed": i, "config": {}} for m in ("darc", "ours") for i in range(3)]
    plan = {"sweep": {"methods": ["darc", "ours"], "seeds": [0, 1, 2]}, "runs": runs}
    (tmp_path / "one_union" / "config.json").write_text(json.dumps(plan), encoding="utf-8")
    tasks = [{"name": "one", "sweeps": {"0.5": ["one_half"], "null": ["one_union"]}}]
    cells, _, _ = choose_variant(load_variant_choice(_config(tmp_path, tasks)), tmp_path)
    assert [dict(c.planned or {}) for c in cells] == [{"0.5": None, "null": 3}] * 2  # one_half has no config.json
    assert [(c.partial("0.5"), c.partial("null")) for c in cells] == [(False, True), (False, False)]
    table = rebuild_report(tmp_path / "share_choice")["table"].read_text(encoding="utf-8")
    assert "| 1 [1, 1] n=2 of 3, 0 coll. |" in table and "| 5 [5, 5] n=3, 0 coll. |" in table
    assert "Not a verdict yet: 1 of 4 (cell, variant) pairs have fewer seeds than their sweeps plan." in table
    _sweep(tmp_path, "one_union", {"darc": [(1.0, 0.0)] * 3})  # the sweep finished
    table = rebuild_report(tmp_path / "share_choice")["table"].read_text(encoding="utf-8")
    assert "Chosen by the rule: **transfer.target_ratio = 0.5**." in table and "n=3 of" not in table


def test_a_malformed_config_names_its_field(tmp_path: Path) -> None:
    out = _config(tmp_path, [{"name": "one", "sweeps": {"0.5": ["a"]}}])
    with pytest.raises(ValueError, match=r"tasks\[0\]\.sweeps: expected one entry per variant"):
        load_variant_choice(out)
    (out / "config.json").write_text(json.dumps({"setting": "x", "variants": ["a", "a"], "methods": ["m"]}))
    with pytest.raises(ValueError, match=r"variants: expected at least two distinct variants, got \['a', 'a'\]"):
        load_variant_choice(out)
    (out / "config.json").write_text(json.dumps({"setting": "x", "variants": ["a", "b"], "methods": ["m"]}))
    with pytest.raises(ValueError, match=r"missing field 'tasks'"):
        load_variant_choice(out)
