"""``iq-learn``: IQ-Learn, inverse soft-Q learning (Garg et al. 2021), for discrete actions.

Written from the paper's equations (its reference code's licence allows individual research use
only, so none of it is used or ported). One network, ``Q(s, .)`` (the paper's trunk and head of
the env, :class:`~basis_bench.agents.networks.ActionNet`), is the whole model:

* policy ``pi(a|s) = softmax(Q(s, .) / alpha)`` (acting samples it, or its argmax with
  ``act_greedy``, as BASIS's config chooses);
* soft value ``V(s) = alpha * logsumexp(Q(s, .) / alpha)``;
* loss: the chi^2-regularised inverse soft-Q objective of :func:`~.losses.iq_learn_loss`;
* inferred reward ``r(s, a, s') = Q(s, a) - gamma * V(s')`` (the envs never terminate, so
  ``reward`` always bootstraps).

**Two registered agents.** ``iq-learn`` is the online algorithm, the one the paper compared
against (the authors' code, run online): it steps the IRL problem's reward-free envs with its
own soft policy (uniform for the first ``random_steps``) into a replay buffer, and each batch is
half expert, half policy samples, the value and chi^2 terms over both. It spends the problem's
whole env-step budget (``problem.env_steps``, which must be >= 1), spread evenly over the
gradient steps: ``min(num_envs, env_steps)`` envs, lowered to a divisor of the budget so that
the last vector step lands on it exactly. ``iq-learn-offline`` (:class:`IQLearnOfflineAgent`,
``online=False``) trains on the demonstrations alone, the value term on expert states, and
takes no env step whatever the budget. Offline, the expert and value terms telescope on the
same transitions to ``E[V(s) - Q(s, a)] = -alpha * E[log pi(a|s)]``: offline IQ-Learn is
behavioural cloning at temperature ``alpha`` plus the chi^2 penalty, which pulls the reward of
every expert transition towards 0, so its reward tells expert actions from others, not one
expert transition from another.

**Targets**: with ``target_update_interval = 0``, ``V(s')`` comes from ``Q`` itself, with its
gradient: the objective exactly as written, a function of ``Q`` alone. With ``k > 0`` it comes
from a copy of ``Q`` refreshed every ``k`` steps, without gradient (the setting IQ-Learn's users
report, ``k = 4``). The default was chosen on the ``val`` task (``docs/decisions.md``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from basis_bench.agents.baselines.losses import implicit_reward, iq_learn_terms
from basis_bench.agents.basis import BasisConfig
from basis_bench.agents.common import (
    ActsInBatches,
    Generators,
    NoPretraining,
    act_from_values,
    batched,
    build_action_nets,
    check_problem,
    n_actions,
    resolve_gradient_steps,
)
from basis_bench.agents.networks import observation_tensor
from basis_bench.agents.protocol import Agent, AgentConfig, IRLProblem
from basis_bench.agents.training import (
    DemoArrays,
    ReplayCollector,
    action_net_forward,
    encoded_inputs,
    fit_updates,
    gradient_step,
)

__all__ = ["IQLearnAgent", "IQLearnConfig", "IQLearnOfflineAgent", "IQLearnOfflineConfig"]


@dataclass(frozen=True)
class IQLearnConfig(AgentConfig):
    """IQ-Learn hyperparameters (:meth:`for_env` gives an env's defaults).

    Sources: "BASIS" is :class:`~basis_bench.agents.basis.BasisConfig` (the paper: "the same
    hyperparameters as BASIS when applicable"); "IQ-Learn" is the default of the IQ-Learn paper
    and its users; "ours" is a choice of this implementation.
    """

    fruit_encoding: str = BasisConfig.fruit_encoding  # BASIS: the same trunk input
    fruit_view: int = BasisConfig.fruit_view  # BASIS
    gamma: float = BasisConfig.gamma  # BASIS: the expert's discount (IQ-Learn uses 0.99)
    alpha: float = 0.01  # IQ-Learn: soft-Q temperature (0.001 for classic control)
    chi2_c: float = 0.5  # IQ-Learn: chi^2 regulariser 1/(4c) * r^2
    regularise_all: bool = True  # IQ-Learn users: chi^2 on expert and policy samples
    gradient_steps: int = BasisConfig.irl_gradient_steps  # BASIS irl_gradient_steps
    batch_size: int = BasisConfig.irl_batch_size  # BASIS irl_batch_size; online: half policy
    learning_rate: float = 3e-4  # ours: chosen on val of 1e-4, 3e-4, 1e-3 (IQ-Learn 1e-4)
    target_update_interval: int = 0  # ours: V(s') from Q itself (module docstring); users: 4
    max_grad_norm: float = BasisConfig.max_grad_norm  # BASIS
    online: bool = True  # iq-learn; iq-learn-offline's config has False
    num_envs: int = 16  # ours: online envs stepped together (Fruit's batched engine is cheap)
    random_steps: int = 1_024  # ours: uniform actions first, 4 Fruit episodes
    act_greedy: bool = BasisConfig.act_greedy  # BASIS's: False samples softmax(Q/alpha)

    DEFAULTS_KEY: ClassVar[str] = "iq-learn"  # per-env defaults: the env cards' agent_defaults

    def __post_init__(self) -> None:
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma}")
        if self.alpha <= 0 or self.chi2_c <= 0:
            raise ValueError("alpha and chi2_c must be positive")
        if self.target_update_interval < 0:
            raise ValueError("target_update_interval must be >= 0")
        if not isinstance(self.online, bool):
            raise ValueError(f"online must be True or False, got {self.online!r}")
        if self.online is not self.ONLINE:
            other = "iq-learn" if self.online else "iq-learn-offline"
            raise ValueError(f"online={self.online} is the agent {other!r}; use that name")

    ONLINE: ClassVar[bool] = True


@dataclass(frozen=True)
class IQLearnOfflineConfig(IQLearnConfig):
    """:class:`IQLearnConfig` of ``iq-learn-offline``: ``online`` is False, and its learning
    rate and per-env defaults (its card's ``agent_defaults["iq-learn-offline"]``) are its own,
    chosen on val."""

    learning_rate: float = 1e-3  # ours: chosen on val of 1e-4, 3e-4, 1e-3
    online: bool = False

    DEFAULTS_KEY: ClassVar[str] = "iq-learn-offline"
    ONLINE: ClassVar[bool] = False


class IQLearnAgent(NoPretraining, ActsInBatches, Agent):
    """IQ-Learn (see the module docstring). Registered as ``iq-learn``."""

    name: ClassVar[str] = "iq-learn"
    has_reward: ClassVar[bool] = True
    config_class: ClassVar[type] = IQLearnConfig

    def __init__(self, env_id: str, seed: int, config=None):
        super().__init__(env_id, seed, config)
        self.n_actions = n_actions(env_id)
        self.net: nn.Module | None = None
        self.fit_log: list[dict] = []
        self.online_used: bool | None = None  # which variant the last fit ran
        self.env_steps_used = 0

    # ------------------------------------------------------------------ fit
    def _variant(self, problem: IRLProblem) -> tuple[bool, int]:
        """``(online, num_envs)``: the envs divide the budget, so it is spent exactly."""
        if not self.config.online:
            return False, 0
        budget = problem.steps_left
        if budget < 1:
            raise ValueError(
                f"{self.name} is online and needs reward-free env steps, but the problem's "
                "env-step budget is 0; give env_steps or use iq-learn-offline"
            )
        num_envs = min(self.config.num_envs, budget)
        while budget % num_envs:
            num_envs -= 1
        return True, num_envs

    def fit(self, problem: IRLProblem) -> None:
        cfg = self.config
        check_problem(self, problem)
        demos = DemoArrays.from_demonstrations(problem.demonstrations)
        online, num_envs = self._variant(problem)
        (net,) = build_action_nets(self, 1)
        net.train()
        target = copy.deepcopy(net).requires_grad_(False) if cfg.target_update_interval else None
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
        steps = resolve_gradient_steps(problem, cfg.gradient_steps)
        rng = np.random.default_rng([self.seed, 3])
        collector = ReplayCollector(problem, num_envs, seed=self.seed) if online else None
        budget = problem.steps_left
        self.net, self.fit_log, self.online_used = net, [], online
        inputs = encoded_inputs(net, demos)  # the demonstrations' grids encoded once
        with fit_updates(
            problem,
            self.fit_log,
            steps,
            description=f"{self.name} fit",
            heldout_loss=lambda held: self._expert_loss(net, held),
            state=[net] if target is None else [net, target],
        ) as loop:
            for step in loop:
                if collector is not None:
                    self._collect(collector, budget * (step + 1) // steps, budget, rng)
                losses = self._update(net, target, optimizer, demos, collector, rng, inputs)
                if target is not None and (step + 1) % cfg.target_update_interval == 0:
                    target.load_state_dict(net.state_dict())
                loop.record(losses, env_steps=problem.steps_used)
        if collector is not None:
            collector.close()
        self.env_steps_used = problem.steps_used
        net.eval()

    def _expert_loss(self, net, held: DemoArrays) -> torch.Tensor:
        """The loss on expert transitions alone (the offline loss; ``V(s')`` from ``Q``)."""
        cfg = self.config
        terms = iq_learn_terms(
            net(held.obs),
            held.actions,
            net(held.next_obs),
            held.not_terminated,
            gamma=cfg.gamma,
            alpha=cfg.alpha,
            chi2_c=cfg.chi2_c,
            regularise_all=cfg.regularise_all,
        )
        return terms["expert"] + terms["value"] + terms["chi2"]

    def _collect(
        self, collector: ReplayCollector, until: int, budget: int, rng: np.random.Generator
    ) -> None:
        """Step the envs until ``until`` of the ``budget`` env steps are used."""
        problem = collector.problem
        while collector.can_step() and budget - problem.steps_left + collector.num_envs <= until:
            if budget - problem.steps_left < self.config.random_steps:
                actions = rng.integers(0, self.n_actions, size=collector.num_envs)
            else:
                with torch.no_grad():
                    q = self.net(observation_tensor(collector.obs)).numpy()
                actions = act_from_values(q, False, self.config.alpha, rng)
            collector.step(actions)

    def _update(
        self,
        net,
        target,
        optimizer,
        demos: DemoArrays,
        collector: ReplayCollector | None,
        rng: np.random.Generator,
        inputs: dict[str, torch.Tensor] | None = None,
    ) -> dict[str, float]:
        """One gradient step; ``inputs``: the demonstrations' encoded grids
        (:func:`~basis_bench.agents.training.encoded_inputs`), which spare encoding them again
        (the same values)."""
        cfg = self.config
        online = collector is not None and collector.buffer.size > 0
        n_expert = cfg.batch_size // 2 if online else cfg.batch_size
        idx = demos.sample_indices(rng, n_expert)  # the draws of demos.sample
        e = demos.batch(idx)
        rows = torch.from_numpy(np.asarray(idx, dtype=np.int64))
        b = {"obs": e["obs"], "next_obs": e["next_obs"]}
        b.update({key: values[rows] for key, values in (inputs or {}).items()})
        actions, not_terminated = e["actions"], e["not_terminated"]
        if online:
            p = collector.buffer.sample(cfg.batch_size - len(actions))
            for key in ("obs", "next_obs"):
                b[key] = torch.cat([b[key], p[key]])
                if key + "_input" in b:
                    policy_input = net.trunk.encode(p[key])
                    b[key + "_input"] = torch.cat([b[key + "_input"], policy_input])
            actions = torch.cat([actions, p["actions"]])
            not_terminated = torch.cat([not_terminated, 1.0 - p["terminated"]])
        expert = torch.arange(len(actions)) < len(e["actions"])
        n = len(actions)
        if target is None:  # one pass for s and s', the gradient reaches V(s')
            both = {k: torch.cat([b[k], b["next_" + k]]) for k in ("obs", "obs_input") if k in b}
            both = action_net_forward(net, both, "obs")
            q, next_q = both[:n], both[n:]
        else:
            q = action_net_forward(net, b, "obs")
            with torch.no_grad():
                next_q = action_net_forward(target, b, "next_obs")
        terms = iq_learn_terms(
            q,
            actions,
            next_q,
            not_terminated,
            gamma=cfg.gamma,
            alpha=cfg.alpha,
            chi2_c=cfg.chi2_c,
            expert=expert,
            regularise_all=cfg.regularise_all,
        )
        loss = terms["expert"] + terms["value"] + terms["chi2"]
        gradient_step(optimizer, loss, net.parameters(), cfg.max_grad_norm)
        with torch.no_grad():
            accuracy = (q[expert].argmax(1) == actions[expert]).float().mean()
            expert_reward = -terms["expert"]
        return {
            "loss": loss.item(),
            "value_term": terms["value"].item(),
            "chi2_term": terms["chi2"].item(),
            "expert_reward": expert_reward.item(),
            "accuracy": accuracy.item(),
        }

    # ------------------------------------------------------------------ inference
    def q_values(self, obs) -> np.ndarray:
        """``Q(s, .)`` for a batch of plain observations, ``(N, |A|)``."""
        if self.net is None:
            raise RuntimeError(f"{self.name}: call fit(problem) first")
        return batched(self.net, obs)

    def act_batch(self, obs, rng: Generators) -> np.ndarray:
        return act_from_values(self.q_values(obs), self.config.act_greedy, self.config.alpha, rng)

    def reward(self, obs, actions, next_obs) -> np.ndarray:
        """``Q(s, a) - gamma * V(s')`` (see the module docstring)."""
        if self.net is None:
            raise RuntimeError(f"{self.name}: call fit(problem) first")
        cfg, net = self.config, self.net
        return batched(
            lambda o, a, o2: implicit_reward(
                net(o), a, net(o2), torch.ones(len(a)), cfg.gamma, cfg.alpha
            ),
            obs,
            np.asarray(actions, dtype=np.int64),
            next_obs,
        )


class IQLearnOfflineAgent(IQLearnAgent):
    """IQ-Learn on the demonstrations alone (see the module docstring): no env step whatever
    the budget. Registered as ``iq-learn-offline``."""

    name: ClassVar[str] = "iq-learn-offline"
    config_class: ClassVar[type] = IQLearnOfflineConfig
