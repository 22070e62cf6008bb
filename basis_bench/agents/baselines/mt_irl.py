"""``mt-irl``: the paper's multi-task IRL pre-training baseline (Section 5, "Baselines").

"We create a multi-task IRL pre-training baseline by applying the same network architecture and
BC and ITD losses as our own method (essentially performing our IRL phase (Algorithm 2) during
pre-training as well)." So this agent *is* BASIS with its pre-training replaced:

* **pre-training**: BASIS's IRL step (:meth:`BasisAgent.irl_step
  <basis_bench.agents.basis.BasisAgent.irl_step>`, imported, not copied: BC on
  ``psi(s, ., k)^T w_k / T`` and the vector ITD loss) on *expert demonstrations of each
  pre-training task* ``k`` (``suite.expert_demonstrations(k, ...)``), on BASIS's
  :class:`~basis_bench.agents.basis.SuccessorFeatureNet`: one shared trunk, ``phi(s, .)``,
  ``psi(s, ., k)`` with task ``k``'s one-hot (the input BASIS pre-trains on) and one ``w_k`` per
  task. Gradient steps cycle over the tasks, one task's batch per step. No reward is available,
  so the cumulants ``phi`` can only be shaped by ITD: by default (``pretrain_finetune_phi``)
  the ITD loss trains them, which makes ``phi^T w_k`` the one-step reward that keeps
  ``psi^T w_k`` Bellman-consistent (frozen, they would stay their random initialisation).
  No environment step is taken.
* **IRL** on the test task's demonstrations: BASIS's own ``fit``, unchanged (``psi_e`` from
  pre-training, ``w_e`` the mean of the ``w_k``, the best-fitting task code, BC + ITD, ``phi``
  frozen by default); reward ``phi(s, a)^T w_e``.

**Its cost is demonstrations**, which BASIS avoids: ``pretrain_demo_transitions`` expert
transitions of every pre-training task. What the suite gave is kept with the pre-trained state
(so a cached state still knows it) as :attr:`MultiTaskIRLAgent.pretrain_demonstrations`.

**Budget**: ``pretrain_gradient_steps=None`` (default) makes as many pre-training gradient steps
as BASIS's pre-training makes with the suite's env-step budget (:func:`basis_pretrain_updates`:
one update per ``env_steps_per_update`` env steps after ``learning_starts``), so both pre-train
with the same number of updates of the same network.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from basis_bench.agents.basis import BasisAgent, BasisConfig
from basis_bench.agents.common import check_suite
from basis_bench.agents.protocol import AgentConfig, PretrainingSuite
from basis_bench.agents.training import DemoArrays, logged_updates

__all__ = ["MTIRLConfig", "MultiTaskIRLAgent", "basis_pretrain_updates"]


def basis_pretrain_updates(env_id: str, env_steps: int, config: BasisConfig | None = None) -> int:
    """The number of gradient steps BASIS's pre-training makes with an env-step budget of
    ``env_steps`` (``config``: BASIS's config, default that of ``env_id``)."""
    cfg = BasisConfig.for_env(env_id) if config is None else config
    num_envs = min(cfg.num_envs, max(env_steps, 1))
    vector_steps = env_steps // num_envs
    if vector_steps < 1:
        return 0
    first = math.ceil(min(cfg.learning_starts, env_steps // 2) / num_envs)  # first update's step
    return int(max(vector_steps - max(first, 1) + 1, 0) * num_envs / cfg.env_steps_per_update)


@dataclass(frozen=True)
class MTIRLConfig(AgentConfig):
    """Multi-task IRL pre-training hyperparameters (:meth:`for_env` gives an env's defaults).

    The network and every ``irl_*`` field are BASIS's (:class:`~basis_bench.agents.basis.
    BasisConfig`, same names and defaults, but the IRL rates, chosen on val), since both phases
    run BASIS's IRL step. The ``pretrain_*`` fields are the multi-task IRL pre-training's; their
    sources are noted.
    """

    # ---------------------------------------------------------------- network (BASIS)
    cumulants: int = BasisConfig.cumulants
    fruit_encoding: str = BasisConfig.fruit_encoding
    fruit_view: int = BasisConfig.fruit_view
    gamma: float = BasisConfig.gamma
    max_grad_norm: float = BasisConfig.max_grad_norm
    # ---------------------------------------------------------------- multi-task IRL pre-training
    pretrain_demo_transitions: int = 10_000  # ours: per task, as many as the test task's default
    pretrain_gradient_steps: int | None = None  # None: BASIS's update count for the budget
    pretrain_batch_size: int = BasisConfig.batch_size  # BASIS's pre-training batch
    # Pre-training rates: the lowest held-out BC loss on the pre-training tasks' own
    # demonstrations (the last 10%) over 1e-4 .. 3e-3 (w_k at 10x), seed 0; Fruit's here, the
    # driving envs' on their cards. At BASIS's IRL rates (3e-3 / 3e-2, which they followed until
    # 2026-12-23) the pre-training collapsed to a state-blind policy on Fruit and Roundabout
    # (held-out loss flat at the action marginal's); docs/decisions.md.
    pretrain_learning_rate: float = 1e-4  # trunk and psi
    pretrain_w_learning_rate: float = 1e-3  # each w_k
    pretrain_phi_learning_rate: float = 1e-4  # ours: phi from scratch
    pretrain_finetune_phi: bool = True  # ours: ITD trains phi (see the module docstring)
    # ---------------------------------------------------------------- IRL (BASIS's step)
    irl_gradient_steps: int = BasisConfig.irl_gradient_steps
    irl_batch_size: int = BasisConfig.irl_batch_size
    # Its own rates, chosen on Fruit's val over 3e-4 .. 1e-2 (w_e at 10x); they followed
    # BASIS's 3e-3 / 3e-2 until 2026-12-24 (docs/decisions.md).
    irl_learning_rate: float = 1e-3
    irl_w_learning_rate: float = 1e-2
    irl_phi_learning_rate: float = BasisConfig.irl_phi_learning_rate
    irl_bc_temperature: float = BasisConfig.irl_bc_temperature  # also pre-training's BC
    irl_itd_weight: float = BasisConfig.irl_itd_weight  # also pre-training's ITD weight
    irl_finetune_phi: bool = BasisConfig.irl_finetune_phi
    irl_task_code: str = BasisConfig.irl_task_code
    irl_target_tau: float = BasisConfig.irl_target_tau  # also pre-training's target
    act_greedy: bool = BasisConfig.act_greedy

    DEFAULTS_KEY: ClassVar[str] = "mt-irl"  # per-env defaults: the env cards' agent_defaults

    SHARED_WITH_PRETRAINING: ClassVar[tuple[str, ...]] = (
        "irl_bc_temperature",
        "irl_itd_weight",
        "irl_target_tau",
    )
    """``irl_*`` fields that pre-training uses too (so they are in its cache key)."""

    def __post_init__(self) -> None:
        if self.irl_task_code not in ("best", "mean"):
            raise ValueError(f"irl_task_code={self.irl_task_code!r}; valid: 'best', 'mean'")
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma}")
        if self.pretrain_demo_transitions < 1:
            raise ValueError("pretrain_demo_transitions must be positive")
        if self.pretrain_gradient_steps is not None and self.pretrain_gradient_steps < 0:
            raise ValueError("pretrain_gradient_steps must be None or >= 0")


class MultiTaskIRLAgent(BasisAgent):
    """Multi-task IRL pre-training, then BASIS's IRL (see the module docstring). Registered as
    ``mt-irl``."""

    name: ClassVar[str] = "mt-irl"
    has_reward: ClassVar[bool] = True
    uses_pretraining_demonstrations: ClassVar[bool] = True
    config_class: ClassVar[type] = MTIRLConfig

    def __init__(self, env_id: str, seed: int, config=None):
        super().__init__(env_id, seed, config)
        self.pretrain_demonstrations: list[dict] = []
        self.pretrain_gradient_steps: int | None = None

    def pretrain_key(self) -> dict:
        return {
            k: v
            for k, v in dataclasses.asdict(self.config).items()
            if not k.startswith(("irl_", "act_")) or k in MTIRLConfig.SHARED_WITH_PRETRAINING
        }

    def pretrained_state(self) -> dict | None:
        state = super().pretrained_state()
        if state is None:
            return None
        rows = [
            [d["task_index"], d["transitions"], d["episodes"]] for d in self.pretrain_demonstrations
        ]
        state["demonstrations"] = torch.tensor(rows, dtype=torch.long).reshape(-1, 3)
        state["gradient_steps"] = torch.tensor(int(self.pretrain_gradient_steps or 0))
        return state

    def load_pretrained_state(self, state: dict) -> None:
        super().load_pretrained_state(state)
        self.pretrain_demonstrations = [
            {"task_index": int(k), "transitions": int(t), "episodes": int(e)}
            for k, t, e in state["demonstrations"].tolist()
        ]
        self.pretrain_gradient_steps = int(state["gradient_steps"])

    @property
    def pretrain_demonstration_transitions(self) -> int:
        """Expert transitions of the pre-training tasks this agent consumed, in all."""
        return sum(d["transitions"] for d in self.pretrain_demonstrations)

    # ------------------------------------------------------------------ pre-training
    def pretrain(self, suite: PretrainingSuite) -> None:
        cfg = self.config
        check_suite(self, suite)
        if not suite.has_demonstrations:
            raise ValueError(
                f"{self.name} pre-trains on expert demonstrations of the pre-training tasks, "
                "but this suite offers none: build it with a demonstration_source "
                "(make_pretraining_suite(..., demonstration_source=...))"
            )
        steps = cfg.pretrain_gradient_steps
        if steps is None:
            steps = basis_pretrain_updates(self.env_id, suite.env_steps)
        num_tasks = suite.num_tasks
        first = len(suite.demonstrations_used)
        demos = [
            DemoArrays.from_demonstrations(
                suite.expert_demonstrations(k, transitions=cfg.pretrain_demo_transitions)
            )
            for k in range(num_tasks)
        ]
        self.pretrain_demonstrations = [dict(d) for d in suite.demonstrations_used[first:]]
        net = self._build(num_tasks)
        ws = [nn.Parameter(net.w.detach()[k].clone()) for k in range(num_tasks)]
        phi_net = net if cfg.pretrain_finetune_phi else copy.deepcopy(net).requires_grad_(False)
        target = copy.deepcopy(net).requires_grad_(False)
        groups = [
            {
                "params": list(net.trunk.parameters()) + list(net.psi_head.parameters()),
                "lr": cfg.pretrain_learning_rate,
            },
            {"params": ws, "lr": cfg.pretrain_w_learning_rate},
        ]
        if cfg.pretrain_finetune_phi:
            groups.append(
                {"params": list(net.phi_head.parameters()), "lr": cfg.pretrain_phi_learning_rate}
            )
        optimizer = torch.optim.Adam(groups)
        codes = torch.eye(num_tasks)
        rng = np.random.default_rng([self.seed, 1])
        # BASIS's irl_step reads the config: run it under the pre-training's settings.
        phase = dataclasses.replace(cfg, irl_finetune_phi=cfg.pretrain_finetune_phi)
        self.config, self.pretrain_log = phase, []
        try:
            with logged_updates(
                self.pretrain_log,
                steps,
                progress=suite.progress,
                description=f"{self.name} pre-training",
                every=250,
                counter="updates",
            ) as record:
                for step in range(steps):
                    k = step % num_tasks
                    self._irl = {
                        "psi": net,
                        "phi": phi_net,
                        "w": ws[k],
                        "code": codes[k],
                        "target": target,
                        "optimizer": optimizer,
                    }
                    record(self.irl_step(demos[k].sample(rng, cfg.pretrain_batch_size)))
        finally:
            self.config, self._irl = cfg, None
        with torch.no_grad():
            net.w.copy_(torch.stack([w.detach() for w in ws]))
        self.net = net.eval()
        self.pretrain_gradient_steps = steps
