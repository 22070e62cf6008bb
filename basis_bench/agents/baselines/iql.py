"""``iql``: deep inverse Q-learning (Kalweit et al. 2020, "Deep Inverse Q-learning with
Constraints"), the paper's IQL baseline.

Only the authors' tabular code is public; this is the deep variant written from the paper's
equations (see :mod:`~basis_bench.agents.baselines.losses` for them). Four networks, each the
paper's trunk and head of the env with ``|A|`` outputs
(:class:`~basis_bench.agents.networks.ActionNet`):

* ``rho``: a behaviour classifier, ``log pi(a|s) = log_softmax(rho(s))[a]``, cross-entropy on
  the demonstrations;
* ``Q^Sh``: the shifted Q-function, regressed at the demonstrated action to
  ``gamma * max_b Q~(s', b)``;
* ``r``: the reward, regressed at every action ``b`` to the closed form
  ``eta(s, b) + 1/(n-1) sum_{c != b} (r~(s, c) - eta(s, c))`` with ``eta = log pi - Q^Sh``;
* ``Q``: regressed at every action to ``r~(s, b) + Q^Sh(s, b)`` (``Q = r + Q^Sh``), at the
  demonstrated action to the sampled ``r~(s, a) + gamma * max_b Q~(s', b)``;

with Polyak target networks ``Q~`` and ``r~``. All four train together, one regression each per
gradient step, on batches of demonstration transitions ``(s, a, s')``; no environment steps, no
pre-training. Regressing ``r`` and ``Q`` at every action is what the closed form allows (the
classifier and ``Q^Sh`` give ``eta`` for every action); with the demonstrated action's entry
alone, the other entries keep their initial values and a greedy read-out picks among them.

The policy is greedy, as Kalweit et al. act: ``argmax_b`` of ``Q(s, b)`` (``readout="q"``) or of
``r(s, b) + Q^Sh(s, b)`` (``readout="reward+shifted_q"``); the default was chosen on the ``val``
task (``docs/decisions.md``). The inferred reward is ``r(s, a)``, which the method defines only
up to potential-based shaping.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from basis_bench.agents.baselines.losses import iql_losses
from basis_bench.agents.basis import BasisConfig
from basis_bench.agents.common import (
    ActsInBatches,
    Generators,
    NoPretraining,
    batched,
    build_action_nets,
    check_problem,
    resolve_gradient_steps,
)
from basis_bench.agents.protocol import Agent, AgentConfig, IRLProblem
from basis_bench.agents.training import (
    DemoArrays,
    action_net_forward,
    encoded_inputs,
    fit_updates,
    soft_update,
)

__all__ = ["IQLAgent", "IQLConfig"]

NETWORKS = ("classifier", "shifted_q", "reward", "q")
READOUTS = ("q", "reward+shifted_q")
"""What the greedy policy maximises: ``Q(s, .)``, or ``r(s, .) + Q^Sh(s, .)``."""


@dataclass(frozen=True)
class IQLConfig(AgentConfig):
    """Deep inverse Q-learning hyperparameters (:meth:`for_env` gives an env's defaults).

    Sources: "BASIS" is :class:`~basis_bench.agents.basis.BasisConfig` (the paper: "the same
    hyperparameters as BASIS when applicable"; no deep IQL code is public to take defaults
    from); "Kalweit" is the method's paper; "ours" is a choice of this implementation.
    """

    fruit_encoding: str = BasisConfig.fruit_encoding  # BASIS: the same trunk input
    fruit_view: int = BasisConfig.fruit_view  # BASIS
    gamma: float = BasisConfig.gamma  # BASIS: the expert's discount
    gradient_steps: int = BasisConfig.irl_gradient_steps  # BASIS irl_gradient_steps
    batch_size: int = BasisConfig.irl_batch_size  # BASIS irl_batch_size
    learning_rate: float = 3e-3  # ours: all 4 nets; chosen on val of 3e-4, 1e-3, 3e-3
    target_tau: float = BasisConfig.irl_target_tau  # BASIS irl_target_tau (Polyak)
    log_prob_floor: float = -10.0  # ours: log pi >= -10 keeps the regression targets bounded
    max_grad_norm: float = BasisConfig.max_grad_norm  # BASIS, per network
    readout: str = "reward+shifted_q"  # Kalweit: greedy on r + Q^Sh (or on Q); chosen on val

    DEFAULTS_KEY: ClassVar[str] = "iql"  # per-env defaults: the env cards' agent_defaults

    def __post_init__(self) -> None:
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma}")
        if self.readout not in READOUTS:
            raise ValueError(f"readout={self.readout!r}; valid: {', '.join(READOUTS)}")


class IQLAgent(NoPretraining, ActsInBatches, Agent):
    """Deep inverse Q-learning (see the module docstring). Registered as ``iql``."""

    name: ClassVar[str] = "iql"
    has_reward: ClassVar[bool] = True
    config_class: ClassVar[type] = IQLConfig

    def __init__(self, env_id: str, seed: int, config=None):
        super().__init__(env_id, seed, config)
        self.nets: dict[str, nn.Module] | None = None
        self.fit_log: list[dict] = []

    def fit(self, problem: IRLProblem) -> None:
        cfg = self.config
        check_problem(self, problem)
        demos = DemoArrays.from_demonstrations(problem.demonstrations)
        nets = dict(zip(NETWORKS, build_action_nets(self, len(NETWORKS)), strict=True))
        for net in nets.values():
            net.train()
        targets = {k: copy.deepcopy(nets[k]).requires_grad_(False) for k in ("reward", "q")}
        optimizer = torch.optim.Adam(
            [{"params": list(net.parameters())} for net in nets.values()], lr=cfg.learning_rate
        )
        steps = resolve_gradient_steps(problem, cfg.gradient_steps)
        rng = np.random.default_rng([self.seed, 3])
        self.nets, self.fit_log = nets, []
        inputs = encoded_inputs(nets["q"], demos)  # the grids encoded once (the same trunks)

        def sample() -> dict[str, torch.Tensor]:
            idx = demos.sample_indices(rng, cfg.batch_size)  # the draws of demos.sample
            rows = torch.from_numpy(np.asarray(idx, dtype=np.int64))
            return {**demos.batch(idx), **{k: v[rows] for k, v in inputs.items()}}

        def heldout(held: DemoArrays) -> torch.Tensor:
            # The behaviour classifier's cross-entropy: the one term fit to the data itself. The
            # other three regress towards targets that move with the networks (the closed form
            # from the classifier, Q's bootstrap), so their held-out value rises while the
            # policy improves (docs/decisions.md, "IQL's held-out loss").
            return self.losses(nets, targets, held.batch(np.arange(len(held))))[0]["classifier"]

        with fit_updates(
            problem,
            self.fit_log,
            steps,
            description=f"{self.name} fit",
            heldout_loss=heldout,
            state=[*nets.values(), *targets.values()],
        ) as loop:
            for _ in loop:
                loop.record(self.update(nets, targets, optimizer, sample()))
        for net in nets.values():
            net.eval()

    def update(self, nets: dict, targets: dict, optimizer, b: dict) -> dict[str, float]:
        """One gradient step of the four regressions on a batch of demonstrations."""
        cfg = self.config
        losses, outputs = self.losses(nets, targets, b)
        optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        for net in nets.values():  # clipped apart: one network's scale never damps another's
            nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
        optimizer.step()
        for k, target in targets.items():
            soft_update(target, nets[k], cfg.target_tau)
        with torch.no_grad():
            accuracy = (outputs["q"].argmax(1) == b["actions"]).float().mean()
            r_plus_shift = outputs["reward"] + outputs["shifted_q"]
            shifted_accuracy = (r_plus_shift.argmax(1) == b["actions"]).float().mean()
        return {
            **{f"{k}_loss": v.item() for k, v in losses.items()},
            "q_accuracy": accuracy.item(),
            "reward_shifted_q_accuracy": shifted_accuracy.item(),
        }

    def losses(self, nets: dict, targets: dict, b: dict) -> tuple[dict, dict]:
        """``(the four regressions' losses and their total, each network's outputs)`` on a
        batch of demonstrations (with ``obs_input`` and ``next_obs_input``, the encoded grids
        of :func:`~basis_bench.agents.training.encoded_inputs`, the networks start from
        those)."""
        cfg = self.config
        with torch.no_grad():
            next_q_target = action_net_forward(targets["q"], b, "next_obs")
            reward_target = action_net_forward(targets["reward"], b, "obs")
        outputs = {k: action_net_forward(nets[k], b, "obs") for k in NETWORKS}
        losses = iql_losses(
            logits=outputs["classifier"],
            q_shift=outputs["shifted_q"],
            reward=outputs["reward"],
            q=outputs["q"],
            actions=b["actions"],
            next_q_target=next_q_target,
            reward_target=reward_target,
            not_terminated=b["not_terminated"],
            gamma=cfg.gamma,
            log_prob_floor=cfg.log_prob_floor,
        )
        return losses, outputs

    # ------------------------------------------------------------------ inference
    def _require(self) -> dict:
        if self.nets is None:
            raise RuntimeError(f"{self.name}: call fit(problem) first")
        return self.nets

    def q_values(self, obs) -> np.ndarray:
        """``Q(s, .)``, ``(N, |A|)``."""
        return batched(self._require()["q"], obs)

    def log_policy(self, obs) -> np.ndarray:
        """The behaviour classifier's ``log pi(.|s)``, ``(N, |A|)``."""
        net = self._require()["classifier"]
        return batched(lambda o: torch.log_softmax(net(o), dim=1), obs)

    def action_values(self, obs) -> np.ndarray:
        """What the policy maximises (``readout``): ``Q(s, .)`` or ``r(s, .) + Q^Sh(s, .)``."""
        if self.config.readout == "q":
            return self.q_values(obs)
        nets = self._require()
        return batched(lambda o: nets["reward"](o) + nets["shifted_q"](o), obs)

    def act_batch(self, obs, rng: Generators) -> np.ndarray:
        """The greedy action (``rng`` is not used: the policy is deterministic)."""
        return self.action_values(obs).argmax(1)

    def reward(self, obs, actions, next_obs) -> np.ndarray:
        """``r(s, a)`` of the reward network (``next_obs`` is not used)."""
        net = self._require()["reward"]
        return batched(
            lambda o, a: net(o).gather(1, a[:, None]).squeeze(1),
            obs,
            np.asarray(actions, dtype=np.int64),
        )
