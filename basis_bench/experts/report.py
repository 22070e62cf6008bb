"""How good the experts are: the numbers behind ``basis-bench experts``.

For each env's test task, on evaluation seeds (never a demonstration's): the test-task expert's
mean true return (default demonstrator and greedy), a uniformly random policy's, and every
pre-training-task expert's return *on the test reward*, the best of which is the bar a
test-task expert must clear to show that the test task asks for behaviour of its own.

The same report for the ``val`` task (``task="val"``) is where the demonstrators' own settings
are checked (a driving expert's ``lookahead``, overridden by ``lookahead=``): the test task is
for scoring only.

Every policy is rolled out from the same evaluation seeds, so two policies' returns are paired
episode by episode (same initial traffic or fruit layout). The expert *clearly* beats another
policy when the 95% interval of the mean paired difference lies above zero.

A driving report is slow (the simulators), so each row's returns are cached (one JSON file per
row, written atomically, keyed by everything the returns depend on): an interrupted report
resumes at the first row it had not finished, and a changed expert recomputes only its rows.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from basis_bench.envs import env_spaces, task_space
from basis_bench.experts import (
    default_temperature,
    expert_description,
    expert_settings,
    load_expert,
    random_policy,
)
from basis_bench.io import JSONFileError, atomic_write_json, read_json
from basis_bench.rollouts import episode_seeds, run_episodes
from basis_bench.version import __version__

DEFAULT_CACHE = Path(".cache") / "expert-report"
"""Where ``basis-bench experts`` keeps each row's returns (``--cache``)."""


@dataclass(frozen=True)
class PolicyReturn:
    """One policy's true returns on the reported task, one per evaluation episode."""

    policy: str
    returns: tuple[float, ...]

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns))

    def to_dict(self) -> dict:
        return {
            "policy": self.policy,
            "mean": self.mean,
            "std": self.std,
            "episodes": len(self.returns),
            "returns": list(self.returns),
        }


def evaluate(env_id: str, task, policy, episodes: int, seed: int, workers: int = 1) -> PolicyReturn:
    """True returns of ``policy`` on ``task`` over the first ``episodes`` episodes of the
    ``eval`` stream of ``seed`` (the same in any number of worker processes)."""
    task = task_space(env_id).task(task)
    seeds = episode_seeds("eval", seed, episodes)
    rollouts = run_episodes(env_id, task, policy, seeds, workers=workers, share_env=True)
    name = getattr(policy, "kind", "policy")
    return PolicyReturn(name, tuple(float(e.total_return) for e in rollouts))


def paired_difference(a: PolicyReturn, b: PolicyReturn) -> dict:
    """Mean of ``a - b`` over paired episodes with its 95% normal-approximation interval."""
    diff = np.asarray(a.returns) - np.asarray(b.returns)
    half = 1.96 * diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("inf")
    mean, half = float(diff.mean()), float(half)
    return {"mean": mean, "ci95": [mean - half, mean + half], "clearly_better": mean - half > 0}


