"""Open-loop voltage "controllers" for identification and training runs (paper 2.7, 2.8).

They implement the ``Controller`` protocol (``controllers.py``), so a step, a ramp or the
Figure-6 excitation runs through the same loop as a closed-loop run: the daemon on hardware,
``run_lockstep`` in simulation, and replay afterwards. The state carries the elapsed time; the
reference is ignored; only the ramp reads the measurement (it stops rising once the measured
angle reaches its target, then holds).

Time convention (as in the loop and ``identification``): the command of step k is computed at
``t_k`` (the state's elapsed time before the step) and held until ``t_{k+1}``.

Profiles:

- :class:`StepProfile`  ``volts`` for ``hold_s``, then 0 V for ``off_s`` (cooling tail).
- :class:`RampProfile`  ``start_volts + rate_v_per_s · t`` until the measured angle reaches
  ``until_deg`` (or ``max_volts``), then that voltage held for ``hold_s``, then 0 V for ``off_s``.
- :class:`TableProfile` straight lines between breakpoints ``(times_s, volts)``, 0 V after the
  last one (the Figure-6 excitations of ``controller.ident.excitation``).

Diagnostics: :class:`OpenLoopDiagnostics` (``volts_cmd``, ``phase`` with the codes of
:data:`PHASES`); ``StepResult.finished`` turns True once the profile has played out.

A tendon pair (:class:`PairOpenLoop`, ``channels = 2``): one profile drives the chosen tendon
(:class:`PairDrive`: ``"a"`` or ``"b"``) while the other is held at ``hold_volts`` (0 V: cold,
or its co-contraction bias) for the whole run. The profile sees the bend *towards* the driven
tendon (θ for A, −θ for B: ``sim.plant.pair``'s sign), so a ramp's ``until_deg`` is a bend
towards it either way. Diagnostics :class:`PairOpenLoopDiagnostics`; the run's result is a
``controller.core.antagonistic.PairStepResult`` (A's volts, B's volts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar

import numpy as np

from smactl.controller.core.antagonistic import SIDES, PairStepResult
from smactl.controller.core.controllers import StepResult

#: phase name → the number logged in the diagnostics (diagnostics are floats)
PHASES: dict[str, float] = {"on": 1.0, "ramp": 2.0, "hold": 3.0, "off": 0.0, "table": 4.0,
                            "done": -1.0}


def _check(name: str, value: float, *, positive: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be a {kind} finite number, got {value!r}")
    return v


@dataclass(frozen=True)
class StepProfile:
    volts: float
    hold_s: float
    off_s: float = 20.0

    def __post_init__(self) -> None:
        _check("volts", self.volts, positive=True)
        _check("hold_s", self.hold_s, positive=True)
        _check("off_s", self.off_s)

    @property
    def duration_s(self) -> float:
        return self.hold_s + self.off_s


@dataclass(frozen=True)
class RampProfile:
    rate_v_per_s: float = 0.0245  # the paper's 24.5 mV/s
    until_deg: float = 20.0
    start_volts: float = 0.0
    hold_s: float = 5.0
    off_s: float = 0.0
    max_volts: float = 4.0
    max_ramp_s: float = 600.0  # the ramp gives up (holds) after this long

    def __post_init__(self) -> None:
        _check("rate_v_per_s", self.rate_v_per_s, positive=True)
        if not math.isfinite(self.until_deg):
            raise ValueError(f"until_deg must be finite, got {self.until_deg!r}")
        _check("start_volts", self.start_volts)
        _check("hold_s", self.hold_s)
        _check("off_s", self.off_s)
        _check("max_volts", self.max_volts, positive=True)
        _check("max_ramp_s", self.max_ramp_s, positive=True)
        if self.start_volts > self.max_volts:
            raise ValueError("start_volts must not exceed max_volts")

    @property
    def duration_s(self) -> float:
        """Upper bound (the ramp usually ends earlier, when the angle reaches its target)."""
        return self.max_ramp_s + self.hold_s + self.off_s


@dataclass(frozen=True)
class TableProfile:
    times_s: tuple[float, ...]
    volts: tuple[float, ...]
    name: str = "table"

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        v = np.asarray(self.volts, dtype=float)
        if t.ndim != 1 or t.shape != v.shape or t.size < 2:
            raise ValueError("times_s and volts must be 1-D of one length ≥ 2")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError("times_s and volts must be finite")
        if t[0] != 0 or np.any(np.diff(t) <= 0):
            raise ValueError("times_s must start at 0 and strictly increase")
        if np.any(v < 0):
            raise ValueError("volts must be non-negative")

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])


Profile = StepProfile | RampProfile | TableProfile


@dataclass(frozen=True)
class OpenLoopDiagnostics:
    volts_cmd: float
    phase: float  # PHASES code


@dataclass(frozen=True)
class OpenLoopState:
    t_s: float = 0.0  # elapsed time at the start of this step
    ramp_volts: float = 0.0  # ramp: the voltage reached (held after the target)
    reached_s: float | None = None  # ramp: time the target was reached (or the ramp gave up)


@dataclass(frozen=True)
class OpenLoop:
    """An open-loop voltage source behind the ``Controller`` interface."""

    profile: Profile
    v_max_volts: float = 4.0  # a final clamp, as the closed-loop controllers have
    name: str = field(default="openloop")

    def initial_state(self) -> OpenLoopState:
        p = self.profile
        return OpenLoopState(0.0, p.start_volts if isinstance(p, RampProfile) else 0.0)

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s

    def step(
        self, state: OpenLoopState, measurement: float, reference: float, dt: float
    ) -> tuple[OpenLoopState, StepResult[OpenLoopDiagnostics]]:
        t, p = state.t_s, self.profile
        new = state
        if isinstance(p, StepProfile):
            volts, phase = (p.volts, "on") if t < p.hold_s - 1e-9 else (0.0, "off")
        elif isinstance(p, TableProfile):
            if t <= p.duration_s + 1e-9:
                volts, phase = float(np.interp(t, p.times_s, p.volts)), "table"
            else:
                volts, phase = 0.0, "done"
        else:
            new, volts, phase = self._ramp(p, state, measurement)
        volts = min(max(volts, 0.0), self.v_max_volts)
        after = OpenLoopState(t + dt, new.ramp_volts, new.reached_s)
        diag = OpenLoopDiagnostics(volts, PHASES[phase])
        return after, StepResult(volts, diag, finished=self.finished(after))

    @staticmethod
    def _ramp(
        p: RampProfile, state: OpenLoopState, measurement: float
    ) -> tuple[OpenLoopState, float, str]:
        t = state.t_s
        if state.reached_s is None:
            reached = (
                (math.isfinite(measurement) and measurement >= p.until_deg)
                or t >= p.max_ramp_s
            )
            if not reached:
                v = min(p.start_volts + p.rate_v_per_s * t, p.max_volts)
                return OpenLoopState(t, v, None), v, "ramp"
            state = OpenLoopState(t, state.ramp_volts, t)
        assert state.reached_s is not None
        since = t - state.reached_s
        if since < p.hold_s - 1e-9:
            return state, state.ramp_volts, "hold"
        return state, 0.0, "off" if since < p.hold_s + p.off_s - 1e-9 else "done"

    def finished(self, state: OpenLoopState) -> bool:
        """True once the profile has played out (the loop may stop)."""
        p = self.profile
        if isinstance(p, RampProfile):
            return state.reached_s is not None and (
                state.t_s - state.reached_s >= p.hold_s + p.off_s - 1e-9
            )
        return state.t_s >= p.duration_s - 1e-9


TENDONS = ("a", "b")


@dataclass(frozen=True)
class PairDrive:
    """Which tendon of a pair a profile drives, and the other's fixed voltage."""

    tendon: str  # "a" (positive angles) or "b"
    hold_volts: float = 0.0  # the other tendon's voltage for the whole run

    def __post_init__(self) -> None:
        if self.tendon not in TENDONS:
            raise ValueError(f"tendon must be 'a' or 'b', got {self.tendon!r}")
        _check("hold_volts", self.hold_volts)

    @property
    def index(self) -> int:
        """0 for A, 1 for B."""
        return TENDONS.index(self.tendon)

    @property
    def side(self) -> float:
        """+1 for A, −1 for B: the bend towards the tendon is ``side × θ``."""
        return SIDES[self.index]


