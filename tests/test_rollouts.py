"""Episodes, the seed map and the rollout loops (:mod:`basis_bench.rollouts`)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from basis_bench.rollouts import (
    ENV_STREAM_WIDTH,
    EPISODES_PER_STREAM,
    PRETRAINING_DEMO_SEED,
    RUN_SEEDS,
    agent_env_seed,
    episode_seed,
    irl_env_seed,
    pretraining_env_seed,
    rollout,
    rollout_lockstep,
    run_episodes,
)

FRUIT = "BasisFruit-v1"


def random_policy(obs, rng):
    return int(rng.integers(4))


def _streams(seed: int) -> dict[str, tuple[int, int]]:
    """``{stream: (first, last)}`` reset seeds of run ``seed``, as in the module's seed map."""
    return {
        "demo": (
            episode_seed("demo", seed, 0),
            episode_seed("demo", seed, EPISODES_PER_STREAM - 1),
        ),
        "eval": (
            episode_seed("eval", seed, 0),
            episode_seed("eval", seed, EPISODES_PER_STREAM - 1),
        ),
        "pretraining env": (
            pretraining_env_seed(seed),
            pretraining_env_seed(seed) + ENV_STREAM_WIDTH - 1,
        ),
        "irl env": (irl_env_seed(seed), irl_env_seed(seed) + ENV_STREAM_WIDTH - 1),
    }


SHARED_PRETRAINING_DEMOS = (
    episode_seed("demo", PRETRAINING_DEMO_SEED, 0),
    episode_seed("demo", PRETRAINING_DEMO_SEED, EPISODES_PER_STREAM - 1),
)
"""mt-irl's pre-training-task demonstrations: one stream that every run seed shares."""


def test_every_stream_of_every_run_seed_is_disjoint():
    intervals = sorted(
        [
            (first, last, f"{name} of seed {seed}")
            for seed in range(RUN_SEEDS)
            for name, (first, last) in _streams(seed).items()
        ]
        + [(*SHARED_PRETRAINING_DEMOS, "the pre-training-task demonstrations")]
    )
    assert len(intervals) == 4 * RUN_SEEDS + 1
    for (_, last, name), (first, _, other) in zip(intervals, intervals[1:]):
        assert last < first, f"{name} overlaps {other}"
    assert intervals[0][0] >= 0 and intervals[-1][1] < 2**32  # valid reset seeds everywhere


def test_the_seed_map_values():
    assert pretraining_env_seed(0) == 1_000_000_000 and pretraining_env_seed(7) == 1_000_070_000
    assert irl_env_seed(7) == pretraining_env_seed(7) + 5_000
    assert episode_seed("demo", PRETRAINING_DEMO_SEED, 0) == 3_000_000_000
    with pytest.raises(ValueError, match="non-negative integer"):
        pretraining_env_seed(-1)


def test_agent_env_seed_keeps_every_agent_reset_in_its_stream():
    """Whatever seed an agent passes, its handle env resets with a seed of its own stream: a
    seed of the stream is kept, any other (a demo or eval seed included) is folded into it."""
    for run in (0, 1, 999):
        for stream in (pretraining_env_seed(run), irl_env_seed(run)):
            assert agent_env_seed(stream, stream) == stream
            assert agent_env_seed(stream, stream + 17) == stream + 17
            assert agent_env_seed(stream, stream + ENV_STREAM_WIDTH) == stream
            public = [
                episode_seed(k, r, i)
                for k in ("demo", "eval")
                for r in (0, run)
                for i in (0, 1, 499_999)
            ]
            for seed in [0, 1, 2**40, *public]:
                folded = agent_env_seed(stream, seed)
                assert stream <= folded < stream + ENV_STREAM_WIDTH, (stream, seed)
                assert folded not in public
    assert agent_env_seed(irl_env_seed(7), 3) == irl_env_seed(7) + 3  # 10**9 + 75_003
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="non-negative integer"):
            agent_env_seed(pretraining_env_seed(0), bad)
    for bad in (
        0,
        episode_seed("eval", 0, 0),
        pretraining_env_seed(0) + 1,
        pretraining_env_seed(RUN_SEEDS),
    ):
        with pytest.raises(ValueError, match="does not start an agent env stream"):
            agent_env_seed(bad, 0)


class _Planner:
    """A policy with ``start_episode(env)``, as the planning experts have."""

    def __init__(self):
        self.envs = []

    def start_episode(self, env):
        self.envs.append(env)

    def act(self, obs, rng):
        return 0


def test_a_policy_gets_the_env_only_when_shared():
    env = gym.make(FRUIT, task="test")
    try:
        policy = _Planner()
        rollout(env, policy, 0)
        list(run_episodes(FRUIT, "test", policy, [1, 2], env=env))
        assert policy.envs == []  # the default: an agent being evaluated never gets the env
        rollout(env, policy, 0, share_env=True)
        list(run_episodes(FRUIT, "test", policy, [1, 2], env=env, share_env=True))
        assert policy.envs == [env] * 3
    finally:
        env.close()


