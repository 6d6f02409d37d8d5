"""Drive a `LinkMachine` against the simulator's `McuModel` in virtual time (no pty, no sleep).

`Wire` is the cable: it carries the host's bytes to the model and the model's replies back
after `latency_s`, through optional byte filters (drop/corrupt) for each direction.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.mcu import frame as fr
from drivers.mcu.machine import LinkMachine, Step
from drivers.mcu.status import McuStatus
from sim.devices.virtual_mcu import McuModel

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
    _inbox: list[tuple[float, bytes]] = field(default_factory=list)

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s
        self.model.tick(self.now_s)

    def drive(self, machine: LinkMachine, step: Step) -> Step:
        """Carry out Steps until the operation is finished (the driver loop of McuLink)."""
        while not step.finished:
            step = self._carry_out(machine, step)
        return step

    def _carry_out(self, m: LinkMachine, step: Step) -> Step:
        if step.close_port:
            self._inbox.clear()
        if step.open_port:
            self.opens += 1
            return m.opened(self.port_ok, self.now_s)
        if step.send:
            if not self.port_ok:
                return m.port_failed("device gone", self.now_s)
            self.sent.append(step.send)
            reply = self.model.receive(self.to_mcu(step.send), self.now_s)
            if reply:
                self._inbox.append((self.now_s + self.latency_s, self.to_host(reply)))
        if step.wait_until_s is None:
            return m.resume(self.now_s)
        while self._inbox and self._inbox[0][0] <= step.wait_until_s:
            t, data = self._inbox.pop(0)
            self.now_s = max(self.now_s, t)
            got = m.receive(data, self.now_s)
            if got is not None:
                return got
        self.now_s = max(self.now_s, step.wait_until_s)
        self.model.tick(self.now_s)
        return m.expire(self.now_s)


def command(wire: Wire, machine: LinkMachine, duty: float) -> McuStatus:
    result = wire.drive(machine, machine.command(duty, wire.now_s)).result
    assert result is not None
    return result


def connect(wire: Wire, machine: LinkMachine, max_steps: int = 50) -> None:
    machine.start(wire.now_s)
    for _ in range(max_steps):
        wire.drive(machine, machine.recover(0.05, wire.now_s))
        if machine.state.value == "ok":
            return
    raise AssertionError(f"no handshake in {max_steps} steps: {machine.stats()}")


def applied(duty: float, duty_max: int = fr.DUTY_FULL) -> float:
    """The duty (0..1) an MCU reports and applies for a commanded `duty` (protocol v2: the
    ceiling, then the PWM's 1/1024 steps)."""
    return fr.applied_duty(round(duty * fr.DUTY_FULL), duty_max) / fr.DUTY_FULL
