"""`smactl run --config FILE`: the 50 Hz control daemon (docs/architecture.md, docs/logging.md).

Start-up, in order: load and validate the config (nothing starts on a bad one); build the
controller; recover unfinished MCAP files in the log folder; open the run log and attach the
config YAML and the HRNN model; connect the tracker (wait for a valid sample) and the MCU link
(handshake, arm); `gc.freeze()`; sd_notify `READY=1`.

Each cycle, on absolute deadlines (`Clock.sleep_until`): tracker sample → the one cycle
(`controller.runtime.cycle`: constant-curvature angle → safety filter → controller → safety
supervisor → duty = V²/Vs²) → `link.command(duty)` → the reply folded back for the next
cycle's supervisor → log every channel (`controller.runtime.cyclelog.write_cycle`) →
`maybe_flush` in the slack. The devices come from factories (`controller.runtime.devices`:
the tracker by `tracker.kind`, the MCU port), the controller from the registry.
Read, control, write and log are timed separately (the log time of a
cycle appears in the next cycle's `/timing`, since it is measured after that cycle is logged).
An overrun is counted and the missed slots are skipped; a warning at most every
`loop.warn_period_s`. `WATCHDOG=1` from inside the loop at half `WATCHDOG_USEC`; `STATUS=` with
cycles, overruns, link and safety state.

Stop: SIGTERM/SIGINT (or `reference.duration_s` / `--duration` reached) → `STOPPING=1`, zero
duty commanded (and logged), the port closed (the link sends SET_DUTY 0 and DISARM), the log
finished, exit 0. SIGUSR1 requests a re-arm when `safety.rearm` is manual.

Recovery (`controller.runtime.safety`, module docstring): after any fault — the MCU's command
watchdog (a host stall over `mcu.command_timeout_ms`), an MCU reset, link loss, tracker loss,
a stall (`safety.max_gap_s`) — the daemon holds zero duty until the causes clear, then lets
the link re-arm the MCU (the port is deactivated in FAULT and activated again when the
supervisor allows arming: `cycle.Arming`) and re-arms the controller
warm from the measured angle with the reference ramped in (`controller.runtime.cycle`); with
`safety.rearm: manual` only after SIGUSR1.

Exit codes: 0 clean stop, 1 a device failed at start-up or the loop failed, 2 a bad config,
the log folder locked by another daemon (`.smactl.lock`: one daemon per log folder), or a run
log that cannot be written (at start-up, or later: the folder full, read-only or removed).
A log failure in the loop zeroes the duty first, then says so on stderr (one line, no
traceback) and nothing more goes to the log that failed.
"""

from __future__ import annotations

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

from smactl.controller.config.controller_config import (
    build_controller,
    needs_model,
    resolve_model_b_path,
)
from smactl.controller.config.daemon_config import (
    LoadedConfig,
    load_daemon_config,
    require_writable_log_folder,
    with_overrides,
)
from smactl.controller.core.controllers import Controller
from smactl.controller.core.pwm import volts_to_duty
from smactl.controller.runlog.folderlock import FolderLock, FolderLockedError
from smactl.controller.runlog.mcaplog import LogWriteError, RunLogger, Topics
from smactl.controller.runlog.mcaprecover import recover_folder
from smactl.controller.runlog.records import TimingRecord, to_payload
from smactl.controller.runtime import cycle as cy
from smactl.controller.runtime import safety
from smactl.controller.runtime.clock import Clock, MonotonicClock
from smactl.controller.runtime.cycle import sample_angle
from smactl.controller.runtime.cyclelog import mcu_record, write_cycle
from smactl.controller.runtime.devices import McuPort, open_mcu, open_tracker
from smactl.controller.runtime.live import LivePublisher, start_live
from smactl.controller.runtime.sdnotify import Notifier, watchdog_interval_s
from smactl.drivers.mcu.link import McuLinkError, McuStatus, percentile
from smactl.drivers.tracker.base import Tracker

__all__ = ["Daemon", "run_daemon", "sample_angle", "volts_to_duty"]

log = logging.getLogger("smactl.daemon")

