"""The tracker interface: what the loop reads each cycle (architecture: `Tracker.read()`).

A `TrackerSample` holds the base and tip sensor poses in the tracker's frame, in metres, with a
timestamp and a validity flag. `read()` never blocks and never raises: a missing device, a stale
pose or a lost connection is an invalid sample whose `detail` names the cause; the safety
supervisor treats it as a dropout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Pose:
    """A sensor pose: `position_m` (3,) and `rotation` (3×3, sensor → tracker) or None.

    None means a position-only sensor (e.g. a 3-DOF marker).
    """

    position_m: NDArray[np.float64]
    rotation: NDArray[np.float64] | None = None

    @classmethod
    def from_matrix(cls, T: ArrayLike, position_scale: float = 1.0) -> Pose:
        """From a 4×4 homogeneous transform; `position_scale` converts units (mm → m: 1e-3)."""
        m = np.asarray(T, dtype=float)
        if m.shape != (4, 4):
            raise ValueError(f"pose matrix must be 4x4, got {m.shape}")
        return cls(position_m=m[:3, 3] * position_scale, rotation=m[:3, :3].copy())

    @property
    def matrix(self) -> NDArray[np.float64]:
        """4×4 transform (identity rotation if the sensor gives none)."""
        T = np.eye(4)
        T[:3, 3] = self.position_m
        if self.rotation is not None:
            T[:3, :3] = self.rotation
        return T

    @property
    def finite(self) -> bool:
        ok = bool(np.all(np.isfinite(self.position_m)))
        return ok and (self.rotation is None or bool(np.all(np.isfinite(self.rotation))))


@dataclass(frozen=True)
class TrackerSample:
    base: Pose | None
    tip: Pose | None
    #: when the poses were received, on the tracker's clock (seconds, monotonic); for a sample
    #: of two devices, the older of the two
    timestamp_s: float
    valid: bool
    detail: str = ""
    #: age of the older pose at read() time, seconds (NaN if a device never reported)
    age_s: float = math.nan
    #: the source's own time stamp of the older pose (OpenIGTLink: Unix seconds), NaN if unknown
    source_time_s: float = math.nan
    #: the source's time stamps of the base and tip poses in this sample (NaN if unknown)
    base_source_time_s: float = math.nan
    tip_source_time_s: float = math.nan
    #: |tip - base| time stamp difference of the paired poses, seconds (NaN if not both)
    pair_skew_s: float = math.nan


@runtime_checkable
class Tracker(Protocol):
    def read(self) -> TrackerSample:
        """The latest sample; never blocks, never raises."""
        ...

    def close(self) -> None: ...
