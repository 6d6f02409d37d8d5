"""A user's mistake ends with one line naming the file or option and exit 2, never a traceback;
a closed output pipe ends quietly. Real files, a real pipe and a real bound port."""

from __future__ import annotations

import contextlib
import importlib
import os
import pathlib
import socket
import subprocess
import sys

import pytest
import yaml

cli_main = importlib.import_module("smactl.controller.cli.main")
REPO = pathlib.Path(__file__).resolve().parent.parent
FIXTURE = REPO / "tests" / "fixtures" / "pi-sine-0.1hz.mcap"


@pytest.mark.parametrize("argv", [
    ["demo", "--model", "missing.json", "--periods", "0.1"],
    ["reproduce", "--model", "missing.json"],
])
def test_a_missing_model_names_the_file(argv: list[str], tmp_path: pathlib.Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    argv = [a if a != "missing.json" else str(tmp_path / a) for a in argv]
    assert cli_main.main(argv) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "missing.json") in err and "Traceback" not in err


@pytest.mark.parametrize(("argv", "option"), [
    (["reproduce", "--tracker-latency-ms", "-5"], "--tracker-latency-ms"),
    (["demo", "--periods", "nan"], "--periods"),
    (["proxy", "--mcu", "a", "--link", "b", "--drop", "1.5"], "--drop"),
    (["bench", "loop", "--minutes", "-1"], "--minutes"),
    (["sim", "--config", "x.yaml", "--live", "70000"], "--live"),
])
def test_a_bad_number_is_a_usage_error_naming_the_option(
        argv: list[str], option: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli_main.main(argv)
    assert info.value.code == 2
    assert f"argument {option}" in capsys.readouterr().err


def test_an_unreadable_file_names_it(tmp_path: pathlib.Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """An OSError with a file name reaching main(): one line naming the file, exit 2."""
    folder = tmp_path / "a-folder.json"
    folder.mkdir()
    assert cli_main.main(["demo", "--model", str(folder), "--periods", "0.1"]) == 2
    err = capsys.readouterr().err
    assert str(folder) in err and "Traceback" not in err


def test_a_closed_pipe_ends_quietly() -> None:
    """`smactl log info --json - F | head`: the reader is gone before smactl writes."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    try:
        proc = subprocess.run([sys.executable, "-m", "smactl", "log", "info", "--json",
                               "-", str(FIXTURE)], stdout=write_end, stderr=subprocess.PIPE,
                              text=True, timeout=120, env=env, check=False)
    finally:
        os.close(write_end)
    assert proc.returncode == cli_main.EXIT_SIGPIPE, proc.stderr
    assert proc.stderr == ""


def test_a_second_sim_names_the_port_in_use(tmp_path: pathlib.Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    data = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
    with contextlib.closing(socket.socket()) as busy:
        busy.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        data["tracker"]["port"] = port
        data["mcu"]["port"] = str(tmp_path / "mcu")
        data["controller"]["hrnn_model"] = str(REPO / "config" / "hrnn-default.json")
        data["sim"]["plant"] = str(REPO / "config" / "plant.yaml")
        cfg = tmp_path / "sim.yaml"
        cfg.write_text(yaml.safe_dump(data))
        assert cli_main.main(["sim", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port}" in err and "another `smactl sim`" in err, err
