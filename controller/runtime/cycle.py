"""The one control cycle: tracker sample in → duty out + a record of everything logged.

Every run goes through :func:`cycle`: the real-time daemon (``controller.runtime.daemon``), the
lockstep runner (``controller.runtime.lockstep``: ``smactl reproduce``, ``demo``,
``identify --sim``, the fixtures), replay (``controller.runtime.replay``) and the identification
runs through the daemon. They differ only in their clock and their devices.

Per cycle, in order (the daemon's loop as it has always been):

1. geometry: the tracker sample → constant-curvature bending angle
   (``controller.core.geometry.bending_angle``; replay passes the logged angle instead);
2. the safety filter (``safety.filter_measurement``: a sample further from the last accepted
   one than the beam can move, or one the controller's model cannot explain, is rejected; a
   bad sample is held for a few cycles). The model's part: before the filter the controller
   (if it has a model: ``predicted_change_deg``, the IISMC) says how far the angle should
   have moved since its last step (:func:`predicted_change_deg`);
3. the controller's step, only when ``safety.should_run`` (armed, usable angle), on the
   *commanded* reference: the reference ramped in after arming (below);
4. the safety supervisor (``safety.supervise``) with the step's observed temperature, the
   cycle's dt and the MCU link state / MCU fault of the previous write; arming (the first arm
   and every re-arm, ``Verdict.reinit``) restarts the controller warm from the measured angle
   (:func:`restart_state`: the controller's state when it last ran and the time since, the
   output zero meanwhile) and starts the ramp;
5. the duty ``V²/Vs²`` of the allowed volts (``controller.core.pwm.volts_to_duty``).

Soft start. After arming at the measured angle θa the controller does not get the reference
θr(t) at once but ``θa + (θr(t) − θa)·τ`` with τ rising linearly from 0 to 1 over
``safety.rearm_ramp_s`` of armed cycles (0: no ramp): the step into the first cycle is zero,
and θr is followed exactly once the ramp is done. ``CycleRecord.reference_deg`` stays the
schedule's reference (what replay feeds back); ``CycleRecord.command_deg`` is the ramped one.
The link's arm policy: before each MCU write the caller's :class:`Arming` takes the
supervisor's decision (``link_may_arm(state)``, once per cycle) and calls the port's
``activate()`` or ``deactivate()`` when it changes (the first cycle counts as a change).

The MCU write is I/O and stays outside: the caller sends ``record.duty`` to its MCU port, then
:func:`after_write` folds the reply (``McuFeedback``: link state, MCU fault, freshness) into the
state, so that the next cycle's supervisor sees it, exactly as the daemon did.

Two channels. A controller with ``channels = 2`` (an antagonistic pair,
``controller.core.antagonistic``) returns a voltage per tendon (A, B). The supervisor judges the
pair as one output: it sees the larger of the two requests (non-finite if either is) and the
hotter tendon's observed temperature, so a fault in either zeroes both; armed, each is clamped
to [0, v_max_volts] and then the co-contraction limit applies (``safety.limit_pair``: never
both above ``safety.cocontraction_max_volts``). The record's ``volts``/``duty`` are channel A's
(the single tendon's channel), ``volts_b``/``duty_b`` channel B's (NaN for one tendon); the
caller writes both in one frame (``McuLink.command_pair``).

Start gate (``CycleConfig.start_within_deg``, from ``reference.start_within_deg``; 0, off, by
default): the reference holds its t = 0 value until the controller first runs on an angle
within that tolerance of it, then its schedule starts (:func:`reference_time`; an event says
when). A cold beam cannot bend before its tendon reaches the transformation (about 1.5 s at
4 V from 20 °C on the shipped plant), so without the gate a run's first half-period is scored
against a trajectory that left without it.

``dt`` is the caller's: the daemon and lockstep give the loop period (times the slots elapsed
after an overrun), replay gives the logged ``dt_s``. ``t_s`` is the cycle's time on the loop's
schedule; the reference is evaluated at it unless the caller passes ``reference_deg`` (replay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from smactl.controller.core.controllers import Controller, StepResult
from smactl.controller.core.geometry import AngleResult, BeamConvention, bending_angle, invalid
from smactl.controller.core.pwm import volts_to_duty
from smactl.controller.core.references import Reference
from smactl.controller.runtime import safety
from smactl.drivers.mcu.status import LinkState, McuFault, McuStatus
from smactl.drivers.tracker.base import TrackerSample


def sample_angle(sample: TrackerSample, convention: BeamConvention) -> AngleResult:
    """The bending angle of a tracker sample (invalid, naming why, when it gives none)."""
    if not sample.valid or sample.base is None or sample.tip is None:
        return invalid(sample.detail or "tracker sample invalid")
    return bending_angle(sample.base.position_m, sample.base.rotation, sample.tip.position_m,
                         sample.tip.rotation, convention)


@dataclass(frozen=True)
class CycleConfig:
    controller: Controller
    safety: safety.SafetyConfig
    convention: BeamConvention
    supply_volts: float
    reference: Reference | None = None  # None: every CycleInputs carries reference_deg
    # > 0: the reference's clock waits until the beam is at its start (reference_time below)
    start_within_deg: float = 0.0


@dataclass(frozen=True)
class McuFeedback:
    """What the supervisor needs from the last MCU write."""

    link_state: LinkState = LinkState.OK  # the port's state after the write
    fault: McuFault = McuFault.NONE  # the MCU's fault in its reply
    fresh: bool = True  # the reply was to this write


@dataclass(frozen=True)
class CycleState:
    controller: Any
    safety: safety.SafetyState = field(default_factory=safety.SafetyState)
    link_state: LinkState = LinkState.OK
    mcu_fault: McuFault = McuFault.NONE
    cycle: int = 0  # index of the next cycle
    finished: bool = False  # an open-loop profile has played out
    ramp_from_deg: float = math.nan  # the angle the reference ramps in from (NaN: no ramp)
    ramp_elapsed_s: float = 0.0  # armed time since the ramp started
    idle_s: float = math.inf  # time since the controller last ran (inf: never)
    ref_start_s: float = math.nan  # the cycle time the reference's clock started (start gate)


def channels(controller: Controller) -> int:
    """PWM channels a controller drives: its ``channels`` (2: a tendon pair), else 1."""
    return int(getattr(controller, "channels", 1))


def initial_state(cfg: CycleConfig, link_state: LinkState = LinkState.OK) -> CycleState:
    return CycleState(cfg.controller.initial_state(), link_state=link_state)


def link_may_arm(state: CycleState) -> bool:
    """May the link arm the MCU at this cycle's write (``safety.link_may_arm``)?"""
    return safety.link_may_arm(state.safety)


