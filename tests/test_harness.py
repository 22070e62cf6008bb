"""The evaluation harness: sweeps end to end, resume after SIGKILL, corrupted records, bad input.

Every sweep here is on BasisFruit-v1 with the tiniest budgets (one eval episode, a few gradient
steps), so the whole file runs in well under a minute on one core.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch
from rich.console import Console

from basis_bench.agents.protocol import Budgets
from basis_bench.harness import SweepError, SweepSpec, run_sweep
from basis_bench.harness.cli import add_harness_commands
from basis_bench.harness.records import read_record, record_path
from basis_bench.harness.validate import validate_folder

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
FRUIT = "BasisFruit-v1"
TINY = {FRUIT: Budgets(pretrain_env_steps=256, irl_gradient_steps=3)}

SLOW_AGENT = textwrap.dedent(
    """
    import time
    import numpy as np
    from basis_bench.agents import Agent

    class SlowAgent(Agent):
        name = "slow"
        has_reward = True

        def fit(self, problem):
            time.sleep(0.6)

        def act(self, obs, rng):
            return int(rng.integers(4))

        def reward(self, obs, actions, next_obs):
            return np.arange(len(actions), dtype=float)

    class BrokenAgent(SlowAgent):
        name = "broken"

        def fit(self, problem):
            raise RuntimeError("this agent always fails")

    class NotAnAgent:
        pass
    """
)


def slow_sweep_argv(agent: Path, results: Path, name: str, demos: str, *extra: str) -> list[str]:
    """``python -m basis_bench.cli run`` of the slow example agent on Fruit, 2 seeds, tiny
    budgets (for tests that interrupt, kill or lock a sweep)."""
    return [
        sys.executable,
        "-m",
        "basis_bench.cli",
        "run",
        "--agent",
        f"{agent}:SlowAgent",
        "--envs",
        FRUIT,
        "--seeds",
        "2",
        "--demos",
        demos,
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
        name,
        *extra,
    ]


def tiny_spec(agents, demos=(20, 60), seeds=(0,)) -> SweepSpec:
    return SweepSpec(
        agents=tuple(agents),
        envs=(FRUIT,),
        demos=tuple(demos),
        seeds=tuple(seeds),
        budgets=TINY,
        eval_episodes=1,
        heldout_episodes=1,
        epic=False,
        coverage_episodes=1,
        reference_reoptimise=("constant", "true"),
    )


def cli(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="basis-bench")
    add_harness_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(list(argv))
    return args.run(args, Console(width=200, quiet=True))


@pytest.fixture
def agent_file(tmp_path) -> Path:
    path = tmp_path / "slow_agent.py"
    path.write_text(SLOW_AGENT)
    return path


def _records(sweep_dir: Path) -> list[Path]:
    return sorted((sweep_dir / "cells").rglob("*.json"))


def test_cli_sweep_runs_the_example_agent_end_to_end(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)  # `examples.my_agent` imports from a checkout's root
    results = tmp_path / "results"
    code = cli(
        "run",
        "--agent",
        "examples.my_agent:MyAgent",
        "--agents",
        "basis-no-pretrain",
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
        "--coverage-episodes",
        "1",
        "--results",
        str(results),
        "--name",
        "tiny",
        "--quiet",
        "--leaderboard",
    )
    assert code == 0
    sweep = results / "tiny"
    records = [read_record(p) for p in _records(sweep)]
    assert len(records) == 8 and all(r["status"] == "ok" for r in records)
    record = next(r for r in records if r["agent"]["name"] == "my-agent")
    assert record["dataset"]["data_sha256"] and record["provenance"]["package_versions"]
    metrics = record["metrics"]
    assert metrics["reward_mse_raw"] is not None and metrics["reward_affine_mse"] is not None
    assert metrics["reoptimised_value_difference"] == pytest.approx(
        metrics["ceiling_return"] - metrics["reoptimised_return"]
    )
    assert len(metrics["reoptimised_returns"]) == len(metrics["agent_returns"]) == 1
    assert metrics["behaviour"]["kind"] == "fruit_colour_shares"
    assert record["budgets"]["irl_gradient_steps"] == 3
    assert (sweep / "leaderboard" / "README.md").is_file()
    plot = sweep / "leaderboard" / "plots" / f"custom-{FRUIT}-reoptimised-value-difference.png"
    assert plot.stat().st_size
    assert validate_folder(results) == {sweep: ([], 8)}
    # A rerun finds every cell done and runs none.
    assert (
        cli(
            "run",
            "--agent",
            "examples/my_agent.py:MyAgent",
            "--envs",
            FRUIT,
            "--seeds",
            "1",
            "--demos",
            "20",
            "--eval-episodes",
            "1",
            "--heldout-episodes",
            "1",
            "--no-epic",
            "--coverage-episodes",
            "1",
            "--irl-steps",
            "3",
            "--results",
            str(results),
            "--name",
            "file",
            "--quiet",
        )
        == 0
    )
    assert len(_records(results / "file")) == 1


def test_pretraining_is_shared_and_a_failing_cell_is_recorded(tmp_path, agent_file):
    spec = tiny_spec(["basis", f"{agent_file}:BrokenAgent"])
    result = run_sweep(spec, tmp_path / "sweep", console=Console(quiet=True), progress=False)
    assert result.ran == 4 and len(result.failed) == 2
    basis = [read_record(record_path(tmp_path / "sweep", c)) for c in spec.cells()[:2]]
    assert [r["timing"]["pretrain_cached"] for r in basis] == [False, True]
    assert basis[0]["budgets_used"]["pretrain_env_steps"] == 256
    broken = read_record(record_path(tmp_path / "sweep", spec.cells()[2]))
    assert broken["status"] == "failed" and broken["error"]["stage"] == "fit"
    assert "always fails" in broken["error"]["traceback"]
    problems, valid = validate_folder(tmp_path / "sweep")[tmp_path / "sweep"]
    assert valid == 2 and sum("failed" in p for p in problems) == 2


def test_corrupted_record_is_detected_and_redone(tmp_path, agent_file):
    spec = tiny_spec([f"{agent_file}:SlowAgent"], demos=(20, 40, 60))
    sweep = tmp_path / "sweep"
    run_sweep(spec, sweep, console=Console(quiet=True), progress=False)
    broken, truncated = record_path(sweep, spec.cells()[0]), record_path(sweep, spec.cells()[1])
    broken.write_text("{ not json")
    truncated.write_text(truncated.read_text()[:200])
    before = read_record(record_path(sweep, spec.cells()[2]))["provenance"]["created"]
    problems, _ = validate_folder(sweep)[sweep]
    assert len(problems) >= 2
    result = run_sweep(spec, sweep, console=Console(quiet=True), progress=False)
    assert sorted(result.redone) == sorted([spec.cells()[0].cell_id, spec.cells()[1].cell_id])
    assert result.ran == 2 and result.skipped == 1
    assert read_record(broken)["status"] == "ok" and read_record(truncated)["status"] == "ok"
    assert read_record(record_path(sweep, spec.cells()[2]))["provenance"]["created"] == before
    assert validate_folder(sweep)[sweep] == ([], 3)


def test_sigkill_mid_sweep_then_rerun_completes_it(tmp_path, agent_file):
    results = tmp_path / "results"
    argv = [
        sys.executable,
        "-c",
        "import sys; from tests.test_harness import cli; sys.exit(cli(*sys.argv[1:]))",
        "run",
        "--agent",
        f"{agent_file}:SlowAgent",
        "--envs",
        FRUIT,
        "--seeds",
        "2",
        "--demos",
        "10,20,30,40",
        "--eval-episodes",
        "1",
        "--heldout-episodes",
        "1",
        "--no-epic",
        "--coverage-episodes",
        "1",
        "--irl-steps",
        "3",
        "--results",
        str(results),
        "--name",
        "kill",
        "--quiet",
    ]
    sweep = results / "kill"
    process = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 240  # until 2 records; a loaded machine needs longer
    while time.time() < deadline and len(_records(sweep)) < 2:
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    first = len(_records(sweep))
    assert 2 <= first < 8, process.stderr.read().decode()[-2000:]
    rerun = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    files = _records(sweep)
    records = [read_record(p) for p in files]
    ids = [r["cell_id"] for r in records]
    assert len(files) == 8 and len(set(ids)) == 8
    assert not list(sweep.rglob("*.tmp"))
    assert validate_folder(sweep)[sweep] == ([], 8)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--agents", "no-such-agent"], "unknown agent"),
        (["--agent", "no_such_module:Agent"], "cannot import module"),
        (["--agent", "{file}:NotAnAgent"], "does not implement the agent protocol"),
        (["--agent", "{file}:Missing"], "has no attribute"),
        (["--profile", "nope"], "unknown profile"),
        (["--agents", "basis", "--envs", "NoEnv-v0"], "unknown env"),
        (["--agents", "basis", "--demos", "1000000"], "a dataset holds at most"),
        # --pretrain-steps -5, --irl-steps 0: argparse refuses them (tests/test_bad_inputs.py)
    ],
)
def test_bad_input_is_refused_before_any_work(tmp_path, agent_file, argv, message, capsys):
    results = tmp_path / "results"
    argv = [a.replace("{file}", str(agent_file)) for a in argv]
    defaults = {"--envs": FRUIT, "--demos": "20", "--seeds": "1"}
    extra = [x for flag, value in defaults.items() if flag not in argv for x in (flag, value)]
    parser = argparse.ArgumentParser(prog="basis-bench")
    add_harness_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["run", *argv, *extra, "--results", str(results), "--quiet"])
    console = Console(width=300, record=True)
    assert args.run(args, console) == 2
    assert message in console.export_text()
    assert not results.exists()


def test_a_sweep_runs_on_the_validation_task_and_on_no_other(tmp_path):
    from basis_bench.harness.spec import SweepError

    spec = SweepSpec(agents=("bc",), envs=(FRUIT,), demos=(20,), seeds=(0,), task="val")
    spec.check()
    assert [c.task for c in spec.cells()] == ["val"]
    assert spec.cell_settings(spec.cells()[0])["task"]["name"] == "val"
    assert SweepSpec.from_dict(spec.to_dict()).to_dict() == spec.to_dict()
    assert (
        spec.digest() != SweepSpec(agents=("bc",), envs=(FRUIT,), demos=(20,), seeds=(0,)).digest()
    )
    from basis_bench.harness.spec import resolve_coverage_sources

    smoke = ("expert", "expert/train/0", "random")  # the smoke profile's: the scored expert
    assert resolve_coverage_sources(FRUIT, "val", smoke)[0] == "expert/val"
    assert resolve_coverage_sources(FRUIT, "test", smoke)[0] == "expert/test"
    with pytest.raises(SweepError, match="valid tasks are test, val"):
        SweepSpec(agents=("bc",), envs=(FRUIT,), demos=(20,), seeds=(0,), task="train/0").check()


def test_another_sweep_in_the_same_folder_is_refused(tmp_path, agent_file):
    sweep = tmp_path / "sweep"
    run_sweep(
        tiny_spec([f"{agent_file}:SlowAgent"], demos=(20,)),
        sweep,
        progress=False,
        console=Console(quiet=True),
    )
    with pytest.raises(SweepError, match="holds another sweep"):
        run_sweep(
            tiny_spec([f"{agent_file}:SlowAgent"], demos=(30,)),
            sweep,
            progress=False,
            console=Console(quiet=True),
        )


def test_validate_finds_duplicates_foreign_files_and_missing_cells(tmp_path, agent_file):
    spec = tiny_spec([f"{agent_file}:SlowAgent"], demos=(20, 40))
    sweep = tmp_path / "sweep"
    run_sweep(spec, sweep, progress=False, console=Console(quiet=True))
    first = record_path(sweep, spec.cells()[0])
    (first.parent / "copy.json").write_text(first.read_text())
    (first.parent / "evil.pkl").write_bytes(b"\x80\x04K\x01.")
    record_path(sweep, spec.cells()[1]).unlink()
    data = json.loads(first.read_text())
    del data["provenance"]["git_revision"]
    (first.parent / "noprov.json").write_text(json.dumps(data))
    problems, valid = validate_folder(sweep)[sweep]
    text = "\n".join(problems)
    assert "has 2 records" in text and "not a JSON record" in text
    assert "provenance lacks git_revision" in text and "1 of 2 cells have no record" in text
    assert cli("validate", str(sweep)) == 1
    assert cli("validate", str(tmp_path / "nothing-here")) == 2


def test_leaderboard_command_writes_readme_csv_and_plots(tmp_path, agent_file):
    spec = tiny_spec([f"{agent_file}:SlowAgent"], demos=(20, 40), seeds=(0, 1))
    run_sweep(spec, tmp_path / "r" / "sweep", progress=False, console=Console(quiet=True))
    out = tmp_path / "board"
    assert cli("leaderboard", "--results", str(tmp_path / "r"), "--out", str(out)) == 0
    readme = (out / "README.md").read_text()
    titles = [line for line in readme.splitlines() if line.startswith(f"#### {FRUIT}")]
    assert titles == [  # a sweep without a profile: the custom section
        f"#### {FRUIT} (custom): re-optimised value difference ↓",
        f"#### {FRUIT} (custom): imitation value difference ↓",
        f"#### {FRUIT} (custom): reward: EPIC distance ↓",
        f"#### {FRUIT} (custom): reward: affine MSE ↓",
        f"#### {FRUIT} (custom): reward: Pearson correlation ↑",
        f"#### {FRUIT} (custom): reward: raw MSE (the paper's; scale-dependent) ↓",
    ]
    assert "| *policy: copy-the-prior (train/0)* |" in readme  # train/0 beats train/1 on Fruit
    assert "| *reward: constant* |" in readme and "**seeds**: 2 (0, 1)" in readme
    lines = (out / "leaderboard.csv").read_text().splitlines()
    assert lines[0].startswith("env_id,kind,agent,n_demos")
    kinds = [line.split(",")[1] for line in lines[1:]]
    assert kinds == ["agent"] * 2 + ["reference policy"] * 4 + ["reference reward"] * 7
    assert {p.name for p in (out / "plots").iterdir()} == {
        f"custom-{FRUIT}-reoptimised-value-difference.png",
        f"custom-{FRUIT}-imitation-value-difference.png",
        f"custom-{FRUIT}-reward-epic.png",
        f"custom-{FRUIT}-reward-affine-mse.png",
        f"custom-{FRUIT}-behaviour.png",
    }


def test_lockstep_evaluation_is_a_setting_stated_only_where_it_is_on():
    """A spec without lockstep keeps the settings (and the manifest) it had before the setting
    existed, so the committed records stay current."""
    from basis_bench.cli import build_parser
    from basis_bench.harness.cli import build_spec
    from basis_bench.harness.profiles import PROFILES
    from basis_bench.harness.spec import Cell

    assert not any(p.eval_lockstep for p in PROFILES.values())  # their records: one at a time
    args = ["run", "--profile", "quick", "--eval-lockstep"]
    assert build_spec(build_parser().parse_args(args))[0].eval_lockstep
    cell = Cell("bc", FRUIT, "test", 100, 0)
    plain = SweepSpec(agents=("bc",), envs=(FRUIT,), demos=(100,), seeds=(0,))
    lockstep = SweepSpec(**{**vars(plain), "eval_lockstep": True})
    assert "eval_lockstep" not in plain.cell_settings(cell)
    assert "eval_lockstep" not in plain.to_dict()
    assert lockstep.cell_settings(cell) == {**plain.cell_settings(cell), "eval_lockstep": True}
    assert SweepSpec.from_dict(lockstep.to_dict()).eval_lockstep
    assert not SweepSpec.from_dict(plain.to_dict()).eval_lockstep
    assert lockstep.digest() != plain.digest()


def test_profiles_are_explicit_and_valid():
    from basis_bench.harness.profiles import PROFILES

    assert {"smoke", "quick", "paper"} <= set(PROFILES)
    # The counts the paper comparison needs at least (issue: the paper profile).
    assert {100, 300, 1_000, 3_000, 10_000} <= set(PROFILES["paper"].demos)
    assert len(PROFILES["paper"].seeds) == 10 and PROFILES["quick"].envs == (FRUIT,)
    for profile in PROFILES.values():
        SweepSpec(
            agents=("basis",),
            envs=profile.envs,
            demos=profile.demos,
            seeds=profile.seeds,
            budgets={e: profile.budgets_for(e) for e in profile.envs},
            eval_episodes=profile.eval_episodes,
            heldout_episodes=profile.heldout_episodes,
        ).check()


@pytest.mark.slow
def test_driving_sweep_or_skip(tmp_path, agent_file):
    from basis_bench.experts import load_expert

    try:
        load_expert("BasisHighway-v0", "test")
    except FileNotFoundError:
        pytest.skip("no BasisHighway-v0 expert checkpoint")
    spec = SweepSpec(
        agents=(f"{agent_file}:SlowAgent",),
        envs=("BasisHighway-v0",),
        demos=(30,),
        seeds=(0,),
        budgets={"BasisHighway-v0": Budgets(pretrain_env_steps=0, irl_gradient_steps=1)},
        eval_episodes=1,
        heldout_episodes=1,
        epic=True,
        coverage_episodes=1,
        coverage_sources=("expert/test", "random"),
        prior_tasks=("train/0",),
        epic_transitions=64,
    )
    result = run_sweep(spec, tmp_path / "sweep", progress=False, console=Console(quiet=True))
    record = read_record(record_path(tmp_path / "sweep", spec.cells()[0]))
    assert result.failed == [], record["error"]
    assert record["metrics"]["behaviour"]["kind"] == "lane_occupancy"
    assert record["metrics"]["epic_distance"] is not None
    assert record["metrics"]["reoptimised_value_difference"] is not None
    reference = record["reference"]
    assert set(reference["policies"]) == {"expert", "random", "copy-the-prior", "learner-ceiling"}
    assert reference["rewards"]["true"]["scores"]["epic"] == 0.0
    assert reference["rewards"]["true"]["reoptimised"]["value_difference"] == 0.0


def test_a_cached_dataset_of_another_expert_is_collected_again(tmp_path, monkeypatch):
    from basis_bench.demos import describe_dataset
    from basis_bench.harness import data

    dataset_id = data.ensure_dataset(FRUIT, "test", 0, 300, tmp_path)
    created = describe_dataset(dataset_id, root=tmp_path)["created"]
    assert data.ensure_dataset(FRUIT, "test", 0, 300, tmp_path) == dataset_id
    assert describe_dataset(dataset_id, root=tmp_path)["created"] == created  # reused
    current = data.expert_description(FRUIT)
    monkeypatch.setattr(data, "expert_description", lambda env_id: {**current, "sha256": "new"})
    assert data.ensure_dataset(FRUIT, "test", 0, 300, tmp_path) == dataset_id
    assert describe_dataset(dataset_id, root=tmp_path)["expert"]["sha256"] == "new"  # recollected


def test_a_record_of_another_agent_config_is_stale(tmp_path, monkeypatch):
    """An env card's agent defaults are not in a cell's settings; a record made with other
    defaults than today's is redone all the same (its stored config differs)."""
    import dataclasses

    from basis_bench.agents.baselines.bc import BCConfig
    from basis_bench.harness.sweep import plan_sweep

    sweep_spec = tiny_spec(["bc"], demos=(20,))
    sweep = tmp_path / "sweep"
    run_sweep(sweep_spec, sweep, console=Console(quiet=True), progress=False)
    assert plan_sweep(sweep_spec, sweep, check=False)[0] == []
    for_env = BCConfig.for_env.__func__

    def other_defaults(cls, env_id, **overrides):
        config = for_env(cls, env_id, **overrides)
        return dataclasses.replace(config, learning_rate=config.learning_rate / 2)

    monkeypatch.setattr(BCConfig, "for_env", classmethod(other_defaults))
    assert [reason for _, reason in plan_sweep(sweep_spec, sweep, check=False)[0]] == ["stale"]


