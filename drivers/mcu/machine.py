"""`LinkMachine`: the host side of the MCU protocol as an I/O-free state machine.

No port, no clock, no sleeping: the machine is driven by its caller (`McuLink`, or a test)
with the bytes received and the time they came, and it answers with a `Step` saying what to do
next: bytes to write, until when to wait for a reply, to open or close the port, or that the
operation is done (with the `McuStatus` to report). It is the host's twin of the firmware's
proto.c and of the simulator's McuModel.

An operation (`command`, `simple`, `recover`, `close`) is written as a generator that yields
what it needs from the outside (`_Req`: a request and its wait; `_Write`: bytes to write without
waiting; `_Open`/`_Close`: the port) and gets the answer back. The driver loop
(`drivers.mcu.transport.drive`, over a serial port or the virtual-time wire) is:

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
protocol version); `PortGoneError` escapes `port_failed` only from `recover` (connect()
reports it).
"""

from __future__ import annotations

import enum
import logging
from collections import deque
from collections.abc import Callable, Generator
from dataclasses import dataclass, replace

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.errors import WrongFirmwareError
from smactl.drivers.mcu.stats import LinkCounters, LinkStats, snapshot
from smactl.drivers.mcu.status import LinkState, McuStatus

log = logging.getLogger("smactl.drivers.mcu.link")


@dataclass(frozen=True)
class McuLinkConfig:
    baud: int = fr.DEFAULT_BAUD
    reply_timeout_s: float = 0.004  # wait per try before the next try (a new SEQ)
    command_budget_s: float = 0.012  # the whole command(): tries and recovery steps
    max_tries: int = 3  # requests without a reply per command()
    connect_timeout_s: float = 5.0  # total for connect(), Uno bootloader included
    hello_wait_s: float = 0.1  # wait per HELLO while connect() polls
    watchdog_timeout_ms: int | None = None  # SET_TIMEOUT at connect (20..2000), None: keep
    board_id: int | None = None  # the board to arm (IDENT); None: the one seen at first connect
    auto_arm: bool = True  # ARM in connect()
    # may the link ARM on its own (in a command(), while activated) when it finds the MCU not
    # armed; False: only an explicit ARM (`simple(ARM)`, McuLink.arm()) arms it
    allow_arm: bool = True
    degraded_after_s: float | None = None  # silence -> DEGRADED; None: 0.5 x MCU timeout
    lost_after_s: float | None = None  # silence -> LOST (re-handshake); None: 2.5 x timeout
    backoff_initial_s: float = 0.1  # reopening a port that failed
    backoff_max_s: float = 2.0
    rtt_window: int = 500
    inter_byte_timeout_s: float = fr.INTER_BYTE_TIMEOUT_S
    # PWM channels the host drives: 1, one tendon (`command`); 2, an antagonistic pair
    # (`command_pair`), which needs a board whose IDENT reports 2 channels (protocol v4): any
    # other is refused at the handshake (WrongFirmwareError), never driven on one channel
    channels: int = 1

    def __post_init__(self) -> None:
        if self.channels not in (1, 2):
            raise ValueError(f"channels={self.channels}: 1 (one tendon) or 2 (a pair)")
        t = self.watchdog_timeout_ms
        if t is not None and not fr.TIMEOUT_MIN_MS <= t <= fr.TIMEOUT_MAX_MS:
            raise ValueError(
                f"watchdog_timeout_ms={t} outside {fr.TIMEOUT_MIN_MS}..{fr.TIMEOUT_MAX_MS}"
            )
        if self.reply_timeout_s <= 0 or self.command_budget_s <= 0 or self.max_tries < 1:
            raise ValueError("reply_timeout_s, command_budget_s and max_tries must be positive")
        d, lost = self.degraded_after_s, self.lost_after_s
        if (d is not None and d <= 0) or (lost is not None and lost <= 0):
            raise ValueError("degraded_after_s and lost_after_s must be positive")
        if d is not None and lost is not None and lost < d:
            raise ValueError(f"lost_after_s={lost} is shorter than degraded_after_s={d}")


class PortGoneError(Exception):
    """The transport under the link failed (the device went): raised by a transport's I/O,
    handed to the machine by `port_failed`."""



class Phase(enum.Enum):
    CLOSED = "closed"  # port closed, reopen after the back-off
    HELLO = "hello"
    TIMEOUT = "set_timeout"
    RUN = "run"  # handshaken (identity checked); armed or not is `LinkMachine.armed`


# --- what an operation asks of the outside ------------------------------------------------


@dataclass(frozen=True)
class _Req:
    data: bytes
    seq: int
    wait_s: float
    kind: object  # tries of one request share a kind: a late reply to an earlier try counts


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
_Reply = tuple[fr.Reply | None, float | None, int]
Op = Generator[_Need, object, McuStatus | None]

