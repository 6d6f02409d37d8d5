#!/usr/bin/env python3
"""How the tracking error after a re-arm depends on where in the reference the fault lands.

    PYTHONPATH=. .venv/bin/python benchmarks/measure_rearm_phases.py [--phases 8] [--dropout 1.0]
        [--controller iismc|iismc-tuned|pi-tuned]

Lockstep (simulated clock, config/sim.yaml's safety section and tracker noise, nominal plant),
the 0.1 Hz sine (5°..25°): a tracker dropout of `--dropout` seconds (both devices) starting at
each of `--phases` evenly spaced points of the second period (t = 10 s + phase). Per phase: the
time the controller was re-armed after the dropout began, the RMS of (reference − true angle)
over the 5 s after the dropout began and over the 5 s after the re-arm, and the largest
overshoot after the re-arm. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from scripts.measure_filter import controller_cfg

from smactl.controller.config import shipped
from smactl.controller.config.controller_config import build_controller
from smactl.controller.core import hrnn, references
from smactl.controller.workflows.simrun import SimOptions, run_sim


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", type=int, default=8)
    ap.add_argument("--dropout", type=float, default=1.0)
    ap.add_argument("--controller", default="iismc")
    args = ap.parse_args()
    model = hrnn.load(shipped.data_file("hrnn-default.json"))
    ref = references.Reference("sine", 0.1)
    rms_fault, rms_rearm = [], []
    for i in range(args.phases):
        phase = i * ref.period_s / args.phases
        t0 = 10.0 + phase
        t1 = t0 + args.dropout

        def dropout(t: float, t0: float = t0, t1: float = t1) -> set[str]:
            return {"base", "tip"} if t0 <= t < t1 else set()

        ctrl = build_controller(controller_cfg(args.controller), model=model)
        res, _ = run_sim(ctrl, ref, t0 + 12.0, SimOptions(dropout_at=dropout))
        modes = np.array(res.safety)
        after = np.nonzero((res.time_s >= t0) & (modes == "armed"))[0]
        fault = np.nonzero((res.time_s >= t0) & (modes != "armed"))[0]
        rearm_s = res.time_s[after[after > fault[0]][0]] if fault.size else float("nan")
        a = res.rms_error_deg(t0, t0 + 5.0)
        b = res.rms_error_deg(rearm_s, rearm_s + 5.0)
        w = res.window(rearm_s, rearm_s + 5.0)
        over = float(np.max(res.true_deg[w] - res.reference_deg[w]))
        rising = np.cos(2 * np.pi * ref.freq_hz * t0) > 0
        rms_fault.append(a)
        rms_rearm.append(b)
        print(f"phase {phase:5.2f} s ({'rising' if rising else 'falling'}): re-armed "
              f"{rearm_s - t0:.2f} s after the fault; RMS 5 s after the fault {a:.2f} deg, "
              f"5 s after the re-arm {b:.2f} deg; overshoot {over:+.2f} deg", flush=True)
    print(f"{args.controller}, {args.dropout:g} s dropout, {args.phases} phases: RMS 5 s after "
          f"the fault {min(rms_fault):.2f}-{max(rms_fault):.2f} deg (median "
          f"{np.median(rms_fault):.2f}); after the re-arm {min(rms_rearm):.2f}-"
          f"{max(rms_rearm):.2f} deg (median {np.median(rms_rearm):.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
