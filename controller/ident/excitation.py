"""Figure-6-style excitations for HRNN training and testing (paper sections 2.8, 3.2).

The paper drives its plant with "a relatively slow, piecewise linear alternating voltage" that
traces the ascending and descending transition curves, major and minor loops, and samples 2660
training and 2900 testing input-output pairs. The figure itself is not at hand, so this is the
project's design:

* **Sample period 0.1 s** (:data:`SAMPLE_PERIOD_S`): the training excitation lasts 266 s and the
  testing excitation 290 s, so sampling at 0.1 s gives exactly 2660 and 2900 samples. The
  thermal time constant is 1/h ≈ 1.6 s, so 0.1 s resolves the response well; the plant itself is
  integrated at its own finer step (``simulate`` sub-steps), and any other ``dt_s`` can be asked
  for (e.g. 0.02 s for the 50 Hz loop, then decimate by 5).
* **Voltages in [0, V_MAX = 4 V]**. The steady state is T = T∞ + 3.88 V², so 2.4 V (≈ 42 °C) is
  below the transformation, 3.0–3.25 V is the 5°–25° control band, and the major loop's peak
  of 3.8 V (≈ 76 °C, ≈ 70°) leaves margin above the band; cooling goes to 0 V (T → T∞) so the
  whole reverse transformation, back to a straight beam, is covered.
* **Slow ramps**: at most 0.1 V/s above 2.6 V (mostly 0.05 V/s), so temperature stays close to
  quasi-static where the tendon transforms; up to 0.8 V/s below 2.4 V where nothing transforms.
* **Training**: a major loop (0 → 3.8 → 0 V), then nested minor loops on the heating branch
  (reversals 3.3 ↓2.8 ↑3.6 ↓3.0 ↑3.4), then a cooling-side sequence from the top
  (3.8 ↓3.1 ↑3.5 ↓2.9 ↑3.3), back to 0 V, and a short excursion to 3.15 V from cold.
* **Testing** (different turning points and rates): a first heating with decaying nested minor
  loops (3.5 ↓2.7 ↑3.35 ↓2.85 ↑3.2 ↓2.95 ↑3.1), full cooling, a faster major loop to 3.7 V with
  cooling-side minor loops (↓3.2 ↑3.45 ↓3.0 ↑3.3), back to 0 V, then two excursions from cold
  (to 3.0 V, down to 2.0 V, up to 3.25 V) and a rest.

Both begin from a cold, straight beam at 0 V. Running the plant on them is the simulator's job
(``sim.plant.hrnn_data.excitation_data``): identification does not import the plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smactl.controller.core.openloop import TableProfile

SAMPLE_PERIOD_S = 0.1
V_MAX = 4.0


@dataclass(frozen=True)
class Excitation:
    """A piecewise-linear voltage: straight lines between breakpoints (time_s, volts)."""

    name: str
    times_s: tuple[float, ...]
    volts: tuple[float, ...]

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s)
        if len(t) != len(self.volts) or len(t) < 2 or t[0] != 0 or np.any(np.diff(t) <= 0):
            raise ValueError(f"{self.name}: breakpoints must start at 0 and increase")
        if min(self.volts) < 0 or max(self.volts) > V_MAX:
            raise ValueError(f"{self.name}: volts must stay within [0, {V_MAX}]")

    @property
    def duration_s(self) -> float:
        return self.times_s[-1]

    def volts_at(self, t_s: np.ndarray) -> np.ndarray:
        return np.interp(t_s, self.times_s, self.volts)

    def sample(self, dt_s: float = SAMPLE_PERIOD_S) -> np.ndarray:
        """Voltage at t = i dt for i < round(duration / dt) (held over each sample by simulate)."""
        n = round(self.duration_s / dt_s)
        return self.volts_at(dt_s * np.arange(n))


def _segments(name: str, segs: list[tuple[float, float]]) -> Excitation:
    """Build from (duration_s, target_volts) segments starting at 0 V."""
    times, volts = [0.0], [0.0]
    for duration, target in segs:
        times.append(times[-1] + duration)
        volts.append(target)
    return Excitation(name, tuple(round(t, 9) for t in times), tuple(volts))


# fmt: off
TRAINING = _segments(
    "training",
    [
        # major loop
        (8, 2.4), (28, 3.8), (4, 3.8), (24, 2.4), (8, 0.0), (6, 0.0),
        # nested minor loops on the heating branch
        (8, 2.4), (14, 3.3), (10, 2.8), (16, 3.6), (12, 3.0), (8, 3.4),
        # to the top, then minor loops on the cooling branch
        (8, 3.8), (4, 3.8), (14, 3.1), (10, 3.5), (14, 2.9), (10, 3.3),
        # full cooling
        (14, 2.4), (10, 0.0), (12, 0.0),
        # one short excursion into the control band from cold
        (4, 2.4), (8, 3.15), (8, 2.4), (4, 0.0),
    ],
)  # 266 s

TESTING = _segments(
    "testing",
    [
        # first heating with decaying nested minor loops
        (6, 2.4), (22, 3.5), (14, 2.7), (14, 3.35), (10, 2.85), (8, 3.2), (6, 2.95), (4, 3.1),
        # full cooling
        (12, 2.4), (8, 0.0), (8, 0.0),
        # a faster major loop to 3.7 V, minor loops on its cooling branch
        (6, 2.4), (18, 3.7), (6, 3.7), (10, 3.2), (8, 3.45), (12, 3.0), (10, 3.3),
        # full cooling, two short excursions, rest
        (14, 2.4), (8, 0.0), (6, 0.0),
        (6, 2.4), (6, 3.0), (12, 2.0), (14, 3.25), (9, 2.4), (3, 0.0), (30, 0.0),
    ],
)  # 290 s
# fmt: on


# The antagonistic pair's excitation: these voltages scaled so that the major loop peaks at 4 V
# (the controllers' v_max) instead of 3.8 V: against the antagonist's spring the pair needs
# ~3.8-4 V for the 20° of the bandwidth sine (docs/plant.md: ±24.5° at 4 V).
PAIR_VOLT_SCALE = 4.0 / 3.8


def excitation_profile(which: str, stretch: float = 1.0, cap_volts: float | None = None,
                       volt_scale: float = 1.0) -> TableProfile:
    """The excitation ``which`` (``train`` or ``test``) as an open-loop profile for the loop:
    its times × ``stretch``, its voltage × ``volt_scale`` (:data:`PAIR_VOLT_SCALE` for a tendon
    of the pair) and clipped at ``cap_volts`` (the major loop's top becomes a plateau; the minor
    loops below it are unchanged)."""
    exc = TRAINING if which == "train" else TESTING
    scaled = tuple(volt_scale * v for v in exc.volts)
    volts = scaled if cap_volts is None else tuple(min(v, cap_volts) for v in scaled)
    return TableProfile(tuple(stretch * t for t in exc.times_s), volts,
                        exc.name if stretch == 1 else f"{exc.name}×{stretch:g}")


def training_volts(dt_s: float = SAMPLE_PERIOD_S) -> np.ndarray:
    """The training excitation sampled every ``dt_s`` (2660 samples at the default 0.1 s)."""
    return TRAINING.sample(dt_s)


def testing_volts(dt_s: float = SAMPLE_PERIOD_S) -> np.ndarray:
    """The testing excitation sampled every ``dt_s`` (2900 samples at the default 0.1 s)."""
    return TESTING.sample(dt_s)


testing_volts.__test__ = False  # type: ignore[attr-defined]  # not a pytest test when imported
