"""Metrics that score an IRL agent on a demonstrated task: pure functions, numpy in, numbers out.

==========================  ====================================================================
module                      what
==========================  ====================================================================
:mod:`.value`               expected value difference, normalised score (true returns)
:mod:`.reward`              reward MSE (the paper's), Pearson correlation, EPIC distance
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
from basis_bench.metrics.reward import (
    EpicEstimate,
    RewardError,
    RewardFn,
    canonicalize_tabular,
    epic_distance,
    epic_distance_tabular,
    is_constant,
    reward_error,
    reward_mse,
    reward_pearson,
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
    "EpicEstimate",
    "Interval",
    "MeanStd",
    "RewardError",
    "RewardFn",
    "Shares",
    "ValueSummary",
    "canonicalize_tabular",
    "episode_transitions",
    "epic_distance",
    "epic_distance_tabular",
    "expected_value_difference",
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
    "reward_error",
    "reward_mse",
    "reward_pearson",
    "sample_canonicalize",
    "total_variation_distance",
    "true_reward_function",
    "value_summary",
]
