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
      "budgets_used": {"pretrain_env_steps", "irl_env_steps"},
      "timing": {"wall_s", "pretrain_s", "pretrain_cached", "fit_s", "eval_s"},
      "agent": {"spec", "name", "class", "has_reward", "config"},
      "dataset": {"dataset_id", "data_sha256", "selection_sha256", "selection", "transitions",
                  "episodes", "dataset_transitions"},
      "pretrain": {"cached", "state_file", "demonstrations_used"},   # once pre-training ran
      "provenance": {"package_versions", "git_revision", "python", "platform", "created"}
    }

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

import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from basis_bench.harness.spec import Cell
from basis_bench.io import JSONFileError
from basis_bench.io import read_json as read_json_file
from basis_bench.provenance import package_versions

__all__ = [
    "MANIFEST_FORMAT",
    "OLD_FORMATS",
    "RECORD_FORMAT",
    "RecordError",
    "RecordFormatError",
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

REQUIRED = {
    "format": str,
    "cell_id": str,
    "cell": dict,
    "settings": dict,
    "settings_sha256": str,
    "status": str,
    "budgets": dict,
    "budgets_used": dict,
    "timing": dict,
    "agent": dict,
    "dataset": (dict, type(None)),
    "provenance": dict,
}
PROVENANCE_FIELDS = ("package_versions", "git_revision", "python", "platform", "created")
OK_METRICS = (
    "agent_return",
    "expert_return",
    "random_return",
    "imitation_value_difference",
    "ceiling_return",
)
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
    """The source tree's commit (with ``-dirty`` when it has changes), or None outside git."""
    global _GIT_REVISION
    if _GIT_REVISION is None:
        root = Path(__file__).resolve().parents[2]
        try:
            rev = subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
            )
            if rev.returncode != 0:
                _GIT_REVISION = ""
            else:
                dirty = subprocess.run(
                    ["git", "status", "--porcelain", "--untracked-files=no"],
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
    return {
        "package_versions": package_versions(),
        "git_revision": git_revision(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def check_record(data: dict, *, where: str = "record") -> dict:
    """Raise :class:`RecordError` unless ``data`` follows the record schema."""
    if data.get("format") in OLD_FORMATS:
        raise RecordFormatError(
            f"{where}: format {data['format']!r} is {OLD_FORMATS[data['format']]}"
        )
    if data.get("format") != RECORD_FORMAT:
        raise RecordError(f"{where}: format {data.get('format')!r}, expected {RECORD_FORMAT!r}")
    for key, kind in REQUIRED.items():
        if key not in data:
            raise RecordError(f"{where}: missing field {key!r}")
        if not isinstance(data[key], kind):
            raise RecordError(f"{where}: field {key!r} has the wrong type")
    try:
        cell = Cell.from_dict(data["cell"])
    except (KeyError, TypeError, ValueError) as error:
        raise RecordError(f"{where}: malformed cell {data['cell']!r}") from error
    if cell.cell_id != data["cell_id"]:
        raise RecordError(f"{where}: cell_id {data['cell_id']!r} does not match its cell")
    if settings_sha256(cell, data["settings"]) != data["settings_sha256"]:
        raise RecordError(f"{where}: settings_sha256 does not match its settings")
    missing = [f for f in PROVENANCE_FIELDS if f not in data["provenance"]]
    if missing:
        raise RecordError(f"{where}: provenance lacks {', '.join(missing)}")
    if data["status"] == "ok":
        metrics = data.get("metrics")
        if not isinstance(metrics, dict):
            raise RecordError(f"{where}: an ok record needs metrics")
        absent = [m for m in OK_METRICS if not _number(metrics.get(m))]
        if absent:
            raise RecordError(f"{where}: metrics lack {', '.join(absent)}")
        has_reward = bool(data["agent"].get("has_reward"))
        for name in REWARD_METRICS:
            value = metrics.get(name, "absent")
            allowed_none = not has_reward or (name == "epic_distance" and not _epic(data))
            if not (_number(value) or (value is None and allowed_none)):
                raise RecordError(
                    f"{where}: metric {name} is {value!r}; an agent "
                    f"{'with' if has_reward else 'without'} a reward needs "
                    f"{'a number' if has_reward else 'null'}"
                )
            if not has_reward and value is not None:
                raise RecordError(f"{where}: metric {name} of an agent without a reward is set")
        if not isinstance(data.get("reference"), dict):
            raise RecordError(f"{where}: an ok record needs its reference summary")
        if not isinstance(data["dataset"], dict) or not data["dataset"].get("data_sha256"):
            raise RecordError(f"{where}: an ok record needs its dataset's data_sha256")
    elif data["status"] == "failed":
        error = data.get("error")
        if not isinstance(error, dict) or not {"type", "message", "traceback"} <= set(error):
            raise RecordError(f"{where}: a failed record needs error type, message, traceback")
    else:
        raise RecordError(f"{where}: status {data['status']!r} is not 'ok' or 'failed'")
    return data


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _epic(data: dict) -> bool:
    return bool((data["settings"].get("reward_scores") or {}).get("epic", True))


def read_record(path: str | os.PathLike) -> dict:
    """Read and check one record (raises :class:`RecordError`)."""
    return check_record(read_json(path), where=str(path))
