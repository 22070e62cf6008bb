"""The agent protocol, the registry, the pre-training cache, BASIS and its ablations."""

from __future__ import annotations

import ast
import dataclasses
import functools
import json
import pathlib
import re
import time
import types

import gymnasium as gym
import numpy as np
import pytest
import torch

import basis_bench
from basis_bench.agents import (
    AGENTS,
    Agent,
    AgentNotFoundError,
    AgentProtocolError,
    BudgetExceededError,
    IRLProblem,
    PretrainingSuite,
    available_agents,
    get_agent_class,
    make_agent,
    make_irl_problem,
    make_pretraining_suite,
    pretrain_or_load,
)
from basis_bench.agents.basis import BasisAgent, itd_loss
from basis_bench.agents.cache import cache_path, load_state, save_state
from basis_bench.agents.handles import (
    AGENT_INFO_KEYS,
    HandleAccessError,
    IRLProblemHandle,
    PretrainingSuiteHandle,
    irl_env_seed,
    pretraining_env_seed,
    visible_info,
)
from basis_bench.agents.networks import FruitTrunk, make_trunk
from basis_bench.agents.protocol import TASK_OBS
from basis_bench.agents.training import DemoArrays, logged_updates, soft_update
from basis_bench.demos import (
    EvaluationData,
    collect_episodes,
    load_demonstrations,
    write_dataset,
)
from basis_bench.envs import ENV_IDS, load_entry_point
from basis_bench.envs.fruit_vector import FruitVectorEnv
from basis_bench.experts import load_expert, random_policy
from basis_bench.rollouts import agent_env_seed, episode_seed
from basis_bench.tasks import Task

torch.set_num_threads(1)  # tiny networks: threads only add overhead (and share the machine)

FRUIT = "BasisFruit-v1"
REPO = pathlib.Path(__file__).resolve().parents[1]
BASIS_AGENTS = ("basis", "basis-no-sf", "basis-no-pretrain")
DRIVING = ("BasisHighway-v0", "BasisRoundabout-v0")

# Tiny runs: a few updates of small batches.
TINY = {
    FRUIT: {"num_envs": 16, "learning_starts": 64, "batch_size": 32, "irl_batch_size": 32},
    "BasisHighway-v0": {
        "num_envs": 10,
        "learning_starts": 8,
        "batch_size": 8,
        "irl_batch_size": 8,
        "buffer_size": 100,
    },
    "BasisRoundabout-v0": {
        "num_envs": 10,
        "learning_starts": 8,
        "batch_size": 8,
        "irl_batch_size": 8,
        "buffer_size": 100,
    },
}
TINY_PRETRAIN_STEPS = {FRUIT: 512, "BasisHighway-v0": 30, "BasisRoundabout-v0": 30}


@pytest.fixture(scope="module")
def demo_root(tmp_path_factory):
    return tmp_path_factory.mktemp("datasets")


@functools.cache
def _dataset(env_id: str, root) -> str:
    """One demonstration episode of ``test`` per env: Fruit's expert, a random driver."""
    if env_id == FRUIT:
        policy, expert = load_expert(FRUIT, "test"), {"kind": "planner", "temperature": 0.01}
    else:
        policy, expert = random_policy(5), {"kind": "random"}
    episodes = collect_episodes(env_id, "test", policy, episodes=1, seed=0, progress=False)
    return write_dataset(episodes, env_id=env_id, task="test", expert=expert, seed=0, root=root)


def demos_of(env_id: str, root):
    return load_demonstrations(_dataset(env_id, root), root=root, trajectories=1)


# ====================================================================== protocol: budgets
def test_suite_counts_steps_and_stops_at_the_budget():
    suite = make_pretraining_suite(FRUIT, env_steps=10, seed=0)
    env = suite.make_env(1)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"observation", "task"} and obs["task"].tolist() == [0, 1, 0]
    for _ in range(10):
        obs, reward, *_, info = env.step(2)
    assert suite.steps_used == 10 and suite.steps_left == 0
    assert "reward_features" not in info and "task" not in info
    with pytest.raises(BudgetExceededError, match="budget of 10 environment steps is spent"):
        env.step(2)
    assert suite.steps_used == 10  # a refused step is not counted


def test_suite_vector_env_charges_every_sub_env():
    suite = make_pretraining_suite(FRUIT, env_steps=100, seed=0)
    env = suite.make_vector_env([0, 1, 2, 0], task_obs="vector", autoreset_mode="SameStep")
    obs, info = env.reset(seed=suite.seed)
    assert obs["task"].shape == (4, 3)
    _, rewards, *_, info = env.step(np.full(4, 3))
    assert suite.steps_used == 4 and rewards.shape == (4,)
    assert not {"reward_features", "_reward_features", "task", "_task"} & set(info)
    with pytest.raises(ValueError, match="is fixed"):  # no switching to another task
        env.reset(options={"task": "test"})
    with pytest.raises(ValueError, match="is fixed"):
        suite.make_env(0).reset(options={"task": "test"})
    with pytest.raises(ValueError, match="task index 3 is out of range"):
        suite.make_env(3)
    with pytest.raises(ValueError, match="task_obs"):
        suite.make_env(0, task_obs=None)


def test_suite_true_rewards_are_the_pretraining_rewards():
    """Picking fruit pays only on the suite task's colour."""
    suite = make_pretraining_suite(FRUIT, env_steps=5000, seed=0)
    env = suite.make_vector_env([0, 1, 2], task_obs="onehot")
    raw = FruitVectorEnv(3, task=["train/0", "train/1", "train/2"])
    env.reset(seed=7)
    raw.reset(seed=agent_env_seed(suite.seed, 7))  # the seed the handle resets with
    rng = np.random.default_rng(0)
    for _ in range(1000):
        a = rng.integers(0, 4, size=3)
        _, r, *_ = env.step(a)
        _, r_raw, *_ = raw.step(a)
        np.testing.assert_array_equal(r, r_raw)


