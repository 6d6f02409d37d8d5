"""Controllers of the antagonistic tendon pair (issue 16, item 3): an antagonistic IISMC and a
PI pair, both pure, both with two voltages out.

    PairController.step(state, measurement, reference, dt) -> (state, PairStepResult)

The angle θ is positive towards tendon A, negative towards B (``sim.plant.pair``). Each tendon
has its own HRNN (``model_a``, ``model_b``), trained on the pair with the other tendon at its
bias: tendon X's model maps X's temperature to the bend *towards X* (θ for A, −θ for B), a
non-negative angle (``sim.plant.hrnn_data.pair_datasets``; docs/control.md, "The antagonistic
pair").

**Antagonistic IISMC** (:class:`PairIismc`), per step:

1. *Observers* (eq 15), one per tendon, on that tendon's own applied voltage and thermal model
   (eq 13, or the two-node tendon + sleeve model of ``controller.core.thermal``, which then
   also gives that tendon's u_eq, reachable Tr and bias voltage, as for one tendon).
   The measured angle enters tendon X's observer as ``max(0, s_X θm)`` (its bend), and only
   while the other tendon's observed HRNN angle is below ``OTHER_QUIET_DEG`` (its model was
   trained with the other at its bias: when the other pulls, the angle is not X's to explain);
   otherwise X's observer runs on eq 14 alone (L = 0).
2. *Which tendon is active*: A for θr ≥ 0, B for θr < 0. The active tendon's temperature
   reference is its inverse HRNN of |θr| (section 2.6), never below the bias temperature, kept
   reachable (``smc.reachable_temp_ref``); the idle tendon's reference is the bias temperature
   ``bias_temp_c`` (the co-contraction bias: just below the transformation, so it responds at
   once; ``t_inf_c`` or lower = no bias).
3. *Sliding mode law* (eq 10) per tendon on its own temperature error. The distribution law:
   while the active tendon's demand u = V² is positive it heats and the idle one holds its bias
   (eq 10 on Tr = bias); when its demand is negative (it must cool faster than 0 V can) it gets
   0 V and the idle one gets its bias hold plus ``assist`` × the unmet demand (pulling the
   beam back; ``assist`` = 0: the idle tendon only holds its bias). The unmet demand is
   measured as eq (9)'s switching term on the active tendon's excess over its *unlimited* Tr
   (the inverse's, before the reachability limit, which by design leaves eq 10 ~0 unmet):
   ``k sat(max(0, To − Tr)/φ)`` V².
4. *Safety*: per-tendon voltage limit ``v_max_volts``; never both above the bias voltage (the
   steady voltage of ``bias_temp_c`` in the idle tendon's thermal model): if both were, the idle
   one is cut to the bias voltage.

**PI pair** (:class:`PairPi`): one PI on the angle error (``controller.core.pi``'s law and
units, the output signed: no clip at 0), positive → A, negative → B, the other at the bias
voltage ``bias_volts``; each output clipped to ``v_max_volts``; conditional anti-windup on
the signed output's limits ±v_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from smactl.controller.core import defaults, hrnn, hrnn_inverse
from smactl.controller.core.hrnn import FloatArray, HrnnModel
from smactl.controller.core.observer import ObserverState, initial_observer, observer_step
from smactl.controller.core.pi import PiGains
from smactl.controller.core.smc import SmcGains, SmcState, reachable_temp_ref, smc_step
from smactl.controller.core.thermal import AnyThermal, ThermalModel, TwoNodeThermal

#: the shipped per-tendon HRNNs of config/plant-pair.yaml's pair (A, B), in the config folder
DEFAULT_MODEL_B = "hrnn-pair-b.json"

#: the other tendon's observed HRNN angle above which it is pulling (its own model then explains
#: part of the angle) and the measurement does not correct this tendon's observer
OTHER_QUIET_DEG = 1.0
#: default bias temperature: just below the shipped pair's transformation with the beam straight
#: (both at 49 °C the tendons carry 2.5 MPa and X = 0.998; at 55 °C, 27 MPa and X = 0.978)
DEFAULT_BIAS_TEMP_C = 49.0
SIDES = (1.0, -1.0)  # A, B


def bias_volts(thermal: AnyThermal, bias_temp_c: float, v_max_volts: float = math.inf
               ) -> float:
    """The steady voltage that holds a tendon of model ``thermal`` at ``bias_temp_c``
    (eq 13: √(h (T_bias − T∞) / ĝ); two nodes: √((T_bias − T∞) / the steady rise per V²)), at
    most ``v_max_volts``; 0 V where the bias is at or below T∞."""
    if isinstance(thermal, TwoNodeThermal):
        u = (bias_temp_c - thermal.t_inf_c) / thermal.steady_gain_k_per_v2
    else:
        u = thermal.h_per_s * (bias_temp_c - thermal.t_inf_c) / thermal.g_hat
    return min(math.sqrt(max(u, 0.0)), v_max_volts)


@dataclass(frozen=True)
class PairStepResult:
    """Two voltages (A, B) and the step's diagnostics (a frozen dataclass of floats)."""

    volts_a: float
    volts_b: float
    diagnostics: object
    temp_obs_c: tuple[float, float] | None = None
    temp_ref_c: tuple[float, float] | None = None
    finished: bool = False  # an open-loop profile has played out (the loop may stop)

    @property
    def volts(self) -> tuple[float, float]:
        return self.volts_a, self.volts_b

    @property
    def power_w_per_ohm(self) -> float:
        """Σ V² (divide by the wire's resistance for watts)."""
        return self.volts_a * self.volts_a + self.volts_b * self.volts_b


