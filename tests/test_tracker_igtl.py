"""OpenIGTLink tracker client + simulated tracker server over a real loopback socket."""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pyigtl
import pytest

from smactl.controller.core.geometry import BeamConvention, bending_angle
from smactl.drivers.tracker.base import Pose, Tracker, TrackerSample
from smactl.drivers.tracker.igtl import IgtlTracker
from smactl.sim.devices.tracker_server import DEFAULT_BASE_POSE_M, TrackerServer
from tests.net_helpers import free_port, wait_for

CONV = BeamConvention(normal_axis=(0.0, 0.0, 1.0), length_m=0.088)




@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def pair(port: int) -> Iterator[tuple[TrackerServer, IgtlTracker]]:
    server = TrackerServer(port, seed=1)
    client = IgtlTracker(port=port, max_age_s=0.25)  # generous: CI machines are shared
    assert wait_for(lambda: client.read().valid), client.read().detail
    yield server, client
    client.close()
    server.stop()


def angle_of(s: TrackerSample) -> tuple[float, float]:
    assert s.base is not None and s.tip is not None
    r = bending_angle(s.base.position_m, s.base.rotation, s.tip.position_m, s.tip.rotation, CONV)
    assert r.valid, r.detail
    return r.angle_deg, r.chord_angle_deg


def test_interface() -> None:
    c = IgtlTracker(port=free_port(), start=False)
    assert isinstance(c, Tracker)
    s = c.read()
    assert not s.valid and "not connected" in s.detail and "no BaseToTracker" in s.detail
    c.close()


def test_angles_recovered_within_noise(pair: tuple[TrackerServer, IgtlTracker]) -> None:
    server, client = pair
    server.set_angle(30.0)
    time.sleep(0.1)
    tangents, chords = [], []
    last_stamp = math.nan
    while len(chords) < 40:  # 40 distinct samples (the machine may be loaded: no fixed pacing)
        assert wait_for(lambda ls=last_stamp: client.read().source_time_s != ls, 1.0)
        time.sleep(0.005)  # let the tip of the same frame arrive after the base
        s = client.read()
        assert s.valid, s.detail
        last_stamp = s.source_time_s
        a, c = angle_of(s)
        tangents.append(a)
        chords.append(c)
    # orientations carry no noise here: the tangent method is exact up to float32 on the wire
    assert max(abs(a - 30.0) for a in tangents) < 1e-3
    # 1.4 mm per-axis noise on both sensors, 88 mm beam: ≈ 2.6° RMS (test_geometry)
    std = float(np.std(chords))
    assert 1.5 < std < 4.0
    assert abs(float(np.mean(chords)) - 30.0) < 3 * 2.7 / math.sqrt(len(chords)) + 0.3
    assert len(set(chords)) > 30  # fresh, noisy samples, not one repeated pose


def test_positions_are_metres_and_track_set_angle(port: int) -> None:
    with TrackerServer(port, position_noise_m=0.0) as server, IgtlTracker(port=port) as client:
        assert wait_for(lambda: client.read().valid)
        s = client.read()
        assert s.base is not None
        np.testing.assert_allclose(s.base.position_m, DEFAULT_BASE_POSE_M[:3, 3], atol=1e-6)
        assert not math.isnan(s.source_time_s) and abs(s.source_time_s - time.time()) < 1.0
        for target in (-20.0, 0.0, 45.0):
            server.set_angle(target)
            assert wait_for(lambda t=target: abs(angle_of(client.read())[0] - t) < 1e-3)
            assert angle_of(client.read())[1] == pytest.approx(target, abs=1e-3)


def test_sine_angle_source(port: int) -> None:
    def sine(t: float) -> float:
        return 20.0 + 10.0 * math.sin(2 * math.pi * 0.5 * t)

    with TrackerServer(port, angle_deg_at=sine, position_noise_m=0.0) as server, \
            IgtlTracker(port=port) as client:
        assert wait_for(lambda: client.read().valid)
        seen = []
        for _ in range(30):
            time.sleep(0.03)
            seen.append(angle_of(client.read())[0])
        assert min(seen) > 9.0 and max(seen) < 31.0
        assert max(seen) - min(seen) > 5.0  # it moves
        assert server.sent > 0


def test_dropout_gives_invalid_samples_then_recovers(
    pair: tuple[TrackerServer, IgtlTracker],
) -> None:
    server, client = pair
    server.set_dropout({"tip"})
    assert wait_for(lambda: not client.read().valid, 1.0)
    # first the base runs ahead of the last tip (skew), then the tip is also too old (stale)
    assert "skew" in client.read().detail or "stale" in client.read().detail
    assert wait_for(lambda: "stale" in client.read().detail, 1.0)
    s = client.read()
    assert s.age_s > client.max_age_s
    server.set_dropout()
    assert wait_for(lambda: client.read().valid, 1.0)
    with pytest.raises(ValueError):
        server.set_dropout({"elbow"})


