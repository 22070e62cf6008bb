"""Running a sweep: check everything, prepare the data, run the unfinished cells, resume.

:func:`run_sweep` does, in order,

1. **checks** (nothing has run yet): the spec (envs, demonstration counts, seeds, budgets), every
   agent resolves and implements the protocol, every env's expert loads, the backend can run (see
   :func:`~basis_bench.harness.backends.check_backend`), and a folder that already holds a sweep
   holds *this* sweep (its ``manifest.json``);
2. writes the **manifest** (spec and cell ids) and sorts the cells: a cell whose record reads,
   follows the schema, has status ``ok``, the same settings and the same agent config is done;
   a missing, corrupted, invalid, stale or failed record is redone;
3. **prepares** datasets and references (see :mod:`basis_bench.harness.preparation`) for the
   cells to do of the first batch of seeds (:func:`~basis_bench.harness.spec.seed_batches`;
   the agents that read data every seed shares, mt-irl, come last), on the workers, then
4. **runs** them batch by batch, each batch's groups beside the next batch's preparation units
   (so no worker waits between batches), grouped by (agent, env, task, seed) so one
   pre-training serves every demonstration count of the group (cached by
   :func:`~basis_bench.agents.pretrain_or_load`): here (``workers=1``), in a spawned process
   pool, or on Ray (``backend="ray"``; see :mod:`basis_bench.harness.backends`). Each cell's
   record is written atomically, by this process, as soon as it ends; a failing cell writes a
   ``failed`` record with its traceback and the sweep goes on.

Killed at any point, a rerun of the same command redoes exactly the cells without a valid record.

**One run per sweep folder.** The run holds an ``fcntl.flock`` on ``<sweep>/.lock`` from before
the manifest check to its end (the lock dies with the process, so a crashed run leaves none); a
second run into the folder meanwhile is refused at once (:class:`SweepLockedError`, naming the
holder's pid).

**Failures that stop the sweep.** A record, the manifest, a dataset or a reference that cannot
be written (a full disk, a read-only or missing folder) stops the sweep at once with
:class:`SweepWriteError` (exit 1), naming the path and the cause; so does a cell that failed on a
full disk (its record says ``[Errno 28]``): every later cell would fail the same way. SIGINT
(Ctrl-C) or SIGTERM stops it within seconds (:class:`SweepInterrupted`, exit 130): the running
cells are dropped, the message says what finished and the command that resumes. A pool worker
that dies (SIGKILL, out of memory) loses the cells it held: they count as failed, with a line
that says so, and have no record, so the next run redoes them.

**A time limit** (``time_limit_s``, measured from the start of :func:`run_sweep`) makes a run
one sitting of a longer sweep. No cell starts once the time left is less than its projected
duration (:class:`Limits`: the measured durations of finished cells of the same agent and env,
else the cost plan of :mod:`basis_bench.harness.costs`, else nothing stops it), and the next
batch is prepared only while the current one is projected to finish; at the limit a SIGALRM,
:data:`STOP_MARGIN_S` before it, stops the run as SIGTERM does (the running cells dropped, the
pool's workers ended).
Either way the run returns a :class:`SweepResult` with ``timed_out`` set and ``left`` naming the
cells without a record; the same command resumes.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import os
import re
import shlex
import signal
import socket
import sys
import threading
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from rich.console import Console
from rich.markup import escape

from basis_bench.harness.agents import resolve_agent, todays_config
from basis_bench.harness.backends import (
    SweepAborted,
    check_backend,
    event_sender,
    init_worker,
    run_groups,
)
from basis_bench.harness.evaluate import Paths, run_cell
from basis_bench.harness.preparation import Unit, preparation_units, run_units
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
from basis_bench.harness.spec import Cell, SweepError, SweepSpec, seed_batches
from basis_bench.io import atomic_write_json, describe_os_error
from basis_bench.progress import progress_bar

__all__ = [
    "LOCK_FILE",
    "SweepAborted",
    "Limits",
    "SweepInterrupted",
    "SweepLockedError",
    "SweepResult",
    "SweepWriteError",
    "check_sweep",
    "plan_sweep",
    "prepare",
    "run_sweep",
    "sweep_name",
]

LOCK_FILE = ".lock"
"""The file in a sweep folder that the running sweep holds an ``flock`` on."""

# Errors of a file system that every later write would meet too: they stop the sweep.
_STOPPING_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS)


class SweepWriteError(SweepAborted):
    """A record, the manifest, a dataset or a reference cannot be written (exit code 1)."""


class SweepLockedError(SweepError):
    """Another run holds the sweep folder (exit code 2: nothing ran)."""


STOP_MARGIN_S = 5.0
"""A time limit's run stops this long before the limit (at most a fifth of it): the pool's
workers get up to ``STOP_GRACE_S`` to end, and the driver prints what is left."""


class _TimeUp(KeyboardInterrupt):
    """Raised by the time limit's SIGALRM handler: stop as for a signal, but return normally."""