def test_the_cells_to_redo_are_listed_up_to_a_few_then_counted_by_reason():
    """A rerun after a default changed redoes hundreds of cells: the first few are named, the
    rest counted by reason, so a terminal is not flooded."""
    from basis_bench.harness.sweep import REDO_LINES, _print_redone

    cells = tiny_spec(["bc"], demos=(20,), seeds=tuple(range(REDO_LINES + 5))).cells()
    reasons = ["stale"] * (REDO_LINES + 3) + ["failed", "corrupted"]
    console = Console(record=True, width=200)
    _print_redone(console, list(zip(cells, reasons)))
    lines = console.export_text().splitlines()
    assert lines[:REDO_LINES] == [f"redo {c.cell_id} (stale record)" for c in cells[:REDO_LINES]]
    assert lines[REDO_LINES:] == ["redo 5 more cells (1 corrupted, 1 failed, 3 stale records)"]


def test_records_and_datasets_of_another_task_definition_are_redone(
    tmp_path, agent_file, monkeypatch
):
    """A suite's test task redefined (new weights) makes earlier records stale and earlier
    demonstrations of that task be collected again."""
    import dataclasses

    import basis_bench
    from basis_bench.harness import data
    from basis_bench.harness import spec as spec_module
    from basis_bench.harness.sweep import plan_sweep

    sweep_spec = tiny_spec([f"{agent_file}:SlowAgent"], demos=(20,))
    sweep = tmp_path / "sweep"
    run_sweep(sweep_spec, sweep, console=Console(quiet=True), progress=False)
    assert [reason for _, reason in plan_sweep(sweep_spec, sweep, check=False)[0]] == []
    data.ensure_dataset(FRUIT, "test", 0, 300, tmp_path)

    space = basis_bench.task_space(FRUIT)
    redefined = dataclasses.replace(space, test_specs=(({"red": 1, "orange": 0, "green": 0}, {}),))
    monkeypatch.setattr(spec_module, "task_space", lambda env_id: redefined)
    monkeypatch.setattr(data, "task_space", lambda env_id: redefined)
    assert [reason for _, reason in plan_sweep(sweep_spec, sweep, check=False)[0]] == ["stale"]
    collections = []
    collect = data.collect_episodes

    def counted_collect(*args, **kwargs):
        collections.append(1)
        return collect(*args, **kwargs)

    monkeypatch.setattr(data, "collect_episodes", counted_collect)
    data.ensure_dataset(FRUIT, "test", 0, 300, tmp_path)
    assert collections == [1]


