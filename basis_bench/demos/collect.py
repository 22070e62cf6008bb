"""Rolling out a policy into whole, seeded episodes.

:func:`collect_episodes` runs a policy in ``gym.make(env_id, task=task)`` and returns
:class:`Episode` records holding everything a dataset stores: observations, actions, rewards,
reward features and the end-of-episode flags.

**Seed streams.** Episode ``i`` of a collection with seed ``seed`` resets the environment with

    episode_seed(kind, seed, i) = seed * 1_000_000 + STREAM_OFFSET[kind] + i

where ``STREAM_OFFSET`` is 0 for ``"demo"`` (demonstrations) and 500_000 for ``"eval"``
(evaluation rollouts), and ``i < EPISODES_PER_STREAM = 500_000``. So demo seed 3, episode 7 is
``3_000_007`` and eval seed 3, episode 7 is ``3_500_007``: for any seeds, no demonstration
episode starts from an evaluation episode's seed. The policy's generator for that episode is
``numpy.random.default_rng([episode_seed, POLICY_STREAM])``, a stream of its own that the
environment (seeded with ``episode_seed`` alone) never shares. Each episode is a function of its
own seed only, so the first ``n`` episodes of a collection are the same whatever its size.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from basis_bench.envs import task_space  # importing basis_bench registers the envs
from basis_bench.tasks import TaskSpec

__all__ = [
    "EPISODES_PER_STREAM",
    "Episode",
    "POLICY_STREAM",
    "Policy",
    "SEED_KINDS",
    "STREAM_OFFSET",
    "collect_episodes",
    "episode_seed",
    "episode_seeds",
    "policy_rng",
]

SEED_KINDS = ("demo", "eval")
"""The seed streams: ``"demo"`` for demonstrations, ``"eval"`` for evaluation rollouts."""

EPISODES_PER_STREAM = 500_000
"""The most episodes one (kind, seed) stream holds."""

STREAM_OFFSET = {"demo": 0, "eval": EPISODES_PER_STREAM}
"""Where each kind's episode seeds start within a seed's block of ``2 * EPISODES_PER_STREAM``."""

POLICY_STREAM = 0x706F6C69  # "poli": keeps the policy's generator apart from the env's
"""Second entropy word of the policy generator, see :func:`policy_rng`."""


@runtime_checkable
class _Actor(Protocol):
    def act(self, obs: np.ndarray, rng: np.random.Generator) -> int: ...


Policy = Callable[[np.ndarray, np.random.Generator], int] | _Actor
"""A callable ``policy(obs, rng) -> action`` or an object with ``act(obs, rng) -> action``."""


# ---------------------------------------------------------------------- seeds
def episode_seed(kind: str, seed: int, index: int) -> int:
    """The reset seed of episode ``index`` of stream ``kind`` (``"demo"`` or ``"eval"``).

    ``seed * 1_000_000 + STREAM_OFFSET[kind] + index``; see the module docstring.

    Raises:
        ValueError: for an unknown kind, a negative or non-integer seed, or an index outside
            ``[0, EPISODES_PER_STREAM)``.
    """
    if kind not in STREAM_OFFSET:
        raise ValueError(f"unknown seed stream {kind!r}; valid: {', '.join(SEED_KINDS)}")
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not _is_int(index) or not 0 <= index < EPISODES_PER_STREAM:
        raise ValueError(
            f"episode index {index!r} is out of range; a seed stream holds episodes "
            f"0 to {EPISODES_PER_STREAM - 1}"
        )
    return int(seed) * 2 * EPISODES_PER_STREAM + STREAM_OFFSET[kind] + int(index)


def episode_seeds(kind: str, seed: int, n: int) -> list[int]:
    """The reset seeds of the first ``n`` episodes of stream ``kind`` with ``seed``."""
    if not _is_int(n) or not 0 <= n <= EPISODES_PER_STREAM:
        raise ValueError(f"n must be an integer in [0, {EPISODES_PER_STREAM}], got {n!r}")
    return [episode_seed(kind, seed, i) for i in range(n)]


def policy_rng(episode_seed: int) -> np.random.Generator:
    """The policy's generator for the episode that resets with ``episode_seed``."""
    return np.random.default_rng([episode_seed, POLICY_STREAM])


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
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    reward_features: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    seed: int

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

    def __len__(self) -> int:
        """The number of steps (transitions) ``T``."""
        return len(self.actions)

    @property
    def total_return(self) -> float:
        """The undiscounted return, the sum of ``rewards``."""
        return float(self.rewards.sum())