@dataclass(frozen=True)
class PairIismcDiagnostics:
    temp_obs_a_c: float
    temp_obs_b_c: float
    temp_ref_a_c: float
    temp_ref_b_c: float
    angle_obs_a_deg: float  # A's HRNN angle (bend towards A)
    angle_obs_b_deg: float  # B's (bend towards B)
    active: float  # +1: A, −1: B
    u_active: float  # the active tendon's eq-10 demand, V²
    assist_v2: float  # added to the idle tendon's V², V²
    clamped: float  # 1: the never-both-above-bias clamp acted


@dataclass(frozen=True)
class PairIismcState:
    obs: tuple[ObserverState, ObserverState]
    f_inverse: tuple[FloatArray, FloatArray]
    smc: tuple[SmcState, SmcState]
    volts_prev: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class PairIismc:
    """The antagonistic IISMC (module docstring)."""

    model_a: HrnnModel
    model_b: HrnnModel
    thermal_a: AnyThermal = field(default_factory=ThermalModel)
    thermal_b: AnyThermal = field(default_factory=ThermalModel)
    gains: SmcGains = field(default_factory=SmcGains)
    gain_l: float = defaults.L_OBSERVER
    v_max_volts: float = 4.0
    bias_temp_c: float = DEFAULT_BIAS_TEMP_C
    assist: float = 1.0
    inverse_tol_norm: float = hrnn_inverse.DEFAULT_TOL_NORM
    tr_slew_fraction: float = 1.0
    name: str = "pair-iismc"
    channels: ClassVar[int] = 2  # two voltages out: the runtime drives both PWM channels

    def __post_init__(self) -> None:
        if not self.v_max_volts > 0 or not self.assist >= 0:
            raise ValueError("v_max_volts must be > 0 and assist >= 0")
        object.__setattr__(self, "_tabs", (hrnn_inverse.tables(self.model_a),
                                           hrnn_inverse.tables(self.model_b)))

    @property
    def models(self) -> tuple[HrnnModel, HrnnModel]:
        return self.model_a, self.model_b

    @property
    def thermals(self) -> tuple[AnyThermal, AnyThermal]:
        return self.thermal_a, self.thermal_b

    def bias_volts(self, i: int) -> float:
        """The steady voltage of ``bias_temp_c`` in tendon i's thermal model (0 if no bias)."""
        return bias_volts(self.thermals[i], self.bias_temp_c, self.v_max_volts)

    def initial_state(self) -> PairIismcState:
        obs = tuple(initial_observer(m, t) for m, t in zip(self.models, self.thermals,
                                                            strict=True))
        return PairIismcState((obs[0], obs[1]), (obs[0].f.copy(), obs[1].f.copy()),
                              (SmcState(), SmcState()))

    def warm_state(self, measured_deg: float, previous: PairIismcState | None = None,
                   idle_s: float = math.inf) -> PairIismcState:
        """The state to arm with after the controller last ran ``idle_s`` ago from ``previous``
        (both outputs zero since; the runtime's re-arm, ``controller.runtime.cycle``): each
        tendon's observer cooled at 0 V over ``idle_s`` (eq 14 with V = 0: T∞ + (To − T∞)·
        e^(−h·idle_s); with two nodes both nodes' exact free response), its HRNN states
        stepped down to that
        temperature from where they were (the cooling path the hysteresis took), the inverse
        from the same states, the SMC integrals at zero and no previous voltage. With no
        history (the first arm), the cold tendons of ``initial_state()``. Why: a re-armed pair
        restarted cold believes the idle tendon, held at its bias, is at ambient, and heats it
        at full power into co-contraction until the measurement corrects the observer (which
        it cannot while that tendon is below its transformation: its bend is zero either way).
        ``measured_deg`` is not used: below the transformation the angle says nothing of a
        tendon's temperature, and above it the observer's correction does the rest."""
        cold = self.initial_state()
        if previous is None or not math.isfinite(idle_s):
            return cold
        obs = []
        for i, (m, th) in enumerate(zip(self.models, self.thermals, strict=True)):
            prev = previous.obs[i]
            sleeve_c: float | None = None
            if isinstance(th, TwoNodeThermal):
                before = th.t_inf_c if prev.sleeve_c is None else prev.sleeve_c
                temp_c, sleeve_c = th.free_response(prev.temp_c, before, idle_s)
            else:
                temp_c = th.t_inf_c + (prev.temp_c - th.t_inf_c) * math.exp(-th.h_per_s
                                                                            * idle_s)
            if not math.isfinite(temp_c) or (sleeve_c is not None
                                             and not math.isfinite(sleeve_c)):
                return cold
            f, _ = hrnn.step(m, prev.f, temp_c)
            obs.append(ObserverState(temp_c, f, hrnn.output(m, f), sleeve_c=sleeve_c))
        return PairIismcState((obs[0], obs[1]), (obs[0].f.copy(), obs[1].f.copy()),
                              (SmcState(), SmcState()))

    def predicted_change_deg(self, state: PairIismcState, dt: float) -> float:
        """How far the models expect the pair's angle to move by the next sample, ``dt`` after
        the step that made ``state`` (the safety filter's model check,
        ``controller.runtime.safety``): each tendon's observer advanced with the voltage it
        applied and no measurement (L = 0), its HRNN's change of the bend towards it, A's
        positive and B's negative (θ = θ_A − θ_B while one pulls and the other idles at its
        bias, the condition the models were trained in)."""
        tabs = self._tabs  # type: ignore[attr-defined]
        change = 0.0
        for i, (m, th) in enumerate(zip(self.models, self.thermals, strict=True)):
            before = state.obs[i]
            after = observer_step(m, tabs[i], th, 0.0, before, state.volts_prev[i], 0.0, dt)
            change += SIDES[i] * float(m.norm.norm_to_angle(after.angle_norm)
                                       - m.norm.norm_to_angle(before.angle_norm))
        return change

    def step(self, state: PairIismcState, measurement: float, reference: float, dt: float
             ) -> tuple[PairIismcState, PairStepResult]:
        tabs = self._tabs  # type: ignore[attr-defined]
        models, thermals = self.models, self.thermals
        # 1. observers
        quiet = [float(m.norm.norm_to_angle(o.angle_norm)) < OTHER_QUIET_DEG
                 for m, o in zip(models, state.obs, strict=True)]
        obs = []
        for i in (0, 1):
            gain = self.gain_l if quiet[1 - i] else 0.0
            obs.append(observer_step(models[i], tabs[i], thermals[i], gain, state.obs[i],
                                     state.volts_prev[i], max(0.0, SIDES[i] * measurement), dt))
        # 2. temperature references
        act = 0 if reference >= 0.0 else 1
        f_inv, t_ref = list(state.f_inverse), [self.bias_temp_c, self.bias_temp_c]
        m, tab = models[act], tabs[act]
        tr_norm, _ = hrnn_inverse.inverse_temp_norm(
            tab, state.f_inverse[act], float(m.norm.angle_to_norm(abs(reference))),
            self.inverse_tol_norm)
        f_inv[act] = hrnn_inverse.activation_step(tab, state.f_inverse[act], tr_norm)
        t_ref[act] = float(m.norm.norm_to_temp(tr_norm))
        tr_raw = t_ref[act]  # before the reachability limit: the assist's measure
        idle = 1 - act
        f_inv[idle] = hrnn_inverse.activation_step(
            tabs[idle], state.f_inverse[idle],
            float(models[idle].norm.temp_to_norm(self.bias_temp_c)))
        for i in (0, 1):
            t_ref[i] = reachable_temp_ref(thermals[i], state.smc[i].temp_ref_prev_c,
                                          obs[i].temp_c, t_ref[i], dt, self.v_max_volts,
                                          self.tr_slew_fraction, sleeve_c=obs[i].sleeve_c)
        # 3. eq (10) per tendon, then the distribution law
        smc, outs = [], []
        for i in (0, 1):
            s, o = smc_step(self.gains, thermals[i], state.smc[i], obs[i].temp_c, t_ref[i], dt,
                            self.v_max_volts, sleeve_c=obs[i].sleeve_c)
            smc.append(s)
            outs.append(o)
        u_max = self.v_max_volts * self.v_max_volts
        volts = [0.0, 0.0]
        volts[act] = outs[act].volts
        assist_v2 = 0.0
        if outs[act].u <= 0.0 and self.assist > 0.0:
            # the active tendon's excess over its unlimited Tr, as eq (9)'s switching term
            excess = max(0.0, obs[act].temp_c - tr_raw)
            assist_v2 = self.assist * self.gains.k_switch * min(1.0, excess / self.gains.phi)
        volts[idle] = math.sqrt(min(max(outs[idle].u, 0.0) + assist_v2, u_max))
        # 4. never both above the bias
        clamped = 0.0
        v_bias = [self.bias_volts(0), self.bias_volts(1)]
        if volts[act] > v_bias[act] and volts[idle] > v_bias[idle]:
            volts[idle], clamped = v_bias[idle], 1.0
        diag = PairIismcDiagnostics(
            obs[0].temp_c, obs[1].temp_c, t_ref[0], t_ref[1],
            float(models[0].norm.norm_to_angle(obs[0].angle_norm)),
            float(models[1].norm.norm_to_angle(obs[1].angle_norm)),
            SIDES[act], outs[act].u, assist_v2, clamped)
        new = PairIismcState((obs[0], obs[1]), (f_inv[0], f_inv[1]), (smc[0], smc[1]),
                             (volts[0], volts[1]))
        return new, PairStepResult(volts[0], volts[1], diag, (obs[0].temp_c, obs[1].temp_c),
                                   (t_ref[0], t_ref[1]))


