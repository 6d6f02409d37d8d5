"""Where the online h/γ estimate freezes (``controller.iismc.estimate_min_slope_fraction``):
a sweep of the fraction for tuned gains, over plants (a study, not a command).

    python benchmarks/estimate_freeze.py [--gains config/tuned-gains-ensemble.yaml]
        [--plants "nominal;h=0.8;gamma=1.2;h=1.2,gamma=0.9"] [--fractions off,0.1,0.2,0.3]
        [--oracle] [--seed 0] [--json F]

For each fraction (``off``: the estimate switched off) and each plant (``nominal`` or a
perturbation of config/plant.yaml as ``smactl reproduce --perturb`` takes it, plants separated
by ``;``), Table 2's six references run as ``smactl reproduce`` runs them
(``reproduce.run_reference``: the daemon's cycle in lockstep, config/sim.yaml's devices, two
periods from cold) with the tuned IISMC of ``--gains``; printed: the mean and per-reference
second-period RMS error (deg) and the estimate h/h₀, γ/γ₀ at each run's end. ``--oracle``
adds a row with the estimate off and the controller's h, γ set to the perturbed plant's (what
a right thermal model is worth). docs/control.md (addition 2) has the table this printed.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from dataclasses import replace
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

from smactl.controller.config.controller_config import DEFAULT_MODEL, ControllerConfig
from smactl.controller.workflows import models
from smactl.controller.workflows.reproduce import REFERENCES, load_tuned, run_reference, score
from smactl.sim.plant.hem import load_plant_params, parse_perturbation, perturb


def _variants(cfg: Any, fractions: list[str], oracle: bool,
              pert: dict[str, float]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in fractions:
        opts = (replace(cfg.iismc, estimate_thermal=False) if f == "off" else
                replace(cfg.iismc, estimate_thermal=True, estimate_min_slope_fraction=float(f)))
        out[f] = replace(cfg, iismc=opts)
    if oracle:
        th = replace(cfg.thermal, h_per_s=cfg.thermal.h_per_s * pert.get("h_scale", 1.0),
                     gamma_k_per_s_v2=cfg.thermal.gamma_k_per_s_v2 * pert.get("gamma_scale", 1.0),
                     t_inf_c=cfg.thermal.t_inf_c + pert.get("t_inf_shift_c", 0.0))
        out["oracle"] = replace(cfg, thermal=th, iismc=replace(cfg.iismc, estimate_thermal=False))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/estimate_freeze.py",
                                 description="the online h/γ estimate's freeze fraction, swept")
    ap.add_argument("--gains", type=pathlib.Path,
                    default=REPO_ROOT / "config" / "tuned-gains-ensemble.yaml",
                    help="tuned gains with an iismc document (default: the ensemble-tuned)")
    ap.add_argument("--plants", default="nominal;h=0.8;gamma=1.2;h=1.2,gamma=0.9",
                    help="';'-separated: nominal or a --perturb text")
    ap.add_argument("--fractions", default="off,0.1,0.2,0.3",
                    help="comma-separated estimate_min_slope_fraction values; off: no estimate")
    ap.add_argument("--oracle", action="store_true",
                    help="add a row with the plant's true h, γ, T∞ and the estimate off")
    ap.add_argument("--seed", type=int, default=0, help="tracker-noise seed")
    ap.add_argument("--json", type=pathlib.Path, help="write the rows here")
    args = ap.parse_args(argv)
    cfg = load_tuned([args.gains], ControllerConfig(), require=("iismc",))["iismc"][0]
    model = models.load_model(DEFAULT_MODEL)
    nominal = load_plant_params()
    rows = []
    for plant in args.plants.split(";"):
        pert = {} if plant == "nominal" else parse_perturbation(plant)
        params = perturb(nominal, **pert) if pert else nominal
        for name, vcfg in _variants(cfg, args.fractions.split(","), args.oracle, pert).items():
            errs, ests = [], []
            for kind, freq in REFERENCES:
                res = run_reference(kind, freq, vcfg, model, params, seed=args.seed)
                errs.append(score(res, kind, freq).rms_error_deg)
                d = res.diagnostics
                ests.append((float(d["h_scale"][-1]), float(d["gamma_scale"][-1])))
            rows.append({"plant": plant, "fraction": name, "mean_deg": float(np.mean(errs)),
                         "rms_deg": errs, "estimate_end": ests})
            print(f"{plant:16s} {name:7s} mean {np.mean(errs):.3f}  "
                  + " ".join(f"{e:.3f}" for e in errs)
                  + "  | h/h0, g/g0 " + " ".join(f"{h:.2f}/{g:.2f}" for h, g in ests), flush=True)
    if args.json:
        args.json.write_text(json.dumps({"gains": str(args.gains), "seed": args.seed,
                                         "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
