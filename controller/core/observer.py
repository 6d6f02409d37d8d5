"""Temperature observer, paper section 2.5, eq 15.

    Ṫo = −h (To − T∞) + γ V² + L (θm − θo),   θo = HRNN(To)          (15)

Project decisions (the paper is silent):
- **Unit of L.** θm − θo is in the HRNN's *normalised* angle (the network's own output, 0…1 over
  the training range), so L = 2000 is in K/s per unit of normalised angle. An error of 1 % of
  the angle range then drives To at 20 K/s. (In degrees, L = 2000 would give 2000 K/s per degree:
  far too stiff for any discretisation at 50 Hz; in radians it is within a factor of ~1.2 of
  this reading for our ~70° range.)
- **Discretisation: backward (implicit) Euler.** With the HRNN slope dθ̂/dT up to ~0.05 per K, the
  feedback term's rate L·dθ̂/dT reaches ~100 1/s, and a forward-Euler step at 20 ms (rate·dt ≈ 2)
  is at the edge of instability. The implicit step solves
      x = To + dt [−h (x − T∞) + γ V² + L (θm − θ̂(x; f_prev))]
  for x. The right side decreases in x (θ̂ is monotone in x for fixed previous states), so
  g(x) = x − rhs(x) is strictly increasing with slope ≥ 1 + dt h: one root, found by the same
  safeguarded Newton solver as the inverse HRNN (g's slope is closed form, see
  ``hrnn_inverse.output_and_slope``), and the scheme is stable for any step and any L ≥ 0.
  ``tests/test_observer.py`` shows the forward-Euler step oscillating where this one converges.
- The HRNN's activation states advance once per step with the new To (eq 16).
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.core import hrnn, hrnn_inverse
from controller.core.hrnn import FloatArray, HrnnModel
from controller.core.hrnn_inverse import InverseTables
from controller.core.thermal import ThermalModel

OBSERVER_TOL_C = 1e-3  # solve the implicit step to 1 mK
OBSERVER_SEARCH_C = 150.0  # the root lies within this distance of To (bounded by the dynamics)


@dataclass(frozen=True)
class ObserverState:
    temp_c: float
    f: FloatArray  # the observer's own HRNN activation states
    angle_norm: float  # θo at temp_c
    probes: int = 0  # HRNN evaluations the step that made this state took (diagnostic)


def initial_observer(model: HrnnModel, thermal: ThermalModel) -> ObserverState:
    """A cold tendon at ambient temperature, all neurons inactive."""
    f, _ = hrnn.step(model, model.initial_state(), thermal.t_inf_c)
    return ObserverState(thermal.t_inf_c, f, hrnn.output(model, f))


def observer_step(
    model: HrnnModel,
    tab: InverseTables,
    thermal: ThermalModel,
    gain_l: float,
    state: ObserverState,
    volts: float,
    angle_measured_deg: float,
    dt_s: float,
) -> ObserverState:
    """One backward-Euler step of eq (15). ``volts`` was applied over the last dt."""
    theta_m = float(model.norm.angle_to_norm(angle_measured_deg))
    amp = hrnn_inverse.amplitudes(tab, state.f)
    span = model.norm.temp_span_c
    t_min = model.norm.temp_min_c
    drive = thermal.g_hat * volts * volts
    dfhat_dt = -thermal.h_per_s  # eq (14): f̂ is linear in T
    temp_prev_c = state.temp_c

    def g(x_c: float) -> tuple[float, float]:
        """g(x) = x − rhs(x) and its slope 1 − dt (f̂' − L dθ̂/dx) ≥ 1 + dt h."""
        theta_o, slope_norm = hrnn_inverse.output_and_slope(tab, amp, (x_c - t_min) / span)
        rhs = temp_prev_c + dt_s * (thermal.f_hat(x_c) + drive + gain_l * (theta_m - theta_o))
        return x_c - rhs, 1.0 - dt_s * (dfhat_dt - gain_l * slope_norm / span)

    # Bracket: the right side decreases in x, so with step0 = To + dt·rate(To) − To the root
    # lies between To and To + step0 (g(To) = −step0 and g(To + step0) has the other sign).
    # Newton starts at To with that same probe; the bracket only guards it.
    g0 = g(temp_prev_c)
    step0 = max(-OBSERVER_SEARCH_C, min(OBSERVER_SEARCH_C, -g0[0]))
    lo, hi = sorted((temp_prev_c, temp_prev_c + step0))
    # g' ≥ 1 + dt h everywhere (for L ≥ 0), which certifies an answer from a single probe
    min_slope = 1.0 + dt_s * thermal.h_per_s if gain_l >= 0.0 else 0.0
    temp_c, probes = hrnn_inverse.newton_increasing(
        g,
        lo - OBSERVER_TOL_C,
        hi + OBSERVER_TOL_C,
        OBSERVER_TOL_C,
        temp_prev_c,
        first=g0,
        min_slope=min_slope,
    )
    f = hrnn_inverse.activation_step(tab, state.f, (temp_c - t_min) / span)
    return ObserverState(temp_c, f, hrnn.output(model, f), probes + 1)


def observer_step_bisection(
    model: HrnnModel,
    tab: InverseTables,
    thermal: ThermalModel,
    gain_l: float,
    state: ObserverState,
    volts: float,
    angle_measured_deg: float,
    dt_s: float,
) -> ObserverState:
    """The same step by bisection on the same bracket: the reference for tests."""
    theta_m = float(model.norm.angle_to_norm(angle_measured_deg))
    amp = hrnn_inverse.amplitudes(tab, state.f)
    span = model.norm.temp_span_c
    t_min = model.norm.temp_min_c
    drive = thermal.g_hat * volts * volts

    def g(x_c: float) -> float:
        theta_o = hrnn_inverse.output_at(tab, amp, (x_c - t_min) / span)
        rhs = state.temp_c + dt_s * (thermal.f_hat(x_c) + drive + gain_l * (theta_m - theta_o))
        return x_c - rhs

    step0 = max(-OBSERVER_SEARCH_C, min(OBSERVER_SEARCH_C, -g(state.temp_c)))
    lo, hi = sorted((state.temp_c, state.temp_c + step0))
    temp_c, probes = hrnn_inverse.bisect_increasing(
        g, lo - OBSERVER_TOL_C, hi + OBSERVER_TOL_C, OBSERVER_TOL_C
    )
    f = hrnn.activation_step(model, state.f, (temp_c - t_min) / span)
    return ObserverState(temp_c, f, hrnn.output(model, f), probes + 1)


def observer_step_forward_euler(
    model: HrnnModel,
    thermal: ThermalModel,
    gain_l: float,
    state: ObserverState,
    volts: float,
    angle_measured_deg: float,
    dt_s: float,
) -> ObserverState:
    """Explicit Euler step of eq (15), kept to show (in tests) why it is not used."""
    theta_m = float(model.norm.angle_to_norm(angle_measured_deg))
    rate = thermal.derivative(state.temp_c, volts) + gain_l * (theta_m - state.angle_norm)
    temp_c = state.temp_c + dt_s * rate
    f = hrnn.activation_step(model, state.f, float(model.norm.temp_to_norm(temp_c)))
    return ObserverState(temp_c, f, hrnn.output(model, f))


def observed_angle_deg(model: HrnnModel, state: ObserverState) -> float:
    return float(model.norm.norm_to_angle(state.angle_norm))
