"""FastRoad (basis_bench.envs.fast_road) must simulate exactly like stock highway-env.

Each episode test runs a stock env and its FastRoad counterpart side by side with the same seed
and the same seeded random action sequence, for whole episodes (crashes included), and
compares after every step: the number of steps, terminated/truncated, rewards, observations,
and for every vehicle its position, speed, heading, crashed flag, lane and target lane.

Tolerance: **none**.  Floats (observations, rewards, positions, speeds, headings) are compared
for exact equality, atol = rtol = 0, tighter than a round-off tolerance such as atol = 1e-9:
FastRoad evaluates the same floating-point operations as stock and uses estimates only to
discard candidates.  Discrete events (ego lane each step, every vehicle's crashed flag, lane and
target lane, terminated/truncated, episode length) must be equal too.  ~6 s on 2 cores.
"""

from __future__ import annotations

import copy
import inspect

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway-env ids)
import numpy as np
import pytest
from fast_road_support import (
    FastConnectedLaneRoundaboutEnv,
    FastHighwayEnvFast,
    measure_highway_speedup,
)
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.lane import CircularLane, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, Obstacle

from basis_bench.envs.fast_road import (
    FastKinematicObservation,
    FastRoad,
    FastRoadNetwork,
    stock_digest,
    use_fast_road,
)
from basis_bench.envs.fast_road.frame import _Frame
from basis_bench.envs.fast_road.geometry import _clip
from basis_bench.envs.fast_road.stock_classes import _info

# The configs basis-bench uses: highway-fast's (20 vehicles, 3 lanes, 5 Hz, 1 Hz decisions),
# shortened, also at 15 Hz; roundabout-v1's defaults (15 Hz, 11 s), also at 5 Hz.
HIGHWAY_5HZ = {
    "vehicles_count": 20,
    "lanes_count": 3,
    "simulation_frequency": 5,
    "policy_frequency": 1,
    "duration": 30,
}
HIGHWAY_15HZ = dict(HIGHWAY_5HZ, simulation_frequency=15, duration=12)
ROUNDABOUT_15HZ: dict = {}
ROUNDABOUT_5HZ = {"simulation_frequency": 5}


def _vehicle_state(env) -> dict:
    vehicles = env.road.vehicles
    return {
        "position": np.array([v.position for v in vehicles]),
        "speed": np.array([v.speed for v in vehicles], dtype=float),
        "heading": np.array([v.heading for v in vehicles], dtype=float),
        "crashed": [bool(v.crashed) for v in vehicles],
        "lane_index": [v.lane_index for v in vehicles],
        "target_lane_index": [getattr(v, "target_lane_index", None) for v in vehicles],
        "class": [type(v).__name__ for v in vehicles],
    }


def _assert_same_state(stock: dict, fast: dict, where: str) -> None:
    for key in ("crashed", "lane_index", "target_lane_index", "class"):
        assert stock[key] == fast[key], f"{where}: {key}"
    for key in ("position", "speed", "heading"):
        np.testing.assert_array_equal(stock[key], fast[key], err_msg=f"{where}: {key}")


def _run_pair(stock, fast, seed: int, max_steps: int, setup=None) -> dict:
    """Run both envs through one episode; assert equality after every step."""
    obs_s, _ = stock.reset(seed=seed)
    obs_f, _ = fast.reset(seed=seed)
    assert isinstance(fast.road, FastRoad) and not isinstance(stock.road, FastRoad)
    if setup is not None:
        setup(stock)
        setup(fast)
    np.testing.assert_array_equal(obs_s, obs_f)
    _assert_same_state(_vehicle_state(stock), _vehicle_state(fast), f"seed {seed} reset")
    actions = np.random.default_rng(seed).integers(stock.action_space.n, size=max_steps)
    steps, crashed, others_crashed = 0, False, False
    for t, action in enumerate(actions):
        obs_s, reward_s, term_s, trunc_s, _ = stock.step(int(action))
        obs_f, reward_f, term_f, trunc_f, _ = fast.step(int(action))
        where = f"seed {seed} step {t}"
        assert (term_s, trunc_s) == (term_f, trunc_f), where
        assert reward_s == reward_f, where
        np.testing.assert_array_equal(obs_s, obs_f, err_msg=where)
        assert stock.vehicle.lane_index == fast.vehicle.lane_index, where
        _assert_same_state(_vehicle_state(stock), _vehicle_state(fast), where)
        steps += 1
        crashed |= bool(stock.vehicle.crashed)
        others_crashed |= any(v.crashed for v in stock.road.vehicles[1:])
        if term_s or trunc_s:
            break
    return {"steps": steps, "crashed": crashed, "others_crashed": others_crashed}


def _episodes(stock_id: str, fast_class: type, config: dict, seeds, max_steps: int, setup=None):
    stock = gym.make(stock_id, config=copy.deepcopy(config)).unwrapped
    fast = fast_class(config=copy.deepcopy(config))
    try:
        return [_run_pair(stock, fast, seed, max_steps, setup) for seed in seeds]
    finally:
        stock.close()
        fast.close()


