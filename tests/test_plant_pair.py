"""The antagonistic pair (sim.plant.pair): two HEM tendons on one beam, issue 16 item 1."""

from __future__ import annotations

import dataclasses
import itertools
import math
import pathlib

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from smactl.controller.config.configfile import ConfigError
from smactl.sim.plant import hem
from smactl.sim.plant.pair import (
    PairParams,
    PairPlant,
    Term,
    angle_bound_deg,
    angle_deg,
    equilibrium_rad,
    initial_state,
    load_pair_params,
    pair_step,
    residual,
    simulate_pair,
    term,
)
from smactl.sim.plant.pair_params import DEFAULT_PAIR_CONFIG, validated
from smactl.sim.plant.params import load_plant_params

PP = load_pair_params()
# dt = 10 ms per sub-step, as the single plant's sweeps (tests/test_plant.py: ~0.1° of 1 ms)
PP10 = PairParams(*(dataclasses.replace(t, dt_s=0.01) for t in PP.tendons))
DT = 0.02
HOLD_S = 15.0  # 10 thermal time constants: steady to < 1e-4 K


def steady(params: PairParams, va: float, vb: float, seconds: float = HOLD_S,
           state=None) -> tuple[float, object]:
    n = round(seconds / DT)
    _, th, final = simulate_pair(params, np.full(n, va), np.full(n, vb), DT, state)
    return float(th[-1]), final


def time_to(angles: np.ndarray, level_deg: float) -> float:
    """Time (s, end of sample) of the first sample at or below ``level_deg``."""
    hit = np.nonzero(angles <= level_deg)[0]
    assert hit.size, f"never reached {level_deg}°"
    return float((hit[0] + 1) * DT)


# ---------------------------------------------------------------- parameters and config


def test_shipped_pair_is_the_shipped_tendon_twice() -> None:
    """config/plant-pair.yaml: tendon_b a merge of tendon_a, both the single plant's tendon."""
    assert PP.tendon_a == PP.tendon_b == load_plant_params()


def _pair_text(tail: str) -> str:
    return DEFAULT_PAIR_CONFIG.read_text(encoding="utf-8") + tail


@pytest.mark.parametrize(("key", "value"), [("ei_nm2", "2.0e-4"), ("length_m", "0.05"),
                                            ("dt_s", "0.01")])
def test_shared_keys_must_agree(tmp_path: pathlib.Path, key: str, value: str) -> None:
    path = tmp_path / "pair.yaml"
    path.write_text(_pair_text(f"  {key}: {value}\n"), encoding="utf-8")
    with pytest.raises(ConfigError, match=rf"^{path}: tendon_b\.{key}: must equal tendon_a"):
        load_pair_params(path)


