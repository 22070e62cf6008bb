"""Runs in sittings and the cost plan: ``run --time-limit`` stops before the limit with no
partial record, says what is left and how to resume, and the same command completes the sweep;
``run --plan`` prints the plan, writes nothing, and its projections add up."""

from __future__ import annotations

import dataclasses
import os
import shlex
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import toy_env
from test_harness import FRUIT, REPO

from basis_bench.budgets import IRL_EARLY_STOPPING
from basis_bench.cli import main
from basis_bench.envs import register_env
from basis_bench.harness.costs import (
    PHASES,
    Plan,
    calibrate,
    check_against_records,
    load_costs,
    plan,
    print_plan,
    stopped_steps,
)
from basis_bench.harness.evaluate import Paths
from basis_bench.harness.preparation import Unit, preparation_units
from basis_bench.harness.records import read_record
from basis_bench.harness.spec import SweepSpec
from basis_bench.harness.sweep import plan_sweep
from basis_bench.harness.validate import validate_folder

DEMOS = "10,20,30,40,50,60,70,80"
posix = pytest.mark.skipif(os.name != "posix", reason="SIGALRM")

SLEEPY_AGENT = """
import time
import numpy as np
from basis_bench.agents import Agent

class Sleepy(Agent):
    name = "sleepy"
    has_reward = False

    def fit(self, problem):
        time.sleep({seconds})

    def act(self, obs, rng):
        return int(rng.integers(3))
"""


def _agent(tmp_path: Path, seconds: float) -> Path:
    path = tmp_path / "sleepy.py"
    path.write_text(textwrap.dedent(SLEEPY_AGENT.format(seconds=seconds)))
    return path


def _argv(agent: Path, results: Path, demos: str, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "basis_bench.cli", "run", "--profile", "smoke",
        "--agent", f"{agent}:Sleepy",
        "--envs", FRUIT, "--seeds", "1", "--demos", demos, "--eval-episodes", "1",
        "--heldout-episodes", "1", "--no-epic", "--irl-steps", "2", "--pretrain-steps", "0",
        "--coverage-episodes", "1", "--results", str(results), "--name", "sit", "--quiet",
        *extra,
    ]  # fmt: skip


@pytest.fixture(scope="module")
def warm(tmp_path_factory) -> Path:
    """A results root whose datasets and ``sit`` references serve both sittings' sweeps, so that
    their cells start at once."""
    from basis_bench.cli import build_parser
    from basis_bench.harness.cli import build_spec
    from basis_bench.harness.sweep import prepare

    root = tmp_path_factory.mktemp("warm")
    argv = _argv(_agent(root, 0), root, DEMOS)
    spec = build_spec(build_parser().parse_args(argv[3:]))[0]
    prepare(spec, Paths(root / "sit", root), spec.cells())
    return root


def _warmed(warm: Path, tmp_path: Path) -> None:
    shutil.copytree(warm / "datasets", tmp_path / "datasets")
    shutil.copytree(warm / "sit" / "references", tmp_path / "sit" / "references")


def _run(argv: list[str]) -> tuple[subprocess.CompletedProcess, float]:
    env = dict(os.environ, PYTHONPATH=str(REPO), COLUMNS="10000")
    start = time.perf_counter()
    done = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    return done, time.perf_counter() - start


def _check_clean_stop(done, seconds: float, limit: float, sweep: Path) -> str:
    out = done.stdout + done.stderr
    assert done.returncode == 3, out
    assert "Traceback" not in out, out
    wall = float(done.stdout.split("wall time ")[1].split(" s")[0])  # from the command's start
    assert wall < limit, f"{wall:.1f} s for a {limit:.0f} s limit"
    assert seconds < limit + 30, f"{seconds:.1f} s for a {limit:.0f} s limit"  # with the imports
    assert not list(sweep.rglob("*.tmp*")), "a partial file was left"
    for path in sweep.rglob("cells/*/*.json"):
        assert read_record(path)["status"] == "ok"
    assert "stopped at the time limit" in out, out
    resume = [line for line in out.splitlines() if line.startswith("resume with: ")]
    assert len(resume) == 1, out
    return resume[0].removeprefix("resume with: ")


