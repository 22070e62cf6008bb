"""Running a sweep: check everything, prepare the data, run the unfinished cells, resume.

:func:`run_sweep` does, in order,

1. **checks** (nothing has run yet): the spec (envs, demonstration counts, seeds, budgets), every
   agent resolves and implements the protocol, every env's expert loads, and a folder that
   already holds a sweep holds *this* sweep (its ``manifest.json``);
2. writes the **manifest** (spec and cell ids) and sorts the cells: a cell whose record reads,
   follows the schema, has status ``ok`` and the same settings is done; a missing, corrupted,
   invalid, stale or failed record is redone;
3. **prepares** datasets and references (see :mod:`basis_bench.harness.data`) for the cells to do;
4. **runs** them, grouped by (agent, env, task, seed) so one pre-training serves every
   demonstration count of the group (cached by :func:`~basis_bench.agents.pretrain_or_load`):
   here (``workers=1``), in a spawned process pool, or on Ray (``backend="ray"``). Each cell's
   record is written atomically as soon as it ends; a failing cell writes a ``failed`` record
   with its traceback and the sweep goes on.

Killed at any point, a rerun of the same command redoes exactly the cells without a valid record.
The pool's processes (workers and the queue that carries their progress) end with the process
that started them, even when it is SIGKILLed, so none of them goes on computing for nobody.

**Ray** (``pip install 'ray>=2.9'``, part of the ``dev`` and ``ray`` extras) runs the same groups
as Ray tasks and gives the same records. Without an ``address`` (nor ``RAY_ADDRESS``) it starts a
local instance with ``workers`` CPUs and no dashboard, and shuts it down at the end; with one
(``HOST:PORT`` of a cluster's head, ``auto``, or ``ray://HOST:PORT``) it connects to that cluster,
whose nodes must have basis-bench installed and see the results folder (a shared file system: the
datasets prepared here are read there). An address where nothing listens is refused before any
work. Ray's usage statistics are off unless ``RAY_USAGE_STATS_ENABLED`` says otherwise.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import queue as queue_module
import signal
import socket
import sys
import threading
import time
from collections import defaultdict
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing.managers import SyncManager
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from basis_bench.harness.agents import resolve_agent
from basis_bench.harness.evaluate import Paths, run_cell
from basis_bench.harness.records import (
    CELLS_DIR,
    MANIFEST_FORMAT,
    RecordError,
    atomic_write_json,
    read_json,
    read_record,
    record_path,
    settings_sha256,
)
from basis_bench.harness.spec import Cell, SweepError, SweepSpec

__all__ = ["BACKENDS", "SweepResult", "plan_sweep", "prepare", "run_sweep", "sweep_name"]

BACKENDS = ("local", "ray")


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
    ``(cell, reason)`` with reason ``missing``, ``corrupted``, ``stale`` or ``failed``."""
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
            ensure_reference(
                paths.sweep_dir, env_id, task, seed, spec.eval_episodes, spec.heldout_episodes
            )
    finally:
        if status is not None:
            status.stop()


def _clean_tmp(sweep_dir: Path) -> None:
    for tmp in (sweep_dir / CELLS_DIR).rglob(".*.tmp"):
        tmp.unlink(missing_ok=True)


# ---------------------------------------------------------------------- workers
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _end_with_parent(parent_pid: int) -> None:
    """End this process (SIGKILL) as soon as ``parent_pid``, the process that started it, is gone.

    On Linux the kernel sends the signal (``prctl(PR_SET_PDEATHSIG)``; strictly, when the parent's
    thread that started this process ends: the pool lives in the thread that runs the sweep);
    elsewhere a daemon thread polls the parent pid. A parent that died before this ran is caught
    by the pid check."""
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:
        os._exit(1)
    if not armed and os.name == "posix":

        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _init_pool_worker(parent_pid: int) -> None:
    _end_with_parent(parent_pid)
    _init_worker()


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    import torch

    torch.set_num_threads(1)


