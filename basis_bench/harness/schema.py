"""The JSON Schema of a result record (``basis-bench-result/2``) and a small validator of it.

:data:`RECORD_SCHEMA` is published as ``docs/record-schema.json`` (a test keeps the file equal to
it; ``python -c "from basis_bench.harness.schema import schema_text; print(schema_text(),
end='')" > docs/record-schema.json`` rewrites it), so that a reader can check records with any
JSON Schema tool. The harness checks them with
:func:`schema_problems`, which implements only the keywords the schema uses (``type``,
``properties``, ``required``, ``additionalProperties``, ``items``, ``minItems``, ``enum``,
``const``, ``minimum``, ``maximum``, ``minLength``, ``pattern``, ``$ref``, ``allOf``,
``if``/``then``/``else``): no new dependency, and messages that name the field.

The schema fixes types, ranges and required fields. What it cannot say (a metric that must be a
number for an agent with a reward and null without one; a mean that must be the mean of its
episodes) is checked by :mod:`basis_bench.harness.records` and
:mod:`basis_bench.harness.consistency`.
"""

from __future__ import annotations

import json
import re

__all__ = ["RECORD_SCHEMA", "schema_problems", "schema_text"]


def _nullable(schema: dict) -> dict:
    kinds = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
    return {**schema, "type": [*kinds, "null"]}


def _object(properties: dict, required=None, extra: bool | dict = False) -> dict:
    """An object with these properties, all required unless ``required`` says which."""
    return {
        "type": "object",
        "properties": properties,
        "required": sorted(properties) if required is None else sorted(required),
        "additionalProperties": extra,
    }


SHA256 = {"type": "string", "pattern": "^[0-9a-f]{64}$"}
COUNT = {"type": "integer", "minimum": 0}
NUMBER = {"type": "number"}
SECONDS = {"type": "number", "minimum": 0}
RETURNS = {"type": "array", "items": NUMBER, "minItems": 1}
SHARES = {"type": "array", "items": {"type": ["number", "null"], "minimum": 0}}

