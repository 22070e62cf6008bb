"""The task model shared by every basis-bench environment.

A *task* is one reward function of a multi-task environment. The environment declares

* its **reward terms** (named features, e.g. ``collision`` or ``red``), computed every step as
  ``reward_features(s, a, s')``;
* its **task parameters** (named scalars that shape those features, e.g. ``target_speed``);
* a **suite**: the pre-training tasks (named ``train/0`` ... ``train/K-1``), the validation
  task(s) (``val``, or ``val/0``, ``val/1`` ... when there are several) and the test task(s)
  (``test``, or ``test/0``, ``test/1`` ... when there are several).

The roles do not share a reward: the test task differs from every pre-training task, and a
validation task from every pre-training and test task, in its weights or parameters.

* **pre-training** tasks are the ones an agent may pre-train on (with their rewards);
* the **validation** task is where every hyper-parameter is chosen: tune on ``val``, never on
  ``test``;
* the **test** task is for scoring only; no setting is chosen by its return.

A validation task is an IRL problem like the test task (demonstrations of it, ``load_expert``,
``basis-bench demos make --task val``), not a pre-training task: it has no one-hot code
(:meth:`TaskSpace.onehot`), and no agent pre-trains on it. Its expert is built like the test
task's (Fruit's planner plans for any weights; a driving expert's committed DQN, trained on the
pre-training and test tasks, is conditioned on the val task and searches the simulator with its
true reward).

A task fixes a value for every parameter and a weight for every term, and the true reward is
exactly ``reward = weights . reward_features``. Suites are explicit values in code, never drawn at
random, so a task name means the same reward on every machine.

**What a task may hold.** A weight is a real number (an ``int``, ``float`` or numpy number; not
a ``bool`` or a string such as ``"1"``) with ``|weight| <= MAX_WEIGHT`` (1e6): the features are
in ``[0, 1]``, so every reward stays finite (no ``1e308 * 1`` overflowing to ``inf``). A
parameter is a real number in its :class:`Param` range. Anything else raises ``ValueError``
naming the field and what is valid.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MAX_WEIGHT", "Param", "Task", "TaskSpace", "TaskSpec"]

MAX_WEIGHT = 1e6
"""The largest ``|weight|`` a task may give a reward term. Features lie in ``[0, 1]``, so a
reward is at most ``len(terms) * MAX_WEIGHT`` in size: finite, and far from float overflow."""


@dataclass(frozen=True)
class Param:
    """A task parameter: a named scalar in ``[low, high]`` (an integer when ``integer``)."""

    name: str
    low: float
    high: float
    integer: bool = False
    unit: str = ""
    doc: str = ""

    def describe(self) -> str:
        kind = "integer" if self.integer else "number"
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.name} ({kind} in [{self.low:g}, {self.high:g}]{unit})"


@dataclass(frozen=True)
class Task:
    """One reward function: a weight per reward term and a value per task parameter.

    ``weights`` and ``params`` are plain dicts in the order of the environment's terms and
    parameters. Build tasks through :meth:`TaskSpace.task`, which checks them.
    """

    name: str
    weights: dict[str, float]
    params: dict[str, float] = field(default_factory=dict)

    def __hash__(self) -> int:
        return hash((self.name, tuple(self.weights.items()), tuple(self.params.items())))

    def weight_vector(self) -> np.ndarray:
        """The weights as a float64 vector in reward-term order."""
        return np.array(list(self.weights.values()), dtype=np.float64)

    def to_dict(self) -> dict:
        """A JSON-ready description, accepted back by :meth:`TaskSpace.task`."""
        return {"name": self.name, "weights": dict(self.weights), "params": dict(self.params)}


TaskSpec = str | Task | Mapping
"""What an environment accepts as a task: a suite name, a :class:`Task`, or a mapping with
``weights`` (by term name, or a sequence in term order), ``params`` (by name) and optionally
``name``."""


@dataclass(frozen=True)
class TaskSpace:
    """The reward terms, task parameters and task suite of one environment.

    Arguments:
        env_id: the registered id, used in error messages.
        terms: reward-term names; feature vectors and weight vectors follow this order.
        params: the task parameters.
        train_specs: the pre-training suite, as ``(weights, params)`` pairs of mappings; named
            ``train/0``, ``train/1``, ... in this order.
        test_specs: the test task(s), same form; named ``test`` (one) or ``test/0``,
            ``test/1``, ...
        val_specs: the validation task(s), same form; named ``val`` (one) or ``val/0``,
            ``val/1``, ... Optional (an env without one has no ``val``); where given, each must
            differ from every pre-training and test task in its weights or parameters.

    Raises:
        ValueError: a validation task equal (weights and parameters) to a pre-training or test
            task.
    """

    env_id: str
    terms: tuple[str, ...]
    params: tuple[Param, ...]
    train_specs: tuple[tuple[Mapping, Mapping], ...]
    test_specs: tuple[tuple[Mapping, Mapping], ...]
    val_specs: tuple[tuple[Mapping, Mapping], ...] = ()

    def __post_init__(self) -> None:
        others = {_key(t): t.name for t in (*self.train, *self.test)}
        for task in self.val:
            if _key(task) in others:
                raise ValueError(
                    f"validation task {task.name!r} of {self.env_id} has the weights and "
                    f"parameters of {others[_key(task)]!r}; a validation task must differ from "
                    "every pre-training and test task"
                )

    # ------------------------------------------------------------------ the suite
    @property
    def train(self) -> tuple[Task, ...]:
        """The pre-training tasks, ``train/0`` ... ``train/K-1``."""
        return tuple(self._build(f"train/{i}", w, p) for i, (w, p) in enumerate(self.train_specs))

    @property
    def test(self) -> tuple[Task, ...]:
        """The test task(s): ``test`` when there is one, else ``test/0``, ``test/1``, ..."""
        return self._named("test", self.test_specs)

    @property
    def val(self) -> tuple[Task, ...]:
        """The validation task(s): ``val`` when there is one, else ``val/0``, ``val/1``, ...
        (empty for an env that declares none)."""
        return self._named("val", self.val_specs)

    @property
    def tasks(self) -> dict[str, Task]:
        """Every task of the suite by name: pre-training tasks, then test, then validation."""
        return {t.name: t for t in (*self.train, *self.test, *self.val)}

    def _named(self, prefix: str, specs) -> tuple[Task, ...]:
        if len(specs) == 1:
            return (self._build(prefix, *specs[0]),)
        return tuple(self._build(f"{prefix}/{i}", w, p) for i, (w, p) in enumerate(specs))

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    # ------------------------------------------------------------------ parsing
    def task(self, spec: TaskSpec) -> Task:
        """Resolve and validate a task given by name, :class:`Task` or mapping.

        Raises:
            ValueError: for an unknown name, a missing or unknown parameter or term, a weight
                vector of the wrong length, a value that is not a real number (a ``bool`` or a
                string included), not finite or out of range (a weight outside
                ``[-MAX_WEIGHT, MAX_WEIGHT]``). The message names the offending field and what
                would be valid.
        """
        if isinstance(spec, str):
            tasks = self.tasks
            if spec not in tasks:
                raise ValueError(
                    f"unknown task {spec!r} for {self.env_id}; valid task names: "
                    f"{', '.join(tasks)} (or a mapping with 'weights' and 'params')"
                )
            return tasks[spec]
        if isinstance(spec, Task):
            return self._build(spec.name, spec.weights, spec.params)
        if isinstance(spec, Mapping):
            unknown = set(spec) - {"name", "weights", "params"}
            if unknown:
                raise ValueError(
                    f"unknown task key(s) {sorted(unknown)} for {self.env_id}; a task mapping "
                    "has 'weights' (required), 'params' and 'name'"
                )
            if "weights" not in spec:
                raise ValueError(
                    f"task for {self.env_id} has no 'weights'; give one per reward term: "
                    f"{', '.join(self.terms)}"
                )
            return self._build(spec.get("name", "custom"), spec["weights"], spec.get("params", {}))
        raise ValueError(
            f"a task for {self.env_id} must be a task name, a Task or a mapping, "
            f"not {type(spec).__name__}"
        )

    def _build(self, name: str, weights, params) -> Task:
        if not isinstance(name, str) or not name:
            raise ValueError(f"task name must be a non-empty string, got {name!r}")
        return Task(
            name=name, weights=self._check_weights(weights), params=self._check_params(params)
        )

    def _check_weights(self, weights) -> dict[str, float]:
        terms = ", ".join(self.terms)
        if isinstance(weights, Mapping):
            missing = [t for t in self.terms if t not in weights]
            unknown = [t for t in weights if t not in self.terms]
            if unknown:
                raise ValueError(
                    f"unknown reward term(s) {unknown} in weights for {self.env_id}; "
                    f"its reward terms are: {terms}"
                )
            if missing:
                raise ValueError(
                    f"weights for {self.env_id} miss reward term(s) {missing}; "
                    f"give one weight per term: {terms}"
                )
            values = [weights[t] for t in self.terms]
        elif isinstance(weights, Sequence | np.ndarray) and not isinstance(weights, str | bytes):
            try:
                ndim, shape = np.ndim(weights), np.shape(weights)
            except ValueError:  # ragged nesting
                ndim, shape = -1, "ragged"
            values = list(np.asarray(weights, dtype=object).reshape(-1)) if ndim > 0 else []
            if ndim != 1 or len(values) != len(self.terms):
                raise ValueError(
                    f"weight vector of shape {shape} for {self.env_id}; expected "
                    f"shape ({len(self.terms)},), one weight per reward term: {terms}"
                )
        else:
            raise ValueError(
                f"weights for {self.env_id} must be a mapping or a sequence, "
                f"not {type(weights).__name__}; reward terms: {terms}"
            )
        checked = {}
        for t, v in zip(self.terms, values):
            weight = _finite(v, f"weight {t!r}", self.env_id)
            if abs(weight) > MAX_WEIGHT:
                raise ValueError(
                    f"weight {t!r} = {weight:g} for {self.env_id} is out of range; valid: a "
                    f"number in [-{MAX_WEIGHT:g}, {MAX_WEIGHT:g}]"
                )
            checked[t] = weight
        return checked

    def _check_params(self, params) -> dict[str, float]:
        if not isinstance(params, Mapping):
            raise ValueError(
                f"params for {self.env_id} must be a mapping by name, not {type(params).__name__}"
            )
        valid = "; ".join(p.describe() for p in self.params) or "none"
        unknown = [k for k in params if k not in self.param_names]
        if unknown:
            raise ValueError(
                f"unknown task parameter(s) {unknown} for {self.env_id}; its parameters: {valid}"
            )
        checked = {}
        for p in self.params:
            if p.name not in params:
                raise ValueError(
                    f"task parameter {p.name!r} is missing for {self.env_id}; "
                    f"its parameters: {valid}"
                )
            value = _finite(params[p.name], f"task parameter {p.name!r}", self.env_id)
            if not p.low <= value <= p.high or (p.integer and value != int(value)):
                raise ValueError(
                    f"task parameter {p.name!r} = {value:g} is out of range for {self.env_id}; "
                    f"valid: {p.describe()}"
                )
            checked[p.name] = float(int(value)) if p.integer else value
        return checked

    # ------------------------------------------------------------------ encodings
    def onehot(self, task: Task) -> np.ndarray:
        """The task as a one-hot over the pre-training suite (for multi-task pre-training).

        Only pre-training tasks have one: a network must not be fed an input it never saw.
        """
        for i, t in enumerate(self.train):
            if t.weights == task.weights and t.params == task.params:
                code = np.zeros(len(self.train_specs), dtype=np.float32)
                code[i] = 1.0
                return code
        raise ValueError(
            f"task {task.name!r} is not a pre-training task of {self.env_id}, so it has no "
            f"one-hot code; valid: {', '.join(t.name for t in self.train)}, "
            "or use task_obs='vector'"
        )

    def vector(self, task: Task) -> np.ndarray:
        """The task as ``[weights..., params scaled to [0, 1]...]`` (universal-SF style input)."""
        scaled = [
            (task.params[p.name] - p.low) / (p.high - p.low) if p.high > p.low else 0.0
            for p in self.params
        ]
        return np.array([*task.weights.values(), *scaled], dtype=np.float32)

    def task_obs_size(self, mode: str) -> int:
        return len(self.train_specs) if mode == "onehot" else len(self.terms) + len(self.params)


def _key(task: Task) -> tuple:
    """What makes two tasks the same reward: their weights and parameters (not their names)."""
    return tuple(task.weights.items()), tuple(task.params.items())


def _is_real(value) -> bool:
    """A real number: an int, float, numpy integer or float, or a 0-d array of one; not a bool,
    not a string (``"1"`` is refused, not parsed)."""
    if isinstance(value, bool | np.bool_ | str | bytes):
        return False
    if isinstance(value, numbers.Real):
        return True
    try:
        return np.ndim(value) == 0 and np.asarray(value).dtype.kind in "iuf"
    except (TypeError, ValueError):
        return False


def _finite(value, what: str, env_id: str) -> float:
    if not _is_real(value):
        raise ValueError(
            f"{what} for {env_id} must be a number, got {value!r} ({type(value).__name__})"
        )
    try:
        number = float(value)
    except OverflowError:  # an int beyond float range
        number = math.inf if value > 0 else -math.inf
    if not math.isfinite(number):
        raise ValueError(f"{what} for {env_id} is {number}; it must be a finite number")
    return number
