"""ODRL's 80 MuJoCo tasks by their names: ``halfcheetah-gravity-0.5``, ``walker2d-kinematic-footjnt-hard``, ….

ODRL (Lyu et al., NeurIPS 2024 Datasets & Benchmarks; github.com/OffDynamicsRL/off-dynamics-rl) ships one shifted
model file per task (``envs/mujoco/assets/<robot>_<family>_<level>.xml``) and D4RL-style reference returns per
task (``envs/infos.py``). :data:`ODRL_TASKS` maps each name to the Gymnasium v5 id, the
:class:`~shiftrl.envs.mujoco.MuJoCoShift` whose compiled model has the changed fields of ODRL's file, and ODRL's
reference returns. Compiled and compared field by field (``tests/test_odrl_tasks.py``; Hopper's and Walker2d's
files use global coordinates, converted to local ones as Gymnasium v5's model files are):

* ``friction-K``: Ant, HalfCheetah and Walker2d scale every geom's friction, the floor's included (it inherits
  the file's default friction) — ``friction=K``; Hopper scales the sliding friction of its four body geoms only,
  the floor stays 1.0 — ``body_friction=K``.
* ``gravity-K``: ``gravity=K``.
* ``kinematic-<joint>-{easy,medium,hard}``: the named joints' ranges times 0.8, 0.5, 0.2 about their anchor
  (``joint_range``): Walker2d's ``footjnt`` limits both feet (±36°, ±22.5°, ±9°), ``thighjnt`` both thighs;
  Ant's ``hipjnt``/``anklejnt`` all four legs; HalfCheetah's ``footjnt``/``thighjnt`` front and back.
* ``morph-<part>-{easy,medium,hard}``: ODRL's geom segments, positions and sizes (``geom_fromto``, ``geom_pos``,
  ``body_pos``, ``joint_pos``, ``geom_size``), so mass and inertia follow from the density as in ODRL's files.

Every changed field equals ODRL's (to float rounding of the file's decimals) on ODRL's base model; on Gymnasium
v5's (the default, ``base_model="gymnasium"``) the one difference is Walker2d's right foot, whose sliding friction
is 1.9 (ODRL 0.9) and in the friction tasks 1.9·K (ODRL 0.9·K). ``base_model="odrl"`` gives ODRL's.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from shiftrl.envs.mujoco import MuJoCoShift

__all__ = ["ODRL_LEVELS", "ODRL_ROBOTS", "ODRL_TASKS", "OdrlTask", "odrl_task"]

ODRL_ROBOTS: Mapping[str, str] = {
    "ant": "Ant-v5",
    "halfcheetah": "HalfCheetah-v5",
    "hopper": "Hopper-v5",
    "walker2d": "Walker2d-v5",
}
"""ODRL's robot names and the Gymnasium ids they run on here."""

ODRL_LEVELS: Mapping[str, float] = {"easy": 0.8, "medium": 0.5, "hard": 0.2}
"""The joint-range scale of ODRL's kinematic levels (read off its files: e.g. Hopper's foot ±45° → ±36°)."""

_SCALES = ("0.1", "0.5", "2.0", "5.0")


@dataclass(frozen=True)
class OdrlTask:
    """One of ODRL's MuJoCo tasks: where it runs, its shift, and ODRL's reference returns."""

    name: str
    """ODRL's name, e.g. ``halfcheetah-gravity-0.5``."""
    env_id: str
    """The Gymnasium id of the robot (source: the env as it ships)."""
    shift: MuJoCoShift
    """The target's shift: its compiled model has the changed fields of ODRL's file."""
    ref_min: float
    """ODRL's ``REF_MIN_SCORE`` of the task (envs/infos.py): the random policy's return."""
    ref_max: float
    """ODRL's ``REF_MAX_SCORE`` of the task (envs/infos.py): the expert's return."""

    def normalised(self, value: float) -> float:
        """ODRL's normalised score 100·(J − ref_min)/(ref_max − ref_min) (its ``get_normalized_score``)."""
        return 100.0 * (float(value) - self.ref_min) / (self.ref_max - self.ref_min)


