"""The training machinery of the agents' loops: replay, experience collection, demonstration
batches, schedules, progress bars and loss logs.

* :class:`ReplayBuffer`: transitions with their task index, sampled uniformly.
* :class:`MultiTaskCollector`: steps a pre-training suite's vector env with one env per task
  slot (env ``i`` on task ``i % K``); :class:`ReplayCollector`: steps an IRL problem's
  reward-free vector env. Both bootstrap through time limits (they keep the true last
  observation of a truncated episode).
* :class:`DemoArrays`: demonstrations as tensors with each transition's next demonstrated
  action, for BC and ITD, and uniform batches of them.
* :class:`LossLog` and :func:`logged_updates`: the window means of the losses that every agent
  logs (``fit_log``, ``pretrain_log``), with a progress bar.
* :func:`fit_updates` (with :class:`EarlyStopper`): the loop of every built-in agent's ``fit``,
  ``logged_updates`` stopped early by the IRL problem's rule on the held-out demonstrations.
* :func:`soft_update`, :func:`linear_schedule`, :func:`step_progress`.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from rich.progress import TextColumn
from torch import nn

from basis_bench.agents.common import obs_spec
from basis_bench.agents.networks import observation_tensor
from basis_bench.agents.protocol import EarlyStopping, IRLProblem, PretrainingSuite
from basis_bench.demos import Demonstrations
from basis_bench.progress import progress_bar

__all__ = [
    "DemoArrays",
    "EarlyStopper",
    "FitLoop",
    "LossLog",
    "MultiTaskCollector",
    "ReplayBuffer",
    "ReplayCollector",
    "action_net_forward",
    "encoded_inputs",
    "fit_updates",
    "gradient_step",
    "linear_schedule",
    "logged_updates",
    "step_progress",
    "soft_update",
]


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging ``target <- (1 - tau) * target + tau * source`` (parameters only)."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.lerp_(s, tau)


def linear_schedule(start: float, end: float, fraction: float, progress: float) -> float:
    """``start`` decaying linearly to ``end`` over the first ``fraction`` of training."""
    if fraction <= 0:
        return end
    return start + (end - start) * min(1.0, progress / fraction)


def gradient_step(
    optimizer: torch.optim.Optimizer, loss: torch.Tensor, parameters, max_norm: float
):
    """One optimiser step on ``loss``, the gradient norm of ``parameters`` clipped to
    ``max_norm``."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(parameters, max_norm)
    optimizer.step()


def encoded_inputs(net: nn.Module, demos: DemoArrays) -> dict[str, torch.Tensor]:
    """The trunk's input encoding of every demonstration's ``obs`` and ``next_obs``, computed
    once per fit, as ``{"obs_input": ..., "next_obs_input": ...}`` (index its rows like the
    batch's); empty where the trunk has no ``encode`` (Fruit's trunk is ``convs(encode(obs))``
    and ``encode`` a pure, row-wise function of the grid, so a batch's rows of it are bit for
    bit the encoding of the batch)."""
    trunk = getattr(net, "trunk", None)
    if not hasattr(trunk, "encode"):
        return {}
    with torch.no_grad():
        return {
            "obs_input": trunk.encode(demos.obs),
            "next_obs_input": trunk.encode(demos.next_obs),
        }


def action_net_forward(net: nn.Module, batch: Mapping[str, torch.Tensor], key: str):
    """An :class:`~basis_bench.agents.networks.ActionNet`'s ``net(batch[key])``, from the
    encoded input ``batch[key + "_input"]`` where the fit computed it (:func:`encoded_inputs`):
    the same values, without encoding the grids again."""
    if key + "_input" in batch:
        return net.q_head(net.trunk.convs(batch[key + "_input"]))
    return net(batch[key])


@contextlib.contextmanager
def step_progress(enabled: bool, description: str, total: int, unit: str = "steps"):
    """A rich progress bar (a no-op when not ``enabled``); yields ``advance(n, **status)``."""
    status = TextColumn("{task.fields[status]}")
    with progress_bar(status, unit=unit, enabled=enabled) as bar:
        task = bar.add_task(description, total=total, status="")

        def advance(n: int = 1, **status) -> None:
            text = " ".join(
                f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in status.items()
            )
            bar.update(task, advance=n, **({"status": text} if status else {}))

        yield advance


