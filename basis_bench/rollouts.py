"""Episodes, the seed of every environment reset, and the loops that roll a policy out.

An :class:`Episode` is a whole, seeded episode of a policy. :func:`rollout` steps a policy
through an env, :func:`rollout_lockstep` several episodes together (one batched action choice
per step, for evaluating agents), and both record through one recorder; :func:`run_episodes`
runs :func:`rollout` over a list of reset seeds, here or in worker processes. Demonstrations
(:mod:`basis_bench.demos`), references and evaluation (:mod:`basis_bench.harness`) and the
expert report (:mod:`basis_bench.experts`) all use them, so an episode is the same function of
its seed wherever it is rolled out.

**The seed map.** Every seed an environment is reset with comes from this module. For a run seed
``s`` (the sweep's seed, ``0 <= s < RUN_SEEDS``) the streams are pairwise disjoint (checked in
``tests/test_rollouts.py``) and all below ``2**32``:

=====================  =================================  =================================
stream                 reset seeds of run ``s``           used for
=====================  =================================  =================================
demo                   ``s * 10**6 + i``                  the test task's demonstrations
                       (``i < 500_000``)                  (:func:`episode_seed` ``"demo"``)
eval                   ``s * 10**6 + 500_000 + i``        evaluation episodes, references,
                       (``i < 500_000``)                  held-out transitions, the expert
                                                          report (``"eval"``)
pre-training env       ``10**9 + s * 10**4 + j``          every reset of the pre-training
                       (``j < 5_000``)                    suite's envs, whatever seed the
                                                          agent passes (``j``: see below;
                                                          :func:`pretraining_env_seed`)
IRL env                ``10**9 + s * 10**4 + 5_000 + j``  every reset of the IRL problem's
                       (``j < 5_000``)                    envs, whatever seed the agent
                                                          passes (:func:`irl_env_seed`)
pre-training-task      ``3000 * 10**6 + i``               mt-irl's demonstrations of the
demonstrations         (``i < 500_000``), the same for    pre-training tasks: one set per
                       every run seed                     env and task, the demo stream of
                                                          :data:`PRETRAINING_DEMO_SEED`
=====================  =================================  =================================

So for ``s < 1000``: demo and eval seeds lie in ``[0, 10**9)``, the env streams of agents in
``[10**9, 1.01 * 10**9)``, the pre-training-task demonstrations in
``[3 * 10**9, 3 * 10**9 + 500_000)``.

**Agents' resets stay in their stream.** An agent picks the seeds of its own envs, and the
demo and eval seeds are public (:func:`episode_seed`), so the handles
(:mod:`basis_bench.agents.handles`) never pass an agent's seed on: ``reset(seed=x)`` of an env
of the stream that starts at ``b`` (``b = pretraining_env_seed(s)`` or ``irl_env_seed(s)``)
resets it with :func:`agent_env_seed` ``(b, x) = b + (x - b) mod 5_000``, the ``j`` above. A seed
of the stream is kept (``reset(seed=suite.seed)`` resets with ``suite.seed``, as it always
did), any other seed is folded into it, so no seed an agent passes reproduces a demonstration or
evaluation episode. A vector env's ``reset(seed=x)`` resets sub-env ``i`` as the single env's
``reset(seed=x + i)`` would (a list of seeds, one per sub-env, is folded seed by seed);
``reset(seed=None)`` follows the env's own generator.

The policy acting in an episode draws from :func:`policy_rng` of the episode's reset seed,
``numpy.random.default_rng([episode seed, POLICY_STREAM])``, a stream the env (seeded with the
episode seed alone) never shares. Each episode is a function of its own seed only, so the first
``n`` episodes of a stream are the same whatever its length and however many processes roll
them out.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from basis_bench.tasks import TaskSpec

__all__ = [
    "EPISODES_PER_STREAM",
    "ENV_STREAM_WIDTH",
    "PRETRAINING_DEMO_SEED",
    "PRETRAINING_SEED_BASE",
    "POLICY_STREAM",
    "RUN_SEEDS",
    "SEED_KINDS",
    "STREAM_OFFSET",
    "Episode",
    "Policy",
    "agent_env_seed",
    "as_callable",
    "episode_seed",
    "episode_seeds",
    "irl_env_seed",
    "policy_rng",
    "pretraining_env_seed",
    "rollout",
    "rollout_lockstep",
    "run_episodes",
    "start_episode",
]

# ---------------------------------------------------------------------- seed streams
SEED_KINDS = ("demo", "eval")
"""The episode seed streams: ``"demo"`` for demonstrations, ``"eval"`` for evaluation."""

EPISODES_PER_STREAM = 500_000
"""The most episodes one (kind, seed) stream holds."""

STREAM_OFFSET = {"demo": 0, "eval": EPISODES_PER_STREAM}
"""Where each kind's episode seeds start within a seed's block of ``2 * EPISODES_PER_STREAM``."""

POLICY_STREAM = 0x706F6C69  # "poli": keeps the policy's generator apart from the env's
"""Second entropy word of the policy generator, see :func:`policy_rng`."""

RUN_SEEDS = 1_000
"""The run seeds ``0 .. RUN_SEEDS - 1`` for which every stream of the seed map is disjoint."""

PRETRAINING_SEED_BASE = 1_000_000_000
"""The first env seed of the agents' streams (above every demo and eval seed of a run seed
below :data:`RUN_SEEDS`)."""

ENV_STREAM_WIDTH = 5_000
"""Env seeds of one agent stream (pre-training or IRL) of one run seed."""

PRETRAINING_DEMO_SEED = 3_000
"""The collection seed of mt-irl's pre-training-task demonstrations: their episodes are the demo
stream of seed 3000, above every run seed's streams (see the seed map). One set of datasets per
env and pre-training task serves every run seed, as a hosted dataset would: the paper profile's
driving envs would otherwise collect 100,000 expert transitions per seed for mt-irl alone."""


def _is_int(value) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _check_seed(seed) -> int:
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def episode_seed(kind: str, seed: int, index: int) -> int:
    """The reset seed of episode ``index`` of stream ``kind`` (``"demo"`` or ``"eval"``).

    ``seed * 1_000_000 + STREAM_OFFSET[kind] + index``; see the module docstring.

    Raises:
        ValueError: for an unknown kind, a negative or non-integer seed, or an index outside
            ``[0, EPISODES_PER_STREAM)``.
    """
    if kind not in STREAM_OFFSET:
        raise ValueError(f"unknown seed stream {kind!r}; valid: {', '.join(SEED_KINDS)}")
    seed = _check_seed(seed)
    if not _is_int(index) or not 0 <= index < EPISODES_PER_STREAM:
        raise ValueError(
            f"episode index {index!r} is out of range; a seed stream holds episodes "
            f"0 to {EPISODES_PER_STREAM - 1}"
        )
    return seed * 2 * EPISODES_PER_STREAM + STREAM_OFFSET[kind] + int(index)


def episode_seeds(kind: str, seed: int, n: int) -> list[int]:
    """The reset seeds of the first ``n`` episodes of stream ``kind`` with ``seed``."""
    if not _is_int(n) or not 0 <= n <= EPISODES_PER_STREAM:
        raise ValueError(f"n must be an integer in [0, {EPISODES_PER_STREAM}], got {n!r}")
    return [episode_seed(kind, seed, i) for i in range(n)]


def policy_rng(episode_seed: int) -> np.random.Generator:
    """The policy's generator for the episode that resets with ``episode_seed``."""
    return np.random.default_rng([episode_seed, POLICY_STREAM])


