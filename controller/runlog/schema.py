"""Topic names and the JSON schemas of the run log, generated from the typed records.

Every channel is JSON (``message_encoding="json"``, schema ``encoding="jsonschema"``). The
payload of each topic is a dataclass of ``controller.runlog.records`` (``RECORD_OF_TOPIC``); the
schema written into every MCAP file is generated from it here (:func:`json_schema`), so the
schema, the writer and the reader cannot disagree. ``/tracker/base`` and ``/tracker/tip`` use
Foxglove's ``foxglove.FrameTransform`` (its 3-D panel draws them) and ``/log`` Foxglove's
``foxglove.Log`` (its Log panel lists the events, which stay on ``/events`` as well); the rest
are ours, and Foxglove's Plot panel plots any numeric field.

Every 50 Hz payload carries ``t_s`` (seconds of the cycle on the loop's schedule) and ``cycle``
(the cycle index, also the MCAP ``sequence``); the MCAP log time is the wall clock.
Non-finite floats are written as JSON ``null``. :func:`validate` checks a payload against a
generated schema (the subset of JSON Schema these schemas use; the tests run it on every
payload a run writes).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, Final, Literal, Union

from smactl.controller.runlog import records


class Topics:
    """Topic names (payloads: ``controller.runlog.records``)."""

    TRACKER_BASE: Final = "/tracker/base"  # records.FrameTransform
    TRACKER_TIP: Final = "/tracker/tip"  # records.FrameTransform
    TRACKER: Final = "/tracker"  # records.TrackerRecord
    ANGLE: Final = "/angle"  # records.AngleRecord
    TEMPERATURE: Final = "/temperature"  # records.TemperatureRecord
    CONTROL: Final = "/control"  # records.ControlRecord (+ the controller's diagnostics)
    MCU: Final = "/mcu"  # records.McuRecord
    TENDON_A: Final = "/tendon/a"  # records.TendonRecord (a tendon pair only)
    TENDON_B: Final = "/tendon/b"  # records.TendonRecord (a tendon pair only)
    TIMING: Final = "/timing"  # records.TimingRecord
    EVENTS: Final = "/events"  # records.EventRecord
    LOG: Final = "/log"  # records.LogRecord (foxglove.Log)

    ALL: Final = (
        TRACKER_BASE, TRACKER_TIP, TRACKER, ANGLE, TEMPERATURE, CONTROL, MCU, TENDON_A,
        TENDON_B, TIMING, EVENTS, LOG,
    )
    PAIR_ONLY: Final = (TENDON_A, TENDON_B)


#: Attachment names that make a log self-sufficient for replay.
CONFIG_ATTACHMENT: Final = "config.yaml"
MODEL_ATTACHMENT: Final = "hrnn_model.json"
MODEL_B_ATTACHMENT: Final = "hrnn_model_b.json"  # a tendon pair's tendon B

_DRAFT = "https://json-schema.org/draft/2020-12/schema"
_SCALAR = {float: "number", int: "integer", bool: "boolean", str: "string"}


def _type_schema(tp: Any) -> dict[str, Any]:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        if len(rest) != 1:
            return {"type": [_SCALAR[a] for a in rest] + (["null"] if len(rest) < len(args)
                                                          else [])}
        inner = _type_schema(rest[0])
        t = inner["type"]
        inner["type"] = (t if isinstance(t, list) else [t]) + (["null"] if "null" not in t
                                                                else [])
        return inner
    if origin is Literal:
        return {"type": _SCALAR[type(args[0])], "enum": list(args)}
    if dataclasses.is_dataclass(tp):
        return _object_schema(tp)  # type: ignore[arg-type]
    if tp is float:
        return {"type": ["number", "null"]}  # NaN is written as null
    if tp in _SCALAR:
        return {"type": _SCALAR[tp]}
    raise TypeError(f"no JSON schema for field type {tp!r}")


def _flattened(kind: str) -> dict[str, Any]:
    if kind == "diagnostics":
        from smactl.controller.core import registry

        props: dict[str, Any] = {}
        for d in registry.diagnostics_types():
            for f in dataclasses.fields(d):
                props.setdefault(f.name, {"type": ["number", "null"],
                                          "description": f"diagnostics of {d.__name__}"})
        return props
    return {}


def _object_schema(cls: type, title: str | None = None) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {}
    required: list[str] = []
    for f in dataclasses.fields(cls):
        if "flatten" in f.metadata:
            for k, v in _flattened(f.metadata["flatten"]).items():
                props.setdefault(k, v)
            continue
        s = _type_schema(hints[f.name])
        for key in ("minimum", "maximum", "enum"):
            if key in f.metadata:
                s[key] = f.metadata[key]
        doc = " ".join(x for x in (f.metadata.get("doc", ""),
                                   f"[{f.metadata['unit']}]" if "unit" in f.metadata else "")
                       if x)
        if doc:
            s["description"] = doc
        props[f.name] = s
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    out: dict[str, Any] = {"type": "object", "properties": props, "required": required}
    if title is not None:
        out = {"$schema": _DRAFT, "title": title, **out}
    return out


def json_schema(record_cls: type) -> dict[str, Any]:
    """The JSON schema of a record class (module docstring)."""
    return _object_schema(record_cls, record_cls.SCHEMA_NAME)  # type: ignore[attr-defined]


def _schemas() -> dict[str, tuple[str, dict[str, Any]]]:
    return {topic: (cls.SCHEMA_NAME, json_schema(cls))  # type: ignore[attr-defined]
            for topic, cls in records.RECORD_OF_TOPIC.items()}


#: topic -> (schema name, JSON schema), generated from the records
SCHEMAS: Final[dict[str, tuple[str, dict[str, Any]]]] = _schemas()


def validate(payload: Any, schema: Mapping[str, Any], where: str = "") -> list[str]:
    """Problems of ``payload`` against ``schema`` (``type``, ``properties``, ``required``,
    ``enum``, ``minimum``, ``maximum``: what the generated schemas use); [] if it conforms."""
    problems: list[str] = []
    types_ = schema.get("type")
    if types_ is not None:
        allowed = types_ if isinstance(types_, list) else [types_]
        if not any(_is(payload, t) for t in allowed):
            return [f"{where or '<root>'}: {payload!r} is not of type {allowed}"]
    if "enum" in schema and payload not in schema["enum"]:
        problems.append(f"{where}: {payload!r} not one of {schema['enum']}")
    if isinstance(payload, int | float) and not isinstance(payload, bool):
        if "minimum" in schema and payload < schema["minimum"]:
            problems.append(f"{where}: {payload} < minimum {schema['minimum']}")
        if "maximum" in schema and payload > schema["maximum"]:
            problems.append(f"{where}: {payload} > maximum {schema['maximum']}")
    if isinstance(payload, dict):
        for key in schema.get("required", []):
            if key not in payload:
                problems.append(f"{where}.{key}: required but missing")
        for key, sub in schema.get("properties", {}).items():
            if key in payload:
                problems += validate(payload[key], sub, f"{where}.{key}")
    return problems


def _is(v: Any, t: str) -> bool:
    if t == "null":
        return v is None
    if t == "boolean":
        return isinstance(v, bool)
    if t == "integer":
        return isinstance(v, int) and not isinstance(v, bool)
    if t == "number":
        return isinstance(v, int | float) and not isinstance(v, bool)
    if t == "string":
        return isinstance(v, str)
    if t == "object":
        return isinstance(v, dict)
    if t == "array":
        return isinstance(v, list)
    return False
