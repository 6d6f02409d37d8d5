"""Watching a run live in Foxglove: a WebSocket server publishing the run log's channels.

``live: {enabled: true}`` in the daemon's config (``controller.config.daemon_config.LiveConfig``)
starts a Foxglove WebSocket server (the ``foxglove-sdk`` package; protocol
``foxglove.sdk.v1``) at ``live.host:live.port`` (default 127.0.0.1:8765). That is the only
WebSocket subprotocol the SDK (0.30) accepts, and it has no option for another: a client that
offers only ``foxglove.websocket.v1`` (older Foxglove versions, clients written for the
deprecated ``foxglove-websocket`` package) is refused with HTTP 400. The SDK then logs
``Dropping client ADDR: handshake failed`` without the client's request (Python gets no hook into
the handshake), so the daemon adds to that line which subprotocol is accepted (`_HandshakeHint`).
Open Foxglove, "Open connection", ``ws://127.0.0.1:8765``, and import
``config/foxglove-layout.json`` (the plots of the paper's Figure 12, a 3-D panel with the beam,
a Log panel).

Channels: the run log's, with the same topics, JSON payloads and JSON schemas
(``controller.runlog.schema.SCHEMAS``): ``/angle``, ``/temperature``, ``/control`` (the
controller's terms u_eq, u_sw with the IISMC), ``/mcu`` (duty, link state), ``/timing``,
``/tracker``, ``/tracker/base`` and ``/tracker/tip`` (``foxglove.FrameTransform``), ``/events``
and ``/log`` (``foxglove.Log``), a tendon pair's ``/tendon/a`` and ``/tendon/b``; and one
channel the log does not have, ``/beam`` (``foxglove.SceneUpdate``, JSON): the
constant-curvature arc from the base sensor to the tip as a line strip in the tracker frame
(blue while armed, red in fault, grey while starting), bending to either side of the base
tangent by the angle's sign (a pair bends both ways).

What it costs the loop (the loop must not pay for a viewer):

- no client subscribed to anything: :meth:`LivePublisher.publish_cycle` reads one integer and
  returns (the SDK's listener keeps the count of subscriptions);
- a client subscribed: the loop appends a tuple of references to the cycle's (frozen) records
  to a bounded deque and returns: no lock, no wake-up of another thread
  (``benchmarks/bench_live.py``
  measured a ``queue.Queue`` hand-off, which wakes the consumer, at 30-170 µs of the loop's
  CPU on this loaded machine). A worker thread polls the deque every ``poll_s`` (5 ms), takes a
  cycle only ``handoff_delay_s`` (2 ms) after its hand-off, so that it encodes while the loop
  sleeps, turns it into JSON only for the channels that have a subscriber
  (``Channel.has_sinks``) and hands the bytes to the SDK, whose own threads send them. Between
  messages it yields the GIL (``time.sleep(0)``), so a loop that wakes meanwhile waits for one
  message's encoding at most, not for the whole cycle's;
- the worker behind by more than ``queue_cycles`` cycles: the newest cycle is dropped and
  counted (``dropped_cycles``; the daemon logs the count at the end). A slow *client* never
  blocks the worker: the SDK queues at most ``backlog_messages`` messages per client and drops
  the oldest beyond that (the SDK does not report those drops).

The tests (``tests/test_live.py``) connect a real WebSocket client; the cost is measured by
``python benchmarks/bench_live.py``, never asserted.

Decisions: a live server that cannot start (the port taken) does not stop the daemon: control
matters more than the view, so the error is logged (and as an event in the run log) and the run
goes on without it. Only the cycles' events are published (the start event happens before any
client can connect; the stop event would race the server's shutdown); every event is in the run
log. The server is read-only: it advertises no client publishing, parameters or services.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from smactl.controller.core.geometry import BeamConvention, arc_chord_length_m, matrix_to_quat_wxyz
from smactl.controller.runlog.mcaplog import encode_json
from smactl.controller.runlog.records import (
    LOG_LEVELS,
    EventRecord,
    FrameTransform,
    LogRecord,
    McuRecord,
    Quaternion,
    Time,
    TimingRecord,
    Vector3,
    to_payload,
)
from smactl.controller.runlog.schema import SCHEMAS, Topics
from smactl.controller.runtime.cycle import CycleRecord
from smactl.controller.runtime.cyclelog import records_of, tendon_records

log = logging.getLogger("smactl.live")

BEAM_TOPIC = "/beam"
TRACKER_FRAME = "tracker"
#: line-strip points of the drawn arc
ARC_POINTS = 21
#: Foxglove's LinePrimitive type enum: 0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST
LINE_STRIP = 0
#: RGBA of the beam by safety mode
MODE_COLOURS: Mapping[str, tuple[float, float, float, float]] = {
    "armed": (0.2, 0.5, 1.0, 1.0), "fault": (1.0, 0.2, 0.2, 1.0),
    "starting": (0.6, 0.6, 0.6, 1.0)}


# --- the beam as a 3-D arc (pure) ---------------------------------------------------------

def arc_points(angle_deg: float, length_m: float, base_position_m: Any, base_rotation: Any,
               tangent: Any, direction: Any, n: int = ARC_POINTS) -> np.ndarray:
    """``n`` points (n×3, tracker frame) of a constant-curvature arc of length ``length_m`` and
    bend ``angle_deg`` starting at the base, along the base sensor's ``tangent`` and bending
    towards its in-plane ``direction`` (both unit vectors in the base sensor's frame): the
    arc of ``controller.core.geometry`` at arc fractions s = 0..1,
    p(s) = p_base + R_base · (L/θ) (sin(θ s) t + (1 − cos(θ s)) d)."""
    t = np.asarray(tangent, dtype=float)
    d = np.asarray(direction, dtype=float)
    s = np.linspace(0.0, 1.0, n)[:, None]
    theta = math.radians(angle_deg)
    if abs(theta) < 1e-9:
        local = length_m * s * t
    else:
        r = length_m / theta
        local = r * (np.sin(theta * s) * t + (1.0 - np.cos(theta * s)) * d)
    R = np.asarray(base_rotation, dtype=float)
    return np.asarray(base_position_m, dtype=float) + local @ R.T


def beam_arc(rec: CycleRecord, convention: BeamConvention,
             n: int = ARC_POINTS) -> np.ndarray | None:
    """The arc of a cycle's measured angle (n×3, tracker frame), or None when the cycle gives
    none (no valid angle, no base pose, no known length).

    The bending direction: with a configured ``normal_axis``, d = n × t and the angle is signed;
    without one, the chord's (else the tip tangent's) component normal to t. The length: the
    configured ``length_m``, else the chord length over sinc(θ/2)."""
    a, base, tip = rec.angle, rec.sample.base, rec.sample.tip
    if not a.valid or base is None or base.rotation is None or not base.finite:
        return None
    R_b = np.asarray(base.rotation, dtype=float)
    t = convention.t
    chord = None
    if tip is not None and np.all(np.isfinite(tip.position_m)):
        chord = R_b.T @ (np.asarray(tip.position_m, dtype=float) - base.position_m)
    theta = math.radians(a.angle_deg)
    nv = convention.n
    if nv is not None:
        d = np.array([nv[1] * t[2] - nv[2] * t[1], nv[2] * t[0] - nv[0] * t[2],
                      nv[0] * t[1] - nv[1] * t[0]])  # n × t (np.cross: tens of µs for one pair)
    else:
        ref = chord
        if ref is None and tip is not None and tip.rotation is not None:
            ref = R_b.T @ (np.asarray(tip.rotation, dtype=float) @ convention.t_tip)
        d = None if ref is None else ref - float(ref @ t) * t
        if d is None or not np.all(np.isfinite(d)) or float(np.linalg.norm(d)) < 1e-9:
            if abs(theta) > 1e-6 or d is None:
                return None
            d = np.zeros(3)  # straight: no direction needed
        else:
            d = d / float(np.linalg.norm(d))
    length = convention.length_m
    if length is None:
        if chord is None:
            return None
        length = float(np.linalg.norm(chord)) / arc_chord_length_m(theta, 1.0)
    if not (math.isfinite(length) and length > 0):
        return None
    return arc_points(a.angle_deg, length, base.position_m, R_b, t, d, n)


def scene_update(points: np.ndarray, stamp_ns: int, mode: str) -> dict[str, Any]:
    """The ``foxglove.SceneUpdate`` payload (JSON) of one line strip through ``points``."""
    r, g, b, alpha = MODE_COLOURS.get(mode, MODE_COLOURS["starting"])
    ts = {"sec": stamp_ns // 1_000_000_000, "nsec": stamp_ns % 1_000_000_000}
    return {
        "deletions": [],
        "entities": [{
            "timestamp": ts, "frame_id": TRACKER_FRAME, "id": "beam",
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "triangles": [],
            "texts": [], "models": [],
            "lines": [{
                "type": LINE_STRIP,
                "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                "thickness": 3.0, "scale_invisible": True,
                "points": [{"x": x, "y": y, "z": z} for x, y, z in points.tolist()],
                "color": {"r": r, "g": g, "b": b, "a": alpha},
                "colors": [], "indices": [],
            }],
        }],
    }


def _obj(props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {"type": "object", "properties": props, "required": required or list(props)}


_NUM = {"type": "number"}
_TIME = _obj({"sec": {"type": "integer", "minimum": 0},
              "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_XYZ = _obj({"x": _NUM, "y": _NUM, "z": _NUM})
_ARRAY = {"type": "array"}

#: the JSON schema of ``foxglove.SceneUpdate`` as far as ``/beam`` uses it (Foxglove knows the
#: type by its name; the other primitive lists are always empty arrays)
SCENE_UPDATE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "foxglove.SceneUpdate",
    **_obj({
        "deletions": _ARRAY,
        "entities": {"type": "array", "items": _obj({
            "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
            "lifetime": _TIME, "frame_locked": {"type": "boolean"}, "metadata": _ARRAY,
            "arrows": _ARRAY, "cubes": _ARRAY, "spheres": _ARRAY, "cylinders": _ARRAY,
            "triangles": _ARRAY, "texts": _ARRAY, "models": _ARRAY,
            "lines": {"type": "array", "items": _obj({
                "type": {"type": "integer", "enum": [0, 1, 2],
                         "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
                "pose": _obj({"position": _XYZ,
                              "orientation": _obj({"x": _NUM, "y": _NUM, "z": _NUM,
                                                   "w": _NUM})}),
                "thickness": _NUM, "scale_invisible": {"type": "boolean"},
                "points": {"type": "array", "items": _XYZ},
                "color": _obj({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}),
                "colors": _ARRAY, "indices": _ARRAY,
            })},
        })},
    }),
}

#: topic -> (schema name, JSON schema) of every live channel
LIVE_SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    **SCHEMAS, BEAM_TOPIC: ("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA)}


# --- a cycle's messages ----------------------------------------------------------------------

@dataclass(frozen=True)
class CycleItem:
    """What the loop hands over: references to frozen records, nothing encoded yet."""

    rec: CycleRecord
    mcu: McuRecord | None
    timing: TimingRecord | None
    wall_ns: int
    true_c: float | None = None


def _frame(stamp_ns: int, child: str, pose: Any) -> FrameTransform:
    w, x, y, z = matrix_to_quat_wxyz(pose.rotation).tolist()
    px, py, pz = np.asarray(pose.position_m, dtype=float).tolist()
    return FrameTransform(Time.from_ns(stamp_ns), TRACKER_FRAME, child, Vector3(px, py, pz),
                          Quaternion(x, y, z, w))


def cycle_messages(item: CycleItem, convention: BeamConvention,
                   wanted: Callable[[str], bool]) -> Iterator[tuple[str, Any]]:
    """(topic, JSON-able payload) of a cycle, only for the topics ``wanted`` says yes to (the
    others are not even built): the log's channels as ``controller.runtime.cyclelog`` writes
    them, then ``/beam``."""
    rec, t_ns = item.rec, item.wall_ns
    for topic, child, pose in ((Topics.TRACKER_BASE, "base", rec.sample.base),
                               (Topics.TRACKER_TIP, "tip", rec.sample.tip)):
        if (wanted(topic) and pose is not None and pose.rotation is not None
                and pose.finite):
            yield topic, to_payload(_frame(t_ns, child, pose))
    mcu = item.mcu
    applied = None if mcu is None else (mcu.applied_duty, mcu.applied_duty_b)
    for topic, r in records_of(rec, item.true_c) + tendon_records(rec, item.true_c, applied):
        if wanted(topic):
            yield topic, to_payload(r)
    if item.mcu is not None and wanted(Topics.MCU):
        yield Topics.MCU, to_payload(item.mcu)
    if item.timing is not None and wanted(Topics.TIMING):
        yield Topics.TIMING, to_payload(item.timing)
    for e in rec.events:
        if wanted(Topics.EVENTS):
            yield Topics.EVENTS, to_payload(EventRecord(e.level, e.cause, e.message, rec.t_s,
                                                        rec.cycle))
        if wanted(Topics.LOG):
            yield Topics.LOG, to_payload(LogRecord(
                Time.from_ns(t_ns), LOG_LEVELS.get(e.level, 2), f"{e.cause}: {e.message}",
                name=f"smactl.{e.cause}"))
    if wanted(BEAM_TOPIC):
        pts = beam_arc(rec, convention)
        if pts is not None:
            yield BEAM_TOPIC, scene_update(pts, t_ns, rec.mode.value)


# --- the server ------------------------------------------------------------------------------

class _Listener:
    """The SDK's server listener: counts subscriptions (called on the SDK's threads)."""

    def __init__(self) -> None:
        self.subscriptions = 0
        self._lock = threading.Lock()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self.subscriptions += 1

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self.subscriptions = max(0, self.subscriptions - 1)


class LiveError(RuntimeError):
    """The live server could not start (message for a person)."""


SUBPROTOCOL = "foxglove.sdk.v1"  # the only WebSocket subprotocol foxglove-sdk 0.30 accepts
SDK_SERVER_LOGGER = "foxglove.websocket.server"  # where the SDK logs a refused client
HANDSHAKE_HINT = (f"the live view speaks only the {SUBPROTOCOL} WebSocket subprotocol; a client "
                  "offering another one (foxglove.websocket.v1: older Foxglove versions, "
                  "clients of the foxglove-websocket package) or none (not a WebSocket client) "
                  "gets HTTP 400: use a current Foxglove")


class _HandshakeHint(logging.Filter):
    """Says why a client was refused. The SDK logs only ``Dropping client ADDR: handshake
    failed`` and gives Python no hook into the handshake, so what the client asked for cannot be
    logged; the hint names the one subprotocol that is accepted instead."""

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        if msg.endswith("handshake failed") and HANDSHAKE_HINT not in msg:
            record.msg, record.args = f"{msg} ({HANDSHAKE_HINT})", ()
        return True


def _install_handshake_hint() -> None:
    sdk_log = logging.getLogger(SDK_SERVER_LOGGER)
    if not any(isinstance(f, _HandshakeHint) for f in sdk_log.filters):
        sdk_log.addFilter(_HandshakeHint())


class LivePublisher:
    """The Foxglove WebSocket server and its worker (module docstring). ``channels`` (topic ->
    (schema name, JSON schema)) replaces the run log's channels (``smactl sim``'s plant)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        *,
        convention: BeamConvention | None = None,
        name: str = "smactl",
        channels: Mapping[str, tuple[str, dict[str, Any]]] | None = None,
        queue_cycles: int = 50,
        handoff_delay_s: float = 0.002,
        poll_s: float = 0.005,
        backlog_messages: int = 1024,
    ) -> None:
        import foxglove  # here: a daemon without live never loads the SDK

        _install_handshake_hint()

        self.convention = convention or BeamConvention()
        self.handoff_delay_s = handoff_delay_s
        self.poll_s = poll_s
        self.dropped_cycles = 0
        self.published_cycles = 0
        self.messages_sent = 0
        self.encode_errors = 0
        self._listener = _Listener()
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        for topic, (_name, schema) in (LIVE_SCHEMAS if channels is None else channels).items():
            self._channels[topic] = foxglove.Channel(topic, schema=schema,
                                                     context=self._context).base
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context,
                server_listener=self._listener, message_backlog_size=backlog_messages)
        except Exception as exc:  # the SDK raises a RuntimeError naming the OS error
            for ch in self._channels.values():
                with contextlib.suppress(Exception):
                    ch.close()
            raise LiveError(f"cannot serve Foxglove on {host}:{port}: {exc}") from None
        self.host, self.port = host, int(self._server.port)
        # appended by the loop: (monotonic_ns, rec, mcu, timing, wall_ns, true_c) of a cycle, or
        # (monotonic_ns, topic, payload, wall_ns) of one message
        self._pending: deque[tuple[Any, ...]] = deque()
        self._max_pending = queue_cycles
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="smactl-live", daemon=True)
        self._thread.start()

    # --- the loop's side (cheap) ---------------------------------------------------------

    @property
    def subscribed(self) -> bool:
        """Some client is subscribed to some channel."""
        return self._listener.subscriptions > 0

    def publish_cycle(self, rec: CycleRecord, mcu: McuRecord | None = None,
                      timing: TimingRecord | None = None, *, wall_ns: int,
                      true_c: float | None = None) -> None:
        """Hand a cycle over (module docstring: nothing at all without a subscriber)."""
        if self._listener.subscriptions > 0:
            if len(self._pending) >= self._max_pending:
                self.dropped_cycles += 1
            else:  # deque.append is atomic: the worker pops from the other end
                self._pending.append((time.monotonic_ns(), rec, mcu, timing, wall_ns, true_c))

    def publish(self, topic: str, payload: Mapping[str, Any], *, wall_ns: int) -> None:
        """Hand one JSON payload over for ``topic`` (``smactl sim``'s own ``channels``)."""
        if self._listener.subscriptions > 0:
            if len(self._pending) >= self._max_pending:
                self.dropped_cycles += 1
            else:
                self._pending.append((time.monotonic_ns(), topic, payload, wall_ns))

    # --- the worker --------------------------------------------------------------------

    def _wanted(self, topic: str) -> bool:
        ch = self._channels.get(topic)
        return ch is not None and ch.has_sinks()

    def _send(self, topic: str, payload: Mapping[str, Any], wall_ns: int) -> None:
        self._channels[topic].log(encode_json(payload), wall_ns)
        self.messages_sent += 1
        time.sleep(0)  # yield the GIL between messages (module docstring)

    def _run(self) -> None:
        delay_ns = int(self.handoff_delay_s * 1e9)
        while not self._stop.is_set():
            if not self._pending:
                time.sleep(self.poll_s)
                continue
            wait_ns = self._pending[0][0] + delay_ns - time.monotonic_ns()
            if wait_ns > 0:
                time.sleep(wait_ns / 1e9)
            item = self._pending.popleft()
            try:
                if len(item) == 6:
                    cyc = CycleItem(*item[1:])
                    for topic, payload in cycle_messages(cyc, self.convention, self._wanted):
                        self._send(topic, payload, cyc.wall_ns)
                    self.published_cycles += 1
                else:
                    _, topic, payload, wall_ns = item
                    if self._wanted(topic):
                        self._send(topic, payload, wall_ns)
            except Exception:  # a bad payload must not end the view (nor the loop)
                self.encode_errors += 1
                if self.encode_errors == 1:
                    log.exception("live: a message could not be published")

    def stats(self) -> dict[str, int]:
        return {"live_published_cycles": self.published_cycles,
                "live_dropped_cycles": self.dropped_cycles,
                "live_messages_sent": self.messages_sent,
                "live_encode_errors": self.encode_errors}

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the worker and the server (idempotent, never raises)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()  # what is still pending is not sent any more
        self._thread.join(timeout_s)
        with contextlib.suppress(Exception):
            self._server.stop()
        for ch in self._channels.values():
            with contextlib.suppress(Exception):
                ch.close()


def start_live(cfg: Any, convention: BeamConvention, *, name: str = "smactl run",
               event: Callable[[str, str, str], None] | None = None) -> LivePublisher | None:
    """The daemon's live publisher for a ``LiveConfig``, or None (off, or it could not start:
    logged, and reported through ``event(level, cause, message)``; module docstring)."""
    if not cfg.enabled:
        return None
    try:
        live = LivePublisher(cfg.host, cfg.port, convention=convention, name=name)
    except LiveError as exc:
        log.error("%s; running without the live view", exc)
        if event is not None:
            event("error", "live_unavailable", f"{exc}; running without the live view")
        return None
    if cfg.host not in ("127.0.0.1", "localhost", "::1"):
        log.warning("live: serving the run's telemetry (read-only) to the network on %s:%d",
                    cfg.host, live.port)
    log.info("live: Foxglove WebSocket on ws://%s:%d", cfg.host, live.port)
    if event is not None:
        event("info", "live", f"Foxglove WebSocket on ws://{cfg.host}:{live.port}")
    return live
