"""Measure the antagonistic plant (sim.plant.pair) on the shipped config/plant-pair.yaml.

Figures for docs/plant.md ("The antagonistic pair"):

- the steady angle against one tendon's voltage, the other cold (and the single tendon's);
- the return after A is held at ``--volts`` until steady and switched off: the time to half
  and to a tenth of the held angle with A cooling alone, with B heated at 4 V and at the 5 V
  supply from cold, and with B biased (held at ``--bias`` V while A holds) then heated;
- the single tendon's return from the same voltage and from 3.25 V (about the pair's angle at
  4 V) for comparison, and the pair's speed (× real time).

    python benchmarks/measure_pair.py [--volts 4.0] [--bias 3.0] [--json out.json]

Times are on the sample grid of ``--dt`` (default 5 ms) at the end of the first sample at or
below the level.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

from smactl.sim.plant import hem
from smactl.sim.plant.pair import PairPlant, load_pair_params, simulate_pair

HOLD_S = 20.0
AFTER_S = 6.0
SINGLE_MATCHED_VOLTS = 3.25  # the single tendon's steady angle there (26°) ≈ the pair's at 4 V


def first_at_or_below(angles: np.ndarray, level: float, dt: float) -> float | None:
    hit = np.nonzero(angles <= level)[0]
    return round(float((hit[0] + 1) * dt), 4) if hit.size else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--volts", type=float, default=4.0, help="A's holding voltage")
    ap.add_argument("--bias", type=float, default=3.0, help="B's bias while A holds, V")
    ap.add_argument("--dt", type=float, default=0.005, help="sample period, s")
    ap.add_argument("--json", type=pathlib.Path, help="also write the figures here")
    args = ap.parse_args(argv)
    params = load_pair_params()
    single = hem.load_plant_params()
    dt = args.dt
    n_hold, n_after = round(HOLD_S / dt), round(AFTER_S / dt)
    out: dict[str, object] = {"dt_s": dt, "hold_volts": args.volts, "bias_volts": args.bias}

    steady = {}
    for v in (2.5, 3.0, 3.25, 3.5, 4.0, 4.5, 5.0):
        temps, th, _ = simulate_pair(params, np.full(n_hold, v), np.zeros(n_hold), dt)
        _, th_b, _ = simulate_pair(params, np.zeros(n_hold), np.full(n_hold, v), dt)
        _, th_s, _ = hem.simulate(single, np.full(n_hold, v), dt)
        steady[f"{v:g}"] = {"temp_c": round(float(temps[-1, 0]), 2),
                            "pair_a_deg": round(float(th[-1]), 3),
                            "pair_b_deg": round(float(th_b[-1]), 3),
                            "single_deg": round(float(th_s[-1]), 3)}
    out["steady"] = steady

    returns = {}
    for name, (hold_b, after_b) in {
        "alone": (0.0, 0.0),
        "b_4v": (0.0, 4.0),
        "b_5v": (0.0, 5.0),
        f"b_bias_{args.bias:g}v_then_4v": (args.bias, 4.0),
        f"b_bias_{args.bias:g}v_then_5v": (args.bias, 5.0),
    }.items():
        _, th, held = simulate_pair(params, np.full(n_hold, args.volts),
                                    np.full(n_hold, hold_b), dt)
        th0 = float(th[-1])
        _, th2, _ = simulate_pair(params, np.zeros(n_after), np.full(n_after, after_b), dt, held)
        returns[name] = {"held_deg": round(th0, 3),
                         "half_s": first_at_or_below(th2, 0.5 * th0, dt),
                         "tenth_s": first_at_or_below(th2, 0.1 * th0, dt),
                         "end_deg": round(float(th2[-1]), 3)}
    out["return_pair"] = returns
    singles = {}
    for v in sorted({args.volts, SINGLE_MATCHED_VOLTS}):  # the same voltage; a similar angle
        _, th, held = hem.simulate(single, np.full(n_hold, v), dt)
        _, th2, _ = hem.simulate(single, np.zeros(n_after), dt, held)
        singles[f"{v:g}"] = {"held_deg": round(float(th[-1]), 3),
                             "half_s": first_at_or_below(th2, 0.5 * th[-1], dt),
                             "tenth_s": first_at_or_below(th2, 0.1 * th[-1], dt)}
    out["return_single"] = singles

    plant = PairPlant(params)
    n = 1000
    start = time.perf_counter()
    for k in range(n):
        plant.step(3.5 + 0.5 * np.sin(0.01 * k), 0.5, 0.02)
    out["pair_x_real_time"] = round(n * 0.02 / (time.perf_counter() - start), 1)

    print(json.dumps(out, indent=2))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
