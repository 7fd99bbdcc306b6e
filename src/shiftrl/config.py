"""Config utilities: attribute docstrings, strict (de)serialisation, overrides and content ids.

Every component has one frozen dataclass config whose fields carry an attribute docstring directly below
them. This module turns such configs into JSON-able dicts and back (strictly: unknown keys and wrong types
are one-line ``ValueError``s), applies command-line overrides, and hashes a config's content into the id
that names a run.

Overrides — the one standard way
--------------------------------
Overrides are applied to a preset config, in this order:

1. an optional TOML file (``--config FILE.toml``) whose tables mirror the config nesting::

       seed_offset = 3
       [learner]
       lam = 0.3
       hidden_sizes = [256, 256]

2. then any number of ``--set KEY=VALUE`` pairs (``--set learner.lam=0.3``), later ones winning.

``KEY`` is a dotted path of field names. ``VALUE`` is parsed as a TOML value (``0.3``, ``true``,
``"text"``, ``[256, 256]``, ``{lam = 0.3}``), then as JSON (``null`` for an optional field); a value
that parses as neither is taken as a bare string when the field accepts strings (``--set env.layout=maze``).
Values are checked against the field's annotation exactly as :func:`from_dict` checks them, then the
config's ``__post_init__`` validates them. :func:`resolve` runs both steps.
"""

from __future__ import annotations

import ast
import dataclasses
import enum
import functools
import hashlib
import inspect
import itertools
import json
import math
import textwrap
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

__all__ = [
    "ADDED_FIELD",
    "FieldInfo",
    "added_field",
    "apply_overrides",
    "canonical_json",
    "config_id",
    "describe",
    "field_docs",
    "flat_fields",
    "from_dict",
    "load_overrides_toml",
    "merge",
    "parse_override",
    "resolve",
    "to_dict",
]

T = TypeVar("T")

_MISSING = dataclasses.MISSING

ADDED_FIELD: typing.Mapping[str, Any] = types.MappingProxyType({"written_if_set": True})
"""Metadata of a field added to a config after records of it exist (``field(default=..., metadata=ADDED_FIELD)``):
:func:`to_dict` writes it, and :func:`config_id` hashes it, only when it differs from its default, so every config
saved before the field existed keeps its content id (its run ids and cache keys); :func:`from_dict` reads a missing
key as the default, so the round trip holds."""


def added_field(default: Any, *, legacy: Any = _MISSING) -> Any:
    """A dataclass field added after records of its config exist, whose default may change later.

    ``legacy`` is the value every config saved before the field existed implicitly had (default: ``default``).
    :func:`to_dict` writes the field, and :func:`config_id` hashes it, only when its value differs from ``legacy``;
    :func:`from_dict` reads a missing key as ``legacy``. Why not compare with the current default, as
    :data:`ADDED_FIELD` does: once the default changes, old records must still read as what they ran, and new
    runs at the new default must get new run ids.
    """
    legacy_value = default if legacy is _MISSING else legacy
    return dataclasses.field(default=default, metadata={"written_if_set": True, "legacy": legacy_value})


# --------------------------------------------------------------------------------------------------------
# Introspection
# --------------------------------------------------------------------------------------------------------


