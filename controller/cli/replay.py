"""`smactl replay FILE`: re-run a log's measurements through its controller.

The work is `controller.runtime.replay`; this module parses, prints and sets the exit status.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import warnings
from typing import Any

from smactl.controller.cli import argtypes
from smactl.controller.cli.jsonout import JSON_HELP, write_json
from smactl.controller.config.configfile import ConfigError
from smactl.controller.runtime.replay import DEFAULT_TOLERANCE_V, replay


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "replay", help="re-run a log's measurements through its controller; compare the volts")
    p.add_argument("file", type=pathlib.Path, help="an MCAP run log")
    p.add_argument("--tolerance", type=argtypes.nonnegative, default=DEFAULT_TOLERANCE_V,
                   help="max |Δ| in volts for the replay to agree (default %(default)g V; "
                        "0: bit for bit, which holds on the machine that wrote the log)")
    p.add_argument("--json", type=pathlib.Path, default=None, metavar="PATH", help=JSON_HELP)
    p.set_defaults(func=_cmd_replay)


def _cmd_replay(args: argparse.Namespace) -> int:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the report carries them
            report = replay(args.file, args.tolerance)
    except (ValueError, ConfigError) as exc:
        print(f"smactl replay: {exc}", file=sys.stderr)
        return 2
    if args.json is not None:
        write_json(args.json, report.as_dict())
    if str(args.json) != "-":
        for w in report.warnings:
            print(f"warning: {w}", file=sys.stderr)
        print(report.summary())
    return 0 if report.identical else 1
