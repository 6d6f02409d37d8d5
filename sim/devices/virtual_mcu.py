"""A virtual tendon-driver MCU speaking protocol v1 (`firmware/PROTOCOL.md`) on a real pty.

Two parts:
- `McuModel`: the firmware's behaviour as a pure state machine (bytes and a time in, reply
  bytes out; no I/O, no clock). Arming, the duty ceiling, the command watchdog, the hardware
  watchdog behind TEST_HANG, counters, uptime and the reset cause.
- `VirtualMcu`: a pty server around the model in a thread. The slave side is put in raw mode
  and reached through a symlink at a path the caller chooses, so the host talks to it with
  pyserial exactly as to a USB serial port. The applied duty is exposed (`duty`, `events`, a
  queue and a callback) so a plant can be driven by it.

Run standalone: ``python -m sim.devices.virtual_mcu --link /tmp/smactl-mcu``.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import logging
import os
import queue
import select
import signal
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.mcu import frame as fr

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class McuConfig:
    protocol_version: int = fr.PROTOCOL_VERSION
    fw_major: int = 0
    fw_minor: int = 1
    channels: int = 1
    duty_max: int = fr.DUTY_FULL  # compile-time ceiling, 0..10000
    timeout_ms: int = 200  # command watchdog at boot
    test_build: bool = False  # TEST_HANG answered (spins) instead of UNKNOWN_CMD
    hw_watchdog_s: float = 0.250
    boot_delay_s: float = 0.0  # bootloader time after a reset during which input is lost


@dataclass
class _Counters:
    crc_errors: int = 0
    framing_errors: int = 0
    cmd_timeouts: int = 0


class McuModel:
    """The firmware as a pure state machine. Times are seconds on any monotonic clock."""

    def __init__(
        self, config: McuConfig | None = None, now_s: float = 0.0,
        reset_cause: int = fr.ResetCause.PORF,
    ) -> None:
        self.config = config or McuConfig()
        self.boot(now_s, reset_cause)

    # -- state ------------------------------------------------------------------------------

    def boot(self, now_s: float, reset_cause: int) -> None:
        """(Re)boot: output off, disarmed; a watchdog reset latches WATCHDOG_RESET."""
        self.boot_s = now_s
        self.reset_cause = reset_cause & 0xFF
        self.parser = fr.FrameParser()
        self.armed = False
        self.duty = 0
        self.clamped = False
        self.fault = (
            fr.FaultCode.WATCHDOG_RESET if reset_cause & fr.ResetCause.WDRF else fr.FaultCode.NONE
        )
        self.timeout_ms = self.config.timeout_ms
        self.cmd_timeouts = 0
        self.last_frame_s = now_s
        self.hung_since_s: float | None = None
        self.listening_s = now_s + self.config.boot_delay_s

    @property
    def hung(self) -> bool:
        return self.hung_since_s is not None

    def uptime_ms(self, now_s: float) -> int:
        return int((now_s - self.boot_s) * 1000.0) & 0xFFFFFFFF

    def status(self, now_s: float) -> fr.Status:
        flags = (
            (fr.FLAG_ARMED if self.armed else 0)
            | (fr.FLAG_FAULT if self.fault else 0)
            | (fr.FLAG_CLAMPED if self.clamped else 0)
        )
        c = self.parser.counters
        return fr.Status(
            flags=flags, fault=int(self.fault), duty=self.duty,
            uptime_ms=self.uptime_ms(now_s), frames_ok=c.frames_ok & 0xFFFF,
            crc_errors=c.crc_errors & 0xFFFF, framing_errors=c.framing_errors & 0xFFFF,
            cmd_timeouts=self.cmd_timeouts & 0xFFFF, reset_cause=self.reset_cause,
        )

    def ident(self) -> fr.Ident:
        cfg = self.config
        return fr.Ident(
            protocol_version=cfg.protocol_version, fw_major=cfg.fw_major,
            fw_minor=cfg.fw_minor, channels=cfg.channels, timeout_ms=self.timeout_ms,
            duty_max=cfg.duty_max, reset_cause=self.reset_cause,
        )

    def next_deadline_s(self) -> float | None:
        """When `tick` next has something to do (None: nothing pending)."""
        deadlines = []
        if self.hung_since_s is not None:
            deadlines.append(self.hung_since_s + self.config.hw_watchdog_s)
        elif self.armed:
            deadlines.append(self.last_frame_s + self.timeout_ms / 1000.0)
        return min(deadlines) if deadlines else None

    # -- inputs ----------------------------------------------------------------------------

    def tick(self, now_s: float) -> None:
        """Run the watchdogs up to `now_s`."""
        if self.hung_since_s is not None:
            if now_s - self.hung_since_s >= self.config.hw_watchdog_s:
                self.boot(now_s, fr.ResetCause.WDRF)
            return
        if self.armed and now_s - self.last_frame_s > self.timeout_ms / 1000.0:
            self.duty = 0
            self.armed = False
            self.fault = fr.FaultCode.COMM_TIMEOUT
            self.cmd_timeouts += 1

    def receive(self, data: bytes, now_s: float) -> bytes:
        """Bytes from the host at `now_s`; returns the reply bytes to send."""
        self.tick(now_s)
        if self.hung or now_s < self.listening_s:
            return b""  # a spinning CPU or the bootloader: the bytes are lost
        out = bytearray()
        for f in self.parser.feed(data, now_s):
            self.last_frame_s = now_s  # any CRC-valid frame refreshes the command watchdog
            reply = self._handle(f, now_s)
            if reply is not None:
                out += fr.encode_reply(f.seq, reply)
            if self.hung:
                break
        return bytes(out)

    def _handle(self, f: fr.Frame, now_s: float) -> fr.Reply | None:
        known = f.type in fr.COMMAND_PAYLOAD_LEN and (
            f.type != fr.MsgType.TEST_HANG or self.config.test_build
        )
        if not known:
            return fr.ErrorReply(fr.ErrorCode.UNKNOWN_CMD, f.type)
        if len(f.payload) != fr.COMMAND_PAYLOAD_LEN[f.type]:
            return fr.ErrorReply(fr.ErrorCode.BAD_LENGTH, f.type)
        t = f.type
        if t == fr.MsgType.HELLO:
            return self.ident()
        if t == fr.MsgType.SET_DUTY:
            duty = fr.decode_u16_arg(f)
            if duty > fr.DUTY_FULL:
                return fr.ErrorReply(fr.ErrorCode.BAD_ARG, t)
            if duty > 0 and (not self.armed or self.fault):
                return fr.ErrorReply(fr.ErrorCode.NOT_ARMED, t)
            self.clamped = duty > self.config.duty_max
            self.duty = min(duty, self.config.duty_max)
        elif t == fr.MsgType.ARM:
            self.fault = fr.FaultCode.NONE
            self.armed = True
            self.duty = 0  # as the firmware: armed, but off until the next SET_DUTY
        elif t == fr.MsgType.SET_TIMEOUT:
            timeout_ms = fr.decode_u16_arg(f)
            if not fr.TIMEOUT_MIN_MS <= timeout_ms <= fr.TIMEOUT_MAX_MS:
                return fr.ErrorReply(fr.ErrorCode.BAD_ARG, t)
            self.timeout_ms = timeout_ms
        elif t == fr.MsgType.DISARM:
            self.duty = 0
            self.armed = False
        elif t == fr.MsgType.TEST_HANG:
            self.hung_since_s = now_s
            return None
        return self.status(now_s)


# --- pty server ---------------------------------------------------------------------------

DutyCallback = Callable[[float, float], None]


@dataclass(frozen=True)
class DutyEvent:
    t_s: float  # time.monotonic() when the MCU applied it
    duty: float  # 0..1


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
        """Applied duty, 0..1."""
        with self._lock:
            return self.model.duty / fr.DUTY_FULL

    def status(self) -> fr.Status:
        with self._lock:
            return self.model.status(time.monotonic())

    def applied_duties(self) -> set[float]:
        return {e.duty for e in self.events}

    def _record_duty(self, now_s: float) -> None:
        duty = self.model.duty / fr.DUTY_FULL
        last = self.events[-1].duty if self.events else 0.0
        if duty != last:
            event = DutyEvent(now_s, duty)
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
                out = self.model.receive(data, now) if data else b""
                if not data:
                    self.model.tick(now)
                self._record_duty(now)
            if out:
                self._send(pty.master, out)

    def _send(self, fd: int, out: bytes) -> None:
        try:
            n = os.write(fd, out)
            self.bytes_out += n
        except BlockingIOError:
            pass  # nobody reading: like a UART, the bytes are lost
        except OSError as exc:
            log.debug("virtual MCU write failed: %s", exc)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="virtual_mcu", description=__doc__.split("\n")[0])
    ap.add_argument("--link", required=True, help="symlink path for the MCU's serial port")
    ap.add_argument("--protocol-version", type=int, default=fr.PROTOCOL_VERSION)
    ap.add_argument("--duty-max", type=int, default=fr.DUTY_FULL)
    ap.add_argument("--test-build", action="store_true", help="answer TEST_HANG")
    args = ap.parse_args(argv)
    cfg = McuConfig(
        protocol_version=args.protocol_version, duty_max=args.duty_max,
        test_build=args.test_build,
    )
    mcu = VirtualMcu(args.link, cfg, on_duty=lambda t, d: print(f"pwm t_s={t:.6f} duty={d:.4f}",
                                                                flush=True))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with mcu:
        print(f"ready pty={mcu.slave_path} link={args.link}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
