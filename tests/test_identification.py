"""Identification of h and γ (paper 2.7, 3.1; eqs 22-28) on formulas and on plant data."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from smactl.controller.ident import identification as ide
from smactl.sim.plant.hem import (
    Plant,
    PlantParams,
    angle_deg,
    initial_state,
    load_plant_params,
    perturb,
    simulate,
)

DT_S = 0.02  # the 50 Hz controller period
STEP_V = 3.4
T_SS_LAB_C = 60.0  # the lab's isothermal test temperature for the ramp procedure


# ---------------------------------------------------------------------------------------------
# Helpers: recorded runs in the daemon's convention and the lab's material data


def log_run(
    params: PlantParams, volts: np.ndarray, noisy: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t_s, volts, angle_deg, true temp_c) as the daemon logs them: row k = angle measured at
    t_k, then volts[k] commanded and held until t_{k+1}. ``noisy`` uses the plant's seeded
    tracker noise (Plant.measure_angle_deg)."""
    v = np.asarray(volts, dtype=float)
    t = DT_S * np.arange(len(v))
    if noisy:
        plant = Plant(params)
        angles, temps = np.empty(len(v)), np.empty(len(v))
        for k, vk in enumerate(v.tolist()):
            m = plant.measure_angle_deg()
            assert m is not None  # default config: no dropouts
            angles[k], temps[k] = m, plant.temp_c
            plant.step(vk, DT_S)
        return t, v, angles, temps
    temp, ang, _ = simulate(params, v, DT_S)
    a0 = angle_deg(params, initial_state(params))
    return t, v, np.r_[a0, ang[:-1]], np.r_[params.t_inf_c, temp[:-1]]


def material_heating_branch(params: PlantParams) -> ide.HeatingBranch:
    """The lab's material data: the tendon's angle for slow heating from cold, tabulated every
    0.5 K. Made on a separate, thermally slow copy of the plant (h = 0.005 1/s, heating at
    ≤ 0.5 K/s), so the h and γ of the plant under test play no part in it."""
    slow = dataclasses.replace(params, h_per_s=0.005, gamma_k_per_s_v2=0.005 * 100.0 / 16.0)
    temp, ang, _ = simulate(slow, np.full(3000, 4.0), 0.1)  # T → 120 °C, reaching 95 °C
    grid = np.arange(params.t_inf_c + 1.0, 95.0, 0.5)
    return ide.HeatingBranch(grid, np.maximum.accumulate(np.interp(grid, temp, ang)))


def step_volts(volts: float = STEP_V, hold_s: float = 20.0, off_s: float = 20.0) -> np.ndarray:
    return np.r_[np.full(round(hold_s / DT_S), volts), np.zeros(round(off_s / DT_S))]


def ramp_volts(seconds: float = 160.0, rate: float = 0.0245) -> np.ndarray:
    return rate * DT_S * np.arange(round(seconds / DT_S))


@pytest.fixture(scope="module")
def params() -> PlantParams:
    return load_plant_params()


@pytest.fixture(scope="module")
def branch(params: PlantParams) -> ide.HeatingBranch:
    return material_heating_branch(params)


def rel_err(est: float, true: float) -> float:
    return abs(est - true) / true


# ---------------------------------------------------------------------------------------------
# Formulas, hand-worked


def test_eq24_recovers_a_known_exponential() -> None:
    # T − 20 = 40 e^{−0.5 (t − 2)} after t_i = 2 s; before it T is held at 60 °C.
    t = np.arange(0.0, 12.0, 0.01)
    temp = np.where(t < 2.0, 60.0, 20.0 + 40.0 * np.exp(-0.5 * (t - 2.0)))
    assert ide.h_from_temperature(t, temp, 20.0, 2.0) == pytest.approx(0.5, rel=1e-9)
    # single point, eq 24 by hand: at t = 4 s, T = 20 + 40/e → h = −ln(1/e)/2 = 0.5
    fit = ide.log_decay_fit(t, (temp - 20.0) / 40.0, 2.0, window=(0.9, 0.1))
    assert fit.intercept == pytest.approx(0.0, abs=1e-9)
    assert fit.rms_residual < 1e-9
    # window 0.9 → 0.1 is s = ln(1/0.9)/0.5 = 0.21 s … ln(10)/0.5 = 4.61 s
    assert fit.window_s[0] == pytest.approx(0.22, abs=0.011)
    assert fit.window_s[1] == pytest.approx(4.60, abs=0.011)


