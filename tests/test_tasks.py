"""The task model: suites resolve, and bad input is refused with a message naming the problem."""

import math

import gymnasium as gym
import numpy as np
import pytest

import basis_bench
from basis_bench.tasks import Task

ENV_IDS = basis_bench.ENV_IDS


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_suites_are_explicit_and_complete(env_id):
    space = basis_bench.task_space(env_id)
    assert len(space.train) >= 3 and len(space.test) >= 1
    names = list(space.tasks)
    assert len(names) == len(set(names)), "task names are unique"
    for task in space.tasks.values():
        assert list(task.weights) == list(space.terms)
        assert list(task.params) == list(space.param_names)
        assert all(math.isfinite(w) for w in task.weights.values())
    # The test task is not one of the pre-training tasks.
    train = {(tuple(t.weights.values()), tuple(t.params.values())) for t in space.train}
    for task in space.test:
        assert (tuple(task.weights.values()), tuple(task.params.values())) not in train
    # Suites are the same on every call (no random draw).
    assert basis_bench.task_space(env_id).tasks == space.tasks


def test_paper_tasks():
    fruit = basis_bench.task_space("BasisFruit-v1")
    assert fruit.task("test").weights == {"red": 0.65, "orange": 0.35, "green": 0.0}
    assert [t.weights for t in fruit.train] == [
        {"red": 1.0, "orange": 0.0, "green": 0.0},
        {"red": 0.0, "orange": 1.0, "green": 0.0},
        {"red": 0.0, "orange": 0.0, "green": 1.0},
    ]
    highway = basis_bench.task_space("BasisHighway-v0")
    assert len(highway.train) == 10
    assert highway.task("test").params == {
        "target_speed": 28.0,
        "target_gap": 10.0,
        "preferred_lane": 0.0,
    }
    assert len({tuple(t.params.values()) for t in highway.train}) == 10


def test_task_round_trips_through_mapping():
    space = basis_bench.task_space("BasisHighway-v0")
    task = space.task("train/3")
    assert space.task(task.to_dict()) == task
    assert space.task(task) == task
    by_vector = space.task({"weights": list(task.weights.values()), "params": task.params})
    assert by_vector.weights == task.weights
    assert hash(task) == hash(space.task("train/3"))


@pytest.mark.parametrize(
    "env_id, spec, words",
    [
        ("BasisFruit-v1", "train/7", ["unknown task 'train/7'", "train/0", "test"]),
        ("BasisFruit-v1", {"weights": [1.0, 0.0]}, ["shape (2,)", "expected shape (3,)", "red"]),
        ("BasisFruit-v1", {"weights": [[1.0, 0.0, 0.0]]}, ["shape (1, 3)", "expected shape (3,)"]),
        ("BasisFruit-v1", {"weights": {"red": 1.0, "blue": 0.0}}, ["'blue'", "red, orange, green"]),
        ("BasisFruit-v1", {"weights": {"red": 1.0}}, ["miss", "'orange'"]),
        ("BasisFruit-v1", {"weights": [np.nan, 0, 0]}, ["weight 'red'", "nan", "finite"]),
        ("BasisFruit-v1", {"weights": [0, np.inf, 0]}, ["weight 'orange'", "inf", "finite"]),
        ("BasisFruit-v1", {"weights": ["a", 0, 0]}, ["weight 'red'", "must be a number"]),
        ("BasisFruit-v1", {"params": {}}, ["no 'weights'", "red, orange, green"]),
        ("BasisFruit-v1", {"weights": [1, 0, 0], "colour": 1}, ["unknown task key", "'colour'"]),
        ("BasisFruit-v1", 3, ["must be a task name", "int"]),
        (
            "BasisHighway-v0",
            {"weights": [-1, 0.3, 0.4, 0.3], "params": {"target_speed": 28, "target_gap": 10}},
            ["'preferred_lane' is missing", "integer in [0, 2]"],
        ),
        (
            "BasisHighway-v0",
            {
                "weights": [-1, 0.3, 0.4, 0.3],
                "params": {"target_speed": 28, "target_gap": 10, "preferred_lane": 0, "x": 1},
            },
            ["unknown task parameter", "'x'", "target_speed"],
        ),
        (
            "BasisHighway-v0",
            {
                "weights": [-1, 0.3, 0.4, 0.3],
                "params": {"target_speed": 99, "target_gap": 10, "preferred_lane": 0},
            },
            ["'target_speed' = 99 is out of range", "[16, 32] m/s"],
        ),
        (
            "BasisHighway-v0",
            {
                "weights": [-1, 0.3, 0.4, 0.3],
                "params": {"target_speed": 28, "target_gap": 10, "preferred_lane": 0.5},
            },
            ["'preferred_lane' = 0.5", "integer"],
        ),
        (
            "BasisRoundabout-v0",
            {
                "weights": [-1, 0.3, 0.4, 0.3],
                "params": {"target_speed": float("nan"), "target_gap": 10, "preferred_lane": 0},
            },
            ["task parameter 'target_speed'", "nan", "finite"],
        ),
        ("BasisRoundabout-v0", {"weights": [-1, 0.3, 0.4]}, ["expected shape (4,)", "collision"]),
    ],
)
def test_bad_tasks_are_refused_with_a_clear_message(env_id, spec, words):
    space = basis_bench.task_space(env_id)
    with pytest.raises(ValueError) as error:
        space.task(spec)
    for word in words:
        assert word in str(error.value), (word, str(error.value))
    assert env_id in str(error.value)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_tasks_are_refused_by_the_env(env_id):
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        gym.make(env_id, task="nope")
    env = gym.make(env_id)
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        env.reset(options={"task": "nope"})
    with pytest.raises(ValueError, match="task_obs='image'"):
        gym.make(env_id, task_obs="image")


def test_onehot_needs_a_pretraining_task():
    space = basis_bench.task_space("BasisFruit-v1")
    np.testing.assert_array_equal(space.onehot(space.task("train/1")), [0, 1, 0])
    with pytest.raises(ValueError, match="not a pre-training task.*task_obs='vector'"):
        space.onehot(space.task("test"))
    with pytest.raises(ValueError, match="not a pre-training task"):
        gym.make("BasisFruit-v1", task="test", task_obs="onehot")


def test_unknown_env_id():
    with pytest.raises(ValueError, match="unknown environment 'Nope-v0'.*BasisFruit-v1"):
        basis_bench.task_space("Nope-v0")


def test_task_is_a_plain_value():
    task = Task("t", {"a": 1.0}, {})
    assert task.weight_vector().tolist() == [1.0]
    assert task.to_dict() == {"name": "t", "weights": {"a": 1.0}, "params": {}}
