"""What the harness prepares before cells run: demonstration datasets and references.

* **Demonstrations**: the env's expert (:func:`~basis_bench.experts.load_expert`, the default
  Boltzmann temperature) on the task, from the ``demo`` stream of the run seed, stored once
  under the results root's ``datasets/`` with the sweep's largest demonstration count; a smaller
  request reads the first ``n`` transitions (each episode depends on its seed only, so the first
  ``n`` are the same whatever the dataset's size). mt-irl's pre-training-task demonstrations
  (:func:`expert_demonstration_source`) come the same way from the demo stream of
  :func:`~basis_bench.rollouts.pretraining_demo_seed`. Both go through :func:`load_or_collect`.
* **Reference**: the expert's and the uniform random policy's true returns on the first
  ``eval_episodes`` episodes of the ``eval`` stream (the starts every agent is scored on), the
  expert's behaviour statistics there, and, from its first ``heldout_episodes`` episodes,
  held-out expert transitions with their true rewards and features for the reward metrics
  (``references/<env>--<task>--s<seed>.npz`` in the sweep folder, read with
  ``allow_pickle=False``). No demonstration starts from those seeds.

The harness, not the agent, decides which expert demonstrates and from which seeds.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from basis_bench import experts
from basis_bench.demos import (
    DatasetExistsError,
    DatasetIntegrityError,
    DatasetNotFoundError,
    DatasetStaleError,
    DatasetTooSmallError,
    Demonstrations,
    collect_episodes,
    dataset_record,
    default_dataset_id,
    load_demonstrations,
    write_dataset,
)
from basis_bench.envs import env_card, env_spaces, task_space
from basis_bench.experts import load_expert, random_policy, same_expert
from basis_bench.io import atomic_write, atomic_write_json, read_json
from basis_bench.rollouts import Episode, Policy, episode_seeds, pretraining_demo_seed, run_episodes

if TYPE_CHECKING:
    from basis_bench.agents.protocol import DemonstrationSource

__all__ = [
    "GAMMA",
    "Demonstrator",
    "EvalRollout",
    "Reference",
    "demo_dataset_id",
    "ensure_dataset",
    "ensure_reference",
    "expert_demonstration_source",
    "expert_description",
    "load_or_collect",
    "load_reference",
    "rollouts",
]

GAMMA = 0.99
"""Discount of the feature expectations and of EPIC's canonicalisation."""

REFERENCE_FORMAT = "basis-bench-reference/1"


# ---------------------------------------------------------------------- demonstrations
def expert_description(env_id: str) -> dict:
    """The dataset description of the env's default demonstrator (kind, temperature, gamma and,
    for the driving experts, checkpoint sha256 and lookahead), from its card and provenance."""
    return experts.expert_description(env_id)


def demo_dataset_id(env_id: str, task: str, seed: int) -> str:
    """The id of the test task's demonstrations of run ``seed``."""
    return default_dataset_id(env_id, task, expert_description(env_id), seed)


@dataclass(frozen=True)
class Demonstrator:
    """Who demonstrates: the JSON-ready description a dataset records (with its ``kind``; the
    dataset id and the staleness check use it) and the policy, made only to collect."""

    description: dict
    policy: Callable[[], Policy]


def _default_demonstrator(env_id: str, task: str) -> Demonstrator:
    return Demonstrator(expert_description(env_id), lambda: load_expert(env_id, task))


def _load_current(
    dataset_id: str, root, env_id: str, task: str, description: dict, amount: dict
) -> Demonstrations:
    """The dataset's demonstrations, if it exists, verifies, is large enough and is current.

    Raises:
        DatasetNotFoundError: missing.
        DatasetTooSmallError: fewer transitions or trajectories than ``amount``.
        DatasetIntegrityError: corrupt (truncated, damaged, a checksum fails).
        DatasetStaleError: collected by another expert or for another task definition.
    """
    demos = load_demonstrations(dataset_id, root=root, env_id=env_id, **amount)
    record = dataset_record(dataset_id, root=root)
    if not same_expert(record["expert"], description):
        raise DatasetStaleError(
            f"dataset {dataset_id!r} was collected by expert {record['expert']}, not by the "
            f"current one {description}"
        )
    if record["task"] != task_space(env_id).task(task).to_dict():
        raise DatasetStaleError(
            f"dataset {dataset_id!r} was collected for task {record['task']}, which is now "
            f"defined as {task_space(env_id).task(task).to_dict()}"
        )
    return demos


