"""The paper's claims from result records (basis_bench.harness.claims): synthetic flat rows
(what load_records_table returns) where BASIS clearly wins, clearly loses or is lost in noise;
a domain without records; the seed pairing; a verdict that differs between the judged and the
paper's metric; the ratio claims; the leaderboard's claims section (committed records)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from basis_bench.harness import claims
from basis_bench.harness.claims import (
    CONFIRMED,
    INCONCLUSIVE,
    NOT_RUN,
    REFUTED,
    claims_markdown,
    evaluate_claims,
)
from basis_bench.harness.leaderboard import load_results
from basis_bench.harness.paper_board import write_board
from basis_bench.harness.profiles import PAPER_AGENTS
from basis_bench.metrics.aggregate import difference_ci

FRUIT, HIGHWAY = "BasisFruit-v1", "BasisHighway-v0"
COUNTS = (100, 1_000, 10_000)
SEEDS = tuple(range(8))
COMMITTED = Path(__file__).resolve().parents[1] / "leaderboard" / "results" / "quick"


def row(agent: str, n: int, seed: int, env: str = FRUIT, **metrics) -> dict:
    return {
        "cell_id": f"{agent}--{env}--test--n{n}--s{seed}",
        "env_id": env,
        "task": "test",
        "agent": agent,
        "n_demos": n,
        "seed": seed,
        "status": "ok",
        "settings_hash": "0" * 8,
        **metrics,
    }


def world(level, *, noise: float = 0.0, seeds=SEEDS, counts=COUNTS, env=FRUIT, paper=None):
    """Rows of every paper agent: ``level(agent, n)`` the mean error (value difference, reward
    errors, TV) of an agent, plus Gaussian noise per seed; ``paper(agent, n)`` the imitation
    value difference's (default: the same as the re-optimised one)."""
    rng = np.random.default_rng(0)
    rows = []
    for agent in PAPER_AGENTS:
        for n in counts:
            for s in seeds:
                e = level(agent, n) + noise * rng.standard_normal()
                imitation = e if paper is None else paper(agent, n) + noise * rng.standard_normal()
                rows.append(
                    row(
                        agent,
                        n,
                        s,
                        env,
                        reoptimised_value_difference=e,
                        imitation_value_difference=imitation,
                        epic_distance=e / 100,
                        reward_affine_mse=e / 100,
                        reward_mse_raw=e / 1000,
                        behaviour_tv=e / 100,
                        reoptimised_return=50 - e,
                        agent_return=50 - e,
                    )
                )
    return rows


def result(results, claim_id: str, env: str = FRUIT):
    (found,) = [r for r in results if r.claim.id == claim_id and r.env_id == env]
    return found


def evaluate(rows):
    return evaluate_claims(rows, n_resamples=400)


def basis_wins(agent, n):
    return 5.0 if agent == "basis" else 30.0


def basis_loses(agent, n):
    return 30.0 if agent == "basis" else 5.0


def test_a_clear_win_is_confirmed_a_clear_loss_refuted():
    won, lost = evaluate(world(basis_wins, noise=1.0)), evaluate(world(basis_loses, noise=1.0))
    for claim_id in ("1", "3", "6", "7a", "7b"):
        assert result(won, claim_id).verdict == CONFIRMED, claim_id
        assert result(lost, claim_id).verdict == REFUTED, claim_id
    one = result(won, "1").judged[0]
    assert len(one.comparisons) == len(COUNTS) * len(claims.BASELINES)
    assert all(c.seeds == SEEDS and c.paired for c in one.comparisons)
    assert all(c.interval.low > 0 for c in one.comparisons)


def test_the_claims_read_one_config_per_agent_the_newest():
    """basis-no-sf rerun at a new default on seeds 0-1 only: the claims read those two seeds
    (too few: inconclusive), not a mix of the old config's wins and the new one's."""
    rows = world(basis_wins, noise=1.0)
    for r in rows:
        if r["agent"] == "basis-no-sf":
            new = r["seed"] < 2
            r.update(config_hash="new" if new else "old", created=f"2026-12-2{4 if new else 3}")
    seven = result(evaluate(rows), "7a").judged[0]
    assert {c.seeds for c in seven.comparisons} == {(0, 1)}
    assert seven.verdict == INCONCLUSIVE
    for r in rows:  # one config: every seed is read
        r.pop("config_hash", None)
    assert result(evaluate(rows), "7a").verdict == CONFIRMED