def expert_report(
    env_id: str,
    episodes: int = 20,
    seed: int = 0,
    on_row=None,
    workers: int = 1,
    cache_dir: Path | None = None,
    task: str = "test",
    lookahead: int | None = None,
) -> dict:
    """The rows of ``basis-bench experts`` for one env and ``task`` (``on_row(row)`` is called as
    each is measured, for progress). With ``cache_dir``, rows measured before are read from
    there. ``lookahead``: every expert's, instead of the card's (a driving expert only)."""
    space = task_space(env_id)
    scored = space.task(task)  # the task reported on (its expert, every row's reward)
    temperature = default_temperature(env_id)
    card_lookahead = expert_settings(env_id).get("lookahead")
    if lookahead is not None and card_lookahead is None:
        raise ValueError(f"lookahead: {env_id}'s expert has none (only a driving expert has)")
    lookahead = (card_lookahead or 0) if lookahead is None else lookahead
    # (row name, expert task or None for random, temperature, lookahead)
    plan = [
        (f"expert {scored.name} (T={temperature:g})", scored, temperature, lookahead),
        (f"expert {scored.name} (greedy)", scored, None, lookahead),
        ("random", None, None, 0),
    ]
    if lookahead:  # what the lookahead adds to a driving DQN
        plan.append((f"expert {scored.name} (DQN alone, greedy)", scored, None, 0))
    first_other = len(plan)
    plan += [(f"expert {t.name}", t, temperature, lookahead) for t in space.train]
    results, rows = [], []
    for name, row_task, row_temperature, row_lookahead in plan:
        key = _row_key(env_id, scored, row_task, row_temperature, row_lookahead, episodes, seed)
        result = _read_row(cache_dir, env_id, key)
        if result is None:
            if row_task is None:
                policy = random_policy(gym_action_count(env_id))
            else:
                policy = load_expert(
                    env_id, row_task, row_temperature, **_lookahead(env_id, row_lookahead)
                )
            result = evaluate(env_id, scored, policy, episodes, seed, workers)
            _write_row(cache_dir, env_id, key, result)
        results.append(result)
        rows.append({**result.to_dict(), "policy": name})
        if on_row is not None:
            on_row(rows[-1])
    best = first_other + int(np.argmax([r.mean for r in results[first_other:]]))
    versus_random = paired_difference(results[0], results[2])
    versus_best = paired_difference(results[0], results[best])
    return {
        "env_id": env_id,
        "task": scored.to_dict(),
        "rows": rows,
        "expert": rows[0],
        "random": rows[2],
        "best_pretraining_expert": rows[best],
        "expert_minus_random": versus_random,
        "expert_minus_best_pretraining_expert": versus_best,
        "expert_beats_both": versus_random["clearly_better"] and versus_best["clearly_better"],
        "episodes": episodes,
    }


def gym_action_count(env_id: str) -> int:
    return int(env_spaces(env_id)[1].n)


def _lookahead(env_id: str, lookahead: int) -> dict:
    """The expert settings of a row's lookahead (none for an expert without one)."""
    return {"lookahead": lookahead} if "lookahead" in expert_settings(env_id) else {}


def _row_key(env_id, test, task, temperature, lookahead, episodes, seed) -> dict:
    """Everything a row's returns depend on (the random row: no expert)."""
    key = {
        "format": 1,
        "basis_bench": __version__,
        "env_id": env_id,
        "scored_on": test.to_dict(),
        "episodes": episodes,
        "seed": seed,
    }
    if task is None:
        return {**key, "policy": "random"}
    # The fields that identify a demonstrator's datasets, at this row's temperature and lookahead.
    settings = expert_settings(env_id)
    policy = {
        "task": task.to_dict(),
        "lookahead": lookahead,
        **expert_description(env_id, temperature, **_lookahead(env_id, lookahead)),
        "danger_lookahead": settings.get("danger_lookahead", 0) if lookahead else 0,
    }
    return {**key, "policy": policy}


def _row_path(cache_dir: Path, env_id: str, key: dict) -> Path:
    # Not io.sha256_json (compact JSON): the digest of this text names the rows cached so far.
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
    return Path(cache_dir) / env_id / f"{digest}.json"


def _read_row(cache_dir: Path | None, env_id: str, key: dict) -> PolicyReturn | None:
    """The cached returns of a row, or None (no cache, not measured yet, unreadable, or the file
    is of another key)."""
    if cache_dir is None:
        return None
    path = _row_path(cache_dir, env_id, key)
    try:
        data = read_json(path)
    except JSONFileError:
        return None
    if data.get("key") != key or len(data.get("returns", ())) != key["episodes"]:
        return None
    return PolicyReturn(data["policy"], tuple(float(r) for r in data["returns"]))


def _write_row(cache_dir: Path | None, env_id: str, key: dict, result: PolicyReturn) -> None:
    if cache_dir is None:
        return
    data = {"key": key, "policy": result.policy, "returns": list(result.returns)}
    atomic_write_json(_row_path(cache_dir, env_id, key), data)
