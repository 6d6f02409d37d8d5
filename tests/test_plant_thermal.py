"""The plant's thermal models (sim.plant.thermal): single node (eq 13) and wire + PTFE sleeve."""

from __future__ import annotations

import dataclasses
import math
import pathlib
import re

import numpy as np
import pytest
import yaml
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from smactl.controller.config.configfile import ConfigError
from smactl.sim.plant import thermal
from smactl.sim.plant.hem import (
    DEFAULT_PLANT_CONFIG,
    Plant,
    PlantParams,
    initial_state,
    load_plant_params,
    plant_step,
    simulate,
)

SINGLE = PlantParams()
SLEEVE = dataclasses.replace(SINGLE, thermal_model="sleeve")
H, GAMMA = SINGLE.h_per_s, SINGLE.gamma_k_per_s_v2


def with_lag(lag: float, base: PlantParams = SLEEVE) -> PlantParams:
    return dataclasses.replace(base, sleeve=dataclasses.replace(base.sleeve, lag_scale=lag))


def steps(*pairs: tuple[float, float], dt_s: float = 0.02) -> np.ndarray:
    """Piecewise-constant voltage: (volts, seconds) pairs."""
    return np.concatenate([np.full(round(s / dt_s), v) for v, s in pairs])


# ---------------------------------------------------------------- limits


def test_massless_sleeve_is_exactly_the_single_node_plant() -> None:
    v = steps((3.4, 6.0), (0.0, 4.0), (3.1, 5.0))
    t1, a1, _ = simulate(SINGLE, v, 0.02)
    t0, a0, _ = simulate(with_lag(0.0), v, 0.02)
    assert np.array_equal(t0, t1) and np.array_equal(a0, a1)


