"""Metrics that score an IRL agent on a demonstrated task: pure functions, numpy in, numbers out.

==========================  ====================================================================
module                      what
==========================  ====================================================================
:mod:`.value`               expected value difference, normalised score (true returns)
:mod:`.reward`              reward MSE (the paper's), Pearson correlation, affine MSE, EPIC
                            distance, and all of them on a coverage set (:func:`reward_scores`)
:mod:`.coverage`            a fixed, agent-independent coverage set of transitions
:mod:`.reference_rewards`   reference rows: constant, true, pre-training, equal-weight, random
:mod:`.true_reward`         true rewards as functions of ``(obs, actions, next_obs)`` for EPIC
:mod:`.behaviour`           fruit colour shares, lane occupancy, TV distance, feature gap
:mod:`.aggregate`           mean/std over seeds, IQM, stratified-bootstrap CIs, P(X > Y)
==========================  ====================================================================

Typical use, with ``expert`` and ``agent`` lists of evaluation-seed
:class:`~basis_bench.demos.Episode` records::

    evd = expected_value_difference([e.total_return for e in expert],
                                    [e.total_return for e in agent])
    err = reward_error(inferred_rewards, evaluation_data.rewards)
    obs, acts, next_obs, _ = episode_transitions(expert + agent)
    epic = epic_distance(true_reward_function("BasisFruit-v1", "test"), inferred_reward_fn,
                         coverage_states=next_obs, actions=4, gamma=0.99, seed=0)

Scores comparable across agents, on one coverage set, with the reference rows beside them::

    coverage = basis_bench.harness.coverage.collect_coverage("BasisFruit-v1", "test", 0, 4)
    scores = reward_scores(inferred_reward_fn, None, coverage)  # None: the coverage task's
    rows = {name: reward_scores(fn, None, coverage)
            for name, fn in reference_rewards("BasisFruit-v1", "test", coverage).items()}
"""

from basis_bench.metrics.aggregate import (
    DEFAULT_RESAMPLES,
    Interval,
    MeanStd,
    interquartile_mean,
    iqm_confidence_interval,
    mean_std,
    probability_of_improvement,
    probability_of_improvement_ci,
)
from basis_bench.metrics.behaviour import (
    FRUIT_TERMS,
    Shares,
    feature_expectation_gap,
    feature_expectations,
    fruit_colour_shares,
    fruit_share_distance,
    lane_occupancy,
    lane_occupancy_distance,
    total_variation_distance,
)
from basis_bench.metrics.coverage import (
    RANDOM_SOURCE,
    Coverage,
    coverage_from_episodes,
    expert_source,
)
from basis_bench.metrics.reference_rewards import random_network_reward, reference_rewards
from basis_bench.metrics.reward import (
    EpicEstimate,
    RewardError,
    RewardFn,
    RewardScores,
    canonicalize_tabular,
    epic_distance,
    epic_distance_tabular,
    is_constant,
    reward_affine_fit,
    reward_affine_mse,
    reward_error,
    reward_mse,
    reward_pearson,
    reward_scores,
    sample_canonicalize,
)
from basis_bench.metrics.true_reward import (
    episode_transitions,
    logged_next_state_reward,
    true_reward_function,
)
from basis_bench.metrics.value import (
    ValueSummary,
    expected_value_difference,
    normalised_score,
    value_summary,
)

__all__ = [
    "DEFAULT_RESAMPLES",
    "FRUIT_TERMS",
    "RANDOM_SOURCE",
    "Coverage",
    "EpicEstimate",
    "Interval",
    "MeanStd",
    "RewardError",
    "RewardFn",
    "RewardScores",
    "Shares",
    "ValueSummary",
    "canonicalize_tabular",
    "coverage_from_episodes",
    "epic_distance",
    "epic_distance_tabular",
    "episode_transitions",
    "expected_value_difference",
    "expert_source",
    "feature_expectation_gap",
    "feature_expectations",
    "fruit_colour_shares",
    "fruit_share_distance",
    "interquartile_mean",
    "iqm_confidence_interval",
    "is_constant",
    "lane_occupancy",
    "lane_occupancy_distance",
    "logged_next_state_reward",
    "mean_std",
    "normalised_score",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "random_network_reward",
    "reference_rewards",
    "reward_affine_fit",
    "reward_affine_mse",
    "reward_error",
    "reward_mse",
    "reward_pearson",
    "reward_scores",
    "sample_canonicalize",
    "total_variation_distance",
    "true_reward_function",
    "value_summary",
]
