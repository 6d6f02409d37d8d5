"""The two-node (tendon + sleeve) thermal model: its exact step against the simulated plant's
sleeve, steady state, the two-node observer (eq 15), u_eq (eq 10), Tr's reachable rates, the
IISMC with it, and the config keys."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from smactl.controller.config import configfile
from smactl.controller.config.controller_config import ControllerConfig, build_controller
from smactl.controller.core import hrnn, hrnn_inverse, observer, smc
from smactl.controller.core.controllers import Iismc
from smactl.controller.core.iismc_options import IismcOptions
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal, two_node_temperatures
from smactl.sim.plant import thermal as plant_thermal
from tests.fixtures_control import make_model

TWO = TwoNodeThermal(h_ws_per_s=2.7266, mu=24.64, h_sa_per_s=0.2298, gamma_w_k_per_s_v2=7.136)
DT_S = 0.02


def test_step_matches_the_plant_sleeve_model() -> None:
    """The same equations as sim/plant/thermal.py's sleeve: the exact steps agree."""
    pm = plant_thermal.ThermalModel(2, 0.637, 2.47, TWO.gamma_w_k_per_s_v2, TWO.h_ws_per_s,
                                    TWO.mu, TWO.h_sa_per_s)
    ad, bd = plant_thermal.discretise(pm, DT_S)
    x = np.zeros(2)
    temp, sleeve = TWO.t_inf_c, TWO.t_inf_c
    for k in range(500):
        volts = 3.3 if k < 300 else 0.0
        x = np.array(ad).reshape(2, 2) @ x + np.array(bd) * volts**2
        temp, sleeve = TWO.step_exact(temp, sleeve, volts, DT_S)
        assert temp - TWO.t_inf_c == pytest.approx(x[0], abs=1e-9)
        assert sleeve - TWO.t_inf_c == pytest.approx(x[1], abs=1e-9)
    assert TWO.steady_gain_k_per_v2 == pytest.approx(pm.steady_gain_k_per_v2, rel=1e-12)
    assert TWO.poles_per_s() == pytest.approx(tuple(pm.poles_per_s()), rel=1e-9)


def test_steady_state_and_derivative() -> None:
    temp, sleeve = TWO.t_inf_c, TWO.t_inf_c
    for _ in range(2000):  # 200 s at 0.1 s: many slow time constants (1/0.22 s)
        temp, sleeve = TWO.step_exact(temp, sleeve, 3.0, 0.1)
    assert temp == pytest.approx(TWO.steady_temp_c(3.0), abs=1e-6)
    assert sleeve == pytest.approx(TWO.steady_sleeve_c(3.0), abs=1e-6)
    # at rest both rates vanish
    assert TWO.f_hat(temp, sleeve) + TWO.g_hat * 9.0 == pytest.approx(0.0, abs=1e-6)
    assert TWO.sleeve_rate(temp, sleeve) == pytest.approx(0.0, abs=1e-6)
    # one tiny exact step is the derivative
    t1, s1 = TWO.step_exact(40.0, 30.0, 2.5, 1e-6)
    assert (t1 - 40.0) / 1e-6 == pytest.approx(TWO.f_hat(40.0, 30.0) + TWO.g_hat * 6.25,
                                               rel=1e-5)
    assert (s1 - 30.0) / 1e-6 == pytest.approx(TWO.sleeve_rate(40.0, 30.0), rel=1e-5)


def test_lead_lag_structure_and_first_order_summary() -> None:
    p_slow, p_fast = TWO.poles_per_s()
    assert p_slow < TWO.zero_per_s < p_fast
    assert TWO.lag_s == pytest.approx(1.0 / p_slow)
    fo = TWO.first_order()
    assert fo.steady_temp_c(3.0) == pytest.approx(TWO.steady_temp_c(3.0), rel=1e-12)
    # the slow mode's sleeve: a free decay from that state stays on it
    t0 = 50.0
    s0 = TWO.slow_mode_sleeve_c(t0)
    t1, s1 = TWO.free_response(t0, s0, 1.0)
    assert (t1 - TWO.t_inf_c) / (t0 - TWO.t_inf_c) == pytest.approx(math.exp(-p_slow), rel=1e-9)
    assert s1 == pytest.approx(TWO.slow_mode_sleeve_c(t1), rel=1e-9)
    assert TWO.free_response(t0, s0, math.inf) == (TWO.t_inf_c, TWO.t_inf_c)


