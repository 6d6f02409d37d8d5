"""The ``smactl`` command line: every subcommand's argparse lives in this package."""

from smactl.controller.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
