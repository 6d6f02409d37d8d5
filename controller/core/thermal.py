"""Lumped tendon temperature models: the paper's single node (section 2.4, eq 13-14) and a
two-node tendon + sleeve model (a project addition, :class:`TwoNodeThermal`).

Ṫ = −h (T − T∞) + γ V²         (13)
Ṫ = f̂(T) + ĝ u,  f̂(T) = −h (T − T∞),  ĝ = γ,  u = V²      (14)

The single node stays the default everywhere; the two-node model is used only where a config
sets ``controller.thermal_sleeve`` (docs/control.md, "Two-node thermal model").
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from smactl.controller.core import defaults


@dataclass(frozen=True)
class ThermalModel:
    h_per_s: float = field(
        default=defaults.H_PER_S,
        metadata={"exclusive_min": 0, "max": 1e3, "unit": "1/s", "doc": "heat loss h"},
    )
    gamma_k_per_s_v2: float = field(
        default=defaults.GAMMA_K_PER_S_V2,
        metadata={"exclusive_min": 0, "max": 1e4, "unit": "K/(s V^2)",
                  "doc": "power coefficient γ"},
    )
    t_inf_c: float = field(
        default=defaults.T_INF_C, metadata={"min": -40, "max": 80, "unit": "degC", "doc": "T∞"}
    )

    def f_hat(self, temp_c: float) -> float:
        """Eq (14): f̂(T) = −h (T − T∞), K/s."""
        return -self.h_per_s * (temp_c - self.t_inf_c)

    @property
    def g_hat(self) -> float:
        """Eq (14): ĝ = γ, K/(s V²)."""
        return self.gamma_k_per_s_v2

    def derivative(self, temp_c: float, volts: float) -> float:
        """Eq (13): Ṫ in K/s."""
        return self.f_hat(temp_c) + self.g_hat * volts * volts

    def steady_temp_c(self, volts: float) -> float:
        """T at which eq (13) is at rest: T∞ + (γ/h) V²."""
        return self.t_inf_c + self.gamma_k_per_s_v2 / self.h_per_s * volts * volts

    def step_exact(self, temp_c: float, volts: float, dt_s: float) -> float:
        """Eq (13) integrated exactly over dt for constant V (zero-order hold)."""
        t_ss = self.steady_temp_c(volts)
        return t_ss + (temp_c - t_ss) * math.exp(-self.h_per_s * dt_s)


@dataclass(frozen=True)
class TwoNodeThermal:
    """Tendon + sleeve: the tendon node T (heated, the one the HRNN sees) coupled to a second
    node S (the sleeve) that loses heat to the room; no direct tendon-to-air path::

        Ṫ = −h_ws (T − S) + γ_w V²                       (tendon)
        Ṡ = (h_ws/μ) (T − S) − h_sa (S − T∞)              (sleeve)

    In eq (14)'s form for the tendon, given the sleeve's state: ``f̂(T, S) = −h_ws (T − S)``,
    ``ĝ = γ_w``. The steady rise per V² is ``γ_w (1/h_ws + 1/(μ h_sa))``; with ``μ → 0`` the
    sleeve follows the tendon and the model tends to eq 13 with ``h = μ h_sa``. The transfer
    function V² → T has a zero between its two poles (a lead–lag: a fast initial rise, then a
    slow tail), the structure of the simulated sleeved plant (``sim/plant/thermal.py``).
    """

    h_ws_per_s: float = field(
        default=2.7, metadata={"exclusive_min": 0, "max": 1e3, "unit": "1/s",
                               "doc": "tendon-to-sleeve coupling h_ws (rate on the tendon)"})
    mu: float = field(
        default=12.0, metadata={"exclusive_min": 0, "max": 1e4, "unit": "1",
                                "doc": "sleeve-to-tendon heat capacity ratio μ"})
    h_sa_per_s: float = field(
        default=0.35, metadata={"exclusive_min": 0, "max": 1e3, "unit": "1/s",
                                "doc": "sleeve-to-air loss h_sa (rate on the sleeve)"})
    gamma_w_k_per_s_v2: float = field(
        default=6.5, metadata={"exclusive_min": 0, "max": 1e4, "unit": "K/(s V^2)",
                               "doc": "the tendon's heating gain γ_w"})
    t_inf_c: float = field(
        default=defaults.T_INF_C, metadata={"min": -40, "max": 80, "unit": "degC", "doc": "T∞"})

    # --- eq (14) for the tendon node, given the sleeve ---
    def f_hat(self, temp_c: float, sleeve_c: float) -> float:
        """f̂(T, S) = −h_ws (T − S), K/s."""
        return -self.h_ws_per_s * (temp_c - sleeve_c)

    @property
    def g_hat(self) -> float:
        return self.gamma_w_k_per_s_v2

    def sleeve_rate(self, temp_c: float, sleeve_c: float) -> float:
        """Ṡ, K/s."""
        return (self.h_ws_per_s / self.mu * (temp_c - sleeve_c)
                - self.h_sa_per_s * (sleeve_c - self.t_inf_c))

    # --- linear algebra: x = (T − T∞, S − T∞), ẋ = A x + b V² ---
    @property
    def a_matrix(self) -> np.ndarray:
        k, m = self.h_ws_per_s, self.mu
        return np.array([[-k, k], [k / m, -k / m - self.h_sa_per_s]])

    @property
    def b_vector(self) -> np.ndarray:
        return np.array([self.gamma_w_k_per_s_v2, 0.0])

    @property
    def steady_gain_k_per_v2(self) -> float:
        """(T_ss − T∞)/V² = γ_w (1/h_ws + 1/(μ h_sa))."""
        return self.gamma_w_k_per_s_v2 * (1.0 / self.h_ws_per_s
                                          + 1.0 / (self.mu * self.h_sa_per_s))

    def steady_temp_c(self, volts: float) -> float:
        """The tendon's steady temperature at a constant ``volts``."""
        return self.t_inf_c + self.steady_gain_k_per_v2 * volts * volts

    def steady_sleeve_c(self, volts: float) -> float:
        return self.t_inf_c + self.gamma_w_k_per_s_v2 / (self.mu * self.h_sa_per_s) * volts**2

    def poles_per_s(self) -> tuple[float, float]:
        """Decay rates (slow, fast) of the free response, 1/s (real, positive)."""
        a = self.h_ws_per_s + self.h_ws_per_s / self.mu + self.h_sa_per_s  # −trace
        det = self.h_ws_per_s * self.h_sa_per_s  # det A
        root = math.sqrt(max(a * a - 4.0 * det, 0.0))
        return (a - root) / 2.0, (a + root) / 2.0

    @property
    def zero_per_s(self) -> float:
        """The zero of V² → T: h_ws/μ + h_sa (between the poles)."""
        return self.h_ws_per_s / self.mu + self.h_sa_per_s

    @property
    def lag_s(self) -> float:
        """The sleeve's lag: the slow pole's time constant, s."""
        return 1.0 / self.poles_per_s()[0]

    def discretised(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold step (Ad, bd): x ← Ad x + bd V²."""
        return _discretise2(self, dt_s)

    def step_exact(self, temp_c: float, sleeve_c: float, volts: float,
                   dt_s: float) -> tuple[float, float]:
        """Both nodes integrated exactly over dt for constant V (zero-order hold)."""
        ad, bd = self.discretised(dt_s)
        x0, x1 = temp_c - self.t_inf_c, sleeve_c - self.t_inf_c
        u = volts * volts
        return (self.t_inf_c + ad[0, 0] * x0 + ad[0, 1] * x1 + bd[0] * u,
                self.t_inf_c + ad[1, 0] * x0 + ad[1, 1] * x1 + bd[1] * u)

    def free_response(self, temp_c: float, sleeve_c: float, idle_s: float) -> tuple[float, float]:
        """Both nodes after ``idle_s`` at zero voltage (exact; inf: T∞)."""
        if not math.isfinite(idle_s):
            return self.t_inf_c, self.t_inf_c
        if idle_s <= 0.0:
            return temp_c, sleeve_c
        return self.step_exact(temp_c, sleeve_c, 0.0, idle_s)

    def sleeve_implicit(self, sleeve_c: float, dt_s: float) -> tuple[float, float]:
        """Backward Euler of the sleeve's equation as an affine function of the new tendon
        temperature x: ``S_new = c0 + c1 x`` (0 < c1 < 1). Returns (c0, c1)."""
        k_s = self.h_ws_per_s / self.mu
        den = 1.0 + dt_s * (k_s + self.h_sa_per_s)
        return (sleeve_c + dt_s * self.h_sa_per_s * self.t_inf_c) / den, dt_s * k_s / den

    def slow_mode_sleeve_c(self, temp_c: float) -> float:
        """The sleeve's temperature when both nodes decay together on the slow mode (the state
        a cooling tendon settles into), for a tendon at ``temp_c``."""
        p_slow = self.poles_per_s()[0]
        return self.t_inf_c + (temp_c - self.t_inf_c) * (1.0 - p_slow / self.h_ws_per_s)

    def first_order(self) -> ThermalModel:
        """The eq-13 model with the same steady state whose h is the slow pole (for the places
        that need one h: the warm start's cooling fallback, reports)."""
        h = self.poles_per_s()[0]
        return ThermalModel(h, h * self.steady_gain_k_per_v2, self.t_inf_c)


@functools.lru_cache(maxsize=64)
def _discretise2(model: TwoNodeThermal, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    a = model.a_matrix
    ad = expm(a * dt_s)
    bd = np.linalg.solve(a, (ad - np.eye(2)) @ model.b_vector)
    ad.setflags(write=False)
    bd.setflags(write=False)
    return ad, bd


def two_node_temperatures(model: TwoNodeThermal, t_s: np.ndarray,
                          volts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The eq-13 reconstruction for the two-node model: tendon and sleeve temperatures from
    T∞ under zero-order hold (row k: T at t_k, V[k] held to t_k+1), for HRNN training data."""
    t = np.asarray(t_s, float)
    v = np.asarray(volts, float)
    temp = np.empty(t.size)
    sleeve = np.empty(t.size)
    temp[0] = sleeve[0] = model.t_inf_c
    for k in range(1, t.size):
        temp[k], sleeve[k] = model.step_exact(float(temp[k - 1]), float(sleeve[k - 1]),
                                              float(v[k - 1]), float(t[k] - t[k - 1]))
    return temp, sleeve


AnyThermal = ThermalModel | TwoNodeThermal
