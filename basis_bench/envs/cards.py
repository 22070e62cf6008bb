"""The cards of basis-bench's own environments: one block per env (see :mod:`.card`).

Adding an environment: write its module (a gymnasium env with a ``task_space``), its expert, and
a card here (or in your own package), then ``register_env(card)``.
"""

from __future__ import annotations

from basis_bench.budgets import IRL_EARLY_STOPPING, Budgets
from basis_bench.envs.card import EnvCard, ExpertCard, NetworkCard

# Settings that every driving agent shares: the experts' discount over 20-30 step episodes and,
# since the simulator rather than the network is the cost there, one update per 2 env steps, a
# smaller buffer and batch. Pre-training steps one env per pre-training task (env i runs task
# i % K; until 2026-12-20 it stepped 2 envs, so only tasks 0 and 1 were ever trained on).
_DRIVING_PRETRAINING = dict(
    gamma=0.9,
    num_envs=10,
    env_steps_per_update=2,
    learning_starts=1_000,
    buffer_size=50_000,
    batch_size=128,
)
# Pre-training learning rates: the highest plateau of each agent on Roundabout's curves over
# 1.5e-5 .. 1.5e-3 (seed 1; leaderboard/curves/BasisRoundabout-v0-learning-rates.json,
# docs/decisions.md). At the 5e-4 that both had from Fruit, BASIS's returns swung by ~2 between
# checkpoints around a plateau of 3.6; at 5e-5 they plateau at 7.0. basis-no-sf's plateau was
# the same at 1.5e-4 and 5e-4 and lower at 1.5e-3. Highway shares them without a grid of its
# own; BASIS's Highway curve at 5e-5 (seed 1) rises to a plateau without such swings.
# IRL learning rates (the `irl_` fields; bc's and iq-learn's `learning_rate`): chosen on
# Roundabout's val task (examples/val_grid.py stages 6 to 10, docs/decisions.md 2026-12-24);
# where none is given here the agent keeps its Fruit-chosen default, which won there too.
# Highway shares them.
_DRIVING_BASIS = dict(_DRIVING_PRETRAINING, learning_rate=5e-5)
_DRIVING_IQ_LEARN = dict(gamma=0.9, num_envs=2, random_steps=100)
_DRIVING_AGENTS = {
    "basis": dict(_DRIVING_BASIS, irl_learning_rate=1e-3, irl_w_learning_rate=1e-2),
    # basis-no-pretrain never pre-trains; it keeps BASIS's fields so that its config is BASIS's
    # but for the IRL rates chosen for it.
    "basis-no-pretrain": _DRIVING_BASIS,
    "basis-no-sf": dict(_DRIVING_PRETRAINING, learning_rate=5e-4, irl_learning_rate=1e-2),
    "bc": dict(learning_rate=3e-4),
    "iq-learn": dict(_DRIVING_IQ_LEARN, learning_rate=1e-4),
    "iq-learn-offline": _DRIVING_IQ_LEARN,
    "iql": dict(gamma=0.9),
    # mt-irl's pre-training rates: the lowest held-out BC loss on the pre-training tasks'
    # demonstrations over 1e-4 .. 3e-3 on Roundabout (seed 0; docs/decisions.md); Highway
    # shares them, unmeasured.
    "mt-irl": dict(
        gamma=0.9,
        irl_learning_rate=3e-3,
        irl_w_learning_rate=3e-2,
        pretrain_batch_size=128,
        pretrain_learning_rate=3e-4,
        pretrain_w_learning_rate=3e-3,
        pretrain_phi_learning_rate=3e-4,
    ),
}

# Online IRL env steps (``irl_env_steps``), one rule for every env and profile: the env steps
# per gradient step that RL uses on the env (BASIS's pre-training ``env_steps_per_update``: 16 on
# Fruit, 2 on the driving envs) times the profile's IRL gradient steps. Every agent gets them;
# only online IQ-Learn (``iq-learn``) steps the reward-free envs (BASIS's Algorithm 2 uses the
# demonstrations only; docs/decisions.md).
# Every profile's IRL stops early by the one rule (the budgets' irl_gradient_steps is its cap).
_STOP = {"irl_early_stopping": IRL_EARLY_STOPPING}


