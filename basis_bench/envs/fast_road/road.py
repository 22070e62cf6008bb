"""The road: :class:`FastRoad` and :func:`use_fast_road`.

What a FastRoad does differently from a stock :class:`~highway_env.road.road.Road`:

- **Decisions** (:meth:`FastRoad.act`): the vehicles decide inside one
  :class:`~basis_bench.envs.fast_road.frame._Frame` (the cached neighbour search).  For
  vehicles whose class uses the stock methods (``IDMVehicle.act``, ``ControlledVehicle.act`` and
  what they call: steering, IDM, MOBIL), it runs a line-by-line transcription of them in which
  only ``np.clip`` on Python scalars becomes :func:`_clip` and projections come from the frame.
  Other vehicles run their own ``act()`` (which still gets the frame's neighbour search).
- **Dynamics** (:meth:`FastRoad.step`): stock-stepped vehicles are integrated with the stock
  expressions and their lanes are looked up all at once by the road's
  :class:`~basis_bench.envs.fast_road.geometry.FastRoadNetwork`.
- **Collision checks**: one numpy distance matrix discards the pairs that fail the stock
  spherical pre-check; the remaining pairs run the stock ``handle_collisions`` in stock order.
- **close_objects_to** (used by the observation): a distance pre-filter, and each lane
  distance computed once.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env import utils
from highway_env.road.lane import AbstractLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle

from basis_bench.envs.fast_road import stock_digest
from basis_bench.envs.fast_road.frame import _Frame
from basis_bench.envs.fast_road.geometry import (
    _MARGIN,
    FastRoadNetwork,
    _clip,
    _fast_network,
    _positions,
)
from basis_bench.envs.fast_road.stock_classes import (
    _ACT_OVERRIDES,
    _CONTROLLED,
    _IDM,
    _OTHER,
    _STEP_OVERRIDES,
    _info,
    _stock_lane_methods,
)


class FastRoad(Road):
    """highway-env's :class:`Road`, faster, with identical simulation results.

    Same constructor as :class:`Road`.  See this module's docstring for what is sped up and
    the package's for why the results are the same.  The road's ``network`` is wrapped in a
    :class:`FastRoadNetwork` that shares the given network's graph (on assignment too); the
    given network is not modified.
    """

    def __init__(self, *args, **kwargs) -> None:
        self._frame: _Frame | None = None
        super().__init__(*args, **kwargs)

    @property
    def network(self) -> RoadNetwork:
        return self._network

    @network.setter
    def network(self, network: RoadNetwork) -> None:
        self._network = _fast_network(network)

    # ---- decisions --------------------------------------------------------------------------

    def act(self) -> None:
        """Decide the actions of each entity on the road (stock order), inside one frame."""
        if not stock_digest._VERIFIED:
            return Road.act(self)
        self._frame = frame = _Frame(self)
        try:
            for vehicle in self.vehicles:
                kind = _OTHER
                if vehicle.road is self and _ACT_OVERRIDES.isdisjoint(vehicle.__dict__):
                    kind = _info(vehicle).act
                if kind is _IDM:
                    self._idm_act(frame, vehicle)
                elif kind is _CONTROLLED:
                    self._controlled_act(frame, vehicle)
                else:
                    vehicle.act()
        finally:
            self._frame = None

    def neighbour_vehicles(self, vehicle, lane_index: LaneIndex = None):
        """Same answer as :meth:`Road.neighbour_vehicles` (including tie-breaking)."""
        if not stock_digest._VERIFIED:
            return Road.neighbour_vehicles(self, vehicle, lane_index)
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        # Outside Road.act (e.g. from a reward) positions may have changed: use a fresh frame.
        frame = self._frame if self._frame is not None else _Frame(self)
        return frame.neighbours(vehicle, lane_index)

    def _lanes_offsets(self, lane_index: LaneIndex) -> list[tuple[AbstractLane, float]]:
        """The lanes searched by the stock neighbour search, with their offsets (stock code)."""
        lane = self.network.get_lane(lane_index)
        lanes_offsets: list[tuple[AbstractLane, float]] = [(lane, 0)]
        if self.neighbour_vehicles_connected_lanes:
            _from, _to, _id = lane_index
            for next_lanes in self.network.graph.get(_to, {}).values():
                if _id < len(next_lanes):
                    lanes_offsets.append((next_lanes[_id], lane.length))
                elif next_lanes:
                    lanes_offsets.append((next_lanes[0], lane.length))
            for to_dict in self.network.graph.values():
                if _from in to_dict:
                    prev_lanes = to_dict[_from]
                    if _id < len(prev_lanes):
                        prev_lane = prev_lanes[_id]
                    elif prev_lanes:
                        prev_lane = prev_lanes[0]
                    else:
                        continue
                    lanes_offsets.append((prev_lane, -prev_lane.length))
        return lanes_offsets

    # Transcriptions of highway-env 1.12's vehicle methods.  Each one mirrors the stock method
    # named in its docstring line by line (highway_env/vehicle/behavior.py, controller.py); the
    # only changes: np.clip -> _clip, projections from the frame, self.road -> self.

    def _idm_act(self, frame: _Frame, v: IDMVehicle) -> None:
        """IDMVehicle.act()"""
        if v.crashed:
            return
        action = {}
        # Lateral: MOBIL
        self._follow_road(frame, v)
        if v.enable_lane_change:
            self._change_lane_policy(frame, v)
        action["steering"] = self._steering_control(frame, v, v.target_lane_index)
        action["steering"] = _clip(action["steering"], -v.MAX_STEERING_ANGLE, v.MAX_STEERING_ANGLE)
        # Longitudinal: IDM
        front_vehicle, rear_vehicle = self.neighbour_vehicles(v, v.lane_index)
        action["acceleration"] = self._acceleration(frame, v, v, front_vehicle)
        # When changing lane, check both current and target lanes
        if v.lane_index != v.target_lane_index:
            front_vehicle, rear_vehicle = self.neighbour_vehicles(v, v.target_lane_index)
            target_idm_acceleration = self._acceleration(frame, v, v, front_vehicle)
            action["acceleration"] = min(action["acceleration"], target_idm_acceleration)
        action["acceleration"] = _clip(action["acceleration"], -v.ACC_MAX, v.ACC_MAX)
        if action:  # Vehicle.act(v, action)
            v.action = action

    def _controlled_act(self, frame: _Frame, v: ControlledVehicle) -> None:
        """ControlledVehicle.act() (and MDPVehicle.act()) without a high-level action."""
        self._follow_road(frame, v)
        action = {
            "steering": self._steering_control(frame, v, v.target_lane_index),
            "acceleration": v.speed_control(v.target_speed),
        }
        action["steering"] = _clip(action["steering"], -v.MAX_STEERING_ANGLE, v.MAX_STEERING_ANGLE)
        if action:  # Vehicle.act(v, action)
            v.action = action

    def _follow_road(self, frame: _Frame, v: ControlledVehicle) -> None:
        """ControlledVehicle.follow_road()"""
        lane = self.network.get_lane(v.target_lane_index)
        if _stock_lane_methods(lane)[1]:  # AbstractLane.after_end
            after_end = frame.local(lane, v)[0] > lane.length - lane.VEHICLE_LENGTH / 2
        else:
            after_end = lane.after_end(v.position)
        if after_end:
            v.target_lane_index = self.network.next_lane(
                v.target_lane_index,
                route=v.route,
                position=v.position,
                np_random=self.np_random,
            )

    def _steering_control(
        self, frame: _Frame, v: ControlledVehicle, target_lane_index: LaneIndex
    ) -> float:
        """ControlledVehicle.steering_control(target_lane_index)"""
        target_lane = self.network.get_lane(target_lane_index)
        lane_coords = frame.local(target_lane, v)
        lane_next_coords = lane_coords[0] + v.speed * v.TAU_PURSUIT
        lane_future_heading = target_lane.heading_at(lane_next_coords)

        # Lateral position control
        lateral_speed_command = -v.KP_LATERAL * lane_coords[1]
        # Lateral speed to heading
        heading_command = np.arcsin(_clip(lateral_speed_command / utils.not_zero(v.speed), -1, 1))
        heading_ref = lane_future_heading + _clip(heading_command, -np.pi / 4, np.pi / 4)
        # Heading control
        heading_rate_command = v.KP_HEADING * utils.wrap_to_pi(heading_ref - v.heading)
        # Heading rate to steering angle
        slip_angle = np.arcsin(
            _clip(v.LENGTH / 2 / utils.not_zero(v.speed) * heading_rate_command, -1, 1)
        )
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        steering_angle = _clip(steering_angle, -v.MAX_STEERING_ANGLE, v.MAX_STEERING_ANGLE)
        return float(steering_angle)

    def _acceleration(self, frame: _Frame, v: IDMVehicle, ego_vehicle, front_vehicle=None) -> float:
        """v.acceleration(ego_vehicle, front_vehicle)"""
        if not ego_vehicle or not _info(ego_vehicle).vehicle:  # isinstance(.., Vehicle)
            return 0
        ego_target_speed = getattr(ego_vehicle, "target_speed", 0)
        if ego_vehicle.lane and ego_vehicle.lane.speed_limit is not None:
            ego_target_speed = _clip(ego_target_speed, 0, ego_vehicle.lane.speed_limit)
        acceleration = v.COMFORT_ACC_MAX * (
            1
            - np.power(
                max(ego_vehicle.speed, 0) / abs(utils.not_zero(ego_target_speed)),
                v.DELTA,
            )
        )

        if front_vehicle:
            d = frame.lane_distance(ego_vehicle, front_vehicle)
            acceleration -= v.COMFORT_ACC_MAX * np.power(
                self._desired_gap(v, ego_vehicle, front_vehicle) / utils.not_zero(d), 2
            )
        return acceleration

    @staticmethod
    def _desired_gap(v: IDMVehicle, ego_vehicle, front_vehicle) -> float:
        """v.desired_gap(ego_vehicle, front_vehicle) (projected=True)"""
        d0 = v.DISTANCE_WANTED
        tau = v.TIME_WANTED
        ab = -v.COMFORT_ACC_MAX * v.COMFORT_ACC_MIN
        if _info(ego_vehicle).motion and _info(front_vehicle).motion:
            # The stock direction / velocity properties, without building 4 arrays.
            ce, se = np.cos(ego_vehicle.heading), np.sin(ego_vehicle.heading)
            cf, sf = np.cos(front_vehicle.heading), np.sin(front_vehicle.heading)
            ve, vf = ego_vehicle.speed, front_vehicle.speed
            dv = np.dot(np.array([ve * ce - vf * cf, ve * se - vf * sf]), np.array([ce, se]))
        else:
            dv = np.dot(ego_vehicle.velocity - front_vehicle.velocity, ego_vehicle.direction)
        # math.sqrt and np.sqrt are both correctly rounded
        d_star = d0 + ego_vehicle.speed * tau + ego_vehicle.speed * dv / (2 * math.sqrt(ab))
        return d_star

    def _change_lane_policy(self, frame: _Frame, v: IDMVehicle) -> None:
        """IDMVehicle.change_lane_policy()"""
        # If a lane change is already ongoing
        if v.lane_index != v.target_lane_index:
            # If we are on correct route but bad lane: abort it if someone else is already
            # changing into the same lane
            if v.lane_index[:2] == v.target_lane_index[:2]:
                for other in self.vehicles:
                    if (
                        other is not v
                        and other.lane_index != v.target_lane_index
                        and isinstance(other, ControlledVehicle)
                        and other.target_lane_index == v.target_lane_index
                    ):
                        d = frame.lane_distance(v, other)
                        d_star = self._desired_gap(v, v, other)
                        if 0 < d < d_star:
                            v.target_lane_index = v.lane_index
                            break
            return

        # else, at a given frequency,
        if not utils.do_every(v.LANE_CHANGE_DELAY, v.timer):
            return
        v.timer = 0

        # decide to make a lane change
        for lane_index in self.network.side_lanes(v.lane_index):
            # Is the candidate lane close enough?
            if not self._is_reachable_from(frame, self.network.get_lane(lane_index), v):
                continue
            # Only change lane when the vehicle is moving
            if abs(v.speed) < 1:
                continue
            # Does the MOBIL model recommend a lane change?
            if self._mobil(frame, v, lane_index):
                v.target_lane_index = lane_index

    @staticmethod
    def _is_reachable_from(frame: _Frame, lane: AbstractLane, v) -> bool:
        """lane.is_reachable_from(v.position)"""
        if not _stock_lane_methods(lane)[2]:
            return lane.is_reachable_from(v.position)
        if lane.forbidden:
            return False
        longitudinal, lateral = frame.local(lane, v)
        return (
            abs(lateral) <= 2 * lane.width_at(longitudinal)
            and 0 <= longitudinal < lane.length + lane.VEHICLE_LENGTH
        )

    def _mobil(self, frame: _Frame, v: IDMVehicle, lane_index: LaneIndex) -> bool:
        """IDMVehicle.mobil(lane_index)"""
        # Is the maneuver unsafe for the new following vehicle?
        new_preceding, new_following = self.neighbour_vehicles(v, lane_index)
        new_following_a = self._acceleration(frame, v, new_following, new_preceding)
        new_following_pred_a = self._acceleration(frame, v, new_following, v)
        if new_following_pred_a < -v.LANE_CHANGE_MAX_BRAKING_IMPOSED:
            return False

        # Do I have a planned route for a specific lane which is safe for me to access?
        old_preceding, old_following = self.neighbour_vehicles(v)
        self_pred_a = self._acceleration(frame, v, v, new_preceding)
        if v.route and v.route[0][2] is not None:
            # Wrong direction
            if np.sign(lane_index[2] - v.target_lane_index[2]) != np.sign(
                v.route[0][2] - v.target_lane_index[2]
            ):
                return False
            # Unsafe braking required
            elif self_pred_a < -v.LANE_CHANGE_MAX_BRAKING_IMPOSED:
                return False

        # Is there an acceleration advantage for me and/or my followers to change lane?
        else:
            self_a = self._acceleration(frame, v, v, old_preceding)
            old_following_a = self._acceleration(frame, v, old_following, v)
            old_following_pred_a = self._acceleration(frame, v, old_following, old_preceding)
            jerk = (
                self_pred_a
                - self_a
                + v.POLITENESS
                * (new_following_pred_a - new_following_a + old_following_pred_a - old_following_a)
            )
            if jerk < v.LANE_CHANGE_MIN_ACC_GAIN:
                return False

        # All clear, let's go!
        return True

    # ---- dynamics ---------------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """Step the dynamics of each entity on the road, then check collisions (stock order).

        When every vehicle steps the stock way, their lanes are looked up all at once after
        the integration (each vehicle's lane depends on its own new state only).
        """
        if not stock_digest._VERIFIED:
            return Road.step(self, dt)
        vehicles = self.vehicles
        if not all(
            v.road is self and _info(v).step and _STEP_OVERRIDES.isdisjoint(v.__dict__)
            for v in vehicles
        ):
            for vehicle in vehicles:
                vehicle.step(dt)
        elif vehicles:
            for vehicle in vehicles:
                self._integrate(vehicle, dt)
            self._on_state_update(vehicles)
        self._handle_collisions(dt)

    @staticmethod
    def _integrate(v: Vehicle, dt: float) -> None:
        """Vehicle.step(dt) (with IDMVehicle's timer) up to, excluding, on_state_update()."""
        if isinstance(v, IDMVehicle):
            v.timer += dt
        v.clip_actions()
        delta_f = v.action["steering"]
        beta = np.arctan(1 / 2 * np.tan(delta_f))
        # v = speed * [cos, sin]; position += v * dt  (element-wise, same operations)
        speed, course = v.speed, v.heading + beta
        position = v.position
        position[0] += speed * np.cos(course) * dt
        position[1] += speed * np.sin(course) * dt
        if v.impact is not None:
            v.position += v.impact
            v.crashed = True
            v.impact = None
        v.heading += v.speed * np.sin(beta) / (v.LENGTH / 2) * dt
        v.speed += v.action["acceleration"] * dt

    def _on_state_update(self, vehicles: list[Vehicle]) -> None:
        """Vehicle.on_state_update() for each vehicle, lanes looked up together."""
        network = self.network
        if isinstance(network, FastRoadNetwork):
            lane_indexes = network.closest_lane_indices(
                [v.position for v in vehicles], [v.heading for v in vehicles]
            )
        else:
            lane_indexes = [network.get_closest_lane_index(v.position, v.heading) for v in vehicles]
        for v, lane_index in zip(vehicles, lane_indexes):
            v.lane_index = lane_index
            v.lane = network.get_lane(lane_index)
            if self.record_history:
                v.history.appendleft(v.create_from(v))

    def _handle_collisions(self, dt: float) -> None:
        """The stock pairwise loop, skipping the pairs that fail its spherical pre-check.

        Stock calls ``vehicles[i].handle_collisions(other, dt)`` for every other in
        ``vehicles[i+1:] + objects``, i.e. ``everything[j]`` for j > i.  A pair farther apart
        than ``(diagonal_i + diagonal_j) / 2 + speed_i * dt`` returns without any effect, so
        skipping it (with a margin for round-off) changes nothing; the rest run in stock order.
        """
        vehicles = self.vehicles
        everything = vehicles + self.objects
        n, m = len(vehicles), len(everything)
        if n == 0 or m < 2:
            return
        positions = _positions(everything)
        if positions is None:
            for i, vehicle in enumerate(vehicles):
                for other in everything[i + 1 :]:
                    vehicle.handle_collisions(other, dt)
            return
        diagonal = np.array([o.diagonal for o in everything], dtype=float)
        speed = np.array([v.speed for v in vehicles], dtype=float)
        checks = np.array([bool(o.check_collisions) for o in everything])
        collidable = np.array([bool(o.collidable) for o in everything])
        # Vehicles with their own collision code are never skipped.
        own = np.array(
            [
                not _info(v).collisions
                or "handle_collisions" in v.__dict__
                or "_is_colliding" in v.__dict__
                for v in vehicles
            ]
        )
        delta = positions[None, :, :] - positions[:n, None, :]
        distance = np.sqrt(delta[..., 0] ** 2 + delta[..., 1] ** 2)
        reach = (diagonal[:n, None] + diagonal[None, :]) / 2 + speed[:, None] * dt
        maybe = ~(distance > reach + _MARGIN * (1.0 + np.abs(reach)))  # NaN stays in
        maybe &= (checks[:n, None] | checks[None, :]) & collidable[:n, None] & collidable
        maybe |= own[:, None]
        maybe &= np.arange(m)[None, :] > np.arange(n)[:, None]  # j > i
        for i, j in zip(*np.nonzero(maybe)):  # row-major: the stock order
            vehicles[i].handle_collisions(everything[j], dt)

    # ---- observation ------------------------------------------------------------------------

    def close_objects_to(
        self,
        vehicle,
        distance: float,
        count: int | None = None,
        see_behind: bool = True,
        sort: bool = True,
        vehicles_only: bool = False,
    ) -> object:
        """Same answer as :meth:`Road.close_objects_to` (stock code, but each lane distance
        is computed once and far objects are discarded by a vectorised pre-filter)."""
        if not stock_digest._VERIFIED:
            return Road.close_objects_to(
                self, vehicle, distance, count, see_behind, sort, vehicles_only
            )
        lane_distances: dict[int, float] = {}

        def lane_distance(o) -> float:  # vehicle.lane_distance_to(o)
            d = lane_distances.get(id(o))
            if d is None:
                d = lane_distances[id(o)] = vehicle.lane_distance_to(o)
            return d

        vehicles = [
            v
            for v in self._within(self.vehicles, vehicle, distance)
            if v is not vehicle and (see_behind or -2 * vehicle.LENGTH < lane_distance(v))
        ]
        obstacles = [
            o
            for o in self._within(self.objects, vehicle, distance)
            if -2 * vehicle.LENGTH < lane_distance(o)
        ]

        objects_ = vehicles if vehicles_only else vehicles + obstacles

        if sort:
            objects_ = sorted(objects_, key=lambda o: abs(lane_distance(o)))
        if count:
            objects_ = objects_[:count]
        return objects_

    @staticmethod
    def _within(objects: list, vehicle, distance: float) -> list:
        """``[o for o in objects if np.linalg.norm(o.position - vehicle.position) < distance]``"""
        if not objects:
            return []
        positions = _positions(objects)
        origin = np.asarray(vehicle.position, dtype=float)
        if positions is None or origin.shape != (2,) or not math.isfinite(distance):
            return [o for o in objects if np.linalg.norm(o.position - vehicle.position) < distance]
        delta = positions - origin
        estimates = np.sqrt(delta[:, 0] ** 2 + delta[:, 1] ** 2).tolist()
        margin = _MARGIN * (1.0 + abs(distance))
        inside = []
        for o, estimate in zip(objects, estimates):
            if estimate < distance - margin:
                inside.append(o)
            elif not estimate > distance + margin:  # a close call (or NaN): the stock test
                if np.linalg.norm(o.position - vehicle.position) < distance:
                    inside.append(o)
        return inside


def use_fast_road(road: Road) -> FastRoad:
    """Turn a stock :class:`Road` into a :class:`FastRoad`, in place, and return it.

    The object keeps its identity (vehicles already on it keep pointing at it) and its state;
    only its class changes (and its network is wrapped, see :class:`FastRoad`).  Road subclasses
    (e.g. highway-env's ``RegulatedRoad``) are refused: their own ``act``/``step`` would be
    bypassed.  Typical use, in an env subclass::

        def _create_road(self):
            super()._create_road()
            self.road = use_fast_road(self.road)
    """
    if isinstance(road, FastRoad):
        return road
    if type(road) is not Road:
        raise TypeError(f"use_fast_road needs a highway_env Road, got {type(road).__name__}")
    network = road.__dict__.pop("network", None)
    road.__class__ = FastRoad
    road._frame = None
    road.network = network  # through the property: wrapped in a FastRoadNetwork
    return road
