"""Shared fixtures and helpers for the controller tests (HRNN, observer, SMC, closed loop).

The trained model (``trained_model``) is expensive: NNLS on the 50 Hz (dt 0.02 s) excitation
data takes minutes on the 2-core CI machine. It is therefore

1. ``config/hrnn-default.json`` if that file exists (the shipped model), else
2. a model cached in pytest's cache folder (``.pytest_cache/d/smactl-hrnn``), keyed on a hash
   of the plant config and the code that produces it, else
3. trained once per session (NNLS, ``dt_s = 0.02``) and written to that cache.

Only tests marked ``slow`` use it.
"""

from __future__ import annotations

import hashlib
import itertools
import pathlib
from dataclasses import dataclass

import numpy as np
import pytest

from smactl.controller.core import hrnn
from smactl.controller.core.hrnn import FloatArray, HrnnModel, Normalisation
from smactl.controller.ident import hrnn_train

REPO = pathlib.Path(__file__).resolve().parent.parent
SHIPPED_MODEL = REPO / "config" / "hrnn-default.json"
TRAIN_DT_S = 0.02
TRAIN_TEMP_MARGIN_K = 2.0  # normalisation widened by 2 K either side of the training data
_CACHE_INPUTS = (
    "config/plant.yaml",
    "sim/plant.py",
    "sim/plant_params.py",
    "sim/excitation.py",
    "controller/hrnn.py",
    "controller/hrnn_train.py",
)

# A normalisation used by the small synthetic models: 20…80 °C, 0…70°.
NORM_20_80 = Normalisation(20.0, 80.0, 0.0, 70.0)


def make_model(
    t_forward: list[float] | FloatArray,
    t_reverse: list[float] | FloatArray,
    weights_sq: list[float] | FloatArray,
    chi: float = hrnn.DEFAULT_CHI,
    norm: Normalisation = NORM_20_80,
) -> HrnnModel:
    """A hand-made HRNN (small grids for hand-worked values)."""
    return HrnnModel(
        np.asarray(t_forward, dtype=float),
        np.asarray(t_reverse, dtype=float),
        np.asarray(weights_sq, dtype=float),
        norm,
        chi,
    )


def sparse_teacher(
    grid: tuple[FloatArray, FloatArray], n_active: int, seed: int, chi: float = 60.0
) -> HrnnModel:
    """A teacher HRNN on ``grid``: ``n_active`` random neurons with random w², Σ w² = 1."""
    rng = np.random.default_rng(seed)
    n = grid[0].size
    c = np.zeros(n)
    idx = rng.choice(n, size=n_active, replace=False)
    c[idx] = rng.uniform(0.2, 1.0, n_active)
    c /= c.sum()
    return HrnnModel(grid[0], grid[1], c, NORM_20_80, chi)


def loop_temps_norm(peaks: list[float], step: float = 0.01) -> FloatArray:
    """Piecewise-linear normalised temperature through ``peaks`` (turning points)."""
    out: list[float] = []
    for a, b in itertools.pairwise(peaks):
        n = max(1, round(abs(b - a) / step))
        out.extend(np.linspace(a, b, n, endpoint=False).tolist())
    out.append(peaks[-1])
    return np.asarray(out)


def activations_reference(model: HrnnModel, temp_norm: FloatArray) -> FloatArray:
    """Eq (16) written out neuron by neuron (independent of hrnn.activations), from cold."""
    tf, tr, chi = model.t_forward.tolist(), model.t_reverse.tolist(), model.chi
    f = [0.0] * len(tf)
    out = np.empty((temp_norm.size, len(tf)))
    for q, t in enumerate(temp_norm.tolist()):
        for i in range(len(tf)):
            rise = 1.0 / (1.0 + np.exp((tf[i] - t) * chi))
            hold = 1.0 / (1.0 + np.exp((tr[i] - t) * chi))
            f[i] = (1.0 - f[i]) * rise + f[i] * hold
        out[q] = f
    return out


@dataclass(frozen=True)
class PlantData:
    train: hrnn_train.Dataset
    test: hrnn_train.Dataset
    dt_s: float


def _cache_key() -> str:
    h = hashlib.sha256(f"nnls dt={TRAIN_DT_S} margin={TRAIN_TEMP_MARGIN_K}".encode())
    for rel in _CACHE_INPUTS:
        h.update((REPO / rel).read_bytes())
    return h.hexdigest()[:16]


@pytest.fixture(scope="session")
def plant_data() -> PlantData:
    """Training/testing data from the default plant at the 50 Hz loop period (open loop)."""
    from smactl.sim.plant.hem import load_plant_params
    from smactl.sim.plant.hrnn_data import excitation_data

    params = load_plant_params()
    _, t_tr, a_tr = excitation_data(params, "train", TRAIN_DT_S)
    _, t_te, a_te = excitation_data(params, "test", TRAIN_DT_S)
    return PlantData(
        hrnn_train.Dataset(np.asarray(t_tr), np.asarray(a_tr)),
        hrnn_train.Dataset(np.asarray(t_te), np.asarray(a_te)),
        TRAIN_DT_S,
    )


@pytest.fixture(scope="session")
def trained_model(request: pytest.FixtureRequest) -> HrnnModel:
    """An HRNN trained on the default plant (see module docstring for where it comes from)."""
    if SHIPPED_MODEL.exists():
        return hrnn.load(SHIPPED_MODEL)
    cache_dir = pathlib.Path(request.config.cache.mkdir("smactl-hrnn"))  # type: ignore[union-attr]
    path = cache_dir / f"hrnn-nnls-{_cache_key()}.json"
    if path.exists():
        return hrnn.load(path)
    data: PlantData = request.getfixturevalue("plant_data")
    model0 = hrnn.initial_model(hrnn_train.normalisation_for(data.train, TRAIN_TEMP_MARGIN_K))
    model, _ = hrnn_train.fit(model0, data.train, data.test, "nnls")
    hrnn.save(model, path)
    return model
