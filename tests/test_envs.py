"""The three environments: gymnasium's checker, determinism, reward = weights . features,
task switching, task observations, the fixed horizon and the crash rule."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import basis_bench

ENV_IDS = basis_bench.ENV_IDS
# Steps per rollout: MiniGrid is fast, highway-env steps at tens per second here.
ROLLOUT = {"BasisFruit-v1": 600, "BasisHighway-v0": 45, "BasisRoundabout-v0": 45}


def rollout(env, seed, steps, actions=None):
    """Observations, rewards, features and flags of ``steps`` steps of seeded random actions."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    record = [obs]
    for t in range(steps):
        action = int(rng.integers(env.action_space.n)) if actions is None else actions[t]
        obs, reward, terminated, truncated, info = env.step(action)
        record.append((obs, reward, terminated, truncated, info["reward_features"].copy()))
        if terminated or truncated:
            obs, info = env.reset(seed=seed + t + 1)
            record.append(obs)
    return record


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, tuple):
            for u, v in zip(x, y):
                np.testing.assert_array_equal(u, v)
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("task_obs", [None, "vector"])
def test_gymnasium_env_checker(env_id, task_obs):
    check_env(gym.make(env_id, task_obs=task_obs).unwrapped, skip_render_check=True)


def test_env_checker_with_onehot_task():
    check_env(gym.make("BasisFruit-v1", task="train/1", task_obs="onehot").unwrapped)


