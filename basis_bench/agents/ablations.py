"""The paper's two ablations of BASIS (Section 5, "Ablations").

``basis-no-sf`` (:class:`BasisNoSFAgent`), "no successor features (pre-train with DQN)":
multi-task Q-learning pre-training of ``Q(s, ., k)`` on the same trunk, then behavioural cloning
of the demonstrations on the logits ``Q(s, ., z) / T`` at IRL time. To change only the successor
features, everything else is BASIS's: the same trunk and head shapes (the Q head outputs ``|A|``
values instead of ``d * |A|`` features), the same exploration, replay, update rate, targets and,
by default, the same soft Bellman target (``soft_target=False`` gives the hard max of DQN), and
the same choice of task code ``z`` for IRL. BC alone has no reward model, so the reward this agent
reports is the one its soft Q-function implies under the maximum-entropy model that BC fits,
``r(s, a, s') = Q(s, a) - gamma * T * logsumexp(Q(s', .) / T)`` (inverse soft Bellman), which
is what IQ-Learn reads off its Q-function too.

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
from torch import nn
from torch.nn import functional as F

from basis_bench.agents.basis import (
    BasisAgent,
    BasisConfig,
    PretrainedNetState,
    SuccessorFeatureNet,
    _check_suite,
    _n_actions,
    _obs_spec,
    _sample,
    soft_value,
    trunk_options,
)
from basis_bench.agents.networks import Head, head_spec, make_trunk, observation_tensor
from basis_bench.agents.protocol import Agent, AgentConfig, IRLProblem, PretrainingSuite
from basis_bench.agents.training import (
    DemoArrays,
    MultiTaskCollector,
    ReplayBuffer,
    batched,
    linear_schedule,
    progress_bar,
    seeded,
    soft_update,
)
from basis_bench.envs import task_space

__all__ = ["BasisNoPretrainAgent", "BasisNoSFAgent", "NoSFConfig", "QNet"]


@dataclass(frozen=True)
class NoSFConfig(AgentConfig):
    """``basis-no-sf`` hyperparameters: BASIS's (:class:`~basis_bench.agents.basis.BasisConfig`)
    wherever they apply, with the same per-env defaults, so that the ablation changes only the
    successor features."""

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
    irl_learning_rate: float = BasisConfig.irl_learning_rate
    irl_bc_temperature: float = BasisConfig.irl_bc_temperature
    irl_task_code: str = BasisConfig.irl_task_code
    act_greedy: bool = BasisConfig.act_greedy

    DEFAULTS_KEY: ClassVar[str] = "basis"  # per-env defaults: the env cards' agent_defaults


class QNet(nn.Module):
    """The paper's trunk with one task-conditioned head ``Q(s, ., k)``."""

    def __init__(self, env_id: str, n_actions: int, num_tasks: int, trunk: dict | None = None):
        super().__init__()
        self.n_actions, self.num_tasks = n_actions, num_tasks
        self.trunk = make_trunk(env_id, **(trunk or {}))
        spec = head_spec(env_id)
        self.q_head = Head(
            self.trunk.out_features, n_actions, spec.hidden, spec.activation, task_size=num_tasks
        )

    def forward(self, obs: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        return self.q_head(self.trunk(obs), code)


class BasisNoSFAgent(PretrainedNetState, Agent):
    """Multi-task (soft) DQN pre-training, then BC (see the module docstring)."""

    name: ClassVar[str] = "basis-no-sf"
    has_reward: ClassVar[bool] = True
    config_class: ClassVar[type] = NoSFConfig

    def __init__(self, env_id: str, seed: int, config=None):
        super().__init__(env_id, seed, config)
        self.n_actions = _n_actions(env_id)
        self.net: QNet | None = None
        self.pretrain_log: list[dict] = []
        self.fit_log: list[dict] = []
        self._irl: dict | None = None

    def _build(self, num_tasks: int) -> QNet:
        with seeded(self.seed):
            return QNet(
                self.env_id, self.n_actions, num_tasks, trunk_options(self.env_id, self.config)
            )

    # ------------------------------------------------------------------ pre-training
    def pretrain(self, suite: PretrainingSuite) -> None:
        cfg = self.config
        _check_suite(self, suite)
        net = self._build(suite.num_tasks)
        target = copy.deepcopy(net).requires_grad_(False)
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
        rng = np.random.default_rng([self.seed, 1])
        obs_shape, obs_dtype = _obs_spec(self.env_id)
        buffer = ReplayBuffer(
            min(cfg.buffer_size, suite.env_steps), obs_shape, obs_dtype, seed=self.seed
        )
        num_envs = min(cfg.num_envs, max(suite.steps_left, 1))
        if suite.steps_left < num_envs:
            self.net = net
            return
        collector = MultiTaskCollector(suite, num_envs, buffer)
        codes = torch.eye(suite.num_tasks)[torch.from_numpy(collector.task_index)]
        total, updates, debt = suite.steps_left, 0, 0.0
        self.pretrain_log, losses = [], []
        with progress_bar(suite.progress, f"{self.name} pre-training", total, "env steps") as tick:
            while suite.steps_left >= num_envs:
                epsilon = linear_schedule(
                    cfg.epsilon_start,
                    cfg.epsilon_end,
                    cfg.epsilon_fraction,
                    (total - suite.steps_left) / total,
                )
                with torch.no_grad():
                    actions = net(observation_tensor(collector.obs), codes).argmax(1).numpy()
                explore = rng.random(num_envs) < epsilon
                actions[explore] = rng.integers(0, self.n_actions, size=int(explore.sum()))
                collector.step(actions)
                if buffer.size >= min(cfg.learning_starts, total // 2):
                    debt += num_envs / cfg.env_steps_per_update
                    while debt >= 1:
                        debt -= 1
                        losses.append(self._update(net, target, optimizer, buffer))
                        updates += 1
                if losses and (updates % 250 == 0 or suite.steps_left < num_envs):
                    self.pretrain_log.append(
                        {
                            "env_steps": total - suite.steps_left,
                            "updates": updates,
                            "epsilon": epsilon,
                            "return": collector.recent_return(),
                            "q_loss": float(np.mean(losses)),
                        }
                    )
                    losses = []
                tick(num_envs, ret=collector.recent_return(), eps=epsilon, updates=updates)
        collector.close()
        self.net, self._irl = net, None

    def _update(self, net, target, optimizer, buffer) -> float:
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
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
        optimizer.step()
        soft_update(target, net, cfg.target_tau)
        return loss.item()

    def task_q_values(self, obs, task_index: int) -> np.ndarray:
        """``Q(s, ., k)`` of pre-training task ``task_index`` for a batch of observations."""
        net = self._require_net()
        code = torch.eye(net.num_tasks)[task_index]
        return batched(lambda o: net(o, code.expand(len(o), -1)), obs)

    def _require_net(self) -> QNet:
        if self.net is None:
            raise RuntimeError(
                f"{self.name}: call pretrain(suite) or load_pretrained_state(state) first"
            )
        return self.net

    # ------------------------------------------------------------------ IRL (BC)
    def fit(self, problem: IRLProblem) -> None:
        cfg = self.config
        if problem.env_id != self.env_id:
            raise ValueError(f"{self.name} was built for {self.env_id}, not {problem.env_id}")
        demos = DemoArrays.from_demonstrations(problem.demonstrations)
        base = self._require_net()
        if cfg.irl_task_code == "mean":
            code = torch.full((base.num_tasks,), 1.0 / base.num_tasks)
        else:
            code = torch.eye(base.num_tasks)[self._best_task(base, demos)]
        net = copy.deepcopy(base).train()
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.irl_learning_rate)
        steps = cfg.irl_gradient_steps if problem.gradient_steps is None else problem.gradient_steps
        rng = np.random.default_rng([self.seed, 3])
        self._irl = {"net": net, "code": code}
        self.fit_log, stats = [], {"bc_loss": [], "accuracy": []}
        with progress_bar(problem.progress, f"{self.name} BC", steps, "updates") as tick:
            for step in range(steps):
                idx = rng.integers(0, len(demos), size=min(cfg.irl_batch_size, len(demos)))
                b = demos.batch(idx)
                logits = net(b["obs"], code.expand(len(idx), -1)) / cfg.irl_bc_temperature
                loss = F.cross_entropy(logits, b["actions"])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
                optimizer.step()
                stats["bc_loss"].append(loss.item())
                stats["accuracy"].append((logits.argmax(1) == b["actions"]).float().mean().item())
                if (step + 1) % 100 == 0 or step + 1 == steps:
                    self.fit_log.append(
                        {"step": step + 1, **{k: float(np.mean(v)) for k, v in stats.items()}}
                    )
                    stats = {k: [] for k in stats}
                tick(1)
        net.eval()

    def _best_task(self, net: QNet, demos: DemoArrays, sample: int = 4096) -> int:
        idx = np.random.default_rng([self.seed, 2]).permutation(len(demos))[:sample]
        b = demos.batch(idx)
        likelihood = []
        with torch.no_grad():
            for k in range(net.num_tasks):
                code = torch.eye(net.num_tasks)[k].expand(len(idx), -1)
                logits = net(b["obs"], code) / self.config.irl_bc_temperature
                likelihood.append(-F.cross_entropy(logits, b["actions"]).item())
        self.best_task_likelihoods = likelihood
        return int(np.argmax(likelihood))

    def q_values(self, obs) -> np.ndarray:
        if self._irl is None:
            raise RuntimeError(f"{self.name}: call fit(problem) first")
        net, code = self._irl["net"], self._irl["code"]
        return batched(lambda o: net(o, code.expand(len(o), -1)), obs)

    def act(self, obs, rng: np.random.Generator) -> int:
        return int(self.act_batch(np.asarray(obs)[None], rng)[0])

    def act_batch(self, obs, rng: np.random.Generator) -> np.ndarray:
        q = self.q_values(obs)
        if self.config.act_greedy:
            return q.argmax(1)
        return _sample(q / self.config.irl_bc_temperature, rng)

    def reward(self, obs, actions, next_obs) -> np.ndarray:
        """``Q(s, a) - gamma * T * logsumexp(Q(s', .) / T)`` (see the module docstring)."""
        q = self.q_values(obs)
        next_v = self.config.irl_bc_temperature * _logsumexp(
            self.q_values(next_obs) / self.config.irl_bc_temperature
        )
        a = np.asarray(actions, dtype=np.int64)
        return q[np.arange(len(a)), a] - self.config.gamma * next_v


class BasisNoPretrainAgent(BasisAgent):
    """BASIS's IRL (BC + ITD) from a random initialisation (see the module docstring)."""

    name: ClassVar[str] = "basis-no-pretrain"
    uses_pretraining: ClassVar[bool] = False

    def pretrain(self, suite: PretrainingSuite) -> None:
        """Nothing: this ablation does not pre-train."""

    def pretrained_state(self) -> dict | None:
        return None

    def load_pretrained_state(self, state: dict) -> None:
        raise ValueError(f"{self.name} does not pre-train, so it has no state to load")

    def pretrain_key(self) -> dict:
        return {}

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
