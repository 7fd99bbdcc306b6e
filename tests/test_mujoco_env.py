"""Shifted MuJoCo environments: each shift does what it says, measured in the simulator."""

from __future__ import annotations

import contextlib
import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("mujoco")

from gymnasium.envs.mujoco.mujoco_env import MujocoEnv  # after the skip: it imports mujoco

import shiftrl.envs  # noqa: F401  (registers shiftrl/MuJoCo-v0)
from shiftrl.envs.mujoco import (
    FALL_KEY,
    MUJOCO_ENV_ID,
    MuJoCoShift,
    anchored_range,
    check_mujoco_id,
    make_shifted,
    parse_shifts,
)


def _make(env_id: str, **shift: Any) -> gym.Env[Any, Any]:
    return gym.make(MUJOCO_ENV_ID, env_id=env_id, **shift)


def _sim(env: gym.Env[Any, Any]) -> MujocoEnv:
    """The MuJoCo env under the wrappers: its ``model`` and ``data``."""
    assert isinstance(env.unwrapped, MujocoEnv)
    return env.unwrapped


def _free_fall_acceleration(gravity: float) -> float:
    """Measured vertical acceleration of HalfCheetah's centre of mass, lifted 5 m off the floor.

    The centre of mass, not the torso: the legs' joint springs push the torso around, but internal forces cannot
    accelerate the centre of mass, which falls at the model's gravity — up to 0.03 m/s², the same at every gravity:
    the leg joints' armature (fictitious rotor inertia) is not part of the bodies' mass."""
    import mujoco

    with contextlib.closing(_make("HalfCheetah-v5", gravity=gravity)) as env:
        env.reset(seed=0)
        sim = _sim(env)
        model, data = sim.model, sim.data
        assert not model.dof_armature[:3].any()
        data.qpos[1] = 5.0  # rootz: far from the floor
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        dt = model.opt.timestep
        z = []
        for _ in range(3):
            mujoco.mj_step(model, data)
            mujoco.mj_forward(model, data)
            z.append(float(data.subtree_com[1][2]))
        return float((z[2] - 2 * z[1] + z[0]) / dt**2)


def test_gravity_scales_the_free_fall_acceleration() -> None:
    base = _free_fall_acceleration(1.0)
    assert base == pytest.approx(-9.81, rel=5e-3)
    # The small offset from the joints is the same at every gravity: the acceleration moves by exactly Δg.
    assert _free_fall_acceleration(0.5) - base == pytest.approx(9.81 * 0.5, rel=1e-6)
    assert _free_fall_acceleration(2.0) - base == pytest.approx(-9.81, rel=1e-6)


def test_friction_scales_every_geom_so_every_contact_scales() -> None:
    with contextlib.closing(_make("Hopper-v5")) as env0, contextlib.closing(_make("Hopper-v5", friction=0.5)) as env1:
        f0, f1 = _sim(env0).model.geom_friction, _sim(env1).model.geom_friction
        np.testing.assert_allclose(f1, 0.5 * f0)
        # A contact's friction is the larger of its two geoms' (Hopper: foot 2.0 on floor 1.0): it halves too.
        floor, foot = 0, _sim(env0).model.ngeom - 1
        assert max(f1[floor, 0], f1[foot, 0]) == pytest.approx(0.5 * max(f0[floor, 0], f0[foot, 0]))


def test_anchored_range_exact_values() -> None:
    assert anchored_range(-2.0, 0.0, 0.5) == (-1.0, 0.0)  # Walker2d's thigh: the lower limit scales (ODRL)
    assert anchored_range(-0.5, 0.5, 0.2) == pytest.approx((-0.1, 0.1))  # about 0
    assert anchored_range(0.5, 1.5, 0.5) == (0.5, 1.0)  # a range excluding 0 keeps its end nearest to 0
    assert anchored_range(-1.5, -0.5, 2.0) == (-2.5, -0.5)


def test_a_broken_joint_stops_at_its_new_limit() -> None:
    """Drive Walker2d's right foot with full torque against its lower limit: it settles at the shifted limit."""

    def settled_angle(scale: float | None) -> tuple[float, float]:
        kwargs = {"joint_range": {"foot_joint": scale}} if scale is not None else {}
        with contextlib.closing(_make("Walker2d-v5", **kwargs)) as env:
            env.reset(seed=0)
            model = _sim(env).model
            j = model.joint("foot_joint").id
            action = np.zeros(6, dtype=np.float32)
            action[2] = -1.0  # foot_joint's motor, full torque towards negative angles
            for _ in range(60):
                env.step(action)
            return float(_sim(env).data.qpos[model.jnt_qposadr[j]]), float(model.jnt_range[j][0])

    for scale in (None, 0.5, 0.2):
        angle, limit = settled_angle(scale)
        assert limit == pytest.approx(-math.pi / 4 * (scale or 1.0))
        # MuJoCo's limits are soft: under full torque the foot rests a few hundredths of a radian past them.
        assert limit - 0.06 < angle < limit