def test_expert_demonstrations_are_recorded(demo_root):
    calls = []

    def source(task_index, transitions, trajectories):
        calls.append((task_index, transitions, trajectories))
        return demos_of(FRUIT, demo_root)

    suite = make_pretraining_suite(FRUIT, env_steps=0, demonstration_source=source)
    assert suite.has_demonstrations
    demos = suite.expert_demonstrations(2, trajectories=1)
    assert len(demos) == 256 and calls == [(2, None, 1)]
    assert suite.demonstrations_used == ({"task_index": 2, "transitions": 256, "episodes": 1},)
    with pytest.raises(ValueError, match="offers no expert demonstrations"):
        make_pretraining_suite(FRUIT, env_steps=0).expert_demonstrations(0, transitions=10)


def test_handles_implement_the_protocol_interfaces(demo_root):
    suite = make_pretraining_suite(FRUIT, env_steps=10, seed=3)
    problem = make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), seed=3)
    assert isinstance(suite, PretrainingSuite) and isinstance(problem, IRLProblem)
    assert suite.seed == pretraining_env_seed(3) and problem.seed == irl_env_seed(3)
    with pytest.raises(TypeError):  # the protocol's handles are interfaces only
        PretrainingSuite()


# ====================================================================== protocol: no leaks
def _reachable(root, max_depth: int = 12):
    """Every object reachable from ``root`` through attributes, containers, closures and bound
    methods (not through modules or classes, whose globals hold the public suites)."""
    seen, stack, found = set(), [(root, 0)], []
    while stack:
        obj, depth = stack.pop()
        if id(obj) in seen or isinstance(obj, types.ModuleType | type):
            continue
        seen.add(id(obj))
        found.append(obj)
        if depth == max_depth or isinstance(obj, str | bytes | int | float | bool):
            continue
        children = []
        if isinstance(obj, dict):
            children = [*obj.keys(), *obj.values()]
        elif isinstance(obj, list | tuple | set | frozenset):
            children = list(obj)
        elif isinstance(obj, np.ndarray) and obj.dtype == object:
            children = list(obj.ravel())
        elif isinstance(obj, types.MethodType):
            children = [obj.__self__, obj.__func__]
        elif isinstance(obj, functools.partial):
            children = [obj.func, *obj.args, *obj.keywords.values()]
        if isinstance(obj, types.FunctionType):
            children += [c.cell_contents for c in obj.__closure__ or ()]
            children += list(obj.__defaults__ or ()) + list((obj.__kwdefaults__ or {}).values())
        if hasattr(obj, "__dict__") and not isinstance(obj, types.FunctionType):
            children += list(vars(obj).values())
        for slot in getattr(type(obj), "__slots__", ()):
            if hasattr(obj, slot):
                children.append(getattr(obj, slot))
        if dataclasses.is_dataclass(obj):
            children += [getattr(obj, f.name) for f in dataclasses.fields(obj)]
        stack.extend((c, depth + 1) for c in children)
    return found


def test_the_irl_task_reward_is_unreachable_from_the_problem(demo_root):
    dataset_id = _dataset(FRUIT, demo_root)
    problem = make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), env_steps=300)
    env = problem.make_env()
    vec = problem.make_vector_env(2)
    obs, info = env.reset(seed=1)
    vec.reset(seed=1)
    assert isinstance(obs, np.ndarray) and obs.shape == (8, 8, 3)  # no task in the observation
    expert = load_expert(FRUIT, "test")
    rng = np.random.default_rng(0)
    step_outputs = [info]
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(expert.act(obs, rng))
        assert reward == 0.0 and not {"reward_features", "task", "rewards"} & set(info)
        step_outputs.append(info)
    out = vec.step(np.array([3, 3]))
    assert not out[1].any() and not {"reward_features", "task"} & set(out[4])

    truth = basis_bench.task_space(FRUIT).task("test")
    for obj in _reachable((problem, env, vec, step_outputs)):
        assert not isinstance(obj, EvaluationData)
        assert not _is_true_reward_env(obj), obj  # only the reward-free placeholder's envs
        if isinstance(obj, Task):
            assert obj.name == "reward-free" and not any(obj.weights.values()), obj
        if isinstance(obj, np.ndarray) and obj.dtype.kind == "f" and obj.shape == (3,):
            assert not np.allclose(obj, truth.weight_vector()), obj
        if isinstance(obj, str):
            assert obj != dataset_id and "test" not in obj.split("/")[-1].split("-"), obj
        assert not (isinstance(obj, dict) and obj.get("name") == "test"), obj
    assert problem.demonstrations.info.dataset_id.startswith("demos-")
    assert not hasattr(problem.demonstrations, "rewards")
    with pytest.raises(BudgetExceededError):
        for _ in range(300):
            if env.step(0)[3]:  # truncated: an env refuses to step past its episode
                env.reset()


def _is_true_reward_env(obj) -> bool:
    """A gymnasium env (single or vector) built with a task that pays a reward: anything but
    the IRL problems' zero-weight placeholder."""
    if not isinstance(obj, gym.Env | gym.vector.VectorEnv):
        return False
    engine = obj.unwrapped
    if hasattr(engine, "_tasks"):  # FruitVectorEnv: one task per sub-env
        tasks = list(engine._tasks)
    elif hasattr(engine, "task"):
        tasks = [engine.task]
    elif isinstance(engine, gym.vector.SyncVectorEnv):
        return False  # its sub-envs are reachable, and checked, themselves
    else:
        return True  # an env of unknown task: count it as paying the true reward
    return any(any(task.weights.values()) for task in tasks)


