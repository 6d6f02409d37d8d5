"""HRNN training: fit the model (paper 2.8) on datasets from the simulated plant or from logs.

``smactl train`` (``controller.cli.train``) and commissioning's train stage call :func:`train`;
:func:`train_from_sim` and :func:`train_from_logs` gather the datasets the way the command does
(hardware logs get their temperature from eq 13 with the identified thermal model, never a
guess: ``controller.runlog.datasets``).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass

from smactl.controller.core import hrnn
from smactl.controller.core.hrnn import DEFAULT_CHI
from smactl.controller.core.thermal import ThermalModel
from smactl.controller.ident.hrnn_train import Dataset, FitReport, fit, normalisation_for


@dataclass(frozen=True)
class TrainingData:
    train: Dataset
    test: Dataset
    source: str  # for the model file's training block
    notes: tuple[str, ...] = ()  # where each log's temperature came from (for a person)


def train_from_sim(dt_s: float = 0.02) -> TrainingData:
    """The Figure-6-style excitations recorded from the simulated plant."""
    from smactl.sim.plant.hrnn_data import plant_datasets

    train_data, test_data = plant_datasets(dt_s=dt_s)
    return TrainingData(train_data, test_data, f"simulated plant (config/plant.yaml), dt {dt_s} s")


def train_from_pair(tendon: str, bias_temp_c: float | None = None, dt_s: float = 0.02,
                    stretch: float = 1.0) -> TrainingData:
    """One tendon of the antagonistic pair (config/plant-pair.yaml): the scaled excitation on
    ``tendon`` ("a" or "b"), the other held at the bias voltage of ``bias_temp_c`` (default:
    the antagonistic IISMC's, ``controller.core.antagonistic.DEFAULT_BIAS_TEMP_C``) in its own
    thermal model; the bend towards the tendon (``sim.plant.hrnn_data.pair_datasets``)."""
    from smactl.controller.core.antagonistic import DEFAULT_BIAS_TEMP_C
    from smactl.sim.plant.hrnn_data import pair_datasets
    from smactl.sim.plant.pair import load_pair_params

    params = load_pair_params()
    bias_c = DEFAULT_BIAS_TEMP_C if bias_temp_c is None else bias_temp_c
    other = params.tendons[1 if tendon == "a" else 0]
    bias_v = math.sqrt(max(other.h_per_s * (bias_c - other.t_inf_c)
                           / other.gamma_k_per_s_v2, 0.0))
    train_data, test_data = pair_datasets(params, tendon, bias_v, dt_s, stretch=stretch)
    return TrainingData(train_data, test_data,
                        f"pair plant (config/plant-pair.yaml), tendon {tendon}, the other at "
                        f"{bias_c:g} °C ({bias_v:.3f} V), dt {dt_s} s")


def train_from_logs(logs: Sequence[pathlib.Path], thermal: ThermalModel | None,
                    temperature: str = "auto") -> TrainingData:
    """Datasets from logged excitation runs (ValueError naming the log if unusable)."""
    from smactl.controller.runlog.datasets import datasets_from_logs, describe_sources

    train_data, test_data = datasets_from_logs(list(logs), thermal, temperature)
    notes = tuple(describe_sources(list(logs), thermal, temperature))
    return TrainingData(train_data, test_data, ", ".join(str(p) for p in logs), notes)


def train(
    train_data: Dataset,
    test_data: Dataset,
    method: str = "nnls",
    chi: float = DEFAULT_CHI,
    max_epochs: int = 65,
    sample_period_s: float = 0.02,
    source: str = "",
) -> tuple[hrnn.HrnnModel, FitReport]:
    model0 = hrnn.initial_model(normalisation_for(train_data), chi=chi)
    model, report = fit(model0, train_data, test_data, method, max_epochs)  # type: ignore[arg-type]
    return model.with_weights(
        model.weights_sq,
        sample_period_s=sample_period_s,
        source=source,
        train_samples=int(train_data.temp_c.size),
        test_samples=int(test_data.temp_c.size),
    ), report


def format_report(r: FitReport) -> str:
    return (
        f"{r.method}: {r.n_neurons} neurons, {r.epochs} epochs, {r.seconds:.1f} s\n"
        f"  cost (19)  train {r.train_cost_initial:.4g} -> {r.train_cost:.4g}"
        f"   test {r.test_cost_initial:.4g} -> {r.test_cost:.4g}\n"
        f"  RMS error  train {r.train_rms_deg:.3f}°   test {r.test_rms_deg:.3f}°\n"
        f"  constraint (18)  Σw² = {r.constraint_sum:.4f}"
    )
