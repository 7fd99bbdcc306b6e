"""Dynamics shifts of Gymnasium's MuJoCo locomotion tasks: gravity, friction, broken joints, limb sizes.

The shifts of the off-dynamics benchmark ODRL (Lyu et al., NeurIPS 2024 Datasets & Benchmarks), applied to any
Gymnasium MuJoCo environment (``HalfCheetah-v5``, ``Hopper-v5``, ``Walker2d-v5``, ``Ant-v5``, …) when it is made:

* ``gravity=k`` — the gravity vector ``model.opt.gravity`` times k.
* ``friction=k`` — the friction coefficients (sliding, torsional, rolling) of *every* geom, the floor included,
  times k. MuJoCo gives a contact the larger friction of its two geoms, so scaling only the body's geoms by k < 1
  changes nothing wherever the floor's friction is the larger one (ODRL issue #8: Hopper's foot at 2.0 over a
  floor at 1.0). Scaling every geom scales every contact's friction by exactly k: max(k·a, k·b) = k·max(a, b).
* ``joint_range={"thigh_joint": k}`` — a broken joint: the joint's range [lo, hi] loses range of motion about its
  anchor c = clip(0, lo, hi) (0 is the joint's reference pose; a range that excludes 0 keeps its end nearest to
  it): [c + k·(lo − c), c + k·(hi − c)]. For Walker2d's thigh [−150°, 0] this is ODRL's "scale the lower limit".
* ``geom_size={"thigh_geom": k}`` — morphology: every size parameter of the geom (a capsule's radius and
  half-length) times k, applied to the model *before* it is compiled (``mujoco.MjSpec``), so the geom's mass and
  inertia follow from its density. Where the geom's body and joints sit is unchanged (a longer capsule grows
  about its centre).
* ``body_friction=k`` — the *sliding* friction of every geom but the floor times k; the floor and the torsional
  and rolling coefficients stay. This is ODRL's Hopper friction task: with the floor at 1.0, MuJoCo's
  larger-of-the-pair rule makes k < 1 change only the contacts where the body's geom is the larger (the foot's
  2.0). ODRL's Ant, HalfCheetah and Walker2d friction files scale every geom, the floor included (it inherits the
  default friction the file scales): that is ``friction=k``.
* ``geom_fromto``, ``geom_pos``, ``body_pos``, ``joint_pos`` — ``{name: values}`` in the parent body's frame, set
  before compiling: ODRL's morphology files, whose limbs are moved and resized this way (a geom given ``fromto``
  takes its position, orientation and half-length from it; mass and inertia follow). :mod:`shiftrl.envs.odrl`
  holds ODRL's values; ``--shift`` does not take these four.

``base_model="odrl"`` makes the model ODRL's instead of Gymnasium v5's where the two differ: only Walker2d's right
foot's sliding friction (``foot_geom``: Gymnasium v5 1.9, ODRL 0.9). The default, ``"gymnasium"``, keeps
Gymnasium v5's model, so that the source env, cached source data and the committed records stay what they were.

:func:`make_shifted` is registered as ``shiftrl/MuJoCo-v0``: ``gym.make("shiftrl/MuJoCo-v0",
env_id="Walker2d-v5", joint_range={"foot_joint": 0.2})``. The shift is thus part of the env's kwargs
(``env.spec.kwargs``), and a saved policy's env is remade exactly. Source and target are the same Gymnasium id;
the source has no shift. The made env adds ``info["fall"]``: True on an unhealthy termination (Hopper, Walker2d,
Ant end an episode when the body falls; HalfCheetah never terminates), the counterpart of the gridworld's
collisions and highway's crashes.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from shiftrl.config import ADDED_FIELD
from shiftrl.envs._checks import positive_number

__all__ = [
    "BASE_MODELS",
    "FALL_KEY",
    "MUJOCO_ENV_ID",
    "SHIFT_KEYS",
    "FallInfo",
    "MuJoCoShift",
    "anchored_range",
    "check_base_model",
    "check_mujoco_id",
    "make_shifted",
    "parse_shifts",
]

MUJOCO_ENV_ID = "shiftrl/MuJoCo-v0"
"""The registered id of :func:`make_shifted` (kwargs: ``env_id`` and the shift)."""

FALL_KEY = "fall"
"""The info key :class:`FallInfo` adds: an unhealthy termination."""

SHIFT_KEYS: tuple[str, ...] = ("gravity", "friction", "body_friction", "joint_range:<joint>", "geom_size:<geom>")
"""The ``KEY=VALUE`` forms of :func:`parse_shifts` (``shiftrl mujoco --shift``)."""


BASE_MODELS: tuple[str, ...] = ("gymnasium", "odrl")
"""The base models of ``make_shifted(base_model=...)``: Gymnasium v5's (the default) or ODRL's."""

_ODRL_BASE_FRICTION: Mapping[str, Mapping[str, float]] = {"Walker2d-v5": {"foot_geom": 0.9}}
"""Where ODRL's base model (its envs/mujoco/assets/<robot>.xml) differs from Gymnasium v5's: sliding friction per
geom. Ant-v5, HalfCheetah-v5 and Hopper-v5 compile to ODRL's base model as they ship."""

