"""Experts: the Fruit planner, Boltzmann/greedy policies, the driving DQN (tiny) and its
checkpoint provenance, and the demos make command."""

import copy
import dataclasses
import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

import basis_bench
from basis_bench import experts
from basis_bench.cli import main
from basis_bench.demos import collect_episodes, load_demonstrations
from basis_bench.experts.dqn import (
    DQNConfig,
    DrivingExpert,
    TaskSampling,
    make_network,
    train_dqn,
)
from basis_bench.experts.fruit_planner import FruitPlanner
from basis_bench.experts.policy import QPolicy, random_policy
from basis_bench.io import sha256_file


def test_fruit_planner_beats_random_and_prefers_its_colour():
    space = basis_bench.task_space("BasisFruit-v1")
    expert = experts.load_expert("BasisFruit-v1", "train/1", temperature=None)
    eps = collect_episodes("BasisFruit-v1", "train/1", expert, episodes=1, seed=0, progress=False)
    rnd = collect_episodes(
        "BasisFruit-v1", "train/1", random_policy(4), episodes=1, seed=0, progress=False
    )
    assert eps[0].total_return > 10 * max(rnd[0].total_return, 1)
    picked = eps[0].reward_features.sum(0)
    assert picked[space.terms.index("orange")] == eps[0].total_return  # only orange pays


def test_fruit_planner_q_values_on_a_hand_made_grid():
    env = gym.make("BasisFruit-v1", task="train/0").unwrapped
    obs, _ = env.reset(seed=0)
    planner = FruitPlanner(env.task, gamma=0.5)
    # Clear the room, put one red fruit two cells right of an agent facing right.
    from basis_bench.envs.fruit import Fruit

    for x, y in env._interior:
        env.grid.set(x, y, None)
    env.agent_pos, env.agent_dir = (2, 3), 0
    env.grid.set(4, 3, Fruit("red"))
    obs = env._encode()
    q = planner.q_values(obs)
    # forward then pickup: gamma * 1; turning costs two more steps at least.
    assert q[2] == pytest.approx(0.5)
    assert q[3] == pytest.approx(0.5 * 0.5**1)  # nothing in front: pickup is a wasted step
    assert np.argmax(q) == 2


def test_q_policy_greedy_and_boltzmann():
    policy = QPolicy(lambda obs: np.array([0.0, 1.0, 1.0, 0.5]), temperature=None)
    assert policy.act(None, np.random.default_rng(0)) == 1  # ties go to the lowest index
    soft = QPolicy(lambda obs: np.array([0.0, 1.0]), temperature=0.5)
    p = soft.action_probabilities(None)
    assert p == pytest.approx(np.exp([0, 2]) / np.exp([0, 2]).sum())
    draws = [soft.act(None, np.random.default_rng(i)) for i in range(400)]
    assert 0.8 < np.mean(draws) < 0.95
    with pytest.raises(ValueError, match="temperature must be positive"):
        QPolicy(lambda obs: obs, temperature=0.0)


def test_task_sampling_draws_suite_tasks_reproducibly():
    env = TaskSampling(gym.make("BasisRoundabout-v0", task_obs="vector"), test_share=0.5)
    names = []
    for seed in (0, 0, 1):
        _, info = env.reset(seed=seed)
        names.append(info["task"].name)
    assert names[0] == names[1]
    seen = {env.reset()[1]["task"].name for _ in range(12)}
    assert "test" in seen and any(n.startswith("train/") for n in seen)


def test_dqn_trains_resumes_and_saves_weights_only(tmp_path):
    config = DQNConfig(
        total_steps=120, learning_starts=40, checkpoint_every=60, buffer_size=500, batch_size=16
    )
    result = train_dqn("BasisRoundabout-v0", config, tmp_path, quiet=True)
    assert result["steps"] == 120
    state = torch.load(tmp_path / "state.pt", weights_only=True)
    assert state["step"] == 120
    # The network learned something: the weights moved away from their initialisation.
    fresh = make_network("BasisRoundabout-v0")
    moved = [
        not torch.equal(a, b)
        for a, b in zip(result["state_dict"].values(), fresh.state_dict().values())
    ]
    assert any(moved)
    # Rerun with the same arguments: nothing left to do, same weights.
    again = train_dqn("BasisRoundabout-v0", config, tmp_path, quiet=True)
    for k, v in again["state_dict"].items():
        assert torch.equal(v, result["state_dict"][k])
    # Another config is refused by name rather than silently mixed in.
    with pytest.raises(ValueError, match="another config"):
        train_dqn("BasisRoundabout-v0", DQNConfig(total_steps=200), tmp_path, quiet=True)
    # More steps extend the finished run.
    longer = dataclasses.replace(config, total_steps=160)
    assert train_dqn("BasisRoundabout-v0", longer, tmp_path, quiet=True)["steps"] == 160