@pytest.mark.parametrize(
    "config, seeds, max_steps",
    # Seeds chosen so that both configs have crashes (5 Hz: 0, 3; 15 Hz: 6, 7) and full
    # episodes (5 Hz: 1; 15 Hz: 0).
    [(HIGHWAY_5HZ, (0, 1, 3), 30), (HIGHWAY_15HZ, (0, 6, 7), 12)],
    ids=["5Hz", "15Hz"],
)
def test_highway_fast_trajectories_identical(config, seeds, max_steps):
    results = _episodes("highway-fast-v0", FastHighwayEnvFast, config, seeds, max_steps)
    assert any(r["crashed"] for r in results), "no episode ended in a crash"
    assert any(not r["crashed"] for r in results), "no episode ran to its end"


@pytest.mark.parametrize(
    # Seeds with crashes (15 Hz: 0, 4; 5 Hz: 1, 4, 7) and full episodes (2).
    "config, seeds",
    [(ROUNDABOUT_15HZ, (0, 2, 4)), (ROUNDABOUT_5HZ, (1, 2, 4, 7))],
    ids=["15Hz", "5Hz"],
)
def test_roundabout_v1_trajectories_identical(config, seeds):
    results = _episodes("roundabout-v1", FastConnectedLaneRoundaboutEnv, config, seeds, 11)
    assert any(r["crashed"] for r in results), "no episode ended in a crash"
    assert any(not r["crashed"] for r in results), "no episode ran to its end"


def test_highway_with_obstacles_and_other_vehicle_classes():
    """Obstacles and landmarks on the road; LinearVehicles, which run their own act()."""

    def setup(env):
        road, ego = env.road, env.vehicle
        lane = road.network.get_lane(ego.lane_index)
        s = lane.local_coordinates(ego.position)[0]
        road.objects.append(Obstacle(road, lane.position(s + 60, 0)))
        road.objects.append(Landmark(road, lane.position(s + 30, 0)))

    config = dict(
        HIGHWAY_5HZ,
        duration=12,
        other_vehicles_type="highway_env.vehicle.behavior.LinearVehicle",
    )
    results = _episodes("highway-fast-v0", FastHighwayEnvFast, config, (0, 5), 12, setup)
    assert sum(r["steps"] for r in results) >= 4


def test_stock_envs_are_untouched():
    """Importing fast_road and using a FastRoad changes nothing for plain highway-env envs."""
    fast = FastHighwayEnvFast(config=HIGHWAY_5HZ)
    fast.step(1)
    for env_id in ("highway-fast-v0", "roundabout-v1"):
        env = gym.make(env_id).unwrapped
        env.step(1)
        assert type(env.road) is Road and not isinstance(env.road, FastRoad)
        assert type(env.road.network) is RoadNetwork
        assert type(env.observation_type) is KinematicObservation
        env.close()
    # No method or property of highway-env's classes was replaced.
    for cls in (Road, RoadNetwork, IDMVehicle, ControlledVehicle, Vehicle, KinematicObservation):
        for name, value in vars(cls).items():
            function = value.fget if isinstance(value, property) else value
            if inspect.isfunction(function):
                assert function.__module__.startswith("highway_env"), (cls, name)
    assert np.clip.__module__.startswith("numpy")


def test_use_fast_road_in_place():
    network = RoadNetwork.straight_road_network(3)
    road = Road(network=network, np_random=np.random.RandomState(0))
    vehicle = IDMVehicle.make_on_lane(road, ("0", "1", 1), 10.0, speed=20.0)
    road.vehicles.append(vehicle)
    vehicles_list = road.vehicles
    fast = use_fast_road(road)
    assert fast is road and isinstance(fast, FastRoad) and vehicle.road is fast
    assert fast.vehicles is vehicles_list
    assert isinstance(fast.network, FastRoadNetwork) and fast.network.graph is network.graph
    assert type(network) is RoadNetwork  # the given network itself is not modified
    assert use_fast_road(fast) is fast

    class MyRoad(Road):
        pass

    with pytest.raises(TypeError):
        use_fast_road(MyRoad(network=network))


def test_neighbour_tie_breaking():
    """Equal longitudinal positions: stock picks the last such front and the first such rear."""
    for connected in (False, True):
        road = FastRoad(
            network=RoadNetwork.straight_road_network(2),
            np_random=np.random.RandomState(0),
            neighbour_vehicles_connected_lanes=connected,
        )
        lane = ("0", "1", 0)
        for s in (50.0, 60.0, 60.0, 40.0, 40.0, 60.0, 50.0, 40.0):
            road.vehicles.append(IDMVehicle.make_on_lane(road, lane, s, speed=20.0))
        road.vehicles.append(IDMVehicle.make_on_lane(road, ("0", "1", 1), 50.0, speed=20.0))
        for vehicle in road.vehicles:
            for lane_index in (None, ("0", "1", 0), ("0", "1", 1)):
                expected = Road.neighbour_vehicles(road, vehicle, lane_index)
                got = road.neighbour_vehicles(vehicle, lane_index)
                assert got[0] is expected[0] and got[1] is expected[1]
        # ... and during a frame (Road.act), where the cached tables are used.
        road._frame = frame = _Frame(road)
        try:
            for vehicle in road.vehicles:
                expected = Road.neighbour_vehicles(road, vehicle, None)
                got = frame.neighbours(vehicle, vehicle.lane_index)
                assert got[0] is expected[0] and got[1] is expected[1]
        finally:
            road._frame = None