_ODRL_BASES = ("Ant-v5", "HalfCheetah-v5", "Hopper-v5", "Walker2d-v5")


def _scale(name: str, value: Any) -> float:
    return positive_number(name, value, "scale")


def _named_scales(name: str, value: Any) -> tuple[tuple[str, float], ...]:
    if value is None:
        return ()
    items = value.items() if isinstance(value, Mapping) else value
    try:
        pairs = [(str(k), _scale(f"{name}:{k}", v)) for k, v in items]
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith(f"{name}:"):
            raise
        raise ValueError(f"{name}: expected a mapping of names to scales, got {value!r}") from None
    names = [k for k, _ in pairs]
    if len(set(names)) != len(names):
        raise ValueError(f"{name}: a name repeats in {names}")
    return tuple(sorted(pairs))


def _named_vectors(name: str, value: Any, length: int) -> tuple[tuple[str, tuple[float, ...]], ...]:
    if value is None:
        return ()
    expected = f"a mapping of names to {length} finite numbers"
    try:
        items = list(value.items() if isinstance(value, Mapping) else value)
        pairs = [(str(k), tuple(float(x) for x in v)) for k, v in items]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {expected}, got {value!r}") from None
    for k, v in pairs:
        if len(v) != length or not all(math.isfinite(x) for x in v):
            raise ValueError(f"{name}:{k}: expected {length} finite numbers, got {v!r}")
    names = [k for k, _ in pairs]
    if len(set(names)) != len(names):
        raise ValueError(f"{name}: a name repeats in {names}")
    return tuple(sorted(pairs))


_PLACEMENTS = (("geom_fromto", 6), ("geom_pos", 3), ("body_pos", 3), ("joint_pos", 3))
"""The fields that set values (not scales) before compiling, with their lengths."""


