"""The BASIS paper's claims, checked against result records.

:func:`evaluate_claims` is a pure function of result records (the dicts
:func:`~basis_bench.harness.leaderboard.load_results` returns, or the flat rows of
:func:`~basis_bench.harness.frame.load_records_table`): per domain (env) and claim, a
:class:`ClaimResult` with a verdict, the numbers behind it, the seeds used and 95% intervals.
:func:`claims_markdown` renders them for the leaderboard README (the leaderboard adds the
section where there are records of the ``paper`` profile).

**The claims** (the paper's wording, abstract and section 5; BASIS is the agent ``basis``, the
baselines and ablations are those of :data:`~basis_bench.harness.profiles.PAPER_AGENTS`):

1. BASIS has the lowest value difference in each domain at every demonstration count;
2. BASIS surpasses the best baseline's final performance (at the largest count) with under
   1/3 of the demonstrations;
3. BASIS has the lowest reward error in each domain (at every count);
4. BASIS's reward is up to 10x more accurate than multi-task IRL pre-training's (``mt-irl``):
   the ratio ``error(mt-irl) / error(basis)``;
5. BASIS achieves up to 15x the ground-truth return of imitation learning (``bc``): the
   ratio ``return(basis) / return(bc)``;
6. on Fruit, BASIS reproduces the expert's fruit-colour split (red/orange/green shares) more
   closely than every baseline: the behaviour's total-variation distance, at every count;
7. the ablations: (a) successor features help (``basis`` against ``basis-no-sf``) and (b) RL
   pre-training helps (``basis`` against ``basis-no-pretrain``), at every count.

**What each claim is judged on.** The value claims (1, 2, 7) on the re-optimised value
difference (a fixed learner planning on the agent's inferred reward, against the same learner on
the true reward); the reward claims (3, 4) on the fixed-coverage reward scores, EPIC distance
and affine MSE (the verdict is both's: :func:`combine`). The paper's own metrics are evaluated
with the same rule beside them: the imitation value difference (the agent's own policy against
the expert) and the raw reward MSE, and claim 5's return is the agent's own policy's; a result
says where the two verdicts differ. Claim 5's judged return is BASIS's re-optimised return
against ``bc``'s own policy's return (``bc`` has no reward to re-optimise). Claim 6 has one
metric (the agents' own behaviour).

**The verdict rule.** Every comparison is BASIS against one rival at one demonstration count,
as *BASIS's advantage* Δ (the rival's error minus BASIS's, or BASIS's return minus the rival's:
> 0 favours BASIS), the mean over seeds with a 95% percentile-bootstrap interval
(:func:`~basis_bench.metrics.aggregate.difference_ci`, 2000 resamples). Where the cells pair
(the same env, count and seed: the same demonstrations, evaluation starts and coverage set)
the interval is **paired by seed**: it uses the seeds both agents have and resamples the per-seed
differences; claim 2 compares different counts, whose cells do not pair, with a two-sample
bootstrap. A comparison is *confirmed* if its interval excludes 0 in BASIS's favour (low > 0),
*refuted* if it excludes 0 against BASIS (high < 0), else *inconclusive*; with fewer than
:data:`MIN_SEEDS` seeds it is inconclusive whatever its interval. A claim is then:

* "lowest"/"helps" (1, 3, 6, 7): **confirmed** if every comparison (every rival, every count
  both have) is confirmed, **refuted** if any is refuted, else **inconclusive**;
* claim 2: with ``N`` the largest count, **confirmed** if at some count ``c < N / 3`` BASIS beats
  every baseline's result at ``N`` (each comparison confirmed), **refuted** if at every such
  count some baseline's result at ``N`` beats BASIS (refuted), else **inconclusive**;
* the ratios (4, 5): "up to Rx" is read as the *largest* measured ratio over the demonstration
  counts; at that count, the ratio of the two means over the paired seeds with a paired
  bootstrap interval (:func:`~basis_bench.metrics.aggregate.ratio_ci`). **Confirmed** if the
  interval excludes 1 in BASIS's favour and reaches the claimed ``R`` (its upper end is at
  least ``R``: a ratio above the claim confirms it too); **refuted** if it lies wholly below
  ``R`` (the claimed factor is excluded) or below 1; else **inconclusive** (also where the
  ratio is undefined: a mean at or below 0 in the denominator). The count is chosen after
  seeing the data, so this interval is optimistic for the maximum.
* **not run**: the records lack BASIS, or every rival, for that domain and metric.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from basis_bench.envs import ENV_IDS
from basis_bench.metrics.aggregate import DEFAULT_RESAMPLES, Interval, difference_ci, ratio_ci

__all__ = [
    "CLAIMS",
    "CONFIRMED",
    "INCONCLUSIVE",
    "MIN_SEEDS",
    "NOT_RUN",
    "REFUTED",
    "ClaimResult",
    "Comparison",
    "Judgement",
    "claims_markdown",
    "combine",
    "evaluate_claims",
]

CONFIRMED, REFUTED, INCONCLUSIVE, NOT_RUN = "confirmed", "refuted", "inconclusive", "not run"
MIN_SEEDS = 3
"""Fewer paired seeds than this: a comparison is inconclusive whatever its interval."""

BASIS = "basis"
FRUIT = "BasisFruit-v1"
CONFIDENCE = 0.95


def _paper_agents() -> tuple[tuple[str, ...], tuple[str, str]]:
    from basis_bench.harness.profiles import PAPER_AGENTS

    ablations = tuple(a for a in PAPER_AGENTS if a.startswith(f"{BASIS}-"))
    baselines = tuple(a for a in PAPER_AGENTS if a != BASIS and a not in ablations)
    return baselines, ablations


BASELINES, ABLATIONS = _paper_agents()
"""The paper's baselines (mt-irl, iq-learn, iq-learn-offline, iql, bc) and BASIS's ablations
(basis-no-sf, basis-no-pretrain), read from the profiles' agent list."""


