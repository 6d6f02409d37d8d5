"""Thermal models of the tendon: the paper's single node (eq 13) or wire + PTFE sleeve.

**single** (paper eq 13): ``Ṫw = −h (Tw − T∞) + γ V²``.

**sleeve** (the paper's bench, section 2.9: the tendon runs inside PTFE tubing). Two lumped
nodes per unit length, the wire ``w`` inside the tube ``s``; heat enters the wire only::

    C_w Ṫw = V²/R − G_ws (Tw − Ts)                    (wire: Joule heat, loss to the tube)
    C_s Ṫs = G_ws (Tw − Ts) − G_sa (Ts − T∞)          (tube: from the wire, loss to the air)

Divided by C_w, with ``μ = C_s/C_w``, ``h_ws = G_ws/C_w``, ``h_sa = G_sa/C_s`` and the wire's
own heating gain ``γ_w = 1/(C_w R)``::

    Ṫw = γ_w V² − h_ws (Tw − Ts)
    Ṫs = (h_ws/μ)(Tw − Ts) − h_sa (Ts − T∞)

There is no direct wire-to-air path: the tube covers the active length (section 2.9).

*What is known and what is calibrated.* C_w, C_s and G_ws follow from the materials and the
geometry (constants below, with their sources). The outer loss G_sa (convection, radiation and
conduction into the collets and the beam) and the lumped heating gain γ_w (R and the share of the
supply that reaches the active length) are not known for the paper's bench; they are solved so
that the sleeved plant looks, to a first-order identification, like the paper's identified eq 13:

1. the steady state is the paper's, ``Tw,ss − T∞ = (γ/h) V²`` (eq 26 reads γ off it), and
2. a least-squares fit of ``A (1 − e^{−h t})`` to the wire's heating step, on the part of the
   rise where a tendon on this load line moves (normalised rise 0.6–0.95, see ``_FIT_WINDOW``),
   returns the target h.

So ``h_per_s`` and ``gamma_k_per_s_v2`` keep their meaning in the plant file: the h and γ a
first-order identification of this plant gives (the paper identified its numbers on the sleeved
bench). The calibrated G_sa is reported by :func:`describe` so it can be judged against still-air
convection (it comes out several times larger: see the docs).

*Consequence for control* (shown by the tests): the transfer function from V² to Tw is
``γ_w (s + h_ws/μ + h_sa) / ((s + p1)(s + p2))`` — a zero between the two poles. The sleeve
adds a slow tail (the slow pole p1 < h) and a fast initial rise (γ_w > γ), but no phase lag beyond
the single node's 90°: it is a lead–lag, not a delay.

*outer_film_w_per_m2_k* (optional): instead of calibrating, take the tube's outer loss from a
film coefficient (still air around a 0.76 mm tube: about 30–45 W/(m² K) with radiation). Only the
steady state is then tied to the paper (γ/h); the apparent h is whatever this gives (≈ 0.15 1/s
at 42 W/(m² K)). This is the reading in which the paper's h came from eq 25, which on a hysteretic
tendon overestimates h several times (controller/ident/identification.py): at 42 W/(m² K) eq 25
on the simulated step reads ≈ 0.6 1/s, the paper's value.

*lag_scale* multiplies the tube's heat capacity (μ) for lag studies; the calibration is redone
for each value, so every scale identifies as the same h and γ. ``lag_scale = 0`` is a massless
tube, i.e. exactly the single-node model.

*Wires* (``wire`` in the plant file). 0.127 mm is the paper's tendon. 0.25 mm and 0.38 mm are
time-scaled copies of the 0.127 mm model: every rate (h, γ, h_ws, h_sa, γ_w) divided by the ratio
of the manufacturer's published cooling times (Dynalloy's Flexinol table, 70 °C "LT" wire in
still air: about 1.6 s for 0.005", 5.4 s for 0.010", 10.5 s for 0.015"), so heating and cooling
both take 3.4× / 6.6× longer. Decision: the steady-state gain γ/h is kept, i.e. the equivalent
voltage ``V`` is on the 0.127 mm bench's scale (a thicker wire needs a stronger drive for the
same temperature; we keep the controllers' voltage range comparable and vary only the time
scale). The wire choice applies to both thermal models; the tendon's mechanics (``tendon_radius_m``
in the plant file) is a separate key and is not changed by it.

Integration: the model is linear in the temperatures with input V², so under zero-order hold one
step of length dt is exact: ``x ← Ad x + bd V²`` with ``Ad = e^{A dt}`` and
``bd = A⁻¹ (Ad − I) b`` (x: temperatures above T∞), precomputed once per step size.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq, minimize_scalar

ThermalModelName = Literal["single", "sleeve"]
WireName = Literal["0.127mm", "0.25mm", "0.38mm"]

# --- material constants (per unit length of tendon; the length cancels) -----------------------
# NiTi (Dynalloy, Flexinol technical characteristics): density 6.45 g/cm³, specific heat
# 0.2 cal/(g °C) = 837 J/(kg K).
NITI_DENSITY_KG_M3 = 6450.0
NITI_SPECIFIC_HEAT_J_KG_K = 837.0
# PTFE (typical handbook values for unfilled PTFE): density 2.2 g/cm³ (2.14–2.20),
# specific heat about 1.0 kJ/(kg K) near room temperature, conductivity 0.25 W/(m K).
PTFE_DENSITY_KG_M3 = 2200.0
PTFE_SPECIFIC_HEAT_J_KG_K = 1000.0
PTFE_CONDUCTIVITY_W_M_K = 0.25
# Air in the gap between wire and tube, at about 40 °C: 0.027 W/(m K).
AIR_CONDUCTIVITY_W_M_K = 0.027


@dataclass(frozen=True)
class Wire:
    """A Flexinol wire size: diameter and the manufacturer's still-air cooling time (70 °C LT)."""

    diameter_m: float
    cooling_time_s: float


