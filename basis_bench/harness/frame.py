"""Result records as a table, for one's own plots and statistics.

:func:`load_records_table` reads a results folder as the leaderboard does
(:func:`~basis_bench.harness.leaderboard.load_results`: JSON only, checked, copies counted once)
and returns one flat dict per record; :func:`load_records_frame` returns the same as a pandas
DataFrame (pandas is not a dependency of basis-bench: install it to use this one)::

    from basis_bench.harness.frame import load_records_frame

    frame = load_records_frame("leaderboard/results")
    ok = frame[frame.status == "ok"]
    ok.groupby(["agent", "n_demos"]).reoptimised_value_difference.mean()

Columns: the cell (``cell_id``, ``env_id``, ``task``, ``agent`` (the agent's name),
``agent_class``, ``agent_spec`` (as the command line gave it), ``n_demos``, ``seed``),
``status``, ``profile``, ``settings_hash`` and ``config_hash`` (8 hex digits each, as on the
leaderboard; the config's is null for a record without one), the metrics of
:data:`METRIC_COLUMNS` (null where absent) and any other number of ``metrics``, each under its
own name (``behaviour_tv`` for the behaviour's TV distance), the
per-episode returns as lists (``agent_returns``, ``expert_returns``, ``ceiling_returns``,
``reoptimised_returns``), ``budget_<name>`` and ``used_<name>`` of the budgets, ``wall_s``,
``basis_bench_version``, ``git_revision``, ``created``, and for a failed cell ``error_type``,
``error_stage`` and ``error_message``. The record's other fields (reference rows, dataset,
config) stay in its JSON: :func:`~basis_bench.harness.records.read_record` reads one.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from basis_bench.harness.leaderboard import (
    PER_EPISODE,
    SHORT_HASH,
    config_hash,
    load_results,
    settings_hash,
)
from basis_bench.harness.records import OK_METRICS, REWARD_METRICS

__all__ = ["METRIC_COLUMNS", "flat_record", "load_records_frame", "load_records_table"]

METRIC_COLUMNS = (
    *OK_METRICS,
    *REWARD_METRICS,
    "normalised_score",
    "reoptimised_normalised_score",
    "reoptimised_return",
    "action_agreement",
    "feature_gap",
)
"""The metrics every row has (null where the record has none); any other number follows."""


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def flat_record(record: dict) -> dict:
    """One record as a flat dict (the module docstring lists the columns)."""
    cell, agent, provenance = record["cell"], record["agent"], record["provenance"]
    row = {
        "cell_id": record["cell_id"],
        "env_id": cell["env_id"],
        "task": cell["task"],
        "agent": agent.get("name") or cell["agent"],
        "agent_class": agent.get("class"),
        "agent_spec": cell["agent"],
        "n_demos": cell["n_demos"],
        "seed": cell["seed"],
        "status": record["status"],
        "profile": record.get("profile"),
        "settings_hash": settings_hash(record)[:SHORT_HASH],
        "config_hash": config_hash(record)[:SHORT_HASH] if agent.get("config") else None,
    }
    metrics = record.get("metrics") or {}
    row.update({key: metrics.get(key) for key in METRIC_COLUMNS})
    row.update({k: v for k, v in sorted(metrics.items()) if k not in row and _number(v)})
    row.update({key: metrics.get(key) for key in PER_EPISODE})
    row["behaviour_tv"] = (metrics.get("behaviour") or {}).get("tv_distance")
    for key, value in sorted(record["budgets"].items()):
        if isinstance(value, dict):  # the early-stopping rule: budget_irl_early_stopping_every...
            row.update({f"budget_{key}_{k}": v for k, v in sorted(value.items())})
        else:
            row[f"budget_{key}"] = value
    row.update({f"used_{k}": v for k, v in sorted(record["budgets_used"].items())})
    row["wall_s"] = record["timing"].get("wall_s")
    row["basis_bench_version"] = (provenance.get("package_versions") or {}).get("basis-bench")
    row["git_revision"] = provenance.get("git_revision")
    row["created"] = provenance.get("created")
    error = record.get("error") or {}
    row["error_type"] = error.get("type")
    row["error_stage"] = error.get("stage")
    row["error_message"] = error.get("message")
    return row


def load_records_table(results_dir: str | Path) -> list[dict]:
    """One flat dict per record under ``results_dir`` (``pandas.DataFrame(...)`` takes the
    list as it is; every task's records, the ``task`` column says which); the files left out
    are reported as one :class:`UserWarning` each."""
    records, problems = load_results(results_dir, task=None)
    for problem in problems:
        warnings.warn(f"left out: {problem}", UserWarning, stacklevel=2)
    return [flat_record(record) for record in records]


def load_records_frame(results_dir: str | Path):
    """:func:`load_records_table` as a ``pandas.DataFrame`` (raises ImportError, saying so,
    without pandas)."""
    try:
        import pandas
    except ImportError as error:
        raise ImportError(
            "load_records_frame needs pandas (pip install pandas); load_records_table returns "
            "the same rows as a list of dicts"
        ) from error
    return pandas.DataFrame(load_records_table(results_dir))
