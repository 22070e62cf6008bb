"""The agent protocol: what an IRL agent must do, and what the harness hands it.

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
5. **acts**: ``agent.act(obs, rng) -> int`` on the task's plain observation (and, optionally
   batched, ``act_batch(obs, rng)`` on many, ``act_each(obs, rngs)`` on many with one
   generator per row: a sweep with ``eval_lockstep`` evaluates through the latter).

The harness, not the agent, owns budgets, seeds and evaluation: the handles count every
environment step against their budget and raise :class:`BudgetExceededError` past it.

**What an agent can reach.** Observations, actions and its own rewards where the protocol
gives them, and nothing derived from a reward it is not paid. The pre-training suite gives envs
of the pre-training tasks whose observations carry the task (a one-hot over the suite, or the
task's weight vector) and whose rewards are the true pre-training rewards. The IRL problem gives
envs built with a zero-weight placeholder task (the envs' dynamics do not depend on the task):
rewards are 0, the observation has no task, and the demonstrations carry no rewards and an
anonymised dataset id. The infos of both pass an allow-list only
(:data:`~basis_bench.agents.handles.AGENT_INFO_KEYS`: a vector env's ``final_obs`` /
``final_info``, and in pre-training ``episode`` statistics); every other key is dropped, the
reward features, the task, Fruit's ``picked`` and the driving envs' ``crashed``, ``speed`` and
``lane`` among them. Whatever seed an agent resets a handle env with, the env is reset with a
seed of the handle's own stream (:func:`~basis_bench.rollouts.agent_env_seed`), never with a
demonstration or evaluation seed. At evaluation the agent gets observations and a generator
(``act(obs, rng)``, ``act_each(obs, rngs)``), never the evaluation env: the harness rolls
agents out with :func:`~basis_bench.rollouts.rollout`'s default ``share_env=False`` or
:func:`~basis_bench.rollouts.rollout_lockstep`, so an agent's ``start_episode(env)``, if it
has one, is not called. ``tests/test_agents.py`` walks the object
graph an agent receives, on both paths, and steps every handle env to check its infos.

The benchmark's suites are public code, so an agent *could* import a test task's definition, make
its own envs, or reach past a handle env's wrapper (``env.unwrapped``, ``env.np_random``, a vector
env's ``call`` / ``get_attr`` / ``set_attr``) to reset or step the engine itself; that is cheating
by construction, not a leak, and a submission that does it is rejected.

This module is what an agent author reads: :class:`Agent`, :class:`AgentConfig` and the
interfaces of the two handles. The harness's implementation of the handles (step counting, the
env wrappers that hide the task, the seed streams, :func:`make_pretraining_suite` and
:func:`make_irl_problem`) is in :mod:`basis_bench.agents.handles`. A third-party agent fits in
one file; see ``examples/my_agent.py`` and ``docs/agents.md``.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from basis_bench.budgets import Budgets, EarlyStopping
from basis_bench.demos import Demonstrations
from basis_bench.envs import env_card

__all__ = [
    "TASK_OBS",
    "Agent",
    "AgentConfig",
    "BudgetExceededError",
    "Budgets",
    "DemonstrationSource",
    "EarlyStopping",
    "IRLProblem",
    "PretrainingSuite",
]

TASK_OBS = ("onehot", "vector")
"""The task observations a pre-training env can carry."""

DemonstrationSource = Callable[[int, int | None, int | None], Demonstrations]
"""``source(task_index, transitions, trajectories) -> Demonstrations`` of pre-training task
``task_index``'s expert (the harness decides which expert and which seeds)."""


class BudgetExceededError(RuntimeError):
    """An agent asked for more environment steps than its budget allows."""