class _Spy(Agent):
    """An agent that keeps everything the evaluation hands it (and asks for the env)."""

    name = "spy"

    def __init__(self, env_id, seed, config=None):
        super().__init__(env_id, seed, config)
        self.received: list = []

    def fit(self, problem):
        pass

    def act(self, obs, rng):
        self.received.append((obs, rng))
        return 0

    def start_episode(self, env):  # what a planning expert has: the harness must not call it
        self.received.append(env)


def test_the_evaluation_hands_an_agent_observations_only():
    """The harness's evaluation rollouts (``harness.data.rollouts``, as ``evaluate.run_cell``
    calls them) give an agent observations and a generator, never the true-reward env."""
    from basis_bench.harness.data import rollouts

    spy = _Spy(FRUIT, 0)
    rollouts(FRUIT, "test", spy, 0, 2)
    assert len(spy.received) == 2 * 256
    for obj in _reachable(spy.received):
        assert not isinstance(obj, gym.Env | gym.vector.VectorEnv | Task | EvaluationData), obj
    # the check is not vacuous: a trusted policy that is shared the env does reach it
    trusted = _Spy(FRUIT, 0)
    rollouts(FRUIT, "test", trusted, 0, 1, share_env=True)
    assert any(_is_true_reward_env(obj) for obj in _reachable(trusted.received))


def _info_keys(info, prefix: str = "") -> set[str]:
    """Every key of an info dict, with final_info's (a dict or an object array of dicts) as
    ``final_info.<key>``."""
    keys = set()
    for key, value in info.items():
        keys.add(prefix + key)
        if key == "final_info":
            items = value.ravel() if isinstance(value, np.ndarray) else [value]
            for item in items:
                if isinstance(item, dict):
                    keys |= _info_keys(item, prefix=f"{prefix}final_info.")
    return keys


def _allowed_keys(handle: str) -> set[str]:
    names = {k for k, allowed in AGENT_INFO_KEYS.items() if handle in allowed.handles}
    keys = names | {f"_{k}" for k in names}
    return keys | {f"final_info.{k}" for k in keys}


def _single_env_infos(env, seed: int, horizon: int) -> list[dict]:
    """Infos through a seeded reset, a whole episode to its truncation, an unseeded reset and
    two more steps."""
    obs, info = env.reset(seed=seed)
    infos, truncated = [info], False
    while not truncated:
        obs, _, _, truncated, info = env.step(env.action_space.sample())
        infos.append(info)
    assert len(infos) == horizon + 1
    infos.append(env.reset()[1])
    infos += [env.step(env.action_space.sample())[4] for _ in range(2)]
    return infos


def _vector_env_infos(env, seed: int, horizon: int) -> list[dict]:
    """Infos through a seeded reset, an episode, the autoreset (or, with autoreset disabled, a
    masked reset) and a step of the next episode."""
    _, info = env.reset(seed=seed)
    infos = [info]
    mode = env.metadata["autoreset_mode"]
    for t in range(horizon + 2):
        _, _, terminations, truncations, info = env.step(env.action_space.sample())
        infos.append(info)
        if t == horizon - 1:
            assert truncations.all()
            if mode is gym.vector.AutoresetMode.SAME_STEP:
                assert {"final_obs", "_final_obs", "final_info", "_final_info"} <= set(info)
            if mode is gym.vector.AutoresetMode.DISABLED:
                infos.append(env.reset(options={"reset_mask": truncations | terminations})[1])
    return infos


def _shorten_driving_episodes(monkeypatch, steps: int) -> None:
    """Driving envs made from now on (in this test) truncate after ``steps`` steps."""
    for env_id in DRIVING:
        cls = load_entry_point(gym.spec(env_id).entry_point)
        config = cls.default_config.__func__
        monkeypatch.setattr(
            cls, "default_config", classmethod(lambda c, f=config: {**f(c), "duration": steps})
        )


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_agents_see_only_allow_listed_info_keys(env_id, demo_root, monkeypatch):
    """Every info key of every env a handle gives (single and vector, every autoreset mode,
    pre-training with either task observation and the IRL problem), through resets,
    autoresets and truncations, is on the allow-list."""
    demos = demos_of(env_id, demo_root)  # whole episodes: collected before shortening them
    _shorten_driving_episodes(monkeypatch, 3)  # a few steps to each truncation
    horizon = 256 if env_id == FRUIT else 3
    suite = make_pretraining_suite(env_id, env_steps=10**6, seed=1)
    problem = make_irl_problem(env_id, demos, env_steps=10**6, seed=1)
    modes = [mode.value for mode in gym.vector.AutoresetMode]
    envs = {"pretraining": [], "irl": [problem.make_env()]}
    envs["irl"] += [problem.make_vector_env(2, autoreset_mode=m) for m in modes]
    for task_obs in TASK_OBS:
        envs["pretraining"].append(suite.make_env(1, task_obs))
        envs["pretraining"] += [
            suite.make_vector_env([0, 1], task_obs, autoreset_mode=m) for m in modes
        ]
    for handle, handle_envs in envs.items():
        seed = suite.seed if handle == "pretraining" else problem.seed
        seen = set()
        for env in handle_envs:
            vector = isinstance(env, gym.vector.VectorEnv)
            infos = (_vector_env_infos if vector else _single_env_infos)(env, seed, horizon)
            for info in infos:
                seen |= _info_keys(info)
        assert seen <= _allowed_keys(handle), (handle, seen - _allowed_keys(handle))
        assert "final_obs" in seen  # the same-step autoresets were reached
    # ... and the envs themselves do report keys off the list (which the handles drop)
    raw = gym.make(env_id, task="train/0")
    raw.reset(seed=0)
    leaks = {"picked"} if env_id == FRUIT else {"crashed", "speed", "lane"}
    assert set(raw.step(0)[4]) - _allowed_keys("pretraining") >= {"reward_features", "task", *leaks}