@dataclass(frozen=True)
class PairOpenLoopDiagnostics:
    volts_cmd: float  # the driven tendon's profile voltage
    phase: float  # PHASES code
    volts_hold: float  # the other tendon's
    side: float  # +1: A driven, −1: B driven


@dataclass(frozen=True)
class PairOpenLoop:
    """An open-loop profile on one tendon of a pair, the other held (module docstring)."""

    profile: Profile
    drive: PairDrive
    v_max_volts: float = 4.0  # a final clamp on both channels
    name: str = field(default="pair-openloop")
    channels: ClassVar[int] = 2  # two voltages out: the runtime drives both PWM channels

    @cached_property
    def _one(self) -> OpenLoop:
        """The driven tendon's single-channel profile player."""
        return OpenLoop(self.profile, self.v_max_volts)

    def initial_state(self) -> OpenLoopState:
        return self._one.initial_state()

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s

    def finished(self, state: OpenLoopState) -> bool:
        return self._one.finished(state)

    def step(self, state: OpenLoopState, measurement: float, reference: float, dt: float
             ) -> tuple[OpenLoopState, PairStepResult]:
        d = self.drive
        after, one = self._one.step(state, d.side * measurement, reference, dt)
        hold = min(d.hold_volts, self.v_max_volts)
        volts = (one.volts, hold) if d.index == 0 else (hold, one.volts)
        diag = PairOpenLoopDiagnostics(one.volts, one.diagnostics.phase, hold, d.side)
        return after, PairStepResult(volts[0], volts[1], diag, finished=one.finished)
