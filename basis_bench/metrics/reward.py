"""Reward-recovery metrics: how close an inferred reward ``r_hat`` is to the true reward ``r``.

Three measures, from the crudest to the most principled:

* :func:`reward_mse`, the paper's reward loss (Section 5): the mean squared error over the same
  transitions. It depends on the scale and offset of ``r_hat``, although an IRL reward is only
  defined up to positive scaling and potential shaping; a reward that induces exactly the
  expert's policy can score badly, so read it next to the two measures below.
* :func:`reward_pearson`: the Pearson correlation over the same transitions, invariant to
  positive scaling and to adding a constant, not to shaping.
* :func:`epic_distance` (sample-based) and :func:`epic_distance_tabular` (exact): the EPIC
  pseudometric of Gleave et al. 2020, "Quantifying differences in reward functions" (ICLR 2021,
  arXiv:2006.13900), invariant to positive scaling and potential shaping.
* :func:`reward_affine_mse`: the MSE left after the best fit ``a * r_hat + b`` (``a >= 0``) to
  ``r``, over ``var(r)``: invariant to positive scaling and offsets, 0 perfect, 1 no better
  than a constant.

:func:`reward_scores` computes all of them on one fixed, agent-independent coverage set of
transitions (:class:`~basis_bench.metrics.coverage.Coverage`), so that scores are comparable
across agents, and a trivial reward scores worse than the true one; compare against the
reference rewards of :mod:`basis_bench.metrics.reference_rewards`.

**Constant rewards** (Pearson correlation undefined: zero variance). A reward counts as
constant when its standard deviation is at most ``1e-10`` times its largest absolute value (for
a canonicalised reward: the largest absolute raw reward it was computed from, so that a pure
shaping term, which cancels to rounding noise, counts as constant).
Rule used everywhere here: if exactly one of the two rewards is constant, the correlation is
defined as **0** (a constant reward ranks no transition above another, so it explains none of
the other reward's variation; EPIC then gives ``sqrt(1/2) ~ 0.707``, the distance of an
uncorrelated reward); if both are constant, they agree (neither prefers any transition:
canonically both are the zero reward), so the correlation is **1** and EPIC 0. The results carry
flags saying when the rule applied, and :func:`reward_pearson` can return NaN or raise instead.
Non-finite inputs (NaN, inf) are always refused with a ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np

from basis_bench.metrics._checks import (
    check_gamma,
    check_positive_int,
    finite_vector,
    rng_from,
    same_length,
)

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""A batched reward function ``reward_fn(obs, actions, next_obs) -> (B,)``: ``obs`` and
``next_obs`` of shape ``(B, *obs_shape)``, ``actions`` of shape ``(B,)`` (int64)."""

CONSTANT_RTOL = 1e-10
"""A reward is constant when ``std <= CONSTANT_RTOL * max|value|``."""

ON_CONSTANT = ("define", "nan", "raise")


# ====================================================================== Pearson and MSE


class TransitionSet(Protocol):
    """What :func:`reward_scores` reads of a coverage set
    (:class:`~basis_bench.metrics.coverage.Coverage` is one)."""

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    n_actions: int

    def reward_function(self) -> RewardFn: ...


__all__ = [
    "EpicEstimate",
    "RewardError",
    "RewardFn",
    "RewardScores",
    "canonicalize_tabular",
    "epic_distance",
    "epic_distance_tabular",
    "is_constant",
    "reward_affine_fit",
    "reward_affine_mse",
    "reward_error",
    "reward_mse",
    "reward_pearson",
    "reward_scores",
    "sample_canonicalize",
]


def is_constant(values, scale: float | None = None) -> bool:
    """Whether ``values`` has (numerically) zero variance: ``std <= 1e-10 * scale``.

    ``scale`` defaults to ``max|values|``. Canonicalised rewards pass the largest absolute raw
    reward they were computed from, so that the rounding noise left when a reward's shaping
    cancels (values ~1e-17) counts as constant.
    """
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if scale is None:
        scale = float(np.max(np.abs(array)))
    return bool(np.std(array) <= CONSTANT_RTOL * scale)


