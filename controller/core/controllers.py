"""One ``Controller`` interface for the IISMC and the PI baseline (architecture.md).

    Controller.step(state, measurement, reference, dt) -> (state, command, diagnostics)

``measurement`` is the measured bending angle θm (degrees), ``reference`` the reference angle θr
(degrees), ``command`` the tendon voltage (volts, within [0, v_max]). States are immutable; a
step never touches a device or a clock, so the daemon, lockstep simulation, replay and
benchmarks drive both controllers the same way.

IISMC per step (paper Figure 4):
1. observer (eq 15) with the voltage applied over the last period and θm → To;
2. inverse HRNN by bisection on its own states (section 2.6): θr → Tr, then Tr limited to the
   rates eq (14) can reach from To (project decision, ``smc.reachable_temp_ref``);
3. sliding mode law (eq 10) on (To, Tr) → u = V² → V.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from controller.core import defaults, hrnn, hrnn_inverse
from controller.core.hrnn import FloatArray, HrnnModel
from controller.core.observer import ObserverState, initial_observer, observer_step
from controller.core.pi import PiGains, PiState, pi_step
from controller.core.smc import SmcGains, SmcState, reachable_temp_ref, smc_step
from controller.core.thermal import ThermalModel


class Controller(Protocol):
    name: str

    def initial_state(self) -> Any: ...

    def step(
        self, state: Any, measurement: float, reference: float, dt: float
    ) -> tuple[Any, float, dict[str, float]]: ...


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
    ) -> tuple[IismcState, float, dict[str, float]]:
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
        diag = {
            "temp_obs_c": obs.temp_c,
            "temp_ref_c": temp_ref_c,
            "angle_obs_deg": float(model.norm.norm_to_angle(obs.angle_norm)),
            "angle_inv_deg": float(model.norm.norm_to_angle(hrnn.output(model, f_inv))),
            "u_eq": out.u_eq,
            "u_sw": out.u_sw,
            "s": out.s,
            "u": out.u,
            "tr_dot_k_per_s": out.tr_dot_k_per_s,
            "inverse_probes": float(probes),
        }
        return IismcState(obs, f_inv, smc_state, out.volts), out.volts, diag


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
    ) -> tuple[PiState, float, dict[str, float]]:
        new, out = pi_step(self.gains, state, measurement, reference, dt, self.v_max_volts)
        return (
            new,
            out.volts,
            {"error_rad": out.error_rad, "p_volts": out.p_volts, "i_volts": out.i_volts},
        )
