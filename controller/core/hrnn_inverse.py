"""The inverse HRNN (paper section 2.6), and the monotone scalar solvers shared with the observer.

For fixed previous activations f_prev, every f_i of eq (16) increases with the normalised
temperature, so θ̂(T̂) = Σ c_i f_i(T̂) is monotone and the inverse has one root (or none, when the
angle is out of reach; the search range's end is then returned). The inverse keeps its own
activation states (updated with the temperature it found), separate from the observer's.

Threshold aggregation: for fixed f_prev, θ̂(T̂) = Σ_u A_u σ((T̂ − t_u) χ) where t_u runs over the
*distinct* thresholds of the neurons with c_i > 0 (180 for the shipped model's 223 such
neurons) and A_u aggregates c_i (1 − f_prev,i) on T_F,i and c_i f_prev,i on T_R,i. This is an
exact rewriting of eq (16)-(17) that makes each probe cost one short vector of sigmoids instead
of 2 × 1580. Since σ' = σ (1 − σ), the same probe gives the slope dθ̂/dT̂ = χ Σ_u A_u σ_u (1 − σ_u)
in closed form, for a Newton step.

Solver decision: a safeguarded Newton iteration (``newton_increasing``) replaces bisection
(``bisect_increasing``, kept as the reference the tests compare against). It keeps a bracket
[a, b] around the root and takes the Newton step when that lands inside the bracket and at
least halves the previous step; otherwise it bisects, or, while one end of the search range is
still unproven, expands towards it geometrically. It never probes outside the search range and
out-of-reach roots give the same end of the range as bisection. The answer is within tol/2 of
the root, as bisection's, certified either by a bracket ≤ tol/2 or by a bound from one probe
(see ``newton_increasing``): for the inverse, |θ̂''| ≤ χ² Σ|A_u| / (6√3).

Warm start: the inverse has no record of its previous answer, but its states have it. A
non-hysteretic neuron (T_R = T_F, the grid's j = 0 column) forgets f_prev: after eq (16) at T̂ its
activation is exactly σ((T̂ − T_F) χ), so T̂ = T_F + logit(f)/χ from the neuron with f nearest ½.
The new root is then typically ~1e-3 away: 3–4 probes (measured mean 3.5 on the bench loop,
up to ~11 at reversals, where the root sits on a nearly flat hysteresis plateau) instead of
bisection's 16.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import expit

from smactl.controller.core.hrnn import FloatArray, HrnnModel

DEFAULT_TOL_NORM = 1e-4  # tolerance on normalised temperature (≈ 0.006 K here)
SEARCH_LO_NORM = -0.1  # the inverse searches a little beyond the training range
SEARCH_HI_NORM = 1.1
MAX_PROBES = 60

IntArray = NDArray[np.intp]


def bisect_increasing(
    fn: Callable[[float], float], lo: float, hi: float, tol: float, max_iter: int = MAX_PROBES
) -> tuple[float, int]:
    """Root of an increasing function on [lo, hi] (clamped to the ends if there is none).

    The reference solver: returns (x, probes) with |x − root| ≤ tol/2.
    """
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


def newton_increasing(
    fn: Callable[[float], tuple[float, float]],
    lo: float,
    hi: float,
    tol: float,
    x0: float,
    first: tuple[float, float] | None = None,
    max_iter: int = MAX_PROBES,
    min_slope: float = 0.0,
    curvature: float = math.inf,
) -> tuple[float, int]:
    """Root of an increasing function on [lo, hi] by safeguarded Newton; (x, probes).

    ``fn(x)`` returns (value, slope). ``x0`` is the first probe (clamped into [lo, hi]); its
    value and slope may be passed as ``first`` when the caller already has them (not counted).
    Same contract as ``bisect_increasing``: lo if fn(lo) ≥ 0, hi if fn(hi) ≤ 0, else x with
    |x − root| ≤ tol/2. The ends are probed only when an iterate needs them.

    The answer is certified in one of two ways:
    - a bracket [a, b] with fn(a) < 0 < fn(b) and b − a ≤ tol/2 (x is Newton's estimate from
      the last probe when that lies in [a, b], else the midpoint);
    - a bound from one probe, when the caller knows one: ``min_slope`` (fn' ≥ min_slope > 0 on
      [lo, hi]) puts the root within r = |f|/min_slope of the probe; ``curvature`` (|fn''| ≤ M)
      puts it within r = 2|f|/d, if M r ≤ d/2 (then fn' ≥ d/2 on [x − r, x + r], so fn changes
      sign there). In both cases Newton's estimate p = x − f/d is within r of the root, and it
      is returned once r ≤ tol/2 (and [x − r, x + r] lies inside (lo, hi)).
    """
    a, b = lo, hi
    a_known = b_known = False  # fn(a) < 0 / fn(b) > 0 established by a probe
    x = min(max(x0, lo), hi)
    n = 0
    step = math.inf  # the first Newton step is always allowed (if inside the bracket)
    reach = 0.0  # length of the last expansion towards an unproven end
    half_tol = 0.5 * tol
    while True:
        if first is not None:
            f, d = first
            first = None
        else:
            f, d = fn(x)
            n += 1
        if f < 0.0:
            if x >= hi:
                return hi, n
            a, a_known = x, True
        elif f > 0.0:
            if x <= lo:
                return lo, n
            b, b_known = x, True
        else:
            return x, n
        if d > 0.0:
            p = x - f / d  # Newton's estimate of the root
            r = abs(f) / min_slope if min_slope > 0.0 else math.inf
            r_curv = 2.0 * abs(f) / d
            if curvature * r_curv <= 0.5 * d:
                r = min(r, r_curv)
            if r <= half_tol and lo < x - r and x + r < hi:
                return min(max(p, a), b), n
        else:
            p = math.nan
        if a_known and b_known and b - a <= half_tol:
            return (p if a <= p <= b else 0.5 * (a + b)), n
        if n >= max_iter:
            return (p if a <= p <= b else 0.5 * (a + b)), n
        step_old, step = step, abs(p - x)
        if a < p < b and 2.0 * step <= step_old:
            # Newton step. Where no one-probe bound can certify the answer (too curved for the
            # slope), push it an eighth of tol past the estimate, so that the probe after a
            # converged step lands on the root's far side and closes the bracket.
            certifiable = min_slope > 0.0 or curvature * tol <= d
            q = p if certifiable else (p + 0.125 * tol if p > x else p - 0.125 * tol)
            x = q if a < q < b else p
        elif not a_known and f > 0.0:
            # the lower end is unproven: expand towards it, at least twice Newton's step (which
            # a flat tail underestimates) and twice the last expansion, rather than bisect a
            # range that may be mostly empty; the end itself once the expansion reaches it
            reach = max(2.0 * (x - p), 2.0 * reach) if p > lo else math.inf
            x, step = max(lo, x - reach), reach
        elif not b_known and f < 0.0:
            reach = max(2.0 * (p - x), 2.0 * reach) if p < hi else math.inf
            x, step = min(hi, x + reach), reach
        else:
            x = 0.5 * (a + b)  # bisection
            step = 0.5 * (b - a)


@dataclass(frozen=True)
class InverseTables:
    """Precomputed threshold aggregation for one model (see module docstring).

    The ``*work`` arrays are scratch buffers (so a probe allocates nothing and an activation step
    only its result); the tables object is therefore not for concurrent use from several
    threads. The callers' states are never written.
    """

    thresholds: FloatArray  # distinct thresholds t_u (normalised temperature)
    forward_index: IntArray  # for each kept neuron, the index u of its T_F
    reverse_index: IntArray  # ... and of its T_R
    keep: IntArray  # indices of neurons with c_i > 0
    c_kept: FloatArray
    chi: float
    base_amp: FloatArray  # Σ c_i over T_F,i = t_u: A_u for f_prev = 0
    pair_index: IntArray  # (reverse_index, forward_index) concatenated
    plain: IntArray  # neurons with T_R = T_F (all neurons, also c_i = 0): warm-start readers
    plain_t: FloatArray  # their T_F
    all_thresholds: FloatArray  # distinct T_F and T_R over all neurons (exact, not rounded)
    all_forward_index: IntArray  # for every neuron, the index of its T_F in all_thresholds
    all_reverse_index: IntArray  # ... and of its T_R
    chi_thresholds: FloatArray  # χ t_u
    work: FloatArray
    work2: FloatArray
    all_work: FloatArray
    rise_work: FloatArray
    hold_work: FloatArray


def tables(model: HrnnModel) -> InverseTables:
    keep = np.flatnonzero(model.weights_sq > 0.0)
    both = np.concatenate([model.t_forward[keep], model.t_reverse[keep]])
    thresholds, inverse = np.unique(np.round(both, 12), return_inverse=True)
    n = keep.size
    c_kept = model.weights_sq[keep]
    size = thresholds.size
    plain = np.flatnonzero(np.abs(model.t_forward - model.t_reverse) <= 1e-12)
    n_all = model.n_neurons
    all_t, all_inverse = np.unique(
        np.concatenate([model.t_forward, model.t_reverse]), return_inverse=True
    )
    return InverseTables(
        thresholds=thresholds,
        forward_index=inverse[:n],
        reverse_index=inverse[n:],
        keep=keep,
        c_kept=c_kept,
        chi=model.chi,
        base_amp=np.bincount(inverse[:n], c_kept, minlength=size),
        pair_index=np.concatenate([inverse[n:], inverse[:n]]),
        plain=plain,
        plain_t=model.t_forward[plain].copy(),
        all_thresholds=all_t,
        all_forward_index=all_inverse[:n_all],
        all_reverse_index=all_inverse[n_all:],
        chi_thresholds=model.chi * thresholds,
        work=np.empty(size),
        work2=np.empty(size),
        all_work=np.empty(all_t.size),
        rise_work=np.empty(n_all),
        hold_work=np.empty(n_all),
    )


def amplitudes(tab: InverseTables, f_prev: FloatArray) -> FloatArray:
    """A_u for fixed previous activations (eq 16-17 regrouped by threshold).

    A = Σ_F c (1 − f) + Σ_R c f = base + Σ_R c f − Σ_F c f, one bincount over both indices.
    """
    cf = tab.c_kept * f_prev[tab.keep]
    return tab.base_amp + np.bincount(
        tab.pair_index, np.concatenate([cf, -cf]), minlength=tab.thresholds.size
    )


def activation_step(tab: InverseTables, f_prev: FloatArray, temp_norm: float) -> FloatArray:
    """Eq (16), the same numbers as ``hrnn.activation_step`` (bit for bit), faster.

    The 2 × 1580 sigmoids take only ~450 distinct arguments (the grid repeats its T_F and T_R),
    so they are evaluated once per distinct threshold and gathered.
    """
    sig, rise, hold = tab.all_work, tab.rise_work, tab.hold_work
    np.subtract(temp_norm, tab.all_thresholds, out=sig)
    sig *= tab.chi
    expit(sig, out=sig)
    # (the method with mode="clip" skips np.take's buffered copy; the indices are in range)
    sig.take(tab.all_forward_index, out=rise, mode="clip")
    sig.take(tab.all_reverse_index, out=hold, mode="clip")
    f = 1.0 - f_prev  # the one allocation: the new state
    f *= rise
    hold *= f_prev
    f += hold  # (1 − f_prev) rise + f_prev hold, in the same order as eq (16)'s code
    return f


def output_at(tab: InverseTables, amp: FloatArray, temp_norm: float) -> float:
    """θ̂ (normalised) at temp_norm for the previous states behind ``amp``."""
    return float(amp @ expit((temp_norm - tab.thresholds) * tab.chi))


def output_and_slope(tab: InverseTables, amp: FloatArray, temp_norm: float) -> tuple[float, float]:
    """(θ̂, dθ̂/dT̂) at temp_norm: σ' = σ(1 − σ), so the slope is χ Σ A_u σ_u (1 − σ_u)."""
    s, s2 = tab.work, tab.work2
    np.subtract(temp_norm * tab.chi, tab.chi_thresholds, out=s)
    expit(s, out=s)
    value = float(amp @ s)
    np.multiply(amp, s, out=s2)
    return value, tab.chi * (value - float(s2 @ s))  # Σ A σ (1 − σ) = Σ A σ − Σ A σ²