def test_eq25_on_an_exponential_angle_and_final_angle_from_tail() -> None:
    t = np.arange(0.0, 30.0, 0.02)
    angle = np.where(t < 5.0, 30.0, 2.0 + 28.0 * np.exp(-0.8 * (t - 5.0)))
    assert ide.h_from_angle(t, angle, 5.0) == pytest.approx(0.8, rel=1e-3)  # θf from the tail
    assert ide.h_from_angle(t, angle, 5.0, angle_final_deg=2.0) == pytest.approx(0.8, rel=1e-9)


def test_eq26_by_hand() -> None:
    # γ = h (Tss − T∞)/V² = 0.637 · 44.8 / 3.4² = 28.5376 / 11.56 = 2.46865
    assert ide.gamma_from_steady_state(0.637, 64.8, 20.0, 3.4) == pytest.approx(2.46865, rel=1e-5)


def test_eq27_eq28_by_hand_with_table1_defaults() -> None:
    # Ac = π (0.0635 mm)² = 1.266769e-8 m²; EI/(a² Ac) = 1.3e-4 / 1.266769e-14 = 1.026233e10 Pa
    assert ide.load_line_stress_pa(0.03) == pytest.approx(1.026233e10 * 0.01, rel=1e-6)
    assert ide.load_line_stress_pa(0.04) == pytest.approx(0.0, abs=1e-6)
    strains = np.array([0.0, 0.02])
    np.testing.assert_allclose(
        ide.load_line_stress_pa(strains), [4.104932e8, 2.052466e8], rtol=1e-6
    )
    # θss = a Ac L σ / EI = 1e-3 · 1.266769e-8 · 0.088 · 1e8 / 1.3e-4 = 0.857505 rad = 49.1314°
    assert ide.steady_angle_deg_from_stress(1e8) == pytest.approx(49.1314, rel=1e-5)
    # eq 28 ∘ eq 27 is the beam's geometry: θ = L (εP − ε) / a  (rad)
    theta = ide.steady_angle_deg_from_stress(ide.load_line_stress_pa(0.035))
    assert theta == pytest.approx(math.degrees(0.088 * 0.005 / 1e-3), rel=1e-9)


def test_ramp_lag_formula_matches_integrating_eq13() -> None:
    # Integrate eq 13 finely along a ramp from T∞ and compare with the closed form.
    h, gamma, rate, dt = 0.637, 2.47, 0.0245, 1e-3
    t = np.arange(0.0, 120.0, dt)
    temp = np.empty_like(t)
    temp[0] = 0.0
    for k in range(1, len(t)):  # exact per step for the mid-step V² (ZOH at the midpoint)
        u = (rate * (t[k] - dt / 2)) ** 2
        ss = gamma * u / h
        temp[k] = ss + (temp[k - 1] - ss) * math.exp(-h * dt)
    for k in (20_000, 60_000, 119_999):
        closed = gamma / h * ide.ramp_temp_rise_k(rate * t[k], rate, h, 0.0, t[k])
        assert temp[k] == pytest.approx(closed, rel=1e-5, abs=1e-6)
    # and the naive quasi-static guess (γ/h) V² is off by the lag: the correction matters
    k = 119_999
    assert gamma / h * (rate * t[k]) ** 2 > 1.02 * temp[k]


def test_heating_branch_inverts_and_rejects_bad_tables() -> None:
    b = ide.HeatingBranch(np.array([40.0, 50.0, 60.0, 70.0]), np.array([0.0, 0.0, 10.0, 30.0]))
    assert b.temp_at_angle(5.0) == pytest.approx(55.0)
    assert b.temp_at_angle(20.0) == pytest.approx(65.0)
    with pytest.raises(ValueError, match="outside"):
        b.temp_at_angle(31.0)
    with pytest.raises(ValueError, match="non-decreasing"):
        ide.HeatingBranch(np.array([40.0, 50.0]), np.array([5.0, 1.0]))
    with pytest.raises(ValueError, match="strictly increasing"):
        ide.HeatingBranch(np.array([50.0, 40.0]), np.array([1.0, 5.0]))


# ---------------------------------------------------------------------------------------------
# Bad input


