"""How good the experts are: the numbers behind ``basis-bench experts``.

For each env's test task, on evaluation seeds (never a demonstration's): the test-task expert's
mean true return (default demonstrator and greedy), a uniformly random policy's, and every
pre-training-task expert's return *on the test reward*, the best of which is the bar a
test-task expert must clear to show that the test task asks for behaviour of its own.

Every policy is rolled out from the same evaluation seeds, so two policies' returns are paired
episode by episode (same initial traffic or fruit layout). The expert *clearly* beats another
policy when the 95% interval of the mean paired difference lies above zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import basis_bench
from basis_bench.demos.collect import collect_episodes
from basis_bench.experts import DEFAULT_TEMPERATURE, load_expert, random_policy


@dataclass(frozen=True)
class PolicyReturn:
    """One policy's true returns on the test task, one per evaluation episode."""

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
        }


def evaluate(env_id: str, task, policy, episodes: int, seed: int, workers: int = 1) -> PolicyReturn:
    """True returns of ``policy`` on ``task`` over evaluation-stream episodes (the same in any
    number of worker processes)."""
    rollouts = collect_episodes(
        env_id,
        task,
        policy,
        episodes=episodes,
        seed=seed,
        kind="eval",
        progress=False,
        workers=workers,
    )
    name = getattr(policy, "kind", "policy")
    return PolicyReturn(name, tuple(float(e.total_return) for e in rollouts))


def paired_difference(a: PolicyReturn, b: PolicyReturn) -> dict:
    """Mean of ``a - b`` over paired episodes with its 95% normal-approximation interval."""
    diff = np.asarray(a.returns) - np.asarray(b.returns)
    half = 1.96 * diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("inf")
    mean, half = float(diff.mean()), float(half)
    return {"mean": mean, "ci95": [mean - half, mean + half], "clearly_better": mean - half > 0}


def expert_report(
    env_id: str, episodes: int = 20, seed: int = 0, on_row=None, workers: int = 1
) -> dict:
    """The rows of ``basis-bench experts`` for one env (``on_row(row)`` is called as each is
    measured, for progress)."""
    space = basis_bench.task_space(env_id)
    test = space.test[0]
    references = [
        (f"expert {test.name} (T={DEFAULT_TEMPERATURE[env_id]:g})", load_expert(env_id, test)),
        (f"expert {test.name} (greedy)", load_expert(env_id, test, temperature=None)),
        ("random", random_policy(gym_action_count(env_id))),
    ]
    if env_id != "BasisFruit-v0":  # what the lookahead adds to the driving DQN
        references.append(
            (f"expert {test.name} (DQN alone, greedy)", load_expert(env_id, test, None, 0))
        )
    others = [(f"expert {t.name}", load_expert(env_id, t)) for t in space.train]
    results, rows = [], []
    for name, policy in references + others:
        result = evaluate(env_id, test, policy, episodes, seed, workers)
        results.append(result)
        rows.append({**result.to_dict(), "policy": name})
        if on_row is not None:
            on_row(rows[-1])
    first_other = len(references)
    best = first_other + int(np.argmax([r.mean for r in results[first_other:]]))
    versus_random = paired_difference(results[0], results[2])
    versus_best = paired_difference(results[0], results[best])
    return {
        "env_id": env_id,
        "task": test.to_dict(),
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
    import gymnasium as gym

    return int(gym.make(env_id).action_space.n)
