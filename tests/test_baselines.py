"""The baselines: their losses on hand-computed examples, and each agent end to end on every env."""

from __future__ import annotations

import functools
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import basis_bench  # noqa: F401  (registers the envs)
from basis_bench.agents import (
    make_agent,
    make_irl_problem,
    make_pretraining_suite,
    pretrain_or_load,
)
from basis_bench.agents.baselines.losses import (
    bc_loss,
    implicit_reward,
    iq_learn_loss,
    iq_learn_terms,
    iql_losses,
    iql_q_target,
    iql_reward_target,
    iql_shifted_q_target,
)
from basis_bench.agents.baselines.mt_irl import basis_pretrain_updates
from basis_bench.agents.basis import BasisConfig
from basis_bench.agents.registry import check_agent_class, get_agent_class
from basis_bench.demos import collect_episodes, load_demonstrations, write_dataset
from basis_bench.envs import ENV_IDS
from basis_bench.experts import load_expert, random_policy

torch.set_num_threads(1)  # tiny networks: threads only add overhead (and share the machine)

FRUIT = "BasisFruit-v1"
BASELINES = ("bc", "iq-learn", "iq-learn-offline", "iql", "mt-irl")
LN2, LN3, LN6 = math.log(2), math.log(3), math.log(6)

# Tiny runs: a few updates of small batches.
TINY_BATCH = {FRUIT: 32, "BasisHighway-v0": 8, "BasisRoundabout-v0": 8}


def tiny(label: str, env_id: str) -> dict:
    batch = TINY_BATCH[env_id]
    if label == "mt-irl":
        return {
            "irl_batch_size": batch,
            "pretrain_batch_size": batch,
            "pretrain_gradient_steps": 4,
            "pretrain_demo_transitions": 16,
        }
    config = {"batch_size": batch}
    if label == "iq-learn":  # one vector step of uniform actions, then the soft policy acts
        config["random_steps"] = 16 if env_id == FRUIT else 2
    return config


def t(*rows) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float64)


# ====================================================================== BC
def test_bc_loss_is_the_cross_entropy_of_the_demonstrated_action():
    logits = t([0.0, LN3], [0.0, LN3])  # softmax = (1/4, 3/4)
    assert bc_loss(logits[:1], torch.tensor([1])).item() == pytest.approx(math.log(4 / 3))
    assert bc_loss(logits, torch.tensor([1, 0])).item() == pytest.approx(
        (math.log(4 / 3) + math.log(4)) / 2
    )


# ====================================================================== IQ-Learn
# Two states, two actions, alpha = 1, gamma = 0.5, c = 0.5 (so 1/(4c) = 1/2).
# Row A (expert): Q(s_A, .) = (0, 0), a = 0, Q(s', .) = (ln 3, ln 3):
#   V(s_A) = ln 2, V(s') = ln 6, y = ln 6 / 2, r = Q(s_A, 0) - y = -ln 6 / 2.
# Row B (policy): Q(s_B, .) = (ln 2, 0), a = 1, Q(s', .) = (0, 0):
#   V(s_B) = ln 3, V(s') = ln 2, y = ln 2 / 2, r = -ln 2 / 2.
IQ = dict(gamma=0.5, alpha=1.0, chi2_c=0.5)
ROW_A = dict(q=t([0.0, 0.0]), a=0, next_q=t([LN3, LN3]))
ROW_B = dict(q=t([LN2, 0.0]), a=1, next_q=t([0.0, 0.0]))


def _rows(*rows):
    return (
        torch.cat([r["q"] for r in rows]),
        torch.tensor([r["a"] for r in rows]),
        torch.cat([r["next_q"] for r in rows]),
        torch.ones(len(rows), dtype=torch.float64),
    )


def test_iq_learn_offline_loss_by_hand():
    """-E[r] + E[V(s) - y] + E[r^2] / (4c) = ln6/2 + (ln2 - ln6/2) + (ln6)^2/8."""
    loss = iq_learn_loss(*_rows(ROW_A), **IQ)
    assert loss.item() == pytest.approx(LN2 + LN6**2 / 8)
    terms = iq_learn_terms(*_rows(ROW_A), **IQ)
    assert terms["expert"].item() == pytest.approx(LN6 / 2)
    assert terms["value"].item() == pytest.approx(LN2 - LN6 / 2)
    assert terms["chi2"].item() == pytest.approx(LN6**2 / 8)


