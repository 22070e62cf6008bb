"""Re-optimisation: the fixed learners that turn a reward function into a policy."""

import gymnasium as gym
import numpy as np

import basis_bench  # noqa: F401  (registers the envs)
from basis_bench.demos.collect import collect_episodes
from basis_bench.experts.fruit_planner import PLANNER_GAMMA, FruitPlanner
from basis_bench.experts.policy import random_policy
from basis_bench.metrics.true_reward import true_reward_function
from basis_bench.reoptimise import reoptimised_policy

FRUIT = "BasisFruit-v1"


def _fruit_states(task: str, n: int = 6):
    """``n`` observations of ``task``'s env, a few random steps apart, and the env."""
    env = gym.make(FRUIT, task=task)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    states = []
    for _ in range(n):
        for _ in range(7):
            obs, *_ = env.step(int(rng.integers(4)))
        states.append(obs)
    return states, env


def test_fruit_true_reward_reproduces_the_planner_q_values():
    """With a pick-up ending the plan (the planner's model) the Q-values are the planner's."""
    from basis_bench.reoptimise import FruitLearner

    for task in ("train/0", "test"):
        states, env = _fruit_states(task)
        learner = FruitLearner(FRUIT, None, stationary=False)
        learner.start_episode(env)
        planner = FruitPlanner(env.unwrapped.task)
        for obs in states:
            np.testing.assert_allclose(learner.q_values(obs), planner.q_values(obs), atol=1e-12)


def test_fruit_constant_reward_acts_uniformly():
    states, _ = _fruit_states("test", n=1)
    learner = reoptimised_policy(FRUIT, lambda o, a, n: np.full(len(a), 3.0))
    draws = [learner.act(states[0], np.random.default_rng(i)) for i in range(400)]
    counts = np.bincount(draws, minlength=4)
    chi_square = float(((counts - 100) ** 2 / 100).sum())
    assert chi_square < 16.3, counts  # 3 degrees of freedom, p = 0.001


def test_fruit_affine_reward_gives_the_same_actions():
    true = true_reward_function(FRUIT, "test")
    learner = reoptimised_policy(FRUIT, true)
    affine = reoptimised_policy(FRUIT, lambda o, a, n: 2.5 * true(o, a, n) + 7.0)
    states, _ = _fruit_states("test", n=3)
    for obs in states:
        q = learner.q_values(obs)
        np.testing.assert_allclose(affine.q_values(obs), 2.5 * q + 7.0 / (1 - PLANNER_GAMMA))
    kwargs = dict(episodes=1, seed=0, kind="eval", progress=False)
    base = collect_episodes(FRUIT, "test", learner, **kwargs)[0]
    moved = collect_episodes(FRUIT, "test", affine, **kwargs)[0]
    np.testing.assert_array_equal(base.actions, moved.actions)


def test_fruit_true_reward_beats_random():
    kwargs = dict(episodes=2, seed=0, kind="eval", progress=False)
    learned = collect_episodes(FRUIT, "test", reoptimised_policy(FRUIT, true_reward=True), **kwargs)
    floor = collect_episodes(FRUIT, "test", random_policy(4), **kwargs)
    mean = np.mean([e.total_return for e in learned])
    assert mean > 5 * max(1.0, np.mean([e.total_return for e in floor]))


def test_driving_one_decision():
    for env_id, reward_fn in (
        ("BasisHighway-v0", None),  # the true reward, from the simulator copies
        ("BasisRoundabout-v0", lambda o, a, n: n[:, 0, 3]),  # a learned-style reward of s'
    ):
        env = gym.make(env_id, task="test")
        obs, _ = env.reset(seed=0)
        policy = reoptimised_policy(env_id, reward_fn)
        policy.start_episode(env)
        action = policy.act(obs, np.random.default_rng(0))
        assert isinstance(action, int) and 0 <= action < env.action_space.n


def test_fruit_stationary_learner_optimises_a_noisy_reward():
    """Small smooth noise on the true reward (a learned reward's) does not make the default
    learner give up fruit; the planner's model (a pick-up ends the plan) does."""
    from basis_bench.metrics import true_reward_function
    from basis_bench.reoptimise import FruitLearner

    true = true_reward_function(FRUIT, "val")
    weights = np.random.default_rng(0).normal(size=(192, 4))

    def noisy(o, a, n):
        x = np.asarray(o, np.float64).reshape(len(o), -1) / 10.0
        z = np.tanh(x @ weights / 4.0)[np.arange(len(a)), np.asarray(a)]
        return true(o, a, n) + 0.05 * z / max(1e-9, z.std())

    returns = {}
    for stationary in (True, False):
        episodes = collect_episodes(
            FRUIT,
            "val",
            FruitLearner(FRUIT, noisy, stationary=stationary),
            episodes=2,
            seed=0,
            kind="eval",
            progress=False,
        )
        returns[stationary] = np.mean([e.total_return for e in episodes])
    assert returns[True] > 30 > 10 > returns[False], returns