@dataclass(frozen=True)
class Measure:
    """A metric a claim is judged on: ``key`` per agent (``agent_keys`` overrides it for some)."""

    key: str
    label: str
    lower_is_better: bool
    digits: int
    agent_keys: tuple[tuple[str, str], ...] = ()

    def key_for(self, agent: str) -> str:
        return dict(self.agent_keys).get(agent, self.key)


REOPT_VD = Measure("reoptimised_value_difference", "re-opt. VD", True, 2)
IMIT_VD = Measure("imitation_value_difference", "imit. VD", True, 2)
EPIC = Measure("epic_distance", "EPIC", True, 3)
AFFINE = Measure("reward_affine_mse", "affine MSE", True, 3)
RAW_MSE = Measure("reward_mse_raw", "raw MSE", True, 4)
REOPT_RETURN = Measure(
    "reoptimised_return",
    "return (BASIS re-opt., bc own policy)",
    False,
    2,
    agent_keys=(("bc", "agent_return"),),
)
OWN_RETURN = Measure("agent_return", "own-policy return", False, 2)
BEHAVIOUR_TV = Measure("behaviour_tv", "behaviour TV", True, 3)


@dataclass(frozen=True)
class ClaimSpec:
    id: str
    text: str
    kind: str  # "lowest", "surpass", "ratio"
    rivals: tuple[str, ...]
    judged: tuple[Measure, ...]
    paper: tuple[Measure, ...]
    ratio: float | None = None
    envs: tuple[str, ...] | None = None
    """The domains the claim is about (``None``: every domain)."""


