"""The simulated plant: lumped thermal model + HEM SMA tendon + beam.

States: tendon (wire) temperature ``T`` (°C), with ``thermal_model: sleeve`` also the PTFE tube's
temperature ``Ts`` (:mod:`sim.plant.thermal`), and the phase fractions of 288 HEM kernels (tensile
martensite ``x+``, and with ``phases: 3`` compressive martensite ``x−``). Input: tendon voltage
``V``. Output: bending angle ``θ`` (degrees).

One integration step of length ``dt`` (order fixed by the plant design):

1. Temperature, paper eq 13 ``Ṫ = −h (T − T∞) + γ V²`` (or the wire + sleeve pair), integrated
   exactly for constant V over the step (zero-order hold): ``x ← Ad x + bd V²`` with x the
   temperatures above T∞ (one node: ``Ad = e^{−h dt}``). The HEM tendon sees the wire's T.
2. Tendon stress from the previous homogenised fractions X± in closed form (load line eq 27
   eliminated against the SMA stress eq 29; a tendon cannot push, so σ ≥ 0).
3. Kernel transition rates (Boltzmann likelihoods, ``g(z) = sqrt(2/π)/erfcx(z)``) at the new
   temperature, then an implicit-Euler update of each kernel's fractions.
4. Optional latent heat: ``T += (Lh/c) ΔX`` (ΔX: change of martensite fraction; M→A cools).

The angle is ``θ = L σ / (a K)`` (eq 30 with ``K = EI/(a² Ac)``).

API: pure functions :func:`initial_state`, :func:`plant_step`, :func:`angle_deg`,
:func:`simulate` (fast open-loop batch), the stateful convenience class :class:`Plant` (with
seeded measurement noise), the PWM helpers :func:`volts_to_duty` / :func:`duty_to_volts`
(re-exported from ``controller.core.pwm``, the one definition the loop uses too) and
:func:`benchmark_plant`. Parameters: :mod:`sim.plant.params` (re-exported here).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.special import erfcx

from smactl.controller.core.pwm import duty_to_volts, volts_to_duty
from smactl.sim.plant.params import (
    DEFAULT_PLANT_CONFIG,
    NoiseParams,
    PlantParams,
    load_plant_params,
    parse_perturbation,
    perturb,
)
from smactl.sim.plant.thermal import discretise

__all__ = [
    "DEFAULT_PLANT_CONFIG",
    "NoiseParams",
    "Plant",
    "PlantParams",
    "PlantState",
    "angle_deg",
    "benchmark_plant",
    "duty_to_volts",
    "initial_state",
    "load_plant_params",
    "parse_perturbation",
    "perturb",
    "plant_step",
    "simulate",
    "stress_pa",
    "volts_to_duty",
]

K_B = 1.380649e-23  # Boltzmann constant, J/K (exact, SI 2019)
ZERO_C_K = 273.15
_G0 = math.sqrt(2.0 / math.pi)  # g(z) = sqrt(2/π) / erfcx(z)


@dataclass(frozen=True, eq=False)
class PlantState:
    """Plant state. ``x_minus`` is None for the 2-phase model. Arrays are read-only."""

    temp_c: float  # the wire's (tendon's) temperature
    x_plus: np.ndarray
    x_minus: np.ndarray | None
    time_s: float = 0.0
    sleeve_temp_c: float | None = None  # the PTFE tube's (sleeve model only; None: = T∞)


@dataclass(frozen=True, eq=False)
class _Model:
    """Constants derived once from PlantParams: the kernel grid and lumped coefficients."""

    weights: np.ndarray  # (N,) normalised, Σ w = 1
    sigma_i: np.ndarray  # (N,) interaction stress, Pa
    sigma_r: np.ndarray  # (N,) relative stress (loop half-width), Pa
    b: np.ndarray  # σ_R + σ_I
    c: np.ndarray  # σ_R − σ_I
    bc: np.ndarray  # (2, N) rows b, c
    sign: np.ndarray  # (2, N) rows −1, +1
    comp_inv_k: float  # 1/K, Pa⁻¹
    inv_ea: float
    inv_em: float
    c_delta_m: float  # Δ_M = c_delta_m · sqrt(T_K)
    c_delta_a: float
    rad_per_pa: float  # θ = rad_per_pa · σ


@functools.lru_cache(maxsize=32)
def _model(params: PlantParams) -> _Model:
    u_i = np.linspace(-params.sigma_i_span, params.sigma_i_span, params.n_sigma_i)
    u_r = np.linspace(-params.sigma_r_span, params.sigma_r_span, params.n_sigma_r)
    if params.n_sigma_i == 1:
        u_i = np.zeros(1)
    if params.n_sigma_r == 1:
        u_r = np.zeros(1)
    w = np.outer(np.exp(-0.5 * u_i**2), np.exp(-0.5 * u_r**2)).ravel()
    w /= w.sum()
    sigma_i = np.repeat(u_i * params.s_i_pa, len(u_r))
    sigma_r = np.tile(params.sigma_r_median_pa * np.exp(params.c_r * u_r), len(u_i))
    b, c = sigma_r + sigma_i, sigma_r - sigma_i
    n = len(w)
    for arr in (w, sigma_i, sigma_r, b, c):
        arr.setflags(write=False)
    k = params.k_beam_pa
    return _Model(
        weights=w,
        sigma_i=sigma_i,
        sigma_r=sigma_r,
        b=b,
        c=c,
        bc=np.vstack([b, c]),
        sign=np.vstack([-np.ones(n), np.ones(n)]),
        comp_inv_k=1.0 / k,
        inv_ea=1.0 / params.e_a_pa,
        inv_em=1.0 / params.e_m_pa,
        c_delta_m=math.sqrt(2.0 * K_B * params.e_m_pa / params.kernel_volume_m3),
        c_delta_a=math.sqrt(2.0 * K_B * params.e_a_pa / params.kernel_volume_m3),
        rad_per_pa=params.length_m / (params.offset_a_m * k),
    )


def n_kernels(params: PlantParams) -> int:
    return params.n_sigma_i * params.n_sigma_r


def initial_state(params: PlantParams) -> PlantState:
    """Cold, straight beam by default: T = T∞ (or initial_temp_c), x+ = initial_x_plus."""
    n = n_kernels(params)
    temp_c = params.t_inf_c if params.initial_temp_c is None else params.initial_temp_c
    x_plus = _frozen(np.full(n, params.initial_x_plus))
    x_minus = _frozen(np.zeros(n)) if params.phases == 3 else None
    assert x_plus is not None
    sleeve = float(temp_c) if params.thermal.n_nodes == 2 else None
    return PlantState(temp_c=float(temp_c), x_plus=x_plus, x_minus=x_minus, time_s=0.0,
                      sleeve_temp_c=sleeve)


def _stress(params: PlantParams, m: _Model, xp: float, xm: float) -> float:
    """Closed-form tendon stress (eqs 27 + 29), Pa, from homogenised fractions X+, X−."""
    compliance = (1.0 - xp - xm) * m.inv_ea + (xp + xm) * m.inv_em  # S(X)
    return max(0.0, (params.eps_p - params.eps_t * (xp - xm)) / (compliance + m.comp_inv_k))


def stress_pa(params: PlantParams, state: PlantState) -> float:
    """Tendon stress σ (Pa) in ``state``."""
    m = _model(params)
    xp = float(m.weights @ state.x_plus)
    xm = 0.0 if state.x_minus is None else float(m.weights @ state.x_minus)
    return _stress(params, m, xp, xm)


def angle_deg(params: PlantParams, state: PlantState) -> float:
    """True bending angle θ (degrees), eq 30: θ = a Ac L σ / EI = L σ / (a K)."""
    return math.degrees(_model(params).rad_per_pa * stress_pa(params, state))


def _frozen(x: np.ndarray | None) -> np.ndarray | None:
    if x is None:
        return None
    out = x.copy()
    out.setflags(write=False)
    return out


def _check_volts(volts: float) -> float:
    v = float(volts)
    if not math.isfinite(v):
        raise ValueError(f"plant input voltage must be finite, got {volts!r}")
    return v


class _Integrator:
    """The inner loop on raw arrays (mutable working copies), shared by every entry point."""

    def __init__(self, params: PlantParams, state: PlantState) -> None:
        self.p = params
        self.m = _model(params)
        self.temp_c = state.temp_c
        self.thermal = params.thermal
        self.sleeve_c = (
            (params.t_inf_c if state.sleeve_temp_c is None else state.sleeve_temp_c)
            if self.thermal.n_nodes == 2 else None
        )
        self.xp = np.array(state.x_plus, dtype=float)
        self.xm = None if state.x_minus is None else np.array(state.x_minus, dtype=float)
        self.time_s = state.time_s
        self.z = np.empty((2, len(self.xp)))
        self.tmp = np.empty(len(self.xp))
        self.invcol = np.empty((2, 1))
        self.Xp = float(self.m.weights @ self.xp)
        self.Xm = 0.0 if self.xm is None else float(self.m.weights @ self.xm)

    def state(self) -> PlantState:
        return PlantState(self.temp_c, _frozen(self.xp), _frozen(self.xm), self.time_s,
                          self.sleeve_c)

    def run(self, volts: float, n_sub: int, dt: float) -> None:
        """Hold ``volts`` for ``n_sub`` steps of ``dt`` seconds."""
        p, m = self.p, self.m
        ad, bd = discretise(self.thermal, dt)
        v2 = volts * volts
        t_inf = p.t_inf_c
        step = self._step2 if self.xm is None else self._step3
        two = self.sleeve_c is not None
        if two:
            a11, a12, a21, a22 = ad
            b1, b2 = bd[0] * v2, bd[1] * v2
            ts = self.sleeve_c - t_inf  # type: ignore[operator]
        else:
            th = self.thermal
            decay = ad[0]
            t_ss = t_inf + th.gamma_w_k_per_s_v2 * v2 / th.h_per_s
        for _ in range(n_sub):
            if two:  # wire + sleeve, exact under ZOH (thermal.py)
                tw = self.temp_c - t_inf
                tw, ts = a11 * tw + a12 * ts + b1, a21 * tw + a22 * ts + b2
                self.temp_c = tw + t_inf
            else:
                self.temp_c = t_ss + (self.temp_c - t_ss) * decay  # eq 13, exact under ZOH
            x_old = self.Xp + self.Xm
            sigma = _stress(p, m, self.Xp, self.Xm)
            step(sigma, dt)
            if p.latent_heat_k:
                self.temp_c += p.latent_heat_k * (self.Xp + self.Xm - x_old)
        if two:
            self.sleeve_c = ts + t_inf
        self.time_s += n_sub * dt

    def _step2(self, sigma: float, dt: float) -> None:
        p, m, z, tmp = self.p, self.m, self.z, self.tmp
        t_k = math.sqrt(self.temp_c + ZERO_C_K)
        d = sigma - p.c_t_pa_per_k * (self.temp_c - p.t_t_c)  # σ − σ_T(T)
        self.invcol[0, 0] = 1.0 / (m.c_delta_m * t_k)
        self.invcol[1, 0] = 1.0 / (m.c_delta_a * t_k)
        # z[0] = (σ_T − σ_R − σe)/Δ_M  (M+ → A),  z[1] = (σe − σ_T − σ_R)/Δ_A  (A → M+)
        np.multiply(m.sign, d, out=z)
        z -= m.bc
        z *= self.invcol
        erfcx(z, out=z)
        np.divide(_G0 * dt / p.tau_s, z, out=z)  # dt·p_{+A}, dt·p_{A+}
        # implicit Euler: x+ ← (x+ + dt p_{A+}) / (1 + dt (p_{+A} + p_{A+}))
        np.add(z[0], z[1], out=tmp)
        tmp += 1.0
        self.xp += z[1]
        self.xp /= tmp
        self.Xp = float(m.weights @ self.xp)

    def _step3(self, sigma: float, dt: float) -> None:
        p, m = self.p, self.m
        assert self.xm is not None
        t_k = math.sqrt(self.temp_c + ZERO_C_K)
        inv_dm, inv_da = 1.0 / (m.c_delta_m * t_k), 1.0 / (m.c_delta_a * t_k)
        sig_t = p.c_t_pa_per_k * (self.temp_c - p.t_t_c)
        d, e = sigma - sig_t, sigma + sig_t
        k = _G0 * dt / p.tau_s
        # M+ thresholds at σe = σ_T ± σ_R; M− mirrored at σe = −σ_T ∓ σ_R.
        r_pa = k / erfcx((-d - m.b) * inv_dm)  # M+ → A
        r_ap = k / erfcx((d - m.c) * inv_da)  # A → M+
        r_ma = k / erfcx((e - m.c) * inv_dm)  # M− → A
        r_am = k / erfcx((-e - m.b) * inv_da)  # A → M−
        # implicit Euler on ẋ± = −p_{±A} x± + p_{A±} (1 − x+ − x−): a 2×2 system per kernel
        a11, a12, r1 = 1.0 + r_pa + r_ap, r_ap, self.xp + r_ap
        a21, a22, r2 = r_am, 1.0 + r_ma + r_am, self.xm + r_am
        det = a11 * a22 - a12 * a21
        self.xp = (r1 * a22 - a12 * r2) / det
        self.xm = (a11 * r2 - a21 * r1) / det
        self.Xp = float(m.weights @ self.xp)
        self.Xm = float(m.weights @ self.xm)


def _substeps(params: PlantParams, dt_s: float) -> tuple[int, float]:
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be a positive finite number, got {dt_s!r}")
    n = max(1, math.ceil(dt_s / params.dt_s - 1e-9))
    return n, dt_s / n


def plant_step(params: PlantParams, state: PlantState, volts: float, dt_s: float) -> PlantState:
    """Pure step: hold ``volts`` for ``dt_s`` (sub-stepped at ≤ params.dt_s); new state.

    Heating depends on V² (eq 13), so the sign of ``volts`` does not matter; it must be finite.
    """
    n, h = _substeps(params, dt_s)
    integ = _Integrator(params, state)
    integ.run(_check_volts(volts), n, h)
    return integ.state()


def simulate(
    params: PlantParams,
    volts: np.ndarray,
    dt_s: float,
    state: PlantState | None = None,
) -> tuple[np.ndarray, np.ndarray, PlantState]:
    """Open-loop run with zero-order hold: ``volts[i]`` is held over ``[i dt, (i+1) dt)``.

    Returns ``(temp_c, angle_deg, final_state)``; ``temp_c[i]`` and ``angle_deg[i]`` are the true
    values at the end of sample i, i.e. at ``t = state.time_s + (i + 1) dt_s``.
    """
    v = np.asarray(volts, dtype=float).ravel()
    if not np.all(np.isfinite(v)):
        raise ValueError("simulate: volts must be finite")
    n, h = _substeps(params, dt_s)
    integ = _Integrator(params, initial_state(params) if state is None else state)
    m = integ.m
    temps = np.empty(len(v))
    angles = np.empty(len(v))
    for i, vi in enumerate(v.tolist()):
        integ.run(vi, n, h)
        temps[i] = integ.temp_c
        angles[i] = _stress(params, m, integ.Xp, integ.Xm)
    angles *= math.degrees(m.rad_per_pa)
    return temps, angles, integ.state()


class Plant:
    """Stateful plant for closed loops: ``step(volts, dt_s)`` then read or measure the angle.

    ``measure_angle_deg()`` is what a tracker would report: the true angle plus seeded Gaussian
    noise, with optional outliers, or None for a dropout (``params.noise``).
    """

    def __init__(self, params: PlantParams | None = None, seed: int | None = None) -> None:
        self.params = load_plant_params() if params is None else params
        self._seed = self.params.noise.seed if seed is None else seed
        self.reset()

    def reset(self, state: PlantState | None = None) -> None:
        """Back to the initial (or a given) state; the noise generator restarts from its seed."""
        self._integ = _Integrator(
            self.params, initial_state(self.params) if state is None else state
        )
        self._rng = np.random.default_rng(self._seed)

    def step(self, volts: float, dt_s: float) -> float:
        """Hold ``volts`` for ``dt_s`` seconds; return the new true angle (degrees)."""
        n, h = _substeps(self.params, dt_s)
        self._integ.run(_check_volts(volts), n, h)
        return self.angle_deg

    @property
    def state(self) -> PlantState:
        return self._integ.state()

    @property
    def time_s(self) -> float:
        return self._integ.time_s

    @property
    def temp_c(self) -> float:
        return self._integ.temp_c

    @property
    def sleeve_temp_c(self) -> float | None:
        """The PTFE tube's temperature (sleeve model), else None."""
        return self._integ.sleeve_c

    @property
    def x_martensite(self) -> float:
        """Homogenised martensite fraction X+ + X−."""
        return self._integ.Xp + self._integ.Xm

    @property
    def angle_deg(self) -> float:
        """True bending angle, degrees."""
        i = self._integ
        return math.degrees(i.m.rad_per_pa * _stress(self.params, i.m, i.Xp, i.Xm))

    true_angle_deg = angle_deg

    def measure_angle_deg(self) -> float | None:
        """Noisy measurement of the angle (degrees); None when the measurement drops out."""
        noise = self.params.noise
        # Draw a fixed number of variates per call so the stream stays aligned across settings.
        u_drop, u_out, n1, n2 = self._rng.random(), self._rng.random(), *self._rng.normal(size=2)
        if u_drop < noise.dropout_prob:
            return None
        value = self.angle_deg + noise.angle_sigma_deg * n1
        if u_out < noise.outlier_prob:
            value += noise.outlier_sigma_deg * n2
        return value


def benchmark_plant(
    seconds: float = 20.0, params: PlantParams | None = None, dt_s: float = 0.02
) -> float:
    """Run ``Plant.step`` at the 50 Hz controller period on a 3 V ± 0.5 V sine; × real time."""
    plant = Plant(params)
    n = max(1, round(seconds / dt_s))
    volts = 3.0 + 0.5 * np.sin(2 * np.pi * 0.05 * dt_s * np.arange(n))
    start = time.perf_counter()
    for v in volts.tolist():
        plant.step(v, dt_s)
        plant.measure_angle_deg()
    wall = time.perf_counter() - start
    return n * dt_s / wall
