"""The antagonistic plant: two HEM SMA tendons on opposite sides of one flexible beam.

Tendon A runs at the moment arm ``a_A`` on one side of the beam's neutral axis, tendon B at
``a_B`` on the other. A positive angle bends the beam towards A. Each tendon is a complete
single-tendon model (:mod:`sim.plant.hem`): its own thermal state (eq 13, or wire + PTFE sleeve,
:mod:`sim.plant.thermal`), its own HEM kernels and pre-strain; its own input voltage. They are
coupled only through the beam.

**Equations** (per tendon i ∈ {A, B}, side s_A = +1, s_B = −1; SI units; θ in radians)::

    ε_i   = εP_i − s_i a_i θ / L                       strain: bending towards A shortens A
                                                       and stretches B by the same arc a θ / L
    S_i   = (1 − X_i)/E_A + X_i/E_M,   X_i = X+_i + X−_i             compliance (as eq 29)
    σ_i   = max(0, (ε_i − εT (X+_i − X−_i)) / S_i)                  stress; a tendon cannot push
    EI θ / L = a_A Ac_A σ_A − a_B Ac_B σ_B                          moment balance on the beam

With one tendon this is the single plant's closed form (eq 27 eliminated against eq 29, then
eq 30); the second tendon's moment subtracts. With the fractions of the previous step held,
each stress is a clamped linear function of θ, ``σ_i(θ) = max(0, c_i − s_i k_i θ)`` with
``c_i = (εP_i − εT ΔX_i)/S_i`` and ``k_i = a_i / (L S_i)``, so the residual

    f(θ) = EI θ / L − Σ_i s_i a_i Ac_i σ_i(θ)

is continuous, piecewise linear with one kink per tendon (where it goes slack), and strictly
increasing (slope ≥ EI/L > 0: A's moment falls and B's rises as θ grows). The equilibrium is its
unique root, found exactly and without iteration (:func:`equilibrium_rad`): evaluate f at the
two kinks, take the segment where it changes sign, and solve that segment's linear equation.
Both cold and slack (σ = 0) gives θ = 0; a cold, fully martensitic antagonist stretched past its
natural length is an elastic spring of modulus E_M, which is what pulls the beam back.

**Step** (order as in the single plant): temperatures of both tendons (exact under zero-order
hold), the angle and both stresses from the previous fractions (the root above), each tendon's
kernel update at its own stress and new temperature (hem's own implicit-Euler code), latent heat
per tendon if on.

API: :func:`initial_state`, :func:`pair_step` (pure), :func:`simulate_pair` (open-loop batch),
:class:`PairPlant` (stateful, seeded measurement noise as :class:`hem.Plant`),
:func:`equilibrium_rad` and :func:`angle_bound_deg`. Parameters: :mod:`sim.plant.pair_params`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from smactl.sim.plant import hem
from smactl.sim.plant.hem import PlantState
from smactl.sim.plant.pair_params import (
    DEFAULT_PAIR_CONFIG,
    PairParams,
    check_pair_params,
    load_pair_params,
)
from smactl.sim.plant.params import PlantParams
from smactl.sim.plant.thermal import discretise

__all__ = [
    "DEFAULT_PAIR_CONFIG",
    "PairParams",
    "PairPlant",
    "PairState",
    "angle_bound_deg",
    "angle_deg",
    "equilibrium_rad",
    "initial_state",
    "load_pair_params",
    "pair_step",
    "simulate_pair",
]

SIDES = (1.0, -1.0)  # tendon A on the positive side, B on the negative


@dataclass(frozen=True, eq=False)
class PairState:
    """Both tendons' states (each a :class:`hem.PlantState`, same ``time_s``)."""

    tendon_a: PlantState
    tendon_b: PlantState

    @property
    def time_s(self) -> float:
        return self.tendon_a.time_s

    @property
    def tendons(self) -> tuple[PlantState, PlantState]:
        return self.tendon_a, self.tendon_b


def initial_state(params: PairParams) -> PairState:
    """Each tendon's own initial state (by default cold and fully martensitic: straight)."""
    return PairState(hem.initial_state(params.tendon_a), hem.initial_state(params.tendon_b))


