"""Inverse HRNN by bisection (section 2.6) and its threshold aggregation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.controller.core import hrnn, hrnn_inverse
from tests.fixtures_control import NORM_20_80, make_model

GRID = hrnn.neuron_grid()


def _random_model(rng: np.random.Generator, sparsity: float = 0.6) -> hrnn.HrnnModel:
    c = rng.uniform(0, 1, GRID[0].size) * (rng.uniform(size=GRID[0].size) > sparsity)
    c[rng.integers(GRID[0].size)] += 0.1
    return make_model(*GRID, c / c.sum(), chi=float(rng.choice([30.0, 300.0])))


def _random_states(rng: np.random.Generator, m: hrnn.HrnnModel) -> np.ndarray:
    """Activations after a random temperature history (reachable states, not arbitrary ones)."""
    f = m.initial_state()
    for t in rng.uniform(-0.1, 1.1, int(rng.integers(1, 8))):
        f = hrnn.activation_step(m, f, float(t))
    return f


# ---------------------------------------------------------------- bisect_increasing
def test_bisect_finds_root_within_tolerance() -> None:
    x, n = hrnn_inverse.bisect_increasing(lambda x: x - 0.3, 0.0, 1.0, 1e-6)
    assert abs(x - 0.3) <= 1e-6
    # width 1 halved to ≤ 1e-6 takes ceil(log2(1e6)) = 20 halvings, plus the 2 end probes
    assert n == 22


def test_bisect_clamps_to_the_ends() -> None:
    assert hrnn_inverse.bisect_increasing(lambda x: x + 5.0, 0.0, 1.0, 1e-6) == (0.0, 1)
    assert hrnn_inverse.bisect_increasing(lambda x: x - 5.0, 0.0, 1.0, 1e-6) == (1.0, 2)


def test_bisect_respects_max_iter() -> None:
    _, n = hrnn_inverse.bisect_increasing(lambda x: x - 0.3, 0.0, 1.0, 1e-15, max_iter=10)
    assert n == 10


# ---------------------------------------------------------------- aggregation is exact
def test_tables_hand_worked() -> None:
    # T_F (0.5, 0.8, 0.5), T_R (0.3, 0.5, 0.2), w² (0.2, 0.8, 0): neuron 3 is dropped.
    m = make_model([0.5, 0.8, 0.5], [0.3, 0.5, 0.2], [0.2, 0.8, 0.0], chi=10.0)
    tab = hrnn_inverse.tables(m)
    np.testing.assert_array_equal(tab.thresholds, [0.3, 0.5, 0.8])
    np.testing.assert_array_equal(tab.keep, [0, 1])
    # f_prev (0.25, 0.5, 1): A(0.3) = 0.2·0.25 = 0.05; A(0.5) = 0.2·0.75 + 0.8·0.5 = 0.55;
    # A(0.8) = 0.8·0.5 = 0.4
    amp = hrnn_inverse.amplitudes(tab, np.array([0.25, 0.5, 1.0]))
    np.testing.assert_allclose(amp, [0.05, 0.55, 0.4], atol=1e-15)
    f = hrnn.activation_step(m, np.array([0.25, 0.5, 1.0]), 0.6)
    assert hrnn_inverse.output_at(tab, amp, 0.6) == pytest.approx(hrnn.output(m, f), abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), temp=st.floats(-0.2, 1.2, allow_nan=False))
def test_aggregation_reproduces_eq16_17(seed: int, temp: float) -> None:
    rng = np.random.default_rng(seed)
    m = _random_model(rng)
    f_prev = rng.uniform(0, 1, m.n_neurons)  # any states, not only reachable ones
    tab = hrnn_inverse.tables(m)
    direct = hrnn.output(m, hrnn.activation_step(m, f_prev, temp))
    # Exact up to rounding: tables() rounds thresholds to 12 decimals (|Δt| ≤ 5e-13), and θ̂'s
    # slope in T̂ is at most Σc·χ/4, so the two may differ by χ/4 · 5e-13 plus float noise.
    bound = m.chi / 4 * 5e-13 + 1e-14
    aggregated = hrnn_inverse.output_at(tab, hrnn_inverse.amplitudes(tab, f_prev), temp)
    assert abs(aggregated - direct) <= bound


# ---------------------------------------------------------------- inverse round trip
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), frac=st.floats(0.0, 1.0))
def test_inverse_round_trip(seed: int, frac: float) -> None:
    rng = np.random.default_rng(seed)
    m = _random_model(rng)
    tab = hrnn_inverse.tables(m)
    f_prev = _random_states(rng, m)
    lo, hi, tol = hrnn_inverse.SEARCH_LO_NORM, hrnn_inverse.SEARCH_HI_NORM, 1e-5

    def out(t: float) -> float:
        return hrnn.output(m, hrnn.activation_step(m, f_prev, t))

    a_lo, a_hi = out(lo), out(hi)
    angle = a_lo + frac * (a_hi - a_lo)  # reachable from f_prev
    t, probes = hrnn_inverse.inverse_temp_norm(tab, f_prev, angle, tol)
    assert lo <= t <= hi and probes <= 60
    # the root is bracketed within the tolerance ...
    assert out(max(lo, t - tol)) <= angle + 1e-12
    assert out(min(hi, t + tol)) >= angle - 1e-12
    # ... so the angle error is at most the steepest slope Σc·χ/4 times tol/2
    assert abs(out(t) - angle) <= m.chi / 4 * tol / 2 + 1e-12


def test_unreachable_angles_clamp() -> None:
    m = hrnn.initial_model(NORM_20_80)
    tab = hrnn_inverse.tables(m)
    f = m.initial_state()
    assert hrnn_inverse.inverse_temp_norm(tab, f, 1.5)[0] == hrnn_inverse.SEARCH_HI_NORM
    assert hrnn_inverse.inverse_temp_norm(tab, f, -0.5)[0] == hrnn_inverse.SEARCH_LO_NORM


def test_inverse_uses_the_given_states() -> None:
    # Hysteresis: θ̂ = 0.5 needs a higher temperature on the heating branch than on cooling.
    m = hrnn.initial_model(NORM_20_80)
    tab = hrnn_inverse.tables(m)
    cold = hrnn.activation_step(m, m.initial_state(), 0.0)
    hot = hrnn.activation_step(m, m.initial_state(active=True), 1.0)
    t_heat, _ = hrnn_inverse.inverse_temp_norm(tab, cold, 0.5)
    t_cool, _ = hrnn_inverse.inverse_temp_norm(tab, hot, 0.5)
    assert t_heat - t_cool > 0.2


# ---------------------------------------------------------------- safeguarded Newton
def test_newton_linear_root_and_probe_count() -> None:
    # exact slope: one Newton step lands on 0.3 (pushed tol/8 past it), the next closes the
    # bracket [0.3 − ε, 0.3 + tol/8]
    x, n = hrnn_inverse.newton_increasing(lambda x: (x - 0.3, 1.0), 0.0, 1.0, 1e-6, 0.9)
    assert abs(x - 0.3) <= 0.5e-6 and n <= 3


def test_newton_clamps_to_the_ends_like_bisection() -> None:
    for shift in (5.0, -5.0, 0.0001, -0.0001):
        fn = lambda x, s=shift: (x - 0.5 + s - 0.5, 1.0)  # noqa: E731
        ref = hrnn_inverse.bisect_increasing(lambda x, f=fn: f(x)[0], 0.0, 1.0, 1e-6)[0]
        x, _ = hrnn_inverse.newton_increasing(fn, 0.0, 1.0, 1e-6, 0.5)
        assert abs(x - ref) <= 1e-6
    assert hrnn_inverse.newton_increasing(lambda x: (x + 5.0, 1.0), 0.0, 1.0, 1e-6, 0.5)[0] == 0.0
    assert hrnn_inverse.newton_increasing(lambda x: (x - 5.0, 1.0), 0.0, 1.0, 1e-6, 0.5)[0] == 1.0


@settings(max_examples=200, deadline=None)
@given(
    root=st.floats(-0.5, 1.5),
    x0=st.floats(-1.0, 2.0),
    sharp=st.floats(1.0, 3000.0),
    wrong_slope=st.floats(1e-6, 1e6),
)
def test_newton_stays_in_bracket_even_with_a_wrong_slope(
    root: float, x0: float, sharp: float, wrong_slope: float
) -> None:
    # a steep logistic (flat tails where Newton overshoots) with a deliberately wrong slope:
    # the safeguards alone must keep the answer in [lo, hi] and within tol/2 of the root
    probes: list[float] = []

    def fn(x: float) -> tuple[float, float]:
        probes.append(x)
        return float(np.tanh((x - root) * sharp)), wrong_slope

    tol = 1e-6
    x, n = hrnn_inverse.newton_increasing(fn, 0.0, 1.0, tol, x0)
    assert all(0.0 <= p <= 1.0 for p in probes) and 0.0 <= x <= 1.0 and n <= 60
    # tanh rounds to ±1 far from the root, so compare with what bisection resolves; a wrong
    # slope may exhaust the probe budget (then only the bracket is guaranteed)
    ref, _ = hrnn_inverse.bisect_increasing(lambda t: fn(t)[0], 0.0, 1.0, tol)
    assert n == hrnn_inverse.MAX_PROBES or abs(x - ref) <= tol


@settings(max_examples=200, deadline=None)
@given(root=st.floats(-0.5, 1.5), x0=st.floats(-1.0, 2.0), sharp=st.floats(1.0, 300.0))
def test_newton_with_the_true_slope_is_accurate_and_cheap(
    root: float, x0: float, sharp: float
) -> None:
    def fn(x: float) -> tuple[float, float]:
        th = float(np.tanh((x - root) * sharp))
        return th, sharp * (1.0 - th * th)

    tol = 1e-6
    x, n = hrnn_inverse.newton_increasing(fn, 0.0, 1.0, tol, x0)
    ref, n_ref = hrnn_inverse.bisect_increasing(lambda t: fn(t)[0], 0.0, 1.0, tol)
    assert abs(x - ref) <= tol
    if 0.0 < root < 1.0:
        assert abs(x - root) <= tol / 2
    assert n <= n_ref + 8  # never much worse than bisection (22 probes here)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), frac=st.floats(-0.2, 1.2))
def test_newton_inverse_matches_bisection(seed: int, frac: float) -> None:
    # the same root as the bisection reference, to its tolerance, over random models, reachable
    # states and targets (also unreachable ones: frac outside [0, 1] clamps to the same end)
    rng = np.random.default_rng(seed)
    m = _random_model(rng)
    tab = hrnn_inverse.tables(m)
    f_prev = _random_states(rng, m)
    lo, hi, tol = hrnn_inverse.SEARCH_LO_NORM, hrnn_inverse.SEARCH_HI_NORM, 1e-4
    amp = hrnn_inverse.amplitudes(tab, f_prev)
    a_lo, a_hi = hrnn_inverse.output_at(tab, amp, lo), hrnn_inverse.output_at(tab, amp, hi)
    angle = a_lo + frac * (a_hi - a_lo)
    t_new, n_new = hrnn_inverse.inverse_temp_norm(tab, f_prev, angle, tol)
    t_ref, _ = hrnn_inverse.inverse_temp_norm_bisection(tab, f_prev, angle, tol)
    assert lo <= t_new <= hi and n_new <= hrnn_inverse.MAX_PROBES
    if frac < 0.0 or frac > 1.0:
        assert t_new == t_ref
    else:
        # both lie within tol/2 of the root, unless θ̂ is so flat there that float rounding
        # hides the root (then any t with the same θ̂ to rounding is an answer)
        same_output = abs(
            hrnn_inverse.output_at(tab, amp, t_new) - hrnn_inverse.output_at(tab, amp, t_ref)
        ) <= 1e-12
        assert abs(t_new - t_ref) <= tol or same_output


def test_output_and_slope_matches_finite_difference() -> None:
    rng = np.random.default_rng(7)
    m = _random_model(rng)
    tab = hrnn_inverse.tables(m)
    amp = hrnn_inverse.amplitudes(tab, _random_states(rng, m))
    for t in np.linspace(-0.1, 1.1, 41):
        value, slope = hrnn_inverse.output_and_slope(tab, amp, float(t))
        assert value == pytest.approx(hrnn_inverse.output_at(tab, amp, float(t)), abs=1e-15)
        h = 1e-6
        fd = (
            hrnn_inverse.output_at(tab, amp, float(t) + h)
            - hrnn_inverse.output_at(tab, amp, float(t) - h)
        ) / (2 * h)
        assert slope == pytest.approx(fd, rel=1e-5, abs=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), temp=st.floats(-0.3, 1.3))
def test_fast_activation_step_is_bit_identical(seed: int, temp: float) -> None:
    rng = np.random.default_rng(seed)
    m = _random_model(rng)
    tab = hrnn_inverse.tables(m)
    f_prev = rng.uniform(0, 1, m.n_neurons)
    np.testing.assert_array_equal(
        hrnn_inverse.activation_step(tab, f_prev, temp), hrnn.activation_step(m, f_prev, temp)
    )


def test_warm_start_reads_the_previous_temperature() -> None:
    m = hrnn.initial_model(NORM_20_80)
    tab = hrnn_inverse.tables(m)
    for t in (-0.05, 0.1, 0.37, 0.9, 1.05):
        f = hrnn.activation_step(m, m.initial_state(), t)
        assert hrnn_inverse.previous_temp_norm(tab, f, 0.5) == pytest.approx(t, abs=1e-9)
    # no usable neuron: the default
    assert hrnn_inverse.previous_temp_norm(tab, m.initial_state(), 0.5) == 0.5


# ---------------------------------------------------------------- closed loop (slow)
@pytest.mark.slow
def test_closed_loop_matches_a_tight_bisection(
    trained_model: hrnn.HrnnModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The closed loop is sensitive to where in its tolerance a solver lands (hysteresis
    # plateaus at reversals): measured on this run, bisection at the default tolerances differs
    # from bisection at 1000× tighter ones by 0.018° RMS, the Newton solvers at the default
    # tolerances by < 1e-6°. So the reference here is the tight bisection.
    from dataclasses import replace

    from smactl.controller.config.controller_config import ControllerConfig
    from smactl.controller.core import controllers, observer
    from smactl.controller.workflows.reproduce import run_reference, score
    from smactl.sim.plant.hem import load_plant_params

    params = load_plant_params()
    cfg = ControllerConfig()
    newton = score(run_reference("sine", 0.1, cfg, trained_model, params), "sine", 0.1)
    monkeypatch.setattr(hrnn_inverse, "inverse_temp_norm", hrnn_inverse.inverse_temp_norm_bisection)
    monkeypatch.setattr(controllers, "observer_step", observer.observer_step_bisection)
    monkeypatch.setattr(observer, "OBSERVER_TOL_C", observer.OBSERVER_TOL_C * 1e-3)
    tight = replace(cfg, inverse_tol_norm=cfg.inverse_tol_norm * 1e-3)
    exact = score(run_reference("sine", 0.1, tight, trained_model, params), "sine", 0.1)
    assert abs(newton.rms_error_deg - exact.rms_error_deg) < 1e-3
    assert abs(newton.rms_volts - exact.rms_volts) < 1e-3


@pytest.mark.slow
def test_bench_loop_probe_counts(trained_model: hrnn.HrnnModel) -> None:
    # Deterministic (seeded plant, fixed reference): a regression guard on the solvers' work,
    # not on time. Measured over the 0.1 Hz sine's first 20 s: inverse mean 3.5 (bisection:
    # 16 every step), observer mean 2.4 including the probe that sets its bracket.
    from benchmarks.bench_core import step_times_us
    from smactl.controller.config.controller_config import ControllerConfig, build_controller

    r = step_times_us(build_controller(ControllerConfig(), model=trained_model), 20.0, repeat=2)
    # through the daemon's cycle: the first of the 1000 cycles arms (0 V, no step)
    assert r["steps"] == 999 and r["min_of_repeats"] == 2
    assert r["inverse_probes_mean"] < 4.5 and r["inverse_probes_max"] <= 20
    assert r["observer_probes_mean"] < 3.0 and r["observer_probes_max"] <= 6
