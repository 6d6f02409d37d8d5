"""`smactl run --config FILE`: the 50 Hz control daemon (the work is controller.runtime.daemon)."""

from __future__ import annotations

import argparse
import sys

from smactl.controller.cli import argtypes
from smactl.controller.config.configfile import ConfigError
from smactl.controller.runtime.daemon import EXIT_CONFIG, run_daemon, setup_logging


def _cmd_run(args: argparse.Namespace) -> int:
    setup_logging()
    try:
        return run_daemon(args.config, duration_s=args.duration)
    except ConfigError as exc:
        print(f"smactl run: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG


def add_cli(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    """Add `run --config FILE [--duration S]` to the smactl CLI."""
    p = subparsers.add_parser("run", help="run the 50 Hz control daemon")
    p.add_argument("--config", required=True, help="daemon config YAML (config/sim.yaml, ...)")
    p.add_argument("--duration", type=argtypes.positive, default=None,
                   help="stop after S seconds (overrides reference.duration_s; 0: until stopped)")
    p.set_defaults(func=_cmd_run)
    return p
