"""`smactl sim` as a real process: what the plant sees when the MCU is unplugged, and what the
simulator prints when its tracker client goes away. Real pty (the host's McuLink drives the
virtual MCU), real socket (the daemon's IgtlTracker client), the plant's duty from --csv."""

from __future__ import annotations

import csv
import pathlib
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
import yaml

from smactl.drivers.mcu.link import McuLink, McuLinkConfig
from smactl.drivers.tracker.igtl import IgtlTracker
from tests.net_helpers import free_port, wait_for

pytestmark = pytest.mark.slow

REPO = pathlib.Path(__file__).resolve().parent.parent
DUTY = 0.23
UNPLUG = (2.0, 3.5)  # s after ready




class Sim:
    def __init__(self, folder: pathlib.Path, *extra: str) -> None:
        cfg = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
        cfg["tracker"]["port"] = free_port()
        cfg["mcu"]["port"] = str(folder / "mcu")
        cfg["controller"]["hrnn_model"] = str(REPO / "config" / "hrnn-default.json")
        cfg["sim"]["plant"] = str(REPO / "config" / "plant.yaml")
        self.config = cfg
        path = folder / "sim.yaml"
        path.write_text(yaml.safe_dump(cfg, sort_keys=False))
        self.csv_path = folder / "plant.csv"
        self.p = subprocess.Popen(
            [sys.executable, "-m", "smactl", "sim", "--config", str(path),
             "--csv", str(self.csv_path), "--csv-period", "0.01", *extra],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.out: list[str] = []
        self.err: list[str] = []
        for stream, sink in ((self.p.stdout, self.out), (self.p.stderr, self.err)):
            threading.Thread(target=self._pump, args=(stream, sink), daemon=True).start()
        assert wait_for(lambda: any(x.startswith("ready") for x in self.out), 20.0), (
            "".join(self.err))

    @staticmethod
    def _pump(stream: object, sink: list[str]) -> None:
        for line in stream:  # type: ignore[attr-defined]
            sink.append(line)

    def stop(self) -> int:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
        return self.p.wait(timeout=10)

    def rows(self) -> list[tuple[float, float, float]]:
        """(t_s since ready, time.monotonic(), applied duty) of the plant."""
        with open(self.csv_path, newline="") as f:
            return [(float(r["t_s"]), float(r["mono_s"]), float(r["duty"]))
                    for r in csv.DictReader(f)]


def test_unplug_zeroes_the_plant_at_once_and_replug_boots_disarmed(
    tmp_path: pathlib.Path,
) -> None:
    """Was: the plant stayed heated at the last duty (0.23) for the whole unplug window."""
    sim = Sim(tmp_path, "--unplug", f"{UNPLUG[0]}:{UNPLUG[1]}")
    # a 2 s command watchdog: a stall of this (shared, loaded) machine must not disarm the MCU
    # before the unplug; the unplug must zero the output by itself
    # (allow_arm=False: the link never re-arms by itself; lost after 0.1 s of silence, as the
    # v1 link's 5 missed cycles)
    try:
        link = McuLink(sim.config["mcu"]["port"], McuLinkConfig(
            auto_arm=False, allow_arm=False, degraded_after_s=0.06, lost_after_s=0.1,
            backoff_max_s=0.2, watchdog_timeout_ms=2000))
    except Exception:
        sim.stop()  # never leave the simulator running (it once ran on through a whole CI)
        raise
    try:
        link.connect()
        assert link.arm().ok
        t_ready = time.monotonic()
        # command 0.23 at 50 Hz through the unplug and 1 s past the replug, never re-arming
        while time.monotonic() - t_ready < UNPLUG[1] + 1.0:
            link.command(DUTY)
            time.sleep(0.02)
        after_replug = link.command(DUTY)
        # now arm again: the fresh MCU takes the duty
        assert wait_for(lambda: link.arm().ok and link.command(DUTY).ok, 3.0)
        armed_mono = time.monotonic()
        for _ in range(25):
            link.command(DUTY)
            time.sleep(0.02)
        last_mono = time.monotonic()
    finally:
        link.close()
        assert sim.stop() == 0, "".join(sim.err)
    text = "".join(sim.out)
    assert "unplugged" in text and "replugged" in text, text
    rows = sim.rows()
    before = [d for t, _, d in rows if 0.5 <= t < UNPLUG[0] - 0.05]
    during = [d for t, _, d in rows if UNPLUG[0] + 0.03 <= t < UNPLUG[1]]
    replugged = [d for t, _, d in rows if UNPLUG[1] <= t < UNPLUG[1] + 0.9]
    rearmed = [d for _, m, d in rows if armed_mono + 0.05 <= m <= last_mono]
    assert before and min(before) == pytest.approx(DUTY, abs=1e-3), sorted(set(before))
    assert during and max(during) == 0.0, sorted(set(during))  # USB power gone: zero at once
    assert replugged and max(replugged) == 0.0  # fresh boot: disarmed, commands not applied
    assert not after_replug.ok
    assert rearmed and min(rearmed) == pytest.approx(DUTY, abs=1e-3), sorted(set(rearmed))
    assert "Traceback" not in "".join(sim.err)


def test_tracker_client_disconnects_are_one_line_not_a_traceback(tmp_path: pathlib.Path) -> None:
    """Was: pyigtl's server printed a traceback at every daemon disconnect."""
    sim = Sim(tmp_path)
    tc = sim.config["tracker"]
    try:
        for _ in range(3):  # a daemon that restarts
            client = IgtlTracker(tc["host"], tc["port"], max_age_s=0.5)
            assert wait_for(lambda c=client: c.read().valid, 5.0), client.read().detail
            client.close()
            time.sleep(0.3)
        # and one that dies without closing cleanly mid-stream (RST)
        s = socket.create_connection((tc["host"], tc["port"]))
        s.recv(100)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\1\0\0\0\0\0\0\0")
        s.close()
        assert wait_for(lambda: sum("disconnected" in x for x in sim.err) >= 4, 5.0)
        client = IgtlTracker(tc["host"], tc["port"], max_age_s=0.5)  # still serving
        assert wait_for(lambda: client.read().valid, 5.0), client.read().detail
        client.close()
    finally:
        assert sim.stop() == 0
    err = "".join(sim.err)
    assert "Traceback" not in err, err
    lines = [x for x in sim.err if "tracker client" in x]
    assert sum("disconnected" in x for x in lines) >= 4 and sum("connected" in x for x in lines)
    assert all(x.startswith("sim: tracker client ") for x in lines), lines
