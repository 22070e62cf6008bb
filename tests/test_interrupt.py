"""SIGINT (Ctrl-C) or SIGTERM to a sweep's driver stops it within seconds: the running cells are
dropped (no partial record, no temporary file), it says what finished and the command that
resumes, exits 130 without a traceback, and that command completes the sweep."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_harness import REPO, SLOW_AGENT, slow_sweep_argv

from basis_bench.harness.records import read_record
from basis_bench.harness.validate import validate_folder

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX signals and process groups")


PATIENT_AGENT = SLOW_AGENT.replace("time.sleep(0.6)", "time.sleep(2.0)")
"""The slow agent with 2 s fits: the signal must land while cells are left, even when a loaded
machine lets the test see the first record only seconds after it was written."""
assert PATIENT_AGENT != SLOW_AGENT


def _argv(agent: Path, results: Path, workers: int) -> list[str]:
    return slow_sweep_argv(
        agent, results, "stop", "10,20,30,40", "--workers", str(workers), "--quiet"
    )


def _records(sweep: Path) -> list[Path]:
    return sorted(sweep.rglob("cells/*/*.json"))


def _default_sigint() -> None:
    """SIGINT not ignored in the driver, so Python installs Ctrl-C's handler: a test run as a
    shell's background job (``pytest &``) inherits SIGINT ignored, and a sweep keeps an ignored
    signal ignored, on purpose."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_then_signal(argv, sweep: Path, send) -> tuple[subprocess.Popen, str, str, float]:
    """Start the sweep in its own process group, ``send`` (``(pid) -> None``) once it wrote its
    first record, and return the process, its output and the seconds it took to end."""
    env = dict(os.environ, PYTHONPATH=str(REPO), COLUMNS="10000")
    driver = subprocess.Popen(
        argv,
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_default_sigint,
    )
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not _records(sweep) and driver.poll() is None:
            time.sleep(0.05)
        assert _records(sweep), driver.communicate()[1][-2000:] if driver.poll() else "no record"
        start = time.perf_counter()
        send(driver.pid)
        out, err = driver.communicate(timeout=30)
        return driver, out, err, time.perf_counter() - start
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()


def _check_stopped(driver, out: str, err: str, seconds: float, signame: str, argv) -> str:
    assert driver.returncode == 130, out + err
    assert seconds < 10, f"took {seconds:.1f} s to stop"
    assert "Traceback" not in out + err, out + err
    lines = [line for line in out.splitlines() if line.startswith("interrupted:")]
    assert len(lines) == 1, out
    line = lines[0]
    assert f"stopped by {signame}" in line and "cells have records" in line, line
    command = "basis-bench " + " ".join(argv[3:])
    assert line.endswith(f"resume with: {command}"), line
    return line


def test_sigint_to_a_pool_sweep_stops_it_and_the_command_resumes_it(tmp_path):
    """Ctrl-C in a terminal: SIGINT to the whole process group (the driver and its workers)."""
    agent = tmp_path / "slow_agent.py"
    agent.write_text(PATIENT_AGENT)
    results = tmp_path / "results"
    sweep = results / "stop"
    argv = _argv(agent, results, workers=2)
    driver, out, err, seconds = _start_then_signal(
        argv, sweep, lambda pid: os.killpg(pid, signal.SIGINT)
    )
    line = _check_stopped(driver, out, err, seconds, "SIGINT", argv)
    kept = _records(sweep)
    assert 1 <= len(kept) < 8
    assert f"{len(kept)} of 8 cells have records" in line
    assert "running cell(s) dropped" in line  # two workers, a group each
    assert not list(sweep.rglob("*.tmp")) and not list((results / "cache").glob(".*"))
    for path in kept:
        assert read_record(path)["status"] == "ok"
    # What finished was said, cell by cell, before the stop.
    assert sum(line.startswith("ok ") for line in out.splitlines()) == len(kept), out
    rerun = subprocess.run(
        argv,
        cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert f"{len(kept)} of 8 cells already have valid records" in rerun.stdout
    assert validate_folder(sweep)[sweep] == ([], 8)


def test_sigterm_to_an_in_process_sweep_stops_it(tmp_path):
    """SIGTERM to the driver alone (``kill PID``), the cells running in the driver itself."""
    agent = tmp_path / "slow_agent.py"
    agent.write_text(PATIENT_AGENT)
    results = tmp_path / "results"
    sweep = results / "stop"
    argv = _argv(agent, results, workers=1)
    driver, out, err, seconds = _start_then_signal(
        argv, sweep, lambda pid: os.kill(pid, signal.SIGTERM)
    )
    line = _check_stopped(driver, out, err, seconds, "SIGTERM", argv)
    kept = _records(sweep)
    assert f"{len(kept)} of 8 cells have records" in line and len(kept) < 8
    assert not list(sweep.rglob("*.tmp"))
    assert all(read_record(p)["status"] == "ok" for p in kept)


_SIGTERM_IN_A_FINALIZER = """
import signal, sys, time, weakref
from basis_bench.harness.backends import _worker_signals
_worker_signals()
class Thing:
    pass
thing = Thing()
ref = weakref.ref(thing, lambda _: signal.raise_signal(signal.SIGTERM))
try:
    del thing  # the callback runs here: the SIGTERM's SystemExit cannot leave it
    time.sleep(60)
finally:
    print("cleaned up", flush=True)
"""


def test_a_pool_worker_ends_on_a_sigterm_that_lands_in_a_finalizer():
    """A SIGTERM handled inside a weakref callback cannot unwind the worker from there: it is
    sent again once outside, so the worker still ends through its cleanups, without the
    "Exception ignored ... Traceback" Python prints for an exception raised in a finalizer."""
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", _SIGTERM_IN_A_FINALIZER],
        cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 128 + signal.SIGTERM, done.stdout + done.stderr
    assert done.stdout.strip() == "cleaned up" and done.stderr == "", done.stderr
    # not the 60 s sleep (the bound leaves room for the import on a loaded machine: 9.6 s seen)
    assert time.perf_counter() - start < 45


def test_a_signal_while_a_record_is_written_stops_the_sweep_after_the_write():
    """The stop message counts records from what the driver wrote and said: a signal landing
    between a record's write and its ``ok`` line (seen once in CI: 2 records, 1 line) is held
    until both are done, then raised."""
    from basis_bench.harness.sweep import _SIGNALS_WAIT, _interrupt_on_signals, _Signalled

    steps = []
    with pytest.raises(_Signalled, match="SIGTERM"), _interrupt_on_signals():
        with _SIGNALS_WAIT:
            signal.raise_signal(signal.SIGTERM)
            steps.append("written")
            with _SIGNALS_WAIT:  # nested: held until the outermost ends
                steps.append("counted")
            steps.append("announced")
        steps.append("after")  # never reached: the stop is raised on leaving
    assert steps == ["written", "counted", "announced"]
    # outside: raised at once (SIGTERM: a background test run inherits SIGINT ignored)
    with pytest.raises(_Signalled), _interrupt_on_signals():
        signal.raise_signal(signal.SIGTERM)
        steps.append("never")
    assert steps[-1] == "announced" and _SIGNALS_WAIT.held is None
