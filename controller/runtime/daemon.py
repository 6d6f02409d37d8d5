"""`smactl run --config FILE`: the 50 Hz control daemon (architecture.md, daemon-and-logging.md).

Start-up, in order: load and validate the config (nothing starts on a bad one); build the
controller; recover unfinished MCAP files in the log folder; open the run log and attach the
config YAML and the HRNN model; connect the tracker (wait for a valid sample) and the MCU link
(handshake, arm); `gc.freeze()`; sd_notify `READY=1`.

Each cycle, on absolute deadlines (`Clock.sleep_until`): tracker sample → constant-curvature
angle → safety filter (hold a bad sample for a few cycles) → controller → safety supervisor →
`link.command(duty)` with duty = V²/Vs² → log every channel (`mcaplog_schemas.Topics`) →
`maybe_flush` in the slack. Read, control, write and log are timed separately (the log time of a
cycle appears in the next cycle's `/timing`, since it is measured after that cycle is logged).
An overrun is counted and the missed slots are skipped; a warning at most every
`loop.warn_period_s`. `WATCHDOG=1` from inside the loop at half `WATCHDOG_USEC`; `STATUS=` with
cycles, overruns, link and safety state.

Stop: SIGTERM/SIGINT (or `reference.duration_s` / `--duration` reached) → `STOPPING=1`, zero
duty commanded (and logged), the port closed (the link sends SET_DUTY 0 and DISARM), the log
finished, exit 0. SIGUSR1 requests a re-arm when `safety.rearm` is manual.

Exit codes: 0 clean stop, 1 a device failed at start-up or the loop failed, 2 a bad config.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import logging
import math
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.config.configfile import ConfigError
from controller.config.controller_config import build_controller
from controller.config.daemon_config import LoadedConfig, load_daemon_config, with_overrides
from controller.core.controllers import Controller
from controller.core.geometry import AngleResult, bending_angle, invalid, matrix_to_quat_wxyz
from controller.runlog.mcaplog import RunLogger, Topics, recover_folder
from controller.runtime import safety
from controller.runtime.clock import Clock, MonotonicClock
from controller.runtime.sdnotify import Notifier, watchdog_interval_s
from drivers.mcu.link import McuLink, McuLinkConfig, McuLinkError, McuStatus, percentile
from drivers.tracker.base import Tracker, TrackerSample
from drivers.tracker.igtl import IgtlTracker

log = logging.getLogger("smactl.daemon")

EXIT_OK, EXIT_FAILURE, EXIT_CONFIG = 0, 1, 2


class StartupError(RuntimeError):
    """A device did not answer at start-up (message for a person)."""


def volts_to_duty(volts: float, supply_volts: float) -> float:
    """Duty of the PWM switch for a mean-power-equivalent voltage: duty = V²/Vs²."""
    if not math.isfinite(volts) or volts <= 0.0:
        return 0.0
    return min(1.0, (volts / supply_volts) ** 2)


def sample_angle(sample: TrackerSample, convention: Any) -> AngleResult:
    """The bending angle of a tracker sample (invalid, naming why, when it gives none)."""
    if not sample.valid or sample.base is None or sample.tip is None:
        return invalid(sample.detail or "tracker sample invalid")
    return bending_angle(sample.base.position_m, sample.base.rotation, sample.tip.position_m,
                         sample.tip.rotation, convention)


@dataclass
class LoopStats:
    cycles: int = 0
    overruns: int = 0
    skipped_slots: int = 0
    lateness_s: deque[float] = field(default_factory=lambda: deque(maxlen=200_000))
    work_s: deque[float] = field(default_factory=lambda: deque(maxlen=200_000))
    max_lateness_s: float = 0.0

    def summary(self) -> dict[str, float]:
        out: dict[str, float] = {"cycles": self.cycles, "overruns": self.overruns,
                                 "skipped_slots": self.skipped_slots}
        for name, values in (("lateness", self.lateness_s), ("work", self.work_s)):
            v = list(values)
            if v:
                out[f"{name}_p50_ms"] = percentile(v, 50) * 1e3
                out[f"{name}_p99_ms"] = percentile(v, 99) * 1e3
                out[f"{name}_max_ms"] = max(v) * 1e3
        return out


@dataclass
class Flags:
    """Set from signal handlers (or another thread); read by the loop."""

    stop: threading.Event = field(default_factory=threading.Event)
    rearm: threading.Event = field(default_factory=threading.Event)
    stop_reason: str = ""


def install_signals(flags: Flags) -> Callable[[], None]:
    """SIGTERM/SIGINT → stop, SIGUSR1 → re-arm request; returns a function restoring them."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)}

    def on_stop(signum: int, _frame: object) -> None:
        flags.stop_reason = signal.Signals(signum).name
        flags.stop.set()

    signal.signal(signal.SIGTERM, on_stop)
    signal.signal(signal.SIGINT, on_stop)
    signal.signal(signal.SIGUSR1, lambda *_: flags.rearm.set())

    def restore() -> None:
        for s, h in previous.items():
            signal.signal(s, h)

    return restore


