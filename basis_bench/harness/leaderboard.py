"""The leaderboard: tables, a README, CSV and plots from stored result records.

:func:`load_results` reads every record under a folder (``**/cells/**/*.json``; JSON only, each
checked against the schema; a broken file, one of an older record format, one whose fields the
leaderboard reads have the wrong type, or a second copy of a record already read is reported
and left out). :func:`aggregate` makes one :class:`Row` per agent row and demonstration count
over seeds, and below them, per env, the **reference rows** every record carries
(``record["reference"]``, one per seed): the reference policies (expert, random,
copy-the-prior, the learner's ceiling) and the reference rewards (constant, true, each
pre-training task's, equal-weight, random-network).

**Profiles.** The board has one section per profile (the record's ``profile``; ``custom`` for
records without one), :func:`by_profile`'s order: ``paper`` (the headline result) first, then
``quick`` (the README's main job), then the others by name, ``custom`` last. Each section is
made from its profile's records alone: its rows, conditions, references, budgets, intervals and
warnings never pool two profiles (:func:`write_leaderboard` calls :func:`aggregate` once per
profile; :func:`aggregate` and :func:`conditions` take one profile's records).

**Rows.** An agent row pools the records of one env, one agent and one set of settings: the
agent is its ``name`` (the record's ``agent.name``, whatever the command line called it) and
its class's name; the settings are the record's ``settings`` (budgets, evaluation sizes,
coverage, agent config overrides ...), hashed by :func:`settings_hash`. Records of one agent
under two settings are never pooled: each gets its row, labelled ``name [1a2b3c4d]`` (the
hash's first 8 hex digits), and :func:`grouping_warnings` says so; two classes under one name
get rows labelled ``name (Class)``; records of one settings hash but two agent configs (a
default changed between them: :func:`config_hash`) get rows labelled
``name [config 1a2b3c4d]``. A record is counted once per row and seed: a copy in a second
sweep folder is skipped with a warning. Reference rows pool the records of one env and
one set of reference settings (the settings but the agent's budgets and config), labelled with
that hash where an env has several.

Each score's entry is the mean over seeds with a 95% interval from
:func:`~basis_bench.metrics.aggregate.hierarchical_bootstrap_ci`: the value differences resample
seeds, then evaluation episodes within each seed (each episode's paired difference, ceiling or
expert minus the policy on the same start); the reward scores, one number per seed on its
coverage set, resample seeds. :func:`write_leaderboard` writes ``README.md`` (per profile,
then per env: the conditions, the budgets each agent used, then one table per score, agents x
demonstration counts with the reference rows below), ``leaderboard.csv`` (one line per profile
and row, reference rows included) and PNG plots, like the paper's figures
(``plots/<profile>-<env id>-<plot>.png``), removing the plots of its own naming it no longer
writes (:data:`PLOT_FILE`).

**The CSV's columns** (:data:`CSV_FIELDS`, in this order; new columns are only ever appended):

* ``env_id``, ``kind`` (``agent``, ``reference policy``, ``reference reward``), ``agent`` (the
  agent's name, or the reference row's), ``n_demos`` (empty for reference rows), ``seeds``
  (distinct seeds with an ok record), ``failed``;
* per score ``<score>_mean``, ``_std``, ``_ci_low``, ``_ci_high`` and, for reward scores,
  ``_beats_references``; then ``<name>_mean`` of :data:`MEANS`;
* ``agent_class`` (``module:Class``), ``settings_hash`` (:func:`settings_hash`, 8 hex digits; for
  reference rows the reference settings'), ``profile`` (the records' profile, one per row;
  empty for ``custom`` records, which have none);
* the budgets: ``pretrain_env_steps_budget``, ``pretrain_env_steps_used`` (empty: cached),
  ``irl_gradient_steps_budget``, ``irl_gradient_steps_used`` (early stopping: median and
  range over the row's records; empty where the agent reports none), ``irl_env_steps_budget``,
  ``irl_env_steps_used``,
  ``expert_transitions_outside_test`` (pre-training demonstrations, the most of any seed);
* the code version: ``basis_bench_version``, ``git_revision``, ``agent_code`` (the records'
  ``provenance.agent_code`` where they have it).

A field with several values over the row's records has them joined by `` / ``.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import re
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from basis_bench.harness.records import RecordError, read_record
from basis_bench.io import atomic_write_bytes

__all__ = [
    "CSV_FIELDS",
    "METRICS",
    "Row",
    "Stat",
    "aggregate",
    "conditions",
    "grouping_warnings",
    "by_profile",
    "load_results",
    "profile_of",
    "render_board",
    "render_table",
    "settings_hash",
    "config_hash",
    "write_leaderboard",
]

N_RESAMPLES = 2_000

AGENT, POLICY, REWARD = "agent", "reference policy", "reference reward"
"""Row kinds."""


@dataclass(frozen=True)
class Metric:
    key: str
    title: str
    short: str
    lower_is_better: bool
    digits: int
    per_episode: bool
    """Its interval resamples evaluation episodes within seeds (else seeds only)."""


METRICS = (
    Metric(
        "reoptimised_value_difference",
        "re-optimised value difference",
        "re-opt. VD ↓",
        True,
        2,
        True,
    ),
    Metric("imitation_value_difference", "imitation value difference", "imit. VD ↓", True, 2, True),
    Metric("epic_distance", "reward: EPIC distance", "EPIC ↓", True, 3, False),
    Metric("reward_affine_mse", "reward: affine MSE", "affine MSE ↓", True, 3, False),
    Metric("reward_pearson", "reward: Pearson correlation", "Pearson ↑", False, 3, False),
    Metric(
        "reward_mse_raw",
        "reward: raw MSE (the paper's; scale-dependent)",
        "raw MSE ↓",
        True,
        4,
        False,
    ),
)
"""The leaderboard's scores, in its order."""

REWARD_SCORES = tuple(m for m in METRICS if not m.per_episode)
MEANS = (
    "normalised_score",
    "reoptimised_normalised_score",
    "behaviour_tv",
    "agent_return",
    "reoptimised_return",
    "expert_return",
    "ceiling_return",
)

BUDGET_FIELDS = (
    "pretrain_env_steps_budget",
    "pretrain_env_steps_used",
    "irl_gradient_steps_budget",
    "irl_gradient_steps_used",
    "irl_env_steps_budget",
    "irl_env_steps_used",
    "expert_transitions_outside_test",
)
CODE_FIELDS = ("basis_bench_version", "git_revision", "agent_code")

CSV_FIELDS = (
    "env_id",
    "kind",
    "agent",
    "n_demos",
    "seeds",
    "failed",
    *(
        f"{m.key}_{part}"
        for m in METRICS
        for part in ("mean", "std", "ci_low", "ci_high")
        + (("beats_references",) if not m.per_episode else ())
    ),
    *(f"{name}_mean" for name in MEANS),
    "agent_class",
    "settings_hash",
    "profile",
    *BUDGET_FIELDS,
    *CODE_FIELDS,
)
"""The CSV's columns, in order (the module docstring says what each holds)."""

SCORE_KEYS = {
    "epic_distance": "epic",
    "reward_affine_mse": "affine_mse",
    "reward_pearson": "pearson",
    "reward_mse_raw": "mse",
}
"""Reward score -> its key in a reference row's ``scores``."""

SHORT_HASH = 8
"""Hex digits of a settings hash in labels and the CSV."""

AGENT_SETTINGS = ("agent_config", "budgets", "pretraining_demonstrations")
"""Settings of the agent alone (its config, budgets and the extra expert data it reads, as
mt-irl's pre-training demonstrations); the others set the references (:func:`reference_hash`)."""


