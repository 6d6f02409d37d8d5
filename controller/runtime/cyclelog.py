"""The one writer of a cycle's log messages: a ``CycleRecord`` → the channels' records.

The daemon and the lockstep runs both log through :func:`write_cycle`, so a lockstep log has the
daemon's channels and layout (a tendon pair adds ``/tendon/a`` and ``/tendon/b``) (``/timing``
only where a real clock timed the cycle; ``/temperature true_c`` only where a simulated plant
knows it). Events go to ``/events`` and, as ``foxglove.Log``, to ``/log`` (``RunLogger.event``).
"""

from __future__ import annotations

import math
from typing import Any

from smactl.controller.core.geometry import matrix_to_quat_wxyz
from smactl.controller.runlog.mcaplog import RunLogger
from smactl.controller.runlog.records import (
    AngleRecord,
    ControlRecord,
    McuRecord,
    TemperatureRecord,
    TendonRecord,
    TimingRecord,
    TrackerRecord,
    to_payload,
)
from smactl.controller.runlog.schema import Topics
from smactl.controller.runtime.cycle import CycleRecord


def mcu_record(status: Any, link_state: str, misses: int, cycle: int, t_s: float,
               final: bool = False, pair: bool = False) -> McuRecord:
    """The ``/mcu`` record of a ``drivers.mcu.link.McuStatus`` (``pair``: with channel B's
    applied duty)."""
    return McuRecord(
        applied_duty_b=float(status.duty_b) if pair else math.nan,
        applied_duty=status.duty, t_s=t_s, cycle=cycle, armed=status.armed,
        fault=status.fault_name, uptime_ms=float(status.uptime_ms),
        rtt_ms=math.nan if status.rtt_s is None else status.rtt_s * 1e3, link_state=link_state,
        crc_errors=status.crc_errors, misses=misses, fresh=status.fresh, ok=status.ok,
        error=status.error or "", final=final)


def tendon_records(rec: CycleRecord, true_c: Any = None,
                   applied: tuple[float, float] | None = None) -> list[tuple[str, Any]]:
    """``/tendon/a`` and ``/tendon/b`` of a pair's cycle (``true_c``: the plant's pair of
    temperatures; ``applied``: the MCU's applied duties); [] for one tendon."""
    if not rec.pair:
        return []
    trues = true_c if isinstance(true_c, tuple) else (None, None)
    got = applied or (math.nan, math.nan)
    return [
        (topic, TendonRecord(volts=v, duty=d, t_s=rec.t_s, cycle=rec.cycle, requested_volts=r,
                             applied_duty=ad, temp_obs_c=to, temp_ref_c=tr, true_c=tc))
        for topic, v, d, r, ad, to, tr, tc in (
            (Topics.TENDON_A, rec.volts, rec.duty, rec.requested_volts, got[0], rec.temp_obs_c,
             rec.temp_ref_c, trues[0]),
            (Topics.TENDON_B, rec.volts_b, rec.duty_b, rec.requested_volts_b, got[1],
             rec.temp_obs_b_c, rec.temp_ref_b_c, trues[1]))
    ]


def records_of(rec: CycleRecord, true_c: Any = None) -> list[tuple[str, Any]]:
    """(topic, record) of a cycle's own channels (not the tracker poses, MCU or timing).
    ``true_c``: the plant's temperature (a pair for a tendon pair: ``/temperature`` gets A's)."""
    a, c, t = rec.angle, rec.cycle, rec.t_s
    diag = {} if rec.step is None else dict(vars(rec.step.diagnostics))
    if isinstance(true_c, tuple):
        true_c = true_c[0]
    return [
        (Topics.TRACKER, TrackerRecord(
            valid=a.valid, t_s=t, cycle=c, age_ms=rec.sample.age_s * 1e3,
            detail=a.detail or rec.sample.detail, method=a.method,
            chord_angle_deg=a.chord_angle_deg, tangent_angle_deg=a.tangent_angle_deg,
            disagreement_deg=a.disagreement_deg,
            base_source_time_s=rec.sample.base_source_time_s,
            tip_source_time_s=rec.sample.tip_source_time_s,
            pair_skew_ms=rec.sample.pair_skew_s * 1e3)),
        (Topics.ANGLE, AngleRecord(
            measured_deg=a.angle_deg, reference_deg=rec.reference_deg, valid=a.valid, t_s=t,
            cycle=c, used_deg=rec.used_deg, held=rec.held)),
        (Topics.TEMPERATURE, TemperatureRecord(
            observed_c=rec.temp_obs_c, reference_c=rec.temp_ref_c, t_s=t, cycle=c,
            true_c=true_c)),
        (Topics.CONTROL, ControlRecord(
            volts=rec.volts, duty=rec.duty, t_s=t, cycle=c, requested_volts=rec.requested_volts,
            controller=rec.controller, safety=rec.mode.value, dt_s=rec.dt_s,
            rearm_request=rec.rearm_request, diagnostics=diag)),
    ]


def write_cycle(
    logger: RunLogger,
    rec: CycleRecord,
    mcu: McuRecord | None,
    *,
    wall_ns: int,
    timing: TimingRecord | None = None,
    true_c: Any = None,
) -> None:
    """Log one cycle on every channel (module docstring), then its events."""
    c = rec.cycle
    for topic, child, pose in ((Topics.TRACKER_BASE, "base", rec.sample.base),
                               (Topics.TRACKER_TIP, "tip", rec.sample.tip)):
        if pose is not None and pose.rotation is not None and pose.finite:
            logger.log_frame_transform(topic, "tracker", child, pose.position_m,
                                       matrix_to_quat_wxyz(pose.rotation), log_time_ns=wall_ns,
                                       sequence=c)
    applied = (mcu.applied_duty, mcu.applied_duty_b) if mcu is not None else None
    for topic, r in records_of(rec, true_c) + tendon_records(rec, true_c, applied):
        logger.log(topic, to_payload(r), log_time_ns=wall_ns, sequence=c)
    if mcu is not None:
        logger.log(Topics.MCU, to_payload(mcu), log_time_ns=wall_ns, sequence=c)
    if timing is not None:
        logger.log(Topics.TIMING, to_payload(timing), log_time_ns=wall_ns, sequence=c)
    for e in rec.events:
        logger.event(e.level, e.cause, e.message, log_time_ns=wall_ns, sequence=c, t_s=rec.t_s,
                     cycle=c)