def _class_attribute_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings declared in ``cls``'s own body (not its bases)."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        # Classes built dynamically (or in a REPL) have no source; they simply have no docs.
        return {}
    try:
        module = ast.parse(source)
    except SyntaxError:
        return {}
    class_def = next(
        (node for node in module.body if isinstance(node, ast.ClassDef) and node.name == cls.__name__), None
    )
    if class_def is None:
        return {}
    docs: dict[str, str] = {}
    body = class_def.body
    for stmt, following in itertools.pairwise(body):
        if not isinstance(stmt, ast.AnnAssign) or not isinstance(stmt.target, ast.Name):
            continue
        if (
            isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[stmt.target.id] = inspect.cleandoc(following.value.value)
    return docs


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass's fields, including inherited ones (subclasses win).

    Read with ``ast`` from the class source: a docstring is the string literal statement directly below an
    annotated assignment. Fields without a docstring are absent. Cached per class.
    """
    if not dataclasses.is_dataclass(cls) or not isinstance(cls, type):
        raise TypeError(f"field_docs expects a dataclass type, got {cls!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    docs: dict[str, str] = {}
    # Walk bases first so that a subclass re-declaring a field overrides the inherited text.
    for klass in reversed(cls.__mro__):
        if klass is object or not dataclasses.is_dataclass(klass):
            continue
        docs.update(_class_attribute_docs(klass))
    return {name: doc for name, doc in docs.items() if name in names}


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    # get_type_hints resolves the string annotations produced by `from __future__ import annotations`.
    return typing.get_type_hints(cls)


def _init_fields(cls: type) -> list[dataclasses.Field[Any]]:
    return [f for f in dataclasses.fields(cls) if f.init]


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _type_name(tp: Any) -> str:
    """Readable name of a type annotation: ``float``, ``tuple[int, ...]``, ``Literal['a', 'b']``."""
    if tp is type(None):
        return "None"
    if tp is Any:
        return "Any"
    if tp is Ellipsis:
        return "..."
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return "Literal[" + ", ".join(repr(a) for a in typing.get_args(tp)) + "]"
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is not None:
        args = typing.get_args(tp)
        base = getattr(origin, "__name__", str(origin))
        return f"{base}[{', '.join(_type_name(a) for a in args)}]" if args else base
    if isinstance(tp, type):
        return tp.__name__
    return str(tp)


def _legacy_of(f: dataclasses.Field[Any]) -> Any:
    """The value a config saved before an added field existed had for it (:func:`added_field`)."""
    return f.metadata["legacy"] if "legacy" in f.metadata else _default_of(f)


def _default_of(f: dataclasses.Field[Any]) -> Any:
    if f.default is not _MISSING:
        return f.default
    if f.default_factory is not _MISSING:
        return f.default_factory()
    return _MISSING


@dataclasses.dataclass(frozen=True)
class FieldInfo:
    """One (possibly nested) config field, flattened to a dotted path."""

    path: str
    """Dotted key, e.g. ``learner.lam`` — the ``KEY`` of ``--set KEY=VALUE``."""
    type_name: str
    """Readable annotation, e.g. ``float`` or ``tuple[int, ...]``."""
    value: Any
    """Current value (for an instance) or default (for a class); ``dataclasses.MISSING`` if required."""
    doc: str
    """The field's attribute docstring ('' if it has none)."""


def flat_fields(cls_or_cfg: Any) -> list[FieldInfo]:
    """All leaf fields of a config class or instance, nested configs expanded to dotted paths."""
    is_instance = not isinstance(cls_or_cfg, type)
    cls = type(cls_or_cfg) if is_instance else cls_or_cfg
    if not _is_dataclass_type(cls):
        raise TypeError(f"expected a dataclass type or instance, got {cls_or_cfg!r}")
    out: list[FieldInfo] = []
    _flatten(cls_or_cfg if is_instance else None, cls, "", out)
    return out


def _flatten(instance: Any, cls: type, prefix: str, out: list[FieldInfo]) -> None:
    hints = _type_hints(cls)
    docs = field_docs(cls)
    for f in _init_fields(cls):
        path = prefix + f.name
        value = getattr(instance, f.name) if instance is not None else _default_of(f)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            _flatten(value, type(value), path + ".", out)
            continue
        tp = hints.get(f.name, Any)
        if value is _MISSING and _is_dataclass_type(tp):
            _flatten(None, tp, path + ".", out)
            continue
        out.append(FieldInfo(path=path, type_name=_type_name(tp), value=value, doc=docs.get(f.name, "")))


def describe(cls_or_cfg: Any) -> str:
    """Human-readable list of a config's fields: dotted path, type, default (or value) and docstring.

    Used for ``--help`` text and ``shiftrl config``. Pass a class for defaults or an instance for its
    current values.
    """
    lines: list[str] = []
    for info in flat_fields(cls_or_cfg):
        value = "(required)" if info.value is _MISSING else f"= {_format_value(info.value)}"
        lines.append(f"{info.path}: {info.type_name} {value}")
        if info.doc:
            lines.extend("    " + line for line in info.doc.splitlines())
    return "\n".join(lines)


def _format_value(value: Any) -> str:
    try:
        return json.dumps(_to_jsonable(value, "", None))
    except (TypeError, ValueError):
        return repr(value)


# --------------------------------------------------------------------------------------------------------
# Serialisation
# --------------------------------------------------------------------------------------------------------


def to_dict(cfg: Any) -> dict[str, Any]:
    """A config dataclass as a JSON-able dict (nested configs become dicts, tuples become lists).

    Only ``init`` fields are written, in declaration order, so ``from_dict(type(cfg), to_dict(cfg)) == cfg``.
    An ``int`` in a ``float`` field is written as a float, so equal configs always serialise identically.
    Raises ``TypeError`` for values that are not JSON-able and ``ValueError`` for NaN/inf.
    """
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"to_dict expects a dataclass instance, got {type(cfg).__name__}")
    out = _to_jsonable(cfg, "", None)
    assert isinstance(out, dict)
    return out


