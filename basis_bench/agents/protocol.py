"""The agent protocol: what the harness hands an IRL agent, and what an agent must do.

An agent (a subclass of :class:`Agent`) is built with ``Agent(env_id, seed, config=None)`` and
then

1. **pre-trains** on the env's pre-training tasks, with their rewards, through a
   :class:`PretrainingSuite` (``agent.pretrain(suite)``; the default does nothing);
2. shares what pre-training produced as a dict of tensors (``pretrained_state()`` /
   ``load_pretrained_state(state)``), which the harness caches per (agent, env, seed, config)
   with :func:`~basis_bench.agents.cache.pretrain_or_load`;
3. **fits** demonstrations of a new task, given as an :class:`IRLProblem`: the demonstrations
   (no rewards, no task), a budget of reward-free environment steps (may be 0) and a budget of
   gradient steps (``agent.fit(problem)``);
4. returns its **inferred reward** for batches of ``(s, a, s')`` (``agent.reward(obs, actions,
   next_obs)``), or ``None`` when it has none (``has_reward = False``, e.g. behavioural cloning);
5. **acts**: ``agent.act(obs, rng) -> int`` on the task's plain observation.

The harness, not the agent, owns budgets, seeds and evaluation: the handles count every
environment step against their budget and raise :class:`BudgetExceededError` past it.

**What an agent can reach.** The pre-training suite gives envs of the pre-training tasks whose
observations carry the task (a one-hot over the suite, or the task's weight vector) and whose
rewards are the true pre-training rewards; the reward *features* are stripped from their infos,
since they would hand the agent the true reward basis of every task, the test task included. The
IRL problem gives envs built with a zero-weight placeholder task (the envs' dynamics do not
depend on the task), so the demonstrated task's reward is not anywhere in the object graph an
agent receives: rewards are 0, ``reward_features`` and ``task`` are stripped from infos, the
observation has no task, and the demonstrations carry no rewards and an anonymised dataset id
(``tests/test_agents.py`` walks that graph). The benchmark's suites are public code, so an agent
*could* import a test task's definition; that is cheating by construction, not a leak, and a
submission that does it is rejected.

A third-party agent fits in one file; see :mod:`basis_bench.agents.example`.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from basis_bench.budgets import Budgets
from basis_bench.demos import Demonstrations
from basis_bench.envs import env_card, load_entry_point, task_space

__all__ = [
    "PRETRAIN_SEED_BASE",
    "TASK_OBS",
    "Agent",
    "AgentConfig",
    "BudgetExceededError",
    "Budgets",
    "DemonstrationSource",
    "IRLProblem",
    "PretrainingSuite",
    "StepCounter",
    "make_irl_problem",
    "make_pretraining_suite",
]

TASK_OBS = ("onehot", "vector")
"""The task observations a pre-training env can carry."""

PRETRAIN_SEED_BASE = 1_000_000_000
"""Pre-training env seeds start here (``PRETRAIN_SEED_BASE + seed * 10_000``), far from the demo
and eval seed streams of :mod:`basis_bench.demos.collect` (``seed * 1_000_000 + i``)."""

_HIDDEN_INFO = ("reward_features", "task", "rewards")
"""Info keys an agent never sees: the true reward's features, the task, highway-env's terms."""


# ====================================================================== budgets
class BudgetExceededError(RuntimeError):
    """An agent asked for more environment steps than its budget allows."""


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
DemonstrationSource = Callable[[int, int | None, int | None], Demonstrations]
"""``source(task_index, transitions, trajectories) -> Demonstrations`` of pre-training task
``task_index``'s expert (the harness decides which expert and which seeds)."""


