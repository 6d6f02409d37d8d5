"""Warm (re)starts: ``Controller.warm_state`` and the cycle's re-arm with it.

Finding: every re-arm restarted the IISMC's observer cold (20 °C), so after each fault the
controller applied a full-voltage burst and overshot by ~10°, with ~5 s of 7-8° RMS error;
the cold start itself overshot the 0.1 Hz sine by 9.4°. The lockstep runs here are
deterministic (simulated clock), so the bounds are correctness, not timing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from smactl.controller.config.controller_config import (
    DEFAULT_MODEL,
    ControllerConfig,
    build_controller,
)
from smactl.controller.core import hrnn, references
from smactl.controller.core.controllers import COLD_BAND_DEG, Iismc, Pi
from smactl.controller.core.pi import PiState
from smactl.controller.workflows.simrun import SimOptions, run_sim

MODEL = hrnn.load(DEFAULT_MODEL)


def iismc() -> Iismc:
    ctrl = build_controller(ControllerConfig(kind="iismc"), model=MODEL)
    assert isinstance(ctrl, Iismc)
    return ctrl


@pytest.mark.parametrize("angle", [2.0, 5.0, 10.0, 20.0, 30.0, 45.0, 55.0])
def test_warm_observer_reproduces_the_measured_angle_on_the_cooling_branch(angle: float) -> None:
    c = iismc()
    w = c.warm_state(angle)
    obs_deg = float(MODEL.norm.norm_to_angle(w.observer.angle_norm))
    assert obs_deg == pytest.approx(angle, abs=0.05)
    assert w.observer.temp_c > c.thermal.t_inf_c
    # the cooling branch: the heating branch needs a higher temperature for the same angle
    t = np.linspace(c.thermal.t_inf_c, MODEL.norm.temp_max_c, 2000)
    heating = hrnn.predict_deg(MODEL, t)
    t_heating = float(np.interp(angle, heating, t))
    assert w.observer.temp_c < t_heating
    assert w.smc.integral_k_s == 0.0 and w.smc.temp_ref_prev_c is None and not w.integrate
    assert np.array_equal(w.f_inverse, w.observer.f) and w.volts_prev == 0.0
    assert w.observer.temp_c == pytest.approx(c.warm_state(angle, c.initial_state(), 0.0)
                                              .observer.temp_c)  # the angle decides here


def test_in_the_dead_band_the_last_temperature_cools_by_eq_14() -> None:
    c = iismc()
    hot = c.warm_state(20.0)  # To ~47 °C
    th = c.thermal
    for idle_s in (0.2, 0.5, 1.0, 3.0):
        w = c.warm_state(0.0, hot, idle_s)
        expected = th.t_inf_c + (hot.observer.temp_c - th.t_inf_c) * math.exp(-th.h_per_s * idle_s)
        foot = c.warm_state(COLD_BAND_DEG + 1e-9).observer.temp_c
        assert w.observer.temp_c == pytest.approx(min(expected, foot), abs=1e-6)
    # no history (the first arm): the cold tendon
    cold = c.warm_state(0.0)
    assert cold.observer.temp_c == th.t_inf_c and not cold.integrate
    assert c.warm_state(math.nan).observer.temp_c == th.t_inf_c


def test_pi_warm_state_has_no_integral() -> None:
    assert Pi().warm_state(12.0) == PiState()


def _rearm(t0_s: float, seconds: float = 0.3) -> tuple[float, float, float]:
    """A tracker dropout [t0, t0 + seconds) in lockstep: (overshoot over the 10 s after the
    re-arm, |To - true T| one cycle after it, the largest volts in the first 0.2 s)."""
    opts = SimOptions(dropout_at=lambda t: {"tip"} if t0_s <= t < t0_s + seconds else set())
    r, _ = run_sim(iismc(), references.Reference("sine", 0.1), t0_s + seconds + 10.5, opts)
    modes = list(r.safety)
    fault = modes.index("fault", int(t0_s / 0.02) - 5)
    back = modes.index("armed", fault)
    err = r.true_deg - r.reference_deg
    t_obs = r.diagnostics["temp_obs_c"][back + 1]
    return (float(err[back:back + 500].max()), abs(t_obs - r.temp_true_c[back + 1]),
            float(r.volts[back:back + 10].max()))


@pytest.mark.slow
@pytest.mark.parametrize("t0_s", [4.0, 8.0, 12.0, 16.0])
def test_a_rearm_starts_the_observer_warm_and_does_not_overshoot(t0_s: float) -> None:
    overshoot, obs_err_k, _ = _rearm(t0_s)
    print(f"re-arm after a dropout at {t0_s} s: overshoot {overshoot:.2f} deg, "
          f"|To - T| {obs_err_k:.2f} K")
    assert obs_err_k < 3.0  # was ~18 K: the cold observer at 20 °C against a 38 °C tendon
    assert overshoot < 2.5  # was up to 18° with a cold restart


@pytest.mark.slow
def test_a_long_outage_rearms_from_the_cooled_temperature() -> None:
    overshoot, obs_err_k, _ = _rearm(8.0, 3.0)
    assert obs_err_k < 3.0 and overshoot < 2.5


def test_cold_start_does_not_overshoot_the_sine() -> None:
    r, _ = run_sim(iismc(), references.Reference("sine", 0.1), 8.0)
    overshoot = float(np.max(r.true_deg - r.reference_deg))
    assert overshoot < 3.0  # was 9.4° (34.3° peak on the 25° crest)


def test_reference_ramp_in_after_arming() -> None:
    from smactl.controller.runtime.cycle import CycleState, commanded_deg

    st = CycleState(controller=None, ramp_from_deg=4.0, ramp_elapsed_s=0.0)
    cmd, elapsed = commanded_deg(1.0, st, 14.0, 0.25)
    assert cmd == pytest.approx(6.5) and elapsed == 0.25  # a quarter of the way
    st = CycleState(controller=None, ramp_from_deg=4.0, ramp_elapsed_s=0.9)
    assert commanded_deg(1.0, st, 14.0, 0.25)[0] == 14.0  # done: the reference itself
    assert commanded_deg(0.0, st, 14.0, 0.25)[0] == 14.0  # no ramp configured
    assert commanded_deg(1.0, CycleState(controller=None), 14.0, 0.25)[0] == 14.0  # none set


def test_the_cycle_arms_warm_from_the_measured_angle() -> None:
    """Through the one cycle: the arming cycle's state is the controller's warm_state of the
    accepted angle (here a cold plant: the cold tendon), with the integral held."""
    from smactl.controller.runtime.cycle import restart_state

    c = iismc()
    warm = restart_state(c, 20.0, c.initial_state(), 0.0)
    assert warm.observer.temp_c == pytest.approx(c.warm_state(20.0).observer.temp_c)
    assert restart_state(Pi(), 5.0) == PiState()
    r, _ = run_sim(c, references.Reference("constant", high_deg=10.0), 0.2)
    k = list(r.safety).index("armed")
    assert r.diagnostics["temp_obs_c"][k + 1] == pytest.approx(c.thermal.t_inf_c, abs=0.5)
