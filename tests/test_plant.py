"""The simulated plant (sim.plant.hem): thermal model, HEM hysteresis, beam, noise, config."""

from __future__ import annotations

import dataclasses
import itertools
import math
import pathlib
import re

import numpy as np
import pytest
import yaml

from smactl.controller.config.configfile import ConfigError
from smactl.sim.plant.hem import (
    DEFAULT_PLANT_CONFIG,
    NoiseParams,
    Plant,
    PlantParams,
    angle_deg,
    benchmark_plant,
    duty_to_volts,
    initial_state,
    load_plant_params,
    parse_perturbation,
    perturb,
    plant_step,
    simulate,
    stress_pa,
    volts_to_duty,
)

P = load_plant_params()
# dt = 10 ms is accurate to ~0.1° (test_dt_10ms_agrees_with_1ms) and halves the cost of sweeps.
P10 = dataclasses.replace(P, dt_s=0.01)
# The cold beam's angle through a BLAS dot (test_initial_state_is_cold_and_straight): 288 ulp of
# the martensite fraction are 7.5e-12°; 1e-10° leaves a margin and is far below any tolerance
# on a bending angle.
ANGLE_DOT_ABS_DEG = 1e-10


def temp_path_volts(params: PlantParams, temps_c: np.ndarray, dt_s: float) -> np.ndarray:
    """Voltages that make the plant's temperature follow ``temps_c`` exactly (eq 13 under ZOH).

    Starting from T = temps_c[0]; T[i+1] = T_ss + (T[i] − T_ss) e^{−h dt} solved for V².
    Only valid where the path cools no faster than free convection (asserted).
    """
    decay = math.exp(-params.h_per_s * dt_s)
    t_ss = (temps_c[1:] - temps_c[:-1] * decay) / (1.0 - decay)
    v2 = (t_ss - params.t_inf_c) * params.h_per_s / params.gamma_k_per_s_v2
    assert np.all(v2 > -1e-9), "temperature path cools faster than free convection"
    return np.sqrt(np.clip(v2, 0.0, None))


def run_temp_path(params: PlantParams, temps_c: np.ndarray, dt_s: float = 0.02):
    state = dataclasses.replace(initial_state(params), temp_c=float(temps_c[0]))
    temp, angle, final = simulate(params, temp_path_volts(params, temps_c, dt_s), dt_s, state)
    return temp, angle, final


def ramp(*points: float, rate_k_per_s: float = 0.5, dt_s: float = 0.02) -> np.ndarray:
    """Piecewise-linear temperature path through ``points`` at ``rate_k_per_s``."""
    pieces = [np.array([points[0]])]
    for a, b in itertools.pairwise(points):
        n = max(1, round(abs(b - a) / rate_k_per_s / dt_s))
        pieces.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(pieces)


@pytest.fixture(scope="module")
def major_loop() -> tuple[np.ndarray, np.ndarray, int]:
    """Quasi-static sweep 20 → 90 → 30 °C at 0.5 K/s (as in the plant design's table)."""
    path = ramp(20.0, 90.0, 30.0)  # free cooling is slower than 0.5 K/s below ~21 °C
    temp, angle, _ = run_temp_path(P10, path)
    np.testing.assert_allclose(temp, path[1:], atol=1e-8)  # the path is followed exactly
    return temp, angle, int(np.argmax(temp))


# ---------------------------------------------------------------- thermal model (eq 13)


def test_initial_state_is_cold_and_straight() -> None:
    s = initial_state(P)
    assert s.temp_c == P.t_inf_c and s.x_minus is None and s.time_s == 0.0
    assert s.x_plus.shape == (24 * 12,) and np.all(s.x_plus == 1.0)
    # Not exactly 0: X+ is the hysteron weights' dot product with x+ = 1 (a BLAS dot, whose
    # summation order follows the CPU's kernel), 1 - 1.1e-16 here, and one ulp of X+ is 2.6e-14°
    # (5.3e-8 Pa). A dot of 288 terms is within 288 ulp (3.2e-14) of the exact sum, i.e. within
    # 7.5e-12° and 1.5e-5 Pa; the tolerances below leave a margin over that bound.
    assert angle_deg(P, s) == pytest.approx(0.0, abs=ANGLE_DOT_ABS_DEG)
    assert stress_pa(P, s) == pytest.approx(0.0, abs=1e-4)