@dataclass(frozen=True)
class PretrainingSuite:
    """The pre-training tasks of one env, as the harness gives them to ``Agent.pretrain``.

    Envs made here are pre-training task ``k`` (``train/k``) of ``env_id`` with the task in the
    observation (``task_obs="onehot"``, the paper's input, or ``"vector"``, the task's weights
    and scaled parameters) and the true reward of that task; ``reward_features`` and ``task`` are
    not in their infos. Every step of every env counts against ``env_steps``; past it they raise
    :class:`BudgetExceededError`.

    Attributes:
        env_id: the environment id.
        num_tasks: ``K``, the number of pre-training tasks (indices ``0 .. K-1``).
        env_steps: the environment-step budget of pre-training, all envs together.
        seed: seed the envs' resets with this (``env.reset(seed=suite.seed)``); it is the
            harness's pre-training stream, disjoint from demonstration and evaluation seeds.
        progress: the harness asks for progress bars.
    """

    env_id: str
    num_tasks: int
    env_steps: int
    seed: int = PRETRAIN_SEED_BASE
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
        """An env of pre-training task ``task_index`` (see the class docstring)."""
        self._check_task_obs(task_obs)
        env = gym.make(self.env_id, task=self._task(task_index), task_obs=task_obs)
        return _HandleEnv(env, self._counter, reward_free=False)

    def make_vector_env(
        self, task_indices: Sequence[int], task_obs: str = "onehot", **kwargs
    ) -> gym.vector.VectorEnv:
        """A vector env with env ``i`` on pre-training task ``task_indices[i]``.

        Fruit gets the batched :class:`~basis_bench.envs.fruit_vector.FruitVectorEnv`, the
        driving envs a ``SyncVectorEnv``; ``kwargs`` go to that class (``autoreset_mode``, ...).
        Each step costs ``len(task_indices)`` env steps.
        """
        self._check_task_obs(task_obs)
        if len(task_indices) < 1:
            raise ValueError("a vector env needs at least one task index")
        tasks = [self._task(k) for k in task_indices]
        env = _vector_env(self.env_id, tasks, task_obs, **kwargs)
        return _HandleVectorEnv(env, self._counter, reward_free=False)

    # ------------------------------------------------------------------ demonstrations
    @property
    def has_demonstrations(self) -> bool:
        """Whether :meth:`expert_demonstrations` is available in this suite."""
        return self.demonstration_source is not None

    def expert_demonstrations(
        self, task_index: int, *, transitions: int | None = None, trajectories: int | None = None
    ) -> Demonstrations:
        """Expert demonstrations of pre-training task ``task_index`` (for multi-task IRL
        pre-training); the harness records each call (:attr:`demonstrations_used`).

        Raises:
            ValueError: the harness gave no demonstrations, or a bad index or amount.
        """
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
        """One record per :meth:`expert_demonstrations` call: task index, transitions, episodes."""
        return tuple(self._demonstrations_used)