def test_reconstruction_for_training_data() -> None:
    t = np.arange(0.0, 30.0, DT_S)
    v = np.where(t < 15.0, 3.3, 0.0)
    temp, sleeve = two_node_temperatures(TWO, t, v)
    assert temp[0] == sleeve[0] == TWO.t_inf_c
    a, b = TWO.t_inf_c, TWO.t_inf_c
    for k in range(1, 200):
        a, b = TWO.step_exact(a, b, float(v[k - 1]), DT_S)
    assert temp[199] == pytest.approx(a, abs=1e-12) and sleeve[199] == pytest.approx(b)
    # the lead–lag: faster initial rise than eq 13 with the same steady state and the slow pole
    fo = TWO.first_order()
    assert temp[50] - 20.0 > 1.5 * (fo.step_exact(20.0, 3.3, 1.0) - 20.0)


def steep_model() -> hrnn.HrnnModel:
    tf = np.linspace(0.45, 0.6, 16)
    return make_model(tf, tf, np.full(16, 1 / 16), chi=300.0)


def _observer_run(gain_l: float, start_offset_k: float, volts: float = 2.87,
                  steps: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """Plant: the two-node model (exact) with the steep HRNN as its angle map."""
    m = steep_model()
    tab = hrnn_inverse.tables(m)
    temp, sleeve, f = 20.0, 20.0, m.initial_state()
    st = observer.initial_observer(m, TWO)
    assert st.sleeve_c == TWO.t_inf_c
    st = observer.ObserverState(20.0 + start_offset_k, st.f, st.angle_norm,
                                sleeve_c=20.0 + start_offset_k)
    err_t, err_s = np.empty(steps), np.empty(steps)
    for q in range(steps):
        temp, sleeve = TWO.step_exact(temp, sleeve, volts, DT_S)
        f, angle = hrnn.step(m, f, temp)
        st = observer.observer_step(m, tab, TWO, gain_l, st, volts, angle, DT_S)
        err_t[q], err_s[q] = st.temp_c - temp, st.sleeve_c - sleeve  # type: ignore[operator]
    return err_t, err_s


def test_two_node_observer_stable_and_converges() -> None:
    """L = 2000 on the steep HRNN (forward Euler's limit exceeded, tests/test_observer.py):
    the implicit two-node step stays stable and To tracks T; So follows the sleeve."""
    err_t, err_s = _observer_run(2000.0, 10.0)
    assert abs(err_t[0]) > 5.0
    assert np.max(np.abs(err_t[1000:])) < 0.05
    assert np.max(np.abs(err_s[1000:])) < 0.5
    # the sleeve's error decays at least as the sleeve's own dynamics once To is right
    assert abs(err_s[-1]) < 0.2 * abs(err_s[50])


def test_two_node_observer_without_innovation_is_the_model() -> None:
    """L = 0: the observer is the two-node model integrated by backward Euler (first order in
    dt: within a few tenths of a kelvin of the exact step over a heating transient)."""
    err_t, err_s = _observer_run(0.0, 0.0, steps=500)
    assert np.max(np.abs(err_t)) < 0.3 and np.max(np.abs(err_s)) < 0.3


def test_u_eq_makes_the_tendon_follow_the_reference_rate() -> None:
    gains = smc.SmcGains(k_switch=0.0, lambda_i=0.0, lambda_p=0.0)
    st = smc.SmcState(temp_ref_prev_c=49.9)
    temp, sleeve = 50.0, 35.0
    _, out = smc.smc_step(gains, TWO, st, temp, 50.0, DT_S, 4.0, sleeve_c=sleeve)
    # eq (10) with e = 0: f̂(T, S) + ĝ u_eq = Ṫr = 5 K/s
    assert TWO.f_hat(temp, sleeve) + TWO.g_hat * out.u_eq == pytest.approx(5.0, rel=1e-9)
    with pytest.raises(ValueError, match="sleeve"):
        smc.smc_step(gains, TWO, st, temp, 50.0, DT_S, 4.0)


def test_reachable_rates_use_the_sleeve() -> None:
    lo_hot = smc.reachable_temp_ref(TWO, 50.0, 50.0, 0.0, DT_S, 4.0, 1.0, sleeve_c=49.0)
    lo_cold = smc.reachable_temp_ref(TWO, 50.0, 50.0, 0.0, DT_S, 4.0, 1.0, sleeve_c=25.0)
    # a warm sleeve slows the tendon's cooling: the reference may fall less per step
    assert lo_hot == pytest.approx(50.0 + DT_S * TWO.f_hat(50.0, 49.0))
    assert lo_cold < lo_hot
    assert smc.steady_reachable_temp_c(TWO, 4.0) == pytest.approx(TWO.steady_temp_c(4.0))
    assert smc.steady_reachable_temp_c(ThermalModel(), 4.0) == ThermalModel().steady_temp_c(4.0)


def test_iismc_with_two_node_model_runs_and_tracks() -> None:
    """Closed loop on the two-node plant with the steep HRNN as the angle map: the two-node
    IISMC holds a step reference; the sleeve state is carried."""
    m = steep_model()
    ctrl = Iismc(m, thermal=TWO.first_order(), thermal_sleeve=TWO)
    st = ctrl.initial_state()
    assert st.observer.sleeve_c == TWO.t_inf_c
    temp, sleeve, f = 20.0, 20.0, m.initial_state()
    f, angle = hrnn.step(m, f, temp)
    lo, hi = (float(m.norm.norm_to_angle(x)) for x in (0.0, 1.0))
    ref = lo + 0.5 * (hi - lo)
    errs = []
    volts = 0.0
    for _ in range(1500):
        st, res = ctrl.step(st, angle, ref, DT_S)
        volts = res.volts
        temp, sleeve = TWO.step_exact(temp, sleeve, volts, DT_S)
        f, angle = hrnn.step(m, f, temp)
        errs.append(angle - ref)
    assert st.observer.sleeve_c is not None and st.observer.sleeve_c > 25.0
    assert np.sqrt(np.mean(np.square(errs[-500:]))) < 0.02 * (hi - lo)
    warm = ctrl.warm_state(angle, st, 1.0)
    assert warm.observer.sleeve_c is not None and math.isfinite(warm.observer.sleeve_c)


def test_estimate_thermal_cannot_be_combined() -> None:
    with pytest.raises(ValueError, match="thermal_sleeve"):
        Iismc(steep_model(), thermal_sleeve=TWO, options=IismcOptions(estimate_thermal=True))


def test_config_keys(tmp_path) -> None:  # type: ignore[no-untyped-def]
    cfg = configfile.from_mapping(ControllerConfig, {}, source="c.yaml", prefix="controller")
    assert cfg.thermal_sleeve is None
    hrnn.save(steep_model(), tmp_path / "m.json")
    cfg = configfile.from_mapping(ControllerConfig, {
        "hrnn_model": str(tmp_path / "m.json"),
        "thermal_sleeve": {"h_ws_per_s": 2.7, "mu": 24.6, "h_sa_per_s": 0.23,
                           "gamma_w_k_per_s_v2": 7.1}}, source="c.yaml", prefix="controller")
    c = build_controller(cfg)
    assert isinstance(c, Iismc) and c.thermal_sleeve == TwoNodeThermal(2.7, 24.6, 0.23, 7.1)
    with pytest.raises(configfile.ConfigError) as err:
        configfile.from_mapping(ControllerConfig, {"thermal_sleeve": {"mu": 0}},
                                source="c.yaml", prefix="controller")
    assert str(err.value).startswith("c.yaml: controller.thermal_sleeve.mu: ")
    with pytest.raises(configfile.ConfigError, match=r"thermal_sleeve\.lag"):
        configfile.from_mapping(ControllerConfig, {"thermal_sleeve": {"lag": 1}},
                                source="c.yaml", prefix="controller")


def test_twin_runs_the_two_node_model(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The twin with ``thermal.sleeve``: its tendon follows the two-node model exactly; the file
    round-trips; a lag_s on top of a sleeve is an error naming the key."""
    from smactl.sim.plant import twin as tw

    th = tw.twin_thermal(TWO)
    assert th.two_node() == TWO and th.lag_s == 0.0
    assert tw.twin_thermal(ThermalModel()).sleeve is None
    m = steep_model()
    plant = tw.TwinPlant(th, m)
    t = np.arange(0.0, 10.0, DT_S)
    v = np.where(t < 6.0, 3.2, 0.0)
    ref, _ = two_node_temperatures(TWO, t, v)
    for k in range(1, t.size):
        plant.step(float(v[k - 1]), DT_S)
        assert plant.temp_c == pytest.approx(ref[k], abs=1e-9)
    hrnn.save(m, tmp_path / "m.json")
    cfg = tw.TwinConfig(th, "m.json")
    (tmp_path / "twin.yaml").write_text(tw.twin_yaml(cfg))
    loaded = tw.load_twin(tmp_path / "twin.yaml")
    assert loaded.config.thermal.two_node() == TWO
    text = tw.twin_yaml(tw.TwinConfig(dataclasses.replace(th, lag_s=1.0), "m.json"))
    (tmp_path / "bad.yaml").write_text(text)
    with pytest.raises(configfile.ConfigError, match=r"thermal\.lag_s"):
        tw.load_twin(tmp_path / "bad.yaml")
