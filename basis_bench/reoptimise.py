"""Re-optimisation: one fixed learner per env that turns a reward function into a policy.

The paper's value difference is the sub-optimality of *a policy trained to optimise the inferred
reward*. :func:`reoptimised_policy` is that training, the same for every agent: give it an
agent's ``reward(obs, actions, next_obs)`` and it returns a policy that plans on that reward; its
true return on evaluation episodes, against the same learner given the env's true reward (the
learner's own ceiling), is the score.

* **Fruit** (``trunk == "grid"``): :class:`FruitLearner` re-plans every step by value iteration
  over the agent's poses ``(x, y, direction)`` on the current layout, the reward evaluated in one
  batch on every ``(pose, action)``; a layout's plan is kept, so only a pick-up (a new
  layout) costs a reward batch and a value iteration. The layout is taken as stationary (every
  picked fruit is replaced, as the env keeps 3 of each colour), so a plan goes on after a
  pick-up; with
  ``stationary=False`` a pick-up ends the plan, as in the expert's planner
  (:mod:`basis_bench.experts.fruit_planner`), whose Q-values that variant reproduces.
* **Driving** (``trunk == "kinematics"``): :class:`DrivingLearner` looks ahead in copies of the
  simulator: each first action, then each second action, then IDLE, ``DRIVING_DEPTH`` steps in
  all, scored by the reward on the observations the copies produce.

Each counts its ``reward_batches`` (a Fruit layout planned, a driving decision scored), which
a record's timing keeps beside the re-optimisation's CPU seconds.

Both act greedily, ties (within ``TIE_RTOL`` of the reward's spread) broken uniformly with the
episode's generator, so a constant reward gives the uniform random policy, and an affine
transform ``a * r + b`` (``a > 0``) of the reward gives the same actions.
"""

from __future__ import annotations

import copy
import itertools
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from basis_bench.envs import env_card
from basis_bench.envs.fruit import (
    AGENT_CELL,
    AGENT_COLOUR,
    DIRECTION_STEPS,
    EMPTY_CELL,
    FORWARD,
    FRUIT_CELL,
    PICKUP,
    TURN_LEFT,
    TURN_RIGHT,
)
from basis_bench.experts.fruit_planner import PLANNER_GAMMA
from basis_bench.experts.search import SearchTree, static_objects
from basis_bench.metrics.reward import RewardFn
from basis_bench.metrics.true_reward import true_reward_function

__all__ = [
    "DrivingLearner",
    "FruitLearner",
    "RewardFn",
    "evaluate_reward",
    "greedy_action",
    "reoptimised_policy",
    "tie_tolerance",
]

TIE_RTOL = 1e-6
"""Q-values within ``TIE_RTOL * spread`` of the best tie, ``spread = max |r - median(r)|`` over
the rewards a decision evaluated."""

CONSTANT_RTOL = 1e-6
"""A reward whose spread is at most ``CONSTANT_RTOL * max |r|`` (float32 noise) is constant:
every action ties."""

DRIVING_GAMMA = 0.9
"""The driving lookahead's discount (the driving experts' and agents')."""
DRIVING_DEPTH = 5
"""Steps each driving rollout looks ahead (decisions at 1 Hz: 5 s)."""
DRIVING_BRANCH = 2
"""Leading steps over which the driving lookahead tries every action (then IDLE).

Branch and depth were picked by the true-reward ceiling on ``train/0`` (10 eval episodes,
greedy): on Highway, branch 1 with depth 3, 5, 8 returns 23.1, 23.1, 23.0, branch 2 with depth
3, 4, 5 returns 23.6, 23.5, 24.5, against the expert's 24.0; on the Roundabout every setting
returns 12.5-12.6 (expert 12.1), so both envs use branch 2, depth 5."""
IDLE = 1
"""The driving envs' IDLE action, the rollouts' continuation."""


def reoptimised_policy(
    env_id: str, reward_fn: RewardFn | None = None, *, true_reward: bool = False
):
    """The env's learner, planning on ``reward_fn`` (or on the env's true reward).

    Arguments:
        env_id: a basis-bench env id; its card's ``network.trunk`` picks the learner.
        reward_fn: ``reward_fn(obs, actions, next_obs) -> (N,)`` on plain observations.
        true_reward: plan on the true reward of the episode's env (the learner's ceiling);
            ``reward_fn=None`` means the same.

    Returns:
        a policy with ``act(obs, rng) -> int`` and ``start_episode(env)``, which must be called
        after each reset (:func:`~basis_bench.demos.collect_episodes` does).
    """
    learners = {"grid": FruitLearner, "kinematics": DrivingLearner}
    trunk = env_card(env_id).network.trunk
    if trunk not in learners:
        raise ValueError(f"no re-optimising learner for {env_id} (trunk {trunk!r})")
    return learners[trunk](env_id, None if true_reward else reward_fn)


