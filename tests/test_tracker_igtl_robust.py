"""The tracker client against odd and hostile OpenIGTLink streams, over real loopback sockets.

The messages are built here byte by byte (an encoder independent of the client's parser), so
the tests can send what pyigtl cannot: ISO-8859-1 metadata, non-UTF-8 device names, unknown
header versions, large bodies of other types.
"""

from __future__ import annotations

import contextlib
import math
import pathlib
import socket
import struct
import threading
import time
import tracemalloc
from collections.abc import Callable

import numpy as np
import pyigtl
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pyigtl.messages import CRC64

from smactl.drivers.tracker import igtl_wire as wire
from smactl.drivers.tracker.base import Pose
from smactl.drivers.tracker.igtl import IgtlTracker, _Latest, pair_by_stamp
from tests.net_helpers import free_port, wait_for

MIB_ASCII, MIB_LATIN1, MIB_UTF8 = 3, 4, 106




def igtl_message(type_: bytes, name: bytes, content: bytes, stamp_s: float = 0.0,
                 version: int = 1, metadata: tuple[tuple[bytes, int, bytes], ...] = (),
                 ) -> bytes:
    """One OpenIGTLink message; `metadata` entries are (key, MIBenum, encoded value)."""
    body = content
    if version >= 2:
        meta_header = struct.pack(">H", len(metadata)) + b"".join(
            struct.pack(">HHI", len(k), enc, len(v)) for k, enc, v in metadata)
        meta_body = b"".join(k + v for k, _, v in metadata)
        ext = struct.pack(">HHII", 12, len(meta_header), len(meta_body), 0)
        body = ext + content + meta_header + meta_body
    sec = int(stamp_s)
    frac = int((stamp_s - sec) * 2**32)
    header = struct.pack(">H12s20sIIQQ", version, type_, name, sec, frac, len(body),
                         int(CRC64(body)))
    return header + body


def transform_content(T: np.ndarray) -> bytes:
    return struct.pack(">12f", *T[:3, :3].T.reshape(-1), *T[:3, 3])


def rot_z(angle_deg: float, pos_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    a = math.radians(angle_deg)
    T = np.eye(4)
    T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    T[:3, 3] = pos_mm
    return T


def transform(name: bytes, T: np.ndarray, stamp_s: float, **kw: object) -> bytes:
    return igtl_message(b"TRANSFORM", name, transform_content(T), stamp_s, **kw)  # type: ignore[arg-type]


class ScriptServer:
    """Accepts connections one after another; runs `script(conn, index)` on each."""

    def __init__(self, port: int, script: Callable[[socket.socket, int], None]) -> None:
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(1)
        self.sock.settimeout(0.1)
        self.script = script
        self.stop = threading.Event()
        self.accepted = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            self.accepted += 1
            with conn, contextlib.suppress(OSError):  # the client went away: next one
                self.script(conn, self.accepted)

    def frames(self, conn: socket.socket, extra: Callable[[int, float], list[bytes]],
               period_s: float = 0.01, tip_delay_s: float = 0.0) -> None:
        """Base and tip at 1/period_s with equal stamps, plus `extra(k, stamp)` each frame."""
        k = 0
        while not self.stop.is_set():
            stamp = time.time()
            conn.sendall(transform(b"BaseToTracker", np.eye(4), stamp))
            for m in extra(k, stamp):
                conn.sendall(m)
            if tip_delay_s:
                time.sleep(tip_delay_s)
            conn.sendall(transform(b"TipToTracker", rot_z(20.0, (80.0, 0.0, 10.0)), stamp))
            k += 1
            time.sleep(period_s)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=3.0)
        self.sock.close()


def run_with(script: Callable[[ScriptServer, socket.socket, int], None], **client_kw: object,
             ) -> tuple[ScriptServer, IgtlTracker]:
    port = free_port()
    holder: list[ScriptServer] = []
    server = ScriptServer(port, lambda c, i: script(holder[0], c, i))
    holder.append(server)
    client = IgtlTracker(port=port, **client_kw)  # type: ignore[arg-type]
    return server, client


def tip_angle_deg(client: IgtlTracker) -> float:
    s = client.read()
    assert s.tip is not None and s.tip.rotation is not None
    return math.degrees(math.atan2(s.tip.rotation[1, 0], s.tip.rotation[0, 0]))