def test_visible_info_keeps_the_allow_list_only():
    picked = np.array(["red", None], dtype=object)
    mask = np.array([True, False])
    info = {
        "picked": picked,
        "_picked": mask,
        "episode": {"r": np.ones(2), "l": np.ones(2)},
        "_episode": mask,
        "final_obs": np.array([np.zeros(3), None], dtype=object),
        "_final_obs": mask,
        "final_info": {"picked": picked, "_picked": mask, "episode": {"r": np.ones(2)}},
        "_final_info": mask,
    }
    pretraining = visible_info(info, reward_free=False)
    assert set(pretraining) == {"episode", "_episode", "final_obs", "_final_obs"} | {
        "final_info",
        "_final_info",
    }
    assert set(pretraining["final_info"]) == {"episode"}
    irl = visible_info(info, reward_free=True)
    assert set(irl) == {"final_obs", "_final_obs", "final_info", "_final_info"}
    assert irl["final_info"] == {}
    legacy = {"final_info": np.array([{"picked": "red", "episode": {}}, None], dtype=object)}
    assert visible_info(legacy, reward_free=False)["final_info"].tolist() == [{"episode": {}}, None]
    assert visible_info({"picked": "red", "speed": 1.0}, reward_free=False) == {}


@pytest.mark.parametrize("highway", [False, True], ids=["FruitVectorEnv", "SyncVectorEnv"])
def test_handle_envs_do_not_reach_past_the_wrapper(highway, demo_root):
    """A vector env's call/get_attr/set_attr, and an env's get/set_wrapper_attr (what a
    SyncVectorEnv of handle envs calls), would reach the wrapped env (its task, an unbudgeted
    step): each raises HandleAccessError, naming what was asked; the spaces still read."""
    env_id = DRIVING[0] if highway else FRUIT
    suite = make_pretraining_suite(env_id, env_steps=100, seed=0)
    problem = make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), env_steps=100)
    vectors = [suite.make_vector_env([0, 1])] + ([] if highway else [problem.make_vector_env(2)])
    for vec in vectors:
        for method, args, words in (
            ("call", ("step", [0, 0]), "call('step')"),
            ("get_attr", ("task",), "get_attr('task')"),
            ("set_attr", ("task", ["test", "test"]), "set_attr('task', ...)"),
        ):
            with pytest.raises(HandleAccessError, match=re.escape(words) + ".*not allowed"):
                getattr(vec, method)(*args)
    single = suite.make_env(0)
    with pytest.raises(HandleAccessError, match=re.escape("get_wrapper_attr('task')")):
        single.get_wrapper_attr("task")
    with pytest.raises(HandleAccessError, match="set_wrapper_attr"):
        single.set_wrapper_attr("task", "test")
    assert single.get_wrapper_attr("action_space") == single.action_space
    assert single.get_wrapper_attr("steps_left") == 100
    # an agent's own SyncVectorEnv of handle envs meets the same refusal
    own = gym.vector.SyncVectorEnv([lambda: suite.make_env(0), lambda: suite.make_env(1)])
    with pytest.raises(HandleAccessError, match="get_wrapper_attr"):
        own.get_attr("task")
    assert own.single_action_space == single.action_space


def test_handle_envs_cannot_be_reset_into_evaluation_episodes(demo_root):
    """Any seed an agent passes stays in its handle's stream: resetting with an evaluation
    (or demonstration) seed does not give that episode's start."""
    problem = make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), env_steps=10, seed=0)
    suite = make_pretraining_suite(FRUIT, env_steps=10, seed=0)
    test_env = gym.make(FRUIT, task="test")
    raw = gym.make(FRUIT)
    for kind, index in (("eval", 0), ("eval", 1), ("eval", 7), ("demo", 0)):
        seed = episode_seed(kind, 0, index)
        episode_start = test_env.reset(seed=seed)[0]
        agent_obs = problem.make_env().reset(seed=seed)[0]
        assert not np.array_equal(agent_obs, episode_start), (kind, index)
        assert not np.array_equal(
            suite.make_env(0).reset(seed=seed)[0]["observation"], episode_start
        )
        vector_obs = problem.make_vector_env(2).reset(seed=seed)[0]
        for i in range(2):  # sub-env i would have been episode index + i
            assert not np.array_equal(vector_obs[i], test_env.reset(seed=seed + i)[0])
        listed = problem.make_vector_env(2).reset(seed=[seed, None])[0]
        assert not np.array_equal(listed[0], episode_start)
        # the documented fold: the handle resets with agent_env_seed(stream, seed)
        np.testing.assert_array_equal(
            agent_obs, raw.reset(seed=agent_env_seed(problem.seed, seed))[0]
        )
    # the handle's own seeds are kept (the built-in agents reset with problem.seed/suite.seed)
    for handle in (problem, suite):
        kept = raw.reset(seed=handle.seed + 1)[0]
        vector = handle.make_vector_env(*([[0, 0]] if handle is suite else [2]))
        obs = vector.reset(seed=handle.seed)[0]
        np.testing.assert_array_equal(obs["observation"][1] if handle is suite else obs[1], kept)
    with pytest.raises(ValueError, match="non-negative integer"):
        problem.make_env().reset(seed=-1)
    with pytest.raises(ValueError, match="does not start an agent env stream"):
        PretrainingSuiteHandle(FRUIT, 3, 10, seed=episode_seed("eval", 0, 0))
    with pytest.raises(ValueError, match="does not start an agent env stream"):
        IRLProblemHandle(FRUIT, problem.demonstrations, seed=irl_env_seed(0) + 1)


# ====================================================================== registry
def test_registry_resolves_builtins_and_paths():
    assert set(AGENTS) == {*BASIS_AGENTS, "bc", "iq-learn", "iq-learn-offline", "iql", "mt-irl"}
    for name in AGENTS:
        cls = get_agent_class(name)
        assert issubclass(cls, Agent) and cls.name == name
        assert cls.has_reward == (name != "bc")
    cls = get_agent_class("basis_bench.agents.baselines.bc:BCAgent")
    assert cls is get_agent_class("bc")
    assert isinstance(make_agent("basis", FRUIT, 3), BasisAgent)


