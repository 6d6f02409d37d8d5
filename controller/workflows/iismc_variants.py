"""The IISMC's options as named variants, and the measured recommendation commissioning uses.

The additions of ``controller.core.iismc_options`` (1: integral reference correction, 2: online
h/γ estimation, 3: soft start, 4: low-pass on Ṫr) each have measured "on" values
(:data:`ADDITIONS`); a variant (:data:`VARIANTS`: ``paper``, ``+1`` … ``+4``, ``+1+2``, ``all``)
switches some of them on. :func:`recommended` is the ``all`` variant: commissioning tunes it,
``smactl tune --options`` names a variant, and ``benchmarks/iismc_study.py`` measures them one
by one (docs/control.md).
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

from smactl.controller.config.controller_config import ControllerConfig
from smactl.controller.core.iismc_options import IismcOptions
from smactl.controller.core.smc import SmcGains

#: The "on" values of each addition (chosen by measurement, see docs/control.md). Keys of
#: ``controller.iismc`` (IismcOptions); a key ``smc.<name>`` is one of ``controller.smc``.
#: Addition 4 is the low-pass on Ṫr (``smc.tr_dot_tau_s``): the measured chatter is Ṫr's
#: backward difference in u_eq, not u_sw (whose filter, ``sw_filter_tau_s``, only adds lag).
ADDITIONS: dict[str, dict[str, Any]] = {
    "1": {"ref_ki_per_s": 8.0, "ref_correction_max_deg": 10.0},
    "2": {"estimate_thermal": True, "estimate_rate_per_s": 1.0, "estimate_min_slope_fraction": 0.3},
    "3": {"soft_start_deg_per_s": 20.0, "soft_start_k_per_s": 10.0},
    "4": {"smc.tr_dot_tau_s": 0.04},
}
VARIANTS: dict[str, tuple[str, ...]] = {
    "paper": (), "+1": ("1",), "+2": ("2",), "+1+2": ("1", "2"), "+3": ("3",), "+4": ("4",),
    "all": ("1", "2", "3", "4"),
}


def options_for(variant: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The variant's options: its additions' "on" values, then ``overrides`` except the
    switches of the additions the variant leaves off."""
    active = VARIANTS[variant]
    off = {k for a, d in ADDITIONS.items() if a not in active for k in d}
    base: dict[str, Any] = {}
    for a in active:
        base.update(ADDITIONS[a])
    base.update({k: v for k, v in overrides.items() if k not in off})
    return base


def controller_config(variant: str, overrides: dict[str, Any]) -> Any:
    """A ControllerConfig (kind iismc) with the variant's options (:func:`options_for`)."""
    opts = options_for(variant, overrides)
    cfg = ControllerConfig()
    smc = {k.removeprefix("smc."): v for k, v in opts.items() if k.startswith("smc.")}
    iismc = {k: v for k, v in opts.items() if not k.startswith("smc.")}
    return replace(cfg, iismc=IismcOptions(**iismc), smc=replace(cfg.smc, **smc))


def parse_set(text: str) -> dict[str, Any]:
    """``key=value,...`` over IismcOptions' fields and ``smc.<field>`` (bools: true/false)."""
    names = {f.name: f for f in fields(IismcOptions)}
    names.update({f"smc.{f.name}": f for f in fields(SmcGains)})
    out: dict[str, Any] = {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        key, _, val = item.partition("=")
        if key not in names:
            raise ValueError(f"--set: unknown option {key!r} (known: {', '.join(names)})")
        out[key] = val.lower() in ("1", "true", "yes") if names[key].type in (bool, "bool") \
            else float(val)
    return out


def recommended() -> Any:
    """The ControllerConfig of the ``all`` variant (the measured recommendation)."""
    return controller_config("all", {})