# ---------------------------------------------------------------------- records
def _sha256(value) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()


def settings_hash(record: dict) -> str:
    """The sha256 of the record's ``settings`` alone (its ``settings_sha256`` covers the cell
    too, so it differs between cells of one sweep)."""
    return _sha256(record["settings"])


def config_hash(record: dict) -> str:
    """The sha256 of the agent's full config (``agent.config``: its env card's defaults with the
    overrides). The settings hold the overrides only, so records of one settings hash made
    before and after a default changed differ here; their rows are not pooled."""
    return _sha256(record["agent"].get("config"))


def reference_hash(record: dict) -> str:
    """The sha256 of the settings that make the record's references (all but the agent's)."""
    return _sha256({k: v for k, v in record["settings"].items() if k not in AGENT_SETTINGS})


def _name_and_class(record: dict) -> tuple[str, str]:
    """The agent's name and its class's name (a failed record may lack both: its spec)."""
    agent = record["agent"]
    name = agent.get("name") or record["cell"]["agent"]
    return str(name), str(agent.get("class") or "").rpartition(":")[2]


def _seat(record: dict) -> tuple:
    """A record's profile, agent, settings and cell but the agent's spelling: one per row and
    seed (profiles are never pooled, so a record of another profile is no copy)."""
    cell = record["cell"]
    return (
        profile_of(record),
        cell["env_id"],
        cell["task"],
        int(cell["n_demos"]),
        cell["seed"],
        *_name_and_class(record),
        settings_hash(record),
    )


def _unique(records: list[dict]) -> tuple[list[dict], dict[int, int]]:
    """``records`` with one per :func:`_seat` (an ok one where there is), and for each left out
    (by index) the index of the one kept."""
    chosen: dict[tuple, int] = {}
    for i, record in enumerate(records):
        seat = _seat(record)
        kept = chosen.get(seat)
        if kept is None or (records[kept]["status"] != "ok" and record["status"] == "ok"):
            chosen[seat] = i
    keep = set(chosen.values())
    dropped = {i: chosen[_seat(r)] for i, r in enumerate(records) if i not in keep}
    return [r for i, r in enumerate(records) if i in keep], dropped


PROFILE_ORDER = ("paper", "quick")
"""The profiles whose sections come first, in this order: the paper's (the headline result),
then the README's main job; the others follow by name."""

CUSTOM = "custom"
"""The section of records without a profile (sweeps of custom settings)."""


def profile_of(record: dict) -> str:
    """The record's profile, :data:`CUSTOM` where it has none."""
    return str(record.get("profile") or CUSTOM)


def by_profile(records: list[dict]) -> list[tuple[str, list[dict]]]:
    """``records`` split by :func:`profile_of`, the profiles in the README's order
    (:data:`PROFILE_ORDER`, then the others by name, :data:`CUSTOM` last); the records of one
    profile keep their order. Each profile gets its own rows: they are never pooled."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for record in records:
        groups[profile_of(record)].append(record)

    def order(name: str) -> tuple:
        first = PROFILE_ORDER.index(name) if name in PROFILE_ORDER else len(PROFILE_ORDER)
        return (first, name == CUSTOM, name)

    return [(name, groups[name]) for name in sorted(groups, key=order)]


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


KINDS = {
    "number": _is_number,
    "numbers": lambda v: isinstance(v, list) and all(_is_number(x) for x in v),
    "numbers or nulls": lambda v: (
        isinstance(v, list) and all(x is None or _is_number(x) for x in v)
    ),
    "string": lambda v: isinstance(v, str),
    "strings": lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
    "object": lambda v: isinstance(v, dict),
    "list": lambda v: isinstance(v, list),
}
"""What the fields the leaderboard reads may hold (besides null)."""

PER_EPISODE = ("ceiling_returns", "reoptimised_returns", "expert_returns", "agent_returns")


def _read_fields(record: dict):
    """(where, value, kind) of every field the leaderboard reads beyond the schema's checks."""
    metrics = record.get("metrics") or {}
    for key in {m.key for m in METRICS} | set(MEANS) - {"behaviour_tv"}:
        yield f"metrics.{key}", metrics.get(key), "number"
    for key in PER_EPISODE:
        yield f"metrics.{key}", metrics.get(key), "numbers"
    behaviour = metrics.get("behaviour")
    yield "metrics.behaviour", behaviour, "object"
    if isinstance(behaviour, dict):
        yield "metrics.behaviour.tv_distance", behaviour.get("tv_distance"), "number"
        yield "metrics.behaviour.labels", behaviour.get("labels"), "strings"
        yield "metrics.behaviour.kind", behaviour.get("kind"), "string"
        for side in ("agent", "expert"):
            yield f"metrics.behaviour.{side}", behaviour.get(side), "numbers or nulls"
    for group in ("budgets", "budgets_used"):
        for key, value in record[group].items():
            if key != "irl_early_stopping":  # the rule, an object (the schema checks it)
                yield f"{group}.{key}", value, "number"
    for key in ("name", "class"):
        yield f"agent.{key}", record["agent"].get(key), "string"
    pretrain = record.get("pretrain")
    yield "pretrain", pretrain, "object"
    used = (pretrain or {}).get("demonstrations_used") if isinstance(pretrain, dict) else None
    yield "pretrain.demonstrations_used", used, "list"
    for i, entry in enumerate(used if isinstance(used, list) else ()):
        yield f"pretrain.demonstrations_used[{i}]", entry, "object"
        if isinstance(entry, dict):
            yield (
                f"pretrain.demonstrations_used[{i}].transitions",
                entry.get("transitions"),
                "number",
            )
    settings = record["settings"]
    yield "settings.eval_episodes", settings.get("eval_episodes"), "number"
    yield "settings.prior_tasks", settings.get("prior_tasks"), "strings"
    for key in ("coverage", "learner", "reward_scores"):
        yield f"settings.{key}", settings.get(key), "object"
    coverage = settings.get("coverage")
    if isinstance(coverage, dict):
        yield "settings.coverage.sources", coverage.get("sources"), "strings"
    versions = record["provenance"].get("package_versions")
    yield "provenance.package_versions", versions, "object"
    yield "provenance.git_revision", record["provenance"].get("git_revision"), "string"
    yield from _reference_fields(record.get("reference"))


def _reference_fields(reference):
    yield "reference", reference, "object"
    if not isinstance(reference, dict):
        return
    yield "reference.episode_seeds", reference.get("episode_seeds"), "list"
    yield "reference.coverage_content_sha256", reference.get("coverage_content_sha256"), "string"
    yield "reference.coverage_transitions", reference.get("coverage_transitions"), "number"
    policies, rewards = reference.get("policies") or {}, reference.get("rewards") or {}
    for key, value in (("policies", policies), ("rewards", rewards)):
        yield f"reference.{key}", value, "object"
    if not isinstance(policies, dict) or not isinstance(rewards, dict):
        return
    if policies or rewards:
        for name in ("learner-ceiling", "expert"):
            where = f"reference.policies.{name}"
            yield where, policies.get(name) or "absent", "object"
    for name, entry in policies.items():
        yield f"reference.policies.{name}", entry, "object"
        if isinstance(entry, dict):
            yield f"reference.policies.{name}.returns", entry.get("returns") or "absent", "numbers"
            yield f"reference.policies.{name}.task", entry.get("task"), "string"
    for name, entry in rewards.items():
        yield f"reference.rewards.{name}", entry or "absent", "object"
        if not isinstance(entry, dict):
            continue
        scores = entry.get("scores") or "absent"
        yield f"reference.rewards.{name}.scores", scores, "object"
        for key, value in (scores if isinstance(scores, dict) else {}).items():
            if key in SCORE_KEYS.values():
                yield f"reference.rewards.{name}.scores.{key}", value, "number"
        reoptimised = entry.get("reoptimised")
        yield f"reference.rewards.{name}.reoptimised", reoptimised, "object"
        if isinstance(reoptimised, dict):
            where = f"reference.rewards.{name}.reoptimised"
            yield f"{where}.returns", reoptimised.get("returns") or "absent", "numbers"
            yield f"{where}.mean", reoptimised.get("mean"), "number"


