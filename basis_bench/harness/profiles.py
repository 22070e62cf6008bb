"""The sweep profiles, as explicit values.

==================  ======================================  =============  =====  ================
profile             agents                                  envs           seeds  demonstrations
==================  ======================================  =============  =====  ================
smoke               every registered agent                  every env      1      30, tiny budgets
quick               BASIS, its ablations and the baselines  BasisFruit-v1  3      100, 1k, 10k
paper               every registered agent                  every env      10     100, 300 ... 10k
fruit-5seed         BASIS, its ablations and the baselines  BasisFruit-v1  5      10k
fruit-5seed-online  IQ-Learn (online) alone                 BasisFruit-v1  5      10k
==================  ======================================  =============  =====  ================

``smoke`` is the CI run (minutes), ``quick`` the README's main job (under 15 minutes on 2 cores,
then it prints the leaderboard), ``paper`` the paper's figures (demonstration counts on a log
scale from 100 to 10,000 transitions, 10 seeds, the default budgets; ``--plan`` projects its
hours). Counts below 100 transitions are left out to fit the profile on 2 cores: they
would add 80% more cells (docs/decisions.md, 2026-12-19); ``--demos 1,3,10,30`` runs them.

``fruit-5seed`` is the 5-seed Fruit measurement of BASIS, its ablations and the baselines
(``docs/decisions.md``, 2026-12-15): 10,000 demonstration transitions, seeds 0-4, the paper's
budgets (100k pre-training env steps, 1000 IRL gradient steps, 16,000 online IRL env steps that
only ``iq-learn`` uses), 20 evaluation and 10 held-out episodes. ``fruit-5seed-online`` is its
``iq-learn`` row alone (the same budgets and cells). Before ``iq-learn`` and
``iq-learn-offline`` were two agents, these were two sweeps because a config holds for every
cell of an agent.

Every profile's budgets give every agent the same online IRL env steps (the env cards':
``irl_env_steps``, the env's RL env steps per update times the IRL gradient steps); the agents
that do not learn online (all but ``iq-learn``) take none.

**Reference and reward-score settings** (every record holds them in its ``settings``, so records
of different settings never mix). Each (env, task, seed) has one reference
(:mod:`basis_bench.harness.data`): a coverage set of transitions on which every reward is
scored, the copy-the-prior row (each candidate pre-training expert replayed on the test task's
evaluation episodes, the best by mean) and the learner's true-reward ceiling (the
re-optimising learner of :mod:`basis_bench.reoptimise` planning on the true reward, on the
evaluation episodes). Their cost is expert episodes, about 0.1 s each on Fruit but 2-10 s on the
driving envs (the experts and the learner search ahead in the simulator):

==================  ================  ==================  ===============  ================
profile             coverage          coverage sources    copy-the-prior   EPIC transitions
                    episodes/source                       candidates
==================  ================  ==================  ===============  ================
smoke               1                 expert (scored),    train/0          128
                                      expert/train/0,
                                      random
quick               4                 all (Fruit: 5)      all (3)          512
paper               4                 all (driving: 12)   all (10)         2048
fruit-5seed(-o.)    4                 all                 all              2048
==================  ================  ==================  ===============  ================

``smoke`` keeps CI cheap on the driving envs: three sources instead of twelve (the test expert,
one pre-training expert, the random policy), so its coverage set is one driving episode of each
(~20 s per driving env), and one candidate prior; its reference rows re-optimise only the
``constant`` and ``true`` rewards. Every other profile uses the documented full mixture, every
pre-training expert as a copy-the-prior candidate, and re-optimises every reference reward row
the learner can plan on (on the driving envs, whose true rewards are known on logged states
only: ``constant``, ``random-network`` and ``true``). The coverage episodes of a pre-training
expert are the first episodes of its copy-the-prior rollouts, so the two share their cost.

A profile's agent list names agents that may not be registered yet (the baselines); a profile
skips those with a note, while an agent named on the command line must resolve.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from basis_bench.budgets import Budgets
from basis_bench.envs import ENV_IDS, env_card
from basis_bench.harness.spec import SweepError

__all__ = ["PROFILES", "Profile", "budget_markdown", "budget_rows", "budget_text", "get_profile"]

ALL_AGENTS = "*"
"""In a profile's agent list: every agent that resolves (built-ins and entry points)."""