DUTY_TOLERANCE = -(-fr.DUTY_FULL // fr.PWM_STEPS)  # one PWM step in duty units (0.01 %), 10
MAX_REQUESTS_PER_CALL = 8  # hard stop besides the time budget
MIN_TRY_S = 0.001  # no new try with less time than this left in the budget
IDENT_FRESH_S = 1.0  # ARM within this long of the IDENT that began the session, else HELLO again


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


def _foreign_ident(f: fr.Frame) -> fr.Ident | None:
    """An IDENT of another protocol version (v1's is 9 bytes): its first 4 bytes, so that the
    handshake refuses it by version with a message instead of hearing nothing."""
    p = f.payload
    if f.type != fr.MsgType.IDENT or len(p) < 4 or p[0] == fr.PROTOCOL_VERSION:
        return None
    return fr.Ident(protocol_version=p[0], fw_major=p[1], fw_minor=p[2], channels=p[3],
                    timeout_ms=0, duty_max=0, reset_cause=0, board_id=0)


class LinkMachine:
    def __init__(self, config: McuLinkConfig | None = None, port_name: str = "the MCU port"):
        self.config = config or McuLinkConfig()
        self.port_name = port_name
        self.parser = fr.FrameParser(self.config.inter_byte_timeout_s)
        self.counts = LinkCounters(rtts=deque(maxlen=self.config.rtt_window))
        self.ident: fr.Ident | None = None
        self.phase = Phase.CLOSED
        self.started = False
        # The caller's arming decision (`activate`/`deactivate`; the daemon's supervisor):
        # active, a command() may ARM an MCU it finds not armed; inactive, it never arms and
        # sends duty 0 whatever it is asked.
        self.active = True
        self.armed = False  # what the host believes: the MCU was armed by us and not since lost
        self.why_not_armed = "not armed yet"
        self.disarm_news = False  # this call found the MCU disarmed: report it, ARM next call
        # A duty was applied since the last ARM. A command-watchdog expiry before that (the
        # caller took longer than the timeout between connect() and its first command) lost
        # nothing (the output was at 0) and is re-armed in the same call, not reported.
        self._applied_since_arm = False
        self.board_id: int | None = self.config.board_id  # None until the first IDENT
        self.wrong_board: str | None = None  # why the board on the port is refused
        # The MCU booted after a brown-out (fault BROWNOUT): the link never arms it on its own;
        # only an explicit ARM (`simple(ARM)`, McuLink.arm()) does, and clears this.
        self.brownout_hold = False
        self._session: fr.HostSession | None = None  # from the IDENT (v3); None: no session
        self._fresh_session = False  # no STATUS seen yet in the session the last IDENT began
        # ARM only in a session whose IDENT (identity checked) is recent and which nothing but
        # the handshake has used yet: otherwise HELLO again first (`_may_arm`).
        self._session_used = True
        self._ident_s = 0.0
        self._probing = False  # HELLO after an unexpected NOT_ARMED: the IDENT says why
        self._seq = 0
        self._now = 0.0
        self._next_open_s = 0.0
        self._backoff_s = self.config.backoff_initial_s
        self._last_status: fr.Status | None = None
        self._last_report: McuStatus | None = None
        # Silence: from the first request that got no reply (since the last reply) to the end
        # of the latest unanswered try. Time the host itself spent elsewhere between calls
        # (a stall) is not counted against the link: the MCU's watchdog judges that one.
        self._silent_since_s: float | None = None
        self._silent_until_s = 0.0
        self._op: Op | None = None
        self._pending: _Req | None = None
        self._accepted: dict[int, float] = {}  # SEQ -> send time of the tries of one request
        self._sent_session: dict[int, int] = {}  # SEQ -> the session those tries carried (v3)
        self._accepted_kind: object = None
        self._call_end_s = 0.0
        self._try_wait_s = self.config.reply_timeout_s
        self._tries_left = 0
        self._requests_left = 0

    # -- state -----------------------------------------------------------------------------

    @property
    def timeout_s(self) -> float:
        """The MCU's command timeout: the one we set, else the one it reported."""
        ms = self.config.watchdog_timeout_ms or (self.ident.timeout_ms if self.ident else 200)
        return ms / 1000.0

    @property
    def degraded_after_s(self) -> float:
        d = self.config.degraded_after_s
        return d if d is not None else 0.5 * self.timeout_s

    @property
    def lost_after_s(self) -> float:
        lost = self.config.lost_after_s
        return lost if lost is not None else 2.5 * self.timeout_s

    @property
    def silent_s(self) -> float:
        """How long our requests have gone unanswered (0 when the latest got its reply)."""
        if self._silent_since_s is None:
            return 0.0
        return self._silent_until_s - self._silent_since_s

    @property
    def state(self) -> LinkState:
        if not self.started:
            return LinkState.CLOSED
        if self.wrong_board is not None:
            return LinkState.WRONG_BOARD
        if self.phase is not Phase.RUN:
            return LinkState.LOST
        if self.silent_s > self.degraded_after_s:
            return LinkState.DEGRADED
        if not self.armed:
            return LinkState.NOT_ARMED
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

    def next_auth(self) -> fr.Auth:
        """Session and the next counter for a command (v3). Without a session (before the
        IDENT) session 0, which the MCU refuses (BAD_SESSION): nothing is sent that way but a
        best-effort zero."""
        if self._session is None:
            return fr.Auth(0, 0)
        if self._session.ctr >= fr.CTR_MAX - MAX_REQUESTS_PER_CALL:
            self._lose_session("the session's counter is used up")
            return fr.Auth(0, 0)
        return self._session.next()

    # -- operations (each returns its first Step) ------------------------------------------

    def start(self, now_s: float) -> None:
        """The port was opened by connect(): handshake from HELLO."""
        self._now = now_s
        self.started = True
        self._after_open()

    def ready(self, arm: bool) -> bool:
        """Handshaken (and armed, if `arm`, unless a brown-out holds it): what connect() waits
        for."""
        return self.phase is Phase.RUN and (self.armed or not arm or self.brownout_hold)

    def activate(self) -> None:
        """From the next command() on, the link may ARM the MCU when it finds it not armed
        (after the identity check; never after a brown-out; never if `config.allow_arm` is
        False). No I/O."""
        self.active = True

    def deactivate(self) -> None:
        """From the next command() on, the link never arms the MCU and sends duty 0. No I/O."""
        self.active = False

    def command(self, duty: float, now_s: float) -> Step:
        """SET_DUTY (duty 0..1, already validated; 0 while deactivated), with the retries and
        recovery steps that fit the budget. It drives channel A; a v4 MCU turns B off."""
        return self._begin(self._op_command(duty, self.active and self.config.allow_arm),
                           now_s)

    def command_pair(self, duty_a: float, duty_b: float, now_s: float) -> Step:
        """SET_DUTY2 (v4; duties 0..1, already validated; both 0 while deactivated): both
        channels of an antagonistic pair in one frame, as `command` does for one."""
        return self._begin(
            self._op_command(duty_a, self.active and self.config.allow_arm, duty_b), now_s)

    def simple(self, type_: int, now_s: float) -> Step:
        """ARM, DISARM or GET_STATUS, with retries within the budget."""
        return self._begin(self._op_simple(type_), now_s)

    def recover(self, wait_s: float, now_s: float, allow_arm: bool = True) -> Step:
        """One request of (re)establishing the link, waiting up to `wait_s` (connect())."""
        return self._begin(self._op_recover(allow_arm), now_s, budget_s=wait_s, tries=1,
                           try_wait_s=wait_s)

    def close(self, now_s: float) -> Step:
        """SET_DUTY 0 and DISARM, best effort, then close the port."""
        return self._begin(self._op_close(), now_s, tries=2)

    # -- events from the driver ------------------------------------------------------------

    def receive(self, data: bytes, now_s: float) -> Step | None:
        """Bytes read from the port at `now_s`. A Step when they end the wait, else None."""
        self._now = now_s
        waiting = self._pending is not None
        matched: _Reply | None = None
        for f in self.parser.feed(data, now_s):
            sent_s = self._accepted.get(f.seq)
            if not waiting or matched is not None or sent_s is None or f.type < 0x80:
                self.counts.stale_replies += 1
                if f.type >= 0x80:
                    # A late reply (an earlier call's): the MCU got that command and answers;
                    # only the MCU sends reply types, so the link is not silent.
                    self._silent_since_s = None
                if f.type == fr.MsgType.IDENT:
                    self._late_ident(f)
                continue
            try:
                reply = fr.decode_reply(f)
            except fr.FrameError as exc:
                foreign = _foreign_ident(f)
                if foreign is None:
                    log.debug("undecodable reply: %s", exc)
                    continue
                reply = foreign  # refused by its version in _check_version
            rtt = now_s - sent_s
            self.counts.replies += 1
            self.counts.rtts.append(rtt)
            matched = (reply, rtt, f.seq)
        if matched is None:
            return None
        return self._advance(matched)

    def expire(self, now_s: float) -> Step:
        """The wait of the current Step is over with no reply."""
        self._now = now_s
        if self._pending is not None:
            return self._advance((None, None, self._pending.seq))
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
        return self._advance(PortGoneError(reason))

    # -- the driver of the generators ------------------------------------------------------

    def _begin(
        self, op: Op, now_s: float, budget_s: float | None = None, tries: int | None = None,
        try_wait_s: float | None = None,
    ) -> Step:
        if self._op is not None:
            self._op.close()
        cfg = self.config
        self._now = now_s
        self._op = op
        self._pending = None
        self._accepted = {}
        self._sent_session = {}
        self._accepted_kind = None
        self._call_end_s = now_s + (cfg.command_budget_s if budget_s is None else budget_s)
        self._tries_left = cfg.max_tries if tries is None else tries
        self._try_wait_s = cfg.reply_timeout_s if try_wait_s is None else try_wait_s
        self._requests_left = MAX_REQUESTS_PER_CALL
        self.disarm_news = False
        return self._advance(None, first=True)

    def _advance(self, value: object, first: bool = False) -> Step:
        op = self._op
        if op is None:
            return Step(finished=True)
        self._pending = None
        try:
            if first:
                need = next(op)
            elif isinstance(value, PortGoneError):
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
            if need.kind != self._accepted_kind:
                self._accepted, self._accepted_kind = {}, need.kind
                self._sent_session = {}
            self._accepted[need.seq] = self._now
            if len(need.data) >= 4 + fr.AUTH_LEN + 2 and need.data[3] != fr.MsgType.HELLO:
                self._sent_session[need.seq] = int.from_bytes(need.data[4:8], "little")
            self._pending = need
            return Step(send=need.data, wait_until_s=self._now + need.wait_s)
        if isinstance(need, _Write):
            return Step(send=need.data)
        if isinstance(need, _Open):
            return Step(open_port=True)
        return Step(close_port=True)

    # -- exchanges -------------------------------------------------------------------------

    def _can_try(self) -> bool:
        return (self._tries_left > 0 and self._requests_left > 0
                and self._call_end_s - self._now >= min(MIN_TRY_S, self._try_wait_s))

    def _exchange(
        self, make: Callable[[int], bytes], kind: object
    ) -> Generator[_Need, object, _Reply]:
        """One try: a request with a new SEQ; (reply or None, rtt, seq). A reply to an earlier
        try of the same `kind` in this call is taken too (they ask the same thing)."""
        seq = self.next_seq()
        wait_s = max(0.0, min(self._try_wait_s, self._call_end_s - self._now))
        self._requests_left -= 1
        answer = yield _Req(make(seq), seq, wait_s, kind)
        assert isinstance(answer, tuple)
        reply, rtt, got_seq = answer
        if reply is None:
            self._tries_left -= 1
            self.counts.retries += 1
            if self._silent_since_s is None:
                self._silent_since_s = self._accepted.get(seq, self._now)
            self._silent_until_s = self._now
        else:
            self._silent_since_s = None
        return reply, rtt, got_seq

    # -- operation bodies ------------------------------------------------------------------

    def _op_command(self, duty: float, allow_arm: bool, duty_b: float | None = None) -> Op:
        """One channel (`duty_b` None: SET_DUTY) or the pair (SET_DUTY2)."""
        self.counts.commands += 1
        raw = round(duty * fr.DUTY_FULL) if self.active else 0
        raw_b = round(duty_b * fr.DUTY_FULL) if self.active and duty_b is not None else 0
        sent_duty = False
        name = "SET_DUTY" if duty_b is None else "SET_DUTY2"

        def request(s: int) -> bytes:
            if duty_b is None:
                return fr.encode_set_duty(s, raw, self.next_auth())
            return fr.encode_set_duty2(s, raw, raw_b, self.next_auth())

        try:
            while True:
                yield from self._check_silence()
                if self.phase is Phase.CLOSED:
                    if not (yield from self._reopen()):
                        return self._not_running()
                    continue
                if not self._can_try():
                    break
                if self.phase is not Phase.RUN:
                    yield from self._handshake_step()
                    continue
                if not self.armed:
                    if allow_arm and not self.disarm_news and not self.brownout_hold:
                        yield from self._arm_step()
                        continue
                    return (yield from self._not_armed_status())
                sent_duty = True
                reply, rtt, seq = yield from self._exchange(request, (name, raw, raw_b))
                if reply is None or isinstance(reply, fr.Ident):
                    continue
                if isinstance(reply, fr.ErrorReply):
                    self._on_error(reply, seq)
                    if reply.code == fr.ErrorCode.BAD_ARG:  # a retry would get the same
                        return replace(self._stale(f"MCU error BAD_ARG for {name}"),
                                       rtt_s=rtt, seq=seq)
                    # NOT_ARMED or BAD_SESSION: HELLO (identity, a new session) next; STALE
                    # or a mangled frame: retry with a new counter
                    continue
                self.counts.consecutive_misses = 0
                report = self._duty_report(reply, raw, rtt, seq, raw_b)
                if not self.active and (duty > 0.0 or (duty_b or 0.0) > 0.0):
                    asked = f"{duty:.4f}" if duty_b is None else f"{duty:.4f}, {duty_b:.4f}"
                    report = replace(report, ok=False, error=report.error or (
                        f"link deactivated: duty 0 sent, not the {asked} asked"))
                return report
        except PortGoneError as exc:
            yield from self._lose_port(f"port failed: {exc}")
            return self._not_running()
        if sent_duty and self.phase is Phase.RUN:
            c = self.counts
            c.misses += 1
            c.consecutive_misses += 1
            tries = self.config.max_tries - self._tries_left
            return self._stale(f"no reply to {name} ({tries} tries)")
        return self._not_running()

    def _op_simple(self, type_: int) -> Op:
        if self.phase is Phase.CLOSED or (type_ == fr.MsgType.ARM and self.phase is not Phase.RUN):
            return self._not_running()  # never ARM a board whose IDENT we have not checked
        name = fr.MsgType(type_).name
        try:
            while self._can_try():
                if type_ == fr.MsgType.ARM and (self.phase is not Phase.RUN
                                                or not self._may_arm()):
                    if self.phase is Phase.RUN:
                        self._reidentify("an explicit ARM")
                    yield from self._handshake_step()  # HELLO: IDENT checked, a new session
                    if self.phase is Phase.CLOSED or self.wrong_board is not None:
                        return self._not_running()
                    continue
                reply, rtt, seq = yield from self._exchange(
                    lambda s: fr.encode_command(s, type_, self.next_auth()), name)
                if isinstance(reply, fr.ErrorReply):
                    self._on_error(reply, seq)
                    if self.phase is not Phase.RUN:
                        return self._not_running()
                if not isinstance(reply, fr.Status):
                    continue
                if self._mcu_reset_seen(reply):
                    return self._report(reply, ok=False, rtt=rtt, seq=seq, error="MCU reset")
                if type_ == fr.MsgType.ARM and reply.armed:
                    self._armed_now()
                    if self.brownout_hold:
                        log.info("MCU armed explicitly after a brown-out")
                    self.brownout_hold = False  # the caller's decision
                elif type_ == fr.MsgType.DISARM:
                    self.armed = False
                    self.why_not_armed = "disarmed by the host"
                return self._report(reply, ok=reply.fault == 0, rtt=rtt, seq=seq, error=None)
        except PortGoneError as exc:
            yield from self._lose_port(f"port failed: {exc}")
            return self._not_running()
        return self._stale(f"no STATUS for {name}")

    def _op_recover(self, allow_arm: bool) -> Op:
        if self.phase is Phase.CLOSED:
            yield from self._reopen()
        elif self.phase is not Phase.RUN:
            yield from self._handshake_step()
        elif not self.armed and allow_arm and not self.brownout_hold:
            yield from self._arm_step()
        return None

    def _op_close(self) -> Op:
        if self.phase is not Phase.CLOSED:
            for make, kind in ((lambda s: fr.encode_set_duty(s, 0, self.next_auth()), "zero"),
                               (lambda s: fr.encode_disarm(s, self.next_auth()), "disarm")):
                self._call_end_s = self._now + self._try_wait_s
                try:
                    yield from self._exchange(make, kind)
                except PortGoneError:
                    break
        yield _Close()
        self.started = False
        self.armed = False
        self.phase = Phase.CLOSED
        return None

    # -- steps -----------------------------------------------------------------------------

    def _handshake_step(self) -> Generator[_Need, object, None]:
        """HELLO or SET_TIMEOUT: one try."""
        cfg = self.config
        phase = self.phase
        make: Callable[[int], bytes] = {
            Phase.HELLO: fr.encode_hello,
            Phase.TIMEOUT: lambda s: fr.encode_set_timeout(s, cfg.watchdog_timeout_ms or 200,
                                                           self.next_auth()),
        }[phase]
        reply, rtt, seq = yield from self._exchange(make, phase)
        if reply is None:
            return
        if isinstance(reply, fr.ErrorReply):
            self._on_error(reply, seq)
            return
        if phase is Phase.HELLO and isinstance(reply, fr.Ident):
            self._on_ident(reply)
            if self.wrong_board is not None:
                yield from self._refuse_board()
        elif isinstance(reply, fr.Status):
            self._report(reply, ok=False, rtt=rtt, seq=seq, error=phase.value)
            if phase is Phase.TIMEOUT:
                self.phase = Phase.RUN

    def _refuse_board(self) -> Generator[_Need, object, None]:
        """Another board answers on our port: never arm it, do not hold its port; look again
        after the back-off (the right board may come back behind the name)."""
        log.error("%s", self.wrong_board)
        self.counts.wrong_board += 1
        self.armed = False
        self.why_not_armed = "another board answers on the port"
        yield _Close()
        self.phase = Phase.CLOSED
        self._next_open_s = self._now + self._backoff_s
        self._backoff_s = min(self._backoff_s * 2.0, self.config.backoff_max_s)

    def _may_arm(self) -> bool:
        """ARM only right after an identity check: in a session that an IDENT of our board
        began within IDENT_FRESH_S and that no command but the handshake's has used. A
        board swapped in behind the open port since (however it answers: a latched fault, an
        uptime above the last one seen, by a 1 in 2^32 chance even our session number) is
        then met by a HELLO, whose IDENT names it, before any ARM."""
        return (self._session is not None and not self._session_used
                and self._now - self._ident_s <= IDENT_FRESH_S)

    def _reidentify(self, why: str) -> None:
        log.info("HELLO before arming (%s): the board's identity is checked again", why)
        self._session = None
        self.phase = Phase.HELLO

    def _arm_step(self) -> Generator[_Need, object, None]:
        if not self._may_arm():
            self._reidentify("the session was used since its IDENT"
                             if self._session_used else "the IDENT is old")
            return
        reply, rtt, seq = yield from self._exchange(
            lambda s: fr.encode_arm(s, self.next_auth()), "ARM")
        if not isinstance(reply, fr.Status):
            if isinstance(reply, fr.ErrorReply):
                self._on_error(reply, seq)
            return
        if self._mcu_reset_seen(reply):
            return
        self._report(reply, ok=False, rtt=rtt, seq=seq, error="arming")
        if reply.armed:
            self._armed_now()

    def _not_armed_status(self) -> Generator[_Need, object, McuStatus]:
        """Not armed and the caller does not allow arming: GET_STATUS so the report is fresh."""
        why = f"MCU not armed ({self.why_not_armed}); arming not allowed by the caller"
        while self._can_try():
            reply, rtt, seq = yield from self._exchange(
                lambda s: fr.encode_get_status(s, self.next_auth()), "GET_STATUS")
            if isinstance(reply, fr.ErrorReply):
                self._on_error(reply, seq)
                if self.phase is not Phase.RUN:
                    return self._not_running()
            if not isinstance(reply, fr.Status):
                continue
            if self._mcu_reset_seen(reply):
                return self._report(reply, ok=False, rtt=rtt, seq=seq, error="MCU reset")
            if reply.armed:
                self._armed_now()  # armed by arm() meanwhile: the next call sends the duty
            return self._report(reply, ok=False, rtt=rtt, seq=seq, error=why)
        return self._stale(why)

    def _armed_now(self) -> None:
        if not self.armed:
            log.info("MCU armed on %s", self.port_name)
        self.armed = True
        self._applied_since_arm = False
        self.why_not_armed = ""
        self._backoff_s = self.config.backoff_initial_s

    # -- replies ---------------------------------------------------------------------------

    def _duty_report(
        self, reply: fr.Status, raw: int, rtt: float | None, seq: int, raw_b: int = 0
    ) -> McuStatus:
        if self._mcu_reset_seen(reply):
            return self._report(reply, ok=False, rtt=rtt, seq=seq, error="MCU reset")
        duty_max = self.ident.duty_max if self.ident else fr.DUTY_FULL
        expected = fr.applied_duty(raw, duty_max)
        expected_b = fr.applied_duty(raw_b, duty_max)  # SET_DUTY: channel B off (0)
        # STATUS reports the applied duty (ceiling, then the PWM's 1/1024 steps). Within one
        # PWM step of what the firmware would apply counts as applied: an MCU that reports the
        # exact duty (the simulator) is as right as one that reports its quantised ticks. The
        # same for channel B (v4), each under its own ceiling.
        ok = (reply.fault == fr.FaultCode.NONE
              and reply.duty <= duty_max and abs(reply.duty - expected) <= DUTY_TOLERANCE
              and reply.duty_b <= duty_max and abs(reply.duty_b - expected_b) <= DUTY_TOLERANCE)
        if reply.armed and not reply.fault:
            self._applied_since_arm = True
        error = None
        if reply.fault:
            error = fr.code_name(fr.FaultCode, reply.fault)
            self._on_fault(reply)
        elif reply.duty != expected:
            error = f"MCU applies duty {reply.duty}, commanded {expected}"
        elif reply.duty_b != expected_b:
            error = f"MCU applies duty_b {reply.duty_b}, commanded {expected_b}"
        return self._report(reply, ok=ok, rtt=rtt, seq=seq, error=error)

    def _report(
        self, st: fr.Status, *, ok: bool, rtt: float | None, seq: int, error: str | None
    ) -> McuStatus:
        self._last_status = st
        if self.phase is Phase.RUN:
            self._session_used = True  # a STATUS in RUN: the session served a command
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
        if self.wrong_board is not None:
            wait_s = max(0.0, self._next_open_s - self._now)
            return replace(self._stale(f"{self.wrong_board} (looking again in {wait_s:.2f} s)"),
                           armed=False, duty=0.0)
        if self.phase is Phase.CLOSED:
            wait_s = max(0.0, self._next_open_s - self._now)
            return self._stale(f"link lost, reopening {self.port_name} in {wait_s:.2f} s")
        return self._stale(f"link recovering ({self.phase.value})")

    def _on_error(self, reply: fr.ErrorReply, seq: int | None = None) -> None:
        """An ERROR reply to our request with SEQ `seq`."""
        self.counts.error_replies += 1
        if reply.code == fr.ErrorCode.STALE:
            # A counter not above the MCU's last in our session: a replayed or duplicated frame
            # (ours, or one with our SEQ byte). Counted; the retry carries a new counter. Never
            # answered with HELLO: that would reopen what the freshness rule closes.
            self.counts.stale_errors += 1
            log.warning("MCU answered STALE (a replayed or duplicated frame): retrying")
        if reply.code == fr.ErrorCode.BAD_SESSION:
            sent = self._sent_session.get(seq) if seq is not None else None
            if self._session is not None and sent is not None and sent != self._session.session:
                # The request carried a session a later IDENT of our board has replaced since
                # (two HELLO tries both answered, `_late_ident`): the MCU is in the session we
                # hold now, and the retry carries it.
                log.info("BAD_SESSION for a request of session 0x%08x, which our later HELLO "
                         "ended: retrying in session 0x%08x", sent, self._session.session)
                return
            self._lose_session("the MCU answered BAD_SESSION (it was reset, or another HELLO "
                               "began a new session)")
        if reply.code == fr.ErrorCode.NOT_ARMED:
            # We believed it armed: a command-watchdog expiry or an MCU reset. Find out.
            # Not back to RUN on a STATUS alone: the board that answers may not be ours
            # (swapped behind the port, with a latched fault and an uptime that look
            # plausible). HELLO checks its identity (its IDENT carries the fault) and begins a
            # new session before anything else.
            log.warning("MCU answered NOT_ARMED while armed: checking its identity (HELLO)")
            self.armed = False
            self.disarm_news = self._applied_since_arm
            self.why_not_armed = "it refused a duty"
            self._probing = True
            self._session = None
            self.phase = Phase.HELLO

    def _late_ident(self, f: fr.Frame) -> None:
        """An IDENT that answers an earlier HELLO try: the MCU began that session after the one
        we took (HELLOs are answered in order), so it is the MCU's session now, and the MCU is
        disarmed. Taken only from our board; anything else waits for BAD_SESSION."""
        try:
            ident = fr.decode_reply(f)
        except fr.FrameError:
            return
        if (not isinstance(ident, fr.Ident) or self._session is None
                or ident.protocol_version != fr.PROTOCOL_VERSION
                or ident.board_id != self.board_id or ident.session == self._session.session
                or ident.session == 0):
            return
        log.info("a late IDENT: the MCU began session 0x%08x after ours; taking it",
                 ident.session)
        self._session = fr.HostSession.from_ident(ident)
        self._session_used = True  # taken without a check of our own: HELLO before any ARM
        if self.armed:
            self.disarm_news = self._applied_since_arm
        self.armed = False
        self.why_not_armed = "a later HELLO disarmed it"

    def _lose_session(self, why: str) -> None:
        """Our session is gone: handshake again (HELLO: identity check, a new session)."""
        log.warning("MCU session lost: %s; handshaking again", why)
        self.counts.session_losses += 1
        self._session = None
        if self.armed:
            self.disarm_news = self._applied_since_arm
        self.armed = False
        self.why_not_armed = why
        if self.phase is not Phase.CLOSED:
            self.phase = Phase.HELLO

    def _note_fault(self, st: fr.Status) -> None:
        if st.fault == fr.FaultCode.BROWNOUT and not self.brownout_hold:
            self.brownout_hold = True
            log.error("MCU reports a brown-out (its supply sagged below the BOD level): not "
                      "re-arming it on my own; check the supply, then arm explicitly")

    def _on_fault(self, st: fr.Status) -> None:
        self._note_fault(st)
        if st.fault and not st.armed:
            name = fr.code_name(fr.FaultCode, st.fault)
            log.warning("MCU reports fault %s and is disarmed", name)
            self.armed = False
            self.disarm_news = self._applied_since_arm
            self.why_not_armed = f"the MCU disarmed itself (fault {name})"

    def _mcu_reset_seen(self, st: fr.Status) -> bool:
        """Uptime going back or a latched WATCHDOG_RESET means the MCU rebooted; so does an
        MCU found disarmed with no fault after it refused a duty we sent while armed (only a
        reboot or a DISARM, which we did not send, disarms without a fault)."""
        last = self._last_status
        went_back = last is not None and st.uptime_ms < last.uptime_ms
        boot_faults = (fr.FaultCode.WATCHDOG_RESET, fr.FaultCode.BROWNOUT)
        latched = st.fault in boot_faults and (
            last is None or last.fault != st.fault or self.armed)
        self._note_fault(st)
        if (went_back or latched) and self._fresh_session:
            # Seen in the first STATUS of a session begun after BAD_SESSION or a loss: the
            # reboot explains it; the IDENT was checked, nothing to handshake again.
            self._fresh_session = False
            self.counts.mcu_resets += 1
            log.warning("MCU had been reset (uptime %s -> %d ms, reset cause 0x%02x)",
                        last.uptime_ms if last else None, st.uptime_ms, st.reset_cause)
            self._last_status = st
            return False
        self._fresh_session = False
        if went_back or latched:
            self.counts.mcu_resets += 1
            log.warning(
                "MCU reset detected (uptime %s -> %d ms, reset cause 0x%02x, fault %s): "
                "handshaking again", last.uptime_ms if last else None, st.uptime_ms,
                st.reset_cause, fr.code_name(fr.FaultCode, st.fault),
            )
            self.armed = False
            self.disarm_news = True
            self.why_not_armed = "the MCU was reset"
            self.phase = Phase.HELLO
            self._last_status = st  # the new boot's first status
            return True
        return False

    # -- recovery --------------------------------------------------------------------------

    def _check_silence(self) -> Generator[_Need, object, None]:
        """No reply for `lost_after_s`: LOST. Zero and disarm the MCU in case our frames still
        reach it, then handshake again on the same port (reopening an Uno's port resets it;
        only a failing port is closed and reopened)."""
        if self.phase in (Phase.CLOSED, Phase.HELLO) or self.silent_s <= self.lost_after_s:
            return
        log.warning("MCU link lost: no reply for %.0f ms", 1e3 * self.silent_s)
        if self._session is not None:
            yield _Write(fr.encode_set_duty(self.next_seq(), 0, self.next_auth()))
            yield _Write(fr.encode_disarm(self.next_seq(), self.next_auth()))
        self.counts.losses += 1
        self.phase = Phase.HELLO
        self.armed = False
        self.disarm_news = True
        self.why_not_armed = "the link was lost"
        self._silent_since_s = None

    def _lose_port(self, reason: str) -> Generator[_Need, object, None]:
        log.warning("MCU link lost: %s", reason)
        yield _Close()
        self.counts.losses += 1
        self.phase = Phase.CLOSED
        self.armed = False
        self.why_not_armed = "the port was lost"
        self._next_open_s = self._now + self._backoff_s
        self._backoff_s = min(self._backoff_s * 2.0, self.config.backoff_max_s)

    def _reopen(self) -> Generator[_Need, object, bool]:
        if self._now < self._next_open_s:
            return False
        ok = yield _Open()
        if not ok:
            self._next_open_s = self._now + self._backoff_s
            self._backoff_s = min(self._backoff_s * 2.0, self.config.backoff_max_s)
            return False
        log.info("reopened %s", self.port_name)
        self.counts.reconnects += 1
        self._after_open()
        return True

    def _after_open(self) -> None:
        self.parser.reset()
        self._session = None
        self.phase = Phase.HELLO
        self.armed = False
        self._last_status = None
        self._silent_since_s = None

    def _check_version(self, ident: fr.Ident) -> None:
        pair = self.config.channels > 1
        why = ""
        if ident.protocol_version != fr.PROTOCOL_VERSION:
            why = (f"the MCU speaks protocol version {ident.protocol_version} (firmware "
                   f"{ident.fw_major}.{ident.fw_minor}), this host speaks version "
                   f"{fr.PROTOCOL_VERSION}")
            if pair:
                why += " (a tendon pair needs protocol 4's two PWM channels)"
        elif ident.channels < self.config.channels:
            # A pair on a board with one output would drive one tendon of two: refused.
            why = (f"a tendon pair needs {self.config.channels} PWM channels, the MCU reports "
                   f"{ident.channels} (firmware {ident.fw_major}.{ident.fw_minor})")
        if why:
            self.started = False
            self.phase = Phase.CLOSED
            raise WrongFirmwareError(
                f"wrong firmware or protocol version on {self.port_name}: {why}; flash the "
                f"firmware of protocol version {fr.PROTOCOL_VERSION} from this repository "
                f"(make -C firmware upload PORT={self.port_name})"
            )

    def _check_board(self, ident: fr.Ident) -> None:
        """Sets `wrong_board` (a message naming both ids) unless the IDENT is our board's."""
        got = ident.board_id
        if self.board_id is None:
            self.board_id = got
            log.info("MCU board id 0x%08x on %s (first seen: set mcu.board_id: 0x%08x in the "
                     "config to arm no other)", got, self.port_name, got)
        if got == self.board_id:
            if self.wrong_board is not None:
                log.info("board 0x%08x is back on %s", got, self.port_name)
            self.wrong_board = None
            return
        source = ("mcu.board_id in the config" if self.config.board_id is not None
                  else "the board seen at the first connect")
        self.wrong_board = (
            f"refusing to arm the MCU on {self.port_name}: board id 0x{got:08x} answers, "
            f"expected 0x{self.board_id:08x} ({source}); another board is behind this port "
            f"name (a reused port number behind a stale link?). Plug in the right board, or "
            f"set mcu.board_id: 0x{got:08x} if this board replaced it"
        )

    def _on_ident(self, ident: fr.Ident) -> None:
        self._check_version(ident)
        causes = [c.name for c in fr.ResetCause if ident.reset_cause & c] or ["none"]
        log.info(
            "MCU on %s: protocol %d, firmware %d.%d, board id 0x%08x, timeout %d ms, "
            "duty_max %d, reset cause %s", self.port_name, ident.protocol_version,
            ident.fw_major, ident.fw_minor, ident.board_id, ident.timeout_ms, ident.duty_max,
            "+".join(causes),
        )
        self._check_board(ident)
        if self.wrong_board is not None:
            return
        self.ident = ident
        self._session = fr.HostSession.from_ident(ident)
        self._session_used = False
        self._ident_s = self._now
        self._fresh_session = self._last_status is not None
        if self._probing:
            self._probing = False
            name = fr.code_name(fr.FaultCode, ident.fault)
            if ident.fault == fr.FaultCode.NONE:
                # Disarmed without a fault after refusing a duty we sent while armed: only a
                # reboot (or a DISARM, which we did not send) does that.
                self.counts.mcu_resets += 1
                self.why_not_armed = "the MCU was reset"
            else:
                self.why_not_armed = f"the MCU disarmed itself (fault {name})"
            log.warning("MCU not armed: %s", self.why_not_armed)
        self.armed = False  # HELLO disarmed it (v3)
        self.why_not_armed = self.why_not_armed or "not armed since the handshake"
        if ident.fault == fr.FaultCode.BROWNOUT and not self.brownout_hold:
            self.brownout_hold = True
            log.error("MCU on %s booted after a brown-out (fault BROWNOUT latched): not arming "
                      "it on my own; check the supply, then arm explicitly", self.port_name)
        if self.brownout_hold:
            self.why_not_armed = ("the MCU had a brown-out: check the supply, then arm it "
                                  "explicitly (the link does not re-arm after a brown-out)")
        self.phase = Phase.TIMEOUT if self.config.watchdog_timeout_ms is not None else Phase.RUN
