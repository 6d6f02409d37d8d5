"""Open-loop voltage profiles behind the Controller interface (controller/openloop.py)."""

from __future__ import annotations

import numpy as np
import pytest

from smactl.controller.core.openloop import PHASES, OpenLoop, RampProfile, StepProfile, TableProfile

DT = 0.02


def play(ctrl: OpenLoop, angles: list[float]) -> tuple[np.ndarray, np.ndarray]:
    state = ctrl.initial_state()
    volts, phases = [], []
    for a in angles:
        state, r = ctrl.step(state, a, 123.0, DT)
        v, d = r.volts, r.diagnostics
        assert d.volts_cmd == v and r.temp_obs_c is None
        assert r.finished == ctrl.finished(state)
        volts.append(v)
        phases.append(d.phase)
    return np.array(volts), np.array(phases)


def test_step_holds_then_switches_off() -> None:
    ctrl = OpenLoop(StepProfile(3.4, hold_s=1.0, off_s=0.5))
    v, ph = play(ctrl, [0.0] * 80)
    assert np.all(v[:50] == 3.4) and np.all(v[50:] == 0.0)
    assert np.all(ph[:50] == PHASES["on"]) and np.all(ph[50:] == PHASES["off"])
    assert ctrl.duration_s == 1.5


def test_ramp_rises_until_the_measured_angle_reaches_the_target_then_holds() -> None:
    ctrl = OpenLoop(RampProfile(rate_v_per_s=0.5, until_deg=10.0, start_volts=1.0, hold_s=0.2,
                                off_s=0.1))
    angles = [0.0] * 30 + [10.5] * 30  # the target is "measured" at sample 30 (t = 0.6 s)
    v, ph = play(ctrl, angles)
    np.testing.assert_allclose(v[:30], 1.0 + 0.5 * DT * np.arange(30))
    assert np.all(v[30:40] == v[29])  # held at the last ramp voltage for 0.2 s
    assert np.all(ph[30:40] == PHASES["hold"])
    assert np.all(v[40:] == 0.0)
    assert np.all(ph[40:45] == PHASES["off"]) and np.all(ph[45:] == PHASES["done"])


def test_ramp_ignores_nan_measurements_and_caps_at_max_volts() -> None:
    ctrl = OpenLoop(RampProfile(rate_v_per_s=10.0, until_deg=5.0, max_volts=2.0, hold_s=0))
    v, _ = play(ctrl, [float("nan")] * 20)
    assert v.max() == 2.0 and np.all(np.diff(v) >= 0)


def test_table_interpolates_the_breakpoints_and_ends_at_zero() -> None:
    ctrl = OpenLoop(TableProfile((0.0, 1.0, 2.0), (0.0, 2.0, 1.0)))
    v, ph = play(ctrl, [0.0] * 110)
    t = DT * np.arange(110)
    expect = np.where(t <= 2.0, np.interp(t, [0, 1, 2], [0, 2, 1]), 0.0)
    np.testing.assert_allclose(v, expect, atol=1e-12)
    assert ph[-1] == PHASES["done"]


def test_v_max_clamps_and_profiles_reject_bad_input() -> None:
    v, _ = play(OpenLoop(StepProfile(5.0, 1.0), v_max_volts=4.0), [0.0])
    assert v[0] == 4.0
    with pytest.raises(ValueError, match="volts"):
        StepProfile(-1.0, 1.0)
    with pytest.raises(ValueError, match="rate_v_per_s"):
        RampProfile(rate_v_per_s=0.0)
    with pytest.raises(ValueError, match="start at 0"):
        TableProfile((1.0, 2.0), (0.0, 1.0))


def test_runs_through_the_cycle_in_lockstep_and_stops_when_finished() -> None:
    from smactl.controller.workflows.identify import run_sim

    prof = StepProfile(3.4, hold_s=10.0, off_s=2.0)
    r, _ = run_sim(prof)
    # cycle 0 arms the supervisor (0 V); the profile then plays its 600 steps and ends
    assert r.controller == "openloop" and r.time_s.size == 601
    assert r.volts[0] == 0.0 and r.true_deg[500] > 20.0  # the step bent the beam
    np.testing.assert_allclose(r.volts[1:501], 3.4, atol=2e-3)  # MCU duty steps of 0.01 %
    assert np.all(r.volts[501:] == 0.0)
