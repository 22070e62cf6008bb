"""Expert demonstrations of the pre-training tasks, for multi-task IRL pre-training (``mt-irl``).

This is harness code: the harness, not the agent, decides which expert demonstrates and from
which seeds. :func:`expert_demonstration_source` returns a
:data:`~basis_bench.agents.protocol.DemonstrationSource` for
:func:`~basis_bench.agents.protocol.make_pretraining_suite`: task ``k``'s demonstrations are
``train/k``'s expert (:func:`~basis_bench.experts.load_expert`, the env's default Boltzmann
temperature) from the ``demo`` seed stream of collection seed
``PRETRAIN_DEMO_SEED_OFFSET + seed``: a block of episode seeds that no run's test-task
demonstrations (collection seed ``seed``) nor evaluation episodes use, for any run seed below the
offset. Each task's episodes are stored once as a dataset under ``root`` (the default dataset
id) and loaded from there afterwards; asking for more than is stored collects again.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from basis_bench.envs import env_card
from basis_bench.agents.protocol import DemonstrationSource
from basis_bench.demos import (
    DatasetError,
    DatasetExistsError,
    DatasetNotFoundError,
    Demonstrations,
    collect_episodes,
    default_dataset_id,
    describe_dataset,
    load_demonstrations,
    write_dataset,
)

__all__ = ["PRETRAIN_DEMO_SEED_OFFSET", "expert_demonstration_source", "pretraining_demo_seed"]

PRETRAIN_DEMO_SEED_OFFSET = 1_000
"""Pre-training-task demonstrations of run ``seed`` use collection seed ``1000 + seed``."""


def pretraining_demo_seed(seed: int) -> int:
    """The collection seed of run ``seed``'s pre-training-task demonstrations."""
    return PRETRAIN_DEMO_SEED_OFFSET + int(seed)


def _default_expert(env_id: str, task: str):
    from basis_bench.experts import expert_description, load_expert

    expert = load_expert(env_id, task)
    return expert, expert_description(env_id, expert.temperature)


def expert_demonstration_source(
    env_id: str,
    seed: int,
    root: str | os.PathLike,
    *,
    expert: Callable[[str], tuple[object, dict]] | None = None,
    progress: bool = False,
) -> DemonstrationSource:
    """A demonstration source of the pre-training tasks' experts (see the module docstring).

    Arguments:
        seed: the run seed; demonstrations come from collection seed
            :func:`pretraining_demo_seed` ``(seed)``.
        root: where the datasets are stored.
        expert: ``expert(task_name) -> (policy, description)``, the demonstrator of a task and
            its JSON-ready description with a ``kind`` (default: the env's expert; tests pass a
            random policy for the driving envs, whose experts may not be trained).
    """
    from basis_bench.experts import same_expert

    make_expert = expert or (lambda task: _default_expert(env_id, task))
    collection_seed = pretraining_demo_seed(seed)

    def source(
        task_index: int, transitions: int | None, trajectories: int | None
    ) -> Demonstrations:
        task = f"train/{int(task_index)}"
        policy, description = make_expert(task)
        dataset_id = default_dataset_id(env_id, task, description, collection_seed)
        amount = {"transitions": transitions} if transitions else {"trajectories": trajectories}
        force = False
        try:
            demos = load_demonstrations(dataset_id, root=root, env_id=env_id, **amount)
            if same_expert(describe_dataset(dataset_id, root=root)["expert"], description):
                return demos
            force = True  # demonstrations of an earlier expert: collect them again
        except DatasetNotFoundError:
            pass
        except DatasetError as error:
            if "asked for" not in str(error):  # only "holds fewer" is repaired by collecting
                raise
            force = True
        episodes = collect_episodes(
            env_id,
            task,
            policy,
            transitions=transitions,
            episodes=trajectories,
            seed=collection_seed,
            kind="demo",
            progress=progress,
            workers=env_card(env_id).workers(os.cpu_count()),
        )
        try:
            write_dataset(
                episodes,
                env_id=env_id,
                task=task,
                expert=description,
                seed=collection_seed,
                root=root,
                force=force,
            )
        except DatasetExistsError:  # written meanwhile by another process: the same data
            pass
        return load_demonstrations(dataset_id, root=root, env_id=env_id, **amount)

    return source
