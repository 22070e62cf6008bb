"""Figures like the paper's, from result records: one panel per domain, demonstrations on a log
axis, each agent's mean over seeds with its 95% interval (the leaderboard's,
:func:`~basis_bench.harness.leaderboard.aggregate`), the reference rows as horizontal lines.

:func:`write_paper_figures` writes, atomically and deterministically (no timestamps in the PNG):

* ``paper-value-difference.png``: top row the re-optimised value difference, bottom row the
  imitation value difference (the paper's); reference lines: the ceiling/expert (0), the
  random policy, copy-the-prior and the constant reward;
* ``paper-reward-error.png``: top row EPIC distance, bottom row affine MSE; reference lines:
  the trivial rewards (constant, equal-weight, random-network).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from basis_bench.io import atomic_write_bytes

__all__ = ["FIGURES", "write_paper_figures"]

FIGURES = (
    (
        "paper-value-difference.png",
        (
            ("reoptimised_value_difference", "re-optimised value difference ↓"),
            ("imitation_value_difference", "imitation value difference ↓ (the paper's)"),
        ),
    ),
    (
        "paper-reward-error.png",
        (("epic_distance", "EPIC distance ↓"), ("reward_affine_mse", "affine MSE ↓")),
    ),
)
"""(file name, ((metric, axis label) per row of panels))."""

VALUE_REFERENCES = ("random", "copy-the-prior", "constant")
REWARD_REFERENCES = ("constant", "equal-weight", "random-network")
LINE_STYLES = ("--", ":", "-.", (0, (5, 1, 1, 1)))


def _agent_order(agents) -> list[str]:
    from basis_bench.harness.profiles import PAPER_AGENTS

    known = [a for a in PAPER_AGENTS if a in agents]
    return known + sorted(set(agents) - set(known))


def _references(env_rows, key: str) -> list:
    from basis_bench.harness.leaderboard import AGENT, POLICY, REWARD

    wanted = (
        REWARD_REFERENCES if key in ("epic_distance", "reward_affine_mse") else VALUE_REFERENCES
    )
    chosen = []
    for name in wanted:
        for row in env_rows:
            if row.kind == AGENT or not row.stat(key).seeds:
                continue
            kind_ok = row.kind == REWARD if name in REWARD_REFERENCES else row.kind == POLICY
            if kind_ok and (row.agent == name or row.agent.startswith(f"{name} (")):
                chosen.append(row)
    return chosen


def _panel(ax, env_rows, key: str, colours: dict[str, str]) -> None:
    from basis_bench.harness.leaderboard import AGENT, POLICY

    agent_rows = [r for r in env_rows if r.kind == AGENT and r.stat(key).seeds]
    for agent in _agent_order({r.agent for r in agent_rows}):
        points = sorted((r.n_demos, r.stat(key)) for r in agent_rows if r.agent == agent)
        x = np.array([n for n, _ in points], dtype=float)
        ax.plot(x, [s.mean for _, s in points], marker="o", ms=3, color=colours[agent], label=agent)
        low, high = [s.low for _, s in points], [s.high for _, s in points]
        ax.fill_between(x, low, high, color=colours[agent], alpha=0.15, linewidth=0)
    ax.axhline(
        0.0,
        color="black",
        linewidth=0.8,
        label="ceiling / expert (0)" if "value" in key else "true reward (0)",
    )
    for i, row in enumerate(_references(env_rows, key)):
        kind = "policy" if row.kind == POLICY else "reward"
        ax.axhline(
            row.stat(key).mean,
            color="grey",
            linewidth=1,
            linestyle=LINE_STYLES[i % len(LINE_STYLES)],
            label=f"{kind}: {row.agent}",
        )
    if agent_rows:
        ax.set_xscale("log")
    ax.grid(alpha=0.3)


def _colours(rows) -> dict[str, str]:
    from basis_bench.harness.leaderboard import AGENT

    agents = _agent_order({r.agent for r in rows if r.kind == AGENT})
    palette = [f"C{i}" for i in range(10)]
    return {a: palette[i % len(palette)] for i, a in enumerate(agents)}


def write_paper_figures(records: list[dict], folder: str | Path, envs=None) -> list[Path]:
    """Write :data:`FIGURES` under ``folder`` from ``records`` (one panel column per domain:
    ``envs``, default the built-in envs and any other env of the records; a domain without
    records gets an empty panel saying so)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from basis_bench.envs import ENV_IDS
    from basis_bench.harness.leaderboard import aggregate

    rows = aggregate(records)
    present = sorted({r.env_id for r in rows})
    domains = (
        list(envs) if envs is not None else [*ENV_IDS, *[e for e in present if e not in ENV_IDS]]
    )
    colours = _colours(rows)
    folder = Path(folder)
    written = []
    for name, panels in FIGURES:
        fig, axes = plt.subplots(
            len(panels),
            len(domains),
            figsize=(4.2 * len(domains), 3.4 * len(panels)),
            squeeze=False,
        )
        for j, env in enumerate(domains):
            env_rows = [r for r in rows if r.env_id == env]
            for i, (key, label) in enumerate(panels):
                ax = axes[i][j]
                if env_rows:
                    _panel(ax, env_rows, key, colours)
                else:
                    ax.text(
                        0.5,
                        0.5,
                        "no paper records",
                        ha="center",
                        va="center",
                        transform=ax.transAxes,
                    )
                    ax.set_xticks([])
                    ax.set_yticks([])
                ax.set_title(env if i == 0 else "", fontsize="medium")
                if j == 0:
                    ax.set_ylabel(label, fontsize="small")
                if i == len(panels) - 1:
                    ax.set_xlabel("demonstrations (transitions)")
        handles, labels = {}, []
        for ax in axes.flat:
            for h, lab in zip(*ax.get_legend_handles_labels()):
                if lab not in handles:
                    handles[lab] = h
                    labels.append(lab)
        agents = [a for a in colours if a in handles]
        labels = agents + [lab for lab in labels if lab not in colours]
        if labels:
            fig.legend(
                [handles[lab] for lab in labels], labels, loc="center right", fontsize="x-small"
            )
        fig.suptitle("mean over seeds, 95% interval; grey: reference rows", fontsize="small")
        fig.tight_layout(rect=(0, 0, 0.84 if labels else 1, 0.97))
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=100, metadata={"Software": None})
        plt.close(fig)
        written.append(atomic_write_bytes(folder / name, buffer.getvalue()))
    return written
