"""The serial port under the MCU link: exclusive, raw, non-blocking, low latency.

`open_serial` turns the usual failures into plain errors (missing, busy, forbidden port) that
say what to do; `IO_ERRORS` are the exceptions a port in use can raise when its device goes.
`SerialTransport` is the MCU port's transport on it (`drivers.mcu.transport.Transport`).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import select
import termios
import time
from collections.abc import Callable

import serial

from smactl.drivers.mcu.discovery import candidate_ports
from smactl.drivers.mcu.errors import (
    McuLinkError,
    PortBusyError,
    PortNotFoundError,
    PortPermissionError,
)
from smactl.drivers.mcu.machine import PortGoneError

IO_ERRORS = (OSError, serial.SerialException, termios.error)

log = logging.getLogger("smactl.drivers.mcu.link")


def _not_found(port: str) -> PortNotFoundError:
    present = candidate_ports()
    listing = ", ".join(present) if present else "none found"
    return PortNotFoundError(
        f"serial port {port} not found (is the board plugged in? serial ports present: "
        f"{listing}; prefer a stable /dev/serial/by-id/... path)"
    )


def open_serial(port: str, baud: int) -> serial.Serial:
    """Open `port` exclusively, raw, non-blocking reads; plain errors for the usual failures.

    Low latency mode (ASYNC_LOW_LATENCY) is asked for where the driver has it; a pty or an
    adapter without it is used as it is."""
    try:
        os.stat(port)  # follows symlinks: a dangling /dev/serial/by-id link is "not found"
    except FileNotFoundError as exc:
        raise _not_found(port) from exc
    except OSError:
        pass  # e.g. EACCES on a directory: let open() report it
    try:
        ser = serial.Serial(port, baud, timeout=0, exclusive=True)
    except (serial.SerialException, OSError) as exc:
        code = exc.errno
        if code in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
            raise _not_found(port) from exc
        if code in (errno.EACCES, errno.EPERM):
            raise PortPermissionError(
                f"permission denied opening {port}: add your user to the 'dialout' group "
                f"(sudo usermod -aG dialout $USER, then log out and in again)"
            ) from exc
        if code in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK):
            raise PortBusyError(
                f"serial port {port} is busy: another program has it open or locked (a second "
                f"smactl, a serial monitor, or ModemManager probing the board: stop it with "
                f"'sudo systemctl stop ModemManager' or tag the device ID_MM_DEVICE_IGNORE=1 in "
                f"a udev rule)"
            ) from exc
        raise McuLinkError(f"could not open serial port {port}: {exc}") from exc
    low_latency = getattr(ser, "set_low_latency_mode", None)
    if low_latency is not None:
        with contextlib.suppress(*IO_ERRORS, ValueError, AttributeError):
            low_latency(True)
    return ser


class SerialTransport:
    """A serial port as the MCU port's transport, paced by `clock` (monotonic)."""

    def __init__(self, port: str, baud: int,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.port = port
        self.baud = baud
        self._clock = clock
        self._ser: serial.Serial | None = None

    @property
    def name(self) -> str:
        return self.port

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def now(self) -> float:
        return self._clock()

    def sync(self) -> None:
        pass

    def connect(self) -> None:
        self.close()
        self._ser = open_serial(self.port, self.baud)
        self._flush_input()

    def reopen(self) -> bool:
        try:
            self._ser = open_serial(self.port, self.baud)
        except McuLinkError as exc:
            log.debug("reopen failed: %s", exc)
            return False
        self._flush_input()
        return True

    def close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(*IO_ERRORS):
                ser.close()

    def write(self, data: bytes) -> None:
        if self._ser is None:
            raise PortGoneError("port closed")
        try:
            self._ser.write(data)
        except IO_ERRORS as exc:
            raise PortGoneError(str(exc)) from exc

    def read_available(self) -> bytes:
        if self._ser is None:
            raise PortGoneError("port closed")
        try:
            waiting = self._ser.in_waiting
        except IO_ERRORS as exc:
            raise PortGoneError(str(exc)) from exc
        return self._read() if waiting else b""

    def wait(self, until_s: float) -> bytes | None:
        ser = self._ser
        if ser is None:
            raise PortGoneError("port closed")
        try:
            fd = ser.fileno()
        except IO_ERRORS as exc:
            raise PortGoneError(str(exc)) from exc
        while True:
            remaining = until_s - self._clock()
            if remaining <= 0:
                return None
            try:
                ready, _, _ = select.select([fd], [], [], remaining)
            except (OSError, ValueError) as exc:
                raise PortGoneError(str(exc)) from exc
            if ready:
                return self._read()

    def _read(self) -> bytes:
        assert self._ser is not None
        try:
            return bytes(self._ser.read(4096))
        except IO_ERRORS as exc:
            raise PortGoneError(str(exc)) from exc

    def _flush_input(self) -> None:
        with contextlib.suppress(*IO_ERRORS):
            assert self._ser is not None
            self._ser.reset_input_buffer()
