"""BASIS and its two ablations on BasisFruit-v1's test task, over seeds (resumable).

    python benchmarks/basis_fruit.py                      # seeds 0-4, the default budgets
    python benchmarks/basis_fruit.py --seeds 0 --agents basis --irl-steps 500

For each seed ``s``:

1. demonstrations: 10,000 transitions (``--demo-transitions``) of the Fruit expert (the planner,
   Boltzmann at its default temperature) on ``test``, from the ``demo`` seed stream of ``s``,
   stored as a dataset under ``<out>/datasets`` and loaded with ``load_demonstrations``;
2. held-out expert transitions for the reward correlation: ``--heldout-episodes`` expert
   episodes from the ``eval`` stream of ``s`` (no demonstration starts there);
3. per agent: pre-training through ``pretrain_or_load`` (cached under ``<out>/cache``: one
   pre-trained basis per agent, env, seed and config), ``fit`` on the demonstrations, then
   the mean return of its policy over ``--eval-episodes`` episodes of the ``eval`` stream and the
   Pearson correlation of its inferred reward with the true reward on the held-out transitions;
4. the expert's and the random policy's returns on the same evaluation episodes.

Every (agent, seed) result is one JSON file under ``<out>/results``, written atomically; a rerun
skips those that exist for the same settings, so the script can be stopped and resumed. The
table (mean and standard deviation over seeds) is printed at the end; ``--table-only`` prints it
from the files. torch runs on ``--threads`` threads (default 1) to share the machine.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

import basis_bench  # noqa: F401  (registers the envs)
from basis_bench.agents import (
    DEFAULT_BUDGETS,
    make_agent,
    make_irl_problem,
    make_pretraining_suite,
    pretrain_or_load,
)
from basis_bench.demos import (
    DatasetNotFoundError,
    collect_episodes,
    default_dataset_id,
    load_demonstrations,
    write_dataset,
)
from basis_bench.experts import DEFAULT_TEMPERATURE, expert_provenance, load_expert, random_policy

ENV_ID = "BasisFruit-v1"
TASK = "test"
AGENT_NAMES = ("basis", "basis-no-sf", "basis-no-pretrain")


def parse_args(argv=None) -> argparse.Namespace:
    budgets = DEFAULT_BUDGETS[ENV_ID]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--agents", nargs="+", default=list(AGENT_NAMES))
    p.add_argument("--out", type=Path, default=Path("runs/basis_fruit"))
    p.add_argument("--demo-transitions", type=int, default=10_000)
    p.add_argument("--heldout-episodes", type=int, default=10)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument(
        "--pretrain-steps",
        type=int,
        default=budgets.pretrain_env_steps,
        help=f"pre-training env steps (default {budgets.pretrain_env_steps})",
    )
    p.add_argument(
        "--irl-steps",
        type=int,
        default=budgets.irl_gradient_steps,
        help=f"IRL gradient steps (default {budgets.irl_gradient_steps})",
    )
    p.add_argument(
        "--config",
        action="append",
        default=[],
        metavar="AGENT:FIELD=VALUE",
        help="override a config field of one agent (repeatable), e.g. basis:irl_itd_weight=0.1",
    )
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--tag", default="", help="a label kept in the results (and their key)")
    p.add_argument("--table-only", action="store_true", help="print the table from the files")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def parse_overrides(items: list[str]) -> dict[str, dict]:
    overrides: dict[str, dict] = {}
    for item in items:
        agent, _, assignment = item.partition(":")
        field, _, value = assignment.partition("=")
        if not agent or not field or not value:
            raise SystemExit(f"--config {item!r}: expected AGENT:FIELD=VALUE")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        overrides.setdefault(agent, {})[field] = parsed
    return overrides


def write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as file:
        json.dump(data, file, indent=2)
    os.chmod(tmp, 0o644)  # mkstemp makes it private
    os.replace(tmp, path)


# ---------------------------------------------------------------------- data
def demonstrations(seed: int, transitions: int, root: Path):
    expert = load_expert(ENV_ID, TASK)
    description = {**expert_provenance(ENV_ID), "temperature": expert.temperature}
    description = {k: description[k] for k in ("kind", "temperature", "gamma")}
    dataset_id = default_dataset_id(ENV_ID, TASK, description, seed)
    try:
        return load_demonstrations(dataset_id, root=root, transitions=transitions)
    except DatasetNotFoundError:
        pass
    episodes = collect_episodes(
        ENV_ID, TASK, expert, transitions=transitions, seed=seed, kind="demo", progress=False
    )
    description["mean_return"] = float(np.mean([e.total_return for e in episodes]))
    write_dataset(episodes, env_id=ENV_ID, task=TASK, expert=description, seed=seed, root=root)
    return load_demonstrations(dataset_id, root=root, transitions=transitions)


def heldout(seed: int, episodes: int) -> dict[str, np.ndarray]:
    """Expert transitions from the eval stream, with their true rewards."""
    expert = load_expert(ENV_ID, TASK)
    eps = collect_episodes(
        ENV_ID, TASK, expert, episodes=episodes, seed=seed, kind="eval", progress=False
    )
    return {
        "obs": np.concatenate([e.observations[:-1] for e in eps]),
        "actions": np.concatenate([e.actions for e in eps]),
        "next_obs": np.concatenate([e.observations[1:] for e in eps]),
        "rewards": np.concatenate([e.rewards for e in eps]),
    }


def returns(policy, seed: int, episodes: int) -> list[float]:
    eps = collect_episodes(
        ENV_ID, TASK, policy, episodes=episodes, seed=seed, kind="eval", progress=False
    )
    return [e.total_return for e in eps]


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    if np.std(x) == 0 or np.std(y) == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


# ---------------------------------------------------------------------- runs
def run_reference(seed: int, args, path: Path) -> dict:
    if path.is_file():
        return json.loads(path.read_text())
    expert = returns(load_expert(ENV_ID, TASK), seed, args.eval_episodes)
    rand = returns(random_policy(4), seed, args.eval_episodes)
    result = {
        "seed": seed,
        "expert_returns": expert,
        "random_returns": rand,
        "expert_temperature": DEFAULT_TEMPERATURE[ENV_ID],
    }
    write_json(path, result)
    return result


def run_agent(
    name: str, seed: int, args, overrides: dict, demos, held: dict, console: Console
) -> dict:
    agent = make_agent(name, ENV_ID, seed, overrides.get(name))
    suite = make_pretraining_suite(ENV_ID, args.pretrain_steps, seed, progress=not args.quiet)
    pre = pretrain_or_load(agent, suite, args.out / "cache")
    console.print(
        f"  {name} s{seed}: pre-training "
        + ("loaded from cache" if pre.cached else f"took {pre.seconds:.0f} s")
    )
    problem = make_irl_problem(
        ENV_ID, demos, gradient_steps=args.irl_steps, seed=seed, progress=not args.quiet
    )
    start = time.perf_counter()
    agent.fit(problem)
    fit_seconds = time.perf_counter() - start
    rets = returns(agent, seed, args.eval_episodes)
    inferred = agent.reward(held["obs"], held["actions"], held["next_obs"])
    # How often the policy takes the expert's action on held-out expert states.
    agreement = float(
        np.mean(agent.act_batch(held["obs"], np.random.default_rng(0)) == held["actions"])
    )
    return {
        "agent": name,
        "seed": seed,
        "returns": rets,
        "mean_return": float(np.mean(rets)),
        "reward_pearson": None if inferred is None else pearson(inferred, held["rewards"]),
        "action_agreement": agreement,
        # None when loaded from the cache or when the agent has nothing to pre-train.
        "pretrain_seconds": None if pre.cached or pre.path is None else pre.seconds,
        "pretrain_cached": pre.cached,
        "fit_seconds": fit_seconds,
        "config": agent.config.to_dict() if agent.config is not None else None,
        "pretrain_log_tail": getattr(agent, "pretrain_log", [])[-3:],
        "fit_log_tail": getattr(agent, "fit_log", [])[-3:],
        "best_task_likelihoods": getattr(agent, "best_task_likelihoods", None),
    }


def settings_key(args, name: str, overrides: dict) -> str:
    key = {
        "agent": name,
        "demo_transitions": args.demo_transitions,
        "heldout_episodes": args.heldout_episodes,
        "eval_episodes": args.eval_episodes,
        "pretrain_steps": args.pretrain_steps,
        "irl_steps": args.irl_steps,
        "overrides": overrides.get(name, {}),
        "tag": args.tag,
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:10]


# ---------------------------------------------------------------------- table
def mean_std(values) -> str:
    values = [v for v in values if v is not None and not np.isnan(v)]
    if not values:
        return "-"
    return f"{np.mean(values):.3f} ± {np.std(values):.3f}"


def print_table(args, overrides: dict, console: Console) -> None:
    results = args.out / "results"
    refs = [
        json.loads((results / f"reference-s{s}.json").read_text())
        for s in args.seeds
        if (results / f"reference-s{s}.json").is_file()
    ]
    expert = [np.mean(r["expert_returns"]) for r in refs]
    rand = [np.mean(r["random_returns"]) for r in refs]
    table = Table(
        title=f"{ENV_ID} {TASK}: {args.demo_transitions} demo transitions, "
        f"pre-training {args.pretrain_steps} env steps, IRL {args.irl_steps} steps"
    )
    for column in (
        "agent",
        "seeds",
        "return",
        "normalised",
        "reward Pearson",
        "action agreement",
        "pre-train s",
        "fit s",
    ):
        table.add_column(column, justify="left" if column == "agent" else "right")
    table.add_row("expert", str(len(refs)), mean_std(expert), "1", "-", "-", "-", "-")
    table.add_row("random", str(len(refs)), mean_std(rand), "0", "-", "-", "-", "-")
    for name in args.agents:
        rows = []
        for seed in args.seeds:
            path = results / f"{name}-s{seed}-{settings_key(args, name, overrides)}.json"
            if path.is_file():
                rows.append(json.loads(path.read_text()))
        by_seed = {r["seed"]: r for r in refs}
        normalised = [
            (r["mean_return"] - np.mean(by_seed[r["seed"]]["random_returns"]))
            / (
                np.mean(by_seed[r["seed"]]["expert_returns"])
                - np.mean(by_seed[r["seed"]]["random_returns"])
            )
            for r in rows
            if r["seed"] in by_seed
        ]
        table.add_row(
            name,
            str(len(rows)),
            mean_std([r["mean_return"] for r in rows]),
            mean_std(normalised),
            mean_std([r["reward_pearson"] for r in rows]),
            mean_std([r["action_agreement"] for r in rows]),
            mean_std([r["pretrain_seconds"] for r in rows]),
            mean_std([r["fit_seconds"] for r in rows]),
        )
    console.print(table)


def main(argv=None) -> int:
    args = parse_args(argv)
    overrides = parse_overrides(args.config)
    console = Console(width=None if sys.stdout.isatty() else 150)  # logs get the whole table
    torch.set_num_threads(args.threads)
    if args.table_only:
        print_table(args, overrides, console)
        return 0
    results = args.out / "results"
    console.print(f"[bold]{' '.join(sys.argv)}[/bold]")
    for seed in args.seeds:
        pending = [
            n
            for n in args.agents
            if not (results / f"{n}-s{seed}-{settings_key(args, n, overrides)}.json").is_file()
        ]
        ref = run_reference(seed, args, results / f"reference-s{seed}.json")
        console.print(
            f"seed {seed}: expert {np.mean(ref['expert_returns']):.2f}, "
            f"random {np.mean(ref['random_returns']):.2f}; to run: {', '.join(pending) or 'none'}"
        )
        if not pending:
            continue
        demos = demonstrations(seed, args.demo_transitions, args.out / "datasets")
        held = heldout(seed, args.heldout_episodes)
        for name in pending:
            result = run_agent(name, seed, args, overrides, demos, held, console)
            result["settings"] = settings_key(args, name, overrides)
            result["tag"] = args.tag
            write_json(results / f"{name}-s{seed}-{result['settings']}.json", result)
            pearson_text = (
                "none" if result["reward_pearson"] is None else f"{result['reward_pearson']:.3f}"
            )
            console.print(
                f"  {name} s{seed}: return {result['mean_return']:.2f}, reward Pearson "
                f"{pearson_text}, "
                f"agreement {result['action_agreement']:.3f}, fit {result['fit_seconds']:.0f} s"
            )
    print_table(args, overrides, console)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
