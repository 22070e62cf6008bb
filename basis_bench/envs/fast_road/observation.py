"""The observation: highway-env's Kinematics observation without pandas.

The stock ``KinematicObservation.observe`` builds a pandas DataFrame each step (~3 ms on
highway-fast, nearly as much as a FastRoad's 5 simulation frames).
:class:`FastKinematicObservation` computes the same array without it; it is opt-in, through
:func:`use_fast_observation`.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.lane import AbstractLane
from highway_env.vehicle.kinematics import Vehicle

from basis_bench.envs.fast_road import stock_digest

# to_dict() keys of Vehicle, as (property or attribute, component); see Vehicle.to_dict.
_VEHICLE_FEATURES = {
    "x": ("position", 0),
    "y": ("position", 1),
    "vx": ("velocity", 0),
    "vy": ("velocity", 1),
    "heading": ("heading", None),
    "cos_h": ("direction", 0),
    "sin_h": ("direction", 1),
    "cos_d": ("destination_direction", 0),
    "sin_d": ("destination_direction", 1),
    "long_off": ("lane_offset", 0),
    "lat_off": ("lane_offset", 1),
    "ang_off": ("lane_offset", 2),
}
_RELATIVE = ("x", "y", "vx", "vy")


class FastKinematicObservation(KinematicObservation):
    """highway-env's Kinematics observation computed without pandas; identical arrays.

    The stock ``observe`` builds a pandas DataFrame from each vehicle's ``to_dict()``, then
    normalises and clips it column by column (~3 ms).  This computes the requested features with
    the same expressions (Vehicle.to_dict, utils.lmap, clip) on a float64 array.  Objects that
    are not stock ``Vehicle``s (e.g. obstacles, whose to_dict lacks some keys) or unusual
    settings fall back to the stock method.
    """

    def observe(self) -> np.ndarray:
        if not stock_digest._VERIFIED:
            return super().observe()
        if not self.env.road:
            return np.zeros(self.space().shape)
        features = list(self.features)
        observer = self.observer_vehicle
        if (
            len(set(features)) != len(features)
            or any(f != "presence" and f not in _VEHICLE_FEATURES for f in features)
            or type(self).space is not KinematicObservation.space
            or not self._stock_to_dict(observer)
        ):
            return super().observe()

        close_vehicles = self.env.road.close_objects_to(
            observer,
            self.env.PERCEPTION_DISTANCE,
            count=self.vehicles_count - 1,
            see_behind=self.see_behind,
            sort=self.order == "sorted",
            vehicles_only=not self.include_obstacles,
        )
        observed = close_vehicles[-self.vehicles_count + 1 :] if close_vehicles else []
        if not all(self._stock_to_dict(v) for v in observed):
            return super().observe()

        origin = observer if not self.absolute else None
        rows = [self._row(observer, None, features, True)]
        rows += [self._row(v, origin, features, self.observe_intentions) for v in observed]
        obs = np.array(rows, dtype=float).reshape(len(rows), len(features))

        if self.normalize:
            self._normalize_array(obs, features)
        if obs.shape[0] < self.vehicles_count:
            padding = np.zeros((self.vehicles_count - obs.shape[0], len(features)))
            obs = np.concatenate([obs, padding])
        if self.order == "shuffled":
            self.env.np_random.shuffle(obs[1:])
        return obs.astype(np.float32)

    @staticmethod
    def _stock_to_dict(vehicle) -> bool:
        return (
            isinstance(vehicle, Vehicle)
            and type(vehicle).to_dict is Vehicle.to_dict
            and "to_dict" not in vehicle.__dict__
        )

    @staticmethod
    def _row(v: Vehicle, origin, features: list[str], observe_intentions: bool) -> list:
        """``v.to_dict(origin, observe_intentions)[f] for f in features`` (same arithmetic)."""
        values = {}
        row = []
        for f in features:
            if f == "presence":
                row.append(1)
                continue
            if f in ("cos_d", "sin_d") and not observe_intentions:
                row.append(0)
                continue
            name, component = _VEHICLE_FEATURES[f]
            if name not in values:
                values[name] = getattr(v, name)
            value = values[name] if component is None else values[name][component]
            if origin is not None and f in _RELATIVE:
                o_name, o_component = _VEHICLE_FEATURES[f]
                value -= getattr(origin, o_name)[o_component]
            row.append(value)
        return row

    def _normalize_array(self, obs: np.ndarray, features: list[str]) -> None:
        """KinematicObservation.normalize_obs, on the array's columns."""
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
            if feature in features:
                k = features.index(feature)
                column = utils.lmap(obs[:, k], [f_range[0], f_range[1]], [-1, 1])
                if self.clip:
                    column = np.clip(column, -1, 1)
                obs[:, k] = column


def use_fast_observation(observation_type):
    """Turn a stock KinematicObservation into a :class:`FastKinematicObservation`, in place.

    Other observation types are returned unchanged.  Call it after every ``define_spaces``
    (highway-env rebuilds the observation type on each reset)::

        def define_spaces(self):
            super().define_spaces()
            self.observation_type = use_fast_observation(self.observation_type)
    """
    if type(observation_type) is KinematicObservation:
        observation_type.__class__ = FastKinematicObservation
    return observation_type