def test_registry_errors_are_clear():
    with pytest.raises(AgentNotFoundError, match="unknown agent 'nope'; valid names: basis, "):
        get_agent_class("nope")
    with pytest.raises(AgentNotFoundError, match="cannot import module 'no_such_module_xyz'"):
        get_agent_class("no_such_module_xyz:Agent")
    with pytest.raises(AgentNotFoundError, match="has no attribute 'Missing'"):
        get_agent_class("basis_bench.agents.basis:Missing")
    with pytest.raises(AgentProtocolError, match="lacks pretrain"):
        get_agent_class("basis_bench.tasks:Task")
    with pytest.raises(AgentProtocolError, match="not a class"):
        get_agent_class("basis_bench.agents.basis:itd_loss")


class _NoAct(Agent):
    name = "no-act"

    def fit(self, problem):
        pass


def test_registry_rejects_incomplete_agents_and_loads_entry_points(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO))  # examples/ imports from a checkout's root
    with pytest.raises(AgentProtocolError, match="does not implement act"):
        get_agent_class(f"{__name__}:_NoAct")

    class EntryPoint:
        name, value = "plugin-agent", "examples.my_agent:MyAgent"

        def load(self):
            return get_agent_class(self.value)

    import importlib.metadata

    real = importlib.metadata.entry_points
    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        lambda group=None, **kw: [EntryPoint()] if group == "basis_bench.agents" else real(**kw),
    )
    assert "plugin-agent" in available_agents()
    assert get_agent_class("plugin-agent").name == "my-agent"


# ====================================================================== cache
def test_pretrain_or_load_caches_by_pretraining_config(tmp_path):
    config = {**TINY[FRUIT], "num_envs": 4}
    agent = make_agent("basis", FRUIT, 0, config)
    suite = make_pretraining_suite(FRUIT, env_steps=64, seed=0)
    first = pretrain_or_load(agent, suite, tmp_path)
    assert not first.cached and first.path.is_file() and suite.steps_used == 64
    assert json.loads(first.path.with_suffix(".json").read_text())["agent"] == "basis"
    assert not list(tmp_path.glob(".*tmp"))  # the atomic write left nothing behind

    again = make_agent("basis", FRUIT, 0, {**config, "irl_itd_weight": 5.0})  # IRL-only field
    suite2 = make_pretraining_suite(FRUIT, env_steps=64, seed=0)
    second = pretrain_or_load(again, suite2, tmp_path)
    assert second.cached and second.path == first.path and suite2.steps_used == 0
    for a, b in zip(agent.net.parameters(), again.net.parameters()):
        assert torch.equal(a, b)
    other = make_agent("basis", FRUIT, 0, {**config, "learning_rate": 1e-3})
    assert cache_path(other, suite2, tmp_path) != first.path
    assert cache_path(make_agent("basis", FRUIT, 1, config), suite2, tmp_path) != first.path


def test_a_variant_that_pretrains_as_its_base_shares_the_base_states(tmp_path):
    config = {**TINY[FRUIT], "num_envs": 4}
    suite = make_pretraining_suite(FRUIT, env_steps=64, seed=0)
    base = make_agent("basis", FRUIT, 0, config)
    Variant = type("Variant", (BasisAgent,), {})
    Sharing = type("Sharing", (BasisAgent,), {"pretrains_as": BasisAgent})
    assert cache_path(Variant(FRUIT, 0, config), suite, tmp_path) != cache_path(
        base, suite, tmp_path
    )
    assert cache_path(Sharing(FRUIT, 0, config), suite, tmp_path) == cache_path(
        base, suite, tmp_path
    )
    Foreign = type("Foreign", (BasisAgent,), {"pretrains_as": _NoAct})
    with pytest.raises(TypeError, match="pretrains_as: _NoAct is not a class it derives from"):
        cache_path(Foreign(FRUIT, 0, config), suite, tmp_path)


def test_two_runs_that_need_one_state_at_once_pre_train_it_once(tmp_path):
    """Two sweep workers starting cells of one key together: one pre-trains, the other waits on
    the key's lock and loads that state (before the lock both pre-trained, the same bytes)."""
    import threading

    config = {**TINY[FRUIT], "num_envs": 4}
    calls = []

    class Counting(BasisAgent):
        pretrains_as = BasisAgent

        def pretrain(self, suite):
            calls.append(self.seed)
            time.sleep(0.5)  # long enough that the other thread asks while this one works
            super().pretrain(suite)

    results = [None, None]

    def run(i):
        suite = make_pretraining_suite(FRUIT, env_steps=64, seed=0)
        results[i] = pretrain_or_load(Counting(FRUIT, 0, config), suite, tmp_path)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [0] and sorted(r.cached for r in results) == [False, True]
    assert results[0].path == results[1].path


def test_states_load_with_weights_only(tmp_path):
    state = {"net": {"w": torch.ones(2)}, "num_tasks": torch.tensor(3)}
    path = save_state(state, tmp_path / "s.pt")
    assert torch.equal(load_state(path)["net"]["w"], torch.ones(2))
    torch.save({"bad": object.__new__(_NoAct)}, tmp_path / "bad.pt")
    with pytest.raises(Exception, match="Weights only load failed"):
        load_state(tmp_path / "bad.pt")


# ====================================================================== networks
def test_trunks_have_the_paper_shapes():
    obs = torch.from_numpy(gym.make(FRUIT).reset(seed=0)[0][None])
    assert FruitTrunk(encoding="onehot", pad=1)(obs).shape == (1, 256)
    assert FruitTrunk(encoding="scaled", pad=1)(obs).shape == (1, 256)
    assert FruitTrunk(encoding="egocentric", view=9)(obs).shape == (1, 256)
    assert FruitTrunk()(obs).shape == (1, 576)
    assert make_trunk("BasisHighway-v0")(torch.zeros(3, 5, 5)).shape == (3, 1280)


