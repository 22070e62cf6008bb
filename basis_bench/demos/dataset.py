"""Demonstration datasets on disk, as Minari datasets, and their typed loaders.

**Layout.** A dataset is a plain Minari (HDF5) dataset, so ``minari.load_dataset(dataset_id)``
reads it when ``MINARI_DATASETS_PATH`` points at its root::

    <root>/basis-bench/namespace_metadata.json
    <root>/basis-bench/fruit-test-planner-greedy-s0-v1/data/metadata.json
    <root>/basis-bench/fruit-test-planner-greedy-s0-v1/data/main_data.hdf5

*root* is the ``root`` argument, else ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``
(Minari's own default). Per episode Minari stores ``observations`` (``T + 1`` rows),
``actions``, ``rewards``, ``terminations`` and ``truncations`` (``T`` rows each), the reset
seed, and, in ``infos/reward_features``, the reward features (``T`` rows: row ``t`` belongs to
step ``t``, there is no row for the reset).

**Ids** follow Minari's ``namespace/name-vN`` rule. The default id is
``basis-bench/<env>-<task>-<expert kind>[-<temperature>]-s<seed>-v1``, e.g.
``basis-bench/fruit-train0-dqn-t0p5-s3-v1`` (env ``BasisFruit-v1`` without ``Basis`` and the
version; ``/`` dropped from task names; a task that is not the suite task of its name gets a
hash of its weights and parameters; ``.`` in a temperature written ``p``).

**Metadata** lives in Minari's ``metadata.json``: Minari's own keys (``dataset_id``,
``algorithm_name``, ``author``, ``description``, ``env_spec`` with the task as a kwarg, so
``recover_environment()`` rebuilds the env of the task, ...) and one key of ours, ``basis_bench``,
the *record*: env id, task, reward terms, expert description, seed and seed stream, episode
seeds and lengths, episode and transition counts, observation shape and dtype, number of
actions, return statistics, package versions, creation time and the checksums.

**Checksums** (all sha256, all checked on every load):

* ``data_sha256``, over the canonical arrays (see :func:`data_sha256`): for each episode in
  order, for each of observations (their stored dtype), actions (int64), rewards (float64),
  reward_features (float64), terminations (bool), truncations (bool), the text
  ``"<name> <dtype> <shape>\\n"`` then the little-endian C-order bytes. It identifies the data
  whatever the file format, and is the same for the same collection on any machine.
* ``files``: the byte size and sha256 of each data file (``data/main_data.hdf5``), which catches
  any damage to the file, also in bytes the arrays do not read.
* ``record_sha256``: over the record without its ``checksum`` entry, as compact JSON with sorted
  keys, so an edited record (a changed task, say) is caught too.

**What an agent gets.** :func:`load_demonstrations` returns :class:`Demonstrations`, with no
rewards, no reward features and no task; its ``info`` (:class:`DemonstrationInfo`) keeps only
what does not reveal the reward. :func:`load_evaluation_data` returns the rewards, reward
features and task, for metrics only.

**Writes are atomic**: the dataset is built in a hidden staging folder under the root and renamed
into place; an existing dataset is only replaced with ``force=True``.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import shutil
import tempfile
import threading
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import gymnasium as gym
import numpy as np

from basis_bench.demos.collect import SEED_KINDS, Episode, episode_seeds
from basis_bench.demos.errors import (
    DatasetError,
    DatasetExistsError,
    DatasetIntegrityError,
    DatasetNotFoundError,
)
from basis_bench.envs import task_space
from basis_bench.provenance import package_versions
from basis_bench.tasks import Task, TaskSpec

__all__ = [
    "DEFAULT_ROOT",
    "NAMESPACE",
    "RECORD_KEY",
    "DemonstrationInfo",
    "Demonstrations",
    "EvaluationData",
    "data_sha256",
    "dataset_root",
    "default_dataset_id",
    "describe_dataset",
    "list_datasets",
    "load_demonstrations",
    "load_evaluation_data",
    "write_dataset",
]

DEFAULT_ROOT = Path("~/.minari/datasets")
"""The datasets root when neither ``root`` nor ``$MINARI_DATASETS_PATH`` is given (Minari's)."""

NAMESPACE = "basis-bench"

DATASET_VERSION = 1
"""The version of the default dataset ids (``...-v1``). Bumped whenever what a default id
holds changes; ids of an earlier version refuse to load. v1 (2026-12-15): ``BasisFruit-v1`` and
its test task red 0.65 / orange 0.35, the 5-step driving experts."""
"""The Minari namespace of default dataset ids."""

RECORD_KEY = "basis_bench"
"""The key of basis-bench's record in Minari's ``metadata.json``."""

FORMAT = "basis-bench-demos/1"
"""The version of the record layout, stored as ``record["format"]``."""

_DATA_DIR = "data"
_METADATA_FILE = "metadata.json"
_FEATURES_INFO = "reward_features"
# Minari's id rule (namespace/name-vN) with the version required: minari.parse_dataset_id
# itself fails on an id without one.
_ID_RE = re.compile(r"^(?:[-_\w][-_\w/]*[-_\w]+/)?[-_\w]+?-v\d+$")
# create_dataset_from_buffers reads the root from this variable only, so writes set it briefly.
_MINARI_ENV_LOCK = threading.Lock()


# ====================================================================== public types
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


# ====================================================================== paths and ids
def dataset_root(root: str | os.PathLike | None = None) -> Path:
    """The datasets root: ``root``, else ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``,
    made absolute (Minari joins a relative data path onto itself)."""
    if root is None:
        root = os.environ.get("MINARI_DATASETS_PATH") or DEFAULT_ROOT
    return Path(root).expanduser().absolute()


def default_dataset_id(env_id: str, task: TaskSpec, expert: Mapping, seed: int) -> str:
    """The default id ``basis-bench/<env>-<task>-<kind>[-<temperature>]-s<seed>-v1``.

    See the module docstring. Raises :class:`ValueError` for an unknown env or task or an
    expert without a ``kind``.
    """
    space = task_space(env_id)
    task = space.task(task)
    expert = _check_expert(expert)
    env = re.sub(r"-v\d+$", "", env_id)
    env = re.sub(r"^Basis", "", env).lower()
    task_part = task.name.replace("/", "")
    suite_task = space.tasks.get(task.name)
    if suite_task is None or (suite_task.weights, suite_task.params) != (task.weights, task.params):
        task_part += "-" + _sha256_json(task.to_dict())[:8]
    parts = [env, task_part, str(expert["kind"])]
    if "temperature" in expert:
        parts.append(_temperature_tag(expert["temperature"]))
    parts.append(f"s{seed}")
    name = re.sub(r"[^-_A-Za-z0-9]", "-", "-".join(parts))
    return f"{NAMESPACE}/{name}-v{DATASET_VERSION}"


def list_datasets(root: str | os.PathLike | None = None) -> list[str]:
    """The ids of the Minari datasets under ``root`` (any Minari dataset, not only ours)."""
    base = dataset_root(root)
    found: list[str] = []

    def walk(folder: Path) -> None:
        if (folder / _DATA_DIR / _METADATA_FILE).is_file():
            found.append(folder.relative_to(base).as_posix())
            return
        for child in sorted(folder.iterdir()):
            if child.is_dir() and not child.name.startswith("."):  # staging folders are hidden
                walk(child)

    if base.is_dir():
        walk(base)
    return sorted(found)


# ====================================================================== checksums
def data_sha256(episodes: Iterable[Episode]) -> str:
    """The sha256 of the canonical arrays of ``episodes`` (see the module docstring)."""
    digest = hashlib.sha256(b"basis-bench demonstrations v1\n")
    for episode in episodes:
        for name, dtype in (
            ("observations", None),
            ("actions", np.int64),
            ("rewards", np.float64),
            ("reward_features", np.float64),
            ("terminations", np.bool_),
            ("truncations", np.bool_),
        ):
            array = getattr(episode, name)
            dtype = np.dtype(dtype or array.dtype).newbyteorder("<")
            array = np.ascontiguousarray(array, dtype=dtype)
            digest.update(f"{name} {dtype.str} {array.shape}\n".encode())
            digest.update(array.tobytes())
    return digest.hexdigest()


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _sha256_json(value) -> str:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _record_sha256(record: Mapping) -> str:
    return _sha256_json({k: v for k, v in record.items() if k != "checksum"})


# ====================================================================== writing
def write_dataset(
    episodes: Sequence[Episode],
    *,
    env_id: str,
    task: TaskSpec,
    expert: Mapping,
    seed: int,
    root: str | os.PathLike | None = None,
    dataset_id: str | None = None,
    force: bool = False,
) -> str:
    """Write ``episodes`` as a Minari dataset and return its id.

    Arguments:
        episodes: from :func:`~basis_bench.demos.collect_episodes` with this env, task and seed.
        env_id: the environment they were collected in.
        task: the task they were collected for (checked against their rewards).
        expert: a JSON-ready description of the expert, with a string ``kind`` (e.g.
            ``"planner"``, ``"dqn"``) and optionally ``temperature`` (a number or
            ``"greedy"``), ``mean_return``, ``checkpoint_sha256``, ...
        seed: the collection seed; the episodes' seeds must be that seed's ``"demo"`` (or
            ``"eval"``) stream.
        root: the datasets root (see :func:`dataset_root`).
        dataset_id: a Minari id ``namespace/name-vN``; default :func:`default_dataset_id`.
        force: replace an existing dataset of that id.

    Raises:
        DatasetExistsError: the dataset exists and ``force`` is False.
        ValueError: for an unknown env or task, episodes that do not fit the env, task or seed,
            an expert without ``kind`` or not JSON-ready, or a malformed id.
    """
    space = task_space(env_id)
    task = space.task(task)
    expert = _check_expert(expert)
    episodes = list(episodes)
    dataset_id = dataset_id or default_dataset_id(env_id, task, expert, seed)
    _check_id(dataset_id)
    base = dataset_root(root)
    target = base / dataset_id
    if target.exists() and not force:
        raise DatasetExistsError(_exists_message(dataset_id, target))

    env = gym.make(env_id, task=task.to_dict())  # its spec carries the task for Minari
    try:
        stream = _check_episodes(episodes, env, space, task, seed)
        record = _make_record(dataset_id, env_id, env, space, task, expert, seed, stream, episodes)
        base.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=base))
        try:
            staged = staging / dataset_id
            _create_minari_dataset(staging, dataset_id, env, episodes, task, expert, seed)
            record["checksum"] = {
                "data_sha256": data_sha256(episodes),
                "files": _file_entries(staged),
                "record_sha256": _record_sha256(record),
            }
            _update_minari_metadata(staged, {RECORD_KEY: record})
            _install(staged, target, dataset_id, force)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    finally:
        env.close()
    _ensure_namespace_metadata(base, dataset_id)
    return dataset_id