WIRES: dict[str, Wire] = {
    "0.127mm": Wire(0.127e-3, 1.6),  # 0.005"
    "0.25mm": Wire(0.254e-3, 5.4),  # 0.010"
    "0.38mm": Wire(0.381e-3, 10.5),  # 0.015"
}
REFERENCE_WIRE = "0.127mm"  # the paper's tendon; h and γ in the plant file are for this wire


def time_scale(wire: str) -> float:
    """Cooling-time ratio of ``wire`` to the paper's 0.127 mm wire (≥ 1 for thicker wires)."""
    return WIRES[wire].cooling_time_s / WIRES[REFERENCE_WIRE].cooling_time_s


@dataclass(frozen=True)
class SleeveGeometry:
    """The PTFE tube around the 0.127 mm wire (sizes per unit length)."""

    tube_id_m: float
    tube_od_m: float
    lag_scale: float = 1.0
    outer_film_w_per_m2_k: float | None = None  # None: calibrated to the identified h


def wire_capacity_j_per_m_k(diameter_m: float) -> float:
    """C_w = ρ c π d²/4 of the NiTi wire, J/(m K)."""
    return NITI_DENSITY_KG_M3 * NITI_SPECIFIC_HEAT_J_KG_K * math.pi * diameter_m**2 / 4.0


def tube_capacity_j_per_m_k(geom: SleeveGeometry) -> float:
    """C_s = ρ c π (OD² − ID²)/4 of the PTFE tube, J/(m K)."""
    area = math.pi * (geom.tube_od_m**2 - geom.tube_id_m**2) / 4.0
    return PTFE_DENSITY_KG_M3 * PTFE_SPECIFIC_HEAT_J_KG_K * area


def wire_tube_conductance_w_per_m_k(wire_d_m: float, geom: SleeveGeometry) -> float:
    """G_ws: conduction across the air annulus (wire centred) in series with the inner half of
    the tube wall (to its log-mean radius, where the tube's lumped temperature sits), W/(m K)."""
    g_air = 2.0 * math.pi * AIR_CONDUCTIVITY_W_M_K / math.log(geom.tube_id_m / wire_d_m)
    r_mid = math.sqrt(geom.tube_id_m * geom.tube_od_m)
    g_wall = 2.0 * math.pi * PTFE_CONDUCTIVITY_W_M_K / math.log(r_mid / geom.tube_id_m)
    return 1.0 / (1.0 / g_air + 1.0 / g_wall)