def pretraining_env_seed(seed: int) -> int:
    """The reset seed of run ``seed``'s pre-training envs: ``1_000_000_000 + seed * 10_000``."""
    return PRETRAINING_SEED_BASE + _check_seed(seed) * 2 * ENV_STREAM_WIDTH


def irl_env_seed(seed: int) -> int:
    """The reset seed of run ``seed``'s IRL-problem envs: ``pretraining_env_seed(seed) + 5_000``."""
    return pretraining_env_seed(seed) + ENV_STREAM_WIDTH


def agent_env_seed(stream: int, seed: int) -> int:
    """The seed a handle env of the agent stream that starts at ``stream`` is reset with when
    the agent asks for ``reset(seed=seed)``: ``stream + (seed - stream) mod ENV_STREAM_WIDTH``.

    ``stream`` is :func:`pretraining_env_seed` or :func:`irl_env_seed` of a run seed below
    :data:`RUN_SEEDS`. A seed of the stream is kept, any other is folded into it, so the result
    is never a demo or eval seed (see the module docstring).

    Raises:
        ValueError: ``seed`` is not a non-negative integer, or ``stream`` does not start an
            agent stream.
    """
    offset = _check_seed(stream) - PRETRAINING_SEED_BASE
    if offset < 0 or offset % ENV_STREAM_WIDTH or offset >= RUN_SEEDS * 2 * ENV_STREAM_WIDTH:
        raise ValueError(
            f"{stream!r} does not start an agent env stream (pretraining_env_seed(s) or "
            f"irl_env_seed(s) for 0 <= s < {RUN_SEEDS})"
        )
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"a reset seed must be a non-negative integer or None, got {seed!r}")
    return int(stream) + (int(seed) - int(stream)) % ENV_STREAM_WIDTH


