"""`smactl identify step --config FILE` through the real daemon loop against `smactl sim`.

Two processes as on the bench: the simulator (plant + virtual MCU on a pty + OpenIGTLink server
on loopback) and `smactl identify` running the open-loop profile through `run_daemon`. The
checks read the MCAP log the run wrote: the open-loop volts on /control, the profile attached,
the loop stopped by the profile, and the analysis ran on that log. (The identification's
accuracy is tested in lockstep by tests/test_identify_cli.py and test_identification.py.)
"""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import yaml

from smactl.controller.runlog.mcaplog import Topics
from smactl.controller.runlog.mcapread import is_complete, read_attachment, read_messages
from tests.net_helpers import free_port

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

REPO = pathlib.Path(__file__).resolve().parent.parent
PY = sys.executable
VOLTS, HOLD_S, OFF_S = 3.3, 8.0, 8.0



def bench_config(folder: pathlib.Path) -> pathlib.Path:
    """config/sim.yaml with a private pty path, tracker port and log folder; no HRNN model
    (an open-loop run must not need one)."""
    cfg = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
    cfg["controller"]["hrnn_model"] = str(folder / "no-such-model.json")
    cfg["tracker"]["port"] = free_port()
    cfg["mcu"]["port"] = str(folder / "mcu")
    cfg["log"]["folder"] = str(folder / "logs")
    cfg["sim"]["plant"] = str(REPO / "config" / "plant.yaml")
    path = folder / "bench.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def wait_ready(sim: subprocess.Popen[str], timeout_s: float = 30.0) -> None:
    import select
    import time

    deadline = time.monotonic() + timeout_s
    assert sim.stdout is not None
    while time.monotonic() < deadline:
        ready, _, _ = select.select([sim.stdout], [], [], 0.2)
        if ready:
            line = sim.stdout.readline()
            if line.startswith("ready"):
                return
            if not line and sim.poll() is not None:
                break
    raise AssertionError(f"smactl sim not ready (exit {sim.poll()})")


def test_identify_step_through_the_daemon(tmp_path: pathlib.Path) -> None:
    config = bench_config(tmp_path)
    sim = subprocess.Popen([PY, "-m", "smactl", "sim", "--config", str(config)],
                           cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                           text=True)
    try:
        wait_ready(sim)
        out_json = tmp_path / "step.json"
        run = subprocess.run(
            [PY, "-m", "smactl", "identify", "step", "--config", str(config),
             "--volts", str(VOLTS), "--hold", str(HOLD_S), "--off", str(OFF_S),
             "--no-progress", "--json", str(out_json)],
            cwd=REPO, capture_output=True, text=True, timeout=120)
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    assert "open-loop profile finished" in run.stderr  # the profile ended the loop
    result = json.loads(out_json.read_text())
    log = pathlib.Path(result["log"])
    assert log.parent == tmp_path / "logs" and is_complete(log)
    assert math.isfinite(result["h_per_s"]) and result["h_per_s"] > 0
    assert result["h_method"] and math.isfinite(result["h_eq25_per_s"])

    # the profile is in the log, the (absent) HRNN model is not
    profile = yaml.safe_load(read_attachment(log, "openloop.yaml") or b"")
    assert profile["openloop"] == {"kind": "step", "volts": VOLTS, "hold_s": HOLD_S,
                                   "off_s": OFF_S}
    assert read_attachment(log, "hrnn_model.json") is None

    ctrl = [m for _, _, m in read_messages(log, [Topics.CONTROL]) if "cycle" in m]
    assert {m["controller"] for m in ctrl} == {"openloop"}
    armed = [m for m in ctrl if m["safety"] == "armed"]
    volts = np.array([m["volts"] for m in armed])
    on = volts[volts > 0]
    # the open-loop volts reach the MCU: VOLTS for HOLD_S (50 Hz), then 0 for OFF_S
    assert on.size == pytest.approx(HOLD_S * 50, abs=2) and np.all(on == VOLTS)
    first_on = int(np.argmax(volts > 0))
    assert np.all(volts[first_on:first_on + on.size] == VOLTS)
    assert np.all(volts[first_on + on.size:] == 0.0)
    # every slot of the profile ran, but an overrun (a loaded machine) skips a slot and the
    # profile's time moves on by its dt: one cycle fewer per skipped slot
    timing = [m for _, _, m in read_messages(log, [Topics.TIMING]) if "cycle" in m]
    overruns = int(timing[-1]["overruns"]) if timing else 0
    assert len(ctrl) >= (HOLD_S + OFF_S) * 50 - overruns, (len(ctrl), overruns)
    duty = np.array([m["duty"] for m in armed])[volts > 0]
    assert np.allclose(duty, (VOLTS / 5.0) ** 2)  # duty = V²/Vs², Vs = 5 V (config/sim.yaml)
    # the beam bent while heated: the analysis had a real step to work on
    angle = [m for _, _, m in read_messages(log, [Topics.ANGLE]) if "cycle" in m]
    measured = np.array([np.nan if m["measured_deg"] is None else m["measured_deg"]
                         for m in angle])
    assert np.nanmax(measured) - np.nanmin(measured[:10]) > 5.0
    # and the log alone replays the run (profile from the openloop.yaml attachment)
    from smactl.controller.runtime.replay import replay

    report = replay(log)
    assert report.identical, report.summary()