class Activatable(Protocol):
    def activate(self) -> None: ...

    def deactivate(self) -> None: ...


@dataclass
class Arming:
    """The supervisor's arming decision carried to an MCU port as lifecycle transitions:
    ``apply`` before each write computes ``link_may_arm`` once and calls ``activate()`` /
    ``deactivate()`` only when it differs from the last one applied (None: none yet)."""

    applied: bool | None = None

    def apply(self, state: CycleState, port: Activatable) -> bool:
        may_arm = link_may_arm(state)
        if may_arm != self.applied:
            if may_arm:
                port.activate()
            else:
                port.deactivate()
            self.applied = may_arm
        return may_arm


def restart_state(controller: Controller, measured_deg: float, previous: Any = None,
                  idle_s: float = math.inf) -> Any:
    """The controller's state for arming at ``measured_deg`` (``previous``: its state when it
    last ran, ``idle_s`` ago): its ``warm_state`` if it has one (``controller.core.controllers``),
    else ``initial_state()``."""
    warm = getattr(controller, "warm_state", None)
    if warm is None:
        return controller.initial_state()
    return warm(measured_deg, previous, idle_s)


def predicted_change_deg(controller: Controller, state: CycleState, dt_s: float) -> float:
    """How far the controller's model expects the angle to move by this cycle's sample, or NaN
    (no model check): only a controller with ``predicted_change_deg`` (the IISMC's observer,
    the pair IISMC's two; not the PI, the PI pair or open loop), and only when it ran on the
    previous cycle (its state then describes the beam up to now, on the angle it was given)."""
    predict = getattr(controller, "predicted_change_deg", None)
    if predict is None or state.idle_s != 0.0 or state.finished:
        return math.nan
    value = float(predict(state.controller, dt_s))
    return value if math.isfinite(value) else math.nan


def reference_time(cfg: CycleConfig, state: CycleState, t_s: float, ran: bool,
                   measured_deg: float) -> tuple[float, float]:
    """(time on the reference's schedule, the clock's start) for a cycle at ``t_s``.

    Without a start gate (``start_within_deg`` 0) the schedule is the loop's time. With one, the
    reference holds its value at 0 until the first cycle the controller runs on an angle
    within ``start_within_deg`` of it — a cold beam heats to the trajectory's start before the
    trajectory runs — and then its clock runs from that cycle on, through faults and re-arms."""
    if cfg.start_within_deg <= 0.0:
        return t_s, state.ref_start_s
    if math.isfinite(state.ref_start_s):
        return t_s - state.ref_start_s, state.ref_start_s
    assert cfg.reference is not None
    if ran and abs(measured_deg - cfg.reference.angle_deg(0.0)) <= cfg.start_within_deg:
        return 0.0, t_s
    return 0.0, math.nan