class LossLog:
    """The means of per-update losses over windows of updates, appended as rows to ``rows``:
    :meth:`add` the losses of each update, :meth:`flush` at the end of a window."""

    def __init__(self, rows: list[dict]):
        self.rows = rows
        self._window: dict[str, list[float]] = {}

    def add(self, losses: Mapping[str, float]) -> None:
        for name, value in losses.items():
            self._window.setdefault(name, []).append(value)

    def flush(self, head: Mapping) -> dict | None:
        """Append ``{**head, loss: window mean, ...}`` and start a new window; nothing (``None``)
        when no loss was added since the last flush."""
        if not self._window:
            return None
        row = {**head, **{name: float(np.mean(v)) for name, v in self._window.items()}}
        self.rows.append(row)
        self._window = {}
        return row


@contextlib.contextmanager
def logged_updates(
    rows: list[dict],
    steps: int,
    *,
    progress: bool,
    description: str,
    every: int = 100,
    counter: str = "step",
):
    """The log and progress bar of a loop of ``steps`` gradient steps.

    Yields ``record(losses, **extra)``, to call once per step: after every ``every`` steps and
    after the last, the window's mean of each loss is appended to ``rows`` as ``{counter: steps
    done, **extra, **means}`` and shown on the bar.
    """
    log, done, last = LossLog(rows), 0, {}
    with step_progress(progress, description, steps, "updates") as advance:

        def record(losses: Mapping[str, float], **extra) -> None:
            nonlocal done, last
            done, last = done + 1, extra
            log.add(losses)
            if done % every == 0 or done == steps:
                row = log.flush({counter: done, **extra})
                advance(1, **{k: v for k, v in row.items() if k != counter})
            else:
                advance(1)

        yield record
        log.flush({counter: done, **last})  # a loop stopped early: its last, partial window


class EarlyStopper:
    """One run of an :class:`~basis_bench.budgets.EarlyStopping` rule.

    :meth:`evaluate` computes ``loss()`` (the held-out loss, without gradients): the lowest so
    far snapshots ``state`` (modules and tensors); a loss below the reference by ``min_delta``
    of it becomes the reference, any other counts one against ``patience``. :meth:`restore`
    puts back the snapshot of the lowest loss.
    """

    def __init__(self, rule: EarlyStopping, loss: Callable[[], float], state: Sequence):
        self.rule, self.loss, self.state = rule, loss, list(state)
        self.history: list[tuple[int, float]] = []
        self.best_loss, self.best_step, self._best = math.inf, None, None
        self.reference, self.waited = math.inf, 0

    def evaluate(self, step: int) -> bool:
        """The held-out loss after ``step`` gradient steps; True: stop."""
        with torch.no_grad():
            value = float(self.loss())
        self.history.append((step, value))
        if value < self.best_loss:
            self.best_loss, self.best_step = value, step
            self._best = [_snapshot(x) for x in self.state]
        threshold = self.reference - self.rule.min_delta * abs(self.reference)
        if math.isinf(self.reference) or value < threshold:
            self.reference, self.waited = value, 0
        else:
            self.waited += 1
        return self.waited >= self.rule.patience

    def restore(self) -> None:
        """Put back the parameters of the lowest held-out loss."""
        for item, saved in zip(self.state, self._best or (), strict=False):
            if isinstance(item, nn.Module):
                item.load_state_dict(saved)
            else:
                with torch.no_grad():
                    item.copy_(saved)


def _snapshot(item):
    if isinstance(item, nn.Module):
        return copy.deepcopy(item.state_dict())
    return item.detach().clone()


class FitLoop:
    """The steps of :func:`fit_updates`: iterate for the step indices (it ends at the cap or
    when the rule stops), call :meth:`record` once per step."""

    def __init__(self, steps: int, record: Callable, stopper: EarlyStopper | None):
        self.steps, self._record, self.stopper = int(steps), record, stopper
        self.done, self.stopped = 0, False

    def record(self, losses: Mapping[str, float], **extra) -> None:
        """Log one step's losses (and the latest held-out loss, where there is one)."""
        if self.stopper is not None and self.stopper.history:
            extra = {**extra, "heldout_loss": self.stopper.history[-1][1]}
        self._record(losses, **extra)

    def __iter__(self):
        stopper = self.stopper
        if stopper is not None:
            stopper.evaluate(0)
        for step in range(self.steps):
            yield step
            self.done = step + 1
            if stopper is None:
                continue
            if self.done % stopper.rule.every == 0 or self.done == self.steps:
                if stopper.evaluate(self.done):
                    self.stopped = True
                    return


