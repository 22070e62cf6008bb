"""BASIS ("a basis for intentions"): multi-task successor-feature pre-training, then IRL.

The paper's Sections 3-4 and Algorithms 1-2, with the departures below (each says why):

**Pre-training** (Algorithm 1) on the K pre-training tasks at once (env ``i`` of a vector env on
task ``i % K``, epsilon-greedy on ``Q_k``, one replay buffer; the loop is
:class:`MultiTaskPretraining`, shared with ``basis-no-sf``). Each gradient step on a batch of
``(s, a, r, s', k)`` minimises

* the soft Bellman error on ``Q_k(s, a) = psi(s, a, k)^T w_k`` with the soft target
  ``r + gamma * alpha * logsumexp(Q~_k(s', .) / alpha)`` (soft Q-learning, Eq. 3), trains
  ``psi`` and ``w``;
* the reward loss ``(phi(s, a)^T w_k - r)^2`` (Eq. 4), trains ``phi`` and ``w``;
* the *vector* ITD loss ``|| psi(s, a, k) - stopgrad(phi(s, a)) - gamma * E_{a' ~ pi_k}
  psi~(s', a', k) ||^2`` (Eq. 5), with ``pi_k = softmax(Q~_k(s', .) / alpha)`` the soft policy
  whose successor features ``psi(., ., k)`` are; no gradient reaches ``phi``.

``~`` marks the target network (Polyak-averaged, in both phases). Targets bootstrap through
time-limit truncations (only true terminations stop them; basis-bench's envs never terminate).

``phi(s, a)`` is task-agnostic, one basis shared by all tasks (the paper: "we can share phi
across tasks"); ``psi(s, a, k)`` depends on the policy and so on the task, given as the suite's
one-hot (the paper's input). Networks: :mod:`basis_bench.agents.networks` (shared trunk, a
``phi`` head without the task, a ``psi`` head with it, ``w`` a ``(K, d)`` parameter).

**IRL** (Algorithm 2) on demonstrations ``(s, a, s', a')`` of a new task: ``psi_e`` (trunk and
``psi`` head) starts from pre-training, ``w_e`` from the mean of the ``w_k``, and each gradient
step minimises

* BC: cross-entropy of the demonstrated action under the logits ``psi_e(s, ., z)^T w_e / T``
  (Eq. 6, ``T = irl_bc_temperature``: the BC model is ``pi ~ exp(Q / T)`` with ``Q`` in reward
  units, so ``w_e`` keeps the pre-training scale);
* ITD with the demonstrated next action: ``|| psi_e(s, a) - stopgrad(phi(s, a)) - gamma *
  psi~_e(s', a') ||^2`` (Eq. 7); where the episode was truncated there is no ``a'`` and the target
  is the expectation under ``pi_e``.

``phi`` is a frozen copy of the pre-trained cumulants by default (the paper reuses it, and its
appendix finds fine-tuning changes little); ``irl_finetune_phi=True`` lets the ITD loss train it
too. The inferred reward is ``r_e(s, a, s') = phi(s, a)^T w_e`` and the policy the fitted
MaxEnt policy ``softmax(psi_e(s, ., z)^T w_e / T)`` (``act_greedy=True``: its argmax).

**The task input of psi_e.** The original code fed an all-zeros task vector at IRL time, an
input the network never saw. Here ``z`` is a pre-training task's one-hot: by default
(``irl_task_code="best"``) the task whose pre-trained policy ``softmax(Q_k / T)`` gives the
demonstrations the highest likelihood before any IRL step, a seen input that starts ``psi_e``
at the closest basis policy; ``"mean"`` feeds the mean one-hot instead (unseen, for comparison).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from basis_bench.agents.common import (
    ActsInBatches,
    Generators,
    act_from_values,
    batched,
    check_problem,
    check_suite,
    n_actions,
    obs_spec,
    resolve_gradient_steps,
    seeded,
    soft_value,
    trunk_options,
)
from basis_bench.agents.networks import Head, head_spec, make_trunk, observation_tensor
from basis_bench.agents.protocol import Agent, AgentConfig, IRLProblem, PretrainingSuite
from basis_bench.agents.training import (
    DemoArrays,
    LossLog,
    MultiTaskCollector,
    ReplayBuffer,
    fit_updates,
    gradient_step,
    linear_schedule,
    soft_update,
    step_progress,
)

__all__ = [
    "BasisAgent",
    "BasisConfig",
    "MultiTaskPretraining",
    "SuccessorFeatureNet",
    "itd_loss",
]


# ====================================================================== config
@dataclass(frozen=True)
class BasisConfig(AgentConfig):
    """BASIS hyperparameters; :meth:`for_env` gives an env's defaults (its card's
    ``agent_defaults["basis"]``).

    Network shapes are the paper's appendix. The paper gives no optimisation hyperparameters; the
    defaults are common DQN/soft-Q choices (Adam, Polyak targets at 0.005, epsilon-greedy
    exploration decaying over the first 30 %), with discount 0.95 on Fruit and, on the driving
    envs, the driving DQN experts' 0.9, and an update rate sized to the cost of an update; the
    IRL learning rates and ``act_greedy`` were chosen on the ``val`` task
    (``docs/decisions.md``). Fields prefixed ``irl_`` or ``act_`` are used only by
    ``fit`` / ``act`` and are left out of the pre-training cache key.
    """

    # ---------------------------------------------------------------- network
    cumulants: int = 64  # d, the paper's num_cumulants
    fruit_encoding: str = "egocentric"  # Fruit trunk input, see basis_bench.agents.networks
    fruit_view: int = 11  # side of the egocentric view
    # ---------------------------------------------------------------- pre-training
    gamma: float = 0.95
    learning_rate: float = 5e-4
    batch_size: int = 256
    buffer_size: int = 200_000
    num_envs: int = 32  # envs stepped together, task i % K each
    env_steps_per_update: int = 16  # env steps collected per gradient step
    learning_starts: int = 5_000  # env steps before the first gradient step
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    epsilon_fraction: float = 0.3  # of the env-step budget
    soft_temperature: float = 0.02  # alpha of the soft Bellman target and soft policy
    target_tau: float = 0.005
    q_loss_weight: float = 1.0
    reward_loss_weight: float = 1.0
    itd_loss_weight: float = 1.0
    max_grad_norm: float = 10.0
    # ---------------------------------------------------------------- IRL
    irl_gradient_steps: int = 1_000  # used when the problem gives no gradient-step budget
    irl_batch_size: int = 256
    irl_learning_rate: float = 3e-3  # psi_e (trunk and psi head); chosen on val, 1e-4 .. 3e-3
    irl_w_learning_rate: float = 3e-2  # w_e: 10x psi_e's, chosen with it
    irl_phi_learning_rate: float = 1e-4  # phi, only with irl_finetune_phi
    irl_bc_temperature: float = 0.02  # T of the BC model pi ~ exp(psi^T w / T)
    irl_itd_weight: float = 1.0
    irl_finetune_phi: bool = False
    irl_task_code: str = "best"  # "best" or "mean", see the module docstring
    irl_target_tau: float = 0.005
    # Act by sampling the fitted MaxEnt policy softmax(Q / irl_bc_temperature), the model the BC
    # loss fits and the way the Boltzmann demonstrator acts (True: its argmax).
    act_greedy: bool = False

    DEFAULTS_KEY: ClassVar[str] = "basis"  # per-env defaults: the env cards' agent_defaults

    def __post_init__(self) -> None:
        if self.irl_task_code not in ("best", "mean"):
            raise ValueError(f"irl_task_code={self.irl_task_code!r}; valid: 'best', 'mean'")
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma}")


# ====================================================================== losses
def itd_loss(
    psi: torch.Tensor,
    phi: torch.Tensor,
    next_psi: torch.Tensor,
    gamma: float,
    not_terminated: torch.Tensor,
) -> torch.Tensor:
    """The vector ITD loss ``mean || psi - stopgrad(phi) - gamma * stopgrad(next_psi) ||^2``.

    ``psi``, ``phi``, ``next_psi``: ``(B, d)``; ``not_terminated``: ``(B,)``. The squared error
    is averaged over the batch and the ``d`` cumulants.
    """
    target = phi.detach() + gamma * not_terminated[:, None] * next_psi.detach()
    return F.mse_loss(psi, target)


# ====================================================================== network
class SuccessorFeatureNet(nn.Module):
    """Shared trunk, ``phi(s, .)`` head (no task), ``psi(s, ., task)`` head, ``w`` (K, d)."""

    def __init__(
        self, env_id: str, n_actions: int, num_tasks: int, cumulants: int, trunk: dict | None = None
    ):
        super().__init__()
        self.n_actions, self.num_tasks, self.cumulants = n_actions, num_tasks, cumulants
        self.trunk = make_trunk(env_id, **(trunk or {}))
        spec = head_spec(env_id)
        out = cumulants * n_actions
        self.phi_head = Head(self.trunk.out_features, out, spec.hidden, spec.activation)
        self.psi_head = Head(
            self.trunk.out_features, out, spec.hidden, spec.activation, task_size=num_tasks
        )
        self.w = nn.Parameter(torch.randn(num_tasks, cumulants) / np.sqrt(cumulants))

    def phi(self, features: torch.Tensor) -> torch.Tensor:
        """``(B, |A|, d)`` cumulants of every action."""
        return self.phi_head(features).view(-1, self.n_actions, self.cumulants)

    def psi(self, features: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        """``(B, |A|, d)`` successor features of every action under task code ``code``."""
        return self.psi_head(features, code).view(-1, self.n_actions, self.cumulants)

    def task_q(self, features: torch.Tensor, code: torch.Tensor, task) -> torch.Tensor:
        """``(B, |A|)`` ``Q_k(s, .) = psi(s, ., code)^T w_k`` with ``k = task``, one index for
        every row or one per row."""
        w = self.w[task]
        return (self.psi(features, code) * (w[:, None] if w.dim() == 2 else w)).sum(-1)


def _features(net, batch: dict, key: str) -> torch.Tensor:
    """``net.trunk(batch[key])``, from the encoded input ``batch[key + "_input"]`` where ``fit``
    computed it once (Fruit's trunk is ``convs(encode(obs))``)."""
    if key + "_input" in batch:
        return net.trunk.convs(batch[key + "_input"])
    return net.trunk(batch[key])


def _take(per_action: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Row ``i`` of ``(B, |A|, d)`` at action ``actions[i]``: ``(B, d)``."""
    return per_action[torch.arange(len(actions)), actions]


# ====================================================================== pre-training
class MultiTaskPretraining:
    """Algorithm 1's loop, shared by BASIS and ``basis-no-sf``, and what follows from it: the
    cache interface of the pre-trained network and the choice of the IRL task code.

    The loop steps ``num_envs`` envs of the suite (env ``i`` on task ``i % K``, so ``num_envs``
    must be at least ``K``: with fewer, tasks ``num_envs .. K-1`` would get no experience), acting
    epsilon-greedily on each env's ``Q_k``, stores every transition in one replay buffer and,
    after ``learning_starts`` env steps (at most half the budget), makes one update per
    ``env_steps_per_update`` env steps, until the budget is spent; every 250 updates (and at the
    end) ``pretrain_log`` gets the window's mean losses.

    The agent provides ``self.net`` (``None`` until pre-trained), ``self.n_actions``,
    ``self._irl``, and:

    * ``_build(num_tasks)``: the network, under ``seeded(self.seed)``; it has ``trunk``,
      ``num_tasks`` and ``task_q(features, code, task) -> (B, |A|)``, task ``task``'s Q-values;
    * ``_pretrain_update(net, target, optimizer, buffer) -> {loss name: value}``: one gradient
      step on a replay batch, target update included.
    """

    # ------------------------------------------------------------------ the loop
    def pretrain(
        self,
        suite: PretrainingSuite,
        *,
        on_checkpoint: Callable[[int, nn.Module], None] | None = None,
        checkpoint_every: int = 0,
    ) -> None:
        """Algorithm 1 on ``suite``; ``on_checkpoint(env steps, network)``, if given, is called
        before the first step, every ``checkpoint_every`` env steps and after the last (the
        learning curves of ``basis-bench curves``)."""
        cfg = self.config
        check_suite(self, suite)
        if cfg.num_envs < suite.num_tasks:
            raise ValueError(
                f"num_envs = {cfg.num_envs} for {self.env_id}'s {suite.num_tasks} pre-training "
                f"tasks: env i runs task i % {suite.num_tasks}, so tasks {cfg.num_envs} to "
                f"{suite.num_tasks - 1} would get no experience; valid: at least "
                f"{suite.num_tasks}"
            )
        net = self._build(suite.num_tasks)
        target = copy.deepcopy(net).requires_grad_(False)
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
        rng = np.random.default_rng([self.seed, 1])
        obs_shape, obs_dtype = obs_spec(self.env_id)
        buffer = ReplayBuffer(
            min(cfg.buffer_size, suite.env_steps), obs_shape, obs_dtype, seed=self.seed
        )
        num_envs = min(cfg.num_envs, max(suite.steps_left, 1))
        if suite.steps_left < num_envs:
            self.net = net  # no budget at all: the untrained network
            return
        collector = MultiTaskCollector(suite, num_envs, buffer)
        codes = torch.eye(suite.num_tasks)[torch.from_numpy(collector.task_index)]
        if on_checkpoint is not None:
            on_checkpoint(0, net)
        total, updates, debt = suite.steps_left, 0, 0.0
        every = max(checkpoint_every, 1)
        next_checkpoint = every if on_checkpoint is not None else total + 1
        self.pretrain_log = []
        log = LossLog(self.pretrain_log)
        with step_progress(suite.progress, f"{self.name} pre-training", total, "env steps") as tick:
            while suite.steps_left >= num_envs:
                epsilon = linear_schedule(
                    cfg.epsilon_start,
                    cfg.epsilon_end,
                    cfg.epsilon_fraction,
                    (total - suite.steps_left) / total,
                )
                with torch.no_grad():
                    features = net.trunk(observation_tensor(collector.obs))
                    q = net.task_q(features, codes, collector.task_index)
                actions = q.argmax(1).numpy()
                explore = rng.random(num_envs) < epsilon
                actions[explore] = rng.integers(0, self.n_actions, size=int(explore.sum()))
                collector.step(actions)
                if buffer.size >= min(cfg.learning_starts, total // 2):
                    debt += num_envs / cfg.env_steps_per_update
                    while debt >= 1:
                        debt -= 1
                        log.add(self._pretrain_update(net, target, optimizer, buffer))
                        updates += 1
                if updates % 250 == 0 or suite.steps_left < num_envs:
                    log.flush(
                        {
                            "env_steps": total - suite.steps_left,
                            "updates": updates,
                            "epsilon": epsilon,
                            "return": collector.recent_return(),
                        }
                    )
                tick(num_envs, ret=collector.recent_return(), eps=epsilon, updates=updates)
                done = total - suite.steps_left
                if done >= next_checkpoint or (suite.steps_left < num_envs and on_checkpoint):
                    on_checkpoint(done, net)
                    next_checkpoint = (done // every + 1) * every
        collector.close()
        self.net, self._irl = net, None

    # ------------------------------------------------------------------ the cache
    def pretrain_key(self) -> dict:
        # IRL-phase and acting settings do not change what pre-training produces.
        return {
            k: v
            for k, v in dataclasses.asdict(self.config).items()
            if not k.startswith(("irl_", "act_"))
        }

    def pretrained_state(self) -> dict | None:
        if self.net is None:
            return None
        return {"num_tasks": torch.tensor(self.net.num_tasks), "net": self.net.state_dict()}

    def load_pretrained_state(self, state: dict) -> None:
        net = self._build(int(state["num_tasks"]))
        net.load_state_dict(state["net"])
        self.net, self._irl = net, None

    # ------------------------------------------------------------------ pre-trained quantities
    def _require_net(self):
        if self.net is None:
            raise RuntimeError(
                f"{self.name}: call pretrain(suite) or load_pretrained_state(state) first"
            )
        return self.net

    def task_q_values(self, obs, task_index: int) -> np.ndarray:
        """``Q_k(s, .)`` of pre-training task ``task_index`` for a batch of observations."""
        net = self._require_net()
        code = torch.eye(net.num_tasks)[task_index]
        return batched(lambda o: net.task_q(net.trunk(o), code.expand(len(o), -1), task_index), obs)

    def _irl_task_code(self, net, demos: DemoArrays) -> torch.Tensor:
        """The task code ``z`` of the IRL phase (``irl_task_code``, see :mod:`.basis`)."""
        if self.config.irl_task_code == "mean":
            return torch.full((net.num_tasks,), 1.0 / net.num_tasks)
        return torch.eye(net.num_tasks)[self._best_task(net, demos)]

    def _best_task(self, net, demos: DemoArrays, sample: int = 4096) -> int:
        """The pre-training task whose soft policy ``softmax(Q_k / T)`` makes the demonstrations
        most likely (on up to ``sample`` of them); the likelihoods go to
        ``best_task_likelihoods``."""
        idx = np.random.default_rng([self.seed, 2]).permutation(len(demos))[:sample]
        batch = demos.batch(idx)
        likelihood = []
        with torch.no_grad():
            features = net.trunk(batch["obs"])
            for k in range(net.num_tasks):
                code = torch.eye(net.num_tasks)[k].expand(len(idx), -1)
                logits = net.task_q(features, code, k) / self.config.irl_bc_temperature
                likelihood.append(-F.cross_entropy(logits, batch["actions"]).item())
        self.best_task_likelihoods = likelihood
        return int(np.argmax(likelihood))


# ====================================================================== agent
class BasisAgent(MultiTaskPretraining, ActsInBatches, Agent):
    """BASIS (see the module docstring). Registered as ``basis``."""

    name: ClassVar[str] = "basis"
    has_reward: ClassVar[bool] = True
    config_class: ClassVar[type] = BasisConfig

    def __init__(self, env_id: str, seed: int, config=None):
        super().__init__(env_id, seed, config)
        self.n_actions = n_actions(env_id)
        self.net: SuccessorFeatureNet | None = None  # pre-trained network
        self.pretrain_log: list[dict] = []
        self.fit_log: list[dict] = []
        self._irl: dict | None = None  # psi_e, w_e, phi, task code after fit

    # ------------------------------------------------------------------ pre-training
    def _build(self, num_tasks: int) -> SuccessorFeatureNet:
        with seeded(self.seed):
            return SuccessorFeatureNet(
                self.env_id,
                self.n_actions,
                num_tasks,
                self.config.cumulants,
                trunk_options(self.env_id, self.config),
            )

    def _pretrain_update(self, net, target, optimizer, buffer) -> dict[str, float]:
        cfg = self.config
        b = buffer.sample(cfg.batch_size)
        code = F.one_hot(b["tasks"], net.num_tasks).float()
        f = net.trunk(b["obs"])
        phi_a = _take(net.phi(f), b["actions"])
        psi_a = _take(net.psi(f, code), b["actions"])
        w = net.w[b["tasks"]]
        not_term = 1.0 - b["terminated"]
        with torch.no_grad():
            next_psi = target.psi(target.trunk(b["next_obs"]), code)  # (B, A, d)
            next_q = (next_psi * target.w[b["tasks"]][:, None]).sum(-1)
            policy = torch.softmax(next_q / cfg.soft_temperature, dim=1)
            y = b["rewards"] + cfg.gamma * not_term * soft_value(next_q, cfg.soft_temperature)
            next_psi_pi = (policy[:, :, None] * next_psi).sum(1)
        q_loss = F.mse_loss((psi_a * w).sum(-1), y)
        reward_loss = F.mse_loss((phi_a * w).sum(-1), b["rewards"])
        td = itd_loss(psi_a, phi_a, next_psi_pi, cfg.gamma, not_term)
        loss = (
            cfg.q_loss_weight * q_loss
            + cfg.reward_loss_weight * reward_loss
            + cfg.itd_loss_weight * td
        )
        gradient_step(optimizer, loss, net.parameters(), cfg.max_grad_norm)
        soft_update(target, net, cfg.target_tau)
        return {"q_loss": q_loss.item(), "reward_loss": reward_loss.item(), "itd_loss": td.item()}

    def task_reward(self, obs, actions, task_index: int) -> np.ndarray:
        """``phi(s, a)^T w_k``: the pre-trained reward model of task ``task_index``."""
        net = self._require_net()
        return batched(
            lambda o, a: (_take(net.phi(net.trunk(o)), a) * net.w[task_index]).sum(-1),
            obs,
            actions,
        )

    # ------------------------------------------------------------------ IRL
    def _initial_irl(
        self, demos: DemoArrays
    ) -> tuple[SuccessorFeatureNet, torch.Tensor, torch.Tensor]:
        """``(network to fine-tune, w_e init, task code)`` from the pre-trained network."""
        net = self._require_net()
        w_e = net.w.detach().mean(0).clone()
        return copy.deepcopy(net), w_e, self._irl_task_code(net, demos)

    def fit(self, problem: IRLProblem) -> None:
        cfg = self.config
        check_problem(self, problem)
        demos = DemoArrays.from_demonstrations(problem.demonstrations)
        net, w_init, code = self._initial_irl(demos)
        psi_net = net.train()
        w_e = nn.Parameter(w_init)
        if cfg.irl_finetune_phi:
            phi_net = psi_net  # shares the trunk; the ITD loss reaches phi
        else:
            phi_net = copy.deepcopy(psi_net).requires_grad_(False)
        target = copy.deepcopy(psi_net).requires_grad_(False)
        trainable = list(psi_net.trunk.parameters()) + list(psi_net.psi_head.parameters())
        groups = [
            {"params": trainable, "lr": cfg.irl_learning_rate},
            {"params": [w_e], "lr": cfg.irl_w_learning_rate},
        ]
        if cfg.irl_finetune_phi:
            groups.append(
                {"params": list(psi_net.phi_head.parameters()), "lr": cfg.irl_phi_learning_rate}
            )
        optimizer = torch.optim.Adam(groups)
        self._irl = {
            "psi": psi_net,
            "phi": phi_net,
            "w": w_e,
            "code": code,
            "target": target,
            "optimizer": optimizer,
            "demos": demos,
        }
        steps = resolve_gradient_steps(problem, cfg.irl_gradient_steps)
        rng = np.random.default_rng([self.seed, 3])
        # Computed once for all demonstrations: the frozen phi, and the trunk's input encoding.
        once = {} if cfg.irl_finetune_phi else {"phi_a": self._demonstrated_phi(phi_net, demos)}
        if hasattr(psi_net.trunk, "encode"):  # Fruit's: a pure function of the grid
            with torch.no_grad():
                once["obs_input"] = psi_net.trunk.encode(demos.obs)
                once["next_obs_input"] = psi_net.trunk.encode(demos.next_obs)
        self.fit_log = []
        with fit_updates(
            problem,
            self.fit_log,
            steps,
            description=f"{self.name} IRL",
            heldout_loss=lambda held: self.irl_loss(held.batch(np.arange(len(held))))[0],
            state=[psi_net, w_e, target],
        ) as loop:
            for _ in loop:
                idx = demos.sample_indices(rng, cfg.irl_batch_size)
                batch = demos.batch(idx)
                rows = torch.from_numpy(idx)
                batch.update({key: values[rows] for key, values in once.items()})
                loop.record(self.irl_step(batch))
        psi_net.eval()

    def _demonstrated_phi(self, phi_net, demos: DemoArrays) -> torch.Tensor:
        """``phi(s, a)`` of every demonstrated pair, ``(N, d)``: a frozen ``phi`` is computed
        once, not on every batch (in chunks of the IRL batch size; the same values bit for bit
        as a batch's, ``tests/test_agents.py``)."""
        size = self.config.irl_batch_size
        with torch.no_grad():
            return torch.cat(
                [
                    _take(
                        phi_net.phi(phi_net.trunk(demos.obs[i : i + size])),
                        demos.actions[i : i + size],
                    )
                    for i in range(0, len(demos), size)
                ]
            )

    def irl_step(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One BC + ITD gradient step on a batch of demonstrations (after :meth:`fit` set up
        ``psi_e``, ``w_e``; tests call it directly)."""
        cfg, irl = self.config, self._irl
        loss, metrics = self.irl_loss(batch)
        params = [p for g in irl["optimizer"].param_groups for p in g["params"]]
        gradient_step(irl["optimizer"], loss, params, cfg.max_grad_norm)
        soft_update(irl["target"], irl["psi"], cfg.irl_target_tau)
        return metrics

    def irl_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """``(BC + ITD loss, its terms and the BC accuracy)`` on a batch of demonstrations."""
        cfg, irl = self.config, self._irl
        psi_net, phi_net, w_e, target = irl["psi"], irl["phi"], irl["w"], irl["target"]
        n = len(batch["actions"])
        code = irl["code"].expand(n, -1)
        f = _features(psi_net, batch, "obs")
        psi = psi_net.psi(f, code)
        logits = (psi * w_e).sum(-1) / cfg.irl_bc_temperature
        bc = F.cross_entropy(logits, batch["actions"])
        if cfg.irl_finetune_phi:
            phi_a = _take(phi_net.phi(f), batch["actions"])
        elif "phi_a" in batch:  # the frozen phi, computed once by fit
            phi_a = batch["phi_a"]
        else:
            with torch.no_grad():
                phi_a = _take(phi_net.phi(phi_net.trunk(batch["obs"])), batch["actions"])
        with torch.no_grad():
            next_psi = target.psi(_features(target, batch, "next_obs"), code)
            next_logits = (next_psi * w_e).sum(-1) / cfg.irl_bc_temperature
            expected = (torch.softmax(next_logits, 1)[:, :, None] * next_psi).sum(1)
            demonstrated = _take(next_psi, batch["next_actions"])
            next_term = torch.where(batch["has_next"][:, None], demonstrated, expected)
        psi_a = _take(psi, batch["actions"])
        if cfg.irl_finetune_phi:  # the ITD loss trains phi as well
            td = F.mse_loss(
                psi_a - phi_a,
                cfg.gamma * batch["not_terminated"][:, None] * next_term,
            )
        else:
            td = itd_loss(psi_a, phi_a, next_term, cfg.gamma, batch["not_terminated"])
        loss = bc + cfg.irl_itd_weight * td
        accuracy = (logits.argmax(1) == batch["actions"]).float().mean()
        return loss, {"bc_loss": bc.item(), "itd_loss": td.item(), "accuracy": accuracy.item()}

    # ------------------------------------------------------------------ inference
    def _require_irl(self) -> dict:
        if self._irl is None:
            raise RuntimeError(f"{self.name}: call fit(problem) first")
        return self._irl

    def q_values(self, obs) -> np.ndarray:
        """``psi_e(s, ., z)^T w_e`` for a batch of plain observations: ``(N, |A|)``."""
        irl = self._require_irl()
        psi_net, w_e, code = irl["psi"], irl["w"], irl["code"]
        return batched(
            lambda o: (psi_net.psi(psi_net.trunk(o), code.expand(len(o), -1)) * w_e).sum(-1), obs
        )

    def act_batch(self, obs, rng: Generators) -> np.ndarray:
        return act_from_values(
            self.q_values(obs), self.config.act_greedy, self.config.irl_bc_temperature, rng
        )

    def reward(self, obs, actions, next_obs) -> np.ndarray:
        """``phi(s, a)^T w_e`` (``next_obs`` is not used: the paper's ``phi(s, a)``)."""
        irl = self._require_irl()
        phi_net, w_e = irl["phi"], irl["w"]
        return batched(
            lambda o, a: (_take(phi_net.phi(phi_net.trunk(o)), a) * w_e).sum(-1),
            obs,
            np.asarray(actions, dtype=np.int64),
        )