CLAIMS = (
    ClaimSpec(
        "1",
        "BASIS has the lowest value difference at every demonstration count",
        "lowest",
        BASELINES,
        (REOPT_VD,),
        (IMIT_VD,),
    ),
    ClaimSpec(
        "2",
        "BASIS surpasses the best baseline's final performance with under 1/3 of the "
        "demonstrations",
        "surpass",
        BASELINES,
        (REOPT_VD,),
        (IMIT_VD,),
    ),
    ClaimSpec(
        "3",
        "BASIS has the lowest reward error at every demonstration count",
        "lowest",
        BASELINES,
        (EPIC, AFFINE),
        (RAW_MSE,),
    ),
    ClaimSpec(
        "4",
        "BASIS's reward is up to 10x more accurate than multi-task IRL pre-training's (mt-irl)",
        "ratio",
        ("mt-irl",),
        (EPIC, AFFINE),
        (RAW_MSE,),
        ratio=10.0,
    ),
    ClaimSpec(
        "5",
        "BASIS's return is up to 15x that of imitation learning (bc)",
        "ratio",
        ("bc",),
        (REOPT_RETURN,),
        (OWN_RETURN,),
        ratio=15.0,
    ),
    ClaimSpec(
        "6",
        "BASIS reproduces the expert's fruit-colour split more closely than the baselines",
        "lowest",
        BASELINES,
        (BEHAVIOUR_TV,),
        (),
        envs=(FRUIT,),
    ),
    ClaimSpec(
        "7a",
        "successor features help (basis vs basis-no-sf) at every demonstration count",
        "lowest",
        tuple(a for a in ABLATIONS if a.endswith("no-sf")),
        (REOPT_VD,),
        (IMIT_VD,),
    ),
    ClaimSpec(
        "7b",
        "RL pre-training helps (basis vs basis-no-pretrain) at every demonstration count",
        "lowest",
        tuple(a for a in ABLATIONS if a.endswith("no-pretrain")),
        (REOPT_VD,),
        (IMIT_VD,),
    ),
)
"""The claims, in the paper's order (7 split into its two ablations)."""


@dataclass(frozen=True)
class Comparison:
    """BASIS at ``n_demos`` against ``rival`` at ``rival_n_demos`` on one metric."""

    rival: str
    n_demos: int
    rival_n_demos: int
    interval: Interval
    """Δ (BASIS's advantage, > 0 favours BASIS) or, for the ratios, the ratio (> 1 favours
    BASIS)."""
    seeds: tuple[int, ...]
    """The seeds used (paired: both agents'; two-sample: BASIS's, then see ``rival_seeds``)."""
    rival_seeds: tuple[int, ...]
    paired: bool
    verdict: str
    basis_mean: float
    rival_mean: float


@dataclass(frozen=True)
class Judgement:
    """A claim's verdict on one metric in one domain, with the comparison that decides it."""

    measure: Measure
    verdict: str
    summary: str
    comparisons: tuple[Comparison, ...] = ()


@dataclass(frozen=True)
class ClaimResult:
    claim: ClaimSpec
    env_id: str
    verdict: str
    """:func:`combine` of the judged metrics' verdicts."""
    judged: tuple[Judgement, ...]
    paper: tuple[Judgement, ...] = field(default=())

    @property
    def paper_verdict(self) -> str | None:
        return combine(j.verdict for j in self.paper) if self.paper else None

    @property
    def differs(self) -> bool:
        """The paper's metrics give another verdict (neither being "not run")."""
        paper = self.paper_verdict
        return paper is not None and NOT_RUN not in (paper, self.verdict) and paper != self.verdict


def combine(verdicts: Iterable[str]) -> str:
    """One verdict of several metrics': the common one where they agree; where they disagree
    (the "not run" ones left out), refuted if one is refuted and none confirmed, else
    inconclusive."""
    run = [v for v in verdicts if v != NOT_RUN]
    if not run:
        return NOT_RUN
    if len(set(run)) == 1:
        return run[0]
    if REFUTED in run and CONFIRMED not in run:
        return REFUTED
    return INCONCLUSIVE


# ---------------------------------------------------------------------- the records' values
def _rows(records: Iterable[dict]) -> list[dict]:
    from basis_bench.harness.frame import flat_record

    return [flat_record(r) if "cell" in r else r for r in records]


def _number(value) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and bool(np.isfinite(float(value)))
    )


def _newest_config(rows: list[dict]) -> list[dict]:
    """``rows`` less, per (env, agent) whose rows hold several agent configs (a default changed
    between them), those of every config but the one of the newest row (``created``)."""
    newest: dict[tuple, tuple[str, str]] = {}
    for row in rows:
        if row.get("config_hash") is None:
            continue
        key = (row.get("env_id"), row.get("agent"))
        mine = (str(row.get("created") or ""), str(row.get("config_hash")))
        newest[key] = max(newest.get(key, mine), mine)
    return [
        r
        for r in rows
        if r.get("config_hash") is None
        or str(r["config_hash"]) == newest[r.get("env_id"), r.get("agent")][1]
    ]