def _pearson(
    a: np.ndarray,
    b: np.ndarray,
    weights: np.ndarray | None = None,
    scales: tuple[float | None, float | None] = (None, None),
) -> float:
    """Pearson correlation with the module's constant rule (see the module docstring)."""
    support = slice(None) if weights is None else weights > 0
    const_a, const_b = is_constant(a[support], scales[0]), is_constant(b[support], scales[1])
    if const_a and const_b:
        return 1.0
    if const_a or const_b:
        return 0.0
    w = np.full(a.shape, 1.0 / a.size) if weights is None else weights / weights.sum()
    da = a - np.sum(w * a)
    db = b - np.sum(w * b)
    rho = np.sum(w * da * db) / np.sqrt(np.sum(w * da * da) * np.sum(w * db * db))
    return float(np.clip(rho, -1.0, 1.0))


def reward_mse(r_hat, r) -> float:
    """The paper's reward loss ``MSE = mean_t (r_hat_t - r_t)^2`` over the same transitions.

    Source: the BASIS paper, Section 5 ("we compute the mean squared error between the agent's
    prediction of the reward, ``phi_e(s_t, a_t)^T w_e``, and the true environment reward").
    **Scale-dependent**: doubling ``r_hat`` changes it although the induced policies do not
    change; it is also not invariant to shaping. Prefer :func:`epic_distance` to compare
    agents whose rewards live on different scales.

    Arguments:
        r_hat: inferred rewards, shape ``(N,)``.
        r: true rewards of the same ``N`` transitions (e.g.
            :attr:`~basis_bench.demos.EvaluationData.rewards`).
    """
    inferred = finite_vector(r_hat, "r_hat")
    true = finite_vector(r, "r")
    same_length(inferred, true, "r_hat", "r")
    return float(np.mean((inferred - true) ** 2))


def reward_pearson(r_hat, r, *, on_constant: str = "define") -> float:
    """Pearson correlation ``rho = cov(r_hat, r) / (std(r_hat) std(r))`` over the transitions.

    In ``[-1, 1]``; invariant to positive scaling and offsets of either reward (a negative scale
    flips its sign), not to potential shaping.

    Arguments:
        r_hat: inferred rewards, shape ``(N,)``, ``N >= 2``.
        r: true rewards of the same transitions.
        on_constant: what to do when either reward is constant (zero variance): ``"define"``
            (default) applies the module's rule, 0 if exactly one is constant and 1 if both are;
            ``"nan"`` returns NaN; ``"raise"`` raises ``ValueError``.
    """
    if on_constant not in ON_CONSTANT:
        raise ValueError(f"on_constant={on_constant!r}; valid: {', '.join(ON_CONSTANT)}")
    inferred = finite_vector(r_hat, "r_hat", min_size=2)
    true = finite_vector(r, "r", min_size=2)
    same_length(inferred, true, "r_hat", "r")
    if on_constant != "define" and (is_constant(inferred) or is_constant(true)):
        which = "r_hat" if is_constant(inferred) else "r"
        if on_constant == "nan":
            return float("nan")
        raise ValueError(f"{which} is constant, so its Pearson correlation is undefined")
    return _pearson(inferred, true)


def reward_affine_fit(r_hat, r) -> tuple[float, float, float]:
    """The least-squares fit ``r ~ a * r_hat + b`` with ``a >= 0``: ``(a, b, affine_mse)``.

    ``affine_mse = mean((r - a * r_hat - b)^2) / var(r)``, the share of the true reward's
    variance that the best positively scaled and shifted ``r_hat`` leaves unexplained: **0** is
    perfect up to positive scaling and offset, **1** no better than a constant (``a = 0``,
    ``b = mean(r)``). Where the correlation is positive this is ``1 - rho^2``. The slope is
    constrained to ``a >= 0`` because an IRL reward is defined up to *positive* scaling only:
    ``-r`` asks for the opposite behaviour, so it scores 1, not 0 (an unconstrained fit would
    score it 0). Invariant to ``r_hat -> c * r_hat + d`` for ``c > 0``, not to shaping.

    Constant rewards follow the module's rule, consistently with :func:`reward_pearson`: a
    constant ``r_hat`` (correlation 0) gets ``a = 0``, ``b = mean(r)``, ``affine_mse = 1``; a
    constant ``r`` against a non-constant ``r_hat`` gets 1 too (correlation 0 by the rule, so no
    explained variance); both constant agree, 0. Never NaN.
    """
    inferred = finite_vector(r_hat, "r_hat", min_size=2)
    true = finite_vector(r, "r", min_size=2)
    same_length(inferred, true, "r_hat", "r")
    const_hat, const_true = is_constant(inferred), is_constant(true)
    mean_true = float(np.mean(true))
    if const_hat or const_true:
        return 0.0, mean_true, 0.0 if (const_hat and const_true) else 1.0
    d_hat = inferred - np.mean(inferred)
    d_true = true - mean_true
    slope = float(np.mean(d_hat * d_true) / np.mean(d_hat * d_hat))
    if not slope > 0.0:  # the best non-negative slope is 0: a constant
        return 0.0, mean_true, 1.0
    offset = float(mean_true - slope * np.mean(inferred))
    residual = true - (slope * inferred + offset)
    ratio = float(np.mean(residual * residual) / np.mean(d_true * d_true))
    return slope, offset, float(np.clip(ratio, 0.0, 1.0))


