"""Reward scores on a fixed coverage set: exact values for the true reward, affine invariance,
the constant rule, the coverage mixture and the reference rows (Fruit, and a driving check)."""

import math

import numpy as np
import pytest

import basis_bench  # noqa: F401  (registers the envs)
from basis_bench import metrics as m
from basis_bench.demos import collect_episodes
from basis_bench.experts import random_policy
from basis_bench.harness.coverage import collect_coverage

FRUIT = "BasisFruit-v1"
HIGHWAY = "BasisHighway-v0"


@pytest.fixture(scope="module")
def fruit():
    """A small Fruit coverage set: 2 episodes per source, 5 sources, 2560 transitions."""
    return collect_coverage(FRUIT, "test", 0, 2)


@pytest.fixture(scope="module")
def fruit_rows(fruit):
    return m.reference_rewards(FRUIT, "test", fruit, seed=0)


def _scores(fn, coverage, **kwargs):
    return m.reward_scores(fn, None, coverage, **kwargs)


# ====================================================================== affine fit by hand
def test_affine_fit_by_hand():
    r_hat, r = [0.0, 1.0, 2.0, 4.0], [1.0, 3.0, 5.0, 9.0]  # r = 2 r_hat + 1
    assert m.reward_affine_fit(r_hat, r) == (2.0, 1.0, 0.0)
    # deviations of r_hat (-1, 1, -1, 1), of r (-1, -1, 1, 1): uncorrelated -> no better than b
    assert m.reward_affine_mse([0.0, 2.0, 0.0, 2.0], [0.0, 0.0, 1.0, 1.0]) == 1.0
    x = np.array([0.0, 1.0, 3.0, 2.0])
    y = np.array([1.0, 0.0, 4.0, 2.0])
    rho = np.corrcoef(x, y)[0, 1]
    assert m.reward_affine_mse(x, y) == pytest.approx(1 - rho**2)
    # a >= 0: the negated reward asks for the opposite behaviour, so it is no better than b
    assert m.reward_affine_fit(-x, x)[0::2] == (0.0, 1.0)
    # constants: the worst value, never NaN; both constant agree
    assert m.reward_affine_fit(np.zeros(4), y) == (0.0, float(np.mean(y)), 1.0)
    assert m.reward_affine_mse(x, np.full(4, 2.0)) == 1.0
    assert m.reward_affine_mse(np.ones(4), np.full(4, 2.0)) == 0.0


# ====================================================================== the coverage set
def test_coverage_mixture_holds_every_source(fruit):
    expected = ("expert/test", "expert/train/0", "expert/train/1", "expert/train/2", "random")
    assert fruit.source_names == expected
    assert len(fruit) == 5 * 2 * 256
    assert fruit.source_shares() == {name: 0.2 for name in expected}
    assert fruit.episodes_per_source == {name: 2 for name in expected}
    assert set(fruit.sources) == set(expected)
    assert set(fruit.task_features) == {"train/0", "train/1", "train/2", "test", "val"}
    # the random policy's transitions are the first 2 episodes of the eval stream of seed 0
    random_eps = collect_episodes(
        FRUIT, "test", random_policy(4), episodes=2, seed=0, kind="eval", progress=False
    )
    rows = fruit.source_index == expected.index("random")
    np.testing.assert_array_equal(
        fruit.obs[rows], np.concatenate([e.observations[:-1] for e in random_eps])
    )
    # every transition's logged reward is the test task's
    np.testing.assert_allclose(fruit.rewards, fruit.reward_function()(*fruit.transitions()))


def test_coverage_refuses_episodes_of_another_tasks_env():
    episodes = collect_episodes(
        FRUIT, "train/2", random_policy(4), episodes=2, seed=0, kind="eval", progress=False
    )
    assert any(e.total_return != 0 for e in episodes)
    with pytest.raises(ValueError, match="another task's env"):
        m.coverage_from_episodes({"random": episodes}, env_id=FRUIT, task="test")


def test_coverage_save_and_load(fruit, tmp_path):
    back = m.Coverage.load(fruit.save(tmp_path / "coverage.npz"))
    for name in ("obs", "actions", "next_obs", "reward_features", "rewards", "source_index"):
        np.testing.assert_array_equal(getattr(back, name), getattr(fruit, name))
    assert back.source_names == fruit.source_names and back.seed == 0
    assert set(back.task_features) == set(fruit.task_features)


# ====================================================================== scores
def test_true_reward_scores_exactly_zero_one_zero(fruit, fruit_rows):
    scores = _scores(fruit_rows["true"], fruit)
    assert (scores.epic, scores.pearson, scores.affine_mse, scores.mse) == (0.0, 1.0, 0.0, 0.0)
    assert (scores.affine_scale, scores.affine_offset) == (1.0, 0.0)
    assert scores.n == len(fruit) == scores.epic_transitions
    assert not scores.constant_inferred and not scores.constant_true
    assert _scores(fruit_rows["true"], fruit) == scores  # deterministic