def previous_temp_norm(tab: InverseTables, f_prev: FloatArray, default: float) -> float:
    """The T̂ that produced f_prev, read off a non-hysteretic neuron (see module docstring).

    Exact for states made by eq (16); only a starting guess in any case. ``default`` when the
    model has no such neuron or every one is saturated.
    """
    if tab.plain.size == 0:
        return default
    fp = f_prev[tab.plain]
    i = int(np.argmin(np.abs(fp - 0.5)))
    f = float(fp[i])
    if not 0.0 < f < 1.0:
        return default
    return float(tab.plain_t[i]) + math.log(f / (1.0 - f)) / tab.chi


def inverse_temp_norm(
    tab: InverseTables,
    f_prev: FloatArray,
    angle_norm: float,
    tol: float = DEFAULT_TOL_NORM,
    lo: float = SEARCH_LO_NORM,
    hi: float = SEARCH_HI_NORM,
) -> tuple[float, int]:
    """Normalised temperature whose HRNN output, from states f_prev, is angle_norm (eq 16-17).

    Returns (temp_norm, probes). Unreachable angles give the end of the search range.
    """
    amp = amplitudes(tab, f_prev)

    def fn(t: float) -> tuple[float, float]:
        value, slope = output_and_slope(tab, amp, t)
        return value - angle_norm, slope

    x0 = previous_temp_norm(tab, f_prev, 0.5 * (lo + hi))
    # |θ̂''| = χ² |Σ A_u σ''_u| ≤ χ² max|σ''| Σ |A_u|, max|σ''| = 1/(6√3) < 0.0963
    curvature = 0.0963 * tab.chi * tab.chi * float(np.abs(amp).sum())
    return newton_increasing(fn, lo, hi, tol, x0, curvature=curvature)


def inverse_temp_norm_bisection(
    tab: InverseTables,
    f_prev: FloatArray,
    angle_norm: float,
    tol: float = DEFAULT_TOL_NORM,
    lo: float = SEARCH_LO_NORM,
    hi: float = SEARCH_HI_NORM,
) -> tuple[float, int]:
    """The same inverse by plain bisection: the reference for tests and the benchmark."""
    amp = amplitudes(tab, f_prev)
    return bisect_increasing(lambda t: output_at(tab, amp, t) - angle_norm, lo, hi, tol)


def steepest_slope_norm(tab: InverseTables, f_start: FloatArray, points: int = 200) -> float:
    """The largest dθ̂/dT̂ on the major loop: heating from T̂ = 0 to 1 from ``f_start`` (the
    cold states), then cooling back to 0, in ``points`` steps each way. The scale against
    which the online thermal estimate judges where the HRNN is informative
    (``controller.core.iismc_options``, addition 2)."""
    f = f_start
    best = 0.0
    for x in np.concatenate([np.linspace(0.0, 1.0, points), np.linspace(1.0, 0.0, points)]):
        f = activation_step(tab, f, float(x))
        best = max(best, output_and_slope(tab, amplitudes(tab, f), float(x))[1])
    return best
