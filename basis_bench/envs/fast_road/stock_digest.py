"""The highway-env code this package reproduces, and the check that it is the installed one.

:data:`_REPRODUCED` lists every stock method whose code the package transcribes or whose
results it reproduces.  At import, the SHA-256 of their source is compared with
:data:`_VERIFIED_DIGEST`, the one verified against (highway-env 1.12.1).  If it differs, a
warning is issued and :data:`_VERIFIED` is False: FastRoad, FastRoadNetwork and
FastKinematicObservation then run the stock code (correct, not faster).  The other modules read
``stock_digest._VERIFIED`` when called, so that one assignment switches the whole package.
"""

from __future__ import annotations

import hashlib
import inspect
import warnings

from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.lane import AbstractLane, CircularLane, SineLane, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject

# The highway-env methods whose code this package transcribes or whose results it reproduces.
_REPRODUCED = (
    Road.act,
    Road.step,
    Road.neighbour_vehicles,
    Road.close_objects_to,
    RoadNetwork.get_closest_lane_index,
    AbstractLane.on_lane,
    AbstractLane.after_end,
    AbstractLane.is_reachable_from,
    AbstractLane.distance,
    AbstractLane.distance_with_heading,
    AbstractLane.local_angle,
    StraightLane.local_coordinates,
    StraightLane.heading_at,
    StraightLane.width_at,
    SineLane.local_coordinates,
    SineLane.heading_at,
    CircularLane.local_coordinates,
    CircularLane.heading_at,
    CircularLane.width_at,
    RoadObject.handle_collisions,
    RoadObject._is_colliding,
    RoadObject.lane_distance_to,
    RoadObject.direction.fget,
    Vehicle.act,
    Vehicle.step,
    Vehicle.on_state_update,
    Vehicle.to_dict,
    Vehicle.velocity.fget,
    ControlledVehicle.act,
    ControlledVehicle.follow_road,
    ControlledVehicle.steering_control,
    MDPVehicle.act,
    IDMVehicle.act,
    IDMVehicle.step,
    IDMVehicle.acceleration,
    IDMVehicle.desired_gap,
    IDMVehicle.change_lane_policy,
    IDMVehicle.mobil,
    KinematicObservation.observe,
    KinematicObservation.normalize_obs,
)
# SHA-256 of their source in highway-env 1.12.1, against which this package was verified.
_VERIFIED_DIGEST = "3e48230dac80c746a2f968429db1fecb6f352d8dea2218d0e4e55d2614f87f81"


def _reproduced_digest() -> str | None:
    try:
        source = "\n".join(inspect.getsource(f) for f in _REPRODUCED)
    except (OSError, TypeError):
        return None
    return hashlib.sha256(source.encode()).hexdigest()


_VERIFIED = _reproduced_digest() == _VERIFIED_DIGEST
"""False if the installed highway-env's code differs from the one this package reproduces: then
FastRoad and FastKinematicObservation run the stock code (correct, not faster)."""
if not _VERIFIED:
    warnings.warn(
        "basis_bench.envs.fast_road was verified against highway-env 1.12.1, whose code differs "
        "from the installed one: FastRoad falls back to the stock (slow) simulation. Re-verify "
        "with tests/test_fast_road.py and update _VERIFIED_DIGEST in "
        "basis_bench/envs/fast_road/stock_digest.py.",
        stacklevel=2,
    )
