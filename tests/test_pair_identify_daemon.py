"""A tendon pair's open-loop run through the real daemon loop against `smactl sim` (the bench
path of pair commissioning): a step on tendon B with A held at a bias, over a real pty and a
real socket, the pair's two PWM channels in one frame. The checks read the MCAP log."""

from __future__ import annotations

import pathlib
import subprocess

import numpy as np
import pytest
import yaml

from smactl.controller.core.openloop import PairDrive, StepProfile
from smactl.controller.runlog.mcapread import is_complete, read_attachment
from smactl.controller.runlog.reader import read_run
from tests.test_identify_daemon import PY, REPO, wait_ready
from tests.test_pair_e2e import write_config

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

VOLTS, HOLD_S, OFF_S, HELD_V = 3.6, 6.0, 4.0, 2.0


def test_a_pair_step_through_the_daemon(tmp_path: pathlib.Path) -> None:
    from smactl.controller.runtime.replay import replay
    from smactl.controller.workflows.identify import run_daemon_and_log

    config = write_config(tmp_path)
    sim = subprocess.Popen([PY, "-m", "smactl", "sim", "--config", str(config)], cwd=REPO,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        wait_ready(sim)
        log = run_daemon_and_log(StepProfile(VOLTS, HOLD_S, OFF_S), config, "step",
                                 show_progress=False, drive=PairDrive("b", HELD_V))
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    assert is_complete(log)
    profile = yaml.safe_load(read_attachment(log, "openloop.yaml") or b"")
    assert profile["openloop"]["kind"] == "step" and profile["openloop"]["volts"] == VOLTS
    run = read_run(log)
    assert run.pair and run.controller == "pair-openloop"
    armed = np.isfinite(run.volts) & np.isfinite(run.volts_b) & (run.volts_b > 0)
    # B follows the profile (VOLTS for HOLD_S, 50 Hz), A stays at its hold the whole time
    on = run.volts_b[armed]
    assert on.size == pytest.approx(HOLD_S * 50, abs=3) and np.all(on == VOLTS)
    assert np.all(run.volts[np.isfinite(run.volts) & (run.volts > 0)] == HELD_V)
    assert np.nanmin(run.measured_deg) < -3.0  # B heated: the beam bent towards B
    report = replay(log)
    assert report.identical and report.controller == "pair-openloop", report.summary()


def test_the_bench_validation_runs_the_commissioned_config_through_the_daemon(
        tmp_path: pathlib.Path) -> None:
    """``commission.bench_validation_run`` (both validate stages' bench path) against `smactl
    sim`: a short ±5° sine through the daemon with the pair config, scored on the measured
    angle over the second period."""
    import types

    from smactl.controller.workflows import commission as co

    config = write_config(tmp_path)
    said: list[str] = []
    ctx = types.SimpleNamespace(out=tmp_path, cool_s=0.0, bench_s=0.0, say=said.append)
    sim = subprocess.Popen([PY, "-m", "smactl", "sim", "--config", str(config)], cwd=REPO,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        wait_ready(sim)
        run, rms, peak = co.bench_validation_run(ctx, config,  # type: ignore[arg-type]
                                                 ("sine", 0.25, -5.0, 5.0))
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    assert is_complete(run.path) and run.pair and run.controller == "pair-iismc"
    assert run.t_s[-1] - run.t_s[0] == pytest.approx(8.0, abs=0.5)  # two periods
    assert ctx.bench_s == pytest.approx(run.t_s[-1] - run.t_s[0])
    assert 0.0 < rms < 5.0 and peak >= 0.0  # measured, against a reference of ±5°
    assert yaml.safe_load((tmp_path / "validate.yaml").read_text())["reference"]["freq_hz"] == 0.25
    assert any("commissioned: wrote" in s for s in said)