PAPER_AGENTS = (
    "basis",
    "basis-no-sf",
    "basis-no-pretrain",
    "mt-irl",
    "iq-learn",
    "iq-learn-offline",
    "iql",
    "bc",
)
"""BASIS, its ablations and the baselines, in the paper's order."""


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    agents: tuple[str, ...]
    envs: tuple[str, ...]
    demos: tuple[int, ...]
    seeds: tuple[int, ...]
    eval_episodes: int = 10
    heldout_episodes: int = 4
    epic: bool = True
    print_leaderboard: bool = False
    agent_configs: Mapping[str, Mapping] = field(default_factory=dict)
    """Per-agent config overrides (agent -> {field: value}), the same for every cell."""
    coverage_episodes: int = 4
    """Eval-stream episodes of each coverage source, per (env, task, seed)."""
    coverage_sources: tuple[str, ...] | None = None
    """The coverage sources; ``None``: the full mixture."""
    prior_tasks: tuple[str, ...] | None = None
    """The copy-the-prior candidates; ``None``: every pre-training task."""
    epic_transitions: int | None = 1024
    """Coverage transitions in EPIC's Pearson step (seeded; the same rows for every reward)."""
    reference_reoptimise: tuple[str, ...] | None = None
    """Reference reward rows to re-optimise; ``None``: every row the learner can plan on."""
    task: str = "test"
    """The demonstrated task: ``test`` (scoring) or ``val`` (choosing settings)."""
    eval_lockstep: bool = False
    """Evaluate an agent's episodes together (:class:`~basis_bench.harness.spec.SweepSpec`); off
    in every profile so far: their committed records were evaluated one episode at a time."""

    def budgets_for(self, env_id: str) -> Budgets:
        """This profile's budgets on ``env_id``: the env card's for the profile's name (its
        default, the paper's, where the card has none)."""
        return env_card(env_id).budgets_for(self.name)


PROFILES: Mapping[str, Profile] = MappingProxyType(
    {
        "smoke": Profile(
            name="smoke",
            description="CI: every agent and env, one seed, tiny budgets (minutes)",
            agents=(ALL_AGENTS,),
            envs=tuple(ENV_IDS),
            # Few expert steps: a driving expert searches ahead in the simulator at every step.
            demos=(30,),
            seeds=(0,),
            eval_episodes=1,
            heldout_episodes=1,
            epic=True,
            coverage_episodes=1,
            coverage_sources=("expert", "expert/train/0", "random"),  # "expert": the scored task's
            prior_tasks=("train/0",),
            epic_transitions=128,
            reference_reoptimise=("constant", "true"),
            # mt-irl's cost is demonstrations of every pre-training task: a few, not 10k each.
            agent_configs={"mt-irl": {"pretrain_demo_transitions": 30}},
        ),
        "quick": Profile(
            name="quick",
            description="Fruit: BASIS, ablations and baselines, 3 seeds (under 15 min, 2 cores)",
            agents=PAPER_AGENTS,
            envs=("BasisFruit-v1",),
            demos=(100, 1_000, 10_000),
            seeds=(0, 1, 2),
            eval_episodes=5,
            heldout_episodes=2,
            epic=True,
            epic_transitions=512,
            print_leaderboard=True,
        ),
        "paper": Profile(
            name="paper",
            description="the paper's figures: every env and agent, 100-10000 demos, 10 seeds",
            agents=(ALL_AGENTS,),
            envs=tuple(ENV_IDS),
            demos=(100, 300, 1_000, 3_000, 10_000),
            seeds=tuple(range(10)),
            eval_episodes=20,
            heldout_episodes=10,
            epic=True,
            epic_transitions=2048,
            print_leaderboard=True,
        ),
        "fruit-5seed": Profile(
            name="fruit-5seed",
            description="Fruit: BASIS, ablations, baselines; 10000 demos, 5 seeds, paper budgets",
            agents=PAPER_AGENTS,
            envs=("BasisFruit-v1",),
            demos=(10_000,),
            seeds=(0, 1, 2, 3, 4),
            eval_episodes=20,
            heldout_episodes=10,
            epic=True,
            epic_transitions=2048,
            print_leaderboard=True,
        ),
        "fruit-5seed-online": Profile(
            name="fruit-5seed-online",
            description="Fruit: fruit-5seed's iq-learn row (online, 16000 env steps) alone",
            agents=("iq-learn",),
            envs=("BasisFruit-v1",),
            demos=(10_000,),
            seeds=(0, 1, 2, 3, 4),
            eval_episodes=20,
            heldout_episodes=10,
            epic=True,
            epic_transitions=2048,
            print_leaderboard=True,
        ),
    }
)


