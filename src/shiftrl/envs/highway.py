"""The highway pair of paper §5.2: an "expressway" source and a "city way" target that differ only in traffic speed.

Both domains are one class, :class:`SpeedShiftHighwayEnv`, built on highway-env's fast highway variant
(``highway-fast-v0``: 3 lanes, 20 other vehicles, 5 Hz simulation) run at a 5 Hz policy frequency. The other
vehicles' initial *and* target speeds are drawn from ``Normal(other_speed_mean, other_speed_std)`` clipped to
``other_speed_clip``; the expressway uses a mean of 30 m/s, the city way 20 m/s (:data:`DOMAINS`).

Three highway-env 1.12 behaviours would silently break that shift; the class handles each:

* Other vehicles' speeds are normally drawn as 0.7–0.8 × the lane speed limit. We place vehicles with one fixed
  ``reference_speed`` and then overwrite their speeds with the domain's draw.
* IDM clips every target speed to the lane's speed limit (30 m/s by default), which would cap the expressway's
  traffic. The road is built with ``road_speed_limit`` (default 40 m/s = ``Vehicle.MAX_SPEED``), and the config
  is rejected if ``other_speed_clip`` exceeds it.
* Spawn spacing is ``12 m + 1 s × speed`` of the speed used at creation, so domain speeds at creation would make
  the expressway sparser. Placing at ``reference_speed`` in both domains keeps the layouts identical.

The speeds are drawn *after* placement as one vector of standard normals from the environment's generator, so
both domains consume the generator identically: with the same seed the expressway and the city way start from the
same scene (positions, lanes, headings, IDM parameters), and only the speeds differ, by exactly the mean shift
(unless clipped). The shift is therefore a pure dynamics shift, as the paper requires.

The module also gives the graph's embedding features for Kinematics observations (:func:`kinematics_features`)
and a faster, output-identical Kinematics observation (``config["fast_observation"]``).

``config["fast_simulation"]`` (default on) runs the traffic through :class:`FastRoad`, :class:`FastRoadNetwork` and
:class:`FastIDMVehicle`: highway-env's own algorithms with the O(n²) neighbour search, the per-lane closest-lane
search and numpy's scalar ``np.clip`` replaced by versions doing the same float64 operations, so every observation,
reward and info is bit-identical to the stock code (``tests/test_highway_fast_sim.py``) at a fraction of the cost.
Those shortcuts are exact only for straight axis-aligned lanes, which :meth:`FastRoadNetwork.freeze` asserts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from highway_env import utils
from highway_env.envs.common.observation import KinematicObservation
from highway_env.envs.highway_env import HighwayEnvFast
from highway_env.road.lane import AbstractLane, StraightLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.utils import near_split
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject

__all__ = [
    "DOMAINS",
    "NO_VEHICLE_GAP",
    "FastIDMVehicle",
    "FastKinematicObservation",
    "FastRoad",
    "FastRoadNetwork",
    "SpeedShiftHighwayEnv",
    "kinematics_feature_names",
    "kinematics_features",
]

DOMAINS: dict[str, dict[str, Any]] = {
    "expressway": {"other_speed_mean": 30.0, "other_speed_std": 2.0},
    "cityway": {"other_speed_mean": 20.0, "other_speed_std": 2.0},
}
"""Config overrides of each domain (paper §5.2, Figure 3b): source ``expressway``, target ``cityway``."""

_EGO_INITIAL_SPEED = 25.0
"""highway-env's hard-coded ego initial speed [m/s] (kept: it is the same in both domains)."""


_ROW_FEATURES = ("presence", "x", "y", "vx", "vy")
"""The ``Vehicle.to_dict`` entries :func:`_kinematic_rows` computes directly (the Kinematics default)."""


def _kinematic_rows_apply(features: Sequence[str], vehicles: Sequence[Any]) -> bool:
    return all(f in _ROW_FEATURES for f in features) and all(
        type(v).to_dict is Vehicle.to_dict and _stock_direction(v) for v in vehicles
    )


def _kinematic_rows(features: Sequence[str], vehicles: Sequence[Vehicle], *, relative: bool) -> np.ndarray:
    """The ``[d[f] for f in features]`` rows of ``Vehicle.to_dict`` (first vehicle absolute, the others relative to
    it unless ``relative`` is False), without building three dicts and a dozen arrays per vehicle.

    Same float64 operations: ``x, y = position``, ``vx, vy = speed * [np.cos(h), np.sin(h)]``, minus the
    origin's values.
    """
    rows = []
    for v in vehicles:
        h, speed, p = v.heading, v.speed, v.position
        rows.append((1.0, p[0], p[1], speed * np.cos(h), speed * np.sin(h)))
    if relative and len(rows) > 1:
        _, ox, oy, ovx, ovy = rows[0]
        rows[1:] = [(pr, x - ox, y - oy, vx - ovx, vy - ovy) for pr, x, y, vx, vy in rows[1:]]
    columns = [_ROW_FEATURES.index(f) for f in features]
    return np.array([[row[j] for j in columns] for row in rows], dtype=np.float64)


