"""Measure the safety filter's model check on the antagonistic pair (issue 16).

    python benchmarks/measure_pair_filter.py [--plants nominal,heldout,cold,sleeve4]
        [--controller pair-iismc] [--json out.json]
    python benchmarks/measure_pair_filter.py --walks 0.25,0.5,1,2,4 [--starts 4] [--no-model]

Lockstep runs (no wall clock) through the one cycle with config/sim-pair.yaml (its controller,
tracker noise and safety section) of the bidirectional Table 2 (±20° about 0, two periods each
from the cold straight beam) on: the nominal pair (config/plant-pair.yaml), both tendons
h × 0.98 γ × 1.02 ("heldout", the fight's held-out plant), T∞ −2 K ("cold", a tuning plant), and
both tendons in the PTFE sleeve × 4 ("sleeve4": the controller's eq-13 models are wrong
there). Per run: faults, warning causes, the model check's innovation ν = θm − θ̂ (RMS, largest
|ν|) and the largest two-sided CUSUM statistic of ν (the filter's drift check, with the
config's allowance).

``--walks RATES``: instead, a bias walking RATE deg/cycle (both signs, up to 30°) added to the
tracker's angle from each of ``--starts`` start times over the second period of the 0.1 Hz
sine on the nominal pair; per run, the bias of the first rejected sample and the largest bias
of a sample the controller used before the fault (the figure to compare: below 5° is
"caught before 5°"). ``--no-model``: the same with the model check off (the rate bound alone,
as for the pair before it had a model check); ``--commissioned-window`` (walks or plants): with the
window check at the limit pair commissioning would set (from its validation run's largest
window sum on the nominal pair).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys
from collections import Counter
from collections.abc import Sequence
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

from benchmarks.measure_filter import cusum_max, walk_figures, walking_bias

PLANTS = ("nominal", "heldout", "cold", "sleeve4")


def pair_plant(name: str) -> Any:
    from smactl.controller.workflows import pair_fight as pf

    if name == "nominal":
        return pf.nominal_params()
    if name == "heldout":
        return pf.perturbed_params("h=0.98,gamma=1.02")
    if name == "cold":
        return pf.perturbed_params("t_inf=-2")
    if name == "sleeve4":
        from benchmarks.pair_two_node import sleeved_pair

        return sleeved_pair(4.0)
    raise ValueError(f"unknown plant {name!r}: one of {', '.join(PLANTS)}")


def loaded_config(model_check: bool = True, window_limit_deg: float = 0.0) -> Any:
    """config/sim-pair.yaml, with the model check off (``model_check`` False) or the window
    check at ``window_limit_deg`` (0: as shipped, off)."""
    from smactl.controller.config import shipped
    from smactl.controller.workflows.simrun import load_sim_config

    loaded = load_sim_config(shipped.data_file("sim-pair.yaml"))
    changes: dict[str, float] = {}
    if not model_check:
        changes["model_noise_deg"] = 0.0
    if window_limit_deg > 0:
        changes["drift_window_limit_deg"] = window_limit_deg
    if not changes:
        return loaded
    safety = dataclasses.replace(loaded.config.safety, **changes)
    return dataclasses.replace(loaded, config=dataclasses.replace(loaded.config, safety=safety))


def commissioned_window_deg() -> float:
    """``safety.drift_window_limit_deg`` as pair commissioning sets it: from the window peak of
    its validation reference (the 0.05 Hz sine ±20°, two periods) on the nominal pair."""
    from smactl.controller.runtime.safety import window_limit_deg

    result, _ = _lockstep(loaded_config(), "sine", 0.05, "nominal", 40.0)
    peak = result.window_peak_deg
    return window_limit_deg(peak) if peak > 0 else 0.0


def _lockstep(loaded: Any, kind: str, freq: float, plant: str, duration_s: float,
              corrupt: Any = None) -> tuple[Any, list[Any]]:
    from smactl.controller.config.controller_config import build_controller
    from smactl.controller.core import references
    from smactl.controller.runtime.clock import SimClock
    from smactl.controller.runtime.lockstep import run_lockstep
    from smactl.controller.workflows.pair_fight import PAIR_HIGH_DEG, PAIR_LOW_DEG
    from smactl.controller.workflows.simrun import SimOptions, cycle_config, devices
    from smactl.sim.plant.pair import PairPlant

    params = pair_plant(plant)
    ref = references.Reference(kind, freq, PAIR_LOW_DEG, PAIR_HIGH_DEG)  # type: ignore[arg-type]
    controller = build_controller(loaded.config.controller, loaded.path.parent)
    clock = SimClock(wall_epoch_ns=0)
    devs = devices(loaded, SimOptions(plant=lambda: PairPlant(params)), clock)
    recs: list[Any] = []
    result = run_lockstep(cycle_config(loaded, controller, ref), devs, duration_s, 0.02,
                          on_cycle=lambda rec, *_: recs.append(rec), corrupt=corrupt)
    return result, recs


def run(kind: str, freq: float, plant: str, window_deg: float = 0.0) -> dict[str, Any]:
    loaded = loaded_config(window_limit_deg=window_deg)
    period = 1.0 / freq
    result, recs = _lockstep(loaded, kind, freq, plant, 2.0 * period)
    nu = np.array([r.angle.angle_deg - r.predicted_deg for r in recs])
    nu = nu[np.isfinite(nu)]
    causes = Counter(e.cause for r in recs for e in r.events if e.level in ("warning", "error"))
    return {"reference": f"{kind} {freq:g}", "plant": plant, "faults": result.faults,
            "events": dict(causes), "checked": int(nu.size),
            "nu_rms_deg": float(np.sqrt(np.mean(nu ** 2))) if nu.size else math.nan,
            "nu_max_deg": float(np.abs(nu).max()) if nu.size else math.nan,
            "cusum_max_deg": cusum_max(nu, loaded.config.safety.drift_allowance_deg),
            "rms_error_deg": result.rms_error_deg(period, 2 * period)}


def walk(rate: float, start_s: float, model_check: bool, window_deg: float = 0.0
         ) -> dict[str, Any]:
    bias, corrupt = walking_bias(rate, start_s)
    _, recs = _lockstep(loaded_config(model_check, window_deg), "sine", 0.1, "nominal",
                        start_s + 3.0, corrupt)
    return {"rate": rate, "start_s": start_s, "model_check": model_check,
            "window_limit_deg": window_deg, **walk_figures(recs, bias, start_s)}


def main(argv: Sequence[str] | None = None) -> int:
    from smactl.controller.workflows.pair_fight import REFERENCES

    ap = argparse.ArgumentParser(prog="python benchmarks/measure_pair_filter.py",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default=",".join(PLANTS))
    ap.add_argument("--walks", default="", help="bias rates, deg/cycle (the walk study)")
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--no-model", action="store_true", help="walks with the model check off")
    ap.add_argument("--commissioned-window", action="store_true",
                    help="the window check as pair commissioning would set it")
    ap.add_argument("--json", type=pathlib.Path, default=None)
    args = ap.parse_args(argv)
    rows = []
    try:
        window = commissioned_window_deg() if args.commissioned_window else 0.0
        if window:
            print(f"window check at {window:.2f}° (from the validation run's peak)")
        if args.walks:
            for rate in (float(r) for r in args.walks.split(",")):
                for sign in (1.0, -1.0):
                    for i in range(args.starts):
                        row = walk(sign * rate, 10.0 + 10.0 * i / args.starts,
                                   not args.no_model, window)
                        rows.append(row)
                        print(f"walk {row['rate']:+g} deg/cycle from {row['start_s']:.1f} s: "
                              f"first rejected at {row['first_rejected_bias_deg']:.2f}°, "
                              f"used up to {row['max_used_bias_deg']:.2f}°, fault after "
                              f"{row['fault_after_s']:.2f} s ({row['cause']})", flush=True)
        else:
            for plant in args.plants.split(","):
                pair_plant(plant)
                for kind, freq in REFERENCES:
                    row = run(kind, freq, plant, window)
                    rows.append(row)
                    print(f"{plant} {row['reference']}: faults {row['faults']}, events "
                          f"{row['events']}, |ν| max {row['nu_max_deg']:.2f}°, RMS "
                          f"{row['nu_rms_deg']:.2f}°, CUSUM max {row['cusum_max_deg']:.2f}°, "
                          f"tracking {row['rms_error_deg']:.3f}°", flush=True)
    except ValueError as exc:
        print(f"measure_pair_filter: {exc}", file=sys.stderr)
        return 2
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
