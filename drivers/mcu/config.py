"""The ``mcu:`` section of the daemon config, owned by the MCU driver (Klipper's way: each
module reads and validates its own section; ``controller.config.daemon_config`` only composes).

YAML (every key optional; errors name the file and ``mcu.<key>``)::

    mcu: {port: /dev/smactl-mcu, baud: 250000, reply_timeout_s: 0.004, connect_timeout_s: 5,
          command_timeout_ms: 200, supply_volts: 5.0, board_id: null}

``board_id`` may be written as an integer or a hex string ("0x1a2b3c4d" or "1a2b3c4d").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from smactl.controller.config import configfile
from smactl.controller.config.configfile import HOUR_S, ConfigError

SECTION = "mcu"


@dataclass(frozen=True)
class McuConfig:
    port: str = field(default="/dev/smactl-mcu", metadata={
        "pattern": r".+", "pattern_doc": "must not be empty", "doc": "serial port (stable name)"})
    baud: int = field(default=250000, metadata={"min": 1200, "max": 4_000_000})
    reply_timeout_s: float = field(
        default=0.004, metadata={"exclusive_min": 0, "max": 0.1, "unit": "s",
                                 "doc": "wait per try; up to 3 tries within 12 ms"})
    connect_timeout_s: float = field(
        default=5.0, metadata={"exclusive_min": 0, "max": HOUR_S, "unit": "s"})
    command_timeout_ms: int | None = field(
        default=200, metadata={"min": 20, "max": 2000, "unit": "ms",
                               "doc": "MCU command watchdog (SET_TIMEOUT); null: keep"})
    supply_volts: float = field(
        default=5.0, metadata={"exclusive_min": 0, "max": 48, "unit": "V",
                               "doc": "PWM supply: duty = V^2 / Vs^2"})
    board_id: int | None = field(
        default=None, metadata={"min": 1, "max": 0xFFFFFFFE,
                                "doc": "the MCU's board id (IDENT), int or hex string; null: the "
                                       "board seen at start-up"})


def from_mapping(mapping: Mapping[str, Any], path: str) -> McuConfig:
    """The validated ``mcu:`` section; ``ConfigError`` naming ``path`` and the key."""
    return configfile.from_mapping(McuConfig, _board_id_from_hex(mapping, path), source=path,
                                   prefix=SECTION)


def _board_id_from_hex(mapping: Mapping[str, Any], path: str) -> Mapping[str, Any]:
    """`board_id` written as a hex string ("0x1a2b3c4d" or "1a2b3c4d"): to int."""
    if not (isinstance(mapping, Mapping) and isinstance(mapping.get("board_id"), str)):
        return mapping
    text = mapping["board_id"].strip()
    try:
        value = int(text, 16)
    except ValueError:
        raise ConfigError(f"{path}: {SECTION}.board_id: expected an integer or a hex string like "
                          f"0x1a2b3c4d, got {text!r}") from None
    return {**mapping, "board_id": value}
