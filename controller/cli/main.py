"""``smactl``: the one command-line entry point; each subcommand lives in its own module.

The CLI is the imperative shell: subcommands that need the simulator import sim/ lazily.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from controller.config.configfile import ConfigError

# modules whose add_cli(subparsers) adds one or more subcommands; every one is in this package
SUBCOMMAND_MODULES: tuple[str, ...] = (
    "controller.cli.demo",
    "controller.cli.reproduce",
    "controller.cli.tune",
    "controller.cli.bench",
    "controller.cli.train",
    "controller.cli.logs",
    "controller.cli.run",
    "controller.cli.simulate",
    "controller.cli.identify",
    "controller.cli.commission",
    "controller.cli.replay",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="smactl",
        description="Controller stack for SMA-actuated devices (IISMC with an HRNN).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # a subcommand not built yet
                continue
            raise
        module.add_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"smactl: config error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
