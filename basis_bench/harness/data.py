"""What the harness prepares before cells run: demonstration datasets and references.

* **Demonstrations**: the env's expert (:func:`~basis_bench.experts.load_expert`, the default
  Boltzmann temperature) on the task, from the ``demo`` stream of the run seed, stored once
  under the results root's ``datasets/`` with the sweep's largest demonstration count; a smaller
  request reads the first ``n`` transitions (each episode depends on its seed only, so the first
  ``n`` are the same whatever the dataset's size). mt-irl's pre-training-task demonstrations
  (:func:`expert_demonstration_source`) come the same way from the demo stream of
  :data:`~basis_bench.rollouts.PRETRAINING_DEMO_SEED`, one set per env and task that every run
  seed shares (the sweep's preparation, :mod:`basis_bench.harness.preparation`, collects it
  before any cell asks).
  Both go through :func:`load_or_collect`.
* **Reference** (format :data:`REFERENCE_FORMAT`), once per (env, task, seed), in the sweep
  folder's ``references/<env>--<task>--s<seed>{.json,.npz,--coverage.npz}`` (read with
  ``allow_pickle=False``), with ``<...>.sha256`` beside them (``sha256sum`` format, written
  last): the three files' checksums, checked on every load. A reference that fails them is
  reported (``corrupt: <path> (sha256 mismatch); rebuilding``) and rebuilt by the next
  :func:`ensure_reference`; the JSON also holds the coverage file's sha256, which records keep:

  - the **reference policy rows** (:data:`REFERENCE_POLICIES`), each with its true return on
    every one of the first ``eval_episodes`` episodes of the ``eval`` stream (the starts every
    agent is scored on): ``expert`` (the test task's Boltzmann expert), ``random`` (uniform),
    ``copy-the-prior`` (every candidate pre-training expert ``train/k`` replayed on the test
    task, the best by mean return; ``candidates`` holds every mean) and ``learner-ceiling``
    (the re-optimising learner of :mod:`basis_bench.reoptimise` planning on the true reward:
    what a perfect inferred reward would give, the baseline of the re-optimised value
    difference);
  - the **coverage set** (:mod:`basis_bench.metrics.coverage`): the first
    ``coverage.episodes_per_source`` eval-stream episodes of each coverage source, the reward
    scores' fixed transitions for every agent of the seed;
  - the **reference reward rows** (:func:`~basis_bench.metrics.reference_rewards`: constant,
    true, train/k, equal-weight, random-network), each scored on the coverage set
    (:func:`score_reward`) and, for the rows of ``reference_reoptimise``, re-optimised by the
    learner on the evaluation episodes (returns and value difference to the ceiling);
  - the expert's behaviour statistics, and from its first ``heldout_episodes`` episodes
    held-out expert transitions (for the action agreement).

  Each trusted policy plays its episodes once, as many as its uses need: a pre-training
  expert's coverage episodes are the first of its copy-the-prior ones. No demonstration starts
  from those seeds.

The harness, not the agent, decides which expert demonstrates and from which seeds.
"""

from __future__ import annotations

import hashlib
import os
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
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
from basis_bench.io import (
    atomic_write,
    atomic_write_json,
    describe_os_error,
    read_json,
    sha256_arrays,
    sha256_file,
)
from basis_bench.metrics.coverage import Coverage, coverage_from_episodes
from basis_bench.rollouts import (
    PRETRAINING_DEMO_SEED,
    Episode,
    Policy,
    episode_seeds,
    rollout_lockstep,
    run_episodes,
)

if TYPE_CHECKING:
    from basis_bench.agents.protocol import DemonstrationSource

__all__ = [
    "GAMMA",
    "REFERENCE_POLICIES",
    "Demonstrator",
    "EvalRollout",
    "Reference",
    "RewardCheckError",
    "agent_reward_function",
    "build_coverage",
    "learner_description",
    "memoised_reward",
    "score_reward",
    "demo_dataset_id",
    "ensure_dataset",
    "ensure_reference",
    "expert_demonstration_source",
    "expert_description",
    "load_or_collect",
    "load_reference",
    "reference_problem",
    "rollouts",
]