@posix
def test_a_time_limit_starts_no_cell_that_would_not_end_and_the_command_resumes(warm, tmp_path):
    """In-process: cells of 2 s or more, more than the limit holds. The printed command (the
    same one) finishes the sweep over further sittings."""
    _warmed(warm, tmp_path)
    argv = _argv(_agent(tmp_path, 2.0), tmp_path, DEMOS, "--time-limit", "15s")
    sweep = tmp_path / "sit"
    done, seconds = _run(argv)
    command = _check_clean_stop(done, seconds, 15, sweep)
    assert command == shlex.join(["basis-bench", *argv[3:]])
    first = len(list(sweep.rglob("cells/*/*.json")))
    assert first < 8, done.stdout  # 8 cells of 2 s at least do not fit in 15 s
    assert "Sleepy on BasisFruit-v1: " in done.stdout
    for _ in range(4):  # further sittings of the same command
        done, _ = _run(argv)
        if done.returncode == 0:
            break
        assert done.returncode == 3, done.stdout + done.stderr
    assert done.returncode == 0, done.stdout + done.stderr
    problems, valid = validate_folder(sweep)[sweep]
    assert not problems and valid == 8


@posix
def test_cells_running_at_the_limit_are_dropped_and_the_pool_ends(warm, tmp_path):
    """--workers 2: a cell of 60 s with nothing measured yet starts, and is dropped at the
    limit: no record, no partial file, the worker gone."""
    _warmed(warm, tmp_path)
    argv = _argv(_agent(tmp_path, 60), tmp_path, "10", "--workers", "2", "--time-limit", "8s")
    done, seconds = _run(argv)
    _check_clean_stop(done, seconds, 8, tmp_path / "sit")
    assert not list((tmp_path / "sit").rglob("cells/*/*.json"))
    assert "Sleepy on BasisFruit-v1: 1 cell(s)" in done.stdout


@pytest.mark.parametrize("value", ["0s", "5x", "90", "2h30", "-5m", "m", ""])
def test_bad_time_limits_exit_2_naming_the_option(value, tmp_path, capsys):
    argv = ["run", "--agents", "bc", "--envs", FRUIT, "--demos", "10", "--seeds", "1"]
    assert main([*argv, "--results", str(tmp_path), f"--time-limit={value}"]) == 2
    out = capsys.readouterr().out
    assert "error: --time-limit" in out and "2h30m" in out, out
    assert "Traceback" not in out
    assert not list(tmp_path.iterdir())


def test_good_time_limits_parse():
    from basis_bench.harness.cli import parse_duration

    assert [parse_duration(t) for t in ("90s", "150m", "2h", "2h30m", "1m5s")] == [
        90,
        9000,
        7200,
        9000,
        65,
    ]


@pytest.fixture(scope="module")
def toy_costs(tmp_path_factory):
    """Unit costs of bc and basis on the toy env, calibrated into a results root."""
    register_env(toy_env.CARD)
    root = tmp_path_factory.mktemp("costs")
    spec = SweepSpec(("bc", "basis"), (toy_env.TOY_ID,), (5, 20), (0, 1), epic=False)
    from rich.console import Console

    calibrate(spec, root, Console(quiet=True))
    return spec, root


def test_the_plan_prints_its_tables_and_writes_nothing(toy_costs, capsys):
    spec, root = toy_costs
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    argv = ["run", "--agents", "bc,basis", "--envs", toy_env.TOY_ID, "--demos", "5,20"]
    assert main([*argv, "--seeds", "2", "--no-epic", "--results", str(root), "--plan"]) == 0
    out = capsys.readouterr().out
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before == [Path("costs.json")]
    for text in ("cells and what is cached", "demonstrations and references", "CPU hours"):
        assert text in out, out
    assert "projected wall time on 1 worker(s)" in out and "no unit costs" not in out


def test_the_plan_projections_are_positive_and_add_up(toy_costs, tmp_path):
    spec, root = toy_costs
    costs = load_costs(root)
    assert costs["machine"]["cpu_count"] == os.cpu_count()
    one = plan(spec, Paths(tmp_path / "sweep", root), costs, workers=1, to_do=spec.cells())
    two = plan(spec, Paths(tmp_path / "sweep", root), costs, workers=2, to_do=spec.cells())
    assert len(one.cells) == len(spec.cells()) == 8
    for phases in one.cells.values():
        assert phases["irl"] > 0 and phases["evaluation"] > 0
    cpu = one.cpu_s()
    assert all(cpu[p] >= 0 for p in PHASES) and cpu["demonstrations"] > 0
    assert cpu["references"] > 0 and cpu["pretraining"] > 0  # basis pre-trains, twice
    cells = sum(sum(p.values()) for p in one.cells.values())
    assert sum(cpu[p] for p in PHASES[2:]) == pytest.approx(cells)
    prepare = cpu["demonstrations"] + cpu["references"]
    assert one.wall_s == pytest.approx(prepare + cells)  # one worker: everything in turn
    # Two workers share the preparation units and the groups alike.
    assert (prepare + cells) / 2 <= two.wall_s < one.wall_s
    assert set(one.units) == {u.cell_id for u in preparation_units(spec, spec.cells())}
    assert sum(one.units.values()) == pytest.approx(prepare)
    assert two.cpu_s() == pytest.approx(cpu)


