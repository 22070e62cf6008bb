"""Behaviour statistics: what an agent does, compared with what the expert does, reward-free.

* :func:`fruit_colour_shares`: the share of each fruit colour among the fruits picked (the
  paper's fruit-distribution figure: the test task's expert picks about 80% red, 20% orange).
* :func:`lane_occupancy`: the share of steps spent in each lane (the paper's lane figure).
* :func:`total_variation_distance` between such distributions and the expert's:
  ``TV(p, q) = 1/2 sum_i |p_i - q_i|`` in ``[0, 1]``, the largest difference in probability
  that the two distributions give to any set of categories (0: identical, 1: disjoint).
* :func:`feature_expectation_gap`: ``|| mu_E - mu_pi ||_2`` with
  ``mu = E[sum_t gamma^t phi_t]`` over episodes, ``phi_t`` the logged reward features
  (Abbeel & Ng 2004, "Apprenticeship learning via inverse reinforcement learning"; reported as
  "FeatureCount loss" by the irl-benchmark library, 2018). Since the true reward is
  ``w . phi``, the return gap satisfies ``|w . (mu_E - mu_pi)| <= ||w||_2 * gap``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from basis_bench.metrics._checks import check_gamma

__all__ = [
    "FRUIT_TERMS",
    "Shares",
    "feature_expectation_gap",
    "feature_expectations",
    "fruit_colour_shares",
    "fruit_share_distance",
    "lane_occupancy",
    "lane_occupancy_distance",
    "total_variation_distance",
]

FRUIT_TERMS = ("red", "orange", "green")
"""BasisFruit-v1's reward terms, in feature order (equal to ``envs.fruit.FRUIT_COLOURS``)."""


@dataclass(frozen=True, eq=False)
class Shares:
    """A categorical distribution estimated from counts.

    ``shares[i] = counts[i] / counts.sum()``; all NaN when nothing was counted (no fruit picked,
    no step logged), since there is then no distribution to report.
    """

    labels: tuple[str, ...]
    counts: np.ndarray
    shares: np.ndarray

    @property
    def total(self) -> float:
        return float(self.counts.sum())

    @property
    def empty(self) -> bool:
        return self.total == 0

    def as_dict(self) -> dict[str, float]:
        return {label: float(share) for label, share in zip(self.labels, self.shares)}


def _shares(labels: tuple[str, ...], counts: np.ndarray) -> Shares:
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum()
    shares = counts / total if total > 0 else np.full(counts.shape, np.nan)
    counts.setflags(write=False)
    shares.setflags(write=False)
    return Shares(labels=labels, counts=counts, shares=shares)


def _feature_blocks(episodes, name: str, *, pooled: bool) -> list[np.ndarray]:
    """Per-episode ``(T, d)`` feature arrays from Episodes, a list of arrays or an array.

    A 3-D array ``(E, T, d)`` is ``E`` episodes. A 2-D array (or an object with a 2-D
    ``reward_features``, e.g. :class:`~basis_bench.demos.EvaluationData`) is accepted only
    where steps are ``pooled``, since its episode boundaries are unknown.
    """
    if not isinstance(episodes, np.ndarray | Sequence) and hasattr(episodes, "reward_features"):
        episodes = np.asarray(episodes.reward_features)
    if isinstance(episodes, np.ndarray):
        if episodes.ndim == 2:
            if not pooled:
                raise ValueError(
                    f"{name} is one (N, d) array, whose episode boundaries are unknown; pass a "
                    "list of per-episode (T, d) arrays or Episode records (a single episode: "
                    "[features])"
                )
            blocks = [episodes]
        elif episodes.ndim == 3:
            blocks = list(episodes)
        else:
            raise ValueError(f"{name} must be (T, d) or (E, T, d), got shape {episodes.shape}")
    elif isinstance(episodes, Sequence):
        blocks = [np.asarray(getattr(e, "reward_features", e), dtype=np.float64) for e in episodes]
    else:
        raise ValueError(
            f"{name} must be a list of episodes (or of (T, d) feature arrays) or an array"
        )
    if not blocks:
        raise ValueError(f"{name} holds no episodes")
    dims = {b.shape[1] if b.ndim == 2 else None for b in blocks}
    if None in dims or len(dims) != 1:
        raise ValueError(f"{name}: every episode's reward features must be (T, d) with one d")
    for block in blocks:
        if not np.all(np.isfinite(block)):
            raise ValueError(f"{name} holds a non-finite reward feature")
    return [np.asarray(b, dtype=np.float64) for b in blocks]


# ====================================================================== distributions
def fruit_colour_shares(episodes, terms: tuple[str, ...] = FRUIT_TERMS) -> Shares:
    """Share of each fruit colour among all fruits picked in ``episodes``.

    ``counts[c] = sum over episodes and steps of reward_features[:, c]`` (BasisFruit-v1's
    feature ``c`` is 1 on the step a fruit of colour ``c`` is picked), ``shares = counts /
    sum(counts)``, pooled over episodes (each fruit counts once, not each episode). All NaN if
    no fruit was picked.

    Arguments:
        episodes: Episode records, a list of ``(T, 3)`` feature arrays, one ``(N, 3)`` array, or
            :class:`~basis_bench.demos.EvaluationData` (its ``reward_features``).
        terms: the labels of the feature columns.
    """
    blocks = _feature_blocks(episodes, "episodes", pooled=True)
    if blocks[0].shape[1] != len(terms):
        raise ValueError(f"{blocks[0].shape[1]} feature columns but {len(terms)} terms {terms}")
    counts = np.sum([b.sum(axis=0) for b in blocks], axis=0)
    if np.any(counts < 0):
        raise ValueError("pick counts must be non-negative; are these fruit reward features?")
    return _shares(tuple(terms), counts)