GAMMA = 0.99
"""Discount of the feature expectations and of EPIC's canonicalisation."""

REFERENCE_FORMAT = "basis-bench-reference/2"
"""/2 (issue 13): coverage set, copy-the-prior, learner ceiling, reference reward rows."""


# ---------------------------------------------------------------------- demonstrations
def expert_description(env_id: str) -> dict:
    """The dataset description of the env's default demonstrator (kind, temperature, gamma and,
    for the driving experts, checkpoint sha256 and lookahead), from its card and provenance."""
    return experts.expert_description(env_id)


def demo_dataset_id(env_id: str, task: str, seed: int) -> str:
    """The id of the task's demonstrations of run ``seed``."""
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
    workers: int | None = None,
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
        workers: processes that collect the episodes (the same episodes whatever their number);
            default: the env card's for this machine.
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
        workers=workers or env_card(env_id).workers(os.cpu_count()),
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


def ensure_dataset(
    env_id: str, task: str, seed: int, transitions: int, root: Path, workers: int | None = None
) -> str:
    """The id of the task's demonstration dataset of run ``seed`` under ``root``, holding
    at least ``transitions`` (see :func:`load_or_collect`)."""
    return load_or_collect(env_id, task, seed, root, transitions=transitions, workers=workers)[0]


def expert_demonstration_source(
    env_id: str,
    root: str | os.PathLike,
    *,
    expert: Callable[[str], tuple[Policy, dict]] | None = None,
    progress: bool = False,
) -> DemonstrationSource:
    """mt-irl's pre-training demonstrations: a
    :data:`~basis_bench.agents.protocol.DemonstrationSource` whose task ``k`` is ``train/k``'s
    expert from the demo stream of collection seed
    :data:`~basis_bench.rollouts.PRETRAINING_DEMO_SEED` (the same for every run seed), stored
    once per task under ``root`` and loaded from there afterwards.

    Arguments:
        expert: ``expert(task_name) -> (policy, description)``, the demonstrator of a task and
            its JSON-ready description with a ``kind`` (default: the env's expert; tests pass a
            random policy for the driving envs, whose experts may not be trained).
    """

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
            PRETRAINING_DEMO_SEED,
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

    def head(self, n: int) -> EvalRollout:
        """The first ``n`` episodes (the eval stream's first ``n`` seeds)."""
        return EvalRollout(self.episodes[:n], None if self.lanes is None else self.lanes[:n])


def rollouts(
    env_id: str,
    task: str,
    policy,
    seed: int,
    n: int,
    on_episode=None,
    *,
    share_env: bool = False,
    suite_features: bool = False,
    lockstep: bool = False,
) -> EvalRollout:
    """``n`` episodes of ``policy`` (``act(obs, rng)`` or a callable) on the ``eval`` stream of
    ``seed`` (:func:`~basis_bench.rollouts.run_episodes`), logging ``info["lane"]`` where the
    env reports it; ``on_episode(done, n)`` is called after each episode. ``share_env=True``
    only for trusted policies (the experts, the random policy, the re-optimising learner, which
    plans in copies of the env and sees only the reward it is given): an agent never gets the
    evaluation env. ``suite_features``: step in a
    :class:`~basis_bench.harness.coverage.SuiteFeatures` env, which logs every suite task's
    reward features (``step_info["suite_features"]``) for a coverage set; the episodes are the
    same. ``lockstep``: step the ``n`` episodes together
    (:func:`~basis_bench.rollouts.rollout_lockstep`, an agent's evaluation only)."""
    from basis_bench.harness.coverage import SuiteFeatures

    seeds = episode_seeds("eval", seed, n)
    if lockstep:
        if share_env or suite_features:
            raise ValueError("lockstep evaluation is for agents: no share_env, no suite_features")
        envs = [gym.make(env_id, task=task) for _ in seeds]
        try:
            episodes = rollout_lockstep(envs, policy, seeds, log_info=("lane",))
        finally:
            for env in envs:
                env.close()
        if on_episode is not None:
            on_episode(n, n)
        return _eval_rollout(episodes)
    episodes = []
    env, log_info = None, ("lane",)
    if suite_features:
        env, log_info = SuiteFeatures(gym.make(env_id, task=task)), ("lane", "suite_features")
    try:
        for episode in run_episodes(
            env_id, task, policy, seeds, env=env, log_info=log_info, share_env=share_env
        ):
            episodes.append(episode)
            if on_episode is not None:
                on_episode(len(episodes), n)
    finally:
        if env is not None:
            env.close()
    return _eval_rollout(episodes)


