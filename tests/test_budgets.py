"""IRL early stopping: the held-out split, the shared rule, what a record says was used, and
the pre-training learning-curve command."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import basis_bench  # noqa: F401  (registers the envs)
from basis_bench.agents.handles import split_demonstrations
from basis_bench.agents.training import EarlyStopper, FitLoop
from basis_bench.budgets import EarlyStopping
from basis_bench.cli import main
from basis_bench.demos import DemonstrationInfo, Demonstrations
from basis_bench.envs import env_card
from basis_bench.harness.curves import irl_curve, plateau, plateau_fraction, smooth

torch.set_num_threads(1)

FRUIT = "BasisFruit-v1"


def synthetic_demos(lengths: list[int]) -> Demonstrations:
    """Episodes of the given lengths whose observation is the transition's episode number."""
    index = np.repeat(np.arange(len(lengths)), lengths)
    starts = np.r_[True, index[1:] != index[:-1]]
    info = DemonstrationInfo(
        dataset_id="demos-x",
        env_id=FRUIT,
        observation_shape=(1,),
        observation_dtype="float32",
        n_actions=4,
        expert_kind="planner",
        seed=0,
        episode_seeds=tuple(range(len(lengths))),
        selection=f"transitions={len(index)}",
        dataset_episodes=len(lengths),
        dataset_transitions=len(index),
        data_sha256="0" * 64,
    )
    n = len(index)
    return Demonstrations(
        observations=index[:, None].astype(np.float32),
        actions=np.zeros(n, dtype=np.int64),
        next_observations=index[:, None].astype(np.float32),
        terminations=np.zeros(n, dtype=bool),
        truncations=~np.r_[starts[1:], True] | False,
        episode_starts=starts,
        episode_index=index,
        info=info,
    )


# ====================================================================== the split
def test_the_split_is_by_episode_deterministic_and_disjoint():
    demos = synthetic_demos([5, 7, 3, 9, 4, 6, 8, 2, 5, 5, 7, 3, 6, 4, 5, 9, 2, 3, 4, 6])
    train, held = split_demonstrations(demos, 0.1, seed=3)
    again, held_again = split_demonstrations(demos, 0.1, seed=3)
    np.testing.assert_array_equal(held.episode_index, held_again.episode_index)
    np.testing.assert_array_equal(train.episode_index, again.episode_index)
    assert held.n_episodes == 2 and train.n_episodes == 18  # 10 % of 20 episodes, whole
    assert not set(train.episode_index) & set(held.episode_index)
    assert len(train) + len(held) == len(demos)
    np.testing.assert_array_equal(held.observations[:, 0], held.episode_index)  # rows kept whole
    assert not held.observations.flags.writeable
    held_by_seed = [split_demonstrations(demos, 0.1, k)[1] for k in range(6)]
    picks = {tuple(np.unique(h.episode_index)) for h in held_by_seed}
    assert len(picks) > 1  # the run seed picks them


@pytest.mark.parametrize(("lengths", "held_out"), [([10], 0), ([8, 2], 1), ([4] * 4, 1)])
def test_a_single_episode_is_never_held_out_and_two_give_one(lengths, held_out):
    train, held = split_demonstrations(synthetic_demos(lengths), 0.1, seed=0)
    assert (0 if held is None else held.n_episodes) == held_out
    assert train.n_episodes == len(lengths) - held_out


# ====================================================================== the rule
def _run_rule(losses, rule, cap):
    """Run a FitLoop over a synthetic held-out loss curve; returns (steps made, stopper)."""
    weight = torch.zeros(1)
    step = {"n": 0}
    stopper = EarlyStopper(rule, lambda: losses(step["n"]), [weight])
    loop = FitLoop(cap, lambda losses, **extra: None, stopper)
    for n in loop:
        step["n"] = n + 1
        weight += 1  # the "parameters" count the steps
        loop.record({})
    stopper.restore()
    return loop.done, stopper, float(weight)