def test_bad_inputs_raise_clear_errors(params: PlantParams) -> None:
    t = np.arange(0.0, 10.0, 0.02)
    with pytest.raises(ValueError, match="at least"):
        ide.h_from_angle(t[:2], np.ones(2), 0.0)
    nan_angle = np.ones_like(t)
    nan_angle[100] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        ide.h_from_angle(t, nan_angle, 1.0)
    with pytest.raises(ValueError, match="equal lengths"):
        ide.h_from_temperature(t, np.ones(10), 20.0, 1.0)
    with pytest.raises(ValueError, match="outside the run"):
        ide.h_from_angle(t, np.ones_like(t), 50.0)
    with pytest.raises(ValueError, match="Tss"):
        ide.gamma_from_steady_state(0.6, 15.0, 20.0, 3.0)
    with pytest.raises(ValueError, match="volts"):
        ide.gamma_from_steady_state(0.6, 60.0, 20.0, 0.0)
    # a step that is never switched off
    tt, v, a, _ = log_run(params, np.full(500, STEP_V))
    with pytest.raises(ValueError, match="no switch-off"):
        ide.identify_step(tt, v, a)
    with pytest.raises(ValueError, match="zero throughout"):
        ide.identify_step(tt, np.zeros_like(v), a)
    # switched off too soon after for a decay fit / steady state
    tt, v, a, _ = log_run(params, step_volts(hold_s=20.0, off_s=0.2))
    with pytest.raises(ValueError, match="too short"):
        ide.identify_step(tt, v, a)
    with pytest.raises(ValueError, match="at least 20"):
        ide.identify_step(tt[:15], v[:15], a[:15])
    # a ramp that never reaches the target angle
    tt, v, a, _ = log_run(params, ramp_volts(seconds=40.0))
    with pytest.raises(ValueError, match="never rises"):
        ide.identify_ramp(tt, v, a, target_angle_deg=20.0, temp_ss_c=60.0, h_per_s=0.637)


def test_hold_too_short_for_a_steady_state_is_refused(
    params: PlantParams, branch: ide.HeatingBranch
) -> None:
    tt, v, a, _ = log_run(params, step_volts(hold_s=4.0, off_s=10.0))
    with pytest.raises(ValueError, match="no steady state"):
        ide.identify_step(tt, v, a, t_inf_c=params.t_inf_c, branch=branch)


# ---------------------------------------------------------------------------------------------
# Plant data: default and perturbed plants


PLANTS = [pytest.param((1.0, 1.0), id="default"), pytest.param((0.8, 1.2), id="h0.8-gamma1.2")]


@pytest.mark.parametrize("scales", PLANTS)
def test_step_identifies_h_and_gamma(
    params: PlantParams, branch: ide.HeatingBranch, scales: tuple[float, float]
) -> None:
    plant = perturb(params, h_scale=scales[0], gamma_scale=scales[1])
    t, v, a, temp = log_run(plant, step_volts())
    r = ide.identify_step(t, v, a, t_inf_c=plant.t_inf_c, branch=branch)
    assert r.t_on_s == 0.0
    assert r.t_off_s == pytest.approx(20.0)
    assert r.volts_step == pytest.approx(STEP_V)
    assert r.h_method == "heating-branch"
    assert rel_err(r.h_per_s, plant.h_per_s) < 0.05
    assert r.gamma_k_per_s_v2 is not None
    assert rel_err(r.gamma_k_per_s_v2, plant.gamma_k_per_s_v2) < 0.10
    assert r.gamma_fit_k_per_s_v2 is not None
    assert rel_err(r.gamma_fit_k_per_s_v2, plant.gamma_k_per_s_v2) < 0.10
    assert r.temp_ss_c == pytest.approx(temp[999], abs=1.0)  # branch-read Tss vs true T
    # eq 24 on the (unobservable) true temperature is exact
    assert ide.h_from_temperature(t, temp, plant.t_inf_c, r.t_off_s) == pytest.approx(
        plant.h_per_s, rel=1e-6
    )


@pytest.mark.parametrize("scales", PLANTS)
def test_eq25_angle_decay_is_biased_high_on_the_hysteretic_plant(
    params: PlantParams, scales: tuple[float, float]
) -> None:
    """The paper's eq 25 assumes θ decays like T. On our plant the beam is straight again at
    ≈ 37 °C (T∞ = 20 °C), so the angle decays 2.5-4× faster than T: the documented bias."""
    plant = perturb(params, h_scale=scales[0], gamma_scale=scales[1])
    t, v, a, _ = log_run(plant, step_volts())
    r = ide.identify_step(t, v, a, t_inf_c=plant.t_inf_c)  # no lab data: eq 25 only
    assert r.h_method == "eq25-angle-decay"
    assert r.gamma_k_per_s_v2 is None
    assert r.angle_final_deg == pytest.approx(0.0, abs=0.05)
    ratio = r.h_eq25_per_s / plant.h_per_s
    assert 1.5 < ratio < 5.0, ratio
    for window in [(0.9, 0.1), (0.7, 0.3), (0.5, 0.1), (0.3, 0.05)]:
        est = ide.h_from_angle(t, a, r.t_off_s, window=window)
        assert rel_err(est, plant.h_per_s) > 0.5  # no window makes eq 25 honest here