def test_roads_answer_like_stock_along_an_episode():
    """neighbour_vehicles, close_objects_to, closest lanes and the observation, directly."""
    env = FastConnectedLaneRoundaboutEnv(config={"simulation_frequency": 5})
    env.reset(seed=3)
    road, network = env.road, env.road.network
    rng = np.random.default_rng(0)
    lanes = list(network.lanes_dict())
    for _ in range(8):
        for vehicle in road.vehicles:
            picked = [lanes[k] for k in rng.integers(len(lanes), size=3)]
            for lane_index in [vehicle.lane_index] + picked:
                expected = Road.neighbour_vehicles(road, vehicle, lane_index)
                got = road.neighbour_vehicles(vehicle, lane_index)
                assert got[0] is expected[0] and got[1] is expected[1]
            for distance in (5.0, 20.0, 200.0):
                for see_behind in (False, True):
                    expected = Road.close_objects_to(road, vehicle, distance, 3, see_behind)
                    assert road.close_objects_to(vehicle, distance, 3, see_behind) == expected
        assert type(env.observation_type) is FastKinematicObservation
        np.testing.assert_array_equal(
            env.observation_type.observe(), KinematicObservation.observe(env.observation_type)
        )
        # Random points and headings, some exactly on lane ends and on circle cuts.
        points = rng.uniform(-120, 120, size=(200, 2))
        headings = rng.uniform(-4, 4, size=200)
        for lane in network.lanes_list()[:10]:
            points = np.vstack([points, lane.position(0.0, 0.0), lane.position(lane.length, 0.0)])
            headings = np.append(headings, [0.0, np.pi])
            if isinstance(lane, CircularLane):
                points = np.vstack([points, lane.center + [-lane.radius, 0.0]])
                headings = np.append(headings, -np.pi)
        got = network.closest_lane_indices(list(points), list(headings))
        for p, h, lane_index in zip(points, headings, got):
            assert lane_index == RoadNetwork.get_closest_lane_index(network, p, h)
            expected = RoadNetwork.get_closest_lane_index(network, p)  # without heading
            assert network.get_closest_lane_index(p) == expected
        env.step(int(rng.integers(5)))
    env.close()


def test_straight_closest_lane_ties():
    """A point exactly between two lanes: stock's first lane (np.argmin) must win."""
    network = FastRoadNetwork.sharing(RoadNetwork.straight_road_network(4))
    assert all(isinstance(lane, StraightLane) for lane in network.lanes_list())
    for y in (2.0, 6.0, 10.0, -2.0, 14.0):
        for x in (-10.0, 0.0, 500.0, 10000.0, 10010.0):
            for heading in (None, 0.0, np.pi, -np.pi / 2):
                p = np.array([x, y])
                assert network.get_closest_lane_index(p, heading) == (
                    RoadNetwork.get_closest_lane_index(network, p, heading)
                )


def test_clip_matches_numpy():
    values = [-0.0, 0.0, 1.0, -1.0, 0.5, np.nan, 2.0, -2.0, np.inf, -np.inf, 30.0]
    for x in values:
        for low in (-1, -1.0, 0, 0.0, -0.0):
            for high in (1, 1.0, 0.0, -0.0, 30):
                expected = np.float64(np.clip(x, low, high))
                assert np.float64(_clip(x, low, high)).tobytes() == expected.tobytes()


def test_measure_highway_speedup_runs():
    result = measure_highway_speedup("highway-fast-v0", steps=4, seed=0)
    assert set(result) >= {"stock_steps_per_s", "fast_steps_per_s", "ratio"}
    assert result["identical"] is True
    assert result["stock_steps_per_s"] > 0 and result["fast_steps_per_s"] > 0


def test_fast_paths_are_the_ones_tested():
    """The equality tests above exercise the fast code, not the stock fallbacks."""
    assert stock_digest._VERIFIED, "highway-env's code differs from the one fast_road reproduces"
    env = FastHighwayEnvFast(config=HIGHWAY_5HZ)
    kinds = {_info(v).act for v in env.road.vehicles}
    assert kinds == {"controlled", "idm"}
    assert all(_info(v).step for v in env.road.vehicles)
    assert type(env.observation_type) is FastKinematicObservation
    env.close()


def test_unverified_highway_env_falls_back_to_stock(monkeypatch):
    monkeypatch.setattr(stock_digest, "_VERIFIED", False)
    results = _episodes("highway-fast-v0", FastHighwayEnvFast, HIGHWAY_5HZ, (0,), 4)
    assert results[0]["steps"] == 4
