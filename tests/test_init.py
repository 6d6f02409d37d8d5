"""`smactl init DIR` and where logs go: a user's copy resolves against its folder, a shipped
default puts its logs in $SMACTL_LOG_DIR or ./logs, nothing lands inside the package."""

from __future__ import annotations

import importlib
import pathlib

import pytest

from smactl.controller.config import shipped
from smactl.controller.config.configfile import ConfigError
from smactl.controller.config.daemon_config import load_daemon_config, require_writable_log_folder
from smactl.controller.workflows.init import InitError, init_folder

cli_main = importlib.import_module("smactl.controller.cli.main")
REPO = pathlib.Path(__file__).resolve().parent.parent


def test_init_copies_the_shipped_files_with_a_writable_log_folder(tmp_path: pathlib.Path) -> None:
    result = init_folder(tmp_path / "lab", smactl=pathlib.Path("/usr/bin/true"))
    names = {p.name for p in result.written}
    assert {"sim.yaml", "hardware.yaml", "plant.yaml", "hrnn-default.json",
            "foxglove-layout.json", "smactl.service", "99-smactl.rules"} <= names
    assert result.logs == tmp_path / "lab" / "logs" and result.logs.is_dir()
    loaded = load_daemon_config(tmp_path / "lab" / "sim.yaml")  # its model and plant resolve
    assert loaded.log_folder == result.logs
    assert loaded.model_path == tmp_path / "lab" / "hrnn-default.json"
    assert require_writable_log_folder(loaded) == result.logs


def test_init_refuses_to_overwrite_without_force(tmp_path: pathlib.Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "sim.yaml").write_text("mine\n")
    assert cli_main.main(["init", str(tmp_path)]) == 2
    assert f"{tmp_path / 'sim.yaml'}: exists (use --force" in capsys.readouterr().err
    assert (tmp_path / "sim.yaml").read_text() == "mine\n"
    assert cli_main.main(["init", str(tmp_path), "--force"]) == 0
    out = capsys.readouterr().out
    assert f"wrote {tmp_path / 'sim.yaml'}" in out and "next:" in out
    assert (tmp_path / "sim.yaml").read_text() != "mine\n"


def test_init_refuses_a_folder_inside_the_package() -> None:
    with pytest.raises(InitError, match="inside the installed smactl package"):
        init_folder(shipped.data_dir() / "copy")


def test_a_shipped_config_logs_to_the_current_folder(tmp_path: pathlib.Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(shipped.LOG_DIR_ENV, raising=False)
    loaded = load_daemon_config(shipped.data_file("sim.yaml"), check_files=False)
    assert loaded.log_folder == tmp_path / "logs"
    monkeypatch.setenv(shipped.LOG_DIR_ENV, str(tmp_path / "elsewhere"))
    assert loaded.log_folder == tmp_path / "elsewhere"


def test_no_log_folder_inside_the_package(tmp_path: pathlib.Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(shipped.LOG_DIR_ENV, str(shipped.data_dir() / "logs"))
    loaded = load_daemon_config(shipped.data_file("sim.yaml"), check_files=False)
    with pytest.raises(ConfigError, match=r"log\.folder: .*inside the installed smactl package"):
        require_writable_log_folder(loaded)
    assert not (shipped.data_dir() / "logs").exists()
    # a user's config pointing into the package is refused alike
    cfg = tmp_path / "d.yaml"
    cfg.write_text(f"controller: {{kind: pi}}\nlog: {{folder: {REPO / 'controller' / 'x'}}}\n")
    with pytest.raises(ConfigError, match="inside the installed smactl package"):
        require_writable_log_folder(load_daemon_config(cfg))


@pytest.mark.parametrize("source", ["shipped", "copy"])
def test_a_commissioned_config_keeps_the_input_s_log_folder(
        source: str, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """commission writes log.folder absolute, as the input config resolves it (a shipped
    default's: ./logs of where commission ran), so the new config never points into the
    package nor moves its logs with the file."""
    from smactl.controller.config.controller_config import ControllerConfig
    from smactl.controller.workflows.commission import Context, write_config

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(shipped.LOG_DIR_ENV, raising=False)
    if source == "shipped":
        config, expect = shipped.data_file("sim.yaml"), tmp_path / "logs"
    else:
        config = init_folder(tmp_path / "lab").folder / "sim.yaml"
        expect = tmp_path / "lab" / "logs"
    out = tmp_path / "out"
    out.mkdir()
    written = write_config(Context(out=out, config=config, sim=True), ControllerConfig(),
                           shipped.data_file("hrnn-default.json"))
    loaded = load_daemon_config(written)
    assert pathlib.Path(loaded.config.log.folder) == expect  # absolute in the file
    assert loaded.log_folder == expect
    assert loaded.plant_path is not None and loaded.plant_path.is_file()
