"""Which vehicle and lane classes use the stock highway-env methods.

Only those get the transcribed fast paths (decisions, dynamics, lane tests, collision
pre-check); a class that overrides one of the methods involved, or an object with an override
in its ``__dict__``, runs its own code.  Computed once per class.
"""

from __future__ import annotations

from highway_env.road.lane import AbstractLane
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, RoadObject


def _resolves_to(cls: type, name: str, chain: tuple) -> bool:
    """Whether ``cls.name`` and its super() chain are exactly the given stock classes'."""
    return tuple(k for k in cls.__mro__ if name in k.__dict__) == chain


_IDM_METHODS = (
    "act",
    "follow_road",
    "change_lane_policy",
    "mobil",
    "acceleration",
    "desired_gap",
    "steering_control",
)
_IDM, _CONTROLLED, _OTHER = "idm", "controlled", "other"
_ACT_OVERRIDES = frozenset(_IDM_METHODS)
_STEP_OVERRIDES = frozenset(("step", "on_state_update"))


def _act_kind(cls: type) -> str:
    """Which transcription reproduces ``cls.act()``, if any."""
    if issubclass(cls, IDMVehicle) and all(
        getattr(cls, name) is getattr(IDMVehicle, name) for name in _IDM_METHODS
    ):
        return _IDM
    if (
        issubclass(cls, ControlledVehicle)
        and cls.follow_road is ControlledVehicle.follow_road
        and cls.steering_control is ControlledVehicle.steering_control
        and (
            _resolves_to(cls, "act", (MDPVehicle, ControlledVehicle, Vehicle))
            or _resolves_to(cls, "act", (ControlledVehicle, Vehicle))
        )
    ):
        return _CONTROLLED
    return _OTHER


def _stock_step(cls: type) -> bool:
    """Whether ``cls.step`` is Vehicle.step (possibly through IDMVehicle.step)."""
    return issubclass(cls, Vehicle) and (
        cls.on_state_update is Vehicle.on_state_update
        and (
            _resolves_to(cls, "step", (IDMVehicle, Vehicle))
            or _resolves_to(cls, "step", (Vehicle,))
        )
    )


class _ClassInfo:
    """What a class does the stock way (computed once per class)."""

    __slots__ = ("act", "step", "lane_distance", "motion", "collisions", "vehicle", "landmark")

    def __init__(self, cls: type):
        self.vehicle = issubclass(cls, Vehicle)  # isinstance() on these ABCs is slow-ish
        self.landmark = issubclass(cls, Landmark)
        self.act = _act_kind(cls)
        self.step = _stock_step(cls)
        self.lane_distance = getattr(cls, "lane_distance_to", None) is RoadObject.lane_distance_to
        self.motion = getattr(cls, "direction", None) is RoadObject.direction and getattr(
            cls, "velocity", None
        ) in (RoadObject.velocity, Vehicle.velocity)
        self.collisions = (
            getattr(cls, "handle_collisions", None) is RoadObject.handle_collisions
            and getattr(cls, "_is_colliding", None) is RoadObject._is_colliding
        )


_CLASS_INFO: dict[type, _ClassInfo] = {}


def _info(obj) -> _ClassInfo:
    cls = type(obj)
    info = _CLASS_INFO.get(cls)
    if info is None:
        info = _CLASS_INFO[cls] = _ClassInfo(cls)
    return info


_LANE_INFO: dict[type, tuple[bool, bool, bool]] = {}


def _stock_lane_methods(lane) -> tuple[bool, bool, bool]:
    """Whether the lane's on_lane / after_end / is_reachable_from are AbstractLane's."""
    cls = type(lane)
    info = _LANE_INFO.get(cls)
    if info is None:
        info = _LANE_INFO[cls] = (
            cls.on_lane is AbstractLane.on_lane,
            cls.after_end is AbstractLane.after_end,
            cls.is_reachable_from is AbstractLane.is_reachable_from,
        )
    return info


def _on_lane(lane: AbstractLane, position, longitudinal, lateral, margin) -> bool:
    """``lane.on_lane(position, longitudinal, lateral, margin)``, without numpy scalar calls."""
    if not _stock_lane_methods(lane)[0]:
        return lane.on_lane(position, longitudinal, lateral, margin=margin)
    return (
        abs(lateral) <= lane.width_at(longitudinal) / 2 + margin
        and -lane.VEHICLE_LENGTH <= longitudinal < lane.length + lane.VEHICLE_LENGTH
    )