def _to_jsonable(value: Any, path: str, annotation: Any) -> Any:
    where = f" at '{path}'" if path else ""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        hints = _type_hints(type(value))
        prefix = path + "." if path else ""
        return {
            f.name: _to_jsonable(getattr(value, f.name), prefix + f.name, hints.get(f.name, Any))
            for f in _init_fields(type(value))
            if not (f.metadata.get("written_if_set") and getattr(value, f.name) == _legacy_of(f))
        }
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, enum.Enum):
        return _to_jsonable(value.value, path, None)
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item") and hasattr(value, "dtype") and getattr(value, "shape", None) == ():
        value = value.item()  # numpy scalar → Python scalar
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value) if annotation is float else value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"non-finite float {value!r}{where} is not JSON-able")
        return value
    if isinstance(value, (tuple, list)):
        item_type = _sequence_item_types(annotation, len(value))
        return [_to_jsonable(v, f"{path}[{i}]", t) for i, (v, t) in enumerate(zip(value, item_type, strict=True))]
    if isinstance(value, Mapping):
        value_type = _mapping_value_type(annotation)
        out: dict[str, Any] = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"mapping key {k!r}{where} is not a string")
            out[k] = _to_jsonable(v, f"{path}.{k}" if path else k, value_type)
        return out
    raise TypeError(f"value of type {type(value).__name__}{where} is not JSON-able")


def _sequence_item_types(annotation: Any, n: int) -> list[Any]:
    args = typing.get_args(annotation) if typing.get_origin(annotation) in (tuple, list) else ()
    if len(args) == 2 and args[1] is Ellipsis:
        return [args[0]] * n
    if typing.get_origin(annotation) is list and len(args) == 1:
        return [args[0]] * n
    if len(args) == n:
        return list(args)
    return [None] * n


def _mapping_value_type(annotation: Any) -> Any:
    args = typing.get_args(annotation)
    return args[1] if len(args) == 2 else None


def from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
    """Build a config ``cls`` from a (JSON/TOML) mapping, strictly.

    Unknown keys, wrong types and missing required fields raise one-line ``ValueError``s naming the dotted
    key, e.g. ``unknown key 'learner.lamb' (valid: gamma, lam)``. Missing keys with defaults take the
    default. Lists are accepted for tuple fields; ints for float fields. Nested dataclasses recurse.
    """
    if not _is_dataclass_type(cls):
        raise TypeError(f"from_dict expects a dataclass type, got {cls!r}")
    result = _build(cls, data, "")
    return typing.cast(T, result)


def _build(cls: type, data: Any, path: str) -> Any:
    label = f"'{path}'" if path else "the config"
    if not isinstance(data, Mapping):
        raise ValueError(f"wrong type for {label}: expected a table of {cls.__name__} fields, got {_got(data)}")
    fields = {f.name: f for f in _init_fields(cls)}
    prefix = path + "." if path else ""
    for key in data:
        if key not in fields:
            raise ValueError(f"unknown key '{prefix}{key}' (valid: {', '.join(sorted(fields))})")
    hints = _type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(data[name], hints.get(name, Any), prefix + name)
        elif "legacy" in f.metadata:
            kwargs[name] = f.metadata["legacy"]  # saved before the field existed (added_field)
        elif f.default is _MISSING and f.default_factory is _MISSING:
            raise ValueError(f"missing required key '{prefix}{name}' ({_type_name(hints.get(name, Any))})")
    return _construct(cls, kwargs, path)


def _construct(cls: type, kwargs: Mapping[str, Any], path: str) -> Any:
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        # The config's own __post_init__ message is already precise; only say where it lives.
        raise ValueError(f"{path}: {exc}" if path else str(exc)) from exc


def _got(value: Any) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


class _Mismatch(ValueError):
    """A value does not fit an annotation (internal; turned into a one-line message by the caller)."""


