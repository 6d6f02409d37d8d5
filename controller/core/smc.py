"""Sliding mode control law of the IISMC, paper section 2.3, eq 1-10.

    u = [Ṫr − f̂(T) − λP (T − Tr)] / ĝ  −  k sat( [λI ∫(T − Tr) dτ + (T − Tr)] / φ )      (10)

with T the observed temperature To, u = V² (eq 14), V = sqrt(max(u, 0)) clipped to V_max.

Project decisions:
- **Ṫr** is the backward difference of the reference temperature over one period, optionally
  smoothed by a first-order filter (``tr_dot_tau_s``; 0 = none, the default).
- **Anti-windup** (``anti_windup``, on by default): the integral of (T − Tr) is frozen while the
  voltage is saturated and the error would drive it further into saturation (conditional
  integration). Without it, the long cooling phases at V = 0 wind the integral up and the
  tendon overshoots when it re-heats. The paper does not say; ``smactl reproduce`` can run
  both (``--no-anti-windup``).
- **Chatter filter** (``sw_filter_tau_s`` argument, 0 = none, the paper's law; an addition of
  ``controller.core.iismc_options``): u_sw is passed through the first-order low-pass
  y ← y + α (u_sw − y), α = dt/(τ + dt) (backward Euler of τ ẏ = u_sw − y), before eq (10)
  adds it to u_eq. The anti-windup test sees the filtered term.
- **Two-node thermal model** (``controller.core.thermal.TwoNodeThermal``): eq (10)'s f̂ and ĝ
  are the tendon node's, given the sleeve's observed state So: ``f̂ = −h_ws (To − So)``,
  ``ĝ = γ_w`` (``sleeve_c`` argument; None with the single node, whose path is unchanged).
  Tr's reachable rates use the same f̂ and ĝ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from smactl.controller.core import defaults
from smactl.controller.core.thermal import AnyThermal, TwoNodeThermal


@dataclass(frozen=True)
class SmcGains:
    # Upper bounds (config validation): k beyond 1e4 V² (100 V) is a relay at any V_max the
    # config allows (24 V, 576 V²); rates beyond 1e3 1/s are faster than any 50 Hz loop.
    k_switch: float = field(
        default=defaults.K_SWITCH_V2,
        metadata={"min": 0, "max": 1e4, "unit": "V^2", "doc": "switching gain k"},
    )
    phi: float = field(
        default=defaults.PHI_K,
        metadata={"exclusive_min": 0, "max": 1e4, "unit": "K", "doc": "boundary layer φ"},
    )
    lambda_p: float = field(
        default=defaults.LAMBDA_P_PER_S, metadata={"min": 0, "max": 1e3, "unit": "1/s", "doc": "λP"}
    )
    lambda_i: float = field(
        default=defaults.LAMBDA_I_PER_S, metadata={"min": 0, "max": 1e3, "unit": "1/s", "doc": "λI"}
    )
    anti_windup: bool = field(default=True, metadata={"doc": "conditional integration"})
    tr_dot_tau_s: float = field(
        default=0.0,
        metadata={"min": 0, "max": 3600, "unit": "s", "doc": "low-pass on dTr/dt (0 = none)"},
    )


@dataclass(frozen=True)
class SmcState:
    integral_k_s: float = 0.0  # ∫ (T − Tr) dτ
    temp_ref_prev_c: float | None = None
    tr_dot_k_per_s: float = 0.0
    u_sw_filtered: float | None = None  # the chatter filter's output (None: not started)


@dataclass(frozen=True)
class SmcOutput:
    u_eq: float  # V², eq (3) with λP
    u_sw: float  # V², eq (9) (after the chatter filter, if any)
    s: float  # sliding variable of eq (10), K
    u: float  # V², before clipping
    volts: float  # applied, clipped to [0, v_max]
    tr_dot_k_per_s: float


def sat(y: float) -> float:
    """Eq (9)'s saturation: y inside [−1, 1], sgn(y) outside."""
    return max(-1.0, min(1.0, y))


def f_hat_of(thermal: AnyThermal, temp_c: float, sleeve_c: float | None) -> float:
    """Eq (14)'s f̂ at the observed state: the single node's, or the tendon node's given the
    sleeve (``sleeve_c`` required for a two-node model)."""
    if isinstance(thermal, TwoNodeThermal):
        if sleeve_c is None:
            raise ValueError("a two-node thermal model needs the sleeve's temperature")
        return thermal.f_hat(temp_c, sleeve_c)
    return thermal.f_hat(temp_c)


