"""The shape of a study file, as a JSON Schema (checked with `jsonschema`, pinned in
pyproject.toml): every key's type, before anything is computed from it. What a schema
cannot say (a design's size, an expression's cost, a stop time that evaluates to inf,
case names that repeat, a plot's metrics that do not exist) is checked in study.py.

A TOML `true` is not a number here: jsonschema keeps booleans out of "number"."""

from __future__ import annotations

import jsonschema

NUMBER_OR_EXPRESSION = {"type": ["number", "string"]}
VALUE = {"type": ["number", "string", "boolean"]}  # a parameter value (typed by the FMU)
VALUES = {"type": "object", "additionalProperties": VALUE}
NAME = {"type": "string", "pattern": r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", "not": {"pattern": r"\.\."}}
PARAMETER = {"type": "object", "additionalProperties": False, "properties": {
    "values": {"type": "array", "minItems": 1, "items": VALUE},
    "from": NUMBER_OR_EXPRESSION, "to": NUMBER_OR_EXPRESSION,
    "count": {"type": "integer", "minimum": 1},
    "low": NUMBER_OR_EXPRESSION, "high": NUMBER_OR_EXPRESSION,
    "mean": NUMBER_OR_EXPRESSION, "std": NUMBER_OR_EXPRESSION}}
METRIC = {"type": "object", "properties": {
    "name": {"type": "string"}, "kind": {"type": "string"}, "variable": {"type": "string"},
    "unit": {"type": "string"}, "factor": NUMBER_OR_EXPRESSION,
    "window": {"type": "array", "minItems": 2, "maxItems": 2, "items": NUMBER_OR_EXPRESSION},
    "condition": {"type": "string"}, "counter": {"type": "string"},
    "after": {"type": "number", "exclusiveMinimum": 0},
    "count": {"type": "integer", "minimum": 1}, "expression": {"type": "string"}}}
PLOTS = ["", "slack-boundary", "stability-map", "monte-carlo"]
STUDY_FILE = {
    "type": "object",
    "properties": {
        "extends": {"type": "string"},
        "study": {"type": "object", "properties": {
            "name": NAME, "description": {"type": "string"},
            "scenario": {"type": "string"}, "stop_time": NUMBER_OR_EXPRESSION,
            "plot": {"enum": PLOTS}, "keep_raw": {"type": "boolean"}}},
        "cases": {"type": "array", "items": {"type": "object", "properties": {
            "name": {"type": "string"}, "scenario": {"type": "string"},
            "values": {"type": "object", "additionalProperties": NUMBER_OR_EXPRESSION},
            "fixed": VALUES}}},
        "fixed": VALUES,
        "design": {"type": "object", "properties": {
            "type": {"type": "string"}, "samples": {"type": "integer", "minimum": 1},
            "seed": {"type": "integer"},
            "parameters": {"type": "object", "additionalProperties": PARAMETER}}},
        "derived": {"type": "object", "additionalProperties": {"type": "string"}},
        "replicates": {"type": "object", "properties": {
            "count": {"type": "integer", "minimum": 1}, "seed": {"type": "integer"},
            "seed_parameters": {"type": "array", "items": {"type": "string"}}}},
        "metrics": {"type": "array", "items": METRIC},
        "plot": {"type": "object", "properties": {
            "requirement": {"type": "number", "exclusiveMinimum": 0},
            "metrics": {"type": "array", "items": {"type": "string"}}}},
    },
}
VALIDATOR = jsonschema.Draft202012Validator(STUDY_FILE)


def problems(table: dict) -> list[str]:
    """Each key whose value has the wrong shape, named by its path: `study.stop_time: ...`."""
    out = []
    for error in sorted(VALIDATOR.iter_errors(table), key=lambda e: list(map(str, e.path))):
        where = ".".join(str(p) for p in error.absolute_path) or "(the file)"
        message = error.message if len(error.message) < 120 else error.message[:117] + "..."
        out.append(f"{where}: {message}")
    return out
