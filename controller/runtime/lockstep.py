"""Lockstep closed-loop runs on a simulated clock, through the one cycle.

A lockstep run is the daemon's cycle (``controller.runtime.cycle``: geometry, safety filter,
controller, supervisor, duty) with simulated devices on a ``SimClock``: a plant, an in-process
tracker over the same pose model as ``smactl sim``'s tracker server, and an in-process MCU port
over the virtual MCU's firmware model (real frames, so duty quantisation, the duty ceiling and
the command watchdog are in the loop). No wall clock is involved: a run is deterministic for a
given seed and runs as fast as the code allows.

Per period [t, t+dt): the cycle at t reads the tracker's newest sample, its duty goes to the MCU
port, the MCU's reply is folded back (``cycle.after_write``), the cycle is logged if a logger is
given (``controller.runtime.cyclelog.write_cycle``, the daemon's channels without ``/timing``),
then the plant integrates to t+dt with the voltage of the duty the MCU *applies*,
``V = Vs·√duty``, piecewise between the tracker's sample instants, where the tracker observes the
plant's true angle. A run stops after ``duration_s`` or when an open-loop profile finishes.

A tendon pair (a controller with two channels, ``cycle.channels``) runs the same way on a pair
plant (``step(volts_a, volts_b, dt_s)``, ``temp_c`` a pair) and a two-channel MCU port
(``command_pair``, ``applied_duties``): both duties go out in one frame and each tendon gets the
voltage of the duty its channel applies.

controller/runtime does not import sim/: the devices come in through the protocols below; the
workflows compose them with sim/ (``controller.workflows.simrun``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np

from smactl.controller.core.hrnn import FloatArray
from smactl.controller.core.pwm import duty_to_volts
from smactl.controller.runtime import cycle as cy
from smactl.controller.runtime.clock import SimClock
from smactl.drivers.mcu.status import LinkState, McuStatus
from smactl.drivers.tracker.base import TrackerSample


class PlantLike(Protocol):
    def step(self, volts: float, dt_s: float) -> float: ...

    @property
    def temp_c(self) -> float: ...

    @property
    def angle_deg(self) -> float: ...


class SimTrackerLike(Protocol):
    sample_period_s: float

    def observe(self, t_s: float, angle_deg: float) -> None: ...

    def read(self) -> TrackerSample: ...


class SimMcuLike(Protocol):
    """The daemon's MCU port (connect, activate/deactivate, command, state, close) plus what
    the plant needs: the duty applied at a time."""

    def connect(self) -> Any: ...

    def activate(self) -> None: ...

    def deactivate(self) -> None: ...

    def command(self, duty: float) -> McuStatus: ...

    def command_pair(self, duty_a: float, duty_b: float) -> McuStatus: ...

    @property
    def state(self) -> LinkState: ...

    def close(self) -> None: ...

    def applied_duty(self, now_s: float) -> float: ...

    def applied_duties(self, now_s: float) -> tuple[float, float]: ...


@dataclass(frozen=True)
class LockstepDevices:
    plant: PlantLike
    tracker: SimTrackerLike
    mcu: SimMcuLike
    clock: SimClock


@dataclass(frozen=True)
class RunResult:
    controller: str
    time_s: FloatArray
    reference_deg: FloatArray
    measured_deg: FloatArray  # the geometry's angle of the tracker sample (NaN if invalid)
    true_deg: FloatArray  # the plant's at the cycle's instant
    temp_true_c: FloatArray
    volts: FloatArray  # applied to the plant: Vs·√(the MCU's applied duty) over the period
    diagnostics: dict[str, FloatArray]  # the controller's, NaN where it did not run
    requested_volts: FloatArray | None = None  # the controller's output
    duty: FloatArray | None = None  # commanded
    safety: tuple[str, ...] = ()  # the supervisor's mode per cycle
    faults: int = 0
    cycle_s: FloatArray | None = None  # wall time of each cycle() call (benchmarks)
    # the safety filter's largest accepted |sum of model innovations| over its window (deg;
    # 0 with no model check): what commissioning sets safety.drift_window_limit_deg from
    window_peak_deg: float = 0.0
    # a tendon pair: tendon B's applied volts and true temperature (None with one tendon;
    # ``volts`` and ``temp_true_c`` are then tendon A's)
    volts_b: FloatArray | None = None
    temp_true_b_c: FloatArray | None = None

    def window(self, t0_s: float, t1_s: float) -> np.ndarray:
        return (self.time_s >= t0_s - 1e-9) & (self.time_s < t1_s - 1e-9)

    def rms_error_deg(self, t0_s: float, t1_s: float) -> float:
        """RMS of (reference − true angle) over [t0, t1)."""
        w = self.window(t0_s, t1_s)
        return float(np.sqrt(np.mean((self.reference_deg[w] - self.true_deg[w]) ** 2)))

    def rms_volts(self, t0_s: float, t1_s: float) -> float:
        w = self.window(t0_s, t1_s)
        return float(np.sqrt(np.mean(self.volts[w] ** 2)))

    def truncated(self, n: int) -> RunResult:
        """The first ``n`` cycles."""
        def cut(a: Any) -> Any:
            return None if a is None else a[:n]
        return RunResult(self.controller, self.time_s[:n], self.reference_deg[:n],
                         self.measured_deg[:n], self.true_deg[:n], self.temp_true_c[:n],
                         self.volts[:n], {k: v[:n] for k, v in self.diagnostics.items()},
                         cut(self.requested_volts), cut(self.duty), self.safety[:n],
                         self.faults, cut(self.cycle_s), self.window_peak_deg,
                         cut(self.volts_b), cut(self.temp_true_b_c))

    def mean_power_v2(self, t0_s: float, t1_s: float) -> float:
        """Mean Σ V² over [t0, t1) (both tendons of a pair): the electrical power × R."""
        w = self.window(t0_s, t1_s)
        v2 = self.volts[w] ** 2
        if self.volts_b is not None:
            v2 = v2 + self.volts_b[w] ** 2
        return float(np.mean(v2))


def run_lockstep(
    cfg: cy.CycleConfig,
    devices: LockstepDevices,
    duration_s: float,
    dt_s: float = 0.02,
    progress: Callable[[int, int], None] | None = None,
    on_cycle: Callable[[cy.CycleRecord, Any, float], None] | None = None,
    corrupt: Callable[[float, Any], Any] | None = None,
) -> RunResult:
    """Run the cycle against the simulated devices for ``duration_s`` (module docstring).

    ``on_cycle(record, mcu_status, true_temp_c)`` is called after each cycle's write (the
    logging hook). The error is scored on the plant's true angle at the cycle's instant.
    ``corrupt(t_s, angle)`` (fault injection for the safety filter's tests and
    benchmarks/measure_filter.py) returns the ``AngleResult`` the cycle gets instead of the
    tracker sample's geometry (a spike, a walking bias).
    """
    plant, tracker, mcu, clock = devices.plant, devices.tracker, devices.mcu, devices.clock
    pair = cy.channels(cfg.controller) == 2
    plant_pair = isinstance(plant.temp_c, tuple)
    if pair != plant_pair:
        raise ValueError(f"controller {cfg.controller.name!r} drives {2 if pair else 1} "
                         f"tendon(s), the plant has {2 if plant_pair else 1}")
    n = round(duration_s / dt_s)
    sp = tracker.sample_period_s
    supply = cfg.supply_volts
    t0 = clock.now()
    mcu.connect()
    tracker.observe(t0, plant.angle_deg)
    next_sample = 1
    state = cy.initial_state(cfg, link_state=mcu.state)
    arming = cy.Arming()
    rows: list[tuple[float, ...]] = []
    diags: list[Any] = []
    modes: list[str] = []
    cycle_s: list[float] = []
    for q in range(n):
        t = q * dt_s
        clock.sleep_until(t0 + t)
        true_deg, temp_c = plant.angle_deg, plant.temp_c
        temp_a, temp_b = temp_c if pair else (temp_c, math.nan)
        sample = tracker.read()
        c0 = time.perf_counter()
        angle = None if corrupt is None else corrupt(t, cy.sample_angle(sample, cfg.convention))
        state, rec = cy.cycle(cfg, state, cy.CycleInputs(t, dt_s, sample, angle=angle))
        cycle_s.append(time.perf_counter() - c0)
        # the link may arm the MCU only as the supervisor's recovery allows (as the daemon)
        arming.apply(state, mcu)
        status = mcu.command_pair(rec.duty, rec.duty_b) if pair else mcu.command(rec.duty)
        state = cy.after_write(state, cy.feedback(status, mcu.state))
        if on_cycle is not None:
            on_cycle(rec, status, temp_c)
        # the plant over [t, t + dt): the applied duty's volts, observed at sample instants
        t_end, t_seg = t + dt_s, t
        volts_sq_s = volts_b_sq_s = 0.0
        while True:
            ts = next_sample * sp
            seg_end = ts if ts <= t_end + 1e-12 else t_end
            if seg_end > t_seg:
                if pair:
                    da, db = mcu.applied_duties(t0 + t_seg)
                    v, vb = duty_to_volts(da, supply), duty_to_volts(db, supply)
                    plant.step(v, vb, seg_end - t_seg)  # type: ignore[call-arg]
                    volts_b_sq_s += vb * vb * (seg_end - t_seg)
                else:
                    v = duty_to_volts(mcu.applied_duty(t0 + t_seg), supply)
                    plant.step(v, seg_end - t_seg)
                volts_sq_s += v * v * (seg_end - t_seg)
                t_seg = seg_end
            if ts <= t_end + 1e-12:
                tracker.observe(t0 + ts, plant.angle_deg)
                next_sample += 1
                continue
            break
        rows.append((t, rec.reference_deg, rec.angle.angle_deg, true_deg, temp_a,
                     math.sqrt(volts_sq_s / dt_s), rec.requested_volts, rec.duty,
                     math.sqrt(volts_b_sq_s / dt_s), temp_b))
        diags.append(None if rec.step is None else rec.step.diagnostics)
        modes.append(rec.mode.value)
        if progress is not None and (q % 250 == 0 or q == n - 1):
            progress(q + 1, n)
        if state.finished:
            break
    clock.sleep_until(t0 + len(rows) * dt_s)
    mcu.close()
    arr = np.array(rows, dtype=float).reshape(-1, 10)
    return RunResult(
        cfg.controller.name, arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4], arr[:, 5],
        _diagnostic_arrays(diags), arr[:, 6], arr[:, 7], tuple(modes), state.safety.faults,
        np.asarray(cycle_s), state.safety.window_peak_deg,
        arr[:, 8] if pair else None, arr[:, 9] if pair else None)


def _diagnostic_arrays(diags: list[Any]) -> dict[str, FloatArray]:
    example = next((d for d in diags if d is not None), None)
    if example is None:
        return {}
    names = [f.name for f in fields(example)]
    out = {k: np.full(len(diags), math.nan) for k in names}
    for i, d in enumerate(diags):
        if d is not None:
            for k in names:
                out[k][i] = getattr(d, k)
    return out
