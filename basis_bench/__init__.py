"""basis-bench: a benchmark suite for inverse reinforcement learning around BASIS.

Importing the package registers its gymnasium environments ``BasisFruit-v1``,
``BasisHighway-v0`` and ``BasisRoundabout-v0`` from their cards (:mod:`basis_bench.envs.cards`);
``gym.make("basis_bench:BasisFruit-v1")`` imports it for you.
"""

from basis_bench.envs import ENV_IDS, register_envs, task_space
from basis_bench.tasks import Param, Task, TaskSpace
from basis_bench.version import __version__

__all__ = ["ENV_IDS", "Param", "Task", "TaskSpace", "register_envs", "task_space", "__version__"]

register_envs()
