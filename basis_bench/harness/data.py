"""What the harness prepares before cells run, once per (env, task, seed).

* **Demonstrations**: the env's expert (:func:`~basis_bench.experts.load_expert`, the default
  Boltzmann temperature) on the task, from the ``demo`` seed stream of the run seed, stored as
  one dataset holding the sweep's largest demonstration count under the results root's
  ``datasets/`` (a smaller request reads the first ``n`` transitions: every episode depends only
  on its seed, so the first ``n`` are the same whatever the dataset's size).
* **Reference**: the expert's and the uniform random policy's true returns on the first
  ``eval_episodes`` episodes of the ``eval`` stream (the same starts every agent is scored on),
  the expert's behaviour statistics there, and, from its first ``heldout_episodes`` episodes,
  held-out expert transitions with their true rewards and features for the reward metrics
  (``heldout.npz``, read with ``allow_pickle=False``). No demonstration starts from those seeds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from basis_bench.demos import (
    DatasetError,
    DatasetExistsError,
    DatasetNotFoundError,
    Episode,
    default_dataset_id,
    describe_dataset,
    episode_seed,
    load_demonstrations,
    policy_rng,
    write_dataset,
)
from basis_bench.demos.collect import start_episode
from basis_bench.envs import env_card, env_spaces, task_space
from basis_bench.harness.records import atomic_write_json, read_json

__all__ = [
    "GAMMA",
    "EvalRollout",
    "Reference",
    "demo_dataset_id",
    "ensure_dataset",
    "ensure_reference",
    "expert_description",
    "rollouts",
]

GAMMA = 0.99
"""Discount of the feature expectations and of EPIC's canonicalisation."""

REFERENCE_FORMAT = "basis-bench-reference/1"


def expert_description(env_id: str) -> dict:
    """The dataset description of the env's default demonstrator (kind, temperature, gamma and,
    for the driving experts, checkpoint sha256 and lookahead), from its card and provenance."""
    from basis_bench import experts

    return experts.expert_description(env_id)


def demo_dataset_id(env_id: str, task: str, seed: int) -> str:
    return default_dataset_id(env_id, task, expert_description(env_id), seed)


def ensure_dataset(env_id: str, task: str, seed: int, transitions: int, root: Path) -> str:
    """The id of a demonstration dataset under ``root`` holding at least ``transitions``
    (collected and written if missing or too small)."""
    from basis_bench.demos import collect_episodes
    from basis_bench.experts import load_expert, same_expert

    dataset_id = demo_dataset_id(env_id, task, seed)
    force = False
    try:
        load_demonstrations(dataset_id, root=root, env_id=env_id, transitions=transitions)
        recorded = describe_dataset(dataset_id, root=root)
        current_task = task_space(env_id).task(task).to_dict()
        if same_expert(recorded["expert"], expert_description(env_id)) and (
            recorded["task"] == current_task
        ):
            return dataset_id
        force = True  # demonstrations of an earlier expert or task definition: collect again
    except DatasetNotFoundError:
        pass
    except DatasetError:  # too small (or corrupted): collect again and replace it
        force = True
    expert = load_expert(env_id, task)
    workers = env_card(env_id).workers(os.cpu_count())
    episodes = collect_episodes(
        env_id,
        task,
        expert,
        transitions=transitions,
        seed=seed,
        kind="demo",
        progress=False,
        workers=workers,
    )
    description = expert_description(env_id)
    description["mean_return"] = float(np.mean([e.total_return for e in episodes]))
    try:
        write_dataset(
            episodes,
            env_id=env_id,
            task=task,
            expert=description,
            seed=seed,
            root=root,
            force=force,
        )
    except DatasetExistsError:  # written meanwhile by another process: the same episodes
        pass
    return dataset_id


# ---------------------------------------------------------------------- rollouts
@dataclass(frozen=True)
class EvalRollout:
    """Evaluation-stream episodes of one policy, with the lane of each step (driving envs)."""

    episodes: list[Episode]
    lanes: list[np.ndarray] | None

    @property
    def returns(self) -> list[float]:
        return [e.total_return for e in self.episodes]


def rollouts(env_id: str, task: str, policy, seed: int, n: int, on_episode=None) -> EvalRollout:
    """``n`` episodes of ``policy`` (``act(obs, rng)`` or a callable) on the ``eval`` stream of
    ``seed``: episode ``i`` resets with ``episode_seed("eval", seed, i)`` and the policy draws from
    ``policy_rng`` of that seed, as :func:`~basis_bench.demos.collect_episodes` does; also logs
    ``info["lane"]`` where the env reports it."""
    act = policy.act if hasattr(policy, "act") else policy
    env = gym.make(env_id, task=task)
    episodes, lanes = [], []
    n_actions = env.action_space.n
    try:
        for i in range(n):
            s = episode_seed("eval", seed, i)
            obs, _ = env.reset(seed=s)
            start_episode(act, env)
            rng = policy_rng(s)
            observations, actions, rewards, features, terms, truncs, lane = (
                [obs],
                [],
                [],
                [],
                [],
                [],
                [],
            )
            while True:
                action = int(act(obs, rng))
                if not 0 <= action < n_actions:
                    raise ValueError(
                        f"the policy returned action {action}, not in [0, {n_actions})"
                    )
                obs, reward, terminated, truncated, info = env.step(action)
                observations.append(obs)
                actions.append(action)
                rewards.append(reward)
                features.append(info["reward_features"])
                terms.append(terminated)
                truncs.append(truncated)
                if "lane" in info:
                    lane.append(int(info["lane"]))
                if terminated or truncated:
                    break
            episodes.append(
                Episode(
                    observations=np.asarray(observations, dtype=env.observation_space.dtype),
                    actions=np.asarray(actions, dtype=np.int64),
                    rewards=np.asarray(rewards, dtype=np.float64),
                    reward_features=np.asarray(features, dtype=np.float64).reshape(
                        len(actions), -1
                    ),
                    terminations=np.asarray(terms, dtype=bool),
                    truncations=np.asarray(truncs, dtype=bool),
                    seed=s,
                )
            )
            lanes.append(np.asarray(lane, dtype=np.int64))
            if on_episode is not None:
                on_episode(i + 1, n)
    finally:
        env.close()
    has_lanes = all(len(lane) == len(e) for lane, e in zip(lanes, episodes))
    return EvalRollout(episodes, lanes if has_lanes else None)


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
    from basis_bench.experts import load_expert, random_policy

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
    expert = rollouts(env_id, task, load_expert(env_id, task), seed, eval_episodes)
    n_actions = env_spaces(env_id)[1].n
    rand = rollouts(env_id, task, random_policy(n_actions), seed, eval_episodes)
    held = expert.episodes[: min(heldout_episodes, eval_episodes)]
    if heldout_episodes > eval_episodes:
        held = rollouts(env_id, task, load_expert(env_id, task), seed, heldout_episodes).episodes
    arrays = {
        "obs": np.concatenate([e.observations[:-1] for e in held]),
        "actions": np.concatenate([e.actions for e in held]),
        "next_obs": np.concatenate([e.observations[1:] for e in held]),
        "rewards": np.concatenate([e.rewards for e in held]),
        "features": np.concatenate([e.reward_features for e in held]),
    }
    npz_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = npz_path.with_name(f".{npz_path.name}.{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, npz_path)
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
    json_path, npz_path = _reference_paths(sweep_dir, env_id, task, seed)
    data = read_json(json_path)
    with np.load(npz_path, allow_pickle=False) as held:
        arrays = {k: held[k] for k in held.files}
    return Reference(data, arrays)
