"""Speed measurements behind ``basis-bench perf``: each of our environments against the raw
simulator it wraps, side by side in one process, on the same seeds and action sequences.

A driving episode of ours freezes after a crash, and frozen steps cost nothing; the raw env ends
the episode instead. So both are reset at the first crash, and only simulated steps are timed.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

import basis_bench  # noqa: F401  (registers the envs)


@dataclass(frozen=True)
class Comparison:
    """Steps per second of one fast or wrapped path against its reference."""

    name: str
    reference: str
    subject: str
    reference_steps_per_s: float
    subject_steps_per_s: float

    @property
    def ratio(self) -> float:
        return self.subject_steps_per_s / self.reference_steps_per_s

    def to_dict(self) -> dict:
        return {**asdict(self), "ratio": self.ratio}


def steps_per_second(make_env: Callable[[], gym.Env], steps: int, seed: int = 0) -> float:
    """Time ``steps`` env steps of uniformly random actions (reset at episode end or crash)."""
    env = make_env()
    actions = np.random.default_rng(seed).integers(env.action_space.n, size=steps)
    episode = 0
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, info = env.step(int(action))
        if terminated or truncated or info.get("crashed", False):
            episode += 1
            env.reset(seed=seed + episode)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def _raw_fruit() -> gym.Env:
    # The same 8x8 room in plain MiniGrid, fully observed like ours.
    from minigrid.wrappers import FullyObsWrapper

    return FullyObsWrapper(gym.make("MiniGrid-Empty-8x8-v0", max_steps=256).unwrapped)


def _raw_highway() -> gym.Env:
    # Stock highway-env, as the layer comparison measures our wrapper, not the fast road.
    config = gym.make("BasisHighway-v0").unwrapped.config
    raw = {k: config[k] for k in ("observation", "action", "duration")}
    return gym.make("highway-fast-v0", config=raw).unwrapped


def _raw_roundabout() -> gym.Env:
    config = gym.make("BasisRoundabout-v0").unwrapped.config
    raw = {k: config[k] for k in ("observation", "action", "duration", "simulation_frequency")}
    return gym.make("roundabout-v1", config=raw).unwrapped


_STOCK = {"BasisHighway-v0": {"fast_sim": False}, "BasisRoundabout-v0": {"fast_sim": False}}


def layer_overhead(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Each basis-bench env against the raw MiniGrid / highway-env env it wraps."""
    cases = [
        ("BasisFruit-v1", "MiniGrid-Empty-8x8-v0 (fully observed)", _raw_fruit, 20_000),
        ("BasisHighway-v0", "highway-fast-v0 (same config)", _raw_highway, 300),
        ("BasisRoundabout-v0", "roundabout-v1 (same config)", _raw_roundabout, 400),
    ]
    results = []
    for env_id, reference, make_raw, steps in cases:
        n = max(10, int(steps * scale))
        raw = steps_per_second(make_raw, n, seed)
        ours = steps_per_second(
            lambda env_id=env_id: gym.make(env_id, **_STOCK.get(env_id, {})).unwrapped, n, seed
        )
        results.append(Comparison(f"{env_id} layer", reference, env_id, raw, ours))
    return results


def batched_fruit(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """The batched Fruit engine (N=256, one core) against the MiniGrid-based BasisFruit-v1."""
    from basis_bench.envs.fruit_vector import measure_fruit_speedup

    r = measure_fruit_speedup(
        num_envs=256,
        steps=max(64, int(4096 * scale)),
        seed=seed,
        single_steps=max(1000, int(20_000 * scale)),
    )
    return [
        Comparison(
            "BasisFruit-v1 batched (N=256)",
            "BasisFruit-v1 (MiniGrid)",
            "FruitVectorEnv",
            r["single_steps_per_s"],
            r["batched_steps_per_s"],
        )
    ]


def fast_highway(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Our driving envs on the fast road (default) against the same env on stock highway-env;
    the trajectories are identical, so both time the same simulation."""
    results = []
    for env_id, steps in (("BasisHighway-v0", 300), ("BasisRoundabout-v0", 400)):
        n = max(10, int(steps * scale))
        stock = steps_per_second(lambda e=env_id: gym.make(e, fast_sim=False).unwrapped, n, seed)
        fast = steps_per_second(lambda e=env_id: gym.make(e).unwrapped, n, seed)
        results.append(
            Comparison(f"{env_id} fast road", "stock highway-env", "FastRoad", stock, fast)
        )
    return results


def async_driving(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Driving envs in an AsyncVectorEnv (one worker per core) against a SyncVectorEnv of as
    many envs in this process; env-steps per second, random actions."""
    workers = os.cpu_count() or 1
    results = []
    for env_id, steps in (("BasisHighway-v0", 150), ("BasisRoundabout-v0", 200)):
        n = max(10, int(steps * scale))
        speeds = {}
        for mode in ("sync", "async"):
            envs = gym.make_vec(env_id, num_envs=workers, vectorization_mode=mode)
            actions = np.random.default_rng(seed).integers(5, size=(n, workers))
            envs.reset(seed=seed)
            start = time.perf_counter()
            for a in actions:
                envs.step(a)
            speeds[mode] = n * workers / (time.perf_counter() - start)
            envs.close()
        results.append(
            Comparison(
                f"{env_id} async x{workers}",
                f"sync x{workers}",
                f"async x{workers}",
                speeds["sync"],
                speeds["async"],
            )
        )
    return results


GROUPS = {
    "layer": layer_overhead,
    "batched": batched_fruit,
    "fast-highway": fast_highway,
    "async": async_driving,
}
"""The comparisons ``basis-bench perf`` runs, by name (``--only``)."""


def machine() -> dict:
    """What the numbers were measured on."""
    return {
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "python": platform.python_version(),
    }
