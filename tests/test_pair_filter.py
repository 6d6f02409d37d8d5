"""The safety filter's model check on the antagonistic pair: ``PairIismc.predicted_change_deg``
and its effect through the one cycle (benchmarks/measure_pair_filter.py measures the rest)."""

from __future__ import annotations

import math

import pytest

from benchmarks import measure_pair_filter as mpf
from smactl.controller.config import shipped
from smactl.controller.core import hrnn
from smactl.controller.core.antagonistic import PairIismc


def _pair() -> PairIismc:
    m = hrnn.load(shipped.data_file("hrnn-pair-a.json"))
    return PairIismc(m, m)


def test_the_models_predict_the_bend_towards_the_heated_tendon() -> None:
    ctl = _pair()
    for reference, sign in ((18.0, 1.0), (-18.0, -1.0)):
        state = ctl.initial_state()
        changes = []
        for _ in range(150):  # 3 s of heating the tendon of the reference's side
            state, _ = ctl.step(state, 0.0, reference, 0.02)
            changes.append(ctl.predicted_change_deg(state, 0.02))
        assert all(math.isfinite(c) for c in changes)
        assert sign * sum(changes) > 2.0  # the models say the beam bends that way
        assert min(sign * c for c in changes) > -0.05  # and never back while heating


@pytest.mark.slow
def test_the_pair_runs_with_the_model_check_and_it_catches_a_fast_walk() -> None:
    row = mpf.run("sine", 0.1, "nominal")
    assert row["faults"] == 0 and row["events"] == {}
    assert row["checked"] > 900  # of the 1000 cycles: the model check ran
    assert row["nu_max_deg"] < 2.0  # measured 0.43° (tolerance 3° one cycle after a sample)
    on = mpf.walk(4.0, 12.0, model_check=True)
    off = mpf.walk(4.0, 12.0, model_check=False)
    assert on["cause"] == "tracker_model" and on["max_used_bias_deg"] < 5.0
    assert off["max_used_bias_deg"] > 5.0  # the rate bound alone lets it through
