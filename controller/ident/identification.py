"""Temperature-model identification: h and γ of eq 13 from recorded runs (paper 2.7, 3.1).

Eq 13 is ``Ṫ = −h (T − T∞) + γ V²``. On the hardware only the voltage V and the bending angle θ
are observed; the tendon temperature T is not. What each route needs:

========================  ===========================================  ==========================
quantity                  route                                        the lab supplies
========================  ===========================================  ==========================
h (paper, eq 25)          decay of θ after switch-off                  nothing (but biased, below)
h (heating, branch)       heating step from cold, θ → T via the branch  heating branch T(θ), T∞
h (step pair)             two heating steps from cold, equal-angle      nothing
                          times (the branch cancels)
γ (eq 26, step)           steady angle of a step → T_ss via the branch  branch (or one T_ss, θ_ss
                                                                        pair), T∞, h
γ (eq 26, ramp)           24.5 mV/s ramp until θ = θ_ss                 one (T_ss, θ_ss) pair, T∞, h
========================  ===========================================  ==========================

*The heating branch* is the material's angle–temperature curve for slow heating from the cold,
straight (martensite) state on this beam's load line. The paper gets one point of it from an
isothermal stress–strain test at a known T_ss intersected with the load line (eqs 27, 28); a lab
can measure several. T∞ is the room temperature, from a thermometer.

*Known bias of eq 25.* The paper assumes the angle decays at the temperature's rate ("extrema
occur simultaneously"). θ is a hysteretic function of T: after switch-off it stays nearly flat
until T meets the cooling branch, then falls along it and reaches its final value (straight beam)
at a temperature well above T∞ (≈ 37 °C on the default plant, T∞ = 20 °C). ln((θ−θf)/(θi−θf))
therefore falls faster than ln((T−T∞)/(Ti−T∞)): on the default plant (3.4 V step, 0.9–0.1
window) eq 25 gives ≈ 2.6 1/s against the true 0.637 1/s, and no window brings it within 5 %
(0.7–0.3: ≈ 2.2; late windows are worse, up to ≈ 7). :func:`h_from_angle` implements the paper's
estimate faithfully and :func:`identify_step` reports it as a diagnostic, but the value it
returns as ``h_per_s`` comes from a route that does not rely on θ being affine in T.

*Measured on the plant* (``tests/test_identification.py``; 3.4 V held 20 s, 50 Hz samples): the
heating-branch route gives h −1.9 % and γ (eq 26) −1.3 % on the default plant, −1.2 % / −0.9 % on
a plant with h × 0.8, γ × 1.2; the step pair (3.3 V, 3.6 V) gives h −1.5 % / −0.9 %; the 24.5 mV/s
ramp to θss(60 °C) with the identified h gives γ −2.0 % / −1.3 % (−4.3 % / −4.8 % without the lag
correction). The small negative bias is the branch's rate dependence (fast step vs slow table).

*Time convention of a recorded run* (the daemon's log): row k holds the time ``t_s[k]``, the angle
measured at ``t_s[k]`` and the voltage commanded then and held until ``t_s[k+1]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from smactl.controller.core import defaults

__all__ = [
    "HeatingBranch",
    "LogDecayFit",
    "RampIdentification",
    "StepIdentification",
    "StepPairIdentification",
    "gamma_from_ramp",
    "gamma_from_steady_state",
    "gamma_from_step",
    "h_from_angle",
    "h_from_heating",
    "h_from_step_pair",
    "h_from_temperature",
    "identify_ramp",
    "identify_step",
    "identify_step_pair",
    "load_line_stress_pa",
    "log_decay_fit",
    "ramp_temp_rise_k",
    "steady_angle_deg_from_stress",
]

TENDON_AREA_M2 = math.pi * defaults.TENDON_RADIUS_M**2  # Ac = π r² (Table 1)
_ON_FRACTION = 0.05  # a sample is "on" when V > 5 % of the run's peak voltage


# ---------------------------------------------------------------------------------------------
# Input checks


def _arrays(name: str, *arrays: np.ndarray, min_len: int = 3) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=float).ravel() for a in arrays]
    n = len(out[0])
    if any(len(a) != n for a in out):
        raise ValueError(f"{name}: arrays must have equal lengths, got {[len(a) for a in out]}")
    if n < min_len:
        raise ValueError(f"{name}: need at least {min_len} samples, got {n}")
    for a in out:
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: inputs contain NaN or infinite values")
    if np.any(np.diff(out[0]) <= 0):
        raise ValueError(f"{name}: t_s must be strictly increasing")
    return out


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


# ---------------------------------------------------------------------------------------------
# h from a decay: eqs 22-25


@dataclass(frozen=True)
class LogDecayFit:
    """Least-squares line ``ln r = intercept − h (t − t_i)`` over a window of the ratio r."""

    h_per_s: float
    intercept: float  # ln r at t_i of the fitted line (0 for an exact exponential from t_i)
    rms_residual: float  # RMS of ln r about the line
    window_s: tuple[float, float]  # fitted span, seconds after t_i
    n_samples: int


def log_decay_fit(
    t_s: np.ndarray, ratio: np.ndarray, t_i_s: float, window: tuple[float, float] = (0.9, 0.1)
) -> LogDecayFit:
    """Fit the decay rate of ``ratio`` (1 at t_i, → 0) over its first passage from window[0]
    down to window[1]: samples after t_i from the first with r ≤ window[0] up to (excluding) the
    first with r < window[1]. Eqs 24/25 read at a single point are the special case of one sample.
    """
    t, r = _arrays("log_decay_fit", t_s, ratio)
    upper, lower = float(window[0]), float(window[1])
    if not 0 < lower < upper <= 1:
        raise ValueError(f"log_decay_fit: window must satisfy 0 < lower < upper <= 1: {window}")
    after = np.flatnonzero(t > t_i_s)
    if after.size == 0:
        raise ValueError(f"log_decay_fit: no samples after t_i = {t_i_s} s")
    r_after = r[after]
    started = np.flatnonzero(r_after <= upper)
    if started.size == 0:
        raise ValueError(f"log_decay_fit: the ratio never falls to {upper} after t_i")
    first = started[0]
    below = np.flatnonzero(r_after[first:] < lower)
    last = first + (below[0] if below.size else r_after.size - first)
    idx = after[first:last]
    idx = idx[r[idx] > 0]
    if idx.size < 3:
        raise ValueError(
            f"log_decay_fit: only {idx.size} samples with the ratio in [{lower}, {upper}]; "
            "the run is too short or too coarsely sampled"
        )
    s = t[idx] - t_i_s
    y = np.log(r[idx])
    slope, intercept = np.polyfit(s, y, 1)
    resid = y - (slope * s + intercept)
    return LogDecayFit(
        h_per_s=float(-slope),
        intercept=float(intercept),
        rms_residual=float(np.sqrt(np.mean(resid**2))),
        window_s=(float(s[0]), float(s[-1])),
        n_samples=int(idx.size),
    )


def h_from_temperature(
    t_s: np.ndarray,
    temp_c: np.ndarray,
    t_inf_c: float,
    t_i_s: float,
    window: tuple[float, float] = (0.9, 0.1),
) -> float:
    """h from free cooling of the temperature (eqs 22-24), 1/s.

    Eq 23: ``T − T∞ = (Ti − T∞) e^{−h (t − ti)}``; eq 24 reads h at one point, here h is the
    least-squares slope of ``−ln((T − T∞)/(Ti − T∞))`` over the window. Ti is T at t_i
    (interpolated). Needs a measured temperature: in simulation, or with a thermocouple.
    """
    t, T = _arrays("h_from_temperature", t_s, temp_c)
    t_inf = _finite("t_inf_c", t_inf_c)
    if not t[0] <= t_i_s < t[-1]:
        raise ValueError(f"h_from_temperature: t_i = {t_i_s} s is outside the run")
    temp_i = float(np.interp(t_i_s, t, T))
    if temp_i - t_inf <= 0:
        raise ValueError(f"h_from_temperature: Ti = {temp_i} °C is not above T∞ = {t_inf} °C")
    return log_decay_fit(t, (T - t_inf) / (temp_i - t_inf), t_i_s, window).h_per_s  # eq 24


def _tail_median(x: np.ndarray, fraction: float = 0.1, min_n: int = 5) -> float:
    n = max(min_n, int(len(x) * fraction))
    return float(np.median(x[-n:]))


def h_from_angle_fit(
    t_s: np.ndarray,
    angle_deg: np.ndarray,
    t_i_s: float,
    angle_final_deg: float | None = None,
    window: tuple[float, float] = (0.9, 0.1),
) -> LogDecayFit:
    """Eq 25 with its diagnostics; see :func:`h_from_angle`."""
    t, a = _arrays("h_from_angle", t_s, angle_deg)
    if not t[0] <= t_i_s < t[-1]:
        raise ValueError(f"h_from_angle: t_i = {t_i_s} s is outside the run")
    after = t >= t_i_s
    if angle_final_deg is None:
        if np.count_nonzero(after) < 10:
            raise ValueError("h_from_angle: too few samples after t_i to estimate θf")
        theta_f = _tail_median(a[after])
    else:
        theta_f = _finite("angle_final_deg", angle_final_deg)
    theta_i = float(np.interp(t_i_s, t, a))
    if abs(theta_i - theta_f) < 1e-9:
        raise ValueError(f"h_from_angle: θi = θf = {theta_f}°: no decay to fit")
    return log_decay_fit(t, (a - theta_f) / (theta_i - theta_f), t_i_s, window)


def h_from_angle(
    t_s: np.ndarray,
    angle_deg: np.ndarray,
    t_i_s: float,
    angle_final_deg: float | None = None,
    window: tuple[float, float] = (0.9, 0.1),
) -> float:
    """The paper's h from the angle decay after switch-off at t_i (eq 25), 1/s.

    ``h ≈ −ln((θ − θf)/(θi − θf)) / (t − ti)``, as a least-squares slope over the window where
    the ratio first falls from window[0] to window[1]. θf is the median of the last 10 % of the
    samples after t_i unless given. Biased high on a hysteretic plant (module docstring): ≈ 4×
    on the default plant. Use :func:`h_from_step_pair` or :func:`h_from_heating` for h itself.
    """
    return h_from_angle_fit(t_s, angle_deg, t_i_s, angle_final_deg, window).h_per_s


# ---------------------------------------------------------------------------------------------
# The heating branch (lab data) and h from a heating transient


@dataclass(frozen=True, eq=False)
class HeatingBranch:
    """The material's angle at temperature for slow heating from cold on this load line.

    Lab data (isothermal stress–strain tests intersected with the load line, eqs 27, 28), or, in
    simulation, a slow temperature sweep of the plant. ``temp_c`` strictly increasing, ``angle_deg``
    non-decreasing; only the rising part is used to invert it.
    """

    temp_c: np.ndarray
    angle_deg: np.ndarray
    _inv_angle: np.ndarray = field(init=False, repr=False)
    _inv_temp: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t, a = _arrays("HeatingBranch", self.temp_c, self.angle_deg, min_len=2)
        if np.any(np.diff(a) < 0):
            raise ValueError("HeatingBranch: angle_deg must be non-decreasing with temperature")
        keep = np.r_[np.diff(a) > 0, True]  # last point of a flat run: heating leaves it there
        object.__setattr__(self, "temp_c", t)
        object.__setattr__(self, "angle_deg", a)
        object.__setattr__(self, "_inv_angle", a[keep])
        object.__setattr__(self, "_inv_temp", t[keep])
        if np.count_nonzero(keep) < 2:
            raise ValueError("HeatingBranch: the angle never rises")

    @property
    def angle_range_deg(self) -> tuple[float, float]:
        return float(self.angle_deg[0]), float(self.angle_deg[-1])

    def temp_at_angle(self, angle_deg: np.ndarray | float) -> np.ndarray:
        """Temperature (°C) at which heating reaches ``angle_deg`` (linear interpolation)."""
        a = np.asarray(angle_deg, dtype=float)
        lo, hi = self._inv_angle[0], self._inv_angle[-1]
        if not np.all(np.isfinite(a)) or np.any((a < lo) | (a > hi)):
            raise ValueError(f"HeatingBranch: angle outside the branch's range [{lo}, {hi}]°")
        return np.interp(a, self._inv_angle, self._inv_temp)


def _fit_rise(s: np.ndarray, dT: np.ndarray) -> tuple[float, float, float]:
    """Fit dT ≈ A (1 − e^{−h s}); returns (h, A, rms residual in K). A is profiled out."""

    def profile(log_h: float) -> tuple[float, float]:
        basis = 1.0 - np.exp(-math.exp(log_h) * s)
        amp = float(basis @ dT / (basis @ basis))
        return amp, float(np.sum((dT - amp * basis) ** 2))

    res = minimize_scalar(
        lambda lh: profile(lh)[1],
        bounds=(math.log(1e-3), math.log(50.0)),
        method="bounded",
        options={"xatol": 1e-7},
    )
    h = math.exp(float(res.x))
    amp, sse = profile(float(res.x))
    return h, amp, math.sqrt(sse / len(s))


def h_from_heating(
    t_s: np.ndarray,
    angle_deg: np.ndarray,
    t_on_s: float,
    t_inf_c: float,
    branch: HeatingBranch,
    angle_window_deg: tuple[float, float],
) -> tuple[float, float, float, int]:
    """h from a heating step applied at t_on to the cold beam, through the heating branch.

    While heating, θ(t) = branch(T(t)) with ``T − T∞ = (Tss − T∞)(1 − e^{−h (t − t_on)})`` (eq 13
    at constant V from T∞). Inverting the branch on the samples with θ in ``angle_window_deg``
    gives T(t); h and Tss − T∞ follow by least squares. Returns (h, Tss − T∞, rms residual K, n).
    """
    t, a = _arrays("h_from_heating", t_s, angle_deg)
    lo, hi = angle_window_deg
    idx = np.flatnonzero((t > t_on_s) & (a >= lo) & (a <= hi))
    if idx.size < 5:
        raise ValueError(f"h_from_heating: only {idx.size} samples with θ in [{lo}, {hi}]°")
    dT = branch.temp_at_angle(a[idx]) - _finite("t_inf_c", t_inf_c)
    h, amp, rms = _fit_rise(t[idx] - t_on_s, dT)
    return h, amp, rms, int(idx.size)


def h_from_step_pair(
    s_a: np.ndarray,
    angle_a_deg: np.ndarray,
    volts_a: float,
    s_b: np.ndarray,
    angle_b_deg: np.ndarray,
    volts_b: float,
    levels_deg: np.ndarray,
) -> tuple[float, float]:
    """h from two heating steps from the same cold state, without any material data.

    Both runs climb the same heating branch, so equal angles mean equal temperatures: at each
    level θ* reached at times s_a, s_b after switch-on (eq 13 from T∞),
    ``V_a² (1 − e^{−h s_a}) = V_b² (1 − e^{−h s_b})`` — γ, T∞ and the branch cancel. h is the
    least-squares root over the levels. ``s_*`` are times since switch-on; angles must rise
    through every level. Returns (h, rms relative residual).
    """
    ta = _crossing_times(s_a, angle_a_deg, levels_deg)
    tb = _crossing_times(s_b, angle_b_deg, levels_deg)
    ra = _positive("volts_a", volts_a) ** 2
    rb = _positive("volts_b", volts_b) ** 2
    if abs(ra - rb) < 1e-6 * max(ra, rb):
        raise ValueError("h_from_step_pair: the two step voltages must differ")

    def resid(log_h: float) -> np.ndarray:
        h = math.exp(log_h)
        pa, pb = ra * -np.expm1(-h * ta), rb * -np.expm1(-h * tb)
        return (pa - pb) / (0.5 * (pa + pb))

    res = minimize_scalar(
        lambda lh: float(np.sum(resid(lh) ** 2)),
        bounds=(math.log(1e-3), math.log(50.0)),
        method="bounded",
        options={"xatol": 1e-7},
    )
    return math.exp(float(res.x)), float(np.sqrt(np.mean(resid(float(res.x)) ** 2)))


def _crossing_times(t_s: np.ndarray, angle_deg: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """First upward crossing time of each level, by a local straight-line fit (noise-robust)."""
    t, a = _arrays("crossing times", t_s, angle_deg)
    out = []
    for level in np.asarray(levels, dtype=float).ravel():
        above = np.flatnonzero(a >= level)
        if above.size == 0 or above[0] == 0:
            raise ValueError(f"the angle never rises through {level}°")
        k = int(above[0])
        sl = slice(max(0, k - 3), min(len(a), k + 3))
        slope, icpt = np.polyfit(t[sl], a[sl], 1)
        out.append((level - icpt) / slope if slope > 0 else t[k])
    return np.asarray(out)


# ---------------------------------------------------------------------------------------------
# γ: eq 26, and the load line eqs 27, 28


def gamma_from_steady_state(
    h_per_s: float, temp_ss_c: float, t_inf_c: float, volts: float
) -> float:
    """Eq 26: ``γ = h (Tss − T∞) / V_step²``, K/(s V²)."""
    h = _positive("h_per_s", h_per_s)
    v = _positive("volts", volts)
    rise = _finite("temp_ss_c", temp_ss_c) - _finite("t_inf_c", t_inf_c)
    if rise <= 0:
        raise ValueError(f"gamma_from_steady_state: Tss = {temp_ss_c} must exceed T∞ = {t_inf_c}")
    return h * rise / v**2


def load_line_stress_pa(
    strain: np.ndarray | float,
    ei: float = defaults.EI_N_M2,
    a_m: float = defaults.OFFSET_A_M,
    area_m2: float = TENDON_AREA_M2,
    prestrain: float = defaults.PRESTRAIN,
) -> np.ndarray | float:
    """Eq 27, the beam's load line: ``σ = EI / (a² Ac) · (εP − ε)``, Pa (Table 1 defaults)."""
    k = _positive("ei", ei) / (_positive("a_m", a_m) ** 2 * _positive("area_m2", area_m2))
    sigma = k * (_finite("prestrain", prestrain) - np.asarray(strain, dtype=float))
    return sigma if np.ndim(sigma) else float(sigma)


