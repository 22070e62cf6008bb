"""Backends: how the groups of a sweep's cells are executed.

A backend runs one job (the sweep's :func:`~basis_bench.harness.sweep.run_job`) per group of
cells, as ``job(cells, spec_dict, paths_dict, events)``, and carries the events the jobs put on
``events`` back to the driver's ``on_event(kind, cell_id, a, b)`` as they come. :func:`run_groups`
picks one: this process (``local`` with ``workers=1``), a pool of spawned processes (``local``
with more workers) or Ray (``ray``). The same machinery runs the sweep's preparation (one unit
per group, beside the cells' groups): a "cell" here is anything with a ``cell_id`` and a
``to_dict()``. The events are opaque here but for these kinds:

* ``("record", cell_id, record, None)``, put by the job when a cell ends: the driver writes the
  record (so every record is written by one process, which sees every write failure);
* ``("skipped", cell_id, None, None)``, put by the job for a cell it did not start (a time
  limit): the cell is settled without a record, and not lost;
* ``("lost", cell_id, reason, None)``, put by the backend for each cell of a group that ended
  without a record: its worker died (SIGKILLed, out of memory, ...), or its job raised. The
  reason is one line; the cell is redone by the next run.

An exception raised by ``on_event`` (a record that cannot be written) or a signal stops the
backend at once: the running groups are dropped (their cells have no record), the workers end.

**The pool** holds ``workers`` processes, each fed one group at a time through its own pipe and
sending its events back through it, so a worker killed in the middle of a message spoils only
its own pipe. Its processes end with the driver, even when the driver is SIGKILLed
(:func:`_end_with_parent`), so none of them goes on computing for nobody; they ignore SIGINT (a
terminal's Ctrl-C reaches the whole process group: the driver alone decides), and when the
driver stops early they get SIGTERM, which ends them through their cleanups (temporary files,
staging folders), then SIGKILL after :data:`STOP_GRACE_S`.

**Ray** (``pip install 'ray>=2.9'``, part of the ``dev`` and ``ray`` extras) runs the same groups
as Ray tasks and gives the same records. Without an ``address`` (nor ``RAY_ADDRESS``) it starts a
local instance with ``workers`` CPUs and no dashboard, and shuts it down at the end; with one
(``HOST:PORT`` of a cluster's head, ``auto``, or ``ray://HOST:PORT``) it connects to that cluster,
whose nodes must have basis-bench installed and see the results folder (a shared file system: the
datasets prepared here are read there). An address where nothing listens is refused before any
work. Ray's usage statistics are off unless ``RAY_USAGE_STATS_ENABLED`` says otherwise.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import wait as wait_for
from typing import TYPE_CHECKING, Any

from basis_bench.harness.spec import Cell, SweepError

if TYPE_CHECKING:
    from basis_bench.harness.evaluate import Paths

__all__ = [
    "BACKENDS",
    "STOP_GRACE_S",
    "SweepAborted",
    "check_backend",
    "event_sender",
    "init_worker",
    "run_groups",
]

BACKENDS = ("local", "ray")

STOP_GRACE_S = 3.0
"""Seconds the pool's workers get to end after SIGTERM, before SIGKILL."""

Job = Callable[[list[dict], dict, dict, Any], list[dict]]
OnEvent = Callable[..., None]


class SweepAborted(SweepError):
    """A sweep stopped midway (a record that cannot be written, a backend that broke): the
    command line exits with :attr:`exit_code`, 1. The records written so far stay valid."""

    exit_code = 1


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
) -> None:
    """Run ``job`` on every group with ``backend`` (checked by :func:`check_backend`), every
    event to ``on_event``: each cell ends with a ``record`` or a ``lost`` event."""
    tracker = _Tracker(groups, on_event)
    if backend == "ray":
        _run_ray(job, groups, spec_dict, paths, workers, address, tracker)
    elif workers == 1:
        _run_here(job, groups, spec_dict, paths, tracker)
    else:
        _run_pool(job, groups, spec_dict, paths, workers, tracker)


# ---------------------------------------------------------------------- events
class _Tracker:
    """Passes events on and knows, per group, the cells that started and that have a record,
    so that a group that ends early can say which cells it lost."""

    def __init__(self, groups: list[list[Cell]], on_event: OnEvent):
        self.groups = [[c.cell_id for c in group] for group in groups]
        self.on_event = on_event
        self.recorded: set[str] = set()
        self.started: set[str] = set()

    def event(self, kind, cell_id=None, a=None, b=None) -> None:
        if kind == "record":
            if cell_id in self.recorded:
                return
            self.on_event(kind, cell_id, a, b)  # may raise (the record cannot be written)
            self.recorded.add(cell_id)
            return
        if kind == "start":
            self.started.add(cell_id)
        elif kind == "skipped":  # not started (the time limit): settled, not lost
            self.recorded.add(cell_id)
        self.on_event(kind, cell_id, a, b)

    def end_group(self, index: int, records=(), why: str | None = None) -> None:
        """Group ``index`` ended: deliver the records it returned that no event brought, and
        report its cells without a record as lost (``why``: what happened to it)."""
        for record in records or ():
            self.event("record", record["cell_id"], record, None)
        for cell_id in self.groups[index]:
            if cell_id in self.recorded:
                continue
            if why is None:
                reason = "its group ended without its record (rerun to redo it)"
            elif cell_id in self.started:
                reason = f"{why} while running it; it has no record (rerun to redo it)"
            else:
                reason = f"{why} before it started; it has no record (rerun to redo it)"
            self.recorded.add(cell_id)  # not recorded, but settled
            self.on_event("lost", cell_id, reason, None)