def _ms(seconds: float) -> float:
    return seconds * 1e3


class Daemon:
    """The loop and its devices; `run()` returns an exit code. Use `run_daemon` normally."""

    def __init__(
        self,
        loaded: LoadedConfig,
        *,
        clock: Clock | None = None,
        notifier: Notifier | None = None,
        flags: Flags | None = None,
        tracker: Tracker | None = None,
        link: McuLink | None = None,
        controller: Controller | None = None,
        extra_attachments: Mapping[str, bytes] | None = None,
    ) -> None:
        self.loaded = loaded
        self.cfg = loaded.config
        self.clock: Clock = clock if clock is not None else MonotonicClock(self.cfg.loop.spin_s)
        self.notifier = notifier if notifier is not None else Notifier()
        self.flags = flags if flags is not None else Flags()
        self._configured_controller = controller is None
        self.controller: Controller = (
            controller if controller is not None
            else build_controller(self.cfg.controller, loaded.folder, source=str(loaded.path)))
        self.extra_attachments = dict(extra_attachments or {})
        self.reference = loaded.reference()
        self.convention = self.cfg.tracker.geometry.convention()
        self.tracker = tracker
        self.link = link
        self.logger: RunLogger | None = None
        self.stats = LoopStats()
        self.safety_state = safety.SafetyState()
        self.last_status: McuStatus | None = None
        self.cycle = 0
        self._misses = 0  # link statistics, refreshed once a second (stats() sorts RTTs)

    # --- start-up ----------------------------------------------------------------------------

    def open_log(self) -> RunLogger:
        folder = self.loaded.log_folder
        for report in recover_folder(folder):
            log.warning("recovered an unfinished log: %s", report.summary())
        lc = self.cfg.log
        logger = RunLogger(folder, lc.name_prefix, self.clock, flush_period_s=lc.flush_period_s,
                           fsync_period_s=lc.fsync_period_s or None, compression=lc.compression)
        logger.attach_config(self.loaded.text)
        if (self._configured_controller and self.cfg.controller.kind == "iismc"
                and self.loaded.model_path.is_file()):
            logger.attach_model(self.loaded.model_path.read_bytes())
        for name, data in self.extra_attachments.items():
            logger.attach(name, data)
        logger.metadata("run", {"config_path": self.loaded.path,
                                "controller": self.controller.name,
                                "rate_hz": self.cfg.loop.rate_hz,
                                "reference": self.cfg.reference.kind,
                                "mcu_port": self.loaded.mcu_port})
        self.logger = logger
        return logger

    def connect_tracker(self) -> Tracker:
        tc = self.cfg.tracker
        if self.tracker is None:
            self.tracker = IgtlTracker(tc.host, tc.port, tc.base_device, tc.tip_device,
                                       max_age_s=tc.max_age_s, position_scale=tc.position_scale)
        deadline = time.monotonic() + tc.connect_timeout_s
        sample = self.tracker.read()
        while not sample.valid:
            if time.monotonic() > deadline:
                raise StartupError(
                    f"tracker at {tc.host}:{tc.port} gave no valid sample of devices "
                    f"{tc.base_device!r} and {tc.tip_device!r} within {tc.connect_timeout_s:g} s "
                    f"(last: {sample.detail or 'nothing'}): is PLUS Server (or `smactl sim`) "
                    f"running and are the device names right?")
            time.sleep(0.02)
            sample = self.tracker.read()
        return self.tracker

    def connect_mcu(self) -> McuLink:
        mc = self.cfg.mcu
        if self.link is None:
            self.link = McuLink(self.loaded.mcu_port, McuLinkConfig(
                baud=mc.baud, reply_timeout_s=mc.reply_timeout_s,
                connect_timeout_s=mc.connect_timeout_s, watchdog_timeout_ms=mc.command_timeout_ms,
                board_id=mc.board_id))
        try:
            ident = self.link.connect()
        except McuLinkError as exc:
            raise StartupError(f"MCU: {exc}") from exc
        log.info("MCU on %s: %s", self.loaded.mcu_port, ident)
        return self.link

    # --- the loop ----------------------------------------------------------------------------

    def run(self) -> int:
        """Start up, loop until stopped, shut down. Returns the exit code."""
        try:
            logger = self.open_log()
        except OSError as exc:
            log.error("cannot open the log folder %s: %s", self.loaded.log_folder, exc)
            return EXIT_FAILURE
        code = EXIT_OK
        try:
            logger.event("info", "start", f"smactl run {self.loaded.path}")
            self.connect_tracker()
            self.connect_mcu()
            if self.cfg.loop.gc_freeze:
                gc.collect()
                gc.freeze()  # daemon-and-logging.md: a full collection took 23 ms
            self.notifier.ready(f"running: {self.controller.name}, link "
                                f"{self.link.state.value if self.link else '?'}")
            log.info("running %s at %g Hz; log %s", self.controller.name,
                     self.cfg.loop.rate_hz, logger.path)
            self.loop()
        except StartupError as exc:
            log.error("%s", exc)
            logger.event("error", "startup", str(exc))
            code = EXIT_FAILURE
        except Exception as exc:  # the loop failed: zero duty, finish the log, say why
            log.exception("loop failed")
            logger.event("error", "loop_failed", f"{type(exc).__name__}: {exc}")
            code = EXIT_FAILURE
        finally:
            self.shutdown()
        return code

    def _log_events(self, events: tuple[safety.Event, ...], t_ns: int, t_s: float) -> None:
        assert self.logger is not None
        for e in events:
            self.logger.event(e.level, e.cause, e.message, log_time_ns=t_ns, sequence=self.cycle,
                              t_s=t_s, cycle=self.cycle)
            if e.level in ("warning", "error"):
                log.warning("safety: %s: %s", e.cause, e.message)

    def loop(self) -> None:
        assert self.tracker is not None and self.link is not None and self.logger is not None
        cfg, clock, logger = self.cfg, self.clock, self.logger
        tracker, link, controller = self.tracker, self.link, self.controller
        period = 1.0 / cfg.loop.rate_hz
        supply = cfg.mcu.supply_volts
        duration = cfg.reference.duration_s
        wd = watchdog_interval_s()
        wd_period = wd / 2.0 if wd else math.inf
        cstate = controller.initial_state()
        finished = getattr(controller, "finished", None)  # open-loop profiles end by themselves
        s_state = self.safety_state
        link_state, mcu_fault = link.state.value, "NONE"
        mcu_arm_pending = False
        last_log_ms = math.nan
        last_warn = -math.inf
        next_status = next_wd = clock.now()
        t0 = clock.now()
        slot = t0
        prev_slot = t0 - period
        while not self.flags.stop.is_set():
            clock.sleep_until(slot)
            t_start = clock.now()
            wall_ns = clock.wall_time_ns()
            lateness = t_start - slot
            t_s = slot - t0  # the reference runs on the schedule, not on wake-up jitter
            dt = slot - prev_slot
            if duration > 0 and t_s >= duration:
                self.flags.stop_reason = f"duration {duration:g} s reached"
                break
            if finished is not None and finished(cstate):
                self.flags.stop_reason = "open-loop profile finished"
                break
            if self.flags.rearm.is_set():
                self.flags.rearm.clear()
                s_state = safety.request_rearm(s_state)
                mcu_arm_pending = True  # manual: SIGUSR1 also lets the link re-arm the MCU

            # read
            sample = tracker.read()
            angle = sample_angle(sample, self.convention)
            t_read = clock.now()

            # control
            ref_deg = self.reference.angle_deg(t_s)
            s_state, meas, ev_meas = safety.filter_measurement(
                cfg.safety, s_state, angle.angle_deg, angle.valid, angle.detail)
            ran = safety.should_run(s_state, meas)
            if ran:
                cstate, req_volts, diag = controller.step(cstate, meas.angle_deg, ref_deg, dt)
            else:
                req_volts, diag = 0.0, {}
            temp_obs = diag.get("temp_obs_c") if ran else None
            s_state, verdict = safety.supervise(
                cfg.safety, s_state, req_volts, safety.Inputs(temp_obs, link_state, mcu_fault))
            if verdict.reinit:
                cstate = controller.initial_state()
            duty = volts_to_duty(verdict.volts, supply)
            t_ctrl = clock.now()

            # write
            # the link may re-arm the MCU after a fault: safety.rearm auto, or manual + SIGUSR1
            status = link.command(duty, allow_arm=cfg.safety.rearm == "auto" or mcu_arm_pending)
            link_state = link.state.value
            if mcu_arm_pending and link_state == "ok":
                # the request was dropped while the link was a cause: it stands for this fault
                mcu_arm_pending = False
                s_state = safety.request_rearm(s_state)
            if status.fresh:
                mcu_fault = status.fault_name
            elif link_state != "ok":
                mcu_fault = "NONE"  # unknown while the link is down; the link cause covers it
            self.last_status = status
            t_write = clock.now()

            # log
            self._log_cycle(wall_ns, t_s, sample, angle, meas, ran, ref_deg, diag, req_volts,
                            verdict, duty, status, link_state, lateness,
                            (t_read - t_start, t_ctrl - t_read, t_write - t_ctrl), last_log_ms)
            self._log_events(ev_meas + verdict.events, wall_ns, t_s)
            logger.maybe_flush(t_write)
            t_end = clock.now()
            last_log_ms = _ms(t_end - t_write)
            self.safety_state = s_state
            st = self.stats
            st.cycles += 1
            st.lateness_s.append(lateness)
            st.work_s.append(t_end - t_start)
            st.max_lateness_s = max(st.max_lateness_s, lateness)

            # systemd, from inside the loop so that a hung loop trips the watchdog
            if t_end >= next_wd:
                self.notifier.watchdog()
                next_wd = t_end + wd_period
            if t_end >= next_status:
                self._misses = link.stats().misses
                self.notifier.status(self.status_text(link_state))
                next_status = t_end + cfg.loop.status_period_s

            # next slot; on an overrun skip the missed slots
            self.cycle += 1
            prev_slot = slot
            slot += period
            now = clock.now()
            if now > slot:
                missed = math.floor((now - slot) / period) + 1
                st.overruns += 1
                st.skipped_slots += missed
                slot += missed * period
                if now - last_warn >= cfg.loop.warn_period_s:
                    last_warn = now
                    log.warning("overrun at cycle %d: %.1f ms of work, %d slot(s) skipped "
                                "(%d overruns so far)", self.cycle - 1, _ms(t_end - t_start),
                                missed, st.overruns)

    def status_text(self, link_state: str) -> str:
        s = self.safety_state
        causes = ",".join(sorted(s.causes)) or "-"
        return (f"cycles={self.stats.cycles} overruns={self.stats.overruns} link={link_state} "
                f"safety={s.mode.value} causes={causes} faults={s.faults}")

    def _log_cycle(
        self, wall_ns: int, t_s: float, sample: TrackerSample, angle: AngleResult,
        meas: safety.Measurement, ran: bool, ref_deg: float, diag: dict[str, float],
        req_volts: float, verdict: safety.Verdict, duty: float, status: McuStatus, link_state: str,
        lateness: float, times: tuple[float, float, float], last_log_ms: float,
    ) -> None:
        assert self.logger is not None
        lg, c, nan = self.logger, self.cycle, math.nan
        cyc = {"t_s": t_s, "cycle": c}
        for topic, child, pose in ((Topics.TRACKER_BASE, "base", sample.base),
                                   (Topics.TRACKER_TIP, "tip", sample.tip)):
            if pose is not None and pose.rotation is not None and pose.finite:
                lg.log_frame_transform(topic, "tracker", child, pose.position_m,
                                       matrix_to_quat_wxyz(pose.rotation), log_time_ns=wall_ns,
                                       sequence=c)
        lg.log(Topics.TRACKER, {
            **cyc, "valid": angle.valid, "age_ms": _ms(sample.age_s),
            "detail": angle.detail or sample.detail, "method": angle.method,
            "chord_angle_deg": angle.chord_angle_deg,
            "tangent_angle_deg": angle.tangent_angle_deg,
            "disagreement_deg": angle.disagreement_deg,
        }, log_time_ns=wall_ns, sequence=c)
        lg.log(Topics.ANGLE, {
            **cyc, "measured_deg": angle.angle_deg, "reference_deg": ref_deg,
            "valid": angle.valid, "used_deg": meas.angle_deg if ran else nan,
            "held": not meas.fresh,
        }, log_time_ns=wall_ns, sequence=c)
        lg.log(Topics.TEMPERATURE, {
            **cyc, "observed_c": diag.get("temp_obs_c", nan),
            "reference_c": diag.get("temp_ref_c", nan), "true_c": None,  # sim only
        }, log_time_ns=wall_ns, sequence=c)
        lg.log(Topics.CONTROL, {
            **cyc, "u_eq": diag.get("u_eq", nan), "u_sw": diag.get("u_sw", nan),
            "s": diag.get("s", nan), "u": diag.get("u", nan), "volts": verdict.volts,
            "requested_volts": req_volts, "duty": duty, "controller": self.controller.name,
            "safety": verdict.mode.value,
        }, log_time_ns=wall_ns, sequence=c)
        lg.log(Topics.MCU, {
            **cyc, "applied_duty": status.duty, "armed": status.armed,
            "fault": status.fault_name, "uptime_ms": status.uptime_ms,
            "rtt_ms": nan if status.rtt_s is None else _ms(status.rtt_s),
            "link_state": link_state, "crc_errors": status.crc_errors,
            "misses": self._misses,
            "fresh": status.fresh, "ok": status.ok, "error": status.error or "",
        }, log_time_ns=wall_ns, sequence=c)
        read_s, ctrl_s, write_s = times
        lg.log(Topics.TIMING, {
            **cyc, "lateness_ms": _ms(lateness), "read_ms": _ms(read_s),
            "control_ms": _ms(ctrl_s), "write_ms": _ms(write_s), "log_ms": last_log_ms,
            "overruns": self.stats.overruns,
        }, log_time_ns=wall_ns, sequence=c)

    # --- shutdown ----------------------------------------------------------------------------

    def shutdown(self) -> None:
        """Zero duty, close the port, finish the log, STOPPING=1. Never raises."""
        self.notifier.stopping()
        lg = self.logger
        if self.link is not None:
            status: McuStatus | None = None
            with contextlib.suppress(Exception):
                status = self.link.command(0.0)
            if lg is not None and status is not None:
                with contextlib.suppress(Exception):
                    lg.log(Topics.MCU, {
                        "t_s": math.nan, "cycle": self.cycle, "applied_duty": status.duty,
                        "armed": status.armed, "fault": status.fault_name,
                        "link_state": self.link.state.value, "fresh": status.fresh,
                        "ok": status.ok, "final": True,
                    }, sequence=self.cycle)
            with contextlib.suppress(Exception):
                self.link.close()
        if self.tracker is not None:
            with contextlib.suppress(Exception):
                self.tracker.close()
        summary = self.stats.summary()
        reason = self.flags.stop_reason or "stopped"
        parts = (f"{k}={v}" if isinstance(v, int) else f"{k}={v:.3g}" for k, v in summary.items())
        log.info("stopped (%s): %s", reason, ", ".join(parts))
        if lg is not None:
            with contextlib.suppress(Exception):
                lg.event("info", "stop", f"stopped ({reason}): zero duty sent, port closed",
                         sequence=self.cycle, **summary)
            with contextlib.suppress(Exception):
                lg.close()
        self.notifier.close()