def test_egocentric_view_puts_the_cell_ahead_above_the_agent():
    env = gym.make(FRUIT)
    obs, _ = env.reset(seed=3)
    trunk = FruitTrunk()
    ((x, y),) = np.argwhere(obs[..., 0] == 10)
    d = obs[x, y, 2]
    dx, dy = [(1, 0), (0, 1), (-1, 0), (0, -1)][d]
    view = trunk.encode(torch.from_numpy(obs[None]))[0]  # (9, 11, 11), agent at (5, 5)
    channel = {1: 0, 2: 1}.get(int(obs[x + dx, y + dy, 0]))
    if channel is None:  # a fruit
        channel = {0: 2, 6: 3, 1: 4}[int(obs[x + dx, y + dy, 1])]
    assert view[channel, 4, 5] == 1 and view[:, 4, 5].sum() == 1
    assert view[5 + d, 5, 5] == 1  # the agent's own cell, facing d


# ====================================================================== ITD
def test_itd_converges_to_the_successor_features_on_a_tabular_mdp():
    """Sampled ITD updates (s, a, s' ~ P, a' ~ pi) with a Polyak target drive a psi table to
    (I - gamma P^pi)^-1 phi."""
    rng = np.random.default_rng(0)
    states, actions, d, gamma = 4, 2, 3, 0.8
    P = rng.dirichlet(np.ones(states), size=(states, actions))
    pi = rng.dirichlet(np.ones(actions), size=states)
    phi = rng.normal(size=(states * actions, d))
    p_pi = np.einsum("iaj,jb->iajb", P, pi).reshape(states * actions, -1)
    truth = np.linalg.solve(np.eye(states * actions) - gamma * p_pi, phi)

    psi = torch.nn.Parameter(torch.zeros(states * actions, d))
    target = torch.nn.Module()
    target.psi = torch.nn.Parameter(torch.zeros(states * actions, d), requires_grad=False)
    source = torch.nn.Module()
    source.psi = psi
    phi_t = torch.tensor(phi, dtype=torch.float32)
    optimizer = torch.optim.SGD([psi], lr=4.0)
    batch = 2048
    for step in range(800):
        if step == 600:
            optimizer.param_groups[0]["lr"] = 0.5
        sa = rng.integers(0, states * actions, size=batch)
        s, a = sa // actions, sa % actions
        s2 = np.minimum((P[s, a].cumsum(1) < rng.random((batch, 1))).sum(1), states - 1)
        a2 = np.minimum((pi[s2].cumsum(1) < rng.random((batch, 1))).sum(1), actions - 1)
        loss = itd_loss(psi[sa], phi_t[sa], target.psi[s2 * actions + a2], gamma, torch.ones(batch))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        soft_update(target, source, 0.2)
    error = np.abs(psi.detach().numpy() - truth).max()
    assert error < 0.03 * np.abs(truth).max(), error


def test_itd_loss_sends_no_gradient_into_phi():
    psi = torch.randn(5, 3, requires_grad=True)
    phi = torch.randn(5, 3, requires_grad=True)
    nxt = torch.randn(5, 3, requires_grad=True)
    itd_loss(psi, phi, nxt, 0.9, torch.ones(5)).backward()
    assert psi.grad is not None and phi.grad is None and nxt.grad is None


# ====================================================================== BASIS IRL step
def _pretrained(env_id, name="basis", **overrides):
    agent = make_agent(name, env_id, 0, {**TINY[env_id], **overrides})
    agent.pretrain(make_pretraining_suite(env_id, TINY_PRETRAIN_STEPS[env_id], seed=0))
    return agent


@pytest.mark.parametrize("finetune", [False, True])
def test_an_irl_step_changes_psi_and_w_and_phi_only_when_finetuning(demo_root, finetune):
    agent = _pretrained(FRUIT, irl_finetune_phi=finetune)
    pretrained = {k: v.clone() for k, v in agent.net.state_dict().items()}
    demos = demos_of(FRUIT, demo_root)
    agent.fit(make_irl_problem(FRUIT, demos, gradient_steps=0))
    w_init = agent.net.w.detach().mean(0)
    assert torch.allclose(agent._irl["w"].detach(), w_init)  # w_e starts at the mean of the w_k
    arrays = DemoArrays.from_demonstrations(demos)
    batch = arrays.batch(np.arange(64))
    held = demos.observations[:64], demos.actions[:64], demos.next_observations[:64]
    psi_before = (
        agent.q_values(held[0]),
        [p.clone() for p in agent._irl["psi"].psi_head.parameters()],
    )
    w_before = agent._irl["w"].detach().clone()
    reward_before = agent.reward(*held)
    target_before = [p.clone() for p in agent._irl["target"].parameters()]
    agent.irl_step(batch)
    assert any(  # the target network moves during IRL too
        not torch.equal(a, b) for a, b in zip(target_before, agent._irl["target"].parameters())
    )
    assert not torch.equal(agent._irl["w"].detach(), w_before)
    assert any(
        not torch.equal(a, b)
        for a, b in zip(psi_before[1], agent._irl["psi"].psi_head.parameters())
    )
    assert not np.allclose(agent.q_values(held[0]), psi_before[0])
    # phi: r = phi^T w_e; with w_e moved, compare phi itself through the reward at the old w_e
    phi_net = agent._irl["phi"]
    with torch.no_grad():
        new_phi = phi_net.phi(phi_net.trunk(torch.from_numpy(held[0].copy())))
        old_net = agent._build(agent.net.num_tasks)
        old_net.load_state_dict(pretrained)
        old_phi = old_net.phi(old_net.trunk(torch.from_numpy(held[0].copy())))
    assert torch.equal(new_phi, old_phi) != finetune
    assert reward_before.shape == (64,)
    for k, v in agent.net.state_dict().items():  # fit never touches the pre-trained basis
        assert torch.equal(v, pretrained[k]), k