@dataclass(frozen=True)
class IRLProblem:
    """Demonstrations of a new task, as the harness gives them to ``Agent.fit``.

    Attributes:
        env_id: the environment id.
        demonstrations: the expert's transitions; no rewards, no task, an anonymised dataset id.
        env_steps: reward-free environment steps the agent may take (0: none).
        gradient_steps: the gradient-step budget of ``fit`` (``None``: the agent's default).
        seed: seed the envs' resets with this.
        progress: the harness asks for progress bars.
    """

    env_id: str
    demonstrations: Demonstrations
    env_steps: int = 0
    gradient_steps: int | None = None
    seed: int = PRETRAIN_SEED_BASE + 5_000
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
        """A reward-free env: reward 0, no task in the observation, no reward infos."""
        env = gym.make(self.env_id, task=_placeholder_task(self.env_id))
        return _HandleEnv(env, self._counter, reward_free=True)

    def make_vector_env(self, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
        """``num_envs`` reward-free envs as one vector env (each step costs ``num_envs``)."""
        tasks = [_placeholder_task(self.env_id)] * int(num_envs)
        env = _vector_env(self.env_id, tasks, None, **kwargs)
        return _HandleVectorEnv(env, self._counter, reward_free=True)


def make_pretraining_suite(
    env_id: str,
    env_steps: int,
    seed: int = 0,
    *,
    num_tasks: int | None = None,
    demonstration_source: DemonstrationSource | None = None,
    progress: bool = False,
) -> PretrainingSuite:
    """The harness's pre-training suite for run ``seed`` (envs seeded from the pre-training
    stream ``PRETRAIN_SEED_BASE + seed * 10_000``)."""
    return PretrainingSuite(
        env_id=env_id,
        num_tasks=len(task_space(env_id).train) if num_tasks is None else num_tasks,
        env_steps=env_steps,
        seed=PRETRAIN_SEED_BASE + int(seed) * 10_000,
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
    """The harness's IRL problem for run ``seed``: the demonstrations with an anonymised info
    (the dataset id names the task, so it becomes ``demos-<data sha256 prefix>``)."""
    if not isinstance(demonstrations, Demonstrations):
        raise ValueError(
            f"demonstrations must be basis_bench.demos.Demonstrations, "
            f"got {type(demonstrations).__name__}"
        )
    if demonstrations.info.env_id != env_id:
        raise ValueError(f"the demonstrations are of {demonstrations.info.env_id}, not of {env_id}")
    anonymous = hashlib.sha256(demonstrations.info.data_sha256.encode()).hexdigest()[:16]
    info = dataclasses.replace(demonstrations.info, dataset_id=f"demos-{anonymous}")
    return IRLProblem(
        env_id=env_id,
        demonstrations=dataclasses.replace(demonstrations, info=info),
        env_steps=env_steps,
        gradient_steps=gradient_steps,
        seed=PRETRAIN_SEED_BASE + int(seed) * 10_000 + 5_000,
        progress=progress,
    )


# ====================================================================== agents
class AgentConfig:
    """Base of agent configs: frozen dataclasses with per-env defaults.

    A subclass is a ``@dataclass(frozen=True)``. Its per-env defaults come from the env cards:
    ``EnvCard.agent_defaults[DEFAULTS_KEY]`` (built-in agents), then the class attribute
    ``ENV_DEFAULTS`` (``{env id: {field: value}}``, for agents outside this package); :meth:`for_env`
    applies them, then the caller's overrides.
    """

    DEFAULTS_KEY: ClassVar[str | None] = None
    ENV_DEFAULTS: ClassVar[Mapping[str, Mapping[str, Any]]] = {}

    @classmethod
    def for_env(cls, env_id: str, **overrides):
        """The defaults for ``env_id``, then ``overrides`` (unknown names raise)."""
        names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = set(overrides) - names
        if unknown:
            raise ValueError(
                f"unknown {cls.__name__} field(s) {sorted(unknown)}; "
                f"valid: {', '.join(sorted(names))}"
            )
        card = env_card(env_id).agent_defaults.get(cls.DEFAULTS_KEY, {}) if cls.DEFAULTS_KEY else {}
        defaults = {**card, **cls.ENV_DEFAULTS.get(env_id, {})}
        return cls(**{**defaults, **overrides})  # type: ignore[call-arg]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)  # type: ignore[call-overload]


class Agent:
    """The base class of every IRL agent (see the module docstring for the life cycle).

    Subclasses set ``name``, ``has_reward`` and optionally ``config_class`` (an
    :class:`AgentConfig` dataclass); ``self.config`` is then ``config_class.for_env(env_id)``
    updated by ``config`` (an instance, or a dict of overrides). They implement :meth:`fit`,
    :meth:`act` and, when ``has_reward``, :meth:`reward`; agents that pre-train also implement
    :meth:`pretrain`, :meth:`pretrained_state` and :meth:`load_pretrained_state`.
    """

    name: ClassVar[str] = "agent"
    has_reward: ClassVar[bool] = False
    config_class: ClassVar[type | None] = None

    def __init__(self, env_id: str, seed: int, config=None):
        env_card(env_id)  # an unknown env raises
        self.env_id, self.seed = env_id, int(seed)
        self.config = self._resolve_config(config)

    def _resolve_config(self, config):
        cls = self.config_class
        if cls is None:
            if config not in (None, {}):
                raise ValueError(f"agent {self.name!r} takes no config, got {config!r}")
            return None
        if config is None or isinstance(config, Mapping):
            return cls.for_env(self.env_id, **dict(config or {}))
        if not isinstance(config, cls):
            raise ValueError(
                f"agent {self.name!r} takes a {cls.__name__} or a dict of overrides, "
                f"got {type(config).__name__}"
            )
        return config

    # ------------------------------------------------------------------ pre-training
    def pretrain(self, suite: PretrainingSuite) -> None:
        """Pre-train on the suite's tasks (default: nothing)."""

    def pretrained_state(self) -> dict | None:
        """What pre-training produced, as a (nested) dict of tensors; ``None``: nothing."""
        return None

    def load_pretrained_state(self, state: dict) -> None:
        """Restore :meth:`pretrained_state` (instead of calling :meth:`pretrain`)."""

    def pretrain_key(self) -> dict:
        """What pre-training depends on besides env, seed and budget (for the cache key): the
        config by default; agents leave out fields used only by ``fit``."""
        return {} if self.config is None else dataclasses.asdict(self.config)

    # ------------------------------------------------------------------ IRL
    def fit(self, problem: IRLProblem) -> None:
        """Infer the demonstrated task from ``problem``."""
        raise NotImplementedError

    def act(self, obs, rng: np.random.Generator) -> int:
        """The action for one plain observation of the env (no task in it)."""
        raise NotImplementedError

    def act_batch(self, obs, rng: np.random.Generator) -> np.ndarray:
        """Actions for a batch of observations (default: :meth:`act` on each)."""
        return np.array([self.act(o, rng) for o in obs], dtype=np.int64)

    def reward(self, obs, actions, next_obs) -> np.ndarray | None:
        """The inferred reward of each ``(s, a, s')``, shape ``(N,)``; ``None``: no reward."""
        return None

    def __call__(self, obs, rng: np.random.Generator) -> int:
        return self.act(obs, rng)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(env_id={self.env_id!r}, seed={self.seed})"