# ---------------------------------------------------------------------- rewards and acting
def evaluate_reward(reward_fn: RewardFn, obs, actions, next_obs) -> np.ndarray:
    """``reward_fn`` on one batch, as float64 ``(N,)``, checked."""
    rewards = np.asarray(reward_fn(obs, actions, next_obs), dtype=np.float64).reshape(-1)
    if len(rewards) != len(actions):
        raise ValueError(f"reward_fn returned {len(rewards)} values for {len(actions)} transitions")
    if not np.all(np.isfinite(rewards)):
        raise ValueError("reward_fn returned a non-finite reward")
    return rewards


def tie_tolerance(rewards: np.ndarray, median: float | None = None) -> float:
    """How close to the best a Q-value must be to tie, for Q-values planned on ``rewards``:
    ``TIE_RTOL`` of their spread, or ``inf`` (all tie) for a constant reward. ``median``: the
    rewards' median where the caller has it already."""
    rewards = np.asarray(rewards, dtype=np.float64)
    median = np.median(rewards) if median is None else median
    spread = float(np.max(np.abs(rewards - median)))
    if spread <= CONSTANT_RTOL * float(np.max(np.abs(rewards))):
        return np.inf
    return TIE_RTOL * spread


def greedy_action(q: np.ndarray, tolerance: float, rng: np.random.Generator) -> int:
    """An action of highest ``q`` (within ``tolerance``), uniformly among ties. One draw from
    ``rng`` per call, so policies that tie the same way draw the same actions."""
    best = np.flatnonzero(q >= np.max(q) - tolerance)
    return int(best[rng.integers(len(best))])


# ---------------------------------------------------------------------- Fruit
PLAN_CACHE = 4
"""Layouts whose plans a :class:`FruitLearner` keeps (the current one and a few before it)."""


@dataclass(frozen=True, eq=False)
class _LayoutPlan:
    """What value iteration on one layout gives, for every pose: the rewards ``(P, 4)`` of the
    reward it was planned on, successors, pose index, median shift, ``V`` and tie tolerance;
    ``after[(x, y)]``: ``(V, pose index)`` of the layout without the fruit at ``(x, y)``
    (``stationary=False`` only)."""

    reward_fn: RewardFn
    rewards: np.ndarray
    successors: np.ndarray
    pose_index: np.ndarray
    shift: float
    value: np.ndarray
    tolerance: float
    after: dict