def test_n_step_transitions_sum_rewards_and_shorten_at_the_horizon(tmp_path):
    config = DQNConfig(
        total_steps=84, num_envs=2, n_step=3, learning_starts=10**6, buffer_size=500, seed=1
    )
    train_dqn("BasisRoundabout-v0", config, tmp_path, quiet=True)
    buffer = torch.load(tmp_path / "state.pt", weights_only=True)["buffer"]
    stored = torch.load(tmp_path / "state.pt", weights_only=True)["stored"]
    discount = buffer["discount"][:stored].numpy()
    gamma = config.gamma
    # Per env: two 20-step episodes and the two steps that only reset (NEXT_STEP autoreset).
    # Each episode gives 18 full windows, then its last two steps bootstrap sooner.
    assert stored == 80
    np.testing.assert_allclose(
        np.sort(discount), np.sort([gamma**3] * 72 + [gamma**2] * 4 + [gamma] * 4), rtol=1e-6
    )


def test_ego_relative_inputs_are_the_others_minus_the_ego():
    net = make_network("BasisRoundabout-v0", hidden=8, ego_relative=True)
    obs = torch.zeros(1, 5, 5)
    obs[0, 0] = torch.tensor([1.0, 0.5, 0.2, 0.1, 0.0])  # the ego
    obs[0, 1] = torch.tensor([1.0, 0.7, 0.1, 0.0, 0.3])  # a present neighbour; rows 2-4 absent
    captured = {}
    net.net[0].register_forward_hook(lambda m, inputs, out: captured.update(x=inputs[0]))
    task = torch.zeros(1, net.net[0].in_features - 25 - 16)
    assert net(obs, task).shape == (1, 5)
    relative = captured["x"][0, 25 : 25 + 16].view(4, 4)
    torch.testing.assert_close(relative[0], torch.tensor([0.2, -0.1, -0.1, 0.3]))
    assert torch.all(relative[1:] == 0)  # absent vehicles contribute zeros, not -ego


def test_lookahead_expert_scores_actions_by_its_own_task_in_a_copy_of_the_env():
    env_id = "BasisRoundabout-v0"
    space = basis_bench.task_space(env_id)
    network = make_network(env_id)
    env = gym.make(env_id, task="test")
    obs, _ = env.reset(seed=3)
    expert = DrivingExpert(network, env_id, space.train[0], lookahead=1, gamma=0.9)
    with pytest.raises(RuntimeError, match="start_episode"):
        expert.q_values(obs)
    expert.start_episode(env)
    q = expert.q_values(obs)
    state = env.unwrapped.vehicle.position.copy()
    own_task = gym.make(env_id, task=space.train[0])  # same traffic, the expert's reward
    own_task.reset(seed=3)
    for action in range(5):  # one step with `action`, then bootstrap from the network
        next_obs, reward, _, _, _ = copy.deepcopy(own_task).step(action)
        bootstrap = expert.network_q_values(next_obs).max()
        assert q[action] == pytest.approx(reward + 0.9 * bootstrap, rel=1e-6)
    np.testing.assert_array_equal(env.unwrapped.vehicle.position, state)  # the env is untouched


def test_paired_difference_interval():
    from basis_bench.experts.report import PolicyReturn, paired_difference

    a = PolicyReturn("a", (3.0, 5.0, 4.0, 6.0))
    b = PolicyReturn("b", (1.0, 2.0, 2.0, 3.0))  # differences 2, 3, 2, 3
    d = paired_difference(a, b)
    half = 1.96 * np.std([2, 3, 2, 3], ddof=1) / 2
    assert d["mean"] == pytest.approx(2.5)
    assert d["ci95"] == pytest.approx([2.5 - half, 2.5 + half])
    assert d["clearly_better"]
    assert not paired_difference(b, a)["clearly_better"]
    assert not paired_difference(a, a)["clearly_better"]


def test_experts_report_command(capsys, tmp_path):
    args = ["experts", "--envs", "BasisFruit-v1", "--episodes", "2", "--workers", "1", "--json"]
    assert main([*args, "--cache", str(tmp_path)]) == 0
    (report,) = json.loads(capsys.readouterr().out)
    names = [row["policy"] for row in report["rows"]]
    assert names[:3] == ["expert test (T=0.01)", "expert test (greedy)", "random"]
    assert {"expert train/0", "expert train/1", "expert train/2"} <= set(names)
    assert report["random"]["mean"] < report["expert"]["mean"]
    assert report["expert_minus_random"]["clearly_better"] in (True, False)
    low, high = report["expert_minus_best_pretraining_expert"]["ci95"]
    assert low <= report["expert_minus_best_pretraining_expert"]["mean"] <= high


