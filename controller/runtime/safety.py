"""The safety supervisor: a pure state machine between the controller and the MCU.

Each cycle the loop calls, in order:

1. `filter_measurement(cfg, state, angle_deg, valid, detail)` before the controller. A bad
   tracker sample (invalid or NaN, outside [angle_min_deg, angle_max_deg], or a jump of more
   than `max_jump_deg` per cycle from the last good angle) is *held*: the controller gets the
   last good angle, for at most `max_stale_cycles` cycles; after that the tracker is a fault.
2. the controller, only if `should_run(state, measurement)` (armed and a usable angle);
3. `supervise(cfg, state, volts, inputs)` after it: the allowed volts (zero unless armed; the
   controller's volts clamped to [0, v_max_volts]) and the transitions.

Modes: STARTING (until the first clean cycle; no re-arm rule applies), ARMED, FAULT. Fault
causes (each an event with a message): `tracker_invalid`, `tracker_jump`, `angle_limit` (held
too long), `temp_limit` (observed temperature above `temp_obs_max_c`, or not finite),
`controller_output` (non-finite volts), `mcu_link` (link DEGRADED, LOST or CLOSED), `mcu_fault`
(the MCU reports a fault). In FAULT the output is zero and the controller is not stepped. The
supervisor re-arms after `rearm_clear_cycles` consecutive clean cycles (no cause active, a
fresh good tracker sample), at once with `rearm: auto`, after `request_rearm()` (SIGUSR1) with
`rearm: manual`. Re-arming returns `reinit=True`: the loop starts the controller from a fresh
state so its integrators carry no windup from before the fault.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

from controller.config.daemon_config import SafetyConfig


class Mode(enum.Enum):
    STARTING = "starting"
    ARMED = "armed"
    FAULT = "fault"


@dataclass(frozen=True)
class Event:
    level: str  # debug | info | warning | error
    cause: str
    message: str


@dataclass(frozen=True)
class SafetyState:
    mode: Mode = Mode.STARTING
    last_good_deg: float = math.nan
    held_cycles: int = 0  # consecutive bad tracker samples
    tracker_fault: tuple[str, str] | None = None  # (cause, message) once held too long
    sample_good: bool = False  # this cycle's tracker sample was good
    causes: frozenset[str] = frozenset()  # causes active in the last supervise()
    clean_cycles: int = 0
    rearm_requested: bool = False
    rearm_announced: bool = False
    clamped: bool = False
    faults: int = 0


@dataclass(frozen=True)
class Measurement:
    """What the controller gets: the fresh angle, or the held last good one."""

    angle_deg: float
    fresh: bool
    usable: bool  # a finite angle within the hold limit


@dataclass(frozen=True)
class Inputs:
    """Everything `supervise` judges besides the controller's volts."""

    temp_obs_c: float | None = None  # None: no observer (PI, or the controller did not run)
    link_state: str = "ok"  # drivers.mcu.link.LinkState value of the last command
    mcu_fault: str = "NONE"  # fault name of the MCU's last fresh status


@dataclass(frozen=True)
class Verdict:
    volts: float  # allowed
    mode: Mode
    reinit: bool  # start the controller from a fresh state before its next step
    events: tuple[Event, ...] = field(default_factory=tuple)


def filter_measurement(
    cfg: SafetyConfig, state: SafetyState, angle_deg: float, valid: bool, detail: str = ""
) -> tuple[SafetyState, Measurement, tuple[Event, ...]]:
    """Accept a good tracker sample or hold the last good angle (module docstring, step 1)."""
    bad: tuple[str, str] | None = None
    if not valid or not math.isfinite(angle_deg):
        bad = ("tracker_invalid", f"tracker sample invalid: {detail or 'no angle'}")
    elif not cfg.angle_min_deg <= angle_deg <= cfg.angle_max_deg:
        bad = ("angle_limit", f"angle {angle_deg:.2f} deg outside "
                              f"[{cfg.angle_min_deg:g}, {cfg.angle_max_deg:g}] deg")
    elif state.mode is Mode.ARMED and math.isfinite(state.last_good_deg):
        # a jump is judged against the last good angle, allowing max_jump per elapsed cycle
        jump = abs(angle_deg - state.last_good_deg)
        allowed = cfg.max_jump_deg * (state.held_cycles + 1)
        if jump > allowed:
            bad = ("tracker_jump", f"angle jumped {jump:.2f} deg in {state.held_cycles + 1} "
                                   f"cycle(s) (limit {cfg.max_jump_deg:g} deg per cycle)")
    events: list[Event] = []
    if bad is None:
        if state.held_cycles > 0:
            events.append(Event("info", "tracker_ok",
                                f"tracker good again after {state.held_cycles} bad sample(s)"))
        new = replace(state, last_good_deg=angle_deg, held_cycles=0, tracker_fault=None,
                      sample_good=True)
        return new, Measurement(angle_deg, fresh=True, usable=True), tuple(events)
    held = state.held_cycles + 1
    if held == 1:
        events.append(Event("warning", "tracker_hold",
                            f"{bad[1]}; holding {state.last_good_deg:.2f} deg for at most "
                            f"{cfg.max_stale_cycles} cycle(s)"))
    fault = bad if held > cfg.max_stale_cycles else None
    usable = fault is None and math.isfinite(state.last_good_deg)
    new = replace(state, held_cycles=held, tracker_fault=fault, sample_good=False)
    return new, Measurement(state.last_good_deg, fresh=False, usable=usable), tuple(events)


