"""Lane geometry estimates, and a road network with a faster, identical lane lookup.

``Vehicle.step`` ends with ``RoadNetwork.get_closest_lane_index``, which computes every lane's
``distance_with_heading``.  :meth:`FastRoadNetwork.closest_lane_indices` finds the lanes of
many points at once: vectorised estimates of every lane's distance (:class:`_LaneGeometry`)
discard the lanes that are certainly not the closest, by a margin of :data:`_MARGIN`; the rest
(usually one, then nothing is computed) are decided by the stock ``distance_with_heading``.
A FastRoad's network is a :class:`FastRoadNetwork`, a new object that shares the given
network's graph.  Also the scalar and array helpers the other modules share (:func:`_clip`,
:func:`_wrap_to_pi`, :func:`_positions`).
"""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, SineLane, StraightLane
from highway_env.road.road import LaneIndex, RoadNetwork

from basis_bench.envs.fast_road import stock_digest

_MARGIN = 1e-6
"""Safety margin [m or rad] of the estimates used to discard candidates.  An estimate differs
from the stock value by a few ulps of the coordinates (~1e-12 m at 10 km)."""


def _clip(x, low, high):
    """``np.clip(x, low, high)`` for scalars (~10x faster), with numpy's exact semantics.

    numpy computes ``min(max(x, low), high)`` keeping ``x`` on ties (which matters for signed
    zeros: ``np.clip(-0.0, 0, 1)`` is ``-0.0``) and propagates NaN; so does this.
    """
    m = low if x < low else x
    return high if m > high else m


def _wrap_to_pi(x):
    """utils.wrap_to_pi, for numpy arrays."""
    return ((x + np.pi) % (2 * np.pi)) - np.pi


class _LaneGeometry:
    """Vectorised estimates of many points' coordinates on all lanes of a network.

    Columns are grouped by lane class: ``lanes[k]`` is the network's lane number
    ``order[k]`` (in the stock iteration order).  ``estimate(x, y)`` returns
    ``(S, LAT, H, uncertain)``, arrays of shape (points, lanes): the longitudinal and lateral
    coordinates, the lane heading at S, and where the estimate may be off by more than
    round-off and must not be trusted (lanes of other classes than Straight/Sine/CircularLane,
    circular lanes near the branch cut of their angle).
    """

    def __init__(self, lanes: list[AbstractLane]):
        self.network_lanes = lanes
        groups = {StraightLane: [], SineLane: [], CircularLane: [], None: []}
        for k, lane in enumerate(lanes):
            groups.get(type(lane), groups[None]).append(k)
        self.order = [k for group in groups.values() for k in group]
        self.lanes = [lanes[k] for k in self.order]
        self.column = {}
        for c, lane in enumerate(self.lanes):
            self.column.setdefault(lane, c)
        self.counts = [len(group) for group in groups.values()]
        self.unknown = np.arange(len(lanes)) >= len(lanes) - self.counts[-1]
        # Fields used by the distance and on-lane tests (all AbstractLane attributes).
        self.length = np.array([float(lane.length) for lane in self.lanes])
        self.vehicle_length = np.array([float(lane.VEHICLE_LENGTH) for lane in self.lanes])
        self.half_width = np.array([float(getattr(lane, "width", 0.0)) / 2 for lane in self.lanes])

        def line(ls):
            return {
                "sx": np.array([float(lane.start[0]) for lane in ls]),
                "sy": np.array([float(lane.start[1]) for lane in ls]),
                "dx": np.array([float(lane.direction[0]) for lane in ls]),
                "dy": np.array([float(lane.direction[1]) for lane in ls]),
                "lx": np.array([float(lane.direction_lateral[0]) for lane in ls]),
                "ly": np.array([float(lane.direction_lateral[1]) for lane in ls]),
                "heading": np.array([float(lane.heading) for lane in ls]),
            }

        straight = [lanes[k] for k in groups[StraightLane]]
        sine = [lanes[k] for k in groups[SineLane]]
        circles = [lanes[k] for k in groups[CircularLane]]
        self._straight = line(straight)
        self._sine = line(sine)
        self._sine.update(
            amplitude=np.array([float(lane.amplitude) for lane in sine]),
            pulsation=np.array([float(lane.pulsation) for lane in sine]),
            phase=np.array([float(lane.phase) for lane in sine]),
        )
        self._circle = {
            "cx": np.array([float(lane.center[0]) for lane in circles]),
            "cy": np.array([float(lane.center[1]) for lane in circles]),
            "radius": np.array([float(lane.radius) for lane in circles]),
            "start": np.array([float(lane.start_phase) for lane in circles]),
            "direction": np.array([float(lane.direction) for lane in circles]),
        }

    @staticmethod
    def _line(p, x, y):
        ex = x[:, None] - p["sx"]
        ey = y[:, None] - p["sy"]
        return ex * p["dx"] + ey * p["dy"], ex * p["lx"] + ey * p["ly"]

    def estimate(self, x: np.ndarray, y: np.ndarray, headings: bool = True):
        n_straight, n_sine, n_circle, n_unknown = self.counts
        S, LAT, H, uncertain = [], [], [], []
        if n_straight:
            p = self._straight
            s, r = self._line(p, x, y)
            S.append(s)
            LAT.append(r)
            if headings:
                H.append(np.broadcast_to(p["heading"], s.shape))
            uncertain.append(np.zeros(s.shape, dtype=bool))
        if n_sine:
            p = self._sine
            s, r = self._line(p, x, y)
            angle = p["pulsation"] * s + p["phase"]
            S.append(s)
            LAT.append(r - p["amplitude"] * np.sin(angle))
            if headings:
                H.append(p["heading"] + np.arctan(p["amplitude"] * p["pulsation"] * np.cos(angle)))
            uncertain.append(np.zeros(s.shape, dtype=bool))
        if n_circle:
            p = self._circle
            ex = x[:, None] - p["cx"]
            ey = y[:, None] - p["cy"]
            w = _wrap_to_pi(np.arctan2(ey, ex) - p["start"])
            s = p["direction"] * w * p["radius"]
            S.append(s)
            LAT.append(p["direction"] * (p["radius"] - np.hypot(ex, ey)))
            if headings:
                H.append(p["direction"] * s / p["radius"] + p["start"] + np.pi / 2 * p["direction"])
            # Near the cut the stock angle may wrap the other way (a jump of 2 pi radius).
            uncertain.append(np.abs(w) > np.pi - _MARGIN)
        if n_unknown:
            shape = (len(x), n_unknown)
            S.append(np.zeros(shape))
            LAT.append(np.zeros(shape))
            if headings:
                H.append(np.zeros(shape))
            uncertain.append(np.ones(shape, dtype=bool))
        if len(S) == 1:
            return S[0], LAT[0], (H[0] if headings else None), uncertain[0]
        return (
            np.concatenate(S, axis=1),
            np.concatenate(LAT, axis=1),
            np.concatenate(H, axis=1) if headings else None,
            np.concatenate(uncertain, axis=1),
        )


