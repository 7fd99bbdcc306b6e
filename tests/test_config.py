"""Tests of shiftrl.config: attribute docs, strict (de)serialisation, overrides, content ids."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shiftrl.config import (
    apply_overrides,
    canonical_json,
    config_id,
    describe,
    field_docs,
    flat_fields,
    from_dict,
    load_overrides_toml,
    merge,
    parse_override,
    resolve,
    to_dict,
)


@dataclass(frozen=True)
class LearnerConfig:
    lam: float = 1.0
    """AWAC temperature λ."""
    gamma: float = 0.99
    """Discount γ."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")


@dataclass(frozen=True)
class BaseConfig:
    name: str = "run"
    """Run name."""
    budget: int = 10
    """Inherited doc."""


@dataclass(frozen=True)
class SweepConfig(BaseConfig):
    budget: int = 10
    """Target interactions
    per iteration."""
    method: Literal["ours", "darc"] = "ours"
    """Which method."""
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    """The offline learner."""
    note: str | None = None
    pair: tuple[int, float] = (1, 2.0)
    """A fixed-length tuple."""


@dataclass(frozen=True)
class Required:
    steps: int
    """No default."""


# --------------------------------------------------------------------------------------------------------
# field_docs / describe
# --------------------------------------------------------------------------------------------------------


def test_field_docs_reads_attribute_docstrings_including_inherited_and_overridden() -> None:
    docs = field_docs(SweepConfig)
    assert docs == {
        "name": "Run name.",
        "budget": "Target interactions\nper iteration.",
        "method": "Which method.",
        "learner": "The offline learner.",
        "pair": "A fixed-length tuple.",
    }
    assert "note" not in docs  # no docstring → absent
    assert field_docs(SweepConfig) is docs  # cached


def test_field_docs_rejects_non_dataclasses() -> None:
    with pytest.raises(TypeError, match="dataclass type"):
        field_docs(int)
    with pytest.raises(TypeError, match="dataclass type"):
        field_docs(LearnerConfig())  # type: ignore[arg-type]


def test_describe_lists_nested_fields_with_types_defaults_and_docs() -> None:
    text = describe(SweepConfig)
    lines = text.splitlines()
    assert lines[0] == 'name: str = "run"'
    assert lines[1] == "    Run name."
    assert "learner.lam: float = 1.0" in lines
    assert "    AWAC temperature λ." in lines
    assert "learner.hidden: tuple[int, ...] = [256, 256]" in lines
    assert "method: Literal['ours', 'darc'] = \"ours\"" in lines
    assert "note: str | None = null" in lines
    # An instance shows its current values.
    assert "learner.lam: float = 0.3" in describe(apply_overrides(SweepConfig(), ["learner.lam=0.3"]))
    assert describe(Required) == "steps: int (required)\n    No default."


def test_flat_fields_paths() -> None:
    paths = [f.path for f in flat_fields(SweepConfig())]
    assert paths == ["name", "budget", "method", "learner.lam", "learner.gamma", "learner.hidden", "note", "pair"]


# --------------------------------------------------------------------------------------------------------
# to_dict / from_dict
# --------------------------------------------------------------------------------------------------------


def test_to_dict_nested_and_json_able() -> None:
    d = to_dict(SweepConfig())
    assert d == {
        "name": "run",
        "budget": 10,
        "method": "ours",
        "learner": {"lam": 1.0, "gamma": 0.99, "hidden": [256, 256]},
        "note": None,
        "pair": [1, 2.0],
    }
    assert json.loads(json.dumps(d)) == d


def test_to_dict_writes_ints_in_float_fields_as_floats() -> None:
    d = to_dict(LearnerConfig(lam=1))
    assert isinstance(d["lam"], float)
    assert canonical_json(LearnerConfig(lam=1)) == canonical_json(LearnerConfig(lam=1.0))


def test_to_dict_rejects_non_finite_and_non_json_values() -> None:
    with pytest.raises(ValueError, match="non-finite float inf at 'lam'"):
        to_dict(LearnerConfig(lam=float("inf")))

    @dataclass(frozen=True)
    class Bad:
        x: object = dataclasses.field(default_factory=object)

    with pytest.raises(TypeError, match="value of type object at 'x' is not JSON-able"):
        to_dict(Bad())
    with pytest.raises(TypeError, match="dataclass instance"):
        to_dict({"a": 1})


def test_from_dict_round_trip_and_defaults() -> None:
    cfg = SweepConfig(name="x", budget=3, method="darc", learner=LearnerConfig(lam=0.5, hidden=(8,)), note="n")
    assert from_dict(SweepConfig, to_dict(cfg)) == cfg
    assert from_dict(SweepConfig, {}) == SweepConfig()
    partial = from_dict(SweepConfig, {"learner": {"lam": 2}})
    assert partial.learner == LearnerConfig(lam=2.0)
    assert isinstance(partial.learner.lam, float)
    assert isinstance(partial.learner.hidden, tuple)