def run_group(cells: list[dict], spec_dict: dict, paths_dict: dict, events=None) -> list[dict]:
    """Run cells of one group in order, writing each record as it ends (a worker's job)."""
    _init_worker()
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
        self.progress = Progress(
            TextColumn("[progress.description]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            disable=not enabled,
            transient=False,
        )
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


class _ListQueue:
    """A queue for in-process runs: events go straight to the display."""

    def __init__(self, display: _Display):
        self.display = display

    def put(self, item) -> None:
        self.display.event(*item)


def _drain(events, display: _Display, timeout: float) -> None:
    try:
        item = events.get(timeout=timeout)
    except queue_module.Empty:
        return
    display.event(*item)
    while True:
        try:
            display.event(*events.get_nowait())
        except queue_module.Empty:
            return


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
    if backend not in BACKENDS:
        raise SweepError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if not isinstance(workers, int) or workers < 1:
        raise SweepError(f"workers must be a positive integer, got {workers!r}")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as error:
            raise SweepError(
                f"the ray backend needs Ray: pip install 'ray>=2.9' ({error})"
            ) from error
        address = address or os.environ.get("RAY_ADDRESS") or None
        if address:
            _check_ray_address(address)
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
        if backend == "ray":
            records = _run_ray(groups, spec_dict, paths, workers, address, display)
        elif workers == 1:
            records = []
            for group in groups:
                records += run_group(
                    [c.to_dict() for c in group], spec_dict, paths.to_dict(), _ListQueue(display)
                )
        else:
            records = _run_pool(groups, spec_dict, paths, workers, display)
    for record in records:
        result.ran += 1
        if record["status"] != "ok":
            result.failed.append(record["cell_id"])
    result.wall_s = time.perf_counter() - start
    return result


def _run_pool(groups, spec_dict, paths: Paths, workers: int, display: _Display) -> list[dict]:
    context = multiprocessing.get_context("spawn")  # fork is unsafe with torch's threads
    driver = os.getpid()
    # The queue's server and the workers end with this process (see _end_with_parent).
    manager = SyncManager(ctx=context)
    manager.start(_end_with_parent, (driver,))
    events = manager.Queue()
    records: list[dict] = []
    try:
        with ProcessPoolExecutor(
            workers, mp_context=context, initializer=_init_pool_worker, initargs=(driver,)
        ) as pool:
            pending = {
                pool.submit(run_group, [c.to_dict() for c in g], spec_dict, paths.to_dict(), events)
                for g in groups
            }
            while pending:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(events, display, 0.05)
                for future in finished:
                    records += future.result()
            _drain(events, display, 0.05)
    finally:
        manager.shutdown()
    return records


# ---------------------------------------------------------------------- ray
def _check_ray_address(address: str, timeout: float = 5.0) -> None:
    """Refuse (``SweepError``) a cluster address where nothing listens: Ray itself retries such
    an address for minutes. ``auto`` and ``local`` are Ray's to resolve."""
    if address in ("auto", "local"):
        return
    target = address.removeprefix("ray://")
    host, colon, port = target.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isdigit():
        raise SweepError(
            f"--address {address!r}: expected HOST:PORT of the cluster's head (e.g. "
            "127.0.0.1:6379), ray://HOST:PORT or auto"
        )
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as error:
        raise SweepError(
            f"cannot reach a Ray cluster at {address} ({error}); start one with "
            "`ray start --head` or give its head's address"
        ) from error


def _connect_ray(address: str | None, workers: int) -> bool:
    """Connect to ``address``, or start a local instance with ``workers`` CPUs; True when this
    started (and so must shut down) Ray."""
    import ray

    if ray.is_initialized():
        return False
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(
                address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False
            )
    except Exception as error:  # Ray raises ConnectionError, RuntimeError, ValueError...
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise SweepError(f"cannot start or join {where}: {error}") from error
    return True


def _drain_ray(events, display: _Display) -> None:
    """Show the events waiting in a Ray queue (one batch: ``get(timeout=0)`` would miss them)."""
    waiting = events.qsize()
    if waiting:
        for item in events.get_nowait_batch(waiting):
            display.event(*item)


def _run_ray(groups, spec_dict, paths: Paths, workers: int, address, display) -> list[dict]:
    """The same jobs as the pool, as Ray tasks. Progress comes back through a Ray queue; the
    driver also writes every record it gets back (workers on other nodes may not see the
    sweep's folder). Pending tasks are cancelled if the driver stops early."""
    import ray
    from ray.util.queue import Queue

    started = _connect_ray(address, workers)
    events = None
    pending: list = []
    try:
        events = Queue(actor_options={"num_cpus": 0})
        remote = ray.remote(num_cpus=1)(run_group)
        pending = [
            remote.remote([c.to_dict() for c in g], spec_dict, paths.to_dict(), events)
            for g in groups
        ]
        records: list[dict] = []
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=0.2)
            _drain_ray(events, display)
            for ref in ready:
                for record in ray.get(ref):
                    cell = Cell.from_dict(record["cell"])
                    atomic_write_json(record_path(paths.sweep_dir, cell), record)
                    records.append(record)
        _drain_ray(events, display)
        return records
    finally:
        if started:
            ray.shutdown()
        else:
            for ref in pending:
                ray.cancel(ref, force=True)
            if events is not None:
                events.shutdown()