def wrong_type(record: dict) -> str | None:
    """The first field the leaderboard reads that has the wrong type (null is allowed where
    the leaderboard copes), or None: a record that would crash it is left out instead."""
    for where, value, kind in _read_fields(record):
        if value is not None and not KINDS[kind](value):
            return f"{where} is {json.dumps(value)[:40]}, expected {kind}"
    return None


def load_results(folder: str | Path, task: str | None = "test") -> tuple[list[dict], list[str]]:
    """Every valid record of ``task`` under ``folder`` (one per row and seed) and a list of
    problems with the others: unreadable, of an older format, wrongly typed, or copies of one
    read. Records of another task are left out with one line saying how many: a leaderboard
    scores the test task; the validation task's board (``task="val"``) is for choosing
    settings, and the two never share a table. ``task=None`` reads every task's records."""
    folder = Path(folder)
    records, paths, problems = [], [], []
    other_tasks: dict[str, int] = defaultdict(int)
    for path in sorted(folder.rglob("*.json")):
        if "cells" not in path.relative_to(folder).parts and path.parent.name != "cells":
            continue
        if path.name.startswith("."):
            continue
        try:
            record = read_record(path)
        except RecordError as error:
            problems.append(str(error))
            continue
        problem = wrong_type(record)
        if problem:
            problems.append(f"{path}: {problem}")
            continue
        if task is not None and record["cell"]["task"] != task:
            other_tasks[record["cell"]["task"]] += 1
            continue
        records.append(record)
        paths.append(path)
    for other, count in sorted(other_tasks.items()):
        problems.append(f"{count} record(s) of task {other!r} left out: this board is {task!r}'s")
    kept, dropped = _unique(records)
    for i, first in dropped.items():
        problems.append(
            f"{paths[i]}: the same cell and settings as {paths[first]}; counted once "
            f"(settings {settings_hash(records[i])[:SHORT_HASH]})"
        )
    return kept, problems


class _Agents:
    """Which agent row each record belongs to, and the row's label (module docstring)."""

    def __init__(self, records: list[dict]):
        classes, settings = defaultdict(set), defaultdict(set)
        self._configs: dict[tuple, list[str]] = {}  # filled below; key() reads it
        for record in records:
            name, cls = _name_and_class(record)
            if cls:
                classes[record["cell"]["env_id"], name].add(cls)
        self._classes = {key: sorted(value) for key, value in classes.items()}
        for record in records:
            env_id, name, cls, sha, _ = self.key(record)
            settings[env_id, name, cls].add(sha)
        self._settings = {key: sorted(value) for key, value in settings.items()}
        configs = defaultdict(set)
        for record in records:
            if record["agent"].get("config") is not None:
                configs[self.key(record)[:4]].add(config_hash(record))
        self._configs = {key: sorted(value) for key, value in configs.items()}
        self.warnings = []
        for (env_id, name), found in sorted(self._classes.items()):
            if len(found) > 1:
                self.warnings.append(
                    f"{env_id}: {len(found)} agent classes are named {name!r} "
                    f"({', '.join(found)}): separate rows, labelled with the class"
                )
        for (env_id, name, cls), found in sorted(self._settings.items()):
            if len(found) > 1:
                shorts = ", ".join(sha[:SHORT_HASH] for sha in found)
                self.warnings.append(
                    f"{env_id}: agent {name!r} ({cls or '?'}) has records of {len(found)} settings "
                    f"({shorts}): "
                    f"separate rows, labelled with the settings hash, not pooled"
                )
        for (env_id, name, cls, sha), found in sorted(self._configs.items()):
            if len(found) > 1:
                shorts = ", ".join(c[:SHORT_HASH] for c in found)
                self.warnings.append(
                    f"{env_id}: agent {name!r} ({cls or '?'}) has records of {len(found)} agent "
                    f"configs under settings {sha[:SHORT_HASH]} ({shorts}; a default changed "
                    "between them): separate rows, labelled with the config hash, not pooled"
                )

    def key(self, record: dict) -> tuple[str, str, str, str, str]:
        """(env id, name, class name, settings hash, config hash); a record without a class
        or a config (failed before the agent loaded) joins its name's only class, and its
        row's only config (``""`` where there are several or none)."""
        env_id = record["cell"]["env_id"]
        name, cls = _name_and_class(record)
        known = self._classes.get((env_id, name), [])
        if not cls and len(known) == 1:
            cls = known[0]
        sha = settings_hash(record)
        if record["agent"].get("config") is not None:
            return env_id, name, cls, sha, config_hash(record)
        known = self._configs.get((env_id, name, cls, sha), [])
        return env_id, name, cls, sha, known[0] if len(known) == 1 else ""

    def label(self, record: dict) -> str:
        env_id, name, cls, sha, config = self.key(record)
        label = name
        if len(self._classes.get((env_id, name), [])) > 1:
            label += f" ({cls or '?'})"
        if len(self._settings[env_id, name, cls]) > 1:
            label += f" [{sha[:SHORT_HASH]}]"
        if len(self._configs.get((env_id, name, cls, sha), [])) > 1:
            label += f" [config {config[:SHORT_HASH] or '?'}]"
        return label


def grouping_warnings(records: list[dict]) -> list[str]:
    """One line per profile and agent whose records are split into several rows (two
    settings, or two classes under one name), and per profile and env with several reference
    settings; each line starts with its profile (profiles never share a row, so records of two
    profiles are no reason for a warning)."""
    return [
        f"{profile} profile, {line}"
        for profile, mine in by_profile(records)
        for line in _profile_warnings(mine)
    ]


def _profile_warnings(records: list[dict]) -> list[str]:
    lines = list(_Agents(records).warnings)
    for env_id in sorted({r["cell"]["env_id"] for r in records}):
        found = sorted({reference_hash(r) for r in records if r["cell"]["env_id"] == env_id})
        if len(found) > 1:
            shorts = ", ".join(sha[:SHORT_HASH] for sha in found)
            lines.append(
                f"{env_id}: records of {len(found)} reference settings ({shorts}): reference rows "
                f"per settings, labelled with the hash"
            )
    return lines


# ---------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class Stat:
    """Mean over seeds (of per-seed means), the standard deviation of the per-seed means, and
    the hierarchical-bootstrap 95% interval; ``seeds`` and ``values`` (episodes in all, or
    seeds for per-seed scores) counted."""

    mean: float | None
    std: float | None
    low: float | None
    high: float | None
    seeds: int
    values: int

    @property
    def n(self) -> int:
        return self.seeds

    def text(self, digits: int = 2) -> str:
        if self.seeds == 0 or self.mean is None:
            return "-"
        return f"{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"

    def mean_std(self, digits: int = 2) -> str:
        if self.seeds == 0 or self.mean is None:
            return "-"
        return f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"