class FastKinematicObservation(KinematicObservation):  # type: ignore[misc]
    """highway-env's ``Kinematics`` observation without pandas: the same numbers, about 2–3× cheaper.

    The stock :meth:`KinematicObservation.observe` builds a ``DataFrame`` per step and normalises it column by
    column, which costs more than the traffic simulation itself. This subclass gathers the very same per-vehicle
    dicts (``Vehicle.to_dict``, the same neighbour search and order) into a float64 array and applies the same
    float64 operations in the same order (``utils.lmap``, clip, zero rows, optional shuffle with the env's
    generator, cast to float32), so its output is bit-identical (``tests/test_highway_env.py`` checks that).
    """

    features_range: dict[str, list[float]] | None

    def observe(self) -> np.ndarray:
        if not self.env.road:
            empty: np.ndarray = super().observe()  # the stock empty observation (float64 zeros), kept as is
            return empty
        ego = self.observer_vehicle
        close = self.env.road.close_objects_to(
            ego,
            self.env.PERCEPTION_DISTANCE,
            count=self.vehicles_count - 1,
            see_behind=self.see_behind,
            sort=self.order == "sorted",
            vehicles_only=not self.include_obstacles,
        )
        observed = [ego, *close[-self.vehicles_count + 1 :]] if close else [ego]
        if isinstance(self.env.road, FastRoad) and _kinematic_rows_apply(self.features, observed):
            table = _kinematic_rows(self.features, observed, relative=not self.absolute)
        else:
            records = [ego.to_dict()]
            if close:
                origin = ego if not self.absolute else None
                records += [v.to_dict(origin, observe_intentions=self.observe_intentions) for v in observed[1:]]
            # (rows, F) float64, the dtype pandas' DataFrame.values yields for these int/float columns.
            table = np.array([[d[f] for f in self.features] for d in records], dtype=np.float64)
        if self.normalize:
            table = self._normalize_array(table)
        if table.shape[0] < self.vehicles_count:
            pad = np.zeros((self.vehicles_count - table.shape[0], len(self.features)))
            table = np.concatenate([table, pad], axis=0)
        if self.order == "shuffled":
            self.env.np_random.shuffle(table[1:])
        return table.astype(self.space().dtype)

    def _normalize_array(self, table: np.ndarray) -> np.ndarray:
        """:meth:`KinematicObservation.normalize_obs` on an array: same lazy ranges, same ops, same order."""
        if not self.features_range:
            side_lanes = self.env.road.network.all_side_lanes(self.observer_vehicle.lane_index)
            self.features_range = {
                "x": [-5.0 * Vehicle.MAX_SPEED, 5.0 * Vehicle.MAX_SPEED],
                "y": [
                    -AbstractLane.DEFAULT_WIDTH * len(side_lanes),
                    AbstractLane.DEFAULT_WIDTH * len(side_lanes),
                ],
                "vx": [-2 * Vehicle.MAX_SPEED, 2 * Vehicle.MAX_SPEED],
                "vy": [-2 * Vehicle.MAX_SPEED, 2 * Vehicle.MAX_SPEED],
            }
        for feature, f_range in self.features_range.items():
            if feature in self.features:
                j = self.features.index(feature)
                col = utils.lmap(table[:, j], [f_range[0], f_range[1]], [-1, 1])
                if self.clip:
                    col = np.clip(col, -1, 1)
                table[:, j] = col
        return table


def exact_clip(x: float, low: float, high: float) -> float:
    """``float(np.clip(x, low, high))`` for one scalar, bit for bit, without numpy's ~2 µs dispatch per call.

    numpy 2's scalar clip keeps ``x`` unless it lies strictly outside ``[low, high]``, so ``x = -0.0`` with
    ``low = 0`` stays ``-0.0`` and NaN stays NaN; these two comparisons do the same
    (``tests/test_highway_env.py`` checks signed zeros, infinities and NaN against ``np.clip``).
    """
    if x < low:
        return float(low)
    if x > high:
        return float(high)
    return float(x)


