"""Drive a `LinkMachine` against the simulator's `McuModel` in virtual time (no pty, no sleep).

`Wire` (sim.devices.inprocess_mcu, also what lockstep runs use) is the cable: it carries the
host's bytes to the model and the model's replies back after `latency_s`, through optional byte
filters (drop/corrupt) for each direction.
"""

from __future__ import annotations

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.machine import LinkMachine
from smactl.drivers.mcu.status import McuStatus
from smactl.sim.devices.inprocess_mcu import Wire, passthrough

__all__ = ["Wire", "applied", "command", "connect", "passthrough"]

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