@pytest.mark.parametrize("volts", [0.0, 1.0, 2.0, 2.5])
def test_thermal_steady_state(volts: float) -> None:
    # Below the transformation (T < 45 °C) nothing else moves T: T_ss = T∞ + (γ/h) V².
    temp, angle, _ = simulate(P, np.full(1000, volts), 0.02)  # 20 s ≫ 1/h = 1.57 s
    expected = P.t_inf_c + P.gamma_k_per_s_v2 / P.h_per_s * volts**2
    assert temp[-1] == pytest.approx(expected, abs=1e-3)
    assert abs(angle[-1]) < 1e-6


def test_thermal_transient_is_exact_exponential() -> None:
    # eq 13 is integrated exactly under zero-order hold: compare with eq 23's closed form.
    volts = 3.0
    temp, _, _ = simulate(P, np.full(200, volts), 0.02)
    t = 0.02 * np.arange(1, 201)
    t_ss = P.t_inf_c + P.gamma_k_per_s_v2 / P.h_per_s * volts**2
    np.testing.assert_allclose(temp, t_ss + (P.t_inf_c - t_ss) * np.exp(-P.h_per_s * t), atol=1e-9)


def test_latent_heat_slows_heating_but_not_steady_state() -> None:
    latent = dataclasses.replace(P10, latent_heat_k=29.0)
    t_l, a_l, _ = simulate(latent, np.full(1500, 3.25), 0.02)
    t_n, a_n, _ = simulate(P10, np.full(1500, 3.25), 0.02)
    assert np.max(t_n - t_l) > 0.5  # the M+→A transformation absorbs heat while it runs
    assert t_l[-1] == pytest.approx(t_n[-1], abs=0.05)
    assert a_l[-1] == pytest.approx(a_n[-1], abs=0.2)


# ---------------------------------------------------------------- hysteresis


# the design's prototype table (degrees) at T °C; cooling at 90 °C is the sweep's turning point
# and is not compared. Tolerance max(1.5°, 5 %): the prototype's sweep rate and peak are not
# documented; this implementation (0.5 K/s, peak 90 °C) agrees to within 1.0° everywhere.
TABLE_T = [40, 45, 50, 55, 60, 65, 70, 80, 90]
TABLE_HEAT = [0.0, 0.0, 0.6, 9.4, 22.6, 37.0, 51.8, 82.3, 112.4]
TABLE_COOL = [3.3, 13.6, 26.4, 40.6, 55.3, 69.9, 83.9, 109.8]


def test_major_loop_matches_design_table(major_loop) -> None:
    temp, angle, top = major_loop
    heat = np.interp(TABLE_T, temp[: top + 1], angle[: top + 1])
    cool = np.interp(TABLE_T[:8], temp[top:][::-1], angle[top:][::-1])
    for got, want in zip(np.concatenate([heat, cool]), TABLE_HEAT + TABLE_COOL, strict=True):
        assert got == pytest.approx(want, abs=max(1.5, 0.05 * want))


def test_major_loop_shape(major_loop) -> None:
    temp, angle, top = major_loop
    heat, cool = angle[: top + 1], angle[top:]
    assert np.all(np.diff(heat) >= -1e-9)  # heating only bends further
    # cooling only straightens, after a short thermally activated tail at the top (measured:
    # +0.16° over 2.6 s, the kernels nearest their threshold are still slowly transforming)
    assert cool.max() - cool[0] < 0.3
    assert np.all(np.diff(cool[round(3.0 / 0.02) :]) <= 1e-9)
    assert angle[temp < 35.0][-1] < 0.05  # straight again below ~35 °C
    # hysteresis: at 55 °C the cooling branch lies far above the heating branch
    a_heat = np.interp(55, temp[: top + 1], heat)
    a_cool = np.interp(55, temp[top:][::-1], cool[::-1])
    assert a_cool - a_heat > 20.0


