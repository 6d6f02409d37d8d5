"""The antagonistic pair's per-tendon HRNN data (sim.plant.hrnn_data.pair_datasets) and the
shipped models config/hrnn-pair-a.json and -b.json (issue 16, item 3)."""

from __future__ import annotations

import numpy as np
import pytest

from smactl.controller.config import shipped
from smactl.controller.core import hrnn

DT = 0.02


def test_pair_datasets_are_each_tendons_bend_towards_it() -> None:
    from smactl.sim.plant.hrnn_data import pair_datasets

    a_train, a_test = pair_datasets(tendon="a", bias_volts=2.7, stretch=0.1)
    b_train, _ = pair_datasets(tendon="b", bias_volts=2.7, stretch=0.1)
    assert a_train.temp_c.size == round(0.1 * 266 / DT) and a_test.temp_c.size > 0
    assert np.max(a_train.angle_deg) > 10.0 and np.min(a_train.angle_deg) > -0.5
    # the shipped pair is symmetric: B's data are A's
    np.testing.assert_allclose(b_train.angle_deg, a_train.angle_deg, atol=1e-9)
    np.testing.assert_allclose(b_train.temp_c, a_train.temp_c, atol=1e-9)
    with pytest.raises(ValueError):
        pair_datasets(tendon="c")



def test_the_shipped_models_fit_the_pair() -> None:
    from smactl.sim.plant.pair import load_pair_params, simulate_pair

    model = hrnn.load(shipped.data_file("hrnn-pair-a.json"))
    assert model.training.get("source", "").startswith("pair plant")
    n = 1500  # a slow heating to 3.9 V and back with B at the bias, 30 s
    va = np.concatenate([np.linspace(0, 3.9, n // 2), np.linspace(3.9, 0, n - n // 2)])
    temps, angle, _ = simulate_pair(load_pair_params(), va, np.full(n, 2.73), DT)
    pred = hrnn.predict_deg(model, temps[:, 0])
    assert float(np.sqrt(np.mean((pred - angle) ** 2))) < 1.0
