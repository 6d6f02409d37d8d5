"""Additions to the IISMC beyond the paper (config section ``controller.iismc``), each off by
default so that an absent section runs the paper's law (eq 10, 15, 16) exactly.

1. **Integral correction of the inverse's reference** (``ref_ki_per_s``):

       θr' = θr + c,   ċ = K_I (θr − θm),   |c| ≤ ref_correction_max_deg

   θr' is what the inverse HRNN is asked for. The paper's loop has no path from the measured
   angle to the command other than the observer (eq 15), whose To settles where θo = HRNN(To)
   matches θm; a constant HRNN error δ (angle predicted for a temperature minus the plant's) so
   leaves a constant tracking error of −δ. With the correction, c settles at the value that
   makes θm = θr: a constant bias is removed (type-1 loop around the model-based inner loop).
   Anti-windup: c holds while the last output was saturated (V = 0 or V_max) and the error
   would drive it further the same way; the clamp bounds what a wrong bias can do.

2. **Online estimation of h and γ** (``estimate_thermal``) from the observer's innovation
   ι = L (θm − θo) (K/s). Derivation: the plant's temperature follows (13) with the true h*, γ*,
   the observer (15) with the model's h, γ. Write the error e = T − To:

       ė = −h* (T − T∞) + γ* V² + h (To − T∞) − γ V² − ι
         = −(h* − h)(To − T∞) + (γ* − γ) V² − h* e − ι.

   With L times the HRNN's slope s = dθo/dTo far above h (L s ~ 10…100 1/s against h ≈ 0.6),
   e is driven to a quasi-steady value within ~1/(L s) and ė ≈ 0, so to first order

       ι ≈ φᵀ (ρ* − ρ),   φ = (−h₀ (To − T∞), γ₀ V²),   ρ = (h/h₀, γ/γ₀),

   a linear regression of the innovation on a known regressor in the relative parameters ρ
   (h₀, γ₀ the configured nominal values). The normalised-gradient law minimising ι²/2

       ρ̇ = Γ φ ι / (ε + φᵀ φ)                                          (Γ = estimate_rate_per_s)

   drives ρ towards ρ* along φ at a rate Γ independent of the signal size (ε = 1 K²/s²
   keeps it defined at rest). Excitation: h and γ are separable only when φ changes direction
   (heating with V² > 0 against cooling with V = 0); the law is simply frozen when the
   innovation says nothing — where the HRNN's slope s at To is below
   ``estimate_min_slope_fraction`` of its steepest slope on the major loop (the flat ends of
   the HRNN and the interior of a minor hysteresis loop, where the observer runs open loop
   and ι ≈ 0 whatever the model error) and while |φ| < 1 K/s (a cold tendon at rest). ρ is
   kept in [estimate_min_scale, estimate_max_scale]. The estimated model replaces the nominal
   one in the observer (15), the equivalent control (3) and the reachable-Tr limit.
   Why a fraction of the HRNN's own steepest slope, not a threshold on L·s in 1/s (as until
   2026-12): where the HRNN is informative is a property of the HRNN, and a threshold in
   1/s froze the estimate for good under a tuned observer gain. 30 1/s was chosen at the
   paper's L = 2000, where the default HRNN's L·s peaks at 77 1/s; the shipped tuned gains
   have L = 73-250 (peak 3-9 1/s), so ``estimate_thermal: true`` in them did nothing at all.
   The fraction does not depend on L or on the HRNN's scale; 30 1/s at L = 2000 was 0.39.
   ``estimate_min_gain_per_s``, when set, is that old rule (logs and commissioned configs
   from before carry it; docs/control.md).
   Measured choices: Γ = 1 1/s (0.2 gets halfway in one 20 s period); the fraction 0.3,
   chosen on plants outside the scoring table with the ensemble-tuned gains
   (``python benchmarks/estimate_freeze.py``; docs/control.md, addition 2). With the paper's
   L = 2000 and law: at 5 1/s (fraction 0.065) the estimate converges fully on the plant
   with h × 0.75, γ × 1.25 (0.72, 1.27 at 40 s) while the voltage chatters (ΔV ~1 V, the
   chatter is excitation), but once the Ṫr low-pass removes the chatter the two regressors
   are nearly collinear (quasi-static: h (T − T∞) ≈ γ V²) and the HRNN's shape error drags ρ
   along the unidentified direction (h/h₀ 0.55, γ/γ₀ 1.01 after 40 s of the 0.05 Hz sine);
   at 30 1/s it adapts only on the steep, informative part of the HRNN: ρ stops near
   (0.87, 1.16) and stays.
   An HRNN bias also shows in ι (the observer's To sits off by δ/s); with (1) on, the bias is
   taken out of the tracking error, and the bounds limit what it can do to ρ.

3. **Soft start** (``soft_start_deg_per_s``, ``soft_start_k_per_s``): at (re)arm the
   reference given to the law starts at the measured angle and moves towards θr at no more
   than ``soft_start_deg_per_s``; once it has caught θr it is θr from then on. While it runs,
   Tr also rises by no more than ``soft_start_k_per_s``. Why both: from a cold beam the HRNN is
   flat up to the transformation (~48 °C on our plant), so the inverse asks for that
   temperature at the first step whatever the angle ramp; the reachable-Tr limit then lets Tr
   climb at the full-power heating rate (~22 K/s), the tendon passes the steep onset of the
   transformation (0 → 15° within ~8 K) too fast to stop, and the hysteresis keeps the
   overshoot. Measured (constant 5, 15, 25° from a cold beam, ``tests/test_iismc_options.py``
   runs the same): the paper's law overshoots 7.6, 8.1, 6.7°; the angle ramp alone at 2°/s
   leaves up to 10° when the tracker is noise-free (the onset still passed at full speed);
   2°/s with Tr ≤ 10 K/s: ≤ 0.9° with and without tracker noise, with and without 1 and 2;
   20°/s with Tr ≤ 10 K/s: ≤ 1.1° with 1 and 2 (≤ 1.9° without), and it hands over to θr
   sooner, which the Table 2 scores prefer (``python benchmarks/iismc_study.py``): the
   recommendation.

4. **Chatter filter** (``sw_filter_tau_s``): a first-order low-pass on the switching term
   u_sw of eq (10) (``controller.core.smc``), gain 1/√(1 + (ωτ)²) for ω ≪ 1/dt.

A controller-level option by design (the controller's state holds the ramp): the loop's
re-arm restarts the controller from ``initial_state``, so the soft start also applies at every
re-arm, with no knowledge of the safety layer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class IismcOptions:
    ref_ki_per_s: float = field(
        default=0.0,
        metadata={"min": 0, "max": 100, "unit": "1/s",
                  "doc": "integral correction of the inverse's reference (0 = off)"})
    ref_error_tau_s: float = field(
        default=0.0, metadata={"min": 0, "max": 60, "unit": "s",
                               "doc": "low-pass on θr − θm before that integral (0 = none)"})
    ref_correction_max_deg: float = field(
        default=5.0, metadata={"min": 0, "max": 90, "unit": "deg",
                               "doc": "clamp on that correction"})
    estimate_thermal: bool = field(
        default=False, metadata={"doc": "online estimate of h, γ from the innovation"})
    estimate_rate_per_s: float = field(
        default=1.0, metadata={"min": 0, "max": 100, "unit": "1/s", "doc": "adaptation gain Γ"})
    estimate_min_scale: float = field(
        default=0.5, metadata={"exclusive_min": 0, "max": 1, "doc": "lower bound of h/h0, γ/γ0"})
    estimate_max_scale: float = field(
        default=2.0, metadata={"min": 1, "max": 100, "doc": "upper bound of h/h0, γ/γ0"})
    estimate_min_slope_fraction: float = field(
        default=0.3, metadata={"min": 0, "max": 1,
                                "doc": "freeze while dθo/dTo is below this fraction of the "
                                       "HRNN's steepest slope"})
    # The rule this replaced, kept so that a log written before 2026-12-24 (whose config holds
    # the key, 30.0) replays as it ran; a new config leaves it null. Set, it replaces the
    # fraction: freeze while L·dθo/dTo is below it (module doc, 2).
    estimate_min_gain_per_s: float | None = field(
        default=None, metadata={"min": 0, "max": 1e6, "unit": "1/s",
                                "doc": "legacy: freeze while L·dθo/dTo is below this "
                                       "(null: the slope fraction)"})
    soft_start_deg_per_s: float = field(
        default=0.0, metadata={"min": 0, "max": 1e3, "unit": "deg/s",
                               "doc": "reference ramp-in from the measured angle (0 = off)"})
    soft_start_k_per_s: float = field(
        default=0.0, metadata={"min": 0, "max": 1e3, "unit": "K/s",
                               "doc": "rise rate of Tr during the soft start (0 = no limit)"})
    sw_filter_tau_s: float = field(
        default=0.0, metadata={"min": 0, "max": 60, "unit": "s",
                               "doc": "low-pass on the switching term (0 = off)"})


@dataclass(frozen=True)
class RefCorrection:
    """State of addition 1: c, deg."""

    correction_deg: float = 0.0
    error_deg: float | None = None  # the low-passed θr − θm (None: not started)


def ref_correction_step(
    opts: IismcOptions,
    state: RefCorrection,
    reference_deg: float,
    measured_deg: float,
    volts_prev: float,
    v_max_volts: float,
    dt_s: float,
) -> RefCorrection:
    """ċ = K_I (θr − θm), held when saturated and pushing further, clamped (module doc, 1)."""
    if opts.ref_ki_per_s <= 0.0:
        return state
    err = reference_deg - measured_deg
    tau = opts.ref_error_tau_s
    if tau > 0.0 and state.error_deg is not None:
        err = state.error_deg + dt_s / (tau + dt_s) * (err - state.error_deg)
    held = replace(state, error_deg=err)
    if (volts_prev >= v_max_volts and err > 0.0) or (volts_prev <= 0.0 and err < 0.0):
        return held  # anti-windup: the output cannot go further that way
    c = state.correction_deg + opts.ref_ki_per_s * err * dt_s
    lim = opts.ref_correction_max_deg
    return RefCorrection(min(max(c, -lim), lim), err)


@dataclass(frozen=True)
class ThermalEstimate:
    """State of addition 2: ρ = (h/h₀, γ/γ₀)."""

    h_scale: float = 1.0
    gamma_scale: float = 1.0


EPS_K2_PER_S2 = 1.0  # ε of the normalised gradient (module doc, 2)
MIN_REGRESSOR_K_PER_S = 1.0


def estimate_step(
    opts: IismcOptions,
    state: ThermalEstimate,
    h0_per_s: float,
    gamma0_k_per_s_v2: float,
    temp_obs_c: float,
    t_inf_c: float,
    volts: float,
    innovation_k_per_s: float,
    slope_fraction: float,
    dt_s: float,
    observer_gain_per_s: float = math.nan,
) -> ThermalEstimate:
    """One normalised-gradient step ρ += dt Γ φ ι / (ε + φᵀφ) (module doc, 2).

    ``volts`` was applied over the step, ``innovation_k_per_s`` is L (θm − θo),
    ``slope_fraction`` dθo/dTo at the observer's new To over the HRNN's steepest slope, and
    ``observer_gain_per_s`` L·dθo/dTo there (the legacy rule's, when
    ``estimate_min_gain_per_s`` is set)."""
    if not opts.estimate_thermal:
        return state
    legacy = opts.estimate_min_gain_per_s
    informative = (slope_fraction >= opts.estimate_min_slope_fraction if legacy is None
                   else observer_gain_per_s >= legacy)
    if not informative:
        return state
    p1 = -h0_per_s * (temp_obs_c - t_inf_c)
    p2 = gamma0_k_per_s_v2 * volts * volts
    norm2 = p1 * p1 + p2 * p2
    if norm2 < MIN_REGRESSOR_K_PER_S**2 or not math.isfinite(innovation_k_per_s):
        return state
    k = dt_s * opts.estimate_rate_per_s * innovation_k_per_s / (EPS_K2_PER_S2 + norm2)
    lo, hi = opts.estimate_min_scale, opts.estimate_max_scale
    return ThermalEstimate(min(max(state.h_scale + k * p1, lo), hi),
                           min(max(state.gamma_scale + k * p2, lo), hi))


@dataclass(frozen=True)
class SoftStart:
    """State of addition 3: the ramped reference (None before the first step), the direction
    it moves in (+1 up, −1 down), and whether it has caught the reference."""

    ref_deg: float | None = None
    direction: float = 0.0
    done: bool = False


def soft_start_step(
    opts: IismcOptions, state: SoftStart, reference_deg: float, measured_deg: float, dt_s: float
) -> tuple[SoftStart, float]:
    """The reference the law gets this step (module doc, 3).

    The ramp has caught θr once θr is within one step ahead of it or behind it (a moving
    reference may cross the ramp between two samples: comparing against the direction fixed
    at the start catches that)."""
    rate = opts.soft_start_deg_per_s
    if rate <= 0.0 or state.done:
        return state, reference_deg
    start = measured_deg if state.ref_deg is None else state.ref_deg
    direction = state.direction or (1.0 if reference_deg >= start else -1.0)
    step = rate * dt_s
    if (reference_deg - start) * direction <= step:
        return SoftStart(reference_deg, direction, True), reference_deg
    ref = start + direction * step
    return SoftStart(ref, direction, False), ref


def soft_start_temp_ref(
    opts: IismcOptions, state: SoftStart, temp_ref_c: float, temp_ref_prev_c: float | None,
    temp_obs_c: float, dt_s: float
) -> float:
    """Tr's rise limited to ``soft_start_k_per_s`` while the ramp runs (module doc, 3): from the
    previous Tr, or from To at the first step."""
    rate = opts.soft_start_k_per_s
    if rate <= 0.0 or opts.soft_start_deg_per_s <= 0.0 or state.done:
        return temp_ref_c
    base = temp_obs_c if temp_ref_prev_c is None else temp_ref_prev_c
    return min(temp_ref_c, base + rate * dt_s)
