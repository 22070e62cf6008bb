"""The ``basis-bench`` command line.

basis-bench envs                    # the environments, reward terms and task suites
basis-bench perf [--json]           # steps/s of the fast paths against their references
basis-bench experts                 # expert vs random vs pre-training experts; experts train
basis-bench experts --weights W,... # the same for the expert of another task weighting
basis-bench demos make|list|show    # demonstration datasets
basis-bench run --profile quick     # a resumable sweep: agents x envs x demos x seeds
basis-bench curves --steps 100000   # pre-training learning curves (leaderboard/curves/)
basis-bench leaderboard | validate  # tables and plots from results; check a submission
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from rich.console import Console
from rich.table import Table

from basis_bench.arguments import non_negative_int, positive_float
from basis_bench.demos.cli import add_demos_commands
from basis_bench.envs import env_ids, task_space
from basis_bench.experts.cli import add_experts_commands
from basis_bench.harness.cli import add_harness_commands
from basis_bench.harness.curves import add_curves_command
from basis_bench.tasks import TaskSpace
from basis_bench.version import __version__


def cmd_envs(args: argparse.Namespace, console: Console) -> int:
    """Print the registered environments, then each one's task suite (pre-training, validation
    and test tasks), a column per weight and per parameter."""
    overview = Table(title="basis-bench environments", title_justify="left")
    overview.add_column("id", no_wrap=True)
    for column in (
        "reward terms",
        "task parameters",
        "pre-training tasks",
        "validation tasks",
        "test tasks",
    ):
        overview.add_column(column)
    for env_id in env_ids():
        space = task_space(env_id)
        overview.add_row(
            env_id,
            ", ".join(space.terms),
            ", ".join(space.param_names) or "none",
            str(len(space.train)),
            ", ".join(t.name for t in space.val) or "none",
            ", ".join(t.name for t in space.test),
        )
    console.print(overview)
    for env_id in env_ids():
        console.print(_suite_table(env_id, task_space(env_id)))
    return 0


def _suite_table(env_id: str, space: TaskSpace) -> Table:
    caption = "weight of each reward term" + (", then task parameters: " if space.params else "")
    caption += "; ".join(p.describe() for p in space.params)
    if space.val:
        caption += "\nchoose hyper-parameters on the val task; the test task is for scoring only"
    table = Table(title=f"{env_id} tasks", title_justify="left", caption=caption)
    table.add_column("task", no_wrap=True)
    table.add_column("role")
    for term in space.terms:
        table.add_column(term, justify="right")
    for param in space.params:
        table.add_column(param.name.replace("_", " "), justify="right")
    for role, tasks in (("train", space.train), ("val", space.val), ("test", space.test)):
        for task in tasks:
            table.add_row(
                task.name,
                role,
                *(f"{w:g}" for w in task.weights.values()),
                *(f"{v:g}" for v in task.params.values()),
                style="bold" if role == "test" else None,
            )
    return table


def cmd_perf(args: argparse.Namespace, console: Console) -> int:
    """Measure and print steps/s side by side, with ratios."""
    from basis_bench import perf

    results = []
    for group in args.only:
        with console.status(f"measuring steps/s: {group} ...", spinner="dots"):
            results += perf.GROUPS[group](scale=args.scale, seed=args.seed)
    machine = perf.machine()
    if args.json:
        print(json.dumps({"machine": machine, "results": [r.to_dict() for r in results]}, indent=2))
        return 0
    table = Table(title=f"steps/s on {machine['cpu_count']} cores ({machine['machine']})")
    for column in ("comparison", "reference", "ref steps/s", "subject steps/s", "ratio"):
        table.add_column(
            column, justify="right" if "steps" in column or column == "ratio" else "left"
        )
    for r in results:
        table.add_row(
            r.name,
            r.reference,
            _rate(r.reference_steps_per_s),
            _rate(r.subject_steps_per_s),
            f"{r.ratio:.2f}x",
        )
    console.print(table)
    return 0


def _rate(per_s: float) -> str:
    """A rate for the perf table: whole numbers, three digits below 100 (episodes/s)."""
    return f"{per_s:,.0f}" if per_s >= 100 else f"{per_s:.3g}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="basis-bench", description="A benchmark suite for inverse RL around BASIS."
    )
    parser.add_argument("--version", action="version", version=f"basis-bench {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    envs = commands.add_parser("envs", help="list the environments and their task suites")
    envs.set_defaults(run=cmd_envs)
    perf = commands.add_parser("perf", help="measure steps/s against the wrapped simulators")
    perf.add_argument("--json", action="store_true", help="print the results as JSON")
    perf.add_argument(
        "--scale", type=positive_float, default=1.0, help="multiply the step counts (default 1)"
    )
    perf.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the action sequences"
    )
    perf.add_argument(
        "--only",
        type=_perf_groups,
        default=None,
        help="comma-separated comparisons to run (default: all): " + ", ".join(_perf_group_names()),
    )
    perf.set_defaults(run=cmd_perf)
    add_demos_commands(commands)
    add_experts_commands(commands)
    add_harness_commands(commands)
    add_curves_command(commands)
    return parser


def _perf_group_names() -> list[str]:
    from basis_bench.perf import GROUPS

    return list(GROUPS)


def _perf_groups(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in _perf_group_names()]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown comparison(s) {unknown}; valid: {', '.join(_perf_group_names())}"
        )
    return names


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "command", None) == "perf" and args.only is None:
        args.only = _perf_group_names()
    return args.run(args, _console())


def _console() -> Console:
    """Rich's console; wide when output goes to a file or pipe, where rich would otherwise
    assume 80 columns and cut the tables' cells (``COLUMNS`` still sets the width)."""
    console = Console()
    if not console.is_terminal and "COLUMNS" not in os.environ:
        console = Console(width=200)
    return console


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