def load_or_collect(
    env_id: str,
    task: str,
    seed: int,
    root: str | os.PathLike,
    *,
    transitions: int | None = None,
    trajectories: int | None = None,
    demonstrator: Demonstrator | None = None,
    progress: bool = False,
) -> tuple[str, Demonstrations]:
    """``(dataset id, demonstrations)``: the first ``transitions`` (or ``trajectories``) of the
    demonstrator's dataset of ``task`` from the ``demo`` stream of collection seed ``seed``,
    stored under ``root`` (the default dataset id).

    A dataset that is missing is collected; one that is too small, stale (another expert or task
    definition) or corrupt is collected again and replaced. Any other dataset error (say, a
    dataset of that id that basis-bench did not write) is raised.

    Arguments:
        demonstrator: default: the env's expert (:func:`expert_description`,
            :func:`~basis_bench.experts.load_expert`).
    """
    if (transitions is None) == (trajectories is None):
        raise ValueError("give exactly one of transitions=N or trajectories=N")
    demonstrator = demonstrator or _default_demonstrator(env_id, task)
    description = demonstrator.description
    dataset_id = default_dataset_id(env_id, task, description, seed)
    amount = {"transitions": transitions, "trajectories": trajectories}
    try:
        return dataset_id, _load_current(dataset_id, root, env_id, task, description, amount)
    except DatasetNotFoundError:
        force = False
    except (DatasetTooSmallError, DatasetStaleError, DatasetIntegrityError):
        force = True  # collect again and replace it
    episodes = collect_episodes(
        env_id,
        task,
        demonstrator.policy(),
        transitions=transitions,
        episodes=trajectories,
        seed=seed,
        kind="demo",
        progress=progress,
        workers=env_card(env_id).workers(os.cpu_count()),
    )
    mean_return = float(np.mean([e.total_return for e in episodes]))
    try:
        write_dataset(
            episodes,
            env_id=env_id,
            task=task,
            expert={**description, "mean_return": mean_return},
            seed=seed,
            root=root,
            force=force,
        )
    except DatasetExistsError:  # written meanwhile by another process: the same episodes
        pass
    return dataset_id, load_demonstrations(dataset_id, root=root, env_id=env_id, **amount)


def ensure_dataset(env_id: str, task: str, seed: int, transitions: int, root: Path) -> str:
    """The id of the test task's demonstration dataset of run ``seed`` under ``root``, holding
    at least ``transitions`` (see :func:`load_or_collect`)."""
    return load_or_collect(env_id, task, seed, root, transitions=transitions)[0]


def expert_demonstration_source(
    env_id: str,
    seed: int,
    root: str | os.PathLike,
    *,
    expert: Callable[[str], tuple[Policy, dict]] | None = None,
    progress: bool = False,
) -> DemonstrationSource:
    """mt-irl's pre-training demonstrations: a
    :data:`~basis_bench.agents.protocol.DemonstrationSource` whose task ``k`` is ``train/k``'s
    expert from the demo stream of collection seed
    :func:`~basis_bench.rollouts.pretraining_demo_seed` ``(seed)``, stored once per task under
    ``root`` and loaded from there afterwards.

    Arguments:
        expert: ``expert(task_name) -> (policy, description)``, the demonstrator of a task and
            its JSON-ready description with a ``kind`` (default: the env's expert; tests pass a
            random policy for the driving envs, whose experts may not be trained).
    """
    collection_seed = pretraining_demo_seed(seed)

    def source(
        task_index: int, transitions: int | None, trajectories: int | None
    ) -> Demonstrations:
        task = f"train/{int(task_index)}"
        if expert is None:
            demonstrator = _default_demonstrator(env_id, task)
        else:
            policy, description = expert(task)
            demonstrator = Demonstrator(description, lambda: policy)
        return load_or_collect(
            env_id,
            task,
            collection_seed,
            root,
            transitions=transitions,
            trajectories=trajectories,
            demonstrator=demonstrator,
            progress=progress,
        )[1]

    return source


# ---------------------------------------------------------------------- rollouts
@dataclass(frozen=True)
class EvalRollout:
    """Evaluation-stream episodes of one policy, with the lane of each step (driving envs)."""

    episodes: list[Episode]
    lanes: list[np.ndarray] | None

    @property
    def returns(self) -> list[float]:
        return [e.total_return for e in self.episodes]


