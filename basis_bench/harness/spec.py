"""What a sweep is: cells, the sweep's settings, and the checks made before any work starts.

A **cell** is one ``(agent, env, task, number of demonstrations, seed)``; it produces one JSON
record. A :class:`SweepSpec` is the cross product of its agents, envs, demonstration counts and
seeds on one task of each env (``test`` for scoring; ``val`` for choosing settings, never
``test``), with the budgets and evaluation sizes every cell shares.

The number of demonstrations counts **transitions** (state-action pairs), as the paper does:
10,000 transitions are ~39 fruit episodes (256 steps) or ~333 highway episodes (30 steps).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from basis_bench.budgets import Budgets, EarlyStopping
from basis_bench.envs import env_card, env_ids, task_space
from basis_bench.metrics.coverage import RANDOM_SOURCE, expert_source
from basis_bench.rollouts import RUN_SEEDS

__all__ = [
    "seed_batches",
    "MAX_DEMONSTRATIONS",
    "SCORED_EXPERT",
    "SCORED_TASKS",
    "Cell",
    "SweepError",
    "SweepSpec",
    "budgets_from_dict",
    "budgets_to_dict",
    "check_budgets",
    "plannable_rows",
    "reference_reward_rows",
    "resolve_coverage_sources",
    "resolve_prior_tasks",
    "resolve_reoptimise_rows",
    "slug",
]

MAX_DEMONSTRATIONS = 100_000
"""The most demonstration transitions one cell may ask for: the harness writes one dataset per
(env, task, seed) that holds the sweep's largest count, and refuses counts past this size."""

TEST_TASK = "test"
SCORED_EXPERT = "expert"
"""A coverage source name for the scored task's expert (``expert/test`` or ``expert/val``), so a
profile's sources hold on either task."""
SCORED_TASKS = ("test", "val")
"""The tasks a sweep may run on: the test task scores agents; the validation task (disjoint from
the pre-training suite and the test task) is where every setting is chosen."""


class SweepError(ValueError):
    """A sweep cannot start: bad agent, env, profile, demonstration count or budget."""


def slug(text: str) -> str:
    """A file-name-safe form of an agent name or path (``a.b:C`` -> ``a.b-C``)."""
    return re.sub(r"[^A-Za-z0-9_.]+", "-", text).strip("-") or "agent"


@dataclass(frozen=True, order=True)
class Cell:
    """One evaluation: ``agent`` (a name, entry point or ``module:Class``) on ``env_id``'s
    ``task`` with ``n_demos`` demonstration transitions and run seed ``seed``."""

    agent: str
    env_id: str
    task: str
    n_demos: int
    seed: int

    @property
    def cell_id(self) -> str:
        """The deterministic record name of this cell (no extension)."""
        env = self.env_id.replace("/", "-")
        task = self.task.replace("/", "-")
        return f"{slug(self.agent)}--{env}--{task}--n{self.n_demos}--s{self.seed}"

    @property
    def group(self) -> tuple[str, str, str, int]:
        """Cells of one group share a pre-trained state (and run one after another)."""
        return (self.agent, self.env_id, self.task, self.seed)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping) -> Cell:
        return cls(
            agent=str(data["agent"]),
            env_id=str(data["env_id"]),
            task=str(data["task"]),
            n_demos=int(data["n_demos"]),
            seed=int(data["seed"]),
        )


def budgets_to_dict(budgets: Budgets) -> dict:
    return dataclasses.asdict(budgets)


def budgets_from_dict(data: Mapping) -> Budgets:
    stopping = data.get("irl_early_stopping")
    return Budgets(
        pretrain_env_steps=data["pretrain_env_steps"],
        irl_env_steps=data.get("irl_env_steps", 0),
        irl_gradient_steps=data.get("irl_gradient_steps"),
        irl_early_stopping=None if stopping is None else EarlyStopping(**stopping),
    )


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_budgets(env_id: str, budgets: Budgets) -> None:
    """Raise :class:`SweepError` for a budget no agent could run under."""
    problems = []
    if not _is_int(budgets.pretrain_env_steps) or budgets.pretrain_env_steps < 0:
        problems.append(f"pretrain_env_steps={budgets.pretrain_env_steps!r} (need an int >= 0)")
    if not _is_int(budgets.irl_env_steps) or budgets.irl_env_steps < 0:
        problems.append(f"irl_env_steps={budgets.irl_env_steps!r} (need an int >= 0)")
    if budgets.irl_gradient_steps is not None and (
        not _is_int(budgets.irl_gradient_steps) or budgets.irl_gradient_steps < 1
    ):
        problems.append(
            f"irl_gradient_steps={budgets.irl_gradient_steps!r} (need None or an int >= 1)"
        )
    if budgets.irl_early_stopping is not None:
        problems += [f"irl_early_stopping {p}" for p in budgets.irl_early_stopping.problems()]
    if problems:
        raise SweepError(f"impossible budgets for {env_id}: " + "; ".join(problems))


