"""The leaderboard: tables, a README, CSV and plots from stored result records.

:func:`load_results` reads every record under a folder (``**/cells/**/*.json``; JSON only, each
checked against the schema; a broken file is reported and left out). :func:`aggregate` groups
the ``ok`` records by (env, agent, demonstrations) over seeds: mean +- std and the IQM with a
95% stratified-bootstrap interval (:func:`~basis_bench.metrics.iqm_confidence_interval`) of the
value difference and of the reward error (the paper's MSE), and the means of the normalised
score, reward Pearson, EPIC distance and behaviour TV distance. :func:`write_leaderboard` writes
``README.md`` (one table per env: agents x demonstration counts), ``leaderboard.csv`` and PNG
plots (value difference and reward error against demonstrations, mean +- std over seeds, log x
axis; behaviour distributions of the agents against the expert's), like the paper's figures.
"""

from __future__ import annotations

import csv
import math
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from basis_bench.harness.records import RecordError, read_record

__all__ = ["Row", "aggregate", "load_results", "render_table", "write_leaderboard"]

N_RESAMPLES = 2_000
CSV_FIELDS = (
    "env_id",
    "agent",
    "n_demos",
    "seeds",
    "failed",
    "value_difference_mean",
    "value_difference_std",
    "value_difference_iqm",
    "value_difference_ci_low",
    "value_difference_ci_high",
    "reward_mse_mean",
    "reward_mse_std",
    "reward_mse_iqm",
    "reward_mse_ci_low",
    "reward_mse_ci_high",
    "normalised_score_mean",
    "reward_pearson_mean",
    "epic_distance_mean",
    "epic_distance_std",
    "epic_distance_iqm",
    "epic_distance_ci_low",
    "epic_distance_ci_high",
    "behaviour_tv_mean",
    "agent_return_mean",
    "expert_return_mean",
)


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


@dataclass(frozen=True)
class Stat:
    mean: float | None
    std: float | None
    iqm: float | None
    low: float | None
    high: float | None
    n: int

    def mean_std(self, digits: int = 2) -> str:
        if self.n == 0 or self.mean is None:
            return "-"
        return f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"

    def iqm_ci(self, digits: int = 2) -> str:
        if self.n == 0 or self.iqm is None:
            return "-"
        return f"{self.iqm:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"

    def text(self, digits: int = 2) -> str:
        if self.n == 0 or self.mean is None:
            return "-"
        out = f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"
        if self.iqm is not None:
            out += f" (IQM {self.iqm:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}])"
        return out


def _stat(values, seed: int = 0) -> Stat:
    from basis_bench.metrics import iqm_confidence_interval

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if len(x) == 0:
        return Stat(None, None, None, None, None, 0)
    interval = iqm_confidence_interval(x[:, None], n_resamples=N_RESAMPLES, seed=seed)
    return Stat(
        float(x.mean()), float(x.std()), interval.estimate, interval.low, interval.high, len(x)
    )


def _mean(values) -> float | None:
    x = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(x)) if x else None


@dataclass(frozen=True)
class Row:
    env_id: str
    agent: str
    n_demos: int
    seeds: int
    failed: int
    value_difference: Stat
    reward_mse: Stat
    normalised_score: float | None
    reward_pearson: float | None
    epic_distance: Stat
    behaviour_tv: float | None
    agent_return: float | None
    expert_return: float | None

    def csv_row(self) -> dict:
        out = {
            "env_id": self.env_id,
            "agent": self.agent,
            "n_demos": self.n_demos,
            "seeds": self.seeds,
            "failed": self.failed,
        }
        for name in ("value_difference", "reward_mse", "epic_distance"):
            stat: Stat = getattr(self, name)
            out.update(
                {
                    f"{name}_mean": stat.mean,
                    f"{name}_std": stat.std,
                    f"{name}_iqm": stat.iqm,
                    f"{name}_ci_low": stat.low,
                    f"{name}_ci_high": stat.high,
                }
            )
        out.update(
            normalised_score_mean=self.normalised_score,
            reward_pearson_mean=self.reward_pearson,
            behaviour_tv_mean=self.behaviour_tv,
            agent_return_mean=self.agent_return,
            expert_return_mean=self.expert_return,
        )
        return {k: ("" if v is None else v) for k, v in out.items()}


