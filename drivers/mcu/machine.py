"""`LinkMachine`: the host side of the MCU protocol as an I/O-free state machine.

No port, no clock, no sleeping: the machine is driven by its caller (`McuLink`, or a test)
with the bytes received and the time they came, and it answers with a `Step` saying what to do
next: bytes to write, until when to wait for a reply, to open or close the port, or that the
operation is done (with the `McuStatus` to report). It is the host's twin of the firmware's
proto.c and of the simulator's McuModel.

An operation (`command`, `simple`, `recover`, `close`) is written as a generator that yields
what it needs from the outside (`_Req`: a request and its wait; `_Write`: bytes to write without
waiting; `_Open`/`_Close`: the port) and gets the answer back. The driver loop is:

    step = machine.command(duty, now)
    while not step.finished:
        if step.close_port: close it
        if step.open_port: try to open it -> step = machine.opened(ok, now); continue
        if step.send: write it (failure -> step = machine.port_failed(reason, now); continue)
        if step.wait_until_s is None: step = machine.resume(now); continue
        wait for bytes until step.wait_until_s:
            bytes -> step = machine.receive(data, now) (None: keep waiting)
            time up -> step = machine.expire(now)

Only `WrongFirmwareError` escapes an operation (from `receive`, when IDENT names another
protocol version); `_PortGoneError` escapes `port_failed` only from `recover` (connect()
reports it).
"""

from __future__ import annotations

import enum
import logging
from collections import deque
from collections.abc import Generator
from dataclasses import dataclass, replace

from drivers.mcu import frame as fr
from drivers.mcu.errors import WrongFirmwareError
from drivers.mcu.stats import LinkCounters, LinkStats, snapshot
from drivers.mcu.status import LinkState, McuStatus

log = logging.getLogger("drivers.mcu.link")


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


class Phase(enum.Enum):
    CLOSED = "closed"  # port closed, reopen after the back-off
    HELLO = "hello"
    TIMEOUT = "set_timeout"
    ARM = "arm"
    PROBE = "probe"  # an unexpected NOT_ARMED: GET_STATUS to learn why
    RUN = "run"


# --- what an operation asks of the outside ------------------------------------------------


@dataclass(frozen=True)
class _Req:
    data: bytes
    seq: int
    wait_s: float


@dataclass(frozen=True)
class _Write:
    data: bytes


@dataclass(frozen=True)
class _Open:
    pass


@dataclass(frozen=True)
class _Close:
    pass


_Need = _Req | _Write | _Open | _Close
_Reply = tuple[fr.Reply | None, float | None]
Op = Generator[_Need, object, McuStatus | None]


@dataclass(frozen=True)
class Step:
    """What the driver does next (in this order): close the port, open it, write `send`, wait
    until `wait_until_s` (None: call `resume` at once). `finished`: the operation is over and
    `result` is its report (None for `recover` and `close`)."""

    send: bytes = b""
    wait_until_s: float | None = None
    open_port: bool = False
    close_port: bool = False
    finished: bool = False
    result: McuStatus | None = None


