"""The ``basis-bench experts`` commands::

basis-bench experts [--envs ID,...] [--episodes 20] [--seed 0] [--workers N] [--json]
                    [--cache DIR | --no-cache]
basis-bench experts train --env BasisHighway-v0 [--steps N] [--seed 0] [--run-dir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from basis_bench.arguments import positive_int
from basis_bench.envs import ENV_IDS, env_card, env_ids

def trained_expert_envs() -> tuple[str, ...]:
    """The envs whose expert is trained (``basis-bench experts train``): their cards say how."""
    return tuple(e for e in env_ids() if env_card(e).expert.training)


def add_experts_commands(commands: argparse._SubParsersAction) -> None:
    experts = commands.add_parser(
        "experts", help="expert vs random vs pre-training experts on each test task"
    )
    experts.add_argument(
        "--envs", type=_env_list, default=list(ENV_IDS), help="comma-separated env ids"
    )
    experts.add_argument("--episodes", type=positive_int, default=20, help="per policy (20)")
    experts.add_argument("--seed", type=int, default=0, help="evaluation seed (0)")
    experts.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="rollout processes (default: one per core; the same returns with any number)",
    )
    experts.add_argument("--json", action="store_true", help="print the report as JSON")
    cache = experts.add_mutually_exclusive_group()
    cache.add_argument(
        "--cache",
        type=Path,
        default=None,
        help="where each row's returns are kept, so an interrupted report resumes "
        "(default .cache/expert-report)",
    )
    cache.add_argument("--no-cache", action="store_true", help="measure every row again")
    experts.set_defaults(run=cmd_experts)
    sub = experts.add_subparsers(dest="experts_command")
    train = sub.add_parser("train", help="train a driving expert and install its checkpoint")
    train.add_argument("--env", required=True, choices=trained_expert_envs())
    train.add_argument(
        "--steps", type=positive_int, default=None, help="env steps (default: the env's recipe)"
    )
    train.add_argument("--seed", type=int, default=0)
    train.add_argument(
        "--run-dir", type=Path, default=None, help="resumable state (default .cache/experts/ENV)"
    )
    train.set_defaults(run=cmd_train)


def cmd_experts(args: argparse.Namespace, console: Console) -> int:
    from basis_bench.experts.report import DEFAULT_CACHE, expert_report

    cache_dir = None if args.no_cache else (args.cache or DEFAULT_CACHE)
    reports = []
    for env_id in args.envs:
        with console.status(f"evaluating the experts of {env_id} ...") as status:
            report = expert_report(
                env_id,
                episodes=args.episodes,
                seed=args.seed,
                workers=args.workers,
                cache_dir=cache_dir,
                on_row=lambda row, env_id=env_id: status.update(
                    f"{env_id}: {row['policy']} {row['mean']:.2f}"
                ),
            )
        reports.append(report)
        if not args.json:
            console.print(_report_table(report))
    if args.json:
        print(json.dumps(reports, indent=2))
    return 0


def _report_table(report: dict) -> Table:
    task = report["task"]

    def versus(key: str, other: str) -> str:
        d = report[key]
        low, high = d["ci95"]
        verdict = "clearly better" if d["clearly_better"] else "NOT clearly better"
        return f"expert - {other}: {d['mean']:+.2f} [{low:+.2f}, {high:+.2f}] ({verdict})"

    table = Table(
        title=f"{report['env_id']}: true return on task {task['name']}",
        title_justify="left",
        caption="paired over the same episodes, 95% interval:\n"
        + versus("expert_minus_random", "random")
        + "\n"
        + versus("expert_minus_best_pretraining_expert", "best other"),
        caption_justify="left",
    )
    for column in ("policy", "mean return", "std", "episodes"):
        table.add_column(column, justify="left" if column == "policy" else "right")
    best = report["best_pretraining_expert"]["policy"]
    for row in report["rows"]:
        style = "bold" if row is report["expert"] else ("cyan" if row["policy"] == best else None)
        table.add_row(
            row["policy"] + (" (best other)" if row["policy"] == best else ""),
            f"{row['mean']:.2f}",
            f"{row['std']:.2f}",
            str(row["episodes"]),
            style=style,
        )
    return table


def cmd_train(args: argparse.Namespace, console: Console) -> int:
    from dataclasses import replace

    from basis_bench.experts.dqn import train_expert, training_config

    run_dir = args.run_dir or Path(".cache") / "experts" / args.env
    config = training_config(args.env, seed=args.seed)
    if args.steps is not None:
        config = replace(config, total_steps=args.steps)
    command = "basis-bench " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    provenance = train_expert(args.env, config, run_dir, command)
    console.print_json(
        data={k: provenance[k] for k in ("env_id", "sha256", "steps", "greedy_return")}
    )
    return 0


def _env_list(text: str) -> list[str]:
    ids = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [i for i in ids if i not in env_ids()]
    if unknown or not ids:
        raise argparse.ArgumentTypeError(
            f"unknown env id(s) {unknown}; valid: {', '.join(env_ids())}"
        )
    return ids
