"""Lumped tendon temperature model, paper section 2.4, eq 13-14.

Ṫ = −h (T − T∞) + γ V²         (13)
Ṫ = f̂(T) + ĝ u,  f̂(T) = −h (T − T∞),  ĝ = γ,  u = V²      (14)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from controller.core import defaults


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
