"""Experts for every task of every environment's suite.

==================  ===============================================  ===================
env                 expert                                           default demo policy
==================  ===============================================  ===================
BasisFruit-v0       shortest-path planner on the observed grid       Boltzmann, T = 0.01
BasisHighway-v0     task-conditioned double DQN (committed weights)  Boltzmann, T = 0.05
                    + 5-step lookahead in the simulator
BasisRoundabout-v0  as BasisHighway-v0                               Boltzmann, T = 0.05
==================  ===============================================  ===================

Demonstrations default to a Boltzmann expert, ``softmax(Q / T)``, because that is the
demonstrator that maximum-entropy IRL methods (BASIS's BC loss, IQ-Learn, deep inverse
Q-learning) assume; ``temperature=None`` gives the greedy expert. Each default temperature keeps
the expert's return close to the greedy one's (``basis-bench experts`` shows both).

A driving expert scores each action by a short lookahead in a copy of the simulator, following
its DQN and bootstrapping from it (:class:`~basis_bench.experts.dqn.DrivingExpert`): the DQN
alone still crashes often where traffic merges. ``lookahead=0`` gives the plain DQN.

The driving experts' weights are committed under ``checkpoints/`` with a JSON provenance file
(command, seed, versions, config, returns); they load with ``torch.load(weights_only=True)``,
which executes no code. ``basis-bench experts train`` regenerates them.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

import basis_bench
from basis_bench.experts.fruit_planner import PLANNER_GAMMA, FruitPlanner
from basis_bench.experts.policy import QPolicy, random_policy
from basis_bench.tasks import TaskSpec

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"

DEFAULT_TEMPERATURE = {"BasisFruit-v0": 0.01, "BasisHighway-v0": 0.05, "BasisRoundabout-v0": 0.05}
"""The Boltzmann temperature of each env's default demonstrator."""

DRIVING_LOOKAHEAD = {"BasisHighway-v0": 5, "BasisRoundabout-v0": 5}
"""Simulator steps a driving expert looks ahead before bootstrapping from its DQN. With 3 steps,
each env's Boltzmann expert crashed in one of the report's 20 evaluation episodes: on Highway two
drawn low-probability actions led, unseen by the search, into a state where every action crashed;
replayed with 5 steps the search saw that coming and slowed down."""

DRIVING_DANGER_LOOKAHEAD = 5
"""The same where that search foresees a crash (it then also branches on the second action; see
:class:`~basis_bench.experts.dqn.DrivingExpert`)."""

DEFAULT = "default"

__all__ = [
    "CHECKPOINT_DIR",
    "DEFAULT_TEMPERATURE",
    "DRIVING_LOOKAHEAD",
    "QPolicy",
    "EXPERT_IDENTITY",
    "expert_description",
    "expert_provenance",
    "same_expert",
    "load_expert",
    "random_policy",
]


def load_expert(
    env_id: str,
    task: TaskSpec,
    temperature: float | None | str = DEFAULT,
    lookahead: int | str = DEFAULT,
) -> QPolicy:
    """The expert policy for ``task`` of ``env_id``.

    Arguments:
        temperature: ``"default"`` (the env's :data:`DEFAULT_TEMPERATURE`), a positive number
            (Boltzmann) or ``None`` (greedy).
        lookahead: a driving expert's simulator lookahead in steps: ``"default"`` (the env's
            :data:`DRIVING_LOOKAHEAD`), a number, or 0 for the DQN alone; unused by the Fruit
            planner.
    """
    space = basis_bench.task_space(env_id)
    task = space.task(task)
    if temperature == DEFAULT:
        temperature = DEFAULT_TEMPERATURE[env_id]
    if env_id == "BasisFruit-v0":
        return QPolicy(FruitPlanner(task).q_values, temperature)
    from basis_bench.experts.dqn import DrivingExpert, make_network

    if lookahead == DEFAULT:
        lookahead = DRIVING_LOOKAHEAD[env_id]

    path = checkpoint_path(env_id)
    if not path.exists():
        raise FileNotFoundError(
            f"no expert checkpoint for {env_id} at {path}; train one with "
            f"`basis-bench experts train --env {env_id}`"
        )
    provenance = expert_provenance(env_id)
    config = provenance["config"]
    network = make_network(env_id, config["hidden"], config.get("ego_relative", False))
    network.load_state_dict(torch.load(path, weights_only=True))
    expert = DrivingExpert(
        network,
        env_id,
        task,
        lookahead,
        gamma=config["gamma"],
        danger_lookahead=DRIVING_DANGER_LOOKAHEAD if lookahead else 0,
    )
    return QPolicy(expert.q_values, temperature)


EXPERT_IDENTITY = ("kind", "temperature", "gamma", "sha256", "lookahead")
"""The fields of an expert's description that a cached demonstration dataset must match to be
reused: a retrained checkpoint or another lookahead means new demonstrations."""


def expert_description(env_id: str, policy: QPolicy) -> dict:
    """What a dataset records of the demonstrator ``policy`` (from :func:`load_expert` with the
    default lookahead): the :data:`EXPERT_IDENTITY` fields that apply."""
    description = {**expert_provenance(env_id), "temperature": policy.temperature}
    return {k: description[k] for k in EXPERT_IDENTITY if k in description}


def same_expert(recorded: dict, current: dict) -> bool:
    """Whether a dataset's recorded expert is ``current`` (compared on :data:`EXPERT_IDENTITY`)."""
    return all(recorded.get(k) == current.get(k) for k in EXPERT_IDENTITY)


def checkpoint_path(env_id: str) -> Path:
    return CHECKPOINT_DIR / f"{env_id}.pt"


def expert_provenance(env_id: str) -> dict:
    """What an expert is and where it came from: kind, and for trained experts the checkpoint's
    sha256, command, seed, config, versions and returns (checked against the file)."""
    if env_id == "BasisFruit-v0":
        return {"kind": "planner", "module": FruitPlanner.__module__, "gamma": PLANNER_GAMMA}
    path = checkpoint_path(env_id)
    record = json.loads(path.with_suffix(".json").read_text())
    digest = file_sha256(path)
    if record["sha256"] != digest:
        raise ValueError(
            f"expert checkpoint {path} has sha256 {digest}, but its provenance file says "
            f"{record['sha256']}: the file was changed or truncated; retrain it with "
            f"`basis-bench experts train --env {env_id}`"
        )
    return {**record, "lookahead": DRIVING_LOOKAHEAD[env_id]}  # what load_expert uses by default


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
