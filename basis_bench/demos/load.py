"""Typed loaders of demonstration datasets: what an agent gets, and what metrics get.

:func:`load_demonstrations` returns :class:`~basis_bench.demos.types.Demonstrations`, with no
rewards, no reward features and no task, cut to the first ``N`` transitions or trajectories.
:func:`load_evaluation_data` returns the rewards, reward features and task of the same rows, for
metrics only. :func:`describe_dataset` says what a dataset holds and whether it verifies. Every
loader verifies the dataset's checksums first (:func:`~basis_bench.demos.store.read_stored`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from basis_bench.demos.errors import DatasetError, DatasetIntegrityError, DatasetTooSmallError
from basis_bench.demos.store import StoredDataset, dataset_dir, read_record, read_stored
from basis_bench.demos.types import DemonstrationInfo, Demonstrations, EvaluationData
from basis_bench.envs import task_space

__all__ = ["dataset_record", "describe_dataset", "load_demonstrations", "load_evaluation_data"]


def _selection(
    stored: StoredDataset, transitions: int | None, trajectories: int | None, required: bool
) -> tuple[list[tuple[int, int]], str]:
    """``[(episode index, steps kept), ...]`` for the first N transitions or trajectories."""
    record, dataset_id = stored.record, stored.dataset_id
    holds = (
        f"dataset {dataset_id!r} holds {record['transitions']} transitions in "
        f"{record['episodes']} trajectories"
    )
    if transitions is not None and trajectories is not None:
        raise DatasetError(f"give transitions=N or trajectories=N, not both ({holds})")
    if transitions is None and trajectories is None:
        if required:
            raise DatasetError(
                f"give how much to load: transitions=N (the first N state-action pairs) or "
                f"trajectories=N (the first N whole episodes); {holds}"
            )
        trajectories = record["episodes"]
    lengths = [len(episode) for episode in stored.episodes]
    unit, amount, available = (
        ("transitions", transitions, sum(lengths))
        if transitions is not None
        else ("trajectories", trajectories, len(lengths))
    )
    if not isinstance(amount, int | np.integer) or isinstance(amount, bool) or amount < 1:
        raise DatasetError(f"{unit} must be a positive integer, got {amount!r}")
    if amount > available:
        raise DatasetTooSmallError(f"{unit}={amount} asked for, but {holds}")
    if unit == "trajectories":
        return [(i, lengths[i]) for i in range(amount)], f"trajectories={amount}"
    chosen, left = [], int(amount)
    for i, length in enumerate(lengths):
        chosen.append((i, min(length, left)))
        left -= chosen[-1][1]
        if left == 0:
            break
    return chosen, f"transitions={amount}"


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


def load_demonstrations(
    dataset_id: str,
    *,
    root: str | os.PathLike | None = None,
    env_id: str | None = None,
    observation_shape: Sequence[int] | None = None,
    transitions: int | None = None,
    trajectories: int | None = None,
) -> Demonstrations:
    """Load demonstrations for an agent: observations and actions, never rewards or the task.

    Verifies the dataset's checksums first. Give exactly one amount:

    * ``transitions=N``: the first ``N`` state-action pairs, in episode order (the paper counts
      these). The last episode may be cut; its last kept transition is then marked
      ``truncations=True`` (a time-limit-like cut, not a termination).
    * ``trajectories=N``: the first ``N`` whole episodes.

    Arguments:
        dataset_id: the Minari id, e.g. ``"basis-bench/fruit-test-planner-greedy-s0-v1"``.
        root: the datasets root (see :func:`dataset_root`).
        env_id: if given, the dataset must be of this environment.
        observation_shape: if given, the dataset's observations must have this shape.

    Raises:
        DatasetNotFoundError: no such dataset under the root (the message lists those there are).
        DatasetIntegrityError: the dataset is truncated, corrupted or fails a checksum.
        DatasetTooSmallError: more transitions or trajectories than the dataset holds.
        DatasetError: another env or observation shape, both or neither amount, a non-positive
            amount, a malformed id.
    """
    stored = read_stored(dataset_id, root, env_id, observation_shape)
    chosen, selection = _selection(stored, transitions, trajectories, required=True)
    parts = {name: [] for name in ("obs", "next", "actions", "term", "trunc", "index")}
    for index, kept in chosen:
        episode = stored.episodes[index]
        truncations = episode.truncations[:kept].copy()
        truncations[-1] |= kept < len(episode)  # mark a cut episode as truncated
        parts["obs"].append(episode.observations[:kept])
        parts["next"].append(episode.observations[1 : kept + 1])
        parts["actions"].append(episode.actions[:kept])
        parts["term"].append(episode.terminations[:kept])
        parts["trunc"].append(truncations)
        parts["index"].append(np.full(kept, index, dtype=np.int64))
    starts = np.zeros(sum(kept for _, kept in chosen), dtype=bool)
    starts[np.cumsum([0] + [kept for _, kept in chosen[:-1]])] = True
    record = stored.record
    info = DemonstrationInfo(
        dataset_id=dataset_id,
        env_id=record["env_id"],
        observation_shape=tuple(record["observation_shape"]),
        observation_dtype=record["observation_dtype"],
        n_actions=record["n_actions"],
        expert_kind=record["expert"]["kind"],
        seed=record["seed"],
        episode_seeds=tuple(record["episode_seeds"][index] for index, _ in chosen),
        selection=selection,
        dataset_episodes=record["episodes"],
        dataset_transitions=record["transitions"],
        data_sha256=record["checksum"]["data_sha256"],
    )
    return Demonstrations(
        observations=_frozen(np.concatenate(parts["obs"])),
        actions=_frozen(np.concatenate(parts["actions"]).astype(np.int64)),
        next_observations=_frozen(np.concatenate(parts["next"])),
        terminations=_frozen(np.concatenate(parts["term"])),
        truncations=_frozen(np.concatenate(parts["trunc"])),
        episode_starts=_frozen(starts),
        episode_index=_frozen(np.concatenate(parts["index"])),
        info=info,
    )


def load_evaluation_data(
    dataset_id: str,
    *,
    root: str | os.PathLike | None = None,
    env_id: str | None = None,
    transitions: int | None = None,
    trajectories: int | None = None,
) -> EvaluationData:
    """Load the reward side of a dataset for metrics. **Never give the result to an agent.**

    Rewards, reward features and the task, verified like :func:`load_demonstrations`. With
    ``transitions`` or ``trajectories`` the rows are those :func:`load_demonstrations` returns
    for the same amount; with neither, the whole dataset.

    Raises: as :func:`load_demonstrations`; also :class:`ValueError` if the recorded task is
    no longer valid for the environment.
    """
    stored = read_stored(dataset_id, root, env_id)
    chosen, _ = _selection(stored, transitions, trajectories, required=False)
    record = stored.record
    task = task_space(record["env_id"]).task(record["task"])
    rewards = [stored.episodes[i].rewards[:kept] for i, kept in chosen]
    return EvaluationData(
        dataset_id=dataset_id,
        task=task,
        reward_terms=tuple(record["reward_terms"]),
        rewards=_frozen(np.concatenate(rewards)),
        reward_features=_frozen(
            np.concatenate([stored.episodes[i].reward_features[:kept] for i, kept in chosen])
        ),
        episode_index=_frozen(
            np.concatenate([np.full(kept, i, dtype=np.int64) for i, kept in chosen])
        ),
        episode_returns=_frozen(np.array([r.sum() for r in rewards], dtype=np.float64)),
        record=record,
    )


def dataset_record(dataset_id: str, root: str | os.PathLike | None = None) -> dict:
    """A dataset's basis-bench record (its metadata), with the record's own checksum verified;
    the data files are not read.

    Raises:
        DatasetNotFoundError: no such dataset.
        DatasetIntegrityError: the metadata is unreadable or the record was edited.
        DatasetError: not a basis-bench dataset, a malformed id.
    """
    return read_record(dataset_id, dataset_dir(dataset_id, root))


def describe_dataset(dataset_id: str, root: str | os.PathLike | None = None) -> dict:
    """What a dataset holds, where it came from, its checksum and whether it verifies.

    For ``basis-bench demos show``. Integrity problems do not raise: they are reported as
    ``checksum["verified"] = False`` with the reason in ``checksum["problem"]``.

    Raises:
        DatasetNotFoundError: no such dataset.
        DatasetError: the dataset is not a basis-bench dataset or its metadata is unreadable.
    """
    path = dataset_dir(dataset_id, root)
    record = read_record(dataset_id, path, verify=False)  # shown even if it fails to verify
    problem = None
    try:
        read_stored(dataset_id, root)
    except DatasetIntegrityError as error:
        problem = str(error)
    lengths = record["episode_lengths"]
    return {
        "dataset_id": dataset_id,
        "path": str(path),
        "env_id": record["env_id"],
        "task": record["task"],
        "reward_terms": record["reward_terms"],
        "expert": record["expert"],
        "seed": record["seed"],
        "seed_stream": record["seed_stream"],
        "episode_seeds": record["episode_seeds"],
        "episodes": record["episodes"],
        "transitions": record["transitions"],
        "episode_length": {"min": min(lengths), "max": max(lengths)},
        "observation_space": {
            "shape": record["observation_shape"],
            "dtype": record["observation_dtype"],
        },
        "action_space": {"n": record["n_actions"]},
        "returns": record["returns"],
        "versions": record["versions"],
        "created": record["created"],
        "checksum": {
            "data_sha256": record["checksum"]["data_sha256"],
            "files": record["checksum"]["files"],
            "verified": problem is None,
            "problem": problem,
        },
    }
