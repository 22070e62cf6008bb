"""Speed measurements behind ``basis-bench perf``: each of our environments against the raw
simulator it wraps, side by side in one process, on the same seeds and action sequences.

A driving episode of ours freezes after a crash, and frozen steps cost nothing; the raw env ends
the episode instead. So both are reset at the first crash, and only simulated steps are timed.

What each built-in env is compared against, and over how many steps, is the table
:data:`COMPARED_AGAINST`; the groups of :data:`GROUPS` (``--only``) read it and never branch on
an env id.
"""

from __future__ import annotations

import functools
import os
import platform
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np

import basis_bench  # noqa: F401  (registers the envs)
from basis_bench.envs import env_ids, env_spaces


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


def _raw_fruit(env_id: str) -> gym.Env:
    # The same 8x8 room in plain MiniGrid, fully observed like ours.
    from minigrid.wrappers import FullyObsWrapper

    return FullyObsWrapper(gym.make("MiniGrid-Empty-8x8-v0", max_steps=256).unwrapped)


def _raw_driving(env_id: str, *, raw_id: str, keys: tuple[str, ...]) -> gym.Env:
    """Stock highway-env's ``raw_id`` with our env's values of the config ``keys`` (stock
    highway-env, as the layer comparison measures our wrapper, not the fast road)."""
    config = gym.make(env_id).unwrapped.config
    return gym.make(raw_id, config={k: config[k] for k in keys}).unwrapped


@dataclass(frozen=True)
class EnvComparisons:
    """What ``basis-bench perf`` compares one environment against, and over how many steps (at
    ``--scale 1``). These are measurement definitions, not facts of the env, so they live here
    rather than on its card.

    Attributes:
        reference: the raw env the ``layer`` comparison times ours against (a label).
        make_reference: ``make_reference(env_id)`` builds that raw env.
        layer_steps: env steps of the ``layer`` comparison.
        stock: ``gym.make`` keyword arguments that select the stock simulator where the env has
            a fast one (the ``layer`` comparison times ours on it; ``None``: no fast path).
        fast_road_steps: env steps of the ``fast-highway`` comparison (0: not compared).
        async_steps: vector steps of the ``async`` comparison (0: not compared).
    """

    reference: str
    make_reference: Callable[[str], gym.Env]
    layer_steps: int
    stock: Mapping[str, Any] | None = None
    fast_road_steps: int = 0
    async_steps: int = 0


_DRIVING_KEYS = ("observation", "action", "duration")

COMPARED_AGAINST: Mapping[str, EnvComparisons] = MappingProxyType(
    {
        "BasisFruit-v1": EnvComparisons(
            reference="MiniGrid-Empty-8x8-v0 (fully observed)",
            make_reference=_raw_fruit,
            layer_steps=20_000,
        ),
        "BasisHighway-v0": EnvComparisons(
            reference="highway-fast-v0 (same config)",
            make_reference=functools.partial(
                _raw_driving, raw_id="highway-fast-v0", keys=_DRIVING_KEYS
            ),
            layer_steps=300,
            stock={"fast_sim": False},
            fast_road_steps=300,
            async_steps=150,
        ),
        "BasisRoundabout-v0": EnvComparisons(
            reference="roundabout-v1 (same config)",
            make_reference=functools.partial(
                _raw_driving, raw_id="roundabout-v1", keys=(*_DRIVING_KEYS, "simulation_frequency")
            ),
            layer_steps=400,
            stock={"fast_sim": False},
            fast_road_steps=400,
            async_steps=200,
        ),
    }
)
"""What each built-in env is compared against, by env id; ``basis-bench perf`` measures the
registered envs (:func:`~basis_bench.envs.env_ids`, in that order) that have a row here."""


def _compared(field: str) -> list[tuple[str, EnvComparisons]]:
    """The registered envs with a row here whose ``field`` is set, in registration order."""
    rows = [(e, COMPARED_AGAINST[e]) for e in env_ids() if e in COMPARED_AGAINST]
    return [(e, row) for e, row in rows if getattr(row, field)]


def layer_overhead(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Each basis-bench env against the raw MiniGrid / highway-env env it wraps."""
    results = []
    for env_id, row in _compared("layer_steps"):
        n = max(10, int(row.layer_steps * scale))
        raw = steps_per_second(functools.partial(row.make_reference, env_id), n, seed)
        ours = steps_per_second(
            lambda env_id=env_id, row=row: gym.make(env_id, **(row.stock or {})).unwrapped, n, seed
        )
        results.append(Comparison(f"{env_id} layer", row.reference, env_id, raw, ours))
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
    for env_id, row in _compared("fast_road_steps"):
        n = max(10, int(row.fast_road_steps * scale))
        stock = steps_per_second(
            lambda e=env_id, row=row: gym.make(e, **(row.stock or {})).unwrapped, n, seed
        )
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
    for env_id, row in _compared("async_steps"):
        n = max(10, int(row.async_steps * scale))
        n_actions = int(env_spaces(env_id)[1].n)
        speeds = {}
        for mode in ("sync", "async"):
            envs = gym.make_vec(env_id, num_envs=workers, vectorization_mode=mode)
            actions = np.random.default_rng(seed).integers(n_actions, size=(n, workers))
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
