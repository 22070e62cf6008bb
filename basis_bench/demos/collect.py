"""Collecting whole, seeded episodes of a policy: the amount, parallel workers, progress.

:func:`collect_episodes` rolls a policy out (with :func:`basis_bench.rollouts.run_episodes`)
from a seed stream until it has the episodes or transitions asked for, in worker processes if
asked, with a progress bar. The episodes, the loop and the seed streams are
:mod:`basis_bench.rollouts`'.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from basis_bench.envs import task_space
from basis_bench.progress import progress_bar
from basis_bench.rollouts import Episode, Policy, as_callable, episode_seed, rollout, run_episodes
from basis_bench.tasks import TaskSpec

__all__ = ["collect_episodes"]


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
    ``policy_rng(episode_seed(kind, seed, i))`` (see :mod:`basis_bench.rollouts`), so the same
    arguments give the same episodes, and demonstrations (``kind="demo"``) and evaluation
    rollouts (``kind="eval"``) never share a start.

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
            use one per core). The episodes are the same whatever the number of workers. The
            policy must be picklable.

    Raises:
        ValueError: for an unknown env or task, both or neither of ``transitions`` and
            ``episodes`` or a non-positive one, a bad seed or kind, or an invalid action.
    """
    space = task_space(env_id)
    task = space.task(task)
    act = as_callable(policy)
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
            first = rollout(env, act, episode_seed(kind, seed, 0), share_env=True)
            total = episodes if episodes is not None else -(-transitions // len(first))
            bar.update(bar_task, total=total * len(first), advance=len(first))
            collected.append(first)
            seeds = [episode_seed(kind, seed, i) for i in range(1, total)]
            for episode in run_episodes(
                env_id, task, act, seeds, workers=workers, env=env, share_env=True
            ):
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


def _is_int(value) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _progress_bar(enabled: bool):
    return progress_bar(unit="transitions", enabled=enabled)