@dataclass(frozen=True)
class MuJoCoShift:
    """A dynamics shift of a MuJoCo model; the default is no shift (every scale 1)."""

    gravity: float = 1.0
    """Scale of the gravity vector."""
    friction: float = 1.0
    """Scale of every geom's friction coefficients (the floor's included: every contact scales by exactly this)."""
    joint_range: tuple[tuple[str, float], ...] = field(default=())
    """``(joint name, k)``: the joint's range shrinks (k < 1) or grows about its anchor clip(0, lo, hi)."""
    geom_size: tuple[tuple[str, float], ...] = field(default=())
    """``(geom name, k)``: the geom's size parameters times k, before compiling (mass follows the density)."""
    body_friction: float = field(default=1.0, metadata=ADDED_FIELD)
    """Scale of the sliding friction of every geom but the floor (ODRL's Hopper friction task)."""
    geom_fromto: tuple[tuple[str, tuple[float, ...]], ...] = field(default=(), metadata=ADDED_FIELD)
    """``(geom name, (x1, y1, z1, x2, y2, z2))``: the geom's segment in its body's frame, before compiling."""
    geom_pos: tuple[tuple[str, tuple[float, ...]], ...] = field(default=(), metadata=ADDED_FIELD)
    """``(geom name, (x, y, z))``: the geom's position in its body's frame, before compiling."""
    body_pos: tuple[tuple[str, tuple[float, ...]], ...] = field(default=(), metadata=ADDED_FIELD)
    """``(body name, (x, y, z))``: the body's position in its parent's frame, before compiling."""
    joint_pos: tuple[tuple[str, tuple[float, ...]], ...] = field(default=(), metadata=ADDED_FIELD)
    """``(joint name, (x, y, z))``: the joint's anchor in its body's frame, before compiling."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "gravity", _scale("gravity", self.gravity))
        object.__setattr__(self, "friction", _scale("friction", self.friction))
        object.__setattr__(self, "joint_range", _named_scales("joint_range", self.joint_range))
        object.__setattr__(self, "geom_size", _named_scales("geom_size", self.geom_size))
        object.__setattr__(self, "body_friction", _scale("body_friction", self.body_friction))
        for name, length in _PLACEMENTS:
            object.__setattr__(self, name, _named_vectors(name, getattr(self, name), length))

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any]) -> MuJoCoShift:
        """The shift of ``make_shifted``'s keyword arguments (``gravity``, ``friction``, dicts of names)."""
        return cls(
            gravity=kwargs.get("gravity", 1.0),
            friction=kwargs.get("friction", 1.0),
            joint_range=_named_scales("joint_range", kwargs.get("joint_range")),
            geom_size=_named_scales("geom_size", kwargs.get("geom_size")),
            body_friction=kwargs.get("body_friction", 1.0),
            **{name: _named_vectors(name, kwargs.get(name), n) for name, n in _PLACEMENTS},
        )

    def to_kwargs(self) -> dict[str, Any]:
        """JSON-able kwargs of :func:`make_shifted` that remake this shift; only the parts that shift."""
        out: dict[str, Any] = {}
        if self.gravity != 1.0:
            out["gravity"] = self.gravity
        if self.friction != 1.0:
            out["friction"] = self.friction
        if self.joint_range:
            out["joint_range"] = dict(self.joint_range)
        if self.geom_size:
            out["geom_size"] = dict(self.geom_size)
        if self.body_friction != 1.0:
            out["body_friction"] = self.body_friction
        for name, _ in _PLACEMENTS:
            if getattr(self, name):
                out[name] = {k: list(v) for k, v in getattr(self, name)}
        return out

    @property
    def is_identity(self) -> bool:
        return not self.to_kwargs()

    def label(self) -> str:
        """A short human label, e.g. ``gravity=0.5`` or ``joint_range:foot_joint=0.2`` (``none`` for no shift)."""
        scalars = (("gravity", self.gravity), ("friction", self.friction), ("body_friction", self.body_friction))
        parts = [f"{k}={v:g}" for k, v in scalars if v != 1.0]
        parts += [f"joint_range:{n}={v:g}" for n, v in self.joint_range]
        parts += [f"geom_size:{n}={v:g}" for n, v in self.geom_size]
        for name, _ in _PLACEMENTS:
            parts += [f"{name}:{n}=" + "/".join(f"{x:g}" for x in v) for n, v in getattr(self, name)]
        return ",".join(parts) or "none"


