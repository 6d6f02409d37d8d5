"""The twin: the plant model a lab has after commissioning, for tuning gains off the real plant.

Built only from identification data, never from the plant's own parameters:

- temperature: paper eq 13 ``Ṫ = −h (T − T∞) + γ V²`` with the *identified* h, γ and the
  room's T∞ (``smactl identify step``), integrated exactly for a constant V over a step; with an
  identified lag ``lag_s > 0`` the tendon sees the lumped temperature through a first-order
  lag ``τ Ṫw = T − Tw`` (a plant helper found the PTFE sleeve to be a lead–lag, so 0 is the
  default; the key is there for a lab that identifies one); or, with ``thermal.sleeve`` set,
  the identified two-node tendon + sleeve model (``controller.core.thermal.TwoNodeThermal``,
  ``controller.ident.two_node``), integrated exactly, the tendon being its first node;
- angle: the HRNN trained from logs (``smactl identify excite`` + ``smactl train``), run
  forward as the hysteresis model it is (paper eq 16–17): tendon temperature → activations →
  angle;
- the tracker: its measured noise (position RMS per axis, orientation RMS) and latency, applied
  by the lockstep runner's tracker (``controller.workflows.twin`` builds it from the ``tracker:``
  section).

File (YAML, validated; ``smactl twin`` writes one; every key optional except ``thermal``'s)::

    thermal: {h_per_s: 0.63, gamma_k_per_s_v2: 2.44, t_inf_c: 20.0, lag_s: 0.0,
              sleeve: null}   # or {h_ws_per_s, mu, h_sa_per_s, gamma_w_k_per_s_v2}: two nodes
    hrnn_model: hrnn-default.json      # relative to the twin file's folder
    tracker: {latency_s: 0.0, position_noise_m: 1.4e-3, orientation_noise_deg: 0.1, seed: 1}
    source: "free text: where the numbers came from"

:class:`TwinPlant` has the lockstep plant protocol (``step(volts, dt_s)``, ``temp_c``,
``angle_deg``; ``controller.runtime.lockstep.PlantLike``).
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass, field

import numpy as np

from smactl.controller.config.configfile import ConfigError, load
from smactl.controller.core import defaults, hrnn
from smactl.controller.core.thermal import TwoNodeThermal


def _f(default: float, unit: str, doc: str, **limits: float) -> float:
    return field(default=default, metadata={"unit": unit, "doc": doc, **limits})


@dataclass(frozen=True)
class TwinSleeve:
    """The identified two-node model's sleeve (``controller.core.thermal.TwoNodeThermal``)."""

    h_ws_per_s: float = _f(2.7, "1/s", "tendon-to-sleeve coupling h_ws", exclusive_min=0,
                           max=1000)
    mu: float = _f(12.0, "1", "sleeve-to-tendon heat capacity ratio μ", exclusive_min=0,
                   max=10000)
    h_sa_per_s: float = _f(0.35, "1/s", "sleeve-to-air loss h_sa", exclusive_min=0, max=1000)
    gamma_w_k_per_s_v2: float = _f(6.5, "K/(s V^2)", "the tendon's heating gain γ_w",
                                   exclusive_min=0, max=10000)


@dataclass(frozen=True)
class TwinThermal:
    h_per_s: float = _f(defaults.H_PER_S, "1/s", "identified heat loss h (eq 13)",
                        exclusive_min=0, max=100)
    gamma_k_per_s_v2: float = _f(defaults.GAMMA_K_PER_S_V2, "K/(s V^2)",
                                 "identified power coefficient γ (eq 13)", exclusive_min=0,
                                 max=1000)
    t_inf_c: float = _f(defaults.T_INF_C, "degC", "room temperature T∞", min=-40, max=80)
    lag_s: float = _f(0.0, "s", "identified first-order lag to the tendon (0: none)", min=0,
                      max=100)
    sleeve: TwinSleeve | None = field(
        default=None, metadata={"doc": "identified two-node sleeve (null: eq 13 + lag_s)"})

    def two_node(self) -> TwoNodeThermal | None:
        """The two-node model when ``sleeve`` is set."""
        sl = self.sleeve
        if sl is None:
            return None
        return TwoNodeThermal(sl.h_ws_per_s, sl.mu, sl.h_sa_per_s, sl.gamma_w_k_per_s_v2,
                              self.t_inf_c)


def twin_thermal(model: object) -> TwinThermal:
    """The twin's thermal section for an identified model: a ``ThermalModel`` (eq 13) or a
    ``TwoNodeThermal`` (its first-order summary in h, γ, and the sleeve)."""
    if isinstance(model, TwoNodeThermal):
        fo = model.first_order()
        return TwinThermal(fo.h_per_s, fo.gamma_k_per_s_v2, model.t_inf_c, 0.0,
                           TwinSleeve(model.h_ws_per_s, model.mu, model.h_sa_per_s,
                                      model.gamma_w_k_per_s_v2))
    h = float(model.h_per_s)  # type: ignore[attr-defined]
    return TwinThermal(h, float(model.gamma_k_per_s_v2),  # type: ignore[attr-defined]
                       float(model.t_inf_c))  # type: ignore[attr-defined]


@dataclass(frozen=True)
class TwinTracker:
    latency_s: float = _f(0.0, "s", "tracker latency (sample to readable)", min=0, max=1)
    position_noise_m: float = _f(1.4e-3, "m", "position noise RMS per axis", min=0, max=0.1)
    orientation_noise_deg: float = _f(0.1, "deg", "orientation noise RMS", min=0, max=10)
    rate_hz: float = _f(100.0, "Hz", "tracker sample rate", exclusive_min=0, max=1000)
    # Decision: the twin's noise has its own seed (1), not the scored plant's (config/sim.yaml:
    # 0): a lab's model knows the noise level, never the realisation.
    seed: int = field(default=1, metadata={"min": 0, "max": 2**63 - 1})