class _ListQueue:
    """A queue for in-process runs: events go straight to the tracker."""

    def __init__(self, tracker: _Tracker):
        self.tracker = tracker

    def put(self, item) -> None:
        self.tracker.event(*item)


class _PipeQueue:
    """A pool worker's ``events``: each event goes down the worker's own pipe."""

    def __init__(self, connection):
        self.connection = connection

    def put(self, item) -> None:
        self.connection.send(("event", item))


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


def init_worker() -> None:
    """One thread for torch and OpenMP, no window: what every job does first, wherever it runs."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    import torch

    torch.set_num_threads(1)


def event_sender(events) -> Callable[..., None]:
    """A job's ``emit(*event)``: puts the event on ``events`` (nothing without one), and says
    nothing once the driver is gone (the job's process ends with it)."""

    def emit(*item) -> None:
        if events is None:
            return
        try:
            events.put(item)
        except (OSError, EOFError):
            pass

    return emit


def _exit_on_sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)  # unwinds through the cleanups; exits without a traceback


def _redeliver_sigterm(unraisable) -> None:
    """A pool worker's ``sys.unraisablehook``. A SIGTERM whose handler ran inside a finalizer (a
    weakref callback, a ``__del__``) raised a SystemExit that Python can only print and drop:
    send the SIGTERM again in 10 ms, from a thread, so it lands outside the finalizer and ends
    the worker through its cleanups. Any other unraisable exception is printed as usual."""
    if not issubclass(unraisable.exc_type, SystemExit):
        sys.__unraisablehook__(unraisable)
        return
    main = threading.main_thread().ident
    threading.Timer(0.01, signal.pthread_kill, (main, signal.SIGTERM)).start()


def _worker_signals() -> None:
    """A pool worker ignores SIGINT (inherited already; the driver decides) and ends on SIGTERM
    through its cleanups, even one that arrives inside a finalizer."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    sys.unraisablehook = _redeliver_sigterm


def _pool_worker(parent_pid: int, job: Job, connection) -> None:
    """A pool process: run the groups the driver sends until it sends ``None`` or goes."""
    _end_with_parent(parent_pid)
    _worker_signals()
    init_worker()
    events = _PipeQueue(connection)
    while True:
        try:
            task = connection.recv()
        except (EOFError, OSError):  # the driver is gone
            return
        if task is None:
            return
        index, cells, spec_dict, paths_dict = task
        why = None
        try:
            job(cells, spec_dict, paths_dict, events)
        except Exception as error:  # run_cell records its own; this is the job's frame failing
            why = f"its group's job failed ({type(error).__name__}: {error})"
        try:
            connection.send(("end", (index, why)))
        except (EOFError, OSError):
            return


@contextlib.contextmanager
def _children_ignore_sigint():
    """Start processes with SIGINT ignored (they inherit it): a terminal's Ctrl-C, sent to the
    whole process group, then reaches the driver alone, even while the children still import.
    The driver's own handler is back as soon as the processes are started (milliseconds)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _how_it_ended(exitcode: int | None) -> str:
    if exitcode is None:
        return "stopped answering"
    if exitcode < 0:
        try:
            return f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"was killed by signal {-exitcode}"
    return f"exited with code {exitcode}"


def _stop_processes(processes: list, grace: float = STOP_GRACE_S) -> None:
    """SIGTERM the live ``processes``, give them ``grace`` seconds together, SIGKILL the rest."""
    live = [p for p in processes if p.exitcode is None]
    for process in live:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            process.terminate()
    deadline = time.monotonic() + grace
    for process in live:
        process.join(max(0.0, deadline - time.monotonic()))
    for process in live:
        if process.exitcode is None:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                process.kill()
            process.join(1.0)


# ---------------------------------------------------------------------- local
def _run_here(job: Job, groups, spec_dict, paths: Paths, tracker: _Tracker) -> None:
    """The groups in order, in this process."""
    for index, group in enumerate(groups):
        records = job([c.to_dict() for c in group], spec_dict, paths.to_dict(), _ListQueue(tracker))
        tracker.end_group(index, records)


class _Worker:
    def __init__(self, context, job: Job, driver: int):
        self.connection, child_end = context.Pipe(duplex=True)
        self.process = context.Process(
            target=_pool_worker, args=(driver, job, child_end), name="basis-bench-worker"
        )
        with _children_ignore_sigint():
            self.process.start()
        child_end.close()
        self.group: int | None = None


