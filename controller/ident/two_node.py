"""Identify the two-node (tendon + sleeve) thermal model from the commissioning runs, with a
model-selection verdict: two nodes only where the data support them.

*Data.* The runs commissioning already makes: two voltage steps from cold and the slow ramp
(``controller.workflows.commission``'s identify stage), as (t_s, volts, angle_deg). Only the voltage
and the angle are used: while the tendon heats from cold it climbs one heating branch, so equal
angles are equal temperatures, whatever the branch (``controller.ident.commission``'s thermal
consistency). A thermal model is right when its temperatures at the first crossings of a set of
angle levels agree across the runs.

*Fit.* For a candidate model the runs' tendon temperatures are computed from the logged voltage
(exact zero-order hold); at each level ℓ and run r the residual is
``ln(T_rℓ − T∞) − mean_r ln(T_rℓ − T∞)``: relative, so the temperature scale (γ, a factor on
every temperature) cancels and only the model's *shape* is fitted. One node: the shape is h.
Two nodes (``controller.core.thermal.TwoNodeThermal``): h_ws, μ, h_sa (γ_w then follows from the
steady rise per V² the caller gives: the paper's 3.88 K/V² without a heating curve). Least
squares on the logarithms of the parameters, from a few starts.

*Which two-node structure.* Tendon + sleeve (heat enters the tendon, the sleeve stores it and
loses it to the room): the physics of the bench (a PTFE tube, docs/plant.md) and a lead–lag
whose fast initial rise and slow tail is what a step pair and a slow ramp can tell apart from
eq 13 — the fast steps see the fast pole, the ramp the slow one. A tendon behind a pure
first-order lag (an S-shaped onset) is not this family; on such data the fit does not improve
and the verdict stays with one node.

*Model selection* (:func:`select_model`): the Bayesian information criterion on the residuals,
``ΔBIC = n ln(SSE₁/SSE₂) − (k₂ − k₁) ln n`` with n the number of residuals, k₁ = 1, k₂ = 3.
Two nodes are chosen when ΔBIC ≥ 10 (strong evidence on the usual scale) **and** the one-node
residual is more than twice the two-node one: the two-node residual estimates the noise floor
(tracker noise on the crossing times), and a model error smaller than the noise is not worth
two more parameters. The verdict names the choice, both residuals and ΔBIC.

*The lag* reported is the slow pole's time constant of the identified two-node model
(``TwoNodeThermal.lag_s``), the quantity compared with the plant's in the tests.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import optimize, signal

from smactl.controller.core import defaults
from smactl.controller.core.hrnn import FloatArray
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal
from smactl.controller.ident.commission import PAPER_RISE_K_PER_V2, Verdict, first_crossings

Run = tuple[FloatArray, FloatArray, FloatArray]
Choice = Literal["one-node", "two-node"]

BIC_THRESHOLD = 10.0  # ΔBIC for "strong evidence"
NOISE_FACTOR = 2.0  # the one-node residual must exceed this × the two-node one
# log-parameter bounds of the two-node fit: h_ws, μ, h_sa (1/s, 1, 1/s)
_LO = np.log([0.05, 0.1, 0.005])
_HI = np.log([50.0, 1e3, 5.0])
_STARTS = ((2.7, 12.0, 0.35), (1.0, 3.0, 0.5), (5.0, 50.0, 0.1))


@dataclass(frozen=True)
class TwoNodeIdentification:
    """What :func:`identify_two_node` finds (module docstring)."""

    choice: Choice
    one_node: ThermalModel  # the best single node on the same data
    two_node: TwoNodeThermal  # the best two-node model (whether chosen or not)
    rms_one: float  # RMS of the log residuals (≈ relative temperature spread)
    rms_two: float
    delta_bic: float
    n_residuals: int
    levels_deg: tuple[float, ...]
    verdict: Verdict

    @property
    def lag_s(self) -> float | None:
        """The identified lag (slow pole's time constant) if two nodes were chosen."""
        return self.two_node.lag_s if self.choice == "two-node" else None

    @property
    def model(self) -> ThermalModel | TwoNodeThermal:
        return self.two_node if self.choice == "two-node" else self.one_node


def _response(a: np.ndarray, b: np.ndarray, t_s: FloatArray, volts: FloatArray) -> FloatArray:
    """Tendon temperature above T∞ (row k at t_k, V[k] held to t_k+1), exact under zero-order
    hold on the run's median step (the logs are periodic), as a filter on u = V²."""
    dt = float(np.median(np.diff(t_s)))
    n = a.shape[0]
    if n == 1:
        ad = math.exp(float(a[0, 0]) * dt)
        bd = float(b[0]) * (ad - 1.0) / float(a[0, 0])
        return signal.lfilter([0.0, bd], [1.0, -ad], volts * volts)
    lam, vec = np.linalg.eig(a)
    ad = np.real(vec @ np.diag(np.exp(lam * dt)) @ np.linalg.inv(vec))
    bd = np.linalg.solve(a, (ad - np.eye(2)) @ b)
    den = [1.0, -(ad[0, 0] + ad[1, 1]), ad[0, 0] * ad[1, 1] - ad[0, 1] * ad[1, 0]]
    num = [0.0, bd[0], ad[0, 1] * bd[1] - ad[1, 1] * bd[0]]
    return signal.lfilter(num, den, volts * volts)


def _two_node(log_p: np.ndarray, gain: float, t_inf_c: float) -> TwoNodeThermal:
    k, mu, h_sa = (float(x) for x in np.exp(log_p))
    gamma_w = gain / (1.0 / k + 1.0 / (mu * h_sa))
    return TwoNodeThermal(k, mu, h_sa, gamma_w, t_inf_c)


def _matrices(model: ThermalModel | TwoNodeThermal) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(model, TwoNodeThermal):
        return model.a_matrix, model.b_vector
    return np.array([[-model.h_per_s]]), np.array([model.gamma_k_per_s_v2])


@dataclass(frozen=True)
class _Data:
    runs: tuple[tuple[FloatArray, FloatArray, FloatArray], ...]  # truncated to the crossings
    crossings: tuple[FloatArray, ...]
    levels_deg: tuple[float, ...]


def _prepare(runs: Sequence[Run], n_levels: int, fractions: tuple[float, float]) -> _Data:
    from smactl.controller.ident.commission import smooth

    if len(runs) < 2:
        raise ValueError("identify_two_node: needs at least two runs (steps and a ramp)")
    arrs = [tuple(np.asarray(x, float) for x in r) for r in runs]
    peak = min(float(np.max(smooth(a))) for _, _, a in arrs)
    base = max(float(np.median(a[:10])) for _, _, a in arrs)
    if peak - base <= 1.0:
        raise ValueError("identify_two_node: the runs' angles do not rise over a common range")
    levels = base + (peak - base) * np.linspace(*fractions, n_levels)
    cut, cross = [], []
    for t, v, a in arrs:
        tc = first_crossings(t, a, levels)
        if not np.all(np.isfinite(tc)):
            raise ValueError("identify_two_node: a run does not rise through every level")
        k = min(len(t), int(np.searchsorted(t, float(np.max(tc)))) + 2)
        cut.append((t[:k], v[:k], a[:k]))
        cross.append(tc)
    return _Data(tuple(cut), tuple(cross), tuple(float(x) for x in levels))


def residuals(model: ThermalModel | TwoNodeThermal, data: _Data) -> FloatArray:
    """The log-temperature residuals at equal angles (module docstring), runs × levels."""
    a, b = _matrices(model)
    rows = []
    for (t, v, _), tc in zip(data.runs, data.crossings, strict=True):
        rise = np.interp(tc, t, _response(a, b, t, v))
        rows.append(np.log(np.maximum(rise, 1e-9)))
    arr = np.array(rows)
    return (arr - arr.mean(axis=0)).ravel()


def select_model(sse_one: float, sse_two: float, n: int,
                 bic_threshold: float = BIC_THRESHOLD,
                 noise_factor: float = NOISE_FACTOR) -> tuple[Choice, float]:
    """The model-selection rule (module docstring): (choice, ΔBIC)."""
    if n <= 3:
        raise ValueError("select_model: too few residuals")
    tiny = 1e-300
    delta_bic = n * math.log(max(sse_one, tiny) / max(sse_two, tiny)) - 2.0 * math.log(n)
    two = delta_bic >= bic_threshold and sse_one > noise_factor**2 * sse_two
    return ("two-node" if two else "one-node"), delta_bic


def identify_two_node(
    runs: Sequence[Run],
    *,
    t_inf_c: float = defaults.T_INF_C,
    steady_gain_k_per_v2: float = PAPER_RISE_K_PER_V2,
    n_levels: int = 16,
    fractions: tuple[float, float] = (0.1, 0.9),
) -> TwoNodeIdentification:
    """Fit one- and two-node models to the runs (each (t_s, volts, angle_deg), from cold) and
    choose between them (module docstring). ``steady_gain_k_per_v2`` is (T_ss − T∞)/V² of
    both models (γ/h: the paper's without a heating curve, eq 26 with one)."""
    if not (math.isfinite(steady_gain_k_per_v2) and steady_gain_k_per_v2 > 0):
        raise ValueError(f"steady_gain_k_per_v2 must be positive, got {steady_gain_k_per_v2!r}")
    data = _prepare(runs, n_levels, fractions)

    def one(log_h: np.ndarray) -> FloatArray:
        h = math.exp(float(log_h[0]))
        return residuals(ThermalModel(h, h * steady_gain_k_per_v2, t_inf_c), data)

    r1 = optimize.least_squares(one, [math.log(0.6)], bounds=([math.log(1e-3)], [math.log(50)]))
    h = math.exp(float(r1.x[0]))
    one_node = ThermalModel(h, h * steady_gain_k_per_v2, t_inf_c)

    def two(log_p: np.ndarray) -> FloatArray:
        return residuals(_two_node(log_p, steady_gain_k_per_v2, t_inf_c), data)

    best = None
    for start in _STARTS:
        r2 = optimize.least_squares(two, np.log(start), bounds=(_LO, _HI), x_scale=1.0)
        if best is None or r2.cost < best.cost:
            best = r2
    assert best is not None
    two_node = _two_node(best.x, steady_gain_k_per_v2, t_inf_c)
    res1, res2 = one(r1.x), two(best.x)
    n = res1.size
    sse1, sse2 = float(res1 @ res1), float(res2 @ res2)
    choice, dbic = select_model(sse1, sse2, n)
    rms1, rms2 = math.sqrt(sse1 / n), math.sqrt(sse2 / n)
    verdict = _verdict(choice, one_node, two_node, rms1, rms2, dbic)
    return TwoNodeIdentification(choice, one_node, two_node, rms1, rms2, dbic, n,
                                 data.levels_deg, verdict)


def _verdict(choice: Choice, one_node: ThermalModel, two_node: TwoNodeThermal, rms1: float,
             rms2: float, dbic: float) -> Verdict:
    p_slow, p_fast = two_node.poles_per_s()
    fits = (f"equal-angle temperatures across the steps and the ramp agree to "
            f"{100 * rms1:.1f} % with one node (h {one_node.h_per_s:.3g} 1/s) and "
            f"{100 * rms2:.1f} % with tendon + sleeve (poles {p_slow:.3g} and {p_fast:.3g} 1/s); "
            f"ΔBIC {dbic:.0f} (two nodes need ≥ {BIC_THRESHOLD:g} and a one-node residual "
            f"over {NOISE_FACTOR:g} × the two-node one)")
    if choice == "two-node":
        return Verdict("good", f"two-node thermal model (lag {two_node.lag_s:.1f} s): {fits} — "
                       "the data show a second thermal store; use it for the observer, u_eq "
                       "and the HRNN's training temperatures (controller.thermal_sleeve)")
    return Verdict("good", f"one-node thermal model (eq 13): {fits} — the data do not support "
                   "a second node")
