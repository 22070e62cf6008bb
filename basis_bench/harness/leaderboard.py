"""The leaderboard: tables, a README, CSV and plots from stored result records.

:func:`load_results` reads every record under a folder (``**/cells/**/*.json``; JSON only, each
checked against the schema; a broken file, or one of an older record format, is reported and
left out). :func:`aggregate` makes one :class:`Row` per (env, agent, demonstrations) over seeds,
and below them, per env, the **reference rows** every record carries (``record["reference"]``,
one per seed): the reference policies (expert, random, copy-the-prior, the learner's ceiling)
and the reference rewards (constant, true, each pre-training task's, equal-weight,
random-network).

Each score's entry is the mean over seeds with a 95% interval from
:func:`~basis_bench.metrics.aggregate.hierarchical_bootstrap_ci`: the value differences resample
seeds, then evaluation episodes within each seed (each episode's paired difference, ceiling or
expert minus the policy on the same start); the reward scores, one number per seed on its
coverage set, resample seeds. :func:`write_leaderboard` writes ``README.md`` (per env: the
conditions, the budgets each agent used, then one table per score, agents x demonstration
counts with the reference rows below), ``leaderboard.csv`` (one line per row, reference rows
included) and PNG plots, like the paper's figures.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from basis_bench.harness.records import RecordError, read_record

__all__ = [
    "METRICS",
    "Row",
    "Stat",
    "aggregate",
    "conditions",
    "load_results",
    "render_table",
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
)

SCORE_KEYS = {
    "epic_distance": "epic",
    "reward_affine_mse": "affine_mse",
    "reward_pearson": "pearson",
    "reward_mse_raw": "mse",
}
"""Reward score -> its key in a reference row's ``scores``."""