# ODRL's envs/infos.py: REF_MIN_SCORE is one value per robot; REF_MAX_SCORE per friction/gravity task and one
# value for the robot's kinematic and morphology tasks.
_REF_MIN = {"ant": -325.6, "halfcheetah": -280.178953, "hopper": -26.3360015397715, "walker2d": 10.079455055289959}
_REF_MAX_OTHER = {"ant": 5139.832, "halfcheetah": 12135.0, "hopper": 3234.3, "walker2d": 4592.3}
_REF_MAX: Mapping[str, Mapping[str, float]] = {
    "ant": {
        "friction-0.1": 7938.962, "friction-0.5": 8301.338, "friction-2.0": 5167.376, "friction-5.0": 4545.021,
        "gravity-0.1": 2782.098, "gravity-0.5": 4317.065, "gravity-2.0": 6705.12, "gravity-5.0": 6226.89,
    },
    "halfcheetah": {
        "friction-0.1": 41696.546875, "friction-0.5": 7357.0712890625, "friction-2.0": 11255.9677734375,
        "friction-5.0": 10199.3271484375,
        "gravity-0.1": 2466.85, "gravity-0.5": 9509.15, "gravity-2.0": 9509.15, "gravity-5.0": 3756.24,
    },
    "hopper": {f"{family}-{k}": 3234.3 for family in ("friction", "gravity") for k in _SCALES},
    "walker2d": {
        "friction-0.1": 3360.181, "friction-0.5": 4229.348, "friction-2.0": 5180.044, "friction-5.0": 4988.835,
        "gravity-0.1": 2074.904, "gravity-0.5": 5194.713, "gravity-2.0": 5056.445, "gravity-5.0": 3665.385,
    },
}  # fmt: skip

_KINEMATIC: Mapping[str, Mapping[str, tuple[str, ...]]] = {
    "ant": {"anklejnt": ("ankle_1", "ankle_2", "ankle_3", "ankle_4"), "hipjnt": ("hip_1", "hip_2", "hip_3", "hip_4")},
    "halfcheetah": {"footjnt": ("bfoot", "ffoot"), "thighjnt": ("bthigh", "fthigh")},
    "hopper": {"footjnt": ("foot_joint",), "legjnt": ("leg_joint",)},
    "walker2d": {"footjnt": ("foot_joint", "foot_left_joint"), "thighjnt": ("thigh_joint", "thigh_left_joint")},
}
"""ODRL's kinematic tasks: the joints whose range each limits."""


def _ant_legs(geoms: tuple[str, ...], reach: float) -> MuJoCoShift:
    # ODRL shortens the ankle capsules (the lower legs) to ``reach`` along each leg's diagonal.
    signs = {"left": (1, 1), "right": (-1, 1), "third": (-1, -1), "fourth": (1, -1)}
    return MuJoCoShift(
        geom_fromto=tuple(
            (f"{g}_ankle_geom", (0.0, 0.0, 0.0, signs[g][0] * reach, signs[g][1] * reach, 0.0)) for g in geoms
        )
    )


def _cheetah_thighs(back: tuple[float, float], front: tuple[float, float]) -> MuJoCoShift:
    # ODRL's thigh files give each thigh and shin a segment from its body's origin (instead of a rotated capsule
    # with a half-length) and move the shin and foot bodies to those segments' ends; the shins' segments are the
    # same at every level, only the thighs' change.
    return MuJoCoShift(
        geom_fromto=(
            ("bthigh", (0.0, 0.0, 0.0, back[0], 0.0, back[1])),
            ("bshin", (0.0, 0.0, 0.0, -0.13, 0.0, -0.15)),
            ("fthigh", (0.0, 0.0, 0.0, front[0], 0.0, front[1])),
            ("fshin", (0.0, 0.0, 0.0, 0.11, 0.0, -0.13)),
        ),
        body_pos=(
            ("bshin", (back[0], 0.0, back[1])),
            ("bfoot", (-0.13, 0.0, -0.15)),
            ("fshin", (front[0], 0.0, front[1])),
            ("ffoot", (0.11, 0.0, -0.13)),
        ),
    )


def _cheetah_torso(half: float) -> MuJoCoShift:
    # A shorter torso capsule; the head and both thighs move with its ends.
    return MuJoCoShift(
        geom_fromto=(("torso", (-half, 0.0, 0.0, half, 0.0, 0.0)),),
        geom_pos=(("head", (half + 0.1, 0.0, 0.1)),),
        body_pos=(("bthigh", (-half, 0.0, 0.0)), ("fthigh", (half, 0.0, 0.0))),
    )


def _torso(top: float, k: float) -> MuJoCoShift:
    # Hopper's and Walker2d's torso: the capsule's upper end raised to ``top`` (its lower end, where the thighs
    # hang, stays) and its radius times k.
    return MuJoCoShift(geom_fromto=(("torso_geom", (0.0, 0.0, top, 0.0, 0.0, -0.2)),), geom_size=(("torso_geom", k),))


def _hopper_foot(heel: float, toe: float, k: float) -> MuJoCoShift:
    return MuJoCoShift(geom_fromto=(("foot_geom", (heel, 0.0, 0.1, toe, 0.0, 0.1)),), geom_size=(("foot_geom", k),))


