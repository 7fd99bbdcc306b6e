"""The fast highway simulation (FastRoad, FastRoadNetwork, FastIDMVehicle) is bit-identical to highway-env's stock code.

Run records are compared byte for byte with the committed ones (made with the stock simulation), so "close" is not
good enough: every comparison here is exact (bytes of float arrays, ``repr`` of scalars, identity of chosen
neighbours).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from highway_env.road.lane import CircularLane, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle

from shiftrl.envs.highway import (
    FastIDMVehicle,
    FastRoad,
    FastRoadNetwork,
    SpeedShiftHighwayEnv,
    _norm,
    exact_clip,
)

# 10 s episodes (50 steps) give several episodes per case at a small cost; 20 vehicles (the default) keep the
# neighbour search as busy as in the experiments.
SHORT = {"duration": 10}
CONTINUOUS = {"action": {"type": "ContinuousAction"}}


def _state(env: SpeedShiftHighwayEnv) -> list[tuple[Any, ...]]:
    """Every vehicle's full dynamic state, as exact bytes / reprs."""
    return [
        (
            type(v).__mro__[1].__name__ if type(v) is FastIDMVehicle else type(v).__name__,
            v.position.tobytes(),
            repr(v.heading),
            repr(v.speed),
            v.lane_index,
            getattr(v, "target_lane_index", None),
            repr(getattr(v, "target_speed", None)),
            repr(getattr(v, "timer", None)),
            repr(getattr(v, "DELTA", None)),
            v.crashed,
            repr(v.action),
        )
        for v in env.road.vehicles
    ]


def _same_info(a: dict[str, Any], b: dict[str, Any], *, at_reset: bool) -> None:
    if at_reset:  # reset's info holds an unseeded action_space.sample(), different in any two env instances
        a, b = {k: v for k, v in a.items() if k != "action"}, {k: v for k, v in b.items() if k != "action"}
    assert repr(a) == repr(b)
    assert a["crashed"] is b["crashed"] and a["collision"] is b["collision"]
    assert np.float64(a["speed"]).tobytes() == np.float64(b["speed"]).tobytes()


@pytest.mark.parametrize("domain", ["cityway", "expressway"])
@pytest.mark.parametrize("action_config", [{}, CONTINUOUS], ids=["discrete", "continuous"])
def test_fast_simulation_is_bit_identical(domain: str, action_config: dict[str, Any]) -> None:
    fast = SpeedShiftHighwayEnv(domain, {**SHORT, **action_config, "fast_simulation": True})
    stock_config = {**SHORT, **action_config, "fast_simulation": False, "fast_observation": False}
    stock = SpeedShiftHighwayEnv(domain, stock_config)  # highway-env's code all the way, pandas observation too
    rng = np.random.default_rng(3)
    obs_f, info_f = fast.reset(seed=11)
    obs_s, info_s = stock.reset(seed=11)
    # The fast path is really taken, and the stock path really is highway-env's.
    assert type(fast.road) is FastRoad and type(fast.road.network) is FastRoadNetwork
    assert type(stock.road) is Road and type(stock.road.network) is RoadNetwork
    assert all(type(v) is FastIDMVehicle for v in fast.road.vehicles[1:])
    assert all(type(v) is IDMVehicle for v in stock.road.vehicles[1:])
    episodes = crashes = 0
    at_reset = True
    for _ in range(220):
        assert obs_f.dtype == obs_s.dtype and obs_f.tobytes() == obs_s.tobytes()
        _same_info(info_f, info_s, at_reset=at_reset)
        assert _state(fast) == _state(stock)
        if action_config:
            action: Any = rng.uniform(-1, 1, size=2).astype(np.float32)
        else:
            action = int(rng.integers(5))
        obs_f, rew_f, term_f, trunc_f, info_f = fast.step(action)
        obs_s, rew_s, term_s, trunc_s, info_s = stock.step(action)
        assert type(rew_f) is type(rew_s) and np.float64(rew_f).tobytes() == np.float64(rew_s).tobytes()
        assert (term_f, trunc_f) == (term_s, trunc_s)
        at_reset = False
        if term_f or trunc_f:
            episodes += 1
            crashes += bool(term_f)
            _same_info(info_f, info_s, at_reset=False)
            obs_f, info_f = fast.reset()
            obs_s, info_s = stock.reset()
            at_reset = True
    assert obs_f.tobytes() == obs_s.tobytes()
    assert episodes >= 3  # several episodes, i.e. several resets of the shared generator stream
    if not action_config:
        assert crashes >= 1  # random discrete driving crashes: the collision handling is exercised too