def _eval_rollout(episodes: list[Episode]) -> EvalRollout:
    if all("lane" in e.step_info for e in episodes):
        return EvalRollout(episodes, [e.step_info["lane"].astype(np.int64) for e in episodes])
    return EvalRollout(episodes, None)


# ---------------------------------------------------------------------- agents' rewards
class RewardCheckError(ValueError):
    """An agent's ``reward()`` returned something other than one finite number per
    transition."""


def memoised_reward(reward_fn, size: int = 8):
    """``reward_fn`` answering a repeated batch from memory: the results of the last ``size``
    distinct batches, keyed by the exact bytes (dtype and shape included) of ``(obs, actions,
    next_obs)``. The Fruit learner keeps its own plan of each layout (its ``cache_plans``), so
    this now answers only the batches it asks again (a layout it has dropped, or the reference
    path that re-plans every step); it assumes that the reward is a deterministic function of
    its inputs, as the agent protocol says."""
    cache: OrderedDict[bytes, np.ndarray] = OrderedDict()

    def memoised(obs, actions, next_obs) -> np.ndarray:
        digest = hashlib.blake2b(digest_size=20)
        for array in (obs, actions, next_obs):
            array = np.ascontiguousarray(array)
            digest.update(f"{array.dtype.str}{array.shape}".encode())
            digest.update(array.data)
        key = digest.digest()
        if key in cache:
            cache.move_to_end(key)
            return cache[key].copy()
        values = np.asarray(reward_fn(obs, actions, next_obs), dtype=np.float64)
        cache[key] = values.copy()
        if len(cache) > size:
            cache.popitem(last=False)
        return values

    return memoised


def agent_reward_function(agent) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """``agent.reward`` as a checked batched reward function:
    ``np.asarray(agent.reward(o, a, n), float64).reshape(-1)``, refused
    (:class:`RewardCheckError`) unless it holds one finite value per transition."""

    def reward_fn(obs, actions, next_obs) -> np.ndarray:
        n = len(actions)
        # Writable arrays (the coverage set's are read-only): what torch.as_tensor expects.
        obs, actions, next_obs = (np.require(x, requirements="W") for x in (obs, actions, next_obs))
        raw = agent.reward(obs, actions, next_obs)
        if raw is None:
            raise RewardCheckError(
                f"agent.reward returned None for {n} transitions, but the agent has "
                "has_reward = True (set has_reward = False for an agent without a reward)"
            )
        try:
            values = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise RewardCheckError(f"agent.reward returned no numbers ({error})") from error
        if values.size != n:
            raise RewardCheckError(
                f"agent.reward returned shape {values.shape} for {n} transitions; it must return "
                f"one reward per transition, shape ({n},)"
            )
        values = values.reshape(-1)
        bad = ~np.isfinite(values)
        if bad.any():
            kinds = sorted({"NaN" if np.isnan(v) else "infinite" for v in values[bad]})
            raise RewardCheckError(
                f"agent.reward returned {' and '.join(kinds)} values at {int(bad.sum())} of {n} "
                f"transitions (first at row {int(np.flatnonzero(bad)[0])})"
            )
        return values

    return reward_fn


