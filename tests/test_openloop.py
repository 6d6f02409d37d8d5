"""Open-loop voltage profiles behind the Controller interface (controller/openloop.py)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.core.openloop import PHASES, OpenLoop, RampProfile, StepProfile, TableProfile
from controller.core.references import Reference
from controller.runtime.lockstep import run_lockstep
from sim.plant.hem import Plant

DT = 0.02


def play(ctrl: OpenLoop, angles: list[float]) -> tuple[np.ndarray, np.ndarray]:
    state = ctrl.initial_state()
    volts, phases = [], []
    for a in angles:
        state, v, d = ctrl.step(state, a, 123.0, DT)
        assert d["volts_cmd"] == v
        volts.append(v)
        phases.append(d["phase"])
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


def test_runs_in_lockstep_like_any_controller() -> None:
    ctrl = OpenLoop(StepProfile(3.4, hold_s=10.0, off_s=2.0))
    r = run_lockstep(ctrl, Plant(seed=0), Reference("constant"), ctrl.duration_s, DT)
    assert r.controller == "openloop" and r.time_s.size == 600
    assert r.true_deg[499] > 20.0  # the step bent the beam
    assert np.all(r.volts[500:] == 0.0)
