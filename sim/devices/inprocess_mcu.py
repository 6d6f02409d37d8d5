"""The host's own link state machine against the firmware's model, in process: no pty, no sleep.

Lockstep runs (``smactl reproduce``, ``demo``, ``identify --sim``, ``tune``, the replay fixtures)
talk to the MCU exactly as the daemon does, through ``drivers.mcu.machine.LinkMachine`` — the
I/O-free half of ``McuLink``: handshake, version and board checks, SEQ freshness, retries, the
DEGRADED/LOST windows, NOT_ARMED and the arm policy — whose bytes go over a :class:`Wire` into
``sim.devices.virtual_mcu.McuModel``, the Python twin of the firmware (kept byte-identical to
it by the differential tests). So the duty ceiling, the PWM's quantisation, the command
watchdog and a fault's re-arm are in the loop as on the bench.

:class:`Wire` is the cable in virtual time: the host's bytes reach the model at once, its
replies come back after ``latency_s``, each direction through an optional byte filter (drop,
corrupt) for fault studies. Waiting for a reply advances the wire's own clock, never backwards;
each port call starts at the lockstep clock's ``now()`` or the wire's time, whichever is later.

:class:`InProcessMcu` implements what the daemon uses of a port (``connect()``,
``activate()``, ``deactivate()``, ``command(duty) -> McuStatus``, ``state``, ``stats()``,
``close()``) with the link's
own types; ``applied_duty(now)`` is what the plant sees (the model's duty after its watchdogs
ran to ``now``; the lockstep runner calls it at every integration boundary).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.machine import LinkMachine, McuLinkConfig, Step
from smactl.drivers.mcu.stats import LinkStats
from smactl.drivers.mcu.status import LinkState, McuStatus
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
    _inbox: list[tuple[float, bytes]] = field(default_factory=list)

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s
        self.model.tick(self.now_s)

    def advance_to(self, t_s: float) -> None:
        if t_s > self.now_s:
            self.now_s = t_s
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
            if self.keep_sent:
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


class InProcessMcu:
    def __init__(self, model: McuModel, now: Callable[[], float],
                 watchdog_timeout_ms: int | None = 200, latency_s: float = 0.0,
                 config: McuLinkConfig | None = None, max_connect_steps: int = 50) -> None:
        self.model = model
        self.now = now
        self.config = config or McuLinkConfig(watchdog_timeout_ms=watchdog_timeout_ms)
        self.machine = LinkMachine(self.config, "the in-process MCU")
        self.wire = Wire(model, now_s=now(), latency_s=latency_s, keep_sent=False)
        self.max_connect_steps = max_connect_steps
        self.ident: fr.Ident | None = None

    def _result(self, step: Step) -> McuStatus:
        report = self.wire.drive(self.machine, step).result
        assert report is not None
        return report

    # -- the port interface ------------------------------------------------------------------

    def connect(self) -> fr.Ident:
        m, w = self.machine, self.wire
        w.advance_to(self.now())
        m.start(w.now_s)
        for _ in range(self.max_connect_steps):
            if m.ready(self.config.auto_arm):
                break
            w.drive(m, m.recover(self.config.hello_wait_s, w.now_s, self.config.auto_arm))
        else:
            raise RuntimeError(f"in-process MCU: no handshake in {self.max_connect_steps} steps "
                               f"({m.stats()})")
        self.ident = m.ident
        return m.ident

    def command(self, duty: float) -> McuStatus:
        if not 0.0 <= duty <= 1.0:
            raise ValueError(f"duty {duty!r} outside 0..1")
        self.wire.advance_to(self.now())
        return self._result(self.machine.command(duty, self.wire.now_s))

    @property
    def active(self) -> bool:
        return self.machine.active

    def activate(self) -> None:
        self.machine.activate()

    def deactivate(self) -> None:
        self.machine.deactivate()

    @property
    def state(self) -> LinkState:
        return self.machine.state

    def stats(self) -> LinkStats:
        return self.machine.stats()

    def close(self) -> None:
        if self.machine.started:
            self.wire.advance_to(self.now())
            self.wire.drive(self.machine, self.machine.close(self.wire.now_s))

    def applied_duty(self, now_s: float) -> float:
        """The duty the MCU applies at ``now_s`` (its watchdogs run first), 0..1."""
        self.model.tick(max(now_s, self.wire.now_s))
        return self.model.duty / fr.DUTY_FULL