class FastRoadNetwork(RoadNetwork):  # type: ignore[misc]
    """A road network of straight, axis-aligned lanes with an exact, loop-free ``get_closest_lane_index``.

    Every vehicle asks for its closest lane after each frame (``Vehicle.on_state_update``). The stock method
    calls ``distance_with_heading`` per lane (a ``local_coordinates`` with two ``np.dot`` each). Here the lane
    constants are read once and the same float64 operations run on plain floats. That is exact because each lane's
    ``direction`` and ``direction_lateral`` hold only 0 and ±1: every product in the stock dot products is exact,
    so the dot product's summation order (BLAS, FMA) cannot change its value. :meth:`freeze` asserts that.
    """

    _lanes: list[tuple[LaneIndex, float, float, float, float, float, float, float]] | None = None
    _axes: dict[int, tuple[float, float, float, float]] | None = None
    _heading: Any = None

    def freeze(self) -> FastRoadNetwork:
        """Check the lanes allow the exact shortcuts and cache their constants; call after the last ``add_lane``."""
        lanes = []
        headings = set()
        for _from, to_dict in self.graph.items():
            for _to, lane_list in to_dict.items():
                for _id, lane in enumerate(lane_list):
                    if type(lane) is not StraightLane:
                        raise TypeError(f"FastRoadNetwork: lane {(_from, _to, _id)} is a {type(lane).__name__}")
                    axes = np.concatenate([lane.direction, lane.direction_lateral])
                    if not np.all(np.isin(np.abs(axes), (0.0, 1.0))):
                        raise ValueError(f"FastRoadNetwork: lane {(_from, _to, _id)} is not axis-aligned")
                    (x0, y0), (dx, dy), (lx, ly) = lane.start, lane.direction, lane.direction_lateral
                    lanes.append(
                        (
                            (_from, _to, _id),
                            float(x0),
                            float(y0),
                            float(dx),
                            float(dy),
                            float(lx),
                            float(ly),
                            float(lane.length),
                        )
                    )
                    headings.add(float(lane.heading))
        if len(headings) != 1:
            raise ValueError(f"FastRoadNetwork: lanes must share one heading, got {sorted(headings)}")
        self._lanes = lanes
        self._axes = {id(self.get_lane(index)): (x0, y0, dx, dy) for index, x0, y0, dx, dy, *_ in lanes}
        # The stock local_angle subtracts the np.float64 lane heading; keep that type for the same remainder op.
        self._heading = self.get_lane(lanes[0][0]).heading
        return self

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> LaneIndex:
        lanes = self._lanes
        if lanes is None:
            return super().get_closest_lane_index(position, heading)
        px, py = float(position[0]), float(position[1])
        # ``distance_with_heading``'s angle term, the same for every lane as they share one heading.
        angle = None if heading is None else 1.0 * np.abs(utils.wrap_to_pi(heading - self._heading))
        best_index: LaneIndex | None = None
        best = math.inf
        for index, x0, y0, dx, dy, lx, ly, length in lanes:
            ox, oy = px - x0, py - y0
            s = ox * dx + oy * dy
            r = ox * lx + oy * ly
            # AbstractLane.distance(_with_heading): the same terms, added in the same order.
            d = abs(r) + max(s - length, 0) + max(0 - s, 0)
            if angle is not None:
                d = d + angle
            if d != d:  # np.argmin returns the first NaN
                return index
            if best_index is None or d < best:  # np.argmin: the first of equal minima
                best_index, best = index, d
        assert best_index is not None
        return best_index


def _lane_distance(ego: RoadObject, other: RoadObject) -> float:
    """``ego.lane_distance_to(other)`` on plain floats when ``ego.lane`` is a frozen :class:`FastRoadNetwork` lane.

    The stock method is the difference of two ``local_coordinates(...)[0]``, each a dot product with exact
    products (axis-aligned lane), so the same subtractions and products give the same value up to the sign of an
    exact zero, which none of the callers (comparisons, ``abs``, ``utils.not_zero``) can see.
    """
    road = ego.road
    network = road.network if road is not None else None
    if other and isinstance(network, FastRoadNetwork) and type(ego).lane_distance_to is RoadObject.lane_distance_to:
        axes = network._axes.get(id(ego.lane)) if network._axes is not None else None
        if axes is not None:
            x0, y0, dx, dy = axes
            po, pe = other.position, ego.position
            s_other = (float(po[0]) - x0) * dx + (float(po[1]) - y0) * dy
            return s_other - ((float(pe[0]) - x0) * dx + (float(pe[1]) - y0) * dy)
    distance: float = ego.lane_distance_to(other)
    return distance


def _stock_direction(v: RoadObject) -> bool:
    """Whether ``v.direction`` / ``v.velocity`` are highway-env's (``[cos h, sin h]``, ``speed * direction``)."""
    cls = type(v)
    return cls.direction is RoadObject.direction and cls.velocity in (RoadObject.velocity, Vehicle.velocity)


_RELATIVE_EPS = 1e-9
"""Relative guard band of the float Euclidean distance against ``np.linalg.norm`` (which may round differently,
e.g. by a fused multiply-add, but by far less than this): outside the band the comparison's outcome is certain."""


def _norm(a: np.ndarray, b: np.ndarray, threshold: float) -> float:
    """A stand-in for ``np.linalg.norm(a - b)`` that compares with ``threshold`` exactly as the numpy value does.

    The float Euclidean distance is used when it is clearly on one side of ``threshold``; within the guard band
    (or for non-finite input) the numpy value itself is returned.
    """
    dx, dy = float(a[0]) - float(b[0]), float(a[1]) - float(b[1])
    n = math.sqrt(dx * dx + dy * dy)
    if abs(n - threshold) > _RELATIVE_EPS * abs(threshold):  # False for NaN
        return n
    return float(np.linalg.norm(a - b))