def run_daemon(
    config_path: str | Path,
    *,
    duration_s: float | None = None,
    clock: Clock | None = None,
    flags: Flags | None = None,
    notifier: Notifier | None = None,
    on_started: Callable[[Daemon], None] | None = None,
    controller: Controller | None = None,
    extra_attachments: Mapping[str, bytes] | None = None,
) -> int:
    """Validate the config (raising ConfigError), then run the daemon; returns the exit code.

    `controller` replaces the configured one (identification runs: an open-loop controller
    through the same loop; the configured HRNN model is then neither required nor attached, and
    a controller with `finished(state)` stops the loop when that turns true);
    `extra_attachments` (name -> bytes) are stored in the run log.
    """
    # a given controller needs no configured HRNN model file
    loaded = load_daemon_config(config_path, check_files=controller is None)
    if duration_s is not None:
        loaded = with_overrides(loaded, reference={"duration_s": float(duration_s)})
    flags = flags if flags is not None else Flags()
    daemon = Daemon(loaded, clock=clock, notifier=notifier, flags=flags, controller=controller,
                    extra_attachments=extra_attachments)
    if on_started is not None:
        on_started(daemon)
    restore = install_signals(flags)
    try:
        return daemon.run()
    finally:
        restore()


def _setup_logging() -> None:
    """INFO and up to stderr (journald under systemd), unless the caller configured logging."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                            format="%(asctime)s %(name)s %(levelname)s %(message)s")


def _cmd_run(args: argparse.Namespace) -> int:
    _setup_logging()
    try:
        return run_daemon(args.config, duration_s=args.duration)
    except ConfigError as exc:
        print(f"smactl run: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG


def add_cli(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    """Add `run --config FILE [--duration S]` to the smactl CLI."""
    p = subparsers.add_parser("run", help="run the 50 Hz control daemon")
    p.add_argument("--config", required=True, help="daemon config YAML (config/sim.yaml, ...)")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after S seconds (overrides reference.duration_s; 0: until stopped)")
    p.set_defaults(func=_cmd_run)
    return p
