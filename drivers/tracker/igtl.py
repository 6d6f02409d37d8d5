"""OpenIGTLink tracker client: base and tip TRANSFORM messages from PLUS Server (or our sim).

PLUS Server serves the lab's trakSTAR (or an NDI or optical tracker) as OpenIGTLink TRANSFORM
messages, one device name per transform (e.g. "BaseToTracker", "TipToTracker"), positions in
millimetres. This client keeps the recent poses of each configured device and `read()` returns
the freshest base/tip pair, in metres, without blocking.

Why not `pyigtl.OpenIGTLinkClient`: we tried it (pyigtl 0.3.4). When the server goes away its
receive thread treats the socket's end-of-file as "no message yet", so it never reconnects and
spins a core at 100 % (measured: 0.94 s of CPU in 1 s after the server stopped, and no message
after the server came back). It also prints tracebacks from its thread. Its decoder is not
used either (see `drivers.tracker.igtl_wire`: a non-UTF-8 device name or ISO-8859-1 metadata
made it raise). The transport here is ours (one background thread, socket timeouts, reconnect
with back-off, clean stop) and so is the parser; the CRC-64 is pyigtl's.

What arrives, and what happens to it:
- a TRANSFORM of a configured device: CRC checked (mismatch: counted in `crc_errors`,
  skipped), metadata decoded per its declared encoding, pose kept. Metadata that cannot be
  decoded (a value not in its declared encoding, e.g. `Comment=Café` declared US-ASCII, or an
  unknown MIBenum) does not drop the pose: it is decoded with replacement characters, counted
  in `metadata_errors` and logged (the first time, then at most every 5 s with the count); a
  `...Status` value that cannot be decoded is not "OK", so that sample is invalid;
- while a sample is invalid, its `detail` also says how many messages of ours were rejected
  since the last good one and why (1 s of bad CRCs reads "stale: ...; 50 message(s) of ours
  rejected since the last good one (last: CRC mismatch)"); `error_counts()` gives the totals,
  which the daemon reports as `tracker_errors` events;
- anything else (other types, other devices, whatever their names' encoding): skipped by
  length without decoding; its body is read and discarded in chunks, never buffered whole, so
  a 100 MB IMAGE on the same connection costs no memory (`ignored`);
- a message of ours that cannot be decoded (bad metadata encoding, wrong content size): that
  message is skipped, counted in `malformed`, the cause kept in `last_malformed` and logged
  (at most every 5 s, with the count);
- a header that cannot be one (unknown version, non-ASCII type, a body over
  `max_body_bytes`), or any unexpected exception while decoding: the stream cannot be trusted,
  so the link is dropped and re-opened; `decode_errors` and `disconnects` count it,
  `last_error` and the state ("disconnected: decode error: ...") name the cause, the log gets
  one warning line.
The receive thread catches everything; if it ever ended anyway, `read()` says so.

Pairing (each device's pose has the sender's time stamp): `read()` pairs a base and a tip pose
whose sender time stamps differ by at most `max_pair_skew_s`, choosing among the last
`HISTORY` poses of each the pair whose older pose is newest (ties: the smaller skew). PLUS
stamps all transforms of one tracker frame alike, so while frame k's tip is still on the wire
the pair is frame k-1's base and tip, never k's base with k-1's tip. No pair within the bound:
the newest poses, invalid, the skew named in `detail`. A sender that leaves the time stamp 0
("none") is paired by local receive time instead.

Validity of a sample (each cause is named in `detail`):
- not connected, or a configured device never received → invalid;
- no base/tip pair within `max_pair_skew_s` → invalid ("skew");
- the older of the two poses older than `max_age_s` (local receive time) → invalid ("stale");
- a non-finite pose, or (OpenIGTLink v2/v3 metadata) a key ending in "status" whose value is
  not "OK" → invalid. By default PLUS only sends transforms that are valid, so a sensor that is
  out of range shows up as a stale device.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from smactl.drivers.tracker import igtl_wire as wire
from smactl.drivers.tracker.base import Pose, TrackerSample

if TYPE_CHECKING:
    from smactl.drivers.tracker.config import TrackerConfig

log = logging.getLogger(__name__)

HEADER_SIZE = wire.HEADER_SIZE  # 58 bytes
#: a TRANSFORM of ours larger than this is skipped (48 bytes of content + metadata)
MAX_TRANSFORM_BYTES = 1 << 20
#: a header announcing more than this is taken as a corrupt stream (reconnect); anything
#: smaller that we do not want is skipped by length, however large
MAX_BODY_BYTES = 1 << 32
CHUNK_BYTES = 1 << 16
HISTORY = 8  # poses kept per device for pairing by time stamp
LOG_EVERY_S = 5.0


@dataclass(frozen=True)
class _Latest:
    pose: Pose
    received_s: float  # local monotonic
    source_time_s: float  # sender's Unix time stamp (0: none)
    status_ok: bool
    status_detail: str


def _pair_key(a: _Latest, b: _Latest) -> tuple[float, float]:
    """(older stamp, skew) of a pair, on the senders' clock if both stamped, else local."""
    if a.source_time_s > 0 and b.source_time_s > 0:
        x, y = a.source_time_s, b.source_time_s
    else:
        x, y = a.received_s, b.received_s
    return min(x, y), abs(x - y)