@dataclass(frozen=True)
class ThermalModel:
    """Rates of the thermal model (1/s and K/(s V²)), after calibration and wire scaling.

    ``n_nodes`` 1: ``Ṫw = −h (Tw − T∞) + γ V²`` (h = ``h_per_s``, γ = ``gamma_w``).
    ``n_nodes`` 2: the sleeve equations of the module docstring.
    """

    n_nodes: int
    h_per_s: float  # apparent (identified) h: the single node's h, or the sleeve's target
    gamma_k_per_s_v2: float  # apparent γ
    gamma_w_k_per_s_v2: float  # the wire's own heating gain γ_w (= γ for one node)
    h_ws_per_s: float = 0.0
    mu: float = 0.0  # C_s / C_w
    h_sa_per_s: float = 0.0

    @property
    def a_matrix(self) -> np.ndarray:
        """A of ẋ = A x + b V², x = temperatures above T∞ (wire first)."""
        if self.n_nodes == 1:
            return np.array([[-self.h_per_s]])
        k = self.h_ws_per_s
        return np.array([[-k, k], [k / self.mu, -k / self.mu - self.h_sa_per_s]])

    @property
    def b_vector(self) -> np.ndarray:
        return np.array([self.gamma_w_k_per_s_v2] + [0.0] * (self.n_nodes - 1))

    @property
    def steady_gain_k_per_v2(self) -> float:
        """(Tw,ss − T∞) / V²."""
        return float(-np.linalg.solve(self.a_matrix, self.b_vector)[0])

    def poles_per_s(self) -> np.ndarray:
        """Decay rates (positive, ascending) of the free response."""
        return np.sort(-np.linalg.eigvals(self.a_matrix).real)