def rollouts(
    env_id: str, task: str, policy, seed: int, n: int, on_episode=None, *, share_env: bool = False
) -> EvalRollout:
    """``n`` episodes of ``policy`` (``act(obs, rng)`` or a callable) on the ``eval`` stream of
    ``seed`` (:func:`~basis_bench.rollouts.run_episodes`), logging ``info["lane"]`` where the
    env reports it; ``on_episode(done, n)`` is called after each episode. ``share_env=True``
    only for the expert and random references: an agent never gets the evaluation env."""
    episodes = []
    seeds = episode_seeds("eval", seed, n)
    for episode in run_episodes(
        env_id, task, policy, seeds, log_info=("lane",), share_env=share_env
    ):
        episodes.append(episode)
        if on_episode is not None:
            on_episode(len(episodes), n)
    if all("lane" in e.step_info for e in episodes):
        return EvalRollout(episodes, [e.step_info["lane"].astype(np.int64) for e in episodes])
    return EvalRollout(episodes, None)


# ---------------------------------------------------------------------- reference
@dataclass(frozen=True)
class Reference:
    """Expert and random returns and the expert's held-out transitions (see the module doc)."""

    data: dict
    heldout: dict[str, np.ndarray]


def _reference_paths(sweep_dir: Path, env_id: str, task: str, seed: int) -> tuple[Path, Path]:
    stem = f"{env_id}--{task.replace('/', '-')}--s{seed}"
    base = Path(sweep_dir) / "references"
    return base / f"{stem}.json", base / f"{stem}.npz"


def _behaviour(env_id: str, rollout: EvalRollout) -> dict:
    from basis_bench.metrics import feature_expectations, fruit_colour_shares

    out = {"feature_expectations": feature_expectations(rollout.episodes, GAMMA).tolist()}
    if env_card(env_id).behaviour == "fruit_colour_shares":
        out["fruit_counts"] = fruit_colour_shares(rollout.episodes).counts.tolist()
    if rollout.lanes is not None:
        out["lanes"] = np.concatenate(rollout.lanes).tolist()
    return out


def ensure_reference(
    sweep_dir: Path, env_id: str, task: str, seed: int, eval_episodes: int, heldout_episodes: int
) -> Path:
    """Compute and store the reference of (env, task, seed) unless a matching one exists."""
    json_path, npz_path = _reference_paths(sweep_dir, env_id, task, seed)
    settings = {
        "eval_episodes": eval_episodes,
        "heldout_episodes": heldout_episodes,
        "expert": expert_description(env_id),  # a retrained expert needs a new reference
    }
    if json_path.is_file() and npz_path.is_file():
        try:
            data = read_json(json_path)
            if data.get("format") == REFERENCE_FORMAT and data.get("settings") == settings:
                with np.load(npz_path, allow_pickle=False) as held:
                    if set(held.files) >= {"obs", "actions", "next_obs", "rewards", "features"}:
                        return json_path
        except Exception:  # unreadable: recompute
            pass
    expert = rollouts(env_id, task, load_expert(env_id, task), seed, eval_episodes, share_env=True)
    n_actions = env_spaces(env_id)[1].n
    rand = rollouts(env_id, task, random_policy(n_actions), seed, eval_episodes, share_env=True)
    held = expert.episodes[: min(heldout_episodes, eval_episodes)]
    if heldout_episodes > eval_episodes:
        held = rollouts(
            env_id, task, load_expert(env_id, task), seed, heldout_episodes, share_env=True
        ).episodes
    arrays = {
        "obs": np.concatenate([e.observations[:-1] for e in held]),
        "actions": np.concatenate([e.actions for e in held]),
        "next_obs": np.concatenate([e.observations[1:] for e in held]),
        "rewards": np.concatenate([e.rewards for e in held]),
        "features": np.concatenate([e.reward_features for e in held]),
    }
    atomic_write(npz_path, lambda file: np.savez_compressed(file, **arrays))
    atomic_write_json(
        json_path,
        {
            "format": REFERENCE_FORMAT,
            "env_id": env_id,
            "task": task,
            "seed": seed,
            "settings": settings,
            "expert_returns": expert.returns,
            "random_returns": rand.returns,
            "expert_behaviour": _behaviour(env_id, expert),
            "episode_seeds": [e.seed for e in expert.episodes],
        },
    )
    return json_path


def load_reference(sweep_dir: Path, env_id: str, task: str, seed: int) -> Reference:
    """The stored reference of (env, task, seed) (:class:`~basis_bench.io.JSONFileError` if its
    JSON does not read)."""
    json_path, npz_path = _reference_paths(sweep_dir, env_id, task, seed)
    data = read_json(json_path)
    with np.load(npz_path, allow_pickle=False) as held:
        arrays = {k: held[k] for k in held.files}
    return Reference(data, arrays)
