"""Expert policies over Q-values: greedy, or Boltzmann (softmax) with a stated temperature.

A Boltzmann expert, ``pi(a|s) = softmax(Q(s, .) / temperature)[a]``, is what maximum-entropy IRL
methods assume of a demonstrator; a greedy expert is the limit ``temperature -> 0``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class QPolicy:
    """Acts on ``q_function(obs) -> Q(s, .)``; greedy when ``temperature`` is None.

    Ties of the greedy policy go to the lowest action index, so it is deterministic.
    """

    def __init__(self, q_function: Callable[[np.ndarray], np.ndarray], temperature: float | None):
        if temperature is not None and not temperature > 0:
            raise ValueError(f"temperature must be positive or None (greedy), got {temperature}")
        self.q_function = q_function
        self.temperature = temperature

    @property
    def kind(self) -> str:
        return "greedy" if self.temperature is None else "boltzmann"

    def start_episode(self, env) -> None:
        """Pass the episode's env on to a Q-function that plans in it (see DrivingExpert)."""
        owner = getattr(self.q_function, "__self__", None)
        if hasattr(owner, "start_episode"):
            owner.start_episode(env)

    def action_probabilities(self, obs) -> np.ndarray:
        q = np.asarray(self.q_function(obs), dtype=np.float64)
        if self.temperature is None:
            probabilities = np.zeros_like(q)
            probabilities[int(np.argmax(q))] = 1.0
            return probabilities
        z = (q - q.max()) / self.temperature
        e = np.exp(z)
        return e / e.sum()

    def act(self, obs, rng: np.random.Generator) -> int:
        if self.temperature is None:
            return int(np.argmax(self.q_function(obs)))
        p = self.action_probabilities(obs)
        return int(rng.choice(len(p), p=p))

    __call__ = act


class RandomPolicy:
    """The uniform random policy, the floor of every score (picklable, for worker processes)."""

    kind = "random"

    def __init__(self, n_actions: int):
        self.n_actions = n_actions

    def act(self, obs, rng: np.random.Generator) -> int:
        return int(rng.integers(self.n_actions))

    __call__ = act


def random_policy(n_actions: int) -> RandomPolicy:
    """The uniform random policy over ``n_actions`` actions."""
    return RandomPolicy(n_actions)