def test_geom_size_scales_the_geom_and_its_mass() -> None:
    with (
        contextlib.closing(_make("Walker2d-v5")) as env0,
        contextlib.closing(_make("Walker2d-v5", geom_size={"thigh_geom": 1.5})) as env1,
    ):
        m0, m1 = _sim(env0).model, _sim(env1).model
        g = m0.geom("thigh_geom").id
        np.testing.assert_allclose(m1.geom_size[g], 1.5 * m0.geom_size[g])
        body = m0.geom_bodyid[g]
        assert m1.body_mass[body] > 2.0 * m0.body_mass[body]  # a capsule 1.5× in radius and length
        others = [i for i in range(m0.ngeom) if m0.geom_bodyid[i] != body]
        np.testing.assert_allclose(m1.geom_size[others], m0.geom_size[others])


def test_falls_are_unhealthy_terminations() -> None:
    with contextlib.closing(_make("Hopper-v5")) as env:
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        for _ in range(500):
            _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
            assert info[FALL_KEY] is bool(terminated)
            if terminated or truncated:
                break
        assert terminated  # random actions make the hopper fall within 500 steps


def test_the_shift_is_in_the_spec_so_the_env_remakes_exactly() -> None:
    with contextlib.closing(_make("Walker2d-v5", gravity=0.5, joint_range={"foot_joint": 0.2})) as env:
        assert env.spec is not None
        kwargs = dict(env.spec.kwargs)
        g = np.array(_sim(env).model.opt.gravity)
    with contextlib.closing(gym.make(MUJOCO_ENV_ID, **kwargs)) as again:
        np.testing.assert_array_equal(_sim(again).model.opt.gravity, g)
    assert kwargs == {"env_id": "Walker2d-v5", "gravity": 0.5, "joint_range": {"foot_joint": 0.2}}


def test_no_shift_is_the_shipped_env() -> None:
    with contextlib.closing(_make("HalfCheetah-v5")) as a, contextlib.closing(gym.make("HalfCheetah-v5")) as b:
        oa, _ = a.reset(seed=3)
        ob, _ = b.reset(seed=3)
        np.testing.assert_array_equal(oa, ob)
        action = np.full(6, 0.3, dtype=np.float32)
        np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"joint_range": {"knee": 0.5}}, "joint_range:knee: Walker2d-v5 has no joint 'knee'"),
        ({"geom_size": {"arm": 2.0}}, "geom_size:arm: Walker2d-v5 has no geom 'arm'"),
        ({"gravity": 0.0}, "gravity: expected a finite scale > 0, got 0.0"),
        ({"friction": math.inf}, "friction: expected a finite scale > 0, got inf"),
        ({"joint_range": {"foot_joint": -1.0}}, "joint_range:foot_joint: expected a finite scale > 0, got -1.0"),
        ({"joint_range": {"rootx": 0.5}}, "joint_range:rootx: joint 'rootx' of Walker2d-v5 has no range"),
    ],
)
def test_bad_shifts_name_the_field(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        make_shifted("Walker2d-v5", **kwargs)  # type: ignore[arg-type]


def test_not_a_mujoco_env_is_refused() -> None:
    with pytest.raises(ValueError, match="'CartPole-v1' is not a MuJoCo env"):
        check_mujoco_id("CartPole-v1")
    with pytest.raises(ValueError, match="'NoSuchEnv-v9' is not a registered Gymnasium id"):
        check_mujoco_id("NoSuchEnv-v9")


def test_parse_shifts() -> None:
    shift = parse_shifts(["gravity=0.5", "joint_range:foot_joint=0.2", "geom_size:thigh_geom=1.5"])
    assert shift == MuJoCoShift(gravity=0.5, joint_range=(("foot_joint", 0.2),), geom_size=(("thigh_geom", 1.5),))
    assert shift.label() == "gravity=0.5,joint_range:foot_joint=0.2,geom_size:thigh_geom=1.5"
    assert MuJoCoShift.from_kwargs(shift.to_kwargs()) == shift
    assert parse_shifts([]).is_identity
    for items, message in [
        (["mass=2"], "--shift: unknown key 'mass'"),
        (["gravity"], "--shift: expected KEY=VALUE"),
        (["gravity=abc"], "--shift gravity: expected a finite scale > 0, got 'abc'"),
        (["gravity=-1"], "--shift gravity: expected a finite scale > 0, got -1.0"),
        (["gravity=nan"], "--shift gravity: expected a finite scale > 0, got nan"),
        (["gravity=1", "gravity=2"], "--shift gravity: given twice"),
        (["joint_range=0.5"], "--shift: unknown key 'joint_range'"),
    ]:
        with pytest.raises(ValueError, match="^" + message.replace("(", r"\(")):
            parse_shifts(items)


def test_gymnasiums_settotalmass_warning_is_not_printed(capfd: pytest.CaptureFixture[str]) -> None:
    """HalfCheetah's XML makes mujoco print a deprecation warning from C at every compile; shiftrl drops that one
    message (plain and resized models alike) and restores whatever warning handler was set before."""
    import mujoco

    mine: list[str] = []

    def handler(message: str) -> None:
        mine.append(message)

    mujoco.set_mju_user_warning(handler)
    try:
        with contextlib.closing(make_shifted("HalfCheetah-v5", gravity=0.5)):
            pass
        with contextlib.closing(make_shifted("HalfCheetah-v5", geom_size={"bthigh": 1.2})):
            pass
        assert mujoco.get_mju_user_warning() is handler
    finally:
        mujoco.set_mju_user_warning(None)
    assert mine == []
    assert "settotalmass" not in capfd.readouterr().err