def _check_expert(expert: Mapping) -> dict:
    if not isinstance(expert, Mapping) or not isinstance(expert.get("kind"), str):
        raise ValueError(
            "expert must be a dict with a string 'kind' (e.g. {'kind': 'planner', "
            f"'temperature': 'greedy'}}), got {expert!r}"
        )
    try:  # normalise to what the JSON record will hold (tuples become lists, ...)
        return json.loads(json.dumps(dict(expert)))
    except (TypeError, ValueError) as error:
        raise ValueError(f"expert description must be JSON-ready: {error}") from None


def _temperature_tag(temperature) -> str:
    if temperature in (None, "greedy", 0):
        return "greedy"
    if isinstance(temperature, int | float):
        return "t" + f"{temperature:g}".replace(".", "p").replace("-", "m")
    return str(temperature)


def _check_episodes(episodes: list[Episode], env: gym.Env, space, task: Task, seed: int) -> str:
    """Check that the episodes fit the env, task and seed; return their seed stream."""
    env_id = space.env_id
    if not episodes:
        raise ValueError("no episodes to write; collect some with collect_episodes")
    obs_space = env.observation_space
    weights = task.weight_vector()
    for i, episode in enumerate(episodes):
        if not isinstance(episode, Episode):
            raise ValueError(f"episode {i} is a {type(episode).__name__}, not an Episode")
        obs = episode.observations
        if obs.shape[1:] != obs_space.shape or obs.dtype != obs_space.dtype:
            raise ValueError(
                f"episode {i} has observations of shape {obs.shape[1:]} and dtype {obs.dtype}; "
                f"{env_id} observations are {obs_space.shape} {obs_space.dtype}"
            )
        if not np.all((episode.actions >= 0) & (episode.actions < env.action_space.n)):
            raise ValueError(
                f"episode {i} has actions outside [0, {env.action_space.n - 1}] of {env_id}"
            )
        if episode.reward_features.shape[1] != len(space.terms):
            raise ValueError(
                f"episode {i} has {episode.reward_features.shape[1]} reward features; {env_id} "
                f"has {len(space.terms)}: {', '.join(space.terms)}"
            )
        if not np.allclose(episode.rewards, episode.reward_features @ weights, atol=1e-9):
            raise ValueError(
                f"the rewards of episode {i} are not task {task.name!r}'s weights times its "
                "reward features: were the episodes collected for another task?"
            )
    seeds = [episode.seed for episode in episodes]
    for kind in SEED_KINDS:
        if seeds == episode_seeds(kind, seed, len(seeds)):
            return kind
    shown = min(3, len(seeds))
    raise ValueError(
        f"the episodes were not collected with seed={seed}: their reset seeds begin "
        f"{seeds[:shown]}, the first {len(seeds)} seeds of seed {seed}'s streams begin "
        f"{episode_seeds('demo', seed, shown)} (demo) and {episode_seeds('eval', seed, shown)} "
        "(eval); pass the seed that collect_episodes was given"
    )


