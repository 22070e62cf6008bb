"""``bc``: behavioural cloning, the cross-entropy of the demonstrated actions.

The policy is ``softmax(f(s))`` (sampled, or its argmax with ``act_greedy``, as BASIS's
config chooses) with ``f`` the paper's trunk and head of the env with ``|A|``
outputs (:class:`~basis_bench.agents.networks.ActionNet`), trained on the
demonstrations only: no pre-training, no environment steps. It has no reward model
(``has_reward = False``, ``reward`` returns ``None``), so reward metrics are *not applicable* to
it: the harness reports them as missing, never as zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from basis_bench.agents.baselines.losses import bc_loss
from basis_bench.agents.basis import BasisConfig
from basis_bench.agents.common import (
    ActsInBatches,
    Generators,
    NoPretraining,
    act_from_values,
    batched,
    build_action_nets,
    check_problem,
    resolve_gradient_steps,
)
from basis_bench.agents.protocol import Agent, AgentConfig, IRLProblem
from basis_bench.agents.training import DemoArrays, fit_updates, gradient_step

__all__ = ["BCAgent", "BCConfig"]


@dataclass(frozen=True)
class BCConfig(AgentConfig):
    """Behavioural-cloning hyperparameters (:meth:`for_env` gives an env's defaults).

    Every default but the learning rate is BASIS's IRL phase
    (:class:`~basis_bench.agents.basis.BasisConfig`, whose BC loss this is), so BC and BASIS
    differ in what BASIS adds: pre-training and ITD. The paper gives none for BC ("the same
    hyperparameters as BASIS when applicable"). The learning rate is BC's own, chosen on the
    ``val`` task: BC's logits are at temperature 1 where BASIS divides its by 0.02, so at
    BASIS's rate BC's logits move far slower per step (``docs/decisions.md``).
    """

    fruit_encoding: str = BasisConfig.fruit_encoding  # BASIS: the same trunk input
    fruit_view: int = BasisConfig.fruit_view  # BASIS
    gradient_steps: int = BasisConfig.irl_gradient_steps  # BASIS irl_gradient_steps
    batch_size: int = BasisConfig.irl_batch_size  # BASIS irl_batch_size
    learning_rate: float = 3e-3  # Adam; chosen on val of 3e-4, 3e-3, 3e-2 (BASIS's is 3e-4)
    max_grad_norm: float = BasisConfig.max_grad_norm  # BASIS
    act_greedy: bool = BasisConfig.act_greedy  # BASIS's: False samples softmax(logits)

    DEFAULTS_KEY: ClassVar[str] = "bc"  # per-env defaults: the env cards' agent_defaults


class BCAgent(NoPretraining, ActsInBatches, Agent):
    """Behavioural cloning (see the module docstring). Registered as ``bc``."""

    name: ClassVar[str] = "bc"
    has_reward: ClassVar[bool] = False
    config_class: ClassVar[type] = BCConfig

    def __init__(self, env_id: str, seed: int, config=None):
        super().__init__(env_id, seed, config)
        self.net: nn.Module | None = None
        self.fit_log: list[dict] = []

    def fit(self, problem: IRLProblem) -> None:
        cfg = self.config
        check_problem(self, problem)
        demos = DemoArrays.from_demonstrations(problem.demonstrations)
        (net,) = build_action_nets(self, 1)
        net.train()
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
        steps = resolve_gradient_steps(problem, cfg.gradient_steps)
        rng = np.random.default_rng([self.seed, 3])
        self.net, self.fit_log = net, []
        with fit_updates(
            problem,
            self.fit_log,
            steps,
            description=f"{self.name} fit",
            heldout_loss=lambda held: bc_loss(net(held.obs), held.actions),
            state=[net],
        ) as loop:
            for _ in loop:
                b = demos.sample(rng, cfg.batch_size)
                logits = net(b["obs"])
                loss = bc_loss(logits, b["actions"])
                gradient_step(optimizer, loss, net.parameters(), cfg.max_grad_norm)
                accuracy = (logits.argmax(1) == b["actions"]).float().mean()
                loop.record({"bc_loss": loss.item(), "accuracy": accuracy.item()})
        net.eval()

    def logits(self, obs) -> np.ndarray:
        """The policy's logits for a batch of plain observations, ``(N, |A|)``."""
        if self.net is None:
            raise RuntimeError(f"{self.name}: call fit(problem) first")
        return batched(self.net, obs)

    def act_batch(self, obs, rng: Generators) -> np.ndarray:
        return act_from_values(self.logits(obs), self.config.act_greedy, 1.0, rng)

    def reward(self, obs, actions, next_obs) -> None:
        """``None``: behavioural cloning infers no reward."""
        return None
