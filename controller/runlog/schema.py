"""Topic names and JSON schemas of the run log (one place for what the daemon writes).

Every channel is JSON (`message_encoding="json"`, `schema encoding="jsonschema"`). The tracker
poses use Foxglove's own `foxglove.FrameTransform` name and structure so Foxglove's 3-D panel
draws them; the rest are ours and Foxglove's Plot panel plots any numeric field.

Every 50 Hz payload also carries `t_s` (monotonic seconds of the cycle) and `cycle` (the cycle
index, also the MCAP `sequence`); the MCAP log time is the wall clock.
Non-finite floats are written as JSON `null` (JSON has no NaN).
"""

from __future__ import annotations

from typing import Any, Final


class Topics:
    """Topic names and the payload fields the daemon logs on them."""

    TRACKER_BASE: Final = "/tracker/base"  # foxglove.FrameTransform
    TRACKER_TIP: Final = "/tracker/tip"  # foxglove.FrameTransform
    TRACKER: Final = "/tracker"  # {valid, age_ms, detail, method, disagreement_deg, ...}
    ANGLE: Final = "/angle"  # {measured_deg, reference_deg, valid}
    TEMPERATURE: Final = "/temperature"  # {observed_c, reference_c, true_c (sim only)}
    CONTROL: Final = "/control"  # {u_eq, u_sw, s, u, volts, duty, controller}
    MCU: Final = "/mcu"  # {applied_duty, armed, fault, uptime_ms, rtt_ms, link_state, ...}
    TIMING: Final = "/timing"  # {cycle, lateness_ms, read_ms, control_ms, write_ms, log_ms, ...}
    EVENTS: Final = "/events"  # {level, cause, message}

    ALL: Final = (
        TRACKER_BASE, TRACKER_TIP, TRACKER, ANGLE, TEMPERATURE, CONTROL, MCU, TIMING, EVENTS,
    )


#: Attachment names that make a log self-sufficient for replay.
CONFIG_ATTACHMENT: Final = "config.yaml"
MODEL_ATTACHMENT: Final = "hrnn_model.json"

NUM: Final[dict[str, Any]] = {"type": ["number", "null"]}
INT: Final[dict[str, Any]] = {"type": "integer"}
BOOL: Final[dict[str, Any]] = {"type": "boolean"}
STR: Final[dict[str, Any]] = {"type": "string"}

_CYCLE = {"t_s": NUM, "cycle": INT}


def _object(title: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": required,
    }


def _vec(*names: str) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": {n: {"type": "number"} for n in names},
        "required": list(names),
    }


FRAME_TRANSFORM_SCHEMA: Final = _object(
    "foxglove.FrameTransform",
    {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
            "required": ["sec", "nsec"],
        },
        "parent_frame_id": STR,
        "child_frame_id": STR,
        "translation": _vec("x", "y", "z"),
        "rotation": _vec("x", "y", "z", "w"),
    },
    ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
)

#: topic -> (schema name, JSON schema)
SCHEMAS: Final[dict[str, tuple[str, dict[str, Any]]]] = {
    Topics.TRACKER_BASE: ("foxglove.FrameTransform", FRAME_TRANSFORM_SCHEMA),
    Topics.TRACKER_TIP: ("foxglove.FrameTransform", FRAME_TRANSFORM_SCHEMA),
    Topics.TRACKER: ("smactl.Tracker", _object("smactl.Tracker", {
        **_CYCLE, "valid": BOOL, "age_ms": NUM, "detail": STR, "method": STR,
        "chord_angle_deg": NUM, "tangent_angle_deg": NUM, "disagreement_deg": NUM,
    }, ["valid"])),
    Topics.ANGLE: ("smactl.Angle", _object("smactl.Angle", {
        **_CYCLE, "measured_deg": NUM, "reference_deg": NUM, "valid": BOOL,
    }, ["measured_deg", "reference_deg", "valid"])),
    Topics.TEMPERATURE: ("smactl.Temperature", _object("smactl.Temperature", {
        **_CYCLE, "observed_c": NUM, "reference_c": NUM, "true_c": NUM,
    }, ["observed_c", "reference_c"])),
    Topics.CONTROL: ("smactl.Control", _object("smactl.Control", {
        **_CYCLE, "u_eq": NUM, "u_sw": NUM, "s": NUM, "u": NUM, "volts": NUM, "duty": NUM,
        "controller": STR,
    }, ["volts", "duty"])),
    Topics.MCU: ("smactl.Mcu", _object("smactl.Mcu", {
        **_CYCLE, "applied_duty": NUM, "armed": BOOL, "fault": {"type": ["integer", "string"]},
        "uptime_ms": NUM, "rtt_ms": NUM, "link_state": STR, "crc_errors": INT, "misses": INT,
    }, ["applied_duty"])),
    Topics.TIMING: ("smactl.Timing", _object("smactl.Timing", {
        **_CYCLE, "lateness_ms": NUM, "read_ms": NUM, "control_ms": NUM, "write_ms": NUM,
        "log_ms": NUM, "overruns": INT,
    }, ["cycle", "lateness_ms"])),
    Topics.EVENTS: ("smactl.Event", _object("smactl.Event", {
        **_CYCLE, "level": {"type": "string", "enum": ["debug", "info", "warning", "error"]},
        "cause": STR, "message": STR,
    }, ["level", "cause", "message"])),
}