def _make_record(dataset_id, env_id, env, space, task, expert, seed, stream, episodes) -> dict:
    returns = np.array([episode.total_return for episode in episodes])
    return {
        "format": FORMAT,
        "dataset_id": dataset_id,
        "env_id": env_id,
        "task": task.to_dict(),
        "reward_terms": list(space.terms),
        "expert": expert,
        "seed": int(seed),
        "seed_stream": stream,
        "episode_seeds": [int(episode.seed) for episode in episodes],
        "episode_lengths": [len(episode) for episode in episodes],
        "episodes": len(episodes),
        "transitions": sum(len(episode) for episode in episodes),
        "observation_shape": list(env.observation_space.shape),
        "observation_dtype": str(env.observation_space.dtype),
        "n_actions": int(env.action_space.n),
        "returns": {
            "mean": float(returns.mean()),
            "std": float(returns.std()),
            "min": float(returns.min()),
            "max": float(returns.max()),
        },
        "versions": package_versions(),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }


@contextlib.contextmanager
def _minari_datasets_path(path: Path):
    """Point Minari at ``path`` for the duration (it reads the root from the environment)."""
    with _MINARI_ENV_LOCK:
        previous = os.environ.get("MINARI_DATASETS_PATH")
        os.environ["MINARI_DATASETS_PATH"] = str(path)
        try:
            yield
        finally:
            if previous is None:
                del os.environ["MINARI_DATASETS_PATH"]
            else:
                os.environ["MINARI_DATASETS_PATH"] = previous