@given(
    lam=st.floats(allow_nan=False, allow_infinity=False, width=64),
    gamma=st.floats(min_value=1e-6, max_value=1.0),
    hidden=st.lists(st.integers(min_value=1, max_value=4096), max_size=4).map(tuple),
    name=st.text(max_size=20),
    budget=st.integers(min_value=-(2**40), max_value=2**40),
)
def test_round_trip_property(lam: float, gamma: float, hidden: tuple[int, ...], name: str, budget: int) -> None:
    cfg = SweepConfig(name=name, budget=budget, learner=LearnerConfig(lam=lam, gamma=gamma, hidden=hidden))
    data = json.loads(json.dumps(to_dict(cfg)))
    back = from_dict(SweepConfig, data)
    assert back == cfg
    assert config_id(back) == config_id(cfg)


def test_from_dict_unknown_key_is_one_line_naming_the_dotted_key() -> None:
    with pytest.raises(ValueError) as info:
        from_dict(SweepConfig, {"learner": {"lamb": 0.3}})
    assert str(info.value) == "unknown key 'learner.lamb' (valid: gamma, hidden, lam)"
    with pytest.raises(ValueError, match=r"^unknown key 'bogus' \(valid: budget, learner, method, name, note"):
        from_dict(SweepConfig, {"bogus": 1})


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"budget": "3"}, "wrong type for 'budget': expected int, got str '3'"),
        ({"budget": 1.5}, "wrong type for 'budget': expected int, got float 1.5"),
        ({"budget": True}, "wrong type for 'budget': expected int, got bool True"),
        ({"learner": {"lam": "x"}}, "wrong type for 'learner.lam': expected float, got str 'x'"),
        ({"learner": 3}, "wrong type for 'learner': expected LearnerConfig, got int 3"),
        ({"learner": {"hidden": [1, 2.5]}}, "wrong type for 'learner.hidden[1]': expected int, got float 2.5"),
        ({"method": "sac"}, "wrong type for 'method': expected Literal['ours', 'darc'], got str 'sac'"),
        ({"note": 3}, "wrong type for 'note': expected str | None, got int 3"),
        ({"pair": [1]}, "wrong length for 'pair': expected 2 items, got 1"),
        ({"learner": {"lam": float("nan")}}, "wrong value for 'learner.lam': expected a finite float, got nan"),
        ({"learner": {"gamma": 2.0}}, "learner: gamma must be in (0, 1], got 2.0"),
    ],
)
def test_from_dict_wrong_types_are_precise_one_line_errors(data: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError) as info:
        from_dict(SweepConfig, data)
    assert str(info.value) == message


def test_from_dict_missing_required_key_and_non_mapping() -> None:
    with pytest.raises(ValueError, match=r"^missing required key 'steps' \(int\)$"):
        from_dict(Required, {})
    with pytest.raises(ValueError, match="expected a table of Required fields, got list"):
        from_dict(Required, [1])  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------------------------------------


def test_apply_overrides_parses_toml_literals_and_bare_strings() -> None:
    base = SweepConfig()
    cfg = apply_overrides(
        base,
        [
            "learner.lam=0.3",
            "learner.hidden=[64, 64]",
            "method=darc",  # bare word for a string-typed (Literal) field
            "name=my run",
            "budget=7",
            'note="quoted"',
            "pair=[3, 4]",
        ],
    )
    assert cfg == SweepConfig(
        name="my run",
        budget=7,
        method="darc",
        learner=LearnerConfig(lam=0.3, hidden=(64, 64)),
        note="quoted",
        pair=(3, 4.0),
    )
    assert base == SweepConfig()  # the input is not mutated
    assert apply_overrides(cfg, ["note=null"]).note is None
    assert apply_overrides(base, ["budget=1", "budget=2"]).budget == 2  # later wins
    assert apply_overrides(base, ["learner.lam=1e-3"]).learner.lam == 0.001


