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

A controller is one module plus one entry in ``controller.core.registry`` (kind → factory,
config section, diagnostics type).

IISMC per step (paper Figure 4):
1. observer (eq 15) with the voltage applied over the last period and θm → To;
2. inverse HRNN by bisection on its own states (section 2.6): θr → Tr, then Tr limited to the
   rates eq (14) can reach from To (project decision, ``smc.reachable_temp_ref``);
3. sliding mode law (eq 10) on (To, Tr) → u = V² → V.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

from controller.core import defaults, hrnn, hrnn_inverse
from controller.core.hrnn import FloatArray, HrnnModel
from controller.core.observer import ObserverState, initial_observer, observer_step
from controller.core.pi import PiGains, PiState, pi_step
from controller.core.smc import SmcGains, SmcState, reachable_temp_ref, smc_step
from controller.core.thermal import ThermalModel

D = TypeVar("D")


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
    name: str = "iismc"

    def __post_init__(self) -> None:
        object.__setattr__(self, "_tab", hrnn_inverse.tables(self.model))

    @property
    def tables(self) -> hrnn_inverse.InverseTables:
        return self._tab  # type: ignore[attr-defined,no-any-return]

    def initial_state(self) -> IismcState:
        obs = initial_observer(self.model, self.thermal)
        return IismcState(obs, obs.f.copy(), SmcState())

    def step(
        self, state: IismcState, measurement: float, reference: float, dt: float
    ) -> tuple[IismcState, StepResult[IismcDiagnostics]]:
        model, tab = self.model, self.tables
        obs = observer_step(
            model,
            tab,
            self.thermal,
            self.gain_l,
            state.observer,
            state.volts_prev,
            measurement,
            dt,
        )
        ref_norm = float(model.norm.angle_to_norm(reference))
        tr_norm, probes = hrnn_inverse.inverse_temp_norm(
            tab, state.f_inverse, ref_norm, self.inverse_tol_norm
        )
        f_inv = hrnn_inverse.activation_step(tab, state.f_inverse, tr_norm)
        temp_ref_c = reachable_temp_ref(
            self.thermal,
            state.smc.temp_ref_prev_c,
            obs.temp_c,
            float(model.norm.norm_to_temp(tr_norm)),
            dt,
            self.v_max_volts,
            self.tr_slew_fraction,
        )
        smc_state, out = smc_step(
            self.gains, self.thermal, state.smc, obs.temp_c, temp_ref_c, dt, self.v_max_volts
        )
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
        )
        result = StepResult(out.volts, diag, temp_obs_c=obs.temp_c, temp_ref_c=temp_ref_c)
        return IismcState(obs, f_inv, smc_state, out.volts), result


@dataclass(frozen=True)
class Pi:
    """The PI baseline on the angle error."""

    gains: PiGains = field(default_factory=PiGains)
    v_max_volts: float = 4.0
    name: str = "pi"

    def initial_state(self) -> PiState:
        return PiState()

    def step(
        self, state: PiState, measurement: float, reference: float, dt: float
    ) -> tuple[PiState, StepResult[PiDiagnostics]]:
        new, out = pi_step(self.gains, state, measurement, reference, dt, self.v_max_volts)
        return new, StepResult(out.volts, PiDiagnostics(out.error_rad, out.p_volts, out.i_volts))
