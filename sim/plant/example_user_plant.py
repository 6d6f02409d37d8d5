"""An example of a user's own plant model for ``smactl commission --sim --plant``.

Any object with the lockstep plant protocol (``controller.runtime.lockstep.PlantLike``) can be
commissioned, tuned and reproduced in simulation:

- ``step(volts, dt_s) -> float``: apply ``volts`` for ``dt_s`` seconds, return the angle (°);
- ``temp_c`` and ``angle_deg``: the present tendon temperature (°C) and bending angle (°);
- optionally ``length_m`` (the beam's active length, for the simulated tracker's poses; else
  the config's ``tracker.geometry.length_m``).

A factory (a callable with no arguments, returning a fresh plant at its initial state) is what
the command line names: ``--plant module:factory``. The entry points call it once per run.

This one is deliberately not the project's HEM plant: a first-order thermal model with other
numbers than the paper's (h = 0.40 1/s, γ = 1.80 K/(s V²), T∞ = 22 °C) and a smooth,
rate-independent hysteresis — a play operator between two logistic branches: the transformed
fraction x stays where it is while the temperature moves between the cooling branch
σ((T − T_c)/w) (above) and the heating branch σ((T − T_h)/w) (below), and is pushed along a
branch when the temperature leaves that band, so heating and cooling follow different curves
and reversals inside the band make minor loops. The angle is θ_max · x.

    smactl commission --sim --plant smactl.sim.plant.example_user_plant:make_plant --out logs/mine
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ExampleParams:
    h_per_s: float = 0.40  # heat loss, 1/s
    gamma_k_per_s_v2: float = 1.80  # heating per V², K/(s V²)
    t_inf_c: float = 22.0  # room, °C
    t_heat_c: float = 62.0  # centre of the heating branch, °C
    t_cool_c: float = 48.0  # centre of the cooling branch, °C
    width_k: float = 4.0  # logistic width of both branches, K
    angle_max_deg: float = 65.0
    length_m: float = 0.088


def _sigma(z: float) -> float:
    return 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, z))))


class ExamplePlant:
    """First-order thermal model + smooth play-type hysteresis (module docstring)."""

    def __init__(self, params: ExampleParams | None = None) -> None:
        self.p = params or ExampleParams()
        self.length_m = self.p.length_m
        self._temp_c = self.p.t_inf_c
        self._x = 0.0

    def step(self, volts: float, dt_s: float) -> float:
        p = self.p
        t_ss = p.t_inf_c + p.gamma_k_per_s_v2 / p.h_per_s * volts * volts  # eq 13 at rest
        self._temp_c = t_ss + (self._temp_c - t_ss) * math.exp(-p.h_per_s * dt_s)
        lower = _sigma((self._temp_c - p.t_heat_c) / p.width_k)  # heating branch
        upper = _sigma((self._temp_c - p.t_cool_c) / p.width_k)  # cooling branch
        self._x = min(max(self._x, lower), upper)
        return self.angle_deg

    @property
    def temp_c(self) -> float:
        return self._temp_c

    @property
    def angle_deg(self) -> float:
        return self.p.angle_max_deg * self._x


def make_plant() -> ExamplePlant:
    """The factory ``--plant smactl.sim.plant.example_user_plant:make_plant`` names."""
    return ExamplePlant()
