"""A complete third-party IRL agent in one file: tabular-feature max-ent IRL by logistic BC.

Run it through the harness from a checkout::

    basis-bench run --agent examples.my_agent:MyAgent --envs BasisFruit-v1 --demos 100 --seeds 1
    basis-bench run --agent examples/my_agent.py:MyAgent --profile smoke

What it does (deliberately small, so the file reads as a template, not as a method):

* ``pretrain``: nothing (``pretrained_state`` returns ``None``, so the harness caches nothing);
* ``fit``: a linear soft-Q model ``Q(s, .) = W x(s) + b`` on the flattened, standardised
  observation, trained by cross-entropy on the demonstrated actions (a Boltzmann expert's
  policy is ``softmax(Q)``), for ``problem.gradient_steps`` full-batch steps (the config's
  ``gradient_steps`` where the problem gives none; each ``optimizer.step()`` is one);
* ``reward``: the inverse soft Bellman residual ``r(s, a, s') = Q(s, a) - gamma V(s')`` with
  ``V = logsumexp Q``, as IQ-Learn recovers a reward from Q;
* ``act``: the greedy action of ``Q`` (``act_batch`` and ``act_each``, many rows in one
  forward pass: the optional batched forms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from basis_bench.agents import Agent, AgentConfig, IRLProblem


@dataclass(frozen=True)
class MyAgentConfig(AgentConfig):
    """Hyperparameters; ``ENV_DEFAULTS`` could override them per env."""

    learning_rate: float = 1e-2
    gradient_steps: int = 200
    gamma: float = 0.99


class MyAgent(Agent):
    name = "my-agent"
    has_reward = True
    config_class = MyAgentConfig

    def _x(self, obs) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(len(obs), -1))
        return (x - self.mean) / self.std

    def fit(self, problem: IRLProblem) -> None:
        demos = problem.demonstrations
        x = torch.as_tensor(np.asarray(demos.observations, dtype=np.float32)).reshape(
            len(demos), -1
        )
        self.mean, self.std = x.mean(0), x.std(0) + 1e-6
        actions = torch.tensor(demos.actions)  # a copy: demonstration arrays are read-only
        torch.manual_seed(self.seed)
        self.q = torch.nn.Linear(x.shape[1], demos.info.n_actions)
        optimizer = torch.optim.Adam(self.q.parameters(), lr=self.config.learning_rate)
        features = self._x(demos.observations)
        default = self.config.gradient_steps  # the problem's budget wins, 0 included
        steps = default if problem.gradient_steps is None else problem.gradient_steps
        for _ in range(steps):
            loss = F.cross_entropy(self.q(features), actions)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()

    def act(self, obs, rng: np.random.Generator) -> int:
        with torch.no_grad():
            return int(self.q(self._x(np.asarray(obs)[None])).argmax())

    def act_batch(self, obs, rng: np.random.Generator) -> np.ndarray:
        with torch.no_grad():
            return self.q(self._x(obs)).argmax(1).numpy().astype(np.int64)

    def act_each(self, obs, rngs) -> np.ndarray:
        return self.act_batch(obs, None)  # greedy: no row draws from its generator

    def reward(self, obs, actions, next_obs) -> np.ndarray:
        with torch.no_grad():
            q = self.q(self._x(obs)).gather(
                1, torch.tensor(np.asarray(actions, dtype=np.int64))[:, None]
            )
            v_next = torch.logsumexp(self.q(self._x(next_obs)), dim=1)
            return (q[:, 0] - self.config.gamma * v_next).numpy().astype(np.float64)
