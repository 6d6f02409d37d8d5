"""The run log's channel payloads as typed records: one frozen dataclass per MCAP channel.

These dataclasses are the one source of truth for what a channel carries: the JSON schemas
written into every MCAP file are generated from them (``controller.runlog.schema``), the writer
(``controller.runtime.cyclelog``) builds them from a cycle, and the reader
(``controller.runlog.reader``) turns payloads back into them. Field names and the JSON layout are
those the daemon has always written, so older logs and the test fixtures read the same.

Conventions: a ``float`` field may be NaN, written as JSON ``null`` (JSON has no NaN); a field
without a default is required in the schema; every 50 Hz payload carries ``t_s`` (seconds on
the loop's schedule) and ``cycle`` (the cycle index, also the MCAP ``sequence``). A field whose
metadata has ``flatten`` is a mapping merged into the payload's top level: ``/control`` carries
the diagnostics of whichever controller runs (their fields are in the schema, from the
controller registry), ``/events`` carries free extra fields.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

NAN = math.nan

#: Foxglove's ``foxglove.Log`` level enum
LOG_LEVELS: Mapping[str, int] = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


@dataclass(frozen=True)
class Time:
    sec: int = field(metadata={"minimum": 0})
    nsec: int = field(metadata={"minimum": 0, "maximum": 999_999_999})

    @classmethod
    def from_ns(cls, t_ns: int) -> Time:
        return cls(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


@dataclass(frozen=True)
class Vector3:
    x: float
    y: float
    z: float


@dataclass(frozen=True)
class Quaternion:
    x: float
    y: float
    z: float
    w: float


@dataclass(frozen=True)
class FrameTransform:
    """``/tracker/base``, ``/tracker/tip``: Foxglove's own type, so its 3-D panel draws them."""

    SCHEMA_NAME: ClassVar[str] = "foxglove.FrameTransform"
    timestamp: Time
    parent_frame_id: str
    child_frame_id: str
    translation: Vector3
    rotation: Quaternion


@dataclass(frozen=True)
class TrackerRecord:
    """``/tracker``: the tracker sample and the geometry's view of it."""

    SCHEMA_NAME: ClassVar[str] = "smactl.Tracker"
    valid: bool
    t_s: float = NAN
    cycle: int = 0
    age_ms: float = field(default=NAN, metadata={"unit": "ms"})
    detail: str = ""
    method: str = field(default="none", metadata={"doc": "tangents | chord | none"})
    chord_angle_deg: float = NAN
    tangent_angle_deg: float = NAN
    disagreement_deg: float = NAN
    base_source_time_s: float = field(default=NAN, metadata={
        "unit": "s", "doc": "the sender's time stamp of the base pose used (Unix seconds)"})
    tip_source_time_s: float = field(default=NAN, metadata={
        "unit": "s", "doc": "the sender's time stamp of the tip pose used (Unix seconds)"})
    pair_skew_ms: float = field(default=NAN, metadata={
        "unit": "ms", "doc": "base/tip time stamp difference of the pair used"})


@dataclass(frozen=True)
class AngleRecord:
    """``/angle``: measured, reference, and what the controller got (``used_deg``)."""

    SCHEMA_NAME: ClassVar[str] = "smactl.Angle"
    measured_deg: float
    reference_deg: float
    valid: bool
    t_s: float = NAN
    cycle: int = 0
    used_deg: float = field(default=NAN, metadata={
        "doc": "the angle the controller was stepped with (held by the safety filter when the "
               "sample was bad); null when the controller did not run"})
    held: bool = field(default=False, metadata={"doc": "the last good angle was held"})


@dataclass(frozen=True)
class TemperatureRecord:
    SCHEMA_NAME: ClassVar[str] = "smactl.Temperature"
    observed_c: float
    reference_c: float
    t_s: float = NAN
    cycle: int = 0
    true_c: float | None = field(default=None, metadata={"doc": "the plant's (simulation)"})


@dataclass(frozen=True)
class ControlRecord:
    """``/control``: the controller's request, the safety verdict, the duty, diagnostics."""

    SCHEMA_NAME: ClassVar[str] = "smactl.Control"
    volts: float = field(metadata={"doc": "allowed by the safety supervisor", "unit": "V"})
    duty: float = field(metadata={"doc": "V²/Vs², 0..1"})
    t_s: float = NAN
    cycle: int = 0
    requested_volts: float = field(default=NAN, metadata={"doc": "the controller's output"})
    controller: str = ""
    safety: str = field(default="", metadata={"doc": "starting | armed | fault"})
    dt_s: float = field(default=NAN, metadata={"doc": "the step's dt", "unit": "s"})
    rearm_request: bool = field(default=False, metadata={"doc": "a manual re-arm request"})
    diagnostics: Mapping[str, float] = field(default_factory=dict,
                                             metadata={"flatten": "diagnostics"})


