"""The IISMC's options beyond the paper (controller.core.iismc_options): the math of each
addition, and (slow) each one doing its job in a lockstep run of the daemon's cycle."""

from __future__ import annotations

import cmath
import dataclasses
import math

import numpy as np
import pytest

from smactl.controller.core import hrnn, references
from smactl.controller.core.controllers import Iismc
from smactl.controller.core.iismc_options import (
    IismcOptions,
    RefCorrection,
    SoftStart,
    ThermalEstimate,
    estimate_step,
    ref_correction_step,
    soft_start_step,
    soft_start_temp_ref,
)
from smactl.controller.core.smc import SmcGains, SmcState, smc_step
from smactl.controller.core.thermal import ThermalModel

DT = 0.02
TH = ThermalModel()


# --- 1: integral correction -------------------------------------------------------------------

def test_ref_correction_integrates_clamps_and_holds_when_saturated() -> None:
    o = IismcOptions(ref_ki_per_s=2.0, ref_correction_max_deg=0.5)
    s = ref_correction_step(o, RefCorrection(), 15.0, 14.0, 1.0, 4.0, DT)
    assert s.correction_deg == pytest.approx(2.0 * 1.0 * DT)  # ċ = K_I (θr − θm)
    for _ in range(100):
        s = ref_correction_step(o, s, 15.0, 14.0, 1.0, 4.0, DT)
    assert s.correction_deg == 0.5  # clamped
    # at V_max and still short of the reference: hold; at V = 0 and above it: hold
    assert ref_correction_step(o, s, 15.0, 14.0, 4.0, 4.0, DT).correction_deg == 0.5
    low = RefCorrection(-0.1)
    assert ref_correction_step(o, low, 14.0, 15.0, 0.0, 4.0, DT).correction_deg == -0.1
    # off: the state never changes
    off = IismcOptions()
    assert ref_correction_step(off, RefCorrection(), 15.0, 10.0, 1.0, 4.0, DT) == RefCorrection()


# --- 2: estimator ----------------------------------------------------------------------------