def collect_episodes(
    env_id: str,
    task: TaskSpec,
    policy: Policy,
    *,
    transitions: int | None = None,
    episodes: int | None = None,
    seed: int,
    kind: str = "demo",
    progress: bool = True,
    workers: int = 1,
) -> list[Episode]:
    """Roll out ``policy`` in ``gym.make(env_id, task=task)`` into whole episodes.

    Give exactly one of ``transitions`` and ``episodes``. With ``episodes=n``, ``n`` episodes are
    collected. With ``transitions=n``, episodes are collected until they hold **at least** ``n``
    transitions: only whole episodes are kept, so the last one may run past ``n`` (cut to exactly
    ``n`` when loading, with :func:`~basis_bench.demos.load_demonstrations`).

    Episode ``i`` resets with ``episode_seed(kind, seed, i)`` and the policy acts with
    ``policy_rng(episode_seed(kind, seed, i))`` (see the module docstring), so the same arguments
    give the same episodes, and demonstrations (``kind="demo"``) and evaluation rollouts
    (``kind="eval"``) never share a start.

    Arguments:
        env_id: a basis-bench environment id, e.g. ``"BasisFruit-v1"``.
        task: the task, as accepted by :meth:`~basis_bench.tasks.TaskSpace.task`.
        policy: ``policy(obs, rng) -> int`` or an object with ``act(obs, rng) -> int``; such an
            object may also have ``start_episode(env)``, called after each reset with the env
            (a planning expert looks ahead in a copy of it).
        transitions: collect whole episodes until they hold at least this many steps.
        episodes: collect this many episodes.
        seed: the seed of the collection (a non-negative integer).
        kind: the seed stream, ``"demo"`` or ``"eval"``.
        progress: show a rich progress bar over transitions.
        workers: processes rolling out episodes in parallel (the driving simulators are slow;
            use one per core). Each episode depends only on its own seed, so the episodes are
            the same whatever the number of workers. The policy must be picklable.

    Raises:
        ValueError: for an unknown env or task, both or neither of ``transitions`` and
            ``episodes`` or a non-positive one, a bad seed or kind, or an invalid action.
    """
    space = task_space(env_id)
    task = space.task(task)
    act = _as_callable(policy)
    if (transitions is None) == (episodes is None):
        raise ValueError(
            "give exactly one of transitions=N (whole episodes until at least N steps) "
            f"or episodes=N, got transitions={transitions!r}, episodes={episodes!r}"
        )
    for name, value in (("transitions", transitions), ("episodes", episodes)):
        if value is not None and (not _is_int(value) or value < 1):
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    episode_seed(kind, seed, 0)  # validates kind and seed before any work

    env = gym.make(env_id, task=task)
    collected: list[Episode] = []
    try:
        with _progress_bar(progress) as bar:
            bar_task = bar.add_task(f"{env_id} {task.name}", total=transitions)
            # The first episode tells the horizon (episodes never end early), hence the total.
            first = _rollout(env, act, episode_seed(kind, seed, 0))
            total = episodes if episodes is not None else -(-transitions // len(first))
            bar.update(bar_task, total=total * len(first), advance=len(first))
            collected.append(first)
            seeds = [episode_seed(kind, seed, i) for i in range(1, total)]
            for episode in _rollouts(env, env_id, task, act, seeds, workers):
                if len(episode) != len(first):
                    raise RuntimeError(
                        f"{env_id} gave episodes of {len(first)} and {len(episode)} steps; "
                        "basis-bench episodes have a fixed horizon"
                    )
                collected.append(episode)
                bar.advance(bar_task, len(episode))
    finally:
        env.close()
    return collected


def _rollouts(env, env_id, task, act, seeds, workers):
    """Episodes of these seeds, in order: here, or in ``workers`` processes."""
    if workers <= 1 or len(seeds) < 2:
        for s in seeds:
            yield _rollout(env, act, s)
        return
    context = multiprocessing.get_context("spawn")  # fork is unsafe with torch's threads
    with ProcessPoolExecutor(workers, mp_context=context) as pool:
        yield from pool.map(_rollout_in_worker, [(env_id, task, act, s) for s in seeds])


def _rollout_in_worker(job) -> Episode:
    env_id, task, act, seed = job
    global _WORKER_ENV
    if _WORKER_ENV is None or _WORKER_ENV[0] != (env_id, task):
        _WORKER_ENV = ((env_id, task), gym.make(env_id, task=task))
    return _rollout(_WORKER_ENV[1], act, seed)


_WORKER_ENV = None  # one env per worker process, reused across its episodes


def start_episode(act, env: gym.Env) -> None:
    """Call ``start_episode(env)`` on the policy behind ``act`` if it has one: a planning expert
    simulates ahead in a copy of the env it acts in. Call it after each reset."""
    planner = getattr(act, "__self__", None)
    if hasattr(planner, "start_episode"):
        planner.start_episode(env)


def _rollout(env: gym.Env, act, seed: int) -> Episode:
    obs, _ = env.reset(seed=seed)
    start_episode(act, env)
    rng = policy_rng(seed)
    observations, actions, rewards, features, terminations, truncations = [obs], [], [], [], [], []
    n_actions = env.action_space.n
    while True:
        action = _check_action(act(obs, rng), n_actions)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        features.append(info["reward_features"])
        terminations.append(terminated)
        truncations.append(truncated)
        if terminated or truncated:
            break
    return Episode(
        observations=np.asarray(observations, dtype=env.observation_space.dtype),
        actions=np.asarray(actions, dtype=np.int64),
        rewards=np.asarray(rewards, dtype=np.float64),
        reward_features=np.asarray(features, dtype=np.float64).reshape(len(actions), -1),
        terminations=np.asarray(terminations, dtype=bool),
        truncations=np.asarray(truncations, dtype=bool),
        seed=seed,
    )


def _as_callable(policy: Policy) -> Callable[[np.ndarray, np.random.Generator], int]:
    if isinstance(policy, _Actor):
        return policy.act
    if callable(policy):
        return policy
    raise ValueError(
        f"policy must be a callable policy(obs, rng) or have a method act(obs, rng), "
        f"got {type(policy).__name__}"
    )


def _check_action(action, n_actions: int) -> int:
    value = np.asarray(action)
    if value.ndim != 0 or value.dtype.kind not in "iu" or not 0 <= int(value) < n_actions:
        raise ValueError(
            f"the policy returned action {action!r}; expected an integer in [0, {n_actions - 1}]"
        )
    return int(value)


def _is_int(value) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _progress_bar(enabled: bool) -> Progress:
    return Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("transitions"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=not enabled,
    )
