"""The controller section of a config: which controller, its gains and model, and a factory.

YAML (validated by controller.config.configfile; every key optional, defaults are the paper's):

    controller:
      kind: iismc            # iismc | pi
      v_max_volts: 4.0       # the controller's voltage ceiling
      hrnn_model: hrnn-default.json   # relative to the config file's folder
      observer_l: 2000.0     # eq 15's L, K/s per unit of normalised angle
      inverse_tol_norm: 1.0e-4
      thermal: {h_per_s: 0.637, gamma_k_per_s_v2: 2.47, t_inf_c: 20.0}
      smc: {k_switch: 24, phi: 40, lambda_p: 0, lambda_i: 3, anti_windup: true, tr_dot_tau_s: 0}
      pi: {kp: 4.5, ki: 10, anti_windup: true}
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field
from typing import Literal

from controller.config.configfile import ConfigError
from controller.core import defaults, hrnn
from controller.core.controllers import Controller, Iismc, Pi
from controller.core.pi import PiGains
from controller.core.smc import SmcGains
from controller.core.thermal import ThermalModel

CONFIG_DIR = pathlib.Path(__file__).resolve().parent.parent.parent / "config"
DEFAULT_MODEL = CONFIG_DIR / "hrnn-default.json"


@dataclass(frozen=True)
class ControllerConfig:
    kind: Literal["iismc", "pi"] = field(default="iismc", metadata={"doc": "controller"})
    v_max_volts: float = field(
        default=4.0, metadata={"exclusive_min": 0, "max": 24, "unit": "V", "doc": "voltage cap"}
    )
    hrnn_model: str = field(
        default=str(DEFAULT_MODEL), metadata={"doc": "HRNN model file (relative to the config)"}
    )
    observer_l: float = field(
        default=defaults.L_OBSERVER, metadata={"min": 0, "max": 1e6, "unit": "K/s per norm. angle"}
    )
    inverse_tol_norm: float = field(default=1e-4, metadata={"exclusive_min": 0, "max": 0.1})
    thermal: ThermalModel = field(default_factory=ThermalModel)
    smc: SmcGains = field(default_factory=SmcGains)
    pi: PiGains = field(default_factory=PiGains)


def resolve_model_path(cfg: ControllerConfig, config_dir: pathlib.Path | None) -> pathlib.Path:
    p = pathlib.Path(cfg.hrnn_model)
    if not p.is_absolute() and config_dir is not None:
        p = config_dir / p
    return p


def build_controller(
    cfg: ControllerConfig,
    config_dir: pathlib.Path | None = None,
    model: hrnn.HrnnModel | None = None,
    source: str = "<config>",
) -> Controller:
    """The configured controller. ``model`` overrides the model file (replay, tests)."""
    if cfg.kind == "pi":
        return Pi(cfg.pi, cfg.v_max_volts)
    if model is None:
        path = resolve_model_path(cfg, config_dir)
        try:
            model = hrnn.load(path)
        except hrnn.HrnnModelError as exc:
            raise ConfigError(f"{source}: controller.hrnn_model: {exc}") from None
    return Iismc(
        model,
        cfg.thermal,
        cfg.smc,
        cfg.observer_l,
        cfg.v_max_volts,
        cfg.inverse_tol_norm,
    )
