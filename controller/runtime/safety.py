"""The safety supervisor: a pure state machine between the controller and the MCU.

Each cycle the loop calls, in order:

1. ``filter_measurement(cfg, state, angle_deg, valid, detail, dt_s)`` before the controller
   (the measurement filter, below): the controller gets the accepted angle or the held last
   accepted one;
2. the controller, only if ``should_run(state, measurement)`` (armed and a usable angle);
3. ``supervise(cfg, state, volts, inputs)`` after it: the allowed volts (zero unless armed; the
   controller's volts clamped to [0, v_max_volts]) and the transitions;
4. the MCU write, the port activated (may arm the MCU) or deactivated (never arms, duty 0) as
   ``link_may_arm(state)`` says (``cycle.Arming``: the port's ``activate()`` / ``deactivate()``
   when the decision changes).

**The measurement filter cannot be walked.** A sample is accepted only if it is within the
physically possible distance of the *last accepted* angle:

    |θ − θ_accepted| ≤ noise_deg + min(max_rate_deg_per_s · t_since_accepted, max_jump_deg)

``t_since_accepted`` is the time elapsed since that accepted sample (the cycles' ``dt_s``): the
allowance grows only as fast as the beam could really have moved, never per rejection, and is
capped by ``max_jump_deg``. A rejected sample (``tracker_jump``), an invalid one
(``tracker_invalid``) or one outside [angle_min_deg, angle_max_deg] (``angle_limit``) is *held*
(the controller gets the last accepted angle) for at most ``max_stale_cycles`` consecutive
cycles; one more is a tracker fault with that cause. A real step larger than the allowance
therefore either is tracked within the rate bound (accepted once enough time has elapsed for
the beam to have moved that far, within ``max_stale_cycles``) or faults as ``tracker_jump``.

**The model check** (``tracker_model``), when the controller has a model of the beam (the
IISMC: ``predicted_change_deg``, its observer advanced over the cycle with the voltage it
applied and without the measurement; the pair IISMC: both tendons' observers so, A's bend
minus B's) and ran on the previous cycle. The model's angle for this
sample is the angle the controller used last cycle moved as the model says,
``θ̂ = θ_accepted + Δθ_model``, and the innovation is ``ν = θ − θ̂``. Using the *increment* of the
model, not the observer's own angle θo, removes the observer's steady lag behind θm (it is
0.3° on the h × 0.75 γ × 1.25 plant with L = 2000 and 2° with the tuned L = 73: an absolute
θm − θo would be a bias of the observer, not of the tracker). A sample is rejected if

    |ν| > model_noise_deg + model_rate_deg_per_s · t_since_accepted

(3° one cycle after an accepted sample, 4° after four; the largest |ν| measured over Table 2's
references was 0.6° on the nominal plant, 1.5° on the perturbed plants and 2.3° on the lagged
plant, where the single-node model is wrong), or if the two-sided CUSUM of ν over accepted
samples, ``g⁺ = max(0, g⁺ + ν − k)``, ``g⁻ = max(0, g⁻ − ν − k)`` with
``k = drift_allowance_deg``, exceeds ``drift_limit_deg`` (a bias walking faster than k per
cycle). The largest statistic measured without a fault (k = 0.5°) was 0.1° nominal, 2.4°
perturbed, 3.5° lagged with the paper's IISMC and 11.2° lagged with the tuned one (the HRNN's
minor loop is flat where the beam swings 16° in 0.3 s), so the limit is 13°: no false fault,
but only walks of 4°/cycle or more (the per-sample tolerance) are caught before 5° of bias;
slower ones at 15–30° or not at all (docs/control.md, "The safety filter's model check").
The window check catches slower walks where the model fits: a sample is also rejected when
the innovations of the last ``drift_window_cycles`` accepted samples and its own sum beyond
``drift_window_limit_deg`` (0, off, by default; `smactl commission` sets it from what its
validation run accepted, :func:`window_limit_deg`, and leaves it off where the model does not
fit the beam). ``SafetyState.window_peak_deg`` keeps the largest accepted sum.
The reference θ̂ follows accepted samples only,
and only as far as the thermal model moves it; the CUSUM is not updated by rejected samples, so
a run of rejections ends as a ``tracker_model`` fault. With the PI or open loop (no model), on
the cycle after arming, and with ``model_noise_deg: 0`` the rate bound alone applies.

Every rejection's cause is reported in an event: the first of a run of rejections and each
change of cause within it.

Baselines. At start-up the first valid sample in range is the baseline (the MCU is armed at
zero duty and the beam at rest; a start-up glitch taken as the baseline makes the following
true samples fail the rate bound, which faults as ``tracker_jump`` within
``max_stale_cycles`` and re-baselines as below). After a tracker fault there is nothing to
judge against: a new baseline is accepted only when ``rebaseline_cycles`` consecutive raw
samples agree with each other (each within the allowance of the previous one, over one
cycle's dt), counted from the cycle after the fault. The normal re-arm rule then applies, so
a glitch that the rate bound rejects is never used by the controller unless it lasts longer than
``max_stale_cycles + 1 + rebaseline_cycles + rearm_clear_cycles`` cycles (3 + 1 + 5 + 25 with
the defaults: 0.68 s at 50 Hz), by which time it is indistinguishable from a real move.

**Recovery, as a state machine** (``Mode``)::

    STARTING --all inputs good--> ARMED --any cause--> FAULT
                                    ^                    |  hard causes cleared for
                                    |                    |  rearm_clear_cycles clean cycles,
                                    |                    |  and (rearm: auto, or SIGUSR1 with
                                    |                    v  rearm: manual)
                                    +--MCU armed, ---- REARMING --a hard cause--> FAULT
                                       all clean       (link may ARM the MCU)

Causes: ``tracker_invalid``, ``tracker_jump``, ``tracker_model``, ``angle_limit`` (tracker,
held too long),
``temp_limit`` (observed temperature above ``temp_obs_max_c``, or not finite),
``controller_output`` (non-finite volts), ``loop_stall`` (this cycle came more than
``max_gap_s`` after the previous one: a host stall), ``mcu_link`` (link DEGRADED, LOST or
CLOSED), ``mcu_not_armed`` (the link is up but the MCU is not armed: its command watchdog
expired, it was reset), ``mcu_fault`` (the MCU reports a fault). The last two are
*arm-clearable*: only arming the MCU clears them (ARM clears the MCU's latched fault), so they do
not count against the clean cycles; every other cause is *hard* and must clear by itself first.
In FAULT and REARMING the output is zero and the controller is not stepped. The link may arm the
MCU (``link_may_arm``: the runner activates the port) only in STARTING (the start-up arming),
REARMING and ARMED (where the link never arms on the call that finds the MCU disarmed, and the
next cycle is a FAULT); entering FAULT deactivates the port (it never arms, duty 0): with
``rearm: manual`` it therefore arms only after a SIGUSR1 request, once the hard causes cleared.
A manual request is dropped if a hard cause is active when it arrives (arm-clearable causes do
not drop it). Arming returns ``reinit=True``: the loop restarts the controller warm from the
measured angle and ramps the reference in (``controller.runtime.cycle``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

from smactl.controller.runtime.safety_config import SafetyConfig
from smactl.drivers.mcu.status import LinkState, McuFault

ARM_CLEARABLE = frozenset({"mcu_not_armed", "mcu_fault"})


class Mode(enum.Enum):
    STARTING = "starting"
    ARMED = "armed"
    FAULT = "fault"
    REARMING = "rearming"


@dataclass(frozen=True)
class Event:
    level: str  # debug | info | warning | error
    cause: str
    message: str


@dataclass(frozen=True)
class SafetyState:
    mode: Mode = Mode.STARTING
    last_good_deg: float = math.nan  # the last accepted angle (NaN: no baseline yet)
    since_good_s: float = 0.0  # time since it was accepted
    held_cycles: int = 0  # consecutive samples not accepted
    track: tuple[float, ...] = ()  # the latest mutually consistent raw samples (re-baselining)
    drift_pos_deg: float = 0.0  # CUSUM of the model innovation, upwards (model check)
    drift_neg_deg: float = 0.0  # and downwards
    drift_cycles: int = 0  # accepted samples since both CUSUM statistics were last at zero
    nu_window: tuple[float, ...] = ()  # innovations of the latest accepted samples (window)
    window_peak_deg: float = 0.0  # the largest |sum over the window| accepted (commissioning)
    held_cause: str = ""  # the cause of the current run of rejections
    tracker_fault: tuple[str, str] | None = None  # (cause, message) once held too long
    sample_good: bool = False  # this cycle's tracker sample was accepted
    causes: frozenset[str] = frozenset()  # causes active in the last supervise()
    clean_cycles: int = 0
    rearm_requested: bool = False
    rearm_announced: bool = False
    clamped: bool = False
    faults: int = 0
    pair_limited: bool = False  # a tendon pair: the co-contraction limit acted last cycle

    @property
    def has_baseline(self) -> bool:
        return math.isfinite(self.last_good_deg) and self.tracker_fault is None


@dataclass(frozen=True)
class Measurement:
    """What the controller gets: the fresh angle, or the held last accepted one."""

    angle_deg: float
    fresh: bool
    usable: bool  # a finite angle within the hold limit
    predicted_deg: float = math.nan  # the model's angle for this sample (NaN: no model check)


@dataclass(frozen=True)
class Inputs:
    """Everything `supervise` judges besides the controller's volts."""

    temp_obs_c: float | None = None  # None: no observer (PI, or the controller did not run)
    link_state: LinkState = LinkState.OK  # the link's state after the last command
    mcu_fault: McuFault = McuFault.NONE  # the fault of the MCU's last fresh status
    dt_s: float = 0.0  # time since the previous cycle (0: unknown, not judged)