EMPTY = Stat(None, None, None, None, 0, 0)


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def _stat(groups) -> Stat:
    """:class:`Stat` of per-seed groups of values (empty groups are dropped)."""
    from basis_bench.metrics.aggregate import hierarchical_bootstrap_ci

    groups = [g for g in (_finite(g) for g in groups) if g]
    if not groups:
        return EMPTY
    interval = hierarchical_bootstrap_ci(groups, n_resamples=N_RESAMPLES, seed=0)
    means = np.array([np.mean(g) for g in groups])
    return Stat(
        interval.estimate,
        float(means.std()),
        interval.low,
        interval.high,
        len(groups),
        sum(len(g) for g in groups),
    )


def _mean(values) -> float | None:
    x = _finite(values)
    return float(np.mean(x)) if x else None


def _differences(baseline, returns) -> list[float] | None:
    """Per-episode paired differences ``baseline_i - returns_i`` (same eval-stream starts)."""
    if baseline is None or returns is None or len(baseline) != len(returns):
        return None
    return [float(b) - float(r) for b, r in zip(baseline, returns)]


@dataclass(frozen=True)
class Row:
    """One line of the leaderboard: an agent at one demonstration count (``kind`` ``agent``),
    or a reference policy or reward of the env (``n_demos`` None; the same for every count)."""

    env_id: str
    kind: str
    agent: str
    n_demos: int | None
    seeds: int
    failed: int
    has_reward: bool
    stats: dict[str, Stat]
    means: dict[str, float | None]
    beats: dict[str, bool] = field(default_factory=dict)
    """Per reward score: the mean beats every reference reward row except ``true``."""
    name: str = ""
    """The agent's name (``agent`` is the row's label: the name, and the class or settings
    hash where they tell rows apart); the reference row's name."""
    settings: str = ""
    """The settings hash (8 hex digits; a reference row's: of its reference settings)."""
    facts: dict = field(default_factory=dict)
    """The CSV's class, profile, budget and code-version columns (:func:`_facts`)."""

    def stat(self, key: str) -> Stat:
        return self.stats.get(key, EMPTY)

    def csv_row(self) -> dict:
        out = {
            "env_id": self.env_id,
            "kind": self.kind,
            "agent": self.name or self.agent,
            "n_demos": self.n_demos,
            "seeds": self.seeds,
            "failed": self.failed,
        }
        for metric in METRICS:
            stat = self.stat(metric.key)
            out.update(
                {
                    f"{metric.key}_mean": stat.mean,
                    f"{metric.key}_std": stat.std,
                    f"{metric.key}_ci_low": stat.low,
                    f"{metric.key}_ci_high": stat.high,
                }
            )
            if metric in REWARD_SCORES:
                out[f"{metric.key}_beats_references"] = self.beats.get(metric.key)
        out.update({f"{name}_mean": self.means.get(name) for name in MEANS})
        out.update(settings_hash=self.settings, **self.facts)
        return {k: ("" if v is None else v) for k, v in out.items()}


def _joined(values) -> str | int | float | None:
    """One value as it is, several (distinct, in order) joined by `` / ``, none as None."""
    values = _distinct(v for v in values if v is not None)
    if not values:
        return None
    return values[0] if len(values) == 1 else " / ".join(str(v) for v in values)


def _code_text(value) -> str | None:
    """``provenance.agent_code`` as text: a string as is, an object's ``sha256`` (or the
    object, compact JSON)."""
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, dict) and isinstance(value.get("sha256"), str):
        return value["sha256"]
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def _facts(records: list[dict], budgets: dict | None = None) -> dict:
    """A row's CSV columns beyond its scores: class, profile, budgets, code version. An agent
    row's ``budgets`` are its row's at every demonstration count (pre-training runs once per
    seed); a reference row has none."""
    provenance = [r["provenance"] for r in records]
    agent = budgets is not None
    facts = {
        "agent_class": _joined(r["agent"].get("class") for r in records) if agent else None,
        "profile": _joined(r.get("profile") for r in records),
        "basis_bench_version": _joined(
            (p.get("package_versions") or {}).get("basis-bench") for p in provenance
        ),
        "git_revision": _joined(p.get("git_revision") for p in provenance),
        "agent_code": _joined(_code_text(p.get("agent_code")) for p in provenance),
    }
    budgets = budgets or {}
    columns = dict(zip(BUDGET_FIELDS, BUDGET_FIELDS))
    columns["expert_transitions_outside_test"] = "pretrain_demonstrations_per_seed"
    for column, key in columns.items():
        value = budgets.get(key)
        facts[column] = _joined(value) if isinstance(value, list) else value
    return facts


def _agent_row(env_id: str, label: str, n: int, group: list[dict], budgets: dict) -> Row:
    ok = [r for r in group if r["status"] == "ok"]
    metrics = [r["metrics"] for r in ok]
    has_reward = any(r["agent"].get("has_reward") for r in ok)
    stats = {
        "reoptimised_value_difference": _stat(
            _differences(m.get("ceiling_returns"), m.get("reoptimised_returns")) or []
            for m in metrics
        ),
        "imitation_value_difference": _stat(
            _differences(m.get("expert_returns"), m.get("agent_returns"))
            or [m.get("imitation_value_difference")]
            for m in metrics
        ),
    }
    for metric in REWARD_SCORES:
        stats[metric.key] = _stat([m.get(metric.key)] for m in metrics)
    means = {
        name: _mean(
            (m.get("behaviour") or {}).get("tv_distance") if name == "behaviour_tv" else m.get(name)
            for m in metrics
        )
        for name in MEANS
    }
    seeds = len({r["cell"]["seed"] for r in ok})
    failed = len({r["cell"]["seed"] for r in group} - {r["cell"]["seed"] for r in ok})
    return Row(
        env_id,
        AGENT,
        label,
        n,
        seeds,
        failed,
        has_reward,
        stats,
        means,
        name=_name_and_class(group[0])[0],
        settings=settings_hash(group[0])[:SHORT_HASH],
        facts=_facts(group, budgets),
    )


def _references(records: list[dict]) -> list[dict]:
    """The distinct reference summaries of ``records`` (one per seed and coverage set)."""
    seen: dict[tuple, dict] = {}
    for record in records:
        reference = record.get("reference")
        if record["status"] != "ok" or not isinstance(reference, dict):
            continue
        key = (
            record["cell"]["task"],
            record["cell"]["seed"],
            reference.get("coverage_content_sha256"),
            tuple(reference.get("episode_seeds") or ()),
        )
        seen.setdefault(key, reference)
    return [seen[k] for k in sorted(seen, key=str)]


def _reference_rows(env_id: str, references: list[dict]) -> list[Row]:
    from basis_bench.harness.data import REFERENCE_POLICIES

    rows = []
    for name in REFERENCE_POLICIES:
        entries = [(ref, (ref.get("policies") or {}).get(name)) for ref in references]
        entries = [(ref, entry) for ref, entry in entries if entry]
        if not entries:
            continue
        ceiling = [ref["policies"]["learner-ceiling"]["returns"] for ref, _ in entries]
        expert = [ref["policies"]["expert"]["returns"] for ref, _ in entries]
        returns = [entry["returns"] for _, entry in entries]
        label = name
        if name == "copy-the-prior":
            chosen = sorted({entry.get("task") for _, entry in entries if entry.get("task")})
            label = f"copy-the-prior ({', '.join(chosen)})"
        rows.append(
            Row(
                env_id,
                POLICY,
                label,
                None,
                len(entries),
                0,
                False,
                {
                    "reoptimised_value_difference": _stat(
                        _differences(c, r) or [] for c, r in zip(ceiling, returns)
                    ),
                    "imitation_value_difference": _stat(
                        _differences(e, r) or [] for e, r in zip(expert, returns)
                    ),
                },
                {"agent_return": _mean(np.mean(r) for r in returns)},
            )
        )
    names: list[str] = []
    for ref in references:
        names += [n for n in (ref.get("rewards") or {}) if n not in names]
    names.sort(key=_reward_order)
    for name in names:
        entries = [
            (ref, ref["rewards"][name]) for ref in references if name in (ref.get("rewards") or {})
        ]
        stats = {
            metric.key: _stat([entry["scores"].get(SCORE_KEYS[metric.key])] for _, entry in entries)
            for metric in REWARD_SCORES
        }
        stats["reoptimised_value_difference"] = _stat(
            _differences(
                ref["policies"]["learner-ceiling"]["returns"], entry["reoptimised"]["returns"]
            )
            or []
            for ref, entry in entries
            if entry.get("reoptimised")
        )
        reopt = [entry["reoptimised"]["mean"] for _, entry in entries if entry.get("reoptimised")]
        rows.append(
            Row(
                env_id,
                REWARD,
                name,
                None,
                len(entries),
                0,
                True,
                stats,
                {"reoptimised_return": _mean(reopt)},
            )
        )
    return rows


