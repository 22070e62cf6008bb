"""Speed measurements behind ``basis-bench perf``: each of our environments against the raw
simulator it wraps, side by side in one process, on the same seeds and action sequences.

A driving episode of ours freezes after a crash, and frozen steps cost nothing; the raw env ends
the episode instead. So both are reset at the first crash, and only simulated steps are timed.

What each built-in env is compared against, and over how many steps, is the table
:data:`COMPARED_AGAINST`; the groups of :data:`GROUPS` (``--only``) read it and never branch on
an env id.
"""

from __future__ import annotations

import contextlib
import functools
import os
import platform
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np

import basis_bench  # noqa: F401  (registers the envs)
from basis_bench.envs import env_ids, env_spaces


@dataclass(frozen=True)
class Comparison:
    """Steps per second of one fast or wrapped path against its reference."""

    name: str
    reference: str
    subject: str
    reference_steps_per_s: float
    subject_steps_per_s: float

    @property
    def ratio(self) -> float:
        return self.subject_steps_per_s / self.reference_steps_per_s

    def to_dict(self) -> dict:
        return {**asdict(self), "ratio": self.ratio}


def steps_per_second(make_env: Callable[[], gym.Env], steps: int, seed: int = 0) -> float:
    """Time ``steps`` env steps of uniformly random actions (reset at episode end or crash)."""
    env = make_env()
    actions = np.random.default_rng(seed).integers(env.action_space.n, size=steps)
    episode = 0
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, info = env.step(int(action))
        if terminated or truncated or info.get("crashed", False):
            episode += 1
            env.reset(seed=seed + episode)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def _raw_fruit(env_id: str) -> gym.Env:
    # The same 8x8 room in plain MiniGrid, fully observed like ours.
    from minigrid.wrappers import FullyObsWrapper

    return FullyObsWrapper(gym.make("MiniGrid-Empty-8x8-v0", max_steps=256).unwrapped)


def _raw_driving(env_id: str, *, raw_id: str, keys: tuple[str, ...]) -> gym.Env:
    """Stock highway-env's ``raw_id`` with our env's values of the config ``keys`` (stock
    highway-env, as the layer comparison measures our wrapper, not the fast road)."""
    config = gym.make(env_id).unwrapped.config
    return gym.make(raw_id, config={k: config[k] for k in keys}).unwrapped


@dataclass(frozen=True)
class EnvComparisons:
    """What ``basis-bench perf`` compares one environment against, and over how many steps (at
    ``--scale 1``). These are measurement definitions, not facts of the env, so they live here
    rather than on its card.

    Attributes:
        reference: the raw env the ``layer`` comparison times ours against (a label).
        make_reference: ``make_reference(env_id)`` builds that raw env.
        layer_steps: env steps of the ``layer`` comparison.
        stock: ``gym.make`` keyword arguments that select the stock simulator where the env has
            a fast one (the ``layer`` comparison times ours on it; ``None``: no fast path).
        fast_road_steps: env steps of the ``fast-highway`` comparison (0: not compared).
        async_steps: vector steps of the ``async`` comparison (0: not compared).
    """

    reference: str
    make_reference: Callable[[str], gym.Env]
    layer_steps: int
    stock: Mapping[str, Any] | None = None
    fast_road_steps: int = 0
    async_steps: int = 0


_DRIVING_KEYS = ("observation", "action", "duration")

COMPARED_AGAINST: Mapping[str, EnvComparisons] = MappingProxyType(
    {
        "BasisFruit-v1": EnvComparisons(
            reference="MiniGrid-Empty-8x8-v0 (fully observed)",
            make_reference=_raw_fruit,
            layer_steps=20_000,
        ),
        "BasisHighway-v0": EnvComparisons(
            reference="highway-fast-v0 (same config)",
            make_reference=functools.partial(
                _raw_driving, raw_id="highway-fast-v0", keys=_DRIVING_KEYS
            ),
            layer_steps=300,
            stock={"fast_sim": False},
            fast_road_steps=300,
            async_steps=150,
        ),
        "BasisRoundabout-v0": EnvComparisons(
            reference="roundabout-v1 (same config)",
            make_reference=functools.partial(
                _raw_driving, raw_id="roundabout-v1", keys=(*_DRIVING_KEYS, "simulation_frequency")
            ),
            layer_steps=400,
            stock={"fast_sim": False},
            fast_road_steps=400,
            async_steps=200,
        ),
    }
)
"""What each built-in env is compared against, by env id; ``basis-bench perf`` measures the
registered envs (:func:`~basis_bench.envs.env_ids`, in that order) that have a row here."""


