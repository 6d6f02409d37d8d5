"""The controller registry: one entry per controller kind (kind → factory, config section,
diagnostics type). Every place that needs a controller by name goes through it: the config
(``controller.kind`` and its sections, ``controller.config.controller_config``), the daemon,
replay, the CLI's ``--controller`` choices, and the log schema (``/control`` carries the
diagnostics fields of whichever controller runs).

Adding a controller: write its module (a class implementing ``controllers.Controller``, a
frozen config dataclass if it has settings, a frozen diagnostics dataclass of floats) and add
one line to ``CONTROLLERS`` below. Its settings then live under ``controller.<section>`` in the
YAML config, and ``controller.kind: <kind>`` selects it.

The open-loop profiles of ``smactl identify`` (``controller.core.openloop``) and their pair
form (``pair-openloop``: one tendon driven, the other held) are registered too, with no
factory: they are built from a profile, not from the ``controller:`` section, so
``controller.kind`` cannot name them; their entry gives the log schema their diagnostics.

Decision: the registry lives in ``controller.core`` (not ``controller.config``) because it names
only pure controller code; the config layer reads it to build ``ControllerConfig``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from smactl.controller.core import hrnn
from smactl.controller.core.antagonistic import (
    PairIismc,
    PairIismcConfig,
    PairIismcDiagnostics,
    PairPi,
    PairPiConfig,
    PairPiDiagnostics,
)
from smactl.controller.core.constant import Constant, ConstantConfig, ConstantDiagnostics
from smactl.controller.core.controllers import (
    Controller,
    Iismc,
    IismcDiagnostics,
    Pi,
    PiDiagnostics,
)
from smactl.controller.core.iismc_options import IismcOptions
from smactl.controller.core.openloop import OpenLoopDiagnostics, PairOpenLoopDiagnostics
from smactl.controller.core.pi import PiGains

#: (the ControllerConfig, the HRNN model when the entry needs one; for an entry with
#: ``model_b`` the pair (A, B)) -> the controller
Factory = Callable[[Any, Any], Controller]


@dataclass(frozen=True)
class ControllerEntry:
    kind: str
    diagnostics: type  # frozen dataclass of floats, logged field by field on /control
    build: Factory | None = None  # None: not buildable from the controller: section
    section: str | None = None  # its settings: controller.<section> (a config_type)
    config_type: type | None = None
    needs_model: bool = False  # the HRNN model file is loaded (and attached to logs)
    doc: str = ""
    # a second HRNN (an antagonistic pair's tendon B): the field of its section naming the file
    model_b: str | None = None
    channels: int = 1  # PWM channels the controller drives (2: an antagonistic pair)


def _iismc(cfg: Any, model: hrnn.HrnnModel | None) -> Controller:
    assert model is not None
    return Iismc(model, cfg.thermal, cfg.smc, cfg.observer_l, cfg.v_max_volts,
                 cfg.inverse_tol_norm, options=cfg.iismc,
                 thermal_sleeve=getattr(cfg, "thermal_sleeve", None))


def pair_thermals(cfg: Any) -> tuple[Any, Any]:
    """Tendon A's and B's thermal models from a ``pair-iismc`` controller section: A's is
    ``thermal_sleeve`` (two nodes) or ``thermal``; B's ``pair_iismc.thermal_sleeve_b``, else
    ``pair_iismc.thermal_b``, else A's (a symmetric pair shares one model)."""
    a = getattr(cfg, "thermal_sleeve", None) or cfg.thermal
    pc = cfg.pair_iismc
    return a, pc.thermal_sleeve_b or pc.thermal_b or a


def _pair_iismc(cfg: Any, models: Any) -> Controller:
    model_a, model_b = models
    pc = cfg.pair_iismc
    thermal_a, thermal_b = pair_thermals(cfg)
    return PairIismc(model_a, model_b, thermal_a, thermal_b, cfg.smc, cfg.observer_l,
                     cfg.v_max_volts, pc.bias_temp_c, pc.assist, cfg.inverse_tol_norm)


def _pair_pi(cfg: Any, _models: Any) -> Controller:
    pc = cfg.pair_pi
    return PairPi(PiGains(pc.kp, pc.ki, pc.anti_windup), cfg.v_max_volts, pc.bias_volts)


CONTROLLERS: Mapping[str, ControllerEntry] = {e.kind: e for e in (
    ControllerEntry("iismc", IismcDiagnostics, _iismc, "iismc", IismcOptions, needs_model=True,
                    doc="indirect intelligent sliding mode controller (the paper's)"),
    ControllerEntry("pi", PiDiagnostics, lambda c, _m: Pi(c.pi, c.v_max_volts), "pi", PiGains,
                    doc="PI baseline on the angle error"),
    ControllerEntry("constant", ConstantDiagnostics,
                    lambda c, _m: Constant(c.constant.volts, c.v_max_volts), "constant",
                    ConstantConfig, doc="constant volts, open loop (bench check)"),
    ControllerEntry("pair-iismc", PairIismcDiagnostics, _pair_iismc, "pair_iismc",
                    PairIismcConfig, needs_model=True, model_b="hrnn_model_b", channels=2,
                    doc="antagonistic IISMC: a tendon pair, both directions (two channels)"),
    ControllerEntry("pair-pi", PairPiDiagnostics, _pair_pi, "pair_pi", PairPiConfig,
                    channels=2, doc="PI pair baseline: signed PI, the idle tendon at its bias"),
    ControllerEntry("openloop", OpenLoopDiagnostics,
                    doc="identification profiles (smactl identify), built from a profile"),
    ControllerEntry("pair-openloop", PairOpenLoopDiagnostics, channels=2,
                    doc="a profile on one tendon of a pair, the other held (smactl commission)"),
)}


def configurable_kinds() -> tuple[str, ...]:
    """The kinds ``controller.kind`` may name (those with a factory), in registry order."""
    return tuple(k for k, e in CONTROLLERS.items() if e.build is not None)


def entry(kind: str) -> ControllerEntry:
    """The registry entry of ``kind``; KeyError naming the known kinds."""
    try:
        return CONTROLLERS[kind]
    except KeyError:
        raise KeyError(f"unknown controller kind {kind!r} (known: "
                       f"{', '.join(CONTROLLERS)})") from None


def diagnostics_types() -> tuple[type, ...]:
    """Every registered diagnostics type (the /control schema carries all their fields)."""
    return tuple(e.diagnostics for e in CONTROLLERS.values())
