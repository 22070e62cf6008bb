"""One cell, start to finish: pre-train (or load the shared state), fit, evaluate, record.

The metrics of an ``ok`` record (``record["metrics"]``, format ``basis-bench-result/2``); every
score is on the run seed's evaluation episodes or coverage set, shared by every agent:

================================  ===============================================================
``reoptimised_value_difference``  the learner's ceiling minus the true return of the fixed
                                  re-optimising learner (:mod:`basis_bench.reoptimise`) planning
                                  on the agent's inferred reward, mean over the evaluation
                                  episodes (lower is better; null without a reward)
``reoptimised_returns``           that learner's per-episode true returns (``_return``: mean)
``ceiling_returns``               the learner's on the true reward (``ceiling_return``: mean)
``reoptimised_normalised_score``  (reoptimised - random) / (ceiling - random); null: undefined
``imitation_value_difference``    the expert's mean true return minus the agent's own policy's
                                  (the agent's imitation of the expert; lower is better)
``agent_return(s)``               the agent policy's true returns (mean, per episode)
``expert_return(s)``              the expert's on the same episodes (``random_return``: the
                                  uniform random policy's mean)
``normalised_score``              (agent - random) / (expert - random); null when undefined
``epic_distance``                 EPIC distance of the inferred reward to the true one on the
                                  coverage set (0 equivalent up to scaling and shaping, 0.707
                                  uncorrelated; null: no reward, or EPIC off)
``reward_pearson``                Pearson correlation with the true reward there
``reward_affine_mse``             MSE after the best positive affine fit, over var(true): 0
                                  perfect, 1 no better than a constant
``reward_mse_raw``                the paper's raw reward MSE there (scale-dependent)
``reward_scores``                 every field of :class:`~basis_bench.metrics.RewardScores`
``action_agreement``              share of held-out expert states where the policy takes the
                                  expert's action (greedy ``act`` with a fixed generator)
``feature_gap``                   || mu_E - mu_pi ||, discounted feature expectations (gamma 0.99)
``behaviour``                     fruit colour shares or lane occupancy, agent and expert, and
                                  the TV distance between them
================================  ===============================================================

Reward metrics are null for agents without a reward (``has_reward = False``). An agent whose
``reward()`` returns NaN, infinite values or not one value per transition fails its cell at
stage ``reward-check`` (the first coverage transitions), ``reward-scores`` or ``reoptimise``,
with the message saying what it returned. ``record["reference"]`` carries the reference's
policy and reward rows (:meth:`~basis_bench.harness.data.Reference.summary`).
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np

from basis_bench.harness.data import (
    GAMMA,
    REOPTIMISE_MEMO,
    agent_reward_function,
    demo_dataset_id,
    expert_demonstration_source,
    load_reference,
    memoised_reward,
    rollouts,
    score_reward,
)
from basis_bench.harness.records import RECORD_FORMAT, agent_code, provenance, settings_sha256
from basis_bench.harness.spec import Cell, SweepSpec, budgets_to_dict
from basis_bench.io import sha256_arrays

__all__ = ["Paths", "run_cell"]

Report = Callable[[str, float | None], None]
"""``report(stage, fraction)``: progress inside a cell (``fraction`` in [0, 1] or None)."""


class Paths:
    """Where a sweep keeps things: ``sweep_dir`` for records and references; the results root
    (its parent) for datasets and pre-trained states shared by sweeps."""

    def __init__(self, sweep_dir: str | Path, root: str | Path | None = None):
        self.sweep_dir = Path(sweep_dir)
        self.root = Path(root) if root is not None else self.sweep_dir.parent
        self.datasets = self.root / "datasets"
        self.cache = self.root / "cache"

    def to_dict(self) -> dict:
        return {"sweep_dir": str(self.sweep_dir), "root": str(self.root)}


REWARD_CHECK_ROWS = 64
"""Coverage transitions the inferred reward is checked on before it is scored or planned on."""


def _reward_metrics(
    agent, cell: Cell, reference, settings: dict, report: Report, stages, timing: dict
) -> dict:
    """Re-optimised value difference and reward scores of ``agent``'s inferred reward (all
    null without one). ``stages(name)`` names the stage that is running, for a failure;
    ``timing["reoptimise_s"]`` (``reoptimise_cpu_s``) gets the re-optimisation's seconds
    (this process's CPU seconds), ``reoptimise_reward_batches`` the learner's reward batches,
    ``reward_scores_cpu_s`` the reward scores' CPU seconds (measurements: the cost plan does
    not split its phases by them yet, ``docs/decisions.md``)."""
    from basis_bench.metrics import normalised_score
    from basis_bench.reoptimise import reoptimised_policy

    ceiling = reference.data["policies"]["learner-ceiling"]["returns"]
    out = {
        "reoptimised_value_difference": None,
        "reoptimised_return": None,
        "reoptimised_returns": None,
        "reoptimised_normalised_score": None,
        "ceiling_return": float(np.mean(ceiling)),
        "ceiling_returns": ceiling,
        "epic_distance": None,
        "reward_pearson": None,
        "reward_affine_mse": None,
        "reward_mse_raw": None,
        "reward_scores": None,
    }
    if not getattr(agent, "has_reward", False):
        return out
    reward_fn = agent_reward_function(agent)
    coverage = reference.coverage
    stages("reward-check")
    rows = slice(0, min(REWARD_CHECK_ROWS, len(coverage)))
    reward_fn(coverage.obs[rows], coverage.actions[rows], coverage.next_obs[rows])

    stages("reward-scores")
    report("reward scores", None)
    c0 = time.process_time()
    scores = score_reward(reward_fn, coverage, settings, cell.seed)
    timing["reward_scores_cpu_s"] = time.process_time() - c0
    out.update(
        epic_distance=scores["epic"],
        reward_pearson=scores["pearson"],
        reward_affine_mse=scores["affine_mse"],
        reward_mse_raw=scores["mse"],
        reward_scores=scores,
    )

    stages("reoptimise")
    report("re-optimising", 0.0)
    t0, c0 = time.perf_counter(), time.process_time()
    learner = reoptimised_policy(cell.env_id, memoised_reward(reward_fn, REOPTIMISE_MEMO))
    rollout = rollouts(
        cell.env_id,
        cell.task,
        learner,
        cell.seed,
        len(ceiling),
        on_episode=lambda i, n: report("re-optimising", i / n),
        share_env=True,  # the learner plans in copies of the env; it sees only reward_fn
    )
    timing["reoptimise_s"] = time.perf_counter() - t0
    timing["reoptimise_cpu_s"] = time.process_time() - c0
    timing["reoptimise_reward_batches"] = learner.reward_batches
    random_returns = reference.data["policies"]["random"]["returns"]
    try:
        score = normalised_score(rollout.returns, ceiling, random_returns)
    except ValueError:
        score = None
    out.update(
        reoptimised_value_difference=float(np.mean(ceiling) - np.mean(rollout.returns)),
        reoptimised_return=float(np.mean(rollout.returns)),
        reoptimised_returns=rollout.returns,
        reoptimised_normalised_score=score,
    )
    return out


def _behaviour_metrics(cell: Cell, reference: dict, rollout) -> dict:
    from basis_bench.metrics import (
        FRUIT_TERMS,
        feature_expectations,
        fruit_colour_shares,
        lane_occupancy,
        total_variation_distance,
    )

    expert = reference["expert_behaviour"]
    mu_agent = feature_expectations(rollout.episodes, GAMMA)
    out = {
        "feature_gap": float(np.linalg.norm(np.asarray(expert["feature_expectations"]) - mu_agent))
    }
    behaviour = {}
    if "fruit_counts" in expert:
        agent_shares = fruit_colour_shares(rollout.episodes)
        counts = np.asarray(expert["fruit_counts"], dtype=float)
        expert_shares = counts / counts.sum() if counts.sum() > 0 else np.full(3, np.nan)
        behaviour = {
            "kind": "fruit_colour_shares",
            "labels": list(FRUIT_TERMS),
            "agent": agent_shares.shares.tolist(),
            "expert": expert_shares.tolist(),
            "agent_counts": agent_shares.counts.tolist(),
        }
        if not agent_shares.empty and counts.sum() > 0:
            behaviour["tv_distance"] = total_variation_distance(agent_shares.shares, expert_shares)
    elif "lanes" in expert and rollout.lanes is not None:
        agent_lanes = np.concatenate(rollout.lanes)
        n_lanes = int(max(np.max(agent_lanes, initial=0), max(expert["lanes"], default=0))) + 1
        a = lane_occupancy(agent_lanes, n_lanes)
        e = lane_occupancy(np.asarray(expert["lanes"], dtype=np.int64), n_lanes)
        behaviour = {
            "kind": "lane_occupancy",
            "labels": list(a.labels),
            "agent": a.shares.tolist(),
            "expert": e.shares.tolist(),
            "tv_distance": total_variation_distance(a.shares, e.shares),
        }
    out["behaviour"] = behaviour
    return out


def run_cell(
    cell: Cell,
    spec: SweepSpec,
    paths: Paths,
    *,
    report: Report | None = None,
    note: Callable[[str], None] | None = None,
    agent_progress: bool = False,
) -> dict:
    """Run one cell and return its record (``status`` ``"failed"`` with the traceback when any
    stage raises; nothing escapes but ``KeyboardInterrupt``/``SystemExit``). ``note(line)`` is
    told what a person should see (a corrupt cached state that is rebuilt)."""
    import torch

    from basis_bench.agents import make_irl_problem, make_pretraining_suite, pretrain_or_load
    from basis_bench.demos import load_demonstrations
    from basis_bench.harness.agents import resolve_agent
    from basis_bench.metrics import normalised_score, value_summary

    report = report or (lambda stage, fraction=None: None)
    settings = spec.cell_settings(cell)
    budgets = spec.budgets_for(cell.env_id)
    record: dict = {
        "format": RECORD_FORMAT,
        "profile": spec.profile,
        "cell_id": cell.cell_id,
        "cell": cell.to_dict(),
        "settings": settings,
        "settings_sha256": settings_sha256(cell, settings),
        "status": "failed",
        "metrics": None,
        "error": None,
        "budgets": budgets_to_dict(budgets),
        "budgets_used": {
            "pretrain_env_steps": None,
            "irl_env_steps": None,
            "irl_gradient_steps": None,
            "irl_best_step": None,
        },
        "timing": {},
        "agent": {"spec": cell.agent},
        "dataset": None,
        "provenance": provenance(),
    }
    start, cpu = time.perf_counter(), time.process_time()
    stage = "setup"
    try:
        torch.manual_seed(cell.seed)
        cls = resolve_agent(cell.agent)
        record["provenance"]["agent_code"] = agent_code(cls)
        agent = cls(cell.env_id, cell.seed, dict(spec.agent_configs.get(cell.agent, {})) or None)
        config = getattr(agent, "config", None)
        record["agent"].update(
            name=getattr(agent, "name", cls.__name__),
            **{"class": f"{cls.__module__}:{cls.__qualname__}"},
            has_reward=bool(getattr(agent, "has_reward", False)),
            config=config.to_dict() if hasattr(config, "to_dict") else None,
        )

        stage = "pretrain"
        report("pre-training", None)
        suite = make_pretraining_suite(
            cell.env_id,
            budgets.pretrain_env_steps,
            cell.seed,
            demonstration_source=expert_demonstration_source(cell.env_id, paths.datasets),
            progress=agent_progress,
        )
        c0 = time.process_time()
        pre = pretrain_or_load(agent, suite, paths.cache, warn=note)
        record["timing"].update(pretrain_s=pre.seconds, pretrain_cached=pre.cached)
        record["timing"]["pretrain_cpu_s"] = time.process_time() - c0
        record["budgets_used"]["pretrain_env_steps"] = None if pre.cached else suite.steps_used
        record["pretrain"] = {
            "cached": pre.cached,
            "state_file": None if pre.path is None else pre.path.name,
            "demonstrations_used": list(suite.demonstrations_used),
        }

        stage = "fit"
        report("fitting", None)
        dataset_id = demo_dataset_id(cell.env_id, cell.task, cell.seed)
        demos = load_demonstrations(
            dataset_id, root=paths.datasets, env_id=cell.env_id, transitions=cell.n_demos
        )
        record["dataset"] = {
            "dataset_id": dataset_id,
            "data_sha256": demos.info.data_sha256,
            "selection_sha256": sha256_arrays(
                demos.observations, demos.actions, demos.next_observations
            ),
            "selection": demos.info.selection,
            "transitions": len(demos),
            "episodes": demos.n_episodes,
            "dataset_transitions": demos.info.dataset_transitions,
        }
        problem = make_irl_problem(
            cell.env_id,
            demos,
            env_steps=budgets.irl_env_steps,
            gradient_steps=budgets.irl_gradient_steps,
            early_stopping=budgets.irl_early_stopping,
            seed=cell.seed,
            progress=agent_progress,
        )
        validation = problem.validation_demonstrations
        record["dataset"].update(
            validation_transitions=0 if validation is None else len(validation),
            validation_episodes=0 if validation is None else validation.n_episodes,
        )
        t0, c0 = time.perf_counter(), time.process_time()
        agent.fit(problem)
        record["timing"]["fit_s"] = time.perf_counter() - t0
        record["timing"]["fit_cpu_s"] = time.process_time() - c0
        record["budgets_used"].update(
            irl_env_steps=problem.steps_used,
            irl_gradient_steps=problem.gradient_steps_used,
            irl_best_step=problem.best_step,
        )

        stage = "evaluate"
        t0, c0 = time.perf_counter(), time.process_time()
        reference = load_reference(paths.sweep_dir, cell.env_id, cell.task, cell.seed)
        data, held = reference.data, reference.heldout
        record["reference"] = reference.summary()
        report("evaluating", 0.0)
        c1 = time.process_time()
        rollout = rollouts(
            cell.env_id,
            cell.task,
            agent,
            cell.seed,
            len(data["expert_returns"]),
            on_episode=lambda i, n: report("evaluating", i / n),
            lockstep=spec.eval_lockstep,
        )
        record["timing"]["eval_episodes_cpu_s"] = time.process_time() - c1
        summary = value_summary(data["expert_returns"], rollout.returns, data["random_returns"])
        try:
            score = normalised_score(
                rollout.returns, data["expert_returns"], data["random_returns"]
            )
        except ValueError:
            score = None
        agreement = float(
            np.mean(agent.act_batch(held["obs"], np.random.default_rng(0)) == held["actions"])
            if hasattr(agent, "act_batch")
            else np.mean(
                [
                    agent.act(o, np.random.default_rng(0)) == a
                    for o, a in zip(held["obs"], held["actions"])
                ]
            )
        )
        metrics = {
            "agent_return": summary.agent_mean,
            "agent_returns": rollout.returns,
            "expert_return": summary.expert_mean,
            "expert_returns": list(data["expert_returns"]),
            "random_return": summary.random_mean,
            "imitation_value_difference": summary.value_difference,
            "normalised_score": score,
            "action_agreement": agreement,
        }

        def stages(name: str) -> None:
            nonlocal stage
            stage = name

        metrics.update(
            _reward_metrics(agent, cell, reference, settings, report, stages, record["timing"])
        )
        stage = "evaluate"
        metrics.update(_behaviour_metrics(cell, data, rollout))
        record["timing"]["eval_s"] = time.perf_counter() - t0
        record["timing"]["eval_cpu_s"] = time.process_time() - c0
        record["metrics"] = metrics
        record["status"] = "ok"
    except Exception as error:  # recorded; the sweep goes on
        record["error"] = {
            "type": type(error).__name__,
            "message": str(error),
            "traceback": traceback.format_exc(),
            "stage": stage,
        }
    record["timing"]["wall_s"] = time.perf_counter() - start
    record["timing"]["cpu_s"] = time.process_time() - cpu
    return record