class SweepInterrupted(KeyboardInterrupt):
    """The sweep was stopped by SIGINT or SIGTERM; the message says what finished and how to
    resume. A ``KeyboardInterrupt``, so that ``except Exception`` does not swallow it."""

    exit_code = 130


@dataclass
class SweepResult:
    sweep_dir: Path
    total: int
    skipped: int
    ran: int = 0
    failed: list[str] = field(default_factory=list)
    redone: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    reasons: dict[str, str] = field(default_factory=dict)
    """One line per failed cell: its error, or why it has no record."""
    timed_out: bool = False
    """The time limit stopped the run before every cell had a record."""
    left: list[str] = field(default_factory=list)
    """With ``timed_out``: the cells without a record (not started, or dropped at the limit)."""


_MEASURED: dict[tuple[str, str], float] = {}
"""Per (agent, env): the longest cell this process ran, pre-training left out."""


@dataclass(frozen=True)
class Limits:
    """When a cell may start: ``deadline`` (``time.time()`` seconds) and ``projected`` seconds
    per cell id (a cell missing from it always starts). Picklable: pool workers get it too."""

    deadline: float
    projected: dict[str, float]

    def fits(self, cell: Cell) -> bool:
        """Whether ``cell`` is projected to end before the deadline: its projection, or the
        longest cell of its agent and env that this process ran (pre-training left out)."""
        need = max(self.projected.get(cell.cell_id, 0.0), _MEASURED.get(cell.group[:2], 0.0))
        return time.time() + need < self.deadline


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


def check_sweep(spec: SweepSpec) -> None:
    """The checks made before anything is written: the spec, its agents, its envs' experts."""
    spec.check()
    for agent in spec.agents:
        resolve_agent(agent)
    check_experts(spec.envs)


def _agent_config(spec: SweepSpec, cell: Cell, cache: dict) -> dict | None:
    """The config a cell's agent would run with today (its env card's defaults and the spec's
    overrides), as a record stores it; ``None`` for an agent without a ``config_class``. A
    record of another config is stale: the card's defaults are not part of the settings."""
    key = (cell.agent, cell.env_id)
    if key not in cache:
        cache[key] = todays_config(cell.agent, cell.env_id, spec.agent_configs.get(cell.agent))
    return cache[key]


def plan_sweep(spec: SweepSpec, sweep_dir: Path, *, check: bool = True) -> tuple[list, list]:
    """Check the spec and sort its cells into ``(to_do, done)``; ``to_do`` holds
    ``(cell, reason)`` with reason ``missing``, ``corrupted``, ``older format``, ``stale`` (other
    settings, or another agent config: :func:`_agent_config`) or ``failed``."""
    if check:
        check_sweep(spec)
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
    configs: dict = {}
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
        if record["settings_sha256"] != settings_sha256(cell, spec.cell_settings(cell)) or (
            record["agent"].get("config") != _agent_config(spec, cell, configs)
        ):
            to_do.append((cell, "stale"))
        elif record["status"] != "ok":
            to_do.append((cell, "failed"))
        else:
            done.append(cell)
    return to_do, done


def prepare(
    spec: SweepSpec,
    paths: Paths,
    cells,
    console: Console | None = None,
    warn=None,
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    planned=None,
) -> list[Unit]:
    """The datasets and references that ``cells`` need (:mod:`~basis_bench.harness.preparation`),
    prepared on ``backend`` with ``workers`` like the cells, one unit per job (the longest of
    the cost plan ``planned`` first, where given); ``console`` shows the progress, ``warn(line)``
    is told of a corrupt reference that is rebuilt. The first unit that fails stops the
    preparation: :class:`SweepWriteError` for a write, else :class:`SweepAborted` (its
    traceback printed on ``console``). Returns the units."""
    units = preparation_units(spec, cells)
    if not units:
        return units
    with contextlib.ExitStack() as stack:
        display = None
        if console is not None:
            label = "preparation (datasets, references)"
            display = stack.enter_context(_Display(console, len(units), 0, True, label=label))
        preparing = _Preparing(paths, console, warn, display, counted=True)
        run_groups(
            backend,
            run_units,
            longest_first([[unit] for unit in units], planned),
            spec.to_dict(),
            paths,
            workers=min(workers, len(units)),
            address=address,
            on_event=preparing.event,
        )
    return units