@dataclass(frozen=True)
class PairPiDiagnostics:
    error_rad: float
    p_volts: float
    i_volts: float
    u_volts: float  # the signed PI output: > 0 drives A, < 0 drives B


@dataclass(frozen=True)
class PairPiState:
    integral_rad_s: float = 0.0


@dataclass(frozen=True)
class PairPi:
    """The PI pair baseline (module docstring)."""

    gains: PiGains = field(default_factory=PiGains)
    v_max_volts: float = 4.0
    bias_volts: float = 0.0
    name: str = "pair-pi"
    channels: ClassVar[int] = 2

    def __post_init__(self) -> None:
        if not (self.v_max_volts > 0 and 0.0 <= self.bias_volts <= self.v_max_volts):
            raise ValueError("need v_max_volts > 0 and 0 <= bias_volts <= v_max_volts")

    def initial_state(self) -> PairPiState:
        return PairPiState()

    def step(self, state: PairPiState, measurement: float, reference: float, dt: float
             ) -> tuple[PairPiState, PairStepResult]:
        g, vmax = self.gains, self.v_max_volts
        err = math.radians(reference - measurement)
        integral = state.integral_rad_s + err * dt
        raw = g.kp * err + g.ki * integral
        if g.anti_windup and ((raw > vmax and err > 0.0) or (raw < -vmax and err < 0.0)):
            integral = state.integral_rad_s
            raw = g.kp * err + g.ki * integral
        if raw >= 0.0:
            va, vb = min(raw, vmax), self.bias_volts
        else:
            va, vb = self.bias_volts, min(-raw, vmax)
        diag = PairPiDiagnostics(err, g.kp * err, g.ki * integral, raw)
        return PairPiState(integral), PairStepResult(va, vb, diag)


