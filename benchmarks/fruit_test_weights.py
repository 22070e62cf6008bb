"""Why Fruit's test task is not the paper's: each candidate weighting's expert against the
single-colour experts, on that weighting's reward.

    python benchmarks/fruit_test_weights.py          # the paper's 0.8/0.2 and the suite's 0.65/0.35
    python benchmarks/fruit_test_weights.py --weights 0.7,0.3 --episodes 40

For each red/orange weighting (green 0), the planner expert for it (Boltzmann at Fruit's default
temperature) and the planner experts of the pre-training tasks play the same evaluation episodes
of ``basis-bench experts`` (eval stream, ``--seed``); the table gives each one's mean return on the
weighting's reward, the share of red/orange/green fruit the weighting's own expert picks, and the
paired difference between it and the best single-colour expert with its 95% interval. A test task
asks for behaviour of its own only where that difference is clearly above zero. About 15 s per
weighting on one core.

The suite's 0.65/0.35 was chosen on ``--seed 1``, an evaluation stream ``basis-bench experts``
does not use, as the weighting whose expert picks the paper's 80 % red / 20 % orange among those
that clear zero there (0.7/0.3 picks 87/12 and does not: +1.15 [-0.21, +2.52]; 0.65/0.35: 79/20,
+1.99 [+0.85, +3.13]; 0.6/0.4: 70/29, +3.35 [+2.39, +4.31]).
"""

from __future__ import annotations

import argparse

from rich.console import Console
from rich.table import Table

import basis_bench
from basis_bench.demos.collect import collect_episodes
from basis_bench.experts import load_expert
from basis_bench.experts.report import PolicyReturn, paired_difference

ENV_ID = "BasisFruit-v1"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--weights", action="append", help="red,orange (repeatable)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    weightings = [tuple(map(float, w.split(","))) for w in args.weights or ("0.8,0.2", "0.65,0.35")]
    space = basis_bench.task_space(ENV_ID)

    table = Table(title=f"{ENV_ID}: a weighting's expert against the single-colour experts")
    columns = ("red, orange", "own expert", "picks r/o/g %", "best single colour", "difference")
    for column in columns:
        table.add_column(column)
    for red, orange in weightings:
        task = space.task({"name": f"red {red:g}, orange {orange:g}", "weights": [red, orange, 0]})

        def returns(expert_task):
            episodes = collect_episodes(
                ENV_ID,
                task,
                load_expert(ENV_ID, expert_task),
                episodes=args.episodes,
                seed=args.seed,
                kind="eval",
                progress=False,
            )
            return episodes, PolicyReturn(expert_task.name, tuple(e.total_return for e in episodes))

        own_episodes, own = returns(task)
        others = [returns(t)[1] for t in space.train]
        best = max(others, key=lambda r: r.mean)
        picks = sum(e.reward_features.sum(axis=0) for e in own_episodes)
        d = paired_difference(own, best)
        verdict = "clearly better" if d["clearly_better"] else "not clearly better"
        table.add_row(
            f"{red:g}, {orange:g}",
            f"{own.mean:.2f} ± {own.std:.2f}",
            "/".join(f"{100 * p / picks.sum():.0f}" for p in picks),
            f"{best.policy}: {best.mean:.2f} ± {best.std:.2f}",
            f"{d['mean']:+.2f} [{d['ci95'][0]:+.2f}, {d['ci95'][1]:+.2f}] {verdict}",
        )
    Console(width=130).print(table)


if __name__ == "__main__":
    main()