class _Values:
    """``(env, agent, n_demos, key) -> {seed: value}`` of the ok test-task rows, of one agent
    config per (env, agent): the newest row's (:func:`_newest_config`)."""

    def __init__(self, rows: list[dict]):
        self.values: dict[tuple, dict[int, float]] = defaultdict(dict)
        rows = [r for r in rows if r.get("status") == "ok" and r.get("task", "test") == "test"]
        ordered = sorted(
            _newest_config(rows), key=lambda r: (str(r.get("settings_hash")), str(r["cell_id"]))
        )
        for row in ordered:
            for key, value in row.items():
                if _number(value):
                    place = (row["env_id"], row["agent"], int(row["n_demos"]), key)
                    self.values[place].setdefault(int(row["seed"]), float(value))

    def get(self, env: str, agent: str, n: int, measure: Measure) -> dict[int, float]:
        return self.values.get((env, agent, n, measure.key_for(agent)), {})

    def counts(self, env: str, agent: str, measure: Measure) -> list[int]:
        key = measure.key_for(agent)
        return sorted(
            n for (e, a, n, k), v in self.values.items() if (e, a, k) == (env, agent, key) and v
        )

    def envs(self) -> set[str]:
        return {env for env, *_ in self.values}

    def has(self, env: str, agent: str) -> bool:
        """Whether ``agent`` has any ok record on ``env`` (whatever its metrics)."""
        return any((e, a) == (env, agent) for e, a, *_ in self.values)


def _without(values: _Values, env: str, spec: ClaimSpec) -> str:
    """``"; no records of X, Y"`` for the rivals of ``spec`` with no record on ``env``."""
    absent = [r for r in spec.rivals if not values.has(env, r)]
    return f"; no records of {', '.join(absent)}" if absent else ""


# ---------------------------------------------------------------------- comparisons
def _verdict(interval: Interval, n_seeds: int, favour: float = 0.0) -> str:
    if n_seeds < MIN_SEEDS or not (np.isfinite(interval.low) and np.isfinite(interval.high)):
        return INCONCLUSIVE
    if interval.low > favour:
        return CONFIRMED
    if interval.high < favour:
        return REFUTED
    return INCONCLUSIVE


def _compare(
    basis: dict[int, float],
    rival: dict[int, float],
    measure: Measure,
    *,
    rival_name: str,
    n: int,
    rival_n: int,
    paired: bool,
    n_resamples: int,
) -> Comparison | None:
    if paired:
        seeds = tuple(sorted(set(basis) & set(rival)))
        rival_seeds = seeds
    else:
        seeds, rival_seeds = tuple(sorted(basis)), tuple(sorted(rival))
    if not seeds or not rival_seeds:
        return None
    x = np.array([basis[s] for s in seeds])
    y = np.array([rival[s] for s in rival_seeds])
    better, worse = (y, x) if measure.lower_is_better else (x, y)
    interval = difference_ci(
        better, worse, paired=paired, n_resamples=n_resamples, confidence=CONFIDENCE
    )
    return Comparison(
        rival=rival_name,
        n_demos=n,
        rival_n_demos=rival_n,
        interval=interval,
        seeds=seeds,
        rival_seeds=rival_seeds,
        paired=paired,
        verdict=_verdict(interval, min(len(seeds), len(rival_seeds))),
        basis_mean=float(x.mean()),
        rival_mean=float(y.mean()),
    )