def parse_shifts(items: Sequence[str]) -> MuJoCoShift:
    """``["gravity=0.5", "joint_range:foot_joint=0.2"]`` → :class:`MuJoCoShift` (one precise error otherwise)."""
    scalars: dict[str, float] = {}
    named: dict[str, dict[str, float]] = {"joint_range": {}, "geom_size": {}}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--shift: expected KEY=VALUE (keys: {', '.join(SHIFT_KEYS)}), got {item!r}")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"--shift {key}: expected a finite scale > 0, got {text!r}") from None
        kind, colon, name = key.partition(":")
        if kind in ("gravity", "friction", "body_friction") and not colon:
            if kind in scalars:
                raise ValueError(f"--shift {kind}: given twice")
            scalars[kind] = _scale(f"--shift {kind}", value)
        elif kind in named and colon and name:
            if name in named[kind]:
                raise ValueError(f"--shift {key}: given twice")
            named[kind][name] = _scale(f"--shift {key}", value)
        else:
            raise ValueError(f"--shift: unknown key {key!r} (keys: {', '.join(SHIFT_KEYS)})")
    return MuJoCoShift(
        gravity=scalars.get("gravity", 1.0),
        friction=scalars.get("friction", 1.0),
        body_friction=scalars.get("body_friction", 1.0),
        joint_range=tuple(named["joint_range"].items()),
        geom_size=tuple(named["geom_size"].items()),
    )


def anchored_range(low: float, high: float, k: float) -> tuple[float, float]:
    """A joint range [low, high] scaled by ``k`` about its anchor c = clip(0, low, high) (a broken joint).

    >>> anchored_range(-2.0, 0.0, 0.5)
    (-1.0, 0.0)
    >>> anchored_range(0.5, 1.5, 0.5)
    (0.5, 1.0)
    """
    c = min(max(0.0, low), high)
    return c + k * (low - c), c + k * (high - c)


def check_mujoco_id(env_id: str) -> None:
    """Raise ``ValueError`` unless ``env_id`` is a registered Gymnasium MuJoCo environment."""
    if not isinstance(env_id, str) or env_id not in gym.registry:
        raise ValueError(f"--env: {env_id!r} is not a registered Gymnasium id (e.g. HalfCheetah-v5, Walker2d-v5)")
    entry = gym.registry[env_id].entry_point
    if not (isinstance(entry, str) and entry.startswith("gymnasium.envs.mujoco")):
        raise ValueError(f"--env: {env_id!r} is not a MuJoCo env (its entry point is {entry!r})")


def _obj(kind: str) -> Any:
    import mujoco

    return {"joint": mujoco.mjtObj.mjOBJ_JOINT, "geom": mujoco.mjtObj.mjOBJ_GEOM, "body": mujoco.mjtObj.mjOBJ_BODY}[
        kind
    ]


def check_base_model(base_model: str, env_id: str) -> None:
    """Raise ``ValueError`` unless ``base_model`` is one of :data:`BASE_MODELS` and exists for ``env_id``."""
    if base_model not in BASE_MODELS:
        raise ValueError(f"base_model: expected one of {', '.join(BASE_MODELS)}, got {base_model!r}")
    if base_model == "odrl" and env_id not in _ODRL_BASES:
        raise ValueError(f"base_model: ODRL has no model of {env_id!r} (its: {', '.join(_ODRL_BASES)})")


def _names(model: Any, kind: str, count: int) -> list[str]:
    import mujoco

    return [mujoco.mj_id2name(model, _obj(kind), i) or "" for i in range(count)]


def _index(model: Any, kind: str, name: str, env_id: str, field_name: str | None = None) -> int:
    import mujoco

    i = int(mujoco.mj_name2id(model, _obj(kind), name))
    if i < 0:
        count = {"joint": model.njnt, "geom": model.ngeom, "body": model.nbody}[kind]
        known = ", ".join(n for n in _names(model, kind, count) if n)
        field_name = field_name or ("joint_range" if kind == "joint" else "geom_size")
        raise ValueError(f"{field_name}:{name}: {env_id} has no {kind} {name!r} (its {kind}s: {known})")
    return i


_SETTOTALMASS = "compiler attribute 'settotalmass' is deprecated"