def reward_affine_mse(r_hat, r) -> float:
    """The normalised MSE after the best affine fit ``a * r_hat + b`` (``a >= 0``) to ``r``.

    0 = perfect up to positive scaling and offset, 1 = no better than a constant; see
    :func:`reward_affine_fit`.
    """
    return reward_affine_fit(r_hat, r)[2]


@dataclass(frozen=True)
class RewardError:
    """MSE and Pearson correlation of an inferred reward against the true one."""

    mse: float
    pearson: float
    """With the constant rule of the module docstring applied (see the flags)."""
    constant_inferred: bool
    """``r_hat`` was constant, so ``pearson`` is defined by the rule, not measured."""
    constant_true: bool
    """``r`` was constant over these transitions (e.g. no fruit picked)."""
    n: int


def reward_error(r_hat, r) -> RewardError:
    """:func:`reward_mse` and :func:`reward_pearson` of ``r_hat`` against ``r``, with flags."""
    inferred = finite_vector(r_hat, "r_hat", min_size=2)
    true = finite_vector(r, "r", min_size=2)
    same_length(inferred, true, "r_hat", "r")
    return RewardError(
        mse=reward_mse(inferred, true),
        pearson=_pearson(inferred, true),
        constant_inferred=is_constant(inferred),
        constant_true=is_constant(true),
        n=int(inferred.size),
    )


# ====================================================================== EPIC, exact
def _distribution(dist, size: int, name: str) -> np.ndarray:
    if dist is None:
        return np.full(size, 1.0 / size)
    p = finite_vector(dist, name)
    if p.size != size or np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"{name} must be {size} non-negative weights with a positive sum")
    return p / p.sum()


def _tabular(reward, name: str) -> np.ndarray:
    array = np.asarray(reward, dtype=np.float64)
    if array.ndim != 3 or array.shape[0] != array.shape[2]:
        raise ValueError(
            f"{name} must be a tabular reward R[s, a, s'] of shape (S, A, S), got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} holds a non-finite value")
    return array


def canonicalize_tabular(reward, gamma: float, state_dist=None, action_dist=None) -> np.ndarray:
    """EPIC's canonically shaped reward of a tabular ``R[s, a, s']``, computed exactly.

    ``C(R)(s, a, s') = R(s, a, s') + E[gamma R(s', A, S') - R(s, A, S') - gamma R(S, A, S')]``
    with ``S, S' ~ D_S`` and ``A ~ D_A`` independent (Gleave et al. 2020, Definition 4.1).
    ``C(R)`` is unchanged by potential shaping ``R + gamma Phi(s') - Phi(s)`` and scales with
    ``R``.

    Arguments:
        reward: shape ``(S, A, S)``.
        gamma: the discount in ``[0, 1]``.
        state_dist: ``D_S`` over the ``S`` states (default uniform).
        action_dist: ``D_A`` over the ``A`` actions (default uniform).
    """
    table = _tabular(reward, "reward")
    gamma = check_gamma(gamma)
    p = _distribution(state_dist, table.shape[0], "state_dist")
    q = _distribution(action_dist, table.shape[1], "action_dist")
    mean_from = np.einsum("xat,a,t->x", table, q, p)  # E[R(x, A, S')]
    const = float(p @ mean_from)  # E[R(S, A, S')]
    return table + gamma * mean_from[None, None, :] - mean_from[:, None, None] - gamma * const


