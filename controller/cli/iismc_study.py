"""``smactl iismc-study``: the IISMC's options (``controller.iismc``) one by one, against PI.

For each variant (the paper's law, each addition alone, all of them) and each plant (nominal
and the perturbations given), the six Table 2 references are run through the lockstep path
exactly as ``smactl reproduce`` runs them (``reproduce.run_reference``: the daemon's cycle, the
simulated devices of config/sim.yaml, two periods from a cold beam) and scored the same way
(RMS of reference − true angle over the second period). Also reported per run: the cold-start
overshoot (the largest true − reference over the first period, 0 if none) and the RMS of the
voltage's change per cycle (ΔV, the chatter measure).

Variants are named ``paper``, ``+1`` … ``+4``, ``+1+2``, ``all`` (addition numbers as in
``controller.core.iismc_options``); their option values are :data:`VARIANTS` over the base
options given with ``--set key=value,...`` (defaults: the measured ones of this module).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from controller.cli import argtypes
from controller.config.controller_config import DEFAULT_MODEL, ControllerConfig
from controller.core import hrnn
from controller.core.iismc_options import IismcOptions
from controller.core.pi import PiGains
from controller.core.smc import SmcGains
from controller.runtime.lockstep import RunResult

#: The "on" values of each addition (chosen by measurement, see docs/control.md). Keys of
#: ``controller.iismc`` (IismcOptions); a key ``smc.<name>`` is one of ``controller.smc``.
#: Addition 4 is the low-pass on Ṫr (``smc.tr_dot_tau_s``): the measured chatter is Ṫr's
#: backward difference in u_eq, not u_sw (whose filter, ``sw_filter_tau_s``, only adds lag).
ADDITIONS: dict[str, dict[str, Any]] = {
    "1": {"ref_ki_per_s": 8.0, "ref_correction_max_deg": 10.0},
    "2": {"estimate_thermal": True, "estimate_rate_per_s": 1.0, "estimate_min_gain_per_s": 30.0},
    "3": {"soft_start_deg_per_s": 20.0, "soft_start_k_per_s": 10.0},
    "4": {"smc.tr_dot_tau_s": 0.04},
}
VARIANTS: dict[str, tuple[str, ...]] = {
    "paper": (), "+1": ("1",), "+2": ("2",), "+1+2": ("1", "2"), "+3": ("3",), "+4": ("4",),
    "all": ("1", "2", "3", "4"),
}


@dataclass(frozen=True)
class Score:
    rms_error_deg: float
    overshoot_deg: float
    dv_rms_volts: float


def recommended() -> Any:
    """The ControllerConfig of the ``all`` variant (the measured recommendation)."""
    return controller_config("all", {})


def score(res: RunResult, freq_hz: float) -> Score:
    period = 1.0 / freq_hz
    first = res.window(0.0, period)
    over = float(np.max(res.true_deg[first] - res.reference_deg[first]))
    w = res.window(period, 2 * period)
    dv = np.diff(res.volts[w])
    return Score(res.rms_error_deg(period, 2 * period), max(over, 0.0),
                 float(np.sqrt(np.mean(dv * dv))))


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
            raise SystemExit(f"--set: unknown option {key!r} (known: {', '.join(names)})")
        out[key] = val.lower() in ("1", "true", "yes") if names[key].type in (bool, "bool") \
            else float(val)
    return out


def run(variants: list[str], perturbations: list[str], pi: list[tuple[float, float]],
        overrides: dict[str, Any], noise: float, out: Any = sys.stdout) -> dict[str, Any]:
    from controller.cli.reproduce import REFERENCES, run_reference
    from sim.plant.hem import load_plant_params, parse_perturbation, perturb

    model = hrnn.load(DEFAULT_MODEL)
    nominal = load_plant_params()
    rows: dict[str, Any] = {}
    cols = [f"{k} {f:g}" for k, f in REFERENCES]
    print(f"{'plant':18s} {'controller':12s} " + " ".join(f"{c:>10s}" for c in cols)
          + "   mean  | overshoot max  dV rms", file=out)
    for pert in perturbations:
        plant = perturb(nominal, **parse_perturbation(pert)) if pert else nominal
        jobs: list[tuple[str, Any]] = [
            (f"pi {kp:g}/{ki:g}", replace(ControllerConfig(), kind="pi",
                                          pi=PiGains(kp=kp, ki=ki)))
            for kp, ki in pi]
        jobs += [(v, controller_config(v, overrides)) for v in variants]
        for name, cfg in jobs:
            sc = [score(run_reference(k, f, cfg, model, plant, noise), f) for k, f in REFERENCES]
            errs = [s.rms_error_deg for s in sc]
            rows[f"{pert or 'nominal'}|{name}"] = [s.__dict__ for s in sc]
            print(f"{pert or 'nominal':18s} {name:12s} " + " ".join(f"{e:10.3f}" for e in errs)
                  + f" {np.mean(errs):6.3f}  | {max(s.overshoot_deg for s in sc):8.2f}"
                  f" {np.mean([s.dv_rms_volts for s in sc]):8.4f}", file=out, flush=True)
    return rows


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "iismc-study", help="the IISMC's options one by one against PI (Table 2 references)")
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help=f"comma-separated, of {', '.join(VARIANTS)}")
    p.add_argument("--perturb", action="append", default=None,
                   help="a plant perturbation (repeatable; '' = nominal); default: nominal,"
                        " h=0.75,gamma=1.25 and h=1.25,gamma=0.75")
    p.add_argument("--pi", action="append", default=None,
                   help="PI gains kp/ki to compare (repeatable; default 40/80)")
    p.add_argument("--set", default="", help="IismcOptions overrides key=value,...")
    p.add_argument("--tracker-noise", type=argtypes.nonnegative, default=1.0, dest="tracker_noise",
                   help="scale of config/sim.yaml's tracker noise (0: none)")
    p.add_argument("--json", type=pathlib.Path, default=None,
                   help="write the rows as JSON to this file")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    variants = [v for v in args.variants.split(",") if v]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        raise SystemExit(f"--variants: unknown {bad} (known: {', '.join(VARIANTS)})")
    perts = args.perturb if args.perturb is not None else [
        "", "h=0.75,gamma=1.25", "h=1.25,gamma=0.75"]
    pis = [tuple(float(x) for x in g.split("/")) for g in (args.pi or ["40/80"])]
    rows = run(variants, perts, pis, parse_set(args.set), args.tracker_noise)  # type: ignore
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0
