"""Aggregates over seeds (runs) and tasks, following Agarwal et al. 2021, "Deep reinforcement
learning at the edge of the statistical precipice" (NeurIPS 2021, arXiv:2108.13264).

Scores are a ``(runs x tasks)`` matrix: row ``i`` the ``i``-th seed, column ``j`` a task (an
environment, a demonstration count...); a 1-D array is one task. Use scores where higher is
better and that are comparable across tasks (e.g. the normalised score); for the expected value
difference, lower is better, so swap the agents in :func:`probability_of_improvement`.

**Bootstrap.** Confidence intervals are *stratified* percentile bootstrap intervals: each
resample draws, for every task column independently, ``runs`` rows with replacement from that
column (Agarwal et al.'s stratification by task), recomputes the statistic on the resampled
matrix, and the interval is the ``(1 - c) / 2`` and ``(1 + c) / 2`` quantiles of the
``n_resamples`` statistics (default 2000, confidence ``c = 0.95``). Resampling is written here
(no scipy needed) and is deterministic given ``seed``.

**Hierarchical bootstrap** (:func:`hierarchical_bootstrap_ci`): where each seed has several
evaluation episodes, the variation between episodes is part of the uncertainty too. Each
resample draws the seeds with replacement, then, within each drawn seed, its episodes with
replacement, and recomputes the mean over seeds of the per-seed means; with 3 seeds an interval
over seeds alone has only 10 distinct resamples and can be much narrower than the episodes'
spread warrants.

**Paired and two-sample bootstrap** (:func:`bootstrap_ci`, :func:`difference_ci`,
:func:`ratio_ci`): comparisons of two agents. Where the cells pair (the same env, demonstration
count and seed: the same dataset, evaluation starts and coverage set), ``paired=True`` draws one
set of seed indices per resample and applies it to both agents' values, so the interval is that
of the per-seed differences (or of the ratio of the two means over the same seeds); otherwise
each agent's values are resampled independently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from basis_bench.metrics._checks import (
    check_confidence,
    check_positive_int,
    finite_matrix,
    finite_vector,
    rng_from,
)

__all__ = [
    "DEFAULT_RESAMPLES",
    "Interval",
    "MeanStd",
    "bootstrap_ci",
    "difference_ci",
    "hierarchical_bootstrap_ci",
    "interquartile_mean",
    "iqm_confidence_interval",
    "mean_std",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "ratio_ci",
]

DEFAULT_RESAMPLES = 2000
_MAX_ELEMENTS = 4_000_000  # per vectorised bootstrap chunk


@dataclass(frozen=True)
class MeanStd:
    """Mean and sample standard deviation (``ddof = 1``) of ``n`` values."""

    mean: float
    std: float
    """NaN when ``n == 1`` (the sample standard deviation is undefined)."""
    n: int


def mean_std(values) -> MeanStd:
    """Mean and sample standard deviation ``sqrt(sum (x - mean)^2 / (n - 1))`` over seeds.

    The paper's error bars (mean and standard deviation of 10 seeds). ``std`` is NaN for a
    single value.
    """
    x = finite_vector(values, "values")
    std = float(np.std(x, ddof=1)) if x.size > 1 else float("nan")
    return MeanStd(mean=float(x.mean()), std=std, n=int(x.size))


@dataclass(frozen=True)
class Interval:
    """A point estimate and its bootstrap confidence interval ``[low, high]``."""

    estimate: float
    low: float
    high: float
    confidence: float
    n_resamples: int
    method: str = "stratified percentile bootstrap"


# ====================================================================== IQM
def _iqm_weights(n: int) -> np.ndarray:
    """Weights of the sorted values: the overlap of ``[i/n, (i+1)/n]`` with ``[1/4, 3/4]``,
    times 2, computed exactly in units of ``1 / (4n)``."""
    starts = 4 * np.arange(n)
    overlap = np.clip(np.minimum(starts + 4, 3 * n) - np.maximum(starts, n), 0, None)
    return overlap / (2.0 * n)


def _iqm_rows(sorted_rows: np.ndarray) -> np.ndarray:
    return sorted_rows @ _iqm_weights(sorted_rows.shape[-1])


def interquartile_mean(scores) -> float:
    """Interquartile mean (IQM): the mean of the middle 50% of all scores, pooled over runs
    and tasks.

    With the ``n`` scores sorted, ``x_(0) <= ... <= x_(n-1)``, each occupies the quantile range
    ``[i/n, (i+1)/n]``; IQM is twice the integral of this step quantile function over
    ``[1/4, 3/4]``: ``IQM = sum_i 2 |[i/n, (i+1)/n] ∩ [1/4, 3/4]| x_(i)``. Scores straddling a
    quartile count with a fractional weight, so every ``n`` gives exactly the middle half.
    When ``n`` is a multiple of 4 this is the plain 25%-trimmed mean
    (``scipy.stats.trim_mean(x, 0.25)``, what Agarwal et al.'s rliable computes); otherwise
    ``trim_mean`` drops only ``floor(n / 4)`` scores each side and the two differ (``n = 10``:
    here ``0.1 x_(2) + 0.2 (x_(3) + ... + x_(6)) + 0.1 x_(7)``, ``trim_mean`` the plain mean of
    ``x_(2) .. x_(7)``).
    """
    x = finite_matrix(scores, "scores").reshape(-1)
    return float(_iqm_rows(np.sort(x)))


def _stratified(rng: np.random.Generator, scores: np.ndarray, n_resamples: int) -> np.ndarray:
    """Resampled row indices ``(n_resamples, runs, tasks)``: per task column, independently."""
    runs, tasks = scores.shape
    return rng.integers(0, runs, size=(n_resamples, runs, tasks))


def _percentile_interval(stats: np.ndarray, confidence: float) -> tuple[float, float]:
    low, high = np.quantile(stats, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(low), float(high)


def iqm_confidence_interval(
    scores,
    *,
    n_resamples: int = DEFAULT_RESAMPLES,
    confidence: float = 0.95,
    seed: int | np.random.Generator = 0,
) -> Interval:
    """IQM of a ``(runs x tasks)`` score matrix with a stratified-bootstrap confidence interval.

    See the module docstring for the bootstrap and :func:`interquartile_mean` for the IQM.
    The same ``seed`` gives the same interval.
    """
    matrix = finite_matrix(scores, "scores")
    n_resamples = check_positive_int(n_resamples, "n_resamples")
    confidence = check_confidence(confidence)
    rng = rng_from(seed)
    runs, tasks = matrix.shape
    index = _stratified(rng, matrix, n_resamples)
    columns = np.arange(tasks)
    stats = np.empty(n_resamples)
    per_chunk = max(1, _MAX_ELEMENTS // (runs * tasks))
    for start in range(0, n_resamples, per_chunk):
        chunk = index[start : start + per_chunk]
        resampled = matrix[chunk, columns].reshape(len(chunk), -1)
        stats[start : start + len(chunk)] = _iqm_rows(np.sort(resampled, axis=1))
    low, high = _percentile_interval(stats, confidence)
    return Interval(interquartile_mean(matrix), low, high, confidence, n_resamples)


# ====================================================================== probability of improvement
def _pair_matrices(x, y) -> tuple[np.ndarray, np.ndarray]:
    a, b = finite_matrix(x, "x"), finite_matrix(y, "y")
    if a.shape[1] != b.shape[1]:
        raise ValueError(
            f"x and y must score the same tasks (columns): {a.shape[1]} vs {b.shape[1]}"
        )
    return a, b


def _improvement(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``P(X > Y)`` per leading batch entry: ``a (..., n, m)``, ``b (..., k, m)``."""
    diff = a[..., :, None, :] - b[..., None, :, :]  # (..., n, k, m)
    wins = (diff > 0).mean(axis=(-3, -2)) + 0.5 * (diff == 0).mean(axis=(-3, -2))
    return wins.mean(axis=-1)


def probability_of_improvement(x, y) -> float:
    """Probability of improvement ``P(X > Y)`` of agent X over agent Y (Agarwal et al. 2021).

    Per task ``j``: ``P_j = U_j / (n k)``, ``U_j`` the Mann-Whitney U statistic of X's ``n``
    scores against Y's ``k`` scores, i.e. the share of pairs ``(x_a, y_b)`` with ``x_a > y_b``,
    ties counted 1/2. Then ``P(X > Y) = mean_j P_j``. In ``[0, 1]``, ``P(X > Y) + P(Y > X) = 1``,
    0.5 for agents that score alike.

    Arguments:
        x: X's scores, ``(n runs x m tasks)`` (or 1-D, one task).
        y: Y's scores, ``(k runs x m tasks)``, the same tasks in the same column order.
    """
    a, b = _pair_matrices(x, y)
    return float(_improvement(a, b))


def probability_of_improvement_ci(
    x,
    y,
    *,
    n_resamples: int = DEFAULT_RESAMPLES,
    confidence: float = 0.95,
    seed: int | np.random.Generator = 0,
) -> Interval:
    """:func:`probability_of_improvement` with a stratified-bootstrap confidence interval.

    Each resample draws X's runs and Y's runs with replacement, per task column and
    independently for the two agents (X's indices first, then Y's), and recomputes
    ``P(X > Y)``. The same ``seed`` gives the same interval.
    """
    a, b = _pair_matrices(x, y)
    n_resamples = check_positive_int(n_resamples, "n_resamples")
    confidence = check_confidence(confidence)
    rng = rng_from(seed)
    index_a = _stratified(rng, a, n_resamples)
    index_b = _stratified(rng, b, n_resamples)
    columns = np.arange(a.shape[1])
    stats = np.empty(n_resamples)
    per_chunk = max(1, _MAX_ELEMENTS // (a.shape[0] * b.shape[0] * a.shape[1]))
    for start in range(0, n_resamples, per_chunk):
        stop = min(n_resamples, start + per_chunk)
        stats[start:stop] = _improvement(
            a[index_a[start:stop], columns], b[index_b[start:stop], columns]
        )
    low, high = _percentile_interval(stats, confidence)
    return Interval(float(_improvement(a, b)), low, high, confidence, n_resamples)


# ====================================================================== hierarchical bootstrap
def hierarchical_bootstrap_ci(
    groups,
    *,
    n_resamples: int = DEFAULT_RESAMPLES,
    confidence: float = 0.95,
    seed: int | np.random.Generator = 0,
) -> Interval:
    """Mean of group means with a two-level (hierarchical) percentile bootstrap interval.

    ``groups`` are the seeds, each a 1-D array of its values (e.g. per-episode value
    differences; lengths may differ). The estimate is ``mean_s mean_i x[s][i]``, the mean over
    seeds of each seed's mean. Each resample draws ``S`` seeds with replacement from the ``S``
    given, then, independently for each drawn seed, as many values as it has with replacement
    from its own values, and recomputes the estimate; the interval is the ``(1 - c) / 2`` and
    ``(1 + c) / 2`` quantiles of the resampled estimates. Groups of one value each reduce it to
    the ordinary bootstrap of the mean over seeds; a single group to the bootstrap over its
    values. The same ``seed`` gives the same interval.
    """
    arrays = [finite_vector(g, f"groups[{i}]") for i, g in enumerate(groups)]
    if not arrays:
        raise ValueError("groups is empty: give at least one group of values")
    n_resamples = check_positive_int(n_resamples, "n_resamples")
    confidence = check_confidence(confidence)
    rng = rng_from(seed)
    sizes = np.array([a.size for a in arrays])
    width, count = int(sizes.max()), len(arrays)
    padded = np.zeros((count, width))
    for i, array in enumerate(arrays):
        padded[i, : array.size] = array
    stats = np.empty(n_resamples)
    per_chunk = max(1, _MAX_ELEMENTS // (count * width))
    for start in range(0, n_resamples, per_chunk):
        m = min(per_chunk, n_resamples - start)
        chosen = rng.integers(0, count, size=(m, count))
        n_chosen = sizes[chosen][..., None]
        inner = np.floor(rng.random((m, count, width)) * n_chosen).astype(np.int64)
        values = padded[chosen[..., None], inner]
        valid = np.arange(width) < n_chosen
        means = np.where(valid, values, 0.0).sum(axis=-1) / n_chosen[..., 0]
        stats[start : start + m] = means.mean(axis=-1)
    low, high = _percentile_interval(stats, confidence)
    estimate = float(np.mean([a.mean() for a in arrays]))
    return Interval(
        estimate, low, high, confidence, n_resamples, method="hierarchical percentile bootstrap"
    )


# ====================================================================== paired / two-sample
def bootstrap_ci(
    statistic,
    *samples,
    paired: bool = True,
    n_resamples: int = DEFAULT_RESAMPLES,
    confidence: float = 0.95,
    seed: int | np.random.Generator = 0,
    method: str | None = None,
) -> Interval:
    """A percentile bootstrap interval of ``statistic`` over seeds, for one or more samples.

    ``samples`` are 1-D arrays of per-seed values. ``statistic(*arrays)`` takes arrays of shape
    ``(m, n_i)`` (``m`` resamples, a sample's ``n_i`` values each) and returns ``m`` numbers;
    the estimate is ``statistic`` of the samples as given. ``paired=True``: every sample has the
    same length and entry ``i`` of each is seed ``i``; each resample draws ``n`` seed indices
    with replacement and applies them to every sample. ``paired=False``: each sample is
    resampled with replacement on its own (samples first to last). A non-finite resampled
    statistic (a ratio over a zero mean) makes the interval's bounds non-finite (NaN or inf)
    rather than being dropped. The same ``seed`` gives the same interval.
    """
    arrays = [finite_vector(s, f"samples[{i}]") for i, s in enumerate(samples)]
    if not arrays:
        raise ValueError("give at least one sample")
    if paired and len({a.size for a in arrays}) != 1:
        sizes = ", ".join(str(a.size) for a in arrays)
        raise ValueError(f"paired samples must have the same length (seeds): {sizes}")
    n_resamples = check_positive_int(n_resamples, "n_resamples")
    confidence = check_confidence(confidence)
    rng = rng_from(seed)
    stats = np.empty(n_resamples)
    per_chunk = max(1, _MAX_ELEMENTS // sum(a.size for a in arrays))
    for start in range(0, n_resamples, per_chunk):
        m = min(per_chunk, n_resamples - start)
        if paired:
            index = rng.integers(0, arrays[0].size, size=(m, arrays[0].size))
            drawn = [a[index] for a in arrays]
        else:
            drawn = [a[rng.integers(0, a.size, size=(m, a.size))] for a in arrays]
        with np.errstate(divide="ignore", invalid="ignore"):
            stats[start : start + m] = statistic(*drawn)
    if np.all(np.isfinite(stats)):
        low, high = _percentile_interval(stats, confidence)
    else:
        low, high = float("nan"), float("nan")
    with np.errstate(divide="ignore", invalid="ignore"):
        estimate = float(np.asarray(statistic(*[a[None, :] for a in arrays])).reshape(-1)[0])
    method = method or f"{'paired' if paired else 'two-sample'} percentile bootstrap"
    return Interval(estimate, low, high, confidence, n_resamples, method=method)


def _mean_difference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return x.mean(axis=1) - y.mean(axis=1)


def _mean_ratio(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return x.mean(axis=1) / y.mean(axis=1)


def difference_ci(x, y, *, paired: bool = True, **kwargs) -> Interval:
    """``mean(x) - mean(y)`` over seeds with a :func:`bootstrap_ci` interval (paired: the mean
    of the per-seed differences ``x_i - y_i``, the same seeds drawn for both)."""
    return bootstrap_ci(_mean_difference, x, y, paired=paired, **kwargs)


def ratio_ci(x, y, *, paired: bool = True, **kwargs) -> Interval:
    """``mean(x) / mean(y)`` over seeds with a :func:`bootstrap_ci` interval (paired: each
    resample's two means over the same drawn seeds). NaN bounds where a resampled ``mean(y)``
    is 0."""
    return bootstrap_ci(_mean_ratio, x, y, paired=paired, **kwargs)
