"""``smactl init DIR``: copy the shipped configs, unit file and udev rule into a folder of yours
(`controller.workflows.init`); prints what it wrote and what to do next."""

from __future__ import annotations

import argparse
import pathlib
import sys
from typing import Any


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "init", help="copy the shipped configs, unit file and udev rule into a folder",
        description="Copy the shipped daemon configs (sim.yaml, hardware.yaml, ...), the HRNN "
                    "model, the Foxglove layout, the udev rule and the systemd unit (filled in "
                    "with this installation's smactl) into DIR, with an empty DIR/logs.")
    p.add_argument("folder", type=pathlib.Path, metavar="DIR",
                   help="destination folder (created if missing)")
    p.add_argument("--force", action="store_true",
                   help="overwrite files that already exist in DIR")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    from smactl.controller.workflows.init import InitError, init_folder, next_steps

    try:
        result = init_folder(args.folder, force=args.force)
    except InitError as exc:
        print(f"smactl init: {exc}", file=sys.stderr)
        return 2
    for path in result.written:
        print(f"wrote {path}")
    print(f"log folder {result.logs}")
    print(next_steps(result))
    return 0