def _compared(field: str) -> list[tuple[str, EnvComparisons]]:
    """The registered envs with a row here whose ``field`` is set, in registration order."""
    rows = [(e, COMPARED_AGAINST[e]) for e in env_ids() if e in COMPARED_AGAINST]
    return [(e, row) for e, row in rows if getattr(row, field)]


def layer_overhead(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Each basis-bench env against the raw MiniGrid / highway-env env it wraps."""
    results = []
    for env_id, row in _compared("layer_steps"):
        n = max(10, int(row.layer_steps * scale))
        raw = steps_per_second(functools.partial(row.make_reference, env_id), n, seed)
        ours = steps_per_second(
            lambda env_id=env_id, row=row: gym.make(env_id, **(row.stock or {})).unwrapped, n, seed
        )
        results.append(Comparison(f"{env_id} layer", row.reference, env_id, raw, ours))
    return results


def batched_fruit(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """The batched Fruit engine (N=256, one core) against the MiniGrid-based BasisFruit-v1."""
    from basis_bench.envs.fruit_vector import measure_fruit_speedup

    r = measure_fruit_speedup(
        num_envs=256,
        steps=max(64, int(4096 * scale)),
        seed=seed,
        single_steps=max(1000, int(20_000 * scale)),
    )
    return [
        Comparison(
            "BasisFruit-v1 batched (N=256)",
            "BasisFruit-v1 (MiniGrid)",
            "FruitVectorEnv",
            r["single_steps_per_s"],
            r["batched_steps_per_s"],
        )
    ]


def fast_highway(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Our driving envs on the fast road (default) against the same env on stock highway-env;
    the trajectories are identical, so both time the same simulation."""
    results = []
    for env_id, row in _compared("fast_road_steps"):
        n = max(10, int(row.fast_road_steps * scale))
        stock = steps_per_second(
            lambda e=env_id, row=row: gym.make(e, **(row.stock or {})).unwrapped, n, seed
        )
        fast = steps_per_second(lambda e=env_id: gym.make(e).unwrapped, n, seed)
        results.append(
            Comparison(f"{env_id} fast road", "stock highway-env", "FastRoad", stock, fast)
        )
    return results


def async_driving(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Driving envs in an AsyncVectorEnv (one worker per core) against a SyncVectorEnv of as
    many envs in this process; env-steps per second, random actions."""
    workers = os.cpu_count() or 1
    results = []
    for env_id, row in _compared("async_steps"):
        n = max(10, int(row.async_steps * scale))
        n_actions = int(env_spaces(env_id)[1].n)
        speeds = {}
        for mode in ("sync", "async"):
            envs = gym.make_vec(env_id, num_envs=workers, vectorization_mode=mode)
            actions = np.random.default_rng(seed).integers(n_actions, size=(n, workers))
            envs.reset(seed=seed)
            start = time.perf_counter()
            for a in actions:
                envs.step(a)
            speeds[mode] = n * workers / (time.perf_counter() - start)
            envs.close()
        results.append(
            Comparison(
                f"{env_id} async x{workers}",
                f"sync x{workers}",
                f"async x{workers}",
                speeds["sync"],
                speeds["async"],
            )
        )
    return results


# ---------------------------------------------------------------------- IRL update vs floor
IRL_ENV = "BasisFruit-v1"


def _fruit_demonstrations(transitions: int, seed: int):
    """``transitions`` demonstrations of Fruit's test task by its default expert, written to
    and loaded from a temporary datasets root (as an agent gets them)."""
    import tempfile

    from basis_bench.demos import collect_episodes, load_demonstrations, write_dataset
    from basis_bench.experts import expert_description, load_expert

    episodes = collect_episodes(
        IRL_ENV,
        "test",
        load_expert(IRL_ENV, "test"),
        transitions=transitions,
        seed=seed,
        progress=False,
    )
    with tempfile.TemporaryDirectory() as root:
        dataset_id = write_dataset(
            episodes,
            env_id=IRL_ENV,
            task="test",
            expert=expert_description(IRL_ENV),
            seed=seed,
            root=root,
        )
        return load_demonstrations(dataset_id, root=root, transitions=transitions)


def _action_net(agent):
    net = agent.net
    return (lambda b: net(b["obs"])), list(net.parameters()), agent.config.batch_size


def _iq_learn_net(agent):
    """IQ-Learn needs ``Q(s, .)`` and ``Q(s', .)``: with ``V(s')`` from ``Q`` itself (the
    default), one forward on the 2B rows ``[s; s']`` with the gradient through both; with a
    target network, ``Q(s, .)`` with gradient and ``Q~(s', .)`` without (the same network's
    cost)."""
    import torch

    net = agent.net

    def forward(b):
        if not agent.config.target_update_interval:
            return net(torch.cat([b["obs"], b["next_obs"]]))
        with torch.no_grad():
            net(b["next_obs"])
        return net(b["obs"])

    return forward, list(net.parameters()), agent.config.batch_size


def _iql_nets(agent):
    """IQL's four networks on ``s`` with gradient, and its two target networks (copies of
    ``Q`` and ``r``) on ``s'`` and ``s`` without."""
    import torch

    nets = agent.nets

    def forward(b):
        with torch.no_grad():
            nets["q"](b["next_obs"])
            nets["reward"](b["obs"])
        return [net(b["obs"]) for net in nets.values()]

    params = [p for net in nets.values() for p in net.parameters()]
    return forward, params, agent.config.batch_size


def _successor_features(agent):
    irl = agent._irl  # the fitted psi_e and w_e (BasisAgent.fit)
    psi_net, w_e, code = irl["psi"], irl["w"], irl["code"]

    def forward(b):
        obs = b["obs"]
        return (psi_net.psi(psi_net.trunk(obs), code.expand(len(obs), -1)) * w_e).sum(-1)

    params = [*psi_net.trunk.parameters(), *psi_net.psi_head.parameters(), w_e]
    return forward, params, agent.config.irl_batch_size


def _task_q_net(agent):
    net, code = agent._irl["net"], agent._irl["code"]  # BasisNoSFAgent.fit

    def forward(b):
        return net(b["obs"], code.expand(len(b["obs"]), -1))

    return forward, list(net.parameters()), agent.config.irl_batch_size


FLOOR_NETWORKS: Mapping[str, Callable] = MappingProxyType(
    {
        "basis": _successor_features,
        "basis-no-sf": _task_q_net,
        "basis-no-pretrain": _successor_features,
        "bc": _action_net,
        "iq-learn": _iq_learn_net,
        "iq-learn-offline": _iq_learn_net,
        "iql": _iql_nets,
        "mt-irl": _successor_features,
    }
)
"""Each built-in agent's network as its ``fit`` trains it: ``f(fitted agent) -> (forward(batch)
-> logits or a list of them, trained parameters, the fit's batch size)``; ``batch`` holds
``obs`` and ``next_obs`` (raw observations) of ``batch size`` demonstrations. ``forward`` runs
the network work the algorithm needs on them: IQ-Learn's ``Q`` on ``s`` and ``s'``
(:func:`_iq_learn_net`), IQL's target networks (:func:`_iql_nets`); the BASIS family's floors
are psi on ``s`` alone (their target's forward on ``s'`` is not counted: a floor faster than
the algorithm's minimum, a ratio lower than its true one)."""


def floor_steps_per_second(forward, parameters, batch, actions, steps: int) -> float:
    """Bare gradient steps per second: ``forward(batch)``, cross-entropy (an output of ``k``
    times the batch's rows against the actions repeated ``k`` times), backward, Adam, on one
    batch."""
    import torch
    import torch.nn.functional as F

    optimizer = torch.optim.Adam(parameters, lr=1e-6)
    start = time.perf_counter()
    for _ in range(steps):
        optimizer.zero_grad(set_to_none=True)
        out = forward(batch)
        outs = out if isinstance(out, list) else [out]
        sum(F.cross_entropy(o, actions.repeat(len(o) // len(actions))) for o in outs).backward()
        optimizer.step()
    return steps / (time.perf_counter() - start)


def fit_and_floor(
    agent_name: str, demos, steps: int, seed: int, floor, rounds: int = 2
) -> tuple[float, float]:
    """IRL gradient steps per second inside the agent's ``fit`` (the difference between the
    fastest fit of ``2 * steps`` and the fastest of ``steps``, so the fit's set-up is not
    counted) and the fastest ``floor(fitted agent)``, each measured after each fit, ``rounds``
    times (fits and floors interleaved: the fastest is the least disturbed by other processes).
    Pre-trained agents start from their untrained network (no pre-training budget): an update
    costs the same whatever the weights."""
    seconds, floors = {steps: [], 2 * steps: []}, []
    for _ in range(rounds):
        for n in seconds:
            agent, fit_s = _fitted_agent(agent_name, demos, n, seed)
            seconds[n].append(fit_s)
            floors.append(floor(agent))
    return steps / (min(seconds[2 * steps]) - min(seconds[steps])), max(floors)


def _fitted_agent(agent_name: str, demos, steps: int, seed: int):
    """``(agent, seconds of its fit)``: the agent pre-trained for one env step (its untrained
    network) and fitted for ``steps`` IRL gradient steps on ``demos``, with the harness's online
    budget for them (which iq-learn uses)."""
    from basis_bench.agents import make_agent
    from basis_bench.agents.basis import BasisConfig
    from basis_bench.agents.handles import make_irl_problem, make_pretraining_suite

    def source(task_index, transitions, trajectories):
        return demos  # mt-irl's pre-training demonstrations; no update is made with them

    agent = make_agent(agent_name, IRL_ENV, seed)
    agent.pretrain(make_pretraining_suite(IRL_ENV, 1, seed, demonstration_source=source))
    per_update = BasisConfig.for_env(IRL_ENV).env_steps_per_update
    problem = make_irl_problem(
        IRL_ENV, demos, env_steps=per_update * steps, gradient_steps=steps, seed=seed
    )
    start = time.perf_counter()
    agent.fit(problem)
    return agent, time.perf_counter() - start


@contextlib.contextmanager
def _torch_threads(n: int):
    """Torch on ``n`` threads inside the block (the harness's jobs run on one)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def irl_updates(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Each built-in agent's IRL gradient step inside its real ``fit`` on 10,000 Fruit
    demonstrations, against the floor: a bare forward, cross-entropy, backward and Adam step of
    the same network at the same batch size, on the inputs the algorithm runs it on
    (:data:`FLOOR_NETWORKS`: IQ-Learn's ``Q`` on ``s`` and ``s'``, 2x the batch's rows; IQL's
    four networks and its two targets without gradient). The floor's forward is the network's
    own on the raw observations, the grid encoding included; the fits of BASIS, IQ-Learn and
    IQL encode the demonstrations once (the same values) and skip it per step. Torch on one
    thread, as in the harness's jobs."""
    with _torch_threads(1):
        return _irl_updates(scale, seed)


def _irl_updates(scale: float, seed: int) -> list[Comparison]:
    import torch

    from basis_bench.agents.networks import observation_tensor

    demos = _fruit_demonstrations(max(1000, int(10_000 * scale)), seed)
    steps = max(20, int(100 * scale))
    results = []
    for name, network in FLOOR_NETWORKS.items():

        def floor(agent, network=network):
            forward, parameters, batch_size = network(agent)
            idx = np.random.default_rng(seed).integers(len(demos), size=batch_size)
            batch = {
                "obs": observation_tensor(np.asarray(demos.observations)[idx]),
                "next_obs": observation_tensor(np.asarray(demos.next_observations)[idx]),
            }
            actions = torch.as_tensor(np.asarray(demos.actions, dtype=np.int64)[idx])
            return floor_steps_per_second(forward, parameters, batch, actions, steps)

        fit_speed, floor_speed = fit_and_floor(name, demos, steps, seed, floor)
        results.append(
            Comparison(f"{name} IRL update", "bare step, same net", "fit", floor_speed, fit_speed)
        )
    return results


# ---------------------------------------------------------------------- experts
def _expert_steps_per_second(env_id: str, policy, steps: int, seed: int) -> float:
    """Env steps per second of ``policy`` acting in ``env_id``'s test task (the expert's own
    cost included), reset with ``start_episode`` at each episode's end."""
    env = gym.make(env_id, task="test")
    rng = np.random.default_rng(seed)
    episode = 0
    obs, _ = env.reset(seed=seed)
    start_episode = getattr(policy, "start_episode", lambda env: None)
    start_episode(env)
    start = time.perf_counter()
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy.act(obs, rng))
        if terminated or truncated:
            episode += 1
            obs, _ = env.reset(seed=seed + episode)
            start_episode(env)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


EXPERT_STEPS: Mapping[str, int] = MappingProxyType(
    {"BasisFruit-v1": 2000, "BasisHighway-v0": 60, "BasisRoundabout-v0": 60}
)
"""Env steps each expert is timed over (at ``--scale 1``)."""


def experts(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Each env's default expert, steps/s acting in its env: Fruit's planner against random
    actions, a driving expert's search tree against the reference search (the same actions);
    torch on one thread, as in the harness's jobs."""
    with _torch_threads(1):
        return _experts(scale, seed)


def _experts(scale: float, seed: int) -> list[Comparison]:
    from basis_bench.experts import load_expert
    from basis_bench.experts.policy import random_policy

    results = []
    for env_id in env_ids():
        if env_id not in EXPERT_STEPS:
            continue
        n = max(10, int(EXPERT_STEPS[env_id] * scale))
        expert = load_expert(env_id, "test")
        search = getattr(expert.q_function, "__self__", None)
        if hasattr(search, "reference"):  # a driving expert: both searches, same seeds
            reference = load_expert(env_id, "test")
            reference.q_function.__self__.reference = True
            labels = ("reference search", "search tree")
        else:
            reference = random_policy(int(env_spaces(env_id)[1].n))
            labels = ("random actions", "expert")
        speeds = [  # reference, subject, reference, subject: the fastest of each
            _expert_steps_per_second(env_id, policy, n // 2, seed)
            for policy in (reference, expert, reference, expert)
        ]
        ref, sub = max(speeds[0::2]), max(speeds[1::2])
        results.append(Comparison(f"{env_id} expert", labels[0], labels[1], ref, sub))
    return results


DRIVING_LEARNER_STEPS = 20
"""Decisions each driving learner is timed over (at ``--scale 1``)."""


def reoptimise_driving(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Each driving env's re-optimising learner on the true reward, decisions per second in its
    test task: the search tree kept between decisions against the reference search (a tree of
    copies per decision; the same scores). Both plan every decision of one episode, interleaved
    decision by decision on the same state (the tree's action is taken), so a change of the
    machine's load hits both alike."""
    from basis_bench.envs import env_card
    from basis_bench.reoptimise import DrivingLearner, greedy_action

    results = []
    for env_id in env_ids():
        if env_card(env_id).network.trunk != "kinematics":
            continue
        n = max(4, int(DRIVING_LEARNER_STEPS * scale))
        learners = [DrivingLearner(env_id, None, reference=r) for r in (True, False)]
        env = gym.make(env_id, task="test")
        rng = np.random.default_rng(seed)
        elapsed, episode = [0.0, 0.0], 0
        obs, _ = env.reset(seed=seed)
        for learner in learners:
            learner.start_episode(env)
        for _ in range(n):
            for i, learner in enumerate(learners):
                start = time.perf_counter()
                plan = learner.plan(obs)
                elapsed[i] += time.perf_counter() - start
            obs, _, terminated, truncated, _ = env.step(greedy_action(*plan, rng))
            if terminated or truncated:
                episode += 1
                obs, _ = env.reset(seed=seed + episode)
                for learner in learners:
                    learner.start_episode(env)
        env.close()
        ref, sub = (n / t for t in elapsed)
        results.append(Comparison(f"{env_id} learner", "reference search", "search tree", ref, sub))
    return results


# ---------------------------------------------------------------------- evaluation
EVAL_EPISODES = 5
"""Evaluation episodes of each agent per timing (at ``--scale 1``): as many as quick's cells."""

EVAL_FIT_STEPS = 20
"""IRL gradient steps of the agents timed: acting costs the same whatever the weights."""


def evaluation(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Each built-in agent's evaluation on Fruit, in episodes per second: one episode after
    another (:func:`~basis_bench.rollouts.rollout`, as the paper profile evaluates) against the
    episodes stepped together (:func:`~basis_bench.rollouts.rollout_lockstep`, a sweep's
    ``eval_lockstep`` setting), on the same eval-stream seeds; the fastest of two interleaved
    rounds, torch on one thread. The agents are fitted for :data:`EVAL_FIT_STEPS` steps on 1,000
    expert demonstrations from their untrained networks."""
    with _torch_threads(1):
        return _evaluation(scale, seed)


def _evaluation(scale: float, seed: int) -> list[Comparison]:
    from basis_bench.agents.registry import AGENTS
    from basis_bench.harness.data import rollouts

    demos = _fruit_demonstrations(1000, seed)
    n = max(2, round(EVAL_EPISODES * scale))
    results = []
    for name in AGENTS:
        agent, _ = _fitted_agent(name, demos, EVAL_FIT_STEPS, seed)
        best = {False: 0.0, True: 0.0}
        for _ in range(2):
            for lockstep in best:
                start = time.perf_counter()
                rollouts(IRL_ENV, "test", agent, seed, n, lockstep=lockstep)
                best[lockstep] = max(best[lockstep], n / (time.perf_counter() - start))
        results.append(
            Comparison(
                f"{name} evaluation, {n} episodes (episodes/s)",
                "one at a time",
                "lockstep",
                best[False],
                best[True],
            )
        )
    return results


# ---------------------------------------------------------------------- re-optimisation
REOPTIMISE_ENV = "BasisFruit-v1"
REOPTIMISE_EPISODES = 4
"""Evaluation episodes each re-optimisation path is timed over (at ``--scale 1``)."""


def _smooth_reward(env_id: str, seed: int):
    """An agent-like learned reward: float32, the test task's true reward plus small smooth
    noise of ``(s, a)``, so the learner still picks fruit and its layouts change."""
    from basis_bench.metrics.true_reward import true_reward_function

    true = true_reward_function(env_id, "test")
    obs_size = int(np.prod(env_spaces(env_id)[0].shape))
    weights = np.random.default_rng(seed).normal(size=(obs_size, 4)).astype(np.float32)

    def reward(obs, actions, next_obs):
        x = np.asarray(obs, np.float32).reshape(len(actions), -1) / 10
        noise = np.tanh(x @ weights / 4)[np.arange(len(actions)), np.asarray(actions)]
        return (true(obs, actions, next_obs) + 0.05 * noise).astype(np.float32)

    return reward


def _reoptimise_episodes_per_second(env_id: str, learner, seeds) -> float:
    """Evaluation episodes per second of ``learner`` rolled out as a cell does
    (:func:`~basis_bench.rollouts.run_episodes` with ``share_env``)."""
    from basis_bench.rollouts import run_episodes

    start = time.perf_counter()
    episodes = list(run_episodes(env_id, "test", learner, seeds, share_env=True))
    return len(episodes) / (time.perf_counter() - start)


def reoptimise(scale: float = 1.0, seed: int = 0) -> list[Comparison]:
    """Fruit's re-optimising learner, evaluation episodes per second: re-planning every step
    (``cache_plans=False``, the old path) against the layout cache, on the same eval seeds,
    for the true reward and an agent-like one through :func:`memoised_reward` (as a cell
    plans). Both give the same actions (``tests/test_reoptimise.py``)."""
    from basis_bench.harness.data import REOPTIMISE_MEMO, memoised_reward
    from basis_bench.reoptimise import FruitLearner
    from basis_bench.rollouts import episode_seeds

    seeds = episode_seeds("eval", seed, max(1, round(REOPTIMISE_EPISODES * scale)))
    results = []
    for label, make_reward in (
        ("true reward", lambda: None),
        (
            "learned-like reward",
            lambda: memoised_reward(_smooth_reward(REOPTIMISE_ENV, seed), REOPTIMISE_MEMO),
        ),
    ):
        speeds = [
            _reoptimise_episodes_per_second(
                REOPTIMISE_ENV, FruitLearner(REOPTIMISE_ENV, make_reward(), cache_plans=c), seeds
            )
            for c in (False, True)
        ]
        results.append(
            Comparison(
                f"{REOPTIMISE_ENV} re-optimise, {label} (episodes/s)",
                "re-plan every step",
                "layout cache",
                *speeds,
            )
        )
    return results


GROUPS = {
    "layer": layer_overhead,
    "batched": batched_fruit,
    "fast-highway": fast_highway,
    "async": async_driving,
    "irl-update": irl_updates,
    "evaluate": evaluation,
    "expert": experts,
    "reoptimise-driving": reoptimise_driving,
    "reoptimise": reoptimise,
}
"""The comparisons ``basis-bench perf`` runs, by name (``--only``)."""


def machine() -> dict:
    """What the numbers were measured on."""
    return {
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "python": platform.python_version(),
    }
