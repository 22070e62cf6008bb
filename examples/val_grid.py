"""Hyper-parameter candidates run on the validation task, where settings are chosen (never test).

Each candidate is a registered agent with some config fields overridden, importable as
``examples/val_grid.py:NAME`` so that one sweep runs them all on the same references. Run a
stage and print its table (mean over seeds and demonstration counts, then per count)::

    python examples/val_grid.py STAGE [--seeds 3] [--demos 100,10000] [--results DIR] [--workers 1]
                                      [--env BasisFruit-v1]

which is ``basis-bench run --profile quick --envs ENV --task val --demos ... --seeds ... --agent
examples/val_grid.py:NAME ...`` (quick's budgets and evaluation sizes, one worker unless
``--workers`` says otherwise) followed by the table. The driving envs have no quick budgets, so
there quick means the paper budgets with quick's evaluation sizes. ``docs/decisions.md``
records the stages that chose the defaults.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from basis_bench.agents.registry import get_agent_class

HERE = Path(__file__).resolve()


def candidate(agent: str, name: str, overrides: dict) -> type:
    """A subclass of registered ``agent`` whose config defaults to ``overrides``; it shares the
    registered agent's pre-trained states where its overrides leave pre-training alone."""
    base = get_agent_class(agent)

    def _resolve_config(self, config):
        return base._resolve_config(self, {**overrides, **dict(config or {})})

    namespace = {"_resolve_config": _resolve_config, "__module__": __name__, "pretrains_as": base}
    return type(name, (base,), namespace)


def _lr(agent: str, value: float) -> dict:
    """One learning-rate knob per agent (BASIS's w_e rate kept at 10x its psi_e rate)."""
    if agent in ("basis", "basis-no-pretrain", "mt-irl"):  # BASIS's IRL fit
        return {"irl_learning_rate": value, "irl_w_learning_rate": 10 * value}
    if agent == "basis-no-sf":  # its ``learning_rate`` is pre-training's
        return {"irl_learning_rate": value}
    return {"learning_rate": value}


