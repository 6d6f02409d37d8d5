"""OpenIGTLink tracker client: base and tip TRANSFORM messages from PLUS Server (or our sim).

PLUS Server serves the lab's trakSTAR (or an NDI or optical tracker) as OpenIGTLink TRANSFORM
messages, one device name per transform (e.g. "BaseToTracker", "TipToTracker"), positions in
millimetres. This client keeps the latest pose of each configured device and `read()` returns
them, in metres, without blocking.

Why not `pyigtl.OpenIGTLinkClient`: we tried it (pyigtl 0.3.4). When the server goes away its
receive thread treats the socket's end-of-file as "no message yet", so it never reconnects and
spins a core at 100 % (measured: 0.94 s of CPU in 1 s after the server stopped, and no message
after the server came back). It also prints tracebacks from its thread. So the transport here is
ours (one background thread, socket timeouts, reconnect with back-off, clean stop), and the
*protocol* is pyigtl's: `MessageBase.parse_header`, `MessageBase.create_message` and
`TransformMessage.unpack` decode every message, and we check the header's CRC-64 with pyigtl's
CRC function.

Validity of a sample (each cause is named in `detail`):
- not connected, or a configured device never received → invalid;
- the older of the two poses older than `max_age_s` (local receive time) → invalid ("stale");
- a non-finite pose, or (OpenIGTLink v3 metadata) a status key whose value is not "OK" →
  invalid. By default PLUS only sends transforms that are valid, so a sensor that is out of
  range shows up as a stale device.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyigtl
from pyigtl.messages import CRC64, MessageBase

from drivers.tracker.base import Pose, TrackerSample

log = logging.getLogger(__name__)

HEADER_SIZE = MessageBase.IGTL_HEADER_SIZE  # 58 bytes
MAX_BODY_BYTES = 16 * 2**20  # anything larger is a corrupt stream, not a transform


@dataclass
class _Latest:
    pose: Pose
    received_s: float  # local monotonic
    source_time_s: float  # sender's Unix time stamp
    status_ok: bool
    status_detail: str


class IgtlTracker:
    """`Tracker` over OpenIGTLink. Thread-safe `read()`; `close()` stops the thread."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 18944,
        base_device: str = "BaseToTracker",
        tip_device: str = "TipToTracker",
        *,
        max_age_s: float = 0.1,
        position_scale: float = 1e-3,  # PLUS sends mm; poses are returned in m
        connect_timeout_s: float = 0.5,
        backoff_s: tuple[float, float] = (0.05, 1.0),
        now: Callable[[], float] = time.monotonic,
        start: bool = True,
    ) -> None:
        if base_device == tip_device:
            raise ValueError(f"base and tip device names must differ, both are {base_device!r}")
        self.host = host
        self.port = int(port)
        self.base_device = base_device
        self.tip_device = tip_device
        self.max_age_s = float(max_age_s)
        self.position_scale = float(position_scale)
        self.connect_timeout_s = connect_timeout_s
        self.backoff_s = backoff_s
        self._now = now
        self._lock = threading.Lock()
        self._latest: dict[str, _Latest] = {}
        self._connected = False
        self._state = "not started"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # statistics (written by the thread, read anywhere)
        self.connects = 0
        self.disconnects = 0
        self.messages = 0
        self.crc_errors = 0
        self.last_error = ""
        if start:
            self.start()

    # --- public ----------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="igtl-tracker", daemon=True)
        self._thread.start()

    @property
    def connected(self) -> bool:
        return self._connected

    def read(self) -> TrackerSample:
        now = self._now()
        with self._lock:
            connected = self._connected
            state = self._state
            base = self._latest.get(self.base_device)
            tip = self._latest.get(self.tip_device)
        base_pose = base.pose if base else None
        tip_pose = tip.pose if tip else None
        present = [x for x in (base, tip) if x is not None]
        oldest = min(present, key=lambda x: x.received_s) if present else None
        ts = oldest.received_s if oldest else math.nan
        age = now - ts if oldest else math.nan
        src = oldest.source_time_s if oldest else math.nan

        problems = []
        if not connected:
            problems.append(f"not connected to {self.host}:{self.port} ({state})")
        for name, item in ((self.base_device, base), (self.tip_device, tip)):
            if item is None:
                problems.append(f"no {name} received")
            elif not item.pose.finite:
                problems.append(f"{name} pose not finite")
            elif not item.status_ok:
                problems.append(f"{name} {item.status_detail}")
        if oldest is not None and age > self.max_age_s:
            problems.append(f"stale: {age * 1e3:.0f} ms old (max {self.max_age_s * 1e3:.0f} ms)")
        return TrackerSample(base=base_pose, tip=tip_pose, timestamp_s=ts, valid=not problems,
                             detail="; ".join(problems), age_s=age, source_time_s=src)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._connected = False

    def __enter__(self) -> IgtlTracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- thread ----------------------------------------------------------------------------

    def _set_state(self, connected: bool, state: str) -> None:
        with self._lock:
            self._connected = connected
            self._state = state

    def _run(self) -> None:
        delay = self.backoff_s[0]
        while not self._stop.is_set():
            try:
                sock = socket.create_connection((self.host, self.port),
                                                timeout=self.connect_timeout_s)
            except OSError as exc:
                self._set_state(False, f"connect failed: {exc}")
                self._stop.wait(delay)
                delay = min(2 * delay, self.backoff_s[1])
                continue
            delay = self.backoff_s[0]
            self.connects += 1
            self._set_state(True, "connected")
            try:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.settimeout(0.1)
                self._receive(sock)
                reason = "stopped"
            except (OSError, ValueError, struct.error, UnicodeDecodeError) as exc:
                reason = f"{type(exc).__name__}: {exc}"
            finally:
                sock.close()
            if not self._stop.is_set():
                self.disconnects += 1
                self.last_error = reason
                log.warning("tracker link %s:%d lost: %s", self.host, self.port, reason)
            self._set_state(False, f"disconnected: {reason}")

    def _receive(self, sock: socket.socket) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                raise ConnectionError("server closed the connection")
            buf += chunk
            while len(buf) >= HEADER_SIZE:
                header = bytes(buf[:HEADER_SIZE])
                fields = MessageBase.parse_header(header)
                size = int(fields["body_size"])
                if size > MAX_BODY_BYTES:
                    raise ValueError(f"message body of {size} bytes: corrupt stream")
                if len(buf) < HEADER_SIZE + size:
                    break
                body = bytes(buf[HEADER_SIZE:HEADER_SIZE + size])
                del buf[:HEADER_SIZE + size]
                self._handle(header, fields, body)

    def _handle(self, header: bytes, fields: dict, body: bytes) -> None:
        name = fields["device_name"]
        if name not in (self.base_device, self.tip_device):
            return
        if fields["message_type"] != "TRANSFORM":
            return
        (crc,) = struct.unpack(">Q", header[50:58])
        if crc != CRC64(body):
            self.crc_errors += 1
            return
        msg = MessageBase.create_message("TRANSFORM")
        assert isinstance(msg, pyigtl.TransformMessage)
        msg.unpack(fields, body)
        status_ok, status_detail = True, ""
        for key, value in msg.metadata.items():
            if key.lower().endswith("status") and str(value).upper() != "OK":
                status_ok, status_detail = False, f"{key}={value}"
        pose = Pose.from_matrix(np.asarray(msg.matrix, dtype=float), self.position_scale)
        item = _Latest(pose, self._now(), float(fields["timestamp"]), status_ok, status_detail)
        with self._lock:
            self._latest[name] = item
        self.messages += 1
