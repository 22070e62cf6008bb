"""The data a sweep prepares before its cells run, as units of work that run in parallel.

A unit writes one set of files that cells read and no cell writes:

* ``pretraining-demonstrations``: mt-irl's dataset of one pre-training task, from collection
  seed :data:`~basis_bench.rollouts.PRETRAINING_DEMO_SEED`, which every run seed shares;
* ``demonstrations``: the dataset of an (env, task, seed), at the largest count of the spec's
  cells (each count takes a prefix of it);
* ``reference``: the reference of an (env, task, seed) (:func:`~basis_bench.harness.data.
  ensure_reference`: the expert's, random, pre-training experts' and learner's episodes).

Units depend on nothing but the spec, and each writes its own files atomically from its own
seeded streams, so they give the same bytes in any order, on any worker. The sweep runs them on
its backend like groups of cells (:func:`run_units` is the job; a unit's ``cell_id`` names it
to the backend), and the cost plan (:mod:`basis_bench.harness.costs`) schedules the same units.
"""

from __future__ import annotations

import time
import traceback
from collections import defaultdict
from dataclasses import asdict, dataclass

from basis_bench.harness.spec import Cell, SweepSpec

__all__ = ["Unit", "preparation_units", "run_units"]


@dataclass(frozen=True)
class Unit:
    """One unit of preparation (see the module docstring); ``transitions``: the dataset's size
    (0 for a reference)."""

    kind: str
    env_id: str
    task: str
    seed: int
    transitions: int = 0

    @property
    def cell_id(self) -> str:
        """The unit's name, for the backend and the progress lines."""
        return f"{self.kind}:{self.env_id}/{self.task}/seed{self.seed}"

    @property
    def what(self) -> str:
        """What it prepares, for messages."""
        if self.kind == "pretraining-demonstrations":
            return f"the pre-training-task demonstrations of {self.env_id} {self.task}"
        if self.kind == "demonstrations":
            return f"the demonstrations of {self.env_id} {self.task} seed {self.seed}"
        return f"the reference of {self.env_id} {self.task} seed {self.seed}"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Unit:
        return cls(**data)


def preparation_units(spec: SweepSpec, cells: list[Cell]) -> list[Unit]:
    """The units that ``cells`` need, in the order to run them: mt-irl's shared datasets
    first (any seed's mt-irl cell needs them all), then per (env, task, seed) its
    demonstrations and its reference."""
    from basis_bench.envs import task_space
    from basis_bench.rollouts import PRETRAINING_DEMO_SEED

    keys = {(cell.env_id, cell.task, cell.seed) for cell in cells}
    largest: dict[tuple, int] = defaultdict(int)
    for cell in spec.cells():
        key = (cell.env_id, cell.task, cell.seed)
        if key in keys:
            largest[key] = max(largest[key], cell.n_demos)
    shared: dict[str, int] = defaultdict(int)
    for cell in cells:
        shared[cell.env_id] = max(
            shared[cell.env_id], spec.pretraining_demo_transitions(cell.agent, cell.env_id)
        )
    units = [
        Unit("pretraining-demonstrations", env_id, task.name, PRETRAINING_DEMO_SEED, n)
        for env_id, n in sorted(shared.items())
        if n
        for task in task_space(env_id).train
    ]
    for (env_id, task, seed), n in sorted(largest.items()):
        units.append(Unit("demonstrations", env_id, task, seed, n))
        units.append(Unit("reference", env_id, task, seed))
    return units


def prepare_unit(unit: Unit, spec: SweepSpec, paths, report=None, warn=None) -> None:
    """Prepare ``unit`` under ``paths`` (:class:`~basis_bench.harness.evaluate.Paths`), unless
    its files are current, in this process (the sweep's workers run units side by side):
    ``report(message)`` is told each step, ``warn(line)`` of a stored reference that fails its
    checksums (it is rebuilt)."""
    from basis_bench.harness import data

    if unit.kind == "reference":
        data.ensure_reference(
            paths.sweep_dir,
            unit.env_id,
            unit.task,
            unit.seed,
            spec.reference_settings(unit.env_id, unit.task),
            report=report,
            warn=warn,
        )
    else:  # a dataset: the run seed's, or mt-irl's shared one of a pre-training task
        data.ensure_dataset(
            unit.env_id, unit.task, unit.seed, unit.transitions, paths.datasets, workers=1
        )


def run_units(units: list[dict], spec_dict: dict, paths_dict: dict, events=None) -> list[dict]:
    """The backend's job for preparation: prepare each unit in order, sending its progress and,
    when it ends, its result to the driver as a ``record`` event (``status`` ``ok``, or
    ``failed`` with ``error``, ``traceback`` and, for an ``OSError``, ``errno``, ``strerror``
    and ``filename``); returns the results too."""
    from basis_bench.harness.backends import event_sender, init_worker
    from basis_bench.harness.evaluate import Paths

    init_worker()
    spec = SweepSpec.from_dict(spec_dict)
    paths = Paths(paths_dict["sweep_dir"], paths_dict["root"])
    results = []
    emit = event_sender(events)
    for data in units:
        unit = Unit.from_dict(data)
        name = unit.cell_id
        emit("start", name, None, None)
        start = time.perf_counter()
        result = {"cell_id": name, "unit": unit.to_dict(), "status": "ok"}
        try:
            prepare_unit(
                unit,
                spec,
                paths,
                report=lambda message, name=name: emit("stage", name, message, None),
                warn=lambda line, name=name: emit("note", name, line, None),
            )
        except Exception as error:  # the driver says what failed, and stops the sweep
            result.update(
                status="failed",
                error=f"{type(error).__name__}: {error}",
                traceback=traceback.format_exc(),
                errno=error.errno if isinstance(error, OSError) else None,
                strerror=error.strerror if isinstance(error, OSError) else None,
                filename=str(error.filename) if getattr(error, "filename", None) else None,
            )
        result["wall_s"] = time.perf_counter() - start
        results.append(result)
        emit("record", name, result, None)
    return results