def test_experts_weights_scores_a_weighting_against_the_single_colour_experts(capsys):
    from basis_bench.envs.fruit import PAPER_TEST_WEIGHTS
    from basis_bench.experts.report import expert_report

    paper = ",".join(f"{w:g}" for w in PAPER_TEST_WEIGHTS.values())
    test = basis_bench.task_space("BasisFruit-v1").test[0]
    suite = ",".join(f"{w:g}" for w in test.weights.values())
    args = ["experts", "--envs", "BasisFruit-v1", "--episodes", "2", "--workers", "1", "--json"]
    assert main([*args, "--weights", paper, "--weights", suite]) == 0
    first, second = json.loads(capsys.readouterr().out)
    assert first["task"]["weights"] == PAPER_TEST_WEIGHTS
    names = [row["policy"] for row in first["rows"]]
    assert names[1:] == ["random", "expert train/0", "expert train/1", "expert train/2"]
    assert first["best_pretraining_expert"]["policy"].startswith("expert train/")
    assert sum(first["feature_shares"].values()) == pytest.approx(1.0)
    assert set(first["features_per_episode"]) == {"red", "orange", "green"}
    # The suite's test weights: the same returns as the test task's own report.
    report = expert_report("BasisFruit-v1", episodes=2)
    by_name = {row["policy"]: row["returns"] for row in report["rows"]}
    assert second["expert"]["returns"] == report["expert"]["returns"]
    for row in second["rows"][1:]:
        assert row["returns"] == by_name[row["policy"]]


def test_experts_weights_refusals(capsys):
    base = ["experts", "--episodes", "1", "--workers", "1"]
    assert main([*base, "--weights", "0.8,0.2,0"]) == 2  # every env: the weights fit none
    assert "exactly one env" in capsys.readouterr().out
    assert main([*base, "--envs", "BasisFruit-v1", "--weights", "0.8,0.2"]) == 2
    assert "red, orange, green" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main([*base, "--envs", "BasisFruit-v1", "--weights", "0.8,red"])
    assert "comma-separated numbers" in capsys.readouterr().err


def test_experts_report_on_the_validation_task(capsys):
    """``--task val``: the val expert against random and the pre-training experts on val's
    reward, where the demonstrators' settings are checked (the test task is for scoring)."""
    from basis_bench.experts.report import expert_report

    args = ["experts", "--envs", "BasisFruit-v1", "--episodes", "2", "--workers", "1", "--json"]
    assert main([*args, "--task", "val", "--no-cache"]) == 0
    (report,) = json.loads(capsys.readouterr().out)
    val = basis_bench.task_space("BasisFruit-v1").task("val")
    assert report["task"] == val.to_dict()
    assert report["rows"][0]["policy"].startswith("expert val ")
    test = expert_report("BasisFruit-v1", episodes=2)
    assert report["expert"]["returns"] != test["expert"]["returns"]  # another reward scored
    assert main([*args, "--lookahead", "3"]) == 2  # Fruit's planner has no lookahead
    assert "--lookahead" in capsys.readouterr().out
    assert main([*args, "--task", "val", "--weights", "0.8,0.2,0"]) == 2
    assert "--weights" in capsys.readouterr().out
    with pytest.raises(ValueError, match="lookahead"):
        expert_report("BasisFruit-v1", episodes=1, lookahead=2)


def test_experts_report_rows_are_cached_and_resumed(tmp_path, monkeypatch):
    from basis_bench.experts import report as report_module

    measured = []
    evaluate = report_module.evaluate

    def counted_evaluate(env_id, task, policy, *args, **kwargs):
        measured.append(getattr(policy, "temperature", "random"))
        return evaluate(env_id, task, policy, *args, **kwargs)

    monkeypatch.setattr(report_module, "evaluate", counted_evaluate)
    first = report_module.expert_report("BasisFruit-v1", episodes=2, cache_dir=tmp_path)
    assert len(measured) == len(first["rows"]) == 6
    rows = sorted((tmp_path / "BasisFruit-v1").glob("*.json"))
    assert len(rows) == 6
    rows[0].write_text(rows[0].read_text()[:50])  # an interrupted write or a damaged file
    measured.clear()
    again = report_module.expert_report("BasisFruit-v1", episodes=2, cache_dir=tmp_path)
    assert len(measured) == 1 and again["rows"] == first["rows"]
    measured.clear()
    monkeypatch.setattr(report_module, "default_temperature", lambda env_id: 0.5)
    report_module.expert_report("BasisFruit-v1", episodes=2, cache_dir=tmp_path)
    assert measured == [0.5, 0.5, 0.5, 0.5]  # the rows of the changed demonstrator only