def smc_step(
    gains: SmcGains,
    thermal: AnyThermal,
    state: SmcState,
    temp_c: float,
    temp_ref_c: float,
    dt_s: float,
    v_max_volts: float,
    sw_filter_tau_s: float = 0.0,
    sleeve_c: float | None = None,
) -> tuple[SmcState, SmcOutput]:
    """One step of eq (10); ``sw_filter_tau_s`` > 0 low-passes u_sw (module docstring);
    ``sleeve_c``: the sleeve's observed temperature with a two-node ``thermal``."""
    prev = state.temp_ref_prev_c
    raw_dot = 0.0 if prev is None else (temp_ref_c - prev) / dt_s  # Ṫr, backward difference
    if gains.tr_dot_tau_s > 0.0 and state.temp_ref_prev_c is not None:
        alpha = dt_s / (gains.tr_dot_tau_s + dt_s)
        tr_dot = state.tr_dot_k_per_s + alpha * (raw_dot - state.tr_dot_k_per_s)
    else:
        tr_dot = raw_dot
    err = temp_c - temp_ref_c
    integral = state.integral_k_s + err * dt_s
    f_hat = f_hat_of(thermal, temp_c, sleeve_c)
    u_eq = (tr_dot - f_hat - gains.lambda_p * err) / thermal.g_hat  # eq (3)
    s = gains.lambda_i * integral + err  # eq (10)'s surface
    u_sw = _filtered(state, -gains.k_switch * sat(s / gains.phi), dt_s, sw_filter_tau_s)  # (9)
    u = u_eq + u_sw
    u_max = v_max_volts * v_max_volts
    if gains.anti_windup and ((u > u_max and err < 0.0) or (u < 0.0 and err > 0.0)):
        integral = state.integral_k_s  # saturated and winding further: hold the integral
        s = gains.lambda_i * integral + err
        u_sw = _filtered(state, -gains.k_switch * sat(s / gains.phi), dt_s, sw_filter_tau_s)
        u = u_eq + u_sw
    volts = math.sqrt(min(max(u, 0.0), u_max))  # u = V² (eq 14)
    filt = u_sw if sw_filter_tau_s > 0.0 else None
    return (SmcState(integral, temp_ref_c, tr_dot, filt),
            SmcOutput(u_eq, u_sw, s, u, volts, tr_dot))


def _filtered(state: SmcState, u_sw: float, dt_s: float, tau_s: float) -> float:
    """The chatter filter's new output for input u_sw (module docstring); u_sw when off."""
    prev = state.u_sw_filtered
    if tau_s <= 0.0 or prev is None:
        return u_sw
    return prev + dt_s / (tau_s + dt_s) * (u_sw - prev)


def reachable_temp_ref(
    thermal: AnyThermal,
    temp_ref_prev_c: float | None,
    temp_obs_c: float,
    temp_ref_c: float,
    dt_s: float,
    v_max_volts: float,
    slew_fraction: float = 1.0,
    sleeve_c: float | None = None,
) -> float:
    """Limit Tr's step to what eq (14) can follow with 0 <= u <= V_max^2 from To.

    The inverse HRNN's Tr jumps by the hysteresis gap (~8 K) at every reversal of θr. No input
    can follow a step; eq (10) then sees a large error, its integral (λI) winds up during the
    transient and To overshoots Tr by several kelvin, which the hysteresis makes irreversible
    (the plant then sits on a minor-loop plateau). Limiting dTr/dt to slew_fraction times the
    model's fastest cooling f̂(To) and heating f̂(To) + ĝ V_max² keeps Tr reachable, so Ṫr in
    u_eq is a feasible feed-forward. ``slew_fraction <= 0`` disables the limit.
    """
    if slew_fraction <= 0.0 or temp_ref_prev_c is None:
        return temp_ref_c
    cool = f_hat_of(thermal, temp_obs_c, sleeve_c)  # u = 0
    heat = cool + thermal.g_hat * v_max_volts * v_max_volts  # u = V_max²
    lo = temp_ref_prev_c + dt_s * slew_fraction * cool
    hi = temp_ref_prev_c + dt_s * slew_fraction * heat
    return min(max(temp_ref_c, lo), hi)


def steady_reachable_temp_c(thermal: AnyThermal, v_max_volts: float) -> float:
    """The highest temperature the model can hold: its steady state at V_max (either model)."""
    return thermal.steady_temp_c(v_max_volts)


def switching_gain_bound(
    g_hat: float, big_g: float, big_f: float, eta: float, u_eq_abs_max: float
) -> float:
    """Eq (8): the smallest k that keeps s² decreasing, k ≥ ĝ⁻¹ G (F + η) + (G − 1)|u_eq|."""
    return big_g * (big_f + eta) / g_hat + (big_g - 1.0) * u_eq_abs_max
