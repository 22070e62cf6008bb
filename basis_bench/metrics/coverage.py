"""A fixed, agent-independent coverage set of transitions to score inferred rewards on.

Reward metrics taken on the expert's own transitions reward trivial answers: there, "any fruit
= 1" correlates with the true Fruit reward at 0.96-0.98, because the expert rarely picks what the
task does not reward. Metrics taken on an agent's own rollouts are not comparable across agents.
A :class:`Coverage` set fixes the transitions instead: the same for every agent of a cell, and
holding behaviour that separates the tasks.

**The mixture** (collected by :func:`basis_bench.harness.coverage.collect_coverage`): the same
number of episodes from each of these sources, all acting in the env of the **scored task** (so
every transition's logged ``rewards`` and ``reward_features`` are that task's):

==================  ===================================================================
source              policy
==================  ===================================================================
``expert/test``     the scored task's expert (:func:`~basis_bench.experts.load_expert`,
                    its card's default Boltzmann temperature)
``expert/train/k``  the expert of each pre-training task ``train/k``, default temperature
``random``          the uniform random policy
==================  ===================================================================

Every env has a fixed horizon, so each source holds the same share of transitions,
``1 / (K + 2)`` with ``K`` pre-training tasks: 1/5 on BasisFruit-v1 (K = 3), 1/12 on the driving
envs (K = 10). :meth:`Coverage.source_shares` reports the shares of a set;
:attr:`Coverage.source_index` says which source each transition came from.

**Seeds.** Every source collects episodes ``0 .. n-1`` of the ``"eval"`` seed stream of
``seed`` (:func:`~basis_bench.rollouts.episode_seed`), which no demonstration dataset uses; all
sources start from the same states, and the ``expert/test`` episodes are the evaluation-stream
expert rollouts of that seed (the harness's held-out expert episodes).

**Per-task features.** A driving reward's features depend on the task's *parameters* (target
speed, gap, lane), so another task's reward on the coverage transitions cannot be computed from
the scored task's logged features. ``collect_coverage`` therefore logs, after every step,
the features of every suite task in the simulator's state (temporarily setting that task on the
env); :attr:`Coverage.task_features` holds them. On envs whose card names a batched
``reward_features`` function (Fruit: features of ``(obs, action)``, the same for every task) they
come from that function.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from basis_bench.envs import env_card, env_spaces, task_space
from basis_bench.metrics.true_reward import episode_transitions, logged_next_state_reward

__all__ = [
    "RANDOM_SOURCE",
    "Coverage",
    "coverage_from_episodes",
    "expert_source",
]

RANDOM_SOURCE = "random"
"""The source name of the uniform random policy's transitions."""

_FORMAT = "basis-bench-coverage/1"


def expert_source(task: str) -> str:
    """The source name of ``task``'s expert: ``"expert/<task>"``."""
    return f"expert/{task}"