class FastRoad(Road):  # type: ignore[misc]
    """A :class:`highway_env.road.road.Road` whose ``neighbour_vehicles`` reuses one frame's lane coordinates.

    In ``Road.act`` every vehicle asks for its front and rear neighbours on one to three lanes, and the stock method
    recomputes every other vehicle's lane coordinates for each question: O(n²) ``local_coordinates`` calls per frame,
    a third of the simulation time. No position changes during ``act`` (only actions, target lanes and timers do),
    so this class computes each lane's coordinates of all vehicles once per ``act`` (vectorised; exact for the
    axis-aligned lanes :class:`FastRoadNetwork` asserts) and runs the stock search loop over them, with the same
    comparisons in the same vehicle order, hence the same neighbours. Outside ``act`` it is the stock method.
    """

    _frame: dict[LaneIndex, tuple[list[float], list[tuple[RoadObject, float]]]] | None = None
    _positions: np.ndarray | None = None
    _slot: dict[int, int] | None = None

    def act(self) -> None:
        if self.objects or self.neighbour_vehicles_connected_lanes or not isinstance(self.network, FastRoadNetwork):
            super().act()
            return
        self._begin_frame()
        try:
            super().act()
        finally:
            self._end_frame()

    def _begin_frame(self) -> None:
        """Snapshot the positions; from now on until :meth:`_end_frame` no vehicle may move."""
        self._positions = np.array([v.position for v in self.vehicles], dtype=np.float64).reshape(-1, 2)
        self._slot = {id(v): i for i, v in enumerate(self.vehicles)}
        self._frame = {}

    def _end_frame(self) -> None:
        self._frame = self._positions = self._slot = self._directions = None

    _directions: dict[int, np.ndarray] | None = None

    def direction_of(self, v: RoadObject) -> np.ndarray:
        """``v.direction`` (a fresh ``[cos h, sin h]`` per call in highway-env), computed once per ``act`` frame.

        The headings do not change during ``act``; the cached array holds the very values the property returns.
        """
        slot = self._slot.get(id(v)) if self._slot is not None else None
        if slot is None or self.vehicles[slot] is not v or not _stock_direction(v):
            direction: np.ndarray = v.direction
            return direction
        if self._directions is None:
            self._directions = {}
        cached = self._directions.get(slot)
        if cached is None:
            cached = self._directions[slot] = np.array([np.cos(v.heading), np.sin(v.heading)])
        return cached

    def step(self, dt: float) -> None:
        """``Road.step`` without the calls that cannot do anything.

        ``RoadObject.handle_collisions`` returns at once unless one of the pair checks collisions (the fast variant:
        only the ego), and does nothing when its spherical pre-check finds the pair apart. Those pairs are skipped
        (the pre-check decided via :func:`_norm`); every other pair is handled in the stock order.
        """
        vehicles = self.vehicles
        stock_collisions = all(
            type(v).handle_collisions is RoadObject.handle_collisions
            and type(v)._is_colliding is RoadObject._is_colliding
            for v in vehicles
        )
        if self.objects or not stock_collisions:
            super().step(dt)
            return
        for vehicle in vehicles:
            vehicle.step(dt)
        n = len(vehicles)
        checkers = [j for j, v in enumerate(vehicles) if v.check_collisions]
        for i, vehicle in enumerate(vehicles):
            others = range(i + 1, n) if vehicle.check_collisions else [j for j in checkers if j > i]
            for j in others:
                other = vehicles[j]
                if not (vehicle.collidable and other.collidable):
                    continue
                # RoadObject._is_colliding's pre-check: far apart means no intersection and no effect at all.
                reach = (vehicle.diagonal + other.diagonal) / 2 + vehicle.speed * dt
                if _norm(other.position, vehicle.position, reach) > reach:
                    continue
                vehicle.handle_collisions(other, dt)

    def close_objects_to(
        self,
        vehicle: RoadObject,
        distance: float,
        count: int | None = None,
        see_behind: bool = True,
        sort: bool = True,
        vehicles_only: bool = False,
    ) -> list[RoadObject]:
        """``Road.close_objects_to``: the same filters, order and sort key, decided on floats (exactly, see
        :func:`_norm` and :func:`_lane_distance`)."""
        vehicles = [
            v
            for v in self.vehicles
            if v is not vehicle
            and _norm(v.position, vehicle.position, distance) < distance
            and (see_behind or -2 * vehicle.LENGTH < _lane_distance(vehicle, v))
        ]
        obstacles = [
            o
            for o in self.objects
            if np.linalg.norm(o.position - vehicle.position) < distance
            and -2 * vehicle.LENGTH < vehicle.lane_distance_to(o)
        ]
        objects_ = vehicles if vehicles_only else vehicles + obstacles
        if sort:
            objects_ = sorted(objects_, key=lambda o: abs(_lane_distance(vehicle, o)))
        if count is not None:
            objects_ = objects_[:count]
        return objects_

    def _lane_frame(self, lane_index: LaneIndex) -> tuple[list[float], list[tuple[RoadObject, float]]]:
        """Longitudinal coordinate of every vehicle on the lane, and the (vehicle, s) pairs ``on_lane`` accepts."""
        assert self._frame is not None and self._positions is not None
        frame = self._frame.get(lane_index)
        if frame is None:
            lane = self.network.get_lane(lane_index)
            delta = self._positions - lane.start  # as StraightLane.local_coordinates
            # Exact products (0, ±1 factors), so this equals np.dot(delta, direction) whatever its summation order.
            s = delta[:, 0] * lane.direction[0] + delta[:, 1] * lane.direction[1]
            lat = delta[:, 0] * lane.direction_lateral[0] + delta[:, 1] * lane.direction_lateral[1]
            # AbstractLane.on_lane(margin=1), StraightLane.width_at = width.
            on = (
                (np.abs(lat) <= lane.width / 2 + 1)
                & (-lane.VEHICLE_LENGTH <= s)
                & (s < lane.length + lane.VEHICLE_LENGTH)
            )
            s_list: list[float] = s.tolist()
            frame = (s_list, [(v, s_list[i]) for i, v in enumerate(self.vehicles) if on[i]])
            self._frame[lane_index] = frame
        return frame

    def neighbour_vehicles(
        self, vehicle: RoadObject, lane_index: LaneIndex | None = None
    ) -> tuple[RoadObject | None, RoadObject | None]:
        if self._frame is None:
            stock: tuple[RoadObject | None, RoadObject | None] = super().neighbour_vehicles(vehicle, lane_index)
            return stock
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        s_all, on_lane = self._lane_frame(lane_index)
        assert self._slot is not None
        slot = self._slot.get(id(vehicle))
        if slot is not None and self.vehicles[slot] is vehicle:
            s = s_all[slot]
        else:  # not one of the road's vehicles: the stock computation
            s = self.network.get_lane(lane_index).local_coordinates(vehicle.position)[0]
        s_front = s_rear = None
        v_front = v_rear = None
        for v, s_v in on_lane:  # the stock loop: same order, same comparisons
            if v is vehicle:
                continue
            if s <= s_v and (s_front is None or s_v <= s_front):
                s_front = s_v
                v_front = v
            if s_v < s and (s_rear is None or s_v > s_rear):
                s_rear = s_v
                v_rear = v
        return v_front, v_rear


