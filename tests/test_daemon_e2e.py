"""End to end: `smactl sim` + `smactl run` as two processes over a real pty and a real socket.

The simulator (plant + virtual MCU on a pty + OpenIGTLink server on loopback) and the daemon run
as separate processes, exactly as on the bench; only the config differs. The checks read the
daemon's MCAP log and the simulator's CSV of the plant's true state.
"""

from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import yaml

from smactl.controller.runlog.mcaplog import Topics
from smactl.controller.runlog.mcapread import is_complete, read_attachment, read_messages
from tests.net_helpers import free_port

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

REPO = pathlib.Path(__file__).resolve().parent.parent
SHIPPED_MODEL = REPO / "config" / "hrnn-default.json"
PY = sys.executable
RATE_HZ = 50.0

# RMS tracking error bound over the second period [10 s, 20 s) of the 0.1 Hz sine (5°..25°).
# Measured: 1.03° in lockstep on a simulated clock (same controller, plant and model) and
# 0.85–0.86° through the real pty and socket (tracker noise 1.4 mm / 0.1°, real-time jitter);
# 1.8° over [5 s, 12 s) of a shorter run, still settling. 3° leaves room for a loaded machine
# and is under a third of the sine's 10° amplitude, so a broken loop (wrong duty law, a stale
# or mis-scaled angle, a controller that is never stepped: errors of 5° and more) fails it.
RMS_BOUND_DEG = 3.0


def model_path() -> pathlib.Path:
    """The shipped model (config/hrnn-default.json), which the sim config uses too."""
    assert SHIPPED_MODEL.is_file(), f"{SHIPPED_MODEL} is missing: smactl train --sim -o it"
    return SHIPPED_MODEL



def write_config(folder: pathlib.Path, **safety: object) -> pathlib.Path:
    cfg = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
    cfg["controller"]["hrnn_model"] = str(model_path())
    cfg["tracker"]["port"] = free_port()
    cfg["mcu"]["port"] = str(folder / "mcu")
    # the MCU's own watchdog well above the daemon's stop time, so a zero duty seen at the MCU
    # after SIGTERM is the daemon's doing, not the firmware's command timeout
    cfg["mcu"]["command_timeout_ms"] = 1000
    cfg["log"]["folder"] = str(folder / "logs")
    cfg["sim"]["plant"] = str(REPO / "config" / "plant.yaml")
    cfg["safety"].update(safety)
    path = folder / "sim-test.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


