"""Commissioning a beam: the pure parts (verdicts and their thresholds, γ without a heating
curve, the thermal model's self-consistency). The sequence itself — running the
stages on the bench or the simulator, resuming, the report — is ``controller.workflows.commission``.

Verdicts and thresholds (:class:`Thresholds`; every stage says good / fair / poor and, when not
good, what to do):

- *thermal model* (eq 13, first order): the eq-13 temperature at which the beam first reaches
  the same angle must agree between a fast step and the slow ramp — on a heating branch from
  cold equal angles are equal temperatures, whatever h and γ (:func:`thermal_consistency`).
  The spread, as a fraction of the temperature rise to the highest level, is good ≤ 3 %, fair
  ≤ 6 %, poor above: a plant with a second thermal lag (a sleeve) fails it, because one h
  cannot be right at two rates. Remedy: identify the two-node model
  (``controller.ident.two_node``; slowing the excitation was the earlier advice, and on a
  lagged plant it made the fit worse, see docs/commissioning.md). Measured
  (3.3 V / 3.6 V steps, 24.5 mV/s ramp, identified h and the nominal γ): 0.2 % on the default
  plant, 8.3 % on the sleeved plant with a physical outer film (42 W/(m² K)).
- *HRNN*: the test RMS error as a fraction of the training data's angle range: good ≤ 1 %,
  fair ≤ 2 %, poor above (the shipped model: 0.4 %). The remedy when not good is chosen from
  the evidence (:func:`hrnn_remedy`): a residual that grows with the temperature's rate, or a
  poor thermal consistency, means lag (identify the two-node model; with it, slow the
  excitation); a residual uniform in the rate means more data, a finer grid, or check γ.
- *inverse HRNN*: its largest temperature error ΔT on the testing data, against the switching
  gain bound (8) (``controller.core.robustness.gain_bound``): good when the gain in use
  satisfies the bound with 20 % to spare, fair when it satisfies it, poor when it does not
  (remedy: raise ``smc.k_switch`` to the bound, or improve the HRNN fit).
- *validation*: the closed-loop RMS tracking error against the shipped model and gains on the
  same run (``baseline``): good ≤ 1.10 × baseline, fair ≤ 1.5 ×, poor above; without a
  baseline, against the reference's span: good ≤ 5 %, fair ≤ 10 %.

γ without a heating curve (the decision): a lab rarely has the material's heating curve, and
the controller does not need the true temperature scale — only one scale shared by the thermal
model and the HRNN. The HRNN is trained on eq-13 temperatures computed from the logged voltage
with the same h, γ, T∞ the controller uses. With a γ' = α γ instead of the true γ, the
eq-13 temperature is T' = T∞ + α (T − T∞) exactly (eq 13 is linear in T − T∞ and γ), so the
HRNN learns θ(T') = θ((T' − T∞)/α + T∞): the error is a rescaling of the temperature axis that
the HRNN absorbs, and u = V² from the IISMC's equivalent term is unchanged. Only the terms with
a temperature unit feel α: the boundary layer φ and the observer gain L act as φ/α and L α, and
the safety supervisor's ``temp_obs_max_c`` is in the scaled unit (a stated limitation). So
:func:`nominal_gamma` takes γ = h · (γ/h)_paper (the paper bench's steady rise per V²,
3.88 K/V²): h is identified (step pair, no material data), and the steady temperature of a
voltage stays near the paper's, where its gains were set. ``tests/test_commission.py`` tests on the
simulator whether γ × 0.7 and × 1.4 track as well as the true γ (within 15 %): at fixed
(untuned) gains they do not yet (measured 3.37° and 1.95° vs 2.76°; an expected failure).

The twin for tuning is ``sim.plant.twin.TwinPlant`` (eq 13 drives the forward HRNN).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from smactl.controller.core import defaults, hrnn
from smactl.controller.core.eq13 import eq13_temperature
from smactl.controller.core.hrnn import FloatArray, HrnnModel
from smactl.controller.core.robustness import GainBound
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal

Level = Literal["good", "fair", "poor", "skipped", "failed"]

PAPER_RISE_K_PER_V2 = defaults.GAMMA_K_PER_S_V2 / defaults.H_PER_S  # γ/h, 3.88 K/V²


@dataclass(frozen=True)
class Thresholds:
    """The verdicts' thresholds (module docstring)."""

    thermal_good: float = 0.03  # spread / temperature rise
    thermal_fair: float = 0.06
    hrnn_good: float = 0.01  # test RMS / angle range
    hrnn_fair: float = 0.02
    inverse_margin: float = 1.2  # k ≥ 1.2 k_min: good
    validation_good: float = 1.10  # × baseline RMS
    validation_fair: float = 1.5
    validation_abs_good: float = 0.05  # × reference span, without a baseline
    validation_abs_fair: float = 0.10