def _counting_collections(monkeypatch):
    from basis_bench.harness import data

    calls = []
    collect = data.collect_episodes

    def counted_collect(*args, **kwargs):
        calls.append(kwargs)
        return collect(*args, **kwargs)

    monkeypatch.setattr(data, "collect_episodes", counted_collect)
    return calls


def test_load_or_collect_tells_missing_too_small_corrupt_and_foreign_apart(tmp_path, monkeypatch):
    from basis_bench.demos import DatasetError
    from basis_bench.experts import random_policy
    from basis_bench.harness.data import Demonstrator, load_or_collect

    calls = _counting_collections(monkeypatch)
    demonstrator = Demonstrator({"kind": "random"}, lambda: random_policy(4))

    def load(**amount):
        return load_or_collect(FRUIT, "test", 0, tmp_path, demonstrator=demonstrator, **amount)

    dataset_id, demos = load(transitions=300)  # missing: collected
    assert len(demos) == 300 and len(calls) == 1
    assert load(trajectories=2)[1].n_episodes == 2 and len(calls) == 1  # stored: read
    three = load(trajectories=3)[1]  # too small: collected again
    assert three.n_episodes == 3 and len(calls) == 2
    data_file = tmp_path / dataset_id / "data" / "main_data.hdf5"
    data_file.write_bytes(data_file.read_bytes()[:-100])  # corrupt: collected again
    assert load(trajectories=3)[1].info.data_sha256 == three.info.data_sha256
    assert len(calls) == 3
    metadata = tmp_path / dataset_id / "data" / "metadata.json"
    content = json.loads(metadata.read_text())
    del content["basis_bench"]
    metadata.write_text(json.dumps(content))  # not basis-bench's: refused, left alone
    with pytest.raises(DatasetError, match="not a basis-bench demonstration dataset"):
        load(trajectories=1)
    assert len(calls) == 3
    with pytest.raises(ValueError, match="exactly one of"):
        load()