def test_fast_simulation_chooses_the_same_neighbours_mid_episode() -> None:
    """The per-act coordinate frame gives the stock neighbours for every vehicle and lane, also for a stranger."""
    env = SpeedShiftHighwayEnv("cityway", {"fast_simulation": True})
    env.reset(seed=5)
    for _ in range(15):
        env.step(1)
    road = env.road
    stranger = IDMVehicle(road, road.vehicles[3].position + np.array([7.5, 0.5]), speed=20.0)
    queries = [(v, lane) for v in [*road.vehicles, stranger] for lane in [None, *road.network.lanes_dict()]]
    stock = [Road.neighbour_vehicles(road, v, lane) for v, lane in queries]
    assert road.neighbour_vehicles(road.vehicles[0]) == stock[0]  # outside act(): the stock method itself
    seen: list[Any] = []
    original = type(road).neighbour_vehicles

    def record_during_act(self: FastRoad, vehicle: Any, lane_index: Any = None) -> Any:
        if not seen:  # once, inside the first act() call: the cached frame is live
            assert self._frame is not None
            seen.extend(original(self, v, lane) for v, lane in queries)
        return original(self, vehicle, lane_index)

    try:
        FastRoad.neighbour_vehicles = record_during_act  # type: ignore[method-assign]
        road.act()
    finally:
        FastRoad.neighbour_vehicles = original  # type: ignore[method-assign]
    assert road._frame is None  # the frame never outlives act()
    assert len(seen) == len(stock) and all(a[0] is b[0] and a[1] is b[1] for a, b in zip(seen, stock, strict=True))
    assert any(front is not None for front, _ in stock) and any(rear is not None for _, rear in stock)


@pytest.mark.parametrize(
    "position", [(0.0, 0.0), (-0.0, 2.0), (120.5, 5.99), (50.0, 6.0), (1e4 + 3, 12.0), (-7.0, -3.0), (30.0, 4.0)]
)
@pytest.mark.parametrize("heading", [None, 0.0, -0.0, 0.3, -3.5, 7.0, np.float64(1e-17)])
def test_closest_lane_index_matches_stock(position: tuple[float, float], heading: float | None) -> None:
    fast = RoadNetwork.straight_road_network(3, net=FastRoadNetwork()).freeze()
    stock = RoadNetwork.straight_road_network(3)
    p = np.array(position)
    assert fast.get_closest_lane_index(p, heading) == stock.get_closest_lane_index(p, heading)


def test_fast_road_network_rejects_lanes_without_exact_shortcuts() -> None:
    with pytest.raises(ValueError, match="axis-aligned"):
        RoadNetwork.straight_road_network(2, angle=0.3, net=FastRoadNetwork()).freeze()
    curved = FastRoadNetwork()
    curved.add_lane("a", "b", CircularLane(np.zeros(2), 10.0, 0.0, 1.0))
    with pytest.raises(TypeError, match="CircularLane"):
        curved.freeze()
    skew = FastRoadNetwork()
    skew.add_lane("a", "b", StraightLane([0.0, 0.0], [10.0, 0.0]))
    skew.add_lane("a", "b", StraightLane([0.0, 4.0], [-10.0, 4.0]))
    with pytest.raises(ValueError, match="one heading"):
        skew.freeze()


def test_exact_clip_matches_numpy_bit_for_bit() -> None:
    specials = [-0.0, 0.0, 1.0, -1.0, 0.5, -0.5, 2.0, -2.0, np.pi / 3, -np.pi / 3, np.inf, -np.inf, np.nan, 5e-324]
    bounds = [(0, 1), (-1, 1), (-np.pi / 4, np.pi / 4), (0, 40.0), (-6.0, 6.0)]
    for x in specials + [np.float64(v) for v in specials]:
        for low, high in bounds:
            got, want = exact_clip(x, low, high), np.clip(x, low, high)
            assert type(got) is float
            assert np.float64(got).tobytes() == np.float64(want).tobytes(), (x, low, high)


