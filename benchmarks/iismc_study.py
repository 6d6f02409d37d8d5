"""The IISMC's options (``controller.iismc``) one by one, against PI (a study, not a command).

    python benchmarks/iismc_study.py [--variants paper,all] [--perturb h=0.75,gamma=1.25] ...

For each variant (the paper's law, each addition alone, all of them) and each plant (nominal
and the perturbations given), the six Table 2 references are run through the lockstep path
exactly as ``smactl reproduce`` runs them (``reproduce.run_reference``: the daemon's cycle, the
simulated devices of config/sim.yaml, two periods from a cold beam) and scored the same way
(RMS of reference − true angle over the second period). Also reported per run: the cold-start
overshoot (the largest true − reference over the first period, 0 if none) and the RMS of the
voltage's change per cycle (ΔV, the chatter measure).

Variants are named ``paper``, ``+1`` … ``+4``, ``+1+2``, ``all`` (addition numbers as in
``controller.core.iismc_options``); their option values are
``controller.workflows.iismc_variants`` (the measured recommendation commissioning uses) over
the base options given with ``--set key=value,...``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from dataclasses import dataclass, replace
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

from smactl.controller.config.controller_config import DEFAULT_MODEL, ControllerConfig
from smactl.controller.core import hrnn
from smactl.controller.core.pi import PiGains
from smactl.controller.runtime.lockstep import RunResult
from smactl.controller.workflows.iismc_variants import VARIANTS, controller_config, parse_set
from smactl.controller.workflows.scoring import second_period


@dataclass(frozen=True)
class Score:
    rms_error_deg: float
    overshoot_deg: float
    dv_rms_volts: float


def score(res: RunResult, freq_hz: float) -> Score:
    sc = second_period(res, freq_hz)
    return Score(sc.rms_error_deg, sc.overshoot_deg, sc.rms_dvolts)


def run(variants: list[str], perturbations: list[str], pi: list[tuple[float, float]],
        overrides: dict[str, Any], noise: float, out: Any = sys.stdout) -> dict[str, Any]:
    from smactl.controller.workflows.reproduce import REFERENCES, run_reference
    from smactl.sim.plant.hem import load_plant_params, parse_perturbation, perturb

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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python benchmarks/iismc_study.py",
        description="the IISMC's options one by one against PI (Table 2 references)")
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help=f"comma-separated, of {', '.join(VARIANTS)}")
    p.add_argument("--perturb", action="append", default=None,
                   help="a plant perturbation (repeatable; '' = nominal); default: nominal,"
                        " h=0.75,gamma=1.25 and h=1.25,gamma=0.75")
    p.add_argument("--pi", action="append", default=None,
                   help="PI gains kp/ki to compare (repeatable; default 40/80)")
    p.add_argument("--set", default="", help="IismcOptions overrides key=value,...")
    p.add_argument("--tracker-noise", type=float, default=1.0, dest="tracker_noise",
                   help="scale of config/sim.yaml's tracker noise (0: none)")
    p.add_argument("--json", type=pathlib.Path, default=None,
                   help="write the rows as JSON to this file")
    return p


def _cli(args: argparse.Namespace) -> int:
    variants = [v for v in args.variants.split(",") if v]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        raise SystemExit(f"--variants: unknown {bad} (known: {', '.join(VARIANTS)})")
    perts = args.perturb if args.perturb is not None else [
        "", "h=0.75,gamma=1.25", "h=1.25,gamma=0.75"]
    pis = [tuple(float(x) for x in g.split("/")) for g in (args.pi or ["40/80"])]
    try:
        overrides = parse_set(args.set)
    except ValueError as exc:
        print(f"iismc_study: {exc}", file=sys.stderr)
        return 2
    rows = run(variants, perts, pis, overrides, args.tracker_noise)  # type: ignore
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return _cli(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
