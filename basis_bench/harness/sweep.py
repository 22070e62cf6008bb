"""Running a sweep: check everything, prepare the data, run the unfinished cells, resume.

:func:`run_sweep` does, in order,

1. **checks** (nothing has run yet): the spec (envs, demonstration counts, seeds, budgets), every
   agent resolves and implements the protocol, every env's expert loads, the backend can run (see
   :func:`~basis_bench.harness.backends.check_backend`), and a folder that already holds a sweep
   holds *this* sweep (its ``manifest.json``);
2. writes the **manifest** (spec and cell ids) and sorts the cells: a cell whose record reads,
   follows the schema, has status ``ok`` and the same settings is done; a missing, corrupted,
   invalid, stale or failed record is redone;
3. **prepares** datasets and references (see :mod:`basis_bench.harness.data`) for the cells to do;
4. **runs** them, grouped by (agent, env, task, seed) so one pre-training serves every
   demonstration count of the group (cached by :func:`~basis_bench.agents.pretrain_or_load`):
   here (``workers=1``), in a spawned process pool, or on Ray (``backend="ray"``; see
   :mod:`basis_bench.harness.backends`). Each cell's record is written atomically as soon as it
   ends; a failing cell writes a ``failed`` record with its traceback and the sweep goes on.

Killed at any point, a rerun of the same command redoes exactly the cells without a valid record.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console

from basis_bench.harness.agents import resolve_agent
from basis_bench.harness.backends import check_backend, init_worker, run_groups
from basis_bench.harness.evaluate import Paths, run_cell
from basis_bench.harness.records import (
    CELLS_DIR,
    MANIFEST_FORMAT,
    RecordError,
    RecordFormatError,
    read_json,
    read_record,
    record_path,
    settings_sha256,
)
from basis_bench.harness.spec import Cell, SweepError, SweepSpec
from basis_bench.io import atomic_write_json
from basis_bench.progress import progress_bar

__all__ = ["SweepResult", "plan_sweep", "prepare", "run_sweep", "sweep_name"]


@dataclass
class SweepResult:
    sweep_dir: Path
    total: int
    skipped: int
    ran: int = 0
    failed: list[str] = field(default_factory=list)
    redone: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def sweep_name(spec: SweepSpec, default_profile_spec: SweepSpec | None = None) -> str:
    """``<profile>`` for a profile run as is, else ``<profile or custom>-<settings hash>``."""
    if spec.profile and default_profile_spec is not None and spec == default_profile_spec:
        return spec.profile
    return f"{spec.profile or 'custom'}-{spec.digest()}"


def _manifest(spec: SweepSpec) -> dict:
    return {
        "format": MANIFEST_FORMAT,
        "spec": spec.to_dict(),
        "cells": [c.cell_id for c in spec.cells()],
    }


def check_experts(envs) -> None:
    from basis_bench.experts import load_expert

    for env_id in envs:
        try:
            load_expert(env_id, "test")
        except FileNotFoundError as error:
            raise SweepError(f"{env_id} has no expert to demonstrate: {error}") from error


def plan_sweep(spec: SweepSpec, sweep_dir: Path, *, check: bool = True) -> tuple[list, list]:
    """Check the spec and sort its cells into ``(to_do, done)``; ``to_do`` holds
    ``(cell, reason)`` with reason ``missing``, ``corrupted``, ``older format``, ``stale`` or
    ``failed``."""
    if check:
        spec.check()
        for agent in spec.agents:
            resolve_agent(agent)
        check_experts(spec.envs)
    manifest_path = sweep_dir / "manifest.json"
    if manifest_path.exists():
        try:
            old = read_json(manifest_path)
        except RecordError as error:
            raise SweepError(f"{manifest_path} is unreadable ({error}); remove it") from error
        if "coverage_episodes" not in (old.get("spec") or {"coverage_episodes": None}):
            raise SweepError(
                f"{sweep_dir} holds a sweep of an older basis-bench (its manifest.json has no "
                "coverage settings: records of format basis-bench-result/1, whose value "
                "difference and reward metrics mean something else); give another --results "
                "folder or remove it"
            )
        if old.get("spec") != spec.to_dict():
            raise SweepError(
                f"{sweep_dir} holds another sweep (its manifest.json has other settings); "
                "give another --results folder or remove it"
            )
    to_do, done = [], []
    for cell in spec.cells():
        path = record_path(sweep_dir, cell)
        if not path.exists():
            to_do.append((cell, "missing"))
            continue
        try:
            record = read_record(path)
        except RecordFormatError:
            to_do.append((cell, "older format"))
            continue
        except RecordError:
            to_do.append((cell, "corrupted"))
            continue
        if record["settings_sha256"] != settings_sha256(cell, spec.cell_settings(cell)):
            to_do.append((cell, "stale"))
        elif record["status"] != "ok":
            to_do.append((cell, "failed"))
        else:
            done.append(cell)
    return to_do, done


def prepare(spec: SweepSpec, paths: Paths, cells, console: Console | None = None) -> None:
    """Datasets (the largest count per env, task, seed) and references for ``cells``."""
    from basis_bench.harness.data import ensure_dataset, ensure_reference

    largest: dict[tuple, int] = defaultdict(int)
    for cell in cells:
        key = (cell.env_id, cell.task, cell.seed)
        largest[key] = max(largest[key], cell.n_demos)
    status = console.status("") if console is not None else None
    if status is not None:
        status.start()
    try:
        for (env_id, task, seed), n in sorted(largest.items()):
            if status is not None:
                status.update(f"demonstrations and references: {env_id} {task} seed {seed}")
            ensure_dataset(env_id, task, seed, n, paths.datasets)

            def report(message, env_id=env_id, task=task, seed=seed):
                if status is not None:
                    status.update(f"reference {env_id} {task} seed {seed}: {message}")

            ensure_reference(
                paths.sweep_dir,
                env_id,
                task,
                seed,
                spec.reference_settings(env_id, task),
                report=report,
            )
    finally:
        if status is not None:
            status.stop()


def _clean_tmp(sweep_dir: Path) -> None:
    for tmp in (sweep_dir / CELLS_DIR).rglob(".*.tmp"):
        tmp.unlink(missing_ok=True)


def run_group(cells: list[dict], spec_dict: dict, paths_dict: dict, events=None) -> list[dict]:
    """Run cells of one group in order, writing each record as it ends (a worker's job)."""
    init_worker()
    spec = SweepSpec.from_dict(spec_dict)
    paths = Paths(paths_dict["sweep_dir"], paths_dict["root"])
    records = []

    def emit(*item) -> None:
        if events is None:
            return
        try:
            events.put(item)
        except Exception:  # the progress display is gone; the records still matter
            pass

    for data in cells:
        cell = Cell.from_dict(data)

        def report(stage, fraction=None, cell_id=cell.cell_id):
            emit("stage", cell_id, stage, fraction)

        emit("start", cell.cell_id, None, None)
        record = run_cell(cell, spec, paths, report=report)
        try:
            atomic_write_json(record_path(paths.sweep_dir, cell), record)
        except OSError:  # a worker without the sweep's folder (a remote Ray node)
            pass
        records.append(record)
        emit("done", cell.cell_id, record["status"], record["timing"].get("wall_s"))
    return records


def _groups(cells: list[Cell]) -> list[list[Cell]]:
    groups: dict[tuple, list[Cell]] = defaultdict(list)
    for cell in cells:
        groups[cell.group].append(cell)
    return [sorted(g, key=lambda c: c.n_demos) for g in groups.values()]


class _Display:
    """The sweep's progress: a bar over cells and a line per running cell."""

    def __init__(self, console: Console, total: int, done: int, enabled: bool):
        self.progress = progress_bar(enabled=enabled, console=console)
        self.console = console
        self.sweep = self.progress.add_task("sweep (cells)", total=total, completed=done)
        self.running: dict[str, int] = {}

    def __enter__(self):
        self.progress.__enter__()
        return self

    def __exit__(self, *exc):
        return self.progress.__exit__(*exc)

    def event(self, kind: str, cell_id: str, a=None, b=None) -> None:
        if kind == "start":
            self.running[cell_id] = self.progress.add_task(f"  {cell_id}", total=1.0)
        elif kind == "stage" and cell_id in self.running:
            task = self.running[cell_id]
            self.progress.update(
                task,
                description=f"  {cell_id}: {a}",
                completed=b if b is not None else 0.0,
            )
        elif kind == "done":
            task = self.running.pop(cell_id, None)
            if task is not None:
                self.progress.remove_task(task)
            self.progress.advance(self.sweep)
            mark = "[green]ok[/green]" if a == "ok" else "[red]failed[/red]"
            seconds = f" in {b:.1f} s" if isinstance(b, int | float) else ""
            self.console.print(f"{mark} {cell_id}{seconds}")


def run_sweep(
    spec: SweepSpec,
    sweep_dir: str | Path,
    *,
    root: str | Path | None = None,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    console: Console | None = None,
    progress: bool = True,
) -> SweepResult:
    """Run the cells of ``spec`` that lack a valid record under ``sweep_dir`` (see the module
    docstring). Raises :class:`SweepError` (or an ``AgentError``) before any work."""
    console = console or Console()
    start = time.perf_counter()
    address = check_backend(backend, workers, address)
    sweep_dir = Path(sweep_dir)
    paths = Paths(sweep_dir, root)
    to_do, done = plan_sweep(spec, sweep_dir)
    atomic_write_json(sweep_dir / "manifest.json", _manifest(spec))
    _clean_tmp(sweep_dir)
    result = SweepResult(sweep_dir, total=len(done) + len(to_do), skipped=len(done))
    result.redone = [c.cell_id for c, reason in to_do if reason != "missing"]
    if done:
        console.print(f"{len(done)} of {result.total} cells already have valid records")
    for cell, reason in to_do:
        if reason != "missing":
            console.print(f"[yellow]redo[/yellow] {cell.cell_id} ({reason} record)")
    if not to_do:
        result.wall_s = time.perf_counter() - start
        return result
    cells = [c for c, _ in to_do]
    prepare(spec, paths, cells, console if progress else None)
    groups = _groups(cells)
    spec_dict = spec.to_dict()
    with _Display(console, result.total, len(done), progress) as display:
        records = run_groups(
            backend,
            run_group,
            groups,
            spec_dict,
            paths,
            workers=workers,
            address=address,
            on_event=display.event,
        )
    for record in records:
        result.ran += 1
        if record["status"] != "ok":
            result.failed.append(record["cell_id"])
    result.wall_s = time.perf_counter() - start
    return result