class FruitLearner:
    """Value iteration over the agent's poses on the current Fruit layout, each step.

    For every free cell and direction (a pose) and every action, the observation is the layout
    with the agent on that pose, and the next observation follows by the deterministic move or
    turn (walls and fruits block); a pick-up with a fruit in front removes it from the next
    observation. The reward of all these transitions is one batch.
    ``Q(s, a) = r(s, a, s') + gamma V(s')``, ``V = max_a Q``, on rewards shifted by their median
    ``m``, so a shift of the reward changes no action (``Q`` is reported as
    ``Q + m / (1 - gamma)``; ``m = 0`` for the true reward).

    **Stationary layout** (the default): after a pick-up the plan goes on from the same pose on
    the same layout (the fruit is replaced, as the env keeps 3 of each colour; where it respawns
    is random and ignored). With ``stationary=False`` a pick-up ends the plan (``V = 0`` after
    it), as in the expert planner, and picking the fruit in front of the agent itself is valued
    with the plan of the layout without it. Ending the plan at a pick-up makes the learner give
    up fruit for any loop of positive reward noise (every step after a pick-up is lost), so it
    cannot optimise a learned reward; chosen on the ``val`` task (docs/decisions.md).

    The plan of a layout depends on nothing else (the reward is a deterministic function of
    its inputs, as the agent protocol says), so it is computed once per layout and reward
    and kept (``cache_plans``).

    Arguments:
        env_id: the env (for its true reward).
        reward_fn: the reward planned on; ``None``: the true reward of the episode's task.
        gamma: the planning discount, the expert planner's.
        stationary: plan on a stationary layout (see above).
        cache_plans: keep each layout's plan (rewards, successors, ``V``) for the next steps;
            the layout changes only at a pick-up, so most steps only read ``Q`` at the
            agent's pose. ``False`` re-plans every step (the reference the cache is tested and
            timed against; the same Q-values and actions, bit for bit).
    """

    n_actions = 4

    def __init__(
        self,
        env_id: str,
        reward_fn: RewardFn | None,
        gamma: float = PLANNER_GAMMA,
        stationary: bool = True,
        cache_plans: bool = True,
    ):
        self.env_id, self.gamma, self.stationary = env_id, gamma, stationary
        self.true_reward = reward_fn is None
        self.reward_fn = reward_fn
        self.cache_plans = cache_plans
        self._plans: OrderedDict[tuple, _LayoutPlan] = OrderedDict()
        self.reward_batches = 0  # the batches of transitions whose reward it planned on

    def start_episode(self, env) -> None:
        """Read the episode's task, for the true reward."""
        if self.true_reward:
            self.reward_fn = true_reward_function(self.env_id, env.unwrapped.task)

    def act(self, obs, rng: np.random.Generator) -> int:
        q, tolerance = self.plan(obs)
        return greedy_action(q, tolerance, rng)

    __call__ = act

    def q_values(self, obs) -> np.ndarray:
        return self.plan(obs)[0]

    def plan(self, obs) -> tuple[np.ndarray, float]:
        """``(Q(s, .), tie tolerance)`` of the observed grid ``(W, H, 3)``."""
        if self.reward_fn is None:
            raise RuntimeError("planning on the true reward: call start_episode(env) first")
        grid = np.asarray(obs)
        (x,), (y,) = np.nonzero(grid[..., 0] == AGENT_CELL)
        direction = int(grid[x, y, 2])
        layout = grid.copy()
        layout[x, y] = (EMPTY_CELL, 0, 0)
        plan = self._layout_plan(layout)
        root = plan.pose_index[x, y, direction]
        successors = plan.successors[root]
        following = np.where(successors >= 0, plan.value[successors], 0.0)
        q = plan.rewards[root] - plan.shift + self.gamma * following
        fx, fy = np.array([x, y]) + DIRECTION_STEPS[direction]
        if not self.stationary and grid[fx, fy, 0] == FRUIT_CELL:  # the layout without it
            after = plan.after.get((int(fx), int(fy)))
            if after is None:
                layout[fx, fy] = (EMPTY_CELL, 0, 0)
                after_rewards, after_successors, after_index = self._transitions(layout)
                value = self._value_iteration(after_rewards - plan.shift, after_successors)
                after = (value, after_index)
                if self.cache_plans:
                    plan.after[(int(fx), int(fy))] = after
            value, after_index = after
            q[PICKUP] += self.gamma * value[after_index[x, y, direction]]
        return q + plan.shift / (1 - self.gamma), plan.tolerance

    def _layout_plan(self, layout: np.ndarray) -> _LayoutPlan:
        """The plan of ``layout`` (no agent on it), from the cache when this reward, discount
        and model have planned it before (the last ``PLAN_CACHE`` layouts). A plan is a
        function of these alone, so a step that picks no fruit only reads it."""
        key = (layout.dtype.str, layout.shape, layout.tobytes(), self.gamma, self.stationary)
        plan = self._plans.get(key) if self.cache_plans else None
        if plan is not None and plan.reward_fn is self.reward_fn:
            self._plans.move_to_end(key)
            return plan
        rewards, successors, pose_index = self._transitions(layout)
        shift = float(np.median(rewards))
        plan = _LayoutPlan(
            reward_fn=self.reward_fn,
            rewards=rewards,
            successors=successors,
            pose_index=pose_index,
            shift=shift,
            value=self._value_iteration(rewards - shift, successors),
            tolerance=tie_tolerance(rewards, shift),
            after={},
        )
        if self.cache_plans:
            self._plans[key] = plan
            self._plans.move_to_end(key)
            while len(self._plans) > PLAN_CACHE:
                self._plans.popitem(last=False)
        return plan

    def _transitions(self, layout: np.ndarray):
        """Rewards ``(P, 4)`` of every pose and action on ``layout`` (no agent on it), the
        successor pose of each (``-1``: a pick-up that ends the plan) and the pose index
        ``[x, y, direction]`` (``-1`` off the free cells)."""
        xs, ys = np.nonzero(layout[..., 0] == EMPTY_CELL)
        n = len(xs)
        pose_index = np.full((*layout.shape[:2], 4), -1)
        pose_x, pose_y, pose_d = np.repeat(xs, 4), np.repeat(ys, 4), np.tile(np.arange(4), n)
        pose_index[pose_x, pose_y, pose_d] = np.arange(4 * n)
        obs = np.repeat(layout[None], 4 * n, axis=0)
        obs[np.arange(4 * n), pose_x, pose_y] = np.stack(
            [np.full(4 * n, AGENT_CELL), np.full(4 * n, AGENT_COLOUR), pose_d], axis=1
        )
        front_x = pose_x + DIRECTION_STEPS[pose_d, 0]
        front_y = pose_y + DIRECTION_STEPS[pose_d, 1]
        front = layout[front_x, front_y, 0]
        here = np.arange(4 * n)
        successors = np.empty((4 * n, self.n_actions), dtype=np.int64)
        successors[:, TURN_LEFT] = pose_index[pose_x, pose_y, (pose_d - 1) % 4]
        successors[:, TURN_RIGHT] = pose_index[pose_x, pose_y, (pose_d + 1) % 4]
        successors[:, FORWARD] = np.where(
            front == EMPTY_CELL, pose_index[front_x, front_y, pose_d], here
        )
        picks = front == FRUIT_CELL
        successors[:, PICKUP] = here if self.stationary else np.where(picks, -1, here)
        next_obs = obs[np.where(successors >= 0, successors, here[:, None])]  # (P, 4, W, H, 3)
        next_obs[picks, PICKUP, front_x[picks], front_y[picks]] = (EMPTY_CELL, 0, 0)
        actions = np.tile(np.arange(self.n_actions), 4 * n)
        self.reward_batches += 1
        rewards = evaluate_reward(
            self.reward_fn,
            np.repeat(obs, self.n_actions, axis=0),
            actions,
            next_obs.reshape(-1, *layout.shape),
        ).reshape(4 * n, self.n_actions)
        return rewards, successors, pose_index

    def _value_iteration(self, rewards: np.ndarray, successors: np.ndarray) -> np.ndarray:
        """``V`` of every pose; converged to 1e-12 of the rewards' largest magnitude.

        The sweep ``V <- max_a r + gamma V(s')`` (``V(s') = 0`` after a plan's end) runs about
        120 times on a few hundred numbers, so numpy's per-call overhead is most of its cost:
        a plan's end reads a zero kept past the last pose (no ``np.where``) and the reductions
        are the ufuncs' own (``np.max`` is a slow wrapper of them). The operations and their
        order are unchanged, so ``V`` is the same to the bit."""
        n = len(rewards)
        index = np.where(successors < 0, n, successors)
        value = np.zeros(n + 1)  # value[n]: the zero after a plan's end
        threshold = 1e-12 * float(np.max(np.abs(rewards)))
        while True:
            new = np.maximum.reduce(rewards + self.gamma * value[index], axis=1)
            if np.abs(new - value[:n]).max() <= threshold:
                return new
            value[:n] = new