STAGES: dict[str, dict[str, tuple[str, dict]]] = {
    # Learning rates (3 values each, a decade or half a decade apart, today's default among
    # them), IQL's two greedy read-outs, and the settings chosen on the test task.
    "stage1": {
        **{f"BC_LR_{v:.0e}": ("bc", _lr("bc", v)) for v in (3e-4, 3e-3, 3e-2)},
        **{f"BASIS_LR_{v:.0e}": ("basis", _lr("basis", v)) for v in (1e-4, 3e-4, 1e-3)},
        "BASIS_GREEDY": ("basis", {"act_greedy": True}),
        **{f"IQLEARN_LR_{v:.0e}": ("iq-learn", _lr("iq-learn", v)) for v in (1e-4, 3e-4, 1e-3)},
        "IQLEARN_K4": ("iq-learn", {"target_update_interval": 4}),
        **{
            f"IQLEARN_OFFLINE_LR_{v:.0e}": ("iq-learn-offline", _lr("iq-learn-offline", v))
            for v in (1e-4, 3e-4, 1e-3)
        },
        "IQLEARN_OFFLINE_K4": ("iq-learn-offline", {"target_update_interval": 4}),
        **{
            f"IQL_{readout.upper().replace('+', '_')}_LR_{v:.0e}": (
                "iql",
                {**_lr("iql", v), "readout": readout},
            )
            for readout in ("q", "reward+shifted_q")
            for v in (1e-4, 3e-4, 1e-3)
        },
    },
    # stage1 cost ~80 s per reward-inferring cell on the shared machine (5-8x the quiet
    # machine's), so the rest ran as stage2: 2 seeds, 10,000 demonstrations, IQL at 1e-3 and
    # 3e-3 (iql_check.py: 3e-4 leaves Q and r unconverged after 200 steps).
    "stage2": {
        f"IQL_{readout.upper().replace('+', '_')}_LR_{v:.0e}": (
            "iql",
            {**_lr("iql", v), "readout": readout},
        )
        for readout, values in (("q", (1e-3, 3e-3)), ("reward+shifted_q", (1e-3, 3e-3)))
        for v in values
    }
    | {f"IQLEARN_LR_{v:.0e}": ("iq-learn", _lr("iq-learn", v)) for v in (1e-4, 3e-4, 1e-3)}
    | {"IQLEARN_K4": ("iq-learn", {"target_update_interval": 4})}
    | {f"BASIS_LR_{v:.0e}": ("basis", _lr("basis", v)) for v in (3e-4, 1e-3)}
    | {"BASIS_GREEDY": ("basis", {"act_greedy": True})}
    | {
        f"IQLEARN_OFFLINE_LR_{v:.0e}": ("iq-learn-offline", _lr("iq-learn-offline", v))
        for v in (1e-4, 3e-4, 1e-3)
    }
    | {"IQLEARN_OFFLINE_K4": ("iq-learn-offline", {"target_update_interval": 4})},
    # The tops of stage 2's grids one step further, and basis-no-sf at BASIS's old and new
    # rates (it follows BASIS's); as stage 2.
    "stage3": {
        "BASIS_LR_3e_03": ("basis", _lr("basis", 3e-3)),
        "IQL_REWARD_SHIFTED_Q_LR_1e_02": (
            "iql",
            {**_lr("iql", 1e-2), "readout": "reward+shifted_q"},
        ),
        **{f"NOSF_LR_{v:.0e}": ("basis-no-sf", _lr("basis-no-sf", v)) for v in (3e-4, 1e-3)},
    },
    # The IRL rates that followed BASIS's without a grid of their own: mt-irl's and
    # basis-no-pretrain's fit (BASIS's, at 3e-3 / 3e-2 now) half a decade either side, and
    # basis-no-sf's grid one step past its top (1e-3); 10,000 demonstrations, seeds 0-4.
    "stage4": {
        **{f"MTIRL_LR_{v:.0e}": ("mt-irl", _lr("mt-irl", v)) for v in (1e-3, 3e-3, 1e-2)},
        **{
            f"NOPRETRAIN_LR_{v:.0e}": ("basis-no-pretrain", _lr("basis-no-pretrain", v))
            for v in (1e-3, 3e-3, 1e-2)
        },
        **{f"NOSF_LR_{v:.0e}": ("basis-no-sf", _lr("basis-no-sf", v)) for v in (1e-3, 3e-3)},
    },
    # Stage 4's winners at the edges of their grids (mt-irl's lowest, basis-no-sf's highest),
    # one step further; as stage 4.
    "stage5": {
        "MTIRL_LR_3e_04": ("mt-irl", _lr("mt-irl", 3e-4)),
        "NOSF_LR_1e_02": ("basis-no-sf", _lr("basis-no-sf", 1e-2)),
    },
    # The driving envs' IRL rates, which were Fruit's choices: every agent but mt-irl at today's
    # rate and half a decade either side, on Roundabout's val task (``--env
    # BasisRoundabout-v0``; Highway shares the driving defaults), 10,000 demonstrations, seeds
    # 0-2.
    "stage6": {
        f"DRIVING_{label}_LR_{v:.0e}": (agent, _lr(agent, v))
        for label, agent, values in (
            ("BC", "bc", (1e-3, 3e-3, 1e-2)),
            ("BASIS", "basis", (1e-3, 3e-3, 1e-2)),
            ("NOPRETRAIN", "basis-no-pretrain", (1e-3, 3e-3, 1e-2)),
            ("NOSF", "basis-no-sf", (1e-3, 3e-3, 1e-2)),
            ("IQLEARN", "iq-learn", (1e-4, 3e-4, 1e-3)),
            ("IQLEARN_OFFLINE", "iq-learn-offline", (3e-4, 1e-3, 3e-3)),
            ("IQL", "iql", (1e-3, 3e-3, 1e-2)),
        )
        for v in values
    },
    # mt-irl's driving IRL rate, as stage 6 (apart: its pre-training reads 100,000 expert
    # transitions of the pre-training tasks, 2.7 CPU h of demonstrations on Roundabout).
    "stage7": {
        f"DRIVING_MTIRL_LR_{v:.0e}": ("mt-irl", _lr("mt-irl", v)) for v in (3e-4, 1e-3, 3e-3)
    },
    # Stage 6's winners at an edge of their grids, one step further (as stage 5 for Fruit).
    "stage8": {
        "DRIVING_BC_LR_3e_04": ("bc", _lr("bc", 3e-4)),
        "DRIVING_BASIS_LR_3e_04": ("basis", _lr("basis", 3e-4)),
        "DRIVING_NOSF_LR_3e_02": ("basis-no-sf", _lr("basis-no-sf", 3e-2)),
        "DRIVING_IQLEARN_LR_3e_05": ("iq-learn", _lr("iq-learn", 3e-5)),
    },
    # Stage 8's bc won again at the edge: one more step.
    "stage9": {"DRIVING_BC_LR_1e_04": ("bc", _lr("bc", 1e-4))},
    # Stage 7's mt-irl won at the edge of its grid (3e-3): one step further.
    "stage10": {"DRIVING_MTIRL_LR_1e_02": ("mt-irl", _lr("mt-irl", 1e-2))},
}
for _stage in STAGES.values():
    for _name, (_agent, _overrides) in _stage.items():
        _name = _name.replace("-", "_").replace("+", "")
        globals()[_name] = candidate(_agent, _name, _overrides)


