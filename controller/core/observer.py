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
- **Two-node model** (``controller.core.thermal.TwoNodeThermal``, a project addition): the
  observer integrates both nodes, the tendon's To with eq (15)'s innovation and the sleeve's So
  open loop from To (the angle says nothing about the sleeve directly)::

      Ṫo = −h_ws (To − So) + γ_w V² + L (θm − θo),   Ṡo = (h_ws/μ)(To − So) − h_sa (So − T∞)

  Backward Euler for both: the sleeve's new value is affine in the new To,
  ``So' = c0 + c1 To'`` with 0 < c1 < 1, so the tendon's equation is again one scalar equation
  whose right side decreases in To' (slope of g ≥ 1 + dt h_ws (1 − c1)): the same solver, the
  same stability for any step. The single-node path is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

from smactl.controller.core import hrnn, hrnn_inverse
from smactl.controller.core.hrnn import FloatArray, HrnnModel
from smactl.controller.core.hrnn_inverse import InverseTables
from smactl.controller.core.thermal import AnyThermal, ThermalModel, TwoNodeThermal

OBSERVER_TOL_C = 1e-3  # solve the implicit step to 1 mK
OBSERVER_SEARCH_C = 150.0  # the root lies within this distance of To (bounded by the dynamics)


@dataclass(frozen=True)
class ObserverState:
    temp_c: float
    f: FloatArray  # the observer's own HRNN activation states
    angle_norm: float  # θo at temp_c
    probes: int = 0  # HRNN evaluations the step that made this state took (diagnostic)
    sleeve_c: float | None = None  # the two-node model's second node So (None: single node)


def initial_observer(model: HrnnModel, thermal: AnyThermal) -> ObserverState:
    """A cold tendon at ambient temperature, all neurons inactive."""
    f, _ = hrnn.step(model, model.initial_state(), thermal.t_inf_c)
    sleeve = thermal.t_inf_c if isinstance(thermal, TwoNodeThermal) else None
    return ObserverState(thermal.t_inf_c, f, hrnn.output(model, f), sleeve_c=sleeve)


def observer_step(
    model: HrnnModel,
    tab: InverseTables,
    thermal: AnyThermal,
    gain_l: float,
    state: ObserverState,
    volts: float,
    angle_measured_deg: float,
    dt_s: float,
) -> ObserverState:
    """One backward-Euler step of eq (15). ``volts`` was applied over the last dt."""
    if isinstance(thermal, TwoNodeThermal):
        return _observer_step_two_node(model, tab, thermal, gain_l, state, volts,
                                       angle_measured_deg, dt_s)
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


def _observer_step_two_node(
    model: HrnnModel,
    tab: InverseTables,
    thermal: TwoNodeThermal,
    gain_l: float,
    state: ObserverState,
    volts: float,
    angle_measured_deg: float,
    dt_s: float,
) -> ObserverState:
    """Backward Euler of the two-node observer (module docstring)."""
    theta_m = float(model.norm.angle_to_norm(angle_measured_deg))
    amp = hrnn_inverse.amplitudes(tab, state.f)
    span = model.norm.temp_span_c
    t_min = model.norm.temp_min_c
    sleeve_prev = thermal.t_inf_c if state.sleeve_c is None else state.sleeve_c
    c0, c1 = thermal.sleeve_implicit(sleeve_prev, dt_s)
    drive = thermal.g_hat * volts * volts
    k = thermal.h_ws_per_s
    dfhat_dt = -k * (1.0 - c1)  # d f̂(x, c0 + c1 x)/dx
    temp_prev_c = state.temp_c

    def g(x_c: float) -> tuple[float, float]:
        theta_o, slope_norm = hrnn_inverse.output_and_slope(tab, amp, (x_c - t_min) / span)
        fhat = -k * (x_c - (c0 + c1 * x_c))
        rhs = temp_prev_c + dt_s * (fhat + drive + gain_l * (theta_m - theta_o))
        return x_c - rhs, 1.0 - dt_s * (dfhat_dt - gain_l * slope_norm / span)

    g0 = g(temp_prev_c)
    step0 = max(-OBSERVER_SEARCH_C, min(OBSERVER_SEARCH_C, -g0[0]))
    lo, hi = sorted((temp_prev_c, temp_prev_c + step0))
    min_slope = 1.0 - dt_s * dfhat_dt if gain_l >= 0.0 else 0.0
    temp_c, probes = hrnn_inverse.newton_increasing(
        g, lo - OBSERVER_TOL_C, hi + OBSERVER_TOL_C, OBSERVER_TOL_C, temp_prev_c, first=g0,
        min_slope=min_slope,
    )
    f = hrnn_inverse.activation_step(tab, state.f, (temp_c - t_min) / span)
    return ObserverState(temp_c, f, hrnn.output(model, f), probes + 1, c0 + c1 * temp_c)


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