def _ratio(
    basis: dict[int, float],
    rival: dict[int, float],
    measure: Measure,
    *,
    rival_name: str,
    n: int,
    claimed: float,
    n_resamples: int,
) -> Comparison | None:
    seeds = tuple(sorted(set(basis) & set(rival)))
    if not seeds:
        return None
    x = np.array([basis[s] for s in seeds])
    y = np.array([rival[s] for s in seeds])
    top, bottom = (y, x) if measure.lower_is_better else (x, y)
    interval = ratio_ci(top, bottom, n_resamples=n_resamples, confidence=CONFIDENCE)
    defined = bottom.mean() > 0 and top.mean() >= 0
    finite = bool(np.isfinite(interval.low) and np.isfinite(interval.high))
    if not defined:
        interval = Interval(
            float("nan"), float("nan"), float("nan"), CONFIDENCE, n_resamples, interval.method
        )
    if not defined or not finite or len(seeds) < MIN_SEEDS:
        verdict = INCONCLUSIVE
    elif interval.high < claimed:  # the claimed factor (> 1) is excluded
        verdict = REFUTED
    elif interval.low > 1:
        verdict = CONFIRMED
    else:
        verdict = INCONCLUSIVE
    return Comparison(
        rival=rival_name,
        n_demos=n,
        rival_n_demos=n,
        interval=interval,
        seeds=seeds,
        rival_seeds=seeds,
        paired=True,
        verdict=verdict,
        basis_mean=float(x.mean()),
        rival_mean=float(y.mean()),
    )


# ---------------------------------------------------------------------- judgements
def _seed_text(seeds: tuple[int, ...]) -> str:
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def _num(value: float, digits: int) -> str:
    return "n/a" if not np.isfinite(value) else f"{value:.{digits}f}"


def _describe(c: Comparison, measure: Measure, *, ratio: bool = False) -> str:
    i, d = c.interval, measure.digits
    if c.paired:
        at = f"vs {c.rival} @{c.n_demos}"
    else:
        at = f"basis @{c.n_demos} vs {c.rival} @{c.rival_n_demos}"
    what = "ratio" if ratio else "Δ"
    value = f"{_num(i.estimate, 2 if ratio else d)}x" if ratio else f"{i.estimate:+.{d}f}"
    bounds = f"[{_num(i.low, 2 if ratio else d)}, {_num(i.high, 2 if ratio else d)}]"
    seeds = f"seeds {_seed_text(c.seeds)}"
    if not c.paired:
        seeds += f" / {_seed_text(c.rival_seeds)}"
    means = f"basis {c.basis_mean:.{d}f}, {c.rival} {c.rival_mean:.{d}f}"
    return f"{at}: {what} {value} {bounds} ({means}; {seeds})"


def _weakest(comparisons: list[Comparison], verdict: str) -> Comparison:
    """The deciding comparison: the most adverse refuting one, the weakest confirming one."""
    chosen = [c for c in comparisons if c.verdict == verdict] or comparisons
    if verdict == REFUTED:
        return min(chosen, key=lambda c: (c.interval.high, c.n_demos, c.rival))
    return min(chosen, key=lambda c: (np.nan_to_num(c.interval.low, nan=-np.inf), c.n_demos))


def _lowest(values: _Values, env: str, spec: ClaimSpec, measure: Measure, n_resamples: int):
    comparisons = []
    for n in values.counts(env, BASIS, measure):
        basis = values.get(env, BASIS, n, measure)
        for rival in spec.rivals:
            other = values.get(env, rival, n, measure)
            c = _compare(
                basis,
                other,
                measure,
                rival_name=rival,
                n=n,
                rival_n=n,
                paired=True,
                n_resamples=n_resamples,
            )
            if c is not None:
                comparisons.append(c)
    if not comparisons:
        return Judgement(measure, NOT_RUN, _missing(values, env, spec, measure))
    verdicts = {c.verdict for c in comparisons}
    verdict = (
        REFUTED if REFUTED in verdicts else CONFIRMED if verdicts == {CONFIRMED} else INCONCLUSIVE
    )
    favour = sum(c.verdict == CONFIRMED for c in comparisons)
    decisive = _describe(_weakest(comparisons, verdict), measure)
    summary = f"{decisive}; {favour}/{len(comparisons)} comparisons favour BASIS"
    summary += _without(values, env, spec)
    return Judgement(measure, verdict, summary, tuple(comparisons))