class FastRoadNetwork(RoadNetwork):
    """A :class:`RoadNetwork` with a faster, identical ``get_closest_lane_index``.

    Lanes may be added or replaced at any time, but are assumed not to change geometry once in
    the graph (highway-env never changes them).
    """

    @classmethod
    def sharing(cls, network: RoadNetwork) -> FastRoadNetwork:
        """A FastRoadNetwork sharing ``network``'s graph (``network`` itself is unchanged)."""
        fast = cls.__new__(cls)
        fast.__dict__.update(network.__dict__)
        return fast

    def _lane_list(self) -> tuple[list[LaneIndex], _LaneGeometry]:
        """Lane indexes in the stock iteration order, and their (cached) geometry."""
        indexes, lanes = [], []
        for _from, to_dict in self.graph.items():
            for _to, lanes_ in to_dict.items():
                for _id, lane in enumerate(lanes_):
                    indexes.append((_from, _to, _id))
                    lanes.append(lane)
        geometry = self.__dict__.get("_geometry")
        if geometry is None or geometry.network_lanes != lanes:
            geometry = self.__dict__["_geometry"] = _LaneGeometry(lanes)
        return indexes, geometry

    def get_closest_lane_index(
        self, position: np.ndarray, heading: float | None = None
    ) -> LaneIndex:
        return self.closest_lane_indices([position], None if heading is None else [heading])[0]

    def closest_lane_indices(self, positions, headings=None) -> list[LaneIndex]:
        """``[get_closest_lane_index(p, h) for p, h in zip(positions, headings)]``, vectorised.

        Stock takes the first lane minimising ``lane.distance_with_heading``.  That lane's
        estimate is within round-off of its distance, so it is among the lanes estimated within
        a margin of the smallest estimate; those candidates are decided by the stock distance,
        in the stock order (usually there is only one, which is then the answer).
        """
        if headings is None:
            headings = [None] * len(positions)
        indexes, geometry = self._lane_list()
        points = np.array(positions, dtype=float)
        if not stock_digest._VERIFIED or not indexes or points.shape != (len(positions), 2):
            return [
                RoadNetwork.get_closest_lane_index(self, p, h) for p, h in zip(positions, headings)
            ]
        x, y = points[:, 0], points[:, 1]
        with_heading = headings[0] is not None
        S, LAT, H, uncertain = geometry.estimate(x, y, headings=with_heading)
        E = np.abs(LAT) + np.maximum(S - geometry.length, 0) + np.maximum(-S, 0)
        finite = np.isfinite(x) & np.isfinite(y)
        if with_heading:
            h = np.array(headings, dtype=float)
            E += np.abs(_wrap_to_pi(h[:, None] - H))
            finite &= np.isfinite(h)
        best = np.where(uncertain, np.inf, E).min(axis=1)
        bound = best + _MARGIN * (1.0 + np.abs(best))
        candidates = uncertain | (E <= bound[:, None])
        single = (candidates.sum(axis=1) == 1).tolist()
        first = candidates.argmax(axis=1).tolist()
        finite = finite.tolist()
        result = []
        for row, (position, heading) in enumerate(zip(positions, headings)):
            if not finite[row] or (heading is None) == with_heading:  # NaN, mixed: stock
                result.append(RoadNetwork.get_closest_lane_index(self, position, heading))
            elif single[row]:
                result.append(indexes[geometry.order[first[row]]])
            else:  # decide with the stock distance; the first minimum in the stock order wins
                best_k, best_d = None, None
                for k in sorted(geometry.order[c] for c in np.flatnonzero(candidates[row])):
                    d = geometry.network_lanes[k].distance_with_heading(position, heading)
                    if best_d is None or d < best_d:
                        best_k, best_d = k, d
                result.append(indexes[best_k])
        return result


def _fast_network(network):
    if network is None or isinstance(network, FastRoadNetwork):
        return network
    if type(network) is RoadNetwork:
        return FastRoadNetwork.sharing(network)
    return network  # a RoadNetwork subclass: keep its own methods


def _positions(objects: list) -> np.ndarray | None:
    """The (n, 2) array of positions, or None if some position is not a 2-vector."""
    try:
        positions = np.array([o.position for o in objects], dtype=float)
    except (ValueError, TypeError):
        return None
    return positions if positions.shape == (len(objects), 2) else None