REWARD_SCORES = _object(
    {
        "epic": {"type": ["number", "null"], "minimum": 0, "maximum": 1},
        "epic_pearson": {"type": ["number", "null"], "minimum": -1, "maximum": 1},
        "pearson": {"type": "number", "minimum": -1, "maximum": 1},
        "affine_mse": {"type": "number", "minimum": 0, "maximum": 1},
        "affine_scale": {"type": "number", "minimum": 0},
        "affine_offset": NUMBER,
        "mse": {"type": "number", "minimum": 0},
        "constant_inferred": {"type": "boolean"},
        "constant_true": {"type": "boolean"},
        "n": COUNT,
        "n_mean_samples": _nullable(COUNT),
        "epic_transitions": _nullable(COUNT),
        "gamma": {"type": "number", "minimum": 0, "maximum": 1},
        "seed": COUNT,
    }
)
POLICY_ROW = _object(
    {
        "returns": RETURNS,
        "mean": NUMBER,
        "task": {"type": "string"},
        "candidates": {"type": "object", "additionalProperties": NUMBER},
    },
    required=("returns", "mean"),
)
REOPTIMISED_ROW = _object(
    {"returns": RETURNS, "mean": NUMBER, "value_difference": NUMBER, "via": {"type": "string"}}
)
REFERENCE = _object(
    {
        "format": {"type": "string"},
        "coverage_sha256": SHA256,
        "coverage_content_sha256": SHA256,
        "coverage_transitions": {"type": "integer", "minimum": 1},
        "episode_seeds": {"type": "array", "items": COUNT, "minItems": 1},
        "policies": _object(
            {
                "expert": POLICY_ROW,
                "random": POLICY_ROW,
                "copy-the-prior": _nullable(POLICY_ROW),
                "learner-ceiling": POLICY_ROW,
            }
        ),
        "rewards": {
            "type": "object",
            "additionalProperties": _object(
                {"scores": REWARD_SCORES, "reoptimised": _nullable(REOPTIMISED_ROW)}
            ),
        },
    }
)
BEHAVIOUR = _object(
    {
        "kind": {"enum": ["fruit_colour_shares", "lane_occupancy"]},
        "labels": {"type": "array", "items": {"type": "string"}},
        "agent": SHARES,
        "expert": SHARES,
        "agent_counts": {"type": "array", "items": {"type": "number", "minimum": 0}},
        "tv_distance": {"type": "number", "minimum": 0},
    },
    required=(),
)
METRICS = _object(
    {
        "agent_return": NUMBER,
        "agent_returns": RETURNS,
        "expert_return": NUMBER,
        "expert_returns": RETURNS,
        "random_return": NUMBER,
        "imitation_value_difference": NUMBER,
        "normalised_score": {"type": ["number", "null"]},
        "action_agreement": {"type": "number", "minimum": 0, "maximum": 1},
        "ceiling_return": NUMBER,
        "ceiling_returns": RETURNS,
        "reoptimised_value_difference": {"type": ["number", "null"]},
        "reoptimised_return": {"type": ["number", "null"]},
        "reoptimised_returns": _nullable(RETURNS),
        "reoptimised_normalised_score": {"type": ["number", "null"]},
        "epic_distance": {"type": ["number", "null"], "minimum": 0, "maximum": 1},
        "reward_pearson": {"type": ["number", "null"], "minimum": -1, "maximum": 1},
        "reward_affine_mse": {"type": ["number", "null"], "minimum": 0, "maximum": 1},
        "reward_mse_raw": {"type": ["number", "null"], "minimum": 0},
        "reward_scores": _nullable(REWARD_SCORES),
        "feature_gap": {"type": "number", "minimum": 0},
        "behaviour": BEHAVIOUR,
    }
)
BUDGETS = _object(
    {
        "pretrain_env_steps": COUNT,
        "irl_env_steps": COUNT,
        "irl_gradient_steps": {"type": ["integer", "null"], "minimum": 1},
        # the one IRL early-stopping rule (basis_bench.budgets.EarlyStopping); null: none
        "irl_early_stopping": _nullable(
            _object(
                {
                    "every": {"type": "integer", "minimum": 1},
                    "patience": {"type": "integer", "minimum": 1},
                    "min_delta": {"type": "number", "minimum": 0},
                    "validation_fraction": {"type": "number", "minimum": 0, "maximum": 1},
                },
                required=("every", "patience", "min_delta", "validation_fraction"),
            )
        ),
    },
    # records made before IRL stopped early have no rule (read as none)
    required=("pretrain_env_steps", "irl_env_steps", "irl_gradient_steps"),
)
AGENT_CODE = _object(
    {
        "sha256": SHA256,
        "modules": {"type": "array", "items": {"type": "string"}, "minItems": 1},
        "distribution": {"type": ["string", "null"]},
        "version": {"type": ["string", "null"]},
    }
)
PROVENANCE = _object(
    {
        "package_versions": {
            "type": "object",
            "properties": {"basis-bench": {"type": "string", "minLength": 1}},
            "required": ["basis-bench"],
            "additionalProperties": {"type": ["string", "null"]},
        },
        "git_revision": {"type": ["string", "null"]},
        "python": {"type": "string"},
        "platform": {"type": "string"},
        "cpu": _object(
            {
                "model": {"type": ["string", "null"]},
                "torch_capability": {"type": ["string", "null"]},
            }
        ),
        "created": {"type": "string", "pattern": r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ$"},
        "agent_code": _nullable(AGENT_CODE),
    },
    # agent_code: absent in records made before 2026-12-15 (validate warns); cpu: absent in
    # records made before 2026-12-23.
    required=("package_versions", "git_revision", "python", "platform", "created"),
)

RECORD_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "basis-bench-result/2",
    "title": "A basis-bench result record (one cell of a sweep)",
    "description": "Written by basis-bench run as cells/<env>/<cell id>.json; see "
    "basis_bench/harness/records.py and evaluate.py for what each field means.",
    **_object(
        {
            "format": {"const": "basis-bench-result/2"},
            "cell_id": {"type": "string", "minLength": 1},
            "cell": _object(
                {
                    "agent": {"type": "string", "minLength": 1},
                    "env_id": {"type": "string", "minLength": 1},
                    "task": {"type": "string", "minLength": 1},
                    "n_demos": {"type": "integer", "minimum": 1},
                    "seed": COUNT,
                }
            ),
            "profile": {"type": ["string", "null"]},
            "settings": {
                "type": "object",
                "required": ["budgets", "eval_episodes", "heldout_episodes", "task", "epic"],
                "properties": {
                    "budgets": BUDGETS,
                    "eval_episodes": {"type": "integer", "minimum": 1},
                    "heldout_episodes": {"type": "integer", "minimum": 1},
                    "task": {"type": "object"},
                    "epic": {"type": "boolean"},
                    # present (true) only in records whose agent episodes were stepped together
                    "eval_lockstep": {"const": True},
                },
            },
            "settings_sha256": SHA256,
            "status": {"enum": ["ok", "failed"]},
            "metrics": _nullable(METRICS),
            "reference": REFERENCE,
            "error": _nullable(
                _object(
                    {
                        "type": {"type": "string"},
                        "message": {"type": "string"},
                        "traceback": {"type": "string"},
                        "stage": {"type": "string"},
                    },
                    required=("type", "message", "traceback"),
                )
            ),
            "budgets": BUDGETS,
            "budgets_used": _object(
                {
                    "pretrain_env_steps": _nullable(COUNT),
                    "irl_env_steps": _nullable(COUNT),
                    # the steps the agent took (early stopping) and the one it kept; null:
                    # not reported by the agent
                    "irl_gradient_steps": _nullable(COUNT),
                    "irl_best_step": _nullable(COUNT),
                },
                required=(
                    "pretrain_env_steps",
                    "irl_env_steps",
                ),  # the others: since early stopping
            ),
            "timing": _object(
                {
                    "wall_s": SECONDS,
                    "pretrain_s": SECONDS,
                    "pretrain_cached": {"type": "boolean"},
                    "fit_s": SECONDS,
                    "eval_s": SECONDS,
                    "reoptimise_s": SECONDS,
                    # CPU seconds of this process (time.process_time), for the cost plan
                    "cpu_s": SECONDS,
                    "pretrain_cpu_s": SECONDS,
                    "fit_cpu_s": SECONDS,
                    "eval_cpu_s": SECONDS,
                    "reoptimise_cpu_s": SECONDS,
                    "eval_episodes_cpu_s": SECONDS,  # the agent's evaluation episodes
                    "reoptimise_reward_batches": COUNT,  # the learner's reward batches
                    "reward_scores_cpu_s": SECONDS,
                },
                required=("wall_s",),
            ),
            "agent": _object(
                {
                    "spec": {"type": "string", "minLength": 1},
                    "name": {"type": "string", "minLength": 1},
                    "class": {"type": "string", "pattern": "^[^:]+:[^:]+$"},
                    "has_reward": {"type": "boolean"},
                    "config": {"type": ["object", "null"]},
                },
                required=("spec",),
            ),
            "dataset": _nullable(
                _object(
                    {
                        "dataset_id": {"type": "string", "minLength": 1},
                        "data_sha256": SHA256,
                        "selection_sha256": SHA256,
                        "selection": {"type": "string"},
                        "transitions": {"type": "integer", "minimum": 1},
                        "episodes": {"type": "integer", "minimum": 1},
                        "dataset_transitions": {"type": "integer", "minimum": 1},
                        # the held-out part of the demonstrations (early stopping)
                        "validation_transitions": COUNT,
                        "validation_episodes": COUNT,
                    },
                    required=(
                        "dataset_id",
                        "data_sha256",
                        "selection_sha256",
                        "selection",
                        "transitions",
                        "episodes",
                        "dataset_transitions",
                    ),
                )
            ),
            "pretrain": _object(
                {
                    "cached": {"type": "boolean"},
                    "state_file": {"type": ["string", "null"]},
                    "demonstrations_used": {"type": "array", "items": {"type": "object"}},
                }
            ),
            "provenance": PROVENANCE,
        },
        required=(
            "format",
            "cell_id",
            "cell",
            "profile",
            "settings",
            "settings_sha256",
            "status",
            "metrics",
            "error",
            "budgets",
            "budgets_used",
            "timing",
            "agent",
            "dataset",
            "provenance",
        ),
    ),
    "allOf": [
        {
            "if": {"properties": {"status": {"const": "ok"}}},
            "then": {
                "required": ["reference", "pretrain"],
                "properties": {
                    "metrics": {"type": "object"},
                    "error": {"type": "null"},
                    "dataset": {"type": "object"},
                    "agent": {"required": ["spec", "name", "class", "has_reward", "config"]},
                    "timing": {
                        "required": ["wall_s", "pretrain_s", "pretrain_cached", "fit_s", "eval_s"]
                    },
                },
            },
            "else": {"properties": {"error": {"type": "object"}, "metrics": {"type": "null"}}},
        }
    ],
}


