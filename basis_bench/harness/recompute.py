"""``basis-bench validate --recompute [K]``: rerun cells of a results folder and compare.

Runs are deterministic (same code, same seeds: the same numbers), so a record whose cell,
rerun, gives other numbers was not produced by that code. For ``K`` randomly chosen ``ok``
cells (all of them without ``K``) this:

1. copies the results root's ``datasets/`` into a temporary folder and checks that each chosen
   cell's dataset has the ``data_sha256`` its record names (a missing dataset is collected
   again, and its checksum compared after the run);
2. recomputes the cell's reference (expert, random, copy-the-prior and ceiling rows, coverage
   set, reference reward rows) and the cell itself there, with the harness's own runner
   (:func:`~basis_bench.harness.sweep.prepare` and :func:`~basis_bench.harness.sweep.run_group`)
   and an empty cache: the pre-trained states of the submission are not used;
3. compares every metric, the reference rows, the dataset, the agent and the budgets used with
   the record, numbers to :data:`~basis_bench.harness.consistency.REL_TOL` relative (float
   printing), and names the cell and the field of each difference.

Bit-identical numbers need the same kind of CPU too: the same code and seed trained to other
floats on another CPU (``docs/decisions.md``, 2026-12-23), so a difference says which CPU each
side ran on (``provenance.cpu``: model and torch's CPU capability, recorded since 2026-12-23).

It runs the agents' code (the installed agent of each record's ``agent.spec``): use it on
agents you trust. Nothing is written under the results folder. Timing, dates, provenance and
whether the pre-training was cached differ between runs by nature and are not compared.
"""

from __future__ import annotations

import random
import secrets
import shutil
import tempfile
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console
from rich.markup import escape

from basis_bench.harness.consistency import close
from basis_bench.harness.evaluate import Paths
from basis_bench.harness.spec import Cell, SweepSpec
from basis_bench.io import json_ready
from basis_bench.progress import progress_bar

__all__ = ["Candidate", "RecomputeResult", "choose", "recompute"]

MAX_DIFFERENCES = 5
"""Differences named per cell (the count of the others follows)."""


@dataclass(frozen=True)
class Candidate:
    """A valid ``ok`` record of a sweep, with the sweep's spec."""

    sweep_dir: Path
    spec: SweepSpec
    cell: Cell
    record: dict


@dataclass
class RecomputeResult:
    seed: int
    checked: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def choose(candidates: list[Candidate], count: int | None, seed: int) -> list[Candidate]:
    """``count`` candidates drawn with ``random.Random(seed)`` (all for ``None``), in order."""
    ordered = sorted(candidates, key=lambda c: (str(c.sweep_dir), c.cell.cell_id))
    if count is None or count >= len(ordered):
        return ordered
    picked = random.Random(seed).sample(range(len(ordered)), count)
    return [ordered[i] for i in sorted(picked)]


def recompute(
    candidates: list[Candidate],
    count: int | None = None,
    seed: int | None = None,
    *,
    console: Console | None = None,
    progress: bool = True,
) -> RecomputeResult:
    """Rerun ``count`` of ``candidates`` (see the module docstring); ``seed`` picks them (a
    fresh one when ``None``, reported in the result so that the choice can be repeated)."""
    console = console or Console()
    seed = secrets.randbelow(2**31) if seed is None else seed
    result = RecomputeResult(seed)
    by_sweep: dict[Path, list[Candidate]] = defaultdict(list)
    for candidate in choose(candidates, count, seed):
        by_sweep[candidate.sweep_dir].append(candidate)
    total = sum(len(v) for v in by_sweep.values())
    with (
        tempfile.TemporaryDirectory(prefix="basis-bench-recompute-") as tmp,
        progress_bar(enabled=progress, console=console) as bar,
    ):
        task = bar.add_task("recomputing (cells)", total=total)
        for i, (sweep_dir, chosen) in enumerate(sorted(by_sweep.items())):
            paths = Paths(Path(tmp) / str(i) / sweep_dir.name, Path(tmp) / str(i))
            _copy_datasets(sweep_dir.parent / "datasets", paths.datasets)
            for candidate in chosen:
                bar.update(task, description=f"recomputing {escape(candidate.cell.cell_id)}")
                problem = _dataset_problem(candidate, paths)
                if problem is None:
                    problem = _rerun(candidate, paths, lambda s: bar.update(task, description=s))
                result.checked.append(candidate.cell.cell_id)
                if problem:
                    result.problems.append(problem)
                bar.advance(task)
        bar.update(task, description="recomputed (cells)")
    return result


def _copy_datasets(source: Path, target: Path) -> None:
    """A private copy of the submitted datasets (a rerun may replace one; the original stays)."""
    if source.is_dir():
        shutil.copytree(source, target, symlinks=False)


