"""Collecting a reward coverage set (:class:`~basis_bench.metrics.coverage.Coverage`): the
documented mixture of sources, rolled out by the one rollout loop.

Every source (the scored task's expert, each pre-training task's expert, the random policy)
plays ``episodes_per_source`` episodes of the ``"eval"`` seed stream in the scored task's env.
Where the card has no batched features function (the driving envs), a wrapper logs after each
step every suite task's reward features in the simulator's state (``info["suite_features"]``).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

import gymnasium as gym
import numpy as np

from basis_bench.envs import env_card, env_spaces, task_space
from basis_bench.experts import load_expert, random_policy
from basis_bench.metrics.coverage import (
    RANDOM_SOURCE,
    Coverage,
    coverage_from_episodes,
    expert_source,
)
from basis_bench.rollouts import episode_seeds, run_episodes

__all__ = ["SuiteFeatures", "collect_coverage", "coverage_policies"]


def coverage_policies(env_id: str, task: str = "test") -> dict:
    """The mixture's policies by source name: the scored task's expert, each pre-training
    task's expert (default temperatures) and the random policy."""
    space = task_space(env_id)
    name = space.task(task).name
    policies = {expert_source(name): load_expert(env_id, name)}
    for train in space.train:
        policies.setdefault(expert_source(train.name), load_expert(env_id, train.name))
    policies[RANDOM_SOURCE] = random_policy(int(env_spaces(env_id)[1].n))
    return policies


class SuiteFeatures(gym.Wrapper):
    """Adds ``info["suite_features"]``, ``(tasks, terms)``: every suite task's reward features
    in the state after the step (each task set on the env in turn, the env's own restored)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.suite = tuple(env.unwrapped.task_space.tasks.values())

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        base = self.env.unwrapped
        own = base.task
        try:
            rows = []
            for task in self.suite:
                base._set_task(task)
                rows.append(np.asarray(base.reward_features(), np.float64))
        finally:
            base._set_task(own)
        return obs, reward, terminated, truncated, {**info, "suite_features": np.stack(rows)}

    def __deepcopy__(self, memo):
        # A planning expert simulates ahead in a copy of the env it acts in: copy the env
        # without this wrapper, so that its simulated steps do not log (or pay for) features.
        return copy.deepcopy(self.env, memo)


def collect_coverage(
    env_id: str,
    task: str = "test",
    seed: int = 0,
    episodes_per_source: int = 4,
    *,
    policies: Mapping | None = None,
) -> Coverage:
    """The coverage set of ``env_id``'s ``task``: ``episodes_per_source`` eval-stream episodes
    of every source of :func:`coverage_policies` (or of ``policies``). Serial; a driving set is
    minutes per episode of every source (the experts plan ahead), so store it
    (:meth:`Coverage.save`) and reuse it for every agent."""
    space = task_space(env_id)
    name = space.task(task).name
    if isinstance(episodes_per_source, bool) or not isinstance(episodes_per_source, int):
        raise ValueError(
            f"episodes_per_source must be a positive integer, not {episodes_per_source!r}"
        )
    if episodes_per_source < 1:
        raise ValueError(f"episodes_per_source must be positive, got {episodes_per_source}")
    policies = coverage_policies(env_id, name) if policies is None else dict(policies)
    seeds = episode_seeds("eval", seed, episodes_per_source)
    if env_card(env_id).reward_features_function() is not None:
        episodes = {
            s: list(run_episodes(env_id, name, p, seeds, share_env=True))
            for s, p in policies.items()
        }
        return coverage_from_episodes(episodes, env_id=env_id, task=name, seed=seed)
    env = SuiteFeatures(gym.make(env_id, task=name))
    try:
        episodes = {
            source: list(
                run_episodes(
                    env_id,
                    name,
                    policy,
                    seeds,
                    env=env,
                    log_info=("suite_features",),
                    share_env=True,
                )
            )
            for source, policy in policies.items()
        }
    finally:
        env.close()
    logged = np.concatenate(
        [e.step_info["suite_features"] for source in episodes.values() for e in source]
    )
    task_features = {t.name: logged[:, k] for k, t in enumerate(env.suite)}
    return coverage_from_episodes(
        episodes, env_id=env_id, task=name, task_features=task_features, seed=seed
    )
