"""The antagonistic pair end to end: `smactl sim` + `smactl run` with config/sim-pair.yaml.

Two processes over a real pty and a real socket, as for one tendon (tests/test_daemon_e2e.py):
the simulator runs the pair plant (config/plant-pair.yaml) behind the virtual MCU — or the real
firmware in simavr — and the daemon drives both PWM channels with the antagonistic IISMC in one
SET_DUTY2 frame per cycle. The checks read the daemon's log (its per-tendon channels) and the
simulator's CSV of the plant's true state, and replay the log through the one cycle.
"""

from __future__ import annotations

import csv
import pathlib

import numpy as np
import pytest
import yaml

from smactl.controller.runlog.mcaplog import Topics
from smactl.controller.runlog.mcapread import is_complete, read_attachment
from smactl.controller.runtime.replay import replay
from tests.net_helpers import free_port
from tests.test_daemon_e2e import PY, REPO, Proc, by_topic, column

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

RATE_HZ = 50.0
DURATION_S = 30.0
# RMS error bound over [5, 30) s of the 0.05 Hz sine −20…+20° (a period and a quarter, after the
# rise from straight). Measured in lockstep with the same controller (config/sim-pair.yaml's
# tuned gains), plant and tracker noise: 0.12° over the second period (`smactl demo
# --controller pair-iismc`; 0.80° with the untuned law); through the daemon 0.16–0.18°; the
# real pty, socket and scheduling add jitter. 3° is 15 % of the amplitude: a pair driven on
# one channel, with swapped channels or a stale angle, cannot follow the negative half at all
# (errors of 10–20° there).
RMS_BOUND_DEG = 3.0


def write_config(folder: pathlib.Path) -> pathlib.Path:
    cfg = yaml.safe_load((REPO / "config" / "sim-pair.yaml").read_text())
    for key in ("hrnn_model",):
        cfg["controller"][key] = str(REPO / "config" / cfg["controller"][key])
    pi = cfg["controller"]["pair_iismc"]
    pi["hrnn_model_b"] = str(REPO / "config" / pi["hrnn_model_b"])
    cfg["tracker"]["port"] = free_port()
    cfg["mcu"]["port"] = str(folder / "mcu")
    cfg["mcu"]["command_timeout_ms"] = 1000
    cfg["log"]["folder"] = str(folder / "logs")
    cfg["sim"]["plant"] = str(REPO / "config" / "plant-pair.yaml")
    path = folder / "sim-pair-test.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def truth(path: pathlib.Path) -> np.ndarray:
    with path.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t_s", "mono_s", "duty", "volts", "temp_c", "angle_deg", "duty_b",
                       "volts_b", "temp_b_c"], rows[0]
    return np.array([[float(x) for x in r] for r in rows[1:] if len(r) == 9])


def run_pair(tmp_path: pathlib.Path, *sim_args: str) -> tuple[pathlib.Path, np.ndarray]:
    config = write_config(tmp_path)
    truth_csv = tmp_path / "truth.csv"
    sim = Proc([PY, "-m", "smactl", "sim", "--config", str(config), "--csv", str(truth_csv),
                "--csv-period", "0.01", *sim_args])
    try:
        sim.wait_line("ready", timeout_s=30)
        daemon = Proc([PY, "-m", "smactl", "run", "--config", str(config), "--duration",
                       str(DURATION_S)])
        code = daemon.p.wait(timeout=120)
        assert code == 0, daemon.text()[-3000:]
    finally:
        sim.stop()
    logs = sorted((tmp_path / "logs").glob("*.mcap"))
    assert len(logs) == 1, logs
    return logs[0], truth(truth_csv)