def epic_distance_tabular(
    reward_a, reward_b, gamma: float, state_dist=None, action_dist=None, transition_dist=None
) -> float:
    """Exact EPIC distance ``D = sqrt((1 - rho) / 2)`` between two tabular rewards.

    ``rho`` is the Pearson correlation of :func:`canonicalize_tabular` of both rewards over the
    transition distribution ``D`` (default ``D_S x D_A x D_S``, Gleave et al. 2020, Definition
    4.2). In ``[0, 1]``: 0 for equivalent rewards (positive scaling, potential shaping), 1 for
    ``R`` against ``-R``. The constant rule of the module docstring applies.

    Arguments:
        reward_a, reward_b: shape ``(S, A, S)``.
        gamma: discount used in the canonicalisation (and by the shaping being discounted).
        state_dist, action_dist: the coverage distributions ``D_S`` and ``D_A``.
        transition_dist: optional ``(S, A, S)`` non-negative weights for the Pearson step.
    """
    a = canonicalize_tabular(reward_a, gamma, state_dist, action_dist)
    b = canonicalize_tabular(reward_b, gamma, state_dist, action_dist)
    if a.shape != b.shape:
        raise ValueError(f"the rewards have different shapes: {a.shape} vs {b.shape}")
    if transition_dist is None:
        p = _distribution(state_dist, a.shape[0], "state_dist")
        q = _distribution(action_dist, a.shape[1], "action_dist")
        weights = np.einsum("s,a,t->sat", p, q, p)
    else:
        weights = np.asarray(transition_dist, dtype=np.float64)
        if weights.shape != a.shape or np.any(weights < 0) or not weights.sum() > 0:
            raise ValueError(f"transition_dist must be {a.shape} non-negative weights")
    scales = (float(np.max(np.abs(reward_a))), float(np.max(np.abs(reward_b))))
    rho = _pearson(a.reshape(-1), b.reshape(-1), weights.reshape(-1), scales)
    return float(np.sqrt(max(0.0, (1.0 - rho) / 2.0)))


# ====================================================================== EPIC, sample-based
def _evaluate(reward_fn: RewardFn, obs, actions, next_obs, batch_size: int) -> np.ndarray:
    """``reward_fn`` over a batch, in chunks of ``batch_size`` rows, checked."""
    n = len(actions)
    out = np.empty(n, dtype=np.float64)
    for start in range(0, n, batch_size):
        stop = min(n, start + batch_size)
        values = np.asarray(
            reward_fn(obs[start:stop], actions[start:stop], next_obs[start:stop]),
            dtype=np.float64,
        )
        if values.shape != (stop - start,):
            raise ValueError(
                f"reward_fn returned shape {values.shape} for a batch of {stop - start} "
                f"transitions; it must return one reward per transition, shape ({stop - start},)"
            )
        if not np.all(np.isfinite(values)):
            raise ValueError("reward_fn returned a non-finite reward (NaN or inf)")
        out[start:stop] = values
    return out


def _tile_rows(array: np.ndarray, times: int) -> np.ndarray:
    return np.tile(array, (times,) + (1,) * (array.ndim - 1))


