"""The host's own MCU port against the firmware's model, in process: no pty, no sleep.

Lockstep runs (``smactl reproduce``, ``demo``, ``identify --sim``, ``tune``, the replay fixtures)
talk to the MCU exactly as the daemon does: through ``drivers.mcu.link.McuLink``, the one MCU
port class (``drivers.mcu.machine.LinkMachine``: handshake, version and board checks, SEQ
freshness, retries, the DEGRADED/LOST windows, NOT_ARMED and the arm policy; its steps carried
out by ``drivers.mcu.transport.drive``), here over a :class:`Wire` transport into
``sim.devices.virtual_mcu.McuModel``, the Python twin of the firmware (kept byte-identical to
it by the differential tests) instead of a serial port. So the duty ceiling, the PWM's
quantisation, the command watchdog and a fault's re-arm are in the loop as on the bench.

:class:`Wire` is the cable in virtual time (a ``drivers.mcu.transport.Transport``): the host's
bytes reach the model at once, its replies come back after ``latency_s`` and are delivered
while the host waits (``read_available`` finds none between waits), each direction through an
optional byte filter (drop, corrupt) for fault studies. Waiting for a reply advances the wire's
own clock, never backwards; with a ``clock`` (the lockstep clock's ``now``) each port call
starts at that clock's time or the wire's, whichever is later (``sync``).

:class:`InProcessMcu` is ``McuLink`` on a wire with the lockstep clock, plus what the plant
needs: ``applied_duty(now)`` (the model's duty after its watchdogs ran to ``now``; the lockstep
runner calls it at every integration boundary).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.errors import McuLinkError
from smactl.drivers.mcu.link import McuLink
from smactl.drivers.mcu.machine import LinkMachine, McuLinkConfig, PortGoneError, Step
from smactl.drivers.mcu.transport import drive
from smactl.sim.devices.virtual_mcu import McuModel

Filter = Callable[[bytes], bytes]


def passthrough(data: bytes) -> bytes:
    return data


@dataclass
class Wire:
    model: McuModel
    now_s: float = 0.0
    latency_s: float = 0.001
    to_mcu: Filter = passthrough
    to_host: Filter = passthrough
    port_ok: bool = True  # False: the device vanished (open fails, I/O raises)
    opens: int = 0
    sent: list[bytes] = field(default_factory=list)
    keep_sent: bool = True  # tests inspect what went out; long runs turn it off
    clock: Callable[[], float] | None = None  # the caller's clock (sync), None: none
    name: str = "the virtual wire"
    is_open: bool = False  # a port call's view (connect/reopen/close); the wire itself is up
    _inbox: list[tuple[float, bytes]] = field(default_factory=list)

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s
        self.model.tick(self.now_s)

    def advance_to(self, t_s: float) -> None:
        if t_s > self.now_s:
            self.now_s = t_s
        self.model.tick(self.now_s)

    def drive(self, machine: LinkMachine, step: Step) -> Step:
        """Carry out Steps until the operation is finished (``drivers.mcu.transport.drive``,
        the port's own executor)."""
        return drive(machine, self, step)

    # -- the Transport interface ------------------------------------------------------------

    def now(self) -> float:
        return self.now_s

    def sync(self) -> None:
        if self.clock is not None:
            self.advance_to(self.clock())

    def connect(self) -> None:
        if not self.port_ok:
            raise McuLinkError(f"{self.name}: device gone")
        self._inbox.clear()
        self.is_open = True

    def reopen(self) -> bool:
        self.opens += 1
        self.is_open = self.port_ok
        return self.port_ok

    def close(self) -> None:
        self._inbox.clear()
        self.is_open = False

    def write(self, data: bytes) -> None:
        if not self.port_ok:
            raise PortGoneError("device gone")
        if self.keep_sent:
            self.sent.append(data)
        reply = self.model.receive(self.to_mcu(data), self.now_s)
        if reply:
            self._inbox.append((self.now_s + self.latency_s, self.to_host(reply)))

    def read_available(self) -> bytes:
        return b""  # replies are delivered while the host waits, at their arrival time

    def wait(self, until_s: float) -> bytes | None:
        if self._inbox and self._inbox[0][0] <= until_s:
            t, data = self._inbox.pop(0)
            self.now_s = max(self.now_s, t)
            return data
        self.now_s = max(self.now_s, until_s)
        self.model.tick(self.now_s)
        return None


class InProcessMcu(McuLink):
    """``McuLink`` over a :class:`Wire` into ``model``, on the lockstep clock ``now``."""

    def __init__(self, model: McuModel, now: Callable[[], float],
                 watchdog_timeout_ms: int | None = 200, latency_s: float = 0.0,
                 config: McuLinkConfig | None = None, max_connect_steps: int = 50) -> None:
        self.model = model
        self.now = now
        self.wire = Wire(model, now_s=now(), latency_s=latency_s, keep_sent=False, clock=now,
                         name="the in-process MCU")
        super().__init__(self.wire, config or McuLinkConfig(
            watchdog_timeout_ms=watchdog_timeout_ms), max_connect_steps=max_connect_steps)

    def applied_duty(self, now_s: float) -> float:
        """The duty the MCU applies at ``now_s`` (its watchdogs run first), 0..1."""
        self.model.tick(max(now_s, self.wire.now_s))
        return self.model.duty / fr.DUTY_FULL

    def applied_duties(self, now_s: float) -> tuple[float, float]:
        """Both channels' duties at ``now_s`` (v4: A, B), 0..1 each."""
        self.model.tick(max(now_s, self.wire.now_s))
        return self.model.duty / fr.DUTY_FULL, self.model.duty_b / fr.DUTY_FULL
