"""HRNN training (eq 19-21): NNLS, custom LM and scipy's LM on a synthetic teacher problem,
FitReport consistency, and (slow) NNLS on the plant's excitation data."""

from __future__ import annotations

import numpy as np
import pytest

from smactl.controller.core import hrnn
from smactl.controller.ident import hrnn_train
from tests.fixtures_control import (
    NORM_20_80,
    PlantData,
    activations_reference,
    loop_temps_norm,
    sparse_teacher,
)

GRID = hrnn.neuron_grid(21, 5, 0.2)  # 60 neurons
TEACHER = sparse_teacher(GRID, 8, seed=5)  # 8 active neurons, χ = 60, Σ w² = 1
TRAIN_T = loop_temps_norm([0, 1.05, 0.1, 0.8, 0.3, 0.95, 0.5, 0.7, -0.05, 0.6, 0.2, 0.5], 0.01)
TEST_T = loop_temps_norm([0, 0.9, 0.2, 1.0, 0.4, 0.75, -0.05, 0.55, 0.35, 0.45], 0.013)


def _dataset(temp_norm: np.ndarray, noise_deg: float = 0.0) -> hrnn_train.Dataset:
    temp_c = np.asarray(NORM_20_80.norm_to_temp(temp_norm), dtype=float)
    angle = hrnn.predict_deg(TEACHER, temp_c)
    angle = angle + np.random.default_rng(0).normal(0.0, noise_deg, angle.size)
    return hrnn_train.Dataset(temp_c, angle)


def _student() -> hrnn.HrnnModel:
    return hrnn.initial_model(NORM_20_80, chi=TEACHER.chi, t_grid=GRID)


def test_nnls_recovers_teacher() -> None:
    model, rep = hrnn_train.fit(_student(), _dataset(TRAIN_T), _dataset(TEST_T), "nnls")
    # measured: 1.8e-27 / 1.1e-27 (the teacher is in the model class; NNLS is exact)
    assert rep.train_cost < 1e-12 and rep.test_cost < 1e-12
    assert rep.train_cost_initial > 1.0  # uniform weights start far off (measured 3.48)
    assert model.constraint_sum == pytest.approx(1.0, abs=1e-6)
    assert np.all(model.weights_sq >= 0)
    assert rep.test_rms_deg < 1e-4


def test_lm_recovers_teacher() -> None:
    model, rep = hrnn_train.fit(_student(), _dataset(TRAIN_T), _dataset(TEST_T), "lm", 65)
    # measured: 5.1e-19 after 26 epochs (stops on the relative-decrease test)
    assert rep.train_cost < 1e-10 and rep.test_cost < 1e-10
    assert rep.epochs < 65
    assert model.constraint_sum == pytest.approx(1.0, abs=1e-4)


def test_custom_lm_matches_scipy_lm_on_noisy_problem() -> None:
    # 0.5° noise: the optimum has a non-zero cost, so the two solvers are compared on it.
    train, test = _dataset(TRAIN_T, noise_deg=0.5), _dataset(TEST_T)
    _, ours = hrnn_train.fit(_student(), train, test, "lm", 200)
    _, ref = hrnn_train.fit(_student(), train, test, "lm-scipy", 200)
    _, convex = hrnn_train.fit(_student(), train, test, "nnls")
    # measured: lm 0.0163838, lm-scipy 0.0163836, nnls (with Σc = 1) 0.0163962
    assert ours.train_cost == pytest.approx(ref.train_cost, rel=1e-3)
    # LM is unconstrained, so it may do slightly better than the constrained convex optimum,
    # but not by more than a little; the constraint (18) drifts only slightly (measured 0.9989)
    assert ours.train_cost <= convex.train_cost * (1 + 1e-6)
    assert ours.train_cost > 0.99 * convex.train_cost
    assert ours.constraint_sum == pytest.approx(1.0, abs=0.01)
    # the cost matches the noise: ½ Q σ² in normalised units (σ = 0.5/70), 661 samples → 0.0169
    assert ours.train_cost == pytest.approx(0.5 * TRAIN_T.size * (0.5 / 70.0) ** 2, rel=0.1)


