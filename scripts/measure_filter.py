#!/usr/bin/env python3
"""Measure the safety filter on the simulated bench: the beam's fastest rate, the model
check's innovation (θm − θo, the observer's predicted angle) and false faults.

    PYTHONPATH=. .venv/bin/python scripts/measure_filter.py [--plants nominal,weak,lag]
        [--controllers iismc,iismc-tuned,pi] [--json out.json]

Lockstep runs (no wall clock) of Table 2's six references, two periods each from cold, with
config/sim.yaml's safety section and tracker noise, on: the nominal plant (config/plant.yaml),
h × 0.75 γ × 1.25 ("hot"), h × 1.25 γ × 0.75 ("weak"), and the PTFE sleeve at lag × 2 ("lag":
the observer's single-node model is wrong there). Per run: faults, rejection causes, the largest
|dθ/dt| of the true beam, and the innovation's RMS / largest |ν| / largest CUSUM statistic.
A measurement, not a test (tests/test_safety.py has the grid of spikes and walks).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys
from collections import Counter
from typing import Any

import numpy as np

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from controller.cli.simrun import SimOptions, cycle_config, devices, load_sim_config  # noqa: E402
from controller.config import shipped  # noqa: E402
from controller.config.controller_config import ControllerConfig, build_controller  # noqa: E402
from controller.core import defaults, hrnn, references  # noqa: E402
from controller.runtime.clock import SimClock  # noqa: E402
from controller.runtime.lockstep import run_lockstep  # noqa: E402


def plant_params(name: str) -> Any:
    from sim.plant.hem import load_plant_params, perturb

    base = load_plant_params()
    if name == "nominal":
        return base
    if name == "hot":
        return perturb(base, h_scale=0.75, gamma_scale=1.25)
    if name == "weak":
        return perturb(base, h_scale=1.25, gamma_scale=0.75)
    if name == "lag":
        sleeve = dataclasses.replace(base.sleeve, lag_scale=2.0)
        return dataclasses.replace(base, thermal_model="sleeve", sleeve=sleeve)
    raise SystemExit(f"unknown plant {name!r}")


def controller_cfg(name: str) -> Any:
    if name == "iismc":
        return ControllerConfig()
    if name == "pi":
        return dataclasses.replace(ControllerConfig(), kind="pi")
    if name in ("iismc-tuned", "pi-tuned"):
        from controller.cli.reproduce import load_tuned

        tuned = load_tuned([shipped.data_file("tuned-gains.yaml")], ControllerConfig())
        return tuned[name.removesuffix("-tuned")][0]
    raise SystemExit(f"unknown controller {name!r}")


def cusum_max(nu: np.ndarray, allowance_deg: float) -> float:
    """The largest two-sided CUSUM statistic of the innovation (the filter's drift check)."""
    up = down = peak = 0.0
    for x in nu:
        up, down = max(0.0, up + x - allowance_deg), max(0.0, down - x - allowance_deg)
        peak = max(peak, up, down)
    return peak


def run(kind: str, freq: float, plant: str, ctrl: str, model: Any) -> dict[str, Any]:
    loaded = load_sim_config()
    ref = references.Reference(kind, freq)  # type: ignore[arg-type]
    controller = build_controller(controller_cfg(ctrl), model=model)
    clock = SimClock(wall_epoch_ns=0)
    devs = devices(loaded, SimOptions(plant_params=plant_params(plant)), clock)
    cfg = cycle_config(loaded, controller, ref)
    recs: list[Any] = []
    result = run_lockstep(cfg, devs, 2.0 * ref.period_s, 0.02,
                          on_cycle=lambda rec, _s, _t: recs.append(rec))
    # the model check's innovation: the sample against the model's predicted angle
    nu = np.array([r.angle.angle_deg - r.predicted_deg for r in recs])
    nu = nu[np.isfinite(nu)]
    csum = np.concatenate([[0.0], np.cumsum(nu)])
    win = {w: round(float(np.abs(csum[w:] - csum[:-w]).max()), 2) if nu.size > w else math.nan
           for w in (5, 25)}
    causes = Counter(e.cause for r in recs for e in r.events if e.level in ("warning", "error"))
    rate = np.abs(np.diff(result.true_deg)) / 0.02
    return {"reference": f"{kind} {freq:g}", "plant": plant, "controller": ctrl,
            "faults": result.faults, "events": dict(causes),
            "max_rate_deg_per_s": float(rate.max()),
            "nu_rms_deg": float(np.sqrt(np.mean(nu ** 2))) if nu.size else math.nan,
            "nu_max_deg": float(np.abs(nu).max()) if nu.size else math.nan,
            "cusum_max_deg": cusum_max(nu, loaded.config.safety.drift_allowance_deg),
            "nu_mean_deg": float(nu.mean()) if nu.size else math.nan,
            "window_sum_max_deg": win,
            "rms_error_deg": result.rms_error_deg(ref.period_s, 2 * ref.period_s)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="nominal,hot,weak,lag")
    ap.add_argument("--controllers", default="iismc,iismc-tuned,pi")
    ap.add_argument("--json", type=pathlib.Path, default=None)
    args = ap.parse_args()
    model = hrnn.load(shipped.data_file("hrnn-default.json"))
    rows = []
    for plant in args.plants.split(","):
        for ctrl in args.controllers.split(","):
            for kind, freq in defaults.TABLE2:
                row = run(kind, freq, plant, ctrl, model)
                rows.append(row)
                print(f"{row['plant']:8s} {row['controller']:12s} {row['reference']:11s} "
                      f"faults {row['faults']}  rate {row['max_rate_deg_per_s']:6.1f} deg/s  "
                      f"nu rms {row['nu_rms_deg']:.3f} max {row['nu_max_deg']:.3f}  "
                      f"mean {row['nu_mean_deg']:+.3f} win {row['window_sum_max_deg']}  "
                      f"cusum {row['cusum_max_deg']:.2f}  rms {row['rms_error_deg']:.3f}  "
                      f"{row['events'] or ''}", flush=True)
    faults = sum(r["faults"] for r in rows)
    print(f"{len(rows)} runs, {faults} faults; fastest beam "
          f"{max(r['max_rate_deg_per_s'] for r in rows):.1f} deg/s; largest |nu| "
          f"{np.nanmax([r['nu_max_deg'] for r in rows]):.3f} deg")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