class _Preparing:
    """The driver's side of preparation units: shows their progress (``counted``: each unit
    advances the display's bar) and stops the sweep at the first that fails."""

    def __init__(self, paths: Paths, console, warn, display, counted: bool):
        self.paths, self.console, self.display, self.counted = paths, console, display, counted
        self.warn = warn or (lambda line: None)

    def event(self, kind: str, name: str, a=None, b=None) -> None:
        if kind == "record" and a["status"] != "ok":
            if self.console is not None and a.get("errno") is None:  # a bug: show where
                self.console.print(escape(a["traceback"]), style="dim", soft_wrap=True)
            raise _preparation_error(Unit.from_dict(a["unit"]), a, self.paths)
        if kind == "lost":
            raise SweepAborted(f"preparing {name} failed: {a}")
        if kind == "note":
            self.warn(a)
        elif self.display is not None:
            if kind == "record":
                self.display.event("done", name, "ok", a["wall_s"], advance=self.counted)
            else:
                self.display.event(kind, name, a, b)


def run_job(items: list[dict], spec_dict: dict, paths_dict: dict, events=None, limits=None):
    """The sweep's job on a worker: a preparation unit (:func:`~basis_bench.harness.
    preparation.run_units`) or a group of cells (:func:`run_group`, with ``limits``)."""
    if items and "kind" in items[0]:
        return run_units(items, spec_dict, paths_dict, events)
    return run_group(items, spec_dict, paths_dict, events, limits)


def _preparation_error(unit: Unit, result: dict, paths: Paths) -> SweepAborted:
    """The error that a failed unit's ``result`` stops the sweep with."""
    if result.get("errno") is None:
        return SweepAborted(f"preparing {unit.what} failed: {result['error']}")
    where = paths.sweep_dir / "references" if unit.kind == "reference" else paths.datasets
    path = result.get("filename") or where
    cause = describe_os_error(OSError(result["errno"], result.get("strerror") or result["error"]))
    return SweepWriteError(f"cannot write {unit.what} ({path}): {cause}")


@contextlib.contextmanager
def _write_errors(what: str, where: Path):
    """Turn an ``OSError`` into a :class:`SweepWriteError` naming ``what``, the path and the
    cause."""
    try:
        yield
    except OSError as error:
        path = error.filename or where
        raise SweepWriteError(
            f"cannot write {what} ({path}): {describe_os_error(error)}"
        ) from error


def _clean_tmp(sweep_dir: Path) -> None:
    for tmp in (sweep_dir / CELLS_DIR).rglob(".*.tmp"):
        tmp.unlink(missing_ok=True)


def run_group(
    cells: list[dict], spec_dict: dict, paths_dict: dict, events=None, limits: Limits | None = None
) -> list[dict]:
    """Run cells of one group in order, sending each record to the driver as it ends (a
    worker's job); returns the records too. With ``limits``, a cell that is not projected to end
    before the deadline is not started: it and the rest of the group are sent as ``skipped``."""
    init_worker()
    spec = SweepSpec.from_dict(spec_dict)
    paths = Paths(paths_dict["sweep_dir"], paths_dict["root"])
    records = []
    emit = event_sender(events)
    for index, data in enumerate(cells):
        cell = Cell.from_dict(data)
        if limits is not None and not limits.fits(cell):
            for rest in cells[index:]:
                emit("skipped", Cell.from_dict(rest).cell_id, None, None)
            break

        def report(stage, fraction=None, cell_id=cell.cell_id):
            emit("stage", cell_id, stage, fraction)

        def note(line, cell_id=cell.cell_id):
            emit("note", cell_id, line, None)

        emit("start", cell.cell_id, None, None)
        record = run_cell(cell, spec, paths, report=report, note=note)
        records.append(record)
        timing, pair = record.get("timing", {}), cell.group[:2]
        rest = timing.get("wall_s", 0.0) - timing.get("pretrain_s", 0.0)
        _MEASURED[pair] = max(_MEASURED.get(pair, 0.0), rest)
        emit("record", cell.cell_id, record, None)  # the driver writes it
    return records