def test_neighbour_ties_and_lane_edges_match_stock() -> None:
    """Hand-placed scene: equal longitudinal positions (stock keeps the *last* front, the *first* rear among ties)
    and vehicles exactly on / just beyond the on_lane margins (|lat| <= 3 m, -5 m <= s < length + 5 m)."""
    network = RoadNetwork.straight_road_network(3, net=FastRoadNetwork()).freeze()
    road = FastRoad(network=network)
    length = float(network.get_lane(("0", "1", 0)).length)
    spots = [
        (10.0, 0.0), (20.0, 0.0), (20.0, 0.5), (0.0, 0.0), (0.0, -0.5), (25.0, 3.0), (-2.0, -3.0),
        (12.0, np.nextafter(3.0, 4.0)), (-5.0, 4.0), (np.nextafter(-5.0, -6.0), 8.0), (length + 5.0, 8.0),
        (length + 4.0, 8.0), (20.0, 4.0), (20.0, 8.0), (10.0, 4.0),
    ]  # fmt: skip
    road.vehicles = [IDMVehicle(road, np.array(p), speed=20.0) for p in spots]
    queries = [(v, lane) for v in road.vehicles for lane in [None, *network.lanes_dict()]]
    stock = [Road.neighbour_vehicles(road, v, lane) for v, lane in queries]
    road._begin_frame()
    try:
        fast = [road.neighbour_vehicles(v, lane) for v, lane in queries]
    finally:
        road._end_frame()
    assert all(a[0] is b[0] and a[1] is b[1] for a, b in zip(fast, stock, strict=True))
    # The scene really exercises ties: vehicle 0's front on its lane is one of the two at x = 20 (the last one).
    assert stock[0][0] is road.vehicles[2] and stock[0][1] is road.vehicles[3]


def test_close_objects_to_matches_stock_also_at_the_perception_boundary() -> None:
    env = SpeedShiftHighwayEnv("expressway", {"fast_simulation": True})
    env.reset(seed=2)
    for _ in range(5):
        env.step(3)
    road = env.road
    ego = road.vehicles[0]
    # Exactly at, just inside and just beyond the 200 m perception distance: the guard band defers to numpy.
    for dx in (200.0, np.nextafter(200.0, 0.0), np.nextafter(200.0, 300.0), -200.0):
        road.vehicles.append(IDMVehicle(road, ego.position + np.array([dx, 0.0]), speed=20.0))
    road.vehicles.append(IDMVehicle(road, ego.position + np.array([120.0, 160.0]), speed=20.0))  # 3-4-5: 200 m
    distance = env.PERCEPTION_DISTANCE
    for v in road.vehicles:
        for see_behind in (True, False):
            for sort in (True, False):
                for count in (None, 4):
                    fast = road.close_objects_to(v, distance, count=count, see_behind=see_behind, sort=sort)
                    stock = Road.close_objects_to(road, v, distance, count=count, see_behind=see_behind, sort=sort)
                    assert len(fast) == len(stock) and all(a is b for a, b in zip(fast, stock, strict=True))
    near = road.close_objects_to(ego, distance, see_behind=True, sort=False)
    assert road.vehicles[-5] not in near and road.vehicles[-4] in near and road.vehicles[-3] not in near


def test_norm_stand_in_compares_like_numpy() -> None:
    rng = np.random.default_rng(0)
    cases = [(np.array([x, y]), np.array([0.0, 0.0])) for x, y in rng.uniform(-300, 300, size=(200, 2))]
    cases += [(np.array([200.0, 0.0]), np.zeros(2)), (np.array([120.0, 160.0]), np.zeros(2))]
    cases += [(np.array([np.nan, 0.0]), np.zeros(2)), (np.array([np.inf, 0.0]), np.zeros(2))]
    for a, b in cases:
        for t in (200.0, 150.0, float(np.linalg.norm(a - b))):
            n = _norm(a, b, t)
            assert (n < t) == (np.linalg.norm(a - b) < t) and (n > t) == (np.linalg.norm(a - b) > t)