def test_an_asymmetric_pair_overrides_after_the_merge(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "pair.yaml"
    path.write_text(_pair_text("  offset_a_m: 2.0e-3\n  eps_p: 0.045\n"), encoding="utf-8")
    p = load_pair_params(path)
    assert (p.tendon_b.offset_a_m, p.tendon_b.eps_p) == (2.0e-3, 0.045)
    assert p.tendon_a == PP.tendon_a
    # B pre-strained beyond eps_t: taut when cold, so the cold rest angle bends towards B
    assert PairPlant(p).angle_deg < -0.1


def test_every_tendon_key_is_required(tmp_path: pathlib.Path) -> None:
    text = DEFAULT_PAIR_CONFIG.read_text(encoding="utf-8").replace("  <<: *tendon\n", "")
    path = tmp_path / "pair.yaml"
    path.write_text(text + "  thermal_model: single\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=rf"^{path}: tendon_b\.\w+: missing required key"):
        load_pair_params(path)


def test_code_built_params_are_validated() -> None:
    bad = PairParams(PP.tendon_a, dataclasses.replace(PP.tendon_b, length_m=0.1))
    with pytest.raises(ConfigError, match=r"tendon_b\.length_m"):
        PairPlant(bad)
    with pytest.raises(ConfigError, match="e_a_pa"):
        validated(PairParams(PP.tendon_a, dataclasses.replace(PP.tendon_b, e_a_pa=-1.0)))


# ---------------------------------------------------------------- the equilibrium


@st.composite
def terms_and_stiffness(draw) -> tuple[list[Term], float]:
    p = PP.tendon_a
    out = []
    for side in (1.0, -1.0):
        tp = dataclasses.replace(
            p,
            offset_a_m=draw(st.floats(0.3e-3, 3e-3)),
            tendon_radius_m=draw(st.floats(0.03e-3, 0.2e-3)),
            eps_p=draw(st.floats(0.0, 0.08)),
        )
        xp = draw(st.floats(0.0, 1.0))
        xm = draw(st.floats(0.0, 1.0 - xp))
        out.append(term(tp, side, xp, xm))
    return out, p.ei_nm2 / p.length_m * draw(st.floats(0.1, 10.0))


def potential_j(terms: list[Term], ei_over_l: float, theta: float) -> float:
    """Stored elastic energy, J: beam ½ (EI/L) θ² + per taut tendon ½ Ac L σ²/E_eff, written
    with σ(θ) = max(0, c − side k θ): dσ/dθ = −side k, so ½ a Ac σ² / k has derivative
    −side a Ac σ, the tendon's part of the residual (its gradient is f)."""
    u = 0.5 * ei_over_l * theta**2
    for t in terms:
        u += 0.5 * t.arm_area_m3 * t.stress_pa(theta) ** 2 / t.k_pa_per_rad
    return u


@settings(max_examples=300, deadline=None, phases=(Phase.explicit, Phase.generate))
@given(terms_and_stiffness())
def test_the_angle_is_the_root_and_the_energy_minimum(case) -> None:
    terms, ei_over_l = case
    theta = equilibrium_rad(terms, ei_over_l)
    assert math.isfinite(theta)
    scale = ei_over_l * max(1.0, abs(theta)) + sum(t.arm_area_m3 * abs(t.c_pa) for t in terms)
    assert abs(residual(terms, ei_over_l, theta)) <= 1e-12 * scale
    lo, hi = -1e3, 1e3  # beyond both kinks (|c/k| = |εP − εT ΔX| L / a < 30 rad here)
    assert residual(terms, ei_over_l, lo) < 0 < residual(terms, ei_over_l, hi)
    ref = brentq(lambda t: residual(terms, ei_over_l, t), lo, hi, xtol=1e-15, rtol=1e-14)
    assert theta == pytest.approx(ref, rel=1e-9, abs=1e-12)
    u0 = potential_j(terms, ei_over_l, theta)
    for d in (1e-4, 1e-3, 1e-2):
        assert u0 <= potential_j(terms, ei_over_l, theta + d) * (1 + 1e-12)
        assert u0 <= potential_j(terms, ei_over_l, theta - d) * (1 + 1e-12)


def test_one_tendon_is_the_single_plants_closed_form() -> None:
    """With B absent the equilibrium is eq 27 + 29 + 30 of hem: θ = L σ / (a K)."""
    p = PP.tendon_a
    for x in (0.0, 0.3, 0.7, 1.0):
        theta = equilibrium_rad([term(p, 1.0, x, 0.0)], p.ei_nm2 / p.length_m)
        state = dataclasses.replace(hem.initial_state(p), x_plus=np.full(288, x))
        assert math.degrees(theta) == pytest.approx(hem.angle_deg(p, state), rel=1e-12,
                                                    abs=1e-12)


# ---------------------------------------------------------------- behaviour


def test_cold_start_is_straight_and_slack() -> None:
    plant = PairPlant(PP)
    assert plant.angle_deg == 0.0  # both tendons alike: their moments cancel exactly
    # Σ w x+ through a BLAS dot is 1 within a few ulp: a stress of ~1e-7 Pa, not exactly 0
    assert plant.stress_pa == pytest.approx((0.0, 0.0), abs=1e-3)
    assert plant.temp_c == (PP.tendon_a.t_inf_c, PP.tendon_b.t_inf_c)
    assert plant.sleeve_temp_c == (None, None)
    assert plant.x_martensite == pytest.approx((1.0, 1.0))


@settings(max_examples=10, deadline=None, phases=(Phase.explicit, Phase.generate))
@given(st.lists(st.floats(0.0, 5.0), min_size=1, max_size=40))
def test_equal_voltages_keep_it_straight(volts: list[float]) -> None:
    v = np.repeat(volts, 10)  # 0.2 s per value
    temps, th, _ = simulate_pair(PP10, v, v, DT)
    assert np.all(th == 0.0)  # both tendons are bit-identical, their moments cancel exactly
    np.testing.assert_array_equal(temps[:, 0], temps[:, 1])


@settings(max_examples=8, deadline=None, phases=(Phase.explicit, Phase.generate))
@given(st.lists(st.tuples(st.floats(0.0, 5.0), st.floats(0.0, 5.0)), min_size=1, max_size=30))
def test_swapping_the_voltages_mirrors_the_angle(pairs: list[tuple[float, float]]) -> None:
    va, vb = (np.repeat(x, 10) for x in zip(*pairs, strict=True))
    t1, th1, _ = simulate_pair(PP10, va, vb, DT)
    t2, th2, _ = simulate_pair(PP10, vb, va, DT)
    np.testing.assert_allclose(th2, -th1, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(t2, t1[:, ::-1])


def test_heating_a_bends_positive_and_b_negative() -> None:
    th_a, _ = steady(PP10, 4.0, 0.0)
    th_b, _ = steady(PP10, 0.0, 4.0)
    assert 20.0 < th_a < 30.0  # about 24.6° at 4 V (docs/plant.md)
    assert th_b == pytest.approx(-th_a, abs=1e-9)


def test_steady_angle_is_monotone_in_one_voltage() -> None:
    volts = np.linspace(2.4, 4.5, 12)
    angles = [steady(PP10, v, 0.0)[0] for v in volts]
    diffs = np.diff(angles)
    assert np.all(diffs >= -1e-9), angles
    assert angles[0] < 0.5 and angles[-1] > 30.0
    assert np.all(diffs[volts[1:] > 3.0] > 0.5)  # strictly rising once A transforms


def temp_path_volts(params, temps_c: np.ndarray, dt_s: float) -> np.ndarray:
    """Voltages that make a single-node tendon's temperature follow ``temps_c`` (ZOH, eq 13)."""
    decay = math.exp(-params.h_per_s * dt_s)
    t_ss = (temps_c[1:] - temps_c[:-1] * decay) / (1.0 - decay)
    v2 = (t_ss - params.t_inf_c) * params.h_per_s / params.gamma_k_per_s_v2
    assert np.all(v2 > -1e-9)
    return np.sqrt(np.clip(v2, 0.0, None))


@pytest.mark.parametrize("side", ["a", "b"])
def test_each_tendon_has_its_own_hysteresis(side: str) -> None:
    """A slow 20 → 90 → 30 °C loop of one tendon (the other cold): at the same temperature the
    cooling branch bends further than the heating branch (the reverse transformation lags)."""
    rate, pts = 0.5, (20.0, 90.0, 30.0)
    path = np.concatenate([np.array([pts[0]])] + [
        np.linspace(a, b, round(abs(b - a) / rate / DT) + 1)[1:]
        for a, b in itertools.pairwise(pts)])
    v = temp_path_volts(PP10.tendon_a, path, DT)
    zero = np.zeros_like(v)
    temps, th, _ = simulate_pair(PP10, *((v, zero) if side == "a" else (zero, v)), DT)
    col = 0 if side == "a" else 1
    sign = 1.0 if side == "a" else -1.0
    np.testing.assert_allclose(temps[:, col], path[1:], atol=1e-8)
    top = int(np.argmax(temps[:, col]))
    heat_t, heat_th = temps[:top, col], sign * th[:top]
    cool_t, cool_th = temps[top:, col][::-1], sign * th[top:][::-1]
    for t_c in (60.0, 65.0, 70.0):
        up, down = np.interp(t_c, heat_t, heat_th), np.interp(t_c, cool_t, cool_th)
        assert down > up + 3.0, (t_c, up, down)
    assert sign * th[-1] < 0.5  # back to straight at 30 °C
    assert np.all(sign * th >= -1e-12)  # one tendon only pulls its own way


def test_the_antagonist_speeds_the_return() -> None:
    """A held at 4 V, then off: B heated at 4 V from cold reaches 10 % of the angle sooner than
    A's cooling alone; the first half is A's cooling either way (B is still below its loaded
    transformation then). A bias on B (3 V, below its transformation under the load) leaves
    the held angle as it is and also speeds the first half. Figures: docs/plant.md."""
    th0, held = steady(PP, 4.0, 0.0, 20.0)
    th0_bias, held_bias = steady(PP, 4.0, 3.0, 20.0)
    assert th0_bias == pytest.approx(th0, abs=0.05)
    n = round(5.0 / DT)
    off = np.zeros(n)
    _, alone, _ = simulate_pair(PP, off, off, DT, held)
    _, pulled, _ = simulate_pair(PP, off, np.full(n, 4.0), DT, held)
    _, biased, _ = simulate_pair(PP, off, np.full(n, 4.0), DT, held_bias)
    half = [time_to(a, 0.5 * th0) for a in (alone, pulled, biased)]
    tenth = [time_to(a, 0.1 * th0) for a in (alone, pulled, biased)]
    print(f"from {th0:.2f}°: half {half} s, 10 % {tenth} s (alone, B 4 V, B 3 V bias + 4 V)")
    assert half[1] <= half[0]
    assert tenth[1] < tenth[0] - 0.15
    assert half[2] < 0.9 * half[0] and tenth[2] < 0.7 * tenth[0]
    assert pulled[-1] < -20.0  # and B then bends it the other way


@settings(max_examples=6, deadline=None, phases=(Phase.explicit, Phase.generate))
@given(st.lists(st.tuples(st.floats(0.0, 5.0), st.floats(0.0, 5.0)), min_size=1, max_size=25),
       st.sampled_from([2, 3]), st.sampled_from(["single", "sleeve"]))
def test_random_voltages_stay_physical(pairs, phases, thermal_model) -> None:
    """Random voltage sequences: the temperatures stay between T∞ and the steady state of the
    largest voltage (no energy from nowhere), the fractions in [0, 1], the angle finite and
    within the envelope of the strongest possible pull."""
    tendon = dataclasses.replace(PP10.tendon_a, phases=phases, thermal_model=thermal_model)
    params = PairParams(tendon, tendon)
    va, vb = (np.repeat(x, 10) for x in zip(*pairs, strict=True))
    temps, th, final = simulate_pair(params, va, vb, DT)
    gain = tendon.thermal.steady_gain_k_per_v2
    t_inf = tendon.t_inf_c
    assert np.all(np.isfinite(temps)) and np.all(np.isfinite(th))
    vmax = max(float(va.max()), float(vb.max()))
    assert np.all(temps >= t_inf - 1e-9)
    assert np.all(temps <= t_inf + gain * vmax**2 + 1e-6)
    lo, hi = angle_bound_deg(params)
    assert np.all((th >= lo) & (th <= hi))
    for s in final.tendons:
        x = s.x_plus + (0.0 if s.x_minus is None else s.x_minus)
        assert np.all((s.x_plus >= 0) & (x <= 1 + 1e-12))
    assert angle_deg(params, final) == pytest.approx(th[-1], abs=1e-12)


@pytest.mark.parametrize("thermal_model", ["single", "sleeve"])
def test_a_vanishing_antagonist_gives_the_single_plant(thermal_model: str) -> None:
    """B with a negligible cross-section: the pair is the single plant (same thermal model)."""
    a = dataclasses.replace(PP10.tendon_a, thermal_model=thermal_model)
    b = dataclasses.replace(a, tendon_radius_m=1e-12)
    rng = np.random.default_rng(3)
    v = np.repeat(rng.uniform(0.0, 4.5, 20), 50)
    temps, th, final = simulate_pair(PairParams(a, b), v, v, DT)
    t1, th1, s1 = hem.simulate(a, v, DT)
    np.testing.assert_allclose(temps[:, 0], t1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(th, th1, rtol=0, atol=1e-6)
    assert th.max() > 10.0  # through the transformation, not only the cold elastic range
    if thermal_model == "sleeve":
        assert final.tendon_a.sleeve_temp_c == pytest.approx(s1.sleeve_temp_c, abs=1e-9)


def test_pure_step_batch_and_plant_agree() -> None:
    rng = np.random.default_rng(7)
    va, vb = rng.uniform(0.0, 5.0, (2, 40))
    plant = PairPlant(PP10)
    state = initial_state(PP10)
    got = []
    for a, b in zip(va, vb, strict=True):
        got.append(plant.step(a, b, DT))
        state = pair_step(PP10, state, a, b, DT)
    _, th, final = simulate_pair(PP10, va, vb, DT)
    np.testing.assert_array_equal(got, th)
    assert angle_deg(PP10, state) == th[-1] == angle_deg(PP10, plant.state)
    assert final.time_s == pytest.approx(40 * DT) == plant.time_s
    plant.reset(final)
    assert plant.angle_deg == th[-1]


def test_measurement_is_seeded_like_the_single_plant() -> None:
    noisy = dataclasses.replace(PP10.tendon_a, noise=dataclasses.replace(
        PP10.tendon_a.noise, angle_sigma_deg=0.5, dropout_prob=0.2, seed=11))
    params = PairParams(noisy, noisy)
    pair, single = PairPlant(params), hem.Plant(noisy)
    got = [pair.measure_angle_deg() for _ in range(50)]
    ref = [single.measure_angle_deg() for _ in range(50)]  # both straight: the same draws
    assert [g is None for g in got] == [r is None for r in ref]
    assert [g for g in got if g is not None] == pytest.approx(
        [r for r in ref if r is not None], abs=1e-10)  # the single's 1e-11° (a BLAS dot)
    assert None in got
    pair.reset()
    assert [pair.measure_angle_deg() for _ in range(50)] == got


def test_bad_inputs_are_refused() -> None:
    plant = PairPlant(PP10)
    with pytest.raises(ValueError, match="finite"):
        plant.step(math.nan, 0.0, DT)
    with pytest.raises(ValueError, match="dt_s"):
        plant.step(1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="differ in length"):
        simulate_pair(PP10, np.zeros(3), np.zeros(2), DT)


def test_each_tendon_keeps_its_own_thermal_model() -> None:
    """A on eq 13, B in its PTFE sleeve with twice the lag: each temperature is its own single
    plant's (the beam couples the mechanics only); with latent heat on B the pair still runs."""
    b = dataclasses.replace(PP10.tendon_b, thermal_model="sleeve",
                            sleeve=dataclasses.replace(PP10.tendon_b.sleeve, lag_scale=2.0))
    params = validated(PairParams(PP10.tendon_a, b))
    rng = np.random.default_rng(5)
    va, vb = (np.repeat(rng.uniform(0.0, 4.5, 12), 25) for _ in range(2))
    temps, th, final = simulate_pair(params, va, vb, DT)
    np.testing.assert_allclose(temps[:, 0], hem.simulate(PP10.tendon_a, va, DT)[0], atol=1e-9)
    t_b, _, s_b = hem.simulate(b, vb, DT)
    np.testing.assert_allclose(temps[:, 1], t_b, atol=1e-9)
    assert final.tendon_a.sleeve_temp_c is None
    assert final.tendon_b.sleeve_temp_c == pytest.approx(s_b.sleeve_temp_c, abs=1e-9)
    assert np.ptp(th) > 5.0
    latent = validated(PairParams(PP10.tendon_a, dataclasses.replace(b, latent_heat_k=29.0)))
    temps2, th2, _ = simulate_pair(latent, va, vb, DT)
    assert np.all(np.isfinite(th2)) and not np.array_equal(temps2[:, 1], temps[:, 1])