def commanded_deg(ramp_s: float, state: CycleState, reference_deg: float,
                  dt_s: float) -> tuple[float, float]:
    """(reference for the controller, new ramp elapsed) for a cycle that steps it."""
    if ramp_s <= 0.0 or not math.isfinite(state.ramp_from_deg):
        return reference_deg, state.ramp_elapsed_s
    elapsed = state.ramp_elapsed_s + dt_s
    tau = min(elapsed / ramp_s, 1.0)
    return state.ramp_from_deg + (reference_deg - state.ramp_from_deg) * tau, elapsed


@dataclass(frozen=True)
class CycleInputs:
    t_s: float
    dt_s: float
    sample: TrackerSample
    angle: AngleResult | None = None  # replay: the logged angle (geometry not recomputed)
    reference_deg: float | None = None  # None: cfg.reference at t_s
    rearm_request: bool = False  # a manual re-arm (SIGUSR1) arrived before this cycle


@dataclass(frozen=True)
class CycleRecord:
    """Everything logged for one cycle (the MCU's reply and the timing are the caller's)."""

    cycle: int
    t_s: float
    dt_s: float
    sample: TrackerSample
    angle: AngleResult
    reference_deg: float  # the schedule's
    used_deg: float  # what the controller got; NaN when it did not run
    held: bool  # the safety filter held the last good angle
    ran: bool  # the controller was stepped
    step: StepResult[Any] | Any  # its result (a PairStepResult for a pair; None: not run)
    requested_volts: float  # the controller's output (0 when it did not run)
    volts: float  # allowed by the supervisor
    duty: float  # V²/Vs² of volts, 0..1
    mode: safety.Mode
    reinit: bool  # the controller was restarted (re-arm)
    events: tuple[safety.Event, ...]
    controller: str
    rearm_request: bool = False
    command_deg: float = math.nan  # the reference the controller got (ramped in after arming)
    predicted_deg: float = math.nan  # the model's angle for this sample (NaN: no model check)
    # channel B of a tendon pair (NaN with one tendon): the controller's, allowed, V²/Vs²
    requested_volts_b: float = math.nan
    volts_b: float = math.nan
    duty_b: float = math.nan

    @property
    def pair(self) -> bool:
        return math.isfinite(self.duty_b)

    def _temp(self, name: str, i: int) -> float:
        t = None if self.step is None else getattr(self.step, name)
        if isinstance(t, tuple):
            t = t[i]
        elif i:
            t = None
        return math.nan if t is None else float(t)

    @property
    def temp_obs_c(self) -> float:
        """The observed temperature (tendon A's of a pair), NaN if none."""
        return self._temp("temp_obs_c", 0)

    @property
    def temp_ref_c(self) -> float:
        return self._temp("temp_ref_c", 0)

    @property
    def temp_obs_b_c(self) -> float:
        """Tendon B's observed temperature (NaN with one tendon)."""
        return self._temp("temp_obs_c", 1)

    @property
    def temp_ref_b_c(self) -> float:
        return self._temp("temp_ref_c", 1)


