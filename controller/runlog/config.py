"""The ``log:`` section of the daemon config, owned by the run log (Klipper's way: each module
reads and validates its own section; ``controller.config.daemon_config`` only composes).

YAML (every key optional; errors name the file and ``log.<key>``)::

    log: {folder: logs, name_prefix: smactl, flush_period_s: 1.0, fsync_period_s: 5.0,
          compression: zstd}

``folder`` is relative to the config file's folder (``LoadedConfig.log_folder``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from smactl.controller.config import configfile

SECTION = "log"


@dataclass(frozen=True)
class LogConfig:
    folder: str = field(default="logs", metadata={
        "doc": "relative to the config's folder (a shipped config: $SMACTL_LOG_DIR or ./logs)"})
    name_prefix: str = field(
        default="smactl", metadata={"pattern": r"[A-Za-z0-9._-]{1,64}",
                                    "pattern_doc": "must be 1-64 of A-Z a-z 0-9 . _ - "
                                                   "(a file-name prefix)"})
    flush_period_s: float = field(
        default=1.0, metadata={"exclusive_min": 0, "max": 60, "unit": "s"})
    fsync_period_s: float = field(
        default=5.0, metadata={"min": 0, "max": 600, "unit": "s", "doc": "0: off"})
    compression: Literal["none", "lz4", "zstd"] = "zstd"


def from_mapping(mapping: Mapping[str, Any], path: str) -> LogConfig:
    """The validated ``log:`` section; ``ConfigError`` naming ``path`` and the key."""
    return configfile.from_mapping(LogConfig, mapping, source=path, prefix=SECTION)