@dataclass(frozen=True, eq=False)
class Coverage:
    """A fixed set of ``N`` transitions of one env, logged in the env of the scored ``task``.

    Build it with :func:`collect_coverage` or :func:`coverage_from_episodes`. The arrays are
    read-only.

    Attributes:
        env_id: the env.
        task: the name of the scored task: ``reward_features`` and ``rewards`` are its.
        obs: ``(N, *obs_shape)`` observations before each step.
        actions: ``(N,)`` int64 actions.
        next_obs: ``(N, *obs_shape)`` observations after each step.
        reward_features: ``(N, terms)`` the logged features of ``task``.
        rewards: ``(N,)`` the true rewards of ``task``, ``reward_features @ weights``.
        source_names: the sources, in stacking order (e.g. ``expert/test``, ..., ``random``).
        source_index: ``(N,)`` the source of each transition, an index into ``source_names``.
        task_features: ``{task name: (N, terms)}`` each suite task's features on the same
            transitions (always ``task``'s, equal to ``reward_features``).
        n_actions: the env's number of discrete actions.
        seed: the collection's seed, if known.
        episodes_per_source: ``{source: episodes}``.
    """

    env_id: str
    task: str
    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    reward_features: np.ndarray
    rewards: np.ndarray
    source_names: tuple[str, ...]
    source_index: np.ndarray
    task_features: dict[str, np.ndarray]
    n_actions: int
    seed: int | None = None
    episodes_per_source: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = {
            "obs": np.array(self.obs),
            "actions": np.array(self.actions, dtype=np.int64).reshape(-1),
            "next_obs": np.array(self.next_obs),
            "reward_features": np.array(self.reward_features, dtype=np.float64),
            "rewards": np.array(self.rewards, dtype=np.float64).reshape(-1),
            "source_index": np.array(self.source_index, dtype=np.int64).reshape(-1),
        }
        n = len(arrays["actions"])
        if n < 2:
            raise ValueError(f"a coverage set needs at least 2 transitions, got {n}")
        for name, array in arrays.items():
            if len(array) != n:
                raise ValueError(f"coverage {name} has {len(array)} rows for {n} transitions")
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        if arrays["obs"].shape != arrays["next_obs"].shape:
            raise ValueError(
                f"obs {arrays['obs'].shape} and next_obs {arrays['next_obs'].shape} differ"
            )
        space = task_space(self.env_id)
        terms = len(space.terms)
        if arrays["reward_features"].shape != (n, terms):
            raise ValueError(
                f"reward_features must be ({n}, {terms}), got {arrays['reward_features'].shape}"
            )
        weights = space.task(self.task).weight_vector()
        expected = arrays["reward_features"] @ weights
        if not np.allclose(arrays["rewards"], expected, rtol=1e-9, atol=1e-9):
            raise ValueError(
                f"the logged rewards are not {self.task!r}'s weights . reward_features: were "
                f"the episodes collected in another task's env? (collect every source in the "
                f"env of the scored task)"
            )
        names = tuple(self.source_names)
        index = arrays["source_index"]
        if np.any(index < 0) or np.any(index >= len(names)):
            raise ValueError(f"source_index must index the {len(names)} source_names")
        object.__setattr__(self, "source_names", names)
        features = {}
        for name, values in self.task_features.items():
            space.task(name)  # a suite task
            array = np.array(values, dtype=np.float64)
            if array.shape != (n, terms):
                raise ValueError(
                    f"task_features[{name!r}] must be ({n}, {terms}), got {array.shape}"
                )
            array.setflags(write=False)
            features[name] = array
        if self.task in features and not np.array_equal(
            features[self.task], arrays["reward_features"]
        ):
            raise ValueError(f"task_features[{self.task!r}] differs from the logged features")
        features[self.task] = arrays["reward_features"]
        object.__setattr__(self, "task_features", features)
        object.__setattr__(self, "n_actions", int(self.n_actions))
        object.__setattr__(self, "episodes_per_source", dict(self.episodes_per_source))

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def sources(self) -> np.ndarray:
        """``(N,)`` the source name of each transition."""
        return np.asarray(self.source_names, dtype=str)[self.source_index]

    def transitions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(obs, actions, next_obs)``."""
        return self.obs, self.actions, self.next_obs

    def source_shares(self) -> dict[str, float]:
        """The share of the transitions from each source, in ``source_names`` order."""
        counts = np.bincount(self.source_index, minlength=len(self.source_names))
        return {name: float(c) / len(self) for name, c in zip(self.source_names, counts)}

    def reward_function(
        self, task: str | None = None, *, weights=None
    ) -> Callable[..., np.ndarray]:
        """The true reward of suite task ``task`` (default: the scored task) as a function.

        ``weights`` replaces the task's weights (same features, so same parameters). Where the
        env's card names a batched features function (Fruit), the reward is defined on any
        transition; otherwise it is :func:`~basis_bench.metrics.logged_next_state_reward` over
        this set's next observations and ``task_features[task]``, defined on the coverage set's
        next states only (EPIC in :func:`~basis_bench.metrics.reward_scores` draws only those).
        """
        space = task_space(self.env_id)
        name = self.task if task is None else space.task(task).name
        vector = (
            space.task(name).weight_vector()
            if weights is None
            else np.asarray(weights, dtype=np.float64)
        )
        if vector.shape != (len(space.terms),) or not np.all(np.isfinite(vector)):
            raise ValueError(
                f"weights must be {len(space.terms)} finite numbers ({', '.join(space.terms)})"
            )
        features_fn = env_card(self.env_id).reward_features_function()
        if features_fn is not None:

            def reward_fn(obs, actions, next_obs=None) -> np.ndarray:
                return features_fn(obs, actions, next_obs) @ vector

            return reward_fn
        if name not in self.task_features:
            raise ValueError(
                f"this coverage set has no logged features of task {name!r} (it has "
                f"{', '.join(self.task_features)}); collect it with collect_coverage"
            )
        return logged_next_state_reward(self.next_obs, self.task_features[name], vector)

    # ------------------------------------------------------------------ files
    def save(self, path) -> Path:
        """Write the set to ``path`` (a compressed ``.npz``, no pickles)."""
        path = Path(path)
        names = list(self.task_features)
        meta = {
            "format": _FORMAT,
            "env_id": self.env_id,
            "task": self.task,
            "source_names": list(self.source_names),
            "task_feature_names": names,
            "n_actions": self.n_actions,
            "seed": self.seed,
            "episodes_per_source": self.episodes_per_source,
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            meta=np.array(json.dumps(meta)),
            obs=self.obs,
            actions=self.actions,
            next_obs=self.next_obs,
            reward_features=self.reward_features,
            rewards=self.rewards,
            source_index=self.source_index,
            task_features=np.stack([self.task_features[n] for n in names]),
        )
        return path

    @classmethod
    def load(cls, path) -> Coverage:
        """Read a set written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("format") != _FORMAT:
                raise ValueError(f"{path} is not a {_FORMAT} file")
            stacked = data["task_features"]
            return cls(
                env_id=meta["env_id"],
                task=meta["task"],
                obs=data["obs"],
                actions=data["actions"],
                next_obs=data["next_obs"],
                reward_features=data["reward_features"],
                rewards=data["rewards"],
                source_names=tuple(meta["source_names"]),
                source_index=data["source_index"],
                task_features=dict(zip(meta["task_feature_names"], stacked)),
                n_actions=meta["n_actions"],
                seed=meta["seed"],
                episodes_per_source=meta["episodes_per_source"],
            )