@contextlib.contextmanager
def fit_updates(
    problem: IRLProblem,
    rows: list[dict],
    steps: int,
    *,
    description: str,
    heldout_loss: Callable[[DemoArrays], torch.Tensor | float],
    state: Sequence,
    every: int = 100,
):
    """The loop of ``fit``: at most ``steps`` gradient steps (the cap), logged as
    :func:`logged_updates` does, stopped early by ``problem.early_stopping``.

    ``heldout_loss(demos)`` is the agent's training loss on ``demos`` (the problem's held-out
    demonstrations as :class:`DemoArrays`; called without gradients) and ``state`` the modules
    and tensors it depends on, whose values at the lowest held-out loss are restored when the
    loop ends. Without a rule or held-out episodes the loop runs to the cap. Yields a
    :class:`FitLoop`; on exit, the problem is told the steps made
    (:meth:`~basis_bench.agents.protocol.IRLProblem.report_gradient_steps`).
    """
    rule, held = problem.early_stopping, problem.validation_demonstrations
    stopper = None
    if rule is not None and held is not None and len(held) > 0:
        arrays = DemoArrays.from_demonstrations(held)
        stopper = EarlyStopper(rule, lambda: heldout_loss(arrays), state)
    with logged_updates(
        rows, steps, progress=problem.progress, description=description, every=every
    ) as record:
        loop = FitLoop(steps, record, stopper)
        yield loop
    if stopper is None:
        problem.report_gradient_steps(loop.done)
    else:
        stopper.restore()
        problem.report_gradient_steps(loop.done, stopper.best_step, stopper.history)


class ReplayBuffer:
    """A ring buffer of ``(obs, action, reward, next_obs, terminated, task)``.

    ``terminated`` is a true termination only: time-limit truncations are stored as not
    terminated, so targets bootstrap through them.
    """

    def __init__(self, capacity: int, obs_shape: tuple, obs_dtype, seed: int):
        self.capacity = int(capacity)
        self.obs = np.zeros((self.capacity, *obs_shape), dtype=obs_dtype)
        self.next_obs = np.zeros_like(self.obs)
        self.actions = np.zeros(self.capacity, dtype=np.int64)
        self.rewards = np.zeros(self.capacity, dtype=np.float32)
        self.terminated = np.zeros(self.capacity, dtype=np.float32)
        self.tasks = np.zeros(self.capacity, dtype=np.int64)
        self.size = self.position = 0
        self.rng = np.random.default_rng(seed)

    def add(self, obs, actions, rewards, next_obs, terminated, tasks) -> None:
        n = len(actions)
        idx = (self.position + np.arange(n)) % self.capacity
        self.obs[idx], self.next_obs[idx] = obs, next_obs
        self.actions[idx], self.rewards[idx] = actions, rewards
        self.terminated[idx], self.tasks[idx] = terminated, tasks
        self.position = int((self.position + n) % self.capacity)
        self.size = min(self.capacity, self.size + n)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        idx = self.rng.integers(0, self.size, size=batch_size)
        return {
            "obs": torch.from_numpy(self.obs[idx]),
            "actions": torch.from_numpy(self.actions[idx]),
            "rewards": torch.from_numpy(self.rewards[idx]),
            "next_obs": torch.from_numpy(self.next_obs[idx]),
            "terminated": torch.from_numpy(self.terminated[idx]),
            "tasks": torch.from_numpy(self.tasks[idx]),
        }


class MultiTaskCollector:
    """Experience from all pre-training tasks at once: env ``i`` of the suite's vector env runs
    task ``i % K``, with the one-hot task observation, same-step autoreset, seeded from the
    suite. :meth:`step` takes one action per env and stores the transitions."""

    def __init__(self, suite: PretrainingSuite, num_envs: int, buffer: ReplayBuffer):
        self.num_envs = int(num_envs)
        self.num_tasks = suite.num_tasks
        self.task_index = np.arange(self.num_envs) % suite.num_tasks
        self.env = suite.make_vector_env(
            self.task_index.tolist(), task_obs="onehot", autoreset_mode="SameStep"
        )
        self.buffer = buffer
        obs, _ = self.env.reset(seed=suite.seed)
        self.obs = obs["observation"]
        self._returns = np.zeros(self.num_envs)
        self.episode_returns: list[list[float]] = [[] for _ in range(self.num_tasks)]

    def step(self, actions: np.ndarray) -> None:
        next_obs, rewards, terminations, truncations, infos = self.env.step(actions)
        done = terminations | truncations
        stored_next = next_obs["observation"].copy()
        if done.any():  # same-step autoreset: the last observation is in final_obs
            for i in np.flatnonzero(done):
                stored_next[i] = infos["final_obs"][i]["observation"]
        self.buffer.add(
            self.obs,
            actions,
            rewards,
            stored_next,
            terminations.astype(np.float32),
            self.task_index,
        )
        self._returns += rewards
        for i in np.flatnonzero(done):
            self.episode_returns[self.task_index[i]].append(float(self._returns[i]))
            self._returns[i] = 0.0
        self.obs = next_obs["observation"]

    def recent_return(self, last: int = 5) -> float:
        """Mean of the last ``last`` episode returns of each task, averaged over tasks."""
        means = [np.mean(r[-last:]) for r in self.episode_returns if r]
        return float(np.mean(means)) if means else float("nan")

    def close(self) -> None:
        self.env.close()