@contextlib.contextmanager
def _quiet_settotalmass() -> Iterator[None]:
    """MuJoCo's compiler without its warning about ``settotalmass``, every other warning passed on.

    Gymnasium's HalfCheetah and Ant model files use that deprecated attribute; mujoco prints the warning from C,
    once per compiled model, so a sweep's log repeats it for every env and every worker. It is about Gymnasium's
    XML, not about the shift or the user's input. Other warnings go to the previous handler, or to Python's
    ``warnings`` when mujoco had none (the default handler prints them).
    """
    import mujoco

    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if message.startswith(_SETTOTALMASS):
            return
        if previous is not None:
            previous(message)
        else:
            warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)

    mujoco.set_mju_user_warning(handler)
    try:
        with warnings.catch_warnings():
            # MjSpec's compile and to_xml raise the same message as a Python warning instead.
            warnings.filterwarnings("ignore", message=_SETTOTALMASS)
            yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _edits_spec(shift: MuJoCoShift) -> bool:
    """Whether the shift changes the model before it is compiled."""
    return bool(shift.geom_size) or any(getattr(shift, name) for name, _ in _PLACEMENTS)


def _edited_spec(xml_path: str, shift: MuJoCoShift, env_id: str) -> Any:
    """The model file's ``MjSpec`` with the shift's geom sizes and placements applied."""
    import mujoco

    spec = mujoco.MjSpec.from_file(xml_path)
    model = spec.compile()  # its caller, make_shifted, holds _quiet_settotalmass
    for name, k in shift.geom_size:
        _index(model, "geom", name, env_id)  # the precise error for an unknown name
        geom = spec.geom(name)
        geom.size = np.asarray(geom.size, dtype=np.float64) * k
    for name, fromto in shift.geom_fromto:
        _index(model, "geom", name, env_id, "geom_fromto")
        geom = spec.geom(name)
        # MuJoCo refuses a geom with both pos and fromto; the segment gives position and orientation.
        geom.pos = [0.0, 0.0, 0.0]
        geom.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
        geom.quat = [1.0, 0.0, 0.0, 0.0]
        geom.fromto = list(fromto)
    for name, pos in shift.geom_pos:
        _index(model, "geom", name, env_id, "geom_pos")
        spec.geom(name).pos = list(pos)
    for name, pos in shift.body_pos:
        _index(model, "body", name, env_id, "body_pos")
        spec.body(name).pos = list(pos)
    for name, pos in shift.joint_pos:
        _index(model, "joint", name, env_id, "joint_pos")
        spec.joint(name).pos = list(pos)
    return spec


@contextlib.contextmanager
def _edited_xml(spec: Any, xml_path: str) -> Iterator[str]:
    """A temporary model file of ``spec`` beside ``xml_path`` (removed after use)."""
    text = spec.to_xml()
    # Beside the original, so that relative asset paths (meshes of other models) still resolve.
    fd, path = tempfile.mkstemp(suffix=".xml", prefix=".shiftrl-", dir=os.path.dirname(xml_path) or None)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        yield path
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.remove(path)


def _use_model(unwrapped: Any, model: Any) -> None:
    """Make a MujocoEnv (just built, not reset) run on ``model``: its data, initial state and renderer."""
    import mujoco

    data = mujoco.MjData(model)
    unwrapped.model, unwrapped.data = model, data
    unwrapped.init_qpos = data.qpos.ravel().copy()
    unwrapped.init_qvel = data.qvel.ravel().copy()
    renderer = getattr(unwrapped, "mujoco_renderer", None)
    if renderer is not None:
        renderer.model, renderer.data = model, data


def _floor(model: Any) -> int:
    """The floor's geom: the plane attached to the world (every model here has one)."""
    import mujoco

    planes = [
        i
        for i in range(model.ngeom)
        if int(model.geom_type[i]) == int(mujoco.mjtGeom.mjGEOM_PLANE) and int(model.geom_bodyid[i]) == 0
    ]
    if len(planes) != 1:
        raise ValueError(f"body_friction: expected one floor plane in the model, found {len(planes)}")
    return planes[0]


def _apply_base(model: Any, base_model: str, env_id: str) -> None:
    """ODRL's base model where it differs from Gymnasium v5's (a no-op for ``gymnasium``)."""
    if base_model == "gymnasium":
        return
    for name, mu in _ODRL_BASE_FRICTION.get(env_id, {}).items():
        model.geom_friction[_index(model, "geom", name, env_id, "base_model")][0] = mu