@dataclass(frozen=True)
class SweepSpec:
    """The settings of one sweep (see the module docstring).

    Attributes:
        agents: agent names, entry-point names or ``module:Class`` / ``path.py:Class`` paths.
        envs: environment ids.
        demos: demonstration counts (transitions).
        seeds: run seeds; seed ``s`` selects the demo, eval and pre-training seed streams of
            ``s`` (disjoint from one another, see :mod:`basis_bench.rollouts`).
        budgets: per-env budget overrides (default: the env card's ``paper`` budgets).
        eval_episodes: evaluation-stream episodes for the policy returns (agent, expert, random).
        heldout_episodes: expert episodes of the evaluation stream whose states score the
            action agreement (never seen by the agent); the inferred reward is scored on the
            coverage set instead.
        agent_configs: per-agent config overrides (agent -> {field: value}).
        epic: compute the EPIC distance (sample-based; a few seconds per cell).
        profile: the profile the spec came from (a label; ``None`` for a custom sweep).
        coverage_episodes: eval-stream episodes of every coverage source (the reward scores'
            fixed transition set, :mod:`basis_bench.metrics.coverage`), per (env, task, seed).
        coverage_sources: the coverage sources (``"expert/test"``, ``"expert/train/k"``,
            ``"random"``); ``None``: the documented mixture (the test expert, every pre-training
            task's expert and the random policy).
        prior_tasks: the pre-training tasks whose experts compete for the copy-the-prior
            reference row (each replayed on the scored task; the best by mean return);
            ``None``: every pre-training task.
        epic_transitions: coverage transitions in EPIC's Pearson step (seeded by the run seed,
            the same rows for every agent and reference row); ``None``: all of them.
        task: the demonstrated task of every cell, one of :data:`SCORED_TASKS`.
        eval_lockstep: step an agent's evaluation episodes together
            (:func:`~basis_bench.rollouts.rollout_lockstep`: one batched action choice per step)
            instead of one after another; the episodes differ only by a batched forward pass's
            rounding, so it is a setting, and a record states it only when it is on.
        reference_reoptimise: the reference reward rows whose re-optimised value difference the
            reference measures (``None``: every row the learner can plan on: on envs whose true
            reward is a function of transitions every row, else ``constant``,
            ``random-network`` and ``true``, the latter being the learner's ceiling itself).
    """

    agents: tuple[str, ...]
    envs: tuple[str, ...]
    demos: tuple[int, ...]
    seeds: tuple[int, ...]
    budgets: Mapping[str, Budgets] = field(default_factory=dict)
    eval_episodes: int = 10
    heldout_episodes: int = 4
    agent_configs: Mapping[str, Mapping] = field(default_factory=dict)
    epic: bool = True
    profile: str | None = None
    coverage_episodes: int = 4
    coverage_sources: tuple[str, ...] | None = None
    prior_tasks: tuple[str, ...] | None = None
    epic_transitions: int | None = 1024
    reference_reoptimise: tuple[str, ...] | None = None
    task: str = TEST_TASK
    eval_lockstep: bool = False

    def budgets_for(self, env_id: str) -> Budgets:
        return self.budgets.get(env_id) or env_card(env_id).budgets_for("paper")

    def cells(self) -> list[Cell]:
        """Every cell, grouped so that cells sharing a pre-trained state are adjacent, seed by
        seed: a sweep stopped by its time limit has whole seeds (every agent, every count), so
        its records pair across agents."""
        return [
            Cell(agent, env_id, self.task, n, seed)
            for env_id in self.envs
            for seed in self.seeds
            for agent in self.agents
            for n in sorted(self.demos)
        ]

    def to_dict(self) -> dict:
        return {
            "profile": self.profile,
            "task": self.task,
            "agents": list(self.agents),
            "envs": list(self.envs),
            "demos": sorted(self.demos),
            "seeds": list(self.seeds),
            "budgets": {env: budgets_to_dict(self.budgets_for(env)) for env in self.envs},
            "eval_episodes": self.eval_episodes,
            "heldout_episodes": self.heldout_episodes,
            "agent_configs": {k: dict(v) for k, v in sorted(self.agent_configs.items())},
            "epic": self.epic,
            "demo_unit": "transitions",
            "coverage_episodes": self.coverage_episodes,
            "coverage_sources": _listed(self.coverage_sources),
            "prior_tasks": _listed(self.prior_tasks),
            "epic_transitions": self.epic_transitions,
            "reference_reoptimise": _listed(self.reference_reoptimise),
            **self._lockstep(),
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> SweepSpec:
        return cls(
            agents=tuple(data["agents"]),
            envs=tuple(data["envs"]),
            demos=tuple(int(n) for n in data["demos"]),
            seeds=tuple(int(s) for s in data["seeds"]),
            budgets={env: budgets_from_dict(b) for env, b in data.get("budgets", {}).items()},
            eval_episodes=int(data["eval_episodes"]),
            heldout_episodes=int(data["heldout_episodes"]),
            agent_configs={k: dict(v) for k, v in data.get("agent_configs", {}).items()},
            epic=bool(data.get("epic", True)),
            profile=data.get("profile"),
            coverage_episodes=int(data.get("coverage_episodes", 4)),
            coverage_sources=_tupled(data.get("coverage_sources")),
            prior_tasks=_tupled(data.get("prior_tasks")),
            epic_transitions=data.get("epic_transitions", 1024),
            reference_reoptimise=_tupled(data.get("reference_reoptimise")),
            task=str(data.get("task", TEST_TASK)),
            eval_lockstep=bool(data.get("eval_lockstep", False)),
        )

    def reference_settings(self, env_id: str, task: str = TEST_TASK) -> dict:
        """Everything the reference of (``env_id``, ``task``, a seed) depends on: its evaluation
        sizes, the demonstrator, the coverage set, the copy-the-prior candidates, the
        re-optimising learner and the reward scores' EPIC settings, names resolved for this env
        (so records and references of different coverage never mix)."""
        from basis_bench.harness.data import expert_description, learner_description

        return {
            "eval_episodes": self.eval_episodes,
            "heldout_episodes": self.heldout_episodes,
            "expert": expert_description(env_id),
            "coverage": {
                "episodes_per_source": self.coverage_episodes,
                "sources": list(resolve_coverage_sources(env_id, task, self.coverage_sources)),
            },
            "prior_tasks": list(resolve_prior_tasks(env_id, self.prior_tasks)),
            "learner": learner_description(env_id),
            "reward_scores": {
                "epic": self.epic,
                "epic_transitions": self.epic_transitions,
                "n_mean_samples": EPIC_MEAN_SAMPLES,
            },
            "reference_reoptimise": list(
                resolve_reoptimise_rows(env_id, self.reference_reoptimise)
            ),
        }

    def cell_settings(self, cell: Cell) -> dict:
        """Everything a cell's result depends on besides the cell itself (the task's definition
        and the demonstrator included, so a record made before either changed is stale)."""
        from basis_bench.harness.data import expert_description

        reference = self.reference_settings(cell.env_id, cell.task)
        return {
            "task": task_space(cell.env_id).task(cell.task).to_dict(),
            "expert": expert_description(cell.env_id),
            "budgets": budgets_to_dict(self.budgets_for(cell.env_id)),
            "eval_episodes": self.eval_episodes,
            "heldout_episodes": self.heldout_episodes,
            "agent_config": dict(self.agent_configs.get(cell.agent, {})),
            "epic": self.epic,
            "demo_unit": "transitions",
            "coverage": reference["coverage"],
            "prior_tasks": reference["prior_tasks"],
            "learner": reference["learner"],
            "reward_scores": reference["reward_scores"],
            "reference_reoptimise": reference["reference_reoptimise"],
            **self._pretraining_demonstrations(cell),
            **self._lockstep(),
        }

    def _lockstep(self) -> dict:
        """``eval_lockstep`` where it is on: the records and manifests made before it existed
        evaluate one episode after another and keep their settings hash."""
        return {"eval_lockstep": True} if self.eval_lockstep else {}

    def pretraining_demo_transitions(self, agent: str, env_id: str) -> int:
        """Expert transitions per pre-training task that ``agent`` asks its suite for (its
        config's ``pretrain_demo_transitions`` where its class ``uses_pretraining_demonstrations``;
        else 0)."""
        from basis_bench.harness.agents import resolve_agent

        cls = resolve_agent(agent)
        if not getattr(cls, "uses_pretraining_demonstrations", False):
            return 0
        overrides = self.agent_configs.get(agent, {})
        return int(cls.config_class.for_env(env_id, **overrides).pretrain_demo_transitions)

    def needs_shared_data(self, cell: Cell) -> bool:
        """Whether ``cell`` reads data that every seed shares (its agent's pre-training-task
        demonstrations), which :func:`seed_batches` runs last."""
        return self.pretraining_demo_transitions(cell.agent, cell.env_id) > 0

    def _pretraining_demonstrations(self, cell: Cell) -> dict:
        """The pre-training demonstration set of an agent that uses one (none for the others,
        whose results do not depend on it)."""
        from basis_bench.rollouts import PRETRAINING_DEMO_SEED

        if not self.pretraining_demo_transitions(cell.agent, cell.env_id):
            return {}
        return {"pretraining_demonstrations": {"collection_seed": PRETRAINING_DEMO_SEED}}

    def digest(self) -> str:
        """A short hash of the settings (names a custom sweep's folder)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    # ------------------------------------------------------------------ checks
    def check(self) -> None:
        """Raise :class:`SweepError` for anything that would fail before a cell runs (agents are
        resolved separately, by :func:`basis_bench.harness.agents.resolve_agents`)."""
        if self.task not in SCORED_TASKS:
            raise SweepError(f"task {self.task!r}: valid tasks are {', '.join(SCORED_TASKS)}")
        for what, values in (
            ("agents", self.agents),
            ("envs", self.envs),
            ("demos", self.demos),
            ("seeds", self.seeds),
        ):
            if not values:
                raise SweepError(f"the sweep has no {what}")
            if len(set(values)) != len(values):
                raise SweepError(f"duplicated {what}: {list(values)}")
        unknown = [e for e in self.envs if e not in env_ids()]
        if unknown:
            raise SweepError(f"unknown env(s) {unknown}; valid: {', '.join(env_ids())}")
        for n in self.demos:
            if not _is_int(n) or n < 1:
                raise SweepError(f"a demonstration count is a positive integer, got {n!r}")
            if n > MAX_DEMONSTRATIONS:
                raise SweepError(
                    f"{n} demonstrations asked for, but a dataset holds at most "
                    f"{MAX_DEMONSTRATIONS} transitions"
                )
        for s in self.seeds:
            if not _is_int(s) or s < 0:
                raise SweepError(f"a seed is a non-negative integer, got {s!r}")
            if s >= RUN_SEEDS:  # past it the seed streams would overlap (basis_bench.rollouts)
                raise SweepError(f"a seed is below {RUN_SEEDS} (0 to {RUN_SEEDS - 1}), got {s}")
        for name, value in (
            ("eval_episodes", self.eval_episodes),
            ("heldout_episodes", self.heldout_episodes),
            ("coverage_episodes", self.coverage_episodes),
        ):
            if not _is_int(value) or value < 1:
                raise SweepError(f"{name} must be a positive integer, got {value!r}")
        if self.epic_transitions is not None and (
            not _is_int(self.epic_transitions) or self.epic_transitions < 2
        ):
            raise SweepError(
                f"epic_transitions must be None or an integer >= 2, got {self.epic_transitions!r}"
            )
        for env_id in self.envs:
            try:
                resolve_coverage_sources(env_id, self.task, self.coverage_sources)
                resolve_prior_tasks(env_id, self.prior_tasks)
                resolve_reoptimise_rows(env_id, self.reference_reoptimise)
            except ValueError as error:
                raise SweepError(f"{env_id}: {error}") from error
        for env_id in self.envs:
            check_budgets(env_id, self.budgets_for(env_id))
        stray = sorted(set(self.budgets) - set(env_ids()))
        if stray:
            raise SweepError(f"budgets given for unknown env(s) {stray}")


EPIC_MEAN_SAMPLES = 16
"""EPIC's state pairs for the canonicalisation's expectations (``reward_scores``)."""


def seed_batches(
    cells: Sequence[Cell], workers: int, last: Callable[[Cell], bool] | None = None
) -> list[list[Cell]]:
    """``cells`` in batches of whole (env, task, seed)s, in order, each with at least
    ``workers`` groups (cells sharing a pre-trained state) where there are that many: a sweep
    prepares a batch's datasets and references just before its cells run, so a sitting
    prepares only the seeds it reaches, and every worker has a group to run.

    The cells for which ``last(cell)`` holds (:meth:`SweepSpec.needs_shared_data`) are batched
    the same way after all the others: the data every seed of theirs shares (mt-irl's
    pre-training demonstrations, hours of expert steps on a driving env) is then prepared
    beside the other agents' cells, and a sitting that starts from an empty cache lands those
    agents' records first."""
    first: list[Cell] = []
    rest: list[Cell] = []
    for cell in cells:
        (rest if last is not None and last(cell) else first).append(cell)
    return _batches(first, workers) + _batches(rest, workers)


def _batches(cells: Sequence[Cell], workers: int) -> list[list[Cell]]:
    batches: list[list[Cell]] = []
    seeds: dict[tuple, list[Cell]] = {}
    for cell in cells:
        seeds.setdefault((cell.env_id, cell.task, cell.seed), []).append(cell)
    groups = 0
    for batch in seeds.values():
        if not batches or groups >= workers:
            batches.append([])
            groups = 0
        batches[-1].extend(batch)
        groups += len({c.group for c in batch})
    return batches


def _listed(values) -> list | None:
    return None if values is None else list(values)


def _tupled(values) -> tuple | None:
    return None if values is None else tuple(str(v) for v in values)


def _names(values, valid: Sequence[str], what: str) -> tuple[str, ...]:
    values = tuple(values)
    if not values:
        raise ValueError(f"no {what} given (None means all of them)")
    unknown = [v for v in values if v not in valid]
    if unknown:
        raise ValueError(f"unknown {what} {unknown}; valid: {', '.join(valid)}")
    if len(set(values)) != len(values):
        raise ValueError(f"duplicated {what}: {list(values)}")
    return values


def resolve_coverage_sources(
    env_id: str, task: str = TEST_TASK, sources: Sequence[str] | None = None
) -> tuple[str, ...]:
    """The coverage sources of ``env_id``'s ``task`` in stacking order: the scored task's expert
    ``expert/<task>``, each pre-training task's ``expert/train/k``, ``random``; ``sources``
    picks a subset (kept in that order), where :data:`SCORED_EXPERT` names the scored task's
    expert whichever it is. Raises ``ValueError`` for an unknown name."""
    space = task_space(env_id)
    name = space.task(task).name
    every = (expert_source(name), *(expert_source(t.name) for t in space.train), RANDOM_SOURCE)
    if sources is None:
        return every
    sources = [expert_source(name) if s == SCORED_EXPERT else s for s in sources]
    chosen = set(_names(sources, every, "coverage sources"))
    return tuple(s for s in every if s in chosen)


def resolve_prior_tasks(env_id: str, tasks: Sequence[str] | None = None) -> tuple[str, ...]:
    """The pre-training tasks whose experts compete for the copy-the-prior row (all of them for
    ``None``), in suite order."""
    every = tuple(t.name for t in task_space(env_id).train)
    if tasks is None:
        return every
    chosen = set(_names(tasks, every, "pre-training tasks"))
    return tuple(t for t in every if t in chosen)


def reference_reward_rows(env_id: str) -> tuple[str, ...]:
    """The names of :func:`~basis_bench.metrics.reference_rewards`' rows, in its order."""
    train = tuple(t.name for t in task_space(env_id).train)
    return ("constant", "true", *train, "equal-weight", "random-network")


def plannable_rows(env_id: str) -> tuple[str, ...]:
    """The reference reward rows the re-optimising learner can plan on: every row where the
    true reward is a function of any transition (the card names a batched features function),
    else the rows that are (``constant``, ``random-network``) and ``true`` (the ceiling)."""
    rows = reference_reward_rows(env_id)
    if env_card(env_id).reward_features is not None:
        return rows
    return ("constant", "true", "random-network")


def resolve_reoptimise_rows(env_id: str, rows: Sequence[str] | None = None) -> tuple[str, ...]:
    """The reference reward rows to re-optimise (all plannable ones for ``None``), in order."""
    every = plannable_rows(env_id)
    if rows is None:
        return every
    chosen = set(_names(rows, every, "re-optimisable reference rows"))
    return tuple(r for r in every if r in chosen)


def parse_list(text: str | Sequence[str], kind=str) -> tuple:
    """``"a,b"`` (or a list of such strings) -> ``("a", "b")`` with ``kind`` applied."""
    items = [text] if isinstance(text, str) else list(text)
    out = []
    for item in items:
        for part in str(item).split(","):
            part = part.strip()
            if part:
                out.append(kind(part))
    return tuple(out)