def test_iq_learn_online_loss_by_hand():
    """Expert term on row A only; value and chi^2 terms over both rows (or chi^2 on A only)."""
    expert = torch.tensor([True, False])
    value = ((LN2 - LN6 / 2) + (LN3 - LN2 / 2)) / 2
    loss = iq_learn_loss(*_rows(ROW_A, ROW_B), expert=expert, **IQ)
    assert loss.item() == pytest.approx(LN6 / 2 + value + (LN6**2 / 4 + LN2**2 / 4) / 2 / 2)
    expert_only = iq_learn_loss(*_rows(ROW_A, ROW_B), expert=expert, regularise_all=False, **IQ)
    assert expert_only.item() == pytest.approx(LN6 / 2 + value + LN6**2 / 8)


def test_iq_learn_termination_and_temperature():
    q, a, next_q, _ = _rows(ROW_A)
    # A termination drops V(s'): y = 0, r = Q(s, a) = 0.
    assert iq_learn_loss(q, a, next_q, torch.zeros(1, dtype=torch.float64), **IQ).item() == (
        pytest.approx(LN2)
    )
    # alpha scales the soft value: V = alpha * logsumexp(Q / alpha); alpha = 0.5 on (0, 0)
    # gives 0.5 ln 2, and V(s') = ln 3 + 0.5 ln 2.
    r = implicit_reward(q, a, next_q, torch.ones(1), gamma=0.5, alpha=0.5)
    assert r.item() == pytest.approx(-(LN3 + 0.5 * LN2) / 2)


def test_iq_learn_gradient_reaches_next_q_only_when_passed_live():
    q = t([0.0, 0.0]).requires_grad_()
    next_q = t([LN3, LN3]).requires_grad_()
    iq_learn_loss(q, torch.tensor([0]), next_q, torch.ones(1, dtype=torch.float64), **IQ).backward()
    assert next_q.grad is not None and q.grad is not None
    # dL/dQ(s, .) = -1{a} + softmax(Q) + 2 r 1{a} / (4c): at r = -ln6/2, (-1 + 1/2 - ln 6/2, 1/2)
    assert q.grad[0].tolist() == pytest.approx([-0.5 - LN6 / 2, 0.5])


