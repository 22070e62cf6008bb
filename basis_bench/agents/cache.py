"""The cache of pre-trained states: pre-train once per (agent, env, seed, config), reuse it.

Pre-training never sees the demonstrations, so every IRL run of the same agent, env, seed,
pre-training config and budget can start from one saved state. :func:`pretrain_or_load` is what
the harness calls::

    result = pretrain_or_load(agent, suite, cache_dir)   # result.cached tells which happened

A state is a (nested) dict of tensors, written with ``torch.save`` through
:func:`basis_bench.io.atomic_write_bytes` (a crash leaves no half-written state), and read with
``torch.load(weights_only=True)``, which runs no code from the file. Beside each state a
JSON file records its key in readable form and the state file's sha256, checked before every
load: a corrupt or truncated state is reported through ``warn`` as ``corrupt: <path> (sha256
mismatch); rebuilding`` and pre-trained again (a state of an older tree, without a checksum,
as ``no checksum: ...``). The file name is
``<agent>-<env>-s<seed>-<key sha256 prefix>.pt``; the key (:func:`cache_key`) holds the agent's
name and class (the class it ``pretrains_as``, where it names one), env id, agent seed, the
suite's task count, budget and seed, and the agent's
:meth:`~basis_bench.agents.protocol.Agent.pretrain_key` (its pre-training config) and, for an
agent that ``uses_pretraining_demonstrations``, their collection seed.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from basis_bench.agents.protocol import Agent, PretrainingSuite
from basis_bench.io import (
    JSONFileError,
    atomic_write_bytes,
    atomic_write_json,
    read_json,
    sha256_file,
    sha256_json,
)
from basis_bench.rollouts import PRETRAINING_DEMO_SEED

__all__ = [
    "CACHE_FORMAT",
    "PretrainResult",
    "cache_key",
    "cache_path",
    "check_state",
    "load_state",
    "pretrain_or_load",
    "save_state",
]

CACHE_FORMAT = 1
"""Bumped when the layout of a cached state changes."""


@dataclass(frozen=True)
class PretrainResult:
    """What :func:`pretrain_or_load` did: ``cached`` (loaded) or pre-trained for ``seconds``;
    ``path`` is the state file (``None`` when the agent had nothing to save)."""

    cached: bool
    path: Path | None
    seconds: float
    key: dict


def cache_key(agent: Agent, suite: PretrainingSuite) -> dict:
    """The JSON-ready key of a pre-trained state (see the module docstring)."""
    cls = agent.pretrains_as or type(agent)
    if not isinstance(agent, cls):
        raise TypeError(
            f"{type(agent).__name__}.pretrains_as: {cls.__name__} is not a class it derives from"
        )
    return {
        "format": CACHE_FORMAT,
        "agent": agent.name,
        "class": f"{cls.__module__}:{cls.__qualname__}",
        "env_id": suite.env_id,
        "seed": agent.seed,
        "suite": {"num_tasks": suite.num_tasks, "env_steps": suite.env_steps, "seed": suite.seed},
        "config": json.loads(json.dumps(agent.pretrain_key(), sort_keys=True, default=str)),
        **(
            {"demonstrations": {"collection_seed": PRETRAINING_DEMO_SEED}}
            if getattr(agent, "uses_pretraining_demonstrations", False)
            else {}
        ),
    }


def cache_path(agent: Agent, suite: PretrainingSuite, cache_dir: str | os.PathLike) -> Path:
    """Where the state of ``agent`` pre-trained on ``suite`` lives under ``cache_dir``."""
    key = cache_key(agent, suite)
    env = suite.env_id.replace("/", "-")
    return Path(cache_dir) / f"{agent.name}-{env}-s{agent.seed}-{sha256_json(key)[:16]}.pt"


def save_state(state: dict, path: str | os.PathLike, key: dict | None = None) -> Path:
    """Write ``state`` (a dict of tensors) atomically to ``path``, and beside it a JSON file
    with ``key`` and the state file's ``sha256``."""
    if not isinstance(state, dict):
        raise ValueError(f"a pre-trained state is a dict of tensors, got {type(state).__name__}")
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(state, buffer)
    data = buffer.getvalue()
    atomic_write_bytes(path, data)
    atomic_write_json(
        path.with_suffix(".json"), {**(key or {}), "sha256": hashlib.sha256(data).hexdigest()}
    )
    return path


NO_CHECKSUM = "no sha256 recorded"
"""What :func:`check_state` says of a state written before states had checksums."""


def check_state(path: str | os.PathLike) -> str | None:
    """Why the state at ``path`` cannot be trusted (``"sha256 mismatch"``, ...), or ``None``
    when its file matches the sha256 its JSON file records."""
    path = Path(path)
    try:
        expected = read_json(path.with_suffix(".json")).get("sha256")
    except JSONFileError:
        return f"its checksum file {path.with_suffix('.json').name} does not read"
    if not isinstance(expected, str):
        return NO_CHECKSUM
    try:
        return None if sha256_file(path) == expected else "sha256 mismatch"
    except OSError as error:
        return f"unreadable: {error}"


def load_state(path: str | os.PathLike) -> dict:
    """Read a state written by :func:`save_state` (``weights_only=True``: no code runs)."""
    state = torch.load(Path(path), weights_only=True, map_location="cpu")
    if not isinstance(state, dict):
        raise ValueError(f"{path} does not hold a pre-trained state (a dict of tensors)")
    return state


def pretrain_or_load(
    agent: Agent,
    suite: PretrainingSuite,
    cache_dir: str | os.PathLike,
    warn: Callable[[str], None] | None = None,
) -> PretrainResult:
    """Load the agent's cached pre-trained state for this suite, or pre-train and cache it.

    A cached state that fails its checksum is reported (``warn(message)``) and rebuilt. An
    agent whose ``pretrained_state()`` is ``None`` after pre-training (nothing to share) is
    pre-trained every time; nothing is written for it. Two processes that need one key at once
    (two sweep workers, two val candidates that ``pretrains_as`` one class) take turns on an
    ``flock`` on ``<state>.lock``: one pre-trains, the other then loads its state.
    """
    key = cache_key(agent, suite)
    path = cache_path(agent, suite, cache_dir)
    with _key_lock(path):
        return _pretrain_or_load(agent, suite, path, key, warn)


def _pretrain_or_load(agent, suite, path: Path, key: dict, warn) -> PretrainResult:
    if path.is_file():
        problem = check_state(path)
        if problem is None:
            start = time.perf_counter()
            agent.load_pretrained_state(load_state(path))
            return PretrainResult(True, path, time.perf_counter() - start, key)
        if warn is not None:
            what = "no checksum" if problem == NO_CHECKSUM else "corrupt"
            warn(f"{what}: {path} ({problem}); rebuilding")
    start = time.perf_counter()
    agent.pretrain(suite)
    seconds = time.perf_counter() - start
    state = agent.pretrained_state()
    if state is None:
        return PretrainResult(False, None, seconds, key)
    save_state(
        state, path, {**key, "pretrain_seconds": seconds, "env_steps_used": suite.steps_used}
    )
    return PretrainResult(False, path, seconds, key)


@contextlib.contextmanager
def _key_lock(path: Path):
    """Hold an exclusive ``flock`` on ``<path>.lock`` (created beside the state; waits for the
    holder); nothing where ``fcntl`` or the file system's locks are missing."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path.with_name(path.name + ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:  # a file system without locks: pre-training twice is only slower
            pass
        yield
    finally:
        os.close(fd)  # releases the lock