def steady_angle_deg_from_stress(
    stress_pa: np.ndarray | float,
    ei: float = defaults.EI_N_M2,
    a_m: float = defaults.OFFSET_A_M,
    area_m2: float = TENDON_AREA_M2,
    length_m: float = defaults.ACTIVE_LENGTH_M,
) -> np.ndarray | float:
    """Eq 28: ``θss = a Ac L σss / EI`` in degrees (Table 1 defaults)."""
    scale = _positive("a_m", a_m) * _positive("area_m2", area_m2) * _positive("length_m", length_m)
    rad = scale / _positive("ei", ei) * np.asarray(stress_pa, dtype=float)
    return np.degrees(rad) if np.ndim(rad) else math.degrees(float(rad))


def ramp_temp_rise_k(
    volts: float,
    rate_v_per_s: float,
    h_per_s: float,
    volts_start: float = 0.0,
    elapsed_s: float = math.inf,
) -> float:
    """(T − T∞)/(γ/h) on a voltage ramp V(t) = V0 + r t started with the tendon at T∞.

    Eq 13 with u = V² quadratic in t has the exact solution
    ``T − T∞ = (γ/h) [ P(V) − P(V0) e^{−h t} ]``, ``P(V) = (V − r/h)² + (r/h)²``:
    the temperature follows the steady state of the voltage r/h seconds earlier (the thermal lag
    1/h), plus a small (r/h)² term, once the start transient has decayed.
    """
    lag_v = rate_v_per_s / _positive("h_per_s", h_per_s)

    def p(v: float) -> float:
        return (v - lag_v) ** 2 + lag_v**2

    decay = 0.0 if math.isinf(elapsed_s) else math.exp(-h_per_s * elapsed_s)
    return p(volts) - p(volts_start) * decay


