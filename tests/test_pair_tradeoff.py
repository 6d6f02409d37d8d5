"""controller.workflows.pair_tradeoff: the pair's bias against its power."""

from __future__ import annotations

import pytest

from smactl.controller.workflows import pair_fight as pf
from smactl.controller.workflows import pair_tradeoff as pt


def test_sweep_configs_give_both_controllers_the_same_bias() -> None:
    iismc = pf.PairControllerConfig(kind="pair-iismc")
    pi = pf.PairControllerConfig(kind="pair-pi", bias_volts=1.0)
    cfgs = pt.sweep_configs(iismc, pi, [20.0, 49.0])
    assert [(b, c.kind) for b, c in cfgs] == [(20.0, "pair-iismc"), (49.0, "pair-iismc"),
                                               (20.0, "pair-pi"), (49.0, "pair-pi")]
    assert [c.bias_temp_c for _, c in cfgs[:2]] == [20.0, 49.0]
    assert cfgs[2][1].bias_volts == 0.0  # T_inf: no bias
    # the steady voltage of 49 °C in the nominal eq 13: sqrt(h (49 − 20) / γ)
    assert cfgs[3][1].bias_volts == pytest.approx((0.637 * 29.0 / 2.47) ** 0.5)
    # the bias costs its steady power: the controller's own bias voltage agrees
    assert pf.build_controller(cfgs[1][1]).bias_volts(0) == pytest.approx(cfgs[3][1].bias_volts,
                                                                         rel=1e-6)


def test_a_tiny_sweep_and_its_plot(tmp_path) -> None:
    pts = pt.bias_sweep(pf.PairControllerConfig(), None, [20.0, 49.0], [0],
                        refs=[("sine", 0.1)])
    assert [(p.controller, p.bias_temp_c) for p in pts] == [("pair-iismc", 20.0),
                                                            ("pair-iismc", 49.0)]
    # holding the idle tendon at 49 °C costs power
    assert pts[1].mean_v2.mean > pts[0].mean_v2.mean > 0
    assert all(p.rms_error_deg.n == 1 and p.rms_error_deg.mean > 0 for p in pts)
    png = tmp_path / "t.png"
    pt.plot(pts, png)
    assert png.stat().st_size > 1000
    with pytest.raises(ValueError):
        pt.bias_sweep(pf.PairControllerConfig(), None, [], [0])