def _convert(value: Any, tp: Any, path: str) -> Any:
    try:
        return _coerce(value, tp, path)
    except _Mismatch:
        raise ValueError(f"wrong type for '{path}': expected {_type_name(tp)}, got {_got(value)}") from None


def _coerce(value: Any, tp: Any, path: str) -> Any:
    """Check ``value`` against annotation ``tp`` and convert (list→tuple, int→float, dict→dataclass)."""
    if tp is Any or tp is None:
        return value
    if tp is type(None):
        if value is None:
            return None
        raise _Mismatch
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return _coerce_union(value, typing.get_args(tp), path)
    if origin is typing.Literal:
        for option in typing.get_args(tp):
            if value == option and type(value) is type(option):
                return option
        raise _Mismatch
    if _is_dataclass_type(tp):
        if isinstance(value, tp):
            return value
        if isinstance(value, Mapping):
            # Errors inside the nested table already name their full dotted key.
            return _build(tp, value, path)
        raise _Mismatch
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise _Mismatch
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _Mismatch
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out = float(value)
            if not math.isfinite(out):
                raise ValueError(f"wrong value for '{path}': expected a finite float, got {value!r}")
            return out
        raise _Mismatch
    if tp is str:
        if isinstance(value, str):
            return value
        raise _Mismatch
    if tp is Path:
        if isinstance(value, (str, Path)):
            return Path(value)
        raise _Mismatch
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        if isinstance(value, tp):
            return value
        try:
            return tp(value)
        except ValueError:
            raise _Mismatch from None
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise _Mismatch
        item_types = _sequence_item_types(tp, len(value))
        args = typing.get_args(tp)
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis) and len(args) != len(value):
            raise ValueError(f"wrong length for '{path}': expected {len(args)} items, got {len(value)}")
        items = [_convert(v, t, f"{path}[{i}]") for i, (v, t) in enumerate(zip(value, item_types, strict=True))]
        return tuple(items) if origin is tuple else items
    if origin is dict or origin is Mapping:
        if not isinstance(value, Mapping):
            raise _Mismatch
        key_type, value_type = (*typing.get_args(tp), Any, Any)[:2]
        table: dict[Any, Any] = {}
        for k, v in value.items():
            table[_convert(k, key_type, f"{path}.<key>")] = _convert(v, value_type, f"{path}.{k}")
        return table
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise _Mismatch
    return value


def _coerce_union(value: Any, options: tuple[Any, ...], path: str) -> Any:
    # An exact type match wins first (an int stays an int in `int | float`); then any convertible option.
    for option in options:
        if isinstance(option, type) and type(value) is option:
            return value
        if option is type(None) and value is None:
            return None
    errors: list[str] = []
    for option in options:
        try:
            return _coerce(value, option, path)
        except _Mismatch:
            continue
        except ValueError as exc:
            errors.append(str(exc))
    if errors and len(errors) == 1:
        raise ValueError(errors[0])
    raise _Mismatch


# --------------------------------------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------------------------------------


def _accepts_str(tp: Any) -> bool:
    if tp is str or tp is Any or tp is Path:
        return True
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return any(_accepts_str(a) for a in typing.get_args(tp))
    if origin is typing.Literal:
        return any(isinstance(a, str) for a in typing.get_args(tp))
    return isinstance(tp, type) and issubclass(tp, enum.Enum)


def _parse_literal(text: str) -> tuple[bool, Any]:
    """Parse ``text`` as a TOML value, then as JSON; ``(False, None)`` if it is neither."""
    try:
        return True, tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return True, json.loads(text)
    except ValueError:
        return False, None