@dataclass(frozen=True)
class Verdict:
    volts: float  # allowed
    mode: Mode
    reinit: bool  # start the controller warm from the measured angle before its next step
    events: tuple[Event, ...] = field(default_factory=tuple)


#: commissioning's window limit: this × the largest window sum its validation run accepted,
#: at least WINDOW_FLOOR_DEG, and off where that sum exceeds WINDOW_FIT_MAX_DEG (the model does
#: not fit the beam: its own window error then varies 2–4× between references, measured in
#: docs/control.md, "The safety filter's model check", so one run cannot set a safe limit)
WINDOW_MARGIN = 2.0
WINDOW_FLOOR_DEG = 2.5
WINDOW_FIT_MAX_DEG = 2.0


def window_limit_deg(peak_deg: float) -> float:
    """``drift_window_limit_deg`` for a controller whose run without bias accepted window sums
    up to ``peak_deg``: twice that, at least :data:`WINDOW_FLOOR_DEG`; 0 (off) when the run
    made no model check or ``peak_deg`` exceeds :data:`WINDOW_FIT_MAX_DEG`."""
    peak = float(peak_deg)
    if not 0.0 < peak <= WINDOW_FIT_MAX_DEG:
        return 0.0
    return max(WINDOW_FLOOR_DEG, WINDOW_MARGIN * peak)