def score_reward(reward_fn, coverage: Coverage, settings: dict, seed: int) -> dict:
    """Every reward score of ``reward_fn`` on ``coverage`` (the coverage task's true reward),
    as JSON-ready numbers: :func:`~basis_bench.metrics.reward_scores`' fields, or without
    EPIC (``epic`` ``None``) where ``settings["reward_scores"]["epic"]`` is false. EPIC is
    seeded by the run ``seed``: the same coverage rows and mean samples for every reward."""
    from basis_bench.metrics import reward_affine_fit, reward_error, reward_scores

    options = settings["reward_scores"]
    if options["epic"]:
        return reward_scores(
            reward_fn,
            None,
            coverage,
            gamma=GAMMA,
            n_mean_samples=options["n_mean_samples"],
            epic_transitions=options["epic_transitions"],
            seed=seed,
        ).as_dict()
    obs, actions, next_obs = coverage.transitions()
    r_hat = np.asarray(reward_fn(obs, actions, next_obs), dtype=np.float64).reshape(-1)
    r = np.asarray(coverage.reward_function()(obs, actions, next_obs), dtype=np.float64)
    error = reward_error(r_hat, r)
    slope, offset, affine = reward_affine_fit(r_hat, r)
    return {
        "epic": None,
        "pearson": error.pearson,
        "affine_mse": affine,
        "mse": error.mse,
        "affine_scale": slope,
        "affine_offset": offset,
        "epic_pearson": None,
        "constant_inferred": error.constant_inferred,
        "constant_true": error.constant_true,
        "n": error.n,
        "n_mean_samples": None,
        "epic_transitions": None,
        "gamma": GAMMA,
        "seed": int(seed),
    }


LEARNER_SWITCHES = ("env_id", "true_reward", "cache_plans", "reference", "reward_batches")
"""Learner attributes left out of its description: the env and reward it is given, switches
between implementations whose plans are the same bit for bit (tests/test_reoptimise.py: the
Fruit learner's layout cache, the driving learner's search tree), which must not make records
stale, and its count of reward batches (a measurement)."""


def learner_description(env_id: str) -> dict:
    """The re-optimising learner of ``env_id`` (:func:`~basis_bench.reoptimise.reoptimised_policy`):
    its class and its numeric settings, recorded so that a changed learner makes references and
    records stale."""
    from basis_bench.reoptimise import reoptimised_policy

    learner = reoptimised_policy(env_id, true_reward=True)
    cls = type(learner)
    settings = {
        key: value
        for key, value in sorted(vars(learner).items())
        if isinstance(value, bool | int | float | str) and key not in LEARNER_SWITCHES
    }
    return {"class": f"{cls.__module__}:{cls.__qualname__}", **settings}


# ---------------------------------------------------------------------- reference
REOPTIMISE_MEMO = 8
"""Distinct reward batches a re-optimised reward remembers (:func:`memoised_reward`)."""

REFERENCE_POLICIES = ("expert", "random", "copy-the-prior", "learner-ceiling")
"""The reference policy rows, in the leaderboard's order."""


@dataclass(frozen=True)
class Reference:
    """A stored reference (see the module doc): ``data`` the JSON (returns of the reference
    policies, the reference reward rows' scores), ``heldout`` the expert's held-out transitions,
    ``coverage`` the coverage set."""

    data: dict
    heldout: dict[str, np.ndarray]
    coverage: Coverage

    def summary(self) -> dict:
        """What a record carries of its reference: the files' checksums, the reference policy
        rows and the reference reward rows (JSON-ready, a few KB)."""
        data = self.data
        return {
            "format": data["format"],
            "coverage_sha256": data["coverage"]["sha256"],
            "coverage_content_sha256": data["coverage"]["content_sha256"],
            "coverage_transitions": data["coverage"]["transitions"],
            "episode_seeds": data["episode_seeds"],
            "policies": data["policies"],
            "rewards": data["rewards"],
        }


