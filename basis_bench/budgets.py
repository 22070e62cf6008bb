"""What the harness gives an agent to spend on one env: env steps and gradient steps.

It sits below every other layer because env cards (:mod:`basis_bench.envs.card`) state each
env's default budgets and the agent protocol hands them to agents.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Budgets"]


@dataclass(frozen=True)
class Budgets:
    """What the harness gives every agent on one env.

    Attributes:
        pretrain_env_steps: environment steps of pre-training, over all tasks together.
        irl_env_steps: reward-free environment steps during ``fit`` (0: offline IRL).
        irl_gradient_steps: gradient steps during ``fit`` (``None``: the agent's default).
    """

    pretrain_env_steps: int
    irl_env_steps: int = 0
    irl_gradient_steps: int | None = None