# ====================================================================== handles
class PretrainingSuite(abc.ABC):
    """The pre-training tasks of one env, as the harness gives them to ``Agent.pretrain``.

    Envs made here are pre-training task ``k`` (``train/k``) of ``env_id`` with the task in the
    observation (``task_obs="onehot"``, the paper's input, or ``"vector"``, the task's weights
    and scaled parameters) and the true reward of that task. Their infos hold only the keys of
    :data:`~basis_bench.agents.handles.AGENT_INFO_KEYS` (``final_obs`` / ``final_info`` of a
    vector env's same-step autoreset, ``episode`` statistics), ``reset(seed=x)`` resets with a
    seed of the suite's stream (:func:`~basis_bench.rollouts.agent_env_seed`; ``x = seed`` is
    kept), and ``reset(options={"task": ...})`` is refused. Every step of every env counts
    against ``env_steps``; past it they raise :class:`BudgetExceededError`.

    Attributes:
        env_id: the environment id.
        num_tasks: ``K``, the number of pre-training tasks (indices ``0 .. K-1``).
        env_steps: the environment-step budget of pre-training, all envs together.
        seed: seed the envs' resets with this (``env.reset(seed=suite.seed)``; a vector env
            gives sub-env ``i`` ``seed + i``); it starts the harness's pre-training stream,
            disjoint from demonstration and evaluation seeds, and any other seed is folded
            into that stream.
        progress: the harness asks for progress bars.
    """

    env_id: str
    num_tasks: int
    env_steps: int
    seed: int
    progress: bool

    @property
    @abc.abstractmethod
    def steps_used(self) -> int:
        """Environment steps taken so far, all envs together."""

    @property
    @abc.abstractmethod
    def steps_left(self) -> int:
        """``env_steps - steps_used``."""

    @abc.abstractmethod
    def make_env(self, task_index: int, task_obs: str = "onehot") -> gym.Env:
        """An env of pre-training task ``task_index``; ``task_obs`` is one of :data:`TASK_OBS`."""

    @abc.abstractmethod
    def make_vector_env(
        self, task_indices: Sequence[int], task_obs: str = "onehot", **kwargs
    ) -> gym.vector.VectorEnv:
        """A vector env with env ``i`` on pre-training task ``task_indices[i]``.

        Fruit gets the batched :class:`~basis_bench.envs.fruit_vector.FruitVectorEnv`, the
        driving envs a ``SyncVectorEnv``; ``kwargs`` go to that class (``autoreset_mode``, ...).
        Each step costs ``len(task_indices)`` env steps.
        """

    @property
    @abc.abstractmethod
    def has_demonstrations(self) -> bool:
        """Whether :meth:`expert_demonstrations` is available in this suite."""

    @abc.abstractmethod
    def expert_demonstrations(
        self, task_index: int, *, transitions: int | None = None, trajectories: int | None = None
    ) -> Demonstrations:
        """Expert demonstrations of pre-training task ``task_index`` (for multi-task IRL
        pre-training): exactly one of ``transitions`` or ``trajectories``. The harness records
        each call (:attr:`demonstrations_used`).

        Raises:
            ValueError: the harness gave no demonstrations, or a bad index or amount.
        """

    @property
    @abc.abstractmethod
    def demonstrations_used(self) -> tuple[dict, ...]:
        """One record per :meth:`expert_demonstrations` call: task index, transitions, episodes."""