def test_scheduled_dropout(port: int) -> None:
    with TrackerServer(port, dropout_at=lambda t: {"base"} if t > 0.4 else set()), \
            IgtlTracker(port=port, max_age_s=0.06) as client:
        assert wait_for(lambda: client.read().valid, 0.4)
        assert wait_for(lambda: not client.read().valid, 2.0)
        assert "stale" in client.read().detail


def test_missing_device_is_invalid(port: int) -> None:
    with TrackerServer(port, tip_device="StylusToTracker"), \
            IgtlTracker(port=port) as client:
        assert wait_for(lambda: client.connected and client.messages > 0)
        time.sleep(0.1)
        s = client.read()
        assert not s.valid and "no TipToTracker received" in s.detail
        assert s.tip is None and s.base is not None


def test_server_restart_client_recovers_without_spinning(port: int) -> None:
    server = TrackerServer(port, seed=2)
    client = IgtlTracker(port=port, max_age_s=0.1)
    try:
        assert wait_for(lambda: client.read().valid)
        server.stop()
        assert wait_for(lambda: not client.read().valid, 1.0)
        assert wait_for(lambda: "not connected" in client.read().detail, 1.0)
        cpu0 = time.process_time()
        time.sleep(1.0)
        cpu = time.process_time() - cpu0
        assert cpu < 0.3, f"client burns {cpu:.2f} s CPU per s while disconnected"
        server = TrackerServer(port, seed=3)
        assert wait_for(lambda: client.read().valid, 5.0), client.read().detail
        assert client.connects >= 2 and client.disconnects >= 1
    finally:
        client.close()
        server.stop()


def test_no_server_never_raises_and_closes_fast(port: int) -> None:
    client = IgtlTracker(port=port)
    for _ in range(20):
        s = client.read()
        assert not s.valid
        time.sleep(0.01)
    t0 = time.monotonic()
    client.close()
    assert time.monotonic() - t0 < 1.0


class RawServer:
    """A bare TCP server sending hand-made OpenIGTLink bytes (corrupt CRC, v2 status)."""

    def __init__(self, port: int, payloads: list[bytes]) -> None:
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(1)
        self.payloads = payloads
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        conn, _ = self.sock.accept()
        with conn:
            try:
                for _ in range(30):
                    for p in self.payloads:
                        conn.sendall(p)
                    time.sleep(0.01)
            except OSError:  # the client closed first: fine
                pass
            self.done.wait(3.0)

    def close(self) -> None:
        self.done.set()
        self.thread.join(timeout=3.0)
        self.sock.close()


def transform_bytes(name: str, T: np.ndarray, status: str | None = None) -> bytes:
    m = pyigtl.TransformMessage(T, device_name=name)
    if status is not None:
        m.header_version = 2
        m.metadata = {"TransformStatus": status}
    return m.pack()


def test_corrupt_crc_is_dropped_and_status_metadata_respected(port: int) -> None:
    good_base = transform_bytes("BaseToTracker", np.eye(4))
    bad = bytearray(transform_bytes("TipToTracker", np.eye(4)))
    bad[-1] ^= 0xFF  # body byte flipped: CRC mismatch
    invalid_status = transform_bytes("TipToTracker", np.eye(4), status="INVALID")
    server = RawServer(port, [good_base, bytes(bad), invalid_status])
    client = IgtlTracker(port=port)
    try:
        assert wait_for(lambda: client.crc_errors > 0 and client.messages > 2)
        s = client.read()
        assert not s.valid
        assert "TransformStatus=INVALID" in s.detail
    finally:
        client.close()
        server.close()


def test_pose_helpers() -> None:
    T = np.eye(4)
    T[:3, 3] = [100.0, 200.0, 300.0]
    p = Pose.from_matrix(T, 1e-3)
    np.testing.assert_allclose(p.position_m, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(p.matrix[:3, 3], [0.1, 0.2, 0.3])
    assert p.finite
    assert not Pose(np.array([math.nan, 0, 0])).finite
    with pytest.raises(ValueError):
        Pose.from_matrix(np.eye(3))


def test_from_config_takes_the_pairing_bound() -> None:
    from smactl.controller.config.daemon_config import TrackerConfig

    tc = TrackerConfig(port=free_port(), max_age_s=0.2, max_pair_skew_s=0.004)
    c = IgtlTracker.from_config(tc, start=False)
    assert (c.port, c.max_age_s, c.max_pair_skew_s) == (tc.port, 0.2, 0.004)
    with pytest.raises(ValueError, match="max_pair_skew_s"):
        IgtlTracker(max_pair_skew_s=-1.0, start=False)
