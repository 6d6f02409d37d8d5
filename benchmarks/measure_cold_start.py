#!/usr/bin/env python3
"""Cold-start overshoot in lockstep: the IISMC (shipped model) from a cold plant to constant
references of 5-25 deg, and the 0.1 Hz sine, through the daemon's cycle with config/sim.yaml's
simulated devices (``controller.workflows.simrun.run_sim``).

    .venv/bin/python benchmarks/measure_cold_start.py [--ramp-s S] [--tuned config/tuned-gains.yaml]

Per reference: overshoot max(true - reference) over the first 10 s, the RMS error over
[0, 5) s and [5, 10) s, and the time to first come within 1 deg. ``--ramp-s`` overrides
``safety.rearm_ramp_s`` (a copy of config/sim.yaml), for choosing its default.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile

import numpy as np
import yaml

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from smactl.controller.config.controller_config import (
    DEFAULT_MODEL,
    ControllerConfig,
    build_controller,
)
from smactl.controller.core import hrnn, references
from smactl.controller.workflows.simrun import SIM_CONFIG, SimOptions, run_sim


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ramp-s", type=float, default=None)
    ap.add_argument("--controller", default="iismc")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--tuned", type=pathlib.Path, default=None, metavar="GAINS.yaml",
                    help="the --controller's tuned gains (and options) from this file, e.g. "
                    "config/tuned-gains.yaml")
    args = ap.parse_args()
    model = hrnn.load(DEFAULT_MODEL)
    cfg = ControllerConfig(kind=args.controller)
    if args.tuned is not None:
        from smactl.controller.workflows.reproduce import load_tuned

        cfg = load_tuned([args.tuned], ControllerConfig())[args.controller][0]
    ctrl = build_controller(cfg, model=model)
    config = SIM_CONFIG
    with tempfile.TemporaryDirectory() as tmp:
        if args.ramp_s is not None:
            data = yaml.safe_load(SIM_CONFIG.read_text())
            data.setdefault("safety", {})["rearm_ramp_s"] = args.ramp_s
            data["controller"]["hrnn_model"] = str(DEFAULT_MODEL)
            data.setdefault("sim", {})["plant"] = str(REPO / "config" / "plant.yaml")
            config = pathlib.Path(tmp) / "sim.yaml"
            config.write_text(yaml.safe_dump(data))
        refs = [(f"constant {a:g}", references.Reference("constant", high_deg=a))
                for a in (5.0, 10.0, 15.0, 20.0, 25.0)]
        refs.append(("sine 0.1 Hz", references.Reference("sine", 0.1)))
        for name, ref in refs:
            r, _ = run_sim(ctrl, ref, args.duration, SimOptions(config=config))
            err = r.true_deg - r.reference_deg
            t = r.time_s
            within = np.flatnonzero(np.abs(err) < 1.0)
            print(json.dumps({
                "reference": name, "controller": args.controller,
                "overshoot_deg": round(float(np.max(err)), 2),
                "peak_deg": round(float(np.max(r.true_deg)), 2),
                "rms_0_5s_deg": round(float(np.sqrt(np.mean(err[t < 5] ** 2))), 2),
                "rms_5_10s_deg": round(float(np.sqrt(np.mean(err[(t >= 5) & (t < 10)] ** 2))), 2),
                "t_within_1deg_s": None if within.size == 0 else round(float(t[within[0]]), 2),
            }), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