class FastIDMVehicle(IDMVehicle):  # type: ignore[misc]
    """:class:`IDMVehicle` with numpy's scalar ``np.clip`` replaced by :func:`exact_clip`; otherwise stock.

    ``np.clip`` on one float costs ~2 µs of dispatch and is called five times per vehicle per frame. The
    transcendental functions (``np.arcsin``, ``np.arctan``, ``np.tan``, ``np.power``) and ``np.dot`` stay numpy
    calls on purpose: ``math``'s versions may round differently from numpy's SIMD ones.
    """

    def act(self, action: dict[str, Any] | str | None = None) -> None:
        if self.crashed:
            return
        command: dict[str, float] = {}
        self.follow_road()
        if self.enable_lane_change:
            self.change_lane_policy()
        command["steering"] = exact_clip(
            self.steering_control(self.target_lane_index), -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE
        )
        front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.lane_index)
        command["acceleration"] = self.acceleration(
            ego_vehicle=self, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle
        )
        if self.lane_index != self.target_lane_index:
            front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.target_lane_index)
            target_idm_acceleration = self.acceleration(
                ego_vehicle=self, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle
            )
            command["acceleration"] = min(command["acceleration"], target_idm_acceleration)
        command["acceleration"] = exact_clip(command["acceleration"], -self.ACC_MAX, self.ACC_MAX)
        Vehicle.act(self, command)  # as IDMVehicle.act: skip ControlledVehicle.act

    def acceleration(
        self, ego_vehicle: Any, front_vehicle: Vehicle | None = None, rear_vehicle: Vehicle | None = None
    ) -> float:
        if not ego_vehicle or not isinstance(ego_vehicle, Vehicle):
            return 0
        ego_target_speed = getattr(ego_vehicle, "target_speed", 0)
        if ego_vehicle.lane and ego_vehicle.lane.speed_limit is not None:
            ego_target_speed = exact_clip(ego_target_speed, 0, ego_vehicle.lane.speed_limit)
        acceleration = self.COMFORT_ACC_MAX * (
            1 - np.power(max(ego_vehicle.speed, 0) / abs(utils.not_zero(ego_target_speed)), self.DELTA)
        )
        if front_vehicle:
            d = _lane_distance(ego_vehicle, front_vehicle)
            acceleration -= self.COMFORT_ACC_MAX * np.power(
                self.desired_gap(ego_vehicle, front_vehicle) / utils.not_zero(d), 2
            )
        return acceleration  # type: ignore[no-any-return]  # np.float64, as the stock method returns

    def desired_gap(self, ego_vehicle: Vehicle, front_vehicle: Vehicle | None = None, projected: bool = True) -> float:
        road = self.road
        if not (projected and isinstance(road, FastRoad) and _stock_direction(ego_vehicle)):
            stock: float = super().desired_gap(ego_vehicle, front_vehicle, projected)
            return stock
        assert front_vehicle is not None
        d0 = self.DISTANCE_WANTED
        tau = self.TIME_WANTED
        ab = -self.COMFORT_ACC_MAX * self.COMFORT_ACC_MIN
        ego_direction = road.direction_of(ego_vehicle)
        if _stock_direction(front_vehicle):
            front_velocity = front_vehicle.speed * road.direction_of(front_vehicle)
        else:
            front_velocity = front_vehicle.velocity
        # The stock np.dot on the same two arrays (ego.velocity is speed * direction): its rounding is kept.
        dv = np.dot(ego_vehicle.speed * ego_direction - front_velocity, ego_direction)
        d_star = d0 + ego_vehicle.speed * tau + ego_vehicle.speed * dv / (2 * np.sqrt(ab))
        return d_star  # type: ignore[no-any-return]

    def step(self, dt: float) -> None:
        """``IDMVehicle.step`` + ``Vehicle.step`` with the position update on floats, written into the same array.

        ``position += speed * [cos, sin] * dt`` is elementwise in numpy, one product, product and sum per
        component, so the float version is bit-identical; the transcendental calls stay numpy's.
        """
        self.timer += dt
        self.clip_actions()
        delta_f = self.action["steering"]
        beta = np.arctan(1 / 2 * np.tan(delta_f))
        angle = self.heading + beta
        speed = self.speed
        position = self.position
        position[0] = position[0] + speed * np.cos(angle) * dt
        position[1] = position[1] + speed * np.sin(angle) * dt
        impact: np.ndarray | None = self.impact  # type: ignore[has-type]  # untyped in highway-env
        if impact is not None:  # as Vehicle.step
            self.position += impact
            self.crashed = True
            self.impact = None
        self.heading += self.speed * np.sin(beta) / (self.LENGTH / 2) * dt
        self.speed += self.action["acceleration"] * dt
        self.on_state_update()

    def steering_control(self, target_lane_index: LaneIndex) -> float:
        target_lane = self.road.network.get_lane(target_lane_index)
        lane_coords = target_lane.local_coordinates(self.position)
        lane_next_coords = lane_coords[0] + self.speed * self.TAU_PURSUIT
        lane_future_heading = target_lane.heading_at(lane_next_coords)
        lateral_speed_command = -self.KP_LATERAL * lane_coords[1]
        heading_command = np.arcsin(exact_clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1))
        heading_ref = lane_future_heading + exact_clip(heading_command, -np.pi / 4, np.pi / 4)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(exact_clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1))
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        return exact_clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE)