@functools.lru_cache(maxsize=256)
def discretise(model: ThermalModel, dt_s: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Exact zero-order-hold step: (Ad flattened row-major, bd) for step ``dt_s``."""
    if model.n_nodes == 1:
        decay = math.exp(-model.h_per_s * dt_s)
        return (decay,), (model.gamma_w_k_per_s_v2 * -math.expm1(-model.h_per_s * dt_s)
                          / model.h_per_s,)
    a = model.a_matrix
    ad = expm(a * dt_s)
    bd = np.linalg.solve(a, (ad - np.eye(2)) @ model.b_vector)
    return tuple(float(x) for x in ad.ravel()), tuple(float(x) for x in bd)


# --- calibration ---------------------------------------------------------------------------

_FIT_WINDOW = (0.75, 0.97)  # normalised rise where the tendon moves in a 3.4 V step (10–90 % of θ)
_FIT_SPAN_TIME_CONSTANTS = 8.0  # of the slowest pole: the rise is past 0.95 by then
_FIT_POINTS = 8000  # dense: points entering the window make the fit step slightly


def normalised_step(model: ThermalModel, t_s: np.ndarray) -> np.ndarray:
    """Wire's step response from T∞, divided by its steady value (exact, eigen-decomposition)."""
    a, b = model.a_matrix, model.b_vector
    lam, vec = np.linalg.eig(a)
    x_ss = -np.linalg.solve(a, b)
    coef = np.linalg.solve(vec, -x_ss)  # x(t) = x_ss + vec diag(e^{λt}) coef
    x_w = x_ss[0] + (vec[0] * coef) @ np.exp(np.outer(lam, t_s))
    return np.real(x_w) / x_ss[0]


def first_order_fit_h(model: ThermalModel, h_guess: float) -> float:
    """h of the least-squares fit ``A (1 − e^{−h t})`` (A free) on the window of the rise."""
    poles = model.poles_per_s()
    t = np.linspace(0.0, _FIT_SPAN_TIME_CONSTANTS / poles[0], _FIT_POINTS)
    y = normalised_step(model, t)
    sel = (y >= _FIT_WINDOW[0]) & (y <= _FIT_WINDOW[1])
    s, ys = t[sel], y[sel]

    def sse(log_h: float) -> float:
        basis = -np.expm1(-math.exp(log_h) * s)
        amp = float(basis @ ys / (basis @ basis))
        return float(np.sum((ys - amp * basis) ** 2))

    # The SSE can have a second, spurious minimum at h → ∞ (a constant): grid first, then refine.
    grid = np.linspace(math.log(min(h_guess, poles[0]) / 10.0),
                       math.log(max(h_guess, poles[-1]) * 10.0), 80)
    k = int(np.argmin([sse(g) for g in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    res = minimize_scalar(sse, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
    return math.exp(float(res.x))


class CalibrationError(ValueError):
    """The sleeve cannot be made to identify as the requested h (e.g. the tube is too tight)."""


def _sleeve(h_ws: float, mu: float, h_sa: float, h: float, gamma: float) -> ThermalModel:
    proto = ThermalModel(2, h, gamma, 1.0, h_ws, mu, h_sa)
    gamma_w = (gamma / h) / proto.steady_gain_k_per_v2  # condition 1: the paper's steady state
    return ThermalModel(2, h, gamma, gamma_w, h_ws, mu, h_sa)


@functools.lru_cache(maxsize=64)
def calibrate_sleeve(
    h_per_s: float, gamma_k_per_s_v2: float, h_ws_per_s: float, mu: float
) -> ThermalModel:
    """Solve h_sa (and γ_w) so the sleeve identifies as (h, γ); see the module docstring."""
    if h_ws_per_s <= 1.05 * h_per_s:
        raise CalibrationError(
            f"the wire-to-tube coupling h_ws = {h_ws_per_s:.3g} 1/s must exceed h = "
            f"{h_per_s:.3g} 1/s for the sleeved plant to identify as h (a tighter or thinner tube)"
        )

    # Search on g = μ h_sa = G_sa/C_w, the outer loss per unit wire capacity.
    def miss(log_g: float) -> float:
        m = _sleeve(h_ws_per_s, mu, math.exp(log_g) / mu, h_per_s, gamma_k_per_s_v2)
        return math.log(first_order_fit_h(m, h_per_s) / h_per_s)

    lo, hi = math.log(h_per_s * 1e-3), math.log(h_per_s * 1e4)
    if miss(lo) * miss(hi) > 0:
        raise CalibrationError(
            f"no outer loss G_sa/C_w in [{math.exp(lo):.3g}, {math.exp(hi):.3g}] 1/s makes the"
            f" sleeve identify as h = {h_per_s:.3g} 1/s (h_ws = {h_ws_per_s:.3g}, μ = {mu:.3g})"
        )
    h_sa = math.exp(brentq(miss, lo, hi, xtol=1e-12)) / mu
    return _sleeve(h_ws_per_s, mu, h_sa, h_per_s, gamma_k_per_s_v2)


def build(
    kind: ThermalModelName,
    wire: str,
    h_per_s: float,
    gamma_k_per_s_v2: float,
    geom: SleeveGeometry,
) -> ThermalModel:
    """The thermal model for the plant file's choices; ``h``, ``γ`` are the 0.127 mm wire's."""
    r = time_scale(wire)
    if kind == "single" or geom.lag_scale == 0.0:
        return ThermalModel(1, h_per_s / r, gamma_k_per_s_v2 / r, gamma_k_per_s_v2 / r)
    d_w = WIRES[REFERENCE_WIRE].diameter_m
    c_w = wire_capacity_j_per_m_k(d_w)
    mu = geom.lag_scale * tube_capacity_j_per_m_k(geom) / c_w
    h_ws = wire_tube_conductance_w_per_m_k(d_w, geom) / c_w
    if geom.outer_film_w_per_m2_k is None:
        m = calibrate_sleeve(h_per_s, gamma_k_per_s_v2, h_ws, mu)
    else:  # physical outer loss; only the steady state is the paper's
        g_sa = geom.outer_film_w_per_m2_k * math.pi * geom.tube_od_m
        m = _sleeve(h_ws, mu, g_sa / (mu * c_w), h_per_s, gamma_k_per_s_v2)
        h_app = first_order_fit_h(m, h_per_s)
        m = dataclasses.replace(m, h_per_s=h_app, gamma_k_per_s_v2=h_app * gamma_k_per_s_v2
                                / h_per_s)
    return ThermalModel(2, m.h_per_s / r, m.gamma_k_per_s_v2 / r, m.gamma_w_k_per_s_v2 / r,
                        m.h_ws_per_s / r, m.mu, m.h_sa_per_s / r)


def describe(model: ThermalModel, geom: SleeveGeometry | None = None) -> dict[str, float]:
    """Numbers for reports: rates, poles, zero, and the implied outer film coefficient."""
    out = {
        "n_nodes": float(model.n_nodes),
        "h_apparent_per_s": model.h_per_s,
        "gamma_apparent_k_per_s_v2": model.gamma_k_per_s_v2,
        "gamma_w_k_per_s_v2": model.gamma_w_k_per_s_v2,
        "steady_gain_k_per_v2": model.steady_gain_k_per_v2,
    }
    poles = model.poles_per_s()
    out.update({f"pole{i + 1}_per_s": float(p) for i, p in enumerate(poles)})
    if model.n_nodes == 2:
        out.update(h_ws_per_s=model.h_ws_per_s, mu=model.mu, h_sa_per_s=model.h_sa_per_s,
                   zero_per_s=model.h_ws_per_s / model.mu + model.h_sa_per_s)
        if geom is not None:
            c_s = model.mu * wire_capacity_j_per_m_k(WIRES[REFERENCE_WIRE].diameter_m)
            g_sa = model.h_sa_per_s * c_s
            out["g_sa_w_per_m_k"] = g_sa
            out["outer_film_w_per_m2_k"] = g_sa / (math.pi * geom.tube_od_m)
    return out