def _surpass(values: _Values, env: str, spec: ClaimSpec, measure: Measure, n_resamples: int):
    finals = {
        r: max(values.counts(env, r, measure))
        for r in spec.rivals
        if values.counts(env, r, measure)
    }
    top = max(finals.values(), default=None)
    finals = {r: n for r, n in finals.items() if n == top}
    basis_counts = [n for n in values.counts(env, BASIS, measure) if top and 3 * n < top]
    if not finals or not basis_counts:
        return Judgement(measure, NOT_RUN, _missing(values, env, spec, measure))
    per_count, comparisons = {}, []
    for n in basis_counts:
        basis = values.get(env, BASIS, n, measure)
        found = [
            _compare(
                basis,
                values.get(env, r, top, measure),
                measure,
                rival_name=r,
                n=n,
                rival_n=top,
                paired=False,
                n_resamples=n_resamples,
            )
            for r in finals
        ]
        per_count[n] = [c for c in found if c is not None]
        comparisons += per_count[n]
    at = {
        n: REFUTED
        if any(c.verdict == REFUTED for c in cs)
        else CONFIRMED
        if all(c.verdict == CONFIRMED for c in cs)
        else INCONCLUSIVE
        for n, cs in per_count.items()
    }
    best = min(finals, key=lambda r: np.mean(list(values.get(env, r, top, measure).values())))
    if CONFIRMED in at.values():
        verdict, n = CONFIRMED, min(n for n, v in at.items() if v == CONFIRMED)
    elif set(at.values()) == {REFUTED}:
        verdict, n = REFUTED, max(at)
    else:
        verdict = INCONCLUSIVE
        n = max(n for n, v in at.items() if v == INCONCLUSIVE)
    decisive = _describe(_weakest(per_count[n], at[n]), measure)
    summary = (
        f"best baseline at {top}: {best}; {decisive}; "
        f"counts under {top}/3 where BASIS beats every baseline's final: "
        f"{', '.join(str(k) for k, v in at.items() if v == CONFIRMED) or 'none'}"
    ) + _without(values, env, spec)
    return Judgement(measure, verdict, summary, tuple(comparisons))


def _ratio_judgement(
    values: _Values, env: str, spec: ClaimSpec, measure: Measure, n_resamples: int
):
    (rival,) = spec.rivals
    comparisons = []
    for n in values.counts(env, BASIS, measure):
        c = _ratio(
            values.get(env, BASIS, n, measure),
            values.get(env, rival, n, measure),
            measure,
            rival_name=rival,
            n=n,
            claimed=spec.ratio,
            n_resamples=n_resamples,
        )
        if c is not None:
            comparisons.append(c)
    if not comparisons:
        return Judgement(measure, NOT_RUN, _missing(values, env, spec, measure))
    defined = [c for c in comparisons if np.isfinite(c.interval.estimate)]
    if not defined:
        example = _describe(comparisons[0], measure)
        summary = f"ratio undefined at every count (a mean at or below 0); e.g. {example}"
        return Judgement(measure, INCONCLUSIVE, summary, tuple(comparisons))
    top = max(defined, key=lambda c: (c.interval.estimate, -c.n_demos))
    summary = (
        f"largest ratio over {len(comparisons)} counts {_describe(top, measure, ratio=True)}; "
        f"claimed up to {spec.ratio:g}x"
    )
    return Judgement(measure, top.verdict, summary, tuple(comparisons))


def _missing(values: _Values, env: str, spec: ClaimSpec, measure: Measure) -> str:
    if not values.counts(env, BASIS, measure):
        return f"no {measure.label} of basis"
    return f"no {measure.label} of {', '.join(spec.rivals)} to compare"


JUDGES = {"lowest": _lowest, "surpass": _surpass, "ratio": _ratio_judgement}


def evaluate_claims(
    records: Iterable[dict],
    *,
    envs: Iterable[str] | None = None,
    n_resamples: int = DEFAULT_RESAMPLES,
) -> list[ClaimResult]:
    """Every claim of :data:`CLAIMS` in every domain: ``envs`` (default: the built-in envs
    and any other env of the records), in claim then domain order. ``records``: result
    records or their flat rows (:func:`~basis_bench.harness.frame.flat_record`); the ok
    records of the test task count, one per (env, agent, count, seed) (of two, the first by
    settings hash and cell id), of one agent config per (env, agent): where a default changed
    between an agent's records, the config of its newest record (the others' seeds are left
    out, not mixed in). Deterministic: every interval's bootstrap has seed 0."""
    values = _Values(_rows(records))
    domains = list(envs) if envs is not None else [*ENV_IDS, *sorted(values.envs() - set(ENV_IDS))]
    results = []
    for spec in CLAIMS:
        judge = JUDGES[spec.kind]
        for env in domains:
            if spec.envs is not None and env not in spec.envs:
                continue
            judged = tuple(judge(values, env, spec, m, n_resamples) for m in spec.judged)
            paper = tuple(judge(values, env, spec, m, n_resamples) for m in spec.paper)
            verdict = combine(j.verdict for j in judged)
            results.append(ClaimResult(spec, env, verdict, judged, paper))
    return results


