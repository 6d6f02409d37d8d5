"""Measured model error and the switching-gain bound (8), paper sections 2.3 and 3.3.

The paper bounds the inverse HRNN's temperature error (11.3 K on its hardware) and derives the
additive and multiplicative bounds F and G of eq (4)-(5) from it. The project does the same with
its own numbers:

- ΔT: the largest |T_inverse − T_true| when the inverse HRNN is driven, on its own states, by
  the *testing* data's angle sequence (data not used for training);
- F = h · ΔT: a temperature error of ΔT makes f̂(T) = −h (T − T∞) wrong by up to h ΔT (eq 4);
- G: the multiplicative bound on ĝ/g (eq 5), from the identification error of γ (default 1.1,
  the 10 % that issue 2 accepts for the identified γ);
- η: the reaching margin, default 1 K/s;
- |u_eq| max: measured over closed-loop runs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from smactl.controller.core import hrnn, hrnn_inverse
from smactl.controller.core.hrnn import Dataset, HrnnModel
from smactl.controller.core.smc import switching_gain_bound
from smactl.controller.core.thermal import ThermalModel


@dataclass(frozen=True)
class InverseError:
    max_k: float
    rms_k: float
    n_samples: int


def inverse_error(model: HrnnModel, data: Dataset, tol_norm: float = 1e-4) -> InverseError:
    """Drive the inverse HRNN by the data's angles; compare its temperature with the data's."""
    tab = hrnn_inverse.tables(model)
    f = model.initial_state()
    temps = np.empty(data.temp_c.size)
    for q, angle in enumerate(data.angle_deg):
        t_norm, _ = hrnn_inverse.inverse_temp_norm(
            tab, f, float(model.norm.angle_to_norm(angle)), tol_norm
        )
        f = hrnn.activation_step(model, f, t_norm)
        temps[q] = float(model.norm.norm_to_temp(t_norm))
    # Where the beam is straight (θ ≈ 0) any temperature below the transformation explains it:
    # the inverse is not defined there, so those samples are left out.
    informative = data.angle_deg > 0.02 * model.norm.angle_span_deg
    err = np.abs(temps - data.temp_c)[informative]
    return InverseError(float(err.max()), float(np.sqrt(np.mean(err**2))), int(err.size))


@dataclass(frozen=True)
class GainBound:
    delta_t_k: float
    big_f_k_per_s: float
    big_g: float
    eta_k_per_s: float
    u_eq_abs_max_v2: float
    k_min_v2: float
    k_used_v2: float

    @property
    def satisfied(self) -> bool:
        return self.k_used_v2 >= self.k_min_v2

    def as_dict(self) -> dict[str, float | bool]:
        return {**asdict(self), "satisfied": self.satisfied}


def gain_bound(
    thermal: ThermalModel,
    delta_t_k: float,
    u_eq_abs_max_v2: float,
    k_used_v2: float,
    big_g: float = 1.1,
    eta_k_per_s: float = 1.0,
) -> GainBound:
    big_f = thermal.h_per_s * delta_t_k
    k_min = switching_gain_bound(thermal.g_hat, big_g, big_f, eta_k_per_s, u_eq_abs_max_v2)
    return GainBound(delta_t_k, big_f, big_g, eta_k_per_s, u_eq_abs_max_v2, k_min, k_used_v2)
