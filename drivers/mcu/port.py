"""The serial port under the MCU link: exclusive, raw, non-blocking, low latency.

`open_serial` turns the usual failures into plain errors (missing, busy, forbidden port) that
say what to do; `IO_ERRORS` are the exceptions a port in use can raise when its device goes.
"""

from __future__ import annotations

import contextlib
import errno
import os
import termios

import serial

from smactl.drivers.mcu.discovery import candidate_ports
from smactl.drivers.mcu.errors import (
    McuLinkError,
    PortBusyError,
    PortNotFoundError,
    PortPermissionError,
)

IO_ERRORS = (OSError, serial.SerialException, termios.error)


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
