"""The ``basis-bench experts`` commands::

basis-bench experts [--envs ID,...] [--task test|val] [--lookahead N] [--episodes 20] [--seed 0]
                    [--workers N] [--json] [--cache DIR | --no-cache]
basis-bench experts --envs BasisFruit-v1 --weights 0.8,0.2,0 [--weights 0.65,0.35,0] ...
basis-bench experts train --env BasisHighway-v0 [--steps N] [--seed 0] [--run-dir DIR]

The first prints each env's test-task report (:func:`~basis_bench.experts.report.expert_report`);
``--task val`` the validation task's, where the demonstrators' settings are checked (``--lookahead``
overrides the driving experts').
With ``--weights``, it asks the question that chose Fruit's test task instead: does the expert of
that weighting do anything the pre-training experts do not? (:func:`weighting_report`)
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

from basis_bench.arguments import non_negative_int, positive_int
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
    experts.add_argument(
        "--task",
        choices=("test", "val"),
        default="test",
        help="the task reported (test); val checks the demonstrators' settings",
    )
    experts.add_argument(
        "--lookahead",
        type=non_negative_int,
        default=None,
        help="every driving expert's lookahead, instead of its card's (5)",
    )
    experts.add_argument("--episodes", type=positive_int, default=20, help="per policy (20)")
    experts.add_argument("--seed", type=non_negative_int, default=0, help="evaluation seed (0)")
    experts.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="rollout processes (default: one per core; the same returns with any number)",
    )
    experts.add_argument("--json", action="store_true", help="print the report as JSON")
    experts.add_argument(
        "--weights",
        type=_weights,
        action="append",
        default=None,
        metavar="W1,W2,...",
        help="instead of the test task's report: score the expert of this weighting (one weight "
        "per reward term, in the env's order; the test task's parameters) against a random "
        "policy and the pre-training experts, on that weighting's reward (repeatable; needs "
        "--envs with one env; these rows are not cached)",
    )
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
    train.add_argument("--seed", type=non_negative_int, default=0, help="training seed (0)")
    train.add_argument(
        "--run-dir", type=Path, default=None, help="resumable state (default .cache/experts/ENV)"
    )
    train.set_defaults(run=cmd_train)


def cmd_experts(args: argparse.Namespace, console: Console) -> int:
    from basis_bench.experts.report import DEFAULT_CACHE, expert_report

    if args.weights:
        if args.task != "test" or args.lookahead is not None:
            console.print(
                "[red]error:[/red] --weights scores a weighting with the test task's parameters "
                "and the card's experts; valid: without --task and --lookahead"
            )
            return 2
        return cmd_weightings(args, console)
    if args.lookahead is not None:
        without = [e for e in args.envs if "lookahead" not in env_card(e).expert.settings]
        if without:
            console.print(
                f"[red]error:[/red] --lookahead: {', '.join(without)} has no lookahead expert; "
                "valid: driving envs only ("
                + ", ".join(e for e in env_ids() if "lookahead" in env_card(e).expert.settings)
                + ")"
            )
            return 2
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
                task=args.task,
                lookahead=args.lookahead,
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


def cmd_weightings(args: argparse.Namespace, console: Console) -> int:
    """``basis-bench experts --weights ...``: one :func:`weighting_report` per weighting."""
    from rich.markup import escape

    if len(args.envs) != 1:
        console.print(
            "[red]error:[/red] --weights needs --envs with exactly one env (the weights follow "
            "its reward terms)"
        )
        return 2
    (env_id,) = args.envs
    reports = []
    for weights in args.weights:
        with console.status(f"evaluating the experts of {env_id} ...") as status:
            try:
                report = weighting_report(
                    env_id,
                    weights,
                    episodes=args.episodes,
                    seed=args.seed,
                    workers=args.workers,
                    on_row=lambda row: status.update(f"{row['policy']} {row['mean']:.2f}"),
                )
            except ValueError as error:  # weights the env's task space refuses
                console.print(f"[red]error:[/red] {escape(str(error))}")
                return 2
        reports.append(report)
        if not args.json:
            console.print(_report_table(report))
    if args.json:
        print(json.dumps(reports, indent=2))
    return 0


def weighting_report(
    env_id: str,
    weights,
    episodes: int = 20,
    seed: int = 0,
    workers: int = 1,
    on_row=None,
) -> dict:
    """How the expert of a task weighting does against the pre-training experts, on the
    weighting's reward: the report of ``basis-bench experts`` (same keys, same evaluation
    episodes) for the task ``weights`` (one per reward term; the test task's parameters) instead
    of the env's test task, without the greedy rows and without a cache.

    A test task asks for behaviour of its own only where its expert *clearly* beats the best
    pre-training expert (``expert_minus_best_pretraining_expert``). ``features_per_episode``,
    the mean per-episode sum of each reward feature of that expert, says what it does; where no
    sum is negative, ``feature_shares`` gives each term's share of their total (on Fruit: the
    share of each colour among the fruits it picks), else it is ``None``.

    Raises:
        ValueError: weights the env's task space refuses (the message says why).
    """
    import numpy as np

    from basis_bench.envs import env_spaces, task_space
    from basis_bench.experts import default_temperature, load_expert, random_policy
    from basis_bench.experts.report import PolicyReturn, evaluate, paired_difference
    from basis_bench.rollouts import episode_seeds, run_episodes

    space = task_space(env_id)
    if len(weights) != len(space.terms):
        raise ValueError(
            f"{len(weights)} weights for {env_id}, whose reward terms are "
            f"{', '.join(space.terms)}: give one weight per term"
        )
    name = ", ".join(f"{term} {w:g}" for term, w in zip(space.terms, weights))
    task = space.task({"name": name, "weights": list(weights), "params": space.test[0].params})
    results, rows = [], []

    def add(row_name: str, result: PolicyReturn) -> None:
        results.append(result)
        rows.append({**result.to_dict(), "policy": row_name})
        if on_row is not None:
            on_row(rows[-1])

    seeds = episode_seeds("eval", seed, episodes)
    expert = load_expert(env_id, task)
    own = list(run_episodes(env_id, task, expert, seeds, workers=workers, share_env=True))
    add(
        f"expert {name} (T={default_temperature(env_id):g})",
        PolicyReturn("expert", tuple(float(e.total_return) for e in own)),
    )
    add(
        "random",
        evaluate(
            env_id, task, random_policy(int(env_spaces(env_id)[1].n)), episodes, seed, workers
        ),
    )
    for other in space.train:
        add(
            f"expert {other.name}",
            evaluate(env_id, task, load_expert(env_id, other), episodes, seed, workers),
        )
    best = 2 + int(np.argmax([r.mean for r in results[2:]]))
    versus_random = paired_difference(results[0], results[1])
    versus_best = paired_difference(results[0], results[best])
    features = np.mean([e.reward_features.sum(axis=0) for e in own], axis=0)
    shares = bool(np.all(features >= 0) and features.sum() > 0)
    return {
        "env_id": env_id,
        "task": task.to_dict(),
        "rows": rows,
        "expert": rows[0],
        "random": rows[1],
        "best_pretraining_expert": rows[best],
        "expert_minus_random": versus_random,
        "expert_minus_best_pretraining_expert": versus_best,
        "expert_beats_both": versus_random["clearly_better"] and versus_best["clearly_better"],
        "episodes": episodes,
        "features_per_episode": dict(zip(space.terms, features.tolist())),
        "feature_shares": dict(zip(space.terms, (features / features.sum()).tolist()))
        if shares
        else None,
    }


def _report_table(report: dict) -> Table:
    task = report["task"]

    def versus(key: str, other: str) -> str:
        d = report[key]
        low, high = d["ci95"]
        verdict = "clearly better" if d["clearly_better"] else "NOT clearly better"
        return f"expert - {other}: {d['mean']:+.2f} [{low:+.2f}, {high:+.2f}] ({verdict})"

    caption = (
        "paired over the same episodes, 95% interval:\n"
        + versus("expert_minus_random", "random")
        + "\n"
        + versus("expert_minus_best_pretraining_expert", "best other")
    )
    if "features_per_episode" in report:  # a weighting's report: what its expert does
        shares = report["feature_shares"] or {}
        caption += "\nthe expert's reward features per episode: " + ", ".join(
            f"{term} {value:.2f}" + (f" ({100 * shares[term]:.0f}%)" if shares else "")
            for term, value in report["features_per_episode"].items()
        )
    table = Table(
        title=f"{report['env_id']}: true return on task {task['name']}",
        title_justify="left",
        caption=caption,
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


def _weights(text: str) -> tuple[float, ...]:
    try:
        weights = tuple(float(t) for t in text.split(","))
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers such as 0.8,0.2,0, got {text!r}"
        ) from error
    return weights


def _env_list(text: str) -> list[str]:
    ids = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [i for i in ids if i not in env_ids()]
    if unknown or not ids:
        raise argparse.ArgumentTypeError(
            f"unknown env id(s) {unknown}; valid: {', '.join(env_ids())}"
        )
    return ids
