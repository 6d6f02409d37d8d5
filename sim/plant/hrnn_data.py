"""HRNN training and testing datasets recorded from the simulated plant (paper section 2.8).

The plant is driven open loop by the Figure-6-style excitations of
:mod:`controller.ident.excitation` and
its temperature and (noise-free, or seeded-noisy) angle are sampled every ``dt_s``.
"""

from __future__ import annotations

import numpy as np

from controller.ident.excitation import excitation_data
from controller.ident.hrnn_train import Dataset
from sim.plant.hem import PlantParams, load_plant_params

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
