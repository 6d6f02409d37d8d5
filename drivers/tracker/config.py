"""The ``tracker:`` section of the daemon config, owned by the tracker drivers (Klipper's way:
each module reads and validates its own section; ``controller.config.daemon_config`` only
composes).

YAML (every key optional; errors name the file and ``tracker.<key>``)::

    tracker: {kind: igtl, host: 127.0.0.1, port: 18944, base_device: BaseToTracker,
              tip_device: TipToTracker, max_age_s: 0.1, max_pair_skew_s: 0.025,
              position_scale: 0.001, connect_timeout_s: 10,
              geometry: {tangent_axis: [1, 0, 0], tip_tangent_axis: [1, 0, 0],
                         normal_axis: null, length_m: null}}

``kind`` is a kind of ``drivers.tracker.registry``; ``geometry`` says how the two markers sit on
the beam (``controller.core.geometry.BeamConvention`` turns their poses into the angle).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from smactl.controller.config import configfile
from smactl.controller.config.configfile import HOST_RULE, HOUR_S, ConfigError
from smactl.controller.core.geometry import BeamConvention
from smactl.drivers.tracker.registry import TRACKERS

SECTION = "tracker"
TRACKER_KINDS = tuple(TRACKERS)
# Axis components: directions, normalised by BeamConvention; a huge component is a typo.
AXIS_LIMITS: dict[str, Any] = {"min": -1000, "max": 1000}
# OpenIGTLink's header holds the device name in 20 bytes; printable ASCII, no space at the ends.
IGTL_NAME_RULE: dict[str, Any] = {
    "pattern": r"[!-~](?:[ -~]{0,18}[!-~])?",
    "pattern_doc": "must be an OpenIGTLink device name: 1-20 printable ASCII characters",
}


@dataclass(frozen=True)
class GeometryConfig:
    tangent_axis: tuple[float, float, float] = field(
        default=(1.0, 0.0, 0.0), metadata=AXIS_LIMITS)
    tip_tangent_axis: tuple[float, float, float] = field(
        default=(1.0, 0.0, 0.0), metadata=AXIS_LIMITS)
    normal_axis: tuple[float, float, float] | None = field(
        default=None, metadata={**AXIS_LIMITS,
                                "doc": "bending-plane normal (signed angle); null: unsigned"})
    length_m: float | None = field(
        default=None, metadata={"exclusive_min": 0, "max": 10, "unit": "m",
                                "doc": "active beam length"})

    def convention(self) -> BeamConvention:
        return BeamConvention(self.tangent_axis, self.tip_tangent_axis, self.normal_axis,
                              self.length_m)


@dataclass(frozen=True)
class TrackerConfig:
    kind: Literal[tuple(TRACKER_KINDS)] = field(  # type: ignore[valid-type]
        default="igtl", metadata={"doc": "tracker driver (smactl.drivers.tracker.registry)"})
    host: str = field(default="127.0.0.1", metadata=HOST_RULE)
    port: int = field(default=18944, metadata={"min": 1, "max": 65535})
    base_device: str = field(default="BaseToTracker", metadata=IGTL_NAME_RULE)
    tip_device: str = field(default="TipToTracker", metadata=IGTL_NAME_RULE)
    max_age_s: float = field(default=0.1, metadata={"exclusive_min": 0, "max": 10, "unit": "s"})
    max_pair_skew_s: float = field(
        default=0.025, metadata={"min": 0, "max": 1, "unit": "s",
                                 "doc": "base/tip sender time stamps paired within this"})
    position_scale: float = field(
        default=1e-3, metadata={"exclusive_min": 0, "max": 1000,
                                "doc": "sender units to m (PLUS: mm, 1e-3)"})
    connect_timeout_s: float = field(
        default=10.0, metadata={"exclusive_min": 0, "max": HOUR_S, "unit": "s",
                                "doc": "start-up wait for the first valid sample"})
    geometry: GeometryConfig = field(default_factory=GeometryConfig)


def from_mapping(mapping: Mapping[str, Any], path: str) -> TrackerConfig:
    """The validated ``tracker:`` section; ``ConfigError`` naming ``path`` and the key."""
    tc = configfile.from_mapping(TrackerConfig, mapping, source=path, prefix=SECTION)
    if tc.base_device == tc.tip_device:
        raise ConfigError(f"{path}: {SECTION}.tip_device: must differ from "
                          f"{SECTION}.base_device ({tc.tip_device!r})")
    try:
        tc.geometry.convention()
    except ValueError as exc:
        raise ConfigError(f"{path}: {SECTION}.geometry: {exc}") from None
    return tc
