"""PI baseline on the bending-angle error, paper section 3.3 (kp = 4.5, ki = 10).

Project decision (the paper gives no units): the error is in **radians** and the output in
**volts**, V = kp e + ki ∫ e, clipped to [0, V_max]. In these units the loop gain at the 5–25°
operating point (dθ/dV ≈ 65°/V ≈ 1.1 rad/V) is kp·1.1 ≈ 5 with an integral time kp/ki = 0.45 s,
a plausible Ziegler–Nichols-type tuning for a plant with a 1.6 s thermal time constant; error in
degrees would make kp·65 ≈ 290, a relay. Anti-windup: conditional integration (the integral
holds while the output is saturated and the error pushes further into saturation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from smactl.controller.core import defaults


@dataclass(frozen=True)
class PiGains:
    kp: float = field(
        default=defaults.KP_V_PER_RAD, metadata={"min": 0, "max": 1e4, "unit": "V/rad"})
    ki: float = field(
        default=defaults.KI_V_PER_RAD_S, metadata={"min": 0, "max": 1e4, "unit": "V/(rad s)"})
    anti_windup: bool = True


@dataclass(frozen=True)
class PiState:
    integral_rad_s: float = 0.0


@dataclass(frozen=True)
class PiOutput:
    error_rad: float
    p_volts: float
    i_volts: float
    volts: float


def pi_step(
    gains: PiGains,
    state: PiState,
    angle_deg: float,
    angle_ref_deg: float,
    dt_s: float,
    v_max_volts: float,
) -> tuple[PiState, PiOutput]:
    err = math.radians(angle_ref_deg - angle_deg)
    integral = state.integral_rad_s + err * dt_s
    raw = gains.kp * err + gains.ki * integral
    if gains.anti_windup and ((raw > v_max_volts and err > 0.0) or (raw < 0.0 and err < 0.0)):
        integral = state.integral_rad_s
        raw = gains.kp * err + gains.ki * integral
    volts = min(max(raw, 0.0), v_max_volts)
    return PiState(integral), PiOutput(err, gains.kp * err, gains.ki * integral, volts)
