"""The ``basis-bench demos`` commands, ready to be added to :mod:`basis_bench.cli`::

    basis-bench demos make --env ID --task NAME (--transitions N | --episodes N) --seed S
                     [--temperature T | --greedy] [--root DIR] [--force]
    basis-bench demos list [--root DIR]                    # the datasets under the root
    basis-bench demos show DATASET_ID [--root DIR] [--json]  # contents, origin, checksum

Wire them in with ``add_demos_commands(commands)`` on the main parser's subparsers; each sets
``run(args, console) -> int`` as the other commands do. ``show`` exits with 1 when the dataset
does not verify, 2 when it cannot be found or read.
"""

from __future__ import annotations

import argparse
import json
import os

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from basis_bench.arguments import positive_int
from basis_bench.demos.errors import DatasetError
from basis_bench.demos.load import describe_dataset
from basis_bench.demos.store import dataset_root, list_datasets
from basis_bench.envs import env_card

__all__ = ["add_demos_commands", "cmd_list", "cmd_show"]


def add_demos_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``demos list`` and ``demos show`` to the main parser's subcommands."""
    demos = commands.add_parser("demos", help="demonstration datasets")
    subcommands = demos.add_subparsers(dest="demos_command", required=True)
    root_help = "datasets root (default: $MINARI_DATASETS_PATH, else ~/.minari/datasets)"

    make = subcommands.add_parser("make", help="collect expert demonstrations into a dataset")
    make.add_argument("--env", required=True, help="environment id, e.g. BasisFruit-v1")
    make.add_argument("--task", default="test", help="task name (default: test)")
    amount = make.add_mutually_exclusive_group(required=True)
    amount.add_argument("--transitions", type=positive_int, help="at least N transitions")
    amount.add_argument("--episodes", type=positive_int, help="exactly N episodes")
    make.add_argument("--seed", type=int, default=0, help="collection seed (default 0)")
    policy = make.add_mutually_exclusive_group()
    policy.add_argument("--temperature", type=float, help="Boltzmann temperature of the expert")
    policy.add_argument("--greedy", action="store_true", help="the greedy expert")
    make.add_argument(
        "--workers",
        type=positive_int,
        help="parallel rollout processes (default: 1 for Fruit, one per core for driving)",
    )
    make.add_argument("--root", help=root_help)
    make.add_argument("--id", dest="dataset_id", help="dataset id (default: derived)")
    make.add_argument("--force", action="store_true", help="replace an existing dataset")
    make.set_defaults(run=cmd_make)

    listing = subcommands.add_parser("list", help="list the datasets under the root")
    listing.add_argument("--root", help=root_help)
    listing.set_defaults(run=cmd_list)

    show = subcommands.add_parser(
        "show", help="what a dataset holds, where it came from, and whether it verifies"
    )
    show.add_argument("dataset_id", help="e.g. basis-bench/fruit-test-planner-greedy-s0-v1")
    show.add_argument("--root", help=root_help)
    show.add_argument("--json", action="store_true", help="print the description as JSON")
    show.set_defaults(run=cmd_show)


def cmd_make(args: argparse.Namespace, console: Console) -> int:
    """Collect demonstrations of an env's expert and write them as a dataset."""
    from basis_bench.demos.collect import collect_episodes
    from basis_bench.demos.store import write_dataset
    from basis_bench.experts import DEFAULT, expert_description, load_expert

    temperature = None if args.greedy else DEFAULT if args.temperature is None else args.temperature
    policy = load_expert(args.env, args.task, temperature)
    expert = expert_description(args.env, policy.temperature)
    if policy.temperature is None:
        expert["temperature"] = "greedy"
    episodes = collect_episodes(
        args.env,
        args.task,
        policy,
        transitions=args.transitions,
        episodes=args.episodes,
        seed=args.seed,
        workers=args.workers or env_card(args.env).workers(os.cpu_count()),
    )
    expert["mean_return"] = float(sum(e.total_return for e in episodes) / len(episodes))
    try:
        dataset_id = write_dataset(
            episodes,
            env_id=args.env,
            task=args.task,
            expert=expert,
            seed=args.seed,
            root=args.root,
            dataset_id=args.dataset_id,
            force=args.force,
        )
    except DatasetError as error:
        console.print(f"[red]error:[/red] {escape(str(error))}")
        return 2
    console.print(
        f"wrote [bold]{escape(dataset_id)}[/bold]: {len(episodes)} episodes, "
        f"{sum(len(e) for e in episodes)} transitions, mean return {expert['mean_return']:.2f}, "
        f"under {escape(str(dataset_root(args.root)))}"
    )
    return 0


def cmd_list(args: argparse.Namespace, console: Console) -> int:
    """Print the dataset ids under the root."""
    ids = list_datasets(args.root)
    if not ids:
        console.print(f"no datasets under {escape(str(dataset_root(args.root)))}")
    for dataset_id in ids:
        console.print(escape(dataset_id))
    return 0


def cmd_show(args: argparse.Namespace, console: Console) -> int:
    """Print :func:`~basis_bench.demos.describe_dataset` as a table (or JSON)."""
    try:
        description = describe_dataset(args.dataset_id, args.root)
    except DatasetError as error:
        console.print(f"[red]error:[/red] {escape(str(error))}")
        return 2
    checksum = description["checksum"]
    if args.json:
        print(json.dumps(description, indent=2))
        return 0 if checksum["verified"] else 1
    returns = description["returns"]
    task = description["task"]
    weights = ", ".join(f"{k} {v:g}" for k, v in task["weights"].items())
    params = ", ".join(f"{k} {v:g}" for k, v in task["params"].items())
    rows = [
        ("path", description["path"]),
        ("env", description["env_id"]),
        ("task", f"{task['name']}: weights {weights}" + (f"; params {params}" if params else "")),
        ("expert", json.dumps(description["expert"])),
        ("seed", f"{description['seed']} ({description['seed_stream']} stream)"),
        ("episodes", str(description["episodes"])),
        ("transitions", str(description["transitions"])),
        (
            "observations",
            "{} {}".format(
                tuple(description["observation_space"]["shape"]),
                description["observation_space"]["dtype"],
            ),
        ),
        ("actions", f"Discrete({description['action_space']['n']})"),
        (
            "return",
            f"{returns['mean']:.3f} ± {returns['std']:.3f} "
            f"(min {returns['min']:.3f}, max {returns['max']:.3f})",
        ),
        ("created", description["created"]),
        ("versions", ", ".join(f"{k} {v}" for k, v in description["versions"].items())),
        ("data sha256", checksum["data_sha256"]),
        (
            "verified",
            "[green]yes[/green]"
            if checksum["verified"]
            else f"[red]no[/red]: {escape(checksum['problem'])}",
        ),
    ]
    table = Table(title=description["dataset_id"], title_justify="left", show_header=False)
    table.add_column("field", style="bold", no_wrap=True)
    table.add_column("value")
    for field, value in rows:
        table.add_row(field, value if field == "verified" else escape(value))
    console.print(table)
    return 0 if checksum["verified"] else 1