def test_a_verdict_names_the_rivals_without_records():
    """A sweep in progress: claims 1 and 2 are judged on the rivals that have records, and say
    which have none (mt-irl's cells come last)."""
    rows = [r for r in world(basis_wins, noise=1.0) if r["agent"] != "mt-irl"]
    results = evaluate(rows)
    for claim_id in ("1", "2"):
        judged = result(results, claim_id).judged[0]
        assert judged.verdict == CONFIRMED and judged.summary.endswith("; no records of mt-irl")
    assert "no records of" not in result(evaluate(world(basis_wins)), "1").judged[0].summary


def test_noise_larger_than_the_gap_is_inconclusive():
    """Per seed, the rival is 15 worse or 15 better than BASIS by turns: a mean gap of 0.1
    whose interval holds 0 at every count."""
    gaps = (15.0, -15.0, 15.0, -14.6, 15.0, -15.0)
    rows = []
    for n in COUNTS:
        for s, gap in enumerate(gaps):
            for agent, vd in (("basis", 20.0 + s), ("basis-no-sf", 20.0 + s + gap)):
                metrics = dict(reoptimised_value_difference=vd, epic_distance=vd / 100)
                rows.append(row(agent, n, s, **metrics))
    noisy = evaluate(rows)
    judged = result(noisy, "7a").judged[0]
    assert judged.verdict == INCONCLUSIVE
    assert all(c.interval.low < 0 < c.interval.high for c in judged.comparisons)
    assert result(noisy, "7a").paper[0].verdict == NOT_RUN  # no imitation value difference


def test_a_domain_without_records_is_not_run_and_claim_6_is_fruit_only():
    results = evaluate(world(basis_wins, noise=1.0))
    for claim_id in ("1", "2", "3", "4", "5", "7a", "7b"):
        assert result(results, claim_id, HIGHWAY).verdict == NOT_RUN
    assert not [r for r in results if r.claim.id == "6" and r.env_id != FRUIT]
    without_basis = [r for r in world(basis_wins) if r["agent"] != "basis"]
    assert result(evaluate(without_basis), "1").verdict == NOT_RUN


def test_too_few_seeds_is_inconclusive_however_clear():
    few = evaluate(world(basis_wins, noise=1.0, seeds=(0, 1)))
    assert result(few, "1").verdict == INCONCLUSIVE


def test_the_interval_pairs_cells_by_seed():
    """Seeds differ far more than the agents: paired, BASIS's 1.0 advantage on every seed is
    clear; unpaired (the seeds' spread in both samples) it would not be."""
    spread = {s: 100.0 * s for s in SEEDS}
    rows = []
    for agent in ("basis", "basis-no-sf"):
        for s in SEEDS:
            vd = spread[s] + (0.0 if agent == "basis" else 1.0)
            rows.append(
                row(
                    agent,
                    1000,
                    s,
                    reoptimised_value_difference=vd,
                    imitation_value_difference=vd,
                )
            )
    rows.append(row("basis-no-sf", 1000, 99, reoptimised_value_difference=1e6))  # no pair
    judged = result(evaluate(rows), "7a").judged[0]
    (comparison,) = judged.comparisons
    assert comparison.seeds == SEEDS  # seed 99 has no BASIS cell: left out
    assert comparison.interval.estimate == pytest.approx(1.0)
    assert comparison.interval.low == pytest.approx(1.0)
    assert judged.verdict == CONFIRMED
    x = [spread[s] + 1.0 for s in SEEDS]
    y = [spread[s] for s in SEEDS]
    assert difference_ci(x, y, paired=False, n_resamples=400).low < 0


def test_the_verdict_differs_between_the_judged_and_the_papers_metric():
    rows = world(basis_wins, noise=1.0, paper=basis_loses)
    one = result(evaluate(rows), "1")
    assert one.verdict == CONFIRMED
    assert one.paper_verdict == REFUTED
    assert one.differs
    assert not result(evaluate(world(basis_wins, noise=1.0)), "1").differs
    text = claims_markdown(evaluate(rows))
    assert "**differs**" in text
    assert "paired by seed" in text and "excludes 0" in text  # the rule is in the caption


SPREAD = (0.6, 1.4, 0.8, 1.2, 1.0, 0.9, 1.1, 1.0)
"""Per-seed factors of mean 1: the ratio's interval is wide enough to hold the claim."""


