"""Parameters of the simulated plant, loaded from ``config/plant.yaml``.

Every default here is the "paper operating point" of the plant design; the shipped YAML repeats
them so a person can see and change them. Perturbations for robustness studies (scale h, γ; shift
T∞ and the loop centre T_T) are :func:`perturb` and :func:`parse_perturbation`.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from dataclasses import dataclass, field
from typing import Literal

from smactl.controller.config import shipped
from smactl.controller.config.configfile import ConfigError, load
from smactl.controller.core import defaults
from smactl.sim.plant import thermal
from smactl.sim.plant.thermal import SleeveGeometry, ThermalModel, ThermalModelName, WireName

DEFAULT_PLANT_CONFIG = shipped.data_file("plant.yaml")  # package smactl_data (= config/)


def _f(default: float, unit: str, doc: str, **limits: float) -> float:
    return field(default=default, metadata={"unit": unit, "doc": doc, **limits})


@dataclass(frozen=True)
class NoiseParams:
    """Measurement noise on the bending angle (the tracker's view), all seeded."""

    seed: int = field(default=0, metadata={"min": 0, "max": 2**63 - 1,
                                           "doc": "numpy Generator seed"})
    angle_sigma_deg: float = _f(0.05, "deg", "Gaussian noise std on measured angle", min=0,
                                max=90)
    dropout_prob: float = _f(0.0, "1", "probability a measurement is missing", min=0, max=1)
    outlier_prob: float = _f(0.0, "1", "probability of an outlier", min=0, max=1)
    outlier_sigma_deg: float = _f(5.0, "deg", "std of an outlier's extra error", min=0, max=360)


@dataclass(frozen=True)
class SleeveParams:
    """The PTFE tube around the tendon (paper section 2.9); used with ``thermal_model: sleeve``.

    The paper does not give the tube's size; the defaults are a typical small-bore PTFE tube
    that takes a 0.127 mm wire (0.3 mm bore, 0.76 mm outside).
    """

    tube_id_m: float = _f(0.30e-3, "m", "tube inner diameter (> the wire's)", exclusive_min=0,
                          max=0.01)
    tube_od_m: float = _f(0.76e-3, "m", "tube outer diameter (> tube_id_m)", exclusive_min=0,
                          max=0.02)
    lag_scale: float = _f(
        1.0, "1", "multiplies the tube's heat capacity (0: massless = single node)", min=0, max=20
    )
    outer_film_w_per_m2_k: float | None = field(
        default=None,
        metadata={"unit": "W/(m^2 K)", "exclusive_min": 0, "max": 1e5,
                  "doc": "null: outer loss calibrated so identification gives h; a number: "
                         "physical outer film coefficient (still air ≈ 30–45)"},
    )

    @property
    def geometry(self) -> SleeveGeometry:
        return SleeveGeometry(self.tube_id_m, self.tube_od_m, self.lag_scale,
                              self.outer_film_w_per_m2_k)


@dataclass(frozen=True)
class PlantParams:
    """All parameters of the HEM tendon + beam + thermal plant (SI units unless named)."""

    # Thermal, paper eq 13: dT/dt = -h (T - T_inf) + gamma V^2 (+ latent heat). With the sleeve
    # model, h and γ are what a first-order identification of the plant returns (thermal.py).
    thermal_model: ThermalModelName = field(
        default="single", metadata={"doc": "single: eq 13; sleeve: wire + PTFE tube (2 nodes)"}
    )
    wire: WireName = field(
        default="0.127mm",
        metadata={"doc": "Flexinol size; thicker wires are slower (h, γ for 0.127 mm scaled)"},
    )
    h_per_s: float = _f(0.637, "1/s", "identified heat-loss coefficient h (eq 13)",
                        exclusive_min=0, max=1e3)
    gamma_k_per_s_v2: float = _f(2.47, "K/(s V^2)", "identified power coefficient γ (eq 13)",
                                 min=0, max=1e4)
    sleeve: SleeveParams = field(default_factory=SleeveParams)
    t_inf_c: float = _f(defaults.T_INF_C, "degC", "ambient temperature T∞", min=-50, max=100)
    latent_heat_k: float = _f(
        0.0, "K", "Lh/c: temperature drop per full M+→A transformation (0 = off, ≈29)", min=0,
        max=500,
    )
    # Tendon material (HEM kernels).
    e_a_pa: float = _f(60e9, "Pa", "austenite modulus E_A", exclusive_min=0, max=1e12)
    e_m_pa: float = _f(30e9, "Pa", "martensite modulus E_M", exclusive_min=0, max=1e12)
    eps_t: float = _f(0.04, "1", "transformation strain εT", min=0, max=0.2)
    eps_p: float = _f(0.04, "1", "pre-strain εP (Table 1)", min=0, max=0.2)
    c_t_pa_per_k: float = _f(7e6, "Pa/K", "Clausius–Clapeyron slope C_T", exclusive_min=0,
                             max=1e9)
    t_t_c: float = _f(50.0, "degC", "loop centre T_T at zero stress", min=-50, max=200)
    sigma_r_median_pa: float = _f(45e6, "Pa", "median loop half-width σ̄_R", exclusive_min=0,
                                  max=1e10)
    c_r: float = _f(0.2, "1", "log-normal shape of σ_R", min=0, max=5)
    s_i_pa: float = _f(15e6, "Pa", "std of interaction stress σ_I", min=0, max=1e10)
    kernel_volume_m3: float = _f(5e-23, "m^3", "kernel volume Vol", exclusive_min=0, max=1e-18)
    tau_s: float = _f(0.02, "s", "relaxation time τ", exclusive_min=0, max=100)
    phases: Literal[2, 3] = field(
        default=2, metadata={"doc": "2: M+/A kernels (default); 3: M+/A/M- kernels"}
    )
    # Homogenisation grid: σ_I points over ±span_i·s_I; σ_R = σ̄_R e^(c_R u), |u| ≤ span_r.
    # Grid sizes are capped: the plant's cost grows with n_sigma_i * n_sigma_r (288 kernels by
    # default; at the caps 16 times more, beyond them `smactl sim` falls behind real time).
    n_sigma_i: int = field(default=24, metadata={"min": 1, "max": 96, "doc": "σ_I grid points"})
    sigma_i_span: float = _f(3.5, "std", "σ_I grid half-width in units of s_I", exclusive_min=0,
                             max=10)
    n_sigma_r: int = field(default=12, metadata={"min": 1, "max": 48, "doc": "σ_R grid points"})
    sigma_r_span: float = _f(3.0, "std", "σ_R grid half-width in units of c_R", exclusive_min=0,
                             max=10)
    # Beam (Table 1).
    ei_nm2: float = _f(1.30e-4, "N m^2", "beam bending stiffness EI", exclusive_min=0, max=1e3)
    tendon_radius_m: float = _f(0.0635e-3, "m", "tendon radius r", exclusive_min=0, max=0.01)
    offset_a_m: float = _f(1.0e-3, "m", "tendon offset a from the neutral axis", exclusive_min=0,
                           max=0.1)
    length_m: float = _f(88.0e-3, "m", "active length L", exclusive_min=0, max=10)
    # Integration and supply.
    dt_s: float = _f(0.005, "s", "internal integration step", min=1e-4, max=0.1)
    supply_volts: float = _f(5.0, "V", "bench supply voltage Vs switched by PWM", exclusive_min=0,
                             max=48)
    # Initial state.
    initial_temp_c: float | None = field(
        default=None,
        metadata={"min": -50, "max": 300, "unit": "degC", "doc": "initial temperature (null: T∞)"},
    )
    initial_x_plus: float = _f(1.0, "1", "initial tensile-martensite fraction", min=0, max=1)
    noise: NoiseParams = field(default_factory=NoiseParams)

    @property
    def thermal(self) -> ThermalModel:
        """The thermal model these parameters select (calibrated, cached; :mod:`thermal`)."""
        return thermal.build(
            self.thermal_model, self.wire, self.h_per_s, self.gamma_k_per_s_v2,
            self.sleeve.geometry,
        )

    @property
    def h_apparent_per_s(self) -> float:
        """The h a first-order identification of this plant gives (wire scaling included)."""
        return self.thermal.h_per_s

    @property
    def gamma_apparent_k_per_s_v2(self) -> float:
        """The γ a first-order identification of this plant gives (wire scaling included)."""
        return self.thermal.gamma_k_per_s_v2

    @property
    def area_m2(self) -> float:
        """Tendon cross-section Ac = π r²."""
        return math.pi * self.tendon_radius_m**2

    @property
    def k_beam_pa(self) -> float:
        """Beam stiffness seen by the tendon, K = EI / (a² Ac) (eq 27)."""
        return self.ei_nm2 / (self.offset_a_m**2 * self.area_m2)


def load_plant_params(path: str | pathlib.Path | None = None) -> PlantParams:
    """Load plant parameters from YAML (default: the shipped ``config/plant.yaml``).

    Every key must be present (a missing one is an error naming it): a plant file states its
    whole operating point, and the dataclass defaults only serve code and tests. Checks across
    keys (the tube must fit the wire; the sleeve must be calibratable) name the file and key too.
    """
    src = DEFAULT_PLANT_CONFIG if path is None else path
    params = load(PlantParams, src, require_all=True)
    check_plant_params(params, str(src))
    return params


def check_plant_params(params: PlantParams, source: str = "<plant parameters>") -> None:
    """Cross-key checks; a :class:`ConfigError` names ``source`` and the offending key."""
    if params.thermal_model != "sleeve":
        return
    sl = params.sleeve
    wire_d = thermal.WIRES[thermal.REFERENCE_WIRE].diameter_m
    if sl.tube_id_m <= wire_d:
        raise ConfigError(
            f"{source}: sleeve.tube_id_m: must exceed the 0.127 mm wire's diameter "
            f"({wire_d:g} m), got {sl.tube_id_m:g}"
        )
    if sl.tube_od_m <= sl.tube_id_m:
        raise ConfigError(
            f"{source}: sleeve.tube_od_m: must exceed sleeve.tube_id_m ({sl.tube_id_m:g} m), "
            f"got {sl.tube_od_m:g}"
        )
    try:
        _ = params.thermal
    except thermal.CalibrationError as exc:
        raise ConfigError(f"{source}: sleeve: {exc}") from None


def perturb(
    params: PlantParams,
    h_scale: float = 1.0,
    gamma_scale: float = 1.0,
    t_inf_shift_c: float = 0.0,
    t_t_shift_c: float = 0.0,
) -> PlantParams:
    """A copy of ``params`` with h and γ scaled and T∞, T_T shifted (robustness studies)."""
    if h_scale <= 0 or gamma_scale < 0:
        raise ValueError(f"h_scale must be > 0 and gamma_scale >= 0: {h_scale}, {gamma_scale}")
    return dataclasses.replace(
        params,
        h_per_s=params.h_per_s * h_scale,
        gamma_k_per_s_v2=params.gamma_k_per_s_v2 * gamma_scale,
        t_inf_c=params.t_inf_c + t_inf_shift_c,
        t_t_c=params.t_t_c + t_t_shift_c,
    )


_PERTURB_NAMES = {
    "h": "h_scale",
    "gamma": "gamma_scale",
    "t_inf": "t_inf_shift_c",
    "t_t": "t_t_shift_c",
}


def parse_perturbation(text: str) -> dict[str, float]:
    """Parse ``"h=0.8,gamma=1.2,t_inf=+2,t_t=-3"`` into keyword arguments of :func:`perturb`.

    h and gamma are scale factors, t_inf and t_t shifts in °C. An empty string means no change.
    """
    out: dict[str, float] = {}
    for raw in text.split(","):
        item = raw.strip()
        if not item:
            continue
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise ConfigError(f"perturbation {item!r}: expected name=value")
        if name not in _PERTURB_NAMES:
            known = ", ".join(_PERTURB_NAMES)
            raise ConfigError(f"perturbation {item!r}: unknown name {name!r} (known: {known})")
        try:
            number = float(value)
        except ValueError:
            raise ConfigError(f"perturbation {item!r}: {value.strip()!r} is not a number") from None
        if not math.isfinite(number):
            raise ConfigError(f"perturbation {item!r}: value must be finite")
        out[_PERTURB_NAMES[name]] = number
    return out