def _create_minari_dataset(staging, dataset_id, env, episodes, task, expert, seed) -> None:
    import minari
    from minari.data_collector import EpisodeBuffer

    buffers = [
        EpisodeBuffer(
            id=i,
            seed=int(episode.seed),
            observations=episode.observations,
            actions=episode.actions.astype(np.int64),
            rewards=episode.rewards.astype(np.float64),
            terminations=episode.terminations.astype(bool),
            truncations=episode.truncations.astype(bool),
            infos={_FEATURES_INFO: episode.reward_features.astype(np.float64)},
        )
        for i, episode in enumerate(episodes)
    ]
    temperature = expert.get("temperature")
    algorithm = expert["kind"]
    if temperature is not None:
        algorithm += f" (temperature {temperature})"
    steps = sum(len(episode) for episode in episodes)
    with _minari_datasets_path(staging), warnings.catch_warnings():
        # Minari warns about every optional field left out (email, permalink, eval env).
        warnings.filterwarnings(
            "ignore", message=r".*(is set to None|env_spec is None)", category=UserWarning
        )
        minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            env=env,
            algorithm_name=algorithm,
            author="basis-bench",
            description=(
                f"basis-bench demonstrations: {len(episodes)} episodes ({steps} transitions) of "
                f"a {algorithm} expert on task {task.name!r} of {env.spec.id}, seed {seed}. "
                f"infos/{_FEATURES_INFO} holds the reward features of each step."
            ),
            data_format="hdf5",
            jpeg_encoding=False,  # lossless, whatever the observation shape
        )


