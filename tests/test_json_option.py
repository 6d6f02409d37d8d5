"""`--json -` means stdout in every command (controller.cli.jsonout): none writes a file "-"."""

from __future__ import annotations

import ast
import json
import pathlib

import pytest

CLI = pathlib.Path(__file__).resolve().parent.parent / "controller" / "cli"


def test_no_command_writes_its_json_by_hand() -> None:
    """Every --json goes through write_json (a hand-written args.json.write_text made a file
    named '-' in the working folder for `smactl demo --json -`)."""
    bad = []
    for p in sorted(CLI.glob("*.py")):
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Attribute) and node.attr == "write_text"
                    and isinstance(node.value, ast.Attribute) and node.value.attr == "json"):
                bad.append(f"{p.name}:{node.lineno}")
    assert not bad, bad


def test_demo_json_dash_prints_to_stdout(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    from smactl.controller.cli.main import main

    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--controller", "pi", "--periods", "0.1", "--logs", str(tmp_path / "l"),
                 "--json", "-"]) == 0
    out = capsys.readouterr().out
    doc = json.loads(out[out.index("{"):])
    assert doc["controller"] == "pi" and "rms_error_deg" in doc
    assert not (tmp_path / "-").exists()
