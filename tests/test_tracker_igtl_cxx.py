"""Interop: the tracker client against a server built on the reference OpenIGTLink C++ library.

The server (tests/igtl_cxx/igtl_test_server.cxx) is compiled here against Debian's
libopenigtlink-dev; without the package (or a C++ compiler) the test skips saying so. It sends
per frame a v1 TRANSFORM (base), a v2/v3 TRANSFORM with ISO-8859-1 metadata (tip), a STRING
with a non-UTF-8 device name, and every 25th frame a 20 MiB IMAGE.
"""

from __future__ import annotations

import math
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from smactl.controller.core.geometry import BeamConvention, beam_tip_pose, bending_angle
from smactl.drivers.tracker.igtl import IgtlTracker
from smactl.sim.devices.tracker_server import DEFAULT_BASE_POSE_M
from tests.net_helpers import free_port, wait_for

SOURCE = Path(__file__).parent / "igtl_cxx" / "igtl_test_server.cxx"
INCLUDE = Path("/usr/include/openigtlink")
LENGTH_M = 0.088
ANGLE_DEG = 27.5
CONV = BeamConvention(normal_axis=(0.0, 0.0, 1.0), length_m=LENGTH_M)

pytestmark = pytest.mark.slow


def _missing() -> str:
    if not (INCLUDE / "igtlServerSocket.h").exists():
        return "libopenigtlink-dev is not installed (apt-get install libopenigtlink-dev)"
    if shutil.which("g++") is None:
        return "no C++ compiler (g++)"
    return ""


@pytest.fixture(scope="module")
def server_exe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    reason = _missing()
    if reason:
        pytest.skip(reason)
    exe = tmp_path_factory.mktemp("igtl_cxx") / "igtl_test_server"
    subprocess.run(["g++", "-O1", "-std=c++17", "-Wall", f"-I{INCLUDE}", str(SOURCE),
                    "-lOpenIGTLink", "-o", str(exe)], check=True, capture_output=True,
                   text=True, timeout=120)
    return exe




def poses_mm() -> tuple[np.ndarray, np.ndarray]:
    base = np.asarray(DEFAULT_BASE_POSE_M, dtype=float)
    tip = beam_tip_pose(ANGLE_DEG, LENGTH_M, base, np.array([1.0, 0.0, 0.0]),
                        np.array([0.0, 0.0, 1.0]))
    out = []
    for T in (base, tip):
        mm = T.copy()
        mm[:3, 3] *= 1e3
        out.append(mm)
    return out[0], out[1]


class CxxServer:
    def __init__(self, exe: Path, port: int) -> None:
        base, tip = poses_mm()
        args = [repr(float(x)) for T in (base, tip) for x in T[:3, :].reshape(-1)]
        self.proc = subprocess.Popen([str(exe), str(port), *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()
        assert wait_for(lambda: any(x.startswith("listening") for x in self.lines), 5.0), (
            self.proc.poll(), self.lines)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.strip())

    def images(self) -> int:
        return sum(x.startswith("image") for x in self.lines)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=5)
        self.thread.join(timeout=2)


def tip_angles(client: IgtlTracker, n: int) -> list[float]:
    out = []
    for _ in range(n):
        s = client.read()
        assert s.valid, s.detail
        assert s.base is not None and s.tip is not None
        r = bending_angle(s.base.position_m, s.base.rotation, s.tip.position_m, s.tip.rotation,
                          CONV)
        assert r.valid, r.detail
        out.append(r.angle_deg)
        time.sleep(0.01)
    return out


@pytest.fixture
def port() -> Iterator[int]:
    yield free_port()


def test_client_against_reference_cxx_server(server_exe: Path, port: int) -> None:
    server = CxxServer(server_exe, port)
    client = IgtlTracker(port=port, max_age_s=0.5)
    try:
        assert wait_for(lambda: client.read().valid, 5.0), (client.read().detail, client.last_error)
        # tangent method: from the rotations only, float32 on the wire
        angles = tip_angles(client, 20)
        assert max(abs(a - ANGLE_DEG) for a in angles) < 1e-5, angles
        s = client.read()
        base_mm, tip_mm = poses_mm()
        np.testing.assert_allclose(s.tip.position_m * 1e3, tip_mm[:3, 3], atol=1e-4)
        np.testing.assert_allclose(s.base.position_m * 1e3, base_mm[:3, 3], atol=1e-4)
        assert s.pair_skew_s == 0.0 and abs(s.source_time_s - time.time()) < 1.0
        # two 20 MiB IMAGEs and the STRINGs with non-UTF-8 names went by, all skipped
        assert wait_for(lambda: server.images() >= 3, 10.0), server.lines
        tip_angles(client, 5)
        assert client.ignored > 10
        assert (client.disconnects, client.malformed, client.decode_errors, client.crc_errors) \
            == (0, 0, 0, 0), client.last_error or client.last_malformed

        # the server restarts: the client notices, reconnects and tracks again
        server.stop()
        assert wait_for(lambda: not client.connected, 3.0)
        assert "not connected" in client.read().detail
        server = CxxServer(server_exe, port)
        assert wait_for(lambda: client.read().valid, 10.0), client.read().detail
        assert max(abs(a - ANGLE_DEG) for a in tip_angles(client, 5)) < 1e-5
        assert client.connects == 2 and client.disconnects == 1 and client.decode_errors == 0
        assert client._thread is not None and client._thread.is_alive()
    finally:
        client.close()
        server.stop()
    assert math.isfinite(client.read().age_s)