def _groups(cells: list[Cell]) -> list[list[Cell]]:
    groups: dict[tuple, list[Cell]] = defaultdict(list)
    for cell in cells:
        groups[cell.group].append(cell)
    return [sorted(g, key=lambda c: c.n_demos) for g in groups.values()]


class _Display:
    """The sweep's progress: a bar over cells and a line per running cell."""

    def __init__(
        self, console: Console, total: int, done: int, enabled: bool, label: str = "sweep (cells)"
    ):
        self.progress = progress_bar(enabled=enabled, console=console)
        self.console = console
        self.sweep = self.progress.add_task(label, total=total, completed=done)
        self.running: dict[str, int] = {}

    def __enter__(self):
        self.progress.__enter__()
        return self

    def __exit__(self, *exc):
        return self.progress.__exit__(*exc)

    def event(self, kind: str, cell_id: str, a=None, b=None, advance: bool = True) -> None:
        """``start``, ``stage`` and ``note`` events of the jobs; ``done`` (``a``: the status,
        ``b``: the seconds or a reason) from the driver, which advances the bar unless told."""
        if kind == "note":
            self.console.print(f"[yellow]{escape(str(a))}[/yellow]", soft_wrap=True)
        elif kind == "start":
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
            if advance:
                self.progress.advance(self.sweep)
            mark = "[green]ok[/green]" if a == "ok" else "[red]failed[/red]"
            if isinstance(b, int | float):
                self.console.print(f"{mark} {escape(cell_id)} in {b:.1f} s")
            else:
                self.console.print(f"{mark} {escape(cell_id)}: {escape(str(b))}")

    def forget(self, cell_id: str) -> None:
        task = self.running.pop(cell_id, None)
        if task is not None:
            self.progress.remove_task(task)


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
    time_limit_s: float | None = None,
    project=None,
    planner=None,
) -> SweepResult:
    """Run the cells of ``spec`` that lack a valid record under ``sweep_dir`` (see the module
    docstring); ``time_limit_s``: stop before that many seconds (``result.timed_out``), no
    cell starting past the projections of ``project(spec, paths, cells) -> {cell id: seconds}``
    (:func:`basis_bench.harness.costs.project_cells`; default: none but measured cells);
    ``planner(spec, paths, cells, workers)``: the cost plan by which each call's jobs start
    longest first (:func:`basis_bench.harness.costs.plan_cells`; default: the sweep's order).

    Raises:
        SweepError: (or an ``AgentError``) bad input, before anything is written;
        SweepLockedError: another run holds ``sweep_dir``;
        SweepWriteError: something could not be written (the sweep stopped there);
        SweepAborted: the backend broke;
        SweepInterrupted: SIGINT or SIGTERM.
    """
    console = console or Console()
    start = time.perf_counter()
    address = check_backend(backend, workers, address)
    sweep_dir = Path(sweep_dir)
    paths = Paths(sweep_dir, root)
    check_sweep(spec)
    run = _Run(spec, sweep_dir, console)
    deadline = None
    if time_limit_s is not None:  # the stop itself takes a moment: it ends before the limit
        deadline = time.time() + time_limit_s - min(STOP_MARGIN_S, 0.2 * time_limit_s)
    try:
        with _interrupt_on_signals(), _alarm_at(deadline), _sweep_lock(sweep_dir, console):
            schedule = (deadline, project, planner)
            _run(run, spec, paths, backend, workers, address, progress, schedule)
    except _TimeUp:
        run.result.timed_out = True
    except KeyboardInterrupt as interrupt:
        raise SweepInterrupted(run.interrupted(interrupt)) from None
    if run.left():
        run.result.timed_out = True
        run.result.left = run.left()
    run.result.wall_s = time.perf_counter() - start
    return run.result


