"""Demonstration datasets on disk: ids, paths, writing and the checksums.

**Layout.** A dataset is a plain Minari (HDF5) dataset, so ``minari.load_dataset(dataset_id)``
reads it when ``MINARI_DATASETS_PATH`` points at its root::

    <root>/basis-bench/namespace_metadata.json
    <root>/basis-bench/fruit-test-planner-greedy-s0-v1/data/metadata.json
    <root>/basis-bench/fruit-test-planner-greedy-s0-v1/data/main_data.hdf5

*root* is the ``root`` argument, else ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``
(Minari's own default); the harness keeps its datasets under ``<results root>/datasets``. Per
episode Minari stores ``observations`` (``T + 1`` rows), ``actions``, ``rewards``,
``terminations`` and ``truncations`` (``T`` rows each), the reset seed, and, in
``infos/reward_features``, the reward features (``T`` rows: row ``t`` belongs to step ``t``,
there is no row for the reset).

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

**Checksums** (all sha256, all checked by :func:`read_stored`, so on every load):

* ``data_sha256``, over the canonical arrays (see :func:`data_sha256`): for each episode in
  order, for each of observations (their stored dtype), actions (int64), rewards (float64),
  reward_features (float64), terminations (bool), truncations (bool), the text
  ``"<name> <dtype> <shape>\\n"`` then the little-endian C-order bytes. It identifies the data
  whatever the file format, and is the same for the same collection on any machine.
* ``files``: the byte size and sha256 of each data file (``data/main_data.hdf5``), which catches
  any damage to the file, also in bytes the arrays do not read.
* ``record_sha256``: over the record without its ``checksum`` entry, as compact JSON with sorted
  keys, so an edited record (a changed task, say) is caught too.

**Writes are atomic**: the dataset is built in a hidden staging folder under the root and renamed
into place; an existing dataset is only replaced with ``force=True``. The staging folder is
removed on any error; its name, ``.staging-<pid>-<host>-<random>``, says which process wrote it,
so that the next write removes what a killed one left (see :func:`remove_stale_folders`).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import shutil
import socket
import stat
import tempfile
import threading
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import gymnasium as gym
import numpy as np

from basis_bench.demos.errors import (
    DatasetError,
    DatasetExistsError,
    DatasetIntegrityError,
    DatasetNotFoundError,
)
from basis_bench.envs import task_space
from basis_bench.io import sha256_file, sha256_json
from basis_bench.provenance import package_versions
from basis_bench.rollouts import SEED_KINDS, Episode, episode_seeds
from basis_bench.tasks import Task, TaskSpec

__all__ = [
    "DATASET_VERSION",
    "DEFAULT_ROOT",
    "FORMAT",
    "NAMESPACE",
    "RECORD_KEY",
    "StoredDataset",
    "check_dataset_id",
    "data_sha256",
    "dataset_dir",
    "dataset_root",
    "default_dataset_id",
    "list_datasets",
    "read_record",
    "read_stored",
    "remove_stale_folders",
    "write_dataset",
]

DEFAULT_ROOT = Path("~/.minari/datasets")
"""The datasets root when neither ``root`` nor ``$MINARI_DATASETS_PATH`` is given (Minari's)."""

NAMESPACE = "basis-bench"
"""The Minari namespace of default dataset ids."""

DATASET_VERSION = 1
"""The version of the default dataset ids (``...-v1``). Bumped whenever what a default id
holds changes; ids of an earlier version refuse to load (the versions are listed in
``docs/decisions.md``)."""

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
_STAGING = ".staging-"  # under the root: a dataset being built
_REPLACED = ".replaced-"  # beside a dataset replaced with force=True: the old one, going away
STALE_AFTER_S = 24 * 3600
"""A staging folder this old is removed whoever wrote it (another machine's, or one named
before the folders carried their writer's pid): no write takes a day."""


# ---------------------------------------------------------------------- paths and ids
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
        task_part += "-" + sha256_json(task.to_dict())[:8]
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


# ---------------------------------------------------------------------- checksums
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


def _record_sha256(record: Mapping) -> str:
    return sha256_json({k: v for k, v in record.items() if k != "checksum"})


# ---------------------------------------------------------------------- writing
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

    started = time.time()
    env = gym.make(env_id, task=task.to_dict())  # its spec carries the task for Minari
    try:
        stream = _check_episodes(episodes, env, space, task, seed)
        record = _make_record(dataset_id, env_id, env, space, task, expert, seed, stream, episodes)
        base.mkdir(parents=True, exist_ok=True)
        remove_stale_folders(base, started)
        remove_stale_folders(target.parent, started)
        staging = Path(tempfile.mkdtemp(prefix=_writer_prefix(_STAGING), dir=base))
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
            entries[relative] = {"bytes": path.stat().st_size, "sha256": sha256_file(path)}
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
        old = Path(tempfile.mkdtemp(prefix=_writer_prefix(_REPLACED), dir=target.parent))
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


def _host_tag() -> str:
    return re.sub(r"[^A-Za-z0-9.]", "_", socket.gethostname()) or "host"


def _writer_prefix(kind: str) -> str:
    """``<kind><pid>-<host>-``: the start of the name of a folder this process writes."""
    return f"{kind}{os.getpid()}-{_host_tag()}-"


def _writer(name: str) -> tuple[int, str] | None:
    """``(pid, host)`` of the process that made the folder ``name``, if the name says."""
    for kind in (_STAGING, _REPLACED):
        if name.startswith(kind):
            pid, _, rest = name[len(kind) :].partition("-")
            host, dash, _ = rest.partition("-")
            if pid.isdigit() and int(pid) > 0 and dash:
                return int(pid), host
    return None


def _process_gone(pid: int) -> bool:
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # PermissionError: it exists, another user's
        return False
    return False


def remove_stale_folders(folder: str | os.PathLike, before: float | None = None) -> list[Path]:
    """Remove the staging and replaced folders that killed writes left in ``folder``; return them.

    A folder is stale when it is older than ``before`` (default now; a write passes its start)
    and its writer, a process of this machine, is gone; or when it is older than
    :data:`STALE_AFTER_S` whoever wrote it. A stale *replaced* folder whose dataset is missing
    (the writer died between moving the old dataset aside and moving the new one in) is moved
    back into place rather than removed.
    """
    folder = Path(folder)
    before = time.time() if before is None else before
    removed: list[Path] = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    host = _host_tag()
    for entry in entries:
        if not entry.name.startswith((_STAGING, _REPLACED)):
            continue
        try:
            info = entry.lstat()
        except OSError:
            continue
        if not stat.S_ISDIR(info.st_mode) or info.st_mtime >= before:
            continue
        writer = _writer(entry.name)
        gone = writer is not None and writer[1] == host and _process_gone(writer[0])
        if not (gone or info.st_mtime < before - STALE_AFTER_S):
            continue
        if entry.name.startswith(_REPLACED):
            with contextlib.suppress(OSError):
                for old in list(entry.iterdir()):
                    if not (folder / old.name).exists():
                        os.rename(old, folder / old.name)
        shutil.rmtree(entry, ignore_errors=True)
        removed.append(entry)
    return removed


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


# ---------------------------------------------------------------------- reading
@dataclass(frozen=True, eq=False)
class StoredDataset:
    """A dataset read from disk and verified: its folder, record and episodes."""

    dataset_id: str
    path: Path
    record: dict
    episodes: list[Episode]


def check_dataset_id(dataset_id: str) -> None:
    """Refuse (:class:`DatasetError`) a malformed id or one of an earlier version."""
    _check_id(dataset_id)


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


def dataset_dir(dataset_id: str, root) -> Path:
    """The folder of ``dataset_id`` under the root.

    Raises:
        DatasetError: a malformed id or one of an earlier version.
        DatasetNotFoundError: no such dataset (the message lists those there are).
    """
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


def read_record(dataset_id: str, path: Path, verify: bool = True) -> dict:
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
        digest = sha256_file(file)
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


def read_stored(dataset_id: str, root, env_id=None, observation_shape=None) -> StoredDataset:
    """Find, verify (record, files, data) and read a dataset.

    Raises:
        DatasetNotFoundError: no such dataset under the root.
        DatasetIntegrityError: the dataset is truncated, corrupted or fails a checksum.
        DatasetError: a malformed id, not a basis-bench dataset, another env or observation
            shape than asked.
    """
    path = dataset_dir(dataset_id, root)
    record = read_record(dataset_id, path)
    _check_request(dataset_id, record, env_id, observation_shape)
    _verify_files(dataset_id, path, record)
    episodes = _read_episodes(dataset_id, path, record)
    digest = data_sha256(episodes)
    if digest != record["checksum"]["data_sha256"]:
        raise DatasetIntegrityError(
            f"checksum mismatch for dataset {dataset_id!r}: the arrays read from {path} have "
            f"sha256 {digest}, its record says {record['checksum']['data_sha256']}"
        )
    return StoredDataset(dataset_id, path, record, episodes)