def _check_number(config: Mapping[str, Any], key: str, *, low: float | None = None, strict: bool = False) -> float:
    value = config[key]
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"SpeedShiftHighwayEnv: config[{key!r}] must be a number, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"SpeedShiftHighwayEnv: config[{key!r}] must be finite, got {x}")
    if low is not None and (x <= low if strict else x < low):
        raise ValueError(f"SpeedShiftHighwayEnv: config[{key!r}] must be {'>' if strict else '>='} {low}, got {x}")
    return x


def _validate_config(config: Mapping[str, Any]) -> None:
    """Reject configs that would silently break the speed shift (one precise error each)."""
    mean = _check_number(config, "other_speed_mean")
    _check_number(config, "other_speed_std", low=0.0)
    _check_number(config, "reference_speed", low=0.0, strict=True)
    limit = _check_number(config, "road_speed_limit", low=0.0, strict=True)
    clip = config["other_speed_clip"]
    if not isinstance(clip, Sequence) or isinstance(clip, str) or len(clip) != 2:
        raise ValueError(f"SpeedShiftHighwayEnv: config['other_speed_clip'] must be (min, max), got {clip!r}")
    if any(isinstance(c, bool) or not isinstance(c, int | float | np.integer | np.floating) for c in clip):
        raise TypeError(f"SpeedShiftHighwayEnv: config['other_speed_clip'] must hold two numbers, got {clip!r}")
    lo, hi = (float(c) for c in clip)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
        raise ValueError(
            f"SpeedShiftHighwayEnv: config['other_speed_clip'] must be finite with 0 <= min <= max, got {clip!r}"
        )
    if hi > limit:
        # IDM clips target speeds to the lane limit: speeds above it would be silently capped.
        raise ValueError(
            f"SpeedShiftHighwayEnv: config['other_speed_clip'] max {hi} exceeds config['road_speed_limit'] "
            f"{limit}; IDM would cap those vehicles at the road limit"
        )
    if hi > Vehicle.MAX_SPEED:
        raise ValueError(
            f"SpeedShiftHighwayEnv: config['other_speed_clip'] max {hi} exceeds Vehicle.MAX_SPEED "
            f"{Vehicle.MAX_SPEED}, which highway-env enforces"
        )
    if not lo <= mean <= hi:
        raise ValueError(
            f"SpeedShiftHighwayEnv: config['other_speed_mean'] {mean} lies outside config['other_speed_clip'] {clip!r}"
        )
    lanes = config["lanes_count"]
    if isinstance(lanes, bool) or not isinstance(lanes, int | np.integer) or lanes < 1:
        raise ValueError(f"SpeedShiftHighwayEnv: config['lanes_count'] must be an int >= 1, got {lanes!r}")
    for key in ("fast_observation", "fast_simulation"):
        if not isinstance(config[key], bool):
            raise TypeError(f"SpeedShiftHighwayEnv: config[{key!r}] must be a bool, got {type(config[key]).__name__}")