def test_the_sweeps_jobs_start_longest_first_by_the_plan():
    """Groups of cells and preparation units alike, by their planned seconds; without a plan,
    or between equals, in the given order."""
    from basis_bench.harness.spec import Cell
    from basis_bench.harness.sweep import longest_first

    a, b = Cell("bc", FRUIT, "test", 20, 0), Cell("basis", FRUIT, "test", 20, 0)
    unit = Unit("reference", FRUIT, "test", 0)
    planned = Plan(2, cells={a.cell_id: {"irl": 1.0}, b.cell_id: {"irl": 2.0, "pretraining": 5.0}})
    planned.units[unit.cell_id] = 4.0
    jobs = [[a], [unit], [b]]
    assert longest_first(jobs, planned) == [[b], [unit], [a]]
    assert longest_first(jobs, None) == jobs
    assert longest_first([[a], [Unit("demonstrations", FRUIT, "test", 1, 9)]], planned)[0] == [a]


def test_a_sweep_runs_whole_seeds_in_batches_that_keep_every_worker_busy():
    from basis_bench.harness.spec import Cell, seed_batches

    def cells(agents, seeds):
        return [
            Cell(a, "BasisFruit-v1", "test", n, s) for s in seeds for a in agents for n in (1, 2)
        ]

    many = cells(["basis", "bc", "iql"], range(3))
    assert [{c.seed for c in b} for b in seed_batches(many, 2)] == [{0}, {1}, {2}]
    one = cells(["basis"], range(5))  # one group a seed: two seeds a batch for two workers
    assert [sorted({c.seed for c in b}) for b in seed_batches(one, 2)] == [[0, 1], [2, 3], [4]]
    assert sum(seed_batches(one, 2), []) == one  # every cell once, in order


def test_a_sweep_runs_the_cells_that_read_shared_data_after_every_other_cell():
    """mt-irl reads demonstrations of every pre-training task, which all its seeds share: its
    cells come last, so an empty cache's first sitting lands the other agents' records."""
    from basis_bench.harness.spec import Cell, seed_batches

    spec = SweepSpec(("mt-irl", "bc"), ("BasisFruit-v1",), (1,), (0, 1), epic=False)
    cells = [Cell(a, "BasisFruit-v1", "test", 1, s) for s in range(2) for a in ("mt-irl", "bc")]
    assert spec.needs_shared_data(cells[0]) and not spec.needs_shared_data(cells[1])
    batches = seed_batches(cells, 1, spec.needs_shared_data)
    assert [[(c.agent, c.seed) for c in b] for b in batches] == [
        [("bc", 0)],
        [("bc", 1)],
        [("mt-irl", 0)],
        [("mt-irl", 1)],
    ]
    shared = [u for u in preparation_units(spec, cells) if u.kind == "pretraining-demonstrations"]
    assert shared and not any(
        u.kind == "pretraining-demonstrations" for u in preparation_units(spec, batches[0])
    )


def test_the_pretraining_cost_is_a_fixed_part_plus_the_slope_between_two_lengths():
    from basis_bench.harness.costs import _agent_units

    def record(pretrain_cpu_s, n=32):
        timing = {"pretrain_cpu_s": pretrain_cpu_s, "fit_cpu_s": 5.0, "reoptimise_cpu_s": 2.0}
        timing["cpu_s"] = pretrain_cpu_s + 5.0 + 2.0 + 1.0
        return {
            "timing": timing,
            "cell": {"n_demos": n},
            "budgets": {"irl_gradient_steps": 50},
            "metrics": {"agent_returns": [0.0, 0.0]},
        }

    # 10 s at 8,000 steps, 30 s at 16,000: 2.5 ms a step past a fixed part of -10 s -> 0
    units = _agent_units(record(0.0, 256), record(10.0), 8_000, (16_000, record(30.0)))
    assert units["pretrain_step_s"] == pytest.approx(20.0 / 8_000)
    assert units["pretrain_fixed_s"] == 0.0
    # 10 s at 8,000, 14 s at 16,000: 0.5 ms a step and 6 s fixed; the plan's 300k: 156 s
    units = _agent_units(record(0.0, 256), record(10.0), 8_000, (16_000, record(14.0)))
    assert units["pretrain_fixed_s"] + 300_000 * units["pretrain_step_s"] == pytest.approx(156.0)
    alone = _agent_units(record(0.0, 256), record(10.0), 8_000)  # one length: the mean
    assert (
        alone["pretrain_step_s"] == pytest.approx(10.0 / 8_000) and alone["pretrain_fixed_s"] == 0
    )