def test_minor_loop_return_point_memory(major_loop) -> None:
    temp_major, angle_major, top = major_loop
    # heat to 60 °C on the major branch, cool to 52 °C, reheat to 60 °C, go on to 66 °C
    path = ramp(20.0, 60.0, 52.0, 60.0, 66.0)
    temp, angle, _ = run_temp_path(P10, path)
    i_first = int(np.argmin(np.abs(temp - 60.0)))  # first visit of 60 °C
    i_low = int(np.argmin(np.where(np.arange(len(temp)) > i_first, temp, np.inf)))
    i_back = i_low + int(np.argmin(np.abs(temp[i_low:] - 60.0)))
    a_first, a_back = angle[i_first], angle[i_back]
    # the descent of a minor loop hardly moves the angle near the top of the loop …
    # (measured 0.6°: the reverse transformation starts near 50 °C at this stress) …
    assert 0.0 < a_first - angle[i_low] < 1.5
    # … and the reheat inside the minor loop stays flat until it rejoins the major branch
    # (measured: 0.9° peak to peak; right after the reversal the last kernels still creep
    # back by 0.01° per sample):
    reheat = angle[i_low : i_back + 1]
    assert np.all(np.diff(reheat) >= -0.05)
    assert np.ptp(reheat) < 1.5
    # whereas on the major branch the same 8 K of heating bends the beam by > 15°:
    heat_t, heat_a = temp_major[: top + 1], angle_major[: top + 1]
    assert np.interp(60, heat_t, heat_a) - np.interp(52, heat_t, heat_a) > 15
    # return-point memory: back at 60 °C it is where it left the major branch …
    assert a_back == pytest.approx(a_first, abs=0.3)
    # … and further heating follows the major heating branch
    major_heat = np.interp(66.0, temp_major[: top + 1], angle_major[: top + 1])
    assert angle[-1] == pytest.approx(major_heat, abs=0.3)


def test_nested_minor_loop_from_cooling_branch() -> None:
    # cool from 70 °C to 55 °C, reheat to 62 °C, cool again: the second descent returns to
    # the turning point at 55 °C (wiping-out / return-point memory on the cooling side).
    path = ramp(20.0, 70.0, 55.0, 62.0, 55.0)
    temp, angle, _ = run_temp_path(P10, path)
    i_top = int(np.argmax(temp))
    i_turn = i_top + int(np.argmax(temp[i_top:] <= 55.0 + 1e-9))  # first reversal at 55 °C
    after = angle[i_turn + 1 :]
    assert angle[-1] == pytest.approx(angle[i_turn], abs=0.3)
    assert np.ptp(after) < 3.0  # inside the loop the angle hardly moves


@pytest.mark.parametrize(
    ("volts", "temp_c", "angle"),
    [(3.0, 55.0, 10.3), (3.25, 61.0, 26.5), (3.5, 67.0, 46.0)],
)
def test_steady_states_match_design(volts: float, temp_c: float, angle: float) -> None:
    temp, ang, _ = simulate(P10, np.full(1500, volts), 0.02)  # 30 s from cold
    assert temp[-1] == pytest.approx(temp_c, abs=0.6)  # the doc rounds to whole °C
    assert ang[-1] == pytest.approx(angle, abs=1.0)
    assert abs(ang[-1] - ang[-250]) < 0.1  # settled (slow thermally activated creep remains)


def test_step_response_up_and_down() -> None:
    dt = 0.02
    volts = np.concatenate([np.full(1000, 3.25), np.zeros(1000)])
    temp, angle, final = simulate(P10, volts, dt)
    up, down = angle[:1000], angle[1000:]
    assert np.all(np.diff(up) >= -1e-9) and np.all(np.diff(down) <= 1e-9)
    # the angle lags the temperature: nothing moves until T crosses ~48 °C
    t_start = temp[np.argmax(up > 0.1)]
    assert 45.0 < t_start < 55.0
    assert up[-1] == pytest.approx(26.5, abs=1.0)
    # thermal time constant 1/h: 63 % of the temperature rise after 1/h seconds
    i_tau = round(1.0 / P.h_per_s / dt) - 1
    rise = (temp[i_tau] - P.t_inf_c) / (temp[999] - P.t_inf_c)
    assert rise == pytest.approx(1 - math.exp(-1), abs=0.01)
    assert down[-1] < 0.05 and final.temp_c < 21.0
    assert final.time_s == pytest.approx(40.0)