@dataclass(frozen=True)
class Term:
    """One tendon's stress as a function of the angle: σ(θ) = max(0, c − side·k·θ)."""

    side: float  # +1 (A) or −1 (B)
    arm_area_m3: float  # a · Ac
    c_pa: float  # stress at θ = 0 before the slack clamp
    k_pa_per_rad: float  # > 0

    def stress_pa(self, theta_rad: float) -> float:
        return max(0.0, self.c_pa - self.side * self.k_pa_per_rad * theta_rad)


def term(params: PlantParams, side: float, xp: float, xm: float) -> Term:
    """The tendon's :class:`Term` for homogenised fractions X+ = ``xp``, X− = ``xm``."""
    x = xp + xm
    compliance = (1.0 - x) / params.e_a_pa + x / params.e_m_pa
    return Term(
        side=side,
        arm_area_m3=params.offset_a_m * params.area_m2,
        c_pa=(params.eps_p - params.eps_t * (xp - xm)) / compliance,
        k_pa_per_rad=params.offset_a_m / (params.length_m * compliance),
    )


def residual(terms: Sequence[Term], ei_over_l: float, theta_rad: float) -> float:
    """f(θ) = EI θ / L − Σ side · a Ac σ(θ), N m (strictly increasing in θ)."""
    return ei_over_l * theta_rad - sum(t.side * t.arm_area_m3 * t.stress_pa(theta_rad)
                                       for t in terms)


def equilibrium_rad(terms: Sequence[Term], ei_over_l: float) -> float:
    """The unique root of :func:`residual` (module docstring), exact: no iteration.

    The kinks θ_i = side_i c_i / k_i split the line into segments on each of which the set of
    taut tendons is fixed and f is linear; the root lies in the first segment whose right end
    has f ≥ 0, and there θ = Σ_taut side a Ac c / (EI/L + Σ_taut a Ac k).
    """
    kinks = sorted(t.side * t.c_pa / t.k_pa_per_rad for t in terms)
    lo, hi = -math.inf, math.inf
    for b in kinks:
        if residual(terms, ei_over_l, b) >= 0.0:
            hi = b
            break
        lo = b
    if math.isinf(lo) and math.isinf(hi):
        probe = 0.0
    elif math.isinf(lo):
        probe = hi - 1.0
    elif math.isinf(hi):
        probe = lo + 1.0
    else:
        probe = 0.5 * (lo + hi)
    num, den = 0.0, ei_over_l
    for t in terms:
        if t.c_pa - t.side * t.k_pa_per_rad * probe > 0.0:  # taut inside this segment
            num += t.side * t.arm_area_m3 * t.c_pa
            den += t.arm_area_m3 * t.k_pa_per_rad
    theta = num / den
    # exact up to rounding; clamp into the segment so a rounding step cannot leave it
    return min(max(theta, lo), hi)


def _terms(params: PairParams, fractions: Sequence[tuple[float, float]]) -> list[Term]:
    return [term(p, s, xp, xm) for p, s, (xp, xm) in zip(params.tendons, SIDES, fractions,
                                                        strict=True)]


def _solve(params: PairParams, fractions: Sequence[tuple[float, float]]
           ) -> tuple[float, tuple[float, float]]:
    """(θ rad, (σ_A, σ_B) Pa) for the homogenised fractions ((X+_A, X−_A), (X+_B, X−_B))."""
    terms = _terms(params, fractions)
    theta = equilibrium_rad(terms, params.ei_nm2 / params.length_m)
    return theta, (terms[0].stress_pa(theta), terms[1].stress_pa(theta))


def _fractions(params: PlantParams, state: PlantState) -> tuple[float, float]:
    w = hem._model(params).weights
    xm = 0.0 if state.x_minus is None else float(w @ state.x_minus)
    return float(w @ state.x_plus), xm


def angle_deg(params: PairParams, state: PairState) -> float:
    """True bending angle (degrees; positive towards tendon A) in ``state``."""
    fr = [_fractions(p, s) for p, s in zip(params.tendons, state.tendons, strict=True)]
    return math.degrees(_solve(params, fr)[0])


def stresses_pa(params: PairParams, state: PairState) -> tuple[float, float]:
    """(σ_A, σ_B), Pa, in ``state``."""
    fr = [_fractions(p, s) for p, s in zip(params.tendons, state.tendons, strict=True)]
    return _solve(params, fr)[1]