class Proc:
    """A child process whose stdout/stderr lines are collected by threads."""

    def __init__(self, args: list[str], env: dict[str, str] | None = None) -> None:
        self.p = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, bufsize=1,
                                  env=None if env is None else {**os.environ, **env})
        self.lines: queue.Queue[str] = queue.Queue()
        self.out: list[str] = []
        self.err: list[str] = []
        for stream, sink in ((self.p.stdout, self.out), (self.p.stderr, self.err)):
            threading.Thread(target=self._pump, args=(stream, sink), daemon=True).start()

    def _pump(self, stream: object, sink: list[str]) -> None:
        for line in stream:  # type: ignore[attr-defined]
            sink.append(line)
            if sink is self.out:
                self.lines.put(line)

    def wait_line(self, prefix: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                if self.p.poll() is not None:
                    break
                continue
            if line.startswith(prefix):
                return line
        raise AssertionError(f"no {prefix!r} line; stderr: {''.join(self.err)[-3000:]}")

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
        try:
            return self.p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
            raise

    def text(self) -> str:
        return "".join(self.out) + "".join(self.err)


@dataclass
class Bench:
    folder: pathlib.Path
    config: pathlib.Path
    sim: Proc
    truth_csv: pathlib.Path

    def daemon(self, *extra: str, env: dict[str, str] | None = None) -> Proc:
        return Proc([PY, "-m", "smactl", "run", "--config", str(self.config), *extra],
                    env)

    def log_file(self) -> pathlib.Path:
        files = sorted((self.folder / "logs").glob("*.mcap"))
        assert len(files) == 1, files
        return files[0]

    def truth(self) -> np.ndarray:
        with self.truth_csv.open() as f:
            rows = list(csv.reader(f))[1:]
        return np.array([[float(x) for x in r] for r in rows if len(r) == 6])


def start_bench(folder: pathlib.Path, *sim_args: str, **safety: object) -> Bench:
    config = write_config(folder, **safety)
    truth = folder / "truth.csv"
    sim = Proc([PY, "-m", "smactl", "sim", "--config", str(config), "--csv", str(truth),
                "--csv-period", "0.005", *sim_args])
    sim.wait_line("ready", timeout_s=30)
    return Bench(folder, config, sim, truth)


@pytest.fixture
def bench(tmp_path: pathlib.Path) -> Iterator[Bench]:
    b = start_bench(tmp_path)
    yield b
    b.sim.stop()


def by_topic(path: pathlib.Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {t: [] for t in Topics.ALL}
    for topic, _t, payload in read_messages(path):
        out.setdefault(topic, []).append(payload)
    return out


def column(msgs: list[dict], key: str) -> np.ndarray:
    return np.array([math.nan if m.get(key) is None else float(m[key]) for m in msgs])


def check_complete_log(path: pathlib.Path, min_cycles: int) -> dict[str, list[dict]]:
    assert is_complete(path), f"{path} was not finished"
    msgs = by_topic(path)
    for topic in Topics.ALL:
        if topic not in (Topics.EVENTS, Topics.LOG, *Topics.PAIR_ONLY):
            assert len(msgs[topic]) >= min_cycles, (topic, len(msgs[topic]))
    causes = [e["cause"] for e in msgs[Topics.EVENTS]]
    assert causes[0] == "start" and "armed" in causes and causes[-1] == "stop", causes
    assert b"controller:" in read_attachment(path, "config.yaml")
    model = json.loads(read_attachment(path, "hrnn_model.json"))
    assert model == json.loads(model_path().read_text())  # the log alone replays the run
    final = msgs[Topics.MCU][-1]
    assert final.get("final") and final["fresh"] and final["applied_duty"] == 0.0, final
    return msgs


def test_tracks_a_sine_over_pty_and_socket(bench: Bench) -> None:
    daemon = bench.daemon("--duration", "20")
    code = daemon.p.wait(timeout=90)
    assert code == 0, daemon.text()[-3000:]
    msgs = check_complete_log(bench.log_file(), min_cycles=int(0.98 * 20 * RATE_HZ))

    angle = msgs[Topics.ANGLE]
    t = column(angle, "t_s")
    err = column(angle, "measured_deg") - column(angle, "reference_deg")
    w = (t >= 10.0) & (t < 20.0)
    rms = float(np.sqrt(np.nanmean(err[w] ** 2)))
    print(f"RMS tracking error over [10, 20) s: {rms:.3f} deg")
    assert rms < RMS_BOUND_DEG
    assert np.all(column(angle, "valid")[w] == 1.0)

    timing = msgs[Topics.TIMING]
    cycles = len(timing)
    overruns = int(timing[-1]["overruns"])
    lateness = column(timing, "lateness_ms")
    print(f"cycles {cycles}, overruns {overruns}, lateness p50 {np.percentile(lateness, 50):.3f}"
          f" p99 {np.percentile(lateness, 99):.3f} ms")
    assert overruns <= 0.01 * cycles, "overrun storm"
    ctrl = msgs[Topics.CONTROL]
    assert {m["safety"] for m in ctrl[1:]} == {"armed"}  # no fault in a clean run
    # the MCU applies the commanded duty (to its PWM's 1/1024 step: protocol v2 reports the
    # applied, quantised duty) whenever it answered in time
    mcu = msgs[Topics.MCU][: len(ctrl)]
    fresh = column(mcu, "fresh") == 1.0
    print(f"MCU replies in time: {fresh.sum()} of {fresh.size}")
    assert fresh.mean() > 0.98
    diff = np.abs(column(ctrl, "duty") - column(mcu, "applied_duty"))[fresh]
    assert np.max(diff) <= 1.0 / 1024 + 1e-9
    assert np.max(column(ctrl, "duty")) > 0.2  # it did heat
    # the plant (truth CSV of the other process) ends unheated: zero duty was applied last
    truth = bench.truth()
    assert truth[-1, 2] == 0.0


class NotifySocket:
    """A stand-in for systemd's $NOTIFY_SOCKET: collects (time, datagram) in a thread."""

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.2)
        self.got: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            self.got.append((time.monotonic(), data.decode()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def times(self, field: str) -> list[float]:
        return [t for t, d in self.got if field in d.split("\n")]


def test_sigterm_mid_run_zero_duty_and_complete_file(bench: Bench) -> None:
    notify = NotifySocket(bench.folder / "notify.sock")
    try:
        daemon = bench.daemon(env={"NOTIFY_SOCKET": str(notify.path),
                                   "WATCHDOG_USEC": "2000000"})
        time.sleep(9.0)  # armed and heating by now (mid-way up the sine)
        assert daemon.p.poll() is None, daemon.text()[-3000:]
        t_term = time.monotonic()
        daemon.p.send_signal(signal.SIGTERM)
        code = daemon.p.wait(timeout=10)
        t_exit = time.monotonic()
        time.sleep(0.1)
    finally:
        notify.close()
    assert code == 0, daemon.text()[-3000:]
    print(f"SIGTERM to exit: {1e3 * (t_exit - t_term):.0f} ms")

    # systemd protocol: READY once, WATCHDOG at half of WATCHDOG_USEC from the loop, STATUS,
    # STOPPING after the signal
    ready, stopping = notify.times("READY=1"), notify.times("STOPPING=1")
    assert len(ready) == 1 and len(stopping) == 1 and stopping[0] >= t_term
    pets = np.array(notify.times("WATCHDOG=1"))
    assert pets.size >= 7 and pets[0] >= ready[0]
    assert np.max(np.diff(pets)) < 1.2  # every ~1 s (half of 2 s), never near the timeout
    statuses = [d for _, d in notify.got if d.startswith("STATUS=cycles=")]
    assert statuses and "link=ok" in statuses[-1] and "safety=armed" in statuses[-1]
    # every cycle the daemon had run by its last STATUS (at most a second before SIGTERM) is in
    # the finished log; the daemon's start-up on a loaded machine (imports, the model's inverse
    # tables, the handshake) took 1–2.5 s of the 9 s, so a wall-clock count would be a guess
    ran = int(statuses[-1].split("cycles=")[1].split()[0])
    assert ran >= 5 * RATE_HZ, statuses[-1]  # it ran for seconds, armed
    msgs = check_complete_log(bench.log_file(), min_cycles=ran)
    assert "SIGTERM" in msgs[Topics.EVENTS][-1]["message"]

    time.sleep(0.3)  # let the sim write a few more CSV rows
    truth = bench.truth()
    mono, duty = truth[:, 1], truth[:, 2]
    before = duty[(mono > t_term - 0.5) & (mono < t_term)]
    assert before.size and np.max(before) > 0.0, "not heating when stopped: test would be vacuous"
    after = mono >= t_term
    first_zero = mono[after][np.argmax(duty[after] == 0.0)]
    assert np.all(duty[after][mono[after] >= first_zero] == 0.0)
    # the daemon's zero, well before the MCU's own 1 s command watchdog would act
    assert first_zero - t_term < 0.3, f"duty reached 0 {first_zero - t_term:.3f} s after SIGTERM"


def cycles_where(msgs: list[dict], pred: object) -> list[int]:
    return [m["cycle"] for m in msgs if pred(m)]  # type: ignore[operator]


def test_tracker_dropout_and_link_loss_zero_duty_then_recover(tmp_path: pathlib.Path) -> None:
    stale = 3
    b = start_bench(tmp_path, "--dropout", "6:7", "--unplug", "11:12",
                    max_stale_cycles=stale, rearm="auto", rearm_clear_cycles=25)
    try:
        daemon = b.daemon("--duration", "17")
        code = daemon.p.wait(timeout=90)
    finally:
        sim_code = b.sim.stop()
    assert code == 0, daemon.text()[-3000:]
    assert sim_code == 0
    msgs = check_complete_log(b.log_file(), min_cycles=int(0.9 * 17 * RATE_HZ))
    events = msgs[Topics.EVENTS]
    ctrl = {m["cycle"]: m for m in msgs[Topics.CONTROL]}
    causes = [(e["level"], e["cause"]) for e in events]
    print(causes)

    # tracker dropout: held for `stale` cycles, then zero duty; recovery after it returns
    invalid = cycles_where(msgs[Topics.TRACKER], lambda m: not m["valid"])
    assert invalid, "the dropout did not reach the daemon"
    first_bad = invalid[0]
    fault = next(e for e in events if e["cause"] == "tracker_invalid" and e["level"] == "error")
    assert fault["cycle"] - first_bad <= stale, (fault["cycle"], first_bad)
    assert ctrl[fault["cycle"]]["volts"] == 0.0 and ctrl[fault["cycle"]]["safety"] == "fault"
    # held: until the fault the controller ran on the last good angle (its volts are its own:
    # the tuned IISMC of config/sim.yaml may ask 0 V on any cycle)
    angle = {m["cycle"]: m for m in msgs[Topics.ANGLE]}
    held = range(first_bad, fault["cycle"])
    assert len(held) >= 1
    for c in held:
        assert angle[c]["held"] and angle[c]["used_deg"] is not None, angle[c]
        assert ctrl[c]["safety"] == "armed", ctrl[c]
    rearms = [e for e in events if e["cause"] == "rearm"]
    assert rearms and rearms[0]["cycle"] > invalid[-1], "no re-arm after the tracker returned"
    # every cycle between the fault and the re-arm commanded zero
    for c in range(fault["cycle"], rearms[0]["cycle"] + 1):
        assert ctrl[c]["volts"] == 0.0

    # link loss: zero duty at once, recovery (the link reconnects, the MCU re-arms)
    link_fault = next(e for e in events if e["cause"] == "mcu_link" and e["level"] == "error")
    assert link_fault["cycle"] > rearms[0]["cycle"]
    later = [e for e in rearms if e["cycle"] > link_fault["cycle"]]
    assert later, f"no recovery after the link came back: {causes}"
    for c in range(link_fault["cycle"], later[0]["cycle"] + 1):
        assert ctrl[c]["volts"] == 0.0
    last = list(ctrl.values())[-50:]
    assert all(m["safety"] == "armed" for m in last) and max(m["volts"] for m in last) > 0


def test_kill9_loses_at_most_a_second_and_next_start_recovers(bench: Bench) -> None:
    daemon = bench.daemon()
    time.sleep(7.0)
    assert daemon.p.poll() is None, daemon.text()[-3000:]
    daemon.p.kill()  # SIGKILL: no shutdown at all
    kill_wall_ns = time.time_ns()
    daemon.p.wait(timeout=10)
    crashed = bench.log_file()
    assert not is_complete(crashed)
    # what is readable ends at most ~1 s (log.flush_period_s) before the kill
    times = [t for _, t, _ in read_messages(crashed, [Topics.TIMING])]
    lost_s = (kill_wall_ns - max(times)) / 1e9
    print(f"kill -9: {len(times)} cycles readable, {lost_s:.2f} s lost")
    assert len(times) > 3 * RATE_HZ
    assert lost_s < 1.0 + 0.3  # flush period + a cycle + scheduling slack

    # the next start recovers it (and then logs its own complete run)
    again = bench.daemon("--duration", "2")
    assert again.p.wait(timeout=60) == 0, again.text()[-3000:]
    assert "recovered an unfinished log" in again.text()
    files = sorted((bench.folder / "logs").glob("*.mcap"))
    assert len(files) == 2 and all(is_complete(f) for f in files), files
    assert (crashed.parent / (crashed.name + ".partial")).exists()
    assert len(by_topic(crashed)[Topics.TIMING]) == len(times)  # nothing lost in recovery


@pytest.mark.simavr
def test_tracks_a_sine_with_the_real_firmware_in_simavr(
    tmp_path: pathlib.Path, simavr_build: dict[str, pathlib.Path]
) -> None:
    """The same daemon and config against the real firmware ELF under simavr (`--mcu simavr`):
    the PWM duty the simulated ATmega328P applies heats the plant."""
    b = start_bench(tmp_path, "--mcu", "simavr")
    try:
        daemon = b.daemon("--duration", "15")
        code = daemon.p.wait(timeout=90)
        assert code == 0, daemon.text()[-3000:]
        msgs = check_complete_log(b.log_file(), min_cycles=int(0.98 * 15 * RATE_HZ))
    finally:
        b.sim.stop()
    angle = msgs[Topics.ANGLE]
    t = column(angle, "t_s")
    err = column(angle, "measured_deg") - column(angle, "reference_deg")
    w = (t >= 8.0) & (t < 15.0)
    rms = float(np.sqrt(np.nanmean(err[w] ** 2)))
    print(f"simavr: RMS tracking error over [8, 15) s: {rms:.3f} deg")
    assert rms < RMS_BOUND_DEG
    ctrl, mcu = msgs[Topics.CONTROL], msgs[Topics.MCU][: len(msgs[Topics.CONTROL])]
    fresh = column(mcu, "fresh") == 1.0
    assert fresh.mean() > 0.9, fresh.mean()  # replies within the link's 12 ms budget
    diff = np.abs(column(ctrl, "duty") - column(mcu, "applied_duty"))[fresh]
    # the firmware applied what the daemon commanded, to its PWM's step (protocol v2 reports
    # the applied, quantised duty)
    assert np.max(diff) <= 1.0 / 1024 + 1e-9
    assert b.truth()[-1, 2] == 0.0  # and the plant ends unheated