# ---------------------------------------------------------------------- policies
@runtime_checkable
class _Actor(Protocol):
    def act(self, obs: np.ndarray, rng: np.random.Generator) -> int: ...


Policy = Callable[[np.ndarray, np.random.Generator], int] | _Actor
"""A callable ``policy(obs, rng) -> action`` or an object with ``act(obs, rng) -> action``."""


def as_callable(policy: Policy) -> Callable[[np.ndarray, np.random.Generator], int]:
    """``policy.act`` of a policy object, or the callable policy itself."""
    if isinstance(policy, _Actor):
        return policy.act
    if callable(policy):
        return policy
    raise ValueError(
        f"policy must be a callable policy(obs, rng) or have a method act(obs, rng), "
        f"got {type(policy).__name__}"
    )


def start_episode(act, env: gym.Env) -> None:
    """Call ``start_episode(env)`` on the policy behind ``act`` if it has one: a planning expert
    simulates ahead in a copy of the env it acts in. Called after each reset of a rollout with
    ``share_env=True`` (trusted policies only, see :func:`rollout`)."""
    planner = getattr(act, "__self__", None)
    if hasattr(planner, "start_episode"):
        planner.start_episode(env)


def _check_action(action, n_actions: int) -> int:
    value = np.asarray(action)
    if value.ndim != 0 or value.dtype.kind not in "iu" or not 0 <= int(value) < n_actions:
        raise ValueError(
            f"the policy returned action {action!r}; expected an integer in [0, {n_actions - 1}]"
        )
    return int(value)


# ---------------------------------------------------------------------- episodes
_ARRAY_FIELDS = (
    "observations",
    "actions",
    "rewards",
    "reward_features",
    "terminations",
    "truncations",
)