def _reference_paths(sweep_dir: Path, env_id: str, task: str, seed: int) -> tuple[Path, Path, Path]:
    stem = f"{env_id}--{task.replace('/', '-')}--s{seed}"
    base = Path(sweep_dir) / "references"
    return base / f"{stem}.json", base / f"{stem}.npz", base / f"{stem}--coverage.npz"


def _behaviour(env_id: str, rollout: EvalRollout) -> dict:
    from basis_bench.metrics import feature_expectations, fruit_colour_shares

    out = {"feature_expectations": feature_expectations(rollout.episodes, GAMMA).tolist()}
    if env_card(env_id).behaviour == "fruit_colour_shares":
        out["fruit_counts"] = fruit_colour_shares(rollout.episodes).counts.tolist()
    if rollout.lanes is not None:
        out["lanes"] = np.concatenate(rollout.lanes).tolist()
    return out


def _policy_row(returns, **extra) -> dict:
    returns = [float(r) for r in returns]
    return {"returns": returns, "mean": float(np.mean(returns)), **extra}


def _checksums_path(json_path: Path) -> Path:
    return json_path.with_suffix(".sha256")


def _write_checksums(json_path: Path, *others: Path) -> None:
    lines = "".join(f"{sha256_file(p)}  {p.name}\n" for p in (json_path, *others))
    atomic_write(_checksums_path(json_path), lambda file: file.write(lines.encode()))


def reference_problem(sweep_dir: Path, env_id: str, task: str, seed: int) -> str | None:
    """Why the stored reference of (env, task, seed) cannot be trusted, naming the file
    (``"<path> (sha256 mismatch)"``, ...), or ``None`` when every file matches its checksum."""
    json_path, *others = _reference_paths(sweep_dir, env_id, task, seed)
    sums = _checksums_path(json_path)
    try:
        lines = sums.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return f"{sums} (no checksum file: the reference is incomplete or older)"
    recorded = {}
    for line in lines:
        digest, _, name = line.partition("  ")
        recorded[name] = digest
    for path in (json_path, *others):
        if path.name not in recorded:
            return f"{path} (no sha256 recorded in {sums.name})"
        try:
            if sha256_file(path) != recorded[path.name]:
                return f"{path} (sha256 mismatch)"
        except OSError as error:
            return f"{path} ({describe_os_error(error)})"
    return None


def _reference_is_current(
    sweep_dir: Path, env_id: str, task: str, seed: int, settings, warn
) -> bool:
    json_path, npz_path, cov_path = _reference_paths(sweep_dir, env_id, task, seed)
    if not any(p.exists() for p in (json_path, npz_path, cov_path)):
        return False
    if not _checksums_path(json_path).exists():
        warn(
            f"no checksum: {_checksums_path(json_path)} (a reference of an older basis-bench, "
            "or a build that stopped); rebuilding"
        )
        return False
    problem = reference_problem(sweep_dir, env_id, task, seed)
    if problem is not None:
        warn(f"corrupt: {problem}; rebuilding")
        return False
    try:
        data = read_json(json_path)
        if data.get("format") != REFERENCE_FORMAT or data.get("settings") != settings:
            return False
        with np.load(npz_path, allow_pickle=False) as held:
            if not set(held.files) >= {"obs", "actions", "next_obs", "rewards", "features"}:
                return False
        return sha256_file(cov_path) == data["coverage"]["sha256"]
    except Exception:  # missing or unreadable: recompute
        return False