def gamma_from_ramp(
    t_s: np.ndarray,
    volts: np.ndarray,
    angle_deg: np.ndarray,
    target_angle_deg: float,
    temp_ss_c: float,
    h_per_s: float,
    t_inf_c: float,
) -> float:
    """γ from a slow voltage ramp reaching θss (the paper's procedure, 2.7), K/(s V²).

    The lab supplies (Tss, θss): the heating-branch temperature of angle θss (eqs 27, 28 on a
    stress–strain test at Tss). At the crossing time eq 26 with the ramp's lag correction
    (:func:`ramp_temp_rise_k`) gives ``γ = h (Tss − T∞) / [P(V_c) − P(V0) e^{−h t_c}]``.
    """
    return identify_ramp(
        t_s,
        volts,
        angle_deg,
        target_angle_deg=target_angle_deg,
        temp_ss_c=temp_ss_c,
        h_per_s=h_per_s,
        t_inf_c=t_inf_c,
    ).gamma_k_per_s_v2


def gamma_from_step(
    t_s: np.ndarray,
    volts_step: float,
    angle_deg: np.ndarray,
    h_per_s: float,
    t_inf_c: float,
    branch: HeatingBranch,
) -> tuple[float, float, float]:
    """γ from the thermal steady state of a heating step from cold (eq 26), K/(s V²).

    The steady angle θss is the median of the last 10 % of the given (held) samples; the lab's
    heating branch gives ``Tss = T(θss)``; then eq 26. Returns (γ, θss, Tss).
    """
    _, a = _arrays("gamma_from_step", t_s, angle_deg)
    theta_ss = _tail_median(a)
    temp_ss = float(branch.temp_at_angle(theta_ss))
    return gamma_from_steady_state(h_per_s, temp_ss, t_inf_c, volts_step), theta_ss, temp_ss


