"""The typed results of loading a demonstration dataset.

:class:`Demonstrations` is what an agent gets: observations and actions, with no rewards,
reward features or task; its ``info`` (:class:`DemonstrationInfo`) keeps only what does not
reveal the reward. :class:`EvaluationData` is the reward side, for metrics only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from basis_bench.tasks import Task

__all__ = ["DemonstrationInfo", "Demonstrations", "EvaluationData"]


@dataclass(frozen=True)
class DemonstrationInfo:
    """What an agent may know about its demonstrations: nothing that reveals the reward.

    No task, weights, reward terms, rewards, returns or expert details beyond its kind.
    """

    dataset_id: str
    env_id: str
    observation_shape: tuple[int, ...]
    observation_dtype: str
    n_actions: int
    expert_kind: str
    seed: int
    episode_seeds: tuple[int, ...]
    """Reset seeds of the episodes the selection draws from, in order."""
    selection: str
    """How the data was cut: ``"transitions=N"`` or ``"trajectories=N"``."""
    dataset_episodes: int
    dataset_transitions: int
    data_sha256: str


@dataclass(frozen=True, eq=False)
class Demonstrations:
    """State-action demonstrations for an agent: ``N`` transitions, arrays read-only.

    Transition ``i`` takes ``actions[i]`` in ``observations[i]`` and reaches
    ``next_observations[i]``. ``episode_starts[i]`` is True at the first transition of each
    episode and ``episode_index[i]`` is the episode's index in the dataset. ``truncations`` is
    True at the horizon, and also at the last transition of an episode cut short by
    ``transitions=N``. There are deliberately no rewards, reward features or task here.
    """

    observations: np.ndarray
    """``(N, *obs_shape)`` in the observation dtype."""
    actions: np.ndarray
    """``(N,)`` int64."""
    next_observations: np.ndarray
    """``(N, *obs_shape)``."""
    terminations: np.ndarray
    """``(N,)`` bool."""
    truncations: np.ndarray
    """``(N,)`` bool."""
    episode_starts: np.ndarray
    """``(N,)`` bool."""
    episode_index: np.ndarray
    """``(N,)`` int64."""
    info: DemonstrationInfo

    def __len__(self) -> int:
        """The number of transitions ``N``."""
        return len(self.actions)

    @property
    def n_episodes(self) -> int:
        """How many (possibly cut) episodes the transitions come from."""
        return int(self.episode_starts.sum())


@dataclass(frozen=True, eq=False)
class EvaluationData:
    """The reward side of a dataset, for metrics. **Never hand this to an agent.**

    The rows match :class:`Demonstrations` loaded with the same ``transitions`` /
    ``trajectories``.
    """

    dataset_id: str
    task: Task
    reward_terms: tuple[str, ...]
    rewards: np.ndarray
    """``(N,)`` float64."""
    reward_features: np.ndarray
    """``(N, d)`` float64, columns in ``reward_terms`` order."""
    episode_index: np.ndarray
    """``(N,)`` int64."""
    episode_returns: np.ndarray
    """``(E,)`` float64: the sum of the selected rewards of each selected episode."""
    record: dict
    """The dataset's full basis-bench record (metadata)."""

    def __len__(self) -> int:
        return len(self.rewards)
