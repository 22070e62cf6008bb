"""The harness's handles: how a :class:`~basis_bench.agents.protocol.PretrainingSuite` and an
:class:`~basis_bench.agents.protocol.IRLProblem` count steps and hide the task.

* :class:`StepCounter`: one budget, shared by every env of a handle;
* the env wrappers: every step is charged, the infos lose the keys that would reveal a reward
  (``reward_features``, ``task``, highway-env's ``rewards``), a task switch on reset is refused,
  and an IRL problem's rewards are 0;
* :class:`PretrainingSuiteHandle` and :class:`IRLProblemHandle`, the implementations of the two
  interfaces, and :func:`make_pretraining_suite` / :func:`make_irl_problem`, which build them
  with the harness's seed streams (:func:`pretraining_env_seed`, :func:`irl_env_seed`).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from basis_bench.agents.protocol import (
    TASK_OBS,
    BudgetExceededError,
    DemonstrationSource,
    IRLProblem,
    PretrainingSuite,
)
from basis_bench.demos import Demonstrations
from basis_bench.envs import env_card, load_entry_point, task_space
from basis_bench.rollouts import irl_env_seed, pretraining_env_seed

__all__ = [
    "IRLProblemHandle",
    "PretrainingSuiteHandle",
    "StepCounter",
    "irl_env_seed",
    "make_irl_problem",
    "make_pretraining_suite",
    "pretraining_env_seed",
]

_HIDDEN_INFO = ("reward_features", "task", "rewards")
"""Info keys an agent never sees: the true reward's features, the task, highway-env's terms."""


# ====================================================================== budgets
class StepCounter:
    """Counts environment steps against a budget; shared by every env of one handle."""

    def __init__(self, limit: int, what: str):
        if isinstance(limit, bool) or not isinstance(limit, int | np.integer) or limit < 0:
            raise ValueError(f"an env-step budget must be a non-negative integer, got {limit!r}")
        self.limit, self.what, self.used = int(limit), what, 0

    @property
    def left(self) -> int:
        return self.limit - self.used

    def charge(self, steps: int) -> None:
        """Count ``steps`` more steps, or raise :class:`BudgetExceededError` (counting none)."""
        if self.used + steps > self.limit:
            raise BudgetExceededError(
                f"the {self.what} budget of {self.limit} environment steps is spent: "
                f"{self.used} used, this call needs {steps} more; check `steps_left` before "
                "stepping"
            )
        self.used += steps

    def __repr__(self) -> str:
        return f"StepCounter({self.what}: {self.used}/{self.limit})"


# ====================================================================== env wrappers
def _strip_info(info: dict) -> dict:
    """A copy of a (single or vector) info dict without the hidden keys, also in final_info."""
    out = {}
    for key, value in info.items():
        if key in _HIDDEN_INFO or (key.startswith("_") and key[1:] in _HIDDEN_INFO):
            continue
        if key == "final_info" and isinstance(value, dict):
            value = _strip_info(value)
        elif key == "final_info" and isinstance(value, np.ndarray) and value.dtype == object:
            value = np.array([_strip_info(v) if isinstance(v, dict) else v for v in value])
        out[key] = value
    return out


def _check_reset_options(options) -> None:
    """A handle's envs keep their task: ``reset(options={"task": ...})`` would let an agent
    switch a pre-training env to any task, the test task included."""
    if options and "task" in options:
        raise ValueError(
            "the task of an env from a pre-training suite or IRL problem is fixed; "
            "reset(options={'task': ...}) is not allowed"
        )


class _HandleEnv(gym.Wrapper):
    """One env of a handle: counts steps, hides reward-revealing infos, optionally zeroes the
    reward."""

    def __init__(self, env: gym.Env, counter: StepCounter, reward_free: bool):
        super().__init__(env)
        self._counter = counter
        self._reward_free = reward_free

    def reset(self, **kwargs):
        _check_reset_options(kwargs.get("options"))
        obs, info = self.env.reset(**kwargs)
        return obs, _strip_info(info)

    def step(self, action):
        self._counter.charge(1)
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, 0.0 if self._reward_free else reward, terminated, truncated, _strip_info(info)

    @property
    def steps_left(self) -> int:
        return self._counter.left


class _HandleVectorEnv(gym.vector.VectorWrapper):
    """A vector env of a handle: each step costs ``num_envs`` steps (see :class:`_HandleEnv`)."""

    def __init__(self, env: gym.vector.VectorEnv, counter: StepCounter, reward_free: bool):
        super().__init__(env)
        self._counter = counter
        self._reward_free = reward_free

    def reset(self, **kwargs):
        _check_reset_options(kwargs.get("options"))
        obs, info = self.env.reset(**kwargs)
        return obs, _strip_info(info)

    def step(self, actions):
        self._counter.charge(self.num_envs)
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        if self._reward_free:
            rewards = np.zeros(self.num_envs)
        return obs, rewards, terminations, truncations, _strip_info(info)

    @property
    def steps_left(self) -> int:
        return self._counter.left


def _placeholder_task(env_id: str) -> dict:
    """A zero-weight task: the reward-free envs are built with it, never with the IRL task."""
    space = task_space(env_id)
    return {
        "name": "reward-free",
        "weights": [0.0] * len(space.terms),
        "params": {p.name: p.low for p in space.params},
    }


def _vector_env(env_id: str, tasks: Sequence, task_obs: str | None, **kwargs):
    """The fastest vector env of ``env_id`` for these per-env tasks: the card's batched engine
    where it has one."""
    entry_point = env_card(env_id).vector_entry_point
    if entry_point is not None:
        engine = load_entry_point(entry_point)
        return engine(len(tasks), task=list(tasks), task_obs=task_obs, **kwargs)
    fns = [
        (lambda task=task: gym.make(env_id, task=task, task_obs=task_obs))  # noqa: B023
        for task in tasks
    ]
    return gym.vector.SyncVectorEnv(fns, **kwargs)


# ====================================================================== handles
@dataclass(frozen=True)
class PretrainingSuiteHandle(PretrainingSuite):
    """The harness's :class:`~basis_bench.agents.protocol.PretrainingSuite` (see there for what
    an agent may call); ``demonstration_source`` backs :meth:`expert_demonstrations`."""

    env_id: str
    num_tasks: int
    env_steps: int
    seed: int = pretraining_env_seed(0)
    progress: bool = False
    demonstration_source: DemonstrationSource | None = field(default=None, repr=False)
    _counter: StepCounter = field(init=False, repr=False, compare=False)
    _demonstrations_used: list = field(init=False, default_factory=list, repr=False, compare=False)

    def __post_init__(self) -> None:
        env_card(self.env_id)  # an unknown env raises
        available = len(task_space(self.env_id).train)
        if not 1 <= self.num_tasks <= available:
            raise ValueError(
                f"num_tasks={self.num_tasks} for {self.env_id}; it has {available} "
                "pre-training tasks"
            )
        object.__setattr__(self, "_counter", StepCounter(self.env_steps, "pre-training"))

    # ------------------------------------------------------------------ budget
    @property
    def steps_used(self) -> int:
        return self._counter.used

    @property
    def steps_left(self) -> int:
        return self._counter.left

    # ------------------------------------------------------------------ envs
    def _task(self, index: int) -> str:
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise ValueError(f"a task index is an integer, got {index!r}")
        if not 0 <= index < self.num_tasks:
            raise ValueError(
                f"task index {index} is out of range: {self.env_id}'s suite has tasks "
                f"0 to {self.num_tasks - 1}"
            )
        return f"train/{int(index)}"

    @staticmethod
    def _check_task_obs(task_obs: str) -> None:
        if task_obs not in TASK_OBS:
            raise ValueError(f"task_obs={task_obs!r}; valid: {', '.join(map(repr, TASK_OBS))}")

    def make_env(self, task_index: int, task_obs: str = "onehot") -> gym.Env:
        self._check_task_obs(task_obs)
        env = gym.make(self.env_id, task=self._task(task_index), task_obs=task_obs)
        return _HandleEnv(env, self._counter, reward_free=False)

    def make_vector_env(
        self, task_indices: Sequence[int], task_obs: str = "onehot", **kwargs
    ) -> gym.vector.VectorEnv:
        self._check_task_obs(task_obs)
        if len(task_indices) < 1:
            raise ValueError("a vector env needs at least one task index")
        tasks = [self._task(k) for k in task_indices]
        env = _vector_env(self.env_id, tasks, task_obs, **kwargs)
        return _HandleVectorEnv(env, self._counter, reward_free=False)

    # ------------------------------------------------------------------ demonstrations
    @property
    def has_demonstrations(self) -> bool:
        return self.demonstration_source is not None

    def expert_demonstrations(
        self, task_index: int, *, transitions: int | None = None, trajectories: int | None = None
    ) -> Demonstrations:
        self._task(task_index)
        if self.demonstration_source is None:
            raise ValueError(
                f"this pre-training suite of {self.env_id} offers no expert demonstrations; "
                "the harness must give a demonstration_source"
            )
        if (transitions is None) == (trajectories is None):
            raise ValueError("give exactly one of transitions=N or trajectories=N")
        demos = self.demonstration_source(int(task_index), transitions, trajectories)
        self._demonstrations_used.append(
            {"task_index": int(task_index), "transitions": len(demos), "episodes": demos.n_episodes}
        )
        return demos

    @property
    def demonstrations_used(self) -> tuple[dict, ...]:
        return tuple(self._demonstrations_used)


@dataclass(frozen=True)
class IRLProblemHandle(IRLProblem):
    """The harness's :class:`~basis_bench.agents.protocol.IRLProblem` (see there for what an
    agent may call): its envs are built with a zero-weight placeholder task, never with the
    demonstrated task."""

    env_id: str
    demonstrations: Demonstrations
    env_steps: int = 0
    gradient_steps: int | None = None
    seed: int = irl_env_seed(0)
    progress: bool = False
    _counter: StepCounter = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        env_card(self.env_id)  # an unknown env raises
        if self.gradient_steps is not None and (
            isinstance(self.gradient_steps, bool)
            or not isinstance(self.gradient_steps, int | np.integer)
            or self.gradient_steps < 0
        ):
            raise ValueError(f"gradient_steps must be None or >= 0, got {self.gradient_steps!r}")
        object.__setattr__(self, "_counter", StepCounter(self.env_steps, "reward-free IRL"))

    @property
    def steps_used(self) -> int:
        return self._counter.used

    @property
    def steps_left(self) -> int:
        return self._counter.left

    def make_env(self) -> gym.Env:
        env = gym.make(self.env_id, task=_placeholder_task(self.env_id))
        return _HandleEnv(env, self._counter, reward_free=True)

    def make_vector_env(self, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
        tasks = [_placeholder_task(self.env_id)] * int(num_envs)
        env = _vector_env(self.env_id, tasks, None, **kwargs)
        return _HandleVectorEnv(env, self._counter, reward_free=True)


# ====================================================================== what the harness calls
def make_pretraining_suite(
    env_id: str,
    env_steps: int,
    seed: int = 0,
    *,
    num_tasks: int | None = None,
    demonstration_source: DemonstrationSource | None = None,
    progress: bool = False,
) -> PretrainingSuite:
    """The harness's pre-training suite for run ``seed`` (envs seeded from
    :func:`pretraining_env_seed`); all of the env's pre-training tasks unless ``num_tasks``."""
    return PretrainingSuiteHandle(
        env_id=env_id,
        num_tasks=len(task_space(env_id).train) if num_tasks is None else num_tasks,
        env_steps=env_steps,
        seed=pretraining_env_seed(seed),
        progress=progress,
        demonstration_source=demonstration_source,
    )


