"""HRNN training and testing datasets recorded from the simulated plant (paper section 2.8).

The plant is driven open loop by the Figure-6-style excitations of
:mod:`controller.ident.excitation` and
its temperature and (noise-free, or seeded-noisy) angle are sampled every ``dt_s``.
"""

from __future__ import annotations

import numpy as np

from smactl.controller.core.hrnn import Dataset
from smactl.controller.ident.excitation import (
    PAIR_VOLT_SCALE,
    SAMPLE_PERIOD_S,
    testing_volts,
    training_volts,
)
from smactl.sim.plant.hem import PlantParams, PlantState, load_plant_params, simulate
from smactl.sim.plant.pair_params import PairParams


def excitation_data(
    params: PlantParams,
    which: str = "train",
    dt_s: float = SAMPLE_PERIOD_S,
    state: PlantState | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the plant open loop on an excitation: ``(volts, temp_c, angle_deg)`` per sample.

    ``temp_c[i]``, ``angle_deg[i]`` are the plant's true values at the end of sample i, after
    ``volts[i]`` was held for ``dt_s``.
    """
    if which not in ("train", "test"):
        raise ValueError(f"which must be 'train' or 'test', got {which!r}")
    volts = training_volts(dt_s) if which == "train" else testing_volts(dt_s)
    temp_c, angle_deg, _ = simulate(params, volts, dt_s, state)
    return volts, temp_c, angle_deg


# The 50 Hz loop's period. See README ("HRNN sample rate") for why training uses it.
DEFAULT_TRAIN_DT_S = 0.02


def plant_datasets(
    params: PlantParams | None = None,
    dt_s: float = DEFAULT_TRAIN_DT_S,
    noise_deg: float = 0.0,
    seed: int = 0,
) -> tuple[Dataset, Dataset]:
    """(training, testing) datasets from the plant; optional Gaussian angle noise."""
    p = params if params is not None else load_plant_params()
    rng = np.random.default_rng(seed)
    out = []
    for which in ("train", "test"):
        _, temp_c, angle_deg = excitation_data(p, which, dt_s=dt_s)
        if noise_deg > 0:
            angle_deg = angle_deg + rng.normal(0.0, noise_deg, angle_deg.shape)
        out.append(Dataset(np.asarray(temp_c, float), np.asarray(angle_deg, float)))
    return out[0], out[1]



def pair_datasets(
    params: PairParams | None = None,
    tendon: str = "a",
    bias_volts: float = 0.0,
    dt_s: float = DEFAULT_TRAIN_DT_S,
    volt_scale: float = PAIR_VOLT_SCALE,
    stretch: float = 1.0,
) -> tuple[Dataset, Dataset]:
    """(training, testing) datasets of one tendon of the antagonistic pair (issue 16).

    The active tendon (``"a"`` or ``"b"``) is driven by the excitation scaled by ``volt_scale``
    (``stretch`` < 1 shortens it in time, for tests), the other is held at ``bias_volts``; the
    dataset is the active tendon's temperature and the beam's bend *towards* it (θ for A, −θ for
    B), so each tendon's HRNN maps its own temperature to a non-negative angle, the other at its
    bias (docs/control.md, "The antagonistic pair").
    """
    from smactl.controller.ident.excitation import TESTING, TRAINING
    from smactl.sim.plant.pair import load_pair_params, simulate_pair

    if tendon not in ("a", "b"):
        raise ValueError(f"tendon must be 'a' or 'b', got {tendon!r}")
    p = params if params is not None else load_pair_params()
    out = []
    for which in ("train", "test"):
        exc = TRAINING if which == "train" else TESTING
        n = round(stretch * exc.duration_s / dt_s)
        drive = np.interp(dt_s * np.arange(n), [stretch * t for t in exc.times_s],
                          exc.volts) * volt_scale
        hold = np.full(drive.shape, float(bias_volts))
        va, vb = (drive, hold) if tendon == "a" else (hold, drive)
        temps, angle, _ = simulate_pair(p, va, vb, dt_s)
        col, sign = (0, 1.0) if tendon == "a" else (1, -1.0)
        out.append(Dataset(np.asarray(temps[:, col], float), sign * np.asarray(angle, float)))
    return out[0], out[1]