def _run(run: _Run, spec: SweepSpec, paths: Paths, backend, workers, address, progress, schedule):
    console, sweep_dir = run.console, paths.sweep_dir
    to_do, done = plan_sweep(spec, sweep_dir, check=False)
    run.to_do = [c.cell_id for c, _ in to_do]
    manifest = sweep_dir / "manifest.json"
    with _write_errors("the sweep's manifest", manifest):
        atomic_write_json(manifest, _manifest(spec))
    _clean_tmp(sweep_dir)
    result = run.result = SweepResult(sweep_dir, total=len(done) + len(to_do), skipped=len(done))
    result.redone = [c.cell_id for c, reason in to_do if reason != "missing"]
    if done:
        console.print(f"{len(done)} of {result.total} cells already have valid records")
    _print_redone(console, [(c, reason) for c, reason in to_do if reason != "missing"])
    if not to_do:
        return
    cells = [c for c, _ in to_do]
    deadline, project, planner = schedule
    projected = project(spec, paths, cells) if deadline is not None and project else {}
    limits = Limits(deadline, projected) if deadline is not None else None

    def warn(line: str) -> None:
        console.print(f"[yellow]{escape(line)}[/yellow]", soft_wrap=True)

    # Ray's instance may hold more CPUs than --workers says: it gets every cell at once.
    batches = (
        seed_batches(cells, workers, spec.needs_shared_data) if backend == "local" else [cells]
    )
    prepared: set[Unit] = set()

    def units_of(batch: list[Cell]) -> list[Unit]:
        units = [u for u in preparation_units(spec, batch) if u not in prepared]
        prepared.update(units)
        return units

    def finishes(batch: list[Cell]) -> bool:
        """Whether the sitting is projected to finish ``batch`` (no time limit: yes); if not,
        it does not prepare the next batch, which it would not reach."""
        if limits is None:
            return True
        need = sum(limits.projected.get(c.cell_id, 0.0) for c in batch) / workers
        return time.time() + need < limits.deadline

    shown = console if progress else None
    planned = _planned(planner, spec, paths, workers, cells, warn)
    first = prepare(
        spec,
        paths,
        batches[0],
        shown,
        warn,
        backend=backend,
        workers=workers,
        address=address,
        planned=planned,
    )
    prepared.update(first)
    for index, batch in enumerate(batches):
        if limits is not None and not any(limits.fits(c) for c in batch):
            break  # no cell of it would start: the sitting ends here
        # The next batch's preparation runs beside this batch's groups, so no worker waits
        # for the driver between batches; every job starts longest first.
        goes_on = index + 1 < len(batches) and finishes(batch)
        ahead = units_of(batches[index + 1]) if goes_on else []
        names = {u.cell_id for u in ahead}
        finished = result.total - len(run.left())
        with _Display(console, result.total, finished, progress) as display:
            run.display = display
            preparing = _Preparing(paths, shown, warn, display, counted=False)

            def on_event(kind, name, a=None, b=None, preparing=preparing, names=names):
                (preparing.event if name in names else run.event)(kind, name, a, b)

            try:
                run_groups(
                    backend,
                    functools.partial(run_job, limits=limits),
                    longest_first([[u] for u in ahead] + _groups(batch), planned),
                    spec.to_dict(),
                    paths,
                    workers=workers,
                    address=address,
                    on_event=on_event,
                )
            finally:
                run.display = None
        if not goes_on:
            break  # the last batch, or the sitting ends in it: the next one is not prepared


REDO_LINES = 8


def _print_redone(console: Console, redone: list[tuple[Cell, str]]) -> None:
    """One line per cell to redo, the first :data:`REDO_LINES` of them, then one line counting
    the rest by reason (a rerun after a default changed redoes hundreds)."""
    for cell, reason in redone[:REDO_LINES]:
        console.print(f"[yellow]redo[/yellow] {escape(cell.cell_id)} ({reason} record)")
    rest = redone[REDO_LINES:]
    if rest:
        counts = Counter(reason for _, reason in rest)
        reasons = ", ".join(f"{n} {reason}" for reason, n in sorted(counts.items()))
        console.print(f"[yellow]redo[/yellow] {len(rest)} more cells ({reasons} records)")


def longest_first(jobs: list[list], planned) -> list[list]:
    """The sweep's jobs (groups of cells, or one preparation unit) in the order to start them:
    the longest by the cost plan ``planned`` (:class:`~basis_bench.harness.costs.Plan`) first,
    which shortens the makespan (no long job starts last; the plan models the same order);
    ties, and everything without a plan, in the given order."""
    if planned is None:
        return list(jobs)

    def seconds(job: list) -> float:
        return sum(
            planned.units.get(item.cell_id, 0.0)
            if not isinstance(item, Cell)
            else sum(planned.cells.get(item.cell_id, {}).values())
            for item in job
        )

    return sorted(jobs, key=seconds, reverse=True)


