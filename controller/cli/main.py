"""``smactl``: the one command-line entry point; each subcommand lives in its own module.

The CLI is the imperative shell. ``smactl --help`` and the parsing of a command line must not
wait for numpy and scipy, so the top-level parser is built from a static table (`COMMANDS`: each
subcommand's name, the module whose ``add_cli(subparsers)`` adds it, and its one-line help) and
only the chosen subcommand's module is imported. tests/test_cli_help.py checks that the table
says what the modules register. To add or remove a command, edit `COMMANDS` only.

Errors a user can cause end with one line on stderr and exit 2, never a traceback: a bad
config (ConfigError), a missing or unreadable file (OSError naming it), an unusable HRNN model
file, a bad MCAP log. A closed output pipe (``smactl log info F | head``) ends quietly (exit
141, as a program killed by SIGPIPE); Ctrl-C ends with exit 130.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from dataclasses import dataclass

EXIT_USAGE = 2
EXIT_SIGPIPE = 141
EXIT_INTERRUPT = 130


@dataclass(frozen=True)
class Command:
    name: str
    module: str  # its add_cli(subparsers) adds this command (and maybe others)
    help: str


COMMANDS: tuple[Command, ...] = (
    Command("init", "smactl.controller.cli.init",
            "copy the shipped configs, unit file and udev rule into a folder"),
    Command("demo", "smactl.controller.cli.demo",
            "simulated closed-loop run (lockstep): prints the error, writes MCAP + PNG"),
    Command("reproduce", "smactl.controller.cli.reproduce",
            "the paper's Table 2 in simulation: IISMC vs PI on six references"),
    Command("tune", "smactl.controller.cli.tune",
            "tune a controller's gains on a twin plant (differential evolution)"),
    Command("twin", "smactl.controller.cli.tune",
            "commission a twin plant model from identification data"),
    Command("bandwidth", "smactl.controller.cli.bandwidth",
            "sine bandwidth: the single tendon vs the antagonistic pair (lockstep)"),
    Command("bench", "smactl.controller.cli.bench",
            "check this PC: the 50 Hz daemon loop against the simulated bench"),
    Command("train", "smactl.controller.cli.train",
            "train the HRNN (from the simulated plant, or from logged excitation runs)"),
    Command("plot", "smactl.controller.cli.logs",
            "draw a run log like the paper's Figure 12 (PNG)"),
    Command("log", "smactl.controller.cli.logs", "inspect and recover MCAP run logs"),
    Command("run", "smactl.controller.cli.run", "run the 50 Hz control daemon"),
    Command("sim", "smactl.controller.cli.simulate",
            "simulated bench: plant + MCU on a pty + tracker server"),
    Command("proxy", "smactl.controller.cli.simulate",
            "fault-injection proxy between host and MCU serial ports"),
    Command("virtual-mcu", "smactl.controller.cli.simulate",
            "the virtual MCU alone on a pty (protocol v2, byte-identical to the firmware); "
            "prints its PWM changes"),
    Command("identify", "smactl.controller.cli.identify",
            "open-loop identification runs: step, ramp (h, γ), excite (HRNN data)"),
    Command("commission", "smactl.controller.cli.commission",
            "a new beam from nothing to a validated model and gains (guided)"),
    Command("replay", "smactl.controller.cli.replay",
            "re-run a log's measurements through its controller; compare the volts"),
)


def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("smactl")
    except PackageNotFoundError:
        return "unknown (not installed)"


class _DefaultsFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, unless the default is None/False (nothing
    to say) or the help already names it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if ("default" in text.lower() or default is None or default is False
                or default is argparse.SUPPRESS or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose help shows defaults; its subparsers are Parsers too."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]


class _VersionAction(argparse.Action):
    """--version, reading the installed metadata only when asked (not on every start)."""

    def __init__(self, option_strings: list[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        parser.exit(message=f"smactl {version()}\n")


def _chosen(argv: list[str]) -> str | None:
    """The subcommand named on the command line (the first word that is not an option)."""
    for word in argv:
        if word == "--":
            return None
        if not word.startswith("-"):
            return word
    return None


def build_parser(command: str | None = None, *, full: bool = False) -> argparse.ArgumentParser:
    """The parser with `command`'s module loaded (or every module with `full`, for tests);
    every other command is a stub with its name and help, enough for the top-level --help."""
    parser = Parser(
        prog="smactl",
        description="Controller stack for SMA-actuated devices (IISMC with an HRNN).",
    )
    parser.add_argument("--version", action=_VersionAction,
                        help="print the installed smactl version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {c.module for c in COMMANDS if full or c.name == command}
    for c in COMMANDS:
        if c.module in modules:
            continue
        sub.add_parser(c.name, help=c.help, add_help=False)  # a stub: never parsed
    for name in sorted(modules, key=[c.module for c in COMMANDS].index):
        importlib.import_module(name).add_cli(sub)
    return parser


def _user_error(exc: BaseException) -> str | None:
    """The one-line message for an error a user can cause, or None for a bug (traceback)."""
    configfile = sys.modules.get("smactl.controller.config.configfile")  # not imported here: slow
    if configfile is not None and isinstance(exc, configfile.ConfigError):
        return f"config error: {exc}"
    if isinstance(exc, OSError) and exc.filename is not None:
        what = exc.strerror or str(exc)
        names = f"{exc.filename}" + (f" -> {exc.filename2}" if exc.filename2 else "")
        return f"{names}: {what}"
    # error classes of modules that are already loaded (importing them here would be slow)
    for module, cls in (("smactl.controller.core.hrnn", "HrnnModelError"),
                        ("smactl.controller.runlog.mcapscan", "NotMcapError"),
                        ("smactl.controller.runlog.mcapscan", "DamagedLogError"),
                        ("smactl.controller.runlog.folderlock", "FolderLockedError"),
                        ("smactl.controller.runlog.folderlock", "FileInUseError"),
                        ("smactl.controller.runlog.datasets", "ThermalModelMissingError"),
                        ("smactl.sim.devices.simavr_mcu", "SimavrError"),
                        ("smactl.drivers.mcu.errors", "McuLinkError")):
        loaded = sys.modules.get(module)
        if loaded is not None and isinstance(exc, getattr(loaded, cls)):
            return str(exc)
    return None


def _quiet_broken_pipe() -> int:
    """stdout's reader went away: point stdout at /dev/null so the final flush stays silent."""
    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return EXIT_SIGPIPE


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(_chosen(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # inside the try: a closed pipe shows here, not at exit
        return code
    except KeyboardInterrupt:
        return EXIT_INTERRUPT
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except Exception as exc:
        message = _user_error(exc)
        if message is None:
            raise
        with contextlib.suppress(BrokenPipeError):
            print(f"smactl {args.command}: {message}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
