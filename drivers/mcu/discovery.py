"""Finding the MCU's serial port: what is plugged in, by stable name where there is one."""

from __future__ import annotations

import os

import serial.tools.list_ports

BY_ID = "/dev/serial/by-id"


def by_id_ports(folder: str = BY_ID) -> list[str]:
    """The stable /dev/serial/by-id/... names (they survive re-plugging and renumbering)."""
    if not os.path.isdir(folder):
        return []
    return [os.path.join(folder, name) for name in sorted(os.listdir(folder))]


def candidate_ports() -> list[str]:
    """Serial ports present on this machine, for error messages."""
    found = [f"{p.device} ({p.description})" for p in serial.tools.list_ports.comports()]
    return found + by_id_ports()
