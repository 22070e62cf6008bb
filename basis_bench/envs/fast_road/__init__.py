"""A faster highway-env road (and observation) with bit-for-bit identical trajectories.

:class:`FastRoad` is a drop-in subclass of highway-env's :class:`~highway_env.road.road.Road`.
Only roads that *are* a ``FastRoad`` change: nothing in highway-env is patched, so a
``gym.make("highway-fast-v0")`` made beside ours runs the stock code.  Call
:func:`use_fast_road` on a freshly built road (e.g. at the end of an env's ``_create_road``), and
optionally :func:`use_fast_observation` on the env's observation type (after
``define_spaces``), as basis-bench's driving envs do (:mod:`basis_bench.envs.driving`).

Why: highway-env's simulation (neighbour search, the IDM/MOBIL decision code, lane lookup,
collision checks) and its pandas observation are most of the cost of a driving env step; a
FastRoad with the fast observation runs highway-fast and roundabout-v1 about 4x faster
(measurements: ``docs/decisions.md``).

Modules: :mod:`~.stock_digest` (the stock code reproduced, and the check that it is the installed
one), :mod:`~.geometry` (lane geometry estimates, :class:`FastRoadNetwork`), :mod:`~.stock_classes`
(which classes use the stock methods), :mod:`~.frame` (the cached neighbour search),
:mod:`~.road` (:class:`FastRoad`, :func:`use_fast_road`) and :mod:`~.observation`
(:class:`FastKinematicObservation`, :func:`use_fast_observation`).

Why the results are identical
-----------------------------
Every number that reaches the simulation comes out of the same floating-point operations as in
stock highway-env.  Cached values are values stock would recompute from unchanged inputs.
Estimates are only used to *discard* candidates that are out of reach by a margin
(:data:`~.geometry._MARGIN`, 1e-6 m, ~10^6 times their round-off); whatever decides is computed
by the stock code.  The transcribed methods keep stock's expressions, evaluation order and numpy
functions (``np.arcsin``, ``np.power``, ``np.dot``... differ from ``math`` in the last bit on
this machine) and its tie-breaking (front: the last of equally close vehicles in road order;
rear: the first; lanes: the first of equally close ones).  ``tests/test_fast_road.py``
compares whole episodes (highway-fast and roundabout-v1, 15 and 5 Hz, with crashes) stock vs
FastRoad for *exact* equality of observations, rewards, flags and every vehicle's state.
Assumptions (true of every highway-env vehicle and env): ``Vehicle.act()`` moves no vehicle,
and lanes do not change geometry once in a network.

The transcriptions are of highway-env 1.12.1.  At import, a digest of the source of every stock
method reproduced here is compared with the verified one; if highway-env changed, a warning is
issued and FastRoad / FastKinematicObservation run the stock code (correct but not faster).
"""

from __future__ import annotations

from basis_bench.envs.fast_road.geometry import FastRoadNetwork
from basis_bench.envs.fast_road.observation import FastKinematicObservation, use_fast_observation
from basis_bench.envs.fast_road.road import FastRoad, use_fast_road

__all__ = [
    "FastRoad",
    "FastRoadNetwork",
    "FastKinematicObservation",
    "use_fast_road",
    "use_fast_observation",
]
