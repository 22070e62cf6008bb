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


def test_envs_lists_each_env_s_val_task(capsys):
    import basis_bench

    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "validation tasks" in out and "choose hyper-parameters on the val task" in out
    rows = [line for line in out.splitlines() if line.strip("│┃ ").startswith("val ")]
    assert len(rows) == 3  # one row per env, role val
    for row, env_id in zip(rows, basis_bench.ENV_IDS):
        cells = [c.strip() for c in row.strip("│┃").split("│")]
        val = basis_bench.task_space(env_id).task("val")
        assert cells[:2] == ["val", "val"]
        assert cells[2:] == [f"{v:g}" for v in (*val.weights.values(), *val.params.values())]


def test_demos_make_val(tmp_path, capsys):
    args = ["demos", "make", "--env", "BasisFruit-v1", "--task", "val", "--episodes", "1"]
    assert main([*args, "--root", str(tmp_path)]) == 0
    dataset_id = capsys.readouterr().out.split("wrote ")[1].split(":")[0].strip()
    assert dataset_id == "basis-bench/fruit-val-planner-t0p01-s0-v1"
    assert main(["demos", "show", dataset_id, "--root", str(tmp_path), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["task"]["name"] == "val"
    assert shown["task"]["weights"] == {"red": 0.0, "orange": 0.65, "green": 0.35}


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


@pytest.mark.slow  # fits and rolls out every agent
def test_perf_times_every_agents_evaluation_both_ways(capsys):
    from basis_bench.agents.registry import AGENTS

    assert main(["perf", "--json", "--scale", "0.01", "--only", "evaluate"]) == 0
    report = json.loads(capsys.readouterr().out)["results"]
    assert [r["name"].split(" ")[0] for r in report] == list(AGENTS)
    assert {(r["reference"], r["subject"]) for r in report} == {("one at a time", "lockstep")}
    assert all(r["ratio"] > 0 for r in report)


def test_perf_compares_every_built_in_env_and_only_registered_ones():
    from basis_bench import perf
    from basis_bench.envs import ENV_IDS, env_ids

    assert set(perf.COMPARED_AGAINST) == set(ENV_IDS)
    assert set(perf.COMPARED_AGAINST) <= set(env_ids())
    # the driving envs have a stock simulator to time the fast road and the wrapper against
    stocked = [e for e, row in perf.COMPARED_AGAINST.items() if row.stock is not None]
    assert [e for e, row in perf.COMPARED_AGAINST.items() if row.fast_road_steps] == stocked


def _run_spec(*argv):
    from basis_bench.cli import build_parser
    from basis_bench.harness.cli import build_spec

    return build_spec(build_parser().parse_args(["run", *argv]))


def test_fruit_5seed_profiles():
    """The 5-seed Fruit measurement: every agent, iq-learn and iq-learn-offline among them, on
    the paper's budgets, whose online env steps only iq-learn uses; its iq-learn row alone."""
    from basis_bench.agents.basis import BasisConfig
    from basis_bench.envs import env_card
    from basis_bench.harness.profiles import PAPER_AGENTS

    paper = env_card("BasisFruit-v1").budgets_for("paper")
    spec, skipped, _, show = _run_spec("--profile", "fruit-5seed")
    assert spec.agents == PAPER_AGENTS and not skipped and show
    assert {"iq-learn", "iq-learn-offline"} <= set(spec.agents)
    assert spec.envs == ("BasisFruit-v1",) and spec.demos == (10_000,)
    assert spec.seeds == (0, 1, 2, 3, 4)
    assert (spec.eval_episodes, spec.heldout_episodes) == (20, 10)
    assert spec.budgets["BasisFruit-v1"] == paper and spec.agent_configs == {}
    assert paper.irl_env_steps == paper.irl_gradient_steps * BasisConfig.env_steps_per_update

    online, _, _, _ = _run_spec("--profile", "fruit-5seed-online")
    assert online.agents == ("iq-learn",) and online.agent_configs == {}
    assert (online.demos, online.seeds) == (spec.demos, spec.seeds)
    assert online.budgets["BasisFruit-v1"] == paper


def test_fruit_5seed_online_runs_iq_learn_online(tmp_path, capsys):
    argv = ["run", "--profile", "fruit-5seed-online", "--seeds", "1", "--demos", "30"]
    argv += ["--irl-steps", "2", "--eval-episodes", "1", "--heldout-episodes", "1", "--no-epic"]
    assert main([*argv, "--results", str(tmp_path), "--quiet", "--no-leaderboard"]) == 0
    (path,) = tmp_path.glob("*/cells/BasisFruit-v1/*.json")
    record = json.loads(path.read_text())
    assert record["status"] == "ok" and record["agent"]["config"]["online"] is True
    assert record["budgets_used"]["irl_env_steps"] == record["budgets"]["irl_env_steps"] > 0


def test_run_help_lists_every_profile(capsys, monkeypatch):
    from basis_bench.harness.profiles import PROFILES

    monkeypatch.setenv("COLUMNS", "400")  # argparse wraps help text, hyphenated names included
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    for name in PROFILES:
        assert name in out


def test_run_help_and_readme_state_each_profile_s_budgets(capsys):
    """The budgets are generated from the profiles and env cards: ``run --help`` prints them,
    and the README's table is :func:`budget_markdown`'s (regenerate it when they change)."""
    from pathlib import Path

    from basis_bench.harness.profiles import budget_markdown, budget_text

    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    assert budget_text() in out
    assert "BasisFruit-v1: " in out and " pretrain env steps, " in out
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert budget_markdown() in readme
