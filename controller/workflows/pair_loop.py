"""The one lockstep loop of the bandwidth study and the pair's fair fight (50 Hz, no link).

Per step k (``SAMPLE_PERIOD_S`` = 20 ms): the simulated tracker (:class:`Tracker`: the noisy
base and tip poses of config/sim.yaml's tracker model, ``sim.devices.tracker_model``, then
``controller.core.geometry``'s signed angle about the beam's normal axis) measures the true
angle, the controller steps on it with the reference of step k, the plant is stepped with the
voltages held over the period. The trace (:class:`Trace`) records, per step, the true angle at
the step's end, the reference of the *next* instant (the one the angle is scored against) and
the step's Σ V² (V², summed over the tendons: the power is Σ V²/R; the plant files carry no wire
resistance, so it stays per ohm).

``step(theta_m_deg, reference_deg) -> (true_deg, volts2)`` is the caller's closure (plant and
controller); :func:`pair_step_fn` makes it for a pair controller on a ``PairPlant``, and
:func:`run_pair` runs one reference function on the pair. The references are functions of the
step index (``ref_at(k)``, degrees), so a caller's grid is exact.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from smactl.controller.config import shipped
from smactl.controller.core.geometry import BeamConvention, bending_angle

SAMPLE_PERIOD_S = 0.02
StepFn = Callable[[float, float], tuple[float, float]]
RefAt = Callable[[int], float]


class Tracker:
    """The simulated tracker's angle: noisy poses of the true angle, then the geometry."""

    def __init__(self, length_m: float, seed: int) -> None:
        from smactl.controller.config.daemon_config import load_daemon_config
        from smactl.sim.devices.tracker_model import TrackerModel

        sc = load_daemon_config(shipped.data_file("sim.yaml")).config.sim
        self.model = TrackerModel(length_m=length_m, position_noise_m=sc.position_noise_m,
                                  orientation_noise_deg=sc.orientation_noise_deg, seed=seed)
        self.convention = BeamConvention(normal_axis=(0.0, 0.0, 1.0), length_m=length_m)
        self.last = 0.0

    def angle_deg(self, true_deg: float) -> float:
        base, tip = self.model.poses_m(true_deg)
        r = bending_angle(base[:3, 3], base[:3, :3], tip[:3, 3], tip[:3, :3], self.convention)
        if r.valid and math.isfinite(r.angle_deg):
            self.last = r.angle_deg
        return self.last


@dataclass(frozen=True)
class Trace:
    """One run, per step k: the true angle at its end, the reference of that instant (step
    k + 1's), and the step's Σ V²."""

    true_deg: np.ndarray
    reference_deg: np.ndarray
    power_v2: np.ndarray

    def window(self, start: int, stop: int) -> tuple[float, float]:
        """(RMS error reference − true angle, mean Σ V²) over steps ``start`` … ``stop`` − 1."""
        e = self.reference_deg[start:stop] - self.true_deg[start:stop]
        if e.size == 0:
            raise ValueError(f"empty window {start}:{stop} of {self.true_deg.size} steps")
        return float(np.sqrt(np.mean(e * e))), float(np.mean(self.power_v2[start:stop]))


def lockstep(ref_at: RefAt, n_steps: int, step: StepFn, tracker: Tracker) -> Trace:
    """``n_steps`` steps of the loop (module docstring), from the cold, straight beam."""
    true_deg = 0.0
    out = np.empty((3, n_steps))
    for k in range(n_steps):
        true_deg, volts2 = step(tracker.angle_deg(true_deg), ref_at(k))
        out[0, k], out[1, k], out[2, k] = true_deg, ref_at(k + 1), volts2
    return Trace(out[0], out[1], out[2])


def pair_step_fn(controller: Any, plant: Any, dt_s: float = SAMPLE_PERIOD_S) -> StepFn:
    """The loop's step for a pair controller (``controller.core.antagonistic``) on a
    ``sim.plant.pair.PairPlant``: controller state kept in the closure."""
    state = controller.initial_state()

    def step(theta_m: float, ref: float) -> tuple[float, float]:
        nonlocal state
        state, res = controller.step(state, theta_m, ref, dt_s)
        return plant.step(res.volts_a, res.volts_b, dt_s), res.power_w_per_ohm

    return step


def run_pair(controller: Any, ref_at: RefAt, n_steps: int, params: Any = None,
             seed: int = 0) -> Trace:
    """``controller`` on a fresh pair plant (``params``: ``PairParams``; None: the shipped
    config/plant-pair.yaml) with the tracker's noise seeded by ``seed``."""
    from smactl.sim.plant.pair import PairPlant, load_pair_params

    p = load_pair_params() if params is None else params
    plant = PairPlant(p)
    return lockstep(ref_at, n_steps, pair_step_fn(controller, plant), Tracker(p.length_m, seed))