class ReplayCollector:
    """Reward-free experience from an IRL problem's vector env, into a replay buffer.

    ``num_envs`` envs of ``problem.make_vector_env`` (each step costs ``num_envs`` steps of the
    problem's budget), same-step autoreset, reset with ``problem.seed``. The buffer keeps the
    true last observation of a time-limit-truncated episode as its ``next_obs`` and stores
    truncations as not terminated, so targets bootstrap through them. Rewards are stored as 0
    (the env gives none).
    """

    def __init__(self, problem: IRLProblem, num_envs: int, seed: int):
        shape, dtype = obs_spec(problem.env_id)
        self.num_envs = int(num_envs)
        self.buffer = ReplayBuffer(max(problem.env_steps, 1), shape, dtype, seed=seed)
        self.env = problem.make_vector_env(self.num_envs, autoreset_mode="SameStep")
        self.obs, _ = self.env.reset(seed=problem.seed)
        self.problem = problem

    def can_step(self) -> bool:
        return self.problem.steps_left >= self.num_envs

    def step(self, actions: Sequence[int]) -> None:
        actions = np.asarray(actions, dtype=np.int64)
        next_obs, _, terminations, truncations, infos = self.env.step(actions)
        stored = np.array(next_obs, copy=True)
        for i in np.flatnonzero(terminations | truncations):
            stored[i] = infos["final_obs"][i]
        zeros = np.zeros(self.num_envs)
        self.buffer.add(
            self.obs,
            actions,
            zeros,
            stored,
            terminations.astype(np.float32),
            np.zeros(self.num_envs, dtype=np.int64),
        )
        self.obs = next_obs

    def close(self) -> None:
        self.env.close()


@dataclass(frozen=True)
class DemoArrays:
    """Demonstrations as tensors for BC and ITD.

    ``next_actions[i]`` is the demonstrated action at ``next_obs[i]`` where ``has_next[i]``
    (the next transition of the same episode); at a time-limit truncation (or a cut) there is
    none, and targets bootstrap with the agent's own policy there. ``not_terminated`` is 0 only
    at true terminations.
    """

    obs: torch.Tensor
    actions: torch.Tensor
    next_obs: torch.Tensor
    next_actions: torch.Tensor
    has_next: torch.Tensor
    not_terminated: torch.Tensor

    @classmethod
    def from_demonstrations(cls, demos: Demonstrations) -> DemoArrays:
        n = len(demos)
        if n == 0:
            raise ValueError("the demonstrations are empty")
        actions = np.array(demos.actions, dtype=np.int64)  # a writable copy for torch
        ended = np.asarray(demos.terminations) | np.asarray(demos.truncations)
        same_episode = np.zeros(n, dtype=bool)
        same_episode[:-1] = demos.episode_index[1:] == demos.episode_index[:-1]
        same_episode[:-1] &= ~demos.episode_starts[1:]
        has_next = same_episode & ~ended
        next_actions = np.zeros(n, dtype=np.int64)
        next_actions[:-1] = actions[1:]
        next_actions[~has_next] = 0
        return cls(
            obs=observation_tensor(demos.observations),
            actions=torch.from_numpy(actions),
            next_obs=observation_tensor(demos.next_observations),
            next_actions=torch.from_numpy(next_actions),
            has_next=torch.from_numpy(has_next),
            not_terminated=torch.from_numpy(1.0 - np.asarray(demos.terminations, np.float32)),
        )

    def __len__(self) -> int:
        return len(self.actions)

    def batch(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        i = torch.from_numpy(np.asarray(idx, dtype=np.int64))
        return {
            "obs": self.obs[i],
            "actions": self.actions[i],
            "next_obs": self.next_obs[i],
            "next_actions": self.next_actions[i],
            "has_next": self.has_next[i],
            "not_terminated": self.not_terminated[i],
        }

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, torch.Tensor]:
        """A uniform batch (with replacement) of ``min(batch_size, len(self))`` transitions."""
        return self.batch(self.sample_indices(rng, batch_size))

    def sample_indices(self, rng: np.random.Generator, batch_size: int) -> np.ndarray:
        """The indices of :meth:`sample`'s batch (the same draws from ``rng``)."""
        return rng.integers(0, len(self), size=min(int(batch_size), len(self)))
