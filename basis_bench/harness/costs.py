"""The cost plan of a sweep: its cells, what is cached, and the hours each phase will take.

**Unit costs** are measured on the machine by :func:`calibrate` (``basis-bench run ...
--calibrate``): per env, one or two episodes of the expert, of the random policy and of the
re-optimising learner on the true reward; per agent and env, a tiny sweep in a temporary folder
(``CALIBRATION`` budgets, two demonstration counts), whose records' timings give seconds per
pre-training env step, per IRL gradient step at each count, per evaluation and per
re-optimisation episode, and the rest of a cell. They are stored as JSON with the machine and
the date: ``<results>/costs.json`` where a calibration wrote one, else the committed
``basis_bench/harness/costs.json``.

**The plan** (:func:`plan`) multiplies them out for the cells without a valid record; where
the sweep already has ``ok`` records of an agent on an env (an earlier sitting), their measured
CPU seconds per phase (:func:`measured_phases`, the median over seeds at each count) replace
that agent's unit costs:

* demonstrations: each dataset the sweep's preparation collects
  (:func:`~basis_bench.harness.preparation.preparation_units`), whole expert episodes up to its
  size: each (env, task, seed)'s at the largest count, and mt-irl's shared pre-training-task
  datasets once per env;
* references: the expert, random, pre-training experts' and learner's episodes of
  :func:`~basis_bench.harness.data.ensure_reference`;
* pre-training: a fixed part plus env steps x seconds per step, for the first cell of a group
  without a cached state (of the groups that share one state, as val candidates that
  ``pretrains_as`` their agent do, the first only: the sweep then starts the others later, as
  shorter jobs, instead of beside it, waiting on its lock); the calibration pre-trains twice,
  at ``CALIBRATION``'s two lengths (8,000 and 64,000 env steps), and takes the slope between
  the two (updates start late, as BASIS's do, and cost more per update over the first tens of
  thousands of steps, so the mean cost per step of one short pre-training undercounts a long
  one's updates);
* IRL: gradient steps x seconds per step at the cell's demonstration count (interpolated
  between the calibrated counts, flat beyond them). The steps: the budget's cap where early
  stopping cannot stop (no rule, or a single demonstration episode), else the median that the
  agent used at the nearest count in the early-stopped records of the other sweeps under the
  results root (same rule; :func:`stopped_steps`), else the cap;
* re-optimisation and evaluation: episodes x seconds per episode (evaluation holds the reward
  scores and the rest of the cell). An agent's re-optimisation episode is planned at no less
  than the learner's episode on the true reward: the calibration's rewards are barely trained,
  so its learner crashes early on the driving envs and picks few fruits on Fruit (fewer
  re-plans), where a trained reward's learner is taken to drive and pick as the true reward's.

Once a sweep has records, ``--plan`` also prints the unit costs' projection of the cells done
against their measured CPU seconds, phase by phase (:func:`check_against_records`).

The unit costs are CPU seconds (``time.process_time``, every job being single-threaded), yet on
a 2-core VM they rise with the load (a Fruit calibration beside two other jobs measured the
expert's episode 1.9x and BASIS's pre-training step 1.5x those of a calmer one:
``docs/decisions.md``): calibrate on an otherwise idle machine. The sweep runs batch after
batch of seeds, the first batch's preparation units alone, then each batch's groups with the
next batch's units ahead of them, on ``workers`` processes in order (the pool's schedule): the
wall time with a free core per worker is the sum of these calls' makespans
(:mod:`basis_bench.harness.sweep`); at the current load each worker gets :func:`cpu_share` of a
core, and the plan prints that wall time too. CPU hours are the sum. :func:`project_cells`
gives the time limit of :mod:`basis_bench.harness.sweep` each cell's projected seconds, from
measured records of the same agent and env where there are some.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import platform
import tempfile
import time
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from basis_bench.budgets import Budgets
from basis_bench.harness.evaluate import Paths
from basis_bench.harness.preparation import Unit, preparation_units
from basis_bench.harness.records import RecordError, read_json, read_record, record_path
from basis_bench.harness.spec import Cell, SweepSpec, seed_batches
from basis_bench.io import atomic_write_json

__all__ = [
    "CALIBRATION",
    "COSTS_FILE",
    "DEFAULT_COSTS",
    "PHASES",
    "Plan",
    "calibrate",
    "check_against_records",
    "load_costs",
    "cpu_share",
    "plan",
    "print_plan",
    "project_cells",
    "stopped_steps",
]

COSTS_FORMAT = "basis-bench-costs/1"
COSTS_FILE = "costs.json"
DEFAULT_COSTS = Path(__file__).with_name(COSTS_FILE)
"""The committed unit costs (measured on the dev box; see its ``machine``)."""

PHASES = ("demonstrations", "references", "pretraining", "irl", "reoptimisation", "evaluation")

CALIBRATION = {
    "pretrain_env_steps": 8_000,
    "longer_pretrain_env_steps": 64_000,
    "irl_gradient_steps": 50,
    "demos": (32, 256),
}
"""The calibration's tiny sweep: pre-training steps (at most the budget's), IRL steps and the
two demonstration counts whose IRL step costs are interpolated."""


def _machine() -> dict:
    return {
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "load_average_1m": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }


# ---------------------------------------------------------------------- unit costs
def load_costs(root: Path | None = None) -> dict:
    """``<root>/costs.json`` if a calibration wrote one there, else the committed defaults."""
    path = Path(root) / COSTS_FILE if root is not None else None
    if path is not None and path.is_file():
        return read_json(path)
    return read_json(DEFAULT_COSTS) if DEFAULT_COSTS.is_file() else {"envs": {}, "agents": {}}


def _episodes_s(env_id: str, task: str, policy, n: int) -> tuple[float, float]:
    """CPU seconds per episode and steps per episode of ``policy`` (eval stream of seed 0)."""
    from basis_bench.harness.data import rollouts

    start = time.process_time()
    rollout = rollouts(env_id, task, policy, 0, n, share_env=True)
    seconds = (time.process_time() - start) / n
    return seconds, float(np.mean([len(e.actions) for e in rollout.episodes]))


def _env_units(env_id: str, task: str) -> dict:
    from basis_bench.envs import env_spaces
    from basis_bench.experts import load_expert, random_policy
    from basis_bench.reoptimise import reoptimised_policy

    expert_s, steps = _episodes_s(env_id, task, load_expert(env_id, task), 2)
    random_s, _ = _episodes_s(env_id, task, random_policy(int(env_spaces(env_id)[1].n)), 2)
    learner_s, _ = _episodes_s(env_id, task, reoptimised_policy(env_id, true_reward=True), 1)
    return {
        "expert_episode_s": expert_s,
        "expert_episode_steps": steps,
        "random_episode_s": random_s,
        "learner_episode_s": learner_s,
    }


def _calibration_spec(
    spec: SweepSpec, env_id: str, pretrain_steps: int | None = None, agents=None, demos=None
) -> SweepSpec:
    """The tiny sweep of ``env_id`` (``CALIBRATION``'s budgets unless given)."""
    budget = spec.budgets_for(env_id)
    pretrain_steps = pretrain_steps or CALIBRATION["pretrain_env_steps"]
    agents = spec.agents if agents is None else tuple(agents)
    configs = {agent: dict(config) for agent, config in spec.agent_configs.items()}
    configs.setdefault("mt-irl", {})["pretrain_demo_transitions"] = CALIBRATION["demos"][0]
    return dataclasses.replace(
        spec,
        agents=agents,
        envs=(env_id,),
        demos=CALIBRATION["demos"] if demos is None else tuple(demos),
        seeds=(0,),
        budgets={
            env_id: Budgets(
                pretrain_env_steps=min(budget.pretrain_env_steps, pretrain_steps),
                irl_env_steps=min(budget.irl_env_steps, 1_000),
                irl_gradient_steps=CALIBRATION["irl_gradient_steps"],
            )
        },
        eval_episodes=2,
        heldout_episodes=1,
        coverage_episodes=1,
        coverage_sources=("expert/test" if spec.task == "test" else "expert/val", "random"),
        prior_tasks=("train/0",),
        epic_transitions=128,
        reference_reoptimise=("constant",),
        agent_configs={a: c for a, c in configs.items() if a in agents},
        profile="calibration",
    )


def _agent_units(record: dict, small: dict, steps: int, longer=None) -> dict:
    """Unit costs of one agent from its two calibration records (``record``: the larger count,
    pre-trained state cached; ``small``: the first, which pre-trained). ``longer``: ``(steps,
    record)`` of a second pre-training, ``steps`` longer: pre-training costs ``pretrain_fixed_s
    + env steps x pretrain_step_s``, the slope between the two (updates start late, so the cost
    per step of a short pre-training is below that of a long one); without it, the mean."""
    pretrain_s = _cpu(small["timing"], "pretrain")
    step_s, fixed_s = (pretrain_s / steps if steps else 0.0), 0.0
    if longer is not None and longer[0] > steps:
        step_s = max(_cpu(longer[1]["timing"], "pretrain") - pretrain_s, 0.0) / (longer[0] - steps)
        fixed_s = max(pretrain_s - step_s * steps, 0.0)
    gradient_steps = small["budgets"]["irl_gradient_steps"]
    units = {
        "pretrain_step_s": step_s,
        "pretrain_fixed_s": fixed_s,
        "irl_step_s": {},
        "eval_episode_s": 0.0,
        "reoptimise_episode_s": 0.0,
    }
    for rec in (small, record):
        units["irl_step_s"][str(rec["cell"]["n_demos"])] = (
            _cpu(rec["timing"], "fit") / gradient_steps
        )
    t, episodes = record["timing"], len(record["metrics"]["agent_returns"])
    reoptimise = _cpu(t, "reoptimise")
    rest = _cpu(t, "") - _cpu(t, "pretrain") - _cpu(t, "fit") - reoptimise
    units["eval_episode_s"] = rest / episodes
    units["reoptimise_episode_s"] = reoptimise / episodes
    return units


def _cpu(timing: dict, phase: str) -> float:
    """A record's CPU seconds of ``phase`` (``""``: the cell), else its wall seconds."""
    prefix = f"{phase}_" if phase else ""
    wall = timing.get(f"{prefix}s", timing.get("wall_s", 0.0) if not phase else 0.0)
    return float(timing.get(f"{prefix}cpu_s", wall))


def calibrate(spec: SweepSpec, root: Path, console: Console) -> Path:
    """Measure the unit costs of ``spec``'s agents and envs (a tiny sweep per env in a temporary
    folder) and merge them into ``<root>/costs.json``; returns its path."""
    from basis_bench.harness.sweep import run_sweep

    costs = load_costs(root)
    costs = {"envs": dict(costs.get("envs", {})), "agents": dict(costs.get("agents", {}))}
    quiet = Console(file=io.StringIO())
    for env_id in spec.envs:
        with console.status(f"calibrating {env_id}: expert, random and learner episodes"):
            env = costs["envs"][env_id] = _env_units(env_id, spec.task)
            env["measured"] = datetime.now(UTC).isoformat(timespec="seconds")  # this env's date
        tiny = _calibration_spec(spec, env_id)
        with tempfile.TemporaryDirectory() as tmp, console.status(f"calibrating {env_id} cells"):
            run_sweep(tiny, Path(tmp) / "sweep", root=tmp, console=quiet, progress=False)
            agents = costs["agents"].setdefault(env_id, {})
            steps = tiny.budgets_for(env_id).pretrain_env_steps
            records = {
                agent: [
                    read_record(
                        record_path(Path(tmp) / "sweep", Cell(agent, env_id, spec.task, n, 0))
                    )
                    for n in tiny.demos
                ]
                for agent in tiny.agents
            }
            pretrained = [
                a for a, (small, _) in records.items() if _cpu(small["timing"], "pretrain") > 0
            ]
            longer_steps = min(
                CALIBRATION["longer_pretrain_env_steps"],
                spec.budgets_for(env_id).pretrain_env_steps,
            )
            longer = {}
            if pretrained and longer_steps > steps:
                again = _calibration_spec(
                    spec, env_id, longer_steps, agents=pretrained, demos=tiny.demos[:1]
                )
                run_sweep(again, Path(tmp) / "longer", root=tmp, console=quiet, progress=False)
                for agent in pretrained:
                    cell = Cell(agent, env_id, spec.task, tiny.demos[0], 0)
                    record = read_record(record_path(Path(tmp) / "longer", cell))
                    if record["status"] == "ok":
                        longer[agent] = (longer_steps, record)
            for agent, (small, large) in records.items():
                if small["status"] == "ok" and large["status"] == "ok":
                    agents[agent] = _agent_units(large, small, steps, longer.get(agent))
                else:
                    console.print(f"[yellow]note:[/yellow] {agent} failed its calibration cell")
    costs.update(
        format=COSTS_FORMAT,
        machine=_machine(),
        measured=datetime.now(UTC).isoformat(timespec="seconds"),
        calibration={**CALIBRATION, "demos": list(CALIBRATION["demos"])},
    )
    path = Path(root) / COSTS_FILE
    atomic_write_json(path, costs)
    return path


# ---------------------------------------------------------------------- the plan
def _irl_step_s(points: dict, n: int) -> float:
    """Seconds per IRL step at ``n`` demonstrations: linear between the calibrated counts."""
    counts = sorted(int(k) for k in points)
    values = [points[str(k)] for k in counts]
    return float(np.interp(n, counts, values))


def stopped_steps(paths: Paths) -> dict[tuple, list[int]]:
    """``(agent, count, rule) -> [IRL steps used]`` of the early-stopped ``ok`` records of the
    other sweeps under the results root (``rule``: the early-stopping settings, as JSON)."""
    out: dict[tuple, list[int]] = defaultdict(list)
    for path in sorted(paths.root.glob("*/cells/*/*.json")):
        if path.parents[2] == paths.sweep_dir:
            continue
        try:
            record = read_json(path)
            used, cell = record.get("budgets_used") or {}, record["cell"]
            if record.get("status") != "ok" or used.get("irl_best_step") is None:
                continue
            rule = json.dumps(record["budgets"]["irl_early_stopping"], sort_keys=True)
            out[(cell["agent"], int(cell["n_demos"]), rule)].append(int(used["irl_gradient_steps"]))
        except (RecordError, OSError, KeyError, TypeError, ValueError):
            continue
    return out


def _irl_steps(
    budget: Budgets, agent: str, n: int, episode_steps: float | None, stopped: dict
) -> int:
    """The IRL gradient steps a cell is planned at (see the module docstring)."""
    cap = budget.irl_gradient_steps or 1_000
    rule = budget.irl_early_stopping
    if rule is None or episode_steps is None or n <= episode_steps:
        return cap  # no rule, or a single episode: nothing is held out
    key = json.dumps(dataclasses.asdict(rule), sort_keys=True)
    counts = [count for a, count, r in stopped if (a, r) == (agent, key)]
    if not counts:
        return cap
    nearest = min(counts, key=lambda c: abs(math.log(c) - math.log(n)))
    return min(cap, int(np.median(stopped[(agent, nearest, key)])))


@dataclasses.dataclass
class Plan:
    """Seconds per phase: ``envs[env]`` (demonstrations, references) and ``agents[(env, agent)]``
    (pre-training, IRL, re-optimisation, evaluation), with the counts the table shows."""

    workers: int
    envs: dict = dataclasses.field(default_factory=dict)
    agents: dict = dataclasses.field(default_factory=dict)
    cells: dict = dataclasses.field(default_factory=dict)
    """Cell id -> its seconds per phase (the cells to do)."""
    units: dict = dataclasses.field(default_factory=dict)
    """Preparation unit name -> its seconds (0 where its files are current)."""
    wall_s: float = 0.0
    """With a free core per worker (the unit costs are CPU seconds)."""
    share: float = 1.0
    """The share of a core each worker gets at the load when planned (see :func:`cpu_share`)."""
    missing: list = dataclasses.field(default_factory=list)
    """(env, agent) pairs without unit costs: counted as 0 s."""
    measured: list = dataclasses.field(default_factory=list)
    """(env, agent) pairs projected from the sweep's own records instead of the unit costs."""

    @property
    def loaded_wall_s(self) -> float:
        """The wall time at the load when planned."""
        return self.wall_s / self.share

    def cpu_s(self) -> dict[str, float]:
        out = dict.fromkeys(PHASES, 0.0)
        for row in [*self.envs.values(), *self.agents.values()]:
            for phase in PHASES:
                out[phase] += row.get(phase, 0.0)
        return out


def cpu_share(workers: int) -> float:
    """The share of a core each of ``workers`` new processes would get now: 1 while the cores
    outnumber the 1-minute load average plus ``workers``, else cores / (load + workers)."""
    cores = os.cpu_count() or 1
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    return min(1.0, cores / max(load + workers, 1e-9))


def _dataset_has(dataset_id: str, root: Path, transitions: int) -> bool:
    from basis_bench.demos import dataset_record

    try:
        return int(dataset_record(dataset_id, root=root)["transitions"]) >= transitions
    except Exception:  # missing or unreadable: collected
        return False


def _reference_cached(sweep_dir: Path, env_id: str, task: str, seed: int, settings) -> bool:
    path = Path(sweep_dir) / "references" / f"{env_id}--{task.replace('/', '-')}--s{seed}.json"
    try:
        return read_json(path).get("settings") == settings
    except Exception:  # missing or unreadable: computed
        return False


def _reference_episodes(spec: SweepSpec, env_id: str) -> tuple[int, int, int]:
    """(expert, random, learner) episodes of one reference (see ``ensure_reference``)."""
    settings = spec.reference_settings(env_id, spec.task)
    n_eval, n_held = settings["eval_episodes"], settings["heldout_episodes"]
    n_cov, sources = settings["coverage"]["episodes_per_source"], settings["coverage"]["sources"]
    experts = [s for s in sources if s.startswith("expert/")]
    expert = max(n_held, n_eval, n_cov)
    priors = settings["prior_tasks"]
    expert += sum(
        max(n_eval if t in priors else 0, n_cov if f"expert/{t}" in experts else 0)
        for t in _train_names(env_id)
    )
    random = max(n_eval, n_cov if "random" in sources else 0)
    rows = [r for r in settings["reference_reoptimise"] if r != "true"]
    return expert, random, n_eval * (1 + len(rows))


def _train_names(env_id: str) -> list[str]:
    from basis_bench.envs import task_space

    return [t.name for t in task_space(env_id).train]


def _pretrain_path(spec: SweepSpec, paths: Paths, agent: str, env_id: str, seed: int):
    """Where the group's pre-trained state is cached (groups of agents that ``pretrains_as``
    one class share it), or ``None`` for an agent that cannot say (it pre-trains)."""
    from basis_bench.agents import make_pretraining_suite
    from basis_bench.agents.cache import cache_path
    from basis_bench.harness.agents import resolve_agent

    try:
        instance = resolve_agent(agent)(
            env_id, seed, dict(spec.agent_configs.get(agent, {})) or None
        )
        suite = make_pretraining_suite(env_id, spec.budgets_for(env_id).pretrain_env_steps, seed)
        return cache_path(instance, suite, paths.cache)
    except Exception:
        return None


def plan(
    spec: SweepSpec, paths: Paths, costs: dict, workers: int = 1, *, to_do, stopped=None
) -> Plan:
    """The plan of ``to_do``, the cells of ``spec`` to run under ``paths.sweep_dir`` (those
    without a valid record: :func:`~basis_bench.harness.sweep.plan_sweep`); ``stopped``: the
    IRL steps of :func:`stopped_steps` (default: those under ``paths.root``)."""
    from basis_bench.demos import default_dataset_id
    from basis_bench.harness.data import demo_dataset_id, expert_description

    result = Plan(workers, share=cpu_share(workers))
    all_cells = spec.cells()
    for env_id in spec.envs:
        result.envs[env_id] = {
            "datasets": 0,
            "datasets_cached": 0,
            "refs": 0,
            "refs_cached": 0,
            "demonstrations": 0.0,
            "references": 0.0,
        }
        for agent in spec.agents:
            result.agents[(env_id, agent)] = {
                "cells": sum(c.env_id == env_id and c.agent == agent for c in all_cells),
                "to_do": 0,
                "pretrain_cached": 0,
                **dict.fromkeys(PHASES[2:], 0.0),
            }
    groups: dict[tuple, list[Cell]] = defaultdict(list)
    for cell in to_do:
        groups[cell.group].append(cell)
    measured = measured_phases(spec, paths)
    result.measured = sorted({(e, a) for a, e, _ in measured})
    stopped = stopped_steps(paths) if stopped is None else stopped
    pretraining: set[Path] = set()  # states a group before this one pre-trains
    for (agent, env_id, _task, seed), cells in groups.items():
        row = result.agents[(env_id, agent)]
        units = costs.get("agents", {}).get(env_id, {}).get(agent)
        if (env_id, agent) in result.measured:
            units = {}  # this sweep's own records of the agent replace the unit costs
        state = _pretrain_path(spec, paths, agent, env_id, seed)
        on_disk = state is not None and state.is_file()
        cached = on_disk or state in pretraining  # the second loads the first one's state
        if state is not None and not cached:
            pretraining.add(state)
        row["to_do"] += len(cells)
        row["pretrain_cached"] += int(on_disk)
        if units is None:
            result.missing.append((env_id, agent))
        budget = spec.budgets_for(env_id)
        for index, cell in enumerate(sorted(cells, key=lambda c: c.n_demos)):
            phases = dict.fromkeys(PHASES[2:], 0.0)
            if (env_id, agent) in result.measured:
                mine = measured.get((agent, env_id, cell.n_demos)) or _nearest(
                    measured, agent, env_id, cell.n_demos
                )
                phases.update({k: v for k, v in mine.items() if k != "pretraining"})
                if index == 0 and not cached:
                    phases["pretraining"] = max(
                        m["pretraining"]
                        for (a, e, _), m in measured.items()
                        if (a, e) == (agent, env_id)
                    )
            elif units is not None:
                if index == 0 and not cached:
                    phases["pretraining"] = units.get("pretrain_fixed_s", 0.0) + (
                        budget.pretrain_env_steps * units["pretrain_step_s"]
                    )
                episode_steps = costs.get("envs", {}).get(env_id, {}).get("expert_episode_steps")
                steps = _irl_steps(budget, agent, cell.n_demos, episode_steps, stopped)
                phases["irl"] = steps * _irl_step_s(units["irl_step_s"], cell.n_demos)
                reoptimise_s = units["reoptimise_episode_s"]
                if reoptimise_s > 0:  # at least the true reward's learner (module docstring)
                    reoptimise_s = max(reoptimise_s, _learner_episode_s(costs, env_id))
                phases["reoptimisation"] = spec.eval_episodes * reoptimise_s
                phases["evaluation"] = spec.eval_episodes * units["eval_episode_s"]
            result.cells[cell.cell_id] = phases
            for phase, seconds in phases.items():
                row[phase] += seconds
    # Preparation: the sweep's units (datasets, references), each once, costed by kind.
    unit_s: dict[Unit, float] = {}
    for unit in preparation_units(spec, to_do):
        row, env = result.envs[unit.env_id], costs.get("envs", {}).get(unit.env_id)
        seconds = 0.0
        if unit.kind == "reference":
            row["refs"] += 1
            settings = spec.reference_settings(unit.env_id, unit.task)
            if _reference_cached(paths.sweep_dir, unit.env_id, unit.task, unit.seed, settings):
                row["refs_cached"] += 1
            elif env:
                expert, random, learner = _reference_episodes(spec, unit.env_id)
                seconds = (
                    expert * env["expert_episode_s"]
                    + random * env["random_episode_s"]
                    + learner * env["learner_episode_s"]
                )
                row["references"] += seconds
        else:
            row["datasets"] += 1
            if unit.kind == "demonstrations":
                dataset_id = demo_dataset_id(unit.env_id, unit.task, unit.seed)
            else:
                description = expert_description(unit.env_id)
                dataset_id = default_dataset_id(unit.env_id, unit.task, description, unit.seed)
            if _dataset_has(dataset_id, paths.datasets, unit.transitions):
                row["datasets_cached"] += 1
            elif env:
                episodes = math.ceil(unit.transitions / env["expert_episode_steps"])
                seconds = episodes * env["expert_episode_s"]
                row["demonstrations"] += seconds
        unit_s[unit] = result.units[unit.cell_id] = seconds
    # The sweep's schedule (seed_batches): the first batch's units, then each batch's groups
    # with the next batch's units ahead of them (a unit prepared already is current by then).
    batches = seed_batches(sorted(to_do, key=all_cells.index), workers, spec.needs_shared_data)
    prepared: set[Unit] = set()

    def units_of(batch: list[Cell]) -> list[float]:
        units = [u for u in preparation_units(spec, batch) if u not in prepared]
        prepared.update(units)
        return [unit_s[u] for u in units]

    # Each call's jobs start longest first, as the sweep starts them (sweep.longest_first).
    result.wall_s = _makespan(sorted(units_of(batches[0]), reverse=True), workers) if batches else 0
    for index, batch in enumerate(batches):
        group_s = [
            sum(sum(result.cells[c.cell_id].values()) for c in groups[g])
            for g in dict.fromkeys(c.group for c in batch)
        ]
        ahead = units_of(batches[index + 1]) if index + 1 < len(batches) else []
        result.wall_s += _makespan(sorted(ahead + group_s, reverse=True), workers)
    return result


def _learner_episode_s(costs: dict, env_id: str) -> float:
    """CPU seconds of one episode of the re-optimising learner on ``env_id``'s true reward."""
    return float(costs.get("envs", {}).get(env_id, {}).get("learner_episode_s", 0.0))


def check_against_records(spec: SweepSpec, paths: Paths, costs: dict) -> dict | None:
    """The unit costs checked on the sweep's ``ok`` records: ``{phase: (measured, projected)}``
    CPU seconds of the cells done (pre-training, IRL, re-optimisation, evaluation), the
    projection made as if nothing were cached or measured (the other sweeps' IRL steps under
    the results root still count); ``None`` without records."""
    done = list(_ok_records(spec, paths))
    if not done:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        bare = Paths(Path(tmp) / "sweep", tmp)  # nothing cached, no records
        projected = plan(
            spec, bare, costs, to_do=[c for c, _ in done], stopped=stopped_steps(paths)
        )
    measured = _measured_cell_phases(record for _, record in done)
    return {
        phase: (
            sum(m[phase] for m in measured),
            sum(projected.cells[cell.cell_id][phase] for cell, _ in done),
        )
        for phase in PHASES[2:]
    }


def _measured_cell_phases(records) -> list[dict[str, float]]:
    """Each record's CPU seconds per cell phase (pre-training: 0 where the state was cached)."""
    out = []
    for record in records:
        t = record.get("timing", {})
        pretrain, fit, reoptimise = (_cpu(t, p) for p in ("pretrain", "fit", "reoptimise"))
        if t.get("pretrain_cached"):  # loading a cached state is evaluation's, not training
            pretrain = 0.0
        out.append(
            {
                "pretraining": pretrain,
                "irl": fit,
                "reoptimisation": reoptimise,
                "evaluation": max(_cpu(t, "") - pretrain - fit - reoptimise, 0.0),
            }
        )
    return out


def _ok_records(spec: SweepSpec, paths: Paths):
    """``(cell, record)`` of each of the sweep's cells with a readable ``ok`` record."""
    for cell in spec.cells():
        try:
            record = read_record(record_path(paths.sweep_dir, cell))
        except (RecordError, OSError):
            continue
        if record.get("status") == "ok":
            yield cell, record


def measured_phases(spec: SweepSpec, paths: Paths) -> dict[tuple, dict[str, float]]:
    """``(agent, env, count) -> CPU seconds per phase``, the median over the sweep's ``ok``
    records of that cell's seeds (pre-training: the records that pre-trained, else 0)."""
    per_cell: dict[tuple, list[dict]] = defaultdict(list)
    done = list(_ok_records(spec, paths))
    for (cell, _), phases in zip(done, _measured_cell_phases(r for _, r in done)):
        per_cell[(cell.agent, cell.env_id, cell.n_demos)].append(phases)
    out = {}
    for key, phases in per_cell.items():
        trained = [p["pretraining"] for p in phases if p["pretraining"] > 0]
        out[key] = {k: float(np.median([p[k] for p in phases])) for k in PHASES[2:]}
        out[key]["pretraining"] = float(np.median(trained)) if trained else 0.0
    return out


def _nearest(measured: dict, agent: str, env_id: str, n: int) -> dict[str, float]:
    """The measured phases of ``agent`` on ``env_id`` at the count nearest ``n`` (log scale)."""
    counts = [k[2] for k in measured if k[:2] == (agent, env_id)]
    best = min(counts, key=lambda c: abs(math.log(c) - math.log(n)))
    return measured[(agent, env_id, best)]


def _makespan(seconds: list[float], workers: int) -> float:
    """When the last of ``seconds`` jobs ends, each started in order on the first free worker."""
    free = [0.0] * workers
    for s in seconds:
        k = int(np.argmin(free))
        free[k] += s
    return max(free, default=0.0)


def _hours(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def print_plan(
    result: Plan, spec: SweepSpec, costs: dict, console: Console, check: dict | None = None
) -> None:
    """The plan's tables: per env and agent, then per phase; with ``check``
    (:func:`check_against_records`), the unit costs against the sweep's records."""
    table = Table(title="cells and what is cached", title_justify="left")
    for column in ("env", "agent", "cells", "to do", "pre-trained cached", *PHASES[2:]):
        table.add_column(column, justify="left" if column in ("env", "agent") else "right")
    for (env_id, agent), row in result.agents.items():
        table.add_row(
            env_id,
            agent,
            str(row["cells"]),
            str(row["to_do"]),
            str(row["pretrain_cached"]),
            *(_hours(row[p]) for p in PHASES[2:]),
        )
    console.print(table)
    envs = Table(title="demonstrations and references", title_justify="left")
    for column in ("env", "datasets (cached)", "references (cached)", *PHASES[:2]):
        envs.add_column(column, justify="left" if column == "env" else "right")
    for env_id, row in result.envs.items():
        envs.add_row(
            env_id,
            f"{row['datasets']} ({row['datasets_cached']})",
            f"{row['refs']} ({row['refs_cached']})",
            _hours(row["demonstrations"]),
            _hours(row["references"]),
        )
    console.print(envs)
    cpu = result.cpu_s()
    total = sum(cpu.values())
    phases = Table(title=f"projection on {result.workers} worker(s)", title_justify="left")
    for column in ("phase", "CPU hours", "share"):
        phases.add_column(column, justify="left" if column == "phase" else "right")
    for phase in PHASES:
        share = cpu[phase] / total if total else 0.0
        phases.add_row(phase, f"{cpu[phase] / 3600:.3f}", f"{share:.0%}")
    phases.add_row("total", f"{total / 3600:.3f}", "100%", style="bold")
    console.print(phases)
    machine = costs.get("machine", {})
    console.print(
        f"projected wall time on {result.workers} worker(s): [bold]{_hours(result.wall_s)}"
        f"[/bold] ({result.wall_s / 3600:.2f} h) with a free core per worker; at the current "
        f"load ({result.share:.0%} of a core per worker): {_hours(result.loaded_wall_s)} "
        "(batch by batch: its groups beside the next batch's datasets and references)"
    )
    console.print(
        f"unit costs: CPU seconds measured {costs.get('measured', '?')} on "
        f"{machine.get('cpu_count', '?')} cores ({machine.get('processor', '?')})"
    )
    if result.measured:
        names = ", ".join(f"{agent} on {env}" for env, agent in result.measured)
        console.print(
            f"projected from this sweep's own records (median CPU seconds per phase): {names}"
        )
    if check:
        _print_check(check, console)
    if result.missing:
        names = ", ".join(f"{agent} on {env}" for env, agent in sorted(set(result.missing)))
        console.print(
            f"[yellow]note:[/yellow] no unit costs for {names}: counted as 0 s "
            "(measure them with --calibrate)"
        )


def _print_check(check: dict, console: Console) -> None:
    table = Table(
        title="the unit costs against this sweep's records (the cells done, CPU hours)",
        title_justify="left",
    )
    for column in ("phase", "measured", "unit costs' projection", "projection / measured"):
        table.add_column(column, justify="left" if column == "phase" else "right")
    rows = [*check.items(), ("total", tuple(map(sum, zip(*check.values()))))]
    for phase, (measured, projected) in rows:
        ratio = f"{projected / measured:.2f}" if measured > 0 else "-"
        table.add_row(phase, f"{measured / 3600:.3f}", f"{projected / 3600:.3f}", ratio)
    console.print(table)


# ---------------------------------------------------------------------- the time limit
def plan_cells(spec: SweepSpec, paths: Paths, cells: list[Cell], workers: int = 1) -> Plan:
    """The plan of ``cells`` under ``paths`` with its unit costs (:func:`load_costs`): what the
    sweep orders its jobs by."""
    return plan(spec, paths, load_costs(paths.root), workers, to_do=cells)


def project_cells(spec: SweepSpec, paths: Paths, cells: list[Cell]) -> dict[str, float]:
    """Projected seconds of each of ``cells``: from the valid records of the same agent and env
    under the sweep (the longest cell without pre-training, plus the longest pre-training where
    the cell pre-trains), else from the plan; a cell with neither is left out."""
    measured: dict[tuple, list[float]] = defaultdict(lambda: [0.0, 0.0, 0])
    for cell, record in _ok_records(spec, paths):
        timing, m = record.get("timing", {}), measured[(cell.agent, cell.env_id)]
        pretrain = 0.0 if timing.get("pretrain_cached") else timing.get("pretrain_s", 0.0)
        m[0] = max(m[0], timing.get("wall_s", 0.0) - timing.get("pretrain_s", 0.0))
        m[1] = max(m[1], pretrain)
        m[2] += 1
    planned = plan_cells(spec, paths, cells)
    out = {}
    for cell in cells:
        phases = planned.cells.get(cell.cell_id, {})
        m = measured.get((cell.agent, cell.env_id))
        if m is not None and m[2]:
            out[cell.cell_id] = m[0] + (m[1] if phases.get("pretraining", 0.0) > 0 else 0.0)
        elif (cell.env_id, cell.agent) not in planned.missing:
            out[cell.cell_id] = sum(phases.values()) / planned.share
    return out
