"""BasisRoundabout-v0: multi-task roundabout merging on highway-env's roundabout."""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.roundabout_env import ConnectedLaneRoundaboutEnv

from basis_bench.envs.driving import DRIVING_TERMS, DrivingTaskMixin, driving_task
from basis_bench.tasks import Param, TaskSpace

_WEIGHTS = {"collision": -1.0, "lane": 0.2, "speed": 0.5, "gap": 0.3}


def _task_of(target_speed: float, target_gap: float, preferred_lane: int):
    return driving_task(_WEIGHTS, target_speed, target_gap, preferred_lane)


ROUNDABOUT_TASKS = TaskSpace(
    env_id="BasisRoundabout-v0",
    terms=DRIVING_TERMS,
    params=(
        Param("target_speed", 0, 16, unit="m/s", doc="forward speed to keep"),
        Param("target_gap", 5, 40, unit="m", doc="bumper gap to keep to the vehicle ahead"),
        Param("preferred_lane", 0, 1, integer=True, doc="ring lane, 0 inner, 1 outer"),
    ),
    # As in the highway suite: every task that prefers the test task's lane targets a speed at
    # least 2 m/s away from the test task's, so the test behaviour is not seen in pre-training.
    train_specs=(
        _task_of(4, 15, 0),
        _task_of(6, 30, 1),
        _task_of(8, 10, 0),
        _task_of(8, 25, 1),
        _task_of(12, 15, 0),
        _task_of(12, 30, 0),
        _task_of(14, 8, 0),
        _task_of(16, 10, 1),
        _task_of(16, 20, 0),
        _task_of(4, 35, 1),
    ),
    test_specs=(_task_of(10, 12, 1),),
    # The validation task, where hyper-parameters are chosen, placed like the test task: every
    # task that prefers its lane (the inner one; the test task's is the outer) targets a speed
    # at least 2 m/s away from its 6 m/s (and a gap at least 5 m away from its 25 m), so its
    # behaviour is not seen in pre-training either; it differs from the test task in every
    # parameter. Slower than the test task, it stays longer on the ring, where the lane term
    # counts.
    val_specs=(_task_of(6, 25, 0),),
)


class BasisRoundaboutEnv(DrivingTaskMixin, ConnectedLaneRoundaboutEnv):
    """Merge into a two-lane roundabout and drive it with the speed, gap and lane asked for.

    highway-env's ``roundabout-v1`` (a two-lane ring with four entries, 4 other vehicles; the
    neighbour search follows connected lane segments, so a vehicle ahead across a segment boundary
    is found) with basis-bench's multi-task reward and fixed-horizon crash rule (see
    :mod:`basis_bench.envs.driving`). Changed from highway-env's defaults: 5 Hz simulation (as
    highway-fast; 15 Hz is 2.4x slower), 20 s episodes so the ego drives through the ring to its
    north exit rather than only up to it, target speeds 0, 2, ..., 16 m/s.

    **Observation**: highway-env's Kinematics with absolute coordinates, ``Box(-1, 1, (5, 5),
    float32)``: rows the ego then the 4 nearest others, columns ``presence, x, y, vx, vy``,
    normalised (x, y by 100 m, vx, vy by 20 m/s) and clipped to [-1, 1]. All zeros once crashed.
    With ``task_obs`` set: ``Dict(observation=<that box>, task=Box(float32))``, a one-hot over
    the 10 pre-training tasks or ``[4 weights, 3 scaled parameters]``.

    **Actions**: ``Discrete(5)``: 0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER.

    **Reward**: ``weights . reward_features`` over ``(collision, lane, speed, gap)`` with task
    parameters ``target_speed``, ``target_gap``, ``preferred_lane`` (0 inner ring lane, 1
    outer; entry and exit roads have one lane, where the lane term is 0). Every suite task
    weighs them ``(-1, 0.2, 0.5, 0.3)``; the test task is 10 m/s, 12 m, outer lane; the
    validation task ``val``, on which hyper-parameters are chosen (the test task is for scoring
    only), is 6 m/s, 25 m, inner lane.

    **Termination**: never; **truncation** after ``duration`` (20) steps. A crash freezes the
    episode in an absorbing state until then.

    **Info**: ``reward_features``, ``task``, ``crashed``, ``speed``, ``lane``, ``action``.

    Arguments: as :class:`~basis_bench.envs.highway.BasisHighwayEnv`.

    **Version History**

    * v0 (2026-12-15, input checks): as :class:`~basis_bench.envs.highway.BasisHighwayEnv`'s
      (bad input refused with a one-line ``ValueError``; one action space across resets);
      valid input behaves exactly as before, so the id is unchanged.
    * v0 (2026-12-15): the validation task ``val`` added; additive, every existing task
      behaves as before, so the id is unchanged.
    * v0: initial release.
    """

    task_space = ROUNDABOUT_TASKS

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        utils.update_config(
            config,
            {
                "observation": {
                    "type": "Kinematics",
                    "vehicles_count": 5,
                    "absolute": True,
                    "features_range": {
                        "x": [-100, 100],
                        "y": [-100, 100],
                        "vx": [-20, 20],
                        "vy": [-20, 20],
                    },
                },
                "action": {
                    "type": "DiscreteMetaAction",
                    "target_speeds": np.arange(0.0, 17.0, 2.0).tolist(),
                },
                "simulation_frequency": 5,  # [Hz]
                "duration": 20,  # [steps] at policy_frequency 1 Hz
                "speed_tolerance": 6.0,  # [m/s]
                "gap_tolerance": 15.0,  # [m]
                "gap_range": 60.0,  # [m]
            },
        )
        return config