def allowance_deg(cfg: SafetyConfig, elapsed_s: float) -> float:
    """How far the angle may have moved in ``elapsed_s``: noise + the rate bound, capped."""
    return cfg.noise_deg + min(cfg.max_rate_deg_per_s * max(elapsed_s, 0.0), cfg.max_jump_deg)


def model_tolerance_deg(cfg: SafetyConfig, elapsed_s: float) -> float:
    """How far a sample may be from the model's prediction, ``elapsed_s`` after the last
    accepted sample (module docstring)."""
    return cfg.model_noise_deg + cfg.model_rate_deg_per_s * max(elapsed_s, 0.0)


def filter_measurement(
    cfg: SafetyConfig, state: SafetyState, angle_deg: float, valid: bool, detail: str,
    dt_s: float, predicted_change_deg: float = math.nan,
) -> tuple[SafetyState, Measurement, tuple[Event, ...]]:
    """Accept a sample or hold the last accepted angle (module docstring).
    ``predicted_change_deg``: how far the controller's model says the angle moved since the
    controller's last step (NaN: no model, the rate bound alone judges)."""
    elapsed = state.since_good_s + dt_s
    bad: tuple[str, str] | None = None
    track: tuple[float, ...] = ()
    model_on = (cfg.model_noise_deg > 0 and state.has_baseline
                and math.isfinite(predicted_change_deg))
    predicted = state.last_good_deg + predicted_change_deg if model_on else math.nan
    drift_pos, drift_neg, drift_cycles = ((state.drift_pos_deg, state.drift_neg_deg,
                                           state.drift_cycles) if model_on else (0.0, 0.0, 0))
    nu_window = state.nu_window if model_on else ()
    window_peak = state.window_peak_deg
    if not valid or not math.isfinite(angle_deg):
        bad = ("tracker_invalid", f"tracker sample invalid: {detail or 'no angle'}")
    elif not cfg.angle_min_deg <= angle_deg <= cfg.angle_max_deg:
        bad = ("angle_limit", f"angle {angle_deg:.2f} deg outside "
                              f"[{cfg.angle_min_deg:g}, {cfg.angle_max_deg:g}] deg")
    else:
        prev = state.track
        consistent = bool(prev) and abs(angle_deg - prev[-1]) <= allowance_deg(cfg, dt_s)
        track = (*prev, angle_deg)[-cfg.rebaseline_cycles:] if consistent else (angle_deg,)
        if state.has_baseline:
            jump = abs(angle_deg - state.last_good_deg)
            limit = allowance_deg(cfg, elapsed)
            if jump > limit:
                bad = ("tracker_jump", f"angle moved {jump:.2f} deg from the last accepted "
                                       f"{state.last_good_deg:.2f} deg in {elapsed:.3f} s "
                                       f"(physically at most {limit:.2f} deg)")
            elif model_on:
                nu = angle_deg - predicted
                tol = model_tolerance_deg(cfg, elapsed)
                k = cfg.drift_allowance_deg
                up, down = max(0.0, drift_pos + nu - k), max(0.0, drift_neg - nu - k)
                window = (*nu_window, nu)[-cfg.drift_window_cycles:]
                walked = math.fsum(window)
                if abs(nu) > tol:
                    bad = ("tracker_model", f"angle {angle_deg:.2f} deg is {nu:+.2f} deg from "
                                            f"the {predicted:.2f} deg the thermal model "
                                            f"predicts (tolerance {tol:.2f} deg)")
                elif max(up, down) > cfg.drift_limit_deg:
                    bad = ("tracker_model", f"the samples drifted {up if up > down else -down:+.2f}"
                                            f" deg beyond the thermal model's prediction over "
                                            f"{drift_cycles + 1} cycles (limit "
                                            f"{cfg.drift_limit_deg:g} deg): a walking bias")
                elif 0 < cfg.drift_window_limit_deg < abs(walked):
                    bad = ("tracker_model", f"the samples moved {walked:+.2f} deg away from the "
                                            f"thermal model's prediction over the last "
                                            f"{len(window)} accepted cycles (window limit "
                                            f"{cfg.drift_window_limit_deg:g} deg): a walking "
                                            f"bias")
                else:
                    drift_pos, drift_neg = up, down
                    drift_cycles = drift_cycles + 1 if up > 0 or down > 0 else 0
                    nu_window = window
                    window_peak = max(window_peak, abs(walked))
        elif state.tracker_fault is not None and len(track) < cfg.rebaseline_cycles:
            bad = ("tracker_baseline", f"waiting for {cfg.rebaseline_cycles} consistent "
                                       f"samples ({len(track)} so far)")
    events: list[Event] = []
    if bad is None:
        if not state.has_baseline and math.isfinite(state.last_good_deg):
            events.append(Event("info", "tracker_ok",
                                f"new baseline {angle_deg:.2f} deg from "
                                f"{cfg.rebaseline_cycles} consistent samples"))
        elif state.held_cycles > 0:
            events.append(Event("info", "tracker_ok",
                                f"tracker good again after {state.held_cycles} bad sample(s)"))
        new = replace(state, last_good_deg=angle_deg, since_good_s=0.0, held_cycles=0,
                      track=track, tracker_fault=None, sample_good=True, drift_pos_deg=drift_pos,
                      drift_neg_deg=drift_neg, drift_cycles=drift_cycles, held_cause="",
                      nu_window=nu_window, window_peak_deg=window_peak)
        return new, Measurement(angle_deg, fresh=True, usable=True,
                                predicted_deg=predicted), tuple(events)
    if not state.has_baseline:
        # nothing accepted to hold: wait for a baseline (the tracker fault, if any, stays)
        new = replace(state, since_good_s=elapsed, track=track, sample_good=False,
                      drift_pos_deg=0.0, drift_neg_deg=0.0, drift_cycles=0, nu_window=())
        return new, Measurement(state.last_good_deg, fresh=False, usable=False), ()
    held = state.held_cycles + 1
    if held == 1 or bad[0] != state.held_cause:
        # every rejection's cause is reported: the first of a run, and each change of cause
        events.append(Event("warning", bad[0],
                            f"{bad[1]}; holding {state.last_good_deg:.2f} deg for at most "
                            f"{cfg.max_stale_cycles} cycle(s)"
                            + ("" if held == 1 else f" (bad sample {held} in a row)")))
    fault = bad if held > cfg.max_stale_cycles else None
    if fault is not None:
        track = ()  # a new baseline from samples after the fault only
        drift_pos = drift_neg = 0.0
        drift_cycles = 0
        nu_window = ()
    new = replace(state, since_good_s=elapsed, held_cycles=held, track=track,
                  tracker_fault=fault, sample_good=False, drift_pos_deg=drift_pos,
                  drift_neg_deg=drift_neg, drift_cycles=drift_cycles, held_cause=bad[0],
                  nu_window=nu_window)
    return new, Measurement(state.last_good_deg, fresh=False, usable=fault is None,
                            predicted_deg=predicted), tuple(events)