def _file_entries(dataset_dir: Path) -> dict[str, dict]:
    """Size and sha256 of every data file (not metadata.json, which holds these entries)."""
    entries = {}
    for path in sorted((dataset_dir / _DATA_DIR).rglob("*")):
        if path.is_file() and path.name != _METADATA_FILE:
            relative = path.relative_to(dataset_dir).as_posix()
            entries[relative] = {"bytes": path.stat().st_size, "sha256": _file_sha256(path)}
    return entries


def _update_minari_metadata(dataset_dir: Path, entries: dict) -> None:
    from minari.dataset.minari_storage import MinariStorage

    MinariStorage.read(dataset_dir / _DATA_DIR).update_metadata(entries)


def _install(staged: Path, target: Path, dataset_id: str, force: bool) -> None:
    """Rename the staged dataset into place; with ``force``, replace what is there."""
    target.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if force and target.exists():
        # Linux cannot swap two folders in one rename: move the old one aside, then drop it.
        old = Path(tempfile.mkdtemp(prefix=f".replaced-{target.name}-", dir=target.parent))
        os.rename(target, old / target.name)
    try:
        os.rename(staged, target)  # fails if a non-empty folder is there (a concurrent writer)
    except OSError as error:
        if old is not None:
            os.rename(old / target.name, target)
        if error.errno in (errno.EEXIST, errno.ENOTEMPTY):
            raise DatasetExistsError(_exists_message(dataset_id, target)) from None
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _exists_message(dataset_id: str, target: Path) -> str:
    return (
        f"dataset {dataset_id!r} already exists at {target}; pass force=True "
        "(--force on the command line) to overwrite it, or choose another dataset id"
    )


def _ensure_namespace_metadata(base: Path, dataset_id: str) -> None:
    """Give each namespace folder the metadata file Minari's own writer leaves there."""
    parts = dataset_id.split("/")[:-1]
    for depth in range(1, len(parts) + 1):
        namespace = "/".join(parts[:depth])
        content = {"description": "basis-bench demonstration datasets"}
        if namespace != NAMESPACE:
            content = {}
        with contextlib.suppress(FileExistsError):
            with open(base / namespace / "namespace_metadata.json", "x") as file:
                json.dump(content, file)


# ====================================================================== reading
@dataclass(frozen=True, eq=False)
class _Stored:
    """A dataset read from disk and verified."""

    dataset_id: str
    path: Path
    record: dict
    episodes: list[Episode]


