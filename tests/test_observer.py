"""Temperature model (eq 13-14) and observer (eq 15): hand values, backward-Euler stability at
50 Hz with L = 2000 where forward Euler oscillates, and (slow) convergence on plant data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.controller.core import hrnn, hrnn_inverse, observer
from smactl.controller.core.thermal import ThermalModel
from tests.fixtures_control import make_model

TH = ThermalModel()  # h 0.637 1/s, γ 2.47 K/(s V²), T∞ 20 °C
DT_S = 0.02
L_GAIN = 2000.0


# ---------------------------------------------------------------- eq 13-14
def test_eq13_values() -> None:
    # Ṫ(30 °C, 2 V) = −0.637·10 + 2.47·4 = −6.37 + 9.88 = 3.51 K/s
    assert TH.derivative(30.0, 2.0) == pytest.approx(3.51, abs=1e-12)
    assert TH.f_hat(30.0) == pytest.approx(-6.37, abs=1e-12) and TH.g_hat == 2.47
    # steady state at 3 V: 20 + 2.47·9/0.637 = 20 + 34.8979592 = 54.8979592 °C
    assert TH.steady_temp_c(3.0) == pytest.approx(54.89795918367347, abs=1e-9)
    assert TH.derivative(TH.steady_temp_c(3.0), 3.0) == pytest.approx(0.0, abs=1e-12)


def test_eq13_exact_step() -> None:
    # from 20 °C at 3 V for 1 s: T = Tss + (20 − Tss) e^−0.637 = 54.89796 − 34.89796·0.528877
    #                                = 54.89796 − 18.45671 = 36.44125 °C
    t1 = TH.step_exact(20.0, 3.0, 1.0)
    assert t1 == pytest.approx(54.89795918367347 - 34.89795918367347 * math.exp(-0.637))
    assert t1 == pytest.approx(36.44125, abs=1e-4)
    # exact, so two half steps equal one full step, and it solves Ṫ (finite difference check)
    assert TH.step_exact(TH.step_exact(20.0, 3.0, 0.5), 3.0, 0.5) == pytest.approx(t1, abs=1e-12)
    d = (TH.step_exact(40.0, 2.5, 1e-6) - 40.0) / 1e-6
    assert d == pytest.approx(TH.derivative(40.0, 2.5), rel=1e-5)


# ---------------------------------------------------------------- eq 15, synthetic plant
def steep_model() -> hrnn.HrnnModel:
    """16 non-hysteretic neurons (T_R = T_F) between T̂ 0.45 and 0.6 (47…56 °C), χ = 300.

    Max slope dθ̂/dT ≈ 0.108 per K, so L·(dθ̂/dT)·dt ≈ 2000·0.108·0.02 = 4.3 > 2: a
    forward-Euler step of eq 15 is unstable there.
    """
    tf = np.linspace(0.45, 0.6, 16)
    return make_model(tf, tf, np.full(16, 1 / 16), chi=300.0)


def _run_synthetic(method: str, volts: float, steps: int, temp_obs0_c: float = 20.0) -> np.ndarray:
    """The plant is eq 13 (exact) with the same HRNN as the angle map: only the discretisation
    of the observer differs from the truth. Returns To − T per step."""
    m = steep_model()
    tab = hrnn_inverse.tables(m)
    temp_c, f = 20.0, m.initial_state()
    st = observer.initial_observer(m, TH)
    st = observer.ObserverState(temp_obs0_c, st.f, st.angle_norm)
    err = np.empty(steps)
    for q in range(steps):
        temp_c = TH.step_exact(temp_c, volts, DT_S)
        f, angle = hrnn.step(m, f, temp_c)
        if method == "backward":
            st = observer.observer_step(m, tab, TH, L_GAIN, st, volts, angle, DT_S)
        else:
            st = observer.observer_step_forward_euler(m, TH, L_GAIN, st, volts, angle, DT_S)
        err[q] = st.temp_c - temp_c
    return err


def test_slope_of_steep_model() -> None:
    m = steep_model()
    t = np.linspace(0, 1, 1001)
    slope_per_k = np.max(np.diff(hrnn.activations(m, t) @ m.weights_sq)) / (0.001 * 60.0)
    assert L_GAIN * slope_per_k * DT_S > 2.0  # forward Euler's stability limit is 2


def test_backward_euler_stable_where_forward_euler_oscillates() -> None:
    volts = 2.873  # steady state 52 °C, T̂ = 0.533: in the steep part of the model
    be = _run_synthetic("backward", volts, 1500)
    fe = _run_synthetic("forward", volts, 1500)
    last = slice(1000, None)  # the last 10 s, long after the 1.6 s thermal time constant
    # measured: backward Euler |To − T| ≤ 2.6e-4 K (bisection tolerance 1e-3 K);
    # forward Euler keeps oscillating, peak |To − T| 16.5 K, std 9.5 K, sign flipping
    assert np.max(np.abs(be[last])) < 5e-3
    assert np.max(np.abs(fe[last])) > 5.0
    assert np.std(fe[last]) > 3.0
    flips = np.mean(np.sign(fe[last][1:]) != np.sign(fe[last][:-1]))
    assert flips > 0.3


def test_backward_euler_recovers_from_initial_error() -> None:
    # observer starts 10 K off; measured: |error| < 0.01 K after 5 s
    err = _run_synthetic("backward", 2.873, 500, temp_obs0_c=30.0)
    assert abs(err[0]) > 5.0
    assert np.max(np.abs(err[250:])) < 0.05


# ---------------------------------------------------------------- eq 15 on the plant (slow)
@pytest.mark.slow
def test_observer_converges_on_plant_data(trained_model: hrnn.HrnnModel) -> None:
    from smactl.controller.ident.excitation import testing_volts
    from smactl.sim.plant.hem import Plant, load_plant_params

    m, tab = trained_model, hrnn_inverse.tables(trained_model)
    plant = Plant(load_plant_params(), seed=3)  # noisy measured angle (σ 0.05°)
    volts = testing_volts(DT_S)
    st = observer.initial_observer(m, TH)
    st = observer.ObserverState(35.0, st.f, st.angle_norm)  # 15 K off at the start
    err, angle = np.empty(volts.size), np.empty(volts.size)
    v_prev = 0.0
    for q, v in enumerate(volts.tolist()):
        st = observer.observer_step(m, tab, TH, L_GAIN, st, v_prev, plant.measure_angle_deg(), DT_S)
        err[q], angle[q] = st.temp_c - plant.temp_c, plant.angle_deg
        plant.step(v, DT_S)
        v_prev = v
    settled = np.arange(volts.size) * DT_S > 10.0
    band = settled & (angle > 5.0) & (angle < 65.0)  # where the angle says something about T
    rms_band = float(np.sqrt(np.mean(err[band] ** 2)))
    # measured (NNLS session model): RMS 1.17 K and max 5.5 K in the band, RMS 0.97 K overall
    # (the model's own error, 0.64° RMS, maps to ~1 K through the loop's slope)
    assert abs(err[0]) > 10.0
    assert rms_band < 1.6
    assert np.max(np.abs(err[band])) < 8.0
    assert float(np.sqrt(np.mean(err[settled] ** 2))) < 1.5


# ---------------------------------------------------------------- Newton step = bisection step
@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    temp_obs_c=st.floats(15.0, 90.0),
    volts=st.floats(0.0, 4.0),
    angle_deg=st.floats(-5.0, 75.0),
)
def test_newton_observer_step_matches_bisection(
    seed: int, temp_obs_c: float, volts: float, angle_deg: float
) -> None:
    rng = np.random.default_rng(seed)
    m = steep_model() if seed % 2 else make_model(
        *hrnn.neuron_grid(), rng.dirichlet(np.ones(1580)), chi=300.0
    )
    tab = hrnn_inverse.tables(m)
    f = m.initial_state()
    for t in rng.uniform(-0.1, 1.1, int(rng.integers(1, 6))):
        f = hrnn.activation_step(m, f, float(t))
    st0 = observer.ObserverState(temp_obs_c, f, hrnn.output(m, f))
    new = observer.observer_step(m, tab, TH, L_GAIN, st0, volts, angle_deg, DT_S)
    ref = observer.observer_step_bisection(m, tab, TH, L_GAIN, st0, volts, angle_deg, DT_S)
    # both within tol/2 of the one root of the implicit step
    assert abs(new.temp_c - ref.temp_c) <= observer.OBSERVER_TOL_C
    assert new.probes <= ref.probes
    np.testing.assert_allclose(new.f, ref.f, atol=1e-3)