def _mean_reward_from(
    reward_fn: RewardFn, states, mean_actions, mean_next_obs, batch_size: int
) -> tuple[np.ndarray, float]:
    """``mean_j reward_fn(x, A_j, S'_j)`` for every state ``x`` of ``states``, and the largest
    absolute reward seen."""
    m = len(mean_actions)
    per_chunk = max(1, batch_size // m)
    out = np.empty(len(states), dtype=np.float64)
    peak = 0.0
    for start in range(0, len(states), per_chunk):
        chunk = states[start : start + per_chunk]
        k = len(chunk)
        values = _evaluate(
            reward_fn,
            np.repeat(chunk, m, axis=0),
            np.tile(mean_actions, k),
            _tile_rows(mean_next_obs, k),
            batch_size,
        )
        out[start : start + k] = values.reshape(k, m).mean(axis=1)
        peak = max(peak, float(np.max(np.abs(values))))
    return out, peak


def _sample_canonicalize(
    reward_fn: RewardFn,
    obs,
    actions,
    next_obs,
    *,
    gamma: float,
    mean_obs,
    mean_actions,
    mean_next_obs,
    batch_size: int = 65536,
) -> tuple[np.ndarray, float]:
    """:func:`sample_canonicalize`, and the largest absolute raw reward it evaluated."""
    gamma = check_gamma(gamma)
    batch_size = check_positive_int(batch_size, "batch_size")
    obs, next_obs = np.asarray(obs), np.asarray(next_obs)
    actions = np.asarray(actions, dtype=np.int64).reshape(-1)
    mean_obs, mean_next_obs = np.asarray(mean_obs), np.asarray(mean_next_obs)
    mean_actions = np.asarray(mean_actions, dtype=np.int64).reshape(-1)
    if not len(obs) == len(actions) == len(next_obs) >= 1:
        raise ValueError(
            f"obs, actions and next_obs must be non-empty and of one length, got "
            f"{len(obs)}, {len(actions)}, {len(next_obs)}"
        )
    if not len(mean_obs) == len(mean_actions) == len(mean_next_obs) >= 1:
        raise ValueError("the mean samples (obs, actions, next_obs) must be of one length")
    if obs.shape[1:] != next_obs.shape[1:] or mean_obs.shape[1:] != obs.shape[1:]:
        raise ValueError(
            f"observation shapes disagree: obs {obs.shape[1:]}, next_obs {next_obs.shape[1:]}, "
            f"mean samples {mean_obs.shape[1:]}"
        )
    n = len(obs)
    reward = _evaluate(reward_fn, obs, actions, next_obs, batch_size)
    mean_from, peak = _mean_reward_from(
        reward_fn, np.concatenate([obs, next_obs]), mean_actions, mean_next_obs, batch_size
    )
    at_means = _evaluate(reward_fn, mean_obs, mean_actions, mean_next_obs, batch_size)
    canonical = reward + gamma * mean_from[n:] - mean_from[:n] - gamma * float(at_means.mean())
    scale = max(peak, float(np.max(np.abs(reward))), float(np.max(np.abs(at_means))))
    return canonical, scale


def sample_canonicalize(
    reward_fn: RewardFn,
    obs,
    actions,
    next_obs,
    *,
    gamma: float,
    mean_obs,
    mean_actions,
    mean_next_obs,
    batch_size: int = 65536,
) -> np.ndarray:
    """Sample-based canonical shaping of ``reward_fn`` at the transitions ``(obs, actions,
    next_obs)``, Gleave et al. 2020, Section 4 ("sample-based" EPIC).

    With ``M`` mean samples ``(S_j, A_j, S'_j)`` drawn from the coverage distribution, every
    expectation of :func:`canonicalize_tabular` becomes a mean over ``j``::

        C(R)(s, a, s') ~= R(s, a, s') + gamma * mean_j R(s', A_j, S'_j)
                          - mean_j R(s, A_j, S'_j) - gamma * mean_j R(S_j, A_j, S'_j)

    The same mean samples serve every transition, so potential shaping cancels exactly up to a
    constant shared by all transitions, which the Pearson step ignores.

    Cost: ``N + 2 N M + M`` rows of ``reward_fn`` for ``N`` transitions, evaluated in chunks of
    about ``batch_size`` rows.

    Returns:
        ``(N,)`` float64 canonicalised rewards.
    """
    return _sample_canonicalize(
        reward_fn,
        obs,
        actions,
        next_obs,
        gamma=gamma,
        mean_obs=mean_obs,
        mean_actions=mean_actions,
        mean_next_obs=mean_next_obs,
        batch_size=batch_size,
    )[0]


@dataclass(frozen=True)
class EpicEstimate:
    """A sample-based EPIC distance and how it was obtained (see :func:`epic_distance`)."""

    distance: float
    """``sqrt((1 - pearson) / 2)``, in ``[0, 1]``."""
    pearson: float
    """Correlation of the two canonicalised rewards, with the module's constant rule."""
    constant_a: bool
    """The canonicalised ``reward_a`` was constant (``pearson`` then set by the rule)."""
    constant_b: bool
    n_transitions: int
    n_mean_samples: int
    """State pairs ``(S_j, S'_j)`` drawn for the expectations."""
    actions_enumerated: bool
    """The expectation over ``A`` was exact (uniform over all actions) rather than sampled."""
    gamma: float


def epic_distance(
    reward_a: RewardFn,
    reward_b: RewardFn,
    *,
    coverage_states,
    actions,
    gamma: float,
    transitions: tuple | None = None,
    n_transitions: int = 1024,
    n_mean_samples: int = 128,
    seed: int | np.random.Generator = 0,
    batch_size: int = 65536,
) -> EpicEstimate:
    """Sample-based EPIC distance between two batched reward functions (Gleave et al. 2020).

    ``D = sqrt((1 - rho) / 2)``, ``rho`` the Pearson correlation of the two rewards after
    :func:`sample_canonicalize`, both canonicalised with the **same** mean samples and compared
    on the **same** transitions. ``D`` is in ``[0, 1]``: about 0 for rewards equal up to
    positive scaling and potential shaping, 1 for ``R`` against ``-R``.

    **Coverage distribution.** States ``S, S'`` are drawn uniformly, with replacement and
    independently, from ``coverage_states`` (e.g. the observations of expert and agent
    rollouts stacked together, so both behaviours are covered). Actions: ``actions=n`` (an int)
    means uniform over the discrete actions ``0..n-1``, and then the expectation over ``A`` is
    computed **exactly** by pairing every state pair with all ``n`` actions (lower variance,
    same expectation); an array of actions means ``A`` is drawn from it.

    **Sample sizes.** ``n_mean_samples = M`` state pairs estimate the expectations; for rewards
    that do not read ``s'`` (the fruit true reward, ``phi(s, a)^T w``) with enumerated actions,
    ``E[R(x, A, S')]`` is exact whatever ``M``, and a reward of ``s'`` alone (the driving true
    reward) only gets a shift shared by all transitions, so ``M`` matters only for inferred
    rewards that read ``s'`` (e.g. ``Q(s, a) - gamma V(s')``). ``n_transitions = N`` sets the
    Pearson estimate (standard error about ``(1 - rho^2) / sqrt(N)``, ~0.03 at ``N = 1024``).
    Cost per reward: ``N + 2 N M' + M'`` rows with ``M' = M * n`` under enumerated actions, so
    about 1M rows with the defaults and 4 actions (vectorised numpy: seconds; a CPU network:
    batch it with ``batch_size``).

    **Transitions.** With ``transitions=None``, ``N`` triples are drawn from the coverage
    product ``D_S x D_A x D_S`` (the paper's choice). Pass ``transitions=(obs, actions,
    next_obs)`` to compare on logged transitions instead (then ``n_transitions`` is ignored).

    **Driving envs.** The true reward needs features logged per transition; build it with
    :func:`~basis_bench.metrics.logged_next_state_reward` and draw ``coverage_states`` (and
    ``transitions``) from the same logged next observations.

    Arguments:
        reward_a, reward_b: ``reward_fn(obs, actions, next_obs) -> (B,)``, e.g. the true reward
            and an agent's inferred reward.
        coverage_states: ``(K, *obs_shape)`` states of the coverage distribution.
        actions: number of discrete actions (uniform), or an array of coverage actions.
        gamma: the discount of the canonicalisation, in ``[0, 1]``.
        transitions: optional logged ``(obs, actions, next_obs)``.
        n_transitions: ``N``, transitions drawn when ``transitions`` is None.
        n_mean_samples: ``M``, state pairs for the expectations.
        seed: an integer seed or a numpy ``Generator``; the same seed gives the same estimate.
        batch_size: rows per call of a reward function (at least ``M'`` per call).
    """
    rng = rng_from(seed)
    gamma = check_gamma(gamma)
    n_mean_samples = check_positive_int(n_mean_samples, "n_mean_samples")
    states = np.asarray(coverage_states)
    if states.ndim < 1 or len(states) < 1:
        raise ValueError("coverage_states must hold at least one state, shape (K, *obs_shape)")

    enumerated = isinstance(actions, int | np.integer) and not isinstance(actions, bool)
    if enumerated:
        n_actions = check_positive_int(actions, "actions")
        action_pool = np.arange(n_actions, dtype=np.int64)
    else:
        action_pool = np.asarray(actions, dtype=np.int64).reshape(-1)
        if action_pool.size < 1:
            raise ValueError("actions must be a number of actions or a non-empty action array")

    first = rng.integers(0, len(states), n_mean_samples)
    second = rng.integers(0, len(states), n_mean_samples)
    if enumerated:
        mean_obs = np.repeat(states[first], n_actions, axis=0)
        mean_next_obs = np.repeat(states[second], n_actions, axis=0)
        mean_actions = np.tile(action_pool, n_mean_samples)
    else:
        mean_obs, mean_next_obs = states[first], states[second]
        mean_actions = action_pool[rng.integers(0, action_pool.size, n_mean_samples)]

    if transitions is None:
        n = check_positive_int(n_transitions, "n_transitions")
        if n < 2:
            raise ValueError("EPIC needs at least 2 transitions to correlate over")
        obs = states[rng.integers(0, len(states), n)]
        acts = action_pool[rng.integers(0, action_pool.size, n)]
        next_obs = states[rng.integers(0, len(states), n)]
    else:
        if len(transitions) != 3:
            raise ValueError("transitions must be a tuple (obs, actions, next_obs)")
        obs, acts, next_obs = (np.asarray(x) for x in transitions)
        if len(acts) < 2:
            raise ValueError("EPIC needs at least 2 transitions to correlate over")

    results = [
        _sample_canonicalize(
            fn,
            obs,
            acts,
            next_obs,
            gamma=gamma,
            mean_obs=mean_obs,
            mean_actions=mean_actions,
            mean_next_obs=mean_next_obs,
            batch_size=batch_size,
        )
        for fn in (reward_a, reward_b)
    ]
    canonical = [values for values, _ in results]
    scales = tuple(scale for _, scale in results)
    rho = _pearson(*canonical, scales=scales)
    return EpicEstimate(
        distance=float(np.sqrt(max(0.0, (1.0 - rho) / 2.0))),
        pearson=rho,
        constant_a=is_constant(canonical[0], scales[0]),
        constant_b=is_constant(canonical[1], scales[1]),
        n_transitions=len(obs),
        n_mean_samples=n_mean_samples,
        actions_enumerated=enumerated,
        gamma=gamma,
    )


# ====================================================================== scores on a coverage set
@dataclass(frozen=True)
class RewardScores:
    """Every reward-recovery score of one inferred reward on one coverage set.

    See :func:`reward_scores`. ``epic``, ``pearson`` and ``affine_mse`` are invariant to
    positive scaling and offsets of the inferred reward (EPIC also to potential shaping);
    ``mse`` is the paper's raw reward loss, which is not.
    """

    epic: float
    """EPIC distance in ``[0, 1]``: 0 equivalent, ``sqrt(1/2) ~ 0.707`` uncorrelated, 1 ``-r``."""
    pearson: float
    """Pearson correlation of ``r_hat`` and ``r`` over the coverage transitions, in ``[-1, 1]``."""
    affine_mse: float
    """MSE after the best fit ``a * r_hat + b`` (``a >= 0``), over ``var(r)``: 0 perfect, 1 no
    better than a constant (:func:`reward_affine_fit`)."""
    mse: float
    """**Raw** MSE ``mean (r_hat - r)^2`` (the paper's reward loss): scale- and shift-dependent."""
    affine_scale: float
    """The fitted ``a >= 0`` of ``affine_mse``."""
    affine_offset: float
    """The fitted ``b`` of ``affine_mse``."""
    epic_pearson: float
    """Correlation of the canonicalised rewards, ``epic = sqrt((1 - epic_pearson) / 2)``."""
    constant_inferred: bool
    """``r_hat`` was constant on the coverage transitions: ``pearson`` 0, ``affine_mse`` 1."""
    constant_true: bool
    """The true reward was constant on the coverage transitions."""
    n: int
    """Coverage transitions scored."""
    n_mean_samples: int
    """EPIC's state pairs for the canonicalisation's expectations."""
    epic_transitions: int
    """Coverage transitions in EPIC's Pearson step (``n`` unless subsampled)."""
    gamma: float
    seed: int

    def as_dict(self) -> dict:
        """A JSON-ready dict of every field."""
        return asdict(self)


def reward_scores(
    inferred: RewardFn,
    true_fn: RewardFn | None,
    coverage: TransitionSet,
    *,
    gamma: float = 0.99,
    n_mean_samples: int = 16,
    epic_transitions: int | None = None,
    seed: int = 0,
    batch_size: int = 65536,
) -> RewardScores:
    """Score an inferred reward against the true one on a fixed coverage set of transitions.

    All four scores are taken on the **same** transitions, the coverage set's ``(obs, actions,
    next_obs)`` (e.g. :func:`~basis_bench.harness.coverage.collect_coverage`: a documented
    mixture of the test expert, every pre-training expert and the random policy, none of them
    the agent's), so scores of different agents are comparable and a reward that only separates
    expert transitions from each other does not look good:

    * ``epic``: :func:`epic_distance` with ``transitions`` = the coverage transitions and the
      canonicalisation's coverage states ``S, S'`` drawn (seeded) from the coverage set's next
      observations, actions enumerated over all ``coverage.n_actions``. Every reward is thus
      only ever evaluated at next states the coverage set logged, which a driving true reward
      (known on logged states only) requires. Deterministic given ``seed``.
    * ``pearson``: :func:`reward_pearson` of ``r_hat`` and ``r`` on the coverage transitions.
    * ``affine_mse``: :func:`reward_affine_mse`, the MSE after the best fit ``a * r_hat + b``
      (least squares, ``a >= 0``) **normalised by the true reward's variance**: 0 = perfect up
      to positive scaling and offset, 1 = no better than a constant.
    * ``mse``: the paper's raw :func:`reward_mse`, kept for comparison with the paper; it
      depends on the scale and offset of ``r_hat`` (predicting 0 can score like a learned
      reward), so do not rank agents by it.

    **Constant inferred reward** (the correlation is undefined): reported as the worst value,
    consistently and never NaN: ``pearson`` 0, ``affine_mse`` 1, ``epic`` as the estimator's
    constant rule gives it, ``sqrt(1/2) ~ 0.707`` (the distance of an uncorrelated reward; a
    reward that is pure potential shaping also canonicalises to a constant and gets it).

    Arguments:
        inferred: the inferred reward, ``inferred(obs, actions, next_obs) -> (B,)``.
        true_fn: the true reward as a function; ``None`` uses
            ``coverage.reward_function()`` (the coverage task's true reward, from the env's
            features function or the logged features).
        coverage: the :class:`~basis_bench.metrics.coverage.Coverage` set.
        gamma: the discount of EPIC's canonicalisation (the harness's ``GAMMA``, 0.99).
        n_mean_samples: EPIC's state pairs ``M`` (see :func:`epic_distance`; 16 as the
            harness had it). EPIC costs about ``2 N M n_actions`` reward evaluations for ``N``
            transitions: ~0.66M on a 5120-transition Fruit set, seconds for numpy rewards, more
            for a network on a CPU.
        epic_transitions: if set (and below ``N``), EPIC's Pearson step uses this many coverage
            transitions drawn without replacement by ``seed`` (the same ones for every reward
            scored with that seed), to bound its cost; the other scores always use all ``N``.
        seed: seeds EPIC's draws (coverage states, and the subsample).
        batch_size: rows per call of a reward function.
    """
    if true_fn is None:
        true_fn = coverage.reward_function()
    obs, actions, next_obs = coverage.obs, coverage.actions, coverage.next_obs
    r_hat = _evaluate(inferred, obs, actions, next_obs, batch_size)
    r = _evaluate(true_fn, obs, actions, next_obs, batch_size)
    error = reward_error(r_hat, r)
    slope, offset, affine = reward_affine_fit(r_hat, r)
    rows = slice(None)
    if epic_transitions is not None:
        check_positive_int(epic_transitions, "epic_transitions")
        if epic_transitions < len(actions):
            picker = np.random.default_rng([int(seed), 0x65706963])  # "epic", apart from EPIC's
            rows = np.sort(picker.choice(len(actions), epic_transitions, replace=False))
    estimate = epic_distance(
        true_fn,
        inferred,
        coverage_states=next_obs,
        actions=int(coverage.n_actions),
        gamma=gamma,
        transitions=(obs[rows], actions[rows], next_obs[rows]),
        n_mean_samples=n_mean_samples,
        seed=seed,
        batch_size=batch_size,
    )
    return RewardScores(
        epic=estimate.distance,
        pearson=error.pearson,
        affine_mse=affine,
        mse=error.mse,
        affine_scale=slope,
        affine_offset=offset,
        epic_pearson=estimate.pearson,
        constant_inferred=error.constant_inferred,
        constant_true=error.constant_true,
        n=error.n,
        n_mean_samples=estimate.n_mean_samples,
        epic_transitions=estimate.n_transitions,
        gamma=estimate.gamma,
        seed=int(seed),
    )
