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
import json
import os
import sys
from collections import defaultdict
from pathlib import Path

from basis_bench.agents.registry import (
    AgentError,
    AgentNotFoundError,
    available_agents,
    check_agent_class,
    get_agent_class,
)

__all__ = ["resolve_agent", "expand_agents", "todays_config", "configs_changed"]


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


def todays_config(agent: str, env_id: str, overrides: dict | None = None) -> dict | None:
    """The config ``agent`` runs with today on ``env_id`` (its env card's defaults, then
    ``overrides``), as a record stores it (``agent.config``); ``None`` for an agent without a
    ``config_class``. A record of another config was made before a default changed."""
    config_class = getattr(resolve_agent(agent), "config_class", None)
    if config_class is None:
        return None
    return json.loads(json.dumps(config_class.for_env(env_id, **(overrides or {})).to_dict()))


def configs_changed(records) -> dict[tuple[str, str], tuple[int, list[str]]]:
    """``{(agent, env id): (records, fields)}``: the ``ok`` records of registered agents whose
    ``agent.config`` is not :func:`todays_config` (with the record's own overrides), and the
    fields that differ. A ``file.py:Class`` agent is left out: resolving it would run its
    code."""
    today: dict = {}
    counts: dict = defaultdict(int)
    fields: dict = defaultdict(set)
    for record in records:
        agent, env_id = record["cell"]["agent"], record["cell"]["env_id"]
        config = record["agent"].get("config")
        if record.get("status") != "ok" or config is None or agent not in available_agents():
            continue
        overrides = (record.get("settings") or {}).get("agent_config") or {}
        key = (agent, env_id, json.dumps(overrides, sort_keys=True))
        if key not in today:
            today[key] = todays_config(agent, env_id, overrides)
        now = today[key]
        if now is not None and config != now:
            counts[agent, env_id] += 1
            fields[agent, env_id] |= {k for k in {*config, *now} if config.get(k) != now.get(k)}
    return {key: (n, sorted(fields[key])) for key, n in sorted(counts.items())}