def test_the_plan_projects_the_rest_of_a_sweep_from_its_own_records(toy_costs, tmp_path):
    """After a sitting, the cells left are projected from the records it wrote (the median CPU
    seconds per phase at each count), not from the unit costs."""
    from rich.console import Console

    from basis_bench.harness.sweep import run_sweep

    _, root = toy_costs
    spec = SweepSpec(("bc",), (toy_env.TOY_ID,), (5, 20), (0,), epic=False)
    sweep = tmp_path / "sweep"
    run_sweep(spec, sweep, root=root, console=Console(quiet=True), progress=False)
    longer = SweepSpec(("bc",), (toy_env.TOY_ID,), (5, 20), (0, 1), epic=False)
    (sweep / "manifest.json").unlink()  # the same cells under a spec with one more seed
    to_do = [cell for cell, _ in plan_sweep(longer, sweep, check=False)[0]]
    planned = plan(longer, Paths(sweep, root), load_costs(root), to_do=to_do)
    assert planned.measured == [(toy_env.TOY_ID, "bc")]
    assert sorted(planned.cells) == sorted(c.cell_id for c in longer.cells() if c.seed == 1)
    for n in (5, 20):
        record = read_record(next(sweep.rglob(f"cells/*/bc--*n{n}--s0.json")))
        cell = next(c for c in longer.cells() if c.seed == 1 and c.n_demos == n)
        assert planned.cells[cell.cell_id]["irl"] == pytest.approx(record["timing"]["fit_cpu_s"])
    # --plan checks the unit costs on the records: measured against projected, per phase.
    check = check_against_records(spec, Paths(sweep, root), load_costs(root))
    records = [read_record(path) for path in sweep.rglob("cells/*/bc--*.json")]
    assert list(check) == list(PHASES[2:]) and len(records) == 2
    assert check["irl"][0] == pytest.approx(sum(r["timing"]["fit_cpu_s"] for r in records))
    assert check["irl"][1] > 0 and max(check["pretraining"]) < 0.1  # bc does not pre-train
    console = Console(record=True, width=200)
    print_plan(planned, longer, load_costs(root), console, check)
    assert "the unit costs against this sweep's records" in console.export_text()


def test_the_plan_counts_mt_irls_shared_pretraining_datasets_once_per_env(tmp_path):
    """mt-irl's pre-training-task datasets serve every seed: 3 seeds of Fruit need 3 test
    datasets and one set of the 3 pre-training tasks', collected with the first seed."""
    spec = SweepSpec(("mt-irl", "bc"), ("BasisFruit-v1",), (20,), (0, 1, 2), epic=False)
    planned = plan(spec, Paths(tmp_path / "sweep", tmp_path), load_costs(), to_do=spec.cells())
    assert planned.envs["BasisFruit-v1"]["datasets"] == 3 + 3


def _costs_with(agent_units: dict, learner_s: float) -> dict:
    """Unit costs of one agent on Fruit (nothing else measured)."""
    units = {
        "pretrain_step_s": 0.0,
        "pretrain_fixed_s": 0.0,
        "irl_step_s": {"32": 0.01, "256": 0.02},
        "eval_episode_s": 0.1,
        **agent_units,
    }
    env = {"expert_episode_s": 1.0, "expert_episode_steps": 256.0, "random_episode_s": 0.1}
    return {
        "envs": {"BasisFruit-v1": {**env, "learner_episode_s": learner_s}},
        "agents": {"BasisFruit-v1": {"bc": units}},
    }


def test_a_re_optimisation_episode_costs_at_least_the_true_rewards_learner(tmp_path):
    """The calibration's barely trained rewards make a cheap learner; a reward agent's episode
    is planned at the true reward's learner episode at least, and more where it measured more;
    an agent without a reward re-optimises nothing."""
    spec = SweepSpec(("bc",), ("BasisFruit-v1",), (1_000,), (0,), epic=False)
    paths = Paths(tmp_path / "sweep", tmp_path)
    for calibrated, learner, expected in ((0.05, 0.8, 0.8), (1.5, 0.8, 1.5), (0.0, 0.8, 0.0)):
        costs = _costs_with({"reoptimise_episode_s": calibrated}, learner)
        planned = plan(spec, paths, costs, to_do=spec.cells())
        (phases,) = planned.cells.values()
        assert phases["reoptimisation"] == pytest.approx(spec.eval_episodes * expected)