# ---------------------------------------------------------------------------------------------
# Recorded runs


@dataclass(frozen=True)
class StepIdentification:
    """What a step run (cold → V_step held → switched off) yields.

    ``h_per_s`` is ``h_heating`` when a heating branch was given, else the paper's eq-25 value
    (flagged by ``h_method``). ``gamma_k_per_s_v2`` is eq 26 at the steady angle (None without
    a branch: Tss is not observable from the angle alone).
    """

    h_per_s: float
    h_method: str  # "heating-branch" or "eq25-angle-decay"
    gamma_k_per_s_v2: float | None
    t_on_s: float
    t_off_s: float
    volts_step: float
    angle_ss_deg: float  # steady angle before switch-off
    angle_final_deg: float  # θf, after cooling
    h_eq25_per_s: float  # the paper's estimate (diagnostic; biased high, module docstring)
    eq25_fit: LogDecayFit
    h_heating_per_s: float | None = None
    temp_rise_fit_k: float | None = None  # Tss − T∞ fitted on the heating transient
    heating_rms_k: float | None = None
    heating_window_deg: tuple[float, float] | None = None
    temp_ss_c: float | None = None  # from the branch at angle_ss_deg
    gamma_fit_k_per_s_v2: float | None = None  # h · (Tss − T∞)_fit / V²: a cross-check


