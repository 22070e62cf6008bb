"""The local process pool (``--workers 2``): its processes end with the driver, even when the
driver is SIGKILLed, instead of computing on for nobody (and racing a rerun's writes)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_harness import FRUIT, REPO, SLOW_AGENT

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