def _walker_legs(knee: float, thigh_end: float) -> MuJoCoShift:
    # ODRL's "leg" files move both knees down: longer thighs, shorter shins (the shins' lower ends and the feet stay).
    sides = ("", "_left")
    return MuJoCoShift(
        geom_fromto=tuple(
            [(f"thigh{s}_geom", (0.0, 0.0, 0.0, 0.0, 0.0, thigh_end)) for s in sides]
            + [(f"leg{s}_geom", (0.0, 0.0, knee, 0.0, 0.0, -0.25)) for s in sides]
        ),
        joint_pos=tuple((f"leg{s}_joint", (0.0, 0.0, knee)) for s in sides),
    )


_MORPH: Mapping[str, Mapping[str, Mapping[str, MuJoCoShift]]] = {
    "ant": {
        "alllegs": {
            level: _ant_legs(("left", "right", "third", "fourth"), r)
            for level, r in (("easy", 0.32), ("medium", 0.2), ("hard", 0.08))
        },
        "halflegs": {
            level: _ant_legs(("left", "right"), r) for level, r in (("easy", 0.32), ("medium", 0.2), ("hard", 0.08))
        },
    },
    "halfcheetah": {
        "thigh": {
            "easy": _cheetah_thighs((0.11, -0.11), (-0.09, -0.1)),
            "medium": _cheetah_thighs((0.08, -0.08), (-0.07, -0.08)),
            "hard": _cheetah_thighs((0.02, -0.02), (-0.04, -0.05)),
        },
        "torso": {"easy": _cheetah_torso(0.4), "medium": _cheetah_torso(0.25), "hard": _cheetah_torso(0.1)},
    },
    "hopper": {
        "foot": {
            "easy": _hopper_foot(-0.234, 0.078, 0.8),
            "medium": _hopper_foot(-0.208, 0.026, 0.6),
            "hard": _hopper_foot(-0.182, -0.026, 0.4),
        },
        "torso": {"easy": _torso(0.28, 1.5), "medium": _torso(0.44, 2.0), "hard": _torso(0.6, 2.5)},
    },
    "walker2d": {
        "leg": {
            "easy": _walker_legs(0.15, -0.55),
            "medium": _walker_legs(0.0, -0.7),
            "hard": _walker_legs(-0.15, -0.85),
        },
        "torso": {"easy": _torso(0.28, 1.5), "medium": _torso(0.44, 2.0), "hard": _torso(0.6, 2.5)},
    },
}
"""ODRL's morphology tasks, in each body's frame (values read off ODRL's files)."""


def _build() -> dict[str, OdrlTask]:
    out: dict[str, OdrlTask] = {}

    def add(robot: str, suffix: str, shift: MuJoCoShift, ref_max: float) -> None:
        name = f"{robot}-{suffix}"
        out[name] = OdrlTask(name, ODRL_ROBOTS[robot], shift, _REF_MIN[robot], ref_max)

    for robot in ODRL_ROBOTS:
        for k in _SCALES:
            friction = MuJoCoShift(body_friction=float(k)) if robot == "hopper" else MuJoCoShift(friction=float(k))
            add(robot, f"friction-{k}", friction, _REF_MAX[robot][f"friction-{k}"])
        for k in _SCALES:
            add(robot, f"gravity-{k}", MuJoCoShift(gravity=float(k)), _REF_MAX[robot][f"gravity-{k}"])
        for joint, names in _KINEMATIC[robot].items():
            for level, scale in ODRL_LEVELS.items():
                shift = MuJoCoShift(joint_range=tuple((n, scale) for n in names))
                add(robot, f"kinematic-{joint}-{level}", shift, _REF_MAX_OTHER[robot])
        for part, levels in _MORPH[robot].items():
            for level in ODRL_LEVELS:
                add(robot, f"morph-{part}-{level}", levels[level], _REF_MAX_OTHER[robot])
    return out


ODRL_TASKS: Mapping[str, OdrlTask] = _build()
"""ODRL's 80 MuJoCo tasks by name (4 robots × (4 friction + 4 gravity + 2 × 3 kinematic + 2 × 3 morphology))."""


def odrl_task(name: str) -> OdrlTask:
    """The task ``name`` of :data:`ODRL_TASKS`; one line naming the robots, families and levels otherwise."""
    if isinstance(name, str) and name in ODRL_TASKS:
        return ODRL_TASKS[name]
    kinematic = "; ".join(f"{r}: {', '.join(j)}" for r, j in _KINEMATIC.items())
    morph = "; ".join(f"{r}: {', '.join(p)}" for r, p in _MORPH.items())
    raise ValueError(
        f"--task: unknown ODRL task {name!r}: expected ROBOT-FAMILY-LEVEL with ROBOT in {', '.join(ODRL_ROBOTS)}; "
        f"friction-K or gravity-K with K in {', '.join(_SCALES)}; kinematic-JOINT-LEVEL ({kinematic}) or "
        f"morph-PART-LEVEL ({morph}) with LEVEL in {', '.join(ODRL_LEVELS)} (e.g. halfcheetah-gravity-0.5)"
    )
