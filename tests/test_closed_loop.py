"""Closed loop: the IISMC (observer + inverse HRNN + eq 10) against the simulated plant in
lockstep, and the Controller interface of the IISMC on a synthetic model."""

from __future__ import annotations

import numpy as np
import pytest

from smactl.controller.core import hrnn, references
from smactl.controller.core.controllers import Iismc, Pi
from smactl.controller.runtime.lockstep import RunResult
from tests.fixtures_control import make_model

V_MAX = 4.0


def test_iismc_interface_on_synthetic_model() -> None:
    tf = np.linspace(0.3, 0.7, 9)
    m = make_model(tf, tf - 0.15, np.full(9, 1 / 9), chi=100.0)
    c = Iismc(m, v_max_volts=V_MAX)
    state = c.initial_state()
    assert state.observer.temp_c == 20.0 and state.volts_prev == 0.0
    volts = []
    for q in range(100):
        state, res = c.step(state, measurement=2.0, reference=20.0, dt=0.02)
        v, diag = res.volts, vars(res.diagnostics)
        volts.append(v)
        assert 0.0 <= v <= V_MAX and state.volts_prev == v
        assert res.temp_obs_c == diag["temp_obs_c"] and res.temp_ref_c == diag["temp_ref_c"]
        assert diag["u"] == pytest.approx(diag["u_eq"] + diag["u_sw"])
        assert v == pytest.approx(np.sqrt(np.clip(diag["u"], 0.0, V_MAX**2)))
        if q == 0:
            # 20° of 70° needs T̂ between the thresholds: Tr inside the 20…80 °C range
            assert 20.0 < diag["temp_ref_c"] < 80.0
    assert volts[0] > 3.0  # cold tendon (20 °C), reference ≈ 46 °C: strong heating
    # the inverse tracked its own states: its output reproduces the reference angle
    assert diag["angle_inv_deg"] == pytest.approx(20.0, abs=0.05)


def _run(model: hrnn.HrnnModel, controller: str, seed: int) -> RunResult:
    from smactl.controller.workflows.simrun import SimOptions, run_sim

    c = Iismc(model, v_max_volts=V_MAX) if controller == "iismc" else Pi(v_max_volts=V_MAX)
    return run_sim(c, references.sine(0.1), 20.0, SimOptions(seed=seed), dt_s=0.02)[0]


@pytest.mark.slow  # slow only through the trained-model fixture (the run itself takes ~0.3 s)
def test_iismc_tracks_sine_with_bounded_error(trained_model: hrnn.HrnnModel) -> None:
    r = _run(trained_model, "iismc", seed=1)
    assert r.time_s.size == 1000
    second = r.window(10.0, 20.0)
    err = r.reference_deg[second] - r.true_deg[second]
    rms = r.rms_error_deg(10.0, 20.0)
    # Measured before the one cycle (NNLS session model, 0.1 Hz sine 5…25°, 0.05° angle noise):
    # RMS 0.75° (seed 1), 0.73° (seed 2), max 2.5°; the first period, which starts from a cold
    # straight beam, has 7.6°. The bound
    # 1.2° sits above the paper's hardware IISMC (0.99° at 0.1 Hz), with margin for the model.
    assert rms < 1.2
    assert np.max(np.abs(err)) < 4.0
    assert r.rms_error_deg(0.0, 10.0) > rms  # it settles
    assert np.all((r.volts >= 0.0) & (r.volts <= V_MAX + 1e-9))  # applied: Vs·√duty
    # the observer follows the true temperature in closed loop (measured RMS 0.33 K)
    t_err = r.diagnostics["temp_obs_c"][second] - r.temp_true_c[second]
    assert float(np.sqrt(np.mean(t_err**2))) < 1.0
    # and the IISMC beats the PI baseline by far more than issue 2's 33 % (measured 0.30×)
    pi = _run(trained_model, "pi", seed=1)
    assert rms <= 0.67 * pi.rms_error_deg(10.0, 20.0)


@pytest.mark.slow
def test_lockstep_is_deterministic_for_a_seed(trained_model: hrnn.HrnnModel) -> None:
    a, b = _run(trained_model, "iismc", 7), _run(trained_model, "iismc", 7)
    for name in ("measured_deg", "true_deg", "volts", "temp_true_c", "reference_deg"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for k, v in a.diagnostics.items():
        np.testing.assert_array_equal(v, b.diagnostics[k])
    c = _run(trained_model, "iismc", 8)
    assert not np.array_equal(a.measured_deg, c.measured_deg)  # the seed matters
