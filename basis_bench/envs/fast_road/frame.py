"""The frame: what does not change while the vehicles decide (the neighbour search).

Stock ``Road.neighbour_vehicles`` projects every vehicle on the lane at each call (~26 calls per
frame on highway-fast).  While the vehicles decide (``Road.act``) nobody moves, so a FastRoad
opens a :class:`_Frame` for it: each vehicle is projected on each lane at most once (by the
lane's own ``local_coordinates``; vectorised estimates skip the vehicles that are certainly off
the lane) and each searched lane (with its connected segments when
``neighbour_vehicles_connected_lanes`` is on, as in roundabout-v1) becomes a sorted list that
answers every query by bisection, with stock's tie-breaking.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from typing import TYPE_CHECKING

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.road.road import LaneIndex

from basis_bench.envs.fast_road.geometry import _MARGIN, FastRoadNetwork, _positions
from basis_bench.envs.fast_road.stock_classes import _info, _on_lane

if TYPE_CHECKING:
    from basis_bench.envs.fast_road.road import FastRoad


class _Frame:
    """Positions are frozen while ``Road.act`` runs: cache projections and neighbour tables."""

    __slots__ = ("road", "objects", "index", "searched", "coords", "tables", "_maybe")

    def __init__(self, road: FastRoad):
        self.road = road
        # The stock neighbour search iterates over vehicles + objects, in that order.
        self.objects = road.vehicles + road.objects
        self.index = {id(o): i for i, o in enumerate(self.objects)}
        # Landmarks are never neighbours.
        self.searched = [(i, o) for i, o in enumerate(self.objects) if not _info(o).landmark]
        self.coords: dict = {}
        self.tables: dict = {}
        self._maybe = None

    def local(self, lane: AbstractLane, obj) -> tuple[float, float]:
        """``lane.local_coordinates(obj.position)``, computed once per frame."""
        i = self.index.get(id(obj))
        if i is None:
            return lane.local_coordinates(obj.position)
        key = (lane, i)
        coords = self.coords.get(key)
        if coords is None:
            coords = self.coords[key] = lane.local_coordinates(obj.position)
        return coords

    def lane_distance(self, obj, other) -> float:
        """``obj.lane_distance_to(other)``."""
        if not _info(obj).lane_distance or "lane_distance_to" in obj.__dict__:
            return obj.lane_distance_to(other)
        if not other:
            return np.nan
        lane = obj.lane
        if not lane:
            return obj.lane_distance_to(other)
        return self.local(lane, other)[0] - self.local(lane, obj)[0]

    def maybe_on(self, lane: AbstractLane) -> list[bool] | None:
        """For each object, False if it is certainly not ``on_lane(margin=1)`` of ``lane``."""
        if self._maybe is None:
            self._maybe = self._estimate_on_lanes()
        geometry, maybe = self._maybe
        column = geometry.column.get(lane) if geometry is not None else None
        if column is None:
            return None
        return maybe[column]

    def _estimate_on_lanes(self):
        network = self.road.network
        if not self.objects or not isinstance(network, FastRoadNetwork):
            return None, None
        positions = _positions(self.objects)
        if positions is None:
            return None, None
        _, geometry = network._lane_list()
        S, LAT, _, uncertain = geometry.estimate(positions[:, 0], positions[:, 1], headings=False)
        reach = geometry.vehicle_length + _MARGIN
        maybe = (
            uncertain
            | ~np.isfinite(S)
            | ~np.isfinite(LAT)
            | (
                (np.abs(LAT) <= geometry.half_width + (1 + _MARGIN))
                & (S >= -reach)
                & (S < geometry.length + reach)
            )
        )
        return geometry, maybe.T.tolist()

    def table(self, lane_index: LaneIndex) -> tuple[list, list]:
        """Objects found on ``lane_index`` by the stock search, sorted by (position, order)."""
        table = self.tables.get(lane_index)
        if table is None:
            table = self.tables[lane_index] = self._build_table(lane_index)
        return table

    def _build_table(self, lane_index: LaneIndex) -> tuple[list, list]:
        # Same search as Road.neighbour_vehicles, for all objects at once.
        lanes_offsets = [
            (lane, offset, self.maybe_on(lane))
            for lane, offset in self.road._lanes_offsets(lane_index)
        ]
        entries = []
        for i, obj in self.searched:
            for search_lane, offset, maybe in lanes_offsets:
                if maybe is not None and not maybe[i]:
                    continue  # certainly not on this lane
                s_v, lat_v = self.local(search_lane, obj)
                if not _on_lane(search_lane, obj.position, s_v, lat_v, 1):
                    continue
                s_v += offset
                if s_v == s_v:  # a NaN is never chosen by the stock comparisons
                    entries.append((s_v, i))
                break  # matched on this lane, no need to check others
        entries.sort()
        return [e[0] for e in entries], [e[1] for e in entries]

    def neighbours(self, vehicle, lane_index: LaneIndex):
        """The stock ``neighbour_vehicles(vehicle, lane_index)`` answer, by bisection."""
        lane = self.road.network.get_lane(lane_index)
        s = self.local(lane, vehicle)[0]
        keys, order = self.table(lane_index)
        if s != s:
            return None, None
        me = self.index.get(id(vehicle))  # excluded from the search, as in stock
        n = len(keys)
        k = bisect_left(keys, s)
        # Front: the smallest position >= s; stock keeps the *last* of equal ones.
        v_front = None
        j = k + 1 if k < n and order[k] == me else k
        if j < n:
            last = bisect_right(keys, keys[j], j) - 1
            if order[last] == me:
                last -= 1
            v_front = self.objects[order[last]]
        # Rear: the largest position < s; stock keeps the *first* of equal ones.
        v_rear = None
        j = k - 2 if k >= 1 and order[k - 1] == me else k - 1
        if j >= 0:
            first = bisect_left(keys, keys[j], 0, j + 1)
            if order[first] == me:
                first += 1
            v_rear = self.objects[order[first]]
        return v_front, v_rear