# ---------------------------------------------------------------------- driving
class DrivingLearner:
    """Lookahead search in copies of the episode's simulator, scored by the reward.

    For every sequence of ``branch`` leading actions, a deep copy of the env steps them and then
    IDLE, ``depth`` steps in all (fewer at the episode's end); the rollout scores
    ``sum_k gamma^k r_k`` with ``r_k = reward_fn(o_k, a_k, o_{k+1})`` on the observations the copy
    produces (all rollouts' transitions in one batch), or the copy's own reward for the true
    reward. The score of a first action is its best rollout. In the crashed, absorbing state
    (all-zero observation) no action matters and one is drawn uniformly.

    The rollouts run over a :class:`~basis_bench.experts.search.SearchTree` kept through the
    episode, as the driving expert's: each state is simulated once (the prefix ``a`` of the
    rollouts ``(a, b, ...)`` once over ``b``), the subtree below the action the env took is the
    next decision's tree (its nodes down to depth ``branch`` keep a simulator, so they branch
    without being simulated again), siblings in the same simulation state (an action without
    effect) share their subtree, and the copies share the road network. The observations,
    actions and rewards of the rollouts, hence the scores, are the straightforward search's
    (``reference=True``: a tree of copies rebuilt at every decision), bit for bit.

    Arguments:
        env_id: the env.
        reward_fn: the reward planned on; ``None``: the copies' true reward.
        depth, branch, gamma: the search (see the module constants).
        reference: plan with the straightforward search instead (for the tests and
            ``basis-bench perf --only reoptimise-driving``).
    """

    def __init__(
        self,
        env_id: str,
        reward_fn: RewardFn | None,
        depth: int = DRIVING_DEPTH,
        branch: int = DRIVING_BRANCH,
        gamma: float = DRIVING_GAMMA,
        continuation: int = IDLE,
        reference: bool = False,
    ):
        self.env_id, self.reward_fn = env_id, reward_fn
        self.depth, self.branch, self.gamma = depth, branch, gamma
        self.continuation = continuation
        self.reference = reference
        self.env = None
        self.tree = None
        self.reward_batches = 0  # the decisions whose rollouts it scored (one batch each)

    def start_episode(self, env) -> None:
        """Plan in copies of ``env``, which has just been reset, until the next episode."""
        self.env = env.unwrapped
        self.tree = None  # a new episode: a new tree (made at the first decision)

    def __getstate__(self) -> dict:
        # The tree's simulators are not sent along; a worker's tree starts at its decision.
        return {**self.__dict__, "tree": None}

    def act(self, obs, rng: np.random.Generator) -> int:
        q, tolerance = self.plan(obs)
        return greedy_action(q, tolerance, rng)

    __call__ = act

    def plan(self, obs) -> tuple[np.ndarray, float]:
        """``(score of each first action, tie tolerance)``."""
        if self.env is None:
            raise RuntimeError("the learner plans in the episode's env: call start_episode(env)")
        n, obs = self.env.action_space.n, np.asarray(obs)
        if not np.any(obs):  # crashed: the absorbing state, where no action matters
            return np.zeros(n), np.inf
        # The tree recognises states by highway-env's road (fingerprint); another simulator
        # (the tests' toy env) gets the straightforward search, whose scores are the same.
        tree = not self.reference and hasattr(self.env, "road")
        rollouts = self._tree_rollouts if tree else self._reference_rollouts
        observations, actions, rewards = rollouts(obs)
        self.reward_batches += 1
        if self.reward_fn is not None:
            rewards = evaluate_reward(
                self.reward_fn,
                observations[:, :-1].reshape(-1, *obs.shape),
                actions.reshape(-1),
                observations[:, 1:].reshape(-1, *obs.shape),
            ).reshape(actions.shape)
        scores = rewards @ self.gamma ** np.arange(rewards.shape[1])
        return scores.reshape(n, -1).max(axis=1), tie_tolerance(rewards)

    def _choices(self, step: int) -> tuple[int, ...]:
        """The actions the search tries at ``step`` of its rollouts."""
        if step < self.branch:
            return tuple(range(self.env.action_space.n))
        return (self.continuation,)

    def _tree_rollouts(self, obs: np.ndarray):
        """What :meth:`_reference_rollouts` returns, from the search tree kept between
        decisions: every sequence of ``branch`` leading actions (first action major), then the
        continuation, ``depth`` steps or to the episode's end."""
        if self.tree is None:
            statics = static_objects(self.env)
            self.tree = SearchTree(
                lambda sim: copy.deepcopy(sim, dict(statics)),
                continuation=lambda node: self.continuation,
                keep_depth=self.branch,
            )
        self.tree.move_to(self.env)
        tail = (self.continuation,) * (self.depth - self.branch)
        observations, actions, rewards, seen = [], [], [], set()
        for first in itertools.product(range(self.env.action_space.n), repeat=self.branch):
            path = self.tree.rollout(first, self.depth)
            taken = (*first, *tail)[: len(path)]
            if taken in seen:  # the episode ends within the leading actions: fewer rollouts
                continue
            seen.add(taken)
            observations.append([obs, *(node.obs for node in path)])
            actions.append(taken)
            rewards.append([node.reward for node in path])
        return np.asarray(observations), np.asarray(actions), np.asarray(rewards, dtype=float)

    def _reference_rollouts(self, obs: np.ndarray):
        """Observations ``(R, L + 1, ...)`` from ``obs`` (the env's now), actions ``(R, L)`` and
        true rewards ``(R, L)`` of every rollout, first action major: a tree of copies of the
        env, each shared prefix stepped once, rebuilt at every decision."""
        leaves = [(copy.deepcopy(self.env), [obs], [], [])]
        for step in range(self.depth):
            grown = []
            for sim, observations, actions, rewards in leaves:
                choices = self._choices(step)
                for i, action in enumerate(choices):
                    child = sim if i == len(choices) - 1 else copy.deepcopy(sim)
                    next_obs, reward, terminated, truncated, _ = child.step(action)
                    grown.append(
                        (child, [*observations, next_obs], [*actions, action], [*rewards, reward])
                    )
            leaves = grown
            if terminated or truncated:  # the episode's end, the same step for every rollout
                break
        _, observations, actions, rewards = zip(*leaves)
        return np.asarray(observations), np.asarray(actions), np.asarray(rewards, dtype=float)
