"""A virtual tendon-driver MCU speaking protocol v4 (`firmware/PROTOCOL.md`) on a real pty.

Two parts:
- `McuModel`: the firmware's behaviour as a pure state machine (bytes and a time in, reply
  bytes out; no I/O, no clock). It follows `firmware/proto.c` and the glue of
  `firmware/smactl_fw.c` step for step, and a differential test (tests/test_mcu_differential.py)
  holds it to the real code byte for byte:
  - a 1 ms clock as the firmware's Timer0 tick: times become integer milliseconds since boot,
    the inter-byte timeout drops a half frame when that clock has advanced by more than 5, the
    command watchdog trips when it has advanced by more than `timeout_ms` since the last
    accepted command, and both are checked at every tick, as `loop()` does;
  - the wire: the bytes of one `receive` arrive one UART byte time (10 bits at `baud`) apart,
    each handled (frame, reply) when it arrives, counters per frame;
  - the TX ring: a reply is queued whole or dropped (counted in `tx_dropped`) when the 64-byte
    ring (63 usable) lacks room; the UART drains it one byte time per byte, and the byte being
    sent and the one waiting in UDR0 have left the ring;
  - the RX ring cannot overflow here: the firmware's loop empties it far faster than 250000
    baud fills it, and a pty has no framing errors, so `rx_errors` stays 0 (as under simavr).
  Arming, the duty ceiling and PWM quantisation, sessions and the freshness rule (the boot
  epoch kept as the firmware keeps it in EEPROM), reply-typed frames, the hardware watchdog
  behind TEST_HANG, the board id, uptime, the reset cause and the faults it latches (BROWNOUT,
  WATCHDOG_RESET) are modelled too.
- `VirtualMcu`: a pty server around the model in a thread. The slave side is put in raw mode
  and reached through a symlink at a path the caller chooses, so the host talks to it with
  pyserial exactly as to a USB serial port. The applied duty is exposed (`duty`, `events`, a
  queue and a callback) so a plant can be driven by it; v4's channel B (`duty_b`, the events'
  `duty_b`) too, for an antagonistic pair.

Run standalone: ``smactl virtual-mcu --link /tmp/smactl-mcu`` (controller.cli.simulate).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import queue
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

from smactl.drivers.mcu import frame as fr

log = logging.getLogger(__name__)

NS_PER_MS = 1_000_000
TX_RING_BYTES = 63  # the firmware's 64-byte ring keeps one slot free
DEFAULT_BOARD_ID = 0x5EED0001


@dataclass(frozen=True)
class McuConfig:
    protocol_version: int = fr.PROTOCOL_VERSION
    fw_major: int = 0
    fw_minor: int = 4
    channels: int = fr.CHANNELS  # what IDENT reports (the v4 firmware: 2)
    duty_max: int = fr.DUTY_FULL  # compile-time ceiling, 0..10000
    timeout_ms: int = 200  # command watchdog at boot
    test_build: bool = False  # TEST_HANG answered (spins) instead of UNKNOWN_CMD
    hw_watchdog_s: float = 0.250
    boot_delay_s: float = 0.0  # bootloader time after a reset during which input is lost
    board_id: int = DEFAULT_BOARD_ID  # IDENT board_id (the firmware's EEPROM bytes 0-3)
    baud: int = fr.DEFAULT_BAUD  # wire time of a byte: 10 bits (8N1)
    tx_ring_bytes: int = TX_RING_BYTES
    epoch_stored: int = 0xFFFF  # EEPROM bytes 4-5 at power-up (erased): the first boot's epoch is 0

    def __post_init__(self) -> None:
        if not 0 <= self.board_id <= 0xFFFFFFFF:
            raise ValueError(f"board_id {self.board_id:#x} does not fit u32")
        if self.baud <= 0:
            raise ValueError(f"baud {self.baud} must be > 0")

    @property
    def byte_ns(self) -> int:
        return round(10 * 1e9 / self.baud)


class McuModel:
    """The firmware as a pure state machine. Times are seconds on any monotonic clock (or
    integer nanoseconds with the `_ns` methods, as the differential test uses)."""

    def __init__(
        self, config: McuConfig | None = None, now_s: float = 0.0,
        reset_cause: int = fr.ResetCause.PORF,
    ) -> None:
        self.config = config or McuConfig()
        self.epoch_stored = self.config.epoch_stored & 0xFFFF  # survives reboots, as EEPROM
        self.accepted: list[fr.Frame] | None = None  # a list: every command that passed freshness
        self.boot(now_s, reset_cause)

    # -- state ------------------------------------------------------------------------------

    def boot(self, now_s: float, reset_cause: int) -> None:
        self.boot_ns_(_ns(now_s), reset_cause)

    def boot_ns_(self, now_ns: int, reset_cause: int) -> None:
        """(Re)boot: output off, disarmed; a brown-out latches BROWNOUT, a watchdog reset
        WATCHDOG_RESET; the boot epoch goes one up (and is stored)."""
        self.boot_ns = now_ns
        self.now_ns = now_ns  # how far the model has run
        self.reset_cause = reset_cause & 0xFF
        # The 1 ms clock (integer ms); frames are handled from the callback, the moment the
        # parser finds them, as in the firmware (the counters in a reply are those of then).
        self.parser = fr.FrameParser(fr.INTER_BYTE_TIMEOUT_MS, on_frame=self._on_frame)
        self._at: tuple[int, int] = (0, now_ns)  # (ms, ns) of the byte or tick being handled
        self._out = bytearray()
        self.last_byte_ms = 0
        self.frames_ok = 0  # command frames only: reply-typed ones are dropped uncounted
        self.armed = False
        self.ticks = 0  # channel A: PWM high ticks of 1024
        self.duty = 0  # what those ticks give, 0.01 %
        self.ticks_b = 0  # channel B (v4): the same
        self.duty_b = 0
        self.clamped = False
        if reset_cause & fr.ResetCause.BORF:
            self.fault = fr.FaultCode.BROWNOUT
        elif reset_cause & fr.ResetCause.WDRF:
            self.fault = fr.FaultCode.WATCHDOG_RESET
        else:
            self.fault = fr.FaultCode.NONE
        self.epoch = (self.epoch_stored + 1) & 0xFFFF
        self.epoch_stored = self.epoch
        self.hellos = 0
        self.session = 0  # none until a HELLO
        self.last_ctr = 0
        self.timeout_ms = self.config.timeout_ms
        self.cmd_timeouts = 0
        self.last_rx_ms = 0
        self.tx_dropped = 0
        self.rx_errors = 0
        self.tx_busy_until_ns = now_ns
        self.hung_since_ns: int | None = None
        self.listening_ns = now_ns + _ns(self.config.boot_delay_s)

    @property
    def hung(self) -> bool:
        return self.hung_since_ns is not None

    def _ms(self, t_ns: int) -> int:
        return (t_ns - self.boot_ns) // NS_PER_MS

    def uptime_ms(self, now_s: float) -> int:
        return self._ms(_ns(now_s)) & 0xFFFFFFFF

    def status(self, now_s: float) -> fr.Status:
        return self._status(self._ms(_ns(now_s)))

    def _status(self, now_ms: int) -> fr.Status:
        flags = (
            (fr.FLAG_ARMED if self.armed else 0)
            | (fr.FLAG_FAULT if self.fault else 0)
            | (fr.FLAG_CLAMPED if self.clamped else 0)
        )
        c = self.parser.counters
        return fr.Status(
            flags=flags, fault=int(self.fault), duty=self.duty,
            uptime_ms=now_ms & 0xFFFFFFFF, frames_ok=self.frames_ok & 0xFFFF,
            crc_errors=c.crc_errors & 0xFFFF, framing_errors=c.framing_errors & 0xFFFF,
            cmd_timeouts=self.cmd_timeouts & 0xFFFF, reset_cause=self.reset_cause,
            tx_dropped=self.tx_dropped & 0xFFFF, rx_errors=self.rx_errors & 0xFFFF,
            duty_b=self.duty_b,
        )

    def ident(self) -> fr.Ident:
        cfg = self.config
        return fr.Ident(
            protocol_version=cfg.protocol_version, fw_major=cfg.fw_major,
            fw_minor=cfg.fw_minor, channels=cfg.channels, timeout_ms=self.timeout_ms,
            duty_max=cfg.duty_max, reset_cause=self.reset_cause, board_id=cfg.board_id,
            fault=int(self.fault), session=self.session,
        )

    def _next_tick_ms(self) -> int | None:
        """The next tick of the 1 ms clock at which `loop()` would do something."""
        due = []
        if self.parser.in_frame:
            due.append(self.last_byte_ms + fr.INTER_BYTE_TIMEOUT_MS + 1)
        if self.armed:
            due.append(self.last_rx_ms + self.timeout_ms + 1)
        return min(due) if due else None

    def next_deadline_s(self) -> float | None:
        """When `tick` next has something to do (None: nothing pending)."""
        if self.hung_since_ns is not None:
            return (self.hung_since_ns + _ns(self.config.hw_watchdog_s)) / 1e9
        ms = self._next_tick_ms()
        return None if ms is None else (self.boot_ns + ms * NS_PER_MS) / 1e9

    # -- inputs ----------------------------------------------------------------------------

    def tick(self, now_s: float) -> bytes:
        """Run the clock up to `now_s`; returns replies this produced (a frame completed by the
        inter-byte timeout's rescan)."""
        return self.advance_ns(_ns(now_s))

    def receive(self, data: bytes, now_s: float) -> bytes:
        """Bytes from the host, written at `now_s`; returns the reply bytes to send."""
        return self.receive_ns(data, _ns(now_s))

    def advance_ns(self, t_ns: int) -> bytes:
        """Every tick of the 1 ms clock up to `t_ns`, as `loop()` runs them: the parser's
        inter-byte timeout, then the command watchdog; and the hardware watchdog if hung."""
        out = bytearray()
        while True:
            if self.hung_since_ns is not None:
                reset_ns = self.hung_since_ns + _ns(self.config.hw_watchdog_s)
                if t_ns < reset_ns:
                    break
                self.boot_ns_(reset_ns, fr.ResetCause.WDRF)
                continue
            due = self._next_tick_ms()
            if due is None or self.boot_ns + due * NS_PER_MS > t_ns:
                break
            out += self._loop_tick(due, self.boot_ns + due * NS_PER_MS)
        self.now_ns = max(self.now_ns, t_ns)
        return bytes(out)

    def _loop_tick(self, now_ms: int, now_ns: int) -> bytes:
        self._at = (now_ms, now_ns)
        self._out.clear()
        self.parser.expire(now_ms)
        if not self.hung:
            self._watchdog(now_ms)
        return bytes(self._out)

    def _watchdog(self, now_ms: int) -> None:
        if self.armed and now_ms - self.last_rx_ms > self.timeout_ms:
            self._off()
            self.armed = False
            self.fault = fr.FaultCode.COMM_TIMEOUT
            self.cmd_timeouts += 1

    def receive_ns(self, data: bytes, t_ns: int) -> bytes:
        """Bytes written at `t_ns`: byte i has arrived one UART byte time after byte i - 1
        (the first one byte time after `t_ns`)."""
        out = bytearray()
        start = max(t_ns, self.now_ns)
        byte_ns = self.config.byte_ns
        for i, byte in enumerate(data):
            at_ns = start + (i + 1) * byte_ns
            out += self.advance_ns(at_ns)
            if self.hung or at_ns < self.listening_ns:
                continue  # a spinning CPU or the bootloader: the byte is lost
            now_ms = self._ms(at_ns)
            self.last_byte_ms = now_ms
            self._at = (now_ms, at_ns)
            self._out.clear()
            self.parser.feed(bytes((byte,)), now_ms)
            out += self._out
            if not self.hung:
                self._watchdog(now_ms)
        return bytes(out)

    def _on_frame(self, f: fr.Frame) -> None:
        """The parser's callback (the firmware's on_frame)."""
        if self.hung or f.type & fr.REPLY_BIT:
            return  # spinning; or an echo of our own output: no reply, no effect, not counted
        now_ms, now_ns = self._at
        self.frames_ok += 1
        reply = self._handle(f, now_ms)
        if reply is None:
            return
        data = fr.encode_reply(f.seq, reply)
        if self._tx_queue(len(data), now_ns):
            self._out += data

    def _tx_queue(self, n: int, now_ns: int) -> bool:
        """The TX ring: room for the whole reply, or it is dropped and counted."""
        byte_ns = self.config.byte_ns
        waiting = 0
        if self.tx_busy_until_ns > now_ns:
            unsent = -(-(self.tx_busy_until_ns - now_ns) // byte_ns)  # ceil
            waiting = max(0, unsent - 2)  # one in the shift register, one in UDR0
        if self.config.tx_ring_bytes - waiting < n:
            self.tx_dropped += 1
            return False
        self.tx_busy_until_ns = max(self.tx_busy_until_ns, now_ns) + n * byte_ns
        return True

    def _handle(self, f: fr.Frame, now_ms: int) -> fr.Reply | None:
        t = f.type
        known = t in fr.COMMAND_PAYLOAD_LEN and (
            t != fr.MsgType.TEST_HANG or self.config.test_build
        )
        if not known:
            return fr.ErrorReply(fr.ErrorCode.UNKNOWN_CMD, t)
        if len(f.payload) != fr.COMMAND_PAYLOAD_LEN[t]:
            return fr.ErrorReply(fr.ErrorCode.BAD_LENGTH, t)
        if t == fr.MsgType.HELLO:
            # a new session, never used on this board before; the output goes off
            while True:
                self.hellos = (self.hellos + 1) & 0xFFFF
                if self.hellos == 0:
                    self.epoch = (self.epoch + 1) & 0xFFFF
                    self.epoch_stored = self.epoch
                    self.hellos = 1
                self.session = fr.session_number(self.config.board_id, self.epoch, self.hellos)
                if self.session != 0:  # 0 means "none": skipped
                    break
            self.last_ctr = 0
            self.armed = False
            self._off()
            return self.ident()
        auth, _args = fr.split_auth(f)
        if self.session == 0 or auth.session != self.session:
            return fr.ErrorReply(fr.ErrorCode.BAD_SESSION, t)
        if auth.ctr <= self.last_ctr:
            return fr.ErrorReply(fr.ErrorCode.STALE, t)
        self.last_ctr = auth.ctr
        if self.accepted is not None:
            self.accepted.append(f)
        reply = self._execute(f, now_ms)
        if isinstance(reply, fr.Status):
            self.last_rx_ms = now_ms  # only an accepted command feeds the watchdog
        return reply

    def _execute(self, f: fr.Frame, now_ms: int) -> fr.Reply | None:
        t = f.type
        if t in (fr.MsgType.SET_DUTY, fr.MsgType.SET_DUTY2):
            # SET_DUTY drives channel A and turns B off; SET_DUTY2 (v4) both, or neither
            duty_a, duty_b = (fr.decode_u16x2_args(f) if t == fr.MsgType.SET_DUTY2
                              else (fr.decode_u16_arg(f), 0))
            if duty_a > fr.DUTY_FULL or duty_b > fr.DUTY_FULL:
                return fr.ErrorReply(fr.ErrorCode.BAD_ARG, t)
            if (duty_a > 0 or duty_b > 0) and (not self.armed or self.fault):
                return fr.ErrorReply(fr.ErrorCode.NOT_ARMED, t)
            duty_max = self.config.duty_max  # the ceiling, per channel
            self.clamped = duty_a > duty_max or duty_b > duty_max
            self.ticks = fr.pwm_ticks(duty_a, duty_max)
            self.duty = fr.ticks_duty(self.ticks)
            self.ticks_b = fr.pwm_ticks(duty_b, duty_max)
            self.duty_b = fr.ticks_duty(self.ticks_b)
        elif t == fr.MsgType.ARM:
            self.fault = fr.FaultCode.NONE
            self.armed = True
            self.clamped = False
            self._off()  # as the firmware: armed, but off until SET_DUTY
        elif t == fr.MsgType.SET_TIMEOUT:
            timeout_ms = fr.decode_u16_arg(f)
            if not fr.TIMEOUT_MIN_MS <= timeout_ms <= fr.TIMEOUT_MAX_MS:
                return fr.ErrorReply(fr.ErrorCode.BAD_ARG, t)
            self.timeout_ms = timeout_ms
        elif t == fr.MsgType.DISARM:  # a latched fault stays latched (only ARM clears it)
            self._off()
            self.armed = False
        elif t == fr.MsgType.TEST_HANG:
            self.hung_since_ns = self.boot_ns + now_ms * NS_PER_MS
            return None
        return self._status(now_ms)

    def _off(self) -> None:
        """Both channels off (HELLO, ARM, DISARM, the command watchdog)."""
        self.ticks = self.duty = 0
        self.ticks_b = self.duty_b = 0


def _ns(t_s: float) -> int:
    return round(t_s * 1e9)


# --- pty server ---------------------------------------------------------------------------

DutyCallback = Callable[[float, float], None]


@dataclass(frozen=True)
class DutyEvent:
    t_s: float  # time.monotonic() when the MCU applied it
    duty: float  # 0..1, channel A
    duty_b: float = 0.0  # 0..1, channel B (v4; 0 for a single tendon)


@dataclass
class _Pty:
    master: int
    slave: int
    slave_path: str


def _open_pty() -> _Pty:
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line discipline: a raw byte pipe like a UART
    os.set_blocking(master, False)
    return _Pty(master, slave, os.ttyname(slave))


def _replace_symlink(target: str, link_path: str) -> None:
    tmp = f"{link_path}.tmp{os.getpid()}"
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)
    os.symlink(target, tmp)
    os.replace(tmp, link_path)


@dataclass
class VirtualMcu:
    """The model behind a pty symlinked at `link_path`, served by a thread.

    `start()` / `stop()`; `restart()` closes the pty and opens a new one behind the same
    symlink (what a host sees when a USB MCU is unplugged and plugged in again); `reset()`
    reboots the model on the same pty (DTR or watchdog reset).
    """

    link_path: str
    config: McuConfig = field(default_factory=McuConfig)
    on_duty: DutyCallback | None = None

    def __post_init__(self) -> None:
        self.events: list[DutyEvent] = []
        self.duty_queue: queue.Queue[DutyEvent] = queue.Queue()
        self.resets: list[tuple[float, int]] = []
        self.model = McuModel(self.config, time.monotonic())
        self._lock = threading.RLock()
        self._pty: _Pty | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self.bytes_in = 0
        self.bytes_out = 0

    # -- lifecycle -------------------------------------------------------------------------

    def start(self) -> VirtualMcu:
        if self._thread is not None:
            raise RuntimeError("virtual MCU already running")
        self._pty = _open_pty()
        _replace_symlink(self._pty.slave_path, self.link_path)
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="virtual-mcu", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, close the pty (the host sees the port vanish) and remove the link."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            os.write(self._wake_w, b"x")
            thread.join(timeout=2.0)
        if self._pty is not None:
            for fd in (self._pty.master, self._pty.slave):
                with contextlib.suppress(OSError):
                    os.close(fd)
            self._pty = None
        with contextlib.suppress(FileNotFoundError):
            if os.path.islink(self.link_path):
                os.unlink(self.link_path)

    def close(self) -> None:
        self.stop()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    def restart(self, reset_cause: int = fr.ResetCause.PORF) -> None:
        """Unplug and plug in: a new pty behind the same link, the MCU freshly booted."""
        self.stop()
        self.reset(reset_cause)
        self.start()

    def reset(self, reset_cause: int = fr.ResetCause.EXTRF) -> None:
        now = time.monotonic()
        with self._lock:
            self.model.boot(now, reset_cause)
            self.resets.append((now, reset_cause))
            self._record_duty(now)

    def __enter__(self) -> VirtualMcu:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def slave_path(self) -> str | None:
        return self._pty.slave_path if self._pty else None

    # -- observation -----------------------------------------------------------------------

    @property
    def duty(self) -> float:
        """Applied duty of channel A, 0..1."""
        with self._lock:
            return self.model.duty / fr.DUTY_FULL

    @property
    def duty_b(self) -> float:
        """Applied duty of channel B (v4), 0..1."""
        with self._lock:
            return self.model.duty_b / fr.DUTY_FULL

    def status(self) -> fr.Status:
        with self._lock:
            return self.model.status(time.monotonic())

    def applied_duties(self) -> set[float]:
        return {e.duty for e in self.events}

    def _record_duty(self, now_s: float) -> None:
        duty = self.model.duty / fr.DUTY_FULL
        duty_b = self.model.duty_b / fr.DUTY_FULL
        last = (self.events[-1].duty, self.events[-1].duty_b) if self.events else (0.0, 0.0)
        if (duty, duty_b) != last:
            event = DutyEvent(now_s, duty, duty_b)
            self.events.append(event)
            self.duty_queue.put(event)
            if self.on_duty is not None:
                self.on_duty(event.t_s, event.duty)

    # -- server thread ---------------------------------------------------------------------

    def _serve(self) -> None:
        pty = self._pty
        assert pty is not None
        while not self._stop.is_set():
            with self._lock:
                deadline = self.model.next_deadline_s()
            timeout = 0.05
            if deadline is not None:
                timeout = min(timeout, max(0.0, deadline - time.monotonic()) + 0.0002)
            try:
                ready, _, _ = select.select([pty.master, self._wake_r], [], [], timeout)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            data = b""
            if pty.master in ready:
                try:
                    data = os.read(pty.master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError as exc:
                    if exc.errno == errno.EIO:  # no reader on the slave: wait for one
                        time.sleep(0.01)
                        continue
                    return
            with self._lock:
                self.bytes_in += len(data)
                out = self.model.receive(data, now) if data else self.model.tick(now)
                self._record_duty(now)
            if out:
                # Like the UART: the reply is out when its last byte has been sent (the model's
                # TX ring drains at the baud rate; a pty would deliver it at once and let a
                # host answer faster than any wire, filling the modelled ring).
                with self._lock:
                    done_s = self.model.tx_busy_until_ns / 1e9
                delay_s = done_s - time.monotonic()
                if delay_s > 0:
                    self._stop.wait(delay_s)
                self._send(pty.master, out)

    def _send(self, fd: int, out: bytes) -> None:
        try:
            n = os.write(fd, out)
            self.bytes_out += n
        except BlockingIOError:
            pass  # nobody reading: like a UART, the bytes are lost
        except OSError as exc:
            log.debug("virtual MCU write failed: %s", exc)