THRESHOLDS = Thresholds()


@dataclass(frozen=True)
class Verdict:
    level: Level
    text: str

    def __str__(self) -> str:
        return f"{self.level}: {self.text}"


def _level(value: float, good: float, fair: float) -> Level:
    return "good" if value <= good else "fair" if value <= fair else "poor"


def nominal_gamma(h_per_s: float) -> float:
    """γ with no heating curve: h · (γ/h)_paper (module docstring), K/(s V²)."""
    if not (math.isfinite(h_per_s) and h_per_s > 0):
        raise ValueError(f"h must be a positive finite number, got {h_per_s!r}")
    return h_per_s * PAPER_RISE_K_PER_V2


# --- the thermal model's self-consistency ----------------------------------------------------


@dataclass(frozen=True)
class Consistency:
    """Eq-13 temperatures at which each run first reaches each angle level."""

    levels_deg: tuple[float, ...]
    temps_c: tuple[tuple[float, ...], ...]  # [run][level]
    spread_k: float  # largest spread over the levels
    rise_k: float  # eq-13 temperature of the highest level above T∞ (the scale)

    @property
    def fraction(self) -> float:
        return self.spread_k / self.rise_k if self.rise_k > 0 else math.inf


def smooth(a: FloatArray, n: int = 9) -> FloatArray:
    """Centred moving median (tracker noise; ``n`` odd)."""
    pad = np.pad(a, n // 2, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(pad, n)
    return np.median(windows, axis=1)


def first_crossings(t_s: FloatArray, angle_deg: FloatArray,
                    levels_deg: Sequence[float]) -> FloatArray:
    """Time at which the (smoothed) angle first rises through each level (NaN: never)."""
    a = smooth(np.asarray(angle_deg, float))
    t = np.asarray(t_s, float)
    out = np.full(len(levels_deg), math.nan)
    for i, lv in enumerate(levels_deg):
        above = np.flatnonzero(a >= lv)
        if above.size and above[0] > 0:
            k = int(above[0])
            frac = (lv - a[k - 1]) / (a[k] - a[k - 1]) if a[k] != a[k - 1] else 1.0
            out[i] = t[k - 1] + frac * (t[k] - t[k - 1])
    return out


def thermal_consistency(
    runs: Sequence[tuple[FloatArray, FloatArray, FloatArray]],
    thermal: ThermalModel | TwoNodeThermal,
    n_levels: int = 8,
    fractions: tuple[float, float] = (0.2, 0.8),
) -> Consistency:
    """Eq-13 temperature (``thermal``, from the logged voltage) at the first crossing of
    ``n_levels`` angles between ``fractions`` of the lowest run's peak, for each (t_s, volts,
    angle_deg) run; their spread. Runs start cold (module docstring). A two-node model gives
    its tendon node's temperatures (``controller.core.eq13.eq13_temperature``)."""
    if len(runs) < 2:
        raise ValueError("thermal_consistency: needs at least two runs")
    peak = min(float(np.max(smooth(np.asarray(a, float)))) for _, _, a in runs)
    base = max(float(np.median(np.asarray(a, float)[:10])) for _, _, a in runs)
    if peak - base <= 1.0:
        raise ValueError("thermal_consistency: the runs' angles do not rise over a common range")
    levels = base + (peak - base) * np.linspace(*fractions, n_levels)
    temps = []
    for t, v, a in runs:
        temp = eq13_temperature(np.asarray(t, float), np.asarray(v, float), thermal)
        tc = first_crossings(t, a, levels)
        temps.append(np.interp(tc, t, temp, left=math.nan, right=math.nan))
    arr = np.array(temps)
    spread = float(np.nanmax(np.nanmax(arr, axis=0) - np.nanmin(arr, axis=0)))
    rise = float(np.nanmax(arr[:, -1]) - thermal.t_inf_c)
    return Consistency(tuple(float(x) for x in levels),
                       tuple(tuple(float(x) for x in row) for row in arr), spread, rise)


# --- verdicts --------------------------------------------------------------------------------


def thermal_verdict(c: Consistency, th: Thresholds = THRESHOLDS,
                    remedy: str | None = None) -> Verdict:
    """The first-order model's consistency verdict; ``remedy`` replaces the default advice
    (identify the two-node model) when it is not good — commissioning passes its own once the
    two-node model has been tried."""
    frac = c.fraction
    level = _level(frac, th.thermal_good, th.thermal_fair)
    text = (f"first-order thermal model: equal angles at eq-13 temperatures within "
            f"{c.spread_k:.1f} K of each other across the steps and the ramp "
            f"({100 * frac:.1f} % of the {c.rise_k:.0f} K rise; good ≤ "
            f"{100 * th.thermal_good:.0f} %, fair ≤ {100 * th.thermal_fair:.0f} %)")
    if level != "good":
        text += " — " + (remedy if remedy is not None else (
            "the plant has a thermal lag one h cannot follow (e.g. a sleeve): identify the "
            "two-node model from these runs (smactl.controller.ident.two_node."
            "identify_two_node) and train the HRNN on its temperatures"))
    return Verdict(level, text)


# --- the HRNN fit's evidence and its remedy ---------------------------------------------------

RATE_GROWTH = 2.0  # residual RMS in the fastest rate quartile / in the slowest: "grows"


@dataclass(frozen=True)
class RateResidual:
    """The HRNN's residual against the rate of the training temperature (|dT/dt|, K/s), in
    quartiles of the rate: where the thermal model lags the tendon, the fit is worst where the
    temperature moves fastest."""

    rate_k_per_s: tuple[float, ...]  # median |dT/dt| of each bin, slowest first
    rms_deg: tuple[float, ...]  # residual RMS in each bin

    @property
    def growth(self) -> float:
        """RMS in the fastest bin over the slowest (≥ RATE_GROWTH: grows with the rate)."""
        lo, hi = self.rms_deg[0], self.rms_deg[-1]
        return hi / lo if lo > 0 else math.inf


def residual_by_rate(rate_k_per_s: FloatArray, residual_deg: FloatArray,
                     n_bins: int = 4) -> RateResidual:
    """Bin the residual (model − measured angle, per sample) by |rate| quantiles."""
    r = np.abs(np.asarray(rate_k_per_s, float)).ravel()
    e = np.asarray(residual_deg, float).ravel()
    if r.size != e.size or r.size < 4 * n_bins:
        raise ValueError(f"residual_by_rate: need equal lengths and ≥ {4 * n_bins} samples")
    ok = np.isfinite(r) & np.isfinite(e)
    r, e = r[ok], e[ok]
    order = np.argsort(r, kind="stable")
    bins = np.array_split(order, n_bins)
    return RateResidual(tuple(float(np.median(r[b])) for b in bins),
                        tuple(float(np.sqrt(np.mean(e[b] ** 2))) for b in bins))


@dataclass(frozen=True)
class FitEvidence:
    """What the HRNN verdict's remedy is chosen from (:func:`hrnn_remedy`)."""

    thermal_fraction: float | None = None  # the thermal consistency (Consistency.fraction)
    by_rate: RateResidual | None = None  # the test residual against the temperature's rate
    two_node: bool = False  # the training temperatures already came from the two-node model


def fit_evidence(model: HrnnModel, test_temp_c: FloatArray, test_angle_deg: FloatArray,
                 dt_s: float, thermal_fraction: float | None = None,
                 two_node: bool = False) -> FitEvidence:
    """The evidence for :func:`hrnn_remedy` from a trained HRNN and its testing data (the
    training temperatures and measured angles, sampled every ``dt_s``)."""
    temp = np.asarray(test_temp_c, float)
    resid = hrnn.predict_deg(model, temp) - np.asarray(test_angle_deg, float)
    rate = np.gradient(temp, dt_s)
    return FitEvidence(thermal_fraction, residual_by_rate(rate, resid), two_node)


def hrnn_remedy(ev: FitEvidence, th: Thresholds = THRESHOLDS) -> str:
    """The remedy for a fair or poor HRNN fit, from the evidence:

    - *lag* — the residual grows with the rate (fastest quartile ≥ ``RATE_GROWTH`` × the
      slowest) or the thermal consistency is not good: the training temperatures lag the
      tendon. With a single node: identify the two-node model; with it already: slow the
      excitation (``--excitation-stretch 2``), the lag then matters less.
    - *uniform* — the residual does not depend on the rate and the thermal model is consistent:
      the temperatures are right, the map is not learnt well enough: more data (a longer or a
      second training excitation), a finer HRNN grid, and check γ (the temperature scale the
      network's grid covers).
    - no evidence: check the thermal verdict first (the old, general advice).
    """
    lag_rate = ev.by_rate is not None and ev.by_rate.growth >= RATE_GROWTH
    lag_thermal = ev.thermal_fraction is not None and ev.thermal_fraction > th.thermal_good
    why = []
    if ev.by_rate is not None:
        why.append(f"residual {ev.by_rate.rms_deg[-1]:.2f}° at the fastest quarter of the "
                   f"temperature rates vs {ev.by_rate.rms_deg[0]:.2f}° at the slowest "
                   f"({ev.by_rate.growth:.1f} ×)")
    if ev.thermal_fraction is not None:
        why.append(f"thermal consistency {100 * ev.thermal_fraction:.1f} %")
    because = f" ({'; '.join(why)})" if why else ""
    if lag_rate or lag_thermal:
        head = ("the fit is worst where the temperature moves fastest" if lag_rate else
                "the thermal model is not consistent across rates")
        if not ev.two_node:
            return (head + ": the training temperatures lag the tendon" + because + " — "
                    "identify the two-node thermal model (smactl.controller.ident.two_node."
                    "identify_two_node) and retrain on its temperatures")
        return (("the fit still grows with the rate" if lag_rate else
                 "the thermal model is still not consistent across rates")
                + " on the two-node temperatures" + because
                + " — slow the excitation (--excitation-stretch 2)")
    if ev.by_rate is not None or ev.thermal_fraction is not None:
        return ("the residual is uniform in the rate and the thermal model is consistent"
                + because + " — more data (a longer or second training excitation), a finer "
                "HRNN grid, and check γ (the temperature scale)")
    return "check the thermal verdict, then consider a slower excitation (--excitation-stretch 2)"


def hrnn_verdict(test_rms_deg: float, angle_range_deg: float,
                 th: Thresholds = THRESHOLDS, evidence: FitEvidence | None = None) -> Verdict:
    frac = test_rms_deg / angle_range_deg if angle_range_deg > 0 else math.inf
    level = _level(frac, th.hrnn_good, th.hrnn_fair)
    text = (f"HRNN test RMS {test_rms_deg:.2f}° ({100 * frac:.2f} % of the "
            f"{angle_range_deg:.0f}° range; good ≤ {100 * th.hrnn_good:.0f} %, fair ≤ "
            f"{100 * th.hrnn_fair:.0f} %)")
    if level != "good":
        text += " — " + level + ": " + hrnn_remedy(evidence or FitEvidence(), th)
    return Verdict(level, text)


def inverse_verdict(max_k: float, bound: GainBound, th: Thresholds = THRESHOLDS) -> Verdict:
    k, k_min = bound.k_used_v2, bound.k_min_v2
    text = (f"inverse HRNN max error {max_k:.1f} K on the testing data: bound (8) needs "
            f"k ≥ {k_min:.1f} V² (F = h ΔT = {bound.big_f_k_per_s:.1f} K/s, G = {bound.big_g}, "
            f"|u_eq| ≤ {bound.u_eq_abs_max_v2:.1f} V²); k = {k:g} V²")
    if k >= th.inverse_margin * k_min:
        return Verdict("good", text + f" (≥ {th.inverse_margin:g} × the bound)")
    if k >= k_min:
        return Verdict("fair", text + " satisfies it with little margin — raise smc.k_switch "
                       f"to {th.inverse_margin * k_min:.0f} V² or improve the HRNN fit")
    return Verdict("poor", text + f" VIOLATES it — set smc.k_switch ≥ {k_min:.0f} V², or "
                   "improve the HRNN fit (a smaller ΔT lowers the bound)")


def validation_verdict(rms_deg: float, baseline_deg: float | None, span_deg: float,
                       th: Thresholds = THRESHOLDS) -> Verdict:
    if baseline_deg is not None and baseline_deg > 0:
        ratio = rms_deg / baseline_deg
        level = _level(ratio, th.validation_good, th.validation_fair)
        text = (f"closed-loop RMS error {rms_deg:.3f}° vs {baseline_deg:.3f}° with the shipped "
                f"model and gains ({ratio:.2f} ×; good ≤ {th.validation_good:.2f} ×, fair ≤ "
                f"{th.validation_fair:.1f} ×)")
    else:
        frac = rms_deg / span_deg
        level = _level(frac, th.validation_abs_good, th.validation_abs_fair)
        text = (f"closed-loop RMS error {rms_deg:.3f}° ({100 * frac:.1f} % of the "
                f"{span_deg:.0f}° reference span; good ≤ {100 * th.validation_abs_good:.0f} %, "
                f"fair ≤ {100 * th.validation_abs_fair:.0f} %)")
    if level != "good":
        text += " — see the HRNN and inverse verdicts; retune (smactl tune) or re-excite"
    return Verdict(level, text)