def cycle(cfg: CycleConfig, state: CycleState,
          inputs: CycleInputs) -> tuple[CycleState, CycleRecord]:
    """One cycle (module docstring). Pure except for what the controller's step does (none of
    ours touches anything)."""
    s_state = state.safety
    if inputs.rearm_request:
        s_state = safety.request_rearm(s_state)
    angle = inputs.angle if inputs.angle is not None else sample_angle(inputs.sample,
                                                                       cfg.convention)
    change = predicted_change_deg(cfg.controller, state, inputs.dt_s)
    s_state, meas, ev_meas = safety.filter_measurement(
        cfg.safety, s_state, angle.angle_deg, angle.valid, angle.detail, inputs.dt_s,
        change)
    ran = safety.should_run(s_state, meas)
    ref_start = state.ref_start_s
    if inputs.reference_deg is not None:
        ref_deg = inputs.reference_deg
    else:
        assert cfg.reference is not None, "CycleConfig.reference or CycleInputs.reference_deg"
        ref_t, ref_start = reference_time(cfg, state, inputs.t_s, ran, meas.angle_deg)
        ref_deg = cfg.reference.angle_deg(ref_t)
        if math.isfinite(ref_start) and not math.isfinite(state.ref_start_s):
            ev_meas = (*ev_meas, safety.Event(
                "info", "reference_start", f"the beam is at the reference's start "
                f"({ref_deg:.2f} deg within {cfg.start_within_deg:g} deg): its clock starts"))
    cstate, finished = state.controller, state.finished
    ramp_from, ramp_elapsed = state.ramp_from_deg, state.ramp_elapsed_s
    idle_s = state.idle_s + inputs.dt_s
    step: Any = None
    cmd_deg = math.nan
    pair = channels(cfg.controller) == 2
    req_b = 0.0 if pair else math.nan
    if ran:
        cmd_deg, ramp_elapsed = commanded_deg(cfg.safety.rearm_ramp_s, state, ref_deg,
                                              inputs.dt_s)
        cstate, step = cfg.controller.step(cstate, meas.angle_deg, cmd_deg, inputs.dt_s)
        finished = bool(getattr(step, "finished", False))
        if pair:
            (req_volts, req_b), temp_obs = step.volts, _hottest(step.temp_obs_c)
        else:
            req_volts, temp_obs = step.volts, step.temp_obs_c
        idle_s = 0.0
    else:
        req_volts, temp_obs = 0.0, None
    judged = _larger(req_volts, req_b) if pair else req_volts
    s_state, verdict = safety.supervise(
        cfg.safety, s_state, judged, safety.Inputs(temp_obs, state.link_state,
                                                   state.mcu_fault, inputs.dt_s))
    volts_a, volts_b, ev_pair = verdict.volts, math.nan, ()
    if pair:
        live = verdict.mode is safety.Mode.ARMED and not verdict.reinit and ran
        volts_a, volts_b = ((safety.clamp_volts(cfg.safety, req_volts),
                             safety.clamp_volts(cfg.safety, req_b)) if live else (0.0, 0.0))
        s_state, volts_a, volts_b, ev_pair = safety.limit_pair(cfg.safety, s_state, volts_a,
                                                               volts_b)
    if verdict.reinit:
        # arming: warm from the measured angle (accepted this cycle: the supervisor's rule)
        cstate, finished = restart_state(cfg.controller, meas.angle_deg, state.controller,
                                         idle_s), False
        ramp_from, ramp_elapsed = meas.angle_deg, 0.0
    duty = volts_to_duty(volts_a, cfg.supply_volts)
    record = CycleRecord(
        cycle=state.cycle, t_s=inputs.t_s, dt_s=inputs.dt_s, sample=inputs.sample, angle=angle,
        reference_deg=ref_deg, used_deg=meas.angle_deg if ran else math.nan,
        held=not meas.fresh, ran=ran, step=step, requested_volts=req_volts,
        volts=volts_a, duty=duty, mode=verdict.mode, reinit=verdict.reinit,
        events=ev_meas + verdict.events + ev_pair, controller=cfg.controller.name,
        rearm_request=inputs.rearm_request, command_deg=cmd_deg,
        predicted_deg=meas.predicted_deg, requested_volts_b=req_b, volts_b=volts_b,
        duty_b=volts_to_duty(volts_b, cfg.supply_volts) if pair else math.nan)
    new = replace(state, controller=cstate, safety=s_state, cycle=state.cycle + 1,
                  finished=finished, ramp_from_deg=ramp_from, ramp_elapsed_s=ramp_elapsed,
                  idle_s=idle_s, ref_start_s=ref_start)
    return new, record


def _larger(a: float, b: float) -> float:
    """The pair's request as the supervisor judges it: the larger, NaN if either is not
    finite (so a bad output on either tendon faults both)."""
    return max(a, b) if math.isfinite(a) and math.isfinite(b) else math.nan


def _hottest(temps: tuple[float | None, float | None] | None) -> float | None:
    """The hotter tendon's observed temperature (NaN if either is not finite), or None."""
    if temps is None or all(t is None for t in temps):
        return None
    vals = [math.nan if t is None else float(t) for t in temps]
    return max(vals) if all(math.isfinite(v) for v in vals) else math.nan


def after_write(state: CycleState, fb: McuFeedback) -> CycleState:
    """Fold the MCU's reply to this cycle's write into the state (for the next supervisor):
    a fresh reply gives the MCU's fault; while the link is down the fault is unknown (NONE:
    the link cause covers it)."""
    fault = state.mcu_fault
    if fb.fresh:
        fault = fb.fault
    elif fb.link_state is not LinkState.OK:
        fault = McuFault.NONE
    return replace(state, link_state=fb.link_state, mcu_fault=fault)


def feedback(status: McuStatus, link_state: LinkState) -> McuFeedback:
    """McuFeedback of a ``drivers.mcu.status.McuStatus`` and the port's state after the
    write."""
    return McuFeedback(link_state, status.mcu_fault, bool(status.fresh))