def test_mt_irl_pretraining_demonstrations_are_one_set_that_every_seed_shares(
    tmp_path, monkeypatch
):
    """The sweep's preparation collects mt-irl's pre-training-task datasets once, from
    collection seed 3000, whatever the seeds; only mt-irl's cell settings and cached states
    name that set, so a change to it redoes mt-irl's records and no one else's."""
    import dataclasses

    from basis_bench.agents import get_agent_class, make_pretraining_suite
    from basis_bench.agents.cache import cache_key
    from basis_bench.envs import task_space
    from basis_bench.harness.evaluate import Paths
    from basis_bench.harness.spec import Cell
    from basis_bench.harness.sweep import prepare

    spec = dataclasses.replace(
        tiny_spec(["mt-irl", "bc"], demos=(20,), seeds=(0, 1)),
        agent_configs={"mt-irl": {"pretrain_demo_transitions": 30}},
    )
    calls = _counting_collections(monkeypatch)
    prepare(spec, Paths(tmp_path / "sweep", tmp_path), spec.cells())
    train = [t.name for t in task_space(FRUIT).train]
    shared = [c for c in calls if c["seed"] == 3000]
    assert len(shared) == len(train) and all(c["transitions"] == 30 for c in shared)
    assert sorted(c["seed"] for c in calls if c["seed"] != 3000) == [0, 1]  # the test datasets
    prepare(spec, Paths(tmp_path / "sweep", tmp_path), spec.cells())
    assert len(calls) == len(train) + 2  # all stored: nothing collected again

    settings = {a: spec.cell_settings(Cell(a, FRUIT, "test", 20, 0)) for a in ("mt-irl", "bc")}
    assert settings["mt-irl"]["pretraining_demonstrations"] == {"collection_seed": 3000}
    assert "pretraining_demonstrations" not in settings["bc"]
    suite = make_pretraining_suite(FRUIT, 100, 0)
    keys = {a: cache_key(get_agent_class(a)(FRUIT, 0), suite) for a in ("mt-irl", "basis")}
    assert keys["mt-irl"]["demonstrations"] == {"collection_seed": 3000}
    assert "demonstrations" not in keys["basis"]