def coverage_from_episodes(
    episodes_by_source: Mapping[str, Sequence],
    *,
    env_id: str,
    task: str = "test",
    task_features: Mapping[str, np.ndarray] | None = None,
    seed: int | None = None,
) -> Coverage:
    """Stack episodes from several sources into a :class:`Coverage` set.

    The caller collects the episodes, every source **in the env of the scored task** (so their
    logged ``rewards`` and ``reward_features`` are that task's; checked); the documented mixture
    is :func:`coverage_policies` (see the module docstring), and :func:`collect_coverage`
    collects it. Transitions are stacked source by source, in the mapping's order, episodes in
    order; each remembers its source.

    Arguments:
        episodes_by_source: ``{source name: episodes}``, each a non-empty sequence of
            :class:`~basis_bench.demos.Episode` records.
        env_id: the env.
        task: the scored task.
        task_features: ``{suite task: (N, terms)}`` features of other tasks on the stacked
            transitions (same order). Where the env's card names a batched features function,
            every suite task's are computed from it when this is ``None``; otherwise only the
            scored task's (the logged ones) are known unless given.
        seed: recorded on the set.
    """
    if not episodes_by_source:
        raise ValueError("no sources given")
    space = task_space(env_id)
    name = space.task(task).name
    parts, index, per_source = [], [], {}
    for i, (source, episodes) in enumerate(episodes_by_source.items()):
        episodes = list(episodes)
        if not episodes:
            raise ValueError(f"source {source!r} has no episodes")
        stacked = episode_transitions(episodes)
        rewards = np.concatenate([np.asarray(e.rewards, dtype=np.float64) for e in episodes])
        parts.append((*stacked, rewards))
        index.append(np.full(len(rewards), i, dtype=np.int64))
        per_source[str(source)] = len(episodes)
    obs, actions, next_obs, features, rewards = (
        np.concatenate([p[k] for p in parts]) for k in range(5)
    )
    features_by_task = dict(task_features or {})
    features_fn = env_card(env_id).reward_features_function()
    if task_features is None and features_fn is not None:
        computed = np.asarray(features_fn(obs, actions, next_obs), dtype=np.float64)
        if not np.array_equal(computed, features):
            raise ValueError(f"{env_id}'s features function disagrees with the logged features")
        features_by_task = {t: computed for t in space.tasks}
    return Coverage(
        env_id=env_id,
        task=name,
        obs=obs,
        actions=actions,
        next_obs=next_obs,
        reward_features=features,
        rewards=rewards,
        source_names=tuple(str(s) for s in episodes_by_source),
        source_index=np.concatenate(index),
        task_features=features_by_task,
        n_actions=int(env_spaces(env_id)[1].n),
        seed=seed,
        episodes_per_source=per_source,
    )
