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

__all__ = [
    "FALL_KEY",
    "MUJOCO_ENV_ID",
    "SHIFT_KEYS",
    "FallInfo",
    "MuJoCoShift",
    "anchored_range",
    "check_mujoco_id",
    "make_shifted",
    "parse_shifts",
]

MUJOCO_ENV_ID = "shiftrl/MuJoCo-v0"
"""The registered id of :func:`make_shifted` (kwargs: ``env_id`` and the shift)."""

FALL_KEY = "fall"
"""The info key :class:`FallInfo` adds: an unhealthy termination."""

SHIFT_KEYS: tuple[str, ...] = ("gravity", "friction", "joint_range:<joint>", "geom_size:<geom>")
"""The ``KEY=VALUE`` forms of :func:`parse_shifts` (``shiftrl mujoco --shift``)."""


def _scale(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{name}: expected a finite scale > 0, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}: expected a finite scale > 0, got {value!r}")
    return v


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

    def __post_init__(self) -> None:
        object.__setattr__(self, "gravity", _scale("gravity", self.gravity))
        object.__setattr__(self, "friction", _scale("friction", self.friction))
        object.__setattr__(self, "joint_range", _named_scales("joint_range", self.joint_range))
        object.__setattr__(self, "geom_size", _named_scales("geom_size", self.geom_size))

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any]) -> MuJoCoShift:
        """The shift of ``make_shifted``'s keyword arguments (``gravity``, ``friction``, dicts of names)."""
        return cls(
            gravity=kwargs.get("gravity", 1.0),
            friction=kwargs.get("friction", 1.0),
            joint_range=_named_scales("joint_range", kwargs.get("joint_range")),
            geom_size=_named_scales("geom_size", kwargs.get("geom_size")),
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
        return out

    @property
    def is_identity(self) -> bool:
        return not self.to_kwargs()

    def label(self) -> str:
        """A short human label, e.g. ``gravity=0.5`` or ``joint_range:foot_joint=0.2`` (``none`` for no shift)."""
        parts = [f"{k}={v:g}" for k, v in (("gravity", self.gravity), ("friction", self.friction)) if v != 1.0]
        parts += [f"joint_range:{n}={v:g}" for n, v in self.joint_range]
        parts += [f"geom_size:{n}={v:g}" for n, v in self.geom_size]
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
        if kind in ("gravity", "friction") and not colon:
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


def _names(model: Any, kind: str, count: int) -> list[str]:
    import mujoco

    obj = mujoco.mjtObj.mjOBJ_JOINT if kind == "joint" else mujoco.mjtObj.mjOBJ_GEOM
    return [mujoco.mj_id2name(model, obj, i) or "" for i in range(count)]


def _index(model: Any, kind: str, name: str, env_id: str) -> int:
    import mujoco

    obj = mujoco.mjtObj.mjOBJ_JOINT if kind == "joint" else mujoco.mjtObj.mjOBJ_GEOM
    i = int(mujoco.mj_name2id(model, obj, name))
    if i < 0:
        count = model.njnt if kind == "joint" else model.ngeom
        known = ", ".join(n for n in _names(model, kind, count) if n)
        field_name = "joint_range" if kind == "joint" else "geom_size"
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


@contextlib.contextmanager
def _resized_xml(xml_path: str, geom_size: tuple[tuple[str, float], ...], env_id: str) -> Iterator[str]:
    """A temporary copy of the model file with the named geoms' sizes scaled (removed after use)."""
    import mujoco

    spec = mujoco.MjSpec.from_file(xml_path)
    model = spec.compile()  # its caller, make_shifted, holds _quiet_settotalmass
    for name, k in geom_size:
        _index(model, "geom", name, env_id)  # the precise error for an unknown name
        geom = spec.geom(name)
        geom.size = np.asarray(geom.size, dtype=np.float64) * k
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


def _apply_compiled(model: Any, shift: MuJoCoShift, env_id: str) -> None:
    """Gravity, friction and joint ranges, changed in the compiled model in place."""
    model.opt.gravity[:] = np.asarray(model.opt.gravity) * shift.gravity
    model.geom_friction[:] = np.asarray(model.geom_friction) * shift.friction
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
    **env_kwargs: Any,
) -> gym.Env[Any, Any]:
    """``gym.make(env_id, **env_kwargs)`` with the dynamics shift applied to its model (see the module docstring).

    Raises ``ValueError`` naming the field for an env that is not MuJoCo, a joint or geom the model does not
    have, or a scale that is not finite and > 0.
    """
    check_mujoco_id(env_id)
    shift = MuJoCoShift.from_kwargs(
        {"gravity": gravity, "friction": friction, "joint_range": joint_range, "geom_size": geom_size}
    )
    with _quiet_settotalmass():
        if shift.geom_size:
            with contextlib.closing(gym.make(env_id, **env_kwargs)) as probe:
                unwrapped: Any = probe.unwrapped  # a MujocoEnv: its model file
                xml_path = str(unwrapped.fullpath)
            with _resized_xml(xml_path, shift.geom_size, env_id) as path:
                env = gym.make(env_id, **{**env_kwargs, "xml_file": path})
        else:
            env = gym.make(env_id, **env_kwargs)
    try:
        base: Any = env.unwrapped  # a MujocoEnv
        _apply_compiled(base.model, shift, env_id)
    except ValueError:
        env.close()
        raise
    return FallInfo(env)
