"""controller.runtime.safety: the supervisor's state machine, one test per cause and per rule."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from controller.config.daemon_config import SafetyConfig
from controller.runtime.safety import (
    Event,
    Inputs,
    Mode,
    SafetyState,
    filter_measurement,
    request_rearm,
    should_run,
    supervise,
)

CFG = SafetyConfig(max_stale_cycles=3, angle_min_deg=-10, angle_max_deg=60, max_jump_deg=10,
                   temp_obs_max_c=110, v_max_volts=4.5, rearm="auto", rearm_clear_cycles=5)
OK = Inputs(temp_obs_c=40.0, link_state="ok", mcu_fault="NONE")


def cycle(cfg: SafetyConfig, st: SafetyState, angle: float, volts: float = 3.0,
          inputs: Inputs = OK, valid: bool = True):
    """One loop cycle: filter, (controller: `volts` if it runs), supervise."""
    st, meas, ev1 = filter_measurement(cfg, st, angle, valid, "test detail")
    ran = should_run(st, meas)
    st, verdict = supervise(cfg, st, volts if ran else 0.0,
                            replace(inputs, temp_obs_c=inputs.temp_obs_c if ran else None))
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
    st, _, _, verdict, _ = cycle(CFG, st, 10.0, inputs=replace(OK, link_state="lost"))
    assert verdict.mode is Mode.STARTING and verdict.volts == 0.0
    st, _, _, verdict, _ = cycle(CFG, st, 10.0)
    assert verdict.mode is Mode.ARMED and verdict.reinit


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
              "jump": (55.0, True)}[bad]  # 45 deg in 4 cycles > 4 x 10
    expected = {"nan": "tracker_invalid", "invalid": "tracker_invalid", "range": "angle_limit",
                "jump": "tracker_jump"}[bad]
    # held for max_stale_cycles cycles: the controller runs on the last good angle
    for k in range(CFG.max_stale_cycles):
        st, meas, ran, verdict, events = cycle(CFG, st, sample[0], valid=sample[1])
        assert ran and not meas.fresh and meas.angle_deg == 10.0
        assert verdict.mode is Mode.ARMED and verdict.volts == pytest.approx(3.0)
        assert causes(events) == (["tracker_hold"] if k == 0 else [])
    # one more: fault, zero duty, an error event naming the cause
    st, meas, ran, verdict, events = cycle(CFG, st, sample[0], valid=sample[1])
    assert not ran and verdict.mode is Mode.FAULT and verdict.volts == 0.0
    assert causes(events, "error") == [expected]
    assert st.faults == 1


def test_single_outlier_does_not_trip_and_recovers() -> None:
    st = armed(angle=10.0)
    st, meas, ran, verdict, events = cycle(CFG, st, 45.0)  # one wild sample
    assert ran and meas.angle_deg == 10.0 and causes(events) == ["tracker_hold"]
    st, meas, ran, verdict, events = cycle(CFG, st, 10.5)  # judged against the last good one
    assert meas.fresh and meas.angle_deg == 10.5 and causes(events) == ["tracker_ok"]
    assert verdict.mode is Mode.ARMED


def test_jump_limit_scales_with_held_cycles() -> None:
    st = armed(angle=10.0)
    st, *_ = cycle(CFG, st, math.nan, valid=False)
    st, *_ = cycle(CFG, st, math.nan, valid=False)
    st, meas, *_ = cycle(CFG, st, 35.0)  # 25 deg over 3 cycles < 30 allowed
    assert meas.fresh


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


@pytest.mark.parametrize("link", ["degraded", "lost", "closed"])
def test_link_not_ok_faults(link: str) -> None:
    st = armed()
    st, _, _, verdict, events = cycle(CFG, st, 10.0, inputs=replace(OK, link_state=link))
    assert verdict.mode is Mode.FAULT and verdict.volts == 0.0
    assert causes(events, "error") == ["mcu_link"]
    assert link in events[0].message


def test_mcu_fault_faults() -> None:
    st = armed()
    st, _, _, verdict, events = cycle(CFG, st, 10.0, inputs=replace(OK, mcu_fault="COMM_TIMEOUT"))
    assert verdict.mode is Mode.FAULT and causes(events, "error") == ["mcu_fault"]


def test_auto_rearm_after_clear_cycles_with_fresh_controller() -> None:
    st = armed()
    lost = replace(OK, link_state="lost")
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
    st, *_ = cycle(CFG, st, 10.0, inputs=replace(OK, link_state="lost"))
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
    # the beam moved while the tracker was out: a far-away sample is accepted in FAULT
    st, meas, _, verdict, events = cycle(CFG, st, 30.0)
    assert meas.fresh and "tracker_invalid" in causes(events, "info")
    for _ in range(CFG.rearm_clear_cycles - 1):
        st, _, _, verdict, _ = cycle(CFG, st, 30.0)
    assert verdict.mode is Mode.ARMED and verdict.reinit


def test_manual_rearm_waits_for_request() -> None:
    cfg = replace(CFG, rearm="manual")
    st = armed(cfg)
    st, *_ = cycle(cfg, st, 10.0, inputs=replace(OK, link_state="degraded"))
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
    lost = replace(OK, link_state="lost")
    st, *_ = cycle(cfg, st, 10.0, inputs=lost)
    st = request_rearm(st)
    st, *_ = cycle(cfg, st, 10.0, inputs=lost)
    for _ in range(2 * cfg.rearm_clear_cycles):
        st, _, _, verdict, _ = cycle(cfg, st, 10.0)
        assert verdict.mode is Mode.FAULT


def test_new_cause_during_fault_is_reported() -> None:
    st = armed()
    st, *_ = cycle(CFG, st, 10.0, inputs=replace(OK, link_state="lost"))
    st, _, _, _, events = cycle(CFG, st, 10.0,
                                inputs=replace(OK, link_state="lost", mcu_fault="OVERCURRENT"))
    assert causes(events, "warning") == ["mcu_fault"]
