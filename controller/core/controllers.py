"""The ``Controller`` protocol, its typed ``StepResult``, and the IISMC and PI controllers.

    Controller.step(state, measurement, reference, dt) -> (state, StepResult)

``measurement`` is the bending angle θm the loop's safety filter passed on (degrees),
``reference`` the reference angle θr (degrees), ``dt`` the time since the previous step
(seconds). ``StepResult.volts`` is the tendon voltage asked for (within [0, v_max]);
``temp_obs_c`` the observer's temperature (None for a controller without an observer; the
safety supervisor's temperature limit judges it); ``temp_ref_c`` the temperature reference
(None if the controller has none); ``finished`` is True once an open-loop profile has played
out (the loop stops); ``diagnostics`` a frozen dataclass of floats, one type per controller
(logged on ``/control``, field by field). States are immutable; a step never touches a device
or a clock, so the one cycle (``controller.runtime.cycle``) drives every controller the same
way in the daemon, lockstep simulation and replay.

A controller may also offer ``warm_state(measured_deg, previous, idle_s) -> state``: the state
to (re)start from when the loop arms with the beam at ``measured_deg``, its state when it last
ran being ``previous``, ``idle_s`` ago (inf: never), the output zero since (the first arm and
every re-arm after a fault; ``controller.runtime.cycle.restart_state``). A controller without
it restarts from ``initial_state()``. A controller with a model of the beam may offer
``predicted_change_deg(state, dt) -> float``: how far it expects the angle to move by the next
sample (the IISMC's observer advanced without the measurement); the safety filter's model
check uses it.

A controller is one module plus one entry in ``controller.core.registry`` (kind → factory,
config section, diagnostics type).

IISMC per step (paper Figure 4):
1. observer (eq 15) with the voltage applied over the last period and θm → To;
2. inverse HRNN by bisection on its own states (section 2.6): θr → Tr, then Tr limited to the
   rates eq (14) can reach from To (project decision, ``smc.reachable_temp_ref``);
3. sliding mode law (eq 10) on (To, Tr) → u = V² → V.

Options beyond the paper (``controller.core.iismc_options``, config ``controller.iismc``; all
off by default, which is the paper's law exactly): a soft start of the reference from the
measured angle, an integral correction of the inverse's reference by the measured angle error,
an online estimate of h and γ from the observer's innovation (used in steps 1–3 in place of the
nominal model), and a low-pass on the switching term.

Two-node thermal model (``thermal_sleeve``, config ``controller.thermal_sleeve``; None, the
default, is the paper's single node exactly): the observer integrates tendon and sleeve, and
eq (10)'s u_eq and Tr's reachable rates use the tendon node's f̂ given the observed sleeve
(``controller.core.observer``, ``controller.core.smc``). ``thermal`` then remains the
first-order summary used where one h is needed (the switching-gain bound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Generic, Protocol, TypeVar

from smactl.controller.core import defaults, hrnn, hrnn_inverse
from smactl.controller.core.hrnn import FloatArray, HrnnModel
from smactl.controller.core.iismc_options import (
    IismcOptions,
    RefCorrection,
    SoftStart,
    ThermalEstimate,
    estimate_step,
    ref_correction_step,
    soft_start_step,
    soft_start_temp_ref,
)
from smactl.controller.core.observer import ObserverState, initial_observer, observer_step
from smactl.controller.core.pi import PiGains, PiState, pi_step
from smactl.controller.core.smc import SmcGains, SmcState, reachable_temp_ref, smc_step
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal

D = TypeVar("D")

# warm start: a measured angle within this of the cold tendon's is the cold tendon (about 3x
# the simulated tracker's worst angle noise, as safety.noise_deg)
COLD_BAND_DEG = 1.0
# after a warm start the SMC integral starts once |To − Tr| first comes within this, or at the
# latest after INTEGRAL_HOLD_MAX_S (re-heating a cooled tendon through the hysteresis takes
# 1–2 s at full power; a Tr the plant cannot reach — a plant weaker than the model, 4 V not
# enough — must not switch the integral off for good: the paper's gains then sat 14° off
# where the integral brings them to 5°, h × 1.25, γ × 0.75)
INTEGRAL_BAND_K = 1.0
INTEGRAL_HOLD_MAX_S = 5.0


@dataclass(frozen=True)
class StepResult(Generic[D]):
    """What one controller step gives the loop (module docstring)."""

    volts: float
    diagnostics: D
    temp_obs_c: float | None = None
    temp_ref_c: float | None = None
    finished: bool = False


class Controller(Protocol):
    """A controller: immutable state in, (new state, StepResult) out (module docstring)."""

    name: str

    def initial_state(self) -> Any: ...

    def step(
        self, state: Any, measurement: float, reference: float, dt: float
    ) -> tuple[Any, StepResult[Any]]: ...


@dataclass(frozen=True)
class IismcDiagnostics:
    temp_obs_c: float  # observer (eq 15)
    temp_ref_c: float  # inverse HRNN, kept reachable
    angle_obs_deg: float  # the observer's HRNN angle
    angle_inv_deg: float  # the inverse HRNN's angle
    u_eq: float  # eq 10, equivalent part (V²)
    u_sw: float  # eq 10, switching part (V²)
    s: float  # sliding surface
    u: float  # u = V² asked for
    tr_dot_k_per_s: float
    inverse_probes: float
    ref_used_deg: float = 0.0  # θr after the soft start and the integral correction
    ref_correction_deg: float = 0.0  # the integral correction c (option)
    h_scale: float = 1.0  # the estimate of h / h0 (option)
    gamma_scale: float = 1.0  # the estimate of γ / γ0 (option)


@dataclass(frozen=True)
class PiDiagnostics:
    error_rad: float
    p_volts: float
    i_volts: float


@dataclass(frozen=True)
class IismcState:
    observer: ObserverState
    f_inverse: FloatArray  # the inverse HRNN's own activation states
    smc: SmcState
    volts_prev: float = 0.0
    integrate: bool = True  # False after a warm start until θm first comes near θr
    ref_correction: RefCorrection = field(default_factory=RefCorrection)
    estimate: ThermalEstimate = field(default_factory=ThermalEstimate)
    soft_start: SoftStart = field(default_factory=SoftStart)
    held_s: float = 0.0  # time the integral has been held since the warm start


@dataclass(frozen=True)
class Iismc:
    """The indirect intelligent sliding mode controller."""

    model: HrnnModel
    thermal: ThermalModel = field(default_factory=ThermalModel)
    gains: SmcGains = field(default_factory=SmcGains)
    gain_l: float = defaults.L_OBSERVER
    v_max_volts: float = 4.0
    inverse_tol_norm: float = hrnn_inverse.DEFAULT_TOL_NORM
    tr_slew_fraction: float = 1.0  # Tr kept reachable (smc.reachable_temp_ref); 0 = off
    options: IismcOptions = field(default_factory=IismcOptions)
    name: str = "iismc"
    thermal_sleeve: TwoNodeThermal | None = None  # the two-node model (module docstring)

    def __post_init__(self) -> None:
        if self.thermal_sleeve is not None and self.options.estimate_thermal:
            raise ValueError("controller.iismc.estimate_thermal estimates the single node's h "
                             "and γ: it cannot be combined with controller.thermal_sleeve")
        object.__setattr__(self, "_tab", hrnn_inverse.tables(self.model))
        steepest = (hrnn_inverse.steepest_slope_norm(self._tab, self.model.initial_state())
                    if self.options.estimate_thermal
                    and self.options.estimate_min_gain_per_s is None else 1.0)
        object.__setattr__(self, "_steepest_slope_norm", steepest)

    @property
    def model_thermal(self) -> ThermalModel | TwoNodeThermal:
        """The thermal model the observer and eq (10) use."""
        return self.thermal if self.thermal_sleeve is None else self.thermal_sleeve

    @property
    def tables(self) -> hrnn_inverse.InverseTables:
        return self._tab  # type: ignore[attr-defined,no-any-return]

    def initial_state(self) -> IismcState:
        obs = initial_observer(self.model, self.model_thermal)
        return IismcState(obs, obs.f.copy(), SmcState())

    def warm_state(self, measured_deg: float, previous: IismcState | None = None,
                   idle_s: float = math.inf) -> IismcState:
        """The state to arm with when the beam is at ``measured_deg`` (warm start), after the
        controller last ran ``idle_s`` ago from ``previous`` (the output has been zero since).

        Which HRNN branch? Whenever the loop arms, the tendon has had zero duty for a while:
        at the first arm it has never been heated (or cooled since the last run); after a fault
        the output was zeroed at least ``rearm_clear_cycles`` cycles ago. So the tendon is
        cooling or cold, never heating: the consistent activation states are those of the
        *cooling* branch of the major loop (every neuron switched on by a full heating, then
        the temperature lowered until the HRNN gives the measured angle). Above the cold
        tendon's angle (HRNN(T∞) from the inactive states) plus ``COLD_BAND_DEG`` (tracker
        noise) the observer's To is that branch's inverse of θm (section 2.6, eq 16-17, from
        the fully heated states). Below it the angle says nothing (the foot of the cooling
        branch spans T∞ to ~37 °C at 0-1°): To is the cooling of the last observed temperature
        at zero voltage over ``idle_s`` (eq 14 with V = 0: T∞ + (To − T∞)·e^(−h·idle_s)),
        capped at the foot's temperature; with no history (the first arm), T∞ and the
        inactive states, the cold tendon (``initial_state()``).
        The inverse HRNN starts from the same states (its θr → Tr search then begins on the
        branch the tendon is on); the SMC integral is zero and there is no previous Tr, so
        eq (10) starts without windup or a spurious dTr/dt; no previous voltage.

        The integral then stays at zero (eq 10 with λI = 0: s = To − Tr) until To first
        comes within ``INTEGRAL_BAND_K`` of Tr, or ``INTEGRAL_HOLD_MAX_S`` has passed.
        Re-heating a tendon that cooled runs through the hysteresis: To climbs ~10 K before the
        beam moves, and an integral of To − Tr wound up over that dead time was what overshot
        after every re-arm (measured in lockstep over nine re-arm instants of the 0.1 Hz sine:
        up to 8.6° with the integral, 0.7° without it). After that, eq (10) is the paper's.
        """
        cold = replace(self.initial_state(), integrate=False)
        model, tab, th = self.model, self.tables, self.thermal
        if not math.isfinite(measured_deg):
            return cold
        cold_deg = float(model.norm.norm_to_angle(cold.observer.angle_norm))
        f_hot, _ = hrnn.step(model, cold.observer.f, model.norm.temp_max_c)
        theta_m = float(model.norm.angle_to_norm(max(measured_deg, cold_deg + COLD_BAND_DEG)))
        t_norm, _ = hrnn_inverse.inverse_temp_norm(tab, f_hot, theta_m)
        temp_c = float(model.norm.norm_to_temp(t_norm))
        two = self.thermal_sleeve
        sleeve_c: float | None = None
        if two is not None:  # the sleeve: cooled with the tendon, or on the slow mode
            prev_obs = None if previous is None else previous.observer
            if prev_obs is not None and prev_obs.sleeve_c is not None:
                cooled_c, sleeve_c = two.free_response(prev_obs.temp_c, prev_obs.sleeve_c,
                                                       idle_s)
            else:
                cooled_c = two.t_inf_c
        if measured_deg <= cold_deg + COLD_BAND_DEG:
            if two is None:
                last_c = th.t_inf_c if previous is None else previous.observer.temp_c
                cooled_c = th.t_inf_c + (last_c - th.t_inf_c) * math.exp(-th.h_per_s * idle_s)
            if not math.isfinite(cooled_c) or cooled_c <= th.t_inf_c + 0.5:
                return cold
            temp_c = min(temp_c, cooled_c)
            t_norm = float(model.norm.temp_to_norm(temp_c))
        if temp_c <= th.t_inf_c:
            return cold
        if two is not None and (sleeve_c is None or not math.isfinite(sleeve_c)):
            sleeve_c = two.slow_mode_sleeve_c(temp_c)
        f = hrnn_inverse.activation_step(tab, f_hot, t_norm)
        obs = ObserverState(temp_c, f, hrnn.output(model, f), sleeve_c=sleeve_c)
        # a learned thermal estimate (options.estimate_thermal) survives the re-arm
        estimate = previous.estimate if previous is not None else ThermalEstimate()
        return IismcState(obs, f.copy(), SmcState(), integrate=False, estimate=estimate)

    def predicted_change_deg(self, state: IismcState, dt: float) -> float:
        """How far the model expects the angle to move by the next sample, ``dt`` after the step
        that made ``state``: the observer (eq 15) advanced with the voltage it applied and no
        measurement (L = 0), through the HRNN, minus its angle now. The safety filter judges
        the next sample against the angle the controller used plus this
        (``controller.runtime.safety``: a sample the thermal state cannot explain)."""
        thermal = self.thermal
        if self.options.estimate_thermal:
            est = state.estimate
            thermal = replace(thermal, h_per_s=thermal.h_per_s * est.h_scale,
                              gamma_k_per_s_v2=thermal.gamma_k_per_s_v2 * est.gamma_scale)
        obs = observer_step(self.model, self.tables, thermal, 0.0, state.observer,
                            state.volts_prev, 0.0, dt)
        norm = self.model.norm
        return float(norm.norm_to_angle(obs.angle_norm)
                     - norm.norm_to_angle(state.observer.angle_norm))

    def step(
        self, state: IismcState, measurement: float, reference: float, dt: float
    ) -> tuple[IismcState, StepResult[IismcDiagnostics]]:
        model, tab, opts = self.model, self.tables, self.options
        est = state.estimate
        thermal: ThermalModel | TwoNodeThermal = self.model_thermal
        if opts.estimate_thermal and isinstance(thermal, ThermalModel):
            thermal = replace(thermal, h_per_s=thermal.h_per_s * est.h_scale,
                              gamma_k_per_s_v2=thermal.gamma_k_per_s_v2 * est.gamma_scale)
        obs = observer_step(
            model,
            tab,
            thermal,
            self.gain_l,
            state.observer,
            state.volts_prev,
            measurement,
            dt,
        )
        if opts.estimate_thermal and isinstance(thermal, ThermalModel):
            theta_m = float(model.norm.angle_to_norm(measurement))
            span, t_min = model.norm.temp_span_c, model.norm.temp_min_c
            _, slope = hrnn_inverse.output_and_slope(
                tab, hrnn_inverse.amplitudes(tab, state.observer.f), (obs.temp_c - t_min) / span)
            steepest = self._steepest_slope_norm  # type: ignore[attr-defined]
            est = estimate_step(opts, est, self.thermal.h_per_s, self.thermal.gamma_k_per_s_v2,
                                obs.temp_c, thermal.t_inf_c, state.volts_prev,
                                self.gain_l * (theta_m - obs.angle_norm),
                                slope / steepest if steepest > 0.0 else 0.0, dt,
                                self.gain_l * slope / span)
        soft, ref_deg = soft_start_step(opts, state.soft_start, reference, measurement, dt)
        corr = ref_correction_step(opts, state.ref_correction, ref_deg, measurement,
                                   state.volts_prev, self.v_max_volts, dt)
        ref_deg += corr.correction_deg
        ref_norm = float(model.norm.angle_to_norm(ref_deg))
        tr_norm, probes = hrnn_inverse.inverse_temp_norm(
            tab, state.f_inverse, ref_norm, self.inverse_tol_norm
        )
        f_inv = hrnn_inverse.activation_step(tab, state.f_inverse, tr_norm)
        temp_ref_c = reachable_temp_ref(
            thermal,
            state.smc.temp_ref_prev_c,
            obs.temp_c,
            float(model.norm.norm_to_temp(tr_norm)),
            dt,
            self.v_max_volts,
            self.tr_slew_fraction,
            obs.sleeve_c,
        )
        temp_ref_c = soft_start_temp_ref(opts, soft, temp_ref_c, state.smc.temp_ref_prev_c,
                                         obs.temp_c, dt)
        integrate = (state.integrate or abs(obs.temp_c - temp_ref_c) <= INTEGRAL_BAND_K
                     or state.held_s + dt >= INTEGRAL_HOLD_MAX_S)
        gains = self.gains if integrate else replace(self.gains, lambda_i=0.0)
        smc_state, out = smc_step(
            gains, thermal, state.smc, obs.temp_c, temp_ref_c, dt, self.v_max_volts,
            opts.sw_filter_tau_s, obs.sleeve_c,
        )
        if not integrate:
            smc_state = replace(smc_state, integral_k_s=0.0)
        diag = IismcDiagnostics(
            temp_obs_c=obs.temp_c,
            temp_ref_c=temp_ref_c,
            angle_obs_deg=float(model.norm.norm_to_angle(obs.angle_norm)),
            angle_inv_deg=float(model.norm.norm_to_angle(hrnn.output(model, f_inv))),
            u_eq=out.u_eq,
            u_sw=out.u_sw,
            s=out.s,
            u=out.u,
            tr_dot_k_per_s=out.tr_dot_k_per_s,
            inverse_probes=float(probes),
            ref_used_deg=ref_deg,
            ref_correction_deg=corr.correction_deg,
            h_scale=est.h_scale,
            gamma_scale=est.gamma_scale,
        )
        result = StepResult(out.volts, diag, temp_obs_c=obs.temp_c, temp_ref_c=temp_ref_c)
        held_s = 0.0 if integrate else state.held_s + dt
        return (IismcState(obs, f_inv, smc_state, out.volts, integrate, corr, est, soft, held_s),
                result)


@dataclass(frozen=True)
class Pi:
    """The PI baseline on the angle error."""

    gains: PiGains = field(default_factory=PiGains)
    v_max_volts: float = 4.0
    name: str = "pi"

    def initial_state(self) -> PiState:
        return PiState()

    def warm_state(self, measured_deg: float, previous: PiState | None = None,
                   idle_s: float = math.inf) -> PiState:
        """Integral at zero (the proportional part acts on the ramped-in reference)."""
        return PiState()

    def step(
        self, state: PiState, measurement: float, reference: float, dt: float
    ) -> tuple[PiState, StepResult[PiDiagnostics]]:
        new, out = pi_step(self.gains, state, measurement, reference, dt, self.v_max_volts)
        return new, StepResult(out.volts, PiDiagnostics(out.error_rad, out.p_volts, out.i_volts))