def test_estimator_converges_on_the_linear_regression() -> None:
    """ι = φᵀ(ρ* − ρ) with a heating/cooling excitation: ρ → ρ* (module doc, 2)."""
    o = IismcOptions(estimate_thermal=True, estimate_rate_per_s=1.0,
                     estimate_min_slope_fraction=0.0)
    true = (0.75, 1.25)
    est = ThermalEstimate()
    temp, h0, g0 = TH.t_inf_c, TH.h_per_s, TH.gamma_k_per_s_v2
    for k in range(6000):
        volts = 2.5 if (k // 300) % 2 == 0 else 0.0  # 6 s heating, 6 s cooling
        p1, p2 = -h0 * (temp - TH.t_inf_c), g0 * volts * volts
        innov = p1 * (true[0] - est.h_scale) + p2 * (true[1] - est.gamma_scale)
        est = estimate_step(o, est, h0, g0, temp, TH.t_inf_c, volts, innov, 1.0, DT)
        temp += DT * (-h0 * true[0] * (temp - TH.t_inf_c) + g0 * true[1] * volts * volts)
    assert est.h_scale == pytest.approx(true[0], abs=0.01)
    assert est.gamma_scale == pytest.approx(true[1], abs=0.01)


def test_estimator_freezes_and_bounds() -> None:
    o = IismcOptions(estimate_thermal=True, estimate_rate_per_s=50.0,
                     estimate_min_slope_fraction=0.25)
    est = ThermalEstimate()
    # the HRNN flat here (slope below the fraction of its steepest): frozen whatever ι says
    assert estimate_step(o, est, 0.637, 2.47, 60.0, 20.0, 2.0, 50.0, 0.2, DT) == est
    assert estimate_step(o, est, 0.637, 2.47, 60.0, 20.0, 2.0, 50.0, float("nan"), DT) == est
    # cold and at rest: |φ| < 1 K/s, frozen
    assert estimate_step(o, est, 0.637, 2.47, 20.5, 20.0, 0.0, 50.0, 1.0, DT) == est
    for _ in range(200):
        est = estimate_step(o, est, 0.637, 2.47, 60.0, 20.0, 2.0, 1e3, 0.3, DT)
    assert est.h_scale == o.estimate_min_scale and est.gamma_scale == o.estimate_max_scale



def test_the_legacy_gain_threshold_replaces_the_fraction_when_set() -> None:
    """A log written before the slope fraction holds ``estimate_min_gain_per_s`` (30): set, it
    is the old rule (freeze while L·dθo/dTo is below it), so such a log replays as it ran."""
    o = IismcOptions(estimate_thermal=True, estimate_rate_per_s=50.0,
                     estimate_min_gain_per_s=30.0)
    est = ThermalEstimate()
    # steep by the fraction, but L·s 9 1/s: frozen, as the old code was under a tuned L
    assert estimate_step(o, est, 0.637, 2.47, 60.0, 20.0, 2.0, 50.0, 1.0, DT, 9.0) == est
    assert estimate_step(o, est, 0.637, 2.47, 60.0, 20.0, 2.0, 50.0, 0.0, DT, 31.0) != est
    new = dataclasses.replace(o, estimate_min_gain_per_s=None)
    assert estimate_step(new, est, 0.637, 2.47, 60.0, 20.0, 2.0, 50.0, 1.0, DT, 9.0) != est

# --- 3: soft start ---------------------------------------------------------------------------

def test_soft_start_ramps_from_the_measurement_then_passes_through() -> None:
    o = IismcOptions(soft_start_deg_per_s=5.0)
    s, ref = soft_start_step(o, SoftStart(), 15.0, 1.0, DT)
    assert ref == pytest.approx(1.0 + 5.0 * DT)
    refs = [ref]
    for _ in range(200):
        s, ref = soft_start_step(o, s, 15.0, 0.0, DT)
        refs.append(ref)
    assert np.all(np.diff(refs) <= 5.0 * DT + 1e-12) and refs[-1] == 15.0 and s.done
    assert soft_start_step(o, s, 3.0, 0.0, DT)[1] == 3.0  # caught: θr from then on
    assert soft_start_step(IismcOptions(), SoftStart(), 15.0, 0.0, DT)[1] == 15.0


def test_soft_start_limits_the_rise_of_tr_while_it_runs() -> None:
    o = IismcOptions(soft_start_deg_per_s=2.0, soft_start_k_per_s=10.0)
    running, done = SoftStart(1.0, 1.0, False), SoftStart(15.0, 1.0, True)
    assert soft_start_temp_ref(o, running, 48.0, 20.0, 20.0, DT) == pytest.approx(20.2)
    assert soft_start_temp_ref(o, running, 48.0, None, 25.0, DT) == pytest.approx(25.2)
    assert soft_start_temp_ref(o, running, 30.0, 40.0, 40.0, DT) == 30.0  # falling: free
    assert soft_start_temp_ref(o, done, 48.0, 20.0, 20.0, DT) == 48.0


def test_soft_start_catches_a_reference_that_crosses_it_between_samples() -> None:
    o = IismcOptions(soft_start_deg_per_s=1.0)
    s, ref = soft_start_step(o, SoftStart(), 10.0, 0.0, DT)  # moving up from 0
    s, ref = soft_start_step(o, s, 0.01, 0.0, DT)  # the reference jumped below the ramp
    assert s.done and ref == 0.01


# --- 4: chatter filter -----------------------------------------------------------------------

@pytest.mark.parametrize("freq_hz", [0.2, 1.0, 5.0])
def test_switching_filter_frequency_response(freq_hz: float) -> None:
    """u_sw through the filter: the gain and phase of α/(1 − (1 − α) z⁻¹), α = dt/(τ + dt),
    close to the continuous 1/(1 + jωτ) below the Nyquist rate."""
    tau = 0.1
    gains = SmcGains(k_switch=1.0, phi=1e3, lambda_i=0.0)  # u_sw = −(T − Tr)/1000, linear
    st = SmcState()
    n = 4000
    t = np.arange(n) * DT
    y = np.empty(n)
    for i, ti in enumerate(t):
        temp = 100.0 + 50.0 * math.sin(2 * math.pi * freq_hz * ti)
        st, out = smc_step(gains, TH, dataclasses.replace(st, temp_ref_prev_c=None), temp, 100.0,
                           DT, 4.0, sw_filter_tau_s=tau)
        y[i] = out.u_sw
    w = 2 * math.pi * freq_hz
    tail = slice(n // 2, n)
    z = np.exp(-1j * w * t[tail])
    # input x = −0.05 sin(ωt): 2·mean(x e^{−jωt}) = 0.05j; the output's over the input's
    measured = 2 * np.mean(y[tail] * z) / 0.05j
    alpha = DT / (tau + DT)
    expected = alpha / (1 - (1 - alpha) * cmath.exp(-1j * w * DT))
    assert abs(measured - expected) < 0.01 * abs(expected)
    assert abs(abs(expected) - 1 / math.hypot(1, w * tau)) < 0.05


def test_defaults_are_the_papers_law() -> None:
    """No option set: the same volts and states as with no options at all, step by step."""
    model = hrnn.load(_model_path())
    a, b = Iismc(model), Iismc(model, options=IismcOptions(sw_filter_tau_s=0.0))
    sa, sb = a.initial_state(), b.initial_state()
    for k in range(200):
        meas = 10.0 * (1 - math.exp(-k * DT))
        sa, ra = a.step(sa, meas, 15.0, DT)
        sb, rb = b.step(sb, meas, 15.0, DT)
        assert ra.volts == rb.volts and ra.diagnostics == rb.diagnostics


# --- lockstep runs (the daemon's cycle, simulated devices) -----------------------------------

def _model_path():  # type: ignore[no-untyped-def]
    from smactl.controller.config.controller_config import DEFAULT_MODEL

    return DEFAULT_MODEL


def _run(ctrl: Iismc, ref: references.Reference, duration_s: float, plant=None):  # type: ignore
    from smactl.controller.workflows.simrun import SimOptions, run_sim

    return run_sim(ctrl, ref, duration_s, SimOptions(plant_params=plant, noise=0.0))[0]


@pytest.mark.slow
def test_integral_correction_removes_a_steady_state_error() -> None:
    """The plant's h is 0.75×, γ 1.25× the controller's model: at a constant 15° the observer's
    feedback (eq 15) balances the model error with a standing innovation, so the paper's law
    settles several degrees off (measured: −4.5°); the correction takes the error out.

    (A constant offset of the HRNN alone no longer shows: since the warm start puts the
    observer and the inverse on the same branch, the offset cancels between them.)"""
    from smactl.sim.plant.hem import load_plant_params, perturb

    model = hrnn.load(_model_path())
    plant = perturb(load_plant_params(), h_scale=0.75, gamma_scale=1.25)
    ref = references.Reference("constant", high_deg=15.0)
    errs = {}
    for ki in (0.0, 2.0):
        r = _run(Iismc(model, options=IismcOptions(ref_ki_per_s=ki)), ref, 30.0, plant)
        errs[ki] = float(np.mean(r.reference_deg[-250:] - r.true_deg[-250:]))
    assert abs(errs[0.0]) > 1.0, errs
    assert abs(errs[2.0]) < 0.2, errs


@pytest.mark.slow
def test_estimator_converges_to_the_plants_h_and_gamma() -> None:
    from smactl.sim.plant.hem import load_plant_params, perturb

    plant = perturb(load_plant_params(), h_scale=0.75, gamma_scale=1.25)
    model = hrnn.load(_model_path())
    # freeze below 0.065 of the steepest slope (5 1/s of L·s at L = 2000, where the default
    # HRNN peaks at 77 1/s): with the paper's law the voltage has the excitation
    o = IismcOptions(estimate_thermal=True, estimate_rate_per_s=1.0,
                     estimate_min_slope_fraction=0.065)
    r = _run(Iismc(model, options=o), references.sine(0.05), 40.0, plant)
    h_s, g_s = r.diagnostics["h_scale"][-1], r.diagnostics["gamma_scale"][-1]
    # the plant's nominal h, γ are the controller's (0.637, 2.47), so the truth is (0.75, 1.25)
    assert h_s == pytest.approx(0.75, abs=0.06)
    assert g_s == pytest.approx(1.25, abs=0.06)



def test_steepest_slope_is_the_major_loops_largest() -> None:
    """The freeze's scale (module doc, 2): the slope the estimator compares, dθ̂/dT̂ for the
    states held fixed (the next step's response), at its largest over a heating and cooling
    sweep, against central differences of eq (16)-(17) in ``hrnn`` itself."""
    from smactl.controller.core import hrnn_inverse

    model = hrnn.load(_model_path())
    steepest = hrnn_inverse.steepest_slope_norm(hrnn_inverse.tables(model), model.initial_state())
    f, fd, d = model.initial_state(), [], 1e-6
    for x in np.concatenate([np.linspace(0.0, 1.0, 200), np.linspace(1.0, 0.0, 200)]):
        f = hrnn.activation_step(model, f, float(x))
        up = hrnn.output(model, hrnn.activation_step(model, f, float(x) + d))
        down = hrnn.output(model, hrnn.activation_step(model, f, float(x) - d))
        fd.append((up - down) / (2 * d))
    assert steepest == pytest.approx(max(fd), rel=1e-4)
    assert steepest > 0.0


@pytest.mark.slow
def test_the_estimate_runs_under_a_tuned_observer_gain() -> None:
    """The shipped tuned IISMC (observer_l ~226, where the default HRNN's L·dθo/dTo peaks at
    ~9 1/s) on a plant with h × 0.75, γ × 1.25: the estimate must move towards the truth.
    Until the freeze was a fraction of the HRNN's slope it was a threshold of 30 1/s on L·s,
    and under this gain the estimate never ran (h/h₀, γ/γ₀ stayed 1.00, 1.00)."""
    import pathlib

    from smactl.controller.config.controller_config import ControllerConfig, build_controller
    from smactl.controller.workflows.reproduce import load_tuned
    from smactl.sim.plant.hem import load_plant_params, perturb

    root = pathlib.Path(__file__).resolve().parents[1]
    cfg = load_tuned([root / "config" / "tuned-gains-ensemble.yaml"], ControllerConfig())
    iismc_cfg = cfg["iismc"][0]
    assert iismc_cfg.iismc.estimate_thermal and iismc_cfg.observer_l < 500.0
    plant = perturb(load_plant_params(), h_scale=0.75, gamma_scale=1.25)
    ctrl = build_controller(iismc_cfg, model=hrnn.load(_model_path()))
    r = _run(ctrl, references.sine(0.05), 40.0, plant)  # type: ignore[arg-type]
    h_s, g_s = r.diagnostics["h_scale"][-1], r.diagnostics["gamma_scale"][-1]
    assert h_s < 0.95 and g_s > 1.05, (h_s, g_s)

@pytest.mark.slow
@pytest.mark.parametrize("target_deg", [5.0, 15.0, 25.0])
def test_soft_start_bounds_the_cold_start_overshoot(target_deg: float) -> None:
    model = hrnn.load(_model_path())
    ref = references.Reference("constant", high_deg=target_deg)
    over = {}
    for rate in (0.0, 2.0):
        o = IismcOptions(soft_start_deg_per_s=rate, soft_start_k_per_s=10.0)
        r = _run(Iismc(model, options=o), ref, 15.0)
        over[rate] = float(np.max(r.true_deg - target_deg))
    assert over[2.0] <= 2.0, over
    # Before the warm start held the SMC integral until To first reaches Tr, the paper's law
    # overshot these references by 6-8 deg from cold; now both stay within the 2 deg target
    # (measured: -1.9/-0.4/+0.5 deg without, -1.8/0.0/+0.2 deg with the soft start).
    assert over[0.0] <= 2.0, over


@pytest.mark.slow
@pytest.mark.parametrize("target_deg", [5.0, 15.0, 25.0])
def test_recommended_options_start_cold_without_overshoot(target_deg: float) -> None:
    """The measured recommendation (iismc-study's ``all``) from a cold, straight beam."""
    from smactl.controller.config.controller_config import build_controller
    from smactl.controller.workflows.iismc_variants import recommended

    ctrl = build_controller(recommended(), model=hrnn.load(_model_path()))
    r = _run(ctrl, references.Reference("constant", high_deg=target_deg), 15.0)  # type: ignore
    assert float(np.max(r.true_deg - target_deg)) <= 2.0
    assert abs(float(np.mean(r.true_deg[-100:])) - target_deg) < 0.2