# --- finding 1: one odd message must not end tracking ---------------------------------------

def test_iso8859_metadata_transform_is_decoded_and_tracking_continues() -> None:
    """Was: pyigtl raised TypeError, the receive thread ended, `connected` stayed True."""
    comment = "Genauigkeit ±0,5 mm, Kalibrierung 12° Süd".encode("latin-1")

    def script(srv: ScriptServer, conn: socket.socket, _i: int) -> None:
        k = 0
        while not srv.stop.is_set():
            stamp = time.time()
            conn.sendall(transform(b"BaseToTracker", np.eye(4), stamp))
            conn.sendall(transform(
                b"TipToTracker", rot_z(20.0 + (k % 2)), stamp, version=2,
                metadata=((b"Comment", MIB_LATIN1, comment),
                          (b"TransformStatus", MIB_ASCII, b"OK"))))
            k += 1
            time.sleep(0.01)

    server, client = run_with(script, max_age_s=0.25)
    try:
        assert wait_for(lambda: client.messages > 40), client.read().detail
        s = client.read()
        assert s.valid, s.detail
        assert 20.0 - 1e-4 < tip_angle_deg(client) < 21.0 + 1e-4
        assert client.disconnects == 0 and client.malformed == 0 and client.decode_errors == 0
        assert client.connected and client.state == "connected"
    finally:
        client.close()
        server.close()


def test_non_utf8_names_and_large_images_are_skipped_not_disconnected() -> None:
    """Was: a non-UTF-8 device name in any message, or a body over 16 MiB, dropped the link."""
    image = igtl_message(b"IMAGE", b"US", bytes(20 * 2**20), version=1)  # 20 MiB body

    def extra(k: int, stamp: float) -> list[bytes]:
        out = [igtl_message(b"STRING", "Sonde-é".encode("latin-1"),
                            struct.pack(">HH", MIB_ASCII, 2) + b"hi", stamp)]
        if k in (5, 30):
            out.append(image)
        return out

    server, client = run_with(lambda srv, c, _i: srv.frames(c, extra), max_age_s=0.5)
    try:
        tracemalloc.start()
        assert wait_for(lambda: client.ignored > 60, 10.0), (client.ignored, client.last_error)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert wait_for(lambda: client.read().valid, 1.0), client.read().detail
        assert client.disconnects == 0 and client.decode_errors == 0, client.last_error
        assert server.accepted == 1
        # the two 20 MiB bodies were read and dropped in chunks, never held whole
        assert peak < 8 * 2**20, f"peak allocation {peak / 2**20:.1f} MiB"
    finally:
        client.close()
        server.close()


def test_a_transform_with_undecodable_metadata_is_still_used_and_counted() -> None:
    """Was: one mislabelled value (`Comment=Café` declared US-ASCII) dropped every TRANSFORM,
    and the daemon asked whether PLUS was running. The pose is used; the error is counted."""
    cafe = ((b"Comment", MIB_ASCII, "Café".encode("latin-1")),
            (b"TransformStatus", MIB_ASCII, b"OK"))
    unknown_mib = ((b"Note", 2025, b"x"), (b"TransformStatus", MIB_ASCII, b"OK"))

    def script(srv: ScriptServer, conn: socket.socket, _i: int) -> None:
        k = 0
        while not srv.stop.is_set():
            stamp = time.time()
            conn.sendall(transform(b"BaseToTracker", np.eye(4), stamp))
            conn.sendall(transform(b"TipToTracker", rot_z(-30.0), stamp, version=3,
                                   metadata=cafe if k % 2 else unknown_mib))
            k += 1
            time.sleep(0.01)

    server, client = run_with(script, max_age_s=0.25)
    try:
        assert wait_for(lambda: client.metadata_errors > 10 and client.messages > 20)
        s = client.read()
        assert s.valid, s.detail
        assert tip_angle_deg(client) == pytest.approx(-30.0, abs=1e-4)
        last = client.last_metadata_error
        assert "TipToTracker" in last and ("not ascii" in last or "MIBenum 2025" in last), last
        assert client.malformed == 0 and client.disconnects == 0
        assert client.error_counts()["metadata_errors"] == client.metadata_errors
    finally:
        client.close()
        server.close()


