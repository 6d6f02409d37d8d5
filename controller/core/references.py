"""Reference bending-angle trajectories.

The paper gives no amplitudes; the project's standard references swing between 5° and 25°
(docs/control.md): sine 15 + 10 sin(2π f t) and a triangle ("ramp") wave between 5° and 25°
starting at its bottom, both evaluated over one full period after one period of settling.
"""

from __future__ import annotations

import csv
import math
import pathlib
from dataclasses import dataclass
from typing import Literal

import numpy as np

from smactl.controller.core.hrnn import FloatArray

Kind = Literal["sine", "ramp", "step", "constant", "csv"]


@dataclass(frozen=True)
class Reference:
    kind: Kind
    freq_hz: float = 0.05
    low_deg: float = 5.0
    high_deg: float = 25.0
    step_time_s: float = 1.0
    times_s: FloatArray | None = None  # for csv
    angles_deg: FloatArray | None = None

    @property
    def period_s(self) -> float:
        return 1.0 / self.freq_hz

    def angle_deg(self, t_s: float) -> float:
        mid, amp = 0.5 * (self.low_deg + self.high_deg), 0.5 * (self.high_deg - self.low_deg)
        if self.kind == "sine":
            return mid + amp * math.sin(2.0 * math.pi * self.freq_hz * t_s)
        if self.kind == "ramp":
            phase = (t_s * self.freq_hz) % 1.0
            tri = 2.0 * phase if phase < 0.5 else 2.0 - 2.0 * phase
            return self.low_deg + (self.high_deg - self.low_deg) * tri
        if self.kind == "step":
            return self.high_deg if t_s >= self.step_time_s else self.low_deg
        if self.kind == "constant":
            return self.high_deg
        assert self.times_s is not None and self.angles_deg is not None
        return float(np.interp(t_s, self.times_s, self.angles_deg))


def sine(freq_hz: float, low_deg: float = 5.0, high_deg: float = 25.0) -> Reference:
    return Reference("sine", freq_hz, low_deg, high_deg)


def ramp(freq_hz: float, low_deg: float = 5.0, high_deg: float = 25.0) -> Reference:
    return Reference("ramp", freq_hz, low_deg, high_deg)


def from_csv(path: str | pathlib.Path) -> Reference:
    """A reference from a CSV file with columns time_s, angle_deg (a header row is allowed)."""
    p = pathlib.Path(path)
    times: list[float] = []
    angles: list[float] = []
    try:
        with p.open(newline="") as fh:
            for lineno, row in enumerate(csv.reader(fh), start=1):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    t, a = float(row[0]), float(row[1])
                except (ValueError, IndexError):
                    if lineno == 1:
                        continue  # header
                    raise ValueError(f"{p}:{lineno}: expected 'time_s,angle_deg'") from None
                if not (math.isfinite(t) and math.isfinite(a)):
                    raise ValueError(f"{p}:{lineno}: non-finite value")
                if times and t <= times[-1]:
                    raise ValueError(f"{p}:{lineno}: time_s must increase")
                times.append(t)
                angles.append(a)
    except FileNotFoundError:
        raise ValueError(f"{p}: reference file not found") from None
    if len(times) < 2:
        raise ValueError(f"{p}: a reference needs at least two rows")
    return Reference(
        "csv",
        times_s=np.array(times),
        angles_deg=np.array(angles),
        freq_hz=1.0 / (times[-1] - times[0]),
    )
