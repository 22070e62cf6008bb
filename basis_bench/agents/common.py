"""What several agents share: env facts, argument checks, acting, and small tensor helpers.

The training machinery (replay, collectors, demonstration batches, progress bars and loss logs)
is in :mod:`basis_bench.agents.training`, the networks in :mod:`basis_bench.agents.networks`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence

import numpy as np
import torch

from basis_bench.agents.networks import ActionNet, observation_tensor
from basis_bench.agents.protocol import Agent, IRLProblem, PretrainingSuite
from basis_bench.envs import env_card, env_spaces

__all__ = [
    "ActsInBatches",
    "Generators",
    "NoPretraining",
    "act_from_values",
    "batched",
    "build_action_nets",
    "check_problem",
    "check_suite",
    "n_actions",
    "obs_spec",
    "resolve_gradient_steps",
    "sample_softmax",
    "seeded",
    "soft_value",
    "trunk_options",
]


# ====================================================================== env facts
def n_actions(env_id: str) -> int:
    """The number of discrete actions of ``env_id``."""
    return int(env_spaces(env_id)[1].n)


def obs_spec(env_id: str) -> tuple[tuple, np.dtype]:
    """``(shape, dtype)`` of one plain observation of ``env_id``."""
    space = env_spaces(env_id)[0]
    return space.shape, space.dtype


def trunk_options(env_id: str, config) -> dict:
    """The trunk keyword arguments a config asks for (only the grid trunk has options:
    ``fruit_encoding`` and ``fruit_view``)."""
    if env_card(env_id).network.trunk == "grid":
        return {"encoding": config.fruit_encoding, "view": config.fruit_view}
    return {}


# ====================================================================== networks
@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Run a block (network construction) under ``torch.manual_seed(seed)`` without touching
    the caller's global torch generator."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def build_action_nets(agent: Agent, count: int) -> list[ActionNet]:
    """``count`` independently initialised :class:`~basis_bench.agents.networks.ActionNet` of
    the agent's env and trunk options, built under ``seeded(agent.seed)`` (the same seed gives
    the same networks)."""
    options = trunk_options(agent.env_id, agent.config)
    with seeded(agent.seed):
        return [ActionNet(agent.env_id, n_actions(agent.env_id), options) for _ in range(count)]


def batched(fn: Callable[..., torch.Tensor], *arrays, size: int = 4096) -> np.ndarray:
    """``fn`` on chunks of ``size`` rows of the arrays (as tensors), without gradients,
    concatenated as a float64 numpy array (inference on any number of observations)."""
    n = len(arrays[0])
    out = []
    with torch.no_grad():
        for start in range(0, n, size):
            chunk = [observation_tensor(a[start : start + size]) for a in arrays]
            out.append(fn(*chunk).double().numpy())
    return np.concatenate(out) if out else np.zeros(0)


# ====================================================================== checks and budgets
def check_suite(agent: Agent, suite: PretrainingSuite) -> None:
    """Raise unless ``suite`` is of the agent's env and has a task."""
    if suite.env_id != agent.env_id:
        raise ValueError(f"{agent.name} was built for {agent.env_id}, not {suite.env_id}")
    if suite.num_tasks < 1:
        raise ValueError("a pre-training suite needs at least one task")


def check_problem(agent: Agent, problem: IRLProblem) -> None:
    """Raise unless ``problem`` is of the agent's env."""
    if problem.env_id != agent.env_id:
        raise ValueError(f"{agent.name} was built for {agent.env_id}, not {problem.env_id}")


def resolve_gradient_steps(problem: IRLProblem, default: int) -> int:
    """The problem's gradient-step budget, else the config's ``default``."""
    return default if problem.gradient_steps is None else int(problem.gradient_steps)


class NoPretraining:
    """The pre-training side of an agent that does not pre-train (mix in before the agent's
    base): nothing to do, nothing to cache, and a cache key that no config field changes."""

    def pretrain(self, suite: PretrainingSuite) -> None:
        """Nothing: this agent does not pre-train."""

    def pretrained_state(self) -> dict | None:
        return None

    def load_pretrained_state(self, state: dict) -> None:
        raise ValueError(f"{self.name} does not pre-train, so it has no state to load")

    def pretrain_key(self) -> dict:
        return {}


# ====================================================================== values and acting
def soft_value(q: torch.Tensor, temperature: float) -> torch.Tensor:
    """``alpha * logsumexp(Q / alpha)`` over the last axis (the soft-max of soft Q-learning)."""
    return temperature * torch.logsumexp(q / temperature, dim=-1)


Generators = np.random.Generator | Sequence[np.random.Generator]
"""One generator for a whole batch, or one per row (row ``i`` then draws from ``rng[i]`` alone,
as it would acting on its own)."""


def sample_softmax(logits: np.ndarray, rng: Generators) -> np.ndarray:
    """One sample of ``softmax(logits[i])`` per row, by inverting the CDF with one uniform
    draw per row (from ``rng``, or from ``rng[i]`` given one generator per row)."""
    z = logits - logits.max(1, keepdims=True)
    p = np.exp(z)
    p /= p.sum(1, keepdims=True)
    if isinstance(rng, np.random.Generator):
        u = rng.random((len(p), 1))
    else:
        if len(rng) != len(p):
            raise ValueError(f"{len(rng)} generators for {len(p)} rows; give one per row")
        u = np.concatenate([g.random((1, 1)) for g in rng])
    return np.minimum((p.cumsum(1) < u).sum(1), p.shape[1] - 1)


def act_from_values(
    values: np.ndarray, greedy: bool, temperature: float, rng: Generators
) -> np.ndarray:
    """``argmax`` of each row, or a sample of ``softmax(values / temperature)``."""
    if greedy:
        return values.argmax(1)
    return sample_softmax(values / temperature, rng)


class ActsInBatches:
    """``act`` and ``act_each`` of an agent (mix in before :class:`Agent`) from its
    ``act_batch(obs, rng)``, which takes one generator per row as well (as
    :func:`act_from_values` does)."""

    def act(self, obs, rng: np.random.Generator) -> int:
        return int(self.act_batch(np.asarray(obs)[None], rng)[0])

    def act_each(self, obs, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        return self.act_batch(obs, list(rngs))