def test_driving_search_tree_learner_plans_as_the_reference_learner():
    """The tree kept between decisions (the default) and the straightforward search (a tree of
    copies per decision) give bit-identical scores and tie tolerances, hence the same actions,
    on both driving envs, for the true reward and a reward of (s, a, s'), over short seeded
    episodes whose last decisions look ahead fewer steps than the depth (the episode ends), one
    of them with a step the learner did not choose (another subtree goes on)."""
    from basis_bench.reoptimise import DrivingLearner, greedy_action

    def learned(obs, actions, next_obs):  # a non-trivial reward of the copies' observations
        return next_obs[:, 0, 3] - 0.3 * np.abs(next_obs[:, 1, 2]) - 0.05 * (actions == 2)

    for env_id, reward_fn, seed in (
        ("BasisHighway-v0", None, 0),
        ("BasisHighway-v0", learned, 1),
        ("BasisRoundabout-v0", None, 2),
        ("BasisRoundabout-v0", learned, 3),
    ):
        env = gym.make(env_id, task="test", config={"duration": 4})
        learners = [DrivingLearner(env_id, reward_fn, reference=r) for r in (True, False)]
        obs, _ = env.reset(seed=seed)
        for learner in learners:
            learner.start_episode(env)
        rng, truncated, step = np.random.default_rng(seed), False, 0
        while not truncated:
            (q, tolerance), (tree_q, tree_tolerance) = (learner.plan(obs) for learner in learners)
            np.testing.assert_array_equal(tree_q, q)
            assert tree_tolerance == tolerance
            action = greedy_action(q, tolerance, rng)
            if seed == 1 and step == 1:
                action = (action + 1) % env.action_space.n  # not the learner's choice
            obs, _, _, truncated, _ = env.step(action)
            step += 1
        assert learners[1].tree.steps < 4 * 105  # the reference's steps over the episode


def _agent_like_reward(seed: int = 0):
    """A reward like an agent's: float32, the true reward plus a small random net of
    ``(s, a, s')`` (so it still picks fruit)."""
    true = true_reward_function(FRUIT, "test")
    rng = np.random.default_rng(seed)
    w1 = rng.normal(size=(2 * 192 + 4, 16)).astype(np.float32)
    w2 = rng.normal(size=16).astype(np.float32)

    def reward(o, a, n):
        x = np.concatenate(
            [
                np.asarray(o, np.float32).reshape(len(a), -1) / 10,
                np.asarray(n, np.float32).reshape(len(a), -1) / 10,
                np.eye(4, dtype=np.float32)[np.asarray(a)],
            ],
            axis=1,
        )
        noise = np.tanh(x @ w1 / 8) @ w2
        return (true(o, a, n) + 0.05 * noise / max(1e-6, noise.std())).astype(np.float32)

    return reward


def _layout(obs: np.ndarray) -> np.ndarray:
    """The grid without the agent."""
    from basis_bench.envs.fruit import AGENT_CELL, EMPTY_CELL

    layout = np.array(obs)
    layout[layout[..., 0] == AGENT_CELL] = (EMPTY_CELL, 0, 0)
    return layout


def test_fruit_cached_plans_match_replanning_every_step():
    """The layout cache gives bit for bit the Q-values, tie tolerances, actions and returns of
    re-planning every step, through pick-ups that change the layout, for the true reward and
    an agent-like one, in both layout models; and it does skip plans."""
    from basis_bench.reoptimise import FruitLearner
    from basis_bench.rollouts import episode_seed, rollout

    env = gym.make(FRUIT, task="test")
    agent_like = _agent_like_reward()
    for reward_fn, stationary, seeds, least_layouts in (
        (None, True, (0, 1), 20),
        (agent_like, True, (0, 2), 20),
        (None, False, (3,), 20),
        (agent_like, False, (4,), 2),  # gives up fruit after one (see the test above)
    ):
        for index in seeds:
            seed = episode_seed("eval", 0, index)
            calls = []

            def counted(o, a, n, fn=reward_fn, calls=calls):
                calls.append(len(a))
                return fn(o, a, n)

            cached = FruitLearner(FRUIT, reward_fn and counted, stationary=stationary)
            episode = rollout(env, cached, seed, share_env=True)
            fresh = FruitLearner(FRUIT, reward_fn, stationary=stationary, cache_plans=False)
            reference = rollout(env, fresh, seed, share_env=True)
            np.testing.assert_array_equal(episode.actions, reference.actions)
            assert episode.total_return == reference.total_return
            layouts = {_layout(obs).tobytes() for obs in episode.observations}
            assert len(layouts) >= least_layouts, "the episode must pick fruit (new layouts)"
            if reward_fn is not None:
                assert len(calls) < len(episode) // 2, "the cache must skip most plans"
                assert cached.reward_batches == len(calls)  # what records count
            assert fresh.reward_batches >= len(episode) > cached.reward_batches
            fresh.start_episode(env)  # the episode's task, for the true reward
            for obs in episode.observations[::8]:
                q, tolerance = cached.plan(obs)
                q_ref, tolerance_ref = fresh.plan(obs)
                np.testing.assert_array_equal(q, q_ref)
                assert tolerance == tolerance_ref


def test_the_committed_quick_records_are_not_stale_under_todays_code():
    """A change that leaves results alone (a cache, a faster search) must not change a
    record's settings: else every committed record would be redone and a fresh run's settings
    hash would differ from the committed leaderboard's."""
    import json
    from pathlib import Path

    from basis_bench.harness.records import read_record
    from basis_bench.harness.spec import Cell, SweepSpec

    sweep = Path(__file__).parents[1] / "leaderboard" / "results" / "quick"
    spec = SweepSpec.from_dict(json.loads((sweep / "manifest.json").read_text())["spec"])
    for path in sorted(sweep.rglob("cells/*/*.json"))[::12]:  # every agent
        record = read_record(path)
        assert record["settings"] == spec.cell_settings(Cell.from_dict(record["cell"])), path
