"""FruitVectorEnv: the batched Fruit-Picking engine is BasisFruitEnv, env by env, step by step.

The reference is N separate ``BasisFruitEnv`` instances seeded ``seed, seed + 1, ...`` and driven
by the same actions, with gymnasium's autoreset done by hand on them (:class:`Mirror`); the runs
are long enough for many respawns and several time-limit resets.
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from basis_bench.envs.fruit import FRUIT_COLOURS, FRUIT_TASKS, BasisFruitEnv
from basis_bench.envs.fruit_vector import FruitVectorEnv, measure_fruit_speedup
from basis_bench.envs.multitask import EnvClosed, ResetNeeded

TEST_ID = "BasisFruitVecTest-v0"
if TEST_ID not in gym.registry:
    gym.register(
        TEST_ID,
        entry_point="basis_bench.envs.fruit:BasisFruitEnv",
        vector_entry_point="basis_bench.envs.fruit_vector:FruitVectorEnv",
    )

# Random actions, weighted to pick often so that respawns are frequent.
ACTION_P = (0.2, 0.2, 0.3, 0.3)


class Mirror:
    """N BasisFruitEnv with gymnasium's vector autoreset applied by hand, one env at a time.

    ``task`` is one spec for all, or a list of one per env (as FruitVectorEnv takes it).
    """

    def __init__(self, num_envs, mode, task="test", **kwargs):
        tasks = task if isinstance(task, list) else [task] * num_envs
        self.envs = [BasisFruitEnv(task=t, **kwargs) for t in tasks]
        self.mode = mode
        self.ended = [False] * num_envs

    def reset(self, seed, options=None, envs=None):
        out = {}
        for i in range(len(self.envs)) if envs is None else envs:
            out[i] = self.envs[i].reset(seed=None if seed is None else seed + i, options=options)
            self.ended[i] = False
        return out

    def step(self, actions):
        """Per env: (obs, reward, truncated, info, final obs or None)."""
        out = []
        for i, (env, a) in enumerate(zip(self.envs, actions)):
            if self.mode is AutoresetMode.NEXT_STEP and self.ended[i]:
                obs, info = env.reset()  # an info with "task" only
                out.append((obs, 0.0, False, info, None))
                self.ended[i] = False
                continue
            obs, reward, terminated, truncated, info = env.step(int(a))
            assert not terminated
            final = None
            if truncated and self.mode is AutoresetMode.SAME_STEP:
                final, (obs, _) = obs, env.reset()
            self.ended[i] = truncated
            out.append((obs, reward, truncated, info, final))
        return out


def _obs_equal(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b)


def _row(obs, i):
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


def _check_step(vec_out, ref, mode, step):
    obs, rewards, terminated, truncated, infos = vec_out
    assert not terminated.any()
    for i, (r_obs, r_reward, r_trunc, r_info, r_final) in enumerate(ref):
        where = f"env {i}, step {step}"
        assert _obs_equal(_row(obs, i), r_obs), where
        assert rewards[i] == r_reward, where
        assert truncated[i] == r_trunc, where
        assert infos["_task"][i] and infos["task"][i] == r_info["task"], where
        if "reward_features" not in r_info:  # a next-step autoreset: no step happened
            assert not infos["_reward_features"][i] and not infos["_picked"][i], where
            assert not infos["reward_features"][i].any(), where
            continue
        assert infos["_reward_features"][i], where
        np.testing.assert_array_equal(infos["reward_features"][i], r_info["reward_features"])
        assert infos["picked"][i] == r_info["picked"], where
        if mode is AutoresetMode.SAME_STEP:
            assert infos.get("_final_obs", np.zeros(len(ref), bool))[i] == (r_final is not None)
            if r_final is not None:
                assert _obs_equal(infos["final_obs"][i], r_final), where
                final = infos["final_info"]
                assert final["_reward_features"][i] and final["_task"][i], where
                np.testing.assert_array_equal(
                    final["reward_features"][i], r_info["reward_features"]
                )
                assert final["task"][i] == r_info["task"], where


def _run(vec, ref, mode, rng, steps):
    """Step both for ``steps`` steps; returns the picks, truncations and steps on which some
    but not all envs were autoreset (next-step mode) seen."""
    picks = truncations = partial_resets = 0
    for step in range(steps):
        actions = rng.choice(4, size=vec.num_envs, p=ACTION_P)
        vec_out = vec.step(actions)
        ref_out = ref.step(actions)
        _check_step(vec_out, ref_out, mode, step)
        picks += int(vec_out[4]["reward_features"].sum())
        truncations += int(vec_out[3].sum())
        partial_resets += 0 < (~vec_out[4]["_reward_features"]).sum() < vec.num_envs
    return picks, truncations, partial_resets


@pytest.mark.parametrize(
    ("seed", "mode", "task", "task_obs"),
    [
        (0, AutoresetMode.NEXT_STEP, "test", None),
        (7, AutoresetMode.NEXT_STEP, "train/2", "onehot"),
        (123, AutoresetMode.SAME_STEP, "test", "vector"),
        (2024, AutoresetMode.SAME_STEP, "train/0", None),
    ],
)
def test_equivalent_to_single_envs(seed, mode, task, task_obs):
    num_envs, steps = 4, 2100
    vec = FruitVectorEnv(num_envs, task=task, task_obs=task_obs, autoreset_mode=mode)
    ref = Mirror(num_envs, mode, task=task, task_obs=task_obs)
    obs, infos = vec.reset(seed=seed)
    for i, (r_obs, r_info) in ref.reset(seed).items():
        assert _obs_equal(_row(obs, i), r_obs)
        assert infos["_task"][i] and infos["task"][i] == r_info["task"]
    picks, truncations, _ = _run(vec, ref, mode, np.random.default_rng(seed), steps)
    assert picks > 150  # many respawns ...
    assert truncations == num_envs * (steps // 256)  # ... and time-limit resets


def test_desynchronised_envs_and_per_env_tasks():
    """Envs reset apart (reset_mask) end at different steps: the mixed autoreset path."""
    tasks = ["train/0", "train/1", "train/2", "test", {"weights": [-1.0, 0.5, 2.0]}]
    vec = FruitVectorEnv(len(tasks), task=tasks, task_obs="vector", max_steps=60)
    ref = Mirror(len(tasks), AutoresetMode.NEXT_STEP, task=tasks, task_obs="vector", max_steps=60)
    vec.reset(seed=5)
    ref.reset(5)
    assert vec.task is None and [t.name for t in vec.tasks] == [
        "train/0",
        "train/1",
        "train/2",
        "test",
        "custom",
    ]
    rng = np.random.default_rng(5)
    for k, envs in enumerate(([1], [2, 4], [3])):
        _run(vec, ref, AutoresetMode.NEXT_STEP, rng, 17 + 9 * k)
        mask = np.zeros(len(tasks), dtype=bool)
        mask[envs] = True
        obs, infos = vec.reset(options={"reset_mask": mask})
        for i, (r_obs, _) in ref.reset(None, envs=envs).items():
            assert _obs_equal(_row(obs, i), r_obs)
        np.testing.assert_array_equal(infos["_task"], mask)
    picks, truncations, partial_resets = _run(vec, ref, AutoresetMode.NEXT_STEP, rng, 400)
    assert picks > 40 and truncations >= 5 * 6 and partial_resets >= 6


def test_disabled_autoreset_mode():
    """No autoreset: envs reset apart end apart, and a step while one is truncated and not reset
    raises (naming it) in the batch as in BasisFruitEnv, stepping nothing."""
    vec = FruitVectorEnv(3, max_steps=20, autoreset_mode="Disabled")
    ref = Mirror(3, AutoresetMode.DISABLED, max_steps=20)
    vec.reset(seed=9)
    ref.reset(9)
    rng = np.random.default_rng(9)
    _run(vec, ref, AutoresetMode.DISABLED, rng, 5)
    vec.reset(options={"reset_mask": np.array([False, True, False])})
    ref.reset(None, envs=[1])
    _run(vec, ref, AutoresetMode.DISABLED, rng, 15)  # envs 0 and 2 truncate on the last one
    with pytest.raises(ResetNeeded, match=r"env\(s\) \[0, 2\] .*reset_mask"):
        vec.step(np.zeros(3, dtype=int))
    for i in (0, 2):
        with pytest.raises(ResetNeeded, match="call reset"):
            ref.envs[i].step(0)
    vec.reset(options={"reset_mask": np.array([True, False, True])})
    ref.reset(None, envs=[0, 2])
    _run(vec, ref, AutoresetMode.DISABLED, rng, 5)  # env 1 truncates: 20 steps since its reset
    with pytest.raises(ResetNeeded, match=r"env\(s\) \[1\]"):
        vec.step(np.zeros(3, dtype=int))
    vec.reset(options={"reset_mask": np.array([False, True, False])})
    ref.reset(None, envs=[1])
    _run(vec, ref, AutoresetMode.DISABLED, rng, 10)


def test_same_step_infos_follow_sync_vector_env():
    """final_obs / final_info as gymnasium's SyncVectorEnv of BasisFruitEnv gives them."""
    kwargs = dict(task="train/1", max_steps=30)
    vec = FruitVectorEnv(3, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    sync = SyncVectorEnv(
        [lambda: BasisFruitEnv(**kwargs)] * 3, autoreset_mode=AutoresetMode.SAME_STEP
    )
    np.testing.assert_array_equal(vec.reset(seed=3)[0], sync.reset(seed=3)[0])
    rng = np.random.default_rng(3)
    for _ in range(65):
        actions = rng.choice(4, size=3, p=ACTION_P)
        obs, rewards, _, truncated, infos = vec.step(actions)
        s_obs, s_rewards, _, s_truncated, s_infos = sync.step(actions)
        np.testing.assert_array_equal(obs, s_obs)
        np.testing.assert_array_equal(rewards, s_rewards)
        np.testing.assert_array_equal(truncated, s_truncated)
        assert ("final_obs" in infos) == ("final_obs" in s_infos)
        if "final_obs" in infos:
            np.testing.assert_array_equal(infos["_final_obs"], s_infos["_final_obs"])
            for a, b in zip(infos["final_obs"], s_infos["final_obs"]):
                assert (a is None and b is None) or np.array_equal(a, b)
            for key, value in s_infos["final_info"].items():
                if key.startswith("_") or key in ("reward_features",):
                    np.testing.assert_array_equal(infos["final_info"][key], value)
                else:
                    assert list(infos["final_info"][key]) == list(value)
    sync.close()


def test_make_vec_vector_entry_point():
    env_ids = [TEST_ID]
    if gym.spec("BasisFruit-v1").vector_entry_point is not None:
        env_ids.append("BasisFruit-v1")
    for env_id in env_ids:
        envs = gym.make_vec(
            env_id,
            num_envs=16,
            vectorization_mode="vector_entry_point",
            task="train/0",
            task_obs="onehot",
        )
        assert isinstance(envs.unwrapped, FruitVectorEnv) and envs.num_envs == 16
        assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
        assert envs.single_action_space == gym.spaces.Discrete(4)
        assert envs.action_space == gym.spaces.MultiDiscrete([4] * 16)
        assert envs.single_observation_space == BasisFruitEnv("train/0", "onehot").observation_space
        obs, infos = envs.reset(seed=1)
        assert envs.observation_space.contains(obs)
        assert obs["observation"].shape == (16, 8, 8, 3) and obs["task"].shape == (16, 3)
        assert all(t.name == "train/0" for t in infos["task"])
        obs, *_ = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
        envs.close()
    same_step = gym.make_vec(
        TEST_ID, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="SameStep"
    )
    assert same_step.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP


def test_bad_actions_are_refused():
    vec = FruitVectorEnv(4)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        vec.step(np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        vec.step(np.zeros((4, 1), dtype=int))
    with pytest.raises(ValueError, match="0-3"):
        vec.step(np.array([0, 1, 4, 2]))
    with pytest.raises(ValueError, match="0-3"):
        vec.step(np.array([0, -1, 3, 2]))
    with pytest.raises(ValueError, match="integers"):
        vec.step(np.zeros(4))
    vec.step([0, 1, 2, 3])  # a list of ints is fine
    with pytest.raises(gym.error.ResetNeeded):
        FruitVectorEnv(2).step(np.zeros(2, dtype=int))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="num_envs"):
        FruitVectorEnv(0)
    with pytest.raises(ValueError, match="task_obs"):
        FruitVectorEnv(2, task_obs="pixels")
    with pytest.raises(ValueError, match="one-hot"):
        FruitVectorEnv(2, task="test", task_obs="onehot")
    with pytest.raises(ValueError, match="unknown task"):
        FruitVectorEnv(2, task="train/9")
    with pytest.raises(ValueError, match="one per env"):
        FruitVectorEnv(2, task=["train/0"])
    with pytest.raises(ValueError, match="autoreset_mode"):
        FruitVectorEnv(2, autoreset_mode="sometimes")
    vec = FruitVectorEnv(2)
    with pytest.raises(ValueError, match="one per env"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="unknown reset option"):
        vec.reset(options={"tsak": "train/0"})
    for bad in (0, -1, 2.5, True, "256"):
        with pytest.raises(ValueError, match="max_steps for BasisFruit-v1 must be a positive int"):
            FruitVectorEnv(2, max_steps=bad)
    with pytest.raises(ValueError, match="max_episode_steps .* positive integer"):
        FruitVectorEnv(2, max_episode_steps=0)
    with pytest.raises(ValueError, match="weight 'red'.* must be a number, got '1'"):
        FruitVectorEnv(2, task={"weights": {"red": "1", "orange": 0, "green": 0}})
    with pytest.raises(ValueError, match=r"weight 'green' = 1e\+308 .* out of range"):
        vec.reset(options={"task": [{"weights": [0, 0, 1e308]}] * 2})


def test_closed_vector_env_refuses_steps_and_resets():
    vec = FruitVectorEnv(2)
    vec.reset(seed=0)
    vec.close()
    vec.close()  # again is fine
    with pytest.raises(EnvClosed, match="closed"):
        vec.step(np.zeros(2, dtype=int))
    with pytest.raises(EnvClosed, match="closed"):
        vec.reset(seed=0)


def test_task_switching():
    vec = FruitVectorEnv(3, task="test", task_obs="vector")
    ref = Mirror(3, AutoresetMode.NEXT_STEP, task="test", task_obs="vector")
    vec.reset(seed=11)
    ref.reset(11)
    rng = np.random.default_rng(11)
    _run(vec, ref, AutoresetMode.NEXT_STEP, rng, 40)
    for spec in ("train/1", {"weights": {"red": 0.0, "orange": -2.0, "green": 3.0}}):
        obs, infos = vec.reset(seed=12, options={"task": spec})
        task = FRUIT_TASKS.task(spec)
        assert vec.task == task and all(t == task for t in infos["task"])
        np.testing.assert_array_equal(obs["task"], np.tile(FRUIT_TASKS.vector(task), (3, 1)))
        ref.reset(12, options={"task": spec})
        picks, _, _ = _run(vec, ref, AutoresetMode.NEXT_STEP, rng, 300)  # keeps the new task
        assert picks > 0
    # The rewards follow the task: per picked colour, its weight.
    obs, infos = vec.reset(options={"task": "train/2"})
    for _ in range(200):
        _, rewards, _, _, infos = vec.step(rng.choice(4, size=3, p=ACTION_P))
        np.testing.assert_array_equal(rewards, infos["reward_features"] @ [0.0, 0.0, 1.0])
        assert set(infos["picked"]) <= {None, *FRUIT_COLOURS}


def test_measure_fruit_speedup_reports_rates():
    result = measure_fruit_speedup(num_envs=8, steps=50, single_steps=200)
    assert result["batched_steps_per_s"] > 0 and result["single_steps_per_s"] > 0
    assert result["speedup"] == pytest.approx(
        result["batched_steps_per_s"] / result["single_steps_per_s"]
    )
