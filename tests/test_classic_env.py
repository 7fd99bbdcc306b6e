"""The classic-control development tasks: shifted MountainCar and Acrobot, their pumping controllers and
source data."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shiftrl.envs  # noqa: F401 — registers the ids
from shiftrl.envs.classic import (
    ACROBOT_ID,
    MOUNTAIN_CAR_ID,
    TARGET_KWARGS,
    AcrobotDynamics,
    AcrobotPumpingPolicy,
    MountainCarDynamics,
    MountainCarPumpingPolicy,
    ShiftedAcrobotEnv,
    ShiftedMountainCarEnv,
    make_source_dataset,
)
from shiftrl.evaluation import summarise_episodes

ACROBOT_KWARGS = ("link_mass_1", "link_mass_2", "link_length_1", "link_com_pos_1", "link_com_pos_2", "link_moi")


# ------------------------------------------------------------------------------------------------ dynamics
@pytest.mark.parametrize("power", [0.0015, 0.001])
def test_mountain_car_power_enters_the_velocity_update(power: float) -> None:
    env = gym.make(MOUNTAIN_CAR_ID, power=power)
    env.reset(seed=0)
    env.unwrapped.state = np.array([-0.5, 0.01])  # type: ignore[attr-defined]
    obs, *_ = env.step(np.array([0.5], np.float32))
    # v' = v + a·power − 0.0025·cos(3x) = 0.01 + 0.5·power − 0.0025·cos(−1.5); x' = x + v'; cos(1.5) = 0.0707372017
    v = 0.01 + 0.5 * power - 0.0025 * 0.0707372016677029
    expected = {0.0015: (-0.48942684, 0.01057316), 0.001: (-0.48967684, 0.01032316)}[power]
    assert v == pytest.approx(expected[1], abs=1e-8)
    np.testing.assert_allclose(obs, np.array(expected, np.float32), rtol=0, atol=1e-7)


def test_acrobot_link_mass_2_enters_the_equations_of_motion() -> None:
    """θ1 = π/2 (horizontal), θ2 = 0, at rest, no torque. m1 = 1, lc1 = lc2 = 0.5, l1 = 1, I = 1, g = 9.8:
    d1 = 0.25 + m2·2.25 + 2, d2 = 0.75·m2 + 1, φ2 = 4.9·m2, φ1 = (0.5 + m2)·9.8 + φ2,
    ddθ2 = (d2/d1·φ1 − φ2) / (0.25·m2 + 1 − d2²/d1), ddθ1 = −(d2·ddθ2 + φ1)/d1.
    m2 = 1: d1 = 4.5, d2 = 1.75, φ1 = 19.6, ddθ2 = (12.25/4.5)/(2.5625/4.5) = 12.25/2.5625.
    m2 = 2: d1 = 6.75, d2 = 2.5, φ1 = 34.3, ddθ2 = (19.6/6.75)/(3.875/6.75) = 19.6/3.875."""
    state = np.array([math.pi / 2, 0.0, 0.0, 0.0, 0.0])
    for m2, (d1, d2, phi1, dd2) in {
        1.0: (4.5, 1.75, 19.6, 12.25 / 2.5625),
        2.0: (6.75, 2.5, 34.3, 19.6 / 3.875),
    }.items():
        derivatives = ShiftedAcrobotEnv(link_mass_2=m2)._dsdt(state)  # type: ignore[no-untyped-call]
        np.testing.assert_allclose(derivatives, [0.0, 0.0, -(d2 * dd2 + phi1) / d1, dd2, 0.0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ACROBOT_KWARGS)
def test_every_acrobot_kwarg_changes_the_next_state(name: str) -> None:
    def step(**kwargs: Any) -> np.ndarray:
        env = gym.make(ACROBOT_ID, **kwargs)
        env.reset(seed=0)
        env.unwrapped.state = np.array([0.4, -0.3, 1.0, -0.5])  # type: ignore[attr-defined]
        obs, *_ = env.step(2)
        return np.asarray(obs)

    default = getattr(AcrobotDynamics(), name)
    assert np.abs(step(**{name: 1.5 * default}) - step()).max() > 1e-3


def _rollout(env: gym.Env[Any, Any], seed: int, n: int) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    rows = [np.asarray(obs)]
    for _ in range(n):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        rows.append(np.append(np.asarray(obs, np.float64), [reward, terminated, truncated]))
        if terminated or truncated:
            obs, _ = env.reset()
            rows.append(np.asarray(obs))
    return rows


@pytest.mark.parametrize(("ours", "theirs", "limit"), [(MOUNTAIN_CAR_ID, "MountainCarContinuous-v0", 999),
                                                      (ACROBOT_ID, "Acrobot-v1", 500)])  # fmt: skip
def test_default_kwargs_are_gymnasiums_env(ours: str, theirs: str, limit: int) -> None:
    a, b = gym.make(ours), gym.make(theirs)
    assert a.spec is not None and a.spec.max_episode_steps == limit
    # Past one time limit, so the truncation and the next reset are compared too.
    for x, y in zip(_rollout(a, 3, limit + 20), _rollout(b, 3, limit + 20), strict=True):
        np.testing.assert_array_equal(x, y)


@given(st.floats(min_value=1e-6, max_value=1e3, allow_nan=False))
@settings(max_examples=25, deadline=None)
def test_valid_kwargs_become_the_instance_constants(value: float) -> None:
    assert ShiftedMountainCarEnv(power=value).power == value
    kwargs: dict[str, Any] = dict.fromkeys(ACROBOT_KWARGS, value)
    env = ShiftedAcrobotEnv(**kwargs)
    constants = (env.LINK_MASS_1, env.LINK_MASS_2, env.LINK_LENGTH_1, env.LINK_COM_POS_1, env.LINK_COM_POS_2)
    assert constants == (value,) * 5 and env.LINK_MOI == value
    assert ShiftedAcrobotEnv.LINK_MASS_2 == 1.0  # the class constant (Gymnasium's) is untouched


@pytest.mark.parametrize("value", [0, 0.0, -1.0, math.nan, math.inf, -math.inf, "1", None, True])
@pytest.mark.parametrize("name", ["power", *ACROBOT_KWARGS])
def test_bad_kwargs_raise_one_line(name: str, value: Any) -> None:
    env_id = MOUNTAIN_CAR_ID if name == "power" else ACROBOT_ID
    with pytest.raises(ValueError) as info:
        gym.make(env_id, **{name: value})
    assert str(info.value) == f"{name}: expected a finite number > 0, got {value!r}"
    config = MountainCarDynamics if name == "power" else AcrobotDynamics
    with pytest.raises(ValueError, match=f"^{name}: expected a finite number > 0"):
        config(**{name: value})


# ------------------------------------------------------------------------------------------------ policies
def test_pumping_policies_push_with_the_velocity() -> None:
    car = MountainCarPumpingPolicy()
    actions = car(np.array([[-0.5, 0.01], [-0.5, -0.01], [-0.5, 0.0]], np.float32))
    np.testing.assert_array_equal(actions, np.array([[1.0], [-1.0], [1.0]], np.float32))
    assert actions.dtype == np.float32
    acrobot = AcrobotPumpingPolicy()
    obs = np.zeros((3, 6), np.float32)
    obs[:, 4] = [-3.0, 3.0, 3.0]  # dθ1 does not matter
    obs[:, 5] = [1.0, -1.0, 0.0]
    np.testing.assert_array_equal(acrobot(obs), np.array([2, 0, 0]))


@pytest.mark.parametrize(("policy", "dim"), [(MountainCarPumpingPolicy, 2), (AcrobotPumpingPolicy, 6)])
def test_pumping_policies_are_seeded(policy: Any, dim: int) -> None:
    obs = np.random.default_rng(0).normal(size=(500, dim)).astype(np.float32)
    first = policy(0.3, np.random.default_rng(7))(obs)
    np.testing.assert_array_equal(first, policy(0.3, np.random.default_rng(7))(obs))
    assert not np.array_equal(first, policy(0.3, np.random.default_rng(8))(obs))
    changed = np.mean(np.atleast_2d(first.T).T != np.atleast_2d(policy()(obs).T).T)
    # ε = 0.3: a uniform Box action never equals ±1 (0.3 changed); a uniform Acrobot action does 1 time in 3 (0.2).
    assert changed == pytest.approx(0.3 if dim == 2 else 0.2, abs=0.06)
    random = policy(1.0, np.random.default_rng(1))(obs)
    if dim == 2:
        assert random.shape == (500, 1) and np.all(np.abs(random) <= 1.0) and np.mean(np.abs(random) < 0.5) > 0.4
    else:
        assert set(random.tolist()) == {0, 1, 2}
    with pytest.raises(ValueError, match="epsilon > 0 needs an explicit generator"):
        policy(0.1)
    with pytest.raises(ValueError, match=r"epsilon: expected a number in \[0, 1\], got 1.5"):
        policy(1.5, np.random.default_rng(0))
    with pytest.raises(ValueError, match=rf"expected observations of shape \(B, {dim}\), got \(3,\)"):
        policy()(np.zeros(3))


# ------------------------------------------------------------------------------------------------ source data
@pytest.mark.parametrize("env_id", [MOUNTAIN_CAR_ID, ACROBOT_ID])
def test_source_data_are_reproducible_and_reach_the_goal(env_id: str) -> None:
    data = make_source_dataset(env_id, 2000, epsilon=0.1, seed=3)
    again = make_source_dataset(env_id, 2000, epsilon=0.1, seed=3)
    for key in ("observations", "actions", "rewards", "next_observations", "terminations", "truncations"):
        np.testing.assert_array_equal(getattr(data, key), getattr(again, key))
    assert not np.array_equal(data.observations, make_source_dataset(env_id, 2000, 0.1, seed=4).observations)
    stats = summarise_episodes(data, data.terminations, rate_key="goal_rate")
    assert stats["episodes"] >= 10 and stats["goal_rate"] == 1.0  # the heuristic solves the source
    shifted = make_source_dataset(env_id, 2000, 0.1, 3, **TARGET_KWARGS[env_id])
    target_stats = summarise_episodes(shifted, shifted.terminations, rate_key="goal_rate")
    assert target_stats["mean_length"] > stats["mean_length"]  # the shifted task takes longer to solve


def test_bad_source_data_arguments() -> None:
    with pytest.raises(ValueError, match=r"^env_id: expected one of shiftrl/MountainCarContinuous-v0"):
        make_source_dataset("CartPole-v1", 10)
    with pytest.raises(ValueError, match=r"^n: expected a positive integer, got 0"):
        make_source_dataset(ACROBOT_ID, 0)
    with pytest.raises(ValueError, match=r"^seed: expected a non-negative integer, got -1"):
        make_source_dataset(ACROBOT_ID, 10, seed=-1)
    with pytest.raises(ValueError, match=r"^power: expected a finite number > 0, got -0\.1"):
        make_source_dataset(MOUNTAIN_CAR_ID, 10, power=-0.1)
