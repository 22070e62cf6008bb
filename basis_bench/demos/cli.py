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
import math
import os

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from basis_bench.arguments import non_negative_int, positive_finite_float, positive_int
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
    make.add_argument(
        "--env", required=True, type=_env_id, help="environment id, e.g. BasisFruit-v1"
    )
    make.add_argument("--task", default="test", help="task name (default: test)")
    amount = make.add_mutually_exclusive_group(required=True)
    amount.add_argument("--transitions", type=positive_int, help="at least N transitions")
    amount.add_argument("--episodes", type=positive_int, help="exactly N episodes")
    make.add_argument(
        "--seed", type=non_negative_int, default=0, help="collection seed, 0 or more (default 0)"
    )
    policy = make.add_mutually_exclusive_group()
    policy.add_argument(
        "--temperature",
        type=positive_finite_float,
        help="Boltzmann temperature of the expert, a positive finite number (default: the "
        "env card's)",
    )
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


class _BadInput(ValueError):
    """A ``demos make`` argument that cannot work (exit code 2, nothing collected)."""


def _env_id(text: str) -> str:
    """An argparse type: a registered env id (the message lists the valid ones)."""
    try:
        env_card(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def _horizon(env) -> int | None:
    """The fixed episode length of a basis-bench env, read off the env (None if it is not
    said): Fruit's ``max_steps``, the driving envs' ``duration`` at ``policy_frequency``."""
    env = env.unwrapped
    steps = getattr(env, "max_steps", None)
    if isinstance(steps, int) and steps > 0:
        return steps
    config = getattr(env, "config", None)
    if isinstance(config, dict) and isinstance(config.get("duration"), int | float):
        return max(1, math.ceil(config["duration"] * config.get("policy_frequency", 1)))
    return None


def _check_amount(args: argparse.Namespace) -> None:
    """Refuse an amount that the seed stream cannot hold (it has EPISODES_PER_STREAM)."""
    import gymnasium as gym

    from basis_bench.rollouts import EPISODES_PER_STREAM

    if args.episodes is not None and args.episodes > EPISODES_PER_STREAM:
        raise _BadInput(
            f"--episodes {args.episodes}: a seed's demonstration stream holds at most "
            f"{EPISODES_PER_STREAM:,} episodes"
        )
    if args.transitions is None:
        return
    env = gym.make(args.env)
    try:
        horizon = _horizon(env)
    finally:
        env.close()
    if horizon is not None and args.transitions > horizon * EPISODES_PER_STREAM:
        raise _BadInput(
            f"--transitions {args.transitions}: {args.env} can give at most "
            f"{horizon * EPISODES_PER_STREAM:,} ({EPISODES_PER_STREAM:,} episodes of {horizon} "
            "steps, a seed's demonstration stream)"
        )


def _check_root(root: str | None) -> None:
    """Refuse a datasets root that is a file, lies under one, or cannot be written."""
    base = dataset_root(root)
    name = f"--root {root}" if root is not None else f"the datasets root {base}"
    probe = base
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        what = "is a file" if probe == base else f"lies under {probe}, a file"
        raise _BadInput(f"{name} {what}; give a folder (it is created if missing)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise _BadInput(f"{name}: {probe} is not writable; give a folder you can write to")


def _plan_make(args: argparse.Namespace):
    """Everything ``demos make`` checks before collecting: the task, amount, root, expert and
    the dataset id (which must not exist without --force). Raises :class:`_BadInput`."""
    from basis_bench.demos.store import check_dataset_id, default_dataset_id
    from basis_bench.envs import task_space
    from basis_bench.experts import DEFAULT, expert_description, load_expert

    try:
        task = task_space(args.env).task(args.task)
    except ValueError as error:
        raise _BadInput(f"--task: {error}") from None
    _check_amount(args)
    _check_root(args.root)
    temperature = None if args.greedy else DEFAULT if args.temperature is None else args.temperature
    try:
        policy = load_expert(args.env, task, temperature)
        expert = expert_description(args.env, policy.temperature)
    except (FileNotFoundError, ValueError) as error:
        raise _BadInput(f"--env {args.env}: no expert to demonstrate ({error})") from None
    if policy.temperature is None:
        expert["temperature"] = "greedy"
    try:
        dataset_id = args.dataset_id or default_dataset_id(args.env, task, expert, args.seed)
        check_dataset_id(dataset_id)
    except ValueError as error:  # DatasetError too
        raise _BadInput(f"--id: {error}") from None
    target = dataset_root(args.root) / dataset_id
    if target.exists() and not args.force:
        raise _BadInput(
            f"dataset {dataset_id!r} already exists at {target}; use --force to replace it, "
            "or --id to give another id"
        )
    return task, policy, expert, dataset_id


def cmd_make(args: argparse.Namespace, console: Console) -> int:
    """Collect demonstrations of an env's expert and write them as a dataset. Exit codes: 0
    written; 1 the write failed (disk full, ...); 2 bad input (checked before collecting);
    130 interrupted (nothing written)."""
    from basis_bench.demos.collect import collect_episodes
    from basis_bench.demos.store import write_dataset
    from basis_bench.io import describe_os_error

    try:
        task, policy, expert, dataset_id = _plan_make(args)
    except _BadInput as error:
        console.print(f"[red]error:[/red] {escape(str(error))}")
        return 2
    base = dataset_root(args.root)
    try:
        episodes = collect_episodes(
            args.env,
            task,
            policy,
            transitions=args.transitions,
            episodes=args.episodes,
            seed=args.seed,
            workers=args.workers or env_card(args.env).workers(os.cpu_count()),
        )
        expert["mean_return"] = float(sum(e.total_return for e in episodes) / len(episodes))
        dataset_id = write_dataset(
            episodes,
            env_id=args.env,
            task=task,
            expert=expert,
            seed=args.seed,
            root=args.root,
            dataset_id=dataset_id,
            force=args.force,
        )
    except KeyboardInterrupt:
        console.print(f"[yellow]interrupted:[/yellow] nothing written under {escape(str(base))}")
        return 130
    except OSError as error:
        where = f" ({error.filename})" if error.filename else ""
        console.print(
            f"[red]error:[/red] cannot write dataset {escape(dataset_id)} under "
            f"{escape(str(base))}{escape(where)}: {escape(describe_os_error(error))}"
        )
        return 1
    except ValueError as error:  # DatasetError too (e.g. written meanwhile by another run)
        console.print(f"[red]error:[/red] {escape(str(error))}")
        return 2
    console.print(
        f"wrote [bold]{escape(dataset_id)}[/bold]: {len(episodes)} episodes, "
        f"{sum(len(e) for e in episodes)} transitions, mean return {expert['mean_return']:.2f}, "
        f"under {escape(str(base))}"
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