def _driving_budgets(pretrain_env_steps: int) -> dict[str, Budgets]:
    """The driving profiles' budgets; only the paper profile's pre-training differs by env."""
    smoke = Budgets(pretrain_env_steps=120, irl_env_steps=2 * 5, irl_gradient_steps=5, **_STOP)
    paper = Budgets(
        pretrain_env_steps=pretrain_env_steps,
        irl_env_steps=2 * 2_000,
        irl_gradient_steps=2_000,
        **_STOP,
    )
    return {"smoke": smoke, "paper": paper}


_DRIVING_EXPERT_SETTINGS = {"lookahead": 5, "danger_lookahead": 5}

FRUIT = EnvCard(
    env_id="BasisFruit-v1",
    entry_point="basis_bench.envs.fruit:BasisFruitEnv",
    vector_entry_point="basis_bench.envs.fruit_vector:FruitVectorEnv",
    expert=ExpertCard(entry_point="basis_bench.experts.fruit_planner:PLANNER", temperature=0.01),
    budgets={
        "smoke": Budgets(
            pretrain_env_steps=512, irl_env_steps=16 * 5, irl_gradient_steps=5, **_STOP
        ),
        # 4 whole 256-step episodes in each of BASIS's 32 pre-training envs (8,000 ended none).
        "quick": Budgets(
            pretrain_env_steps=32_768, irl_env_steps=16 * 200, irl_gradient_steps=200, **_STOP
        ),
        # BASIS's pre-training returns reach 95% of their plateau at 200k-260k env steps
        # (leaderboard/curves/BasisFruit-v1-basis-300k-s*.json, docs/decisions.md).
        "paper": Budgets(
            pretrain_env_steps=300_000, irl_env_steps=16 * 1_000, irl_gradient_steps=1_000, **_STOP
        ),
    },
    network=NetworkCard(trunk="grid", head_hidden=64, head_activation="tanh"),
    reward_features="basis_bench.envs.fruit:batch_reward_features",
    behaviour="fruit_colour_shares",
    collection_workers=1,
)

HIGHWAY = EnvCard(
    env_id="BasisHighway-v0",
    entry_point="basis_bench.envs.highway:BasisHighwayEnv",
    expert=ExpertCard(
        entry_point="basis_bench.experts.dqn:DRIVING_EXPERT",
        temperature=0.05,
        settings=_DRIVING_EXPERT_SETTINGS,
        training={"total_steps": 100_000, "test_task_share": 0.5},
    ),
    # The pre-training returns reach 95% of their plateau at 120k env steps (BASIS) and 110k
    # (basis-no-sf), seed 1, leaderboard/curves/BasisHighway-v0.json. Until 2026-12-22:
    # Roundabout's 100k.
    budgets=_driving_budgets(pretrain_env_steps=150_000),
    network=NetworkCard(trunk="kinematics", head_hidden=256, head_activation="relu"),
    agent_defaults=_DRIVING_AGENTS,
    behaviour="lane_occupancy",
)

ROUNDABOUT = EnvCard(
    env_id="BasisRoundabout-v0",
    entry_point="basis_bench.envs.roundabout:BasisRoundaboutEnv",
    expert=ExpertCard(
        entry_point="basis_bench.experts.dqn:DRIVING_EXPERT",
        temperature=0.05,
        settings=_DRIVING_EXPERT_SETTINGS,
        # Yielding at the entry depends on where the others are relative to the ego, which a
        # small MLP learns slowly from the roundabout's absolute coordinates.
        training={"total_steps": 150_000, "ego_relative": True, "test_task_share": 0.5},
    ),
    # The pre-training returns reach 95% of their plateau at 90k (BASIS, seed 1) and 50k-80k
    # (basis-no-sf, seeds 0-1) env steps (leaderboard/curves/BasisRoundabout-v0.json). Until
    # 2026-12-20: 40k.
    budgets=_driving_budgets(pretrain_env_steps=100_000),
    network=NetworkCard(trunk="kinematics", head_hidden=256, head_activation="relu"),
    agent_defaults=_DRIVING_AGENTS,
    behaviour="lane_occupancy",
)

BUILT_IN = (FRUIT, HIGHWAY, ROUNDABOUT)
"""basis-bench's environments, in the order of every table."""

RETIRED = {"BasisFruit-v0": "BasisFruit-v1"}
"""Ids whose behaviour changed, and their successors (see each env's Version History)."""