def test_an_undecodable_status_value_is_not_ok() -> None:
    bad_status = ((b"TransformStatus", MIB_UTF8, b"\xff\xfeOK"),)

    def script(srv: ScriptServer, conn: socket.socket, _i: int) -> None:
        while not srv.stop.is_set():
            stamp = time.time()
            conn.sendall(transform(b"BaseToTracker", np.eye(4), stamp))
            conn.sendall(transform(b"TipToTracker", rot_z(20.0), stamp, version=3,
                                   metadata=bad_status))
            time.sleep(0.01)

    server, client = run_with(script, max_age_s=0.25)
    try:
        assert wait_for(lambda: client.metadata_errors > 5 and client.messages > 10)
        s = client.read()
        assert not s.valid and "TransformStatus=" in s.detail, s.detail
    finally:
        client.close()
        server.close()


def test_bad_crcs_are_named_in_the_invalid_sample() -> None:
    """Was: 1 s of bad CRCs showed only as "stale"."""
    def script(srv: ScriptServer, conn: socket.socket, _i: int) -> None:
        k = 0
        while not srv.stop.is_set():
            stamp = time.time()
            msgs = [transform(b"BaseToTracker", np.eye(4), stamp),
                    transform(b"TipToTracker", rot_z(20.0), stamp)]
            if k >= 10:  # then every message of ours with one body byte flipped
                msgs = [m[:-1] + bytes([m[-1] ^ 0xFF]) for m in msgs]
            for m in msgs:
                conn.sendall(m)
            k += 1
            time.sleep(0.01)

    server, client = run_with(script, max_age_s=0.1)
    try:
        assert wait_for(lambda: client.crc_errors > 40)
        s = client.read()
        assert not s.valid
        assert "stale" in s.detail and "rejected since the last good one" in s.detail, s.detail
        assert "CRC mismatch" in s.detail, s.detail
        assert client.error_counts()["crc_errors"] == client.crc_errors
    finally:
        client.close()
        server.close()


def test_corrupt_header_reconnects_counted_and_named() -> None:
    def script(srv: ScriptServer, conn: socket.socket, i: int) -> None:
        if i == 1:
            conn.sendall(transform(b"BaseToTracker", np.eye(4), time.time()))
            conn.sendall(igtl_message(b"TRANSFORM", b"TipToTracker", bytes(48), version=99))
            srv.stop.wait(1.0)  # keep the socket open: the client must be the one to drop it
            return
        srv.frames(conn, lambda k, s: [])

    server, client = run_with(script, max_age_s=0.25)
    try:
        assert wait_for(lambda: client.decode_errors == 1)
        assert "header version 99" in client.last_error and "decode error" in client.last_error
        assert wait_for(lambda: client.read().valid, 3.0), client.read().detail
        assert client.disconnects == 1 and client.connects == 2 and server.accepted == 2
    finally:
        client.close()
        server.close()


class BuggyDecoder(IgtlTracker):
    """A decoder that fails unexpectedly on its 5th transform (stands in for any decoder bug)."""

    def _handle(self, name, header, body):  # type: ignore[no-untyped-def]
        if self.messages == 5 and self.connects == 1:
            raise RuntimeError("decoder bug")
        super()._handle(name, header, body)


def test_unexpected_decoder_exception_reconnects_and_state_says_so() -> None:
    """Was: an exception outside the caught list ended the thread silently."""
    port = free_port()
    holder: list[ScriptServer] = []
    server = ScriptServer(port, lambda c, i: holder[0].frames(c, lambda k, s: []))
    holder.append(server)
    client = BuggyDecoder(port=port, max_age_s=0.25)
    try:
        assert wait_for(lambda: client.decode_errors == 1)
        assert client.last_error == "decode error: RuntimeError: decoder bug"
        assert wait_for(lambda: client.connects == 2)
        assert wait_for(lambda: client.read().valid), client.read().detail
        assert client._thread is not None and client._thread.is_alive()
    finally:
        client.close()
        server.close()


# --- finding 2: base and tip paired by the sender's time stamp -------------------------------