def test_best_task_code_picks_the_demonstrated_pretraining_task(demo_root):
    """Demonstrations of a pre-training task pick that task's code (after a little training,
    the likelihoods are not all equal)."""
    agent = _pretrained(FRUIT)
    agent.fit(make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), gradient_steps=0))
    assert agent._irl["code"].sum() == 1 and len(agent.best_task_likelihoods) == 3
    mean = make_agent("basis", FRUIT, 0, {**TINY[FRUIT], "irl_task_code": "mean"})
    mean.load_pretrained_state(agent.pretrained_state())
    mean.fit(make_irl_problem(FRUIT, demos_of(FRUIT, demo_root), gradient_steps=0))
    assert torch.allclose(mean._irl["code"], torch.full((3,), 1 / 3))


# ====================================================================== pre-training
@pytest.mark.parametrize("env_id", [FRUIT, "BasisRoundabout-v0"])
def test_collector_keeps_the_last_observation_of_truncated_episodes(env_id):
    """Time-limit truncation is stored as not terminated, with the episode's true last
    observation as next_obs (not the next episode's first), so targets bootstrap through it."""
    from basis_bench.agents.training import MultiTaskCollector, ReplayBuffer

    horizon = {FRUIT: 256, "BasisRoundabout-v0": 20}[env_id]
    num_envs = 2
    suite = make_pretraining_suite(env_id, env_steps=num_envs * horizon, seed=0)
    obs_shape = (8, 8, 3) if env_id == FRUIT else (5, 5)
    buffer = ReplayBuffer(1000, obs_shape, np.uint8 if env_id == FRUIT else np.float32, seed=0)
    collector = MultiTaskCollector(suite, num_envs, buffer)
    rng = np.random.default_rng(0)
    for _ in range(horizon):
        collector.step(rng.integers(0, 4, size=num_envs))
    assert suite.steps_left == 0 and all(len(r) == 1 for r in collector.episode_returns[:2])
    last = np.arange(buffer.size)[-num_envs:]
    assert not buffer.terminated[: buffer.size].any()
    for i, row in enumerate(last):
        assert not np.array_equal(buffer.next_obs[row], collector.obs[i])  # not the reset obs
        np.testing.assert_array_equal(buffer.obs[row], buffer.next_obs[row - num_envs])


@pytest.mark.parametrize("name", ["basis", "basis-no-sf"])
def test_pretraining_steps_an_env_of_every_task(name):
    """Env i runs task i % K: with fewer envs than tasks some tasks would get no experience
    (the driving defaults stepped 2 envs for 10 tasks until 2026-12-20), so that is refused."""
    from basis_bench.envs import task_space

    for env_id in (FRUIT, *DRIVING):
        tasks = len(task_space(env_id).train)
        assert make_agent(name, env_id, 0).config.num_envs >= tasks, env_id
    env_id = "BasisRoundabout-v0"
    agent = make_agent(name, env_id, 0, {**TINY[env_id], "num_envs": 2})
    with pytest.raises(ValueError, match="num_envs = 2 .* tasks 2 to 9 would get no experience"):
        agent.pretrain(make_pretraining_suite(env_id, TINY_PRETRAIN_STEPS[env_id], seed=0))


def _task_returns(agent, envs_per_task: int = 6) -> float:
    """Mean return of epsilon-greedy (0.05) ``Q_k`` on each pre-training task, fixed seeds."""
    n = 3 * envs_per_task
    env = FruitVectorEnv(n, task=[f"train/{i % 3}" for i in range(n)])
    obs, _ = env.reset(seed=99)
    rng, total = np.random.default_rng(0), np.zeros(n)
    for _ in range(256):
        actions = np.zeros(n, dtype=np.int64)
        for k in range(3):
            actions[k::3] = agent.task_q_values(obs[k::3], k).argmax(1)
        explore = rng.random(n) < 0.05
        actions[explore] = rng.integers(0, 4, size=int(explore.sum()))
        obs, rewards, *_ = env.step(actions)
        total += rewards
    return float(total.mean())


def _reward_losses(agent) -> tuple[float, float]:
    """(mean over tasks of the squared error of phi^T w_k, that of predicting 0) on fixed
    random transitions."""
    env = FruitVectorEnv(64)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(1)
    batches = []
    for _ in range(40):
        actions = rng.choice(4, size=64, p=[0.2, 0.2, 0.3, 0.3])
        next_obs, _, _, _, info = env.step(actions)
        batches.append((obs, actions, info["reward_features"]))
        obs = next_obs
    o, a, f = (np.concatenate(x) for x in zip(*batches))
    errors = [np.mean((agent.task_reward(o, a, k) - f[:, k]) ** 2) for k in range(3)]
    return float(np.mean(errors)), float(np.mean(f**2))


def test_pretraining_lowers_the_reward_loss_and_raises_the_return():
    config = {
        "num_envs": 16,
        "env_steps_per_update": 2,
        "batch_size": 32,
        "learning_starts": 400,
        "learning_rate": 1e-3,
    }
    agent = make_agent("basis", FRUIT, 0, config)
    agent.pretrain(make_pretraining_suite(FRUIT, env_steps=0))  # the untrained network
    loss_before, zero_loss = _reward_losses(agent)
    return_before = _task_returns(agent)
    agent.pretrain(make_pretraining_suite(FRUIT, env_steps=2000, seed=0))
    loss_after, _ = _reward_losses(agent)
    return_after = _task_returns(agent)
    assert loss_after < 0.5 * loss_before and loss_after < 0.8 * zero_loss
    assert return_after > 2 * return_before and return_after > return_before + 1