def _reward_order(name: str) -> tuple:
    """:func:`~basis_bench.metrics.reference_rewards`' order: constant, true, train/0 ...,
    equal-weight, random-network (stored JSON has its keys sorted)."""
    fixed = {"constant": 0, "true": 1, "equal-weight": 3, "random-network": 4}
    if name.startswith("train/") and name[6:].isdigit():
        return (2, int(name[6:]), name)
    return (fixed.get(name, 5), 0, name)


def _best_reference(rows: list[Row], metric: Metric) -> tuple[str, float] | None:
    """The best reference reward row other than ``true`` by ``metric``'s mean."""
    candidates = [
        (row.agent, row.stat(metric.key).mean)
        for row in rows
        if row.kind == REWARD and row.agent != "true" and row.stat(metric.key).mean is not None
    ]
    if not candidates:
        return None
    pick = min if metric.lower_is_better else max
    return pick(candidates, key=lambda c: c[1])


def aggregate(records: list[dict]) -> list[Row]:
    """The agent rows per (env, agent row, demonstrations), then each env's reference rows, in a
    stable order; agent rows' ``beats`` say, per reward score, whether their mean beats every
    reference reward row but ``true`` of their reference settings. A record is counted once
    per row and seed (:func:`load_results` reports the copies it leaves out)."""
    records, _ = _unique(records)
    agents = _Agents(records)
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for record in records:
        key = (record["cell"]["env_id"], agents.label(record), int(record["cell"]["n_demos"]))
        groups[key].append(record)
    rows = []
    for env_id in sorted({key[0] for key in groups}):
        env_records = [r for r in records if r["cell"]["env_id"] == env_id]
        by_reference = defaultdict(list)
        for record in env_records:
            by_reference[reference_hash(record)].append(record)
        references = {}
        for sha, group in sorted(by_reference.items()):
            suffix = f" [{sha[:SHORT_HASH]}]" if len(by_reference) > 1 else ""
            facts = _facts(group)
            references[sha] = [
                dataclasses.replace(
                    row,
                    agent=row.agent + suffix,
                    name=row.agent,
                    settings=sha[:SHORT_HASH],
                    facts=facts,
                )
                for row in _reference_rows(env_id, _references(group))
            ]
        for (env, label, n), group in sorted(groups.items()):
            if env != env_id:
                continue
            mine = [r for (e, a, _), g in groups.items() if (e, a) == (env, label) for r in g]
            row = _agent_row(env_id, label, n, group, _budgets(mine))
            beats = {}
            for metric in REWARD_SCORES:
                best = _best_reference(references[reference_hash(group[0])], metric)
                value = row.stat(metric.key).mean
                if best is not None and value is not None:
                    beats[metric.key] = (
                        value < best[1] if metric.lower_is_better else value > best[1]
                    )
            rows.append(dataclasses.replace(row, beats=beats))
        rows += [row for sha in sorted(references) for row in references[sha]]
    return rows


# ---------------------------------------------------------------------- conditions
def _distinct(values) -> list:
    out = []
    for value in values:
        if value not in out:
            out.append(value)
    return out


def _median_range(values: list[float]) -> str | None:
    """``"150 (40-200)"``: the median and range of step counts (``None`` for none)."""
    if not values:
        return None
    low, mid, high = (int(round(v)) for v in (min(values), np.median(values), max(values)))
    return f"{mid:,}" if low == high else f"{mid:,} ({low:,}-{high:,})"


def _budgets(mine: list[dict]) -> dict:
    """The budgets given (distinct values) and the most used, over one agent's records."""
    pretrain_used = _finite((r["budgets_used"] or {}).get("pretrain_env_steps") for r in mine)
    online_used = _finite((r["budgets_used"] or {}).get("irl_env_steps") for r in mine)
    irl_used = _finite((r["budgets_used"] or {}).get("irl_gradient_steps") for r in mine)
    demos_per_seed: dict[int, int] = defaultdict(int)
    for r in mine:
        used = sum(
            int(d.get("transitions") or 0)
            for d in (r.get("pretrain") or {}).get("demonstrations_used") or ()
        )
        seed = r["cell"]["seed"]
        demos_per_seed[seed] = max(demos_per_seed[seed], used)
    return {
        "pretrain_env_steps_budget": _distinct(
            r["budgets"].get("pretrain_env_steps") for r in mine
        ),
        "pretrain_env_steps_used": int(max(pretrain_used)) if pretrain_used else None,
        "irl_gradient_steps_budget": _distinct(
            r["budgets"].get("irl_gradient_steps") for r in mine
        ),
        "irl_gradient_steps_used": _median_range(irl_used),
        "irl_env_steps_budget": _distinct(r["budgets"].get("irl_env_steps") for r in mine),
        "irl_env_steps_used": int(max(online_used)) if online_used else None,
        "pretrain_demonstrations_per_seed": max(demos_per_seed.values(), default=0),
    }


def conditions(records: list[dict], env_id: str) -> dict:
    """What ``env_id``'s numbers were measured under, from its records: profiles, seeds,
    evaluation episodes, coverage set, copy-the-prior candidates, reward-score settings, the
    learner, and per agent row (by its label) the budgets given and used."""
    records, _ = _unique(records)
    env_records = [r for r in records if r["cell"]["env_id"] == env_id]
    settings = [r["settings"] for r in env_records]
    ok = [r for r in env_records if r["status"] == "ok"]
    agents = _Agents(env_records)
    by_label = defaultdict(list)
    for record in env_records:
        by_label[agents.label(record)].append(record)
    budgets = {
        label: {"settings": _joined(settings_hash(r)[:SHORT_HASH] for r in mine), **_budgets(mine)}
        for label, mine in sorted(by_label.items())
    }
    coverage = _distinct(s.get("coverage") for s in settings)
    transitions = _distinct(
        (r.get("reference") or {}).get("coverage_transitions") for r in ok if r.get("reference")
    )
    return {
        "profiles": _distinct(r.get("profile") for r in env_records),
        "seeds": sorted({r["cell"]["seed"] for r in ok}),
        "eval_episodes": _distinct(s.get("eval_episodes") for s in settings),
        "eval_lockstep": _distinct(bool(s.get("eval_lockstep")) for s in settings),
        "coverage": coverage,
        "coverage_transitions": transitions,
        "prior_tasks": _distinct(s.get("prior_tasks") for s in settings),
        "reward_scores": _distinct(s.get("reward_scores") for s in settings),
        "learner": _distinct(s.get("learner") for s in settings),
        "early_stopping": _distinct(
            (s.get("budgets") or {}).get("irl_early_stopping") for s in settings
        ),
        "budgets": budgets,
    }