def _save_coverage(coverage: Coverage, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    try:
        coverage.save(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def build_coverage(
    env_id: str, task: str, seed: int, by_source: dict[str, EvalRollout], episodes: int
) -> Coverage:
    """The coverage set of the first ``episodes`` episodes of each source's rollout (stacked in
    ``by_source``'s order), with every suite task's features: from the card's batched features
    function, else from the rollouts' ``suite_features`` logs. The same set as
    :func:`~basis_bench.harness.coverage.collect_coverage` with those sources' policies."""
    episodes_by_source = {s: r.episodes[:episodes] for s, r in by_source.items()}
    if env_card(env_id).reward_features_function() is not None:
        return coverage_from_episodes(episodes_by_source, env_id=env_id, task=task, seed=seed)
    names = list(task_space(env_id).tasks)
    logged = np.concatenate(
        [e.step_info["suite_features"] for eps in episodes_by_source.values() for e in eps]
    )
    return coverage_from_episodes(
        episodes_by_source,
        env_id=env_id,
        task=task,
        task_features={name: logged[:, k] for k, name in enumerate(names)},
        seed=seed,
    )


def ensure_reference(
    sweep_dir: Path, env_id: str, task: str, seed: int, settings: dict, report=None, warn=None
) -> Path:
    """Compute and store the reference of (env, task, seed) unless a matching one exists.

    ``settings``: :meth:`~basis_bench.harness.spec.SweepSpec.reference_settings` (stored in the
    reference and compared on reuse). ``report(message)`` is told each step; ``warn(line)`` of
    a stored reference that fails its checksums (it is rebuilt)."""
    from basis_bench.metrics import RANDOM_SOURCE, reference_rewards
    from basis_bench.reoptimise import reoptimised_policy

    report = report or (lambda message: None)
    json_path, npz_path, cov_path = _reference_paths(sweep_dir, env_id, task, seed)
    if _reference_is_current(sweep_dir, env_id, task, seed, settings, warn or (lambda line: None)):
        return json_path
    _checksums_path(json_path).unlink(missing_ok=True)  # the files change: trust none meanwhile
    name = task_space(env_id).task(task).name
    n_eval, n_held = settings["eval_episodes"], settings["heldout_episodes"]
    n_cov = settings["coverage"]["episodes_per_source"]
    sources, priors = settings["coverage"]["sources"], settings["prior_tasks"]
    suite = env_card(env_id).reward_features_function() is None  # log every task's features
    n_actions = int(env_spaces(env_id)[1].n)

    def play(label: str, policy, n: int) -> EvalRollout:
        report(f"{label}: {n} episodes")
        return rollouts(env_id, name, policy, seed, n, share_env=True, suite_features=suite)

    # Every trusted policy plays once, as many eval-stream episodes as its uses need: the
    # expert (evaluation, held-out transitions, coverage), the random policy, each pre-training
    # expert (copy-the-prior candidate and/or coverage source).
    def needed(source: str, evaluation: bool) -> int:
        return max(n_eval if evaluation else 0, n_cov if source in sources else 0)

    expert = play("expert", load_expert(env_id, name), max(n_held, needed(f"expert/{name}", True)))
    rand = play("random", random_policy(n_actions), needed(RANDOM_SOURCE, True))
    played = {f"expert/{name}": expert, RANDOM_SOURCE: rand}
    for train in task_space(env_id).train:
        source = f"expert/{train.name}"
        n = needed(source, train.name in priors)
        if n and source not in played:
            played[source] = play(f"expert of {train.name}", load_expert(env_id, train.name), n)
    ceiling = play("learner ceiling", reoptimised_policy(env_id, true_reward=True), n_eval)

    report("coverage set")
    coverage = build_coverage(env_id, name, seed, {s: played[s] for s in sources}, n_cov)
    _save_coverage(coverage, cov_path)

    held = expert.episodes[:n_held]
    arrays = {
        "obs": np.concatenate([e.observations[:-1] for e in held]),
        "actions": np.concatenate([e.actions for e in held]),
        "next_obs": np.concatenate([e.observations[1:] for e in held]),
        "rewards": np.concatenate([e.rewards for e in held]),
        "features": np.concatenate([e.reward_features for e in held]),
    }
    atomic_write(npz_path, lambda file: np.savez_compressed(file, **arrays))

    evaluation = expert.head(n_eval)
    candidates = {t: float(np.mean(played[f"expert/{t}"].returns[:n_eval])) for t in priors}
    policies = {
        "expert": _policy_row(evaluation.returns),
        "random": _policy_row(rand.returns[:n_eval]),
        "copy-the-prior": None,
        "learner-ceiling": _policy_row(ceiling.returns),
    }
    if candidates:
        best = max(candidates, key=lambda t: candidates[t])  # the first of equal means
        policies["copy-the-prior"] = _policy_row(
            played[f"expert/{best}"].returns[:n_eval], task=best, candidates=candidates
        )

    rewards = {}
    rows = reference_rewards(env_id, name, coverage, seed)
    for row, fn in rows.items():
        report(f"reference reward {row}: scores")
        entry = {"scores": score_reward(fn, coverage, settings, seed), "reoptimised": None}
        if row in settings["reference_reoptimise"]:
            if row == "true" and suite:  # known on logged states only: the ceiling itself
                returns, via = ceiling.returns, "learner-ceiling"
            else:
                learner = reoptimised_policy(env_id, memoised_reward(fn, REOPTIMISE_MEMO))
                returns = play(f"reference reward {row}: re-optimised", learner, n_eval).returns
                via = "reward function"
            entry["reoptimised"] = {
                **_policy_row(returns),
                "value_difference": float(np.mean(ceiling.returns) - np.mean(returns)),
                "via": via,
            }
        rewards[row] = entry
    atomic_write_json(
        json_path,
        {
            "format": REFERENCE_FORMAT,
            "env_id": env_id,
            "task": name,
            "seed": seed,
            "settings": settings,
            "episode_seeds": [e.seed for e in evaluation.episodes],
            "expert_returns": evaluation.returns,
            "random_returns": rand.returns[:n_eval],
            "expert_behaviour": _behaviour(env_id, evaluation),
            "policies": policies,
            "rewards": rewards,
            "coverage": {
                "file": cov_path.name,
                "sha256": sha256_file(cov_path),
                "content_sha256": sha256_arrays(
                    coverage.obs, coverage.actions, coverage.next_obs, coverage.rewards
                ),
                "transitions": len(coverage),
                "episodes_per_source": coverage.episodes_per_source,
                "source_shares": coverage.source_shares(),
            },
        },
    )
    _write_checksums(json_path, npz_path, cov_path)
    return json_path


def load_reference(sweep_dir: Path, env_id: str, task: str, seed: int) -> Reference:
    """The stored reference of (env, task, seed); ``ValueError`` naming the file if one fails
    its checksum (``corrupt: <path> (sha256 mismatch)``: a rerun of the sweep rebuilds it). A
    reference of an older tree, without checksums, is read as before (its coverage file's
    sha256 checked), so that its finished sweeps still validate."""
    json_path, npz_path, cov_path = _reference_paths(sweep_dir, env_id, task, seed)
    legacy = not _checksums_path(json_path).exists()
    problem = None if legacy else reference_problem(sweep_dir, env_id, task, seed)
    if problem is not None:
        raise ValueError(f"corrupt: {problem}; a rerun of the sweep rebuilds the reference")
    data = read_json(json_path)
    if data.get("format") != REFERENCE_FORMAT:
        raise ValueError(
            f"{json_path}: reference format {data.get('format')!r}, expected {REFERENCE_FORMAT!r}"
        )
    if sha256_file(cov_path) != data["coverage"]["sha256"]:
        raise ValueError(f"{cov_path}: its sha256 is not the one {json_path.name} records")
    with np.load(npz_path, allow_pickle=False) as held:
        arrays = {k: held[k] for k in held.files}
    return Reference(data, arrays, Coverage.load(cov_path))