# ====================================================================== end to end
@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("name", BASIS_AGENTS)  # the baselines: tests/test_baselines.py
def test_each_agent_runs_end_to_end(name, env_id, demo_root, tmp_path):
    agent = make_agent(name, env_id, 0, TINY[env_id])
    suite = make_pretraining_suite(env_id, TINY_PRETRAIN_STEPS[env_id], seed=0)
    result = pretrain_or_load(agent, suite, tmp_path)
    assert suite.steps_used <= suite.env_steps
    assert (result.path is None) == (name == "basis-no-pretrain")
    demos = demos_of(env_id, demo_root)
    agent.fit(make_irl_problem(env_id, demos, gradient_steps=3))
    rng = np.random.default_rng(0)
    env = gym.make(env_id, task="test")
    obs, _ = env.reset(seed=5)
    for _ in range(5):
        action = agent.act(obs, rng)
        assert 0 <= action < env.action_space.n
        obs, *_ = env.step(action)
    rewards = agent.reward(demos.observations, demos.actions, demos.next_observations)
    assert rewards.shape == (len(demos),) and np.isfinite(rewards).all()
    batch = agent.act_batch(demos.observations[:7], rng)
    assert batch.shape == (7,)
    # act_each: row i as act(obs[i], rngs[i]), whatever the agent samples (lockstep evaluation)
    each = agent.act_each(demos.observations[:7], [np.random.default_rng(i) for i in range(7)])
    alone = [agent.act(o, np.random.default_rng(i)) for i, o in enumerate(demos.observations[:7])]
    np.testing.assert_array_equal(each, alone)


def test_example_agent_fits_and_acts(demo_root, monkeypatch):
    """``examples/my_agent.py``, the docs' template: it fits, acts, has a reward, and honours
    the problem's gradient-step budget (0 included) over its config's default."""
    monkeypatch.syspath_prepend(str(REPO))
    agent = make_agent("examples.my_agent:MyAgent", FRUIT, 0)
    demos = demos_of(FRUIT, demo_root)
    agent.fit(make_irl_problem(FRUIT, demos, gradient_steps=50))
    rewards = agent.reward(demos.observations, demos.actions, demos.next_observations)
    assert rewards.shape == (len(demos),) and np.isfinite(rewards).all()
    accuracy = np.mean(agent.act_batch(demos.observations, None) == demos.actions)
    assert accuracy > 0.3
    rows = demos.observations[:5]
    each = agent.act_each(rows, [np.random.default_rng(i) for i in range(5)])
    np.testing.assert_array_equal(each, [agent.act(o, None) for o in rows])
    untrained = make_agent("examples.my_agent:MyAgent", FRUIT, 0)
    untrained.fit(make_irl_problem(FRUIT, demos, gradient_steps=0))
    torch.manual_seed(0)
    initial = torch.nn.Linear(untrained.q.in_features, untrained.q.out_features)
    assert torch.equal(untrained.q.weight, initial.weight)  # no step taken


# ====================================================================== shared code
def test_logged_updates_appends_window_means():
    rows: list[dict] = []
    with logged_updates(rows, 5, progress=False, description="t", every=2) as record:
        for i in range(5):
            record({"loss": float(i)}, env_steps=10 * i)
    assert rows == [
        {"step": 2, "env_steps": 10, "loss": 0.5},
        {"step": 4, "env_steps": 30, "loss": 2.5},
        {"step": 5, "env_steps": 40, "loss": 4.0},
    ]


def test_no_agent_module_imports_a_private_name():
    """Shared code is public: no module of the package imports another's ``_name``."""
    package = pathlib.Path(basis_bench.__file__).parent / "agents"
    for path in package.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("basis_bench"):
                private = [a.name for a in node.names if a.name.startswith("_")]
                assert not private, f"{path.relative_to(package)} imports {private}"


def test_fit_computes_per_fit_inputs_once_with_the_same_parameters(demo_root):
    """BASIS's fit computes the frozen ``phi`` and the trunk's input encoding of the
    demonstrations once; after a few steps the parameters are bit for bit those of the plain
    loop, ``irl_step`` on each sampled batch (the default network and batch size)."""
    demos = demos_of(FRUIT, demo_root)
    fitted = []
    for steps in (5, 0):
        agent = make_agent("basis", FRUIT, 0)
        agent.pretrain(make_pretraining_suite(FRUIT, 1, seed=0))  # no budget: untrained
        agent.fit(make_irl_problem(FRUIT, demos, gradient_steps=steps))
        if steps == 0:  # the plain loop, as fit ran it before
            rng = np.random.default_rng([0, 3])
            for _ in range(5):
                agent.irl_step(agent._irl["demos"].sample(rng, agent.config.irl_batch_size))
        fitted.append([*agent._irl["psi"].parameters(), agent._irl["w"]])
    assert all(torch.equal(a, b) for a, b in zip(*fitted, strict=True))


def test_sample_softmax_draws_each_row_from_its_own_generator():
    """One generator per row: row i is the sample a one-row call with that generator draws."""
    from basis_bench.agents.common import act_from_values, sample_softmax

    logits = np.random.default_rng(0).normal(size=(6, 4)) * 3
    rows = sample_softmax(logits, [np.random.default_rng(10 + i) for i in range(6)])
    alone = [sample_softmax(logits[i : i + 1], np.random.default_rng(10 + i))[0] for i in range(6)]
    np.testing.assert_array_equal(rows, alone)
    shared = sample_softmax(logits, np.random.default_rng(10))
    assert shared[0] == rows[0]  # the first row's draw is the first of the shared generator
    with pytest.raises(ValueError, match="2 generators for 6 rows"):
        act_from_values(logits, False, 1.0, [np.random.default_rng(0)] * 2)