def _planned(planner, spec: SweepSpec, paths: Paths, workers: int, cells: list[Cell], warn):
    """``planner``'s cost plan of ``cells``, which orders each call's jobs longest first; None
    (the jobs in the sweep's order) without a planner, or, with a warning, where the unit costs
    cannot be read."""
    if planner is None:
        return None
    try:
        return planner(spec, paths, cells, workers)
    except (RecordError, OSError) as error:
        warn(f"no cost plan ({error}): the jobs start in the sweep's order")
        return None


class _Run:
    """The driver's side of a running sweep: writes each record it is sent, counts, and says
    what happened when the sweep stops early."""

    def __init__(self, spec: SweepSpec, sweep_dir: Path, console: Console):
        self.sweep_dir = sweep_dir
        self.console = console
        self.result = SweepResult(sweep_dir, total=len(spec.cells()), skipped=0)
        self.display: _Display | None = None
        self.written: list[str] = []
        self.running: set[str] = set()
        self.to_do: list[str] = []

    def left(self) -> list[str]:
        """The cells to do that have no record yet (none after a complete run)."""
        settled = set(self.written) | set(self.result.failed)
        return [c for c in self.to_do if c not in settled]

    def event(self, kind: str, cell_id: str, a=None, b=None) -> None:
        if kind == "record":
            self._record(cell_id, a)
        elif kind == "skipped":  # not started: the time left is too short
            self.running.discard(cell_id)
        elif kind == "lost":
            self.running.discard(cell_id)
            self._failed(cell_id, str(a))
            if self.display is not None:
                self.display.forget(cell_id)
                self.display.event("done", cell_id, "failed", a)
        else:
            if kind == "start":
                self.running.add(cell_id)
            if self.display is not None:
                self.display.event(kind, cell_id, a, b)

    def _record(self, cell_id: str, record: dict) -> None:
        with _SIGNALS_WAIT:  # the record, its count and its line: all of them or none
            self._write_record(cell_id, record)

    def _write_record(self, cell_id: str, record: dict) -> None:
        path = record_path(self.sweep_dir, Cell.from_dict(record["cell"]))
        try:
            atomic_write_json(path, record)
        except OSError as error:
            self.running.discard(cell_id)
            raise SweepWriteError(
                f"cannot write the record of {cell_id} ({path}): {describe_os_error(error)}; "
                f"{self._stopped()}"
            ) from error
        self.running.discard(cell_id)
        self.written.append(cell_id)
        ok = record["status"] == "ok"
        if not ok:
            self._failed(cell_id, _error_line(record))
        else:
            self.result.ran += 1
        if self.display is not None:
            seconds = record.get("timing", {}).get("wall_s")
            self.display.event("done", cell_id, record["status"], seconds)
        code = _stopping_errno(record)
        if code is not None:
            raise SweepWriteError(
                f"{cell_id} failed on {describe_os_error(OSError(code, ''))}: "
                f"{_error_line(record)}; {self._stopped()}"
            )

    def _failed(self, cell_id: str, reason: str) -> None:
        self.result.ran += 1
        self.result.failed.append(cell_id)
        self.result.reasons[cell_id] = reason

    def _finished(self) -> str:
        have = self.result.skipped + len(self.written)
        return (
            f"{have} of {self.result.total} cells have records "
            f"({len(self.written)} written by this run)"
        )

    def _stopped(self) -> str:
        return f"the sweep stopped: {self._finished()}; fix that, then {_resume(self.sweep_dir)}"

    def interrupted(self, interrupt: KeyboardInterrupt) -> str:
        name = interrupt.args[0] if isinstance(interrupt, _Signalled) else "SIGINT"
        dropped = sorted(self.running)
        running = ""
        if dropped:
            running = f"; {len(dropped)} running cell(s) dropped: {', '.join(dropped)}"
        return f"stopped by {name}: {self._finished()}{running}; {_resume(self.sweep_dir)}"


def _resume(sweep_dir: Path) -> str:
    command = resume_command(sweep_dir)
    if command is None:
        return f"rerun the same sweep into {sweep_dir} to resume"
    return f"resume with: {command}"


