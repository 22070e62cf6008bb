"""The baselines (BC, IQ-Learn offline and online, deep IQL, multi-task IRL pre-training) on
BasisFruit-v1's test task, over seeds (resumable).

    python benchmarks/baselines_fruit.py                       # seeds 0-4, every baseline
    python benchmarks/baselines_fruit.py --seeds 0 --agents bc iql --irl-steps 500

The same protocol as ``benchmarks/basis_fruit.py`` (BASIS and its ablations), whose data and
evaluation code this script imports, so both measure the same thing. For each seed ``s``:

1. demonstrations: the same dataset as BASIS gets, 10,000 transitions (``--demo-transitions``)
   of the Fruit expert (Boltzmann planner) on ``test`` from the ``demo`` stream of ``s``, stored
   under ``--datasets`` (default: ``benchmarks/basis_fruit.py``'s folder, so both share it);
2. held-out expert transitions (``eval`` stream of ``s``) for the reward's Pearson correlation
   with the true reward, and ``--eval-episodes`` evaluation episodes (``eval`` stream) for the
   policy's return, as BASIS's script;
3. per baseline: ``fit`` on the demonstrations with BASIS's gradient-step budget
   (``--irl-steps``); ``iq-learn-online`` also gets ``--online-env-steps`` reward-free env
   steps (default: BASIS's 16 env steps per update over the IRL updates), the others none;
   ``mt-irl`` first pre-trains (``pretrain_or_load``, cached under ``<out>/cache``) on
   ``pretrain_demo_transitions`` expert transitions of each pre-training task (collection seed
   ``1000 + s``, see :mod:`basis_bench.agents.baselines.sources`), which its result records.

One JSON per (baseline, seed) under ``<out>/results``, written atomically; a rerun skips those
that exist for the same settings. Agents without a reward (BC) get ``reward_pearson: null``,
shown as "n/a", never 0. ``--table-only`` prints the table from the files. torch runs on
``--threads`` threads (default 1) to share the machine.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parent))

import basis_fruit  # noqa: E402  (benchmarks/basis_fruit.py: data, evaluation, JSON helpers)

import basis_bench  # noqa: E402, F401  (registers the envs)
from basis_bench.agents import (  # noqa: E402
    DEFAULT_BUDGETS,
    get_agent_class,
    make_irl_problem,
    make_pretraining_suite,
    pretrain_or_load,
)
from basis_bench.agents.baselines import BASELINES  # noqa: E402
from basis_bench.agents.baselines.sources import (  # noqa: E402
    expert_demonstration_source,
    pretraining_demo_seed,
)
from basis_bench.agents.basis import BasisConfig  # noqa: E402
from basis_bench.demos import DatasetExistsError, collect_episodes  # noqa: E402

ENV_ID, TASK = basis_fruit.ENV_ID, basis_fruit.TASK
COLOURS = ("red", "orange", "green")

VARIANTS: dict[str, tuple[str, dict, bool]] = {
    # label: (agent, fixed config overrides, gets the online env-step budget)
    "bc": ("bc", {}, False),
    "iq-learn": ("iq-learn", {"online": False}, False),
    "iq-learn-online": ("iq-learn", {"online": True}, True),
    "iql": ("iql", {}, False),
    "mt-irl": ("mt-irl", {}, False),
}


def parse_args(argv=None) -> argparse.Namespace:
    budgets = DEFAULT_BUDGETS[ENV_ID]
    default_online = budgets.irl_gradient_steps * BasisConfig.env_steps_per_update
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--agents", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--out", type=Path, default=Path("runs/baselines_fruit"))
    p.add_argument("--datasets", type=Path, default=Path("runs/basis_fruit/datasets"),
                   help="demonstration datasets (default: shared with basis_fruit.py)")
    p.add_argument("--demo-transitions", type=int, default=10_000)
    p.add_argument("--heldout-episodes", type=int, default=10)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--pretrain-steps", type=int, default=budgets.pretrain_env_steps,
                   help="BASIS's pre-training env-step budget; mt-irl makes as many updates as "
                        f"BASIS makes with it (default {budgets.pretrain_env_steps})")
    p.add_argument("--irl-steps", type=int, default=budgets.irl_gradient_steps,
                   help=f"IRL gradient steps (default {budgets.irl_gradient_steps})")
    p.add_argument("--online-env-steps", type=int, default=default_online,
                   help=f"reward-free env steps of iq-learn-online (default {default_online})")
    p.add_argument("--config", action="append", default=[], metavar="LABEL:FIELD=VALUE",
                   help="override a config field of one baseline (repeatable), e.g. "
                        "mt-irl:pretrain_gradient_steps=6000")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--tag", default="", help="a label kept in the results (and their key)")
    p.add_argument("--table-only", action="store_true", help="print the table from the files")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def overrides_of(label: str, overrides: dict) -> dict:
    return {**VARIANTS[label][1], **overrides.get(label, {})}


def env_steps_of(label: str, args) -> int:
    return args.online_env_steps if VARIANTS[label][2] else 0


def settings_key(args, label: str, overrides: dict) -> str:
    key = {
        "label": label, "agent": VARIANTS[label][0], "demo_transitions": args.demo_transitions,
        "heldout_episodes": args.heldout_episodes, "eval_episodes": args.eval_episodes,
        "pretrain_steps": args.pretrain_steps, "irl_steps": args.irl_steps,
        "irl_env_steps": env_steps_of(label, args), "overrides": overrides_of(label, overrides),
        "tag": args.tag,
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:10]


def result_path(args, label: str, seed: int, overrides: dict) -> Path:
    return args.out / "results" / f"{label}-s{seed}-{settings_key(args, label, overrides)}.json"


def demonstrations(seed: int, transitions: int, root: Path):
    try:
        return basis_fruit.demonstrations(seed, transitions, root)
    except DatasetExistsError:  # basis_fruit.py wrote it meanwhile: the same data
        return basis_fruit.demonstrations(seed, transitions, root)


def evaluate(policy, seed: int, episodes: int) -> dict:
    """Returns and fruit picks per colour of ``episodes`` evaluation episodes (eval stream)."""
    eps = collect_episodes(ENV_ID, TASK, policy, episodes=episodes, seed=seed, kind="eval",
                           progress=False)
    picks = np.array([e.reward_features.sum(0) for e in eps])  # (episodes, 3)
    return {"returns": [e.total_return for e in eps],
            "picks": dict(zip(COLOURS, picks.mean(0).tolist(), strict=True))}


# ---------------------------------------------------------------------- one run
def run_baseline(label: str, seed: int, args, overrides: dict, demos, held: dict,
                 console: Console) -> dict:
    name = VARIANTS[label][0]
    agent = get_agent_class(BASELINES[name])(ENV_ID, seed, overrides_of(label, overrides))
    source = expert_demonstration_source(ENV_ID, seed, args.datasets) if name == "mt-irl" else None
    suite = make_pretraining_suite(ENV_ID, args.pretrain_steps, seed,
                                   demonstration_source=source, progress=not args.quiet)
    pre = pretrain_or_load(agent, suite, args.out / "cache")
    if getattr(agent, "uses_pretraining", False):
        console.print(f"  {label} s{seed}: pre-training "
                      + ("loaded from cache" if pre.cached else f"took {pre.seconds:.0f} s"))
    env_steps = env_steps_of(label, args)
    problem = make_irl_problem(ENV_ID, demos, env_steps=env_steps, gradient_steps=args.irl_steps,
                               seed=seed, progress=not args.quiet)
    start = time.perf_counter()
    agent.fit(problem)
    fit_seconds = time.perf_counter() - start
    evaluation = evaluate(agent, seed, args.eval_episodes)
    inferred = agent.reward(held["obs"], held["actions"], held["next_obs"])
    if agent.has_reward != (inferred is not None):
        raise RuntimeError(f"{label}: has_reward={agent.has_reward} but reward gave {inferred!r}")
    agreement = float(np.mean(agent.act_batch(held["obs"], np.random.default_rng(0))
                              == held["actions"]))
    pretrain_demos = getattr(agent, "pretrain_demonstrations", None) if name == "mt-irl" else None
    return {
        "label": label,
        "agent": name,
        "seed": seed,
        **evaluation,
        "mean_return": float(np.mean(evaluation["returns"])),
        "has_reward": agent.has_reward,
        "reward_pearson": None if inferred is None else basis_fruit.pearson(inferred,
                                                                            held["rewards"]),
        "action_agreement": agreement,
        "irl_env_steps_budget": env_steps,
        "irl_env_steps_used": problem.steps_used,
        "online": getattr(agent, "online_used", None),
        "pretrain_demonstrations": pretrain_demos,
        "pretrain_demo_transitions": None if pretrain_demos is None
        else int(sum(d["transitions"] for d in pretrain_demos)),
        "pretrain_demo_seed": pretraining_demo_seed(seed) if name == "mt-irl" else None,
        "pretrain_gradient_steps": getattr(agent, "pretrain_gradient_steps", None),
        "pretrain_seconds": None if pre.cached or not getattr(agent, "uses_pretraining", False)
        else pre.seconds,
        "pretrain_cached": pre.cached,
        "fit_seconds": fit_seconds,
        "config": agent.config.to_dict(),
        "pretrain_log_tail": getattr(agent, "pretrain_log", [])[-3:],
        "fit_log_tail": getattr(agent, "fit_log", [])[-3:],
    }


# ---------------------------------------------------------------------- table
def seconds(values) -> str:
    values = [v for v in values if v is not None]
    return f"{np.mean(values):.0f} ± {np.std(values):.0f}" if values else "-"


def print_table(args, overrides: dict, console: Console) -> None:
    results = args.out / "results"
    refs = {s: json.loads((results / f"reference-s{s}.json").read_text())
            for s in args.seeds if (results / f"reference-s{s}.json").is_file()}
    mean_std = basis_fruit.mean_std
    table = Table(title=(
        f"{ENV_ID} {TASK}: {args.demo_transitions} demo transitions, IRL {args.irl_steps} "
        f"gradient steps, iq-learn-online {args.online_env_steps} reward-free env steps"))
    columns = ("agent", "seeds", "return", "normalised", "reward Pearson", "action agreement",
               "picks r/o/g", "pre-train demos", "pre-train s", "fit s")
    for column in columns:
        table.add_column(column, justify="left" if column == "agent" else "right",
                         no_wrap=column in ("agent", "pre-train s", "fit s"))
    expert = [np.mean(r["expert_returns"]) for r in refs.values()]
    rand = [np.mean(r["random_returns"]) for r in refs.values()]
    table.add_row("expert", str(len(refs)), mean_std(expert), "1", "-", "-", "-", "-", "-", "-")
    table.add_row("random", str(len(refs)), mean_std(rand), "0", "-", "-", "-", "-", "-", "-")
    for label in args.agents:
        rows = [json.loads(p.read_text()) for s in args.seeds
                if (p := result_path(args, label, s, overrides)).is_file()]
        if not rows:
            table.add_row(label, "0", *["-"] * (len(columns) - 2))
            continue
        normalised = [
            (r["mean_return"] - np.mean(refs[r["seed"]]["random_returns"]))
            / (np.mean(refs[r["seed"]]["expert_returns"])
               - np.mean(refs[r["seed"]]["random_returns"]))
            for r in rows if r["seed"] in refs
        ]
        pearson = ("n/a" if not rows[0]["has_reward"]
                   else mean_std([r["reward_pearson"] for r in rows]))
        picks = "/".join(f"{np.mean([r['picks'][c] for r in rows]):.1f}" for c in COLOURS)
        demos = rows[0]["pretrain_demo_transitions"]
        table.add_row(
            label, str(len(rows)), mean_std([r["mean_return"] for r in rows]),
            mean_std(normalised), pearson, mean_std([r["action_agreement"] for r in rows]),
            picks, "0" if demos is None else str(demos),
            seconds([r["pretrain_seconds"] for r in rows]),
            seconds([r["fit_seconds"] for r in rows]),
        )
    console.print(table)


def main(argv=None) -> int:
    args = parse_args(argv)
    overrides = basis_fruit.parse_overrides(args.config)
    unknown = set(overrides) - set(VARIANTS)
    if unknown:
        raise SystemExit(f"--config for unknown baseline(s) {sorted(unknown)}; "
                         f"valid: {', '.join(VARIANTS)}")
    console = Console(width=max(Console().width, 160))
    torch.set_num_threads(args.threads)
    if args.table_only:
        print_table(args, overrides, console)
        return 0
    results = args.out / "results"
    console.print(f"[bold]{' '.join(sys.argv)}[/bold]")
    started = time.perf_counter()
    for seed in args.seeds:
        pending = [label for label in args.agents
                   if not result_path(args, label, seed, overrides).is_file()]
        ref = basis_fruit.run_reference(seed, args, results / f"reference-s{seed}.json")
        console.print(
            f"seed {seed}: expert {np.mean(ref['expert_returns']):.2f}, "
            f"random {np.mean(ref['random_returns']):.2f}; to run: {', '.join(pending) or 'none'}"
        )
        if not pending:
            continue
        demos = demonstrations(seed, args.demo_transitions, args.datasets)
        held = basis_fruit.heldout(seed, args.heldout_episodes)
        for label in pending:
            result = run_baseline(label, seed, args, overrides, demos, held, console)
            result["settings"] = settings_key(args, label, overrides)
            result["tag"] = args.tag
            basis_fruit.write_json(result_path(args, label, seed, overrides), result)
            pearson = result["reward_pearson"]
            console.print(
                f"  {label} s{seed}: return {result['mean_return']:.2f}, reward Pearson "
                f"{'n/a' if not result['has_reward'] else round(pearson, 3)}, agreement "
                f"{result['action_agreement']:.3f}, fit {result['fit_seconds']:.0f} s "
                f"(elapsed {time.perf_counter() - started:.0f} s)"
            )
    print_table(args, overrides, console)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