def _leaves(value, path: str = "") -> dict:
    """A JSON value's leaves by their path."""
    if isinstance(value, dict):
        return {
            k: v for key, item in value.items() for k, v in _leaves(item, f"{path}/{key}").items()
        }
    if isinstance(value, list):
        return {
            k: v for i, item in enumerate(value) for k, v in _leaves(item, f"{path}/{i}").items()
        }
    return {path: value}


def test_preparation_on_two_workers_writes_the_same_files_as_in_one_process(tmp_path):
    """The sweep's preparation runs its units (mt-irl's shared datasets, each seed's dataset and
    reference) on the sweep's workers: in a pool of two they give the same data as in order in
    this process (the reference's floats to round-off: this process's BLAS may use more threads
    than a worker's), and a second preparation finds everything current."""
    import dataclasses
    import json

    from basis_bench.harness.evaluate import Paths
    from basis_bench.harness.preparation import preparation_units
    from basis_bench.harness.sweep import prepare

    spec = dataclasses.replace(
        tiny_spec(["mt-irl", "bc"], demos=(20,), seeds=(0, 1)),
        agent_configs={"mt-irl": {"pretrain_demo_transitions": 30}},
    )
    kinds = [u.kind for u in preparation_units(spec, spec.cells())]
    assert kinds.count("demonstrations") == kinds.count("reference") == 2
    assert kinds.count("pretraining-demonstrations") >= 2 and kinds[0] == kinds[1]
    prepare(spec, Paths(tmp_path / "one" / "sweep", tmp_path / "one"), spec.cells())
    prepare(spec, Paths(tmp_path / "two" / "sweep", tmp_path / "two"), spec.cells(), workers=2)

    def files(name: str) -> dict[str, Path]:
        root = tmp_path / name
        return {str(p.relative_to(root)): p for p in sorted(root.rglob("*")) if p.is_file()}

    one, two = files("one"), files("two")
    assert sorted(one) == sorted(two)
    data = [k for k in one if k.endswith((".hdf5", ".npz"))]
    assert any("s3000" in k for k in data) and any("references" in k for k in data)
    assert [k for k in data if one[k].read_bytes() != two[k].read_bytes()] == []
    for key in [k for k in one if "references" in k and k.endswith(".json")]:
        mine, theirs = (_leaves(json.loads(f[key].read_text())) for f in (one, two))
        assert sorted(mine) == sorted(theirs)
        differ = [k for k in mine if theirs[k] != mine[k]]
        assert all(isinstance(mine[k], float) for k in differ), differ
        assert [k for k in differ if theirs[k] != pytest.approx(mine[k], rel=1e-12)] == []
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "two").rglob("*") if p.is_file()}
    prepare(spec, Paths(tmp_path / "two" / "sweep", tmp_path / "two"), spec.cells(), workers=2)
    after = {p: p.stat().st_mtime_ns for p in (tmp_path / "two").rglob("*") if p.is_file()}
    assert before == after  # nothing rewritten


def test_expert_demonstration_source_stores_and_reuses_datasets(tmp_path, monkeypatch):
    """mt-irl's pre-training demonstrations: the demo stream of collection seed 3000, which
    every run seed shares."""
    from basis_bench.experts import random_policy
    from basis_bench.harness.data import expert_demonstration_source

    calls = _counting_collections(monkeypatch)

    def expert(task):
        return random_policy(4), {"kind": "random"}

    source = expert_demonstration_source(FRUIT, tmp_path, expert=expert)
    demos = source(1, 300, None)
    assert len(demos) == 300 and demos.info.seed == 3000
    assert set(demos.info.episode_seeds) == {3000 * 1_000_000, 3000 * 1_000_000 + 1}
    again = source(1, 200, None)
    assert len(again) == 200 and again.info.data_sha256 == demos.info.data_sha256
    assert len(calls) == 1
    more = source(1, None, 3)  # more than stored: collected again
    assert more.n_episodes == 3 and len(calls) == 2