EXIT_OK, EXIT_FAILURE, EXIT_CONFIG = 0, 1, 2
METADATA_REPORT_S = 60.0  # undecodable tracker metadata (the pose still used): report period
TRACKER_ERROR_NAMES = {"crc_errors": "CRC error(s) (message skipped)",
                       "malformed": "undecodable message(s) (skipped)",
                       "metadata_errors": "message(s) with undecodable metadata (pose used)",
                       "decode_errors": "stream error(s) (reconnected)"}


class StartupError(RuntimeError):
    """A device did not answer at start-up (message for a person)."""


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
        link: McuPort | None = None,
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
        self.folder_lock: FolderLock | None = None
        self.stats = LoopStats()
        self.safety_state = safety.SafetyState()
        self.last_status: McuStatus | None = None
        self.cycle = 0
        self.live: LivePublisher | None = None  # the Foxglove view (live.enabled)
        self._misses = 0  # link statistics, refreshed once a second (stats() sorts RTTs)
        self._tracker_counts: dict[str, int] = {}  # the tracker's error totals last reported
        self._metadata_pending = 0
        self._metadata_reported_s = -math.inf

    # --- start-up ----------------------------------------------------------------------------

    def open_log(self) -> RunLogger:
        folder = self.loaded.log_folder
        # one daemon per log folder, taken before recovery touches anything in it
        self.folder_lock = FolderLock.acquire(folder, self.loaded.path)
        for report in recover_folder(folder):
            log.warning("recovered an unfinished log: %s", report.summary())
        lc = self.cfg.log
        logger = RunLogger(folder, lc.name_prefix, self.clock, flush_period_s=lc.flush_period_s,
                           fsync_period_s=lc.fsync_period_s or None, compression=lc.compression)
        logger.attach_config(self.loaded.text)
        if (self._configured_controller and needs_model(self.cfg.controller)
                and self.loaded.model_path.is_file()):
            logger.attach_model(self.loaded.model_path.read_bytes())
            model_b = resolve_model_b_path(self.cfg.controller, self.loaded.folder)
            if model_b is not None and model_b.is_file():  # a tendon pair's tendon B
                logger.attach_model_b(model_b.read_bytes())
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
            self.tracker = open_tracker(self.loaded)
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

    def connect_mcu(self) -> McuPort:
        if self.link is None:
            self.link = open_mcu(self.loaded)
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
        except FolderLockedError as exc:
            log.error("%s", exc)
            return EXIT_CONFIG
        except OSError as exc:
            if self.folder_lock is not None:
                self.folder_lock.release()
            log.error("cannot open the log folder %s: %s", self.loaded.log_folder, exc)
            return EXIT_CONFIG
        code = EXIT_OK
        try:
            logger.event("info", "start", f"smactl run {self.loaded.path}")
            self.live = start_live(self.cfg.live, self.convention, event=logger.event)
            self.connect_tracker()
            self.connect_mcu()
            if self.cfg.loop.gc_freeze:
                gc.collect()
                gc.freeze()  # docs/logging.md: a full collection took 23 ms
            self.notifier.ready(f"running: {self.controller.name}, link "
                                f"{self.link.state.value if self.link else '?'}")
            log.info("running %s at %g Hz; log %s", self.controller.name,
                     self.cfg.loop.rate_hz, logger.path)
            self.loop()
        except LogWriteError as exc:
            # the log folder is full, read-only or gone: zero duty first, then say so on
            # stderr only (never through the writer that failed)
            self.zero_duty()
            log.error("%s: zero duty sent, stopping (exit %d)", exc, EXIT_CONFIG)
            self.flags.stop_reason = "run log failed"
            code = EXIT_CONFIG
        except StartupError as exc:
            log.error("%s", exc)
            self.log_event("error", "startup", str(exc))
            code = EXIT_FAILURE
        except Exception as exc:  # the loop failed: zero duty, finish the log, say why
            self.zero_duty()
            log.exception("loop failed")
            self.log_event("error", "loop_failed", f"{type(exc).__name__}: {exc}")
            code = EXIT_FAILURE
        finally:
            self.shutdown()
        return code

    def loop(self) -> None:
        assert self.tracker is not None and self.link is not None and self.logger is not None
        cfg, clock, logger = self.cfg, self.clock, self.logger
        tracker, link = self.tracker, self.link
        period = 1.0 / cfg.loop.rate_hz
        duration = cfg.reference.duration_s
        wd = watchdog_interval_s()
        wd_period = wd / 2.0 if wd else math.inf
        ccfg = cy.CycleConfig(self.controller, cfg.safety, self.convention,
                              cfg.mcu.supply_volts, self.reference,
                              start_within_deg=cfg.reference.start_within_deg)
        state = cy.initial_state(ccfg, link_state=link.state)
        arming = cy.Arming()
        last_log_ms = last_cpu_ms = math.nan
        last_warn = -math.inf
        next_status = next_wd = clock.now()
        t0 = clock.now()
        k = prev_k = 0  # slot index: slot k is due at t0 + k·period, its t_s is k·period
        slot = t0
        while not self.flags.stop.is_set():
            clock.sleep_until(slot)
            t_start = clock.now()
            cpu_start = time.thread_time()
            wall_ns = clock.wall_time_ns()
            lateness = t_start - slot
            t_s = k * period  # the reference runs on the schedule, not on wake-up jitter
            dt = (k - prev_k) * period if k > prev_k else period
            if duration > 0 and t_s >= duration:
                self.flags.stop_reason = f"duration {duration:g} s reached"
                break
            if state.finished:
                self.flags.stop_reason = "open-loop profile finished"
                break
            rearm = self.flags.rearm.is_set()
            if rearm:
                self.flags.rearm.clear()

            # read
            sample = tracker.read()
            t_read = clock.now()

            # control: the one cycle
            state, rec = cy.cycle(ccfg, state, cy.CycleInputs(t_s, dt, sample,
                                                               rearm_request=rearm))
            t_ctrl = clock.now()

            # write, and the reply back into the state for the next cycle's supervisor; the
            # link may arm the MCU only as the supervisor's recovery allows (safety module
            # docstring: REARMING after the causes cleared, with rearm: manual on SIGUSR1): the
            # port is activated/deactivated when that decision changes
            arming.apply(state, link)
            status = (link.command_pair(rec.duty, rec.duty_b) if rec.pair
                      else link.command(rec.duty))
            link_state = link.state
            state = cy.after_write(state, cy.feedback(status, link_state))
            self.last_status = status
            t_write = clock.now()

            # log (and the live view: a hand-off, timed with the log)
            mcu_rec = mcu_record(status, link_state.value, self._misses, rec.cycle, t_s,
                                 pair=rec.pair)
            timing = TimingRecord(
                cycle=rec.cycle, lateness_ms=_ms(lateness), t_s=t_s,
                read_ms=_ms(t_read - t_start), control_ms=_ms(t_ctrl - t_read),
                write_ms=_ms(t_write - t_ctrl), log_ms=last_log_ms, overruns=self.stats.overruns,
                cpu_ms=last_cpu_ms)
            write_cycle(logger, rec, mcu_rec, wall_ns=wall_ns, timing=timing)
            if self.live is not None:
                self.live.publish_cycle(rec, mcu_rec, timing, wall_ns=wall_ns)
            for e in rec.events:
                if e.level in ("warning", "error"):
                    log.warning("safety: %s: %s", e.cause, e.message)
            logger.maybe_flush(t_write)
            t_end = clock.now()
            last_log_ms = _ms(t_end - t_write)
            last_cpu_ms = 1e3 * (time.thread_time() - cpu_start)
            self.safety_state = state.safety
            self.cycle = state.cycle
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
                self.report_tracker_errors(t_end)
                self._misses = link.stats().misses
                self.notifier.status(self.status_text(link_state.value))
                next_status = t_end + cfg.loop.status_period_s

            # next slot; on an overrun skip the missed slots
            prev_k = k
            k += 1
            slot = t0 + k * period
            now = clock.now()
            if now > slot:
                missed = math.floor((now - slot) / period) + 1
                st.overruns += 1
                st.skipped_slots += missed
                k += missed
                slot = t0 + k * period
                if now - last_warn >= cfg.loop.warn_period_s:
                    last_warn = now
                    log.warning("overrun at cycle %d: %.1f ms of work, %d slot(s) skipped "
                                "(%d overruns so far)", self.cycle - 1, _ms(t_end - t_start),
                                missed, st.overruns)

    def report_tracker_errors(self, now_s: float) -> None:
        """What the tracker received but could not use (CRC errors, undecodable messages,
        stream errors) as a `tracker_errors` warning event with the counts since the last
        report, once per status period while it happens; a TRANSFORM with undecodable metadata
        (used anyway) the first time and then at most every `METADATA_REPORT_S`."""
        counts_of = getattr(self.tracker, "error_counts", None)
        if counts_of is None:
            return
        totals: dict[str, int] = dict(counts_of())
        prev = self._tracker_counts
        self._tracker_counts = totals
        new = {k: v - prev.get(k, 0) for k, v in totals.items() if v > prev.get(k, 0)}
        meta = new.pop("metadata_errors", 0) + self._metadata_pending
        self._metadata_pending = 0
        if meta and now_s - self._metadata_reported_s < METADATA_REPORT_S:
            self._metadata_pending = meta  # reported later, with the count
            meta = 0
        if meta:
            self._metadata_reported_s = now_s
            new["metadata_errors"] = meta
        if not new:
            return
        last = getattr(self.tracker, "last_errors", dict)()
        parts = [f"{n} {TRACKER_ERROR_NAMES.get(k, k)}" for k, n in new.items()]
        causes = "; ".join(f"{k}: {last[k]}" for k in new if last.get(k))
        message = f"tracker: {', '.join(parts)} since the last report" + (
            f" ({causes})" if causes else "")
        log.warning("%s", message)
        self.log_event("warning", "tracker_errors", message,
                       **{f"new_{k}": v for k, v in new.items()},
                       **{f"total_{k}": v for k, v in totals.items()})

    def status_text(self, link_state: str) -> str:
        s = self.safety_state
        causes = ",".join(sorted(s.causes)) or "-"
        return (f"cycles={self.stats.cycles} overruns={self.stats.overruns} link={link_state} "
                f"safety={s.mode.value} causes={causes} faults={s.faults}")

    # --- shutdown ----------------------------------------------------------------------------

    def zero_duty(self) -> None:
        """Command zero duty at once (the error paths, before anything else). Never raises."""
        if self.link is not None:
            with contextlib.suppress(Exception):
                self.link.deactivate()  # never arm on the way out
                self.link.command(0.0)

    def log_event(self, level: str, cause: str, message: str, **fields: object) -> None:
        """An event in the run log, unless the log failed (then stderr has it). Never raises."""
        lg = self.logger
        if lg is None or lg.failure is not None:
            return
        with contextlib.suppress(Exception):
            lg.event(level, cause, message, sequence=self.cycle, **fields)

    def shutdown(self) -> None:
        """Zero duty, close the port, finish the log, STOPPING=1. Never raises."""
        self.notifier.stopping()
        lg = self.logger
        if self.link is not None:
            status: McuStatus | None = None
            with contextlib.suppress(Exception):
                self.link.deactivate()  # never arm on the way out
                status = self.link.command(0.0)
            if lg is not None and status is not None and lg.failure is None:
                with contextlib.suppress(Exception):
                    lg.log(Topics.MCU, to_payload(mcu_record(
                        status, self.link.state.value, self._misses, self.cycle, math.nan,
                        final=True)), sequence=self.cycle)
            with contextlib.suppress(Exception):
                self.link.close()
        if self.tracker is not None:
            with contextlib.suppress(Exception):
                self.tracker.close()
        summary = self.stats.summary()
        if self.live is not None:
            self.live.close()
            summary.update(self.live.stats())
        reason = self.flags.stop_reason or "stopped"
        parts = (f"{k}={v}" if isinstance(v, int) else f"{k}={v:.3g}" for k, v in summary.items())
        log.info("stopped (%s): %s", reason, ", ".join(parts))
        if lg is not None:
            self.log_event("info", "stop", f"stopped ({reason}): zero duty sent, port closed",
                           **summary)
            with contextlib.suppress(Exception):
                lg.close()
        if self.folder_lock is not None:
            self.folder_lock.release()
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
    the loop stops once a step result says `finished`);
    `extra_attachments` (name -> bytes) are stored in the run log.
    """
    # a given controller needs no configured HRNN model file
    loaded = load_daemon_config(config_path, check_files=controller is None)
    if duration_s is not None:
        loaded = with_overrides(loaded, reference={"duration_s": float(duration_s)})
    require_writable_log_folder(loaded)  # exit 2 naming log.folder, before any device opens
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


def setup_logging() -> None:
    """INFO and up to stderr (journald under systemd), unless the caller configured logging."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                            format="%(asctime)s %(name)s %(levelname)s %(message)s")
