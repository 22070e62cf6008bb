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
    assert len(space.train) >= 3 and len(space.test) >= 1 and len(space.val) >= 1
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
        (
            "BasisFruit-v1",
            {"weights": {"red": "1", "orange": 0, "green": 0}},
            ["weight 'red'", "must be a number", "'1' (str)"],
        ),
        ("BasisFruit-v1", {"weights": [True, 0, 0]}, ["weight 'red'", "must be a number", "bool"]),
        ("BasisFruit-v1", {"weights": [0, np.bool_(0), 0]}, ["weight 'orange'", "bool"]),
        ("BasisFruit-v1", {"weights": [None, 0, 0]}, ["weight 'red'", "must be a number", "None"]),
        (
            "BasisFruit-v1",
            {"weights": [1e308, 0, 0]},
            ["weight 'red' = 1e+308", "out of range", "[-1e+06, 1e+06]"],
        ),
        ("BasisFruit-v1", {"weights": [0, 0, -2e6]}, ["weight 'green' = -2e+06", "out of range"]),
        ("BasisFruit-v1", {"weights": [10**400, 0, 0]}, ["weight 'red'", "inf", "finite"]),
        ("BasisFruit-v1", {"weights": [1, [0, 1], 0]}, ["shape ragged", "expected shape (3,)"]),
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
        (
            "BasisHighway-v0",
            {
                "weights": [-1, 0.3, 0.4, 0.3],
                "params": {"target_speed": "28", "target_gap": 10, "preferred_lane": 0},
            },
            ["task parameter 'target_speed'", "must be a number", "'28' (str)"],
        ),
        (
            "BasisHighway-v0",
            {
                "weights": [-1, 0.3, 0.4, 0.3],
                "params": {"target_speed": 28, "target_gap": 10, "preferred_lane": True},
            },
            ["task parameter 'preferred_lane'", "must be a number", "bool"],
        ),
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


def test_numbers_of_every_numeric_type_are_weights():
    """Valid input is unchanged: ints, floats, numpy numbers and 0-d arrays, up to MAX_WEIGHT."""
    from basis_bench.tasks import MAX_WEIGHT

    space = basis_bench.task_space("BasisFruit-v1")
    task = space.task({"weights": [np.float32(0.5), np.int64(1), np.array(2.0)]})
    assert task.weights == {"red": 0.5, "orange": 1.0, "green": 2.0}
    assert all(type(w) is float for w in task.weights.values())
    assert space.task({"weights": [1, 0, 0]}).weights == space.task("train/0").weights
    edge = space.task({"weights": [MAX_WEIGHT, -MAX_WEIGHT, 0]})
    assert edge.weights["red"] == 1e6 and edge.weights["orange"] == -1e6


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


# ---------------------------------------------------------------------- the validation task
def _reward(task):
    return tuple(task.weights.values()), tuple(task.params.values())


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_env_has_a_val_task_disjoint_from_train_and_test(env_id):
    space = basis_bench.task_space(env_id)
    assert [t.name for t in space.val] == ["val"]
    (val,) = space.val
    assert space.task("val") == val and space.tasks["val"] == val
    assert list(space.tasks) == [*(t.name for t in space.train), "test", "val"]
    others = [*space.train, *space.test]
    assert _reward(val) not in {_reward(t) for t in others}
    if space.params:  # driving: every suite task has the same weights, so the params differ
        assert all(val.params != t.params for t in others)
        assert all(val.params[p] != space.test[0].params[p] for p in space.param_names)
    else:  # Fruit: no params, so the weights differ
        assert all(val.weights != t.weights for t in others)


def test_val_tasks():
    fruit = basis_bench.task_space("BasisFruit-v1")
    assert fruit.task("val").weights == {"red": 0.0, "orange": 0.65, "green": 0.35}
    highway = basis_bench.task_space("BasisHighway-v0")
    assert highway.task("val").params == {
        "target_speed": 22.0,
        "target_gap": 15.0,
        "preferred_lane": 2.0,
    }
    assert highway.task("val").weights == highway.task("test").weights
    roundabout = basis_bench.task_space("BasisRoundabout-v0")
    assert roundabout.task("val").params == {
        "target_speed": 6.0,
        "target_gap": 25.0,
        "preferred_lane": 0.0,
    }


@pytest.mark.parametrize("env_id", ["BasisHighway-v0", "BasisRoundabout-v0"])
@pytest.mark.parametrize("name", ["val", "test"])
def test_driving_val_and_test_behaviour_is_not_seen_in_pretraining(env_id, name):
    """The suites' rule: every pre-training task preferring the lane of the val (or test) task
    targets a speed at least 2 m/s away from its target speed."""
    space = basis_bench.task_space(env_id)
    task = space.task(name)
    same_lane = [
        t for t in space.train if t.params["preferred_lane"] == task.params["preferred_lane"]
    ]
    assert same_lane
    assert all(abs(t.params["target_speed"] - task.params["target_speed"]) >= 2 for t in same_lane)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_val_is_not_in_the_onehot_suite(env_id):
    space = basis_bench.task_space(env_id)
    assert space.task_obs_size("onehot") == len(space.train)
    with pytest.raises(ValueError, match="'val' is not a pre-training task"):
        space.onehot(space.task("val"))
    with pytest.raises(ValueError, match="not a pre-training task"):
        gym.make(env_id, task="val", task_obs="onehot")
    env = gym.make(env_id, task="train/0", task_obs="onehot")
    with pytest.raises(ValueError, match="not a pre-training task"):
        env.reset(options={"task": "val"})


def test_val_tasks_are_named_like_test_tasks_and_must_differ():
    from basis_bench.tasks import TaskSpace

    def space(val_specs=()):
        return TaskSpace(
            env_id="Toy-v0",
            terms=("a", "b"),
            params=(),
            train_specs=(({"a": 1, "b": 0}, {}), ({"a": 0, "b": 1}, {})),
            test_specs=(({"a": 0.3, "b": 0.7}, {}),),
            val_specs=val_specs,
        )

    assert space().val == () and "val" not in space().tasks
    with pytest.raises(ValueError, match="unknown task 'val'"):
        space().task("val")
    two = space(((({"a": 0.6, "b": 0.4}), {}), ({"a": 0.2, "b": 0.8}, {})))
    assert [t.name for t in two.val] == ["val/0", "val/1"]
    assert two.task("val/1").weights == {"a": 0.2, "b": 0.8}
    for clash, name in (({"a": 1, "b": 0}, "train/0"), ({"a": 0.3, "b": 0.7}, "test")):
        with pytest.raises(ValueError, match=f"has the weights and parameters of '{name}'"):
            space(((clash, {}),))
