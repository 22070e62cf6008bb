"""The paper's two ablations of BASIS (Section 5, "Ablations").

``basis-no-sf`` (:class:`BasisNoSFAgent`), "no successor features (pre-train with DQN)":
multi-task Q-learning pre-training of ``Q(s, ., k)`` on the same trunk, then behavioural cloning
of the demonstrations on the logits ``Q(s, ., z) / T`` at IRL time. To change only the successor
features, everything else is BASIS's: the pre-training loop
(:class:`~basis_bench.agents.basis.MultiTaskPretraining`: exploration, replay, update rate,
logging), the same trunk and head shapes (the Q head outputs ``|A|`` values instead of
``d * |A|`` features), the same targets and, by default, the same soft Bellman target
(``soft_target=False`` gives the hard max of DQN), and the same choice of task code ``z`` for
IRL. What differs is the network (:class:`~basis_bench.agents.networks.QNet`), its update (the
Bellman error on ``Q`` alone: no reward loss, no ITD) and the IRL phase (BC alone). BC has no
reward model, so the reward this agent reports is the one its soft Q-function implies under the
maximum-entropy model that BC fits, ``r(s, a, s') = Q(s, a) - gamma * T * logsumexp(Q(s', .) /
T)`` (inverse soft Bellman), which is what IQ-Learn reads off its Q-function too.

``basis-no-pretrain`` (:class:`BasisNoPretrainAgent`), "no pre-training (BC + successor
features)": BASIS's IRL phase from a randomly initialised network: ``psi_e`` and ``w_e`` random,
``phi`` random and, as in BASIS by default, fixed (so the reward is a random basis weighted by
``w_e``); ``irl_finetune_phi=True`` lets ITD train it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch.nn import functional as F

from basis_bench.agents.basis import (
    BasisAgent,
    BasisConfig,
    MultiTaskPretraining,
    SuccessorFeatureNet,
)
from basis_bench.agents.common import (
    ActsInBatches,
    Generators,
    NoPretraining,
    act_from_values,
    batched,
    check_problem,
    n_actions,
    resolve_gradient_steps,
    seeded,
    soft_value,
    trunk_options,
)
from basis_bench.agents.networks import QNet
from basis_bench.agents.protocol import Agent, AgentConfig, IRLProblem
from basis_bench.agents.training import DemoArrays, fit_updates, gradient_step, soft_update
from basis_bench.envs import task_space

__all__ = ["BasisNoPretrainAgent", "BasisNoSFAgent", "NoSFConfig", "QNet"]


@dataclass(frozen=True)
class NoSFConfig(AgentConfig):
    """``basis-no-sf`` hyperparameters: BASIS's (:class:`~basis_bench.agents.basis.BasisConfig`)
    wherever they apply, so that the ablation changes only the successor features, except the
    rates chosen for each agent on its own measurements (the IRL rate on Fruit's val, the
    pre-training rate on the driving cards: docs/decisions.md). The cards give its per-env
    defaults under its own key."""

    fruit_encoding: str = BasisConfig.fruit_encoding
    fruit_view: int = BasisConfig.fruit_view
    gamma: float = BasisConfig.gamma
    learning_rate: float = BasisConfig.learning_rate
    batch_size: int = BasisConfig.batch_size
    buffer_size: int = BasisConfig.buffer_size
    num_envs: int = BasisConfig.num_envs
    env_steps_per_update: int = BasisConfig.env_steps_per_update
    learning_starts: int = BasisConfig.learning_starts
    epsilon_start: float = BasisConfig.epsilon_start
    epsilon_end: float = BasisConfig.epsilon_end
    epsilon_fraction: float = BasisConfig.epsilon_fraction
    soft_temperature: float = BasisConfig.soft_temperature
    soft_target: bool = True  # False: DQN's hard max target
    target_tau: float = BasisConfig.target_tau
    max_grad_norm: float = BasisConfig.max_grad_norm
    irl_gradient_steps: int = BasisConfig.irl_gradient_steps
    irl_batch_size: int = BasisConfig.irl_batch_size
    irl_learning_rate: float = 3e-3  # chosen on val of 3e-4 .. 1e-2 (docs/decisions.md)
    irl_bc_temperature: float = BasisConfig.irl_bc_temperature
    irl_task_code: str = BasisConfig.irl_task_code
    act_greedy: bool = BasisConfig.act_greedy

    DEFAULTS_KEY: ClassVar[str] = "basis-no-sf"  # per-env defaults: the env cards' agent_defaults


class BasisNoSFAgent(MultiTaskPretraining, ActsInBatches, Agent):
    """Multi-task (soft) DQN pre-training, then BC (see the module docstring)."""

    name: ClassVar[str] = "basis-no-sf"
    has_reward: ClassVar[bool] = True
    config_class: ClassVar[type] = NoSFConfig

    def __init__(self, env_id: str, seed: int, config=None):
        super().__init__(env_id, seed, config)
        self.n_actions = n_actions(env_id)
        self.net: QNet | None = None
        self.pretrain_log: list[dict] = []
        self.fit_log: list[dict] = []
        self._irl: dict | None = None

    # ------------------------------------------------------------------ pre-training
    def _build(self, num_tasks: int) -> QNet:
        with seeded(self.seed):
            return QNet(
                self.env_id, self.n_actions, num_tasks, trunk_options(self.env_id, self.config)
            )

    def _pretrain_update(self, net, target, optimizer, buffer) -> dict[str, float]:
        """One step on the (soft) Bellman error of ``Q(s, a, k)``: BASIS's Q loss without the
        successor features."""
        cfg = self.config
        b = buffer.sample(cfg.batch_size)
        code = F.one_hot(b["tasks"], net.num_tasks).float()
        q = net(b["obs"], code)[torch.arange(len(b["actions"])), b["actions"]]
        with torch.no_grad():
            next_q = target(b["next_obs"], code)
            value = (
                soft_value(next_q, cfg.soft_temperature)
                if cfg.soft_target
                else next_q.max(1).values
            )
            y = b["rewards"] + cfg.gamma * (1.0 - b["terminated"]) * value
        loss = F.mse_loss(q, y)
        gradient_step(optimizer, loss, net.parameters(), cfg.max_grad_norm)
        soft_update(target, net, cfg.target_tau)
        return {"q_loss": loss.item()}

    # ------------------------------------------------------------------ IRL (BC)
    def fit(self, problem: IRLProblem) -> None:
        cfg = self.config
        check_problem(self, problem)
        demos = DemoArrays.from_demonstrations(problem.demonstrations)
        base = self._require_net()
        code = self._irl_task_code(base, demos)
        net = copy.deepcopy(base).train()
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.irl_learning_rate)
        steps = resolve_gradient_steps(problem, cfg.irl_gradient_steps)
        rng = np.random.default_rng([self.seed, 3])
        self._irl = {"net": net, "code": code}
        self.fit_log = []

        def bc(b: dict) -> tuple[torch.Tensor, torch.Tensor]:
            logits = net(b["obs"], code.expand(len(b["actions"]), -1)) / cfg.irl_bc_temperature
            return F.cross_entropy(logits, b["actions"]), logits

        with fit_updates(
            problem,
            self.fit_log,
            steps,
            description=f"{self.name} BC",
            heldout_loss=lambda held: bc(held.batch(np.arange(len(held))))[0],
            state=[net],
        ) as loop:
            for _ in loop:
                b = demos.sample(rng, cfg.irl_batch_size)
                loss, logits = bc(b)
                gradient_step(optimizer, loss, net.parameters(), cfg.max_grad_norm)
                accuracy = (logits.argmax(1) == b["actions"]).float().mean()
                loop.record({"bc_loss": loss.item(), "accuracy": accuracy.item()})
        net.eval()

    # ------------------------------------------------------------------ inference
    def q_values(self, obs) -> np.ndarray:
        """``Q(s, ., z)`` of the fitted network for a batch of plain observations."""
        if self._irl is None:
            raise RuntimeError(f"{self.name}: call fit(problem) first")
        net, code = self._irl["net"], self._irl["code"]
        return batched(lambda o: net(o, code.expand(len(o), -1)), obs)

    def act_batch(self, obs, rng: Generators) -> np.ndarray:
        return act_from_values(
            self.q_values(obs), self.config.act_greedy, self.config.irl_bc_temperature, rng
        )

    def reward(self, obs, actions, next_obs) -> np.ndarray:
        """``Q(s, a) - gamma * T * logsumexp(Q(s', .) / T)`` (see the module docstring)."""
        q = self.q_values(obs)
        next_v = self.config.irl_bc_temperature * _logsumexp(
            self.q_values(next_obs) / self.config.irl_bc_temperature
        )
        a = np.asarray(actions, dtype=np.int64)
        return q[np.arange(len(a)), a] - self.config.gamma * next_v


@dataclass(frozen=True)
class NoPretrainConfig(BasisConfig):
    """:class:`BasisConfig` of ``basis-no-pretrain``, with per-env defaults of its own (its
    card's ``agent_defaults["basis-no-pretrain"]``): its IRL rates are chosen on val apart from
    BASIS's (``docs/decisions.md``)."""

    DEFAULTS_KEY: ClassVar[str] = "basis-no-pretrain"


class BasisNoPretrainAgent(NoPretraining, BasisAgent):
    """BASIS's IRL (BC + ITD) from a random initialisation (see the module docstring)."""

    name: ClassVar[str] = "basis-no-pretrain"
    config_class: ClassVar[type] = NoPretrainConfig

    def _initial_irl(self, demos: DemoArrays):
        num_tasks = len(task_space(self.env_id).train)
        net: SuccessorFeatureNet = self._build(num_tasks)
        with seeded(self.seed + 1):
            w_e = torch.randn(self.config.cumulants) / np.sqrt(self.config.cumulants)
        # The network is untrained, so no code is better than another: task 0's, for a fixed input.
        return net, w_e, torch.eye(num_tasks)[0]


def _logsumexp(x: np.ndarray) -> np.ndarray:
    m = x.max(1)
    return m + np.log(np.exp(x - m[:, None]).sum(1))
