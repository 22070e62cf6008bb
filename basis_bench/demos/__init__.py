"""Demonstration datasets: collect expert rollouts, store them as Minari datasets, load them.

    episodes = collect_episodes("BasisFruit-v1", "test", policy, transitions=10_000, seed=0)
    dataset_id = write_dataset(
        episodes, env_id="BasisFruit-v1", task="test", expert={"kind": "planner"}, seed=0
    )
    demos = load_demonstrations(dataset_id, env_id="BasisFruit-v1", transitions=1_000)  # agents
    truth = load_evaluation_data(dataset_id, transitions=1_000)  # metrics only, never agents

See :mod:`basis_bench.demos.collect` for the seed streams and :mod:`basis_bench.demos.dataset`
for the format, the metadata and the checksums.
"""

from basis_bench.demos.collect import (
    EPISODES_PER_STREAM,
    SEED_KINDS,
    STREAM_OFFSET,
    Episode,
    Policy,
    collect_episodes,
    episode_seed,
    episode_seeds,
    policy_rng,
)
from basis_bench.demos.dataset import (
    DEFAULT_ROOT,
    NAMESPACE,
    DemonstrationInfo,
    Demonstrations,
    EvaluationData,
    data_sha256,
    dataset_root,
    default_dataset_id,
    describe_dataset,
    list_datasets,
    load_demonstrations,
    load_evaluation_data,
    write_dataset,
)
from basis_bench.demos.errors import (
    DatasetError,
    DatasetExistsError,
    DatasetIntegrityError,
    DatasetNotFoundError,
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
    "DemonstrationInfo",
    "Demonstrations",
    "Episode",
    "EvaluationData",
    "Policy",
    "collect_episodes",
    "data_sha256",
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