def test_the_agents_handles_use_these_streams():
    """The harness's pre-training suites and IRL problems are seeded from these streams."""
    from basis_bench.agents import make_pretraining_suite

    for seed in (0, 3, 999):
        assert make_pretraining_suite(FRUIT, 0, seed).seed == pretraining_env_seed(seed)


def test_an_episode_is_a_function_of_its_seed():
    env = gym.make(FRUIT, task="test")
    try:
        one = rollout(env, random_policy, 12)
        rollout(env, random_policy, 13)
        again = rollout(env, random_policy, 12)
    finally:
        env.close()
    assert one.seed == 12 and len(one) == len(one.rewards) == len(one.observations) - 1
    for name in ("observations", "actions", "rewards", "reward_features", "truncations"):
        np.testing.assert_array_equal(getattr(one, name), getattr(again, name))
    assert not one.actions.flags.writeable


def test_log_info_records_the_keys_reported_at_every_step():
    env = gym.make(FRUIT, task="test")
    try:
        episode = rollout(env, random_policy, 0, log_info=("reward_features", "no such key"))
    finally:
        env.close()
    assert set(episode.step_info) == {"reward_features"}
    np.testing.assert_array_equal(episode.step_info["reward_features"], episode.reward_features)


def test_the_harness_and_the_collection_roll_out_the_same_episodes():
    """One loop: evaluation rollouts (harness) and eval-stream collections (demos) agree."""
    from basis_bench.demos import collect_episodes, data_sha256
    from basis_bench.harness.data import rollouts

    evaluated = rollouts(FRUIT, "test", random_policy, 3, 2)
    collected = collect_episodes(
        FRUIT, "test", random_policy, episodes=2, seed=3, kind="eval", progress=False
    )
    assert data_sha256(evaluated.episodes) == data_sha256(collected)
    assert evaluated.lanes is None  # Fruit reports no lane
    listed = list(run_episodes(FRUIT, "test", random_policy, [e.seed for e in collected]))
    assert data_sha256(listed) == data_sha256(collected)


def test_an_invalid_action_is_refused():
    env = gym.make(FRUIT, task="test")
    try:
        with pytest.raises(ValueError, match=r"action 4; expected an integer in \[0, 3\]"):
            rollout(env, lambda obs, rng: 4, 0)
        with pytest.raises(ValueError, match="expected an integer"):
            rollout(env, lambda obs, rng: 1.0, 0)
    finally:
        env.close()


class _RowPolicy:
    """A sampling policy with ``act_each``: row ``i`` draws from ``rngs[i]``, as ``act`` does."""

    def __init__(self):
        self.batches = []

    def act(self, obs, rng):
        return int(rng.integers(4))

    def act_each(self, obs, rngs):
        self.batches.append(len(obs))
        return np.array([rng.integers(4) for rng in rngs])


@pytest.mark.parametrize("policy", [random_policy, _RowPolicy()], ids=["callable", "act_each"])
def test_lockstep_episodes_are_the_one_at_a_time_episodes(policy):
    """Each episode of the lockstep loop acts with its own seed's generator, so the episodes are
    those of :func:`rollout` (exactly, for a policy without a batched forward pass)."""
    from basis_bench.demos import data_sha256

    seeds = [3, 17, 4]
    envs = [gym.make(FRUIT, task="test") for _ in seeds]
    try:
        together = rollout_lockstep(envs, policy, seeds, log_info=("reward_features",))
        alone = [rollout(envs[0], policy, s, log_info=("reward_features",)) for s in seeds]
    finally:
        for env in envs:
            env.close()
    assert [e.seed for e in together] == seeds
    assert data_sha256(together) == data_sha256(alone)
    logged = together[1].step_info["reward_features"]
    np.testing.assert_array_equal(logged, alone[1].reward_features)
    if isinstance(policy, _RowPolicy):  # one call per step for every running episode
        assert policy.batches[: len(alone[0])] == [3] * len(alone[0])


def test_lockstep_refuses_mismatched_envs_and_actions():
    env = gym.make(FRUIT, task="test")
    try:
        with pytest.raises(ValueError, match="1 envs for 2 seeds"):
            rollout_lockstep([env], random_policy, [0, 1])

        class _Short(_RowPolicy):
            def act_each(self, obs, rngs):
                return [0]

        with pytest.raises(ValueError, match="act_each returned 1 actions for 2 observations"):
            rollout_lockstep([env, gym.make(FRUIT, task="test")], _Short(), [0, 1])
        with pytest.raises(ValueError, match="expected an integer"):
            rollout_lockstep([env], lambda obs, rng: 9, [0])
    finally:
        env.close()


def test_the_harness_evaluates_in_lockstep_on_request():
    from basis_bench.demos import data_sha256
    from basis_bench.harness.data import rollouts

    one_by_one = rollouts(FRUIT, "test", random_policy, 2, 3)
    together = rollouts(FRUIT, "test", random_policy, 2, 3, lockstep=True)
    assert data_sha256(together.episodes) == data_sha256(one_by_one.episodes)
    with pytest.raises(ValueError, match="lockstep evaluation is for agents"):
        rollouts(FRUIT, "test", random_policy, 2, 3, lockstep=True, share_env=True)