# ---------------------------------------------------------------------- Markdown
CAPTION = (
    "Each claim of the paper, per domain, from the records of the `paper` profile. **Judged "
    "on** the re-optimised value difference (claims 1, 2, 7), the fixed-coverage reward scores "
    "EPIC distance and affine MSE (3, 4; the verdict is both's, inconclusive where they "
    "disagree), BASIS's re-optimised return against bc's own (5) and the behaviour's TV "
    "distance (6); **the paper's metric** (imitation value difference, raw reward MSE, "
    "own-policy return) is judged by the same rule beside it, and **differs** marks where its "
    "verdict is another. Δ is BASIS's advantage (the rival's error minus BASIS's, or BASIS's "
    "return minus the rival's; > 0 favours BASIS): the mean over seeds with a 95% percentile "
    "bootstrap interval, **paired by seed** (the seeds both agents have; the same env, "
    "demonstration count and seed share demonstrations, evaluation starts and coverage set), "
    "two-sample where the counts differ (claim 2). **Rule**: a comparison is confirmed if its "
    "interval excludes 0 in BASIS's favour, refuted if it excludes 0 against BASIS, else "
    f'inconclusive (always inconclusive under {MIN_SEEDS} seeds). "Lowest" and "helps" '
    "(1, 3, 6, 7) are confirmed only if BASIS wins every comparison (every rival at every "
    "count), refuted if any comparison is refuted. Claim 2 is confirmed if at some count under "
    "a third of the largest BASIS beats every baseline's result at the largest count, refuted "
    "if at every such count a baseline's final result beats it. For the ratios (4: mt-irl's "
    "error over BASIS's; 5: BASIS's return over bc's) **\"up to Rx\" means the largest "
    "measured ratio over the demonstration counts**; at that count the ratio of the means over "
    "the paired seeds has a paired bootstrap interval: confirmed if it lies above 1 and "
    "reaches R (a ratio above R confirms too), refuted if it lies wholly below R, else "
    "inconclusive (the "
    "count is picked after seeing the data, so this favours the claim). **Not run**: no "
    "records of BASIS or of its rivals for that domain and metric. The shown comparison is "
    "the deciding one (the weakest win, the worst loss). Where a default changed between an "
    "agent's records, only those of its newest config count."
)


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def _judgements_text(judgements: tuple[Judgement, ...]) -> str:
    return "<br>".join(f"{j.measure.label}: **{j.verdict}**: {_md(j.summary)}" for j in judgements)


def claims_markdown(results: list[ClaimResult], *, heading: str = "## The paper's claims") -> str:
    """The claims section of the leaderboard README: a caption (the rule), then one row per
    claim and domain, then a count of the verdicts."""
    lines = [heading, "", CAPTION, ""]
    lines += [
        "| claim | domain | verdict | judged on | the paper's metric | differs |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        paper = _judgements_text(r.paper) if r.paper else "-"
        lines.append(
            f"| {r.claim.id}. {_md(r.claim.text)} | {r.env_id} | **{r.verdict}** | "
            f"{_judgements_text(r.judged)} | {paper} | {'**differs**' if r.differs else ''} |"
        )
    counts = {
        v: sum(r.verdict == v for r in results) for v in (CONFIRMED, REFUTED, INCONCLUSIVE, NOT_RUN)
    }
    differ = sum(r.differs for r in results)
    lines += [
        "",
        "Of the "
        f"{len(results)} claim-domain rows: "
        + ", ".join(f"{n} {v}" for v, n in counts.items())
        + f"; the paper's own metric gives another verdict in {differ}.",
        "",
    ]
    return "\n".join(lines) + "\n"
