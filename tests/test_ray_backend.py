"""``basis-bench run --backend ray``: a small sweep through a local Ray instance gives the records
of the local process pool; resume, failing cells and an unreachable ``--address``.

Ray starts a few processes of its own (a few seconds) and the sweeps are the harness tests' tiny
ones, so the file runs in well under a minute.
"""

from __future__ import annotations

import os
import socket
import time

# Before Ray is imported: no usage statistics, and a local instance that listens on the loopback
# address only (Ray otherwise binds it to the machine's outward address; the variable has that
# effect on Linux too, where it only decides which address a local node uses).
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import argparse  # noqa: E402

import pytest  # noqa: E402
import ray  # noqa: E402
from rich.console import Console  # noqa: E402
from test_harness import FRUIT, SLOW_AGENT, cli, tiny_spec  # noqa: E402

from basis_bench.harness import SweepError, run_sweep  # noqa: E402
from basis_bench.harness.cli import add_harness_commands  # noqa: E402
from basis_bench.harness.records import read_json, read_record, record_path  # noqa: E402
from basis_bench.harness.validate import validate_folder  # noqa: E402

pytestmark = pytest.mark.slow

TINY_ARGS = (
    "--envs",
    FRUIT,
    "--seeds",
    "2",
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
)


@pytest.fixture
def agent_file(tmp_path):
    path = tmp_path / "slow_agent.py"
    path.write_text(SLOW_AGENT)
    return path


@pytest.fixture
def no_ray():
    """Neither a Ray instance of an earlier test nor a cluster address from the environment."""
    if ray.is_initialized():
        ray.shutdown()
    saved = os.environ.pop("RAY_ADDRESS", None)
    yield
    if ray.is_initialized():
        ray.shutdown()
    if saved is not None:
        os.environ["RAY_ADDRESS"] = saved


def _by_cell(sweep_dir) -> dict[str, dict]:
    records = [read_record(p) for p in sorted((sweep_dir / "cells").rglob("*.json"))]
    by_cell = {r["cell_id"]: r for r in records}
    assert len(by_cell) == len(records), "a cell has more than one record"
    return by_cell


def test_ray_backend_gives_the_records_of_the_local_pool(tmp_path, no_ray):
    # Two results roots: sweeps under one root share pre-trained states (and would differ in
    # which cells pre-trained).
    def run(name: str, *extra: str) -> int:
        root = str(tmp_path / name)
        argv = ["--agents", "basis,bc", "--results", root, "--name", name, "--workers", "2"]
        return cli("run", *TINY_ARGS, *argv, *extra)

    # Through the CLI, with the progress display (its events come back through a Ray queue).
    assert run("ray", "--backend", "ray") == 0
    assert not ray.is_initialized(), "the sweep started Ray, so it must shut it down"
    assert run("pool", "--quiet") == 0

    ray_sweep, pool_sweep = tmp_path / "ray" / "ray", tmp_path / "pool" / "pool"
    cells = read_json(ray_sweep / "manifest.json")["cells"]
    assert cells == read_json(pool_sweep / "manifest.json")["cells"] and len(cells) == 8
    on_ray, in_pool = _by_cell(ray_sweep), _by_cell(pool_sweep)
    assert sorted(on_ray) == sorted(in_pool) == sorted(cells)
    for cell_id in cells:
        a, b = on_ray[cell_id], in_pool[cell_id]
        assert a["status"] == b["status"] == "ok", (a["error"], b["error"])
        assert a["metrics"] == b["metrics"], cell_id
        assert a["settings_sha256"] == b["settings_sha256"]
        assert a["dataset"] == b["dataset"] and a["budgets_used"] == b["budgets_used"]
        assert a["timing"]["pretrain_cached"] == b["timing"]["pretrain_cached"]
    for sweep in (ray_sweep, pool_sweep):
        assert validate_folder(sweep) == {sweep: ([], 8)}
    assert cli("validate", str(ray_sweep)) == 0


def test_ray_sweep_records_failures_and_resumes_on_a_running_instance(tmp_path, agent_file, no_ray):
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    spec = tiny_spec([f"{agent_file}:SlowAgent", f"{agent_file}:BrokenAgent"], demos=(20, 40))
    sweep = tmp_path / "sweep"
    quiet = Console(quiet=True)
    result = run_sweep(spec, sweep, backend="ray", console=quiet, progress=False)
    assert result.ran == 4 and len(result.failed) == 2
    assert ray.is_initialized(), "a Ray instance the sweep did not start stays up"
    slow, broken = spec.cells()[0], spec.cells()[2]
    record = read_record(record_path(sweep, broken))
    assert record["status"] == "failed" and "always fails" in record["error"]["traceback"]
    assert validate_folder(sweep)[sweep][1] == 2

    record_path(sweep, slow).unlink()
    kept = read_record(record_path(sweep, spec.cells()[1]))["provenance"]["created"]
    again = run_sweep(spec, sweep, backend="ray", console=quiet, progress=False)
    assert again.skipped == 1 and again.ran == 3 and len(again.failed) == 2
    assert sorted(again.redone) == sorted(c.cell_id for c in spec.cells()[2:])
    assert read_record(record_path(sweep, slow))["status"] == "ok"
    assert read_record(record_path(sweep, spec.cells()[1]))["provenance"]["created"] == kept
    assert len(_by_cell(sweep)) == 4


def _closed_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize(
    "address, message",
    [
        ("127.0.0.1:{port}", "cannot reach a Ray cluster at 127.0.0.1:"),
        ("ray://127.0.0.1:{port}", "cannot reach a Ray cluster at ray://127.0.0.1:"),
        ("127.0.0.1", "expected HOST:PORT"),
    ],
)
def test_an_unreachable_address_is_refused_before_any_work(tmp_path, no_ray, address, message):
    results = tmp_path / "results"
    address = address.format(port=_closed_port())
    parser = argparse.ArgumentParser(prog="basis-bench")
    add_harness_commands(parser.add_subparsers(dest="command", required=True))
    argv = ["run", "--agents", "bc", *TINY_ARGS, "--results", str(results), "--quiet"]
    args = parser.parse_args([*argv, "--backend", "ray", "--address", address])
    console = Console(width=300, record=True)
    start = time.perf_counter()
    assert args.run(args, console) == 2
    assert time.perf_counter() - start < 20
    assert message in console.export_text()
    assert not results.exists() and not ray.is_initialized()


def test_ray_address_from_the_environment_is_checked_too(tmp_path, no_ray, monkeypatch):
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{_closed_port()}")
    with pytest.raises(SweepError, match="cannot reach a Ray cluster"):
        run_sweep(tiny_spec(["bc"]), tmp_path / "sweep", backend="ray", progress=False)
    assert not (tmp_path / "sweep").exists()