def make_irl_problem(
    env_id: str,
    demonstrations: Demonstrations,
    *,
    env_steps: int = 0,
    gradient_steps: int | None = None,
    seed: int = 0,
    progress: bool = False,
) -> IRLProblem:
    """The harness's IRL problem for run ``seed`` (envs seeded from :func:`irl_env_seed`): the
    demonstrations with an anonymised info (the dataset id names the task, so it becomes
    ``demos-<sha256 prefix of the data's sha256>``)."""
    if not isinstance(demonstrations, Demonstrations):
        raise ValueError(
            f"demonstrations must be basis_bench.demos.Demonstrations, "
            f"got {type(demonstrations).__name__}"
        )
    if demonstrations.info.env_id != env_id:
        raise ValueError(f"the demonstrations are of {demonstrations.info.env_id}, not of {env_id}")
    anonymous = hashlib.sha256(demonstrations.info.data_sha256.encode()).hexdigest()[:16]
    info = dataclasses.replace(demonstrations.info, dataset_id=f"demos-{anonymous}")
    return IRLProblemHandle(
        env_id=env_id,
        demonstrations=dataclasses.replace(demonstrations, info=info),
        env_steps=env_steps,
        gradient_steps=gradient_steps,
        seed=irl_env_seed(seed),
        progress=progress,
    )
