"""The transport under the MCU port, and the one executor of the link machine's steps over it.

`LinkMachine` (`drivers.mcu.machine`) is I/O-free: it answers with `Step`s (close the port, open
it, write bytes, wait for a reply until a time). :func:`drive` carries those steps out over a
:class:`Transport`, the only thing that differs between the bench and a lockstep run:

- `drivers.mcu.port.SerialTransport`: a real serial port (exclusive, raw, non-blocking), paced
  by a monotonic clock, waiting in `select`;
- `sim.devices.inprocess_mcu.Wire`: the cable in virtual time into the firmware's Python twin,
  whose replies arrive after a latency and are delivered while the host waits.

`drivers.mcu.link.McuLink` is the one MCU port class: a `LinkMachine` driven over either.
"""

from __future__ import annotations

from typing import Protocol

from smactl.drivers.mcu.machine import LinkMachine, PortGoneError, Step

__all__ = ["PortGoneError", "Transport", "drive"]


class Transport(Protocol):
    """Bytes to and from the MCU, and the time they move on. I/O failures raise
    `PortGoneError`; nothing else escapes."""

    @property
    def name(self) -> str: ...  # for messages ("/dev/ttyACM0", "the in-process MCU")

    @property
    def is_open(self) -> bool: ...

    def now(self) -> float:
        """The transport's time (the monotonic clock, or the wire's virtual time)."""
        ...

    def sync(self) -> None:
        """Before each port call: catch up with the caller's clock (the wire: the lockstep
        clock's now, never backwards; a serial port: nothing)."""
        ...

    def connect(self) -> None:
        """connect()'s opening: raises a `McuLinkError` subclass with a plain message."""
        ...

    def reopen(self) -> bool:
        """The machine asked to reopen a lost port: True if it is open again."""
        ...

    def close(self) -> None: ...

    def write(self, data: bytes) -> None: ...

    def read_available(self) -> bytes:
        """What arrived since the last wait, without waiting (b"" if nothing)."""
        ...

    def wait(self, until_s: float) -> bytes | None:
        """Bytes that arrive by `until_s` (the transport's time then is theirs), or None when
        the time is up with none."""
        ...


def drive(machine: LinkMachine, transport: Transport, step: Step) -> Step:
    """Carry out Steps until the machine's operation is finished (machine module docstring:
    close, open, write, wait)."""
    while not step.finished:
        step = _carry_out(machine, transport, step)
    return step


def _carry_out(m: LinkMachine, t: Transport, step: Step) -> Step:
    if step.close_port:
        t.close()
    if step.open_port:
        ok = t.reopen()
        return m.opened(ok, t.now())
    if step.send:
        try:
            early = t.read_available()  # stale replies, or a late one that counts
            if early:
                got = m.receive(early, t.now())
                if got is not None:
                    return got
            t.write(step.send)
        except PortGoneError as exc:
            return m.port_failed(str(exc), t.now())
    if step.wait_until_s is None:
        return m.resume(t.now())
    try:
        while True:
            data = t.wait(step.wait_until_s)
            if data is None:
                return m.expire(t.now())
            got = m.receive(data, t.now())
            if got is not None:
                return got
    except PortGoneError as exc:
        return m.port_failed(str(exc), t.now())