def should_run(state: SafetyState, measurement: Measurement) -> bool:
    """Step the controller this cycle? Only when armed with a usable angle."""
    return state.mode is Mode.ARMED and measurement.usable


def link_may_arm(state: SafetyState) -> bool:
    """The link's arm policy hook (module docstring): may the MCU write ARM the MCU?"""
    return state.mode in (Mode.STARTING, Mode.REARMING, Mode.ARMED)


def request_rearm(state: SafetyState) -> SafetyState:
    """A manual re-arm request (SIGUSR1); honoured once the hard causes have cleared."""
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
    if inputs.dt_s > cfg.max_gap_s:
        causes["loop_stall"] = (f"{inputs.dt_s:.3f} s since the previous cycle (limit "
                                f"{cfg.max_gap_s:g} s): the host stalled")
    if inputs.link_state is LinkState.NOT_ARMED:
        causes["mcu_not_armed"] = "MCU not armed (link up)"
    elif inputs.link_state is not LinkState.OK:
        causes["mcu_link"] = f"MCU link {inputs.link_state.value}"
    if inputs.mcu_fault is not McuFault.NONE:
        causes["mcu_fault"] = f"MCU reports fault {inputs.mcu_fault.value}"
    return causes


def clamp_volts(cfg: SafetyConfig, volts: float) -> float:
    """An armed output's allowed volts: ``volts`` clamped to [0, v_max_volts]."""
    return min(max(volts, 0.0), cfg.v_max_volts)