def test_pairs_are_from_one_frame_while_the_tip_is_on_the_wire() -> None:
    """Each frame's tip arrives 15 ms after its base: a sample never mixes two frames."""
    server, client = run_with(
        lambda srv, c, _i: srv.frames(c, lambda k, s: [], period_s=0.02, tip_delay_s=0.015),
        max_age_s=0.25)
    try:
        assert wait_for(lambda: client.read().valid)
        for _ in range(100):
            s = client.read()
            assert s.valid, s.detail
            assert s.base_source_time_s == s.tip_source_time_s and s.pair_skew_s == 0.0
            assert abs(s.source_time_s - time.time()) < 0.2
            time.sleep(0.003)
    finally:
        client.close()
        server.close()


def test_stale_base_with_fresh_tip_is_invalid_naming_the_skew() -> None:
    """Was: valid for up to max_age_s with the base's and tip's stamps mixed (0.49° off)."""
    base_stopped: list[float] = []

    def script(srv: ScriptServer, conn: socket.socket, _i: int) -> None:
        t0 = time.monotonic()
        while not srv.stop.is_set():
            stamp = time.time()
            if time.monotonic() - t0 < 0.5:
                conn.sendall(transform(b"BaseToTracker", np.eye(4), stamp))
            elif not base_stopped:
                base_stopped.append(time.monotonic())
            conn.sendall(transform(b"TipToTracker", rot_z(10.0), stamp))
            time.sleep(0.01)

    server, client = run_with(script, max_age_s=0.4, max_pair_skew_s=0.025)
    try:
        assert wait_for(lambda: client.read().valid)
        assert wait_for(lambda: bool(base_stopped))
        seen_skew = None
        while time.monotonic() - base_stopped[0] < 0.3:  # base not yet stale (max_age_s 0.4)
            s = client.read()
            if s.valid:  # any valid sample is a pair within the bound
                assert abs(s.base_source_time_s - s.tip_source_time_s) <= 0.025
            elif "skew" in s.detail:
                seen_skew = s
            time.sleep(0.002)
        assert seen_skew is not None and "ms apart (max 25.0 ms)" in seen_skew.detail
        assert seen_skew.pair_skew_s > 0.025 and "stale" not in seen_skew.detail
    finally:
        client.close()
        server.close()


def _item(stamp: float) -> _Latest:
    return _Latest(Pose(np.zeros(3)), received_s=stamp, source_time_s=stamp, status_ok=True,
                   status_detail="")


@given(st.lists(st.floats(1e9, 1e9 + 1.0), min_size=1, max_size=8),
       st.lists(st.floats(1e9, 1e9 + 1.0), min_size=1, max_size=8),
       st.floats(0.0, 0.2))
def test_pair_by_stamp_properties(bs: list[float], ts: list[float], bound: float) -> None:
    bases = [_item(x) for x in sorted(bs)]
    tips = [_item(x) for x in sorted(ts)]
    b, t, skew, ok = pair_by_stamp(bases, tips, bound)
    assert skew == abs(b.source_time_s - t.source_time_s)
    candidates = [(min(x, y), -abs(x - y)) for x in bs for y in ts if abs(x - y) <= bound]
    if ok:
        assert skew <= bound
        assert (min(b.source_time_s, t.source_time_s), -skew) == max(candidates)
    else:
        assert not candidates and b is bases[-1] and t is tips[-1]


# --- the wire module ------------------------------------------------------------------------

@given(st.integers(1, 3), st.binary(min_size=1, max_size=20).filter(lambda b: b"\0" not in b),
       st.floats(0, 2**32 - 1), st.lists(st.floats(-1e4, 1e4, width=32), min_size=12,
                                         max_size=12))
def test_wire_round_trip(version: int, name: bytes, stamp: float, values: list[float]) -> None:
    content = struct.pack(">12f", *values)
    meta = ((b"Status", MIB_LATIN1, "ÄÖ".encode("latin-1")),) if version >= 2 else ()
    data = igtl_message(b"TRANSFORM", name, content, stamp, version, meta)
    h = wire.parse_header(data[:58], 1 << 20)
    assert (h.version, h.type_raw, h.name_raw, h.body_size) == (version, b"TRANSFORM", name,
                                                                len(data) - 58)
    assert abs(h.timestamp_s - stamp) < 1e-6 and wire.crc_ok(h, data[58:])
    c, m = wire.split_body(h, data[58:])
    assert c == content and m == ({"Status": "ÄÖ"} if version >= 2 else {})
    T = wire.transform_matrix(c)
    np.testing.assert_array_equal(T[:3, :3].T.reshape(-1), np.float32(values[:9]))


