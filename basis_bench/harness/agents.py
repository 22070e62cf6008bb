"""Resolving the agents of a sweep: names, entry points, ``module:Class`` and ``file.py:Class``.

Beyond :func:`basis_bench.agents.get_agent_class`, the harness accepts

* ``package.module:Class`` with the current directory importable (so
  ``--agent examples.my_agent:MyAgent`` works from a checkout, as ``python -m`` would);
* ``path/to/file.py:Class``: the file is imported as a module of its own.

Worker processes resolve the same string again, so nothing is pickled but the string.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

from basis_bench.agents.registry import (
    AgentError,
    AgentNotFoundError,
    available_agents,
    check_agent_class,
    get_agent_class,
)

__all__ = ["resolve_agent", "expand_agents"]


def _file_module(path: Path):
    name = "basis_bench_user_agent_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise AgentNotFoundError(f"cannot import {path} as a module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        del sys.modules[name]
        raise AgentNotFoundError(
            f"agent file {path}: importing it failed ({type(error).__name__}: {error})"
        ) from error
    return module


def resolve_agent(spec: str) -> type:
    """The agent class for ``spec`` (see the module docstring); raises
    :class:`~basis_bench.agents.AgentError` with what would be valid."""
    if not isinstance(spec, str) or not spec.strip():
        raise AgentNotFoundError(f"an agent is a name or 'module:Class', not {spec!r}")
    target, _, attribute = spec.rpartition(":")
    if target.endswith(".py"):
        path = Path(target).expanduser().resolve()
        if not path.is_file():
            raise AgentNotFoundError(f"agent {spec!r}: no file {path}")
        module = _file_module(path)
        if not attribute or not hasattr(module, attribute):
            raise AgentNotFoundError(f"agent {spec!r}: {path} has no attribute {attribute!r}")
        return check_agent_class(getattr(module, attribute), f"agent {spec!r}")
    if ":" in spec and os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.insert(0, os.getcwd())
    return get_agent_class(spec)


def expand_agents(names, *, optional: bool = False) -> tuple[list[str], list[str]]:
    """``names`` with ``"*"`` expanded to every available agent, each resolved.

    Returns ``(agents, skipped)``. With ``optional`` (a profile's list), an unknown *name*
    (not a path) is skipped instead of raising; a path that fails always raises.
    """
    agents: list[str] = []
    skipped: list[str] = []
    for name in names:
        candidates = list(available_agents()) if name == "*" else [name]
        for candidate in candidates:
            if candidate in agents:
                continue
            try:
                resolve_agent(candidate)
            except AgentError:  # AgentNotFoundError or AgentProtocolError
                if optional and ":" not in candidate and candidate not in available_agents():
                    skipped.append(candidate)
                    continue
                raise
            agents.append(candidate)
    return agents, skipped