def _one(values: list, fmt=str) -> str:
    if not values:
        return "?"
    return " / ".join(fmt(v) for v in values)


def _steps(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return _one(value, _steps)
    return f"{int(value):,}"


def _learner(description: dict | None) -> str:
    if not description:
        return "?"
    name = str(description.get("class", "?")).rpartition(":")[2]
    extra = ", ".join(f"{k} {v}" for k, v in description.items() if k != "class")
    return f"{name} ({extra})" if extra else name


def _conditions_lines(cond: dict) -> list[str]:
    coverage = cond["coverage"]
    sources = _one(
        [
            f"{c['episodes_per_source']} episode(s) of each of {', '.join(c['sources'])}"
            for c in coverage
        ]
        if coverage and None not in coverage
        else []
    )
    scores = _one(
        [
            "EPIC off"
            if not s.get("epic")
            else f"EPIC on {s.get('epic_transitions') or 'all'} coverage transitions, "
            f"{s.get('n_mean_samples')} mean samples"
            for s in cond["reward_scores"]
            if s
        ]
    )
    seeds = cond["seeds"]
    lockstep = {
        (True,): "; an agent's episodes stepped together, one batched action choice per step",
        (False, True): "; stepped together in some records, one after another in others",
    }.get(tuple(sorted(cond["eval_lockstep"])), "")
    return [
        f"* **Profile**: {_one([p or 'custom' for p in cond['profiles']])}; **seeds**: "
        f"{len(seeds)} ({', '.join(map(str, seeds))}); **evaluation episodes** per seed: "
        f"{_one(cond['eval_episodes'])} (the same eval-stream starts for every row{lockstep}).",
        f"* **Coverage set** (reward scores; the same transitions for every agent and reference "
        f"row of a seed): {sources}; {_one(cond['coverage_transitions'])} transitions; {scores}.",
        f"* **Copy-the-prior** candidates: {_one([', '.join(t) for t in cond['prior_tasks'] if t])}"
        f" (each replayed on the test task; the best by mean return per seed).",
        f"* **Re-optimising learner**: {_one([_learner(d) for d in cond['learner']])}; its "
        f"ceiling is the same learner planning on the true reward.",
        f"* **IRL early stopping** (one rule for every agent; the IRL gradient steps are its "
        f"cap): {_one([_stopping(r) for r in cond['early_stopping']])}.",
    ]


def _stopping(rule: dict | None) -> str:
    if not rule:
        return "none (every agent runs to its budget)"
    return (
        f"{rule['validation_fraction']:.0%} of the demonstrations' episodes held out; the "
        f"agent's own loss on them every {rule['every']} steps; stop after {rule['patience']} "
        f"checks without a relative improvement of {rule['min_delta']}; the best step's "
        f"parameters kept"
    )


def _budget_lines(cond: dict) -> list[str]:
    lines = [
        "| agent | settings | pre-training env steps used (budget) | IRL gradient steps "
        "used, median (range) (budget) | online IRL env steps used (budget) | expert "
        "transitions outside the test demonstrations, per seed (one set all seeds share) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for agent, b in cond["budgets"].items():
        used = b["pretrain_env_steps_used"]
        lines.append(
            f"| {_md(agent)} | `{b['settings']}` | "
            f"{_steps(used) if used is not None else 'cached'} "
            f"({_steps(b['pretrain_env_steps_budget'])}) | "
            f"{_used(b['irl_gradient_steps_used'])}≤ {_steps(b['irl_gradient_steps_budget'])} | "
            f"{_steps(b['irl_env_steps_used'])} ({_steps(b['irl_env_steps_budget'])}) | "
            f"{_steps(b['pretrain_demonstrations_per_seed'])} |"
        )
    return lines


def _used(text: str | None) -> str:
    return "" if text is None else f"{text} "


# ---------------------------------------------------------------------- console
def _cell(row: Row, metric: Metric, markup: str = "*") -> str:
    stat = row.stat(metric.key)
    if stat.seeds == 0:
        if row.kind == AGENT and not row.has_reward and metric.key != "imitation_value_difference":
            return "n/a"
        return "-"
    text = stat.text(metric.digits)
    if row.beats.get(metric.key):
        text += markup
    return text


def render_table(
    rows: list[Row],
    console: Console,
    title: str = "basis-bench leaderboard",
    records: list[dict] | None = None,
) -> None:
    """One rich table per env: a row per (agent, demonstrations), then the reference rows;
    with ``records``, the env's conditions and budgets above it. Every text from a record is
    escaped (an agent named ``[/bold]x`` prints as it is)."""
    if not rows:
        console.print("no results")
        return
    for env_id in sorted({r.env_id for r in rows}):
        if records is not None:
            cond = conditions(records, env_id)
            console.print(f"[bold]{escape(env_id)}[/bold]")
            for line in _conditions_lines(cond):
                console.print(escape(line.replace("**", "")))
            budget = Table(title=escape(f"{env_id}: budgets per agent"), title_justify="left")
            for column in (
                "agent",
                "settings",
                "pre-train env steps used (budget)",
                "IRL grad. steps used (budget)",
                "online env steps used (budget)",
                "other expert transitions / seed",
            ):
                budget.add_column(column, justify="left" if column == "agent" else "right")
            for agent, b in cond["budgets"].items():
                used = b["pretrain_env_steps_used"]
                budget.add_row(
                    escape(agent),
                    str(b["settings"]),
                    f"{_steps(used) if used is not None else 'cached'} "
                    f"({_steps(b['pretrain_env_steps_budget'])})",
                    f"{_used(b['irl_gradient_steps_used'])}≤ "
                    f"{_steps(b['irl_gradient_steps_budget'])}",
                    f"{_steps(b['irl_env_steps_used'])} ({_steps(b['irl_env_steps_budget'])})",
                    _steps(b["pretrain_demonstrations_per_seed"]),
                )
            console.print(budget)
        table = Table(
            title=escape(
                f"{title}: {env_id} (mean [95% CI]; * beats every reference reward but true)"
            ),
            title_justify="left",
        )
        table.add_column("row", no_wrap=True, overflow="fold")
        table.add_column("demos", justify="right")
        table.add_column("seeds", justify="right")
        for metric in METRICS:
            table.add_column(metric.short, justify="right")
        table.add_column("behav. TV ↓", justify="right")
        env_rows = [r for r in rows if r.env_id == env_id]
        for i, row in enumerate(env_rows):
            if row.kind != AGENT and (i == 0 or env_rows[i - 1].kind == AGENT):
                table.add_section()
            name = row.agent if row.kind == AGENT else f"{row.kind}: {row.agent}"
            seeds = str(row.seeds) + (f" ([red]{row.failed} failed[/red])" if row.failed else "")
            table.add_row(
                escape(name),
                "-" if row.n_demos is None else str(row.n_demos),
                seeds,
                *(_cell(row, m) for m in METRICS),
                _fmt(row.means.get("behaviour_tv")),
            )
        console.print(table)


def render_board(
    records: list[dict], console: Console, title: str = "basis-bench leaderboard"
) -> None:
    """:func:`render_table` per profile (:func:`by_profile`: paper, quick, the others), each of
    that profile's rows and conditions alone."""
    if not records:
        console.print("no results")
    for profile, mine in by_profile(records):
        render_table(aggregate(mine), console, title=f"{title} ({profile} profile)", records=mine)


def _fmt(value, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


# ---------------------------------------------------------------------- README
INTRO = (
    "Generated by `basis-bench leaderboard` from the result records under this folder; do not "
    "edit by hand. Demonstrations count transitions (state-action pairs). Every entry is the "
    "mean over seeds with a 95% interval `[low, high]`: for the value differences a "
    "hierarchical bootstrap (seeds, then evaluation episodes within each seed, each episode's "
    "difference paired on the same start); for the reward scores, one number per seed on its "
    "coverage set, a bootstrap over seeds. **Re-optimised value difference**: the ceiling "
    "(a fixed learner planning on the true reward) minus the same learner planning on the "
    "agent's inferred reward, in true return (lower is better; `n/a` without a reward): how "
    "good the inferred reward is to optimise. **Imitation value difference**: the expert minus "
    "the agent's own policy: how well it imitates. **Reward scores** on a fixed coverage set of "
    "transitions (the test expert, the pre-training experts, the random policy): EPIC distance "
    "(0 equivalent up to scaling and shaping, 0.707 uncorrelated), affine MSE (0 perfect up to "
    "positive scaling and offset, 1 no better than a constant), Pearson correlation, and the "
    "paper's raw MSE (scale-dependent: a reward of 0 can score well; do not rank by it). "
    "Below the agents, the **reference rows**: reference policies (expert, random, the best "
    "pre-training expert replayed on the test task, the learner's ceiling) and reference "
    "rewards (constant, the true reward, each pre-training task's, equal weights, a random "
    "network), scored the same way. A reward score marked `*` beats every reference reward "
    "row except `true`."
)


def _md(text: str) -> str:
    """``text`` safe in a Markdown table cell."""
    return text.replace("|", "\\|")


Section = tuple[str, list[dict], list[Row]]
"""One profile's part of the board: its name, its records and their rows (:func:`aggregate`)."""


def _anchor(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading (its first occurrence)."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _plot_stem(profile: str, env_id: str) -> str:
    """A plot's file name but the plot: ``<profile>-<env id>`` (``/`` and other characters
    outside ``[A-Za-z0-9_.-]`` as ``-``: :data:`PLOT_FILE` matches it)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "-", f"{profile}-{env_id}")


def _profile_heading(profile: str) -> str:
    return f"{profile} profile"


def _profile_description(profile: str) -> str:
    from basis_bench.harness.profiles import PROFILES

    if profile in PROFILES:
        return PROFILES[profile].description
    if profile == CUSTOM:
        return "sweeps run without a profile (settings given on the command line)"
    return "a profile this version of basis-bench does not define"


def _markdown(
    sections: list[Section], curves: Path | None = None, prefaces: dict | None = None
) -> str:
    """The leaderboard README: one section per profile (``sections``' order), each with its
    env sections; ``prefaces``: Markdown per profile placed at the top of its section (the
    paper's claims); ``curves``: the folder of ``basis-bench curves`` plots to link
    (``<env id>.png``, where one exists)."""
    lines = ["# basis-bench leaderboard", "", INTRO, ""]
    lines += ["One section per profile, each from that profile's records alone (never pooled):", ""]
    lines += [
        f"* [{profile}](#{_anchor(_profile_heading(profile))}) ({len(records)} records): "
        f"{_profile_description(profile)}."
        for profile, records, _ in sections
    ]
    lines.append("")
    plots = sorted(curves.glob("*.png")) if curves is not None and curves.is_dir() else []
    if plots:  # every env's, also of an env whose records are not in yet
        lines += [
            "Pre-training learning curves (`basis-bench curves`, the measurements behind "
            "the pre-training budgets and rates; `docs/decisions.md` says which is which):",
            "",
        ]
        for plot in plots:
            data = plot.with_suffix(".json")
            link = f" (data: [curves/{data.name}](curves/{data.name}))" if data.is_file() else ""
            lines.append(f"* [curves/{plot.name}](curves/{plot.name}){link}")
        lines.append("")
    for profile, records, rows in sections:
        lines += _profile_lines(profile, rows, records, curves, (prefaces or {}).get(profile))
    return "\n".join(lines) + "\n"


def _profile_lines(
    profile: str, rows: list[Row], records: list[dict], curves: Path | None, preface: str | None
) -> list[str]:
    """One profile's section: its records' code versions, ``preface``, then per env its
    conditions, budgets, tables and plots (:func:`_env_lines`)."""
    versions = sorted(
        {str((r["provenance"].get("package_versions") or {}).get("basis-bench")) for r in records}
    )
    revisions = sorted({str(r["provenance"].get("git_revision")) for r in records})
    description = _profile_description(profile)
    lines = [
        f"## {_profile_heading(profile)}",
        "",
        f"{description[:1].upper()}{description[1:]}. Records: {len(records)}; "
        f"basis-bench {', '.join(versions)}; git {', '.join(rev[:12] for rev in revisions)}.",
        "",
    ]
    if preface:
        lines += [preface.strip("\n"), ""]
    for env_id in sorted({r.env_id for r in rows}):
        env_rows = [r for r in rows if r.env_id == env_id]
        lines += _env_lines(
            env_id, f"{env_id} ({profile})", env_rows, records, curves, _plot_stem(profile, env_id)
        )
    return lines


def _env_lines(
    env_id: str,
    title: str,
    env_rows: list[Row],
    records: list[dict],
    curves: Path | None,
    stem: str,
) -> list[str]:
    """One env's section of a profile: ``title`` its heading, ``stem`` its plots' file names
    but the plot."""
    agent_rows = [r for r in env_rows if r.kind == AGENT]
    counts = sorted({r.n_demos for r in agent_rows})
    agents = sorted({r.agent for r in agent_rows}, key=lambda a: (a.count(":"), a))
    by = {(r.agent, r.n_demos): r for r in agent_rows}
    cond = conditions(records, env_id)
    lines = [f"### {title}", "", *_conditions_lines(cond)]
    if curves is not None and (curves / f"{env_id}.png").is_file():
        lines.append(
            f"* **Pre-training learning curves** (where the pre-training budget stands): "
            f"[curves/{env_id}.png](curves/{env_id}.png), data in "
            f"[curves/{env_id}.json](curves/{env_id}.json)."
        )
    lines += ["", "Budgets:", ""]
    lines += [*_budget_lines(cond), ""]
    policies = [r for r in env_rows if r.kind == POLICY]
    rewards = [r for r in env_rows if r.kind == REWARD]
    for metric in METRICS:
        lines += [f"#### {title}: {metric.title} {'↓' if metric.lower_is_better else '↑'}", ""]
        for group in sorted({r.settings for r in rewards}) if metric in REWARD_SCORES else ():
            best = _best_reference([r for r in rewards if r.settings == group], metric)
            if best is not None:
                lines += [
                    f"`*`: beats the best reference reward row other than `true` "
                    f"(`{_md(best[0])}`, {best[1]:.{metric.digits}f}).",
                    "",
                ]
        lines.append("| row | " + " | ".join(f"{n} demos" for n in counts) + " |")
        lines.append("| --- |" + " --- |" * len(counts))
        for agent in agents:
            cells = []
            for n in counts:
                row = by.get((agent, n))
                if row is None:
                    cells.append("")
                    continue
                cells.append(_cell(row, metric) + _seeds_note(row, cond))
            lines.append(f"| {_md(agent)} | " + " | ".join(cells) + " |")
        below = rewards if metric in REWARD_SCORES else policies
        if metric.key == "reoptimised_value_difference":
            below = policies + [r for r in rewards if r.stat(metric.key).seeds]
        for row in below:
            text = _cell(row, metric)
            label = f"*{'policy' if row.kind == POLICY else 'reward'}: {_md(row.agent)}*"
            lines.append(f"| {label} | " + " | ".join([text] * len(counts)) + " |")
        lines.append("")
    lines += [
        f"![{caption}, {title}](plots/{stem}-{name}.png)"
        for caption, name in (
            ("re-optimised value difference", "reoptimised-value-difference"),
            ("imitation value difference", "imitation-value-difference"),
            ("EPIC distance", "reward-epic"),
            ("affine MSE", "reward-affine-mse"),
            ("behaviour", "behaviour"),
        )
    ]
    return [*lines, ""]


def _seeds_note(row: Row, cond: dict) -> str:
    if row.seeds and row.seeds != len(cond["seeds"]):
        return f" (n={row.seeds})"
    if row.failed:
        return f" ({row.failed} failed)"
    return ""


# ---------------------------------------------------------------------- plots
PLOTS = (
    (
        "reoptimised_value_difference",
        "re-optimised value difference ↓",
        "reoptimised-value-difference",
    ),
    ("imitation_value_difference", "imitation value difference ↓", "imitation-value-difference"),
    ("epic_distance", "EPIC distance ↓", "reward-epic"),
    ("reward_affine_mse", "affine MSE ↓", "reward-affine-mse"),
)
RETIRED_PLOTS = ("value-difference", "reward-error")
"""Plot names of older leaderboards (before issue 13's scores)."""


def _plots(rows: list[Row], records: list[dict], out: Path, profile: str) -> list[Path]:
    """One profile's plots, ``out/<profile>-<env id>-<plot>.png`` (:func:`_plot_stem`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    metric_of = {m.key: m for m in METRICS}
    for env_id in sorted({r.env_id for r in rows}):
        stem, title = _plot_stem(profile, env_id), f"{env_id} ({profile})"
        env_rows = [r for r in rows if r.env_id == env_id]
        agent_rows = [r for r in env_rows if r.kind == AGENT]
        agents = sorted({r.agent for r in agent_rows})
        for key, label, name in PLOTS:
            fig, ax = plt.subplots(figsize=(6.5, 4))
            for agent in agents:
                points = sorted(
                    (r.n_demos, r.stat(key))
                    for r in agent_rows
                    if r.agent == agent and r.stat(key).seeds > 0
                )
                if not points:
                    continue
                x = np.array([p[0] for p in points], dtype=float)
                mean = np.array([p[1].mean for p in points])
                ax.plot(x, mean, marker="o", label=agent)
                ax.fill_between(
                    x, [p[1].low for p in points], [p[1].high for p in points], alpha=0.2
                )
            references = [r for r in env_rows if r.kind != AGENT and r.stat(key).seeds > 0]
            if metric_of[key] in REWARD_SCORES:
                best = _best_reference(env_rows, metric_of[key])
                references = [r for r in references if best and r.agent == best[0]]
            else:
                references = [
                    r
                    for r in references
                    if r.kind == POLICY
                    and not r.agent.startswith(("learner", "expert"))
                    or (r.kind == REWARD and r.agent == "constant")
                ]
            for i, row in enumerate(references):
                ax.axhline(
                    row.stat(key).mean,
                    linestyle=("--", ":", "-.")[i % 3],
                    color="grey",
                    linewidth=1,
                    label=f"{row.kind}: {row.agent}",
                )
            ax.set_xscale("log")
            ax.set_xlabel("demonstrations (transitions)")
            ax.set_ylabel(label)
            ax.set_title(f"{title}: {label}\n(mean over seeds, 95% CI)", fontsize="medium")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize="x-small")
            fig.tight_layout()
            path = out / f"{stem}-{name}.png"
            fig.savefig(path, dpi=100)
            plt.close(fig)
            written.append(path)
        path = out / f"{stem}-behaviour.png"
        written.append(_behaviour_plot(plt, env_id, records, path, title))
    return written


def _behaviour_plot(plt, env_id: str, records: list[dict], path: Path, title: str) -> Path:
    """Behaviour distributions at the largest demonstration count, agents against the expert."""
    env_records = [
        r
        for r in records
        if r["cell"]["env_id"] == env_id
        and r["status"] == "ok"
        and (r["metrics"].get("behaviour") or {}).get("labels")
    ]
    fig, ax = plt.subplots(figsize=(7, 4))
    if env_records:
        top = max(r["cell"]["n_demos"] for r in env_records)
        chosen = [r for r in env_records if r["cell"]["n_demos"] == top]
        labels = chosen[0]["metrics"]["behaviour"]["labels"]
        series = {"expert": []}
        agents = _Agents(records)
        for r in chosen:
            b = r["metrics"]["behaviour"]
            if len(b["labels"]) != len(labels):
                continue
            series.setdefault(agents.label(r), []).append(b["agent"])
            series["expert"].append(b["expert"])
        names = list(series)
        width = 0.8 / max(1, len(names))
        for i, agent in enumerate(names):
            values = np.array(
                [[np.nan if v is None else v for v in row] for row in series[agent]],
                dtype=float,
            )
            with warnings.catch_warnings():  # a category no run has (NaN shares)
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(values, axis=0) if len(values) else np.zeros(len(labels))
            ax.bar(np.arange(len(labels)) + i * width, mean, width, label=agent)
        ax.set_xticks(np.arange(len(labels)) + 0.4 - width / 2, labels)
        ax.set_ylabel("share")
        kind = chosen[0]["metrics"]["behaviour"]["kind"].replace("_", " ")
        ax.set_title(f"{title}: {kind}, {top} demonstrations (mean over seeds)")
        ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


PLOT_FILE = re.compile(
    r"[A-Za-z0-9_.-]+-v\d+-("
    + "|".join([name for _, _, name in PLOTS] + ["behaviour", *RETIRED_PLOTS])
    + r")\.png"
)
"""The name of a plot :func:`write_leaderboard` writes, ``<profile>-<env id>-<plot>.png``, or
once wrote (``<env id>-<plot>.png``, before the board had a section per profile)."""


def _remove_stale_plots(folder: Path, written: list[Path]) -> list[Path]:
    """Remove the files of :data:`PLOT_FILE`'s naming in ``folder`` not in ``written``; only
    those (another file there is someone else's)."""
    if not folder.is_dir():
        return []
    keep = {path.name for path in written}
    stale = [
        path
        for path in sorted(folder.iterdir())
        if path.is_file() and PLOT_FILE.fullmatch(path.name) and path.name not in keep
    ]
    for path in stale:
        path.unlink()
    return stale


def write_leaderboard(
    records: list[dict],
    out: str | Path,
    *,
    plots: bool = True,
    prefaces: dict[str, str] | None = None,
) -> list[Path]:
    """Write ``README.md``, ``leaderboard.csv`` and ``plots/*.png`` under ``out`` (removing the
    plots of profiles, envs or names it no longer writes): one section per profile
    (:func:`by_profile`), whose rows :func:`aggregate` makes from that profile's records alone.
    ``prefaces``: Markdown per profile for the top of its section
    (:func:`basis_bench.harness.paper_board.write_board` puts the paper's claims there)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    records, _ = _unique(records)
    sections = [(profile, mine, aggregate(mine)) for profile, mine in by_profile(records)]
    readme = out / "README.md"
    text = _markdown(sections, out / "curves", prefaces)
    atomic_write_bytes(readme, text.encode("utf-8"))
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=CSV_FIELDS)
    writer.writeheader()
    for _, _, rows in sections:
        for row in rows:
            writer.writerow(row.csv_row())
    table = out / "leaderboard.csv"
    atomic_write_bytes(table, text.getvalue().encode("utf-8"))
    written = [readme, table]
    if plots:
        images = [
            path
            for profile, mine, rows in sections
            for path in _plots(rows, mine, out / "plots", profile)
        ]
        _remove_stale_plots(out / "plots", images)
        written += images
    return written
