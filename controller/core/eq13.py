"""Eq 13 over a voltage history: the tendon temperature computed from the applied voltage.

The paper's experimental procedure (2.9: "SMA tendon temperature was calculated using (13)"):
starting at T∞ (a cold run), eq 13 is integrated exactly under zero-order hold. Commissioning's
consistency check (``controller.ident.commission``) and the HRNN datasets read from logs
(``controller.runlog.datasets``) both use it, so it lives below them, beside the thermal model.
"""

from __future__ import annotations

import numpy as np

from smactl.controller.core.hrnn import FloatArray
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal, two_node_temperatures


def eq13_temperature(
    t_s: FloatArray, volts: FloatArray, thermal: ThermalModel | TwoNodeThermal
) -> FloatArray:
    """Eq 13 integrated exactly under zero-order hold from T∞: T[k] at t_k, V[k] held to t_k+1.
    A two-node model gives its tendon node (``controller.core.thermal.two_node_temperatures``)."""
    if isinstance(thermal, TwoNodeThermal):
        return two_node_temperatures(thermal, t_s, volts)[0]
    temp = np.empty(t_s.size)
    temp[0] = thermal.t_inf_c
    for k in range(1, t_s.size):
        temp[k] = thermal.step_exact(float(temp[k - 1]), float(volts[k - 1]),
                                     float(t_s[k] - t_s[k - 1]))
    return temp
