"""A task's true reward as a batched function ``reward_fn(obs, actions, next_obs)``.

Datasets and rollouts log ``reward_features`` for the transitions that happened, which is enough
for MSE and Pearson correlation. EPIC (:func:`~basis_bench.metrics.epic_distance`) evaluates
rewards on transitions that never happened, ``(s', A, S')`` with ``A`` and ``S'`` drawn from a
coverage distribution, so the true reward must be a *function*:

* Envs whose card names a batched ``reward_features`` function (Fruit: the features are a
  function of ``(s, a)`` read off the grid) get the true reward of any transition.
* Other envs (the driving envs): the features are computed from simulator state after
  the step (lane index, speed, the vehicle ahead) and depend on ``s'`` only (see
  :mod:`basis_bench.envs.driving`). :func:`logged_next_state_reward` turns the features logged
  per transition into a reward of ``s'`` that is defined on **logged next states only**. EPIC's
  canonicalisation reads the true reward only at next states that come from the coverage
  states or the compared transitions, so drawing both from the logged next observations
  (:func:`episode_transitions`) makes the canonicalisation exact over the logged states; any
  other state is refused with an error rather than guessed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from basis_bench.envs import env_card
from basis_bench.metrics.reward import RewardFn

__all__ = [
    "episode_transitions",
    "logged_next_state_reward",
    "true_reward_function",
]


def _weights(weights) -> np.ndarray:
    if hasattr(weights, "weight_vector"):
        weights = weights.weight_vector()
    vector = np.asarray(weights, dtype=np.float64)
    if vector.ndim != 1 or not np.all(np.isfinite(vector)):
        raise ValueError(f"weights must be a finite 1-D vector or a Task, got {weights!r}")
    return vector


def logged_next_state_reward(next_observations, reward_features, weights) -> RewardFn:
    """A true reward of ``s'`` alone, known on logged next states: ``weights . features(s')``.

    For envs whose reward features depend only on the state after the step (the driving envs).
    ``next_observations[i]`` is the observation after logged step ``i`` and
    ``reward_features[i]`` its logged features. The returned function looks each ``next_obs``
    row up by its exact bytes (in the logged dtype) and ignores ``obs`` and ``actions``.

    Raises:
        ValueError: here, when one observation was logged twice with different features (the
            reward is then not a function of ``s'``); in the returned function, for a
            ``next_obs`` that was never logged.
    """
    states = np.ascontiguousarray(next_observations)
    features = np.asarray(reward_features, dtype=np.float64)
    vector = _weights(weights)
    if features.ndim != 2 or len(features) != len(states) or features.shape[1] != vector.size:
        raise ValueError(
            f"reward_features must be (N, {vector.size}) for {len(states)} next observations, "
            f"got {features.shape}"
        )
    dtype, shape = states.dtype, states.shape[1:]
    rows = states.reshape(len(states), -1)
    index: dict[bytes, int] = {}
    for i in range(len(rows)):
        key = rows[i].tobytes()
        j = index.setdefault(key, i)
        if j != i and not np.array_equal(features[i], features[j]):
            raise ValueError(
                f"next observations {j} and {i} are identical but their logged features differ "
                f"({features[j].tolist()} vs {features[i].tolist()}): the reward is not a "
                "function of the observation after the step"
            )
    rewards = features @ vector

    def reward_fn(obs, actions, next_obs) -> np.ndarray:
        query = np.ascontiguousarray(next_obs, dtype=dtype)
        if query.shape[1:] != shape:
            raise ValueError(f"next_obs rows have shape {query.shape[1:]}, logged {shape}")
        flat = query.reshape(len(query), -1)
        found = np.fromiter(
            (index.get(flat[i].tobytes(), -1) for i in range(len(flat))), np.int64, len(flat)
        )
        if np.any(found < 0):
            raise ValueError(
                f"next_obs row {int(np.flatnonzero(found < 0)[0])} was never logged, so its true "
                "reward is unknown; draw EPIC's coverage states and transitions from the logged "
                "next observations (see basis_bench.metrics.episode_transitions)"
            )
        return rewards[found]

    return reward_fn


def episode_transitions(episodes: Sequence) -> tuple[np.ndarray, ...]:
    """Stack episodes into ``(obs, actions, next_obs, reward_features)`` transition arrays.

    ``episodes``: :class:`~basis_bench.demos.Episode` records (or anything with
    ``observations`` (T+1), ``actions`` and ``reward_features``). Use ``next_obs`` as EPIC's
    coverage states and ``(next_obs, reward_features)`` for :func:`logged_next_state_reward`.
    """
    if len(episodes) == 0:
        raise ValueError("no episodes given")
    obs = np.concatenate([np.asarray(e.observations)[:-1] for e in episodes])
    next_obs = np.concatenate([np.asarray(e.observations)[1:] for e in episodes])
    actions = np.concatenate([np.asarray(e.actions, dtype=np.int64) for e in episodes])
    features = np.concatenate([np.asarray(e.reward_features, dtype=np.float64) for e in episodes])
    return obs, actions, next_obs, features


def true_reward_function(env_id: str, task, *, logged: tuple | None = None) -> RewardFn:
    """The true reward function of ``env_id``'s ``task`` for EPIC.

    Where the env card names a batched ``reward_features`` function of transitions, the reward
    is ``weights . features(obs, actions, next_obs)`` on any transition. Otherwise the features
    depend on simulator state: :func:`logged_next_state_reward` over ``logged =
    (next_observations, reward_features)``, which is then required.
    """
    card = env_card(env_id)
    weights = card.task_space.task(task).weight_vector()
    features = card.reward_features_function()
    if features is not None:

        def reward_fn(obs, actions, next_obs=None) -> np.ndarray:
            return features(obs, actions, next_obs) @ weights

        reward_fn.__doc__ = f"True {env_id} reward with weights {weights.tolist()}."
        return reward_fn
    if logged is None:
        raise ValueError(
            f"the true reward of {env_id} is computed inside the simulator, not from "
            "observations; pass logged=(next_observations, reward_features) from rollouts"
        )
    next_observations, reward_features = logged
    return logged_next_state_reward(next_observations, reward_features, weights)