def _detect_step(t: np.ndarray, v: np.ndarray) -> tuple[int, int, float]:
    peak = float(np.max(np.abs(v)))
    if peak <= 0:
        raise ValueError("identify_step: the voltage is zero throughout; no step found")
    on = np.abs(v) > _ON_FRACTION * peak
    k_on = int(np.argmax(on))
    off_after = np.flatnonzero(~on[k_on:])
    if off_after.size == 0:
        raise ValueError("identify_step: no switch-off found (the voltage never returns to ~0)")
    k_off = k_on + int(off_after[0])
    if np.any(on[k_off:]):
        raise ValueError("identify_step: the voltage switches on again after the switch-off")
    held = v[k_on:k_off]
    v_step = float(np.median(np.abs(held)))
    if np.max(np.abs(np.abs(held) - v_step)) > 0.02 * v_step:
        raise ValueError("identify_step: the voltage is not a constant step while on")
    return k_on, k_off, v_step


def identify_step(
    t_s: np.ndarray,
    volts: np.ndarray,
    angle_deg: np.ndarray,
    *,
    t_inf_c: float = defaults.T_INF_C,
    branch: HeatingBranch | None = None,
    window: tuple[float, float] = (0.9, 0.1),
    min_hold_time_constants: float = 5.0,
) -> StepIdentification:
    """Identify h (and γ with a heating branch) from one recorded step run.

    The run starts cold and straight, holds one voltage, then switches off (to ~0 V) at t_off
    until the end; switch-on and switch-off are detected from the voltage. With a branch, h is
    fitted on the heating transient (:func:`h_from_heating`) over the angles between 10 % and
    90 % of the steady angle (clipped to the branch's range), and the hold must last
    ``min_hold_time_constants``/h for eq 26's steady state.
    """
    t, v, a = _arrays("identify_step", t_s, volts, angle_deg, min_len=20)
    k_on, k_off, v_step = _detect_step(t, v)
    t_on, t_off = float(t[k_on]), float(t[k_off])
    if k_off - k_on < 10 or len(t) - k_off < 20:
        raise ValueError("identify_step: the hold or the cooling tail is too short")
    hold = slice(max(k_on, k_off - max(5, (k_off - k_on) // 10)), k_off + 1)
    angle_ss = float(np.median(a[hold]))
    fit25 = h_from_angle_fit(t, a, t_off, None, window)
    theta_f = _tail_median(a[k_off:])
    common = dict(
        t_on_s=t_on,
        t_off_s=t_off,
        volts_step=v_step,
        angle_ss_deg=angle_ss,
        angle_final_deg=theta_f,
        h_eq25_per_s=fit25.h_per_s,
        eq25_fit=fit25,
    )
    if branch is None:
        return StepIdentification(
            h_per_s=fit25.h_per_s, h_method="eq25-angle-decay", gamma_k_per_s_v2=None, **common
        )
    b_lo, b_hi = branch.angle_range_deg
    rise = angle_ss - a[k_on]
    win = (max(b_lo, a[k_on] + 0.1 * rise), min(b_hi, a[k_on] + 0.9 * rise))
    if win[1] <= win[0]:
        raise ValueError("identify_step: the step's angles do not overlap the heating branch")
    h, temp_rise, rms, _ = h_from_heating(
        t[: k_off + 1], a[: k_off + 1], t_on, t_inf_c, branch, win
    )
    if (t_off - t_on) * h < min_hold_time_constants:
        raise ValueError(
            f"identify_step: hold of {t_off - t_on:.1f} s is shorter than "
            f"{min_hold_time_constants}/h = {min_hold_time_constants / h:.1f} s: no steady state"
        )
    gamma, _, temp_ss = gamma_from_step(t[hold], v_step, a[hold], h, t_inf_c, branch)
    return StepIdentification(
        h_per_s=h,
        h_method="heating-branch",
        gamma_k_per_s_v2=gamma,
        h_heating_per_s=h,
        temp_rise_fit_k=temp_rise,
        heating_rms_k=rms,
        heating_window_deg=win,
        temp_ss_c=temp_ss,
        gamma_fit_k_per_s_v2=h * temp_rise / v_step**2,
        **common,
    )


@dataclass(frozen=True)
class StepPairIdentification:
    """h from two heating steps from cold (:func:`h_from_step_pair`)."""

    h_per_s: float
    rms_relative_residual: float
    levels_deg: tuple[float, ...]
    volts: tuple[float, float]


def identify_step_pair(
    run_a: tuple[np.ndarray, np.ndarray, np.ndarray],
    run_b: tuple[np.ndarray, np.ndarray, np.ndarray],
    *,
    n_levels: int = 12,
    level_fractions: tuple[float, float] = (0.15, 0.85),
) -> StepPairIdentification:
    """h from two recorded (t_s, volts, angle_deg) step runs, each from the same cold state.

    Only angle and voltage are used. The levels span ``level_fractions`` of the lower run's
    angle rise (heating only, up to its switch-off if any).
    """
    prepared = []
    for name, run in (("run_a", run_a), ("run_b", run_b)):
        t, v, a = _arrays(f"identify_step_pair {name}", *run, min_len=20)
        peak = float(np.max(np.abs(v)))
        if peak <= 0:
            raise ValueError(f"identify_step_pair: {name} has no voltage step")
        on = np.abs(v) > _ON_FRACTION * peak
        k_on = int(np.argmax(on))
        off = np.flatnonzero(~on[k_on:])
        k_end = k_on + int(off[0]) if off.size else len(t)
        v_step = float(np.median(np.abs(v[k_on:k_end])))
        prepared.append((t[k_on : k_end + 1] - t[k_on], a[k_on : k_end + 1], v_step))
    (sa, aa, va), (sb, ab, vb) = prepared
    base = max(aa[0], ab[0])
    top = min(aa.max(), ab.max())
    if top - base <= 0:
        raise ValueError("identify_step_pair: the runs' angles do not rise over a common range")
    levels = base + (top - base) * np.linspace(*level_fractions, n_levels)
    h, rms = h_from_step_pair(sa, aa, va, sb, ab, vb, levels)
    return StepPairIdentification(h, rms, tuple(float(x) for x in levels), (va, vb))


@dataclass(frozen=True)
class RampIdentification:
    """γ from a slow ramp reaching the target angle θss at t_cross."""

    gamma_k_per_s_v2: float
    t_cross_s: float
    volts_cross: float
    ramp_rate_v_per_s: float
    ramp_fit_rms_v: float  # RMS residual of the straight-line fit to the commanded ramp
    lag_correction: float  # V_c² / [P(V_c) − P(V0) e^{−h t}]: factor on the naive eq 26
    gamma_naive_k_per_s_v2: float  # eq 26 with V_c, no lag correction (for comparison)
    t_start_s: float
    volts_start: float


def identify_ramp(
    t_s: np.ndarray,
    volts: np.ndarray,
    angle_deg: np.ndarray,
    *,
    target_angle_deg: float,
    temp_ss_c: float,
    h_per_s: float,
    t_inf_c: float = defaults.T_INF_C,
) -> RampIdentification:
    """γ from a recorded ramp run (the paper's 24.5 mV/s procedure; any slow rate works).

    The ramp starts at the first sample with V > 0 (or at t_s[0] if the run starts on it) with
    the tendon at T∞; the angle must rise through ``target_angle_deg`` while V still ramps.
    """
    t, v, a = _arrays("identify_ramp", t_s, volts, angle_deg, min_len=20)
    h = _positive("h_per_s", h_per_s)
    target = _finite("target_angle_deg", target_angle_deg)
    t_c = float(_crossing_times(t, a, np.array([target]))[0])
    if not np.any(v > 0):
        raise ValueError("identify_ramp: the voltage is zero throughout; no ramp found")
    k_first = int(np.argmax(v > 0))  # first sample on the ramp
    k_c = int(np.searchsorted(t, t_c))
    if k_c - k_first < 10:
        raise ValueError("identify_ramp: the angle reaches the target too soon after the start")
    seg = slice(k_first, k_c + 1)
    rate, icpt = np.polyfit(t[seg], v[seg], 1)
    ramp_rms = float(np.sqrt(np.mean((v[seg] - (rate * t[seg] + icpt)) ** 2)))
    if rate <= 0 or ramp_rms > 0.01 * abs(float(v[k_c])):
        raise ValueError("identify_ramp: the voltage is not a rising ramp up to the crossing")
    v_c = float(rate * t_c + icpt)
    # The ramp (and the cold start at T∞) begins at the last 0 V sample before it, if any.
    t0 = float(t[k_first - 1] if k_first > 0 else t[0])
    v0 = max(0.0, float(rate * t0 + icpt))
    denom = ramp_temp_rise_k(v_c, rate, h, volts_start=v0, elapsed_s=t_c - t0)
    rise = _finite("temp_ss_c", temp_ss_c) - _finite("t_inf_c", t_inf_c)
    if rise <= 0 or denom <= 0:
        raise ValueError("identify_ramp: Tss must exceed T∞ and the ramp must heat")
    gamma = h * rise / denom  # eq 26 with the ramp's lag correction
    return RampIdentification(
        gamma_k_per_s_v2=gamma,
        t_cross_s=t_c,
        volts_cross=v_c,
        ramp_rate_v_per_s=float(rate),
        ramp_fit_rms_v=ramp_rms,
        lag_correction=v_c**2 / denom,
        gamma_naive_k_per_s_v2=gamma_from_steady_state(h, temp_ss_c, t_inf_c, v_c),
        t_start_s=t0,
        volts_start=v0,
    )
