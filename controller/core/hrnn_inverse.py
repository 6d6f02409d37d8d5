"""The inverse HRNN by bisection (paper section 2.6), and the monotone solver it shares.

For fixed previous activations f_prev, every f_i of eq (16) increases with the normalised
temperature, so θ̂(T̂) = Σ c_i f_i(T̂) is monotone and bisection is sound. The inverse keeps its
own activation states (updated with the temperature it found), separate from the observer's.

Speed: for fixed f_prev, θ̂(T̂) = Σ_u A_u σ((T̂ − t_u) χ) where t_u runs over the *distinct*
thresholds (T_F and T_R values, about 450 on the 1580-neuron grid) and A_u aggregates
c_i (1 − f_prev,i) on T_F,i and c_i f_prev,i on T_R,i. This is an exact rewriting of eq (16)-(17)
that makes each bisection probe cost ~450 sigmoids instead of 2 × 1580; neurons with c_i = 0
are dropped as well.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.special import expit

from controller.core.hrnn import FloatArray, HrnnModel

DEFAULT_TOL_NORM = 1e-4  # bisection tolerance on normalised temperature (≈ 0.006 K here)
SEARCH_LO_NORM = -0.1  # the inverse searches a little beyond the training range
SEARCH_HI_NORM = 1.1


def bisect_increasing(
    fn: Callable[[float], float], lo: float, hi: float, tol: float, max_iter: int = 60
) -> tuple[float, int]:
    """Root of an increasing function on [lo, hi] (clamped to the ends if there is none)."""
    f_lo = fn(lo)
    if f_lo >= 0.0:
        return lo, 1
    f_hi = fn(hi)
    if f_hi <= 0.0:
        return hi, 2
    n = 2
    while hi - lo > tol and n < max_iter:
        mid = 0.5 * (lo + hi)
        n += 1
        if fn(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi), n


@dataclass(frozen=True)
class InverseTables:
    """Precomputed threshold aggregation for one model (see module docstring)."""

    thresholds: FloatArray  # distinct thresholds t_u (normalised temperature)
    forward_index: FloatArray  # for each kept neuron, the index u of its T_F
    reverse_index: FloatArray  # ... and of its T_R
    keep: FloatArray  # indices of neurons with c_i > 0
    c_kept: FloatArray
    chi: float


def tables(model: HrnnModel) -> InverseTables:
    keep = np.flatnonzero(model.weights_sq > 0.0)
    both = np.concatenate([model.t_forward[keep], model.t_reverse[keep]])
    thresholds, inverse = np.unique(np.round(both, 12), return_inverse=True)
    n = keep.size
    return InverseTables(
        thresholds=thresholds,
        forward_index=inverse[:n],
        reverse_index=inverse[n:],
        keep=keep,
        c_kept=model.weights_sq[keep],
        chi=model.chi,
    )


def amplitudes(tab: InverseTables, f_prev: FloatArray) -> FloatArray:
    """A_u for fixed previous activations (eq 16-17 regrouped by threshold)."""
    fp = f_prev[tab.keep]
    size = tab.thresholds.size
    return np.bincount(tab.forward_index, tab.c_kept * (1.0 - fp), minlength=size) + np.bincount(
        tab.reverse_index, tab.c_kept * fp, minlength=size
    )


def output_at(tab: InverseTables, amp: FloatArray, temp_norm: float) -> float:
    """θ̂ (normalised) at temp_norm for the previous states behind ``amp``."""
    return float(amp @ expit((temp_norm - tab.thresholds) * tab.chi))


def inverse_temp_norm(
    tab: InverseTables,
    f_prev: FloatArray,
    angle_norm: float,
    tol: float = DEFAULT_TOL_NORM,
    lo: float = SEARCH_LO_NORM,
    hi: float = SEARCH_HI_NORM,
) -> tuple[float, int]:
    """Normalised temperature whose HRNN output, from states f_prev, is angle_norm.

    Returns (temp_norm, probes). Unreachable angles give the end of the search range.
    """
    amp = amplitudes(tab, f_prev)
    return bisect_increasing(lambda t: output_at(tab, amp, t) - angle_norm, lo, hi, tol)
