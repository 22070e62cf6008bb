"""Experts for every task of every environment's suite.

==================  ===============================================  ===================
env                 expert                                           default demo policy
==================  ===============================================  ===================
BasisFruit-v1       shortest-path planner on the observed grid       Boltzmann, T = 0.01
BasisHighway-v0     task-conditioned double DQN (committed weights)  Boltzmann, T = 0.05
                    + 5-step lookahead in the simulator
BasisRoundabout-v0  as BasisHighway-v0                               Boltzmann, T = 0.05
==================  ===============================================  ===================

Which expert an env has, its temperature and its settings are on the env's card
(:class:`~basis_bench.envs.card.ExpertCard`); the card's ``entry_point`` names a factory with
``q_function(env_id, task, settings)`` and ``identity(env_id, settings)``.

Demonstrations default to a Boltzmann expert, ``softmax(Q / T)``, because that is the
demonstrator that maximum-entropy IRL methods (BASIS's BC loss, IQ-Learn, deep inverse
Q-learning) assume; ``temperature=None`` gives the greedy expert. Each default temperature keeps
the expert's return close to the greedy one's (``basis-bench experts`` shows both).

A driving expert scores each action by a short lookahead in a copy of the simulator, following
its DQN and bootstrapping from it (:class:`~basis_bench.experts.dqn.DrivingExpert`): the DQN
alone still crashes often where traffic merges. ``lookahead=0`` gives the plain DQN.

The driving experts' weights are committed under ``checkpoints/`` with a JSON provenance file
(command, seed, versions, config, returns, sha256); they load with
``torch.load(weights_only=True)``, which executes no code, after their sha256 is checked.
``basis-bench experts train`` regenerates them.
"""

from __future__ import annotations

from pathlib import Path

from basis_bench.envs import env_card, load_entry_point, task_space
from basis_bench.experts.policy import QPolicy, random_policy
from basis_bench.tasks import TaskSpec

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"

DEFAULT = "default"

EXPERT_IDENTITY = ("kind", "temperature", "gamma", "sha256", "lookahead")
"""The fields of an expert's description that a cached demonstration dataset must match to be
reused: a retrained checkpoint or another lookahead means new demonstrations."""

__all__ = [
    "CHECKPOINT_DIR",
    "DEFAULT",
    "EXPERT_IDENTITY",
    "QPolicy",
    "checkpoint_path",
    "default_temperature",
    "expert_description",
    "expert_settings",
    "load_expert",
    "random_policy",
    "same_expert",
]


def default_temperature(env_id: str) -> float:
    """The Boltzmann temperature of the env's default demonstrator (from its card)."""
    return env_card(env_id).expert.temperature


def expert_settings(env_id: str, **overrides) -> dict:
    """The card's expert settings of ``env_id``, updated by ``overrides`` (unknown names
    raise)."""
    settings = dict(env_card(env_id).expert.settings)
    unknown = set(overrides) - set(settings)
    if unknown:
        raise ValueError(
            f"unknown expert setting(s) {sorted(unknown)} for {env_id}; "
            f"valid: {', '.join(sorted(settings)) or 'none'}"
        )
    return {**settings, **overrides}


def _factory(env_id: str):
    return load_entry_point(env_card(env_id).expert.entry_point)


def load_expert(
    env_id: str, task: TaskSpec, temperature: float | None | str = DEFAULT, **settings
) -> QPolicy:
    """The expert policy for ``task`` of ``env_id``.

    Arguments:
        temperature: ``"default"`` (the card's), a positive number (Boltzmann) or ``None``
            (greedy).
        settings: overrides of the card's expert settings, e.g. ``lookahead=0`` for a driving
            expert's DQN alone.
    """
    task = task_space(env_id).task(task)
    if temperature == DEFAULT:
        temperature = default_temperature(env_id)
    q_function = _factory(env_id).q_function(env_id, task, expert_settings(env_id, **settings))
    return QPolicy(q_function, temperature)


def expert_description(env_id: str, temperature: float | None | str = DEFAULT, **settings) -> dict:
    """What a dataset records of a demonstrator (the :data:`EXPERT_IDENTITY` fields that apply),
    read from the card and the expert's provenance file without loading the expert."""
    if temperature == DEFAULT:
        temperature = default_temperature(env_id)
    identity = _factory(env_id).identity(env_id, expert_settings(env_id, **settings))
    description = {**identity, "temperature": temperature}
    return {k: description[k] for k in EXPERT_IDENTITY if k in description}


def same_expert(recorded: dict, current: dict) -> bool:
    """Whether a dataset's recorded expert is ``current`` (compared on :data:`EXPERT_IDENTITY`)."""
    return all(recorded.get(k) == current.get(k) for k in EXPERT_IDENTITY)


def checkpoint_path(env_id: str) -> Path:
    return CHECKPOINT_DIR / f"{env_id}.pt"