def _error_line(record: dict) -> str:
    error = record.get("error") or {}
    message = str(error.get("message", "")).strip().splitlines()
    text = f"{error.get('type', 'error')}: {message[0] if message else ''}".strip()
    if len(text) > 300:
        text = text[:297] + "..."
    stage = error.get("stage")
    return f"{text} (in {stage}; its record has the traceback)" if stage else text


def _stopping_errno(record: dict) -> int | None:
    """The errno of a failed cell's error when it is a full or read-only disk, else None."""
    if record.get("status") == "ok":
        return None
    message = str((record.get("error") or {}).get("message", ""))
    found = re.search(r"\[Errno (\d+)\]", message)
    code = int(found.group(1)) if found else None
    return code if code in _STOPPING_ERRNOS else None


def resume_command(sweep_dir: Path) -> str | None:
    """The command that resumes the sweep: this process's ``basis-bench run`` command line
    (after a ``cd`` to the folder it ran in, when ``sweep_dir`` is relative), or None when this
    process is not one."""
    argv = sys.argv[1:]
    if argv[:1] != ["run"]:
        return None
    command = shlex.join(["basis-bench", *argv])
    if not Path(sweep_dir).is_absolute():
        command = f"cd {shlex.quote(os.getcwd())} && {command}"
    return command


# ---------------------------------------------------------------------- signals and the lock
class _Signalled(KeyboardInterrupt):
    """Raised by the sweep's SIGINT and SIGTERM handler; ``args[0]`` is the signal's name."""


class _SignalsWait:
    """While entered, the sweep's signal handlers (stop, time limit) hold their exception and
    raise it on leaving: a record written but not yet counted or announced would make the stop
    message disagree with the disk. Writing a record takes milliseconds."""

    def __init__(self) -> None:
        self.depth = 0
        self.held: KeyboardInterrupt | None = None

    def deliver(self, stop: KeyboardInterrupt) -> None:
        if self.depth == 0:
            raise stop
        if self.held is None:
            self.held = stop

    def __enter__(self) -> None:
        self.depth += 1

    def __exit__(self, *exc_info) -> None:
        self.depth -= 1
        if self.depth == 0 and self.held is not None:
            held, self.held = self.held, None
            if exc_info[0] is None:
                raise held


_SIGNALS_WAIT = _SignalsWait()


@contextlib.contextmanager
def _interrupt_on_signals():
    """SIGINT and SIGTERM raise :class:`_Signalled` in the main thread for the duration (a
    signal that is ignored stays ignored); a second signal while the sweep stops is ignored,
    so that the cleanup finishes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []

    def handler(signum, frame):
        if fired:
            return
        fired.append(signum)
        _SIGNALS_WAIT.deliver(_Signalled(signal.Signals(signum).name))

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextlib.contextmanager
def _alarm_at(deadline: float | None):
    """Raise :class:`_TimeUp` in the main thread at ``deadline`` (``time.time()``), by SIGALRM;
    nothing without a deadline. Off the main thread only the start check of :class:`Limits`
    holds (no signal can be delivered there)."""
    if deadline is None or threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        signal.setitimer(signal.ITIMER_REAL, 0)
        _SIGNALS_WAIT.deliver(_TimeUp("time limit"))

    previous = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, max(deadline - time.time(), 0.001))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@contextlib.contextmanager
def _sweep_lock(sweep_dir: Path, console: Console):
    """Hold an exclusive ``flock`` on ``<sweep_dir>/.lock`` (which says who holds it), or raise
    :class:`SweepLockedError` at once."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path = sweep_dir / LOCK_FILE
    with _write_errors("the sweep's lock file", path):
        sweep_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "unknown"
            raise SweepLockedError(
                f"{sweep_dir} is in use by another sweep that is running now (pid {holder}); "
                "wait for it to end, or give another --name or --results"
            ) from None
        except OSError as error:  # a file system without locks
            console.print(
                f"[yellow]note:[/yellow] cannot lock {escape(str(path))} "
                f"({escape(describe_os_error(error))}): a second run into this folder would not "
                "be refused"
            )
        else:
            since = datetime.now(UTC).isoformat(timespec="seconds")
            holder = f"{os.getpid()} on {socket.gethostname()} since {since}\n"
            with contextlib.suppress(OSError):  # the lock holds without its text
                os.ftruncate(fd, 0)
                os.pwrite(fd, holder.encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock
