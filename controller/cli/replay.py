"""`smactl replay FILE`: re-run a log's measurements through its controller.

The work is `controller.runtime.replay`; this module parses, prints and sets the exit status.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import warnings
from typing import Any

from controller.config.configfile import ConfigError
from controller.runtime.replay import DEFAULT_TOLERANCE_V, replay


def _tolerance(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"--tolerance: a volts value >= 0, got {text!r}")
    return value


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "replay", help="re-run a log's measurements through its controller; compare the volts")
    p.add_argument("file", type=pathlib.Path, help="an MCAP run log")
    p.add_argument("--tolerance", type=_tolerance, default=DEFAULT_TOLERANCE_V,
                   help="max |Δ| in volts for the replay to agree (default %(default)g V; "
                        "0: bit for bit, which holds on the machine that wrote the log)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_cmd_replay)


def _cmd_replay(args: argparse.Namespace) -> int:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the report carries them
            report = replay(args.file, args.tolerance)
    except (ValueError, ConfigError) as exc:
        print(f"smactl replay: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        for w in report.warnings:
            print(f"warning: {w}", file=sys.stderr)
        print(report.summary())
    return 0 if report.identical else 1