def ratio_rows(factor, key_basis: str, key_rival: str, rival: str, basis_value: float):
    """BASIS at ``basis_value`` on every seed; ``rival`` at ``basis_value * factor(n) * spread``
    (claim 4's errors) or ``basis_value / (factor(n) * spread)`` (claim 5's returns)."""
    rows = []
    for n in COUNTS:
        for s, spread in enumerate(SPREAD):
            rows.append(row("basis", n, s, **{key_basis: basis_value}))
            value = basis_value * factor(n) * spread
            if key_rival == "agent_return":
                value = basis_value / (factor(n) * spread)
            rows.append(row(rival, n, s, **{key_rival: value}))
    return rows


def test_the_ratio_claims_read_up_to_as_the_largest_ratio_over_counts():
    tenfold = ratio_rows(
        lambda n: 10.0 if n == 1_000 else 2.0, "epic_distance", "epic_distance", "mt-irl", 0.03
    )
    four = result(evaluate(tenfold), "4")
    epic = four.judged[0]
    assert epic.verdict == CONFIRMED
    top = max(epic.comparisons, key=lambda c: c.interval.estimate)
    assert top.n_demos == 1_000 and top.interval.low <= 10 <= top.interval.high
    assert "claimed up to 10x" in epic.summary
    assert four.judged[1].verdict == NOT_RUN  # no affine MSE in these rows
    assert four.verdict == CONFIRMED
    twofold = ratio_rows(lambda n: 2.0, "epic_distance", "epic_distance", "mt-irl", 0.03)
    assert result(evaluate(twofold), "4").verdict == REFUTED  # above 1, but not 10x
    thirtyfold = ratio_rows(lambda n: 30.0, "epic_distance", "epic_distance", "mt-irl", 0.03)
    assert result(evaluate(thirtyfold), "4").verdict == CONFIRMED  # more than claimed holds it
    worse = ratio_rows(lambda n: 0.5, "epic_distance", "epic_distance", "mt-irl", 0.03)
    assert result(evaluate(worse), "4").judged[0].comparisons[0].interval.high < 1
    # claim 5: BASIS's re-optimised return against bc's own
    returns = ratio_rows(
        lambda n: 15.0 if n == 100 else 1.5, "reoptimised_return", "agent_return", "bc", 45.0
    )
    five = result(evaluate(returns), "5")
    assert five.verdict == CONFIRMED
    assert "bc @100" in five.judged[0].summary


def test_surpassing_the_best_baselines_final_with_under_a_third_of_the_demonstrations():
    def early(agent, n):
        return 2.0 if agent == "basis" else {100: 40.0, 1_000: 30.0, 10_000: 10.0}[n]

    two = result(evaluate(world(early, noise=1.0)), "2").judged[0]
    assert two.verdict == CONFIRMED
    assert all(c.rival_n_demos == 10_000 and not c.paired for c in two.comparisons)
    assert all(3 * c.n_demos < 10_000 for c in two.comparisons)

    def late(agent, n):  # BASIS only catches up at 10,000
        return {100: 40.0, 1_000: 30.0, 10_000: 2.0}[n] if agent == "basis" else 10.0

    assert result(evaluate(world(late, noise=1.0)), "2").verdict == REFUTED


def test_the_leaderboard_has_a_claims_section_only_with_paper_records(tmp_path):
    records, problems = load_results(COMMITTED)
    assert problems == []
    write_board(records, tmp_path / "quick", plots=False)
    assert "paper's claims" not in (tmp_path / "quick" / "README.md").read_text()
    paper = [json.loads(json.dumps(r)) | {"profile": "paper"} for r in records]
    write_board(paper, tmp_path / "paper", plots=False)
    readme = (tmp_path / "paper" / "README.md").read_text()
    assert "## The paper's claims (`paper` profile)" in readme
    assert "| 1. BASIS has the lowest value difference" in readme
    assert "figures/paper-value-difference.png" in readme
    assert "made before a default changed" not in readme  # the committed records are today's


def test_the_claims_section_lists_records_made_before_a_default_changed(tmp_path):
    records, _ = load_results(COMMITTED)
    paper = [json.loads(json.dumps(r)) | {"profile": "paper"} for r in records]
    old = next(r for r in paper if r["cell"]["agent"] == "bc")
    old["agent"]["config"]["learning_rate"] = 0.5
    write_board(paper, tmp_path, plots=False)
    readme = (tmp_path / "README.md").read_text()
    assert "**Records made before a default changed**" in readme
    assert "* BasisFruit-v1, `bc`: 1 records (learning_rate)" in readme
