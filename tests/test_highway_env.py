"""The expressway / city-way highway pair (paper §5.2), its fast observation and the φ features."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from highway_env.envs.common.observation import KinematicObservation
from highway_env.vehicle.behavior import IDMVehicle
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import shiftrl.envs  # noqa: F401  (registers the ids)
from shiftrl.envs.highway import (
    DOMAINS,
    NO_VEHICLE_GAP,
    FastKinematicObservation,
    SpeedShiftHighwayEnv,
    kinematics_feature_names,
    kinematics_features,
)

# Fewer vehicles keep the scene tests fast without changing any mechanism.
SMALL = {"vehicles_count": 10}


def _scene(env: SpeedShiftHighwayEnv) -> list[tuple[Any, ...]]:
    """Everything about the vehicles except their speeds."""
    return [
        (
            tuple(v.position),
            v.heading,
            v.lane_index,
            getattr(v, "target_lane_index", None),
            getattr(v, "DELTA", None),
            getattr(v, "timer", None),
            type(v).__name__,
        )
        for v in env.road.vehicles
    ]


def test_default_config_and_domains() -> None:
    cfg = SpeedShiftHighwayEnv.default_config()
    assert cfg["lanes_count"] == 3
    assert cfg["policy_frequency"] == 5 and cfg["simulation_frequency"] == 5
    assert cfg["observation"]["type"] == "Kinematics"
    assert cfg["action"]["type"] == "DiscreteMetaAction"
    assert cfg["road_speed_limit"] >= cfg["other_speed_clip"][1]
    for key in ("other_speed_mean", "other_speed_std", "other_speed_clip", "reference_speed"):
        assert key in cfg
    assert DOMAINS["expressway"]["other_speed_mean"] == 30.0
    assert DOMAINS["cityway"]["other_speed_mean"] == 20.0
    assert DOMAINS["expressway"]["other_speed_std"] == DOMAINS["cityway"]["other_speed_std"] == 2.0


@pytest.mark.parametrize(
    ("env_id", "mean"), [("shiftrl/Highway-expressway-v0", 30.0), ("shiftrl/Highway-cityway-v0", 20.0)]
)
def test_registered_ids(env_id: str, mean: float) -> None:
    env = gym.make(env_id, config=SMALL)
    obs, info = env.reset(seed=0)
    assert obs.shape == (5, 5) and obs.dtype == np.float32
    assert isinstance(env.unwrapped, SpeedShiftHighwayEnv)
    assert env.unwrapped.config["other_speed_mean"] == mean
    assert env.unwrapped.config["vehicles_count"] == 10
    assert isinstance(env.action_space, gym.spaces.Discrete) and env.action_space.n == 5
    _, _, _, _, info = env.step(1)
    assert isinstance(info["crashed"], bool) and info["collision"] == info["crashed"]
    env.close()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_same_seed_same_scene_except_speeds(seed: int) -> None:
    fast = SpeedShiftHighwayEnv("expressway", SMALL)
    slow = SpeedShiftHighwayEnv("cityway", SMALL)
    obs_fast, _ = fast.reset(seed=seed)
    obs_slow, _ = slow.reset(seed=seed)
    assert _scene(fast) == _scene(slow)
    # Both domains consumed the generator identically: the next draw is the same.
    assert fast.np_random.random() == slow.np_random.random()
    assert fast.vehicle.speed == slow.vehicle.speed == 25.0
    v_fast = np.array([v.speed for v in fast.road.vehicles[1:]])
    v_slow = np.array([v.speed for v in slow.road.vehicles[1:]])
    # Same standard normals: speeds differ by exactly the mean shift (nothing is clipped at 2 m/s std).
    np.testing.assert_allclose(v_fast - v_slow, 10.0, rtol=0, atol=1e-9)
    assert [v.target_speed for v in fast.road.vehicles[1:]] == list(v_fast)
    # Same vehicles observed at the same places; only the relative longitudinal speeds differ.
    np.testing.assert_array_equal(obs_fast[:, :3], obs_slow[:, :3])
    present = obs_fast[1:, 0] > 0
    assert present.any() and np.all(obs_fast[1:, 3][present] > obs_slow[1:, 3][present])


def test_mean_speeds_match_configured_means() -> None:
    speeds: dict[str, list[float]] = {"expressway": [], "cityway": []}
    for domain, out in speeds.items():
        env = SpeedShiftHighwayEnv(domain)
        for seed in range(8):
            env.reset(seed=seed)
            out.extend(v.speed for v in env.road.vehicles[1:])
    for domain, out in speeds.items():
        s = np.array(out)  # 160 draws: standard error of the mean 2 / sqrt(160) ≈ 0.16
        assert abs(s.mean() - DOMAINS[domain]["other_speed_mean"]) < 0.6, (domain, s.mean())
        assert 1.5 < s.std() < 2.5, (domain, s.std())
    assert np.mean(speeds["expressway"]) - np.mean(speeds["cityway"]) == pytest.approx(10.0, abs=1e-9)


def test_speeds_are_clipped_and_configurable() -> None:
    env = SpeedShiftHighwayEnv(
        "cityway", {"other_speed_mean": 22.0, "other_speed_std": 10.0, "other_speed_clip": (18.0, 25.0)}
    )
    env.reset(seed=0)
    s = np.array([v.speed for v in env.road.vehicles[1:]])
    assert s.min() >= 18.0 and s.max() <= 25.0
    assert np.any(s == 18.0) and np.any(s == 25.0)


def test_road_limit_raised_so_idm_is_not_capped() -> None:
    env = SpeedShiftHighwayEnv("expressway", SMALL)
    env.reset(seed=0)
    lanes = [lane for tos in env.road.network.graph.values() for ids in tos.values() for lane in ids]
    assert len(lanes) == 3 and all(lane.speed_limit == 40.0 for lane in lanes)
    v = next(v for v in env.road.vehicles if isinstance(v, IDMVehicle))
    v.speed, v.target_speed = 32.0, 34.0
    # Free road: positive acceleration towards 34 m/s (a 30 m/s lane limit would make it brake).
    assert v.acceleration(ego_vehicle=v, front_vehicle=None) > 0


def test_same_seed_same_trajectory() -> None:
    a = SpeedShiftHighwayEnv("cityway", SMALL)
    b = SpeedShiftHighwayEnv("cityway", SMALL)
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    np.testing.assert_array_equal(oa, ob)
    for t in range(30):
        ra, rb = a.step(t % 5), b.step(t % 5)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
        if ra[2] or ra[3]:
            break


def test_crash_sets_info_and_terminates() -> None:
    env = SpeedShiftHighwayEnv("cityway", SMALL)
    env.reset(seed=0)
    ego = env.vehicle
    blocker = env.road.vehicles[1]
    # A stopped car 10 m ahead in the ego's lane; the ego (25 m/s) covers 5 m per step.
    blocker.position = ego.position + np.array([10.0, 0.0])
    blocker.heading = ego.heading
    blocker.speed = blocker.target_speed = 0.0
    blocker.lane_index = blocker.target_lane_index = ego.lane_index
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(1)  # IDLE
        if terminated:
            break
    assert terminated and not truncated
    assert info["crashed"] is True and info["collision"] is True


def test_continuous_action_supported() -> None:
    env = SpeedShiftHighwayEnv("expressway", {**SMALL, "action": {"type": "ContinuousAction"}})
    obs, _ = env.reset(seed=0)
    assert isinstance(env.action_space, gym.spaces.Box) and env.action_space.shape == (2,)
    for _ in range(5):
        obs, reward, _, _, info = env.step(np.array([0.5, 0.0], dtype=np.float32))
    assert obs.shape == (5, 5) and np.isfinite(reward) and "crashed" in info


@pytest.mark.parametrize(
    ("domain", "extra"),
    [
        ("expressway", {}),
        ("cityway", {}),
        ("cityway", {"action": {"type": "ContinuousAction"}}),
        (
            "cityway",
            {
                "observation": {
                    "type": "Kinematics",
                    "vehicles_count": 8,
                    "features": ["presence", "x", "y", "vx", "vy", "cos_h", "sin_h", "cos_d"],
                    "order": "shuffled",
                    "see_behind": True,
                }
            },
        ),
        ("expressway", {"observation": {"type": "Kinematics", "absolute": True, "normalize": False}}),
    ],
)
def test_fast_observation_is_identical(domain: str, extra: dict[str, Any]) -> None:
    fast = SpeedShiftHighwayEnv(domain, {**extra, "fast_observation": True})
    stock = SpeedShiftHighwayEnv(domain, {**extra, "fast_observation": False})
    assert type(fast.observation_type) is FastKinematicObservation
    assert type(stock.observation_type) is KinematicObservation
    assert fast.observation_space == stock.observation_space
    rng = np.random.default_rng(0)
    of, _ = fast.reset(seed=1)
    os_, _ = stock.reset(seed=1)
    n_steps = 60 if extra else 120
    for _ in range(n_steps):
        assert of.dtype == os_.dtype == np.float32
        np.testing.assert_array_equal(of, os_)
        action = fast.action_space.sample() if not isinstance(fast.action_space, gym.spaces.Discrete) else None
        if action is None:
            action = int(rng.integers(5))
        else:
            action = rng.uniform(-1, 1, size=2).astype(np.float32)
        of, rf, tf, uf, _ = fast.step(action)
        os_, rs, ts, us, _ = stock.step(action)
        assert (rf, tf, uf) == (rs, ts, us)
        if tf or uf:
            of, _ = fast.reset()
            os_, _ = stock.reset()
    np.testing.assert_array_equal(of, os_)


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ({"other_speed_clip": (10.0, 45.0)}, "road_speed_limit"),
        ({"road_speed_limit": 45.0, "other_speed_clip": (10.0, 45.0)}, "MAX_SPEED"),
        ({"other_speed_std": -1.0}, "other_speed_std"),
        ({"other_speed_mean": float("nan")}, "finite"),
        ({"other_speed_mean": 50.0}, "outside"),
        ({"other_speed_clip": (30.0, 20.0)}, "min <= max"),
        ({"other_speed_clip": 20.0}, r"\(min, max\)"),
        ({"reference_speed": 0.0}, "reference_speed"),
        ({"lanes_count": 0}, "lanes_count"),
    ],
)
def test_bad_config_raises(override: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SpeedShiftHighwayEnv("cityway", override)


def test_bad_domain_and_types_raise() -> None:
    with pytest.raises(ValueError, match="unknown domain 'motorway'"):
        SpeedShiftHighwayEnv("motorway")
    with pytest.raises(TypeError, match="fast_observation"):
        SpeedShiftHighwayEnv("cityway", {"fast_observation": 1})
    with pytest.raises(TypeError, match="two numbers"):
        SpeedShiftHighwayEnv("cityway", {"other_speed_clip": ("10", 40.0)})
    with pytest.raises(TypeError, match="other_speed_std"):
        SpeedShiftHighwayEnv("cityway", {"other_speed_std": "2"})


# --- kinematics_features -------------------------------------------------------------------------------------


def _row(x_m: float, y_m: float, vx: float, y_scale: float = 12.0) -> list[float]:
    """One normalised Kinematics row (presence, x, y, vx, vy) from metres and m/s."""
    return [1.0, x_m / 200.0, y_m / y_scale, vx / 80.0, 0.0]


def test_kinematics_features_hand_computed() -> None:
    obs = np.zeros((2, 5, 5))
    # Scene 0: ego in lane 1 (y = 4 m) at 25 m/s.
    obs[0, 0] = [1.0, 1.0, 4.0 / 12.0, 25.0 / 80.0, 0.0]
    obs[0, 1] = _row(25.0, 0.0, -5.0)  # lane 1, 25 m ahead, 5 m/s slower
    obs[0, 2] = _row(12.5, 4.0, 2.5)  # lane 2, 12.5 m ahead, 2.5 m/s faster
    obs[0, 3] = _row(50.0, 4.0, -10.0)  # lane 2, farther: not the nearest
    obs[0, 4] = _row(-25.0, -4.0, 0.0)  # lane 0, behind: ignored, lane 0 reads free
    # Scene 1: ego in lane 0 at 20 m/s; one car alongside in lane 1; two padding rows.
    obs[1, 0] = [1.0, 1.0, 0.0, 20.0 / 80.0, 0.0]
    obs[1, 1] = _row(-3.125, 4.0, 0.0)  # rear bumper ahead of the ego's: overlapping
    obs[1, 2] = _row(100.0, 8.0, 1.25)  # lane 2, 100 m ahead
    feats = kinematics_features(obs.astype(np.float32))
    expected = np.array(
        [
            [1.0, 25.0, NO_VEHICLE_GAP, 0.0, 20.0, -5.0, 7.5, 2.5],
            [0.0, 20.0, NO_VEHICLE_GAP, 0.0, -8.125, 0.0, 95.0, 1.25],
        ],
        dtype=np.float32,
    )
    assert feats.dtype == np.float32 and feats.shape == (2, 8)
    np.testing.assert_allclose(feats, expected, rtol=0, atol=1e-5)
    assert kinematics_feature_names() == (
        "ego_lane",
        "ego_speed",
        "gap_lane0",
        "rel_speed_lane0",
        "gap_lane1",
        "rel_speed_lane1",
        "gap_lane2",
        "rel_speed_lane2",
    )


def test_kinematics_features_match_the_simulator() -> None:
    env = SpeedShiftHighwayEnv("cityway")
    checked = 0
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        for _ in range(3):
            obs, _, terminated, truncated, _ = env.step(1)
        if terminated or truncated:
            continue
        f = kinematics_features(obs[None])[0]
        ego = env.vehicle
        assert f[0] == ego.lane_index[2]
        assert f[1] == pytest.approx(ego.speed * np.cos(ego.heading), abs=1e-3)
        front, _ = env.road.neighbour_vehicles(ego, ego.lane_index)
        observed = env.road.close_objects_to(ego, env.PERCEPTION_DISTANCE, count=4, see_behind=False)
        if front is not None and front in observed:
            lane = ego.lane_index[2]
            assert f[2 + 2 * lane] == pytest.approx(front.position[0] - ego.position[0] - 5.0, abs=1e-2)
            assert f[3 + 2 * lane] == pytest.approx(front.velocity[0] - ego.velocity[0], abs=1e-2)
            checked += 1
    assert checked >= 2


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float32, (3, 5, 5), elements=st.floats(-1.0, 1.0, width=32)),
    st.permutations(range(4)),
)
def test_kinematics_features_properties(obs: np.ndarray, perm: list[int]) -> None:
    obs = obs.copy()
    obs[..., 0] = np.round(np.abs(obs[..., 0]))  # presence in {0, 1}
    f = kinematics_features(obs)
    assert f.shape == (3, 8) and np.isfinite(f).all()
    assert set(np.unique(f[:, 0])) <= {0.0, 1.0, 2.0}
    gaps = f[:, 2::2]
    assert np.all(gaps <= NO_VEHICLE_GAP) and np.all(gaps >= -2 * 5.0)
    # The order of the other vehicles' rows does not matter for the gaps (nearest is order-free).
    shuffled = obs.copy()
    shuffled[:, 1:] = obs[:, 1:][:, perm]
    np.testing.assert_array_equal(kinematics_features(shuffled)[:, :2], f[:, :2])
    np.testing.assert_array_equal(kinematics_features(shuffled)[:, 2::2], gaps)


def test_kinematics_features_bad_input() -> None:
    with pytest.raises(ValueError, match=r"shape \(N, V, 5\), got \(5, 5\)"):
        kinematics_features(np.zeros((5, 5)))
    bad = np.zeros((2, 5, 5))
    bad[1, 3, 2] = np.nan
    with pytest.raises(ValueError, match=r"observations\[1, 3, 2\]"):
        kinematics_features(bad)
    with pytest.raises(ValueError, match="lanes_count"):
        kinematics_features(np.zeros((1, 5, 5)), lanes_count=0)
