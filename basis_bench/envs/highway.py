"""BasisHighway-v0: multi-task highway driving on highway-env's highway-fast settings."""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.highway_env import HighwayEnvFast

from basis_bench.envs.driving import DRIVING_TERMS, DrivingTaskMixin, driving_task
from basis_bench.tasks import Param, TaskSpace

# The same weights for every task; tasks differ in what they ask of speed, gap and lane.
_WEIGHTS = {"collision": -1.0, "lane": 0.3, "speed": 0.4, "gap": 0.3}


def _task_of(target_speed: float, target_gap: float, preferred_lane: int):
    return driving_task(_WEIGHTS, target_speed, target_gap, preferred_lane)


HIGHWAY_TASKS = TaskSpace(
    env_id="BasisHighway-v0",
    terms=DRIVING_TERMS,
    params=(
        Param("target_speed", 16, 32, unit="m/s", doc="forward speed to keep"),
        Param("target_gap", 5, 50, unit="m", doc="bumper gap to keep to the vehicle ahead"),
        Param("preferred_lane", 0, 2, integer=True, doc="lane to drive in, 0 the leftmost"),
    ),
    # (target speed, target gap, preferred lane): spread over the space. The test behaviour is
    # not seen in pre-training (the paper's premise): every task that prefers the test task's
    # lane targets a speed at least 2 m/s away from the test task's.
    train_specs=(
        _task_of(20, 20, 0),
        _task_of(20, 40, 2),
        _task_of(22, 25, 1),
        _task_of(24, 10, 1),
        _task_of(24, 30, 2),
        _task_of(26, 15, 1),
        _task_of(28, 35, 2),
        _task_of(30, 20, 1),
        _task_of(30, 40, 0),
        _task_of(32, 10, 2),
    ),
    # The paper's test task: 28 m/s, 10 m to the vehicle ahead, left lane.
    test_specs=(_task_of(28, 10, 0),),
    # The validation task, where hyper-parameters are chosen, placed like the test task: every
    # task that prefers its lane (the right one; the test task's is the left) targets a speed
    # at least 2 m/s away from its 22 m/s (and a gap at least 5 m away from its 15 m), so its
    # behaviour is not seen in pre-training either; it differs from the test task in every
    # parameter.
    val_specs=(_task_of(22, 15, 2),),
)


class BasisHighwayEnv(DrivingTaskMixin, HighwayEnvFast):
    """Drive a three-lane highway with the speed, gap and lane that the task asks for.

    highway-env's ``highway-fast-v0`` (20 other vehicles, 3 lanes, 5 Hz simulation, 1 Hz
    decisions, 30 s episodes) with basis-bench's multi-task reward and fixed-horizon crash rule
    (see :mod:`basis_bench.envs.driving`).

    **Observation**: highway-env's Kinematics, ``Box(-1, 1, (5, 5), float32)``: rows the ego
    vehicle then the 4 nearest others, columns ``presence, x, y, vx, vy``; the ego row absolute,
    the others relative to it, normalised (x by 200 m, y by 12 m (3 lanes of 4 m), vx and vy by
    80 m/s) and clipped to [-1, 1]. All zeros once crashed. With ``task_obs`` set:
    ``Dict(observation=<that box>, task=Box(float32))``, a one-hot over the 10 pre-training
    tasks (``"onehot"``) or ``[4 weights, target_speed, target_gap, preferred_lane scaled to
    [0, 1]]`` (``"vector"``).

    **Actions**: ``Discrete(5)``: 0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER; the
    target speeds are 16, 18, ..., 32 m/s.

    **Reward**: ``weights . reward_features`` over ``(collision, lane, speed, gap)`` with task
    parameters ``target_speed``, ``target_gap``, ``preferred_lane``. Every suite task weighs them
    ``(-1, 0.3, 0.4, 0.3)``. Pre-training tasks ``train/0-9`` differ in their parameters; the test
    task ``test`` is the paper's (28 m/s, 10 m, left lane 0); the validation task ``val``, on
    which hyper-parameters are chosen (the test task is for scoring only), asks for 22 m/s,
    15 m, right lane 2.

    **Termination**: never; **truncation** after ``duration`` (30) steps. A crash freezes the
    episode in an absorbing state until then.

    **Info**: ``reward_features`` (float64 array of 4), ``task``, ``crashed``, ``speed``, ``lane``,
    ``action``.

    Arguments:
        task: a task name (``"train/3"``, ``"val"``, ``"test"``), a
            :class:`~basis_bench.tasks.Task` or a mapping ``{"weights": ..., "params": ...}``;
            ``reset(options={"task": ...})`` switches.
        task_obs: ``None`` (default), ``"onehot"`` or ``"vector"``.
        config: overrides of :meth:`default_config` (highway-env's knobs and ours).
        render_mode: ``"rgb_array"`` or ``"human"`` (set ``SDL_VIDEODRIVER=offscreen`` headless).
        fast_sim: simulate with basis-bench's faster, trajectory-identical road (default) or
            with stock highway-env (for comparison).

    **Version History**

    * v0 (2026-12-15, input checks): bad input is refused with a one-line ``ValueError`` naming
      the field and what is valid, where it was accepted before: task weights that are not
      real numbers (``"1"``, ``True``), not finite or outside ``[-1e6, 1e6]``; a ``config``
      key it does not have, or ``duration``, ``speed_tolerance``, ``gap_tolerance``,
      ``gap_range``, ``policy_frequency``, ``simulation_frequency`` not positive finite
      numbers (or fewer simulation steps than decisions); an unknown ``render_mode``, a
      non-bool ``fast_sim``; an unknown ``reset`` option (valid: ``task``, ``config``). A step
      before ``reset`` or past truncation raises ``ResetNeeded`` (it went on before), ``step``
      or ``reset`` after ``close`` ``EnvClosed`` (:mod:`basis_bench.envs.multitask`; both are
      ``ValueError``). ``env.action_space`` (and ``observation_space``) is now one object
      across resets, so a seed given with ``env.action_space.seed(...)`` holds (highway-env
      built a new, unseeded space on every reset). Valid input behaves exactly as before, so
      the id is unchanged.
    * v0 (2026-12-15): the validation task ``val`` added; additive, every existing task
      behaves as before, so the id is unchanged.
    * v0: initial release.
    """

    task_space = HIGHWAY_TASKS

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        utils.update_config(
            config,
            {
                "observation": {"type": "Kinematics", "vehicles_count": 5},
                "action": {
                    "type": "DiscreteMetaAction",
                    "target_speeds": np.arange(16.0, 33.0, 2.0).tolist(),
                },
                "duration": 30,  # [steps] at policy_frequency 1 Hz
                "speed_tolerance": 8.0,  # [m/s] speed error at which the speed term reaches 0
                "gap_tolerance": 20.0,  # [m] gap error at which the gap term reaches 0
                "gap_range": 100.0,  # [m] a vehicle further ahead does not count for the gap
            },
        )
        return config
