"""Which controller the demo runs: the demo's run (config/sim.yaml's reference and bench) in
lockstep for the paper's law, the ensemble-tuned IISMC (config/sim.yaml's controller) and the
single-twin tuned IISMC (config/tuned-gains.yaml), over noise seeds, with and without the start
gate (``reference.start_within_deg``). Figures for docs/tuning.md ("The demo's controller") and
docs/control.md (the start gate).

    python benchmarks/demo_controllers.py [--seeds 0 1] [--duration 30] [--json out.json]

Per run: RMS error over the whole run, over the first 5 s, over 10 s to the end, the RMS change
of the applied voltage per cycle (chatter), and faults.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np
import yaml

from smactl.controller.config import controller_config as cc
from smactl.controller.config import shipped
from smactl.controller.workflows import simrun


def controllers(loaded: simrun.LoadedConfig) -> dict[str, dict[str, object]]:
    """name -> controller section: the paper's law, the demo's (ensemble-tuned), single-twin."""
    section = yaml.safe_load(loaded.text)["controller"]
    base = {k: section[k] for k in ("kind", "hrnn_model", "v_max_volts")}
    single = list(yaml.safe_load_all(shipped.data_file("tuned-gains.yaml").read_text()))
    iismc = next(d["controller"] for d in single if d["controller"]["kind"] == "iismc")
    return {"paper": base, "ensemble-tuned (sim.yaml)": section,
            "single-twin (tuned-gains.yaml)": {**base, **iismc}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--json", type=pathlib.Path, default=None)
    args = ap.parse_args(argv)
    loaded = simrun.load_sim_config()
    rows = []
    for name, section in controllers(loaded).items():
        ctrl = cc.build_controller(cc.from_mapping(section, str(loaded.path)), loaded.path.parent)
        for gate in (False, True):
            for seed in args.seeds:
                res, _ = simrun.run_sim(ctrl, loaded.reference(), args.duration,
                                        simrun.SimOptions(seed=seed, start_gate=gate))
                row = {"controller": name, "start_gate": gate, "seed": seed,
                       "rms_whole_deg": res.rms_error_deg(0.0, args.duration),
                       "rms_first_5s_deg": res.rms_error_deg(0.0, 5.0),
                       "rms_from_10s_deg": res.rms_error_deg(10.0, args.duration),
                       "rms_dv_per_cycle_v": float(np.sqrt(np.mean(np.diff(res.volts) ** 2))),
                       "faults": res.faults}
                rows.append(row)
                print(f"{name:32s} gate {'on ' if gate else 'off'} seed {seed}: run "
                      f"{row['rms_whole_deg']:.3f}°, first 5 s {row['rms_first_5s_deg']:.3f}°, "
                      f"from 10 s {row['rms_from_10s_deg']:.3f}°, ΔV "
                      f"{row['rms_dv_per_cycle_v']:.2f} V, faults {row['faults']}", flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