@dataclass(frozen=True)
class TendonRecord:
    """``/tendon/a``, ``/tendon/b``: one tendon of an antagonistic pair (written for a pair
    only; ``/control`` and ``/temperature`` then carry tendon A's values as channel A)."""

    SCHEMA_NAME: ClassVar[str] = "smactl.Tendon"
    volts: float = field(metadata={"doc": "allowed by the safety supervisor", "unit": "V"})
    duty: float = field(metadata={"doc": "V²/Vs², 0..1, commanded on this tendon's channel"})
    t_s: float = NAN
    cycle: int = 0
    requested_volts: float = field(default=NAN, metadata={"doc": "the controller's output",
                                                          "unit": "V"})
    applied_duty: float = field(default=NAN, metadata={
        "doc": "the MCU's reply: the duty its channel applies"})
    temp_obs_c: float = field(default=NAN, metadata={"doc": "observed (eq 15)", "unit": "C"})
    temp_ref_c: float = field(default=NAN, metadata={"doc": "reference", "unit": "C"})
    true_c: float | None = field(default=None, metadata={"doc": "the plant's (simulation)"})


@dataclass(frozen=True)
class McuRecord:
    SCHEMA_NAME: ClassVar[str] = "smactl.Mcu"
    applied_duty: float
    t_s: float = NAN
    cycle: int = 0
    armed: bool = False
    fault: str = "NONE"
    uptime_ms: float = NAN
    rtt_ms: float = NAN
    link_state: str = ""
    crc_errors: int = 0
    misses: int = 0
    fresh: bool = False
    ok: bool = False
    error: str = ""
    final: bool = field(default=False, metadata={"doc": "the shutdown's zero-duty command"})
    applied_duty_b: float = field(default=NAN, metadata={
        "doc": "channel B's applied duty (a tendon pair; null with one tendon)"})


@dataclass(frozen=True)
class TimingRecord:
    SCHEMA_NAME: ClassVar[str] = "smactl.Timing"
    cycle: int
    lateness_ms: float
    t_s: float = NAN
    read_ms: float = NAN
    control_ms: float = NAN
    write_ms: float = NAN
    log_ms: float = field(default=NAN, metadata={"doc": "the previous cycle's log time"})
    overruns: int = 0
    cpu_ms: float = field(default=NAN, metadata={
        "doc": "the previous cycle's CPU time in the loop thread (time.thread_time), wake-up "
               "to the end of its log hand-off: read + control + write + log without the waits "
               "(MCU reply, GIL, preemption)"})


@dataclass(frozen=True)
class EventRecord:
    SCHEMA_NAME: ClassVar[str] = "smactl.Event"
    level: Literal["debug", "info", "warning", "error"]
    cause: str
    message: str
    t_s: float | None = None
    cycle: int | None = None
    extra: Mapping[str, Any] = field(default_factory=dict, metadata={"flatten": "extra"})


@dataclass(frozen=True)
class LogRecord:
    """``/log``: the events again as Foxglove's ``foxglove.Log`` (its Log panel shows them)."""

    SCHEMA_NAME: ClassVar[str] = "foxglove.Log"
    timestamp: Time
    level: int = field(metadata={"enum": [1, 2, 3, 4, 5],
                                 "doc": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"})
    message: str
    name: str = "smactl"
    file: str = ""
    line: int = 0


# --- payloads ----------------------------------------------------------------------------

_PLAN: dict[type, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {}


def _plan(cls: type) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """(plain fields, nested-dataclass fields, flattened fields) of a record class, cached."""
    plan = _PLAN.get(cls)
    if plan is None:
        plain, nested, flat = [], [], []
        for f in dataclasses.fields(cls):
            if "flatten" in f.metadata:
                flat.append(f.name)
            elif f.name in ("timestamp", "translation", "rotation"):
                nested.append(f.name)
            else:
                plain.append(f.name)
        plan = _PLAN[cls] = (tuple(plain), tuple(nested), tuple(flat))
    return plan


def to_payload(record: Any) -> dict[str, Any]:
    """The JSON-able dict of a record (flattened mappings merged at the top level)."""
    plain, nested, flat = _plan(type(record))
    out = {name: getattr(record, name) for name in plain}
    for name in nested:
        out[name] = to_payload(getattr(record, name))
    for name in flat:
        for k, v in getattr(record, name).items():
            out.setdefault(k, v)
    return out


def from_payload(cls: type, payload: Mapping[str, Any]) -> Any:
    """A record from a logged payload: JSON null → NaN for float fields, missing → default;
    keys that are not fields go to the flattened mapping (if the record has one)."""
    import typing

    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    flat_name = None
    names = set()
    for f in dataclasses.fields(cls):
        names.add(f.name)
        if "flatten" in f.metadata:
            flat_name = f.name
            continue
        if f.name not in payload:
            continue
        v = payload[f.name]
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp) and isinstance(v, Mapping):
            v = from_payload(tp, v)  # type: ignore[arg-type]
        elif tp is float:
            v = NAN if v is None else float(v)
        kwargs[f.name] = v
    if flat_name is not None:
        kwargs[flat_name] = {k: v for k, v in payload.items() if k not in names}
    return cls(**kwargs)


#: topic -> record class (topic names: controller.runlog.schema.Topics)
RECORD_OF_TOPIC: dict[str, type] = {
    "/tracker/base": FrameTransform,
    "/tracker/tip": FrameTransform,
    "/tracker": TrackerRecord,
    "/angle": AngleRecord,
    "/temperature": TemperatureRecord,
    "/control": ControlRecord,
    "/mcu": McuRecord,
    "/tendon/a": TendonRecord,
    "/tendon/b": TendonRecord,
    "/timing": TimingRecord,
    "/events": EventRecord,
    "/log": LogRecord,
}