def load_results(folder: str | Path) -> tuple[list[dict], list[str]]:
    """Every valid record under ``folder`` and a list of problems with the others."""
    folder = Path(folder)
    records, problems = [], []
    for path in sorted(folder.rglob("*.json")):
        if "cells" not in path.relative_to(folder).parts and path.parent.name != "cells":
            continue
        if path.name.startswith("."):
            continue
        try:
            records.append(read_record(path))
        except RecordError as error:
            problems.append(str(error))
    return records, problems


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

    def stat(self, key: str) -> Stat:
        return self.stats.get(key, EMPTY)

    def csv_row(self) -> dict:
        out = {
            "env_id": self.env_id,
            "kind": self.kind,
            "agent": self.agent,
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
        return {k: ("" if v is None else v) for k, v in out.items()}


def _agent_row(env_id: str, agent: str, n: int, group: list[dict]) -> Row:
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
    return Row(env_id, AGENT, agent, n, len(ok), len(group) - len(ok), has_reward, stats, means)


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
        entries = [(ref, ref["rewards"][name]) for ref in references if name in ref["rewards"]]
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
    """The agent rows per (env, agent, demonstrations), then each env's reference rows, in a
    stable order; agent rows' ``beats`` say, per reward score, whether their mean beats every
    reference reward row but ``true``."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for record in records:
        cell = record["cell"]
        groups[(cell["env_id"], cell["agent"], int(cell["n_demos"]))].append(record)
    rows = []
    for env_id in sorted({key[0] for key in groups}):
        agents = [
            _agent_row(env_id, agent, n, group)
            for (env, agent, n), group in sorted(groups.items())
            if env == env_id
        ]
        env_records = [r for r in records if r["cell"]["env_id"] == env_id]
        references = _reference_rows(env_id, _references(env_records))
        marked = []
        for row in agents:
            beats = {}
            for metric in REWARD_SCORES:
                best = _best_reference(references, metric)
                value = row.stat(metric.key).mean
                if best is not None and value is not None:
                    beats[metric.key] = (
                        value < best[1] if metric.lower_is_better else value > best[1]
                    )
            marked.append(dataclasses.replace(row, beats=beats))
        rows += marked + references
    return rows


# ---------------------------------------------------------------------- conditions
def _distinct(values) -> list:
    out = []
    for value in values:
        if value not in out:
            out.append(value)
    return out


def conditions(records: list[dict], env_id: str) -> dict:
    """What ``env_id``'s numbers were measured under, from its records: profiles, seeds,
    evaluation episodes, coverage set, copy-the-prior candidates, reward-score settings, the
    learner, and per agent the budgets given and used."""
    env_records = [r for r in records if r["cell"]["env_id"] == env_id]
    settings = [r["settings"] for r in env_records]
    ok = [r for r in env_records if r["status"] == "ok"]
    budgets = {}
    for agent in sorted({r["cell"]["agent"] for r in env_records}):
        mine = [r for r in env_records if r["cell"]["agent"] == agent]
        pretrain_used = _finite((r["budgets_used"] or {}).get("pretrain_env_steps") for r in mine)
        online_used = _finite((r["budgets_used"] or {}).get("irl_env_steps") for r in mine)
        demos_per_seed: dict[int, int] = defaultdict(int)
        for r in mine:
            used = sum(
                int(d.get("transitions", 0))
                for d in (r.get("pretrain") or {}).get("demonstrations_used") or ()
            )
            seed = r["cell"]["seed"]
            demos_per_seed[seed] = max(demos_per_seed[seed], used)
        budgets[agent] = {
            "pretrain_env_steps_budget": _distinct(
                r["budgets"].get("pretrain_env_steps") for r in mine
            ),
            "pretrain_env_steps_used": max(pretrain_used) if pretrain_used else None,
            "irl_gradient_steps_budget": _distinct(
                r["budgets"].get("irl_gradient_steps") for r in mine
            ),
            "irl_env_steps_budget": _distinct(r["budgets"].get("irl_env_steps") for r in mine),
            "irl_env_steps_used": max(online_used) if online_used else None,
            "pretrain_demonstrations_per_seed": max(demos_per_seed.values(), default=0),
        }
    coverage = _distinct(s.get("coverage") for s in settings)
    transitions = _distinct(
        (r.get("reference") or {}).get("coverage_transitions") for r in ok if r.get("reference")
    )
    return {
        "profiles": _distinct(r.get("profile") for r in env_records),
        "seeds": sorted({r["cell"]["seed"] for r in ok}),
        "eval_episodes": _distinct(s.get("eval_episodes") for s in settings),
        "coverage": coverage,
        "coverage_transitions": transitions,
        "prior_tasks": _distinct(s.get("prior_tasks") for s in settings),
        "reward_scores": _distinct(s.get("reward_scores") for s in settings),
        "learner": _distinct(s.get("learner") for s in settings),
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
    return [
        f"* **Profile**: {_one([p or 'custom' for p in cond['profiles']])}; **seeds**: "
        f"{len(seeds)} ({', '.join(map(str, seeds))}); **evaluation episodes** per seed: "
        f"{_one(cond['eval_episodes'])} (the same eval-stream starts for every row).",
        f"* **Coverage set** (reward scores; the same transitions for every agent and reference "
        f"row of a seed): {sources}; {_one(cond['coverage_transitions'])} transitions; {scores}.",
        f"* **Copy-the-prior** candidates: {_one([', '.join(t) for t in cond['prior_tasks'] if t])}"
        f" (each replayed on the test task; the best by mean return per seed).",
        f"* **Re-optimising learner**: {_one([_learner(d) for d in cond['learner']])}; its "
        f"ceiling is the same learner planning on the true reward.",
    ]


def _budget_lines(cond: dict) -> list[str]:
    lines = [
        "| agent | pre-training env steps used (budget) | IRL gradient steps (budget) | "
        "online IRL env steps used (budget) | expert transitions outside the test "
        "demonstrations, per seed |",
        "| --- | --- | --- | --- | --- |",
    ]
    for agent, b in cond["budgets"].items():
        used = b["pretrain_env_steps_used"]
        lines.append(
            f"| {agent} | {_steps(used) if used is not None else 'cached'} "
            f"({_steps(b['pretrain_env_steps_budget'])}) | "
            f"≤ {_steps(b['irl_gradient_steps_budget'])} | "
            f"{_steps(b['irl_env_steps_used'])} ({_steps(b['irl_env_steps_budget'])}) | "
            f"{_steps(b['pretrain_demonstrations_per_seed'])} |"
        )
    return lines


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
    with ``records``, the env's conditions and budgets above it."""
    if not rows:
        console.print("no results")
        return
    for env_id in sorted({r.env_id for r in rows}):
        if records is not None:
            cond = conditions(records, env_id)
            console.print(f"[bold]{env_id}[/bold]")
            for line in _conditions_lines(cond):
                console.print(line.replace("**", ""))
            budget = Table(title=f"{env_id}: budgets per agent", title_justify="left")
            for column in (
                "agent",
                "pre-train env steps used (budget)",
                "IRL grad. steps (budget)",
                "online env steps used (budget)",
                "other expert transitions / seed",
            ):
                budget.add_column(column, justify="left" if column == "agent" else "right")
            for agent, b in cond["budgets"].items():
                used = b["pretrain_env_steps_used"]
                budget.add_row(
                    agent,
                    f"{_steps(used) if used is not None else 'cached'} "
                    f"({_steps(b['pretrain_env_steps_budget'])})",
                    f"≤ {_steps(b['irl_gradient_steps_budget'])}",
                    f"{_steps(b['irl_env_steps_used'])} ({_steps(b['irl_env_steps_budget'])})",
                    _steps(b["pretrain_demonstrations_per_seed"]),
                )
            console.print(budget)
        table = Table(
            title=f"{title}: {env_id} (mean [95% CI]; * beats every reference reward but true)",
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
                name,
                "-" if row.n_demos is None else str(row.n_demos),
                seeds,
                *(_cell(row, m) for m in METRICS),
                _fmt(row.means.get("behaviour_tv")),
            )
        console.print(table)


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


def _markdown(rows: list[Row], records: list[dict]) -> str:
    lines = ["# basis-bench leaderboard", "", INTRO, ""]
    versions = sorted(
        {str((r["provenance"].get("package_versions") or {}).get("basis-bench")) for r in records}
    )
    revisions = sorted({str(r["provenance"].get("git_revision")) for r in records})
    lines += [
        f"Records: {len(records)}; basis-bench {', '.join(versions)}; "
        f"git {', '.join(rev[:12] for rev in revisions)}.",
        "",
    ]
    for env_id in sorted({r.env_id for r in rows}):
        env_rows = [r for r in rows if r.env_id == env_id]
        agent_rows = [r for r in env_rows if r.kind == AGENT]
        counts = sorted({r.n_demos for r in agent_rows})
        agents = sorted({r.agent for r in agent_rows}, key=lambda a: (a.count(":"), a))
        by = {(r.agent, r.n_demos): r for r in agent_rows}
        cond = conditions(records, env_id)
        lines += [f"## {env_id}", "", *_conditions_lines(cond), "", "Budgets:", ""]
        lines += [*_budget_lines(cond), ""]
        policies = [r for r in env_rows if r.kind == POLICY]
        rewards = [r for r in env_rows if r.kind == REWARD]
        for metric in METRICS:
            title = f"### {env_id}: {metric.title} {'↓' if metric.lower_is_better else '↑'}"
            lines += [title, ""]
            if metric in REWARD_SCORES:
                best = _best_reference(env_rows, metric)
                if best is not None:
                    lines += [
                        f"`*`: beats the best reference reward row other than `true` "
                        f"(`{best[0]}`, {best[1]:.{metric.digits}f}).",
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
                lines.append(f"| {agent} | " + " | ".join(cells) + " |")
            below = rewards if metric in REWARD_SCORES else policies
            if metric.key == "reoptimised_value_difference":
                below = policies + [r for r in rewards if r.stat(metric.key).seeds]
            for row in below:
                text = _cell(row, metric)
                label = f"*{'policy' if row.kind == POLICY else 'reward'}: {row.agent}*"
                lines.append(f"| {label} | " + " | ".join([text] * len(counts)) + " |")
            lines.append("")
        slug = env_id.replace("/", "-")
        lines += [
            f"![re-optimised value difference, {env_id}]"
            f"(plots/{slug}-reoptimised-value-difference.png)",
            f"![imitation value difference, {env_id}](plots/{slug}-imitation-value-difference.png)",
            f"![EPIC distance, {env_id}](plots/{slug}-reward-epic.png)",
            f"![affine MSE, {env_id}](plots/{slug}-reward-affine-mse.png)",
            f"![behaviour, {env_id}](plots/{slug}-behaviour.png)",
            "",
        ]
    return "\n".join(lines) + "\n"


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


def _plots(rows: list[Row], records: list[dict], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    metric_of = {m.key: m for m in METRICS}
    for env_id in sorted({r.env_id for r in rows}):
        slug = env_id.replace("/", "-")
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
            ax.set_title(f"{env_id}: {label}\n(mean over seeds, 95% CI)", fontsize="medium")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize="x-small")
            fig.tight_layout()
            path = out / f"{slug}-{name}.png"
            fig.savefig(path, dpi=100)
            plt.close(fig)
            written.append(path)
        written.append(_behaviour_plot(plt, env_id, records, out / f"{slug}-behaviour.png"))
    return written


def _behaviour_plot(plt, env_id: str, records: list[dict], path: Path) -> Path:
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
        for r in chosen:
            b = r["metrics"]["behaviour"]
            if len(b["labels"]) != len(labels):
                continue
            series.setdefault(r["cell"]["agent"], []).append(b["agent"])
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
        ax.set_title(f"{env_id}: {kind}, {top} demonstrations (mean over seeds)")
        ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_leaderboard(records: list[dict], out: str | Path, *, plots: bool = True) -> list[Path]:
    """Write ``README.md``, ``leaderboard.csv`` and ``plots/*.png`` under ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = aggregate(records)
    readme = out / "README.md"
    readme.write_text(_markdown(rows, records), encoding="utf-8")
    table = out / "leaderboard.csv"
    with table.open("w", newline="", encoding="utf-8") as file:
        writer = csv.DictWriter(file, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.csv_row())
    written = [readme, table]
    if plots:
        written += _plots(rows, records, out / "plots")
    return written