def test_early_stopping_stops_at_a_plateau_and_restores_the_best():
    rule = EarlyStopping(every=10, patience=3, min_delta=0.01)
    # falls until step 200, then flat with a tiny wobble: the rule stops 3 evaluations later
    curve = lambda n: 1.0 + max(200 - n, 0) / 100 + 1e-4 * ((n // 10) % 2)  # noqa: E731
    done, stopper, weight = _run_rule(curve, rule, cap=10_000)
    assert 200 < done <= 200 + rule.every * (rule.patience + 1)
    assert stopper.best_step == 200 and weight == 200  # the parameters of step 200 are back


def test_early_stopping_never_exceeds_the_cap():
    rule = EarlyStopping(every=10, patience=3, min_delta=0.01)
    done, stopper, _ = _run_rule(lambda n: 1.0 / (1 + n), rule, cap=95)  # improving throughout
    assert done == 95 and stopper.history[-1][0] == 95 and stopper.best_step == 95


def test_a_slow_steady_improvement_keeps_going():
    """Under min_delta per evaluation but over it across a few: the reference catches up."""
    rule = EarlyStopping(every=10, patience=3, min_delta=0.01)
    done, _, _ = _run_rule(lambda n: 1.0 - 0.0005 * n, rule, cap=500)  # 0.5 % per evaluation
    assert done == 500


# ====================================================================== agents and records
@pytest.fixture(scope="module")
def fruit_demos(tmp_path_factory):
    """Three random-policy Fruit episodes (the last one cut), as a stored dataset."""
    from basis_bench.demos import collect_episodes, load_demonstrations, write_dataset
    from basis_bench.experts import random_policy

    root = tmp_path_factory.mktemp("demos")
    episodes = collect_episodes(FRUIT, "val", random_policy(4), episodes=3, seed=0, progress=False)
    expert = {"kind": "random"}
    dataset = write_dataset(episodes, env_id=FRUIT, task="val", expert=expert, seed=0, root=root)
    return load_demonstrations(dataset, root=root, transitions=600)


@pytest.mark.parametrize("name", ["bc", "basis-no-pretrain", "iq-learn", "iq-learn-offline", "iql"])
def test_built_in_agents_stop_by_the_rule_and_report_their_steps(name, fruit_demos):
    from basis_bench.agents import get_agent_class, make_irl_problem

    rule = EarlyStopping(every=4, patience=1)
    online = 16 * 12 if name == "iq-learn" else 0  # online IQ-Learn's reward-free env steps
    problem = make_irl_problem(
        FRUIT, fruit_demos, env_steps=online, gradient_steps=12, early_stopping=rule
    )
    held = problem.validation_demonstrations
    assert held.n_episodes == 1 and problem.demonstrations.n_episodes == 2
    assert len(problem.demonstrations) + len(held) == len(fruit_demos)
    batch = "irl_batch_size" if name.startswith("basis") else "batch_size"
    agent = get_agent_class(name)(FRUIT, 0, {batch: 16})
    agent.fit(problem)
    assert 4 <= problem.gradient_steps_used <= 12
    assert problem.best_step in (0, 4, 8, 12)
    assert np.isfinite(agent.fit_log[-1]["heldout_loss"])


def test_without_a_rule_the_agent_gets_every_demonstration_and_trains_to_the_cap(fruit_demos):
    from basis_bench.agents import get_agent_class, make_irl_problem

    problem = make_irl_problem(FRUIT, fruit_demos, gradient_steps=7)
    assert problem.validation_demonstrations is None
    assert len(problem.demonstrations) == len(fruit_demos)
    get_agent_class("bc")(FRUIT, 0, {"batch_size": 16}).fit(problem)
    assert problem.gradient_steps_used == 7 and problem.best_step is None


def test_a_record_shows_the_gradient_steps_used(tmp_path):
    argv = ["run", "--agents", "bc", "--envs", FRUIT, "--task", "val", "--seeds", "1"]
    argv += ["--demos", "600", "--irl-steps", "60", "--pretrain-steps", "0", "--no-epic"]
    argv += ["--eval-episodes", "1", "--heldout-episodes", "1", "--coverage-episodes", "1"]
    assert main([*argv, "--results", str(tmp_path), "--quiet", "--no-leaderboard"]) == 0
    (path,) = tmp_path.glob("*/cells/BasisFruit-v1/*.json")
    record = json.loads(path.read_text())
    used, budgets = record["budgets_used"], record["budgets"]
    assert budgets["irl_early_stopping"]["patience"] >= 1
    assert 1 <= used["irl_gradient_steps"] <= budgets["irl_gradient_steps"] == 60
    assert used["irl_best_step"] <= used["irl_gradient_steps"]
    assert record["dataset"]["validation_episodes"] == 1


# ====================================================================== learning curves
def test_the_curves_command_writes_json_and_png_and_reads_back_a_plateau_fraction(
    tmp_path, monkeypatch
):
    from basis_bench.harness import curves

    written, write = [], curves.atomic_write_json
    monkeypatch.setattr(
        curves,
        "atomic_write_json",
        lambda path, d: (written.append((path, json.loads(json.dumps(d)))), write(path, d)),
    )
    argv = ["curves", "--agents", "basis", "--steps", "640", "--every", "320", "--episodes", "1"]
    assert main([*argv, "--seeds", "0", "--out", str(tmp_path), "--quiet"]) == 0
    # The run in progress was written after each evaluation, and removed once the run was in.
    progress = [
        d["in_progress"]["steps"] for path, d in written if path.name.endswith(".partial.json")
    ]
    assert progress == [[0], [0, 320], [0, 320, 640]]
    assert not (tmp_path / f"{FRUIT}.partial.json").exists()
    data = json.loads((tmp_path / f"{FRUIT}.json").read_text())
    assert (tmp_path / f"{FRUIT}.png").stat().st_size > 1000
    (run,) = data["runs"]["basis"]
    assert run["steps"] == [0, 320, 640] and len(run["returns"][0]) == 3  # 3 pre-training tasks
    assert run["config"]["num_envs"] == 32 and "config_overrides" not in run
    assert len(data["expert_returns"]) == 3 and set(data["plateaus"]["basis"]["reached"]) == {
        "0.9",
        "0.95",
    }
    fraction = plateau_fraction(tmp_path / f"{FRUIT}.json", "basis", 640)
    level, last = data["plateaus"]["basis"]["plateau"], smooth(np.mean(run["returns"], 1))[-1]
    assert fraction is None if level <= 0 else np.isclose(fraction * level, last)
    assert plateau_fraction(tmp_path / "missing.json", "basis", 640) is None


def test_plateau_is_the_tail_mean_and_the_first_step_reaching_each_fraction():
    steps = np.arange(0, 100, 10)
    mean = np.array([0, 2, 5, 8, 9, 9.5, 10, 10, 10, 10], dtype=float)
    p = plateau(steps, mean)
    assert p["plateau"] == 10 and p["reached"] == {"0.9": 50, "0.95": 60}  # of the running mean
    below = plateau(steps, mean - 12)  # a plateau at or below 0: no fraction of it is reached
    assert below["plateau"] == -2 and below["reached"] == {"0.9": None, "0.95": None}


def test_merging_curves_of_two_seeds_keeps_every_run_and_averages_the_experts(tmp_path):
    from basis_bench.harness.curves import _mean_curve

    def curve_file(name, seed, agents, expert):
        runs = {
            a: [
                {
                    "seed": seed,
                    "steps": [0, 10],
                    "returns": [[seed, 0], [seed + 1, 1]],
                    "seconds": 1,
                }
            ]
            for a in agents
        }
        data = {"format": "basis-bench-curves/1", "env_id": FRUIT, "every": 10, "episodes": 1}
        data.update(seeds=[seed], expert_returns=expert, runs=runs, steps={}, policy="greedy")
        (tmp_path / name).write_text(json.dumps(data))
        return str(tmp_path / name)

    files = [
        curve_file("a.json", 0, ["basis"], [2.0, 4.0]),
        curve_file("b.json", 1, ["basis", "basis-no-sf"], [4.0, 8.0]),
    ]
    out = tmp_path / "merged"
    argv = ["curves", "--env", FRUIT, "--merge", ",".join(files), "--out", str(out)]
    assert main(argv) == 0
    data = json.loads((out / f"{FRUIT}.json").read_text())
    assert [r["seed"] for r in data["runs"]["basis"]] == [0, 1]
    assert [r["seed"] for r in data["runs"]["basis-no-sf"]] == [1]
    assert data["seeds"] == [0, 1] and data["expert_returns"] == [3.0, 6.0]
    assert np.allclose(
        _mean_curve(data["runs"]["basis"])[1], [0.25, 1.25]
    )  # seeds: [0, 1] and [0.5, 1.5]
    # Merging the merged file again counts each seed's experts once.
    again = tmp_path / "again"
    argv = ["curves", "--env", FRUIT, "--merge", f"{out / f'{FRUIT}.json'},{files[1]}"]
    assert main([*argv, "--out", str(again)]) == 0
    assert json.loads((again / f"{FRUIT}.json").read_text())["expert_returns"] == [3.0, 6.0]
    # --label-by: one curve per value of a config field.
    for name, rate in (("a.json", 1e-4), ("b.json", 5e-4)):
        data = json.loads((tmp_path / name).read_text())
        for run in data["runs"]["basis"]:
            run["config"] = {"learning_rate": rate}
        (tmp_path / name).write_text(json.dumps(data))
    grid = tmp_path / "grid"
    argv = ["curves", "--env", FRUIT, "--merge", ",".join(files), "--label-by", "learning_rate"]
    assert main([*argv, "--out", str(grid)]) == 0
    labels = set(json.loads((grid / f"{FRUIT}.json").read_text())["runs"])
    assert labels == {
        "basis learning_rate=0.0001",
        "basis learning_rate=0.0005",
        "basis-no-sf learning_rate=None",
    }


def test_curves_set_overrides_the_agents_config_and_records_it(tmp_path, monkeypatch, capsys):
    from basis_bench.harness import curves

    seen = []

    def fake_run(env_id, agent, steps, seed, every, episodes, on_checkpoint=None, config=None):
        seen.append((agent, config))
        curve = {"steps": [0, steps], "returns": [[0.0] * 3, [1.0] * 3], "seconds": 0.0}
        return {**curve, "config_overrides": config}

    monkeypatch.setattr(curves, "run_curve", fake_run)
    monkeypatch.setattr(curves, "_expert_returns", lambda *a: [1.0, 1.0, 1.0])
    argv = ["curves", "--agents", "basis", "--steps", "10", "--every", "5", "--quiet"]
    argv += ["--set", "learning_rate=0.00025", "--set", "act_greedy=true", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert seen == [("basis", {"learning_rate": 0.00025, "act_greedy": True})]
    data = json.loads((tmp_path / f"{FRUIT}.json").read_text())
    (run,) = data["runs"]["basis"]
    assert run["config_overrides"] == {"learning_rate": 0.00025, "act_greedy": True}
    for bad in ("no_such_field=1", "learning_rate"):
        assert main(["curves", "--agents", "basis", "--set", bad, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().out
        assert "--set" in err and "Traceback" not in err
    assert len(seen) == 1  # refused before any work


def test_irl_curves_refuse_an_unknown_agent_or_a_bad_count_before_any_fit(tmp_path, capsys):
    base = ["curves", "--phase", "irl", "--task", "val", "--out", str(tmp_path), "--quiet"]
    base += ["--results", str(tmp_path)]
    for extra, field in (
        (["--agents", "bc,no-such-agent"], "--agents"),
        (["--agents", "bc", "--demos", "100,lots"], "--demos"),
        (["--agents", "bc", "--demos", "0"], "--demos"),
        (["--agents", "bc", "--steps", "0"], "--steps"),
    ):
        assert main(base + extra) == 2
        err = capsys.readouterr().out
        assert field in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())  # no dataset, no pre-training, no curve file


def test_irl_curves_give_online_iq_learn_the_profiles_env_steps_per_gradient_step(tmp_path):
    """Before, the curve's problem had no env steps, so online IQ-Learn refused to fit."""
    paper = env_card(FRUIT).budgets_for("paper")
    per_step = paper.irl_env_steps // paper.irl_gradient_steps
    args = ("val", 600, 0, 4, 2, 512, tmp_path)  # task, demos, seed, steps, every, pre-training
    online = irl_curve(FRUIT, "iq-learn", *args)
    assert 0 < online["env_steps_used"] <= 4 * per_step
    assert [step for step, _ in online["heldout_losses"]] == [0, 2, 4]
    assert irl_curve(FRUIT, "bc", *args)["env_steps_used"] == 0