def should_run(state: SafetyState, measurement: Measurement) -> bool:
    """Step the controller this cycle? Only when armed with a usable angle."""
    return state.mode is Mode.ARMED and measurement.usable


def request_rearm(state: SafetyState) -> SafetyState:
    """A manual re-arm request (SIGUSR1); honoured once the causes have cleared."""
    return replace(state, rearm_requested=True)


def active_causes(
    cfg: SafetyConfig, state: SafetyState, volts: float, inputs: Inputs
) -> dict[str, str]:
    """Cause -> message for every fault condition present this cycle."""
    causes: dict[str, str] = {}
    if state.tracker_fault is not None:
        cause, msg = state.tracker_fault
        causes[cause] = f"{msg} for more than {cfg.max_stale_cycles} cycle(s)"
    t = inputs.temp_obs_c
    if t is not None and not (math.isfinite(t) and t <= cfg.temp_obs_max_c):
        causes["temp_limit"] = (f"observed temperature {t:.1f} C above the limit "
                                f"{cfg.temp_obs_max_c:g} C" if math.isfinite(t)
                                else "observed temperature is not finite")
    if not math.isfinite(volts):
        causes["controller_output"] = f"controller output {volts!r} V is not finite"
    if inputs.link_state != "ok":
        causes["mcu_link"] = f"MCU link {inputs.link_state}"
    if inputs.mcu_fault not in ("NONE", ""):
        causes["mcu_fault"] = f"MCU reports fault {inputs.mcu_fault}"
    return causes


def supervise(
    cfg: SafetyConfig, state: SafetyState, volts: float, inputs: Inputs
) -> tuple[SafetyState, Verdict]:
    """Judge this cycle (module docstring, step 3): allowed volts, transitions, events."""
    causes = active_causes(cfg, state, volts, inputs)
    names = frozenset(causes)
    clean = not causes and state.sample_good
    events: list[Event] = []

    if state.mode is Mode.STARTING:
        if clean:
            events.append(Event("info", "armed", "all inputs good: controller armed"))
            new = replace(state, mode=Mode.ARMED, causes=names, clean_cycles=0)
            return new, Verdict(0.0, Mode.ARMED, True, tuple(events))
        return replace(state, causes=names), Verdict(0.0, Mode.STARTING, False)

    if state.mode is Mode.ARMED:
        if causes:
            for cause, msg in causes.items():
                events.append(Event("error", cause, f"zero duty: {msg}"))
            new = replace(state, mode=Mode.FAULT, causes=names, clean_cycles=0,
                          rearm_requested=False, rearm_announced=False, clamped=False,
                          faults=state.faults + 1)
            return new, Verdict(0.0, Mode.FAULT, False, tuple(events))
        allowed = min(max(volts, 0.0), cfg.v_max_volts)
        clamped = allowed != volts
        if clamped and not state.clamped:
            events.append(Event("warning", "volts_limit",
                                f"controller asked {volts:.3f} V: clamped to {allowed:.3f} V "
                                f"(safety.v_max_volts {cfg.v_max_volts:g})"))
        elif state.clamped and not clamped:
            events.append(Event("info", "volts_limit", "controller output within limits again"))
        new = replace(state, causes=names, clamped=clamped)
        return new, Verdict(allowed, Mode.ARMED, False, tuple(events))

    # FAULT: report causes appearing and clearing, count clean cycles, re-arm by the rule
    for cause in sorted(names - state.causes):
        events.append(Event("warning", cause, f"also: {causes[cause]}"))
    for cause in sorted(state.causes - names):
        events.append(Event("info", cause, f"cleared: {cause}"))
    clean_cycles = state.clean_cycles + 1 if clean else 0
    requested = state.rearm_requested
    if clean_cycles >= cfg.rearm_clear_cycles:
        if cfg.rearm == "auto" or requested:
            how = "automatically" if cfg.rearm == "auto" else "on request"
            events.append(Event("info", "rearm",
                                f"re-armed {how} after {clean_cycles} clean cycles; "
                                f"controller restarted from a fresh state"))
            new = replace(state, mode=Mode.ARMED, causes=names, clean_cycles=0,
                          rearm_requested=False, rearm_announced=False)
            return new, Verdict(0.0, Mode.ARMED, True, tuple(events))
        if not state.rearm_announced:
            events.append(Event("info", "rearm_ready",
                                "causes cleared: waiting for a manual re-arm (SIGUSR1)"))
        new = replace(state, causes=names, clean_cycles=clean_cycles, rearm_announced=True)
        return new, Verdict(0.0, Mode.FAULT, False, tuple(events))
    if not clean:
        requested = False if cfg.rearm == "manual" and causes else requested
    new = replace(state, causes=names, clean_cycles=clean_cycles, rearm_requested=requested)
    return new, Verdict(0.0, Mode.FAULT, False, tuple(events))