def limit_pair(cfg: SafetyConfig, state: SafetyState, volts_a: float, volts_b: float
               ) -> tuple[SafetyState, float, float, tuple[Event, ...]]:
    """A tendon pair's co-contraction limit, after the clamps: never both tendons above
    ``cocontraction_max_volts``; if both are, the smaller (B on a tie: the antagonist of the
    default direction) is cut to the limit. An event when the limit starts and stops acting."""
    limit = cfg.cocontraction_max_volts
    limited = volts_a > limit and volts_b > limit
    events: list[Event] = []
    if limited:
        if volts_a >= volts_b:
            volts_b = limit
        else:
            volts_a = limit
        if not state.pair_limited:
            events.append(Event("warning", "cocontraction_limit",
                                f"both tendons asked above {limit:g} V "
                                "(safety.cocontraction_max_volts): the smaller cut to it"))
    elif state.pair_limited:
        events.append(Event("info", "cocontraction_limit", "co-contraction within limits again"))
    if limited != state.pair_limited:
        state = replace(state, pair_limited=limited)
    return state, volts_a, volts_b, tuple(events)


def supervise(
    cfg: SafetyConfig, state: SafetyState, volts: float, inputs: Inputs
) -> tuple[SafetyState, Verdict]:
    """Judge this cycle (module docstring): allowed volts, transitions, events."""
    causes = active_causes(cfg, state, volts, inputs)
    names = frozenset(causes)
    hard = names - ARM_CLEARABLE
    clean = not causes and state.sample_good
    hard_clean = not hard and state.sample_good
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

    # FAULT / REARMING: report causes appearing and clearing
    for cause in sorted(names - state.causes):
        events.append(Event("warning", cause, f"also: {causes[cause]}"))
    for cause in sorted(state.causes - names):
        events.append(Event("info", cause, f"cleared: {cause}"))

    if state.mode is Mode.REARMING:
        if clean:
            events.append(Event("info", "rearm", "MCU armed, all inputs good: controller "
                                                 "re-armed, warm from the measured angle"))
            new = replace(state, mode=Mode.ARMED, causes=names, clean_cycles=0,
                          rearm_requested=False, rearm_announced=False)
            return new, Verdict(0.0, Mode.ARMED, True, tuple(events))
        if not hard_clean:
            events.append(Event("warning", "rearm_aborted",
                                "re-arming aborted: " + ", ".join(sorted(hard) or
                                                                  ["tracker sample not good"])))
            new = replace(state, mode=Mode.FAULT, causes=names, clean_cycles=0,
                          rearm_requested=False, rearm_announced=False)
            return new, Verdict(0.0, Mode.FAULT, False, tuple(events))
        return replace(state, causes=names), Verdict(0.0, Mode.REARMING, False, tuple(events))

    clean_cycles = state.clean_cycles + 1 if hard_clean else 0
    requested = state.rearm_requested
    if clean_cycles >= cfg.rearm_clear_cycles:
        if cfg.rearm == "auto" or requested:
            how = "automatically" if cfg.rearm == "auto" else "on request"
            if clean:
                events.append(Event("info", "rearm",
                                    f"re-armed {how} after {clean_cycles} clean cycles; "
                                    f"controller restarted warm from the measured angle"))
                new = replace(state, mode=Mode.ARMED, causes=names, clean_cycles=0,
                              rearm_requested=False, rearm_announced=False)
                return new, Verdict(0.0, Mode.ARMED, True, tuple(events))
            events.append(Event("info", "rearming",
                                f"causes cleared for {clean_cycles} cycles: arming the MCU "
                                f"({how}; waiting on {', '.join(sorted(names))})"))
            new = replace(state, mode=Mode.REARMING, causes=names, clean_cycles=0)
            return new, Verdict(0.0, Mode.REARMING, False, tuple(events))
        if not state.rearm_announced:
            events.append(Event("info", "rearm_ready",
                                "causes cleared: waiting for a manual re-arm (SIGUSR1)"))
        new = replace(state, causes=names, clean_cycles=clean_cycles, rearm_announced=True)
        return new, Verdict(0.0, Mode.FAULT, False, tuple(events))
    if cfg.rearm == "manual" and hard:
        requested = False
    new = replace(state, causes=names, clean_cycles=clean_cycles, rearm_requested=requested)
    return new, Verdict(0.0, Mode.FAULT, False, tuple(events))