def test_vanishing_sleeve_converges_to_the_single_node_plant() -> None:
    v = steps((3.4, 8.0), (0.0, 6.0))
    t1, _, _ = simulate(SINGLE, v, 0.02)
    errs = [float(np.max(np.abs(simulate(with_lag(lag), v, 0.02)[0] - t1)))
            for lag in (1e-2, 1e-3, 1e-4)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 0.01  # K


@pytest.mark.parametrize("lag", [0.5, 1.0, 4.0])
def test_sleeve_steady_state_is_the_papers(lag: float) -> None:
    p = with_lag(lag)
    m = p.thermal
    assert m.steady_gain_k_per_v2 == pytest.approx(GAMMA / H, rel=1e-9)
    temp, _, final = simulate(p, np.full(int(12 / m.poles_per_s()[0] / 0.05), 3.2), 0.05)
    assert temp[-1] == pytest.approx(p.t_inf_c + GAMMA / H * 3.2**2, abs=0.01)
    # the tube settles between wire and room: T∞ + G_ws/(G_ws + G_sa) (Tw − T∞)
    share = m.h_ws_per_s / (m.h_ws_per_s + m.mu * m.h_sa_per_s)
    assert final.sleeve_temp_c == pytest.approx(p.t_inf_c + share * (temp[-1] - p.t_inf_c),
                                                abs=0.01)


def test_sleeve_adds_a_slow_pole_and_a_fast_initial_rise() -> None:
    m = SLEEVE.thermal
    p_slow, p_fast = m.poles_per_s()
    assert p_slow < H < p_fast
    assert m.gamma_w_k_per_s_v2 > GAMMA  # the small wire heats faster than eq 13 says at first
    # free cooling after a long hold: the late decay rate is the slow pole, the early one faster
    temp, _, _ = simulate(SLEEVE, steps((3.0, 40.0), (0.0, 30.0), dt_s=0.01), 0.01)
    cool = temp[4000:] - SLEEVE.t_inf_c
    t = 0.01 * np.arange(1, len(cool) + 1)
    late = (t > 15.0) & (t < 25.0)
    rate_late = -np.polyfit(t[late], np.log(cool[late]), 1)[0]
    assert rate_late == pytest.approx(p_slow, rel=0.01)
    rate_early = -math.log(cool[20] / cool[0]) / (t[20] - t[0])
    assert rate_early > 2.0 * H


def test_sleeve_is_a_lead_lag_not_a_delay() -> None:
    """V² → Tw has its zero between the poles: the phase never passes −90° (module docstring)."""
    m = SLEEVE.thermal
    a, b = m.a_matrix, m.b_vector
    p_slow, p_fast = m.poles_per_s()
    zero = m.h_ws_per_s / m.mu + m.h_sa_per_s
    assert p_slow < zero < p_fast
    for w in np.geomspace(1e-3, 1e3, 200):
        g = np.linalg.solve(1j * w * np.eye(2) - a, b)[0]
        assert -90.0 < math.degrees(np.angle(g)) < 0.0


def test_energy_balance() -> None:
    """Per unit wire capacity: ΔTw + μ ΔTs = ∫ γ_w V² dt − ∫ μ h_sa (Ts − T∞) dt."""
    p = dataclasses.replace(SLEEVE, dt_s=0.001)
    m = p.thermal
    dt = 0.001
    v = steps((3.5, 3.0), (1.0, 2.0), (0.0, 3.0), dt_s=dt)
    plant = Plant(p)
    tw0, ts0 = plant.temp_c, plant.sleeve_temp_c
    assert ts0 is not None
    ts_prev, loss = ts0, 0.0
    for vi in v:
        plant.step(float(vi), dt)
        ts = plant.sleeve_temp_c
        assert ts is not None
        loss += 0.5 * dt * m.mu * m.h_sa_per_s * (ts_prev + ts - 2 * p.t_inf_c)  # trapezoid
        ts_prev = ts
    heat = m.gamma_w_k_per_s_v2 * float(np.sum(v**2)) * dt
    stored = (plant.temp_c - tw0) + m.mu * (ts_prev - ts0)
    assert stored == pytest.approx(heat - loss, rel=1e-4)


def test_exact_integration_matches_rk45() -> None:
    m = SLEEVE.thermal
    a, b = m.a_matrix, m.b_vector
    dt = 0.02
    v = steps((3.6, 2.0), (0.7, 1.0), (3.0, 3.0), (0.0, 2.0), dt_s=dt)
    temp, _, _ = simulate(SLEEVE, v, dt)
    x = np.zeros(2)
    ref = np.empty(len(v))
    for i, vi in enumerate(v):
        sol = solve_ivp(lambda _t, y, u=vi * vi: a @ y + b * u, (0.0, dt), x, method="RK45",
                        rtol=1e-11, atol=1e-12)
        x = sol.y[:, -1]
        ref[i] = x[0] + SLEEVE.t_inf_c
    assert np.max(np.abs(temp - ref)) < 1e-6


def test_state_carries_the_sleeve_and_steps_compose() -> None:
    s0 = initial_state(SLEEVE)
    assert s0.sleeve_temp_c == SLEEVE.t_inf_c and initial_state(SINGLE).sleeve_temp_c is None
    s = plant_step(SLEEVE, plant_step(SLEEVE, s0, 3.4, 0.5), 3.4, 0.5)
    temp, _, final = simulate(SLEEVE, np.full(50, 3.4), 0.02)
    assert s.temp_c == pytest.approx(temp[-1], abs=1e-9)
    assert s.sleeve_temp_c == pytest.approx(final.sleeve_temp_c, abs=1e-9)


# ---------------------------------------------------------------- calibration and wires


@settings(max_examples=15, deadline=None, phases=(Phase.explicit, Phase.generate))
@given(lag=st.floats(0.2, 6.0), tube_id_mm=st.floats(0.2, 0.4), wall_mm=st.floats(0.05, 0.4),
       h_scale=st.floats(0.6, 1.5))
def test_calibration_identifies_as_the_target(lag, tube_id_mm, wall_mm, h_scale) -> None:
    sleeve = thermal.SleeveGeometry(tube_id_mm * 1e-3, (tube_id_mm + 2 * wall_mm) * 1e-3, lag)
    h = H * h_scale
    m = thermal.build("sleeve", "0.127mm", h, GAMMA, sleeve)
    # rel 7.5e-3: a first-order fit of a two-node response is off most at the domain's
    # heaviest sleeve; the worst found on a grid over lag 4.5-6, bore 0.2-0.4 mm, wall
    # 0.25-0.4 mm, h x0.6-1.5 was 5.2e-3 (lag 6, bore and wall 0.4 mm, h x1.05; a random draw
    # near there failed the earlier 5e-3), so 7.5e-3 holds over the whole domain with margin
    assert thermal.first_order_fit_h(m, h) == pytest.approx(h, rel=7.5e-3)
    assert m.steady_gain_k_per_v2 == pytest.approx(GAMMA / h, rel=1e-9)
    assert m.h_sa_per_s > 0 and m.gamma_w_k_per_s_v2 > GAMMA


def test_material_numbers() -> None:
    c_w = thermal.wire_capacity_j_per_m_k(0.127e-3)
    assert c_w == pytest.approx(6450 * 837 * math.pi * (0.0635e-3) ** 2, rel=1e-12)
    geom = SLEEVE.sleeve.geometry
    assert thermal.tube_capacity_j_per_m_k(geom) / c_w == pytest.approx(12.3, abs=0.05)
    g_ws = thermal.wire_tube_conductance_w_per_m_k(0.127e-3, geom)
    assert 0.15 < g_ws < 0.2  # W/(m K): the air gap dominates the PTFE wall
    assert SLEEVE.thermal.mu == pytest.approx(thermal.tube_capacity_j_per_m_k(geom) / c_w)


@pytest.mark.parametrize("model", ["single", "sleeve"])
@pytest.mark.parametrize(("wire", "ratio"), [("0.25mm", 5.4 / 1.6), ("0.38mm", 10.5 / 1.6)])
def test_thicker_wires_are_time_scaled(model: str, wire: str, ratio: float) -> None:
    ref = dataclasses.replace(SINGLE, thermal_model=model)
    thick = dataclasses.replace(ref, wire=wire)
    assert thick.h_apparent_per_s == pytest.approx(H / ratio)
    assert thick.gamma_apparent_k_per_s_v2 == pytest.approx(GAMMA / ratio)
    assert thick.thermal.steady_gain_k_per_v2 == pytest.approx(GAMMA / H)
    np.testing.assert_allclose(thick.thermal.poles_per_s(), ref.thermal.poles_per_s() / ratio)
    # the same response, stretched in time
    t_ref, _, _ = simulate(ref, np.full(100, 3.3), 0.05)
    t_thick, _, _ = simulate(thick, np.full(round(100 * ratio * 20), 3.3), 0.0025)
    k = np.round(np.arange(1, 101) * ratio * 20).astype(int) - 1
    np.testing.assert_allclose(t_thick[k], t_ref, atol=0.05)


def test_physical_outer_film_keeps_only_the_steady_state() -> None:
    p = dataclasses.replace(SLEEVE, sleeve=dataclasses.replace(SLEEVE.sleeve,
                                                               outer_film_w_per_m2_k=42.0))
    m, geom = p.thermal, p.sleeve.geometry
    g_sa = 42.0 * math.pi * geom.tube_od_m
    assert m.mu * m.h_sa_per_s * thermal.wire_capacity_j_per_m_k(0.127e-3) == pytest.approx(g_sa)
    assert m.steady_gain_k_per_v2 == pytest.approx(GAMMA / H)
    assert m.h_per_s == pytest.approx(thermal.first_order_fit_h(m, H), rel=1e-9)
    assert 0.1 < p.h_apparent_per_s < 0.2  # a free tube in still air is ~4x slower than eq 13
    assert p.gamma_apparent_k_per_s_v2 == pytest.approx(p.h_apparent_per_s * GAMMA / H)


def test_uncalibratable_sleeve_is_a_clear_error() -> None:
    loose = thermal.SleeveGeometry(10e-3, 11e-3, 1.0)  # a wide air gap: h_ws < h
    with pytest.raises(thermal.CalibrationError, match="must exceed h"):
        thermal.build("sleeve", "0.127mm", H, GAMMA, loose)


# ---------------------------------------------------------------- config file


def write_config(tmp_path: pathlib.Path, **changes: object) -> pathlib.Path:
    data = yaml.safe_load(DEFAULT_PLANT_CONFIG.read_text())
    for key, value in changes.items():
        node = data
        *parents, leaf = key.split("__")
        for parent in parents:
            node = node[parent]
        if value is None:
            del node[leaf]
        else:
            node[leaf] = value
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_shipped_config_is_single_node_and_one_key_selects_the_sleeve(tmp_path) -> None:
    shipped = load_plant_params()
    assert shipped.thermal_model == "single" and shipped.wire == "0.127mm"
    assert shipped.thermal.n_nodes == 1
    p = load_plant_params(write_config(tmp_path, thermal_model="sleeve"))
    assert p == SLEEVE and p.thermal.n_nodes == 2
    assert load_plant_params(write_config(tmp_path, wire="0.38mm")).wire == "0.38mm"


@pytest.mark.parametrize(
    ("changes", "key", "fragment"),
    [
        ({"thermal_model": "double"}, "thermal_model", "must be one of 'single', 'sleeve'"),
        ({"wire": "0.2mm"}, "wire", "must be one of"),
        ({"sleeve__lag_scale": -1.0}, "sleeve.lag_scale", "must be >= 0"),
        ({"sleeve__tube_id_m": "wide"}, "sleeve.tube_id_m", "expected a number"),
        ({"sleeve__lag_scale": None}, "sleeve.lag_scale", "missing required key"),
        ({"sleeve__bore_m": 1e-3}, "sleeve.bore_m", "unknown key"),
        ({"sleeve__outer_film_w_per_m2_k": 0.0}, "sleeve.outer_film_w_per_m2_k", "must be > 0"),
        ({"thermal_model": "sleeve", "sleeve__tube_id_m": 0.1e-3}, "sleeve.tube_id_m",
         "must exceed the 0.127 mm wire"),
        ({"thermal_model": "sleeve", "sleeve__tube_od_m": 0.3e-3}, "sleeve.tube_od_m",
         "must exceed sleeve.tube_id_m"),
        ({"thermal_model": "sleeve", "sleeve__tube_id_m": 10e-3, "sleeve__tube_od_m": 11e-3},
         "sleeve", "must exceed h"),
    ],
)
def test_bad_thermal_config_names_file_and_key(tmp_path, changes, key, fragment) -> None:
    path = write_config(tmp_path, **changes)
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: {re.escape(key)}: "):
        load_plant_params(path)
    with pytest.raises(ConfigError, match=re.escape(fragment)):
        load_plant_params(path)


# ---------------------------------------------------------------- identification


@pytest.mark.slow
def test_identification_of_the_sleeved_plant_gives_the_papers_h_and_gamma(tmp_path) -> None:
    """A 3.4 V step (20 s on, 20 s off) in lockstep, analysed from its log as the lab would."""
    from smactl.controller.core.openloop import StepProfile
    from smactl.controller.workflows import identify as identify_cli

    branch = identify_cli.sim_heating_curve(SLEEVE)
    log = identify_cli.run_and_log(StepProfile(3.4, 20.0, 20.0), tmp_path, "step",
                                   show_progress=False, params=SLEEVE)
    res = identify_cli.analyse_step(log, branch, SLEEVE.t_inf_c)
    assert res.h_method == "heating-branch"
    assert res.h_per_s == pytest.approx(H, rel=0.10)
    assert res.gamma_k_per_s_v2 == pytest.approx(GAMMA, rel=0.10)


@pytest.mark.slow
def test_paper_eq25_reads_the_papers_h_on_a_still_air_sleeve() -> None:
    """The reading of thermal.py's docstring: a free tube (42 W/(m² K)) is ~4× slower than eq 13,
    yet the paper's eq 25 (angle decay after a 3.4 V step) returns about the paper's h."""
    from smactl.controller.ident import identification as ide
    from smactl.controller.workflows import identify as identify_cli

    p = dataclasses.replace(SLEEVE, sleeve=dataclasses.replace(SLEEVE.sleeve,
                                                               outer_film_w_per_m2_k=42.0))
    dt = 0.02
    v = np.r_[np.full(round(60 / dt), 3.4), np.zeros(round(60 / dt))]
    _, ang, _ = simulate(p, v, dt)
    t = dt * np.arange(len(v))
    branch = identify_cli.sim_heating_curve(SINGLE)  # the material's branch (thermal-free)
    r = ide.identify_step(t, v, ang, t_inf_c=p.t_inf_c, branch=branch)
    assert r.h_eq25_per_s == pytest.approx(H, rel=0.15)
    assert r.h_per_s == pytest.approx(p.h_apparent_per_s, rel=0.10)
