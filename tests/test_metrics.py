"""Metrics: hand-computed values, EPIC's invariances, the fruit true reward against the env."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import basis_bench  # noqa: F401  (registers the envs)
from basis_bench import metrics as m
from basis_bench.demos import collect_episodes
from basis_bench.envs.fruit import batch_reward_features

GAMMA = 0.9


# ====================================================================== value
def test_expected_value_difference_and_normalised_score_by_hand():
    expert, agent, random = [10.0], [2.0, 4.0], [1.0, -1.0]
    assert m.expected_value_difference(expert, agent) == 7.0
    assert m.expected_value_difference(agent, expert) == -7.0  # agent beats expert
    assert m.normalised_score(agent, expert, random) == pytest.approx(0.3)
    assert m.normalised_score(expert, expert, random) == 1.0
    assert m.normalised_score(random, expert, random) == 0.0
    summary = m.value_summary(expert, agent, random)
    assert (summary.expert_mean, summary.agent_mean, summary.random_mean) == (10.0, 3.0, 0.0)
    assert summary.value_difference == 7.0 and summary.normalised_score == pytest.approx(0.3)
    assert (summary.n_expert, summary.n_agent) == (1, 2)
    assert m.value_summary(expert, agent).normalised_score is None


def test_value_metrics_refuse_bad_input():
    with pytest.raises(ValueError, match="expert's mean return .* equals the random"):
        m.normalised_score([1.0], [2.0, 4.0], [3.0])
    with pytest.raises(ValueError, match="at least 1"):
        m.expected_value_difference([], [1.0])
    with pytest.raises(ValueError, match="non-finite"):
        m.expected_value_difference([1.0, np.nan], [1.0])
    with pytest.raises(ValueError, match="1-D"):
        m.expected_value_difference(np.ones((2, 2)), [1.0])


# ====================================================================== MSE and Pearson
def test_mse_and_pearson_by_hand():
    r, r_hat = [1.0, 2.0, 3.0], [2.0, 2.0, 5.0]
    # errors 1, 0, 2 -> (1 + 0 + 4) / 3
    assert m.reward_mse(r_hat, r) == pytest.approx(5 / 3)
    # deviations (-1, 0, 1) and (-1, -1, 2): cov 3, variances 2 and 6 -> 3 / sqrt(12)
    assert m.reward_pearson(r_hat, r) == pytest.approx(math.sqrt(3) / 2)
    a, b = [0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 1.0]
    assert m.reward_mse(a, b) == 0.5
    assert m.reward_pearson(a, b) == pytest.approx(0.0, abs=1e-15)
    assert m.reward_pearson(2 * np.array(a) + 5, a) == pytest.approx(1.0)
    assert m.reward_pearson(-np.array(a), a) == pytest.approx(-1.0)
    # MSE is scale-dependent although the correlation is not.
    assert m.reward_mse(10 * np.array(r), r) != m.reward_mse(r, r) == 0.0


def test_constant_rewards_have_a_defined_flagged_correlation():
    r = [1.0, 2.0, 4.0]
    assert m.reward_pearson([0.3, 0.3, 0.3], r) == 0.0
    assert m.reward_pearson([0.3, 0.3, 0.3], [5.0, 5.0, 5.0]) == 1.0
    assert math.isnan(m.reward_pearson([0.3, 0.3, 0.3], r, on_constant="nan"))
    with pytest.raises(ValueError, match="r_hat is constant"):
        m.reward_pearson([0.3, 0.3, 0.3], r, on_constant="raise")
    err = m.reward_error([0.3, 0.3, 0.3], r)
    assert err.pearson == 0.0 and err.constant_inferred and not err.constant_true
    assert err.mse == pytest.approx(((0.7**2) + (1.7**2) + (3.7**2)) / 3) and err.n == 3
    assert m.is_constant([0.1] * 1000) and m.is_constant([0.0, 0.0])
    assert not m.is_constant([1e-6, 2e-6])
    with pytest.raises(ValueError, match="non-finite"):
        m.reward_pearson([1.0, np.inf], [1.0, 2.0])
    with pytest.raises(ValueError, match="same transitions"):
        m.reward_mse([1.0, 2.0], [1.0, 2.0, 3.0])


# ====================================================================== EPIC
def _tiny_mdp(seed=0, states=4, actions=3):
    rng = np.random.default_rng(seed)
    reward = rng.normal(size=(states, actions, states))
    potential = rng.normal(size=states)
    return reward, potential


def _shaped(reward, potential, scale, gamma=GAMMA):
    return scale * reward + gamma * potential[None, None, :] - potential[:, None, None]


def test_tabular_canonicalisation_removes_shaping_exactly():
    reward, potential = _tiny_mdp()
    p = np.array([0.1, 0.2, 0.3, 0.4])
    q = np.array([0.5, 0.25, 0.25])
    canonical = m.canonicalize_tabular(reward, GAMMA, p, q)
    shaped = m.canonicalize_tabular(_shaped(reward, potential, 3.0), GAMMA, p, q)
    np.testing.assert_allclose(shaped, 3.0 * canonical, atol=1e-12)
    # A constant reward canonicalises to zero.
    np.testing.assert_allclose(m.canonicalize_tabular(np.full_like(reward, 2.5), GAMMA), 0.0)


def test_tabular_epic_distance():
    reward, potential = _tiny_mdp()
    assert m.epic_distance_tabular(reward, reward, GAMMA) == 0.0
    for scale in (0.5, 3.0):
        shaped = _shaped(reward, potential, scale)
        assert m.epic_distance_tabular(reward, shaped, GAMMA) == pytest.approx(0.0, abs=1e-6)
    assert m.epic_distance_tabular(reward, -reward, GAMMA) == pytest.approx(1.0)
    other, _ = _tiny_mdp(seed=1)
    d = m.epic_distance_tabular(reward, other, GAMMA)
    assert 0.1 < d < 0.95
    # A shaping of a constant is equivalent to the zero reward, which is equivalent to itself.
    assert (
        m.epic_distance_tabular(
            _shaped(np.zeros_like(reward), potential, 1.0), np.zeros_like(reward), GAMMA
        )
        == 0.0
    )
    # One constant, one not: correlation defined as 0.
    assert m.epic_distance_tabular(reward, np.ones_like(reward), GAMMA) == pytest.approx(
        math.sqrt(0.5)
    )


def _table_fn(table):
    return lambda obs, actions, next_obs: table[obs, actions, next_obs]


def test_sample_canonicalisation_equals_the_exact_one_on_the_full_support():
    reward, _ = _tiny_mdp()
    s, a, t = (x.reshape(-1) for x in np.meshgrid(*map(np.arange, reward.shape), indexing="ij"))
    canonical = m.sample_canonicalize(
        _table_fn(reward),
        s,
        a,
        t,
        gamma=GAMMA,
        mean_obs=s,
        mean_actions=a,
        mean_next_obs=t,
        batch_size=7,  # chunked evaluation gives the same numbers
    )
    np.testing.assert_allclose(canonical, m.canonicalize_tabular(reward, GAMMA).reshape(-1))


def test_sample_epic_matches_exact_and_is_invariant():
    reward, potential = _tiny_mdp()
    states = np.arange(reward.shape[0])
    kwargs = dict(coverage_states=states, actions=reward.shape[1], gamma=GAMMA, seed=3)
    fn = _table_fn(reward)
    assert m.epic_distance(fn, fn, **kwargs).distance == 0.0
    for scale in (0.5, 3.0):
        shaped = _table_fn(_shaped(reward, potential, scale))
        estimate = m.epic_distance(fn, shaped, n_mean_samples=4, **kwargs)
        assert estimate.distance == pytest.approx(0.0, abs=1e-6)  # exact even with 4 samples
    only_shaping = _table_fn(_shaped(np.zeros_like(reward), potential, 1.0))
    zero = m.epic_distance(only_shaping, lambda o, a, n: np.zeros(len(a)), **kwargs)
    assert zero.constant_a and zero.constant_b and zero.distance == 0.0
    negated = m.epic_distance(fn, _table_fn(-reward), **kwargs)
    assert negated.distance == pytest.approx(1.0) and negated.pearson == pytest.approx(-1.0)
    other, _ = _tiny_mdp(seed=1)
    exact = m.epic_distance_tabular(reward, other, GAMMA)
    estimate = m.epic_distance(
        fn, _table_fn(other), n_transitions=4096, n_mean_samples=256, **kwargs
    )
    assert estimate.distance == pytest.approx(exact, abs=0.03)
    assert estimate.actions_enumerated and estimate.n_transitions == 4096
    # Sampled actions (an action array) estimate the same distance.
    sampled = m.epic_distance(
        fn,
        _table_fn(other),
        coverage_states=states,
        actions=np.arange(reward.shape[1]),
        gamma=GAMMA,
        seed=3,
        n_transitions=4096,
        n_mean_samples=2048,
    )
    assert not sampled.actions_enumerated
    assert sampled.distance == pytest.approx(exact, abs=0.03)


def test_sample_epic_is_seeded_and_checks_input():
    reward, _ = _tiny_mdp()
    other, _ = _tiny_mdp(seed=1)
    kwargs = dict(
        coverage_states=np.arange(4), actions=3, gamma=GAMMA, n_transitions=64, n_mean_samples=8
    )
    one = m.epic_distance(_table_fn(reward), _table_fn(other), seed=5, **kwargs)
    assert one == m.epic_distance(_table_fn(reward), _table_fn(other), seed=5, **kwargs)
    assert one != m.epic_distance(_table_fn(reward), _table_fn(other), seed=6, **kwargs)
    with pytest.raises(ValueError, match="one reward per transition"):
        m.epic_distance(_table_fn(reward), lambda o, a, n: np.zeros(1), **kwargs)
    with pytest.raises(ValueError, match="non-finite"):
        m.epic_distance(_table_fn(reward), lambda o, a, n: np.full(len(a), np.nan), **kwargs)
    with pytest.raises(ValueError, match="gamma"):
        m.epic_distance(_table_fn(reward), _table_fn(reward), **{**kwargs, "gamma": 1.5})
    # Logged transitions instead of sampled ones.
    logged = (np.array([0, 1, 2]), np.array([0, 1, 2]), np.array([1, 2, 3]))
    estimate = m.epic_distance(_table_fn(reward), _table_fn(reward), transitions=logged, **kwargs)
    assert estimate.distance == 0.0 and estimate.n_transitions == 3


# ====================================================================== fruit true reward
def _fruit_policy(obs, rng):
    return int(rng.choice(4, p=[0.15, 0.15, 0.3, 0.4]))


@pytest.fixture(scope="module")
def fruit_episodes():
    return collect_episodes(
        "BasisFruit-v1", "test", _fruit_policy, episodes=2, seed=0, kind="eval", progress=False
    )


def test_fruit_true_reward_matches_the_env(fruit_episodes):
    obs, actions, next_obs, features = m.episode_transitions(fruit_episodes)
    assert len(obs) == 512 and np.all(features.sum(axis=0) >= 2), "every colour picked"
    np.testing.assert_array_equal(batch_reward_features(obs, actions, next_obs), features)
    rewards = np.concatenate([e.rewards for e in fruit_episodes])
    np.testing.assert_allclose(
        m.true_reward_function("BasisFruit-v1", "test")(obs, actions, next_obs), rewards
    )
    train0 = m.true_reward_function("BasisFruit-v1", "train/0")(obs, actions, next_obs)
    np.testing.assert_array_equal(train0, features[:, 0])


def test_fruit_reward_features_by_hand():
    grid = np.zeros((4, 8, 8, 3), dtype=np.uint8)
    grid[..., 0] = 1  # empty
    grid[:, 3, 3] = (10, 0, 0)  # agent at x=3, y=3 facing right
    grid[0, 4, 3] = (6, 6, 0)  # orange fruit at x+1: picked
    grid[1, 3, 3, 2] = 1  # facing down, fruit below is green
    grid[1, 3, 4] = (6, 1, 0)
    grid[2, 2, 3] = (6, 0, 0)  # red fruit behind (left): nothing
    grid[3, 4, 3] = (6, 0, 0)  # red fruit in front, but the action is "forward"
    features = batch_reward_features(grid, np.array([3, 3, 3, 2]))
    np.testing.assert_array_equal(features, [[0, 1, 0], [0, 0, 1], [0, 0, 0], [0, 0, 0]])
    assert m.FRUIT_TERMS == basis_bench.envs.fruit.FRUIT_COLOURS
    with pytest.raises(ValueError, match="agents"):
        batch_reward_features(np.zeros((1, 8, 8, 3), np.uint8), np.array([3]))


def test_epic_on_fruit(fruit_episodes):
    obs, actions, next_obs, _ = m.episode_transitions(fruit_episodes)
    true = m.true_reward_function("BasisFruit-v1", "test")

    def agent_x(grid):
        return np.argmax((grid[..., 0] == 10).reshape(len(grid), -1), axis=1) // 8

    def shaped(o, a, n):  # 2 * R + gamma * Phi(s') - Phi(s), Phi the agent's column
        return 2.0 * true(o, a, n) + GAMMA * agent_x(n) - agent_x(o)

    kwargs = dict(
        coverage_states=next_obs,
        actions=4,
        gamma=GAMMA,
        n_transitions=256,
        n_mean_samples=16,
        seed=0,
    )
    assert m.epic_distance(true, true, **kwargs).distance == 0.0
    assert m.epic_distance(true, shaped, **kwargs).distance == pytest.approx(0.0, abs=1e-6)
    assert m.epic_distance(true, lambda o, a, n: -true(o, a, n), **kwargs).distance == (
        pytest.approx(1.0)
    )
    constant = m.epic_distance(true, lambda o, a, n: np.ones(len(a)), **kwargs)
    assert constant.constant_b and constant.distance == pytest.approx(math.sqrt(0.5))
    green = m.epic_distance(true, m.true_reward_function("BasisFruit-v1", "train/2"), **kwargs)
    assert green.distance > 0.5  # red/orange vs green only
    logged = m.epic_distance(true, shaped, transitions=(obs, actions, next_obs), **kwargs)
    assert logged.distance == pytest.approx(0.0, abs=1e-6)


# ====================================================================== driving, logged reward
def test_logged_next_state_reward():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(6, 5, 5)).astype(np.float32)
    states[5] = states[2]  # logged twice, same features: fine
    features = rng.random((6, 4))
    features[5] = features[2]
    weights = np.array([-1.0, 0.5, 0.3, 0.2])
    fn = m.logged_next_state_reward(states, features, weights)
    np.testing.assert_allclose(fn(None, None, states[::-1]), (features @ weights)[::-1])
    np.testing.assert_allclose(fn(None, None, states.astype(np.float64)), features @ weights)
    with pytest.raises(ValueError, match="never logged"):
        fn(None, None, states + 1)
    conflicting = features.copy()
    conflicting[5] = 0.0
    with pytest.raises(ValueError, match="not a function of the observation"):
        m.logged_next_state_reward(states, conflicting, weights)
    with pytest.raises(ValueError, match="logged=.*next_observations"):
        m.true_reward_function("BasisHighway-v0", "test")


def _driving_policy(obs, rng):
    return int(rng.integers(5))


def test_epic_on_a_logged_roundabout_episode():
    episodes = collect_episodes(
        "BasisRoundabout-v0",
        "test",
        _driving_policy,
        episodes=1,
        seed=0,
        kind="eval",
        progress=False,
    )
    obs, actions, next_obs, features = m.episode_transitions(episodes)
    true = m.true_reward_function("BasisRoundabout-v0", "test", logged=(next_obs, features))
    np.testing.assert_allclose(true(obs, actions, next_obs), episodes[0].rewards)

    def shaped(o, a, n):  # 0.5 * R + gamma * Phi(s') - Phi(s), Phi an observation feature
        return 0.5 * true(o, a, n) + GAMMA * n[:, 0, 1] - o[:, 0, 1]

    kwargs = dict(
        coverage_states=next_obs,
        actions=5,
        gamma=GAMMA,
        n_transitions=128,
        n_mean_samples=16,
        seed=0,
    )
    assert m.epic_distance(true, shaped, **kwargs).distance == pytest.approx(0.0, abs=1e-6)
    logged = m.epic_distance(true, shaped, transitions=(obs, actions, next_obs), **kwargs)
    assert logged.distance == pytest.approx(0.0, abs=1e-6)
    lanes = [0, 0, 1]
    assert m.lane_occupancy(lanes).as_dict() == {"lane 0": 2 / 3, "lane 1": 1 / 3}


# ====================================================================== behaviour
def test_colour_shares_and_distance_by_hand():
    agent = [np.array([[1, 0, 0], [0, 0, 0], [1, 0, 0]]), np.array([[0, 0, 1], [1, 0, 0]])]
    shares = m.fruit_colour_shares(agent)
    np.testing.assert_allclose(shares.counts, [3, 0, 1])
    np.testing.assert_allclose(shares.shares, [0.75, 0.0, 0.25])
    assert shares.labels == ("red", "orange", "green") and shares.total == 4
    expert = np.array([[1, 0, 0]] * 4 + [[0, 1, 0]])  # 80% red, 20% orange
    # TV = (|0.75 - 0.8| + |0 - 0.2| + |0.25 - 0|) / 2
    assert m.fruit_share_distance(agent, expert) == pytest.approx(0.25)
    nothing = m.fruit_colour_shares(np.zeros((5, 3)))
    assert nothing.empty and np.all(np.isnan(nothing.shares))
    assert math.isnan(m.fruit_share_distance(np.zeros((5, 3)), expert))


def test_behaviour_from_episodes(fruit_episodes):
    shares = m.fruit_colour_shares(fruit_episodes)
    total = sum(e.reward_features.sum(axis=0) for e in fruit_episodes)
    np.testing.assert_allclose(shares.shares, total / total.sum())
    stacked = SimpleNamespace(
        reward_features=np.concatenate([e.reward_features for e in fruit_episodes])
    )
    np.testing.assert_allclose(m.fruit_colour_shares(stacked).counts, total)
    np.testing.assert_allclose(m.feature_expectations(fruit_episodes, 1.0), total / 2)
    assert m.feature_expectation_gap(fruit_episodes, fruit_episodes[::-1], 0.99) == 0.0


def test_lane_occupancy_and_total_variation_by_hand():
    agent = [np.array([0, 0, 1]), np.array([2])]
    occupancy = m.lane_occupancy(agent, n_lanes=3)
    np.testing.assert_allclose(occupancy.shares, [0.5, 0.25, 0.25])
    assert m.lane_occupancy([1, 1]).labels == ("lane 0", "lane 1")
    # expert always in lane 0: TV = (0.5 + 0.25 + 0.25) / 2
    assert m.lane_occupancy_distance(agent, np.zeros(8, dtype=int)) == pytest.approx(0.5)
    assert m.lane_occupancy_distance([0, 1], [1, 0]) == 0.0
    assert m.lane_occupancy_distance([0, 0], [1, 1]) == 1.0
    assert m.total_variation_distance([0.8, 0.2, 0.0], [0.5, 0.25, 0.25]) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="not a probability vector"):
        m.total_variation_distance([0.5, 0.6], [0.5, 0.5])
    with pytest.raises(ValueError, match="n_lanes=2"):
        m.lane_occupancy([0, 3], n_lanes=2)
    with pytest.raises(ValueError, match="non-negative"):
        m.lane_occupancy([-1, 0])


def test_feature_expectations_by_hand():
    episodes = [np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]), np.array([[0.0, 2.0]])]
    # episode 1: [1, 0] + 0.5 [0, 1] + 0.25 [1, 1] = [1.25, 0.75]; episode 2: [0, 2]
    np.testing.assert_allclose(m.feature_expectations(episodes, 0.5), [0.625, 1.375])
    np.testing.assert_allclose(m.feature_expectations(episodes, 1.0), [1.0, 2.0])
    expert = [np.array([[1.0, 1.0]])]
    gap = m.feature_expectation_gap(episodes, expert, 0.5)
    assert gap == pytest.approx(math.hypot(0.375, 0.375))
    assert m.feature_expectation_gap(expert, expert, 0.5) == 0.0
    stacked = np.stack([episodes[0], episodes[0]])  # (E, T, d)
    np.testing.assert_allclose(m.feature_expectations(stacked, 0.5), [1.25, 0.75])
    with pytest.raises(ValueError, match="episode boundaries are unknown"):
        m.feature_expectations(episodes[0], 0.5)


# ====================================================================== aggregates
def test_mean_std():
    result = m.mean_std([1.0, 2.0, 3.0, 4.0])
    assert result.mean == 2.5 and result.std == pytest.approx(math.sqrt(5 / 3)) and result.n == 4
    assert math.isnan(m.mean_std([3.0]).std)


def test_interquartile_mean_by_hand():
    assert m.interquartile_mean(np.arange(1, 9)) == 4.5  # mean of 3, 4, 5, 6
    assert m.interquartile_mean([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5
    # n = 5: weights 0.3, 0.4, 0.3 on the 2nd-4th values
    assert m.interquartile_mean([10, 1, 4, 2, 3]) == pytest.approx(3.0)
    # n = 10: weights 0.1, 0.2 x 4, 0.1 on x_(2)..x_(7); scipy's trim_mean would give 1/6
    assert m.interquartile_mean([0] * 7 + [1, 1, 1]) == pytest.approx(0.1)
    # pooled over a (runs x tasks) matrix
    assert m.interquartile_mean(np.arange(1, 9).reshape(4, 2)) == 4.5
    # n multiple of 4: the plain 25%-trimmed mean
    x = np.random.default_rng(0).normal(size=12)
    assert m.interquartile_mean(x) == pytest.approx(np.sort(x)[3:9].mean())


def test_iqm_confidence_interval():
    scores = np.random.default_rng(0).normal(size=(10, 3))
    ci = m.iqm_confidence_interval(scores, seed=1)
    assert ci.low <= ci.estimate <= ci.high and ci.low < ci.high
    assert ci.estimate == m.interquartile_mean(scores)
    assert ci.n_resamples == 2000 and ci.confidence == 0.95
    assert ci == m.iqm_confidence_interval(scores, seed=1)
    assert ci != m.iqm_confidence_interval(scores, seed=2)
    narrow = m.iqm_confidence_interval(scores, seed=1, confidence=0.5)
    assert ci.low <= narrow.low <= narrow.high <= ci.high
    # Stratified: each task column keeps its runs, so per-task constant columns give no spread
    # (an unstratified bootstrap over the pooled scores would move the IQM).
    columns = np.tile([0.0, 1.0, 5.0, 9.0], (6, 1))
    fixed = m.iqm_confidence_interval(columns, n_resamples=200)
    assert fixed.low == fixed.high == pytest.approx(fixed.estimate) == 3.0


def test_probability_of_improvement_by_hand():
    # x = [1, 2, 3] vs y = [2, 2]: pairs 0, 0, 1/2, 1/2, 1, 1 -> 3/6
    assert m.probability_of_improvement([1, 2, 3], [2, 2]) == 0.5
    # task 0: x = [3, 1], y = [1, 2, 0] -> (3 + 1/2 + 0 + 1) / 6 = 3/4
    # task 1: x = [0, 0], y = [0, 1, 1] -> (1/2 + 1/2) / 6 = 1/6; mean 11/24
    x = [[3, 0], [1, 0]]
    y = [[1, 0], [2, 1], [0, 1]]
    assert m.probability_of_improvement(x, y) == pytest.approx(11 / 24)
    assert m.probability_of_improvement(y, x) == pytest.approx(1 - 11 / 24)
    with pytest.raises(ValueError, match="same tasks"):
        m.probability_of_improvement(np.ones((3, 2)), np.ones((3, 3)))


def test_probability_of_improvement_ci():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(10, 3)) + 0.5, rng.normal(size=(8, 3))
    ci = m.probability_of_improvement_ci(x, y, seed=0)
    assert ci.estimate == m.probability_of_improvement(x, y)
    assert 0.0 <= ci.low <= ci.estimate <= ci.high <= 1.0
    assert ci == m.probability_of_improvement_ci(x, y, seed=0)
    assert ci != m.probability_of_improvement_ci(x, y, seed=1)
    dominant = m.probability_of_improvement_ci(x + 100, y, n_resamples=100)
    assert dominant.low == dominant.high == dominant.estimate == 1.0