@dataclass(frozen=True, eq=False)
class Episode:
    """One whole episode, imitation-style: ``T`` steps and ``T + 1`` observations.

    Step ``t`` takes ``actions[t]`` in ``observations[t]``, reaches ``observations[t + 1]`` and
    earns ``rewards[t] = task weights . reward_features[t]``. The arrays are read-only copies of
    the ones given.

    Attributes:
        observations: ``(T + 1, *obs_shape)``, in the observation space's dtype.
        actions: ``(T,)`` int64.
        rewards: ``(T,)`` float64.
        reward_features: ``(T, d)`` float64, one column per reward term.
        terminations: ``(T,)`` bool (always False in basis-bench's envs).
        truncations: ``(T,)`` bool (True on the last step, at the horizon).
        seed: the seed the environment was reset with.
        step_info: ``{key: (T,) array}``, ``info[key]`` of each step for the keys a rollout was
            asked to log (``log_info``) and the env reported at every step; not stored in
            datasets.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    reward_features: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    seed: int
    step_info: Mapping[str, np.ndarray] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for name in _ARRAY_FIELDS:  # private read-only copies: the record cannot change later
            array = np.array(getattr(self, name))
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        steps = len(self.actions)
        expected = {
            "observations": steps + 1,
            "rewards": steps,
            "reward_features": steps,
            "terminations": steps,
            "truncations": steps,
        }
        for name, length in expected.items():
            if len(getattr(self, name)) != length:
                raise ValueError(
                    f"episode arrays disagree: {name} has {len(getattr(self, name))} rows, "
                    f"expected {length} for {steps} actions"
                )
        if steps == 0:
            raise ValueError("an episode must hold at least one step")
        if np.ndim(self.reward_features) != 2:
            raise ValueError(
                f"reward_features must have shape (T, d), got {np.shape(self.reward_features)}"
            )
        logged = {}
        for key, values in self.step_info.items():
            array = np.array(values)
            array.setflags(write=False)
            if len(array) != steps:
                raise ValueError(f"step_info[{key!r}] has {len(array)} rows, expected {steps}")
            logged[key] = array
        object.__setattr__(self, "step_info", logged)

    def __len__(self) -> int:
        """The number of steps (transitions) ``T``."""
        return len(self.actions)

    @property
    def total_return(self) -> float:
        """The undiscounted return, the sum of ``rewards``."""
        return float(self.rewards.sum())


# ---------------------------------------------------------------------- the loops
class _Recorder:
    """One episode in progress in ``env``, reset with ``seed``: the observation to act on, the
    policy's generator (:func:`policy_rng` of the seed) and what each step logs."""

    def __init__(self, env: gym.Env, seed: int, log_info: Sequence[str]):
        self.env, self.seed = env, seed
        self.obs, _ = env.reset(seed=seed)
        self.rng = policy_rng(seed)
        self.n_actions = env.action_space.n
        self.done = False
        self.observations, self.actions, self.rewards = [self.obs], [], []
        self.features, self.terminations, self.truncations = [], [], []
        self.logged: dict[str, list] = {key: [] for key in log_info}

    def step(self, action) -> None:
        action = _check_action(action, self.n_actions)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.obs = obs
        self.observations.append(obs)
        self.actions.append(action)
        self.rewards.append(reward)
        self.features.append(info["reward_features"])
        self.terminations.append(terminated)
        self.truncations.append(truncated)
        for key, values in self.logged.items():
            if key in info:
                values.append(info[key])
        self.done = bool(terminated or truncated)

    def episode(self) -> Episode:
        steps = len(self.actions)
        return Episode(
            observations=np.asarray(self.observations, dtype=self.env.observation_space.dtype),
            actions=np.asarray(self.actions, dtype=np.int64),
            rewards=np.asarray(self.rewards, dtype=np.float64),
            reward_features=np.asarray(self.features, dtype=np.float64).reshape(steps, -1),
            terminations=np.asarray(self.terminations, dtype=bool),
            truncations=np.asarray(self.truncations, dtype=bool),
            seed=self.seed,
            step_info={k: np.asarray(v) for k, v in self.logged.items() if len(v) == steps},
        )


def rollout(
    env: gym.Env,
    policy: Policy,
    seed: int,
    *,
    log_info: Sequence[str] = (),
    share_env: bool = False,
) -> Episode:
    """One whole episode of ``policy`` in ``env``, reset with ``seed``.

    The policy acts with :func:`policy_rng` ``(seed)`` on each observation; that, the
    observations, is all it receives. ``log_info`` names ``info`` keys to log at each step into
    :attr:`Episode.step_info` (where the env reports them at every step; e.g. ``"lane"``).

    ``share_env``: call the policy's ``start_episode(env)`` (if it has one) after the reset,
    handing it the env itself. Only for trusted policies, the planning experts (which simulate
    ahead in a copy of the env) and the random policy: the env holds the true reward and can be
    reset to any seed, so an agent being evaluated must never get it (the default).

    Raises:
        ValueError: the policy returned something other than an integer action of the env.
    """
    act = as_callable(policy)
    episode = _Recorder(env, seed, log_info)
    if share_env:
        start_episode(act, env)
    while not episode.done:
        episode.step(act(episode.obs, episode.rng))
    return episode.episode()