@pytest.mark.slow
def test_dt_10ms_agrees_with_1ms() -> None:
    # a fast 40 s triangle 0 → 3.6 → 0 V; measured: 0.13° max difference (first order in dt),
    # 0.06° at the default dt = 5 ms.
    volts = np.interp(np.arange(0, 40, 0.02), [0, 20, 40], [0, 3.6, 0])
    _, fine, _ = simulate(dataclasses.replace(P, dt_s=0.001), volts, 0.02)
    _, coarse, _ = simulate(P10, volts, 0.02)
    assert fine.max() > 30.0
    assert np.max(np.abs(fine - coarse)) < 0.2


def test_three_phase_option() -> None:
    p3 = dataclasses.replace(P10, phases=3)
    s = initial_state(p3)
    assert s.x_minus is not None and np.all(s.x_minus == 0)
    volts = np.concatenate([np.full(1000, 3.5), np.zeros(1000)])
    _, a3, final3 = simulate(p3, volts, 0.02)
    _, a2, _ = simulate(P10, volts, 0.02)
    assert a3[999] == pytest.approx(a2[999], abs=1.0)  # heating from M+ is nearly 2-phase
    assert final3.x_minus is not None
    xp, xm = final3.x_plus, final3.x_minus
    assert np.all(xp >= -1e-12) and np.all(xm >= -1e-12) and np.all(xp + xm <= 1 + 1e-12)
    # the plant design's pitfall: cooling leaves some M− and a residual bend (~12°)
    assert xm.mean() > 0.05 and 5.0 < a3[-1] < 20.0 and a2[-1] < 0.05


# ---------------------------------------------------------------- API consistency


def test_plant_step_is_pure_and_matches_simulate() -> None:
    s0 = initial_state(P)
    x0 = s0.x_plus.copy()
    s = s0
    volts = [3.2] * 100 + [2.0] * 50
    for v in volts:
        s = plant_step(P, s, v, 0.02)
    assert np.array_equal(s0.x_plus, x0) and s0.temp_c == P.t_inf_c
    with pytest.raises(ValueError):
        s.x_plus[0] = 0.5  # states are immutable
    temp, angle, final = simulate(P, np.array(volts), 0.02)
    assert s.temp_c == final.temp_c == temp[-1]
    assert angle_deg(P, s) == pytest.approx(angle[-1], abs=1e-12)
    assert s.time_s == pytest.approx(3.0)


def test_plant_class_matches_simulate_and_resets() -> None:
    volts = np.linspace(0, 3.4, 300)
    temp, angle, _ = simulate(P, volts, 0.02)
    plant = Plant(P)
    out = [plant.step(v, 0.02) for v in volts]
    assert out == pytest.approx(angle.tolist(), abs=1e-12)
    assert plant.temp_c == temp[-1] and plant.true_angle_deg == plant.angle_deg == out[-1]
    assert 0 < plant.x_martensite < 1 and plant.time_s == pytest.approx(6.0)
    plant.reset()
    assert plant.temp_c == P.t_inf_c and plant.time_s == 0.0
    assert plant.angle_deg == pytest.approx(0.0, abs=ANGLE_DOT_ABS_DEG)  # a BLAS dot: see above


def test_substeps_do_not_depend_on_call_pattern() -> None:
    # one call of 0.02 s == two calls of 0.01 s at the internal dt of 10 ms
    a, b = Plant(P10), Plant(P10)
    for _ in range(200):
        a.step(3.3, 0.02)
        b.step(3.3, 0.01)
        b.step(3.3, 0.01)
    assert a.angle_deg == pytest.approx(b.angle_deg, abs=1e-9)


