"""The controller section of a config: which controller, its gains and model, and a factory.

YAML (validated by controller.config.configfile; every key optional, defaults are the paper's):

    controller:
      kind: iismc            # a kind of controller.core.registry: iismc | pi | constant
      v_max_volts: 4.0       # the controller's voltage ceiling
      hrnn_model: hrnn-default.json   # relative to the config file's folder
      observer_l: 2000.0     # eq 15's L, K/s per unit of normalised angle
      inverse_tol_norm: 1.0e-4
      thermal: {h_per_s: 0.637, gamma_k_per_s_v2: 2.47, t_inf_c: 20.0}
      thermal_sleeve: null   # or the two-node tendon + sleeve model (controller.core.thermal.
                             # TwoNodeThermal): {h_ws_per_s: 2.7, mu: 12, h_sa_per_s: 0.35,
                             # gamma_w_k_per_s_v2: 6.5, t_inf_c: 20.0}; the IISMC's observer,
                             # u_eq and Tr limits then use it (null: the single node, eq 13)
      smc: {k_switch: 24, phi: 40, lambda_p: 0, lambda_i: 3, anti_windup: true, tr_dot_tau_s: 0}
      iismc: {ref_ki_per_s: 0, estimate_thermal: false, soft_start_deg_per_s: 0}  # beyond the
                             # paper, all off by default (controller.core.iismc_options)
      pi: {kp: 4.5, ki: 10, anti_windup: true}
      constant: {volts: 0.0}

The IISMC's settings are the top-level keys above (the established format); every other
registered controller's settings are the section its registry entry names. ``ControllerConfig``
is therefore assembled from the registry (``dataclasses.make_dataclass``): a new controller's
section appears here without an edit to this file.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Mapping
from dataclasses import field
from typing import Any, Literal

from smactl.controller.config import configfile, shipped
from smactl.controller.config.configfile import ConfigError
from smactl.controller.core import defaults, hrnn, registry
from smactl.controller.core.controllers import Controller
from smactl.controller.core.smc import SmcGains
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal

CONFIG_DIR = shipped.data_dir()  # the shipped defaults (package smactl_data = config/)
DEFAULT_MODEL = CONFIG_DIR / "hrnn-default.json"

_KINDS = registry.configurable_kinds()

_COMMON: list[tuple[str, Any, Any]] = [
    ("kind", Literal[_KINDS], field(  # type: ignore[valid-type]
        default="iismc", metadata={"doc": "controller (smactl.controller.core.registry)"})),
    ("v_max_volts", float, field(
        default=4.0, metadata={"exclusive_min": 0, "max": 24, "unit": "V", "doc": "voltage cap"})),
    ("hrnn_model", str, field(
        default=str(DEFAULT_MODEL), metadata={"doc": "HRNN model file (relative to the config)"})),
    ("observer_l", float, field(
        default=defaults.L_OBSERVER, metadata={"min": 0, "max": 1e6,
                                                     "unit": "K/s per norm. angle"})),
    ("inverse_tol_norm", float, field(default=1e-4, metadata={"exclusive_min": 0, "max": 0.1})),
    ("thermal", ThermalModel, field(default_factory=ThermalModel)),
    ("thermal_sleeve", TwoNodeThermal | None, field(
        default=None, metadata={"doc": "two-node tendon + sleeve model (null: eq 13 only)"})),
    ("smc", SmcGains, field(default_factory=SmcGains)),
]
_SECTIONS: list[tuple[str, Any, Any]] = [
    (e.section, e.config_type, field(default_factory=e.config_type))
    for e in registry.CONTROLLERS.values() if e.section is not None and e.config_type is not None
]

#: The ``controller:`` section (module docstring). Frozen; built from the registry.
ControllerConfig: Any = dataclasses.make_dataclass(
    "ControllerConfig", _COMMON + _SECTIONS, frozen=True)
ControllerConfig.__module__ = __name__


def from_mapping(mapping: Mapping[str, Any], path: str) -> Any:
    """The validated ``controller:`` section (a ControllerConfig); ``ConfigError`` naming
    ``path`` and the key."""
    return configfile.from_mapping(ControllerConfig, mapping, source=path, prefix="controller")


def resolve_model_path(cfg: Any, config_dir: pathlib.Path | None) -> pathlib.Path:
    p = pathlib.Path(cfg.hrnn_model)
    if not p.is_absolute() and config_dir is not None:
        p = config_dir / p
    return p


def needs_model(cfg: Any) -> bool:
    """Does the configured controller use the HRNN model file?"""
    return registry.entry(cfg.kind).needs_model


def build_controller(
    cfg: Any,
    config_dir: pathlib.Path | None = None,
    model: hrnn.HrnnModel | None = None,
    source: str = "<config>",
    model_b: hrnn.HrnnModel | None = None,
) -> Controller:
    """The configured controller, through the registry. ``model`` overrides the model file
    (replay, tests); it is loaded only for a kind that needs one; ``model_b`` likewise tendon
    B's of a pair kind (``controller.pair_iismc.hrnn_model_b``)."""
    e = registry.entry(cfg.kind)
    if e.build is None:
        raise ConfigError(f"{source}: controller.kind: {cfg.kind!r} cannot be configured")
    if e.needs_model and model is None:
        path = resolve_model_path(cfg, config_dir)
        try:
            model = hrnn.load(path)
        except hrnn.HrnnModelError as exc:
            raise ConfigError(f"{source}: controller.hrnn_model: {exc}") from None
    if e.model_b is not None:
        if model_b is None:
            key = f"controller.{e.section}.{e.model_b}"
            try:
                model_b = hrnn.load(resolve_model_b_path(cfg, config_dir))
            except hrnn.HrnnModelError as exc:
                raise ConfigError(f"{source}: {key}: {exc}") from None
        return e.build(cfg, (model, model_b))
    return e.build(cfg, model if e.needs_model else None)


def resolve_model_b_path(cfg: Any, config_dir: pathlib.Path | None) -> pathlib.Path | None:
    """Tendon B's HRNN file of a pair controller (None for a one-tendon kind): relative to the
    config file's folder, or to the shipped config folder when there is no file (library use)."""
    e = registry.entry(cfg.kind)
    if e.model_b is None or e.section is None:
        return None
    p = pathlib.Path(getattr(getattr(cfg, e.section), e.model_b))
    return p if p.is_absolute() else (config_dir or CONFIG_DIR) / p


def channels(cfg: Any) -> int:
    """PWM channels the configured controller drives (1, or 2 for a tendon pair)."""
    return registry.entry(cfg.kind).channels