def test_iq_learn_on_a_tabular_mdp_recovers_the_expert_policy():
    """Offline IQ-Learn on a Q table of two states and two actions (deterministic moves: action
    b goes to state b) from a Boltzmann expert's occupancy: the greedy policy is the expert's."""
    rng = np.random.default_rng(0)
    expert_pi = np.array([[0.9, 0.1], [0.2, 0.8]])
    s = [0]
    for _ in range(4000):
        s.append(int(rng.random() < expert_pi[s[-1], 1]))
    states = torch.tensor(s[:-1])
    actions = torch.tensor(s[1:])  # action b leads to state b
    q = torch.zeros(2, 2, requires_grad=True)
    optimizer = torch.optim.Adam([q], lr=0.05)
    for _ in range(1500):
        loss = iq_learn_loss(
            q[states],
            actions,
            q[actions],
            torch.ones(len(actions)),
            gamma=0.5,
            alpha=1.0,
            chi2_c=0.5,
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert q.argmax(1).tolist() == [0, 1]
    policy = torch.softmax(q.detach(), 1).numpy()
    assert np.abs(policy - expert_pi).max() < 0.15, policy


# ====================================================================== deep inverse Q-learning
def test_iql_reward_target_by_hand():
    # n = 2: y = eta(a) + r(b) - eta(b), eta = log pi - Q^Sh.
    # (ln 0.75 - 1) + 5 - (ln 0.25 - 2) = ln 3 + 6.
    y = iql_reward_target(
        t([math.log(0.75), math.log(0.25)]), t([1.0, 2.0]), t([99.0, 5.0]), torch.tensor([0])
    )
    assert y.item() == pytest.approx(LN3 + 6)
    # n = 3, Q^Sh = 0: ln 0.5 + ((1 - ln 0.25) + (3 - ln 0.25)) / 2 = ln 2 + 2.
    y = iql_reward_target(
        t([math.log(0.5), math.log(0.25), math.log(0.25)]),
        t([0.0, 0, 0]),
        t([99.0, 1.0, 3.0]),
        torch.tensor([0]),
    )
    assert y.item() == pytest.approx(LN2 + 2)


def test_iql_shifted_and_q_targets_by_hand():
    next_q = t([1.0, 3.0], [1.0, 3.0])
    shifted = iql_shifted_q_target(next_q, torch.tensor([1.0, 0.0], dtype=torch.float64), 0.5)
    assert shifted.tolist() == [1.5, 0.0]  # gamma * max; nothing after a termination
    assert iql_q_target(
        t(2.0, 2.0)[0], next_q, torch.ones(2, dtype=torch.float64), 0.5
    ).tolist() == [3.5, 3.5]


# A two-state, two-action MDP worked out on paper: action b moves to state b, gamma = 0.5,
# r = [[0, 1], [0, 2]]. Q*(s1, 1) = 2 + 0.5 * 4 = 4 (V(s1) = 4), Q*(s0, 1) = 1 + 0.5 * 4 = 3,
# Q*(s0, 0) = Q*(s1, 0) = 0.5 * V(s0) = 1.5; so Q^Sh(s, b) = 0.5 * V(b) = (1.5, 2) in both states.
GAMMA = 0.5
R_TRUE = np.array([[0.0, 1.0], [0.0, 2.0]])
Q_TRUE = np.array([[1.5, 3.0], [1.5, 4.0]])
Q_SHIFT = np.array([[1.5, 2.0], [1.5, 2.0]])


def _log_softmax(x):
    return x - np.log(np.exp(x).sum(1, keepdims=True))


def test_iql_targets_hold_at_the_true_reward_of_the_worked_example():
    np.testing.assert_allclose(R_TRUE + GAMMA * Q_TRUE.max(1)[None, :], Q_TRUE)  # Q* is right
    log_pi = torch.tensor(_log_softmax(Q_TRUE))  # the Boltzmann expert
    states, actions = torch.tensor([0, 0, 1, 1]), torch.tensor([0, 1, 0, 1])
    q_true = torch.tensor(Q_TRUE)
    shifted = iql_shifted_q_target(q_true[actions], torch.ones(4, dtype=torch.float64), GAMMA)
    np.testing.assert_allclose(shifted.numpy(), Q_SHIFT[states, actions])
    # E.g. (s0, a0): eta = (1.5 - lse) - 1.5, eta(s0, 1) = (3 - lse) - 2, so
    # y = -lse + r(s0, 1) - (1 - lse) = 1 - 1 = 0 = r(s0, 0): logsumexp cancels.
    y = iql_reward_target(
        log_pi[states], torch.tensor(Q_SHIFT)[states], torch.tensor(R_TRUE)[states], actions
    )
    np.testing.assert_allclose(y.numpy(), R_TRUE[states, actions], atol=1e-12)
    losses = iql_losses(
        logits=q_true[states],
        q_shift=torch.tensor(Q_SHIFT)[states],
        reward=torch.tensor(R_TRUE)[states],
        q=q_true[states],
        actions=actions,
        next_q_target=q_true[actions],
        reward_target=torch.tensor(R_TRUE)[states],
        not_terminated=torch.ones(4, dtype=torch.float64),
        gamma=GAMMA,
    )
    for name in ("shifted_q", "reward", "q"):  # all three regressions are at their targets
        assert losses[name].item() == pytest.approx(0.0, abs=1e-20)
    assert losses["classifier"].item() == pytest.approx(-_log_softmax(Q_TRUE).mean())


def test_iql_iteration_recovers_the_reward_up_to_shaping():
    """Tabular IQL (each table moved halfway to its target per sweep) from the Boltzmann
    expert's exact log pi: the recovered Q reproduces pi, and r - r_true is potential-based
    shaping Phi(s) - gamma Phi(s'), the ambiguity the method leaves."""
    log_pi = torch.tensor(_log_softmax(Q_TRUE))
    states, actions = torch.tensor([0, 0, 1, 1]), torch.tensor([0, 1, 0, 1])
    ones = torch.ones(4, dtype=torch.float64)
    shift, reward, q = (torch.zeros(2, 2, dtype=torch.float64) for _ in range(3))
    for _ in range(300):
        y_shift = iql_shifted_q_target(q[actions], ones, GAMMA)
        shift = shift + 0.5 * (y_shift.view(2, 2) - shift)
        y_reward = iql_reward_target(log_pi[states], shift[states], reward[states], actions)
        reward = reward + 0.5 * (y_reward.view(2, 2) - reward)
        y_q = iql_q_target(reward.view(-1), q[actions], ones, GAMMA)
        q = q + 0.5 * (y_q.view(2, 2) - q)
    np.testing.assert_allclose(torch.log_softmax(q, 1).numpy(), log_pi.numpy(), atol=1e-6)
    # r - r_true = Phi(s) - gamma * Phi(s'), s' = a: four equations, two unknowns.
    a_matrix = np.zeros((4, 2))
    for row, (s, a) in enumerate(zip(states.tolist(), actions.tolist(), strict=True)):
        a_matrix[row, s] += 1.0
        a_matrix[row, a] -= GAMMA
    diff = (reward.numpy() - R_TRUE).reshape(-1)
    phi, *_ = np.linalg.lstsq(a_matrix, diff, rcond=None)
    np.testing.assert_allclose(a_matrix @ phi, diff, atol=1e-6)


def test_iql_losses_reach_only_their_own_outputs():
    outs = {k: torch.randn(3, 2, requires_grad=True) for k in ("logits", "q_shift", "reward", "q")}
    nxt, rt = torch.randn(3, 2, requires_grad=True), torch.randn(3, 2, requires_grad=True)
    losses = iql_losses(
        **outs,
        actions=torch.tensor([0, 1, 1]),
        next_q_target=nxt,
        reward_target=rt,
        not_terminated=torch.ones(3),
        gamma=0.9,
        log_prob_floor=-3.0,
    )
    losses["reward"].backward(retain_graph=True)
    assert outs["reward"].grad is not None
    assert all(outs[k].grad is None for k in ("logits", "q_shift", "q"))
    assert nxt.grad is None and rt.grad is None
    losses["total"].backward()
    assert all(outs[k].grad is not None for k in outs)


# ====================================================================== demonstrations
@pytest.fixture(scope="module")
def demo_root(tmp_path_factory):
    return tmp_path_factory.mktemp("datasets")


@functools.cache
def _dataset(env_id: str, root) -> str:
    """One demonstration episode of ``test`` per env: Fruit's expert, a random driver (the
    driving experts may still be training)."""
    if env_id == FRUIT:
        policy, expert = load_expert(FRUIT, "test"), {"kind": "planner", "temperature": 0.01}
    else:
        policy, expert = random_policy(5), {"kind": "random"}
    episodes = collect_episodes(env_id, "test", policy, episodes=1, seed=0, progress=False)
    return write_dataset(episodes, env_id=env_id, task="test", expert=expert, seed=0, root=root)


def demos_of(env_id: str, root):
    return load_demonstrations(_dataset(env_id, root), root=root, trajectories=1)


def _test_source(env_id, root):
    """A demonstration source for the tests: the test task's demos for every task."""

    def source(task_index, transitions, trajectories):
        return load_demonstrations(
            _dataset(env_id, root), root=root, transitions=transitions, trajectories=trajectories
        )

    return source


# ====================================================================== registry
def test_every_baseline_implements_the_protocol():
    for name in BASELINES:
        cls = check_agent_class(get_agent_class(name), name)
        assert cls.name == name and cls.__module__.startswith("basis_bench.agents.baselines.")
    assert not get_agent_class("bc").has_reward
    assert all(get_agent_class(n).has_reward for n in ("iq-learn", "iql", "mt-irl"))


# ====================================================================== end to end
def _run(label, env_id, demo_root, tmp_path, env_steps=0, **overrides):
    agent = get_agent_class(label)(env_id, 0, {**tiny(label, env_id), **overrides})
    suite = make_pretraining_suite(
        env_id, 64, seed=0, demonstration_source=_test_source(env_id, demo_root)
    )
    pretrain_or_load(agent, suite, tmp_path)
    assert suite.steps_used == 0  # no baseline pre-trains in the environment
    problem = make_irl_problem(
        env_id, demos_of(env_id, demo_root), env_steps=env_steps, gradient_steps=3
    )
    agent.fit(problem)
    return agent, problem, suite


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("label", BASELINES)
def test_each_baseline_runs_end_to_end(label, env_id, demo_root, tmp_path):
    budget = 32 if env_id == FRUIT else 4  # every agent gets it; only iq-learn steps the envs
    agent, problem, _ = _run(label, env_id, demo_root, tmp_path, env_steps=budget)
    assert problem.steps_used == (budget if label == "iq-learn" else 0)
    rng = np.random.default_rng(0)
    env = gym.make(env_id, task="test")
    obs, _ = env.reset(seed=5)
    for _ in range(3):
        action = agent.act(obs, rng)
        assert 0 <= action < env.action_space.n
        obs, *_ = env.step(action)
    demos = demos_of(env_id, demo_root)
    rewards = agent.reward(demos.observations, demos.actions, demos.next_observations)
    if agent.has_reward:
        assert rewards.shape == (len(demos),) and np.isfinite(rewards).all()
    else:
        assert rewards is None  # not applicable, never zeros
    assert agent.act_batch(demos.observations[:7], rng).shape == (7,)
    each = agent.act_each(demos.observations[:7], [np.random.default_rng(i) for i in range(7)])
    alone = [agent.act(o, np.random.default_rng(i)) for i, o in enumerate(demos.observations[:7])]
    np.testing.assert_array_equal(each, alone)  # row i as act(obs[i], rngs[i]): lockstep eval


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_online_iq_learn_spends_exactly_its_env_step_budget(env_id, demo_root, tmp_path):
    budget = 40 if env_id == FRUIT else 7  # 7: a prime, so the driving envs step one at a time
    agent, problem, _ = _run("iq-learn", env_id, demo_root, tmp_path, env_steps=budget)
    assert agent.online_used and agent.config.online
    assert problem.steps_used == budget == agent.env_steps_used
    assert agent.fit_log[-1]["env_steps"] == budget


def test_offline_iq_learn_takes_no_env_steps_and_online_needs_a_budget(demo_root, tmp_path):
    agent, problem, _ = _run("iq-learn-offline", FRUIT, demo_root, tmp_path, env_steps=64)
    assert not agent.online_used and problem.steps_used == 0 and not agent.config.online
    with pytest.raises(ValueError, match="needs reward-free env steps"):
        _run("iq-learn", FRUIT, demo_root, tmp_path, env_steps=0)
    with pytest.raises(ValueError, match="iq-learn-offline"):
        get_agent_class("iq-learn")(FRUIT, 0, {"online": False})
    with pytest.raises(ValueError, match="'iq-learn'"):
        get_agent_class("iq-learn-offline")(FRUIT, 0, {"online": True})


def test_iq_learn_reward_is_q_minus_gamma_v_next(demo_root, tmp_path):
    agent, *_ = _run("iq-learn-offline", FRUIT, demo_root, tmp_path)
    demos = demos_of(FRUIT, demo_root)
    obs, acts, nxt = demos.observations[:9], demos.actions[:9], demos.next_observations[:9]
    q, next_q = agent.q_values(obs), agent.q_values(nxt)
    alpha, gamma = agent.config.alpha, agent.config.gamma
    v_next = alpha * np.log(
        np.exp((next_q - next_q.max(1, keepdims=True)) / alpha).sum(1)
    ) + next_q.max(1)
    np.testing.assert_allclose(
        agent.reward(obs, acts, nxt), q[np.arange(9), acts] - gamma * v_next, rtol=1e-4, atol=1e-6
    )


def test_bc_learns_the_demonstrated_actions(demo_root):
    demos = demos_of(FRUIT, demo_root)
    agent = get_agent_class("bc")(FRUIT, 0, {"batch_size": 64})
    agent.fit(make_irl_problem(FRUIT, demos, gradient_steps=150))
    assert agent.fit_log[-1]["bc_loss"] < agent.fit_log[0]["bc_loss"]
    greedy = agent.logits(demos.observations).argmax(1)
    assert np.mean(greedy == demos.actions) > 0.6


def test_iql_trains_all_four_networks(demo_root, tmp_path):
    agent = get_agent_class("iql")(FRUIT, 0, tiny("iql", FRUIT))
    agent.fit(make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), gradient_steps=0))
    before = {k: [p.clone() for p in net.parameters()] for k, net in agent.nets.items()}
    agent.fit(make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), gradient_steps=2))
    for k, net in agent.nets.items():  # same seed: the same initial networks, then 2 steps
        assert any(not torch.equal(a, b) for a, b in zip(before[k], net.parameters())), k
    assert set(agent.fit_log[-1]) >= {"classifier_loss", "shifted_q_loss", "reward_loss", "q_loss"}