def check_pair_run(log: pathlib.Path, plant: np.ndarray, min_fresh: float) -> None:
    assert is_complete(log)
    msgs = by_topic(log)
    n_min = int(0.97 * DURATION_S * RATE_HZ)
    for topic in (Topics.ANGLE, Topics.CONTROL, Topics.MCU, Topics.TENDON_A, Topics.TENDON_B):
        assert len(msgs[topic]) >= n_min, (topic, len(msgs[topic]))
    assert read_attachment(log, "hrnn_model.json") and read_attachment(log, "hrnn_model_b.json")

    angle = msgs[Topics.ANGLE]
    t = column(angle, "t_s")
    err = column(angle, "measured_deg") - column(angle, "reference_deg")
    w = (t >= 5.0) & (t < DURATION_S)
    rms = float(np.sqrt(np.nanmean(err[w] ** 2)))
    print(f"pair: RMS tracking error over [5, {DURATION_S:g}) s: {rms:.3f} deg")
    assert rms < RMS_BOUND_DEG
    ctrl = msgs[Topics.CONTROL]
    assert {m["controller"] for m in ctrl} == {"pair-iismc"}
    assert {m["safety"] for m in ctrl[1:]} == {"armed"}

    # each tendon: commanded on its own channel, applied by the MCU as commanded (to the PWM's
    # 1/1024 step) whenever it answered in time, and each heated in its half of the sine
    tend_a, tend_b = msgs[Topics.TENDON_A], msgs[Topics.TENDON_B]
    mcu = msgs[Topics.MCU][: len(ctrl)]
    fresh = column(mcu, "fresh") == 1.0
    print(f"MCU replies in time: {fresh.mean():.3f}")
    assert fresh.mean() > min_fresh
    for tend, applied in ((tend_a, "applied_duty"), (tend_b, "applied_duty_b")):
        n = min(len(tend), len(mcu))
        f = fresh[:n]
        diff = np.abs(column(tend, "duty")[:n] - column(mcu[:n], applied))[f]
        assert np.max(diff) <= 1.0 / 1024 + 1e-9, applied
    np.testing.assert_array_equal(column(tend_a, "duty"), column(ctrl, "duty")[: len(tend_a)])
    ref = column(angle, "reference_deg")
    duty_a = column(tend_a, "duty")[: ref.size]
    duty_b = column(tend_b, "duty")[: ref.size]
    up, down = (ref > 5.0) & w[: ref.size], (ref < -5.0) & w[: ref.size]
    # A pulls towards +, B towards −; the idle one holds its bias (~2.7 V, duty ~0.3)
    assert np.mean(duty_a[up]) > np.mean(duty_b[up]) and np.max(duty_a[up]) > 0.5
    assert np.mean(duty_b[down]) > np.mean(duty_a[down]) and np.max(duty_b[down]) > 0.5
    # the never-both-high rule held on every cycle (the controller's bias cut, the supervisor's
    # co-contraction limit of 3 V)
    volts_a, volts_b = column(tend_a, "volts"), column(tend_b, "volts")
    n = min(volts_a.size, volts_b.size)
    assert not np.any((volts_a[:n] > 3.0 + 1e-9) & (volts_b[:n] > 3.0 + 1e-9))

    # the plant (the other process) bent both ways and ends unheated on both channels
    assert plant[:, 5].max() > 15.0 and plant[:, 5].min() < -15.0
    assert plant[-1, 2] == 0.0 and plant[-1, 6] == 0.0

    # the log alone replays the pair's run through the one cycle, both channels compared
    report = replay(log)
    print(report.summary())
    assert report.identical, report.summary()


def test_pair_tracks_both_ways_over_pty_and_socket(tmp_path: pathlib.Path) -> None:
    log, plant = run_pair(tmp_path)
    check_pair_run(log, plant, min_fresh=0.98)


@pytest.mark.simavr
def test_pair_with_the_real_firmware_in_simavr(
    tmp_path: pathlib.Path, simavr_build: dict[str, pathlib.Path]
) -> None:
    """The same daemon and config against the real v4 firmware (both Timer1 channels)."""
    log, plant = run_pair(tmp_path, "--mcu", "simavr")
    check_pair_run(log, plant, min_fresh=0.9)
