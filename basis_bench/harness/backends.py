"""Backends: how the groups of a sweep's cells are executed.

A backend runs one job (the sweep's :func:`~basis_bench.harness.sweep.run_group`) per group of
cells, as ``job(cells, spec_dict, paths_dict, events)``, carries the progress events the jobs put
on ``events`` back to the driver's ``on_event`` as they come, and returns every record the jobs
return. :func:`run_groups` picks one: this process (``local`` with ``workers=1``), a spawned
process pool (``local`` with more workers) or Ray (``ray``). The events are opaque tuples here.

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
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing.managers import SyncManager
from typing import TYPE_CHECKING, Any

from basis_bench.harness.records import record_path
from basis_bench.harness.spec import Cell, SweepError
from basis_bench.io import atomic_write_json

if TYPE_CHECKING:
    from basis_bench.harness.evaluate import Paths

__all__ = ["BACKENDS", "check_backend", "init_worker", "run_groups"]

BACKENDS = ("local", "ray")

Job = Callable[[list[dict], dict, dict, Any], list[dict]]
OnEvent = Callable[..., None]


def check_backend(backend: str, workers: int, address: str | None) -> str | None:
    """Refuse (``SweepError``) an unknown backend, a worker count that is not a positive integer,
    a missing Ray or an unreachable Ray address, before any work. Returns the address to give
    :func:`run_groups` (for Ray: ``address``, else ``RAY_ADDRESS``, else None)."""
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
    return address


def run_groups(
    backend: str,
    job: Job,
    groups: list[list[Cell]],
    spec_dict: dict,
    paths: Paths,
    *,
    workers: int,
    address: str | None,
    on_event: OnEvent,
) -> list[dict]:
    """Run ``job`` on every group with ``backend`` (checked by :func:`check_backend`); the
    records of all groups."""
    if backend == "ray":
        return _run_ray(job, groups, spec_dict, paths, workers, address, on_event)
    if workers == 1:
        return _run_here(job, groups, spec_dict, paths, on_event)
    return _run_pool(job, groups, spec_dict, paths, workers, on_event)


# ---------------------------------------------------------------------- events
class _ListQueue:
    """A queue for in-process runs: events go straight to ``on_event``."""

    def __init__(self, on_event: OnEvent):
        self.on_event = on_event

    def put(self, item) -> None:
        self.on_event(*item)


def _drain(events, on_event: OnEvent, timeout: float) -> None:
    try:
        item = events.get(timeout=timeout)
    except queue_module.Empty:
        return
    on_event(*item)
    while True:
        try:
            on_event(*events.get_nowait())
        except queue_module.Empty:
            return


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
    init_worker()


def init_worker() -> None:
    """One thread for torch and OpenMP, no window: what every job does first, wherever it runs."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    import torch

    torch.set_num_threads(1)


# ---------------------------------------------------------------------- local
def _run_here(job: Job, groups, spec_dict, paths: Paths, on_event: OnEvent) -> list[dict]:
    """The groups in order, in this process."""
    records: list[dict] = []
    for group in groups:
        records += job(
            [c.to_dict() for c in group], spec_dict, paths.to_dict(), _ListQueue(on_event)
        )
    return records


def _run_pool(
    job: Job, groups, spec_dict, paths: Paths, workers: int, on_event: OnEvent
) -> list[dict]:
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
                pool.submit(job, [c.to_dict() for c in g], spec_dict, paths.to_dict(), events)
                for g in groups
            }
            while pending:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(events, on_event, 0.05)
                for future in finished:
                    records += future.result()
            _drain(events, on_event, 0.05)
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


def _drain_ray(events, on_event: OnEvent) -> None:
    """Show the events waiting in a Ray queue (one batch: ``get(timeout=0)`` would miss them)."""
    waiting = events.qsize()
    if waiting:
        for item in events.get_nowait_batch(waiting):
            on_event(*item)


def _run_ray(
    job: Job, groups, spec_dict, paths: Paths, workers: int, address, on_event: OnEvent
) -> list[dict]:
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
        remote = ray.remote(num_cpus=1)(job)
        pending = [
            remote.remote([c.to_dict() for c in g], spec_dict, paths.to_dict(), events)
            for g in groups
        ]
        records: list[dict] = []
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=0.2)
            _drain_ray(events, on_event)
            for ref in ready:
                for record in ray.get(ref):
                    cell = Cell.from_dict(record["cell"])
                    atomic_write_json(record_path(paths.sweep_dir, cell), record)
                    records.append(record)
        _drain_ray(events, on_event)
        return records
    finally:
        if started:
            ray.shutdown()
        else:
            for ref in pending:
                ray.cancel(ref, force=True)
            if events is not None:
                events.shutdown()