def test_interrupted_dqn_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    import basis_bench.experts.dqn as dqn

    config = DQNConfig(
        total_steps=120, learning_starts=20, checkpoint_every=60, buffer_size=500, batch_size=16
    )
    real_update, calls = dqn._update, []

    def interrupted_update(*args):
        calls.append(1)
        if len(calls) == 45:  # after the checkpoint at step 60
            raise KeyboardInterrupt
        real_update(*args)

    monkeypatch.setattr(dqn, "_update", interrupted_update)
    with pytest.raises(KeyboardInterrupt):
        train_dqn("BasisRoundabout-v0", config, tmp_path, quiet=True)
    halfway = torch.load(tmp_path / "state.pt", weights_only=True)
    assert halfway["step"] == 60
    monkeypatch.setattr(dqn, "_update", real_update)
    result = train_dqn("BasisRoundabout-v0", config, tmp_path, quiet=True)
    assert result["steps"] == 120
    final = torch.load(tmp_path / "state.pt", weights_only=True)
    # Transitions kept from before the interruption, new ones added (autoreset steps are not
    # transitions, so fewer than 120 are stored).
    assert halfway["stored"] < final["stored"] <= 120
    np.testing.assert_array_equal(final["buffer"]["obs"][:10], halfway["buffer"]["obs"][:10])


def test_expert_checkpoint_tampering_is_detected(tmp_path, monkeypatch):
    env_id = "BasisRoundabout-v0"
    network = make_network(env_id)
    checkpoint = tmp_path / f"{env_id}.pt"
    torch.save(network.state_dict(), checkpoint)
    config = {"hidden": 256, "gamma": 0.9}
    record = {"kind": "dqn", "sha256": sha256_file(checkpoint), "config": config}
    checkpoint.with_suffix(".json").write_text(json.dumps(record))
    monkeypatch.setattr(experts, "CHECKPOINT_DIR", tmp_path)
    policy = experts.load_expert(env_id, "test")
    assert policy.kind == "boltzmann"
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    policy.start_episode(env)
    assert 0 <= policy.act(obs, np.random.default_rng(0)) < 5
    checkpoint.write_bytes(checkpoint.read_bytes()[:-10])
    with pytest.raises(ValueError, match="sha256.*changed or truncated"):
        experts.load_expert(env_id, "test")
    shutil.rmtree(tmp_path)
    tmp_path.mkdir()
    with pytest.raises(FileNotFoundError, match="basis-bench experts train --env"):
        experts.load_expert(env_id, "test")


def test_demos_make_show_and_refuse_overwrite(tmp_path, capsys):
    args = [
        "demos",
        "make",
        "--env",
        "BasisFruit-v1",
        "--task",
        "test",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--root",
        str(tmp_path),
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    dataset_id = out.split("wrote ")[1].split(":")[0].strip()
    demos = load_demonstrations(dataset_id, root=tmp_path, trajectories=2)
    assert len(demos.actions) == 512
    assert main(args) == 2
    assert "--force" in capsys.readouterr().out
    assert main([*args, "--force"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert main(["demos", "show", dataset_id, "--root", str(tmp_path), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["checksum"]["verified"] and shown["episodes"] == 2
    assert shown["expert"]["kind"] == "planner" and shown["expert"]["temperature"] == 0.01


@pytest.mark.parametrize("env_id", ["BasisHighway-v0", "BasisRoundabout-v0"])
def test_search_tree_expert_acts_as_the_reference_search(env_id):
    """The tree search (the default) and the straightforward one (a copy per rollout) give
    bit-identical Q-values, hence the same Boltzmann actions, over two short seeded episodes
    (the committed expert, its card's lookahead), also after a step the search did not see
    (the tree starts anew)."""
    space = basis_bench.task_space(env_id)
    experts_ = {
        reference: experts.load_expert(env_id, space.test[0]).q_function.__self__
        for reference in (True, False)
    }
    experts_[True].reference = True
    policy = QPolicy(experts_[False].q_values, experts.default_temperature(env_id))
    env = gym.make(env_id, task="test", config={"duration": 5})
    for episode in range(2):
        obs, _ = env.reset(seed=40 + episode)
        for expert in experts_.values():
            expert.start_episode(env)
        rng = np.random.default_rng(episode)
        truncated, step = False, 0
        while not truncated:  # 5 steps
            np.testing.assert_array_equal(
                experts_[False].q_values(obs), experts_[True].q_values(obs)
            )
            if episode == 1 and step == 1:
                obs, *_ = env.step(1)  # unseen by the search
            obs, _, _, truncated, _ = env.step(policy.act(obs, rng))
            step += 1