@pytest.mark.parametrize("row", ["true", "equal-weight", "train/1"])
def test_scores_are_invariant_to_positive_affine_maps(fruit, fruit_rows, row):
    fn = fruit_rows[row]
    base = _scores(fn, fruit)
    mapped = _scores(lambda o, a, n: 3.7 * fn(o, a, n) - 2.5, fruit)
    assert mapped.epic == pytest.approx(base.epic, abs=1e-6)
    assert mapped.pearson == pytest.approx(base.pearson, abs=1e-9)
    assert mapped.affine_mse == pytest.approx(base.affine_mse, abs=1e-9)
    assert mapped.affine_scale == pytest.approx(base.affine_scale / 3.7)
    assert mapped.mse > base.mse + 1.0  # the raw MSE is not invariant


@pytest.mark.parametrize("value", [0.0, 5.0])
def test_a_constant_reward_gets_the_worst_values(fruit, value):
    scores = _scores(lambda o, a, n: np.full(len(a), value), fruit)
    assert scores.pearson == 0.0 and scores.affine_mse == 1.0
    assert scores.epic == pytest.approx(math.sqrt(0.5))
    assert scores.constant_inferred and not scores.constant_true
    assert all(not (isinstance(v, float) and math.isnan(v)) for v in scores.as_dict().values())


def test_negated_reward_scores_worst(fruit, fruit_rows):
    scores = _scores(lambda o, a, n: -fruit_rows["true"](o, a, n), fruit)
    assert scores.epic == pytest.approx(1.0) and scores.pearson == pytest.approx(-1.0)
    assert scores.affine_mse == 1.0


def test_reference_rows_on_fruit(fruit, fruit_rows):
    assert list(fruit_rows) == [
        "constant",
        "true",
        "train/0",
        "train/1",
        "train/2",
        "equal-weight",
        "random-network",
    ]
    true, equal = _scores(fruit_rows["true"], fruit), _scores(fruit_rows["equal-weight"], fruit)
    # "any fruit = 1" got EPIC 0.10-0.16 on expert-only transitions; here it is clearly worse
    # than the true reward (0.334 on this set and with 4 episodes per source)
    assert equal.epic > true.epic + 0.2
    assert equal.affine_mse > 0.2 and equal.pearson < 0.9
    green = _scores(fruit_rows["train/2"], fruit)  # the test task gives green no weight
    assert green.epic > 0.6 and green.affine_mse == 1.0
    network = _scores(fruit_rows["random-network"], fruit, epic_transitions=256)
    assert network.epic_transitions == 256 and network.epic > 0.6
    # the random network is fixed by its seed
    again = m.reference_rewards(FRUIT, "test", fruit, seed=0)["random-network"]
    np.testing.assert_array_equal(
        again(*fruit.transitions()), fruit_rows["random-network"](*fruit.transitions())
    )


def test_epic_subsample_is_seeded(fruit, fruit_rows):
    fn = fruit_rows["equal-weight"]
    one = _scores(fn, fruit, epic_transitions=300, seed=1)
    assert one == _scores(fn, fruit, epic_transitions=300, seed=1)
    assert one.epic != _scores(fn, fruit, epic_transitions=300, seed=2).epic
    assert one.pearson == _scores(fn, fruit).pearson  # the other scores use every transition


# ====================================================================== driving
def test_driving_coverage_logs_every_tasks_features_and_rows_compute():
    policy = random_policy(5)
    coverage = collect_coverage(HIGHWAY, "test", 0, 1, policies={"random": policy})
    reference = collect_episodes(
        HIGHWAY, "test", policy, episodes=1, seed=0, kind="eval", progress=False
    )[0]
    np.testing.assert_array_equal(coverage.next_obs, reference.observations[1:])
    np.testing.assert_array_equal(coverage.reward_features, reference.reward_features)
    tasks = m.reference_rewards(HIGHWAY, "test", coverage)
    assert set(coverage.task_features) == {f"train/{k}" for k in range(10)} | {"test", "val"}
    # another task's parameters give other features on the same transitions
    assert not np.array_equal(coverage.task_features["train/0"], coverage.reward_features)
    true = _scores(tasks["true"], coverage)
    assert (true.epic, true.pearson, true.affine_mse) == (0.0, 1.0, 0.0)
    for fn in tasks.values():
        scores = _scores(fn, coverage)
        assert all(np.isfinite([scores.epic, scores.pearson, scores.affine_mse, scores.mse]))
    with pytest.raises(ValueError, match="never logged"):
        tasks["train/0"](coverage.obs[:1], coverage.actions[:1], coverage.next_obs[:1] + 0.5)