def test_apply_overrides_inline_table_merges_into_nested_config() -> None:
    cfg = apply_overrides(SweepConfig(learner=LearnerConfig(lam=5.0)), ["learner={gamma = 0.5}"])
    assert cfg.learner == LearnerConfig(lam=5.0, gamma=0.5)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("learner.lamb=0.3", "unknown key 'learner.lamb' (valid: gamma, hidden, lam)"),
        ("lam=0.3", "unknown key 'lam' (valid: budget, learner, method, name, note, pair)"),
        ("learner.lam.x=1", "unknown key 'learner.lam.x' ('learner.lam' is not a nested config)"),
        ("learner.lam=abc", "bad value for 'learner.lam': expected float, got 'abc'"),
        ("budget=1.5", "wrong type for 'budget': expected int, got float 1.5"),
        ("budget=true", "wrong type for 'budget': expected int, got bool True"),
        ("method=sac", "wrong type for 'method': expected Literal['ours', 'darc'], got str 'sac'"),
        ("learner.hidden=[1, 'a']", "wrong type for 'learner.hidden[1]': expected int, got str 'a'"),
        ("learner={lamb = 1}", "unknown key 'learner.lamb' (valid: gamma, hidden, lam)"),
        ("learner.gamma=2", "learner: gamma must be in (0, 1], got 2.0"),
        ("budget", "bad override 'budget': expected KEY=VALUE, e.g. learner.lam=0.3"),
        ("=3", "bad override '=3': expected KEY=VALUE, e.g. learner.lam=0.3"),
        ("learner..lam=3", "bad override key 'learner..lam': expected a dotted path of field names, e.g. learner.lam"),
    ],
)
def test_bad_overrides_are_one_line_errors(override: str, message: str) -> None:
    with pytest.raises(ValueError) as info:
        apply_overrides(SweepConfig(), [override])
    assert str(info.value) == message
    assert "\n" not in str(info.value)


def test_apply_overrides_rejects_a_bare_string_sequence() -> None:
    with pytest.raises(TypeError, match="sequence of 'KEY=VALUE' strings"):
        apply_overrides(SweepConfig(), "budget=3")


def test_parse_override_splits_at_first_equals() -> None:
    assert parse_override("name=a=b") == ("name", "a=b")
    assert parse_override(" learner.lam = 0.3 ") == ("learner.lam", "0.3")


def test_toml_file_then_set_overrides(tmp_path: Path) -> None:
    path = tmp_path / "over.toml"
    path.write_text('budget = 4\nname = "from-file"\n[learner]\nlam = 0.25\nhidden = [32]\n', encoding="utf-8")
    assert load_overrides_toml(path) == {"budget": 4, "name": "from-file", "learner": {"lam": 0.25, "hidden": [32]}}
    cfg = resolve(SweepConfig(), file=path, overrides=["budget=5"])
    assert cfg == SweepConfig(name="from-file", budget=5, learner=LearnerConfig(lam=0.25, hidden=(32,)))
    assert merge(SweepConfig(), {"learner": {"gamma": 0.9}}).learner == LearnerConfig(gamma=0.9)


def test_toml_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("budget = = 3\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"config file '.*bad.toml' is not valid TOML"):
        load_overrides_toml(bad)
    with pytest.raises(ValueError, match=r"config file '.*missing.toml' not found"):
        load_overrides_toml(tmp_path / "missing.toml")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[learner]\nlamb = 3\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"^unknown key 'learner.lamb' \(valid: gamma, hidden, lam\)$"):
        resolve(SweepConfig(), file=unknown)


# --------------------------------------------------------------------------------------------------------
# config_id
# --------------------------------------------------------------------------------------------------------


def test_config_id_is_sha256_of_canonical_sorted_json() -> None:
    cfg = LearnerConfig(lam=0.5, hidden=(4,))
    canonical = '{"gamma":0.99,"hidden":[4],"lam":0.5}'
    assert canonical_json(cfg) == canonical
    assert config_id(cfg) == hashlib.sha256(canonical.encode()).hexdigest()[:16]


def test_config_id_equal_for_equal_content_and_changes_with_any_field() -> None:
    base = SweepConfig()
    assert config_id(base) == config_id(SweepConfig())
    assert config_id(base) == config_id(from_dict(SweepConfig, json.loads(json.dumps(to_dict(base)))))
    variants = [
        apply_overrides(base, [o])
        for o in ["name=x", "budget=11", "method=darc", "learner.lam=2", "learner.hidden=[256]", "note=a"]
    ]
    ids = {config_id(v) for v in variants}
    assert len(ids) == len(variants)
    assert config_id(base) not in ids


def test_added_field_hashes_and_reads_against_its_legacy_value() -> None:
    """An added field is written and hashed only where it differs from what old configs implicitly had, and a
    missing key reads as that legacy value even after the default changed (so old records read as they ran)."""
    import dataclasses

    from shiftrl.config import added_field, config_id, from_dict, to_dict

    @dataclasses.dataclass(frozen=True)
    class Old:
        a: int = 1

    @dataclasses.dataclass(frozen=True)
    class Added:
        a: int = 1
        b: str = added_field("none")

    @dataclasses.dataclass(frozen=True)
    class Changed:
        a: int = 1
        b: str = added_field("std", legacy="none")

    assert to_dict(Added()) == {"a": 1} and config_id(Added()) == config_id(Old())
    assert to_dict(Changed()) == {"a": 1, "b": "std"} and config_id(Changed()) != config_id(Old())
    assert config_id(Changed(b="none")) == config_id(Old())
    assert from_dict(Changed, {"a": 1}) == Changed(b="none")
    assert from_dict(Changed, to_dict(Changed())) == Changed()