class LinkMachine:
    def __init__(self, config: McuLinkConfig | None = None, port_name: str = "the MCU port"):
        self.config = config or McuLinkConfig()
        self.port_name = port_name
        self.parser = fr.FrameParser(self.config.inter_byte_timeout_s)
        self.counts = LinkCounters(rtts=deque(maxlen=self.config.rtt_window))
        self.ident: fr.Ident | None = None
        self.phase = Phase.CLOSED
        self.started = False
        self._seq = 0
        self._now = 0.0
        self._next_open_s = 0.0
        self._backoff_s = self.config.backoff_initial_s
        self._last_status: fr.Status | None = None
        self._last_report: McuStatus | None = None
        self._expect_armed = False
        self._op: Op | None = None
        self._pending: _Req | None = None
        self._pending_sent_s = 0.0

    # -- state -----------------------------------------------------------------------------

    @property
    def state(self) -> LinkState:
        if not self.started:
            return LinkState.CLOSED
        if self.phase is not Phase.RUN:
            return LinkState.LOST
        if self.counts.consecutive_misses >= self.config.degraded_after:
            return LinkState.DEGRADED
        return LinkState.OK

    @property
    def busy(self) -> bool:
        return self._op is not None

    def stats(self) -> LinkStats:
        pc = self.parser.counters
        return snapshot(self.counts, self.state, pc.crc_errors, pc.framing_errors,
                        self._last_report)

    def next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    # -- operations (each returns its first Step) ------------------------------------------

    def start(self, now_s: float) -> None:
        """The port was opened by connect(): handshake from HELLO."""
        self._now = now_s
        self.started = True
        self._after_open()

    def command(self, duty: float, now_s: float) -> Step:
        """One SET_DUTY (duty 0..1, already validated) or one step of recovery."""
        return self._begin(self._op_command(duty), now_s)

    def simple(self, type_: int, now_s: float) -> Step:
        """ARM, DISARM or GET_STATUS: one request, bounded wait."""
        return self._begin(self._op_simple(type_), now_s)

    def recover(self, wait_s: float, now_s: float) -> Step:
        """One bounded step of (re)establishing the link (connect() polls this)."""
        return self._begin(self._op_recover(wait_s), now_s)

    def close(self, now_s: float) -> Step:
        """SET_DUTY 0 and DISARM, best effort, then close the port."""
        return self._begin(self._op_close(), now_s)

    # -- events from the driver ------------------------------------------------------------

    def receive(self, data: bytes, now_s: float) -> Step | None:
        """Bytes read from the port at `now_s`. A Step when they end the wait, else None."""
        self._now = now_s
        pending = self._pending
        matched: _Reply | None = None
        for f in self.parser.feed(data, now_s):
            if pending is None or matched is not None or f.seq != pending.seq or f.type < 0x80:
                self.counts.stale_replies += 1
                continue
            try:
                reply = fr.decode_reply(f)
            except fr.FrameError as exc:
                log.debug("undecodable reply: %s", exc)
                continue
            rtt = now_s - self._pending_sent_s
            self.counts.replies += 1
            self.counts.rtts.append(rtt)
            matched = (reply, rtt)
        if matched is None:
            return None
        return self._advance(matched)

    def expire(self, now_s: float) -> Step:
        """The wait of the current Step is over with no reply."""
        self._now = now_s
        if self._pending is not None:
            return self._advance((None, None))
        return self._advance(None)

    def resume(self, now_s: float) -> Step:
        """A Step without a wait was carried out (bytes written, port closed)."""
        self._now = now_s
        return self._advance(None)

    def opened(self, ok: bool, now_s: float) -> Step:
        """The port the Step asked for was opened (`ok`) or could not be."""
        self._now = now_s
        return self._advance(ok)

    def port_failed(self, reason: str, now_s: float) -> Step:
        """Writing or reading the port failed (device gone)."""
        self._now = now_s
        return self._advance(_PortGoneError(reason))

    # -- the driver of the generators ------------------------------------------------------

    def _begin(self, op: Op, now_s: float) -> Step:
        if self._op is not None:
            self._op.close()
        self._now = now_s
        self._op = op
        self._pending = None
        return self._advance(None, first=True)

    def _advance(self, value: object, first: bool = False) -> Step:
        op = self._op
        if op is None:
            return Step(finished=True)
        self._pending = None
        try:
            if first:
                need = next(op)
            elif isinstance(value, _PortGoneError):
                need = op.throw(value)
            else:
                need = op.send(value)
        except StopIteration as stop:
            self._op = None
            return Step(finished=True, result=stop.value)
        except BaseException:
            self._op = None
            raise
        if isinstance(need, _Req):
            self._pending = need
            self._pending_sent_s = self._now
            return Step(send=need.data, wait_until_s=self._now + need.wait_s)
        if isinstance(need, _Write):
            return Step(send=need.data)
        if isinstance(need, _Open):
            return Step(open_port=True)
        return Step(close_port=True)

    # -- operation bodies ------------------------------------------------------------------

    def _op_command(self, duty: float) -> Op:
        self.counts.commands += 1
        if self.phase is not Phase.RUN:
            try:
                yield from self._recover_step(self.config.reply_timeout_s)
            except _PortGoneError as exc:
                yield from self._lose(f"port failed: {exc}")
            return self._not_running()
        raw = round(duty * fr.DUTY_FULL)
        seq = self.next_seq()
        try:
            reply, rtt = yield from self._request(fr.encode_set_duty(seq, raw), seq,
                                                  self.config.reply_timeout_s)
        except _PortGoneError as exc:
            yield from self._lose(f"port failed: {exc}")
            return self._not_running()
        if reply is None:
            return (yield from self._miss(seq))
        self.counts.consecutive_misses = 0
        if isinstance(reply, fr.ErrorReply):
            assert rtt is not None
            return self._on_error(reply, seq, rtt)
        if not isinstance(reply, fr.Status):
            return (yield from self._miss(seq))  # IDENT for a SET_DUTY: not ours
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

    def _op_simple(self, type_: int) -> Op:
        if self.phase is Phase.CLOSED:
            return self._not_running()
        seq = self.next_seq()
        try:
            reply, rtt = yield from self._request(fr.encode(seq, type_), seq,
                                                  self.config.reply_timeout_s)
        except _PortGoneError as exc:
            yield from self._lose(f"port failed: {exc}")
            return self._not_running()
        if not isinstance(reply, fr.Status):
            return self._stale(f"no STATUS for {fr.MsgType(type_).name}")
        if self._mcu_reset_seen(reply):
            return self._report(reply, ok=False, rtt=rtt, seq=seq, error="MCU reset")
        if type_ == fr.MsgType.ARM and reply.armed:
            self._expect_armed = True
            if self.phase is Phase.PROBE:
                self.phase = Phase.RUN
        elif type_ == fr.MsgType.DISARM:
            self._expect_armed = False
        return self._report(reply, ok=reply.fault == 0, rtt=rtt, seq=seq, error=None)

    def _op_recover(self, wait_s: float) -> Op:
        yield from self._recover_step(wait_s)
        return None

    def _op_close(self) -> Op:
        if self.phase is not Phase.CLOSED:
            for make in (lambda s: fr.encode_set_duty(s, 0), fr.encode_disarm):
                seq = self.next_seq()
                try:
                    yield from self._request(make(seq), seq, self.config.reply_timeout_s)
                except _PortGoneError:
                    break
        yield _Close()
        self.started = False
        self.phase = Phase.CLOSED
        return None

    def _request(self, data: bytes, seq: int, wait_s: float) -> Generator[_Need, object, _Reply]:
        answer = yield _Req(data, seq, wait_s)
        assert isinstance(answer, tuple)
        return answer  # type: ignore[return-value]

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
        if self.phase is Phase.CLOSED:
            wait_s = max(0.0, self._next_open_s - self._now)
            return self._stale(f"link lost, reopening {self.port_name} in {wait_s:.2f} s")
        return self._stale(f"link recovering ({self.phase.value})")

    def _miss(self, seq: int) -> Generator[_Need, object, McuStatus]:
        c = self.counts
        c.misses += 1
        c.consecutive_misses += 1
        if c.consecutive_misses == self.config.degraded_after:
            log.warning("MCU link degraded: %d consecutive misses", c.consecutive_misses)
        if c.consecutive_misses >= self.config.lost_after:
            yield from self._lose(f"{c.consecutive_misses} consecutive misses", zero_first=True)
        return self._stale(f"no reply to SET_DUTY seq {seq}")

    def _on_error(self, reply: fr.ErrorReply, seq: int, rtt: float) -> McuStatus:
        self.counts.error_replies += 1
        name = fr.code_name(fr.ErrorCode, reply.code)
        if reply.code == fr.ErrorCode.NOT_ARMED and self._expect_armed:
            # We believed it armed: a command-watchdog expiry or an MCU reset. Find out.
            log.warning("MCU answered NOT_ARMED while armed: probing its status")
            self.phase = Phase.PROBE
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
                self.phase = Phase.ARM

    def _mcu_reset_seen(self, st: fr.Status, probing: bool = False) -> bool:
        """Uptime going back or a latched WATCHDOG_RESET means the MCU rebooted; so does an
        MCU found disarmed with no fault after it refused a duty we sent while armed (only a
        reboot or a DISARM, which we did not send, disarms without a fault)."""
        last = self._last_status
        went_back = last is not None and st.uptime_ms < last.uptime_ms
        silent_reboot = probing and not st.armed and st.fault == fr.FaultCode.NONE
        if went_back or silent_reboot or st.fault == fr.FaultCode.WATCHDOG_RESET:
            self.counts.mcu_resets += 1
            log.warning(
                "MCU reset detected (uptime %s -> %d ms, reset cause 0x%02x, fault %s): "
                "handshaking again", last.uptime_ms if last else None, st.uptime_ms,
                st.reset_cause, fr.code_name(fr.FaultCode, st.fault),
            )
            self._expect_armed = False
            self.phase = Phase.HELLO
            self._last_status = None
            return True
        return False

    # -- recovery --------------------------------------------------------------------------

    def _lose(self, reason: str, zero_first: bool = False) -> Generator[_Need, object, None]:
        log.warning("MCU link lost: %s", reason)
        if zero_first:
            # If our frames still reach the MCU, do not leave it driving the last duty.
            for make in (lambda s: fr.encode_set_duty(s, 0), fr.encode_disarm):
                try:
                    yield _Write(make(self.next_seq()))
                except _PortGoneError:
                    break
        yield _Close()
        self.phase = Phase.CLOSED
        self._expect_armed = False
        self.counts.consecutive_misses = 0
        self._next_open_s = self._now + self._backoff_s
        self._backoff_s = min(self._backoff_s * 2.0, self.config.backoff_max_s)

    def _after_open(self) -> None:
        self.parser.reset()
        self.phase = Phase.HELLO
        self.counts.recovery_misses = 0
        self._last_status = None

    def _recover_step(self, wait_s: float) -> Generator[_Need, object, None]:
        """One bounded step of (re)establishing the link: at most one request."""
        cfg = self.config
        if self.phase is Phase.CLOSED:
            if self._now < self._next_open_s:
                return
            ok = yield _Open()
            if not ok:
                self._next_open_s = self._now + self._backoff_s
                self._backoff_s = min(self._backoff_s * 2.0, cfg.backoff_max_s)
                return
            log.info("reopened %s", self.port_name)
            self.counts.reconnects += 1
            self._after_open()
            return
        phase = self.phase
        seq = self.next_seq()
        request = {
            Phase.HELLO: lambda: fr.encode_hello(seq),
            Phase.TIMEOUT: lambda: fr.encode_set_timeout(seq, cfg.watchdog_timeout_ms or 200),
            Phase.ARM: lambda: fr.encode_arm(seq),
            Phase.PROBE: lambda: fr.encode_get_status(seq),
        }[phase]()
        reply, _ = yield from self._request(request, seq, wait_s)
        if reply is None or isinstance(reply, fr.ErrorReply):
            self.counts.recovery_misses += 1
            if self.counts.recovery_misses >= cfg.lost_after * 4 and phase is not Phase.HELLO:
                yield from self._lose(f"no progress in {phase.value}")
            return
        self.counts.recovery_misses = 0
        if phase is Phase.HELLO and isinstance(reply, fr.Ident):
            self._on_ident(reply)
        elif isinstance(reply, fr.Status):
            if phase is Phase.PROBE and self._mcu_reset_seen(reply, probing=True):
                return
            self._last_status = reply
            self._last_report = McuStatus.from_status(
                reply, ok=False, rtt_s=None, seq=seq, state=LinkState.LOST, error=phase.value
            )
            if phase is Phase.TIMEOUT:
                self.phase = Phase.ARM if cfg.auto_arm else Phase.RUN
            elif phase is Phase.ARM and reply.armed:
                self._expect_armed = True
                self._backoff_s = cfg.backoff_initial_s
                self.phase = Phase.RUN
                log.info("MCU armed on %s", self.port_name)
            elif phase is Phase.PROBE:
                fault = fr.code_name(fr.FaultCode, reply.fault)
                log.warning("MCU disarmed itself (fault %s): needs arm()", fault)
                rearm = reply.fault == fr.FaultCode.COMM_TIMEOUT and cfg.rearm_after_comm_timeout
                self.phase = Phase.ARM if rearm else Phase.RUN

    def _on_ident(self, ident: fr.Ident) -> None:
        if ident.protocol_version != fr.PROTOCOL_VERSION:
            self.started = False
            self.phase = Phase.CLOSED
            raise WrongFirmwareError(
                f"wrong firmware or protocol version on {self.port_name}: the MCU speaks "
                f"protocol version {ident.protocol_version} (firmware {ident.fw_major}."
                f"{ident.fw_minor}), this host speaks version {fr.PROTOCOL_VERSION}; flash the "
                f"matching firmware (make -C firmware upload PORT=...)"
            )
        causes = [c.name for c in fr.ResetCause if ident.reset_cause & c] or ["none"]
        log.info(
            "MCU on %s: protocol %d, firmware %d.%d, timeout %d ms, duty_max %d, reset cause %s",
            self.port_name, ident.protocol_version, ident.fw_major, ident.fw_minor,
            ident.timeout_ms, ident.duty_max, "+".join(causes),
        )
        self.ident = ident
        cfg = self.config
        if cfg.watchdog_timeout_ms is not None:
            self.phase = Phase.TIMEOUT
        else:
            self.phase = Phase.ARM if cfg.auto_arm else Phase.RUN
