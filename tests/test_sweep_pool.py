"""The local process pool (``--workers 2``) and the sweep's failures: the pool's processes end
with the driver, even when the driver is SIGKILLed, instead of computing on for nobody (and
racing a rerun's writes); a SIGKILLed worker loses only its own cells, with a line that says so;
a second run into a running sweep's folder is refused; a write that fails (a full disk) stops
the sweep with a one-line error naming the path, exit 1."""

from __future__ import annotations

import argparse
import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rich.console import Console
from test_harness import FRUIT, REPO, SLOW_AGENT, slow_sweep_argv, tiny_spec

from basis_bench.harness import run_sweep
from basis_bench.harness.cli import add_harness_commands
from basis_bench.harness.records import read_record, record_path
from basis_bench.harness.sweep import LOCK_FILE, SweepLockedError, _sweep_lock
from basis_bench.harness.validate import validate_folder

pytestmark = pytest.mark.skipif(
    not Path("/proc/self/stat").exists(), reason="reads the process table from /proc"
)


def _state_and_parent(pid: int) -> tuple[str, int] | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    state, ppid = stat.rsplit(")", 1)[1].split()[:2]  # the name in parentheses may hold spaces
    return state, int(ppid)


def _alive(pid: int) -> bool:
    found = _state_and_parent(pid)
    return found is not None and found[0] != "Z"  # a zombie computes nothing


