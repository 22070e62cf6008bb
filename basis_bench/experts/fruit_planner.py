"""A planning expert for BasisFruit-v1 that reads the fully observed grid.

For each colour with a non-zero weight, a backward breadth-first search over the agent's
(x, y, direction) states gives the number of actions to the next pickup of that colour. The value
of a state is the best discounted weight on offer, ``V(s) = max_c w_c * gamma**(d_c(s) - 1)``,
and ``Q(s, a) = r(s, a) + gamma * V(s')`` for the deterministic successor ``s'`` (a respawn is
random and ignored; a picked fruit frees its cell). The expert acts greedily on Q, or samples
``softmax(Q / temperature)`` (see :mod:`basis_bench.experts.policy`).

The planner looks one fruit ahead, so it is strong but not optimal over a whole episode. Its
discount prices time rather than modelling the episode (which is undiscounted, 256 steps long): it
prefers a fruit of weight ``w_o`` to one of weight ``w_r > w_o`` that is ``k`` steps nearer when
``k > ln(w_r / w_o) / ln(1 / gamma)``. With ``gamma = 0.8`` that is close to the break-even
``k = (w_r - w_o) / (0.2 w_r)`` of a collector picking 0.2 fruits per step (as the single-colour
experts do): 2.8 against 2.3 steps on the test task (red 0.65, orange 0.35). With 0.95 it is 12
steps: planned so, the experts for red/orange 0.8/0.2, 0.7/0.3 and 0.6/0.4 all scored no better
than the red-only expert on their own rewards.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from basis_bench.envs.fruit import (
    AGENT_CELL,
    DIRECTION_STEPS,
    EMPTY_CELL,
    FORWARD,
    FRUIT_CELL,
    FRUIT_COLOUR_INDEX,
    FRUIT_COLOURS,
    PICKUP,
    TURN_LEFT,
    TURN_RIGHT,
)
from basis_bench.tasks import Task

DIRECTIONS = tuple(tuple(int(v) for v in step) for step in DIRECTION_STEPS)
UNREACHABLE = 10**6

PLANNER_GAMMA = 0.8
"""The planner's discount (see the module docstring for why 0.8)."""


class FruitPlanner:
    """Q-values of the Fruit-Picking grid for one task, by shortest-path planning.

    Arguments:
        task: the task whose weights the planner maximises.
        gamma: the planning discount.
    """

    n_actions = 4

    def __init__(self, task: Task, gamma: float = PLANNER_GAMMA):
        self.weights = np.array([task.weights[c] for c in FRUIT_COLOURS])
        self.gamma = gamma

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """``Q(s, a)`` for the 4 actions of the observed grid ``(8, 8, 3)``."""
        grid = np.asarray(obs)
        (x,), (y,) = np.nonzero(grid[..., 0] == AGENT_CELL)
        direction = int(grid[x, y, 2])
        fruit = self._fruit_colours(grid)
        value = self._value_table(fruit)
        q = np.empty(self.n_actions)
        q[TURN_LEFT] = self.gamma * value[x, y, (direction - 1) % 4]
        q[TURN_RIGHT] = self.gamma * value[x, y, (direction + 1) % 4]
        dx, dy = DIRECTIONS[direction]
        fx, fy = x + dx, y + dy
        blocked = grid[fx, fy, 0] != EMPTY_CELL
        q[FORWARD] = (
            self.gamma * value[x, y, direction]
            if blocked
            else self.gamma * value[fx, fy, direction]
        )
        if fruit[fx, fy] >= 0:
            after = fruit.copy()
            after[fx, fy] = -1
            q[PICKUP] = (
                self.weights[fruit[fx, fy]] + self.gamma * self._value_table(after)[x, y, direction]
            )
        else:
            q[PICKUP] = self.gamma * value[x, y, direction]
        return q

    @staticmethod
    def _fruit_colours(grid: np.ndarray) -> np.ndarray:
        """Colour index (into FRUIT_COLOURS) of the fruit on each cell, -1 where there is none."""
        colours = np.full(grid.shape[:2], -1)
        for i, colour in enumerate(FRUIT_COLOURS):
            colours[(grid[..., 0] == FRUIT_CELL) & (grid[..., 1] == FRUIT_COLOUR_INDEX[colour])] = i
        # Walls and fruits block; the agent's own cell is free.
        return colours

    def _value_table(self, fruit: np.ndarray) -> np.ndarray:
        """``V[x, y, dir]``: the best discounted weight reachable, over the non-zero colours."""
        width, height = fruit.shape
        free = np.zeros_like(fruit, dtype=bool)
        free[1:-1, 1:-1] = fruit[1:-1, 1:-1] < 0
        value = np.zeros((width, height, 4))
        for c, weight in enumerate(self.weights):
            if weight == 0 or not np.any(fruit == c):
                continue
            steps = self._steps_to_pickup(free, fruit == c)
            value = np.maximum(
                value, np.where(steps < UNREACHABLE, weight * self.gamma ** (steps - 1.0), 0)
            )
        return value

    @staticmethod
    def _steps_to_pickup(free: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Actions (pickup included) from each (x, y, dir) to picking a ``target`` fruit."""
        width, height = free.shape
        steps = np.full((width, height, 4), UNREACHABLE)
        queue: deque = deque()
        for x, y in zip(*np.nonzero(free)):
            for d, (dx, dy) in enumerate(DIRECTIONS):
                if target[x + dx, y + dy]:
                    steps[x, y, d] = 1
                    queue.append((x, y, d))
        while queue:  # backward search: which states lead here in one action?
            x, y, d = queue.popleft()
            n = steps[x, y, d] + 1
            dx, dy = DIRECTIONS[d]
            previous = [(x, y, (d + 1) % 4), (x, y, (d - 1) % 4)]  # turned left / right into d
            if free[x - dx, y - dy]:
                previous.append((x - dx, y - dy, d))  # moved forward into (x, y)
            for state in previous:
                if steps[state] > n:
                    steps[state] = n
                    queue.append(state)
        return steps


class PlannerFactory:
    """The expert factory of Fruit's card: a :class:`FruitPlanner` per task."""

    @staticmethod
    def q_function(env_id: str, task: Task, settings: dict):
        return FruitPlanner(task, **settings).q_values

    @staticmethod
    def identity(env_id: str, settings: dict) -> dict:
        return {
            "kind": "planner",
            "module": __name__,
            "gamma": settings.get("gamma", PLANNER_GAMMA),
        }


PLANNER = PlannerFactory()