def rollout_lockstep(
    envs: Sequence[gym.Env], policy: Policy, seeds: Sequence[int], *, log_info: Sequence[str] = ()
) -> list[Episode]:
    """Whole episodes of ``policy``, ``envs[i]`` reset with ``seeds[i]``, stepped together: at
    each step one call of the policy's ``act_each(observations, generators)`` chooses the
    actions of every episode still running, so a network runs one forward pass for all of them.

    Episode ``i`` acts with :func:`policy_rng` ``(seeds[i])``, as in :func:`rollout`: row ``j``
    of ``act_each`` draws from ``generators[j]`` alone. A policy without ``act_each`` acts on each
    row. The episodes are :func:`rollout`'s but for the rounding of a batched forward pass,
    which may differ from one row's in the last bits and so, at a near tie, change a sampled
    action. For agents (no ``share_env``).

    Raises:
        ValueError: ``envs`` and ``seeds`` differ in length, or the policy returned other than
            one integer action of the env per row.
    """
    if len(envs) != len(seeds):
        raise ValueError(f"{len(envs)} envs for {len(seeds)} seeds; give one env per seed")
    act_each = getattr(policy, "act_each", None)
    if act_each is None:
        act = as_callable(policy)

        def act_each(observations, generators):
            return [act(obs, rng) for obs, rng in zip(observations, generators)]

    episodes = [_Recorder(env, seed, log_info) for env, seed in zip(envs, seeds)]
    running = list(episodes)
    while running:
        actions = act_each(np.stack([e.obs for e in running]), [e.rng for e in running])
        if len(actions) != len(running):
            raise ValueError(
                f"act_each returned {len(actions)} actions for {len(running)} observations"
            )
        for episode, action in zip(running, actions):
            episode.step(action)
        running = [e for e in running if not e.done]
    return [e.episode() for e in episodes]


def run_episodes(
    env_id: str,
    task: TaskSpec,
    policy: Policy,
    seeds: Sequence[int],
    *,
    workers: int = 1,
    env: gym.Env | None = None,
    log_info: Sequence[str] = (),
    share_env: bool = False,
) -> Iterator[Episode]:
    """Episodes of ``policy`` in ``gym.make(env_id, task=task)`` reset with ``seeds``, in order.

    With ``workers > 1`` (and two seeds or more) they are rolled out in that many spawned
    processes, each with one env reused across its episodes; the policy must be picklable. Each
    episode depends on its seed only, so the episodes are the same whatever ``workers``.
    ``env``: an env of ``env_id`` and ``task`` to roll out in here (not closed); default: one is
    made and closed. ``share_env``: as for :func:`rollout` (trusted policies only; an agent being
    evaluated gets the default, ``False``).
    """
    act = as_callable(policy)
    seeds = list(seeds)
    if workers > 1 and len(seeds) >= 2:
        context = multiprocessing.get_context("spawn")  # fork is unsafe with torch's threads
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            jobs = [(env_id, task, act, s, tuple(log_info), bool(share_env)) for s in seeds]
            yield from pool.map(_rollout_in_worker, jobs)
        return
    own = env is None
    env = gym.make(env_id, task=task) if own else env
    try:
        for s in seeds:
            yield rollout(env, act, s, log_info=log_info, share_env=share_env)
    finally:
        if own:
            env.close()


def _rollout_in_worker(job) -> Episode:
    env_id, task, act, seed, log_info, share_env = job
    global _WORKER_ENV
    if _WORKER_ENV is None or _WORKER_ENV[0] != (env_id, task):
        _WORKER_ENV = ((env_id, task), gym.make(env_id, task=task))
    return rollout(_WORKER_ENV[1], act, seed, log_info=log_info, share_env=share_env)


_WORKER_ENV = None  # one env per worker process, reused across its episodes