class IRLProblem(abc.ABC):
    """Demonstrations of a new task, as the harness gives them to ``Agent.fit``.

    Envs made here are reward-free: reward 0, no task in the observation, and infos that hold
    only a vector env's ``final_obs`` / ``final_info`` (see
    :data:`~basis_bench.agents.handles.AGENT_INFO_KEYS`). ``reset(seed=x)`` resets with a seed
    of the problem's stream (``x = seed`` is kept; any other seed is folded into it, so no
    seed reproduces a demonstration or evaluation episode). Every step counts against
    ``env_steps``; past it they raise :class:`BudgetExceededError`.

    **Early stopping.** Where the budget has a rule (``early_stopping``), the harness has split
    the demonstrations by episode: ``demonstrations`` are the training part (90 %) and
    ``validation_demonstrations`` the held-out part, for the rule's held-out loss; the built-in
    agents stop by it through :func:`~basis_bench.agents.training.fit_updates`, which reports
    the steps made (:meth:`report_gradient_steps`). Other agents may use the held-out part as
    they like (train on it too, say); an agent that reports nothing has its steps recorded as
    unknown.

    Attributes:
        env_id: the environment id.
        demonstrations: the expert's transitions (the training part, with early stopping); no
            rewards, no task, an anonymised dataset id.
        validation_demonstrations: the held-out episodes (``None``: no rule, or a single
            episode).
        env_steps: reward-free environment steps the agent may take (0: none).
        gradient_steps: the gradient-step budget of ``fit`` (``None``: the agent's default); with
            early stopping, its cap.
        early_stopping: the budget's early-stopping rule (``None``: train to the budget).
        seed: seed the envs' resets with this (it starts the harness's IRL stream).
        progress: the harness asks for progress bars.
    """

    env_id: str
    demonstrations: Demonstrations
    validation_demonstrations: Demonstrations | None
    env_steps: int
    gradient_steps: int | None
    early_stopping: EarlyStopping | None
    seed: int
    progress: bool

    @abc.abstractmethod
    def report_gradient_steps(
        self, steps: int, best_step: int | None = None, heldout_losses: Sequence = ()
    ) -> None:
        """Tell the harness how many gradient steps ``fit`` made and, after early stopping, the
        step whose parameters it kept and the ``(step, held-out loss)`` evaluations; the
        record's ``budgets_used`` shows the steps."""

    @property
    @abc.abstractmethod
    def steps_used(self) -> int:
        """Reward-free environment steps taken so far, all envs together."""

    @property
    @abc.abstractmethod
    def steps_left(self) -> int:
        """``env_steps - steps_used``."""

    @abc.abstractmethod
    def make_env(self) -> gym.Env:
        """A reward-free env."""

    @abc.abstractmethod
    def make_vector_env(self, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
        """``num_envs`` reward-free envs as one vector env (each step costs ``num_envs``);
        ``kwargs`` as for :meth:`PretrainingSuite.make_vector_env`."""


# ====================================================================== agents
class AgentConfig:
    """Base of agent configs: frozen dataclasses with per-env defaults.

    A subclass is a ``@dataclass(frozen=True)``. Its per-env defaults come from the env cards:
    ``EnvCard.agent_defaults[DEFAULTS_KEY]`` (built-in agents), then the class attribute
    ``ENV_DEFAULTS`` (``{env id: {field: value}}``, for agents outside this package);
    :meth:`for_env` applies them, then the caller's overrides.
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
    uses_pretraining_demonstrations: ClassVar[bool] = False
    """True for an agent that asks its suite for expert demonstrations of the pre-training tasks
    (``suite.expert_demonstrations``), as many transitions per task as its config's
    ``pretrain_demo_transitions``: the harness collects them before the cells run, and its
    records and cached states name that demonstration set."""
    pretrains_as: ClassVar[type | None] = None
    """For a subclass that changes only settings pre-training does not read (an IRL rate, as
    ``examples/val_grid.py``'s candidates): the agent class whose pre-trained states it shares.
    Its cache key names that class, so it loads the states the class pre-trained (the
    :meth:`pretrain_key` still has to match)."""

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

    def act_each(self, obs, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """One action per row of ``obs``, row ``i`` chosen as ``act(obs[i], rngs[i])`` would
        choose it: a sweep with ``eval_lockstep`` evaluates several episodes together through
        it, each with its own generator. Default: :meth:`act` on each row; override it to batch
        the forward pass."""
        return np.array([self.act(o, r) for o, r in zip(obs, rngs, strict=True)], dtype=np.int64)

    def reward(self, obs, actions, next_obs) -> np.ndarray | None:
        """The inferred reward of each ``(s, a, s')``, shape ``(N,)``; ``None``: no reward."""
        return None

    def __call__(self, obs, rng: np.random.Generator) -> int:
        return self.act(obs, rng)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(env_id={self.env_id!r}, seed={self.seed})"