def angle_bound_deg(params: PairParams) -> tuple[float, float]:
    """(lowest, highest) angle, degrees, that any state can reach: a loose physical envelope.

    Per side, the equilibrium of that tendon alone with the largest stress any fractions give
    at θ = 0, ``max(εP E_A, (εP + εT) E_M)``, falling with θ at the softest rate (all
    martensite, ``k = a E_M / L``); the opposing tendon can only hold the beam back.
    """
    ei_over_l = params.ei_nm2 / params.length_m
    out = []
    for i, side in enumerate(SIDES):
        p = params.tendons[i]
        c_max = max(p.eps_p * p.e_a_pa, (p.eps_p + p.eps_t) * p.e_m_pa)
        k_min = p.offset_a_m / (p.length_m / p.e_m_pa)
        t = Term(side, p.offset_a_m * p.area_m2, c_max, k_min)
        out.append(math.degrees(equilibrium_rad([t], ei_over_l)))
    return out[1], out[0]


class _Tendon:
    """One tendon's integrator (hem's), driven by the pair: heat, then kernels at a given σ."""

    def __init__(self, params: PlantParams, state: PlantState) -> None:
        self.p = params
        self.integ = hem._Integrator(params, state)

    def begin(self, volts: float, dt: float) -> None:
        ad, bd = discretise(self.p.thermal, dt)
        v2 = volts * volts
        self.ad = ad
        self.bd = tuple(b * v2 for b in bd)
        self.dt = dt
        self.kernels = self.integ._step2 if self.integ.xm is None else self.integ._step3

    def heat(self) -> None:
        """One thermal sub-step, exact under zero-order hold (thermal.discretise)."""
        i, t_inf = self.integ, self.p.t_inf_c
        if i.sleeve_c is None:
            i.temp_c = t_inf + self.ad[0] * (i.temp_c - t_inf) + self.bd[0]
        else:
            a11, a12, a21, a22 = self.ad
            tw, ts = i.temp_c - t_inf, i.sleeve_c - t_inf
            i.temp_c = t_inf + a11 * tw + a12 * ts + self.bd[0]
            i.sleeve_c = t_inf + a21 * tw + a22 * ts + self.bd[1]

    def transform(self, sigma_pa: float) -> None:
        """The kernels' update at stress σ (and the latent heat, if on)."""
        i = self.integ
        x_old = i.Xp + i.Xm
        self.kernels(sigma_pa, self.dt)
        if self.p.latent_heat_k:
            i.temp_c += self.p.latent_heat_k * (i.Xp + i.Xm - x_old)

    @property
    def fractions(self) -> tuple[float, float]:
        return self.integ.Xp, self.integ.Xm


class _PairIntegrator:
    def __init__(self, params: PairParams, state: PairState) -> None:
        self.params = params
        self.tendons = [_Tendon(p, s) for p, s in zip(params.tendons, state.tendons,
                                                      strict=True)]
        self.time_s = state.time_s
        self.ei_over_l = params.ei_nm2 / params.length_m

    def state(self) -> PairState:
        a, b = (t.integ for t in self.tendons)
        a.time_s = b.time_s = self.time_s
        return PairState(a.state(), b.state())

    def solve(self) -> tuple[float, tuple[float, float]]:
        return _solve(self.params, [t.fractions for t in self.tendons])

    def run(self, volts_a: float, volts_b: float, n_sub: int, dt: float) -> None:
        ta, tb = self.tendons
        ta.begin(volts_a, dt)
        tb.begin(volts_b, dt)
        for _ in range(n_sub):
            ta.heat()
            tb.heat()
            _, (sig_a, sig_b) = self.solve()  # from the previous fractions
            ta.transform(sig_a)
            tb.transform(sig_b)
        self.time_s += n_sub * dt


def _substeps(params: PairParams, dt_s: float) -> tuple[int, float]:
    return hem._substeps(params.tendon_a, dt_s)  # dt_s is shared (checked)


def pair_step(params: PairParams, state: PairState, volts_a: float, volts_b: float,
              dt_s: float) -> PairState:
    """Pure step: hold (``volts_a``, ``volts_b``) for ``dt_s``; the new state."""
    n, h = _substeps(params, dt_s)
    integ = _PairIntegrator(params, state)
    integ.run(hem._check_volts(volts_a), hem._check_volts(volts_b), n, h)
    return integ.state()