def aggregate(records: list[dict]) -> list[Row]:
    """One :class:`Row` per (env, agent, demonstrations), in a stable order."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for record in records:
        cell = record["cell"]
        groups[(cell["env_id"], cell["agent"], int(cell["n_demos"]))].append(record)
    rows = []
    for (env_id, agent, n), group in sorted(groups.items()):
        ok = [r["metrics"] for r in group if r["status"] == "ok"]
        rows.append(
            Row(
                env_id=env_id,
                agent=agent,
                n_demos=n,
                seeds=len(ok),
                failed=len(group) - len(ok),
                value_difference=_stat([m["value_difference"] for m in ok]),
                reward_mse=_stat([m.get("reward_mse") for m in ok]),
                normalised_score=_mean([m.get("normalised_score") for m in ok]),
                reward_pearson=_mean([m.get("reward_pearson") for m in ok]),
                epic_distance=_stat([m.get("epic_distance") for m in ok]),
                behaviour_tv=_mean([(m.get("behaviour") or {}).get("tv_distance") for m in ok]),
                agent_return=_mean([m.get("agent_return") for m in ok]),
                expert_return=_mean([m.get("expert_return") for m in ok]),
            )
        )
    return rows


def _fmt(value, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def render_table(rows: list[Row], console: Console, title: str = "basis-bench leaderboard") -> None:
    """One rich table per env: a row per (agent, demonstrations)."""
    if not rows:
        console.print("no results")
        return
    for env_id in sorted({r.env_id for r in rows}):
        table = Table(title=f"{title}: {env_id}", title_justify="left")
        table.add_column("agent", no_wrap=True, overflow="fold")
        for column in (
            "demos",
            "seeds",
            "value diff ↓ mean ± std",
            "value diff IQM [95% CI]",
            "norm. score",
            "reward MSE ↓ mean ± std",
            "reward MSE IQM [95% CI]",
            "Pearson",
            "EPIC ↓",
            "behav. TV ↓",
        ):
            table.add_column(column, justify="right")
        for row in (r for r in rows if r.env_id == env_id):
            table.add_row(
                row.agent,
                str(row.n_demos),
                str(row.seeds) + (f" ([red]{row.failed} failed[/red])" if row.failed else ""),
                row.value_difference.mean_std(),
                row.value_difference.iqm_ci(),
                _fmt(row.normalised_score),
                row.reward_mse.mean_std(3),
                row.reward_mse.iqm_ci(3),
                _fmt(row.reward_pearson),
                _fmt(row.epic_distance.mean),
                _fmt(row.behaviour_tv),
            )
        console.print(table)


def _markdown(rows: list[Row], records: list[dict]) -> str:
    lines = [
        "# basis-bench leaderboard",
        "",
        "Generated by `basis-bench leaderboard` from the result records under this folder; do "
        "not edit by hand. Each entry is over seeds: mean ± std, then the interquartile mean "
        "with a 95% stratified-bootstrap interval `IQM [low, high]`. **Value difference** is "
        "the expert's mean true return minus the agent policy's (lower is better); **reward "
        "error** is the MSE of the inferred reward against the true reward on held-out expert "
        "transitions (the paper's metric; `-` for agents without a reward), and the EPIC "
        "distance between them (0 equivalent up to shaping and scale, 1 opposite; lower is "
        "better). Demonstrations "
        "count transitions (state-action pairs).",
        "",
    ]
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
        counts = sorted({r.n_demos for r in env_rows})
        agents = sorted({r.agent for r in env_rows}, key=lambda a: (a.count(":"), a))
        by = {(r.agent, r.n_demos): r for r in env_rows}
        for title, attr, digits in (
            ("value difference", "value_difference", 2),
            ("reward error (MSE)", "reward_mse", 3),
            ("reward error (EPIC distance)", "epic_distance", 3),
        ):
            lines += [f"## {env_id}: {title}", ""]
            lines.append("| agent | " + " | ".join(f"{n} demos" for n in counts) + " |")
            lines.append("| --- |" + " --- |" * len(counts))
            for agent in agents:
                cells = []
                for n in counts:
                    row = by.get((agent, n))
                    if row is None:
                        cells.append("")
                        continue
                    stat: Stat = getattr(row, attr)
                    if stat.n == 0:
                        cells.append("-")
                    else:
                        cells.append(
                            f"{stat.mean:.{digits}f} ± {stat.std:.{digits}f}<br>"
                            f"IQM {stat.iqm:.{digits}f} [{stat.low:.{digits}f}, "
                            f"{stat.high:.{digits}f}] (n={stat.n})"
                        )
                lines.append(f"| {agent} | " + " | ".join(cells) + " |")
            lines.append("")
        slug = env_id.replace("/", "-")
        lines += [
            f"![value difference, {env_id}](plots/{slug}-value-difference.png)",
            f"![reward error, {env_id}](plots/{slug}-reward-error.png)",
            f"![behaviour, {env_id}](plots/{slug}-behaviour.png)",
            "",
        ]
    return "\n".join(lines) + "\n"


def _plots(rows: list[Row], records: list[dict], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for env_id in sorted({r.env_id for r in rows}):
        slug = env_id.replace("/", "-")
        env_rows = [r for r in rows if r.env_id == env_id]
        agents = sorted({r.agent for r in env_rows})
        for attr, label, name in (
            ("value_difference", "expected value difference ↓", "value-difference"),
            ("reward_mse", "reward error (MSE) ↓", "reward-error"),
        ):
            fig, ax = plt.subplots(figsize=(6, 4))
            for agent in agents:
                points = sorted(
                    (r.n_demos, getattr(r, attr))
                    for r in env_rows
                    if r.agent == agent and getattr(r, attr).n > 0
                )
                if not points:
                    continue
                x = np.array([p[0] for p in points], dtype=float)
                mean = np.array([p[1].mean for p in points])
                std = np.array([p[1].std for p in points])
                ax.plot(x, mean, marker="o", label=agent)
                ax.fill_between(x, mean - std, mean + std, alpha=0.2)
            ax.set_xscale("log")
            ax.set_xlabel("demonstrations (transitions)")
            ax.set_ylabel(label)
            ax.set_title(f"{env_id}: {label} (mean ± std over seeds)")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize="small")
            fig.tight_layout()
            path = out / f"{slug}-{name}.png"
            fig.savefig(path, dpi=100)
            plt.close(fig)
            written.append(path)
        # Behaviour distributions at the largest demonstration count, agents against the expert.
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
        path = out / f"{slug}-behaviour.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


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
