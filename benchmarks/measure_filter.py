#!/usr/bin/env python3
"""Measure the safety filter on the simulated bench: the beam's fastest rate, the model
check's innovation (θm − θ̂, the model's predicted angle), false faults, and walking biases.

    PYTHONPATH=. .venv/bin/python benchmarks/measure_filter.py [--plants nominal,weak,lag]
        [--controllers iismc,iismc-tuned,pi] [--json out.json]
    PYTHONPATH=. .venv/bin/python benchmarks/measure_filter.py --walks 0.25,0.5,1,2,3,4
        [--plants nominal] [--controllers iismc] [--starts 4]
    either with [--safety drift_limit_deg=4,drift_allowance_deg=0.5] (overrides of the safety
    section) and/or [--commissioned-window] (per plant and controller, the window check's limit
    `smactl commission` would set there: from a run of its validation reference without bias)

Lockstep runs (no wall clock) of Table 2's six references, two periods each from cold, with
config/sim.yaml's safety section and tracker noise, on: the nominal plant (config/plant.yaml),
h × 0.75 γ × 1.25 ("hot"), h × 1.25 γ × 0.75 ("weak"), and the PTFE sleeve at lag × 2 ("lag":
the observer's single-node model is wrong there). Per run: faults, rejection causes, the largest
|dθ/dt| of the true beam, and the innovation's RMS / largest |ν| / largest CUSUM statistic.
A measurement, not a test (tests/test_safety.py has the grid of spikes and walks).

``--walks RATES``: instead, a bias walking RATE deg/cycle (both signs, from 0 up to 30°) added
to the tracker's angle from each of ``--starts`` start times over the second period of the
0.1 Hz sine; per run, the bias of the first rejected sample and the largest bias of a sample
the controller used before the fault ("caught before 5°": that is below 5°).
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

from smactl.controller.config import shipped
from smactl.controller.config.controller_config import ControllerConfig, build_controller
from smactl.controller.core import defaults, hrnn, references
from smactl.controller.runtime.clock import SimClock
from smactl.controller.runtime.lockstep import run_lockstep
from smactl.controller.workflows.simrun import SimOptions, cycle_config, devices, load_sim_config

SAFETY: dict[str, float] = {}  # --safety overrides of config/sim.yaml's safety section


def sim_config() -> Any:
    """config/sim.yaml, its safety section with the ``--safety`` overrides."""
    loaded = load_sim_config()
    if not SAFETY:
        return loaded
    safety = dataclasses.replace(loaded.config.safety, **SAFETY)
    return dataclasses.replace(loaded, config=dataclasses.replace(loaded.config, safety=safety))


def plant_params(name: str) -> Any:
    from smactl.sim.plant.hem import load_plant_params, perturb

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
        from smactl.controller.workflows.reproduce import load_tuned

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


WINDOW: dict[tuple[str, str], float] = {}  # --commissioned-window: (plant, ctrl) -> limit


def config_for(plant: str, ctrl: str) -> Any:
    """sim_config() with the commissioned window limit for (plant, ctrl), if measured."""
    loaded = sim_config()
    if (plant, ctrl) not in WINDOW:
        return loaded
    safety = dataclasses.replace(loaded.config.safety,
                                 drift_window_limit_deg=WINDOW[plant, ctrl])
    return dataclasses.replace(loaded, config=dataclasses.replace(loaded.config, safety=safety))


def run(kind: str, freq: float, plant: str, ctrl: str, model: Any) -> dict[str, Any]:
    loaded = config_for(plant, ctrl)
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
           for w in (5, 25, 50)}
    causes = Counter(e.cause for r in recs for e in r.events if e.level in ("warning", "error"))
    rate = np.abs(np.diff(result.true_deg)) / 0.02
    return {"reference": f"{kind} {freq:g}", "plant": plant, "controller": ctrl,
            "faults": result.faults, "events": dict(causes),
            "max_rate_deg_per_s": float(rate.max()),
            "nu_rms_deg": float(np.sqrt(np.mean(nu ** 2))) if nu.size else math.nan,
            "nu_max_deg": float(np.abs(nu).max()) if nu.size else math.nan,
            "cusum_max_deg": cusum_max(nu, loaded.config.safety.drift_allowance_deg),
            "nu_mean_deg": float(nu.mean()) if nu.size else math.nan,
            "window_sum_max_deg": win, "window_peak_deg": result.window_peak_deg,
            "rms_error_deg": result.rms_error_deg(ref.period_s, 2 * ref.period_s)}


def commissioned_window(plant: str, ctrl: str, model: Any) -> float:
    """``safety.drift_window_limit_deg`` as `smactl commission` sets it: from the window peak of
    a run without bias of its validation reference (the 0.1 Hz sine, 5–25°), with the window
    check off."""
    from smactl.controller.runtime.safety import window_limit_deg
    from smactl.controller.workflows.commission import _validation_reference

    loaded = sim_config()
    safety = dataclasses.replace(loaded.config.safety, drift_window_limit_deg=0.0)
    loaded = dataclasses.replace(loaded, config=dataclasses.replace(loaded.config, safety=safety))
    ref = _validation_reference()
    controller = build_controller(controller_cfg(ctrl), model=model)
    clock = SimClock(wall_epoch_ns=0)
    devs = devices(loaded, SimOptions(plant_params=plant_params(plant)), clock)
    res = run_lockstep(cycle_config(loaded, controller, ref), devs, 2.0 * ref.period_s, 0.02)
    return window_limit_deg(res.window_peak_deg) if res.window_peak_deg > 0 else 0.0


def walking_bias(rate: float, start_s: float) -> tuple[Any, Any]:
    """(bias(t_s), corrupt(t_s, angle)): a bias walking ``rate`` deg/cycle from ``start_s``
    (capped at ±30°), and the lockstep ``corrupt`` hook that adds it to valid samples."""
    def bias(t_s: float) -> float:
        k = round((t_s - start_s) / 0.02)
        return 0.0 if k < 0 else max(-30.0, min(30.0, rate * (k + 1)))

    def corrupt(t_s: float, angle: Any) -> Any:
        if not angle.valid:
            return angle
        return dataclasses.replace(angle, angle_deg=angle.angle_deg + bias(t_s))

    return bias, corrupt


def walk_figures(recs: list[Any], bias: Any, start_s: float) -> dict[str, Any]:
    """A walk's figures from its cycle records: the bias of the first rejected sample, the
    largest bias of a sample the controller used before the fault, the time to the fault and
    the first warning's cause."""
    fault = next((r.t_s for r in recs if r.t_s >= start_s and r.mode.value == "fault"),
                 math.inf)
    used = [abs(bias(r.t_s)) for r in recs if r.ran and not r.held and r.t_s < fault]
    first = next((abs(bias(r.t_s)) for r in recs if r.t_s >= start_s and r.held), math.nan)
    causes = [e.cause for r in recs if r.t_s >= start_s for e in r.events
              if e.level in ("warning", "error")]
    return {"first_rejected_bias_deg": first, "max_used_bias_deg": max(used, default=0.0),
            "fault_after_s": fault - start_s, "cause": causes[0] if causes else ""}