class SpeedShiftHighwayEnv(HighwayEnvFast):  # type: ignore[misc]
    """highway-env's fast highway whose traffic speed ~ Normal(mean, std), clipped; one class for both domains.

    ``domain`` picks the overrides in :data:`DOMAINS`; ``config`` (HighwayEnv style) is applied on top of them,
    so ``SpeedShiftHighwayEnv("cityway", {"other_speed_mean": 18.0})`` is a slower city. Collisions are reported
    in ``info["crashed"]`` (highway-env's key) and ``info["collision"]`` (shiftrl's dataset column name); a crash
    terminates the episode, the ``duration`` (30 s = 150 steps) truncates it.
    """

    observation_type: Any
    domain: str

    def __init__(
        self, domain: str = "cityway", config: dict[str, Any] | None = None, render_mode: str | None = None
    ) -> None:
        if domain not in DOMAINS:
            raise ValueError(f"SpeedShiftHighwayEnv: unknown domain {domain!r}; expected one of {sorted(DOMAINS)}")
        self.domain = domain
        super().__init__(config={**DOMAINS[domain], **(config or {})}, render_mode=render_mode)

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        config: dict[str, Any] = super().default_config()
        config.update(
            {
                "observation": {"type": "Kinematics"},  # (5, 5): presence, x, y, vx, vy of ego + 4 nearest
                "action": {"type": "DiscreteMetaAction"},  # or {"type": "ContinuousAction"}
                "lanes_count": 3,
                "simulation_frequency": 5,  # [Hz], the fast variant's
                "policy_frequency": 5,  # [Hz]: one simulation frame per step
                "other_speed_mean": DOMAINS["cityway"]["other_speed_mean"],  # [m/s]; the domain overrides it
                "other_speed_std": DOMAINS["cityway"]["other_speed_std"],  # [m/s]
                "other_speed_clip": (10.0, 40.0),  # [m/s] (min, max) of the drawn speeds
                "reference_speed": 25.0,  # [m/s] speed used for spawn spacing, the same in every domain
                "road_speed_limit": 40.0,  # [m/s] lane limit; IDM caps target speeds to it (stock: 30)
                "fast_observation": True,  # FastKinematicObservation: identical output, no pandas
                "fast_simulation": True,  # FastRoad / FastRoadNetwork / FastIDMVehicle: identical output
            }
        )
        return config

    def configure(self, config: dict[str, Any] | None) -> None:
        super().configure(config)
        _validate_config(self.config)

    def define_spaces(self) -> None:
        super().define_spaces()
        # Exact type check: only swap the stock Kinematics observation, never another (sub)type.
        if self.config["fast_observation"] and type(self.observation_type) is KinematicObservation:
            self.observation_type = FastKinematicObservation(self, **self.config["observation"])
            self.observation_space = self.observation_type.space()

    def _create_road(self) -> None:
        """A straight road whose speed limit is ``road_speed_limit`` (IDM caps target speeds to it)."""
        fast = self.config["fast_simulation"]
        network = RoadNetwork.straight_road_network(
            self.config["lanes_count"],
            speed_limit=float(self.config["road_speed_limit"]),
            net=FastRoadNetwork() if fast else None,
        )
        if fast:
            network.freeze()
        self.road = (FastRoad if fast else Road)(
            network=network,
            np_random=self.np_random,
            record_history=self.config["show_trajectories"],
            neighbour_vehicles_connected_lanes=self.config["neighbour_vehicles_connected_lanes"],
        )

    def _create_vehicles(self) -> None:
        """``HighwayEnvFast._create_vehicles`` with placement at ``reference_speed``, then the domain's speeds."""
        other_vehicles_type = utils.class_from_path(self.config["other_vehicles_type"])
        if self.config["fast_simulation"] and other_vehicles_type is IDMVehicle:
            other_vehicles_type = FastIDMVehicle
        other_per_controlled = near_split(self.config["vehicles_count"], num_bins=self.config["controlled_vehicles"])
        reference_speed = float(self.config["reference_speed"])

        self.controlled_vehicles = []
        others: list[Vehicle] = []
        for n_others in other_per_controlled:
            vehicle = Vehicle.create_random(
                self.road,
                speed=_EGO_INITIAL_SPEED,
                lane_id=self.config["initial_lane_id"],
                spacing=self.config["ego_spacing"],
            )
            vehicle = self.action_type.vehicle_class(self.road, vehicle.position, vehicle.heading, vehicle.speed)
            self.controlled_vehicles.append(vehicle)
            self.road.vehicles.append(vehicle)
            for _ in range(n_others):
                # A given speed skips highway-env's 0.7–0.8 × limit draw and fixes the spawn spacing.
                vehicle = other_vehicles_type.create_random(
                    self.road, speed=reference_speed, spacing=1 / self.config["vehicles_density"]
                )
                vehicle.randomize_behavior()
                self.road.vehicles.append(vehicle)
                others.append(vehicle)

        # One standard normal per vehicle, drawn after placement: identical generator use in every domain.
        z = self.np_random.standard_normal(len(others))
        lo, hi = (float(c) for c in self.config["other_speed_clip"])
        speeds = np.clip(self.config["other_speed_mean"] + self.config["other_speed_std"] * z, lo, hi)
        for vehicle, speed in zip(others, speeds, strict=True):
            vehicle.speed = float(speed)
            if hasattr(vehicle, "target_speed"):
                vehicle.target_speed = float(speed)
            # The fast variant only checks collisions of controlled vehicles.
            vehicle.check_collisions = False

    def _info(self, obs: np.ndarray, action: Any = None) -> dict[str, Any]:
        info: dict[str, Any] = super()._info(obs, action)
        info["collision"] = bool(info["crashed"])
        return info


# --- φ features for the graph's K-bins embedding ------------------------------------------------------------

NO_VEHICLE_GAP = 200.0
"""Gap [m] reported for a lane with no observed vehicle ahead: the Kinematics x range (5 × MAX_SPEED)."""