def simulate_pair(
    params: PairParams,
    volts_a: np.ndarray,
    volts_b: np.ndarray,
    dt_s: float,
    state: PairState | None = None,
) -> tuple[np.ndarray, np.ndarray, PairState]:
    """Open-loop run under zero-order hold, as :func:`hem.simulate` for two inputs.

    Returns ``(temp_c, angle_deg, final_state)``: ``temp_c`` of shape (n, 2) (columns A, B) and
    ``angle_deg`` of shape (n,), the true values at the end of each sample.
    """
    va = np.asarray(volts_a, dtype=float).ravel()
    vb = np.asarray(volts_b, dtype=float).ravel()
    if va.shape != vb.shape:
        raise ValueError(f"simulate_pair: volts_a and volts_b differ in length: "
                         f"{va.size} != {vb.size}")
    if not (np.all(np.isfinite(va)) and np.all(np.isfinite(vb))):
        raise ValueError("simulate_pair: volts must be finite")
    n, h = _substeps(params, dt_s)
    integ = _PairIntegrator(params, initial_state(params) if state is None else state)
    temps = np.empty((va.size, 2))
    angles = np.empty(va.size)
    ta, tb = integ.tendons
    for k, (a, b) in enumerate(zip(va.tolist(), vb.tolist(), strict=True)):
        integ.run(a, b, n, h)
        temps[k] = ta.integ.temp_c, tb.integ.temp_c
        angles[k] = integ.solve()[0]
    return temps, np.degrees(angles), integ.state()


class PairPlant:
    """Stateful pair for closed loops: ``step(volts_a, volts_b, dt_s)`` then read the angle.

    Per-tendon readings are tuples (A, B). ``measure_angle_deg()`` is the tracker's view, with
    the same seeded noise, outliers and dropouts as :meth:`hem.Plant.measure_angle_deg`.
    """

    def __init__(self, params: PairParams | None = None, seed: int | None = None) -> None:
        self.params = load_pair_params() if params is None else params
        check_pair_params(self.params)
        self._seed = self.params.noise.seed if seed is None else seed
        self.reset()

    def reset(self, state: PairState | None = None) -> None:
        """Back to the initial (or a given) state; the noise generator restarts from its seed."""
        self._integ = _PairIntegrator(
            self.params, initial_state(self.params) if state is None else state
        )
        self._rng = np.random.default_rng(self._seed)

    def step(self, volts_a: float, volts_b: float, dt_s: float) -> float:
        """Hold the two voltages for ``dt_s`` seconds; return the new true angle (degrees)."""
        n, h = _substeps(self.params, dt_s)
        self._integ.run(hem._check_volts(volts_a), hem._check_volts(volts_b), n, h)
        return self.angle_deg

    @property
    def state(self) -> PairState:
        return self._integ.state()

    @property
    def time_s(self) -> float:
        return self._integ.time_s

    @property
    def temp_c(self) -> tuple[float, float]:
        """The wires' temperatures (A, B), °C."""
        a, b = self._integ.tendons
        return a.integ.temp_c, b.integ.temp_c

    @property
    def sleeve_temp_c(self) -> tuple[float | None, float | None]:
        """The PTFE tubes' temperatures (A, B) with the sleeve model, else None."""
        a, b = self._integ.tendons
        return a.integ.sleeve_c, b.integ.sleeve_c

    @property
    def x_martensite(self) -> tuple[float, float]:
        """Homogenised martensite fractions X+ + X− (A, B)."""
        a, b = self._integ.tendons
        return sum(a.fractions), sum(b.fractions)

    @property
    def stress_pa(self) -> tuple[float, float]:
        """Tendon stresses (A, B), Pa."""
        return self._integ.solve()[1]

    @property
    def angle_deg(self) -> float:
        """True bending angle, degrees (positive towards tendon A)."""
        return math.degrees(self._integ.solve()[0])

    true_angle_deg = angle_deg

    def measure_angle_deg(self) -> float | None:
        """Noisy measurement of the angle (degrees); None when the measurement drops out."""
        noise = self.params.noise
        u_drop, u_out, n1, n2 = self._rng.random(), self._rng.random(), *self._rng.normal(size=2)
        if u_drop < noise.dropout_prob:
            return None
        value = self.angle_deg + noise.angle_sigma_deg * n1
        if u_out < noise.outlier_prob:
            value += noise.outlier_sigma_deg * n2
        return value
