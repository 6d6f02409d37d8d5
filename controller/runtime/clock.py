"""Clocks: the only place the loop gets time from (architecture: "anything that needs the time
gets it from a Clock").

- `MonotonicClock`: the daemon's. `sleep_until` sleeps to an *absolute* monotonic deadline, so
  periods do not drift (docs/logging.md: relative sleeps drifted 673 ms in 20 s). An
  optional busy-wait tail (`spin_s`, default 0 = off) trades CPU for lateness: it sleeps until
  `deadline - spin_s` and spins the rest.
- `SimClock`: for lockstep runs, replay and tests. `sleep_until` jumps the time forward; nothing
  ever waits, and the same calls give the same times (deterministic).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Monotonic seconds (arbitrary origin)."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return once `now() >= t` (immediately if already past)."""
        ...

    def wall_time_ns(self) -> int:
        """Wall-clock time in ns since the Unix epoch (for log timestamps viewers show)."""
        ...


class MonotonicClock:
    """time.monotonic with absolute-deadline sleeps and an optional busy-wait tail."""

    def __init__(self, spin_s: float = 0.0) -> None:
        if not 0.0 <= spin_s <= 0.01:
            raise ValueError(f"spin_s must be in [0, 0.01] s, got {spin_s}")
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        coarse = t - self.spin_s
        while True:
            remaining = coarse - time.monotonic()
            if remaining <= 0:
                break
            time.sleep(remaining)  # may wake early on some platforms: loop
        if self.spin_s > 0:
            while time.monotonic() < t:
                pass

    def wall_time_ns(self) -> int:
        return time.time_ns()


class SimClock:
    """Simulated time: advances only when slept on (or by `advance`). Deterministic."""

    def __init__(self, start_s: float = 0.0, wall_epoch_ns: int = 1_765_620_000_000_000_000):
        # default epoch: 2025-12-13T10:00:00Z, so simulated logs carry a plausible date
        self._t = float(start_s)
        self._start = float(start_s)
        self.wall_epoch_ns = int(wall_epoch_ns)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self._t = float(t)

    def advance(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot advance by a negative time {dt_s}")
        self._t += dt_s

    def wall_time_ns(self) -> int:
        return self.wall_epoch_ns + round((self._t - self._start) * 1e9)