# ---------------------------------------------------------------------- the validator
_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "integer": lambda v: (
        (isinstance(v, int) and not isinstance(v, bool))
        or (isinstance(v, float) and v.is_integer())
    ),
}


def _shown(value) -> str:
    text = json.dumps(value) if not isinstance(value, dict | list) else type(value).__name__
    return text if len(text) <= 60 else text[:57] + "..."


def _resolve(schema: dict, root: dict) -> dict:
    while "$ref" in schema:
        ref = schema["$ref"]
        if not ref.startswith("#/"):
            raise ValueError(f"only local $ref is supported, got {ref!r}")
        node = root
        for part in ref[2:].split("/"):
            node = node[part]
        schema = node
    return schema


def schema_problems(value, schema: dict = RECORD_SCHEMA, path: str = "", root=None) -> list[str]:
    """Every way ``value`` breaks ``schema``, one line each naming the field (``metrics.
    agent_returns[2]``) and what is valid; ``[]`` when it follows it."""
    root = schema if root is None else root
    schema = _resolve(schema, root)
    here = path or "the record"
    problems: list[str] = []
    kinds = schema.get("type")
    if kinds is not None:
        kinds = kinds if isinstance(kinds, list) else [kinds]
        if not any(_TYPES[k](value) for k in kinds):
            return [f"{here} is {_shown(value)}; expected {' or '.join(kinds)}"]
    if "const" in schema and value != schema["const"]:
        return [f"{here} is {_shown(value)}; expected {_shown(schema['const'])}"]
    if "enum" in schema and value not in schema["enum"]:
        return [
            f"{here} is {_shown(value)}; expected one of {', '.join(map(_shown, schema['enum']))}"
        ]
    if _TYPES["number"](value):
        if "minimum" in schema and value < schema["minimum"]:
            problems.append(f"{here} is {value!r}; expected a number >= {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            problems.append(f"{here} is {value!r}; expected a number <= {schema['maximum']}")
    if isinstance(value, str):
        if len(value) < schema.get("minLength", 0):
            problems.append(f"{here} is empty; expected a non-empty string")
        if "pattern" in schema and not re.search(schema["pattern"], value):
            problems.append(
                f"{here} is {_shown(value)}; expected text matching {schema['pattern']}"
            )
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0):
            problems.append(
                f"{here} has {len(value)} items; expected at least {schema['minItems']}"
            )
        if "items" in schema:
            for i, item in enumerate(value):
                problems += schema_problems(item, schema["items"], f"{path}[{i}]", root)
    if isinstance(value, dict):
        properties = schema.get("properties", {})
        for name in schema.get("required", []):
            if name not in value:
                problems.append(f"{here} lacks {name}")
        extra = schema.get("additionalProperties", True)
        for name, item in value.items():
            where = f"{path}.{name}" if path else name
            if name in properties:
                problems += schema_problems(item, properties[name], where, root)
            elif extra is False:
                problems.append(f"{here} has an unknown field {name!r}")
            elif isinstance(extra, dict):
                problems += schema_problems(item, extra, where, root)
    for part in schema.get("allOf", []):
        problems += schema_problems(value, part, path, root)
    if "if" in schema:
        branch = "then" if not schema_problems(value, schema["if"], path, root) else "else"
        if branch in schema:
            problems += schema_problems(value, schema[branch], path, root)
    return problems


def schema_text() -> str:
    """``docs/record-schema.json``'s text: :data:`RECORD_SCHEMA` as indented JSON."""
    return json.dumps(RECORD_SCHEMA, indent=2) + "\n"