def kinematics_feature_names(lanes_count: int = 3) -> tuple[str, ...]:
    """Names of the columns :func:`kinematics_features` returns, in order."""
    if lanes_count < 1:
        raise ValueError(f"kinematics_feature_names: lanes_count must be >= 1, got {lanes_count}")
    per_lane = [name for lane in range(lanes_count) for name in (f"gap_lane{lane}", f"rel_speed_lane{lane}")]
    return ("ego_lane", "ego_speed", *per_lane)


def kinematics_features(
    observations: np.ndarray,
    lanes_count: int = 3,
    lane_width: float = AbstractLane.DEFAULT_WIDTH,
    no_vehicle_gap: float = NO_VEHICLE_GAP,
) -> np.ndarray:
    """Map Kinematics observations ``(N, V, 5)`` to ``(N, 2 + 2 × lanes_count)`` driving features for φ.

    Columns (:func:`kinematics_feature_names`):

    * ``ego_lane`` — index of the ego's nearest lane, 0 = leftmost (a float holding an integer);
    * ``ego_speed`` — ego's longitudinal speed [m/s];
    * per lane ``l``: ``gap_lane{l}`` — bumper-to-bumper distance [m] to the nearest observed vehicle in lane
      ``l`` that is ahead of or alongside the ego (negative = overlapping, i.e. that lane is blocked right now),
      ``no_vehicle_gap`` if none; ``rel_speed_lane{l}`` — that vehicle's speed minus the ego's [m/s], 0 if none.

    Why these: the reward depends on speed and lane, and the risk on the distance and closing speed of the car
    the ego would follow in each lane it can reach — exactly the quantities whose *distribution* the speed shift
    changes (slower traffic = shrinking gaps at the same ego speed). Absolute positions, the ego's clipped ``x``
    and lateral velocities carry no decision-relevant information at K-bins resolution and would multiply the
    number of graph vertices; 8 coarse features keep revisits (graph hits) frequent. Only the ``V − 1`` nearest
    vehicles are observed, so a lane whose leader is not among them reads as free.

    Assumes highway-env's default Kinematics config: features ``presence, x, y, vx, vy``, normalised and clipped
    (x to ±5 × MAX_SPEED = ±200 m, y to ±``lane_width × lanes_count``, speeds to ±2 × MAX_SPEED = ±80 m/s),
    ego row absolute, other rows relative to the ego. Vectorised over ``N``; returns float32.
    """
    obs = np.asarray(observations)
    if obs.ndim != 3 or obs.shape[2] != 5 or obs.shape[1] < 1:
        raise ValueError(f"kinematics_features: expected observations of shape (N, V, 5), got {obs.shape}")
    if not np.issubdtype(obs.dtype, np.number):
        raise TypeError(f"kinematics_features: expected a numeric array, got dtype {obs.dtype}")
    if lanes_count < 1:
        raise ValueError(f"kinematics_features: lanes_count must be >= 1, got {lanes_count}")
    obs = obs.astype(np.float64, copy=False)
    if not np.isfinite(obs).all():
        bad = np.argwhere(~np.isfinite(obs))[0]
        raise ValueError(f"kinematics_features: non-finite value at observations[{', '.join(map(str, bad))}]")

    x_scale = 5.0 * Vehicle.MAX_SPEED
    y_scale = lane_width * lanes_count
    v_scale = 2.0 * Vehicle.MAX_SPEED
    ego = obs[:, 0]  # (N, 5)
    ego_y = ego[:, 2] * y_scale  # (N,) absolute lateral position [m]; lane l is centred at l × lane_width
    ego_lane = np.clip(np.rint(ego_y / lane_width), 0, lanes_count - 1)
    ego_speed = ego[:, 3] * v_scale

    others = obs[:, 1:]  # (N, V-1, 5), relative to the ego
    present = others[..., 0] > 0.5
    rel_x = others[..., 1] * x_scale
    lane = np.clip(np.rint((ego_y[:, None] + others[..., 2] * y_scale) / lane_width), 0, lanes_count - 1)
    rel_speed = others[..., 3] * v_scale
    # Ahead or alongside: the rear bumper of the other is in front of the ego's rear bumper.
    front = present & (rel_x > -Vehicle.LENGTH)
    gap = rel_x - Vehicle.LENGTH

    # (N, V-1, L): candidate gaps per lane, +inf where the vehicle is not a candidate for that lane.
    in_lane = front[..., None] & (lane[..., None] == np.arange(lanes_count))
    gaps = np.where(in_lane, gap[..., None], np.inf)
    nearest = np.argmin(gaps, axis=1)  # (N, L) index among the others
    nearest_gap = np.take_along_axis(gaps, nearest[:, None, :], axis=1)[:, 0]  # (N, L)
    found = np.isfinite(nearest_gap)
    lane_gap = np.where(found, nearest_gap, no_vehicle_gap)
    lane_rel_speed = np.where(found, np.take_along_axis(rel_speed, nearest, axis=1), 0.0)

    per_lane = np.stack([lane_gap, lane_rel_speed], axis=2).reshape(len(obs), 2 * lanes_count)  # gap0, rel0, ...
    return np.concatenate([ego_lane[:, None], ego_speed[:, None], per_lane], axis=1).astype(np.float32)
