"""The antagonistic pair's controllers (controller.core.antagonistic; issue 16, item 3)."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from smactl.controller.config import shipped
from smactl.controller.core import hrnn
from smactl.controller.core.antagonistic import (
    DEFAULT_BIAS_TEMP_C,
    PairIismc,
    PairPi,
)
from smactl.controller.core.observer import ObserverState
from smactl.controller.core.pi import PiGains

DT = 0.02


@cache
def _model(name: str = "hrnn-pair-a.json") -> hrnn.HrnnModel:
    return hrnn.load(shipped.data_file(name))


@cache
def _ctl(assist: float = 1.0, bias: float = DEFAULT_BIAS_TEMP_C) -> PairIismc:
    return PairIismc(_model(), _model("hrnn-pair-b.json"), assist=assist, bias_temp_c=bias)


def _hot(ctl: PairIismc, i: int, temp_c: float):
    """The initial state with tendon i's observer at ``temp_c`` after a heating from cold."""
    st = ctl.initial_state()
    m = ctl.models[i]
    f, _ = hrnn.step(m, st.obs[i].f, temp_c)
    obs = list(st.obs)
    obs[i] = ObserverState(temp_c, f, hrnn.output(m, f))
    return replace(st, obs=tuple(obs))


def test_a_reference_above_the_beam_heats_a_and_b_holds_its_bias() -> None:
    ctl = _ctl()
    st = ctl.initial_state()
    for _ in range(5):
        st, out = ctl.step(st, 0.0, 10.0, DT)
    assert out.volts_a == pytest.approx(4.0)
    assert out.volts_b < 4.0 and out.diagnostics.active == 1.0
    assert out.temp_ref_c is not None and out.temp_ref_c[1] == pytest.approx(DEFAULT_BIAS_TEMP_C)


def test_the_pair_is_symmetric() -> None:
    ctl = PairIismc(_model(), _model())  # the same model on both sides
    sa, sb = ctl.initial_state(), ctl.initial_state()
    rng = np.random.default_rng(1)
    for k in range(60):
        ref = 12.0 * math.sin(0.2 * k)
        meas = ref + float(rng.normal(0, 2.0))
        sa, oa = ctl.step(sa, meas, ref + 0.5 if ref >= 0 else ref - 0.5, DT)
        sb, ob = ctl.step(sb, -meas, -(ref + 0.5) if ref >= 0 else -(ref - 0.5), DT)
        assert (oa.volts_a, oa.volts_b) == pytest.approx((ob.volts_b, ob.volts_a), abs=1e-9)


def test_limits_hold_and_never_both_above_the_bias() -> None:
    ctl = _ctl(assist=3.0)
    v_bias = ctl.bias_volts(0)
    assert v_bias == pytest.approx(math.sqrt(0.637 * (DEFAULT_BIAS_TEMP_C - 20.0) / 2.47))
    st = ctl.initial_state()
    rng = np.random.default_rng(0)
    for _ in range(400):
        ref = float(rng.uniform(-22, 22))
        st, out = ctl.step(st, float(rng.uniform(-25, 25)), ref, DT)
        for v in out.volts:
            assert 0.0 <= v <= ctl.v_max_volts + 1e-12
        assert not (out.volts_a > v_bias + 1e-9 and out.volts_b > v_bias + 1e-9)


def test_the_idle_tendon_pulls_when_the_active_one_cannot_cool_fast_enough() -> None:
    for assist, pulls in ((1.0, True), (0.0, False)):
        ctl = _ctl(assist=assist)
        st = _hot(ctl, 0, 75.0)  # A hot and bent; the reference drops to 2°
        st = replace(st, obs=(st.obs[0], replace(st.obs[1], temp_c=DEFAULT_BIAS_TEMP_C)))
        cooling = []
        for _ in range(25):
            st, out = ctl.step(st, 20.0, 2.0, DT)
            if out.diagnostics.u_active < 0:
                cooling.append(out)
        assert cooling, "A's eq 10 never asked to cool faster than 0 V"
        for out in cooling:
            assert out.volts_a == 0.0
            if pulls:
                assert out.diagnostics.assist_v2 > 0 and out.volts_b > ctl.bias_volts(1)
            else:
                assert out.diagnostics.assist_v2 == 0


def test_no_bias_lets_the_idle_tendon_cool() -> None:
    ctl = _ctl(assist=0.0, bias=20.0)
    assert ctl.bias_volts(1) == 0.0
    st = ctl.initial_state()
    st, out = ctl.step(st, 0.0, 10.0, DT)
    assert out.volts_b == 0.0 and out.volts_a > 0.0


def test_the_pi_pair_splits_by_sign_and_keeps_the_bias() -> None:
    pi = PairPi(PiGains(kp=4.5, ki=10.0), v_max_volts=4.0, bias_volts=2.7)
    _, out = pi.step(pi.initial_state(), 0.0, 10.0, DT)
    assert out.volts_a == pytest.approx(min(4.5 * math.radians(10.0)
                                            + 10.0 * math.radians(10.0) * DT, 4.0))
    assert out.volts_b == 2.7
    _, out = pi.step(pi.initial_state(), 0.0, -10.0, DT)
    assert out.volts_a == 2.7 and out.volts_b > 0.0
    _, out = pi.step(pi.initial_state(), 0.0, 90.0, DT)
    assert out.volts_a == 4.0
    with pytest.raises(ValueError):
        PairPi(bias_volts=5.0)