# ====================================================================== mt-irl
def test_basis_pretrain_update_count_is_what_basis_makes():
    config = {"num_envs": 16, "learning_starts": 64, "batch_size": 32, "env_steps_per_update": 8}
    agent = make_agent("basis", FRUIT, 0, config)
    agent.pretrain(make_pretraining_suite(FRUIT, 512, seed=0))
    # 32 vector steps of 16; learning from step 4 (64 transitions), 2 updates per step after.
    expected = (32 - 4 + 1) * 2
    assert agent.pretrain_log[-1]["updates"] == expected
    assert basis_pretrain_updates(FRUIT, 512, BasisConfig.for_env(FRUIT, **config)) == expected
    assert basis_pretrain_updates(FRUIT, 0) == 0


def test_mt_irl_needs_demonstrations():
    agent = get_agent_class("mt-irl")(FRUIT, 0, tiny("mt-irl", FRUIT))
    with pytest.raises(ValueError, match="offers none"):
        agent.pretrain(make_pretraining_suite(FRUIT, 64, seed=0))


@pytest.mark.parametrize("finetune_phi", [True, False])
def test_mt_irl_pretrains_each_task_and_records_its_demonstrations(
    demo_root, tmp_path, finetune_phi
):
    cls = get_agent_class("mt-irl")
    config = {**tiny("mt-irl", FRUIT), "pretrain_finetune_phi": finetune_phi}
    agent = cls(FRUIT, 0, config)
    untrained = agent._build(3)
    suite = make_pretraining_suite(
        FRUIT, 64, seed=0, demonstration_source=_test_source(FRUIT, demo_root)
    )
    first = pretrain_or_load(agent, suite, tmp_path)
    assert not first.cached and suite.steps_used == 0
    assert [d["task_index"] for d in agent.pretrain_demonstrations] == [0, 1, 2]
    assert agent.pretrain_demonstration_transitions == 3 * 16
    moved = ~torch.isclose(agent.net.w, untrained.w).all(1)
    assert moved.all()  # 4 steps cycle the 3 tasks: every w_k was trained
    phi_same = all(
        torch.equal(a, b)
        for a, b in zip(agent.net.phi_head.parameters(), untrained.phi_head.parameters())
    )
    assert phi_same != finetune_phi
    again = cls(FRUIT, 0, {**config, "irl_gradient_steps": 7})  # an IRL-only field
    second = pretrain_or_load(
        again,
        make_pretraining_suite(
            FRUIT, 64, seed=0, demonstration_source=_test_source(FRUIT, demo_root)
        ),
        tmp_path,
    )
    assert second.cached and again.pretrain_demonstrations == agent.pretrain_demonstrations
    assert again.pretrain_gradient_steps == 4
    assert "irl_bc_temperature" in agent.pretrain_key()
    assert "irl_gradient_steps" not in agent.pretrain_key()
    again.fit(make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), gradient_steps=0))
    assert torch.allclose(again._irl["w"].detach(), again.net.w.mean(0))  # BASIS's IRL start


