"""Demonstration datasets: collect expert rollouts, store them as Minari datasets, load them.

    episodes = collect_episodes("BasisFruit-v1", "test", policy, transitions=10_000, seed=0)
    dataset_id = write_dataset(
        episodes, env_id="BasisFruit-v1", task="test", expert={"kind": "planner"}, seed=0
    )
    demos = load_demonstrations(dataset_id, env_id="BasisFruit-v1", transitions=1_000)  # agents
    truth = load_evaluation_data(dataset_id, transitions=1_000)  # metrics only, never agents

:mod:`~basis_bench.demos.collect` collects episodes (the episodes and seed streams are
:mod:`basis_bench.rollouts`'), :mod:`~basis_bench.demos.store` holds the format, the ids, the
metadata and the checksums, :mod:`~basis_bench.demos.load` the typed loaders of
:mod:`~basis_bench.demos.types`, and :mod:`~basis_bench.demos.errors` the errors.
"""

from basis_bench.demos.collect import collect_episodes
from basis_bench.demos.errors import (
    DatasetError,
    DatasetExistsError,
    DatasetIntegrityError,
    DatasetNotFoundError,
    DatasetStaleError,
    DatasetTooSmallError,
)
from basis_bench.demos.load import (
    dataset_record,
    describe_dataset,
    load_demonstrations,
    load_evaluation_data,
)
from basis_bench.demos.store import (
    DEFAULT_ROOT,
    NAMESPACE,
    data_sha256,
    dataset_root,
    default_dataset_id,
    list_datasets,
    write_dataset,
)
from basis_bench.demos.types import DemonstrationInfo, Demonstrations, EvaluationData
from basis_bench.rollouts import (
    EPISODES_PER_STREAM,
    SEED_KINDS,
    STREAM_OFFSET,
    Episode,
    Policy,
    episode_seed,
    episode_seeds,
    policy_rng,
)

__all__ = [
    "DEFAULT_ROOT",
    "EPISODES_PER_STREAM",
    "NAMESPACE",
    "SEED_KINDS",
    "STREAM_OFFSET",
    "DatasetError",
    "DatasetExistsError",
    "DatasetIntegrityError",
    "DatasetNotFoundError",
    "DatasetStaleError",
    "DatasetTooSmallError",
    "DemonstrationInfo",
    "Demonstrations",
    "Episode",
    "EvaluationData",
    "Policy",
    "collect_episodes",
    "data_sha256",
    "dataset_record",
    "dataset_root",
    "default_dataset_id",
    "describe_dataset",
    "episode_seed",
    "episode_seeds",
    "list_datasets",
    "load_demonstrations",
    "load_evaluation_data",
    "policy_rng",
    "write_dataset",
]
