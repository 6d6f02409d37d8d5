"""`McuLink`: the host end of the serial link to the tendon-driver MCU (firmware/PROTOCOL.md).

The daemon calls `link.command(duty)` once per 50 Hz cycle. Each call sends exactly one request
(one SET_DUTY with a new SEQ while the link is up; one step of the handshake while it is
recovering) and waits at most `reply_timeout_s` for the reply with that SEQ; stale replies are
dropped and nothing is ever resent. The call never blocks longer than that bounded wait, and it
never raises for a transient problem: the returned `McuStatus` says whether the MCU is applying
what was asked (`ok`), and `link.state` is OK, DEGRADED (a few consecutive misses: the daemon
zeroes its duty) or LOST (port vanished, too many misses, MCU reset: being re-established in the
background of the following calls with back-off). Only a wrong firmware raises from `command`.

`connect()` is the blocking start-up: open the port (plain errors for a missing, busy or
forbidden port), poll HELLO through the Uno's bootloader reset, check the protocol version,
optionally SET_TIMEOUT, ARM.
"""

from __future__ import annotations

import contextlib
import enum
import errno
import logging
import math
import os
import select
import termios
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import serial
import serial.tools.list_ports

from drivers.mcu import frame as fr

log = logging.getLogger(__name__)

IO_ERRORS = (OSError, serial.SerialException, termios.error)


# --- errors -------------------------------------------------------------------------------


class McuLinkError(Exception):
    """A problem with the MCU link that a person has to fix."""


class PortNotFoundError(McuLinkError):
    pass


class PortBusyError(McuLinkError):
    pass


class PortPermissionError(McuLinkError):
    pass


class WrongFirmwareError(McuLinkError):
    pass


class NoReplyError(McuLinkError):
    pass


def candidate_ports() -> list[str]:
    """Serial ports present on this machine, for error messages."""
    found = [f"{p.device} ({p.description})" for p in serial.tools.list_ports.comports()]
    by_id = "/dev/serial/by-id"
    if os.path.isdir(by_id):
        found += [os.path.join(by_id, name) for name in sorted(os.listdir(by_id))]
    return found


def open_serial(port: str, baud: int) -> serial.Serial:
    """Open `port` exclusively, raw, non-blocking reads; plain errors for the usual failures."""

    def not_found() -> PortNotFoundError:
        present = candidate_ports()
        listing = ", ".join(present) if present else "none found"
        return PortNotFoundError(
            f"serial port {port} not found (is the board plugged in? serial ports present: "
            f"{listing}; prefer a stable /dev/serial/by-id/... path)"
        )

    try:
        os.stat(port)  # follows symlinks: a dangling /dev/serial/by-id link is "not found"
    except FileNotFoundError as exc:
        raise not_found() from exc
    except OSError:
        pass  # e.g. EACCES on a directory: let open() report it
    try:
        return serial.Serial(port, baud, timeout=0, exclusive=True)
    except (serial.SerialException, OSError) as exc:
        code = exc.errno
        if code in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
            raise not_found() from exc
        if code in (errno.EACCES, errno.EPERM):
            raise PortPermissionError(
                f"permission denied opening {port}: add your user to the 'dialout' group "
                f"(sudo usermod -aG dialout $USER, then log out and in again)"
            ) from exc
        if code in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK):
            raise PortBusyError(
                f"serial port {port} is busy: another program has it open or locked (a second "
                f"smactl, a serial monitor, or ModemManager probing the board: stop it with "
                f"'sudo systemctl stop ModemManager' or tag the device ID_MM_DEVICE_IGNORE=1 in "
                f"a udev rule)"
            ) from exc
        raise McuLinkError(f"could not open serial port {port}: {exc}") from exc


# --- status and statistics ----------------------------------------------------------------


class LinkState(enum.Enum):
    CLOSED = "closed"
    OK = "ok"
    DEGRADED = "degraded"
    LOST = "lost"