@pytest.mark.parametrize("scales", PLANTS)
def test_step_pair_identifies_h_from_angle_and_voltage_only(
    params: PlantParams, scales: tuple[float, float]
) -> None:
    plant = perturb(params, h_scale=scales[0], gamma_scale=scales[1])
    run_a = log_run(plant, np.full(1000, 3.3))[:3]
    run_b = log_run(plant, np.full(1000, 3.6))[:3]
    r = ide.identify_step_pair(run_a, run_b)
    assert rel_err(r.h_per_s, plant.h_per_s) < 0.05
    assert r.volts == (pytest.approx(3.3), pytest.approx(3.6))
    assert r.rms_relative_residual < 0.01


@pytest.mark.parametrize("scales", PLANTS)
def test_ramp_identifies_gamma_with_the_identified_h(
    params: PlantParams, branch: ide.HeatingBranch, scales: tuple[float, float]
) -> None:
    """The paper's procedure end to end: h from a step, then a 24.5 mV/s ramp to θss, the
    angle of the lab's isothermal point (Tss = 60 °C) on the heating branch."""
    plant = perturb(params, h_scale=scales[0], gamma_scale=scales[1])
    t, v, a, _ = log_run(plant, step_volts())
    h = ide.identify_step(t, v, a, t_inf_c=plant.t_inf_c, branch=branch).h_per_s
    theta_ss = float(np.interp(T_SS_LAB_C, branch.temp_c, branch.angle_deg))
    t, v, a, temp = log_run(plant, ramp_volts())
    r = ide.identify_ramp(
        t, v, a, target_angle_deg=theta_ss, temp_ss_c=T_SS_LAB_C, h_per_s=h, t_inf_c=plant.t_inf_c
    )
    assert r.ramp_rate_v_per_s == pytest.approx(0.0245, rel=1e-6)
    assert rel_err(r.gamma_k_per_s_v2, plant.gamma_k_per_s_v2) < 0.10
    assert r.lag_correction > 1.01  # the thermal lag is corrected, not ignored
    k = int(np.searchsorted(t, r.t_cross_s))
    assert temp[k] == pytest.approx(T_SS_LAB_C, abs=0.5)  # the crossing is at the lab's Tss
    assert ide.gamma_from_ramp(t, v, a, theta_ss, T_SS_LAB_C, h, plant.t_inf_c) == (
        r.gamma_k_per_s_v2
    )
    # with the true h the ramp alone is accurate to a few per cent
    r_true = ide.identify_ramp(
        t,
        v,
        a,
        target_angle_deg=theta_ss,
        temp_ss_c=T_SS_LAB_C,
        h_per_s=plant.h_per_s,
        t_inf_c=plant.t_inf_c,
    )
    assert rel_err(r_true.gamma_k_per_s_v2, plant.gamma_k_per_s_v2) < 0.03


def test_identification_with_the_plants_seeded_measurement_noise(
    params: PlantParams, branch: ide.HeatingBranch
) -> None:
    assert params.noise.angle_sigma_deg > 0
    t, v, a, _ = log_run(params, step_volts(), noisy=True)
    _, _, a_clean, _ = log_run(params, step_volts())
    assert np.std(a - a_clean) == pytest.approx(params.noise.angle_sigma_deg, rel=0.2)
    r = ide.identify_step(t, v, a, t_inf_c=params.t_inf_c, branch=branch)
    assert rel_err(r.h_per_s, params.h_per_s) < 0.05
    assert r.gamma_k_per_s_v2 is not None
    assert rel_err(r.gamma_k_per_s_v2, params.gamma_k_per_s_v2) < 0.10
    theta_ss = float(np.interp(T_SS_LAB_C, branch.temp_c, branch.angle_deg))
    t, v, a, _ = log_run(params, ramp_volts(), noisy=True)
    rr = ide.identify_ramp(
        t,
        v,
        a,
        target_angle_deg=theta_ss,
        temp_ss_c=T_SS_LAB_C,
        h_per_s=r.h_per_s,
        t_inf_c=params.t_inf_c,
    )
    assert rel_err(rr.gamma_k_per_s_v2, params.gamma_k_per_s_v2) < 0.10
