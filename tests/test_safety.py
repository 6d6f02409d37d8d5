"""controller.runtime.safety: the supervisor's state machine, one test per cause and per rule,
and the measurement filter against spikes and steps of every size."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from smactl.controller.config.daemon_config import SafetyConfig
from smactl.controller.runtime.safety import (
    Event,
    Inputs,
    Mode,
    SafetyState,
    allowance_deg,
    filter_measurement,
    link_may_arm,
    request_rearm,
    should_run,
    supervise,
)
from smactl.drivers.mcu.status import LinkState, McuFault

CFG = SafetyConfig(max_stale_cycles=3, angle_min_deg=-10, angle_max_deg=60, max_jump_deg=10,
                   temp_obs_max_c=110, v_max_volts=4.5, rearm="auto", rearm_clear_cycles=5)
OK = Inputs(temp_obs_c=40.0, link_state=LinkState.OK, mcu_fault=McuFault.NONE)
DT = 0.02


def cycle(cfg: SafetyConfig, st: SafetyState, angle: float, volts: float = 3.0,
          inputs: Inputs = OK, valid: bool = True, dt: float = DT):
    """One loop cycle: filter, (controller: `volts` if it runs), supervise."""
    st, meas, ev1 = filter_measurement(cfg, st, angle, valid, "test detail", dt)
    ran = should_run(st, meas)
    st, verdict = supervise(cfg, st, volts if ran else 0.0,
                            replace(inputs, temp_obs_c=inputs.temp_obs_c if ran else None,
                                    dt_s=dt))
    return st, meas, ran, verdict, ev1 + verdict.events


def armed(cfg: SafetyConfig = CFG, angle: float = 10.0) -> SafetyState:
    st, _, _, verdict, events = cycle(cfg, SafetyState(), angle)
    assert verdict.mode is Mode.ARMED and verdict.reinit
    assert [e.cause for e in events] == ["armed"]
    assert verdict.volts == 0.0  # the arming cycle itself commands nothing
    return st


def causes(events: tuple[Event, ...], level: str | None = None) -> list[str]:
    return [e.cause for e in events if level is None or e.level == level]


def test_starts_safe_until_first_clean_cycle() -> None:
    st = SafetyState()
    st, _, ran, verdict, _ = cycle(CFG, st, math.nan, valid=False)
    assert not ran and verdict.volts == 0.0 and verdict.mode is Mode.STARTING
    st, _, _, verdict, _ = cycle(CFG, st, 10.0, inputs=replace(OK, link_state=LinkState.LOST))
    assert verdict.mode is Mode.STARTING and verdict.volts == 0.0
    st, _, _, verdict, _ = cycle(CFG, st, 10.0)
    assert verdict.mode is Mode.ARMED and verdict.reinit


def test_a_startup_glitch_taken_as_baseline_faults_and_rebaselines() -> None:
    st = armed(angle=40.0)  # the first sample was a glitch; the beam is at 10°
    for _ in range(CFG.max_stale_cycles):
        st, meas, *_ = cycle(CFG, st, 10.0)
        assert not meas.fresh
    st, _, _, verdict, events = cycle(CFG, st, 10.0)
    assert verdict.mode is Mode.FAULT and causes(events, "error") == ["tracker_jump"]
    for _ in range(CFG.rebaseline_cycles + CFG.rearm_clear_cycles):
        st, meas, _, verdict, _ = cycle(CFG, st, 10.0)
    assert verdict.mode is Mode.ARMED and meas.angle_deg == 10.0


def test_armed_passes_volts_and_clamps_to_limit() -> None:
    st = armed()
    st, _, ran, verdict, events = cycle(CFG, st, 11.0, volts=3.2)
    assert ran and verdict.volts == pytest.approx(3.2) and not events
    st, _, _, verdict, events = cycle(CFG, st, 11.0, volts=6.0)
    assert verdict.volts == pytest.approx(4.5) and verdict.mode is Mode.ARMED
    assert causes(events, "warning") == ["volts_limit"]
    st, _, _, verdict, events = cycle(CFG, st, 11.0, volts=-1.0)
    assert verdict.volts == 0.0 and not events  # still clamped: no new transition
    st, _, _, verdict, events = cycle(CFG, st, 11.0, volts=2.0)
    assert verdict.volts == 2.0 and causes(events, "info") == ["volts_limit"]


@pytest.mark.parametrize("bad", ["nan", "invalid", "range", "jump"])
def test_bad_sample_held_then_zero_duty(bad: str) -> None:
    st = armed(angle=10.0)
    sample = {"nan": (math.nan, True), "invalid": (12.0, False), "range": (75.0, True),
              "jump": (55.0, True)}[bad]  # 45 deg: beyond the rate bound and the cap
    expected = {"nan": "tracker_invalid", "invalid": "tracker_invalid", "range": "angle_limit",
                "jump": "tracker_jump"}[bad]
    # held for max_stale_cycles cycles: the controller runs on the last good angle
    for k in range(CFG.max_stale_cycles):
        st, meas, ran, verdict, events = cycle(CFG, st, sample[0], valid=sample[1])
        assert ran and not meas.fresh and meas.angle_deg == 10.0
        assert verdict.mode is Mode.ARMED and verdict.volts == pytest.approx(3.0)
        assert causes(events) == ([expected] if k == 0 else [])
    # one more: fault, zero duty, an error event naming the cause
    st, meas, ran, verdict, events = cycle(CFG, st, sample[0], valid=sample[1])
    assert not ran and verdict.mode is Mode.FAULT and verdict.volts == 0.0
    assert causes(events, "error") == [expected]
    assert st.faults == 1


def test_single_outlier_does_not_trip_and_recovers() -> None:
    st = armed(angle=10.0)
    st, meas, ran, verdict, events = cycle(CFG, st, 45.0)  # one wild sample
    assert ran and meas.angle_deg == 10.0 and causes(events) == ["tracker_jump"]
    st, meas, ran, verdict, events = cycle(CFG, st, 10.5)  # judged against the last good one
    assert meas.fresh and meas.angle_deg == 10.5 and causes(events) == ["tracker_ok"]
    assert verdict.mode is Mode.ARMED


def test_jump_allowance_grows_with_time_not_with_rejections() -> None:
    """The old filter allowed 10° more per held cycle, so a 30° spike was accepted on its
    third cycle and a 15° step after one. Now the allowance is noise + rate x elapsed time."""
    st = armed(angle=10.0)
    for _ in range(2):
        st, meas, *_ = cycle(CFG, st, 40.0)  # a 30° spike lasting 40 ms
        assert not meas.fresh and meas.angle_deg == 10.0
    st, meas, *_ = cycle(CFG, st, 40.0)  # third cycle: still physically impossible
    assert not meas.fresh
    st = armed(angle=10.0)
    st, meas, *_ = cycle(CFG, st, 25.0)  # a 15° step: rejected, not accepted after a cycle
    st, meas, *_ = cycle(CFG, st, 25.0)
    assert not meas.fresh
    # rejected samples do not move the allowance: only elapsed time does
    assert allowance_deg(CFG, 2 * DT) == pytest.approx(CFG.noise_deg + 2 * DT * 200.0)
    assert allowance_deg(CFG, 10.0) == CFG.noise_deg + CFG.max_jump_deg


def test_motion_within_the_rate_bound_is_tracked() -> None:
    st = armed(angle=10.0)
    rate = 0.9 * CFG.max_rate_deg_per_s
    for k in range(1, 13):  # 3.6° per cycle, up to 53°
        st, meas, ran, verdict, _ = cycle(CFG, st, 10.0 + rate * k * DT)
        assert meas.fresh and ran and verdict.mode is Mode.ARMED


def test_a_step_faults_as_tracker_jump_and_rebaselines() -> None:
    st = armed(angle=10.0)
    for _ in range(CFG.max_stale_cycles):
        st, meas, ran, verdict, _ = cycle(CFG, st, 40.0)
        assert ran and meas.angle_deg == 10.0
    st, _, ran, verdict, events = cycle(CFG, st, 40.0)
    assert verdict.mode is Mode.FAULT and causes(events, "error") == ["tracker_jump"]
    # in fault: a new baseline once K raw samples agree; then the normal re-arm rule
    new = []
    for _ in range(CFG.rebaseline_cycles + CFG.rearm_clear_cycles + 2):
        st, meas, ran, verdict, events = cycle(CFG, st, 40.0)
        new += causes(events)
        if verdict.mode is Mode.ARMED:
            break
    assert "tracker_ok" in new and verdict.reinit and meas.angle_deg == 40.0


def test_zero_stale_cycles_faults_at_once() -> None:
    cfg = replace(CFG, max_stale_cycles=0)
    st = armed(cfg)
    st, _, ran, verdict, events = cycle(cfg, st, math.nan, valid=False)
    assert not ran and verdict.mode is Mode.FAULT and "tracker_invalid" in causes(events)


@pytest.mark.parametrize("temp", [111.0, math.nan])
def test_observed_temperature_limit(temp: float) -> None:
    st = armed()
    st, _, _, verdict, events = cycle(CFG, st, 10.0, inputs=replace(OK, temp_obs_c=temp))
    assert verdict.mode is Mode.FAULT and verdict.volts == 0.0
    assert causes(events, "error") == ["temp_limit"]


def test_no_observer_is_not_a_fault() -> None:
    st = armed()
    st, _, _, verdict, _ = cycle(CFG, st, 10.0, inputs=replace(OK, temp_obs_c=None))
    assert verdict.mode is Mode.ARMED


def test_non_finite_controller_output_faults() -> None:
    st = armed()
    st, _, _, verdict, events = cycle(CFG, st, 10.0, volts=math.nan)
    assert verdict.mode is Mode.FAULT and verdict.volts == 0.0
    assert causes(events, "error") == ["controller_output"]


@pytest.mark.parametrize("link", [LinkState.DEGRADED, LinkState.LOST, LinkState.CLOSED,
                                  LinkState.WRONG_BOARD])
def test_link_not_ok_faults(link: LinkState) -> None:
    st = armed()
    st, _, _, verdict, events = cycle(CFG, st, 10.0, inputs=replace(OK, link_state=link))
    assert verdict.mode is Mode.FAULT and verdict.volts == 0.0
    assert causes(events, "error") == ["mcu_link"]
    assert link.value in events[0].message


def test_mcu_fault_faults() -> None:
    st = armed()
    st, _, _, verdict, events = cycle(CFG, st, 10.0,
                                      inputs=replace(OK, mcu_fault=McuFault.COMM_TIMEOUT))
    assert verdict.mode is Mode.FAULT and causes(events, "error") == ["mcu_fault"]


def test_a_host_stall_is_a_fault() -> None:
    st = armed()
    st, _, _, verdict, events = cycle(CFG, st, 10.0, dt=0.3)
    assert verdict.mode is Mode.FAULT and verdict.volts == 0.0
    assert causes(events, "error") == ["loop_stall"]


NOT_ARMED = Inputs(temp_obs_c=None, link_state=LinkState.NOT_ARMED, mcu_fault=McuFault.COMM_TIMEOUT)


def test_mcu_watchdog_fault_recovers_by_rearming_the_link() -> None:
    """Finding: after a 0.3 s stall the MCU disarmed (COMM_TIMEOUT) and the daemon stayed in
    fault until restarted. Now: the hard causes clear, the supervisor goes REARMING (the link
    may ARM the MCU), and once the MCU is armed and clean it re-arms the controller."""
    st = armed()
    assert link_may_arm(st)
    st, _, _, verdict, events = cycle(CFG, st, 10.0, inputs=NOT_ARMED, dt=0.3)
    assert verdict.mode is Mode.FAULT and set(causes(events, "error")) == {
        "loop_stall", "mcu_not_armed", "mcu_fault"}
    assert not link_may_arm(st)
    for _ in range(CFG.rearm_clear_cycles):  # the MCU stays disarmed until allowed to arm
        st, _, ran, verdict, events = cycle(CFG, st, 10.0, inputs=NOT_ARMED)
        assert not ran and verdict.volts == 0.0
    assert verdict.mode is Mode.REARMING and link_may_arm(st) and "rearming" in causes(events)
    st, _, _, verdict, _ = cycle(CFG, st, 10.0, inputs=NOT_ARMED)  # the ARM is in flight
    assert verdict.mode is Mode.REARMING and verdict.volts == 0.0
    st, _, _, verdict, events = cycle(CFG, st, 10.0)  # the link armed it: all clean
    assert verdict.mode is Mode.ARMED and verdict.reinit and "rearm" in causes(events)


def test_rearming_aborts_on_a_hard_cause() -> None:
    st = armed()
    st, *_ = cycle(CFG, st, 10.0, inputs=NOT_ARMED)
    for _ in range(CFG.rearm_clear_cycles):
        st, _, _, verdict, _ = cycle(CFG, st, 10.0, inputs=NOT_ARMED)
    assert verdict.mode is Mode.REARMING
    st, _, _, verdict, events = cycle(CFG, st, 10.0, inputs=replace(NOT_ARMED,
                                                                    link_state=LinkState.LOST))
    assert verdict.mode is Mode.FAULT and "rearm_aborted" in causes(events)
    assert not link_may_arm(st)


def test_manual_mode_arms_the_link_only_after_the_request() -> None:
    cfg = replace(CFG, rearm="manual")
    st = armed(cfg)
    st, *_ = cycle(cfg, st, 10.0, inputs=NOT_ARMED)
    for _ in range(3 * cfg.rearm_clear_cycles):
        st, _, _, verdict, _ = cycle(cfg, st, 10.0, inputs=NOT_ARMED)
        assert verdict.mode is Mode.FAULT and not link_may_arm(st)
    st = request_rearm(st)  # SIGUSR1: arm-clearable causes do not drop it
    st, _, _, verdict, _ = cycle(cfg, st, 10.0, inputs=NOT_ARMED)
    assert verdict.mode is Mode.REARMING and link_may_arm(st)
    st, _, _, verdict, _ = cycle(cfg, st, 10.0)
    assert verdict.mode is Mode.ARMED and verdict.reinit


def test_auto_rearm_after_clear_cycles_with_fresh_controller() -> None:
    st = armed()
    lost = replace(OK, link_state=LinkState.LOST)
    st, _, _, verdict, _ = cycle(CFG, st, 10.0, inputs=lost)
    assert verdict.mode is Mode.FAULT
    for _ in range(10):  # stays safe while the cause lasts; the controller is not stepped
        st, _, ran, verdict, events = cycle(CFG, st, 10.0, inputs=lost)
        assert not ran and verdict.volts == 0.0 and not events
    # cause clears: an info event, then rearm_clear_cycles clean cycles, then re-arm
    st, _, ran, verdict, events = cycle(CFG, st, 10.0)
    assert causes(events, "info") == ["mcu_link"] and verdict.mode is Mode.FAULT
    for _ in range(CFG.rearm_clear_cycles - 2):
        st, _, ran, verdict, events = cycle(CFG, st, 10.0)
        assert verdict.mode is Mode.FAULT and verdict.volts == 0.0
    st, _, ran, verdict, events = cycle(CFG, st, 10.0)
    assert verdict.mode is Mode.ARMED and verdict.reinit and causes(events) == ["rearm"]
    assert verdict.volts == 0.0
    st, _, ran, verdict, _ = cycle(CFG, st, 10.0, volts=2.5)
    assert ran and verdict.volts == 2.5


def test_a_dirty_cycle_restarts_the_clear_count() -> None:
    st = armed()
    st, *_ = cycle(CFG, st, 10.0, inputs=replace(OK, link_state=LinkState.LOST))
    for _ in range(CFG.rearm_clear_cycles - 1):
        st, *_ = cycle(CFG, st, 10.0)
    st, _, _, verdict, _ = cycle(CFG, st, math.nan, valid=False)  # no fresh sample: not clean
    assert verdict.mode is Mode.FAULT and st.clean_cycles == 0
    for _ in range(CFG.rearm_clear_cycles - 1):
        st, _, _, verdict, _ = cycle(CFG, st, 10.0)
        assert verdict.mode is Mode.FAULT
    st, _, _, verdict, _ = cycle(CFG, st, 10.0)
    assert verdict.mode is Mode.ARMED


def test_tracker_fault_clears_when_samples_return() -> None:
    st = armed()
    for _ in range(CFG.max_stale_cycles + 1):
        st, _, _, verdict, _ = cycle(CFG, st, math.nan, valid=False)
    assert verdict.mode is Mode.FAULT
    # the beam moved while the tracker was out: a far-away position becomes the new baseline
    # once K samples agree
    for _ in range(CFG.rebaseline_cycles - 1):
        st, meas, _, verdict, events = cycle(CFG, st, 30.0)
        assert not meas.fresh
    st, meas, _, verdict, events = cycle(CFG, st, 30.0)
    assert meas.fresh and "tracker_invalid" in causes(events, "info")
    for _ in range(CFG.rearm_clear_cycles - 1):
        st, _, _, verdict, _ = cycle(CFG, st, 30.0)
    assert verdict.mode is Mode.ARMED and verdict.reinit


def test_manual_rearm_waits_for_request() -> None:
    cfg = replace(CFG, rearm="manual")
    st = armed(cfg)
    st, *_ = cycle(cfg, st, 10.0, inputs=replace(OK, link_state=LinkState.DEGRADED))
    ready_events = []
    for _ in range(3 * cfg.rearm_clear_cycles):
        st, _, _, verdict, events = cycle(cfg, st, 10.0)
        ready_events += causes(events)
        assert verdict.mode is Mode.FAULT and verdict.volts == 0.0
    assert ready_events.count("rearm_ready") == 1
    st = request_rearm(st)
    st, _, _, verdict, events = cycle(cfg, st, 10.0)
    assert verdict.mode is Mode.ARMED and verdict.reinit and causes(events) == ["rearm"]


def test_manual_request_while_cause_active_is_dropped() -> None:
    cfg = replace(CFG, rearm="manual")
    st = armed(cfg)
    lost = replace(OK, link_state=LinkState.LOST)
    st, *_ = cycle(cfg, st, 10.0, inputs=lost)
    st = request_rearm(st)
    st, *_ = cycle(cfg, st, 10.0, inputs=lost)
    for _ in range(2 * cfg.rearm_clear_cycles):
        st, _, _, verdict, _ = cycle(cfg, st, 10.0)
        assert verdict.mode is Mode.FAULT


def test_new_cause_during_fault_is_reported() -> None:
    st = armed()
    st, *_ = cycle(CFG, st, 10.0, inputs=replace(OK, link_state=LinkState.LOST))
    st, _, _, _, events = cycle(CFG, st, 10.0,
                                inputs=replace(OK, link_state=LinkState.LOST,
                                               mcu_fault=McuFault.UNKNOWN))
    assert causes(events, "warning") == ["mcu_fault"]


# --- the measurement filter against spikes and steps of every size -----------------------

def _run_filter(cfg: SafetyConfig,
                raw: list[float]) -> list[tuple[float, float, bool, Mode, float]]:
    """Armed at raw[0]'s level, then the raw samples: (sample, used angle or NaN, accepted,
    mode, distance from the last accepted angle beyond the allowance) per sample; the
    controller 'runs' with 1 V."""
    st = armed(cfg, raw[0])
    out = []
    for angle in raw:
        allow = allowance_deg(cfg, st.since_good_s + DT)
        base = st.last_good_deg
        st, meas, ran, verdict, _ = cycle(cfg, st, angle, volts=1.0)
        out.append((angle, meas.angle_deg if ran else math.nan, meas.fresh, verdict.mode,
                    abs(angle - base) - allow))
    return out


@pytest.mark.parametrize("duration", range(1, 11))
@pytest.mark.parametrize("height", [1, 2, 3, 5, 8, 10, 15, 20, 30, 45, 60])
def test_no_spike_above_the_allowance_is_ever_used(height: int, duration: int) -> None:
    """A spike of `height` degrees for `duration` cycles on a beam at rest at 0° (tracker
    noise-free): the controller only ever gets the true 0° or a spike sample that was within
    the physical allowance of the last accepted angle when it came (then held at most
    max_stale_cycles); a spike beyond the rate bound over its whole duration is never used."""
    true = 0.0
    raw = [true] * 5 + [true + height] * duration + [true] * 40
    plausible = {true}
    for angle, used, accepted, mode, excess in _run_filter(CFG, raw):
        if accepted and mode is Mode.ARMED:
            assert excess <= 1e-9, (angle, excess)
            plausible.add(angle)
        assert math.isnan(used) or used in plausible, (used, plausible)
    if height > CFG.noise_deg + CFG.max_rate_deg_per_s * duration * DT:
        assert plausible == {true}


@pytest.mark.parametrize("size", [1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 30, 45, 60])
def test_a_step_is_tracked_within_the_rate_bound_or_faults(size: int) -> None:
    """A step of `size` degrees: either the filter accepts the new level within the time
    the beam needs to get there at max_rate (plus the noise), or it faults as tracker_jump
    within max_stale_cycles + 1 cycles; the new level becomes the baseline either way."""
    cfg = replace(CFG, angle_max_deg=90.0)
    raw = [0.0] * 5 + [float(size)] * 60
    res = _run_filter(cfg, raw)[5:]
    bound = cfg.max_stale_cycles + 1
    first_ok = next(i for i, r in enumerate(res) if r[2])
    faulted = any(r[3] is Mode.FAULT for r in res[:bound])
    if not faulted:
        needed = max(0.0, size - cfg.noise_deg) / cfg.max_rate_deg_per_s
        assert first_ok * DT <= needed + DT + 1e-9 and first_ok < bound
        assert all(r[3] is Mode.ARMED for r in res)
    else:
        fault_at = next(i for i, r in enumerate(res) if r[3] is Mode.FAULT)
        assert fault_at < bound
        assert size > cfg.noise_deg + min(cfg.max_rate_deg_per_s * bound * DT,
                                          cfg.max_jump_deg) - 1e-9
        assert first_ok == fault_at + cfg.rebaseline_cycles  # re-baselined on K samples
        assert res[-1][3] is Mode.ARMED and res[-1][1] == size  # and re-armed


def test_a_noisy_beam_is_never_rejected() -> None:
    import numpy as np

    rng = np.random.default_rng(1)
    raw = list(20.0 + 5.0 * np.sin(np.arange(500) * 0.05) + rng.normal(0.0, 0.1, 500))
    res = _run_filter(CFG, raw)
    assert all(r[2] for r in res) and all(r[3] is Mode.ARMED for r in res)


# --- the model check: samples against the thermal model's prediction -------------------------

MODEL_CFG = replace(CFG, angle_max_deg=90.0)


def _run_model(cfg: SafetyConfig, raw: list[float], change: list[float]
               ) -> list[tuple[float, bool, Mode, tuple[str, ...]]]:
    """Armed at raw[0], then each sample with the model's predicted change since the last
    cycle: (used angle or NaN, accepted, mode, causes of the events) per sample."""
    st = armed(cfg, raw[0])
    out = []
    for angle, d in zip(raw, change, strict=True):
        st, meas, ev = filter_measurement(cfg, st, angle, True, "", DT, d)
        ran = should_run(st, meas)
        st, verdict = supervise(cfg, st, 1.0 if ran else 0.0,
                                replace(OK, temp_obs_c=40.0 if ran else None, dt_s=DT))
        out.append((meas.angle_deg if ran else math.nan, meas.fresh, verdict.mode,
                    tuple(e.cause for e in ev + verdict.events)))
    return out


def test_a_sample_the_model_cannot_explain_is_held_then_faults() -> None:
    """The beam at rest, the model predicting no motion: a 4.5° offset is within the rate bound
    (1° + 200°/s · 20 ms = 5°) but not the model's tolerance (3° one cycle after an accepted
    sample, 4° after four): held, then tracker_model."""
    raw = [10.0] * 5 + [14.5] * 10
    res = _run_model(MODEL_CFG, raw, [0.0] * len(raw))
    assert all(r[1] for r in res[:5])
    assert [r[1] for r in res[5:9]] == [False] * 4
    assert res[5][3] == ("tracker_model",)  # its cause, in the event
    assert all(r[0] == 10.0 for r in res[5:8])  # the held angle, never the 14.5°
    assert res[8][2] is Mode.FAULT and "tracker_model" in res[8][3]


def test_a_predicted_move_is_tracked_and_a_spike_on_it_is_not() -> None:
    """The model predicts 1.5° per cycle: the beam doing that is accepted (a move far beyond
    the noise allowance per cycle would need the rate bound alone); a 4.5° spike on top of it,
    within the rate bound, is not used."""
    raw = [10.0 + 1.5 * i for i in range(20)]
    change = [1.5] * 20
    res = _run_model(MODEL_CFG, raw, change)
    assert all(r[1] for r in res) and all(r[2] is Mode.ARMED for r in res)
    spiked = list(raw)
    spiked[10] += 4.5
    res = _run_model(MODEL_CFG, spiked, change)
    assert not res[10][1] and res[10][0] == raw[9]
    assert res[11][1] and res[11][2] is Mode.ARMED  # one glitch: held once, then tracked


def test_without_a_model_the_rate_bound_alone_judges() -> None:
    """NaN predicted change (the PI, open loop, the first cycle after arming): a 4° offset is
    within the rate bound and accepted."""
    raw = [10.0] * 5 + [14.0] * 10
    res = _run_model(MODEL_CFG, raw, [math.nan] * len(raw))
    assert all(r[1] for r in res) and all(r[2] is Mode.ARMED for r in res)
    off = replace(MODEL_CFG, model_noise_deg=0.0)  # the model check switched off
    res = _run_model(off, raw, [0.0] * len(raw))
    assert all(r[1] for r in res)


@pytest.mark.parametrize("rate", [-2.0, -1.5, -1.0, -0.75, 0.75, 1.0, 1.5, 2.0])
def test_a_walking_bias_is_caught_by_the_drift_statistic(rate: float) -> None:
    """A bias walking `rate` degrees per cycle on a beam the model says is at rest: each step
    is within the model's tolerance, the accumulated innovation is not. Caught (held, then a
    tracker_model fault) before the bias exceeds the drift limit plus what one allowance of
    (limit / (|rate| − allowance) + 1) cycles adds; never accepted beyond that. From 40°, so
    that the walk stays within the angle limits until the drift limit (13°) is reached."""
    cfg = MODEL_CFG
    base = 40.0
    raw = [base] * 5 + [base + rate * (i + 1) for i in range(60)]
    res = _run_model(cfg, raw, [0.0] * len(raw))
    first_held = next(i for i, r in enumerate(res) if not r[1])
    k = cfg.drift_allowance_deg
    cycles = cfg.drift_limit_deg / (abs(rate) - k) + 1
    assert abs(raw[first_held] - base) <= abs(rate) * (cycles + 1)
    assert "tracker_model" in res[first_held][3]
    fault = next(i for i, r in enumerate(res) if r[2] is Mode.FAULT)
    assert fault == first_held + cfg.max_stale_cycles
    used = [r[0] for r in res[:fault] if not math.isnan(r[0])]
    assert max(abs(u - base) for u in used) < abs(raw[first_held] - base)


def test_noise_on_a_predicted_beam_never_accumulates() -> None:
    import numpy as np

    rng = np.random.default_rng(2)
    true = 20.0 + 5.0 * np.sin(np.arange(2000) * 0.05)
    raw = list(true + rng.normal(0.0, 0.3, true.size))
    change = [0.0, *np.diff(true)]
    res = _run_model(MODEL_CFG, raw, change)
    assert all(r[1] for r in res) and all(r[2] is Mode.ARMED for r in res)


WINDOW_CFG = replace(MODEL_CFG, drift_window_limit_deg=2.5, drift_window_cycles=50)


@pytest.mark.parametrize("rate", [-0.5, -0.25, -0.1, 0.1, 0.25, 0.5])
def test_a_slow_walk_is_caught_by_the_window_sum(rate: float) -> None:
    """A walk far below the CUSUM's allowance (0.5°/cycle) on a beam the model says is at rest:
    the innovations' sum over the window exceeds 2.5° once the bias does, so the first held
    sample is the first beyond 2.5° (plus one step), then held and a tracker_model fault."""
    base = 40.0
    raw = [base] * 5 + [base + rate * (i + 1) for i in range(200)]
    res = _run_model(WINDOW_CFG, raw, [0.0] * len(raw))
    first_held = next(i for i, r in enumerate(res) if not r[1])
    assert 2.5 < abs(raw[first_held] - base) <= 2.5 + abs(rate) + 1e-9
    assert "tracker_model" in res[first_held][3]
    fault = next(i for i, r in enumerate(res) if r[2] is Mode.FAULT)
    assert fault == first_held + WINDOW_CFG.max_stale_cycles
    used = [r[0] for r in res[:fault] if not math.isnan(r[0])]
    assert max(abs(u - base) for u in used) <= 2.5
    # off (the library default): the same walk is accepted as far as the CUSUM lets it
    res = _run_model(replace(WINDOW_CFG, drift_window_limit_deg=0.0), raw[:60],
                     [0.0] * 60)
    assert all(r[1] for r in res)


def test_the_window_forgets_an_old_offset_and_tracks_the_peak() -> None:
    """Two steps of 2° each, 60 cycles apart (longer than the 50-cycle window), within the
    per-sample tolerance: each sum stays below 2.5°, so both are accepted; the state's
    window_peak_deg is the largest accepted sum (2°), and noise on a predicted sine never
    accumulates to the limit."""
    import numpy as np

    raw = [40.0] * 5 + [42.0] * 60 + [44.0] * 60
    st = armed(WINDOW_CFG, raw[0])
    for angle in raw:
        st, meas, _ = filter_measurement(WINDOW_CFG, st, angle, True, "", DT, 0.0)
        assert meas.fresh
    assert st.window_peak_deg == pytest.approx(2.0)
    rng = np.random.default_rng(3)
    true = 20.0 + 5.0 * np.sin(np.arange(2000) * 0.05)
    res = _run_model(WINDOW_CFG, list(true + rng.normal(0.0, 0.3, true.size)),
                     [0.0, *np.diff(true)])
    assert all(r[1] for r in res)


def test_window_limit_from_a_measured_peak() -> None:
    from smactl.controller.runtime.safety import WINDOW_FLOOR_DEG, window_limit_deg

    assert window_limit_deg(0.3) == WINDOW_FLOOR_DEG
    assert window_limit_deg(1.9) == pytest.approx(3.8)
    assert window_limit_deg(2.5) == 0.0  # the model does not fit: off
    assert window_limit_deg(0.0) == 0.0  # no model check ran: off