def _apply_compiled(model: Any, shift: MuJoCoShift, env_id: str) -> None:
    """Gravity, friction and joint ranges, changed in the compiled model in place."""
    model.opt.gravity[:] = np.asarray(model.opt.gravity) * shift.gravity
    model.geom_friction[:] = np.asarray(model.geom_friction) * shift.friction
    if shift.body_friction != 1.0:
        floor = _floor(model)
        body = np.arange(model.ngeom) != floor
        model.geom_friction[body, 0] = np.asarray(model.geom_friction)[body, 0] * shift.body_friction
    for name, k in shift.joint_range:
        j = _index(model, "joint", name, env_id)
        if not bool(model.jnt_limited[j]):
            raise ValueError(f"joint_range:{name}: joint {name!r} of {env_id} has no range (it is not limited)")
        lo, hi = (float(x) for x in model.jnt_range[j])
        model.jnt_range[j] = anchored_range(lo, hi, k)


class FallInfo(gym.Wrapper[Any, Any, Any, Any]):
    """Adds ``info["fall"]``: the step ended the episode by an unhealthy termination (not a time limit)."""

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info[FALL_KEY] = bool(terminated)
        return obs, reward, terminated, truncated, info

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        info[FALL_KEY] = False
        return obs, info


def make_shifted(
    env_id: str,
    gravity: float = 1.0,
    friction: float = 1.0,
    joint_range: Mapping[str, float] | None = None,
    geom_size: Mapping[str, float] | None = None,
    body_friction: float = 1.0,
    geom_fromto: Mapping[str, Sequence[float]] | None = None,
    geom_pos: Mapping[str, Sequence[float]] | None = None,
    body_pos: Mapping[str, Sequence[float]] | None = None,
    joint_pos: Mapping[str, Sequence[float]] | None = None,
    base_model: str = "gymnasium",
    **env_kwargs: Any,
) -> gym.Env[Any, Any]:
    """``gym.make(env_id, **env_kwargs)`` with the dynamics shift applied to its model (see the module docstring).

    ``base_model``: ``"gymnasium"`` (default: Gymnasium v5's model as it ships, the model of the cached source data
    and the committed records) or ``"odrl"`` (ODRL's base model: Walker2d-v5's right foot's friction 0.9 instead
    of 1.9; the other three robots are the same). Raises ``ValueError`` naming the field for an env that is not
    MuJoCo, a joint, geom or body the model does not have, a scale that is not finite and > 0, or a base model
    ODRL does not have.
    """
    check_mujoco_id(env_id)
    check_base_model(base_model, env_id)
    shift = MuJoCoShift.from_kwargs(
        {
            "gravity": gravity,
            "friction": friction,
            "joint_range": joint_range,
            "geom_size": geom_size,
            "body_friction": body_friction,
            "geom_fromto": geom_fromto,
            "geom_pos": geom_pos,
            "body_pos": body_pos,
            "joint_pos": joint_pos,
        }
    )
    with _quiet_settotalmass():
        if _edits_spec(shift):
            with contextlib.closing(gym.make(env_id, **env_kwargs)) as probe:
                unwrapped: Any = probe.unwrapped  # a MujocoEnv: its model file
                xml_path = str(unwrapped.fullpath)
            spec = _edited_spec(xml_path, shift, env_id)
            with _edited_xml(spec, xml_path) as path:
                env = gym.make(env_id, **{**env_kwargs, "xml_file": path})
            # The written file holds about 7 significant digits (joint ranges, sizes: errors ~1e-7); the env runs
            # on the spec compiled directly, whose fields are the values set.
            _use_model(env.unwrapped, spec.compile())
        else:
            env = gym.make(env_id, **env_kwargs)
    try:
        base: Any = env.unwrapped  # a MujocoEnv
        _apply_base(base.model, base_model, env_id)
        _apply_compiled(base.model, shift, env_id)
    except ValueError:
        env.close()
        raise
    return FallInfo(env)