def pair_by_stamp(bases: Sequence[_Latest], tips: Sequence[_Latest], max_skew_s: float,
                  ) -> tuple[_Latest, _Latest, float, bool]:
    """(base, tip, skew_s, within bound): the pair whose older pose is newest among those within
    `max_skew_s` (ties: smaller skew); if none is, the newest of each and False."""
    best: tuple[float, float] | None = None
    chosen = (bases[-1], tips[-1])
    for b in bases:
        for t in tips:
            older, skew = _pair_key(b, t)
            if skew <= max_skew_s and (best is None or (older, -skew) > (best[0], -best[1])):
                best = (older, skew)
                chosen = (b, t)
    if best is None:
        return bases[-1], tips[-1], _pair_key(bases[-1], tips[-1])[1], False
    return chosen[0], chosen[1], best[1], True


class _StopRequestedError(Exception):
    """close() was called while reading."""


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
        max_pair_skew_s: float = 0.025,
        position_scale: float = 1e-3,  # PLUS sends mm; poses are returned in m
        connect_timeout_s: float = 0.5,
        backoff_s: tuple[float, float] = (0.05, 1.0),
        now: Callable[[], float] = time.monotonic,
        start: bool = True,
    ) -> None:
        if base_device == tip_device:
            raise ValueError(f"base and tip device names must differ, both are {base_device!r}")
        if not max_pair_skew_s >= 0:
            raise ValueError(f"max_pair_skew_s must be >= 0, got {max_pair_skew_s}")
        self.host = host
        self.port = int(port)
        self.base_device = base_device
        self.tip_device = tip_device
        self._names = {base_device.encode("utf-8"): base_device,
                       tip_device.encode("utf-8"): tip_device}
        self.max_age_s = float(max_age_s)
        self.max_pair_skew_s = float(max_pair_skew_s)
        self.position_scale = float(position_scale)
        self.connect_timeout_s = connect_timeout_s
        self.backoff_s = backoff_s
        self._now = now
        self._lock = threading.Lock()
        self._history: dict[str, deque[_Latest]] = {
            base_device: deque(maxlen=HISTORY), tip_device: deque(maxlen=HISTORY)}
        self._connected = False
        self._state = "not started"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # statistics (written by the thread, read anywhere)
        self.connects = 0
        self.disconnects = 0
        self.messages = 0  # transforms of ours kept
        self.crc_errors = 0
        self.ignored = 0  # other types / other devices, skipped by length
        self.malformed = 0  # messages of ours that could not be decoded, skipped
        self.decode_errors = 0  # stream errors and unexpected exceptions: reconnected
        self.metadata_errors = 0  # transforms of ours with undecodable metadata: used
        self.last_error = ""
        self.last_malformed = ""
        self.last_metadata_error = ""
        self._metadata_logged_s = -math.inf
        self._metadata_unlogged = 0
        self._rejected_since_kept = 0  # messages of ours rejected since the last one kept
        self._last_rejected = ""
        self._malformed_logged_s = -math.inf
        self._malformed_unlogged = 0
        if start:
            self.start()

    @classmethod
    def from_config(cls, tc: TrackerConfig, **kwargs: object) -> IgtlTracker:
        """From the daemon config's `tracker` section."""
        return cls(tc.host, tc.port, tc.base_device, tc.tip_device, max_age_s=tc.max_age_s,
                   max_pair_skew_s=tc.max_pair_skew_s, position_scale=tc.position_scale,
                   **kwargs)  # type: ignore[arg-type]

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

    @property
    def state(self) -> str:
        with self._lock:
            return self._state

    def read(self) -> TrackerSample:
        now = self._now()
        thread = self._thread
        with self._lock:
            connected = self._connected
            state = self._state
            bases = list(self._history[self.base_device])
            tips = list(self._history[self.tip_device])
        problems = []
        if thread is not None and not thread.is_alive() and not self._stop.is_set():
            connected = False  # cannot happen (the thread catches everything), but never lie
            state = f"receive thread ended ({self.last_error or 'no error recorded'})"
        if not connected:
            problems.append(f"not connected to {self.host}:{self.port} ({state})")
        base = bases[-1] if bases else None
        tip = tips[-1] if tips else None
        skew = math.nan
        if bases and tips:
            base, tip, skew, paired = pair_by_stamp(bases, tips, self.max_pair_skew_s)
            if not paired:
                problems.append(f"skew: base and tip time stamps {skew * 1e3:.1f} ms apart "
                                f"(max {self.max_pair_skew_s * 1e3:.1f} ms)")
        present = [x for x in (base, tip) if x is not None]
        oldest = min(present, key=lambda x: x.received_s) if present else None
        ts = oldest.received_s if oldest else math.nan
        age = now - ts if oldest else math.nan
        for name, item in ((self.base_device, base), (self.tip_device, tip)):
            if item is None:
                problems.append(f"no {name} received")
            elif not item.pose.finite:
                problems.append(f"{name} pose not finite")
            elif not item.status_ok:
                problems.append(f"{name} {item.status_detail}")
        if oldest is not None and age > self.max_age_s:
            problems.append(f"stale: {age * 1e3:.0f} ms old (max {self.max_age_s * 1e3:.0f} ms)")
        rejected = self._rejected_since_kept
        if problems and rejected:
            problems.append(f"{rejected} message(s) of ours rejected since the last good one "
                            f"(last: {self._last_rejected})")

        def stamp(x: _Latest | None) -> float:
            return x.source_time_s if x is not None and x.source_time_s > 0 else math.nan

        return TrackerSample(
            base=base.pose if base else None, tip=tip.pose if tip else None, timestamp_s=ts,
            valid=not problems, detail="; ".join(problems), age_s=age,
            source_time_s=stamp(oldest), base_source_time_s=stamp(base),
            tip_source_time_s=stamp(tip), pair_skew_s=skew)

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
            except Exception as exc:  # the thread must not die
                self._set_state(False, f"connect failed: {type(exc).__name__}: {exc}")
                self._stop.wait(self.backoff_s[1])
                continue
            delay = self.backoff_s[0]
            self.connects += 1
            self._set_state(True, "connected")
            try:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.settimeout(0.1)
                self._receive(sock)
                reason = "stopped"
            except _StopRequestedError:
                reason = "stopped"
            except (OSError, EOFError) as exc:
                reason = f"{type(exc).__name__}: {exc}"
            except Exception as exc:  # stream error or decoder bug: reconnect
                reason = f"decode error: {type(exc).__name__}: {exc}"
                # the message before the count, so a reader that sees the count sees its cause
                self.last_error = reason
                self.decode_errors += 1
            finally:
                sock.close()
            if not self._stop.is_set():
                self.disconnects += 1
                self.last_error = reason
                log.warning("tracker link %s:%d lost: %s", self.host, self.port, reason)
                self._set_state(False, f"disconnected: {reason}")
                self._stop.wait(self.backoff_s[0])
            else:
                self._set_state(False, "closed")

    def _recv(self, sock: socket.socket, n: int) -> bytes:
        while True:
            if self._stop.is_set():
                raise _StopRequestedError
            try:
                chunk = sock.recv(n)
            except TimeoutError:
                continue
            if not chunk:
                raise EOFError("server closed the connection")
            return chunk

    def _read_exact(self, sock: socket.socket, buf: bytearray, n: int) -> bytes:
        while len(buf) < n:
            buf += self._recv(sock, max(CHUNK_BYTES, n - len(buf)))
        out = bytes(buf[:n])
        del buf[:n]
        return out

    def _discard(self, sock: socket.socket, buf: bytearray, n: int) -> None:
        """Drop the next `n` bytes of the stream, holding at most one chunk at a time."""
        take = min(n, len(buf))
        del buf[:take]
        n -= take
        while n > 0:
            n -= len(self._recv(sock, min(n, CHUNK_BYTES)))
        # recv(k) never returns more than k bytes, so nothing past the body was read

    def _receive(self, sock: socket.socket) -> None:
        buf = bytearray()
        while True:
            header = wire.parse_header(self._read_exact(sock, buf, HEADER_SIZE), MAX_BODY_BYTES)
            name = self._names.get(header.name_raw)
            if name is None or header.type_raw != b"TRANSFORM":
                self.ignored += 1
                self._discard(sock, buf, header.body_size)
                continue
            if header.body_size > MAX_TRANSFORM_BYTES:
                self._malformed(header, f"TRANSFORM body of {header.body_size} bytes")
                self._discard(sock, buf, header.body_size)
                continue
            body = self._read_exact(sock, buf, header.body_size)
            try:
                self._handle(name, header, body)
            except wire.WireError as exc:
                self._malformed(header, str(exc))

    def _metadata_error(self, header: wire.Header, cause: str) -> None:
        """A TRANSFORM whose metadata could not be decoded: used anyway, counted, logged the
        first time and then at most every `LOG_EVERY_S` with the count."""
        self.metadata_errors += 1
        self._metadata_unlogged += 1
        self.last_metadata_error = f"{header.type_text} {header.name_text!r}: {cause}"
        t = time.monotonic()
        if t - self._metadata_logged_s >= LOG_EVERY_S:
            log.warning("tracker: %d message(s) with undecodable metadata (used anyway), "
                        "last: %s", self._metadata_unlogged, self.last_metadata_error)
            self._metadata_logged_s = t
            self._metadata_unlogged = 0

    def error_counts(self) -> dict[str, int]:
        """Totals of what was received but not used, or used with a problem (the daemon
        reports their increase as events): CRC errors, undecodable messages (skipped),
        messages with undecodable metadata (used), stream errors (reconnected)."""
        return {"crc_errors": self.crc_errors, "malformed": self.malformed,
                "metadata_errors": self.metadata_errors, "decode_errors": self.decode_errors}

    def last_errors(self) -> dict[str, str]:
        """The last cause of each kind in `error_counts` (empty: none yet)."""
        return {"crc_errors": "CRC-64 of the body does not match the header",
                "malformed": self.last_malformed, "metadata_errors": self.last_metadata_error,
                "decode_errors": self.last_error if self.decode_errors else ""}

    def _malformed(self, header: wire.Header, cause: str) -> None:
        self.malformed += 1
        self._rejected_since_kept += 1
        self._last_rejected = f"undecodable: {cause}"
        self._malformed_unlogged += 1
        self.last_malformed = f"{header.type_text} {header.name_text!r}: {cause}"
        t = time.monotonic()
        if t - self._malformed_logged_s >= LOG_EVERY_S:
            log.warning("tracker: skipped %d undecodable message(s), last: %s",
                        self._malformed_unlogged, self.last_malformed)
            self._malformed_logged_s = t
            self._malformed_unlogged = 0

    def _handle(self, name: str, header: wire.Header, body: bytes) -> None:
        if not wire.crc_ok(header, body):
            self.crc_errors += 1
            self._rejected_since_kept += 1
            self._last_rejected = "CRC mismatch"
            return
        meta_errors: list[str] = []
        content, metadata = wire.split_body(header, body, meta_errors)
        T = wire.transform_matrix(content)
        status_ok, status_detail = True, ""
        for key, value in metadata.items():
            # an undecodable status is not "OK" (its replacement characters never compare equal)
            if key.lower().endswith("status") and value.strip().upper() != "OK":
                status_ok, status_detail = False, f"{key}={value}"
        if meta_errors:
            self._metadata_error(header, "; ".join(meta_errors))
        pose = Pose.from_matrix(T, self.position_scale)
        item = _Latest(pose, self._now(), header.timestamp_s, status_ok, status_detail)
        with self._lock:
            self._history[name].append(item)
            self._rejected_since_kept = 0
        self.messages += 1