def lane_occupancy(lanes, n_lanes: int | None = None) -> Shares:
    """Share of steps spent in each lane: ``shares[k] = #{t : lane_t = k} / #steps``.

    Arguments:
        lanes: lane indices per step (``info["lane"]``, 0 the leftmost), one array or a list of
            per-episode arrays (pooled over steps).
        n_lanes: number of lanes (categories); default ``max(lanes) + 1``. Give it when
            comparing runs, so that a lane nobody used still counts.
    """
    if isinstance(lanes, Sequence) and not isinstance(lanes, np.ndarray) and len(lanes) > 0:
        if all(np.ndim(x) >= 1 for x in lanes):
            lanes = np.concatenate([np.asarray(x).reshape(-1) for x in lanes])
    values = np.asarray(lanes).reshape(-1)
    if values.size and (
        not np.issubdtype(values.dtype, np.number) or np.any(values != np.round(values))
    ):
        raise ValueError("lanes must be integer lane indices")
    values = values.astype(np.int64)
    if np.any(values < 0):
        raise ValueError("lane indices must be non-negative (0 is the leftmost lane)")
    top = int(values.max()) + 1 if values.size else 0
    if n_lanes is None:
        n_lanes = top
    elif n_lanes < top:
        raise ValueError(f"lane index {top - 1} seen but n_lanes={n_lanes}")
    if n_lanes < 1:
        raise ValueError("no lanes: give a non-empty lanes array or n_lanes")
    counts = np.bincount(values, minlength=n_lanes)
    return _shares(tuple(f"lane {k}" for k in range(n_lanes)), counts)


def total_variation_distance(p, q) -> float:
    """Total variation distance ``TV(p, q) = 1/2 * sum_i |p_i - q_i|``, in ``[0, 1]``.

    ``p`` and ``q``: probability vectors of one length (or :class:`Shares`), non-negative and
    summing to 1 (within 1e-9).
    """
    p = np.asarray(p.shares if isinstance(p, Shares) else p, dtype=np.float64)
    q = np.asarray(q.shares if isinstance(q, Shares) else q, dtype=np.float64)
    if p.ndim != 1 or p.shape != q.shape:
        raise ValueError(f"p and q must be 1-D and of one length, got {p.shape} and {q.shape}")
    for name, d in (("p", p), ("q", q)):
        if not np.all(np.isfinite(d)) or np.any(d < 0) or abs(d.sum() - 1.0) > 1e-9:
            raise ValueError(f"{name} is not a probability vector: {d.tolist()}")
    return float(0.5 * np.abs(p - q).sum())


def _distance_or_nan(agent: Shares, expert: Shares) -> float:
    if agent.labels != expert.labels:
        raise ValueError(f"categories differ: {agent.labels} vs {expert.labels}")
    if agent.empty or expert.empty:
        return float("nan")
    return total_variation_distance(agent, expert)


def fruit_share_distance(agent_episodes, expert_episodes) -> float:
    """TV distance between the agent's and the expert's :func:`fruit_colour_shares`.

    NaN when either picked no fruit at all (no distribution to compare; check
    :attr:`Shares.counts`).
    """
    return _distance_or_nan(
        fruit_colour_shares(agent_episodes), fruit_colour_shares(expert_episodes)
    )


def lane_occupancy_distance(agent_lanes, expert_lanes, n_lanes: int | None = None) -> float:
    """TV distance between the agent's and the expert's :func:`lane_occupancy`.

    ``n_lanes`` defaults to one more than the largest lane either used. NaN when either has no
    steps.
    """
    if n_lanes is None:
        n_lanes = max(
            len(lane_occupancy(agent_lanes).counts), len(lane_occupancy(expert_lanes).counts)
        )
    return _distance_or_nan(
        lane_occupancy(agent_lanes, n_lanes), lane_occupancy(expert_lanes, n_lanes)
    )


# ====================================================================== feature expectations
def feature_expectations(episodes, gamma: float) -> np.ndarray:
    """Discounted feature expectations ``mu = 1/E sum_e sum_t gamma^t phi_{e,t}``.

    The mean over episodes of each episode's discounted sum of reward features, ``t`` counted
    from 0 at the episode's first step (Abbeel & Ng 2004). ``gamma = 1`` gives mean feature
    counts per episode.

    Arguments:
        episodes: Episode records, a list of ``(T_e, d)`` arrays (lengths may differ), or an
            ``(E, T, d)`` array. A lone 2-D array is refused (its episode boundaries, where
            discounting restarts, are unknown).
        gamma: the discount, in ``[0, 1]``.

    Returns:
        ``(d,)`` float64.
    """
    gamma = check_gamma(gamma)
    blocks = _feature_blocks(episodes, "episodes", pooled=False)
    sums = [((gamma ** np.arange(len(b)))[:, None] * b).sum(axis=0) for b in blocks]
    return np.mean(sums, axis=0)


def feature_expectation_gap(agent_episodes, expert_episodes, gamma: float) -> float:
    """``|| mu_E - mu_pi ||_2`` between the expert's and the agent's
    :func:`feature_expectations` (0 when they match; bounds the return gap of every task with
    ``||w||_2 <= 1`` in these features)."""
    mu_agent = feature_expectations(agent_episodes, gamma)
    mu_expert = feature_expectations(expert_episodes, gamma)
    if mu_agent.shape != mu_expert.shape:
        raise ValueError(f"feature dimensions differ: {mu_agent.shape} vs {mu_expert.shape}")
    return float(np.linalg.norm(mu_expert - mu_agent))
