"""The basis-bench command line."""

import json
import os
import subprocess
import sys

import pytest

from basis_bench.cli import main


def test_envs_lists_every_env_and_task(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    for word in ("BasisFruit-v1", "BasisHighway-v0", "BasisRoundabout-v0", "train/9", "test"):
        assert word in out
    assert "orange" in out and "preferred" in out


def test_console_script_is_installed():
    result = subprocess.run(
        [sys.executable, "-m", "basis_bench.cli", "envs"], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert "BasisRoundabout-v0" in result.stdout


def test_piped_tables_are_not_cut_to_80_columns():
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    result = subprocess.run(
        [sys.executable, "-m", "basis_bench.cli", "envs"], capture_output=True, text=True, env=env
    )
    assert result.returncode == 0, result.stderr
    assert "…" not in result.stdout  # rich's mark of a cell it had to cut


def test_perf_json(capsys):
    assert main(["perf", "--json", "--scale", "0.02", "--only", "layer"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["machine"]["cpu_count"] >= 1
    names = [r["subject"] for r in report["results"]]
    assert names == ["BasisFruit-v1", "BasisHighway-v0", "BasisRoundabout-v0"]
    for r in report["results"]:
        assert r["ratio"] == pytest.approx(r["subject_steps_per_s"] / r["reference_steps_per_s"])


def test_perf_refuses_a_bad_scale(capsys):
    with pytest.raises(SystemExit):
        main(["perf", "--scale", "0"])
    assert "must be a positive number" in capsys.readouterr().err


def test_perf_all_comparisons_tiny(capsys):
    assert main(["perf", "--json", "--scale", "0.01", "--only", "batched,fast-highway,async"]) == 0
    report = json.loads(capsys.readouterr().out)
    names = [r["name"] for r in report["results"]]
    assert names[0].startswith("BasisFruit-v1 batched")
    assert any("async" in n for n in names)
    assert all(r["ratio"] > 0 for r in report["results"])
