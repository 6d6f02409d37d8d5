"""``smactl bandwidth``: the sine bandwidth of the single tendon and of the antagonistic pair.

Argparse and printing around ``controller.workflows.bandwidth`` (issue 16's target: the
highest frequency at which a 20° sine's RMS error over the second period stays ≤ 1°, the single
tendon about 35°, the pair about 0°, both at the same per-tendon voltage limit).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from typing import Any

from smactl.controller.cli import argtypes
from smactl.controller.cli.jsonout import JSON_HELP, write_json


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "bandwidth", help="sine bandwidth: the single tendon vs the antagonistic pair (lockstep)"
    )
    p.add_argument("--freqs", default=None, metavar="F1,F2,...",
                   help="frequencies to try, Hz, rising (default: 0.02 ... 0.3)")
    p.add_argument("--amplitude", type=argtypes.positive, default=20.0, help="sine amplitude, °")
    p.add_argument("--limit", type=argtypes.positive, default=1.0,
                   help="RMS error bound over the second period, °")
    p.add_argument("--v-max", type=argtypes.positive, default=4.0, dest="v_max",
                   help="per-tendon voltage limit, V")
    p.add_argument("--bias-temp", type=float, default=None, dest="bias_temp",
                   help="the pair's co-contraction bias temperature, °C (default 49; "
                        "20 = the ambient: no bias)")
    p.add_argument("--assist", type=float, default=1.0,
                   help="share of the active tendon's unmet cooling demand the idle one heats")
    p.add_argument("--single-centre", type=float, default=None, dest="single_centre",
                   help="the single tendon's sine centre, ° (default 35, the middle of its "
                        "model's 0-70°)")
    p.add_argument("--only", choices=("single", "pair"), default=None, help="one sweep only")
    p.add_argument("--tuned", action="store_true",
                   help="each plant's tuned gains (config/tuned-gains.yaml's IISMC, "
                        "config/tuned-gains-pair.yaml's pair-iismc) instead of the defaults")
    p.add_argument("--all", action="store_true",
                   help="run every frequency (default: stop each sweep at its first failure)")
    p.add_argument("--json", type=pathlib.Path, default=None, help=JSON_HELP)
    p.add_argument("--plot", type=pathlib.Path, default=None, help="PNG: error vs frequency")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from smactl.controller.workflows import bandwidth as wb

    opts = wb.BandwidthOptions(amplitude_deg=args.amplitude, limit_deg=args.limit,
                               v_max_volts=args.v_max, assist=args.assist,
                               stop_after_fail=not args.all, tuned=args.tuned)
    try:
        if args.freqs is not None:
            freqs = tuple(float(f) for f in args.freqs.split(","))
            if not freqs or any(not f > 0 for f in freqs):
                raise ValueError("frequencies must be positive")
            opts = replace(opts, freqs_hz=freqs)
        if args.single_centre is not None:
            opts = replace(opts, single_centre_deg=args.single_centre)
        if args.bias_temp is not None:
            opts = replace(opts, bias_temp_c=args.bias_temp)
        if args.assist < 0:
            raise ValueError("--assist must be >= 0")
    except ValueError as exc:
        print(f"smactl bandwidth: {exc}", file=sys.stderr)
        return 2
    result = wb.bandwidth(opts, single=args.only != "pair", pair=args.only != "single")
    for name, runs in (("single", result.single), ("pair", result.pair)):
        for r in runs:
            print(f"{name:6s} {r.freq_hz:7.3f} Hz  RMS {r.rms_error_deg:6.3f}°  "
                  f"ΣV² {r.mean_v2:6.2f} V²")
    ratio = f"  (pair/single {result.pair_hz / result.single_hz:.2f})" \
        if result.single_hz > 0 else ""
    print(f"bandwidth (RMS ≤ {opts.limit_deg:g}° on a {opts.amplitude_deg:g}° sine): single "
          f"{result.single_hz:g} Hz, pair {result.pair_hz:g} Hz{ratio}")
    if args.json is not None:
        write_json(args.json, result.to_dict())
    if args.plot is not None:
        wb.plot(result, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0