def test_wire_agrees_with_pyigtl_encoder() -> None:
    T = rot_z(33.0, (1.0, 2.0, 3.0))
    m = pyigtl.TransformMessage(T, device_name="TipToTracker", timestamp=1.7e9 + 0.25)
    m.header_version = 2
    m.metadata = {"TransformStatus": "OK"}
    data = m.pack()
    h = wire.parse_header(data[:58], 1 << 20)
    assert h.name_raw == b"TipToTracker" and h.timestamp_s == pytest.approx(1.7e9 + 0.25, abs=1e-6)
    c, meta = wire.split_body(h, data[58:])
    assert meta == {"TransformStatus": "OK"}
    np.testing.assert_allclose(wire.transform_matrix(c), T, atol=1e-5)


@pytest.mark.parametrize("header,cause", [
    (struct.pack(">H12s20sIIQQ", 7, b"TRANSFORM", b"x", 0, 0, 48, 0), "header version 7"),
    (struct.pack(">H12s20sIIQQ", 1, b"TRANS\xffFORM", b"x", 0, 0, 48, 0), "printable"),
    (struct.pack(">H12s20sIIQQ", 1, b"IMAGE", b"x", 0, 0, 2**40, 0), "limit"),
])
def test_wire_rejects_impossible_headers(header: bytes, cause: str) -> None:
    with pytest.raises(wire.StreamError, match=cause):
        wire.parse_header(header, 1 << 32)


def test_the_daemon_reports_tracker_errors_as_events_with_counts(tmp_path: pathlib.Path) -> None:
    from smactl.controller.config.daemon_config import load_daemon_config
    from smactl.controller.core.controllers import Pi
    from smactl.controller.runlog.mcaplog import RunLogger, Topics
    from smactl.controller.runlog.mcapread import read_messages
    from smactl.controller.runtime.daemon import Daemon

    cafe = ((b"Comment", MIB_ASCII, "Café".encode("latin-1")),)

    def script(srv: ScriptServer, conn: socket.socket, _i: int) -> None:
        k = 0
        while not srv.stop.is_set():
            stamp = time.time()
            base = transform(b"BaseToTracker", np.eye(4), stamp)
            if k % 3 == 0:
                base = base[:-1] + bytes([base[-1] ^ 0xFF])
            conn.sendall(base)
            conn.sendall(transform(b"TipToTracker", rot_z(20.0), stamp, version=3,
                                   metadata=cafe))
            k += 1
            time.sleep(0.01)

    server, client = run_with(script, max_age_s=0.25)
    sim_yaml = pathlib.Path(__file__).resolve().parent.parent / "config" / "sim.yaml"
    loaded = load_daemon_config(sim_yaml, check_files=False)
    daemon = Daemon(loaded, tracker=client, controller=Pi())
    daemon.logger = RunLogger(tmp_path, "t", fsync_period_s=None)
    try:
        assert wait_for(lambda: client.crc_errors > 5 and client.metadata_errors > 5)
        daemon.report_tracker_errors(100.0)
        assert wait_for(lambda: client.crc_errors > 15)
        daemon.report_tracker_errors(101.0)  # CRC errors again; metadata only after 60 s
        daemon.report_tracker_errors(161.0)
    finally:
        client.close()
        server.close()
        daemon.logger.close()
    events = [m for _, _, m in read_messages(daemon.logger.path, [Topics.EVENTS])]
    reports = [e for e in events if e["cause"] == "tracker_errors"]
    assert len(reports) == 3, reports
    first, second, third = reports
    assert first["new_crc_errors"] > 5 and first["new_metadata_errors"] > 5
    assert "CRC error" in first["message"] and "pose used" in first["message"]
    assert "new_metadata_errors" not in second and second["new_crc_errors"] > 0
    assert third["new_metadata_errors"] > 0  # the count held back for a minute
    assert third["total_crc_errors"] >= first["new_crc_errors"] + second["new_crc_errors"]