def walk(rate: float, start_s: float, plant: str, ctrl: str, model: Any) -> dict[str, Any]:
    """One run of the 0.1 Hz sine with a bias walking ``rate`` deg/cycle from ``start_s``."""
    loaded = config_for(plant, ctrl)
    ref = references.Reference("sine", 0.1)
    controller = build_controller(controller_cfg(ctrl), model=model)
    clock = SimClock(wall_epoch_ns=0)
    devs = devices(loaded, SimOptions(plant_params=plant_params(plant)), clock)
    cfg = cycle_config(loaded, controller, ref)
    bias, corrupt = walking_bias(rate, start_s)
    recs: list[Any] = []
    run_lockstep(cfg, devs, start_s + 3.0, 0.02, on_cycle=lambda rec, *_: recs.append(rec),
                 corrupt=corrupt)
    return {"rate": rate, "start_s": start_s, "plant": plant, "controller": ctrl,
            **walk_figures(recs, bias, start_s)}


def main_walks(args: argparse.Namespace, model: Any) -> int:
    rows = []
    for plant in args.plants.split(","):
        for ctrl in args.controllers.split(","):
            for rate in (float(r) for r in args.walks.split(",")):
                for sign in (1.0, -1.0):
                    for i in range(args.starts):
                        row = walk(sign * rate, 10.0 + 10.0 * i / args.starts, plant, ctrl,
                                   model)
                        rows.append(row)
                        print(f"{plant:8s} {ctrl:12s} walk {row['rate']:+5.2f} deg/cycle from "
                              f"{row['start_s']:5.2f} s: first rejected at bias "
                              f"{row['first_rejected_bias_deg']:5.2f}, largest used "
                              f"{row['max_used_bias_deg']:5.2f} deg, fault after "
                              f"{row['fault_after_s']:.2f} s ({row['cause']})", flush=True)
    for plant in args.plants.split(","):
        for ctrl in args.controllers.split(","):
            for rate in (float(r) for r in args.walks.split(",")):
                sel = [r for r in rows if abs(r["rate"]) == rate and r["plant"] == plant
                       and r["controller"] == ctrl]
                caught = sum(r["max_used_bias_deg"] < 5.0 for r in sel)
                worst = max(r["max_used_bias_deg"] for r in sel)
                print(f"{plant} {ctrl} {rate:g} deg/cycle: caught before 5 deg in {caught}/"
                      f"{len(sel)}; largest bias used {worst:.1f} deg")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="nominal,hot,weak,lag")
    ap.add_argument("--controllers", default="iismc,iismc-tuned,pi")
    ap.add_argument("--json", type=pathlib.Path, default=None)
    ap.add_argument("--walks", default="", help="walk rates, deg/cycle (comma-separated)")
    ap.add_argument("--starts", type=int, default=4, help="walk start times per rate and sign")
    ap.add_argument("--safety", default="", help="safety overrides, e.g. drift_limit_deg=4")
    ap.add_argument("--commissioned-window", action="store_true",
                    help="per plant and controller, the window limit commissioning would set "
                         "(from a run of its validation reference without bias)")
    args = ap.parse_args()
    for item in filter(None, args.safety.split(",")):
        key, _, value = item.partition("=")
        SAFETY[key.strip()] = int(value) if key.strip().endswith("_cycles") else float(value)
    model = hrnn.load(shipped.data_file("hrnn-default.json"))
    if args.commissioned_window:
        for plant in args.plants.split(","):
            for ctrl in args.controllers.split(","):
                WINDOW[plant, ctrl] = commissioned_window(plant, ctrl, model)
                print(f"{plant:8s} {ctrl:12s} commissioned window limit "
                      f"{WINDOW[plant, ctrl]:.2f} deg", flush=True)
    if args.walks:
        return main_walks(args, model)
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