def test_make_without_import():
    env = gym.make("basis_bench:BasisRoundabout-v0")
    assert env.unwrapped.task.name == "test"


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_and_actions_give_the_same_episode(env_id):
    steps = ROLLOUT[env_id]
    first = rollout(gym.make(env_id), seed=3, steps=steps)
    second = rollout(gym.make(env_id), seed=3, steps=steps)
    assert_same(first, second)
    other = rollout(gym.make(env_id), seed=4, steps=steps)
    assert not np.array_equal(first[0], other[0]), "another seed gives another start"


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reward_is_weights_dot_features_on_every_step(env_id):
    space = basis_bench.task_space(env_id)
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    nonzero = np.zeros(len(space.terms))
    for task_name in ("test", "train/1"):
        weights = space.task(task_name).weight_vector()
        env.reset(seed=1, options={"task": task_name})
        for _ in range(ROLLOUT[env_id]):
            _, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
            features = info["reward_features"]
            assert features.shape == (len(space.terms),)
            assert np.all((0 <= features) & (features <= 1))
            assert reward == float(weights @ features)
            assert info["task"].name == task_name
            nonzero += features != 0
            if terminated or truncated:
                env.reset()
    # Random play exercises the terms (a collision needs luck, so it is not required here).
    exercised = {t for t, n in zip(space.terms, nonzero) if n > 0}
    assert exercised >= (set(space.terms) - {"collision", "green", "orange"}), exercised


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_suite_task_can_be_made_and_switched_to(env_id):
    space = basis_bench.task_space(env_id)
    env = gym.make(env_id, task_obs="vector")
    for name, task in space.tasks.items():
        obs, info = env.reset(seed=0, options={"task": name})
        assert info["task"] == task
        np.testing.assert_array_equal(obs["task"], space.vector(task))
        _, reward, *_, info = env.step(0)
        assert info["task"] == task
        assert reward == float(task.weight_vector() @ info["reward_features"])
        made = gym.make(env_id, task=name)
        assert made.unwrapped.task == task
    # Explicit parameters, as a mapping.
    custom = {
        "weights": list(space.task("test").weights.values()),
        "params": space.task("test").params,
    }
    assert gym.make(env_id, task=custom).unwrapped.task.weights == space.task("test").weights


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_val_task_resolves_by_name_everywhere(env_id):
    """``val`` is a task name like ``test``: in the env, at reset, for the expert and in a
    dataset id (a suite name, so without the hash a custom task gets)."""
    from basis_bench.demos.store import default_dataset_id
    from basis_bench.experts import expert_description, load_expert

    val = basis_bench.task_space(env_id).task("val")
    env = gym.make(env_id, task="val")
    assert env.unwrapped.task == val
    _, info = env.reset(seed=0, options={"task": "train/1"})
    assert info["task"].name == "train/1"
    _, info = env.reset(seed=0, options={"task": "val"})
    assert info["task"] == val
    _, reward, *_, info = env.step(1)
    assert info["task"] == val and reward == float(val.weight_vector() @ info["reward_features"])
    assert load_expert(env_id, "val").temperature is not None
    dataset_id = default_dataset_id(env_id, "val", expert_description(env_id), 0)
    assert "-val-" in dataset_id and dataset_id == default_dataset_id(
        env_id, val.to_dict(), expert_description(env_id), 0
    )


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_observation_holds_no_task_unless_asked(env_id):
    space = basis_bench.task_space(env_id)
    plain = gym.make(env_id)
    a, _ = plain.reset(seed=5, options={"task": "train/0"})
    b, _ = plain.reset(seed=5, options={"task": "train/1"})
    np.testing.assert_array_equal(a, b)  # same start, different task: same observation
    assert isinstance(plain.observation_space, gym.spaces.Box)

    onehot = gym.make(env_id, task="train/1", task_obs="onehot")
    obs, _ = onehot.reset(seed=5)
    np.testing.assert_array_equal(obs["observation"], a)
    expected = np.zeros(len(space.train), dtype=np.float32)
    expected[1] = 1
    np.testing.assert_array_equal(obs["task"], expected)
    obs, _ = onehot.reset(seed=5, options={"task": "train/2"})
    assert obs["task"].argmax() == 2
    assert onehot.observation_space.contains(obs)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_action_is_refused(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action 7 is invalid"):
        env.unwrapped.step(7)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_action_space_keeps_its_seed_across_resets(env_id):
    """One action space object for the env's life: seeded, it gives the seeded sequence across
    resets (highway-env builds a new space on every reset and draws from it in reset)."""
    env = gym.make(env_id)
    env.reset(seed=0)
    space = env.action_space
    space.seed(0)
    samples = [int(space.sample()) for _ in range(10)]
    env.reset(seed=1)
    env.reset(seed=2, options={"task": "train/1"})
    assert env.action_space is space and env.unwrapped.action_space is space
    samples += [int(env.action_space.sample()) for _ in range(10)]
    fresh = gym.make(env_id)
    fresh.reset(seed=0)
    fresh.action_space.seed(0)
    assert samples == [int(fresh.action_space.sample()) for _ in range(20)]
    observation_space = env.observation_space
    env.reset(seed=3)
    assert env.observation_space is observation_space


def _short(env_id):
    """An env with episodes of 3 steps."""
    if env_id == "BasisFruit-v1":
        return gym.make(env_id, max_steps=3)
    return gym.make(env_id, config={"duration": 3})


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_step_after_truncation_or_close_raises(env_id):
    from basis_bench.envs.multitask import EnvClosed, ResetNeeded

    env = _short(env_id)
    with pytest.raises(ResetNeeded, match="call reset"):
        env.unwrapped.step(1)  # the unwrapped env itself refuses a step before its first reset
    env.reset(seed=0)
    truncations = [env.step(1)[3] for _ in range(3)]
    assert truncations == [False, False, True]
    for _ in range(2):  # refused, and refused again: nothing was stepped
        with pytest.raises(ResetNeeded, match=r"truncated or terminated\); call reset\(\)"):
            env.step(1)
        with pytest.raises(ValueError, match="call reset"):  # a ValueError too
            env.unwrapped.step(1)
    env.reset()
    assert env.step(1)[3] is False  # a reset starts a new episode
    env.close()
    env.close()  # closing twice is fine (gymnasium's checker asks for it)
    with pytest.raises(EnvClosed, match="step\\(\\) after close\\(\\) is refused: make a new env"):
        env.step(1)
    with pytest.raises(gym.error.ClosedEnvironmentError, match="closed"):
        env.reset(seed=0)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_refused_reset_changes_nothing(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    bad = {"task": "train/1", "tsak": "train/2"}
    if env_id != "BasisFruit-v1":
        bad = {"task": "train/1", "config": {"duration": 0}}
    with pytest.raises(ValueError):
        env.reset(seed=1, options=bad)
    assert env.unwrapped.task.name == "test"
    if env_id != "BasisFruit-v1":
        assert env.unwrapped.config["duration"] > 0
        # highway-env's own reset option, config, still applies.
        env.reset(seed=0, options={"config": {"duration": 2}})
        assert [env.step(1)[3] for _ in range(2)] == [False, True]


# ---------------------------------------------------------------------- Fruit
def test_fruit_counts_respawn_and_fixed_horizon():
    env = gym.make("BasisFruit-v1")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)

    def colours(o):
        fruit = o[..., 0] == 6
        return sorted(o[..., 1][fruit].tolist())

    assert colours(obs) == [0, 0, 0, 1, 1, 1, 6, 6, 6]
    assert (obs[..., 0] == 10).sum() == 1
    picked = 0
    for t in range(256):
        # Mostly pick, so fruits get eaten and respawn.
        action = 3 if rng.random() < 0.5 else int(rng.integers(3))
        obs, reward, terminated, truncated, info = env.step(action)
        picked += info["picked"] is not None
        assert colours(obs) == [0, 0, 0, 1, 1, 1, 6, 6, 6]
        assert not terminated
        assert truncated == (t == 255)
    assert picked > 5


def test_fruit_pickup_picks_the_fruit_in_front():
    env = gym.make("BasisFruit-v1", task="train/1").unwrapped
    env.reset(seed=0)
    from basis_bench.envs.fruit import Fruit

    # Put an orange fruit right in front of the agent.
    env.agent_pos, env.agent_dir = (3, 3), 0
    env.grid.set(4, 3, Fruit("orange"))
    _, reward, _, _, info = env.step(3)
    assert info["picked"] == "orange" and reward == 1.0
    np.testing.assert_array_equal(info["reward_features"], [0, 1, 0])
    _, reward, _, _, info = env.step(0)  # turning picks nothing
    assert info["picked"] is None and reward == 0.0


def test_fruit_renders_orange_as_orange():
    env = gym.make("BasisFruit-v1", render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    frame = env.render()
    tile = env.tile_size
    for x, y in env._interior:
        cell = env.grid.get(x, y)
        if cell is not None and cell.colour == "orange":
            centre = frame[y * tile + tile // 2, x * tile + tile // 2]
            np.testing.assert_array_equal(centre, [255, 140, 0])
            break
    else:
        pytest.fail("no orange fruit on the grid")


# ---------------------------------------------------------------------- driving
def _crash(env_id, seed=0):
    """Step a driving env until its ego crashes; return the env (not yet at the time limit)."""
    env = gym.make(env_id).unwrapped
    # Driving into the left barrier at top speed is not a crash; ramming traffic is. Accelerate
    # and switch lanes until a collision, over a few seeds.
    for s in range(seed, seed + 20):
        env.reset(seed=s)
        for _ in range(env.config["duration"] - 3):
            _, _, _, truncated, info = env.step(3 if env.time % 2 else 1)
            if info["crashed"]:
                return env
    pytest.skip("no crash found")


@pytest.mark.parametrize("env_id", ["BasisHighway-v0", "BasisRoundabout-v0"])
def test_crash_freezes_the_episode_until_the_time_limit(env_id):
    env = _crash(env_id)
    w_collision = env.task.weights["collision"]
    steps_left = int(env.config["duration"] - env.time)
    positions = [v.position.copy() for v in env.road.vehicles]
    for i in range(steps_left):
        obs, reward, terminated, truncated, info = env.step(i % 5)
        assert not terminated
        assert info["crashed"]
        np.testing.assert_array_equal(obs, 0)
        np.testing.assert_array_equal(info["reward_features"], [1, 0, 0, 0])
        assert reward == w_collision
        assert truncated == (i == steps_left - 1)
    for v, p in zip(env.road.vehicles, positions):
        np.testing.assert_array_equal(v.position, p)


@pytest.mark.parametrize("env_id", ["BasisHighway-v0", "BasisRoundabout-v0"])
def test_driving_episodes_have_a_fixed_length(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    length = 0
    while True:
        length += 1
        *_, terminated, truncated, _ = env.step(1)
        assert not terminated
        if truncated:
            break
    assert length == env.unwrapped.config["duration"]


def test_highway_features_follow_the_task_parameters():
    env = gym.make("BasisHighway-v0").unwrapped
    env.reset(seed=0)
    ego = env.vehicle
    for lane, expected in ((0, 1.0), (1, 0.5), (2, 0.0)):
        ego.lane_index = (*ego.lane_index[:2], lane)
        assert env.reward_features()[1] == expected  # preferred lane 0 in the test task
    ego.speed, ego.heading = 28.0, 0.0
    assert env.reward_features()[2] == 1.0
    ego.speed = 24.0
    assert env.reward_features()[2] == pytest.approx(0.5)  # 4 m/s off, tolerance 8


def test_highway_renders_headless():
    env = gym.make("BasisHighway-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.max() > 0


@pytest.mark.parametrize("env_id", ["BasisHighway-v0", "BasisRoundabout-v0"])
def test_fast_simulation_gives_the_stock_trajectories(env_id):
    """Whole episodes (crashes included) are exactly equal with and without fast_sim."""
    from basis_bench.envs.fast_road import FastRoad

    steps = {"BasisHighway-v0": 60, "BasisRoundabout-v0": 60}[env_id]
    actions = np.random.default_rng(1).integers(5, size=steps).tolist()
    fast, stock = gym.make(env_id), gym.make(env_id, fast_sim=False)
    assert_same(
        rollout(fast, seed=11, steps=steps, actions=actions),
        rollout(stock, seed=11, steps=steps, actions=actions),
    )
    assert isinstance(fast.unwrapped.road, FastRoad)
    assert not isinstance(stock.unwrapped.road, FastRoad)


def test_roundabout_speed_is_measured_along_the_curved_lane():
    env = gym.make("BasisRoundabout-v0").unwrapped
    env.reset(seed=0)
    ego = env.vehicle
    lane = env.road.network.get_lane(("se", "ex", 0))  # a quarter of the ring
    ego.position = lane.position(10.0, 0.0)
    ego.lane_index, ego.lane = ("se", "ex", 0), lane
    ego.heading = lane.heading_at(10.0)
    ego.speed = env.task.params["target_speed"]
    assert abs(np.cos(ego.heading)) < 0.9  # not along x: cos(heading) alone would be wrong
    assert env.reward_features()[2] == pytest.approx(1.0)
