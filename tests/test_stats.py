"""controller.core.stats: Student-t intervals over seeds, paired ratios, and the verdict."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.controller.core import stats


def test_a_known_sample_gives_the_known_interval() -> None:
    # 1..5: mean 3, s = sqrt(2.5), t_{0.975, 4} = 2.7764451051977987
    iv = stats.t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    half = 2.7764451051977987 * math.sqrt(2.5) / math.sqrt(5.0)
    assert iv.mean == pytest.approx(3.0)
    assert (iv.low, iv.high) == (pytest.approx(3.0 - half), pytest.approx(3.0 + half))
    assert iv.half_width == pytest.approx(half) and iv.n == 5
    # two values 0 and 2: mean 1, s = sqrt 2, t_{0.975, 1} = 12.706204736174698
    two = stats.t_interval([0.0, 2.0])
    assert two.half_width == pytest.approx(12.706204736174698)
    # 90 %: t_{0.95, 4} = 2.131846786326649
    assert stats.t_interval([1.0, 2.0, 3.0, 4.0, 5.0], 0.90).half_width == pytest.approx(
        2.131846786326649 * math.sqrt(0.5))


def test_one_value_has_no_interval_and_equal_values_a_point() -> None:
    one = stats.t_interval([0.7])
    assert one.mean == 0.7 and math.isnan(one.low) and math.isnan(one.high)
    assert stats.verdict(one) == stats.NO_DIFFERENCE
    assert one.as_dict()["low"] is None  # JSON has no NaN
    same = stats.t_interval([0.5] * 4)
    assert (same.low, same.high) == (0.5, 0.5)
    assert stats.verdict(same) == stats.WIN


def test_bad_input_is_a_value_error() -> None:
    with pytest.raises(ValueError):
        stats.t_interval([])
    with pytest.raises(ValueError):
        stats.t_interval([1.0, math.nan])
    with pytest.raises(ValueError):
        stats.t_interval([1.0, 2.0], confidence=1.0)
    with pytest.raises(ValueError, match="3 and 2"):
        stats.paired_ratios([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="> 0"):
        stats.paired_ratios([1.0], [0.0])


def test_ratio_interval_is_the_interval_of_the_paired_ratios() -> None:
    a, b = [0.8, 0.9, 1.0], [1.0, 1.0, 1.25]
    iv = stats.ratio_interval(a, b)
    ref = stats.t_interval([0.8, 0.9, 0.8])
    assert (iv.mean, iv.low, iv.high) == (ref.mean, ref.low, ref.high)


def test_verdicts() -> None:
    assert stats.verdict(stats.Interval(0.7, 0.6, 0.8, 5)) == stats.WIN
    assert stats.verdict(stats.Interval(1.2, 1.1, 1.3, 5)) == stats.LOSS
    assert stats.verdict(stats.Interval(0.95, 0.8, 1.1, 5)) == stats.NO_DIFFERENCE
    assert stats.verdict(stats.Interval(0.9, 0.8, 1.0, 5)) == stats.NO_DIFFERENCE  # touches 1


def test_coverage_is_about_the_confidence() -> None:
    """Normal samples of 5: the 95 % interval covers the true mean about 95 % of the time."""
    rng = np.random.default_rng(1)
    trials = 4000
    hits = 0
    for _ in range(trials):
        iv = stats.t_interval(rng.normal(2.0, 0.3, 5))
        hits += iv.low <= 2.0 <= iv.high
    assert abs(hits / trials - 0.95) < 0.015


finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(finite, min_size=2, max_size=12), finite, st.floats(0.5, 10.0))
def test_interval_properties(xs: list[float], shift: float, scale: float) -> None:
    """The interval holds its mean, moves with a shift, scales with a scale, and widens with
    the confidence."""
    iv = stats.t_interval(xs)
    assert iv.low <= iv.mean <= iv.high
    sh = stats.t_interval([x + shift for x in xs])
    assert sh.mean == pytest.approx(iv.mean + shift, abs=1e-6)
    assert sh.half_width == pytest.approx(iv.half_width, rel=1e-6, abs=1e-6)
    sc = stats.t_interval([x * scale for x in xs])
    assert sc.half_width == pytest.approx(iv.half_width * scale, rel=1e-6, abs=1e-6)
    assert stats.t_interval(xs, 0.99).half_width >= iv.half_width - 1e-12