@dataclass(frozen=True)
class PairIismcConfig:
    """``controller.pair_iismc``: what the antagonistic IISMC adds to the IISMC's settings
    (tendon A's HRNN is ``controller.hrnn_model``; ``smc``, ``observer_l``, ``v_max_volts``,
    ``inverse_tol_norm`` and ``thermal`` are shared by both tendons)."""

    hrnn_model_b: str = field(default=DEFAULT_MODEL_B, metadata={
        "doc": "tendon B's HRNN model file (relative to the config)"})
    bias_temp_c: float = field(default=DEFAULT_BIAS_TEMP_C, metadata={
        "min": -50, "max": 200, "unit": "C",
        "doc": "co-contraction bias temperature of the idle tendon (<= t_inf: none)"})
    assist: float = field(default=1.0, metadata={
        "min": 0, "max": 100, "doc": "x the active tendon's unmet cooling demand given to B"})
    thermal_b: ThermalModel | None = field(default=None, metadata={
        "doc": "tendon B's eq-13 model (null: controller.thermal for both)"})
    thermal_sleeve_b: TwoNodeThermal | None = field(default=None, metadata={
        "doc": "tendon B's two-node model (null: thermal_b's eq 13; with thermal_b null too, "
               "A's model, controller.thermal_sleeve or controller.thermal)"})


@dataclass(frozen=True)
class PairPiConfig:
    """``controller.pair_pi``: the PI pair's gains (the PI's units) and the idle tendon's
    bias voltage."""

    kp: float = field(default=PiGains().kp, metadata={"min": 0, "max": 1e4, "unit": "V/rad"})
    ki: float = field(default=PiGains().ki, metadata={"min": 0, "max": 1e4,
                                                       "unit": "V/(rad s)"})
    anti_windup: bool = True
    bias_volts: float = field(default=0.0, metadata={"min": 0, "max": 48, "unit": "V"})


__all__ = [
    "DEFAULT_BIAS_TEMP_C",
    "DEFAULT_MODEL_B",
    "PairIismc",
    "PairIismcConfig",
    "PairIismcDiagnostics",
    "PairIismcState",
    "PairPi",
    "PairPiConfig",
    "PairPiDiagnostics",
    "PairPiState",
    "PairStepResult",
    "bias_volts",
]
