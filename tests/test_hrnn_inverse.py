"""Inverse HRNN by bisection (section 2.6) and its threshold aggregation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.core import hrnn, hrnn_inverse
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