def parse_override(text: str) -> tuple[str, str]:
    """Split ``"learner.lam=0.3"`` into ``("learner.lam", "0.3")``; one-line error if malformed."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(f"bad override {text!r}: expected KEY=VALUE, e.g. learner.lam=0.3")
    if any(not part.isidentifier() for part in key.split(".")):
        raise ValueError(f"bad override key {key!r}: expected a dotted path of field names, e.g. learner.lam")
    return key, value.strip()


def _field_of(cfg: Any, name: str, path: str) -> dataclasses.Field[Any]:
    fields = {f.name: f for f in _init_fields(type(cfg))}
    if name not in fields:
        raise ValueError(f"unknown key '{path}' (valid: {', '.join(sorted(fields))})")
    return fields[name]


def _set_path(cfg: Any, parts: Sequence[str], raw: Any, prefix: str, *, from_text: bool) -> Any:
    """Return a copy of ``cfg`` with the field at dotted ``parts`` set to ``raw`` (text or parsed value)."""
    name = parts[0]
    path = prefix + name
    _field_of(cfg, name, path)
    current = getattr(cfg, name)
    if len(parts) > 1:
        if not (dataclasses.is_dataclass(current) and not isinstance(current, type)):
            raise ValueError(f"unknown key '{path}.{parts[1]}' ('{path}' is not a nested config)")
        new_value = _set_path(current, parts[1:], raw, path + ".", from_text=from_text)
        return _construct_replace(cfg, {name: new_value}, prefix)
    cfg_type: type = type(cfg)
    tp = _type_hints(cfg_type).get(name, Any)
    if from_text:
        ok, value = _parse_literal(raw)
        if not ok:
            if _accepts_str(tp):
                value = raw  # a bare word such as `maze` for a string field
            else:
                raise ValueError(f"bad value for '{path}': expected {_type_name(tp)}, got {raw!r}")
    else:
        value = raw
    is_config = dataclasses.is_dataclass(current) and not isinstance(current, type)
    if is_config and isinstance(value, Mapping):
        # A table merges into the current nested config rather than resetting its other fields.
        new_value = merge(current, value, _prefix=path + ".")
    else:
        new_value = _convert(value, tp, path)
    return _construct_replace(cfg, {name: new_value}, prefix)


def _construct_replace(cfg: Any, changes: Mapping[str, Any], prefix: str) -> Any:
    try:
        return dataclasses.replace(cfg, **changes)
    except (ValueError, TypeError) as exc:
        where = prefix.rstrip(".")
        raise ValueError(f"{where}: {exc}" if where else str(exc)) from exc


def apply_overrides(cfg: T, overrides: Sequence[str]) -> T:
    """Apply ``KEY=VALUE`` overrides (``--set learner.lam=0.3``) in order; returns a new config.

    Values are TOML literals (``0.3``, ``true``, ``"x"``, ``[256, 256]``, ``{lam = 0.3}``), then JSON
    (``null``), else bare strings for string fields. Unknown keys and wrong types raise one-line
    ``ValueError``s naming the key, the expected type and what was given.
    """
    if isinstance(overrides, str):
        raise TypeError("apply_overrides expects a sequence of 'KEY=VALUE' strings, not one string")
    for text in overrides:
        key, raw = parse_override(text)
        cfg = typing.cast(T, _set_path(cfg, key.split("."), raw, "", from_text=True))
    return cfg


def merge(cfg: T, data: Mapping[str, Any], *, _prefix: str = "") -> T:
    """Merge a nested mapping of overrides (e.g. a parsed TOML file) into ``cfg``; returns a new config.

    Tables merge into nested configs field by field; other values replace the field after the same strict
    checks as :func:`from_dict`.
    """
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"merge expects a dataclass instance, got {type(cfg).__name__}")
    for key, value in data.items():
        cfg = typing.cast(T, _set_path(cfg, [key], value, _prefix, from_text=False))
    return cfg


def load_overrides_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML overrides file (tables mirror the config nesting); one-line error if unreadable."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ValueError(f"config file {str(path)!r} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config file {str(path)!r} is not valid TOML: {exc}") from None


def resolve(cfg: T, *, file: str | Path | None = None, overrides: Sequence[str] = ()) -> T:
    """The standard override pipeline: ``cfg``, then the TOML ``file`` (if any), then ``--set`` overrides."""
    if file is not None:
        cfg = merge(cfg, load_overrides_toml(file))
    return apply_overrides(cfg, overrides)


# --------------------------------------------------------------------------------------------------------
# Content ids
# --------------------------------------------------------------------------------------------------------


def canonical_json(cfg: Any) -> str:
    """Canonical JSON of a config: sorted keys, no whitespace, ASCII only (the input of :func:`config_id`)."""
    return json.dumps(to_dict(cfg), sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def config_id(cfg: Any) -> str:
    """Stable content hash of a config: hex sha256 of its canonical JSON (16 characters).

    Equal configs give equal ids on every machine and Python version; any changed field changes the id.
    """
    return hashlib.sha256(canonical_json(cfg).encode("ascii")).hexdigest()[:16]