@dataclass(frozen=True)
class McuStatus:
    """What the MCU reported (or, when `fresh` is False, the last thing it reported)."""

    ok: bool  # a fresh STATUS: no fault, the commanded duty (after the ceiling) is applied
    duty: float  # applied duty 0..1
    armed: bool
    fault: int
    fault_name: str
    clamped: bool
    uptime_ms: int
    frames_ok: int
    crc_errors: int
    framing_errors: int
    cmd_timeouts: int
    reset_cause: int
    rtt_s: float | None  # round trip of this call's request, None when no reply came
    seq: int | None
    fresh: bool  # the fields come from this call's reply
    error: str | None  # why `ok` is False, in words
    link_state: LinkState

    @classmethod
    def unknown(cls, state: LinkState, error: str) -> McuStatus:
        return cls(
            ok=False, duty=0.0, armed=False, fault=0, fault_name="NONE", clamped=False,
            uptime_ms=0, frames_ok=0, crc_errors=0, framing_errors=0, cmd_timeouts=0,
            reset_cause=0, rtt_s=None, seq=None, fresh=False, error=error, link_state=state,
        )

    @classmethod
    def from_status(
        cls, st: fr.Status, *, ok: bool, rtt_s: float | None, seq: int, state: LinkState,
        error: str | None = None,
    ) -> McuStatus:
        return cls(
            ok=ok, duty=st.duty / fr.DUTY_FULL, armed=st.armed, fault=st.fault,
            fault_name=fr.code_name(fr.FaultCode, st.fault), clamped=st.clamped,
            uptime_ms=st.uptime_ms, frames_ok=st.frames_ok, crc_errors=st.crc_errors,
            framing_errors=st.framing_errors, cmd_timeouts=st.cmd_timeouts,
            reset_cause=st.reset_cause, rtt_s=rtt_s, seq=seq, fresh=True, error=error,
            link_state=state,
        )


