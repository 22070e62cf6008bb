"""Result records: one JSON file per cell, written atomically, read as data only.

A sweep folder holds::

    manifest.json                  the sweep's spec and cells (written before any cell runs)
    cells/<env>/<cell id>.json     one record per cell
    references/...                 per (env, task, seed): the reference policy rows (expert,
                                   random, copy-the-prior, learner ceiling), the coverage set
                                   and the reference reward rows (basis_bench.harness.data)

and its parent, the results root, the ``datasets/`` and ``cache/`` (demonstration datasets and
pre-trained states) that its sweeps share (see :class:`~basis_bench.harness.evaluate.Paths`).

A record (``format`` :data:`RECORD_FORMAT`) is::

    {
      "format": "basis-bench-result/2",
      "cell_id": "basis--BasisFruit-v1--test--n100--s0",
      "cell": {"agent", "env_id", "task", "n_demos", "seed"},
      "profile": "quick" | null,                     # the sweep's profile (a label)
      "settings": {...}, "settings_sha256": "...",   # budgets, eval sizes, agent config overrides,
                                                     # coverage, copy-the-prior candidates,
                                                     # learner, reward-score settings
      "status": "ok" | "failed",
      "metrics": {...} | null,                       # see basis_bench.harness.evaluate
      "reference": {...},                            # once evaluated: the reference's policy
                                                     # and reward rows, coverage sha256
                                                     # (harness.data.Reference.summary)
      "error": null | {"type", "message", "traceback", "stage"},
      "budgets": {"pretrain_env_steps", "irl_env_steps", "irl_gradient_steps"},
      "budgets_used": {"pretrain_env_steps", "irl_env_steps", "irl_gradient_steps",
                       "irl_best_step"},                # steps taken (early stopping), kept
      "timing": {"wall_s", "cpu_s", "pretrain_s", "pretrain_cpu_s", "pretrain_cached",
                 "fit_s", "fit_cpu_s", "eval_s", "eval_cpu_s", "reoptimise_s",
                 "reoptimise_cpu_s"},                # wall and CPU seconds per phase
      "agent": {"spec", "name", "class", "has_reward", "config"},
      "dataset": {"dataset_id", "data_sha256", "selection_sha256", "selection", "transitions",
                  "episodes", "dataset_transitions"},
      "pretrain": {"cached", "state_file", "demonstrations_used"},   # once pre-training ran
      "provenance": {"package_versions", "git_revision", "python", "platform", "created",
                     "agent_code": {"sha256", "modules", "distribution", "version"}}
    }

The JSON Schema of this (types, ranges, required fields) is
:data:`~basis_bench.harness.schema.RECORD_SCHEMA`, published as ``docs/record-schema.json``;
:func:`check_record` applies it, then the rules it cannot state and the record's internal
consistency (:mod:`basis_bench.harness.consistency`). ``provenance.agent_code`` is absent from
records made before 2026-12-15 (still valid; ``validate`` warns).

**Formats.** ``basis-bench-result/2`` (issue 13) renamed ``value_difference`` to
``imitation_value_difference``, added the re-optimised value difference and moved the reward
scores from held-out expert transitions to the reference's coverage set (``reward_mse`` became
``reward_mse_raw``). A ``basis-bench-result/1`` record is refused with a message saying so
(:data:`OLD_FORMATS`): its numbers do not mean the same, so it is neither read by the
leaderboard nor valid; ``basis-bench run`` redoes its cell.

Records are written with :func:`basis_bench.io.atomic_write_json`: a reader sees the old file or
the new one, never half of one. A killed sweep leaves at most stray ``.*.tmp`` files, which
:func:`read_record` never reads and the next run removes.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import inspect
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from basis_bench.harness.consistency import consistency_problems
from basis_bench.harness.schema import schema_problems
from basis_bench.harness.spec import Cell
from basis_bench.io import JSONFileError
from basis_bench.io import read_json as read_json_file
from basis_bench.provenance import cpu_description, package_versions
from basis_bench.version import __version__

__all__ = [
    "MANIFEST_FORMAT",
    "OLD_FORMATS",
    "RECORD_FORMAT",
    "RecordError",
    "RecordFormatError",
    "agent_code",
    "check_record",
    "git_revision",
    "provenance",
    "read_json",
    "read_record",
    "record_path",
    "settings_sha256",
]

RECORD_FORMAT = "basis-bench-result/2"
OLD_FORMATS = {
    "basis-bench-result/1": "an older record format (before issue 13: value_difference of the "
    "agent's own policy, reward metrics on held-out expert transitions), whose numbers are not "
    "comparable with basis-bench-result/2; rerun the sweep (basis-bench run redoes the cell)",
}
MANIFEST_FORMAT = "basis-bench-sweep/1"
CELLS_DIR = "cells"

OK_METRICS = (
    "agent_return",
    "expert_return",
    "random_return",
    "imitation_value_difference",
    "ceiling_return",
)
"""Numbers in every ok record (the schema, :mod:`basis_bench.harness.schema`, says the rest)."""
REWARD_METRICS = (
    "reoptimised_value_difference",
    "epic_distance",
    "reward_pearson",
    "reward_affine_mse",
    "reward_mse_raw",
)
"""Numbers in an ok record of an agent with a reward, ``None`` without one (EPIC: ``None`` too
where the sweep turned it off)."""


class RecordError(JSONFileError):
    """A result file is missing, unreadable or does not follow the schema."""


class RecordFormatError(RecordError):
    """A result file of an older record format (:data:`OLD_FORMATS`)."""


def read_json(path: str | os.PathLike) -> dict:
    """Parse a JSON object from ``path`` (:func:`basis_bench.io.read_json`: data only, no
    pickle, NaN/Infinity refused), raising :class:`RecordError`."""
    try:
        return read_json_file(path)
    except JSONFileError as error:
        raise RecordError(str(error)) from error


def settings_sha256(cell: Cell, settings: dict) -> str:
    text = json.dumps({"cell": cell.to_dict(), "settings": settings}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def record_path(sweep_dir: str | os.PathLike, cell: Cell) -> Path:
    return Path(sweep_dir) / CELLS_DIR / cell.env_id / f"{cell.cell_id}.json"


_GIT_REVISION: str | None = None


def git_revision() -> str | None:
    """The source tree's commit (with ``-dirty`` when the package's source has uncommitted
    changes), or None outside git. Only the package counts: a sweep into a committed results
    folder rewrites its tracked manifest and records, which says nothing about the code."""
    global _GIT_REVISION
    if _GIT_REVISION is None:
        package = Path(__file__).resolve().parents[1]
        root = package.parent
        try:
            rev = subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
            )
            if rev.returncode != 0:
                _GIT_REVISION = ""
            else:
                dirty = subprocess.run(
                    ["git", "status", "--porcelain", "--untracked-files=no", "--", str(package)],
                    cwd=root,
                    capture_output=True,
                    text=True,
                    timeout=10,
                )
                _GIT_REVISION = rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
        except (OSError, subprocess.SubprocessError):
            _GIT_REVISION = ""
    return _GIT_REVISION or None


def provenance() -> dict:
    """Where a record comes from; ``agent_code`` is filled in once the agent's class resolves
    (:func:`agent_code`)."""
    return {
        "package_versions": package_versions(),
        "git_revision": git_revision(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu": cpu_description(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "agent_code": None,
    }


FILE_AGENT_MODULES = "basis_bench_user_agent_"
"""The prefix of the module names :mod:`basis_bench.harness.agents` gives agent files
(``path/file.py:Class``), followed by a hash of the path."""


@functools.cache
def agent_code(cls: type) -> dict:
    """The version of an agent's code: the sha256 of the source files of the modules that
    define its class and its base classes (outside the standard library), and the distribution
    that installs its module with that distribution's version. Deterministic (module names and
    file bytes, no paths or dates; an agent file counts by its file name) and cheap (a few
    files); where git is unavailable the version still names the code, and the hash tells two
    edits of one version apart."""
    modules = sorted(
        {
            k.__module__
            for k in cls.__mro__
            if k.__module__.partition(".")[0] not in sys.stdlib_module_names
            and k.__module__ != "builtins"
        }
    )
    files = {}
    for name in modules:
        try:
            source = inspect.getsourcefile(sys.modules[name])
            text = Path(source).read_bytes() if source else None
        except (KeyError, TypeError, OSError):
            continue
        if text is not None:  # an agent file's module is named by its path: name it by file
            label = f"file:{Path(source).name}" if name.startswith(FILE_AGENT_MODULES) else name
            files[label] = hashlib.sha256(text).digest()
    digest = hashlib.sha256()
    for label in sorted(files):
        digest.update(label.encode() + b"\0" + files[label])
    hashed = sorted(files)
    distribution = _distribution(cls.__module__.partition(".")[0])
    version = None
    if distribution is not None:
        try:
            version = importlib.metadata.version(distribution)
        except importlib.metadata.PackageNotFoundError:
            version = __version__ if distribution == "basis-bench" else None
    return {
        "sha256": digest.hexdigest(),
        "modules": hashed or [cls.__module__],
        "distribution": distribution,
        "version": version,
    }


@functools.cache
def _distribution(top_module: str) -> str | None:
    if top_module == "basis_bench":
        return "basis-bench"
    names = importlib.metadata.packages_distributions().get(top_module) or []
    return names[0] if names else None


def check_record(data: dict, *, where: str = "record") -> dict:
    """Raise :class:`RecordError` unless ``data`` follows the record schema
    (:data:`~basis_bench.harness.schema.RECORD_SCHEMA`: fields, types, ranges), says the same
    as its cell and settings, has the reward metrics its agent calls for, and (``ok``) agrees
    with itself (:func:`~basis_bench.harness.consistency.consistency_problems`). The message
    lists the first few problems, each naming its field."""
    if data.get("format") in OLD_FORMATS:
        raise RecordFormatError(
            f"{where}: format {data['format']!r} is {OLD_FORMATS[data['format']]}"
        )
    if data.get("format") != RECORD_FORMAT:
        raise RecordError(f"{where}: format {data.get('format')!r}, expected {RECORD_FORMAT!r}")
    problems = schema_problems(data)
    if not problems:
        problems = _meaning_problems(data)
    if not problems and data["status"] == "ok":
        problems = [f"inconsistent: {p}" for p in consistency_problems(data)]
    if problems:
        shown = "; ".join(problems[:MAX_SHOWN])
        more = len(problems) - MAX_SHOWN
        raise RecordError(f"{where}: {shown}" + (f"; and {more} more" if more > 0 else ""))
    return data


MAX_SHOWN = 5
"""Problems of one record named in its error (the count of the others follows)."""


def _meaning_problems(data: dict) -> list[str]:
    """What the schema cannot say: the cell id and settings hash match, and the reward metrics
    are numbers for an agent with a reward and null without one (EPIC null where it is off)."""
    cell = Cell.from_dict(data["cell"])
    if cell.cell_id != data["cell_id"]:
        return [f"cell_id {data['cell_id']!r} does not match its cell"]
    if settings_sha256(cell, data["settings"]) != data["settings_sha256"]:
        return ["settings_sha256 does not match its settings"]
    if data["status"] != "ok":
        return []
    metrics, problems = data["metrics"], []
    has_reward = data["agent"]["has_reward"]
    for name in REWARD_METRICS:
        value = metrics[name]
        allowed_none = not has_reward or (name == "epic_distance" and not _epic(data))
        if has_reward and value is None and not allowed_none:
            problems.append(f"metric {name} is null; an agent with a reward needs a number")
        if not has_reward and value is not None:
            problems.append(f"metric {name} is {value!r}; an agent without a reward needs null")
    return problems


def _epic(data: dict) -> bool:
    return bool((data["settings"].get("reward_scores") or {}).get("epic", True))


def read_record(path: str | os.PathLike) -> dict:
    """Read and check one record (raises :class:`RecordError`)."""
    return check_record(read_json(path), where=str(path))