def _check_id(dataset_id: str) -> None:
    if not isinstance(dataset_id, str) or not _ID_RE.fullmatch(dataset_id) or "//" in dataset_id:
        raise DatasetError(
            f"malformed dataset id {dataset_id!r}; ids look like 'namespace/name-v1' "
            "(letters, digits, '-' and '_', an optional namespace, a version -vN)"
        )
    name, _, version = dataset_id.rpartition("-v")
    if dataset_id.startswith(NAMESPACE + "/") and int(version) < DATASET_VERSION:
        raise DatasetError(
            f"dataset {dataset_id!r} is of an earlier basis-bench version: its content changed "
            f"since; use '{name}-v{DATASET_VERSION}' (collect it with `basis-bench demos make`)"
        )


def _dataset_dir(dataset_id: str, root) -> Path:
    _check_id(dataset_id)
    base = dataset_root(root)
    path = base / dataset_id
    if not path.is_dir():
        if not base.is_dir():
            where = f"{base} (the folder does not exist)"
        else:
            where = f"{base}; datasets there: {', '.join(list_datasets(base)) or 'none'}"
        raise DatasetNotFoundError(
            f"no dataset {dataset_id!r} under {where}. Give root= or set MINARI_DATASETS_PATH "
            "to the folder that holds it"
        )
    return path