@dataclass(frozen=True)
class TwinConfig:
    thermal: TwinThermal = field(default_factory=TwinThermal)
    hrnn_model: str = field(default="hrnn-default.json",
                            metadata={"doc": "HRNN model file (relative to the twin file)"})
    tracker: TwinTracker = field(default_factory=TwinTracker)
    source: str = field(default="", metadata={"doc": "provenance (free text)"})


@dataclass(frozen=True)
class Twin:
    """A loaded twin: its config and its HRNN model."""

    config: TwinConfig
    model: hrnn.HrnnModel
    path: str = "<twin>"


def load_twin(path: str | pathlib.Path) -> Twin:
    """Load a twin file; a bad key or an unreadable model is a ``ConfigError`` naming the file
    and the key."""
    p = pathlib.Path(path)
    cfg = load(TwinConfig, p)
    if cfg.thermal.sleeve is not None and cfg.thermal.lag_s > 0:
        raise ConfigError(f"{p}: thermal.lag_s: must be 0 with thermal.sleeve (the two-node "
                          "model carries the lag)")
    mp = pathlib.Path(cfg.hrnn_model)
    if not mp.is_absolute():
        mp = p.parent / mp
    try:
        model = hrnn.load(mp)
    except hrnn.HrnnModelError as exc:
        raise ConfigError(f"{p}: hrnn_model: {exc}") from None
    return Twin(cfg, model, str(p))


def twin_yaml(cfg: TwinConfig) -> str:
    import yaml

    from smactl.controller.config.configfile import to_mapping

    return yaml.safe_dump(to_mapping(cfg), sort_keys=False)


@dataclass(frozen=True)
class AngleError:
    """An angle model that is not the controller's own HRNN, for tuning over an ensemble of
    twins (``controller.workflows.ensemble``): the plant's HRNN sees the tendon temperature
    shifted by ``temp_shift_k`` (transformation temperatures off), and its angle is scaled by
    ``scale`` about the cold angle and offset by ``offset_deg``. The identity by default."""

    scale: float = _f(1.0, "1", "angle scale about the cold angle", exclusive_min=0, max=10)
    offset_deg: float = _f(0.0, "deg", "angle offset", min=-90, max=90)
    temp_shift_k: float = _f(0.0, "K", "shift of the temperature the HRNN sees", min=-50,
                             max=50)

    @property
    def identity(self) -> bool:
        return self.scale == 1.0 and self.offset_deg == 0.0 and self.temp_shift_k == 0.0


class TwinPlant:
    """Eq 13 (+ optional lag), or the two-node model → HRNN forward model (eq 16–17), from a
    cold, straight start; ``angle_error`` (:class:`AngleError`) makes the angle model differ
    from the HRNN given."""

    def __init__(self, thermal: TwinThermal, model: hrnn.HrnnModel,
                 angle_error: AngleError | None = None) -> None:
        self.thermal = thermal
        self.model = model
        self.angle_error = angle_error if angle_error is not None and not \
            angle_error.identity else None
        self._two = thermal.two_node()
        self.reset()

    def _angle(self, temp_c: float) -> float:
        """The HRNN forward step on ``temp_c`` (with the angle error, if any)."""
        err = self.angle_error
        if err is None:
            self._f, angle = hrnn.step(self.model, self._f, temp_c)
            return angle
        self._f, angle = hrnn.step(self.model, self._f, temp_c + err.temp_shift_k)
        return self._cold_deg + err.scale * (angle - self._cold_deg) + err.offset_deg

    def reset(self) -> None:
        t_inf = self.thermal.t_inf_c
        self._sleeve_c = t_inf
        self._lumped_c = t_inf
        self._tendon_c = t_inf
        self._f = self.model.initial_state()
        self._cold_deg = 0.0
        if self.angle_error is not None:
            _, self._cold_deg = hrnn.step(self.model, self._f, t_inf)
        self._angle_deg = self._angle(t_inf)

    def step(self, volts: float, dt_s: float) -> float:
        """Advance ``dt_s`` at constant ``volts``; returns the angle (degrees)."""
        if not (math.isfinite(volts) and volts >= 0):
            raise ValueError(f"volts must be finite and >= 0, got {volts!r}")
        if dt_s <= 0:
            return self._angle_deg
        if self._two is not None:
            self._tendon_c, self._sleeve_c = self._two.step_exact(
                self._tendon_c, self._sleeve_c, volts, dt_s)
            self._angle_deg = self._angle(self._tendon_c)
            return self._angle_deg
        th = self.thermal
        t_ss = th.t_inf_c + th.gamma_k_per_s_v2 * volts * volts / th.h_per_s  # eq 13 at rest
        a = math.exp(-th.h_per_s * dt_s)
        prev = self._lumped_c
        self._lumped_c = t_ss + (prev - t_ss) * a  # eq 13, exact for constant V
        if th.lag_s > 0:
            # first-order lag driven by the (linearly interpolated) lumped temperature
            b = math.exp(-dt_s / th.lag_s)
            mid = 0.5 * (prev + self._lumped_c)
            self._tendon_c = mid + (self._tendon_c - mid) * b
        else:
            self._tendon_c = self._lumped_c
        self._angle_deg = self._angle(self._tendon_c)
        return self._angle_deg

    @property
    def temp_c(self) -> float:
        return self._tendon_c

    @property
    def angle_deg(self) -> float:
        return self._angle_deg

    @property
    def activations(self) -> np.ndarray:
        return self._f
