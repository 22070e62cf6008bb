"""basis-bench's multi-task environments, their cards and their registration with gymnasium.

=====================  =========================================  ==========================
id                     class                                      simulator
=====================  =========================================  ==========================
BasisFruit-v1          :class:`~.fruit.BasisFruitEnv`             MiniGrid
BasisHighway-v0        :class:`~.highway.BasisHighwayEnv`         highway-env highway-fast
BasisRoundabout-v0     :class:`~.roundabout.BasisRoundaboutEnv`   highway-env roundabout-v1
=====================  =========================================  ==========================

Each env's facts beyond its class (expert, budgets, network shape, ...) are on its
:class:`~.card.EnvCard` (:mod:`.cards`); code outside ``envs/`` reads them with
:func:`env_card`.
"""

from __future__ import annotations

import importlib.metadata

from basis_bench.envs.card import (
    EnvCard,
    ExpertCard,
    NetworkCard,
    env_card,
    env_ids,
    env_spaces,
    load_entry_point,
    register_env,
    retire_env,
)
from basis_bench.envs.cards import BUILT_IN, RETIRED
from basis_bench.tasks import TaskSpace

__all__ = [
    "ENV_IDS",
    "EnvCard",
    "ExpertCard",
    "NetworkCard",
    "env_card",
    "env_ids",
    "env_spaces",
    "load_entry_point",
    "register_env",
    "register_envs",
    "task_space",
]

ENV_IDS = tuple(card.env_id for card in BUILT_IN)
"""basis-bench's own environments (:func:`env_ids` also lists envs registered from cards)."""


ENTRY_POINT_GROUP = "basis_bench.envs"
"""The entry-point group through which installed packages add env cards (each entry point
names an :class:`~.card.EnvCard`), e.g. in their ``pyproject.toml``::

    [project.entry-points."basis_bench.envs"]
    my-env = "my_package.cards:MY_CARD"
"""


def register_envs() -> None:
    """Register the built-in environments and those of installed packages' cards with
    gymnasium (idempotent)."""
    for card in BUILT_IN:
        register_env(card)
    for old, new in RETIRED.items():
        retire_env(old, new)
    for entry_point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        card = entry_point.load()
        if not isinstance(card, EnvCard):
            raise TypeError(
                f"entry point {entry_point.name!r} of group {ENTRY_POINT_GROUP!r} names a "
                f"{type(card).__name__}, not an EnvCard"
            )
        register_env(card)


def task_space(env_id: str) -> TaskSpace:
    """The :class:`~basis_bench.tasks.TaskSpace` (terms, parameters, suite) of a registered env."""
    return env_card(env_id).task_space
