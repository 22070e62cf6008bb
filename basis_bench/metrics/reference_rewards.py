"""Reference rewards: the rows an inferred reward's scores are read against.

A reward score means little alone: is an EPIC distance of 0.3 good? :func:`reference_rewards`
gives the rewards that bracket an agent on the same coverage set
(:func:`~basis_bench.metrics.reward_scores`):

==================  ============================================================================
row                 reward
==================  ============================================================================
``constant``        zero everywhere: the worst scores by the constant rule (pearson 0,
                    affine_mse 1, EPIC ``sqrt(1/2)``)
``true``            the scored task's true reward itself: EPIC 0, pearson 1, affine_mse 0
``train/k``         each pre-training task's true reward (its weights *and* parameters): what
                    an agent gets by recalling a pre-training task instead of the test task
``equal-weight``    every reward term weighted ``1 / len(terms)``, the scored task's parameters:
                    on Fruit "any fruit = 1" (scaled), the hand-made answer that expert-only
                    transitions scored as better than every agent
``random-network``  a fixed random MLP of the flattened ``(obs, one-hot action, next_obs)``
==================  ============================================================================

On envs whose card names a batched features function (Fruit) the task rewards are functions of
any transition. On the driving envs they are known on the coverage set's transitions only
(:meth:`~basis_bench.metrics.coverage.Coverage.reward_function` looks each next observation up,
like :func:`~basis_bench.metrics.logged_next_state_reward`), which is enough for
:func:`~basis_bench.metrics.reward_scores`: its EPIC draws every sample from the coverage set.
"""

from __future__ import annotations

import numpy as np

from basis_bench.envs import task_space
from basis_bench.metrics._checks import rng_from
from basis_bench.metrics.coverage import Coverage
from basis_bench.metrics.reward import RewardFn

__all__ = ["RANDOM_NETWORK_HIDDEN", "random_network_reward", "reference_rewards"]

RANDOM_NETWORK_HIDDEN = (64, 64)
"""Hidden widths of the ``random-network`` row's MLP (tanh)."""


def reference_rewards(
    env_id: str, task: str, coverage: Coverage, seed: int = 0
) -> dict[str, RewardFn]:
    """The reference rows of ``env_id``'s ``task`` on ``coverage``, by row name.

    In order: ``constant``, ``true``, ``train/0`` ... ``train/K-1``, ``equal-weight``,
    ``random-network`` (see the module docstring). ``seed`` seeds the random network only.

    Raises:
        ValueError: when ``coverage`` is of another env or task, or lacks a pre-training task's
            logged features on a driving env (collect it with
            :func:`~basis_bench.harness.coverage.collect_coverage`).
    """
    space = task_space(env_id)
    name = space.task(task).name
    if coverage.env_id != env_id or coverage.task != name:
        raise ValueError(
            f"the coverage set is of {coverage.env_id} {coverage.task!r}, not {env_id} {name!r}"
        )

    def constant(obs, actions, next_obs=None) -> np.ndarray:
        return np.zeros(len(actions), dtype=np.float64)

    rows: dict[str, RewardFn] = {"constant": constant, "true": coverage.reward_function(name)}
    for train in space.train:
        rows[train.name] = coverage.reward_function(train.name)
    equal = np.full(len(space.terms), 1.0 / len(space.terms))
    rows["equal-weight"] = coverage.reward_function(name, weights=equal)
    rows["random-network"] = random_network_reward(coverage, seed)
    return rows


def random_network_reward(coverage: Coverage, seed: int = 0) -> RewardFn:
    """A fixed random MLP reward of ``(obs, one-hot action, next_obs)``, seeded.

    Each state is flattened and standardised with the per-entry mean and standard deviation of
    the coverage set's states (``obs`` and ``next_obs`` together; an entry that never varies is
    only centred), concatenated as ``[obs, one_hot(action), next_obs]`` and fed through tanh
    layers of :data:`RANDOM_NETWORK_HIDDEN` and a linear output, weights drawn from
    ``N(0, 1 / fan_in)`` and biases 0 by ``numpy.random.default_rng(seed)``. Float64 numpy, so
    the same seed gives the same reward on every machine. A function of any transition.
    """
    rng = rng_from(seed)
    states = np.concatenate([coverage.obs, coverage.next_obs]).reshape(2 * len(coverage), -1)
    states = states.astype(np.float64)
    mean = states.mean(axis=0)
    std = states.std(axis=0)
    std = np.where(std > 0, std, 1.0)
    n_actions = int(coverage.n_actions)
    width = states.shape[1]
    sizes = (2 * width + n_actions, *RANDOM_NETWORK_HIDDEN, 1)
    layers = [
        rng.normal(0.0, 1.0 / np.sqrt(fan_in), size=(fan_in, fan_out))
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:])
    ]

    def reward_fn(obs, actions, next_obs) -> np.ndarray:
        actions = np.asarray(actions, dtype=np.int64).reshape(-1)
        batch = len(actions)
        before = (np.asarray(obs, dtype=np.float64).reshape(batch, -1) - mean) / std
        after = (np.asarray(next_obs, dtype=np.float64).reshape(batch, -1) - mean) / std
        if before.shape[1] != width or after.shape[1] != width:
            raise ValueError(f"states must flatten to {width} entries")
        if np.any(actions < 0) or np.any(actions >= n_actions):
            raise ValueError(f"actions must be in [0, {n_actions})")
        x = np.concatenate([before, np.eye(n_actions)[actions], after], axis=1)
        for weights in layers[:-1]:
            x = np.tanh(x @ weights)
        return (x @ layers[-1])[:, 0]

    return reward_fn