def test_fit_report_is_consistent_with_eq19() -> None:
    train, test = _dataset(TRAIN_T, noise_deg=0.3), _dataset(TEST_T)
    m0 = _student()
    model, rep = hrnn_train.fit(m0, train, test, "lm", 10)
    # recompute everything from eq 16 (neuron by neuron) and eq 19, independently of the code
    f_tr = activations_reference(m0, np.asarray(NORM_20_80.temp_to_norm(train.temp_c)))
    f_te = activations_reference(m0, np.asarray(NORM_20_80.temp_to_norm(test.temp_c)))
    y_tr, y_te = train.angle_deg / 70.0, test.angle_deg / 70.0  # 0…70° → 0…1

    def p(c: np.ndarray, f: np.ndarray, y: np.ndarray) -> float:
        e = y - f @ c
        return 0.5 * float(np.sum(e * e))

    c0, c = m0.weights_sq, model.weights_sq
    assert rep.train_cost_initial == pytest.approx(p(c0, f_tr, y_tr), rel=1e-10)
    assert rep.test_cost_initial == pytest.approx(p(c0, f_te, y_te), rel=1e-10)
    assert rep.train_cost == pytest.approx(p(c, f_tr, y_tr), rel=1e-10)
    assert rep.test_cost == pytest.approx(p(c, f_te, y_te), rel=1e-10)
    rms_tr = np.sqrt(np.mean((70.0 * (f_tr @ c) - train.angle_deg) ** 2))
    assert rep.train_rms_deg == pytest.approx(rms_tr, rel=1e-9)
    assert rep.constraint_sum == pytest.approx(float(np.sum(c)), rel=1e-12)
    assert (rep.method, rep.n_neurons) == ("lm", 60)
    assert 1 <= rep.epochs <= 10 and rep.seconds > 0
    assert model.training["fit"] == rep.as_dict()
    assert rep.train_cost < rep.train_cost_initial


def test_unknown_method_rejected() -> None:
    with pytest.raises(ValueError, match="unknown training method 'sgd'"):
        hrnn_train.fit(_student(), _dataset(TRAIN_T), _dataset(TEST_T), "sgd")  # type: ignore[arg-type]


def test_dataset_validation() -> None:
    with pytest.raises(ValueError, match="one length"):
        hrnn_train.Dataset(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="non-finite"):
        hrnn_train.Dataset(np.array([1.0, np.nan]), np.zeros(2))
    with pytest.raises(ValueError, match="at least two"):
        hrnn_train.Dataset(np.zeros(1), np.zeros(1))


def test_normalisation_for() -> None:
    d = hrnn_train.Dataset(np.array([25.0, 70.0, 40.0]), np.array([3.0, 60.0, 10.0]))
    n = hrnn_train.normalisation_for(d, margin=2.0)
    assert (n.temp_min_c, n.temp_max_c, n.angle_min_deg, n.angle_max_deg) == (
        23.0,
        72.0,
        0.0,
        60.0,
    )


@pytest.mark.slow
def test_trained_model_on_plant_data(trained_model: hrnn.HrnnModel, plant_data: PlantData) -> None:
    """NNLS on the excitation data (dt 0.02 s): test RMS ≤ 1 % of the angle range (issue 2)."""
    test = plant_data.test
    pred = hrnn.predict_deg(trained_model, test.temp_c)
    rms = float(np.sqrt(np.mean((pred - test.angle_deg) ** 2)))
    span = float(test.angle_deg.max() - test.angle_deg.min())
    # measured with the session model (NNLS, 1580 neurons): 0.643° of a 70.2° range (0.92 %)
    assert rms <= 0.01 * span
    assert trained_model.constraint_sum == pytest.approx(1.0, abs=0.02)  # eq 18 (paper: 0.02)