def _children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid``."""
    children = []
    for entry in Path("/proc").iterdir():
        found = _state_and_parent(int(entry.name)) if entry.name.isdigit() else None
        if found is not None and found[1] == pid and found[0] != "Z":
            children.append(int(entry.name))
    return children


def test_pool_processes_end_when_the_driver_is_sigkilled(tmp_path):
    agent = tmp_path / "slow_agent.py"
    agent.write_text(SLOW_AGENT)
    results = tmp_path / "results"
    argv = [
        sys.executable,
        "-c",
        "import sys; from tests.test_harness import cli; sys.exit(cli(*sys.argv[1:]))",
        "run",
        "--agent",
        f"{agent}:SlowAgent",
        "--envs",
        FRUIT,
        "--seeds",
        "2",
        "--demos",
        "10,20,30,40,50,60",
        "--eval-episodes",
        "1",
        "--heldout-episodes",
        "1",
        "--no-epic",
        "--irl-steps",
        "3",
        "--results",
        str(results),
        "--name",
        "orphans",
        "--workers",
        "2",
        "--quiet",
    ]
    driver = subprocess.Popen(
        argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    children: list[int] = []
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not list((results / "orphans").rglob("cells/*/*.json")):
            time.sleep(0.05)
        children = _children(driver.pid)  # after the kill their parent is someone else
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        # Two workers and the progress queue's server (and multiprocessing's resource tracker).
        assert len(children) >= 3, driver.stderr.read().decode()[-2000:]
        deadline = time.time() + 10
        while time.time() < deadline and any(_alive(c) for c in children):
            time.sleep(0.05)
        assert not [c for c in children if _alive(c)], "pool processes outlived the driver"
        # The killed driver's lock on the sweep folder died with it.
        with _sweep_lock(results / "orphans", Console(quiet=True)):
            pass
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
        for child in children:  # what a failing run left behind
            if _alive(child):
                try:
                    os.kill(child, signal.SIGKILL)
                except OSError:
                    pass


def _sweep_argv(agent: Path, results: Path, name: str, *extra: str) -> list[str]:
    return slow_sweep_argv(agent, results, name, "10,20,30", *extra)


def _child_env() -> dict:
    return dict(os.environ, PYTHONPATH=str(REPO), COLUMNS="400")


def _records(sweep: Path) -> list[Path]:
    return sorted(sweep.rglob("cells/*/*.json"))


def test_a_second_run_is_refused_and_a_sigkilled_worker_loses_only_its_cells(tmp_path):
    agent = tmp_path / "slow_agent.py"
    agent.write_text(SLOW_AGENT)
    results = tmp_path / "results"
    sweep = results / "held"
    argv = _sweep_argv(agent, results, "held", "--workers", "2", "--quiet")
    driver = subprocess.Popen(
        argv, cwd=REPO, env=_child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not _records(sweep):
            time.sleep(0.05)
        assert _records(sweep), "no record within 60 s"
        # A second run into the folder, while the first runs: refused at once, naming the pid.
        start = time.perf_counter()
        spec = tiny_spec([f"{agent}:SlowAgent"], demos=(10,))
        with pytest.raises(SweepLockedError, match=f"{sweep}.*in use.*pid {driver.pid}"):
            run_sweep(spec, sweep, console=Console(quiet=True), progress=False)
        assert time.perf_counter() - start < 5
        code, text = _cli(*argv[3:])  # the same command again: exit 2, one line
        assert code == 2 and f"error: {sweep} is in use" in text and f"pid {driver.pid}" in text
        # SIGKILL one worker: its cells fail with a line each, the other worker finishes.
        workers = [c for c in _children(driver.pid) if b"resource_tracker" not in _cmdline(c)]
        assert len(workers) == 2, workers
        os.kill(workers[0], signal.SIGKILL)
        out, err = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    assert driver.returncode == 1, out + err
    assert "Traceback" not in out + err
    lost = [line for line in out.splitlines() if line.startswith("failed:")]
    assert lost and all(f"its worker (pid {workers[0]}) was killed by SIGKILL" in x for x in lost)
    assert all("rerun to redo it" in line for line in lost), lost
    assert len(_records(sweep)) == 6 - len(lost)  # each lost cell has no record
    # The lock died with the driver; a rerun redoes exactly the lost cells.
    rerun = subprocess.run(
        argv, cwd=REPO, env=_child_env(), capture_output=True, text=True, timeout=120
    )
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert f"{6 - len(lost)} of 6 cells already have valid records" in rerun.stdout
    assert validate_folder(sweep)[sweep] == ([], 6)


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def test_the_lock_names_its_holder_and_is_released(tmp_path):
    sweep = tmp_path / "sweep"
    quiet = Console(quiet=True)
    with _sweep_lock(sweep, quiet):
        assert (sweep / LOCK_FILE).read_text().startswith(f"{os.getpid()} on ")
        with pytest.raises(SweepLockedError, match=f"pid {os.getpid()} on "):
            with _sweep_lock(sweep, quiet):
                pass
    with _sweep_lock(sweep, quiet):  # released on exit
        pass


def _cli(*argv: str) -> tuple[int, str]:
    parser = argparse.ArgumentParser(prog="basis-bench")
    add_harness_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(list(argv))
    console = Console(width=10_000, record=True, file=open(os.devnull, "w"))  # noqa: SIM115
    code = args.run(args, console)
    return code, console.export_text()


def _enospc(path):
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


@pytest.mark.parametrize("workers", [1, 2])
def test_a_record_that_cannot_be_written_stops_the_sweep(tmp_path, monkeypatch, workers):
    """The 3rd record write fails with ENOSPC: exit 1, one line naming the record's path and
    "disk full", no "ok" for that cell, and only the first 2 records exist."""
    import basis_bench.harness.sweep as sweep_module

    agent = tmp_path / "slow_agent.py"
    agent.write_text(SLOW_AGENT)
    written = []
    write = sweep_module.atomic_write_json

    def failing_write(path, data):
        if Path(path).parent.parent.name == "cells":
            written.append(Path(path))
            if len(written) == 3:
                raise _enospc(path)
        return write(path, data)

    monkeypatch.setattr(sweep_module, "atomic_write_json", failing_write)
    results = tmp_path / "results"
    argv = _sweep_argv(agent, results, "full", "--workers", str(workers), "--quiet")[3:]
    code, out = _cli(*argv)
    assert code == 1, out
    third = written[2]
    errors = [line for line in out.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, out
    assert f"({third})" in errors[0] and "disk full (ENOSPC)" in errors[0], out
    assert "2 of 6 cells have records" in errors[0] and "resume" in errors[0], out
    assert third.stem not in "".join(line for line in out.splitlines() if line.startswith("ok"))
    assert _records(results / "full") == sorted(written[:2])
    assert "done:" not in out and "Traceback" not in out


@pytest.mark.parametrize("what", ["manifest", "dataset", "cache"])
def test_other_writes_that_fail_stop_the_sweep(tmp_path, monkeypatch, what):
    """The manifest, a dataset or a pre-trained state (cache) that cannot be written: exit 1,
    one line saying what, where and "disk full"."""
    import basis_bench.agents.cache as cache
    import basis_bench.harness.data as data
    import basis_bench.harness.sweep as sweep_module

    if what == "manifest":
        monkeypatch.setattr(sweep_module, "atomic_write_json", lambda p, d: _raise(_enospc(p)))
        expected = ["the sweep's manifest", "manifest.json"]
    elif what == "dataset":
        where = tmp_path / "results" / "datasets" / "basis-bench"
        monkeypatch.setattr(data, "ensure_dataset", lambda *a, **k: _raise(_enospc(where)))
        expected = [f"the demonstrations of {FRUIT} test seed 0", str(where)]
    else:
        monkeypatch.setattr(cache, "atomic_write_bytes", lambda p, b: _raise(_enospc(p)))
        expected = ["OSError", "cache"]
    argv = [
        "run",
        "--agents",
        "basis",
        "--envs",
        FRUIT,
        "--seeds",
        "1",
        "--demos",
        "20,60",
        "--pretrain-steps",
        "256",
        "--irl-steps",
        "3",
        "--eval-episodes",
        "1",
        "--heldout-episodes",
        "1",
        "--no-epic",
        "--results",
        str(tmp_path / "results"),
        "--name",
        "w",
        "--quiet",
    ]
    code, out = _cli(*argv)
    assert code == 1, out
    errors = [line for line in out.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "disk full" in errors[0] and "Traceback" not in out, out
    for word in expected:
        assert word in errors[0], (word, out)
    if what == "cache":  # the cell's failed record is written, and the sweep stops there
        records = [read_record(p) for p in _records(tmp_path / "results" / "w")]
        assert [r["status"] for r in records] == ["failed"]
        assert "1 of 2 cells have records" in errors[0]


def _raise(error):
    raise error


def test_records_are_written_by_the_driver_for_the_pool(tmp_path):
    """With the pool, the records come back to the driver, which writes them (the path every
    write failure is seen on)."""
    agent = tmp_path / "slow_agent.py"
    agent.write_text(SLOW_AGENT)
    spec = tiny_spec([f"{agent}:SlowAgent", f"{agent}:BrokenAgent"], demos=(20,))
    sweep = tmp_path / "sweep"
    result = run_sweep(spec, sweep, workers=2, console=Console(quiet=True), progress=False)
    assert result.ran == 2 and result.failed == [spec.cells()[1].cell_id]
    assert "RuntimeError: this agent always fails" in result.reasons[spec.cells()[1].cell_id]
    assert read_record(record_path(sweep, spec.cells()[0]))["status"] == "ok"