def test_bad_inputs_rejected() -> None:
    plant = Plant(P)
    with pytest.raises(ValueError, match="finite"):
        plant.step(float("nan"), 0.02)
    with pytest.raises(ValueError, match="dt_s"):
        plant.step(1.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        simulate(P, np.array([1.0, np.inf]), 0.02)


# ---------------------------------------------------------------- noise


def noisy(**kw: float) -> PlantParams:
    return dataclasses.replace(P, noise=dataclasses.replace(P.noise, **kw))


def measurements(plant: Plant, n: int) -> list[float | None]:
    out = []
    for _ in range(n):
        plant.step(3.25, 0.02)
        out.append(plant.measure_angle_deg())
    return out


def test_noise_is_seeded_and_reproducible() -> None:
    p = noisy(angle_sigma_deg=0.5)
    a, b, c = Plant(p, seed=7), Plant(p, seed=7), Plant(p, seed=8)
    ma, mb, mc = measurements(a, 200), measurements(b, 200), measurements(c, 200)
    assert ma == mb and ma != mc
    a.reset()
    assert measurements(a, 200) == ma  # reset restarts the noise stream


def test_noise_statistics_dropouts_and_outliers() -> None:
    plant = Plant(noisy(angle_sigma_deg=0.5))
    errors = []
    for _ in range(3000):
        plant.step(1.0, 0.02)  # straight beam: true angle 0
        m = plant.measure_angle_deg()
        assert m is not None
        errors.append(m - plant.angle_deg)
    assert np.std(errors) == pytest.approx(0.5, rel=0.08)
    assert abs(np.mean(errors)) < 0.05
    plant = Plant(noisy(angle_sigma_deg=0.0, dropout_prob=0.3, outlier_prob=0.2))
    got = measurements(plant, 2000)
    drops = sum(m is None for m in got)
    assert drops / len(got) == pytest.approx(0.3, abs=0.04)
    outliers = sum(m is not None and abs(m - plant.angle_deg) > 0.5 for m in got[-500:])
    assert 50 < outliers < 170  # ≈ 0.2 · 0.7 · 500 · P(|N(0, 5°)| > 0.5°) ≈ 64 … 70
    clean = Plant(noisy(angle_sigma_deg=0.0))
    clean.step(3.25, 0.02)
    assert clean.measure_angle_deg() == clean.angle_deg


# ---------------------------------------------------------------- perturbations


def test_perturb_changes_the_plant() -> None:
    volts = np.full(1500, 3.1)
    t0, a0, _ = simulate(P10, volts, 0.02)
    hot = perturb(P10, h_scale=0.8, gamma_scale=1.2)
    t1, a1, _ = simulate(hot, volts, 0.02)
    assert t1[-1] - P.t_inf_c == pytest.approx((t0[-1] - P.t_inf_c) * 1.2 / 0.8, rel=1e-6)
    assert a1[-1] > a0[-1] + 10.0
    warm = perturb(P10, t_inf_shift_c=2.0)
    assert simulate(warm, volts[:10], 0.02)[1].size == 10
    assert warm.t_inf_c == 22.0 and initial_state(warm).temp_c == 22.0
    # shifting the loop centre shifts the curve θ(T): θ'(T + 3) ≈ θ(T)
    path = ramp(20.0, 64.0)
    _, a_nom, _ = run_temp_path(P10, path)
    _, a_shift, _ = run_temp_path(perturb(P10, t_t_shift_c=3.0), path + 3.0)
    np.testing.assert_allclose(a_shift, a_nom, atol=0.3)
    assert perturb(P10) == P10
    with pytest.raises(ValueError):
        perturb(P10, h_scale=0.0)


def test_parse_perturbation() -> None:
    assert parse_perturbation("h=0.8,gamma=1.2,t_inf=+2,t_t=-3") == {
        "h_scale": 0.8,
        "gamma_scale": 1.2,
        "t_inf_shift_c": 2.0,
        "t_t_shift_c": -3.0,
    }
    assert parse_perturbation(" h = 0.9 , ") == {"h_scale": 0.9}
    assert parse_perturbation("") == {}
    p = perturb(P, **parse_perturbation("gamma=1.1"))
    assert p.gamma_k_per_s_v2 == pytest.approx(2.47 * 1.1)
    with pytest.raises(ConfigError, match=r"unknown name 'tau'.*known: h, gamma, t_inf, t_t"):
        parse_perturbation("h=1,tau=2")
    with pytest.raises(ConfigError, match="not a number"):
        parse_perturbation("h=fast")
    with pytest.raises(ConfigError, match="name=value"):
        parse_perturbation("h")
    with pytest.raises(ConfigError, match="finite"):
        parse_perturbation("h=nan")


# ---------------------------------------------------------------- PWM helpers


def test_pwm_helpers() -> None:
    assert volts_to_duty(2.5, 5.0) == pytest.approx(0.25)
    assert volts_to_duty(6.0, 5.0) == 1.0 and volts_to_duty(-1.0, 5.0) == 0.0
    assert volts_to_duty(float("nan"), 5.0) == 0.0
    assert duty_to_volts(0.25, 5.0) == pytest.approx(2.5)
    assert duty_to_volts(1.5, 5.0) == 5.0 and duty_to_volts(-0.1, 5.0) == 0.0
    for v in (0.0, 1.3, 3.25, 5.0):
        assert duty_to_volts(volts_to_duty(v, 5.0), 5.0) == pytest.approx(v)
    with pytest.raises(ValueError):
        volts_to_duty(1.0, 0.0)
    with pytest.raises(ValueError):
        duty_to_volts(0.5, -5.0)


def test_benchmark_runs() -> None:
    assert benchmark_plant(seconds=0.2) > 0  # speed itself is reported, never asserted


# ---------------------------------------------------------------- config file


def test_shipped_config_is_the_design_operating_point() -> None:
    assert DEFAULT_PLANT_CONFIG.is_file()
    defaults = PlantParams()
    assert load_plant_params() == defaults
    assert load_plant_params(DEFAULT_PLANT_CONFIG) == defaults
    assert defaults.k_beam_pa == pytest.approx(10.26e9, rel=1e-3)
    assert math.degrees(defaults.length_m / (defaults.offset_a_m * defaults.k_beam_pa)) * 1e6 == (
        pytest.approx(0.491, abs=1e-3)
    )  # degrees per MPa, the plant design
    assert defaults.noise == NoiseParams()


def write_config(tmp_path: pathlib.Path, **changes: object) -> pathlib.Path:
    data = yaml.safe_load(DEFAULT_PLANT_CONFIG.read_text())
    for key, value in changes.items():
        node = data
        *parents, leaf = key.split("__")
        for parent in parents:
            node = node[parent]
        if value is _DELETE:
            del node[leaf]
        else:
            node[leaf] = value
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


_DELETE = object()


@pytest.mark.parametrize(
    ("changes", "key", "fragment"),
    [
        ({"h_per_s": "fast"}, "h_per_s", "expected a number"),
        ({"h_per_s": 0.0}, "h_per_s", "must be > 0 1/s"),
        ({"gamma_k_per_s_v2": -1.0}, "gamma_k_per_s_v2", "must be >= 0"),
        ({"n_sigma_i": 2.5}, "n_sigma_i", "expected an integer"),
        ({"phases": 4}, "phases", "must be one of 2, 3"),
        ({"gama": 2.47}, "gama", "unknown key"),
        ({"noise__sigma_deg": 1.0}, "noise.sigma_deg", "unknown key"),
        ({"noise__dropout_prob": 1.5}, "noise.dropout_prob", "must be <= 1"),
        ({"dt_s": 0.5}, "dt_s", "must be <= 0.1"),
        ({"initial_x_plus": True}, "initial_x_plus", "expected a number"),
    ],
)
def test_bad_plant_config_rejected(tmp_path, changes, key, fragment) -> None:
    path = write_config(tmp_path, **changes)
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: {re.escape(key)}: "):
        load_plant_params(path)
    with pytest.raises(ConfigError, match=re.escape(fragment)):
        load_plant_params(path)


def test_missing_key_or_file_is_an_error(tmp_path) -> None:
    path = write_config(tmp_path, h_per_s=_DELETE)
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: h_per_s: missing required"):
        load_plant_params(path)
    path = write_config(tmp_path, noise__seed=_DELETE)
    with pytest.raises(ConfigError, match=r": noise\.seed: missing required key"):
        load_plant_params(path)
    path = write_config(tmp_path, noise=_DELETE)
    with pytest.raises(ConfigError, match=r": noise: missing required key"):
        load_plant_params(path)
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(missing))}: file not found"):
        load_plant_params(missing)
    assert load_plant_params(write_config(tmp_path, t_inf_c=25)).t_inf_c == 25.0
