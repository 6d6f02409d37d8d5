"""Figures over seeds: Student-t intervals of a mean and of paired ratios, and the verdict.

Pure functions (numpy and scipy, no plant, no I/O), used by ``smactl reproduce --seeds N``
(``controller.workflows.reproduce``); docs/tuning.md ("Statistics over seeds") says why these
choices:

- :func:`t_interval`: the mean of n values and its two-sided ``confidence`` interval,
  mean ± t_{(1+c)/2, n−1} · s / √n (s the sample standard deviation, ddof 1). With one value
  the interval is undefined (NaN bounds); with n equal values it is the point itself.
- :func:`ratio_interval`: the interval of a ratio of two controllers' errors from *paired*
  runs (the same seed for both: the same tracker-noise realisation): the per-pair ratios
  a_i / b_i and their :func:`t_interval`.
- :func:`verdict`: "win" only where the whole interval lies below 1, "loss" where it lies
  above 1, else "no difference shown" (an undefined interval shows none).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95
WIN, LOSS, NO_DIFFERENCE = "win", "loss", "no difference shown"


@dataclass(frozen=True)
class Interval:
    mean: float
    low: float
    high: float
    n: int
    confidence: float = CONFIDENCE

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2.0

    def as_dict(self) -> dict[str, float | int | None]:
        def num(x: float) -> float | None:  # JSON has no NaN
            return None if math.isnan(x) else float(x)

        return {"mean": float(self.mean), "low": num(self.low), "high": num(self.high),
                "half_width": num(self.half_width), "n": self.n, "confidence": self.confidence}


def t_interval(values: Sequence[float] | np.ndarray, confidence: float = CONFIDENCE) -> Interval:
    """The mean of ``values`` with its Student-t interval (module docstring)."""
    from scipy.stats import t

    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("t_interval of no values")
    if not np.all(np.isfinite(x)):
        raise ValueError("t_interval of non-finite values")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence {confidence!r}: between 0 and 1 expected")
    mean = float(np.mean(x))
    if x.size == 1:
        return Interval(mean, math.nan, math.nan, 1, confidence)
    half = float(t.ppf(0.5 + confidence / 2.0, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return Interval(mean, mean - half, mean + half, int(x.size), confidence)


def paired_ratios(num: Sequence[float] | np.ndarray,
                  den: Sequence[float] | np.ndarray) -> np.ndarray:
    """a_i / b_i for paired values (the same seed); the lengths must agree, b_i > 0."""
    a, b = np.asarray(num, dtype=float).ravel(), np.asarray(den, dtype=float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired ratios of {a.size} and {b.size} values")
    if not np.all(b > 0):
        raise ValueError("paired ratios: every denominator must be > 0")
    return a / b


def ratio_interval(num: Sequence[float] | np.ndarray, den: Sequence[float] | np.ndarray,
                   confidence: float = CONFIDENCE) -> Interval:
    """The t interval of the paired ratios ``num_i / den_i`` (module docstring)."""
    return t_interval(paired_ratios(num, den), confidence)


def verdict(ratio: Interval, threshold: float = 1.0) -> str:
    """"win" if the whole interval is below ``threshold``, "loss" if above, else
    "no difference shown"."""
    if math.isnan(ratio.low) or math.isnan(ratio.high):
        return NO_DIFFERENCE
    if ratio.high < threshold:
        return WIN
    if ratio.low > threshold:
        return LOSS
    return NO_DIFFERENCE