def names(stage: str) -> list[str]:
    return [n.replace("-", "_").replace("+", "") for n in STAGES[stage]]


def summarise(folder: Path, stage: str) -> None:
    """Print each candidate's mean imitation and re-optimised value difference."""
    from basis_bench.harness.leaderboard import load_results

    records, problems = load_results(folder, task="val")  # the grid runs on val only
    rows: dict[str, dict[int, list]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if r.get("status") != "ok":
            continue
        name = r["cell"]["agent"].rpartition(":")[2]
        m = r["metrics"]
        rows[name][r["cell"]["n_demos"]].append(
            (m["imitation_value_difference"], m.get("reoptimised_value_difference"))
        )
    counts = sorted({n for per in rows.values() for n in per})
    head = ["candidate", "cells", "imitation VD", "re-optimised VD"]
    head += [f"imit/reopt n={n}" for n in counts]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))

    def fmt(values):
        values = [v for v in values if v is not None]
        return f"{np.mean(values):.2f}" if values else "n/a"

    for name in names(stage):
        per = rows.get(name, {})
        cells = [c for n in counts for c in per.get(n, [])]
        line = [name, str(len(cells)), fmt([c[0] for c in cells]), fmt([c[1] for c in cells])]
        for n in counts:
            line.append(
                f"{fmt([c[0] for c in per.get(n, [])])} / {fmt([c[1] for c in per.get(n, [])])}"
            )
        print("| " + " | ".join(line) + " |")
    for problem in problems:
        print("problem:", problem, file=sys.stderr)


def main(argv=None) -> int:
    from basis_bench.cli import main as cli_main

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stage", choices=sorted(STAGES))
    parser.add_argument("--seeds", default="3")
    parser.add_argument("--demos", default="100,10000")
    parser.add_argument("--results", default="results")
    parser.add_argument("--workers", default="1")
    parser.add_argument("--env", default="BasisFruit-v1", help="the env (quick's: Fruit)")
    parser.add_argument("--summary-only", action="store_true")
    args = parser.parse_args(argv)
    name = f"val-grid-{args.stage}"
    if not args.summary_only:
        run = ["run", "--profile", "quick", "--envs", args.env, "--task", "val"]
        run += ["--demos", args.demos]
        run += ["--seeds", args.seeds, "--results", args.results, "--name", name, "--quiet"]
        run += ["--workers", args.workers, "--no-leaderboard"]
        for n in names(args.stage):
            run += ["--agent", f"{HERE}:{n}"]
        code = cli_main(run)
        if code:
            return code
    summarise(Path(args.results) / name, args.stage)
    return 0


if __name__ == "__main__":
    sys.exit(main())
