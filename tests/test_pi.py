"""PI baseline (kp 4.5 V/rad, ki 10 V/(rad s)): hand-worked values, clipping, anti-windup,
and the Controller interface of both controllers' PI wrapper."""

from __future__ import annotations

import math

import pytest

from smactl.controller.core.controllers import Pi
from smactl.controller.core.pi import PiGains, PiState, pi_step

PAPER = PiGains()
V_MAX = 4.0


def test_pi_hand_worked() -> None:
    new, out = pi_step(
        PAPER, PiState(0.1), angle_deg=10.0, angle_ref_deg=15.0, dt_s=0.02, v_max_volts=V_MAX
    )
    # e = 5° = 0.0872664626 rad; ∫ = 0.1 + 0.0872664626·0.02 = 0.1017453293 rad s
    # V = 4.5·0.0872664626 + 10·0.1017453293 = 0.3926990817 + 1.0174532925 = 1.4101523742 V
    assert out.error_rad == pytest.approx(math.radians(5.0))
    assert new.integral_rad_s == pytest.approx(0.1017453292519943)
    assert out.p_volts == pytest.approx(0.39269908169872414)
    assert out.i_volts == pytest.approx(1.017453292519943)
    assert out.volts == pytest.approx(1.4101523742186671)


def test_pi_clips_and_holds_integral_high() -> None:
    # e = 60° = 1.0472 rad: kp e = 4.712 V > 4 V and the error pushes up → integral held
    new, out = pi_step(PAPER, PiState(0.05), 0.0, 60.0, 0.02, V_MAX)
    assert out.volts == V_MAX and new.integral_rad_s == 0.05
    wound, _ = pi_step(PiGains(anti_windup=False), PiState(0.05), 0.0, 60.0, 0.02, V_MAX)
    assert wound.integral_rad_s == pytest.approx(0.05 + math.radians(60.0) * 0.02)


def test_pi_clips_and_holds_integral_low() -> None:
    new, out = pi_step(PAPER, PiState(0.05), 30.0, 10.0, 0.02, V_MAX)  # e = −20°: V < 0
    assert out.volts == 0.0 and new.integral_rad_s == 0.05


def test_pi_integrates_back_out_of_saturation() -> None:
    # saturated high by a large integral, but the error is negative: the integral decreases
    new, out = pi_step(PAPER, PiState(1.0), 20.0, 19.0, 0.02, V_MAX)
    assert out.volts == V_MAX
    assert new.integral_rad_s == pytest.approx(1.0 - math.radians(1.0) * 0.02)


def test_pi_controller_interface() -> None:
    c = Pi(v_max_volts=V_MAX)
    state = c.initial_state()
    volts_seen = []
    for _ in range(50):
        state, r = c.step(state, 10.0, 15.0, 0.02)
        volts_seen.append(r.volts)
        assert r.temp_obs_c is None and not r.finished
        assert r.volts == pytest.approx(r.diagnostics.p_volts + r.diagnostics.i_volts)
    # constant 5° error: the integral grows 0.0872664626·0.02 per step → V rises to
    # 4.5·0.0873 + 10·50·0.0873·0.02 = 0.3927 + 0.8727 = 1.2654 V after 50 steps
    assert volts_seen == sorted(volts_seen)
    assert volts_seen[-1] == pytest.approx(0.39269908169872414 + 10 * 50 * 0.0872664626 * 0.02)
    assert c.name == "pi"