def test_iq_learn_with_a_target_network(demo_root, tmp_path):
    agent, problem, _ = _run(
        "iq-learn", FRUIT, demo_root, tmp_path, env_steps=40, target_update_interval=2
    )
    assert agent.online_used and problem.steps_used > 0
    assert np.isfinite(agent.fit_log[-1]["loss"])


@pytest.mark.parametrize(
    ("label", "overrides"),
    [
        ("iq-learn", {}),
        ("iq-learn", {"target_update_interval": 2}),
        ("iq-learn-offline", {}),
        ("iql", {}),
    ],
)
def test_encoding_the_grids_once_gives_the_same_fit_bit_for_bit(
    label, overrides, demo_root, tmp_path, monkeypatch
):
    """IQ-Learn's and IQL's fit encode the demonstrations' grids once
    (``encoded_inputs``); with no encoded inputs the networks encode every batch, the loop as
    it was: the same batches, losses and parameters, bit for bit (online iq-learn encodes its
    replay samples per step)."""
    module = get_agent_class(label).__module__
    runs = []
    for encode_once in (True, False):
        if not encode_once:
            monkeypatch.setattr(f"{module}.encoded_inputs", lambda net, demos: {})
        agent, _, _ = _run(label, FRUIT, demo_root, tmp_path / str(encode_once), 40, **overrides)
        nets = [agent.net] if label.startswith("iq-learn") else list(agent.nets.values())
        runs.append(([p.detach().clone() for n in nets for p in n.parameters()], agent.fit_log))
    (params, log), (old_params, old_log) = runs
    assert log == old_log
    assert len(params) == len(old_params)
    assert all(torch.equal(a, b) for a, b in zip(params, old_params, strict=True))