def _stopped_record(root: Path, sweep: str, agent: str, n: int, steps: int, best) -> None:
    from basis_bench.io import atomic_write_json

    rule = dataclasses.asdict(IRL_EARLY_STOPPING)
    record = {
        "status": "ok",
        "cell": {"agent": agent, "env_id": "E", "n_demos": n, "seed": 0, "task": "test"},
        "budgets": {"irl_early_stopping": rule, "irl_gradient_steps": 1_000},
        "budgets_used": {"irl_gradient_steps": steps, "irl_best_step": best},
    }
    atomic_write_json(root / sweep / "cells" / "E" / f"{agent}--n{n}--s{steps}.json", record)


def test_irl_is_planned_at_the_steps_early_stopping_used_in_the_other_sweeps(tmp_path):
    """Early-stopped records of the same agent under the results root give the steps (the
    median, at the nearest count); the sweep's own records, runs to the cap (no best step) and
    a single demonstration episode do not."""
    for steps in (100, 200, 900):
        _stopped_record(tmp_path, "other", "bc", 3_000, steps, best=steps - 100)
    _stopped_record(tmp_path, "other", "bc", 300, 1_000, best=None)  # nothing held out
    _stopped_record(tmp_path, "sweep", "bc", 3_000, 10, best=5)  # the sweep's own
    spec = SweepSpec(("bc",), ("BasisFruit-v1",), (100, 300, 1_000, 10_000), (0,), epic=False)
    paths = Paths(tmp_path / "sweep", tmp_path)
    stopped = stopped_steps(paths)
    assert [sorted(v) for v in stopped.values()] == [[100, 200, 900]]
    costs = _costs_with({"reoptimise_episode_s": 0.0}, 0.0)
    planned = plan(spec, paths, costs, to_do=spec.cells(), stopped=stopped)
    irl = {c.n_demos: planned.cells[c.cell_id]["irl"] for c in spec.cells()}
    cap = spec.budgets_for("BasisFruit-v1").irl_gradient_steps
    assert irl[100] == pytest.approx(cap * (0.01 + 0.01 * 68 / 224))  # under one episode
    assert irl[1_000] == pytest.approx(200 * 0.02)  # 3,000 is the nearest count; flat past 256
    assert irl[10_000] == pytest.approx(200 * 0.02)
    assert irl[300] == pytest.approx(200 * 0.02)
    alone = plan(spec, paths, costs, to_do=spec.cells(), stopped={})
    assert all(alone.cells[c.cell_id]["irl"] == pytest.approx(cap * 0.02) for c in spec.cells()
               if c.n_demos > 256)  # fmt: skip


_SHARING_AGENT = """
from basis_bench.agents.basis import BasisAgent


class Sharing(BasisAgent):
    pretrains_as = BasisAgent
"""


def test_groups_that_share_a_pretrained_state_plan_its_pretraining_once(tmp_path):
    """A val candidate that ``pretrains_as`` BASIS loads the state BASIS's group of the same
    seed writes: one of the two pays the pre-training, so the longest-first order starts the
    other later instead of beside it (it would wait on the state's lock)."""
    (tmp_path / "sharing.py").write_text(_SHARING_AGENT)
    sharing = f"{tmp_path / 'sharing.py'}:Sharing"
    spec = SweepSpec(("basis", sharing), ("BasisFruit-v1",), (20,), (0, 1), epic=False)
    units = {
        "pretrain_step_s": 0.001,
        "pretrain_fixed_s": 1.0,
        "irl_step_s": {"32": 0.01},
        "eval_episode_s": 0.1,
        "reoptimise_episode_s": 0.0,
    }
    costs = _costs_with({}, 0.0)
    costs["agents"]["BasisFruit-v1"] = {"basis": units, sharing: units}
    planned = plan(spec, Paths(tmp_path / "sweep", tmp_path), costs, to_do=spec.cells())
    paying = {c.seed: [] for c in spec.cells()}
    for cell in spec.cells():
        if planned.cells[cell.cell_id]["pretraining"] > 0:
            paying[cell.seed].append(cell.agent)
    assert paying == {0: ["basis"], 1: ["basis"]}
    assert planned.agents[("BasisFruit-v1", sharing)]["pretrain_cached"] == 0  # not on disk
