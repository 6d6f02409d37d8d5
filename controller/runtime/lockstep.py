"""Lockstep closed-loop runner on a simulated clock.

The 50 Hz controller and the plant advance together: each period the controller sees the
measured angle and the reference, its voltage is held (zero-order hold) while the plant
integrates the period at its own finer step. No wall clock is involved, so a run is
deterministic for a given seed and runs as fast as the code allows.

The plant is anything with ``step(volts, dt_s)``, ``measure_angle_deg()`` (None = dropout) and
``temp_c`` / ``angle_deg`` properties (``sim.plant.hem.Plant``); controller/ does not import sim/.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from controller.core.controllers import Controller
from controller.core.hrnn import FloatArray
from controller.core.references import Reference


class PlantLike(Protocol):
    def step(self, volts: float, dt_s: float) -> float: ...

    def measure_angle_deg(self) -> float | None: ...

    @property
    def temp_c(self) -> float: ...

    @property
    def angle_deg(self) -> float: ...


@dataclass(frozen=True)
class RunResult:
    controller: str
    time_s: FloatArray
    reference_deg: FloatArray
    measured_deg: FloatArray
    true_deg: FloatArray
    temp_true_c: FloatArray
    volts: FloatArray
    diagnostics: dict[str, FloatArray]

    def window(self, t0_s: float, t1_s: float) -> np.ndarray:
        return (self.time_s >= t0_s - 1e-9) & (self.time_s < t1_s - 1e-9)

    def rms_error_deg(self, t0_s: float, t1_s: float) -> float:
        """RMS of (reference − true angle) over [t0, t1)."""
        w = self.window(t0_s, t1_s)
        return float(np.sqrt(np.mean((self.reference_deg[w] - self.true_deg[w]) ** 2)))

    def rms_volts(self, t0_s: float, t1_s: float) -> float:
        w = self.window(t0_s, t1_s)
        return float(np.sqrt(np.mean(self.volts[w] ** 2)))


def run_lockstep(
    controller: Controller,
    plant: PlantLike,
    reference: Reference,
    duration_s: float,
    dt_s: float = 0.02,
    progress: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Run ``controller`` against ``plant`` for ``duration_s``; returns every sample.

    At sample q (time q·dt) the controller sees θm(q) and θr(q) and outputs V(q), which the plant
    holds over [q·dt, (q+1)·dt). The error is scored on the plant's true angle at the sample
    instant (the measurement adds only noise). A dropout (None) is held at the last value.
    """
    n = round(duration_s / dt_s)
    time_s = np.arange(n) * dt_s
    ref = np.empty(n)
    meas = np.empty(n)
    true = np.empty(n)
    temp = np.empty(n)
    volts = np.empty(n)
    diags: dict[str, list[float]] = {}
    state = controller.initial_state()
    last = plant.angle_deg
    for q in range(n):
        m = plant.measure_angle_deg()
        last = last if m is None or not math.isfinite(m) else m
        ref[q] = reference.angle_deg(q * dt_s)
        meas[q], true[q], temp[q] = last, plant.angle_deg, plant.temp_c
        state, v, d = controller.step(state, last, float(ref[q]), dt_s)
        volts[q] = v
        for k, val in d.items():
            diags.setdefault(k, []).append(val)
        plant.step(v, dt_s)
        if progress is not None and (q % 250 == 0 or q == n - 1):
            progress(q + 1, n)
    return RunResult(
        controller.name,
        time_s,
        ref,
        meas,
        true,
        temp,
        volts,
        {k: np.asarray(v) for k, v in diags.items()},
    )
