"""The antagonistic pair's co-contraction bias against its power (issue 16, item 2).

    python benchmarks/pair_bias_tradeoff.py [--tuned config/tuned-gains-pair.yaml] \\
        [--biases 20,35,42,46,49,52,55] [--seeds 2] [--json out.json] \\
        [--plot docs/figures/pair_bias_tradeoff.png]

For each bias temperature: the tuned antagonistic IISMC with ``bias_temp_c`` set to it and the
tuned PI pair with ``bias_volts`` set to the same bias as a steady voltage (20 °C = T∞: no
bias), over the bidirectional Table 2 on the nominal pair
(``controller.workflows.pair_tradeoff``): mean RMS error of the six references against their
mean Σ V² (V² = W·Ω: the plant files carry no wire resistance), each with its 95 % interval
over the tracker-noise seeds (config/sim.yaml's sim.seed + 0 … N − 1). Lockstep, one process.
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

DEFAULT_BIASES_C = (20.0, 35.0, 42.0, 46.0, 49.0, 52.0, 55.0)


def main(argv: list[str] | None = None) -> int:
    from smactl.controller.workflows import pair_fight as pf
    from smactl.controller.workflows import pair_tradeoff as pt
    from smactl.controller.workflows.reproduce import noise_seeds

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tuned", nargs="+", type=pathlib.Path, default=[pf.TUNED_GAINS_PAIR])
    ap.add_argument("--biases", default=",".join(f"{b:g}" for b in DEFAULT_BIASES_C),
                    help="bias temperatures, °C")
    ap.add_argument("--seeds", type=int, default=2, help="tracker-noise seeds")
    ap.add_argument("--no-pi", action="store_true", help="the IISMC only")
    ap.add_argument("--json", type=pathlib.Path, default=None)
    ap.add_argument("--plot", type=pathlib.Path, default=None)
    args = ap.parse_args(argv)
    biases = [float(b) for b in args.biases.split(",")]
    tuned = pf.load_tuned(args.tuned, require=("pair-iismc",) if args.no_pi else pf.KINDS)
    seeds = noise_seeds(args.seeds)
    t0 = time.monotonic()
    points = pt.bias_sweep(tuned["pair-iismc"][0],
                           None if args.no_pi else tuned["pair-pi"][0], biases, seeds)
    wall = time.monotonic() - t0
    print(f"{'controller':11s} {'bias °C':>7s} {'bias V':>6s} | {'RMS error (°)':>15s} | "
          f"{'mean ΣV² (V²)':>15s}")
    for p in points:
        e, v = p.rms_error_deg, p.mean_v2
        hw_e = "—" if e.n < 2 else f"{e.half_width:.3f}"
        hw_v = "—" if v.n < 2 else f"{v.half_width:.2f}"
        print(f"{p.controller:11s} {p.bias_temp_c:7g} {p.bias_volts:6.2f} | "
              f"{e.mean:7.3f} ± {hw_e:>5s} | {v.mean:7.2f} ± {hw_v:>5s}")
    print(f"{len(points) * len(seeds) * len(pf.REFERENCES)} runs, {wall:.0f} s")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "command": "python benchmarks/pair_bias_tradeoff.py " + " ".join(argv or sys.argv[1:]),
            "tuned": [str(p) for p in args.tuned], "seeds": seeds, "wall_s": round(wall, 1),
            "references": "Table 2 at +-20 deg about 0 (controller.workflows.pair_fight)",
            "power": "mean sum V^2, V^2 = W x ohm (no resistance in the plant files)",
            "points": [p.as_dict() for p in points]}, indent=2))
        print(f"wrote {args.json}", file=sys.stderr)
    if args.plot is not None:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        pt.plot(points, args.plot, f"pair: bias vs power, bidirectional Table 2, "
                                   f"{len(seeds)} seed(s), tuned gains")
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