def _run_pool(job: Job, groups, spec_dict, paths: Paths, workers: int, tracker: _Tracker) -> None:
    context = multiprocessing.get_context("spawn")  # fork is unsafe with torch's threads
    driver = os.getpid()
    paths_dict = paths.to_dict()
    todo = deque(range(len(groups)))
    pool: list[_Worker] = []
    try:
        while todo or any(w.group is not None for w in pool):
            for worker in [w for w in pool if w.group is None]:
                if worker.process.exitcode is not None:  # died while idle: replaced below
                    _retire(worker, pool)
                elif todo and not _give(worker, todo.popleft(), groups, spec_dict, paths_dict):
                    todo.appendleft(worker.group)
                    worker.group = None
                    _retire(worker, pool)
            while todo and len(pool) < workers:
                worker = _Worker(context, job, driver)
                pool.append(worker)
                if not _give(worker, todo.popleft(), groups, spec_dict, paths_dict):
                    raise SweepAborted(
                        f"a worker process (pid {worker.process.pid}) "
                        f"{_how_it_ended(worker.process.exitcode)} as it started"
                    )
            busy = [w for w in pool if w.group is not None]
            ready = wait_for(
                [w.connection for w in busy] + [w.process.sentinel for w in busy], timeout=0.5
            )
            for worker in busy:
                if worker.connection not in ready and worker.process.sentinel not in ready:
                    continue
                if _read(worker, tracker):
                    continue
                # Its pipe ended: the worker is gone, with or without a group.
                worker.process.join(1.0)
                _retire(worker, pool)
                if worker.group is not None:
                    index, worker.group = worker.group, None
                    how = _how_it_ended(worker.process.exitcode)
                    tracker.end_group(index, why=f"its worker (pid {worker.process.pid}) {how}")
        for worker in pool:
            with contextlib.suppress(OSError):
                worker.connection.send(None)
        for worker in pool:
            worker.process.join(STOP_GRACE_S)
    finally:
        _stop_processes([w.process for w in pool])
        for worker in pool:
            worker.connection.close()


def _retire(worker: _Worker, pool: list[_Worker]) -> None:
    """Take a dead (or broken) worker out of the pool, making sure it has ended."""
    pool.remove(worker)
    _stop_processes([worker.process], grace=0.0)
    worker.connection.close()


def _give(worker: _Worker, index: int, groups, spec_dict: dict, paths_dict: dict) -> bool:
    """Send group ``index`` to ``worker``; False when its pipe is broken (it died)."""
    worker.group = index
    cells = [c.to_dict() for c in groups[index]]
    try:
        worker.connection.send((index, cells, spec_dict, paths_dict))
    except OSError:
        return False
    return True


def _read(worker: _Worker, tracker: _Tracker) -> bool:
    """Handle what ``worker`` sent; False when its pipe has ended (the process is gone)."""
    try:
        while worker.connection.poll():
            kind, payload = worker.connection.recv()
            if kind == "event":
                tracker.event(*payload)
            else:  # "end": its group is done
                index, why = payload
                worker.group = None
                tracker.end_group(index, why=why)
    except (EOFError, OSError):
        return False
    return worker.process.exitcode is None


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


def _drain_ray(events, tracker: _Tracker) -> None:
    """Pass on the events waiting in a Ray queue (one batch: ``get(timeout=0)`` would miss them)."""
    waiting = events.qsize()
    if waiting:
        for item in events.get_nowait_batch(waiting):
            tracker.event(*item)


def _ray_task(job: Job, cells: list[dict], spec_dict: dict, paths_dict: dict, events):
    """A Ray task: ``job`` on one group (``ray.remote`` takes functions, not partials)."""
    return job(cells, spec_dict, paths_dict, events)


def _run_ray(
    job: Job, groups, spec_dict, paths: Paths, workers: int, address, tracker: _Tracker
) -> None:
    """The same jobs as the pool, as Ray tasks. Events come back through a Ray queue, and each
    task returns its records too (delivered if no event brought them). Pending tasks are
    cancelled if the driver stops early."""
    import ray
    from ray.util.queue import Queue

    started = _connect_ray(address, workers)
    events = None
    pending: list = []
    try:
        events = Queue(actor_options={"num_cpus": 0})
        remote = ray.remote(num_cpus=1)(_ray_task)
        index_of = {}
        for index, group in enumerate(groups):
            cells = [c.to_dict() for c in group]
            ref = remote.remote(job, cells, spec_dict, paths.to_dict(), events)
            index_of[ref] = index
            pending.append(ref)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=0.2)
            _drain_ray(events, tracker)
            for ref in ready:
                try:
                    records = ray.get(ref)
                except Exception as error:  # a crashed worker, a task that raised
                    first = str(error).strip().splitlines()[0] if str(error).strip() else ""
                    why = f"its Ray task failed ({type(error).__name__}: {first})"
                    tracker.end_group(index_of[ref], why=why)
                else:
                    tracker.end_group(index_of[ref], records)
        _drain_ray(events, tracker)
    finally:
        if started:
            ray.shutdown()
        else:
            for ref in pending:
                ray.cancel(ref, force=True)
            if events is not None:
                events.shutdown()
