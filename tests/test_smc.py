"""Sliding mode law (eq 3, 8, 9, 10): hand-worked values, signs, clipping, anti-windup."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from smactl.controller.core.smc import SmcGains, SmcState, sat, smc_step, switching_gain_bound
from smactl.controller.core.thermal import ThermalModel

TH = ThermalModel()  # h 0.637, γ 2.47, T∞ 20
PAPER = SmcGains()  # k 24, φ 40, λP 0, λI 3, anti-windup on
V_MAX = 4.0


def test_sat() -> None:
    assert sat(0.25) == 0.25 and sat(-0.9) == -0.9 and sat(1.0) == 1.0
    assert sat(3.0) == 1.0 and sat(-7.0) == -1.0 and sat(0.0) == 0.0


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_sat_is_bounded_odd_and_identity_inside(y: float) -> None:
    assert -1.0 <= sat(y) <= 1.0 and sat(-y) == -sat(y)
    if abs(y) <= 1.0:
        assert sat(y) == y


def test_eq10_hand_worked() -> None:
    state = SmcState(integral_k_s=2.0, temp_ref_prev_c=50.0)
    new, out = smc_step(
        PAPER, TH, state, temp_c=55.0, temp_ref_c=50.4, dt_s=0.02, v_max_volts=V_MAX
    )
    # Ṫr = (50.4 − 50)/0.02 = 20 K/s;  T − Tr = 4.6 K;  ∫ = 2 + 4.6·0.02 = 2.092 K s
    # eq 3: u_eq = (20 − (−0.637·35) − 0)/2.47 = (20 + 22.295)/2.47 = 17.12348178 V²
    # eq 10: s = 3·2.092 + 4.6 = 10.876;  eq 9: u_sw = −24·10.876/40 = −6.5256 V²
    # u = 10.59788178 V² → V = 3.25543881 V
    assert out.tr_dot_k_per_s == pytest.approx(20.0, abs=1e-9)
    assert new.integral_k_s == pytest.approx(2.092, abs=1e-12)
    assert out.u_eq == pytest.approx(42.295 / 2.47, abs=1e-9)
    assert out.s == pytest.approx(10.876, abs=1e-9)
    assert out.u_sw == pytest.approx(-6.5256, abs=1e-9)
    assert out.u == pytest.approx(42.295 / 2.47 - 6.5256, abs=1e-9)
    assert out.volts == pytest.approx(math.sqrt(10.597881781376518), abs=1e-9)
    assert new.temp_ref_prev_c == 50.4


def test_eq3_with_lambda_p_and_first_step() -> None:
    gains = SmcGains(lambda_p=2.0)
    _, out = smc_step(
        gains, TH, SmcState(), temp_c=55.0, temp_ref_c=50.4, dt_s=0.02, v_max_volts=V_MAX
    )
    # first step: no previous Tr, so Ṫr = 0;  u_eq = (0 + 22.295 − 2·4.6)/2.47 = 13.095/2.47
    assert out.tr_dot_k_per_s == 0.0
    assert out.u_eq == pytest.approx(13.095 / 2.47, abs=1e-9)


def test_eq9_outside_boundary_layer() -> None:
    # T − Tr = −50 K, ∫ = −1 − 50·0.02 = −2: s = 3·(−2) − 50 = −56 → |s/φ| = 1.4 > 1 → u_sw = +k
    state = SmcState(integral_k_s=-1.0, temp_ref_prev_c=80.0)
    _, out = smc_step(SmcGains(anti_windup=False), TH, state, 30.0, 80.0, 0.02, v_max_volts=V_MAX)
    assert out.s == pytest.approx(-56.0)
    assert out.u_sw == pytest.approx(24.0)


def test_tr_dot_filter() -> None:
    gains = SmcGains(tr_dot_tau_s=0.08)
    state = SmcState(temp_ref_prev_c=50.0, tr_dot_k_per_s=10.0)
    _, out = smc_step(gains, TH, state, 50.0, 50.4, 0.02, V_MAX)
    # raw Ṫr = 20; α = 0.02/(0.08 + 0.02) = 0.2; filtered = 10 + 0.2·(20 − 10) = 12
    assert out.tr_dot_k_per_s == pytest.approx(12.0)


@given(
    temp_ref_c=st.floats(25.0, 75.0),
    offset=st.floats(0.1, 20.0),
    integral=st.floats(-5.0, 5.0),
)
def test_colder_than_reference_heats_more(
    temp_ref_c: float, offset: float, integral: float
) -> None:
    state = SmcState(integral_k_s=integral, temp_ref_prev_c=temp_ref_c)
    below = smc_step(PAPER, TH, state, temp_ref_c - offset, temp_ref_c, 0.02, 100.0)[1]
    above = smc_step(PAPER, TH, state, temp_ref_c + offset, temp_ref_c, 0.02, 100.0)[1]
    assert below.u > above.u
    assert below.s < above.s and below.u_sw >= above.u_sw
    assert below.volts >= above.volts


@given(temp_c=st.floats(-20.0, 200.0), temp_ref_c=st.floats(-20.0, 200.0))
def test_volts_within_limits(temp_c: float, temp_ref_c: float) -> None:
    state = SmcState(integral_k_s=0.0, temp_ref_prev_c=60.0)
    _, out = smc_step(PAPER, TH, state, temp_c, temp_ref_c, 0.02, V_MAX)
    assert 0.0 <= out.volts <= V_MAX
    assert out.volts == pytest.approx(math.sqrt(min(max(out.u, 0.0), V_MAX**2)))


def test_clips_both_ways() -> None:
    cold = smc_step(PAPER, TH, SmcState(), 20.0, 90.0, 0.02, V_MAX)[1]  # u ≫ 16
    hot = smc_step(PAPER, TH, SmcState(), 90.0, 20.0, 0.02, V_MAX)[1]  # u < 0
    assert cold.u > V_MAX**2 and cold.volts == V_MAX
    assert hot.u < 0 and hot.volts == 0.0


def test_anti_windup_holds_integral_while_saturated() -> None:
    state = SmcState(integral_k_s=1.5, temp_ref_prev_c=90.0)
    # far below the reference: u > u_max and T − Tr < 0 → integral held
    held, out = smc_step(PAPER, TH, state, 30.0, 90.0, 0.02, V_MAX)
    assert out.volts == V_MAX and held.integral_k_s == 1.5
    # far above the reference: u < 0 and T − Tr > 0 → held too
    state_hot = SmcState(integral_k_s=1.5, temp_ref_prev_c=30.0)
    held_hot, out_hot = smc_step(PAPER, TH, state_hot, 90.0, 30.0, 0.02, V_MAX)
    assert out_hot.volts == 0.0 and held_hot.integral_k_s == 1.5
    # without anti-windup the integral winds: 1.5 + (30 − 90)·0.02 = 0.3
    wound, _ = smc_step(SmcGains(anti_windup=False), TH, state, 30.0, 90.0, 0.02, V_MAX)
    assert wound.integral_k_s == pytest.approx(0.3)
    # not saturated: it integrates (1.5 + 1·0.02)
    free, out_free = smc_step(PAPER, TH, SmcState(1.5, 50.0), 51.0, 50.0, 0.02, V_MAX)
    assert 0.0 < out_free.volts < V_MAX and free.integral_k_s == pytest.approx(1.52)


def test_anti_windup_integrates_back_out_of_saturation() -> None:
    # saturated high but the error already points back (T above Tr): the integral moves
    state = SmcState(integral_k_s=-20.0, temp_ref_prev_c=50.0)
    new, out = smc_step(PAPER, TH, state, 51.0, 50.0, 0.02, V_MAX)
    assert out.volts == V_MAX  # s = 3·(−19.98) + 1 = −58.94 → u_sw = +24
    assert new.integral_k_s == pytest.approx(-19.98)


def test_eq8_switching_gain_bound() -> None:
    # k ≥ ĝ⁻¹ G (F + η) + (G − 1)|u_eq| = 1.5·(10 + 2)/2 + 0.5·8 = 9 + 4 = 13
    assert switching_gain_bound(2.0, 1.5, 10.0, 2.0, 8.0) == pytest.approx(13.0)
    # G = 1 (exact ĝ): k ≥ (F + η)/ĝ = (11.3·0.637 + 0.1)/2.47 for the paper's 11.3 K
    assert switching_gain_bound(2.47, 1.0, 11.3 * 0.637, 0.1, 99.0) == pytest.approx(
        (11.3 * 0.637 + 0.1) / 2.47
    )