def _dataset_problem(candidate: Candidate, paths: Paths) -> str | None:
    """A problem when the copied dataset of the cell is not the one its record names."""
    from basis_bench.demos import DatasetError, dataset_record

    dataset = candidate.record["dataset"]
    try:
        stored = dataset_record(dataset["dataset_id"], root=paths.datasets)
    except DatasetError:  # not there (collected again by the rerun) or unreadable
        return None
    digest = stored["checksum"]["data_sha256"]
    if digest != dataset["data_sha256"]:
        return (
            f"{candidate.cell.cell_id}: dataset {dataset['dataset_id']} under "
            f"{candidate.sweep_dir.parent / 'datasets'} has data_sha256 {digest[:12]}..., the "
            f"record names {dataset['data_sha256'][:12]}...; not recomputed"
        )
    return None


def _rerun(candidate: Candidate, paths: Paths, say) -> str | None:
    """Rerun one cell with the harness's runner; a line naming its differences, or None."""
    from basis_bench.harness.sweep import prepare, run_group

    cell, spec = candidate.cell, candidate.spec

    class Events:
        def put(self, item) -> None:
            kind, cell_id, stage, _ = item
            if kind == "stage":
                say(f"recomputing {escape(cell_id)}: {escape(str(stage))}")

    # As the sweep did: prepare collects the seed's dataset at the spec's largest count, whose
    # prefix each count takes (a dataset of this cell's count alone has another sha256).
    prepare(spec, paths, [cell])
    (fresh,) = run_group([cell.to_dict()], spec.to_dict(), paths.to_dict(), events=Events())
    fresh = json_ready(fresh)
    if fresh["status"] != "ok":
        error = fresh["error"] or {}
        first = (str(error.get("message", "")).splitlines() or [""])[0][:200]
        return f"{cell.cell_id}: recomputed, the cell failed ({error.get('type')}: {first})"
    differences = _differences(candidate.record, fresh)
    if not differences:
        return None
    shown = "; ".join(differences[:MAX_DIFFERENCES])
    more = len(differences) - MAX_DIFFERENCES
    text = f"{cell.cell_id}: recomputed, it differs from its record: {shown}"
    text += f"; and {more} more" if more > 0 else ""
    recorded = (candidate.record["provenance"].get("agent_code") or {}).get("sha256")
    if recorded and recorded != fresh["provenance"]["agent_code"]["sha256"]:
        text += " (the record was made with other agent code than the installed one)"
    return text + _other_cpu(candidate.record["provenance"], fresh["provenance"])


def _other_cpu(recorded: dict, fresh: dict) -> str:
    """A note where the record's CPU is not this one (or unnamed): on another CPU the numbers
    may differ without any other cause."""
    mine = fresh.get("cpu") or {}
    theirs = recorded.get("cpu")
    here = f"{mine.get('model')}, torch {mine.get('torch_capability')}"
    if theirs is None:
        return f" (the record does not name its CPU; this one: {here})"
    if theirs != mine:
        there = f"{theirs.get('model')}, torch {theirs.get('torch_capability')}"
        return f" (the record was made on another CPU: {there}; this one: {here})"
    return ""


def _differences(record: dict, fresh: dict) -> list[str]:
    """Every compared field whose value differs between the record and its rerun."""
    out: list[str] = []
    fields = ["metrics", "reference", "dataset", "settings_sha256", "budgets"]
    for name in fields:
        _diff(record.get(name), fresh.get(name), name, out)
    for name in ("name", "class", "has_reward", "config"):
        _diff(record["agent"].get(name), fresh["agent"].get(name), f"agent.{name}", out)
    _diff(
        record["budgets_used"]["irl_env_steps"],
        fresh["budgets_used"]["irl_env_steps"],
        "budgets_used.irl_env_steps",
        out,
    )
    steps = (
        record["budgets_used"]["pretrain_env_steps"],
        fresh["budgets_used"]["pretrain_env_steps"],
    )
    if None not in steps:  # None: that run loaded a cached pre-trained state
        _diff(*steps, "budgets_used.pretrain_env_steps", out)
    return out


def _diff(stored, fresh, path: str, out: list[str]) -> None:
    if isinstance(stored, dict) and isinstance(fresh, dict):
        for key in sorted(stored.keys() | fresh.keys()):
            if key not in fresh or key not in stored:
                where = "the record" if key in stored else "the rerun"
                out.append(f"{path}.{key} is only in {where}")
            else:
                _diff(stored[key], fresh[key], f"{path}.{key}", out)
    elif isinstance(stored, list) and isinstance(fresh, list) and len(stored) == len(fresh):
        for i, (a, b) in enumerate(zip(stored, fresh)):
            _diff(a, b, f"{path}[{i}]", out)
    elif not close(stored, fresh):
        out.append(f"{path} is {stored!r} in the record, {fresh!r} recomputed")