@dataclass(frozen=True)
class LinkStats:
    state: LinkState
    commands: int
    replies: int
    misses: int
    consecutive_misses: int
    stale_replies: int
    error_replies: int
    crc_errors: int  # host-side parser
    framing_errors: int  # host-side parser
    reconnects: int
    mcu_resets: int
    rtt_last_s: float | None
    rtt_p50_s: float | None
    rtt_p99_s: float | None
    rtt_max_s: float | None
    mcu: McuStatus | None  # the last STATUS (MCU counters, uptime, reset cause)


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile, q in 0..100."""
    ordered = sorted(values)
    rank = max(1, math.ceil(q / 100.0 * len(ordered)))
    return ordered[rank - 1]


@dataclass(frozen=True)
class McuLinkConfig:
    baud: int = 115200
    reply_timeout_s: float = 0.008  # bounded wait per command(), well inside a 20 ms period
    connect_timeout_s: float = 5.0  # total for connect(), Uno bootloader included
    hello_wait_s: float = 0.1  # wait per HELLO while connect() polls
    watchdog_timeout_ms: int | None = None  # SET_TIMEOUT at connect (20..2000), None: keep
    auto_arm: bool = True  # ARM at connect and after a reconnect / MCU reset
    rearm_after_comm_timeout: bool = False  # a command-watchdog expiry needs arm() by default
    degraded_after: int = 3  # consecutive misses -> DEGRADED
    lost_after: int = 25  # consecutive misses -> LOST (close, back off, reopen)
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 2.0
    rtt_window: int = 500
    inter_byte_timeout_s: float = fr.INTER_BYTE_TIMEOUT_S

    def __post_init__(self) -> None:
        t = self.watchdog_timeout_ms
        if t is not None and not fr.TIMEOUT_MIN_MS <= t <= fr.TIMEOUT_MAX_MS:
            raise ValueError(
                f"watchdog_timeout_ms={t} outside {fr.TIMEOUT_MIN_MS}..{fr.TIMEOUT_MAX_MS}"
            )
        if self.reply_timeout_s <= 0 or self.degraded_after < 1 or self.lost_after < 1:
            raise ValueError("reply_timeout_s, degraded_after and lost_after must be positive")


class _PortGoneError(Exception):
    pass


class _Phase(enum.Enum):
    CLOSED = "closed"  # port closed, reopen after the back-off
    HELLO = "hello"
    TIMEOUT = "set_timeout"
    ARM = "arm"
    PROBE = "probe"  # an unexpected NOT_ARMED: GET_STATUS to learn why
    RUN = "run"


@dataclass
class _Counts:
    commands: int = 0
    replies: int = 0
    misses: int = 0
    consecutive_misses: int = 0
    recovery_misses: int = 0
    stale_replies: int = 0
    error_replies: int = 0
    reconnects: int = 0
    mcu_resets: int = 0
    rtts: deque[float] = field(default_factory=deque)


class McuLink:
    def __init__(
        self, port: str, config: McuLinkConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.port = port
        self.config = config or McuLinkConfig()
        self._clock = clock
        self._ser: serial.Serial | None = None
        self._parser = fr.FrameParser(self.config.inter_byte_timeout_s)
        self._seq = 0
        self._phase = _Phase.CLOSED
        self._started = False
        self._next_open_s = 0.0
        self._backoff_s = self.config.backoff_initial_s
        self._counts = _Counts(rtts=deque(maxlen=self.config.rtt_window))
        self._last_status: fr.Status | None = None
        self._last_report: McuStatus | None = None
        self._expect_armed = False
        self.ident: fr.Ident | None = None

    # -- public API ------------------------------------------------------------------------

    def connect(self) -> fr.Ident:
        """Open, handshake (HELLO until IDENT, version check), SET_TIMEOUT, ARM. Blocks up to
        `connect_timeout_s`; raises a `McuLinkError` subclass with a plain message."""
        cfg = self.config
        self._close_port()
        self._ser = open_serial(self.port, cfg.baud)
        self._started = True
        self._after_open()
        deadline = self._clock() + cfg.connect_timeout_s
        heard = False
        while self._phase is not _Phase.RUN:
            if self._clock() > deadline:
                self._close_port()
                what = "HELLO" if not heard else self._phase.value
                raise NoReplyError(
                    f"no reply to {what} from {self.port} within {cfg.connect_timeout_s:g} s: "
                    f"is the smactl firmware flashed and the baud rate {cfg.baud}? (wrong "
                    f"firmware or protocol version, or not an smactl MCU)"
                )
            try:
                self._recover_step(cfg.hello_wait_s)
            except _PortGoneError as exc:
                self._close_port()
                raise McuLinkError(f"serial port {self.port} failed during connect: {exc}") from exc
            heard = heard or self.ident is not None
        assert self.ident is not None
        return self.ident

    def command(self, duty: float) -> McuStatus:
        """Send one SET_DUTY (duty 0..1) and wait a bounded time for its STATUS."""
        if not (math.isfinite(duty) and 0.0 <= duty <= 1.0):
            raise ValueError(f"duty {duty!r} outside 0..1")
        if not self._started:
            raise McuLinkError("McuLink.command() before connect()")
        self._counts.commands += 1
        if self._phase is not _Phase.RUN:
            try:
                self._recover_step(self.config.reply_timeout_s)
            except _PortGoneError as exc:
                self._lose(f"port failed: {exc}")
            return self._not_running()
        raw = round(duty * fr.DUTY_FULL)
        seq = self._next_seq()
        try:
            request = fr.encode_set_duty(seq, raw)
            reply, rtt = self._request(request, seq, self.config.reply_timeout_s)
        except _PortGoneError as exc:
            self._lose(f"port failed: {exc}")
            return self._not_running()
        if reply is None:
            return self._miss(seq)
        self._counts.consecutive_misses = 0
        if isinstance(reply, fr.ErrorReply):
            return self._on_error(reply, seq, rtt)
        if not isinstance(reply, fr.Status):
            return self._miss(seq)  # IDENT for a SET_DUTY: not ours
        if self._mcu_reset_seen(reply):
            return self._report(reply, ok=False, rtt=rtt, seq=seq, error="MCU reset")
        expected = min(raw, self.ident.duty_max if self.ident else fr.DUTY_FULL)
        ok = reply.fault == fr.FaultCode.NONE and reply.duty == expected
        error = None
        if reply.fault:
            error = fr.code_name(fr.FaultCode, reply.fault)
            self._on_fault(reply)
        elif reply.duty != expected:
            error = f"MCU applies duty {reply.duty}, commanded {expected}"
        return self._report(reply, ok=ok, rtt=rtt, seq=seq, error=error)

    def arm(self) -> McuStatus:
        """ARM (clears a latched fault; duty stays 0). One request, bounded wait."""
        return self._simple(fr.MsgType.ARM)

    def disarm(self) -> McuStatus:
        return self._simple(fr.MsgType.DISARM)

    def get_status(self) -> McuStatus:
        return self._simple(fr.MsgType.GET_STATUS)

    def send_test_hang(self) -> None:
        """Test builds only: make the MCU spin until its hardware watchdog resets it."""
        with contextlib.suppress(_PortGoneError):
            self._write(fr.encode_test_hang(self._next_seq()))

    def close(self) -> None:
        """SET_DUTY 0 and DISARM, best effort, then close the port."""
        if self._ser is not None and self._phase is not _Phase.CLOSED:
            for make in (lambda s: fr.encode_set_duty(s, 0), fr.encode_disarm):
                seq = self._next_seq()
                try:
                    self._request(make(seq), seq, self.config.reply_timeout_s)
                except _PortGoneError:
                    break
        self._close_port()
        self._started = False
        self._phase = _Phase.CLOSED

    def __enter__(self) -> McuLink:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def state(self) -> LinkState:
        if not self._started:
            return LinkState.CLOSED
        if self._phase is not _Phase.RUN:
            return LinkState.LOST
        if self._counts.consecutive_misses >= self.config.degraded_after:
            return LinkState.DEGRADED
        return LinkState.OK

    def stats(self) -> LinkStats:
        c = self._counts
        rtts = list(c.rtts)
        return LinkStats(
            state=self.state, commands=c.commands, replies=c.replies, misses=c.misses,
            consecutive_misses=c.consecutive_misses, stale_replies=c.stale_replies,
            error_replies=c.error_replies, crc_errors=self._parser.counters.crc_errors,
            framing_errors=self._parser.counters.framing_errors, reconnects=c.reconnects,
            mcu_resets=c.mcu_resets, rtt_last_s=rtts[-1] if rtts else None,
            rtt_p50_s=percentile(rtts, 50) if rtts else None,
            rtt_p99_s=percentile(rtts, 99) if rtts else None,
            rtt_max_s=max(rtts) if rtts else None, mcu=self._last_report,
        )

    # -- replies ---------------------------------------------------------------------------

    def _report(
        self, st: fr.Status, *, ok: bool, rtt: float | None, seq: int, error: str | None
    ) -> McuStatus:
        self._last_status = st
        report = McuStatus.from_status(st, ok=ok, rtt_s=rtt, seq=seq, state=self.state,
                                       error=error)
        self._last_report = report
        return report

    def _stale(self, error: str) -> McuStatus:
        last = self._last_report
        if last is None:
            return McuStatus.unknown(self.state, error)
        return replace(last, ok=False, rtt_s=None, seq=None, fresh=False, error=error,
                       link_state=self.state)

    def _not_running(self) -> McuStatus:
        if self._phase is _Phase.CLOSED:
            wait_s = max(0.0, self._next_open_s - self._clock())
            return self._stale(f"link lost, reopening {self.port} in {wait_s:.2f} s")
        return self._stale(f"link recovering ({self._phase.value})")

    def _miss(self, seq: int) -> McuStatus:
        c = self._counts
        c.misses += 1
        c.consecutive_misses += 1
        if c.consecutive_misses == self.config.degraded_after:
            log.warning("MCU link degraded: %d consecutive misses", c.consecutive_misses)
        if c.consecutive_misses >= self.config.lost_after:
            self._lose(f"{c.consecutive_misses} consecutive misses", zero_first=True)
        return self._stale(f"no reply to SET_DUTY seq {seq}")

    def _on_error(self, reply: fr.ErrorReply, seq: int, rtt: float) -> McuStatus:
        self._counts.error_replies += 1
        name = fr.code_name(fr.ErrorCode, reply.code)
        if reply.code == fr.ErrorCode.NOT_ARMED and self._expect_armed:
            # We believed it armed: a command-watchdog expiry or an MCU reset. Find out.
            log.warning("MCU answered NOT_ARMED while armed: probing its status")
            self._phase = _Phase.PROBE
        if reply.code == fr.ErrorCode.NOT_ARMED:
            self._expect_armed = False
            last = self._stale(f"MCU error {name}")
            return replace(last, duty=0.0, armed=False, rtt_s=rtt, seq=seq)
        return replace(self._stale(f"MCU error {name}"), rtt_s=rtt, seq=seq)

    def _on_fault(self, st: fr.Status) -> None:
        if st.fault == fr.FaultCode.COMM_TIMEOUT and self._expect_armed:
            log.warning("MCU command watchdog expired (no frame for its timeout): disarmed")
            self._expect_armed = False
            if self.config.rearm_after_comm_timeout:
                self._phase = _Phase.ARM

    def _mcu_reset_seen(self, st: fr.Status, probing: bool = False) -> bool:
        """Uptime going back or a latched WATCHDOG_RESET means the MCU rebooted; so does an
        MCU found disarmed with no fault after it refused a duty we sent while armed (only a
        reboot or a DISARM, which we did not send, disarms without a fault)."""
        last = self._last_status
        went_back = last is not None and st.uptime_ms < last.uptime_ms
        silent_reboot = probing and not st.armed and st.fault == fr.FaultCode.NONE
        if went_back or silent_reboot or st.fault == fr.FaultCode.WATCHDOG_RESET:
            self._counts.mcu_resets += 1
            log.warning(
                "MCU reset detected (uptime %s -> %d ms, reset cause 0x%02x, fault %s): "
                "handshaking again", last.uptime_ms if last else None, st.uptime_ms,
                st.reset_cause, fr.code_name(fr.FaultCode, st.fault),
            )
            self._expect_armed = False
            self._phase = _Phase.HELLO
            self._last_status = None
            return True
        return False

    # -- recovery --------------------------------------------------------------------------

    def _lose(self, reason: str, zero_first: bool = False) -> None:
        log.warning("MCU link lost: %s", reason)
        if zero_first:
            # If our frames still reach the MCU, do not leave it driving the last duty.
            for make in (lambda s: fr.encode_set_duty(s, 0), fr.encode_disarm):
                with contextlib.suppress(_PortGoneError):
                    self._write(make(self._next_seq()))
        self._close_port()
        self._phase = _Phase.CLOSED
        self._expect_armed = False
        self._counts.consecutive_misses = 0
        self._next_open_s = self._clock() + self._backoff_s
        self._backoff_s = min(self._backoff_s * 2.0, self.config.backoff_max_s)

    def _after_open(self) -> None:
        self._parser.reset()
        with contextlib.suppress(*IO_ERRORS):
            assert self._ser is not None
            self._ser.reset_input_buffer()
        self._phase = _Phase.HELLO
        self._counts.recovery_misses = 0
        self._last_status = None

    def _recover_step(self, wait_s: float) -> None:
        """One bounded step of (re)establishing the link: at most one request."""
        cfg = self.config
        if self._phase is _Phase.CLOSED:
            if self._clock() < self._next_open_s:
                return
            try:
                self._ser = open_serial(self.port, cfg.baud)
            except McuLinkError as exc:
                log.debug("reopen failed: %s", exc)
                self._next_open_s = self._clock() + self._backoff_s
                self._backoff_s = min(self._backoff_s * 2.0, cfg.backoff_max_s)
                return
            log.info("reopened %s", self.port)
            self._counts.reconnects += 1
            self._after_open()
            return
        phase = self._phase
        seq = self._next_seq()
        request = {
            _Phase.HELLO: lambda: fr.encode_hello(seq),
            _Phase.TIMEOUT: lambda: fr.encode_set_timeout(seq, cfg.watchdog_timeout_ms or 200),
            _Phase.ARM: lambda: fr.encode_arm(seq),
            _Phase.PROBE: lambda: fr.encode_get_status(seq),
        }[phase]()
        reply, _ = self._request(request, seq, wait_s)
        if reply is None or isinstance(reply, fr.ErrorReply):
            self._counts.recovery_misses += 1
            if self._counts.recovery_misses >= cfg.lost_after * 4 and phase is not _Phase.HELLO:
                self._lose(f"no progress in {phase.value}")
            return
        self._counts.recovery_misses = 0
        if phase is _Phase.HELLO and isinstance(reply, fr.Ident):
            self._on_ident(reply)
        elif isinstance(reply, fr.Status):
            if phase is _Phase.PROBE and self._mcu_reset_seen(reply, probing=True):
                return
            self._last_status = reply
            self._last_report = McuStatus.from_status(
                reply, ok=False, rtt_s=None, seq=seq, state=LinkState.LOST, error=phase.value
            )
            if phase is _Phase.TIMEOUT:
                self._phase = _Phase.ARM if cfg.auto_arm else _Phase.RUN
            elif phase is _Phase.ARM and reply.armed:
                self._expect_armed = True
                self._backoff_s = cfg.backoff_initial_s
                self._phase = _Phase.RUN
                log.info("MCU armed on %s", self.port)
            elif phase is _Phase.PROBE:
                fault = fr.code_name(fr.FaultCode, reply.fault)
                log.warning("MCU disarmed itself (fault %s): needs arm()", fault)
                rearm = reply.fault == fr.FaultCode.COMM_TIMEOUT and cfg.rearm_after_comm_timeout
                self._phase = _Phase.ARM if rearm else _Phase.RUN

    def _on_ident(self, ident: fr.Ident) -> None:
        if ident.protocol_version != fr.PROTOCOL_VERSION:
            self._close_port()
            self._started = False
            self._phase = _Phase.CLOSED
            raise WrongFirmwareError(
                f"wrong firmware or protocol version on {self.port}: the MCU speaks protocol "
                f"version {ident.protocol_version} (firmware {ident.fw_major}.{ident.fw_minor}), "
                f"this host speaks version {fr.PROTOCOL_VERSION}; flash the matching firmware "
                f"(make -C firmware upload PORT=...)"
            )
        causes = [c.name for c in fr.ResetCause if ident.reset_cause & c] or ["none"]
        log.info(
            "MCU on %s: protocol %d, firmware %d.%d, timeout %d ms, duty_max %d, reset cause %s",
            self.port, ident.protocol_version, ident.fw_major, ident.fw_minor,
            ident.timeout_ms, ident.duty_max, "+".join(causes),
        )
        self.ident = ident
        cfg = self.config
        if cfg.watchdog_timeout_ms is not None:
            self._phase = _Phase.TIMEOUT
        else:
            self._phase = _Phase.ARM if cfg.auto_arm else _Phase.RUN

    # -- I/O -------------------------------------------------------------------------------

    def _simple(self, type_: int) -> McuStatus:
        if self._ser is None or self._phase is _Phase.CLOSED:
            return self._not_running()
        seq = self._next_seq()
        try:
            reply, rtt = self._request(fr.encode(seq, type_), seq, self.config.reply_timeout_s)
        except _PortGoneError as exc:
            self._lose(f"port failed: {exc}")
            return self._not_running()
        if not isinstance(reply, fr.Status):
            return self._stale(f"no STATUS for {fr.MsgType(type_).name}")
        if self._mcu_reset_seen(reply):
            return self._report(reply, ok=False, rtt=rtt, seq=seq, error="MCU reset")
        if type_ == fr.MsgType.ARM and reply.armed:
            self._expect_armed = True
            if self._phase is _Phase.PROBE:
                self._phase = _Phase.RUN
        elif type_ == fr.MsgType.DISARM:
            self._expect_armed = False
        return self._report(reply, ok=reply.fault == 0, rtt=rtt, seq=seq, error=None)

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def _close_port(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(*IO_ERRORS):
                ser.close()

    def _write(self, data: bytes) -> None:
        if self._ser is None:
            raise _PortGoneError("port closed")
        try:
            self._ser.write(data)
        except IO_ERRORS as exc:
            raise _PortGoneError(str(exc)) from exc

    def _read_frames(self) -> list[fr.Frame]:
        assert self._ser is not None
        try:
            data = self._ser.read(4096)
        except IO_ERRORS as exc:
            raise _PortGoneError(str(exc)) from exc
        return self._parser.feed(data, self._clock())

    def _request(
        self, data: bytes, seq: int, wait_s: float
    ) -> tuple[fr.Reply | None, float | None]:
        """Drain stale input, send `data`, wait up to `wait_s` for the reply with `seq`."""
        if self._ser is None:
            raise _PortGoneError("port closed")
        ser = self._ser
        try:
            fd = ser.fileno()
            waiting = ser.in_waiting
        except IO_ERRORS as exc:
            raise _PortGoneError(str(exc)) from exc
        if waiting:
            self._counts.stale_replies += len(self._read_frames())
        t_send = self._clock()
        self._write(data)
        deadline = t_send + wait_s
        while True:
            remaining = deadline - self._clock()
            if remaining <= 0:
                return None, None
            try:
                ready, _, _ = select.select([fd], [], [], remaining)
            except (OSError, ValueError) as exc:
                raise _PortGoneError(str(exc)) from exc
            if not ready:
                continue
            for f in self._read_frames():
                if f.seq != seq or f.type < 0x80:
                    self._counts.stale_replies += 1
                    continue
                try:
                    reply = fr.decode_reply(f)
                except fr.FrameError as exc:
                    log.debug("undecodable reply: %s", exc)
                    continue
                rtt = self._clock() - t_send
                self._counts.replies += 1
                self._counts.rtts.append(rtt)
                return reply, rtt
