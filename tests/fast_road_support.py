"""Test support for tests/test_fast_road.py: FastRoad versions of highway-env envs, and a timer.

:class:`FastHighwayEnvFast` / :class:`FastConnectedLaneRoundaboutEnv` are highway-fast-v0 and
roundabout-v1 on a :class:`~basis_bench.envs.fast_road.FastRoad` with the fast observation, to
run beside the stock envs.  :func:`measure_highway_speedup` times stock against FastRoad (the
numbers it gave are in ``docs/decisions.md``); to rerun it from the repository root::

    PYTHONPATH=.:tests python -c "import fast_road_support as s; \\
        print(s.measure_highway_speedup('highway-fast-v0', steps=300, seed=0))"
"""

from __future__ import annotations

import copy
import time

import numpy as np
from highway_env.envs.highway_env import HighwayEnvFast
from highway_env.envs.roundabout_env import ConnectedLaneRoundaboutEnv

from basis_bench.envs.fast_road import use_fast_observation, use_fast_road


class _FastEnvMixin:
    """Puts an env's road on a FastRoad and (if ``fast_observation``) its observation too."""

    fast_observation = True

    def define_spaces(self) -> None:
        super().define_spaces()
        if self.fast_observation:
            self.observation_type = use_fast_observation(self.observation_type)


class FastHighwayEnvFast(_FastEnvMixin, HighwayEnvFast):
    """highway-env's ``highway-fast-v0`` (:class:`HighwayEnvFast`) on a :class:`FastRoad`."""

    def _create_road(self) -> None:
        super()._create_road()
        self.road = use_fast_road(self.road)


class FastConnectedLaneRoundaboutEnv(_FastEnvMixin, ConnectedLaneRoundaboutEnv):
    """highway-env's ``roundabout-v1`` (:class:`ConnectedLaneRoundaboutEnv`) on a FastRoad."""

    def _make_road(self) -> None:
        super()._make_road()
        self.road = use_fast_road(self.road)


_FAST_CLASSES = {
    HighwayEnvFast: FastHighwayEnvFast,
    ConnectedLaneRoundaboutEnv: FastConnectedLaneRoundaboutEnv,
}


def _fast_class(stock_class: type, fast_observation: bool) -> type:
    """The FastRoad counterpart of a highway-env env class."""
    base = _FAST_CLASSES.get(stock_class)
    if base is None:  # any env whose road is a plain Road, converted after each reset

        def _reset(self) -> None:
            stock_class._reset(self)
            self.road = use_fast_road(self.road)

        base = type(f"Fast{stock_class.__name__}", (_FastEnvMixin, stock_class), {"_reset": _reset})
    return type(base.__name__, (base,), {"fast_observation": fast_observation})


def _timed_lockstep(envs: dict, steps: int, seed: int) -> tuple[dict, dict]:
    """Step all ``envs`` in turn with the same seeded random actions (each env resets with
    ``seed + k`` after its k-th episode).  Interleaving the envs step by step exposes them to
    the same machine load.  Returns the time spent in ``step`` and a trace of each env."""
    first = next(iter(envs.values()))
    actions = np.random.default_rng(seed).integers(first.action_space.n, size=steps)
    elapsed = dict.fromkeys(envs, 0.0)
    traces = {name: [env.reset(seed=seed)[0].tobytes()] for name, env in envs.items()}
    episodes = dict.fromkeys(envs, 0)
    for action in actions:
        for name, env in envs.items():
            start = time.perf_counter()
            obs, reward, terminated, truncated, _ = env.step(int(action))
            elapsed[name] += time.perf_counter() - start
            traces[name].append((obs.tobytes(), float(reward), terminated, truncated))
            if terminated or truncated:
                episodes[name] += 1
                traces[name].append(env.reset(seed=seed + episodes[name])[0].tobytes())
    return elapsed, traces


def measure_highway_speedup(
    env_name: str, steps: int, seed: int, config: dict | None = None
) -> dict:
    """Time stock highway-env against FastRoad on the same config, in this process.

    ``env_name`` is a highway-env id (``"highway-fast-v0"``, ``"roundabout-v1"``, or any env
    on a plain Road) and ``config`` overrides its defaults.  The three variants (stock,
    FastRoad + :class:`FastKinematicObservation`, FastRoad alone) run ``steps`` env steps each
    with the same seeded action sequence (resetting with ``seed + k`` after the k-th episode),
    interleaved step by step so that they share the machine load; only ``env.step`` is timed.
    Returns::

        {"stock_steps_per_s", "fast_steps_per_s", "ratio",     # FastRoad + fast observation
         "road_only_steps_per_s", "road_only_ratio",          # FastRoad alone (use_fast_road)
         "identical": bool}                                   # all three traces equal

    The measured numbers are in ``docs/decisions.md`` (about 4x with the fast
    observation, 2.3-2.9x with the road alone, on highway-fast).
    """
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the highway-env ids)

    probe = gym.make(env_name, config=copy.deepcopy(config or {})).unwrapped
    stock_class, full_config = type(probe), probe.config
    probe.close()
    envs = {
        "stock": stock_class,
        "fast": _fast_class(stock_class, fast_observation=True),
        "road_only": _fast_class(stock_class, fast_observation=False),
    }
    envs = {name: cls(config=copy.deepcopy(full_config)) for name, cls in envs.items()}
    _timed_lockstep(envs, min(steps, 5), seed)  # warm-up (imports, caches)
    elapsed, traces = _timed_lockstep(envs, steps, seed)
    for env in envs.values():
        env.close()
    per_s = {name: steps / seconds for name, seconds in elapsed.items()}
    return {
        "stock_steps_per_s": per_s["stock"],
        "fast_steps_per_s": per_s["fast"],
        "ratio": per_s["fast"] / per_s["stock"],
        "road_only_steps_per_s": per_s["road_only"],
        "road_only_ratio": per_s["road_only"] / per_s["stock"],
        "identical": traces["stock"] == traces["fast"] == traces["road_only"],
    }
