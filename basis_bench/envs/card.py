"""The env card: everything the rest of basis-bench needs to know about one environment.

An environment is its gymnasium class (spaces, dynamics, reward, task suite) plus one
:class:`EnvCard`, which states what lies outside the class: its expert and that expert's
settings, the budgets each profile gives agents, the per-agent config overrides, the network
shape agents use, how its true reward is computed over batches, which behaviour statistic
describes it, and how many processes collect its episodes. Code outside ``envs/`` reads these
facts from the card and never branches on an env id, so adding an environment means writing its
module, its card and its expert, then calling :func:`register_env`.

Cards hold data and entry-point strings (``"module:attribute"``), never objects of the layers
above, so ``envs`` imports nothing from experts, agents or the harness.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium

from basis_bench.budgets import Budgets
from basis_bench.tasks import TaskSpace

__all__ = [
    "EnvCard",
    "ExpertCard",
    "NetworkCard",
    "env_card",
    "env_ids",
    "env_spaces",
    "load_entry_point",
    "register_env",
    "retire_env",
]

BEHAVIOUR_STATISTICS = ("fruit_colour_shares", "lane_occupancy")
"""The behaviour statistics a card may name (computed in :mod:`basis_bench.metrics.behaviour`):
the share of each reward term's events (which fruit colour was picked), or lane occupancy (from
``info["lane"]``)."""

TRUNKS = ("grid", "kinematics")
"""The observation trunks of :mod:`basis_bench.agents.networks`: a convolutional trunk over a
MiniGrid-style compact grid, or an MLP over highway-env Kinematics rows."""


@dataclass(frozen=True)
class ExpertCard:
    """An env's expert: how to build it and how it demonstrates.

    Attributes:
        entry_point: ``"module:attribute"`` of an expert factory, an object with
            ``q_function(env_id, task, settings) -> (obs -> Q(s, .))`` and
            ``identity(env_id, settings) -> dict`` (its ``kind`` and what makes it this expert;
            see :mod:`basis_bench.experts`).
        temperature: the Boltzmann temperature of the default demonstrator ``softmax(Q / T)``.
        settings: the factory's keyword settings (a driving expert's lookahead, ...); part of
            the expert's identity, so a change means new demonstrations.
        training: how ``basis-bench experts train`` trains it (trained experts only).
    """

    entry_point: str
    temperature: float
    settings: Mapping[str, Any] = field(default_factory=dict)
    training: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class NetworkCard:
    """The network shape agents use on an env (the paper's, per domain).

    Attributes:
        trunk: one of :data:`TRUNKS`.
        head_hidden: hidden width of the heads.
        head_activation: ``"tanh"`` or ``"relu"``.
    """

    trunk: str
    head_hidden: int
    head_activation: str

    def __post_init__(self) -> None:
        if self.trunk not in TRUNKS:
            raise ValueError(f"trunk={self.trunk!r}; valid: {', '.join(TRUNKS)}")


@dataclass(frozen=True)
class EnvCard:
    """One environment's facts (see the module docstring).

    Attributes:
        env_id: the gymnasium id.
        entry_point: ``"module:Class"`` of the env; the class has a ``task_space``.
        vector_entry_point: ``"module:Class"`` of a batched engine with identical dynamics, or
            ``None`` (a ``SyncVectorEnv`` is used).
        expert: the env's expert.
        budgets: the budgets of each profile by profile name; ``"paper"`` is the default.
        network: the network shape agents use.
        agent_defaults: per-agent config overrides, ``{agent name: {field: value}}``.
        reward_features: ``"module:function"`` computing ``(obs, actions, next_obs) ->
            (N, terms)`` reward features of any batch of transitions, or ``None`` when the
            features depend on simulator state and are known on logged transitions only.
        behaviour: one of :data:`BEHAVIOUR_STATISTICS`, or ``None``.
        collection_workers: processes that collect episodes (``None``: up to 2, one per core);
            1 where an episode costs less than starting a process.
    """

    env_id: str
    entry_point: str
    expert: ExpertCard
    budgets: Mapping[str, Budgets]
    network: NetworkCard
    vector_entry_point: str | None = None
    agent_defaults: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    reward_features: str | None = None
    behaviour: str | None = None
    collection_workers: int | None = None

    def __post_init__(self) -> None:
        if "paper" not in self.budgets:
            raise ValueError(f"the card of {self.env_id} needs budgets['paper'] (the default)")
        if self.behaviour is not None and self.behaviour not in BEHAVIOUR_STATISTICS:
            raise ValueError(
                f"behaviour={self.behaviour!r}; valid: None, {', '.join(BEHAVIOUR_STATISTICS)}"
            )

    @property
    def env_class(self) -> type:
        return load_entry_point(self.entry_point)

    @property
    def task_space(self) -> TaskSpace:
        return self.env_class.task_space

    def budgets_for(self, profile: str) -> Budgets:
        """The budgets of ``profile``, or the default (``"paper"``) ones."""
        return self.budgets.get(profile, self.budgets["paper"])

    def workers(self, cpu_count: int | None) -> int:
        """Processes to collect episodes with on a machine of ``cpu_count`` cores."""
        if self.collection_workers is not None:
            return self.collection_workers
        return max(1, min(2, cpu_count or 1))

    def reward_features_function(self) -> Callable | None:
        return None if self.reward_features is None else load_entry_point(self.reward_features)


_CARDS: dict[str, EnvCard] = {}
_RETIRED: dict[str, str] = {}


def register_env(card: EnvCard) -> None:
    """Register ``card``'s env with gymnasium and the card itself (idempotent)."""
    _CARDS[card.env_id] = card
    if card.env_id not in gymnasium.registry:
        # No max_episode_steps: each env truncates itself at its fixed horizon.
        gymnasium.register(
            id=card.env_id,
            entry_point=card.entry_point,
            vector_entry_point=card.vector_entry_point,
        )


def retire_env(old_id: str, new_id: str) -> None:
    """Record that ``old_id`` was replaced by ``new_id`` (behaviour changed): asking for the
    old id's card then names the new one (gymnasium itself refuses ``gym.make(old_id)``)."""
    _RETIRED[old_id] = new_id


def env_ids() -> tuple[str, ...]:
    """The ids of every registered basis-bench env, in registration order."""
    return tuple(_CARDS)


def env_card(env_id: str) -> EnvCard:
    """The card of a registered env.

    Raises:
        ValueError: an unknown or retired id (the message names the valid ones).
    """
    if env_id in _CARDS:
        return _CARDS[env_id]
    if env_id in _RETIRED:
        raise ValueError(
            f"environment {env_id!r} was retired when its behaviour changed; use "
            f"{_RETIRED[env_id]!r}"
        )
    raise ValueError(f"unknown environment {env_id!r}; valid: {', '.join(_CARDS)}")


@functools.cache
def env_spaces(env_id: str) -> tuple[gymnasium.Space, gymnasium.Space]:
    """``(observation_space, action_space)`` of the env's plain observation (no task in it),
    read from gymnasium once per process."""
    env_card(env_id)
    env = gymnasium.make(env_id)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def load_entry_point(entry_point: str) -> Any:
    """The attribute named by ``"module:attribute"``."""
    module, _, attribute = entry_point.partition(":")
    if not module or not attribute:
        raise ValueError(f"an entry point looks like 'module:attribute', got {entry_point!r}")
    return getattr(importlib.import_module(module), attribute)