def _read_record(dataset_id: str, path: Path, verify: bool = True) -> dict:
    """The record from ``metadata.json``, with its own checksum verified if ``verify``."""
    metadata_file = path / _DATA_DIR / _METADATA_FILE
    if not metadata_file.is_file():
        raise DatasetIntegrityError(
            f"dataset {dataset_id!r} at {path} is incomplete: {metadata_file} is missing"
        )
    try:
        metadata = json.loads(metadata_file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DatasetIntegrityError(
            f"dataset {dataset_id!r}: cannot parse {metadata_file}, it is truncated or "
            f"corrupted ({error})"
        ) from None
    record = metadata.get(RECORD_KEY) if isinstance(metadata, dict) else None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise DatasetError(
            f"dataset {dataset_id!r} at {path} is not a basis-bench demonstration dataset: "
            f"{metadata_file} has no {RECORD_KEY!r} record of format {FORMAT!r}"
        )
    expected = record.get("checksum", {}).get("record_sha256")
    actual = _record_sha256(record)
    if verify and actual != expected:
        raise DatasetIntegrityError(
            f"checksum mismatch for dataset {dataset_id!r}: the {RECORD_KEY!r} record in "
            f"{metadata_file} has sha256 {actual}, it says {expected}; the metadata was edited "
            "or corrupted"
        )
    return record


def _check_request(dataset_id: str, record: dict, env_id, observation_shape) -> None:
    if env_id is not None and record["env_id"] != env_id:
        raise DatasetError(
            f"dataset {dataset_id!r} holds demonstrations of {record['env_id']}, not of {env_id}"
        )
    if observation_shape is not None and tuple(record["observation_shape"]) != tuple(
        observation_shape
    ):
        raise DatasetError(
            f"dataset {dataset_id!r} holds observations of shape "
            f"{tuple(record['observation_shape'])}, not {tuple(observation_shape)}"
        )


def _verify_files(dataset_id: str, path: Path, record: dict) -> None:
    files = record["checksum"]["files"]
    if not files:
        raise DatasetIntegrityError(f"dataset {dataset_id!r}: its record lists no data files")
    for relative, entry in files.items():
        file = path / relative
        if not file.is_file():
            raise DatasetIntegrityError(f"dataset {dataset_id!r} is incomplete: {file} is missing")
        size = file.stat().st_size
        if size < entry["bytes"]:
            raise DatasetIntegrityError(
                f"dataset {dataset_id!r} is truncated: {file} is {size} bytes, its record says "
                f"{entry['bytes']}; rewrite the dataset (force=True / --force)"
            )
        if size > entry["bytes"]:
            raise DatasetIntegrityError(
                f"dataset {dataset_id!r} was modified: {file} is {size} bytes, its record says "
                f"{entry['bytes']}"
            )
        digest = _file_sha256(file)
        if digest != entry["sha256"]:
            raise DatasetIntegrityError(
                f"checksum mismatch for dataset {dataset_id!r}: {file} has sha256 {digest}, "
                f"its record says {entry['sha256']}; the file is corrupted or was modified, "
                "rewrite the dataset (force=True / --force)"
            )


def _read_episodes(dataset_id: str, path: Path, record: dict) -> list[Episode]:
    import minari

    data_path = path / _DATA_DIR
    try:
        dataset = minari.MinariDataset(str(data_path))
        seeds = [m.get("seed") for m in dataset.storage.get_episode_metadata(range(len(dataset)))]
        episodes = [
            Episode(
                observations=data.observations,
                actions=data.actions,
                rewards=data.rewards,
                reward_features=data.infos[_FEATURES_INFO],
                terminations=data.terminations,
                truncations=data.truncations,
                seed=int(seed),
            )
            for data, seed in zip(dataset.iterate_episodes(), seeds, strict=True)
        ]
    except Exception as error:  # h5py and Minari raise many kinds (OSError, KeyError, ...)
        raise DatasetIntegrityError(
            f"dataset {dataset_id!r}: cannot read the data in {data_path}, it is truncated or "
            f"corrupted ({type(error).__name__}: {error})"
        ) from error
    if len(episodes) != record["episodes"]:
        raise DatasetIntegrityError(
            f"dataset {dataset_id!r}: {data_path} holds {len(episodes)} episodes, its record "
            f"says {record['episodes']}"
        )
    if [episode.seed for episode in episodes] != record["episode_seeds"]:
        raise DatasetIntegrityError(
            f"dataset {dataset_id!r}: the episode seeds in {data_path} differ from its record"
        )
    return episodes


def _load(dataset_id: str, root, env_id=None, observation_shape=None) -> _Stored:
    """Find, verify (record, files, data) and read a dataset."""
    path = _dataset_dir(dataset_id, root)
    record = _read_record(dataset_id, path)
    _check_request(dataset_id, record, env_id, observation_shape)
    _verify_files(dataset_id, path, record)
    episodes = _read_episodes(dataset_id, path, record)
    digest = data_sha256(episodes)
    if digest != record["checksum"]["data_sha256"]:
        raise DatasetIntegrityError(
            f"checksum mismatch for dataset {dataset_id!r}: the arrays read from {path} have "
            f"sha256 {digest}, its record says {record['checksum']['data_sha256']}"
        )
    return _Stored(dataset_id, path, record, episodes)


def _selection(
    stored: _Stored, transitions: int | None, trajectories: int | None, required: bool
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
        raise DatasetError(f"{unit}={amount} asked for, but {holds}")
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


# ====================================================================== loaders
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
        DatasetError: another env or observation shape, both or neither amount, a non-positive
            amount or more than the dataset holds, a malformed id.
    """
    stored = _load(dataset_id, root, env_id, observation_shape)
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
    stored = _load(dataset_id, root, env_id)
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


def describe_dataset(dataset_id: str, root: str | os.PathLike | None = None) -> dict:
    """What a dataset holds, where it came from, its checksum and whether it verifies.

    For ``basis-bench demos show``. Integrity problems do not raise: they are reported as
    ``checksum["verified"] = False`` with the reason in ``checksum["problem"]``.

    Raises:
        DatasetNotFoundError: no such dataset.
        DatasetError: the dataset is not a basis-bench dataset or its metadata is unreadable.
    """
    path = _dataset_dir(dataset_id, root)
    record = _read_record(dataset_id, path, verify=False)  # shown even if it fails to verify
    problem = None
    try:
        _load(dataset_id, root)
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
