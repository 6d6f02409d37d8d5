"""The CLI's shape: the static command table in controller/cli/main.py says what the modules
register; every option of every (sub)command has a help text; `--json` means one thing."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Iterator

import pytest

cli_main = importlib.import_module("smactl.controller.cli.main")  # the package exports main()


def _subparsers(parser: argparse.ArgumentParser) -> list[argparse._SubParsersAction]:  # type: ignore[type-arg]
    return [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]


def walk(parser: argparse.ArgumentParser, path: str = "smactl"
         ) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """(command path, parser) for the parser and every subcommand below it."""
    yield path, parser
    for sub in _subparsers(parser):
        for name, child in sub.choices.items():
            yield from walk(child, f"{path} {name}")


def test_the_table_says_what_each_module_registers() -> None:
    for module in {c.module for c in cli_main.COMMANDS}:
        parser = argparse.ArgumentParser()
        sub = parser.add_subparsers()
        __import__(module, fromlist=["add_cli"]).add_cli(sub)
        registered = {a.dest: a.help for a in sub._choices_actions}
        table = {c.name: c.help for c in cli_main.COMMANDS if c.module == module}
        assert registered == table, module


def test_only_the_chosen_module_is_loaded() -> None:
    parser = cli_main.build_parser("plot")
    (sub,) = _subparsers(parser)
    assert set(sub.choices) == {c.name for c in cli_main.COMMANDS}
    assert sub.choices["plot"].get_default("func") is not None
    assert sub.choices["demo"].get_default("func") is None  # a stub


def test_every_option_has_help() -> None:
    missing = []
    for path, parser in walk(cli_main.build_parser(full=True)):
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            if not (action.help or "").strip():
                missing.append(f"{path} {'/'.join(action.option_strings) or action.dest}")
    assert not missing, "options without help:\n" + "\n".join(missing)


def test_json_is_a_path_everywhere() -> None:
    flags = []
    for path, parser in walk(cli_main.build_parser(full=True)):
        for action in parser._actions:
            if "--json" in action.option_strings and action.nargs == 0:
                flags.append(path)
    assert not flags, f"--json is a flag (not a path) in: {flags}"


@pytest.mark.parametrize("argv", [["--help"], ["demo", "--help"], ["log", "info", "--help"]])
def test_help_shows_defaults(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli_main.main(argv)
    assert info.value.code == 0
    out = capsys.readouterr().out
    if argv == ["demo", "--help"]:
        assert "(default: 0.05)" in out  # --freq
    assert "usage: smactl" in out
