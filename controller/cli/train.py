"""``smactl train``: fit the HRNN and write a model file the config can point to.

Argparse and printing around ``controller.workflows.train``.

``smactl train --sim`` records the Figure-6-style excitations from the simulated plant and
trains on them; the model shipped in ``config/hrnn-default.json`` was made this way
(``smactl train --sim --method nnls -o config/hrnn-default.json``); the antagonistic pair's
per-tendon models ``config/hrnn-pair-a.json`` and ``-b.json`` with ``smactl train --sim
--pair-tendon a -o config/hrnn-pair-a.json`` (and ``b``). Training from logged
excitation runs (``smactl train LOG…``) reads the ``/angle`` and ``/temperature`` channels
of MCAP logs written by ``smactl identify excite``.

A hardware log has no temperature; it is computed with eq 13 from the logged voltage, which
needs the identified thermal model. It comes from ``--thermal h,gamma,t_inf`` or else from the
log's config (``controller.thermal``); with neither, training stops with an error saying so —
it never falls back to the paper's values. The values used are printed with each log.
``--temperature eq13`` computes it even where a simulated log has the true temperature (to
train as on hardware).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from typing import Any

from smactl.controller.cli import argtypes
from smactl.controller.core import hrnn
from smactl.controller.core.hrnn import DEFAULT_CHI
from smactl.controller.core.thermal import ThermalModel
from smactl.controller.workflows import train as wt


def parse_thermal(text: str) -> ThermalModel:
    """``"h,gamma,t_inf"`` (1/s, K/(s V²), °C) as a validated ThermalModel; ValueError if bad."""
    from smactl.controller.config.configfile import ConfigError, from_mapping

    parts = [x.strip() for x in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"--thermal: expected h,gamma,t_inf (three numbers), got {text!r}")
    try:
        h, g, t = (float(x) for x in parts)
    except ValueError:
        raise ValueError(f"--thermal: expected three numbers h,gamma,t_inf, got {text!r}") from None
    try:
        return from_mapping(ThermalModel, {"h_per_s": h, "gamma_k_per_s_v2": g, "t_inf_c": t},
                            source="--thermal", prefix="thermal")
    except ConfigError as exc:
        raise ValueError(str(exc)) from None


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "train", help="train the HRNN (from the simulated plant, or from logged excitation runs)"
    )
    p.add_argument("logs", nargs="*", type=pathlib.Path, help="MCAP logs of excitation runs")
    p.add_argument("--sim", action="store_true", help="record the excitations from the plant")
    p.add_argument("--pair-tendon", choices=("a", "b"), default=None,
                   help="with --sim: one tendon of the antagonistic pair (config/plant-pair.yaml),"
                   " the other at the antagonistic IISMC's bias temperature")
    p.add_argument("--method", choices=("nnls", "lm"), default="nnls",
                   help="nnls: the convex problem in c = w² ≥ 0 (a global optimum); lm: "
                        "Levenberg-Marquardt on the weights w (the paper's way)")
    p.add_argument("--chi", type=argtypes.positive, default=DEFAULT_CHI,
                   help="χ, the sigmoids' slope per unit of normalised temperature")
    p.add_argument("--epochs", type=argtypes.positive_int, default=65, help="LM epochs (paper: 65)")
    p.add_argument("--dt", type=argtypes.positive, default=0.02,
                   help="sample period of the data, s")
    p.add_argument("--thermal", default=None, metavar="H,GAMMA,T_INF",
                   help="the identified eq-13 model for logs without a temperature, e.g. "
                   "0.637,2.47,20 (default: the log's controller.thermal; never guessed)")
    p.add_argument("--temperature", choices=("auto", "eq13"), default="auto",
                   help="auto: the log's true temperature when it has one, else eq 13; "
                   "eq13: always eq 13 (as on hardware)")
    p.add_argument("-o", "--output", type=pathlib.Path, required=True, help="model file to write")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    if args.sim == bool(args.logs):
        print("smactl train: give either --sim or one or more MCAP logs", file=sys.stderr)
        return 2
    if args.pair_tendon is not None and not args.sim:
        print("smactl train: --pair-tendon needs --sim", file=sys.stderr)
        return 2
    if args.sim and args.pair_tendon is not None:
        data = wt.train_from_pair(args.pair_tendon, dt_s=args.dt)
    elif args.sim:
        data = wt.train_from_sim(args.dt)
    else:
        try:
            thermal = None if args.thermal is None else parse_thermal(args.thermal)
            data = wt.train_from_logs(args.logs, thermal, args.temperature)
        except ValueError as exc:
            print(f"smactl train: {exc}", file=sys.stderr)
            return 2
        for line in data.notes:
            print(line, file=sys.stderr)
    train_data, test_data, source = data.train, data.test, data.source
    print(
        f"training on {train_data.temp_c.size} samples, testing on {test_data.temp_c.size}",
        file=sys.stderr,
    )
    model, report = wt.train(
        train_data, test_data, args.method, args.chi, args.epochs, args.dt, source
    )
    print(wt.format_report(report))
    hrnn.save(model, args.output)
    print(f"wrote {args.output}")
    return 0