def get_profile(name: str) -> Profile:
    if name not in PROFILES:
        raise SweepError(f"unknown profile {name!r}; valid: {', '.join(PROFILES)}")
    return PROFILES[name]


BUDGET_COLUMNS = (
    "profile",
    "env",
    "pretrain env steps",
    "IRL env steps",
    "IRL gradient steps",
    "seeds",
    "demonstrations",
    "eval episodes",
)


def _count(values) -> str:
    values = list(values)
    if len(values) > 3:
        return f"{values[0]:,} to {values[-1]:,} ({len(values)} counts)"
    return ", ".join(f"{v:,}" for v in values)


def budget_rows(profiles: Mapping[str, Profile] = PROFILES) -> list[tuple[str, ...]]:
    """One row per (profile, env) of :data:`BUDGET_COLUMNS`, read from the profiles and the
    env cards (:meth:`Profile.budgets_for`)."""
    rows = []
    for profile in profiles.values():
        for env_id in profile.envs:
            budgets = profile.budgets_for(env_id)
            gradient = budgets.irl_gradient_steps
            rows.append(
                (
                    profile.name,
                    env_id,
                    f"{budgets.pretrain_env_steps:,}",
                    f"{budgets.irl_env_steps:,}",
                    "agent's default" if gradient is None else f"{gradient:,}",
                    str(len(profile.seeds)),
                    _count(profile.demos),
                    str(profile.eval_episodes),
                )
            )
    return rows


def budget_text(profiles: Mapping[str, Profile] = PROFILES) -> str:
    """:func:`budget_rows` as plain text, a paragraph per profile (``run --help``'s epilog)."""
    lines = [
        "budgets of each profile, per env (from the env cards; --pretrain-steps and",
        "--irl-steps override them):",
    ]
    last = None
    for name, env_id, pretrain, irl_env, gradient, seeds, demos, episodes in budget_rows(profiles):
        if name != last:
            plural = "" if seeds == "1" else "s"
            lines.append(f"  {name}: {seeds} seed{plural}, demos {demos}, {episodes} eval episodes")
            last = name
        lines.append(
            f"    {env_id}: {pretrain} pretrain env steps, {irl_env} IRL env steps, "
            f"{gradient} IRL gradient steps"
        )
    return "\n".join(lines)


def budget_markdown(profiles: Mapping[str, Profile] = PROFILES) -> str:
    """:func:`budget_rows` as a Markdown table (the README's)."""
    lines = ["| " + " | ".join(BUDGET_COLUMNS) + " |", "|" + " --- |" * len(BUDGET_COLUMNS)]
    lines += ["| " + " | ".join(row) + " |" for row in budget_rows(profiles)]
    return "\n".join(lines)
