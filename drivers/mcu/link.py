"""`McuLink`: the host end of the link to the tendon-driver MCU (firmware/PROTOCOL.md).

One port class over a transport (`drivers.mcu.transport.Transport`): a serial port
(`McuLink("/dev/ttyACM0")`: `drivers.mcu.port.SerialTransport`) for the daemon and the bench, or
the virtual-time wire into the firmware's Python twin for lockstep runs
(`sim.devices.inprocess_mcu.InProcessMcu`). Everything below holds for both.

The daemon calls `link.command(duty)` once per 50 Hz cycle (an antagonistic pair:
`link.command_pair(duty_a, duty_b)`, with `McuLinkConfig(channels=2)`), and `link.activate()` /
`link.deactivate()` when its safety supervisor's arming decision changes. A call never blocks
longer than `command_budget_s` (12 ms by default, well inside the 20 ms period) and never
raises for a transient problem; the returned `McuStatus` says whether the MCU is applying what
was asked (`ok`) and, when not, why (`error`).

Retries. Each try is a new request with a new SEQ (never the same SEQ twice); a try waits
`reply_timeout_s` for its reply, and a reply to an earlier try of the same request in the same
call is taken too (they ask the same duty). At most `max_tries` tries without a reply per call.
A lost reply is not a lost link: the MCU holds the last duty for its command timeout.

States (`link.state`), judged on time, not on consecutive misses:
- OK: answering and armed.
- DEGRADED: no request has got its reply for `degraded_after_s` (default half the MCU's command
  timeout): the daemon zeroes its duty; the MCU is about to do the same.
- LOST: silent for `lost_after_s` (default 2.5 x the MCU timeout), the port failed, or the MCU
  was reset or left our session (BAD_SESSION): being re-established by the following calls
  (SET_DUTY 0 and DISARM are sent first in case our frames still arrive; HELLO again on the same
  port, since reopening an Uno's port resets it; a failed port is reopened with back-off).
- NOT_ARMED: handshaken and answering, but the MCU is not armed: its command watchdog expired
  (COMM_TIMEOUT), it was reset, it was disarmed. `McuStatus.error` says which.
- WRONG_BOARD: another board answers on the port (IDENT `board_id` is not `mcu.board_id`, or
  not the board seen at the first connect): it is never armed nor commanded; the port is closed
  and looked at again after the back-off. `McuStatus.error` names both ids. In connect() this
  is a `WrongBoardError`.
- CLOSED: before connect() / after close().

Protocol v4 (firmware/PROTOCOL.md; v4 = v3 plus the second PWM channel). HELLO refuses a
firmware of another protocol version, v3 included (`WrongFirmwareError`, saying what to flash),
and a pair link (`channels=2`) a board whose IDENT reports fewer than two channels. Every
command carries the session the MCU's IDENT announced and a counter one up per request, so a
retry is a new counter (and a new SEQ, which only pairs replies with requests). ERROR STALE (a
replayed or duplicated frame reached the MCU) is counted (`stats().stale_errors`) and retried
with a new counter, never answered with HELLO.
ERROR BAD_SESSION (the MCU was reset, or is not in our session) drops the session
(`stats().session_losses`) and goes back to the handshake: HELLO, the IDENT's version and board
id checked, then ARM if allowed. So does an unexpected NOT_ARMED: every way back to RUN goes
through HELLO and the board check, and ARM is sent only in a session whose IDENT is recent and
that nothing else has used. STATUS reports the applied duty (ceiling and PWM quantisation);
`ok` wants it within one PWM step (1/1024) of `frame.applied_duty` of what was sent, and never
above the MCU's DUTY_MAX. A brown-out (fault BROWNOUT) is never re-armed but by an explicit
`arm()`.

Arm policy. `connect()` arms (`auto_arm`). After that the link never arms on its own
initiative: every ARM after a fault, a reset or a reconnect is part of the recovery of a
`command()` call while the link is activated (`activate()`; a new link is active; and
`McuLinkConfig.allow_arm`, default True: False means no command ever arms), or an explicit
`arm()`, and only of a board whose IDENT was checked. `deactivate()` (the supervisor's FAULT)
forbids arming and makes every command() send duty 0 until `activate()`; neither does I/O, the
next command() acts on it. The call that finds the
MCU disarmed never re-arms it: it reports NOT_ARMED (with the MCU's fault) so the caller sees
the fault once; the next allowed call arms. One exception: an expiry before any duty was
applied since the ARM (the caller's start-up took longer than the MCU timeout between
connect() and its first command) lost nothing and is re-armed within the same call.
Until then the link stays NOT_ARMED and each call sends GET_STATUS (the
report stays fresh, the fault visible). The daemon activates and deactivates the link as its
safety mode changes (`safety.link_may_arm`): deactivated in FAULT, activated again in REARMING
(`rearm: auto` after the causes cleared; `rearm: manual` only once SIGUSR1 asked). Arming only
enables the MCU's output at duty 0; the duty the caller sends is its own (safety) decision.

`connect()` is the blocking start-up: open the port (plain errors for a missing, busy or
forbidden port), poll HELLO through the Uno's bootloader reset, check the protocol version,
optionally SET_TIMEOUT, ARM. Only a wrong firmware raises from `command`.

The parts (this module composes them and re-exports their names):
- `drivers.mcu.machine`: `LinkMachine`, the protocol logic, I/O-free (bytes and time in, bytes
  out), and `McuLinkConfig`;
- `drivers.mcu.transport`: the `Transport` interface and `drive`, the one executor of the
  machine's steps (this class over a serial port, lockstep runs over the virtual-time wire:
  one port class, two transports);
- `drivers.mcu.port`: opening the serial port (exclusive, low latency, plain errors) and
  `SerialTransport`;
- `drivers.mcu.discovery`: the ports present, by stable name;
- `drivers.mcu.stats`: counters, `LinkStats`, `percentile`;
- `drivers.mcu.status`: `LinkState`, `McuStatus`;
- `drivers.mcu.errors`: the errors a person has to act on.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.discovery import candidate_ports
from smactl.drivers.mcu.errors import (
    McuLinkError,
    NoReplyError,
    PortBusyError,
    PortNotFoundError,
    PortPermissionError,
    WrongBoardError,
    WrongFirmwareError,
)
from smactl.drivers.mcu.machine import LinkMachine, McuLinkConfig, Phase, PortGoneError, Step
from smactl.drivers.mcu.port import IO_ERRORS, SerialTransport, open_serial
from smactl.drivers.mcu.stats import LinkStats, percentile
from smactl.drivers.mcu.status import LinkState, McuStatus
from smactl.drivers.mcu.transport import Transport, drive

__all__ = [
    "IO_ERRORS", "LinkMachine", "LinkState", "LinkStats", "McuLink", "McuLinkConfig",
    "McuLinkError", "McuStatus", "NoReplyError", "PortBusyError", "PortGoneError",
    "PortNotFoundError", "PortPermissionError", "SerialTransport", "Transport", "WrongBoardError",
    "WrongFirmwareError", "candidate_ports", "open_serial", "percentile",
]

log = logging.getLogger(__name__)


class McuLink:
    """The MCU port: a `LinkMachine` driven over a transport (`drivers.mcu.transport`): a
    serial port (`port` a path: `SerialTransport`, paced by `clock`) or any other `Transport`
    (the lockstep runs' virtual-time wire, `sim.devices.inprocess_mcu`). `max_connect_steps`
    caps connect()'s handshake requests besides `connect_timeout_s` (None: the time alone)."""

    def __init__(
        self, port: str | Transport, config: McuLinkConfig | None = None,
        clock: Callable[[], float] = time.monotonic, max_connect_steps: int | None = None,
    ) -> None:
        self.config = config or McuLinkConfig()
        self.transport: Transport = (SerialTransport(port, self.config.baud, clock)
                                     if isinstance(port, str) else port)
        self.port = self.transport.name
        self.max_connect_steps = max_connect_steps
        self.machine = LinkMachine(self.config, self.port)

    # -- public API ------------------------------------------------------------------------

    @property
    def ident(self) -> fr.Ident | None:
        return self.machine.ident

    @property
    def state(self) -> LinkState:
        return self.machine.state

    def stats(self) -> LinkStats:
        return self.machine.stats()

    def connect(self) -> fr.Ident:
        """Open, handshake (HELLO until IDENT, version check), SET_TIMEOUT, ARM. Blocks up to
        `connect_timeout_s`; raises a `McuLinkError` subclass with a plain message."""
        cfg, m, t = self.config, self.machine, self.transport
        t.sync()
        t.connect()
        m.start(t.now())
        deadline = t.now() + cfg.connect_timeout_s
        heard = False
        steps = 0
        while not m.ready(cfg.auto_arm):
            if t.now() > deadline or (self.max_connect_steps is not None
                                      and steps >= self.max_connect_steps):
                t.close()
                what = "HELLO" if not heard else (m.phase.value if m.phase is not Phase.RUN
                                                  else "ARM")
                raise NoReplyError(
                    f"no reply to {what} from {self.port} within {cfg.connect_timeout_s:g} s: "
                    f"is the smactl firmware flashed and the baud rate {cfg.baud}? (wrong "
                    f"firmware or protocol version, or not an smactl MCU)"
                )
            steps += 1
            try:
                self._drive(m.recover(cfg.hello_wait_s, t.now(), cfg.auto_arm))
            except PortGoneError as exc:
                t.close()
                raise McuLinkError(f"serial port {self.port} failed during connect: {exc}") from exc
            if m.wrong_board is not None:
                t.close()
                m.started = False
                raise WrongBoardError(m.wrong_board)
            heard = heard or m.ident is not None
        assert m.ident is not None
        return m.ident

    def command(self, duty: float) -> McuStatus:
        """SET_DUTY (duty 0..1) with retries within the budget; while activated it may ARM the
        MCU if it finds it not armed, while deactivated it sends duty 0 and never arms."""
        if not (math.isfinite(duty) and 0.0 <= duty <= 1.0):
            raise ValueError(f"duty {duty!r} outside 0..1")
        if not self.machine.started:
            raise McuLinkError("McuLink.command() before connect()")
        self.transport.sync()
        return self._result(self.machine.command(duty, self.transport.now()))

    def command_pair(self, duty_a: float, duty_b: float) -> McuStatus:
        """SET_DUTY2 (protocol v4): both tendons of an antagonistic pair (duties 0..1) in one
        frame, with `command`'s retries, recovery and arming rules; `McuStatus.duty` and
        `duty_b` report what each channel applies. Needs `McuLinkConfig.channels` 2 (so the
        handshake refused any board without two channels)."""
        for name, duty in (("duty_a", duty_a), ("duty_b", duty_b)):
            if not (math.isfinite(duty) and 0.0 <= duty <= 1.0):
                raise ValueError(f"{name} {duty!r} outside 0..1")
        if self.config.channels < 2:
            raise McuLinkError("McuLink.command_pair() needs McuLinkConfig(channels=2) (mcu."
                               "channels: 2): a one-channel link never checked the board has two")
        if not self.machine.started:
            raise McuLinkError("McuLink.command_pair() before connect()")
        self.transport.sync()
        return self._result(self.machine.command_pair(duty_a, duty_b, self.transport.now()))

    @property
    def active(self) -> bool:
        return self.machine.active

    def activate(self) -> None:
        """The following command()s may ARM the MCU when they find it not armed (after the
        identity check). No I/O."""
        self.machine.activate()

    def deactivate(self) -> None:
        """The following command()s never ARM and send duty 0. No I/O."""
        self.machine.deactivate()

    def arm(self) -> McuStatus:
        """ARM (clears a latched fault; duty stays 0). One request, bounded wait."""
        return self._simple(fr.MsgType.ARM)

    def disarm(self) -> McuStatus:
        return self._simple(fr.MsgType.DISARM)

    def get_status(self) -> McuStatus:
        return self._simple(fr.MsgType.GET_STATUS)

    def send_test_hang(self) -> None:
        """Test builds only: make the MCU spin until its hardware watchdog resets it."""
        with contextlib.suppress(PortGoneError):
            self.transport.write(fr.encode_test_hang(self.machine.next_seq(),
                                                     self.machine.next_auth()))

    def close(self) -> None:
        """SET_DUTY 0 and DISARM, best effort, then close the port."""
        t = self.transport
        t.sync()
        if not t.is_open:
            self.machine.phase = Phase.CLOSED
        self._drive(self.machine.close(t.now()))
        t.close()

    def __enter__(self) -> McuLink:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- driving the machine ---------------------------------------------------------------

    def _simple(self, type_: int) -> McuStatus:
        t = self.transport
        t.sync()
        if not t.is_open:
            self.machine.phase = Phase.CLOSED
        return self._result(self.machine.simple(type_, t.now()))

    def _result(self, step: Step) -> McuStatus:
        report = self._drive(step).result
        assert report is not None
        return report

    def _drive(self, step: Step) -> Step:
        """Carry out Steps over the transport until the machine's operation is finished."""
        try:
            return drive(self.machine, self.transport, step)
        except WrongFirmwareError:
            self.transport.close()
            raise
