"""controller.config.daemon_config: the shipped configs load; bad configs name key and file."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest
import yaml

from controller.config.daemon_config import ConfigError, DaemonConfig, load_daemon_config

REPO = pathlib.Path(__file__).resolve().parent.parent


def write(tmp_path: pathlib.Path, data: dict, name: str = "d.yaml") -> pathlib.Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p


def minimal(tmp_path: pathlib.Path) -> dict:
    """A PI config needs no model file."""
    return {"controller": {"kind": "pi"}, "mcu": {"port": "mcu-link"}}


@pytest.mark.parametrize("name", ["sim.yaml", "hardware.yaml"])
def test_shipped_configs_validate(name: str) -> None:
    loaded = load_daemon_config(REPO / "config" / name, check_files=False)
    assert isinstance(loaded.config, DaemonConfig)
    assert loaded.config.loop.rate_hz == 50
    assert "controller:" in loaded.text


def test_sim_config_points_at_the_sim_pair() -> None:
    loaded = load_daemon_config(REPO / "config" / "sim.yaml", check_files=False)
    cfg = loaded.config
    assert cfg.tracker.host == "127.0.0.1" and cfg.controller.kind == "iismc"
    assert cfg.reference.kind == "sine" and cfg.reference.freq_hz == 0.1
    assert loaded.mcu_port.startswith("/tmp/")
    assert loaded.plant_path == REPO / "config" / "plant.yaml"
    assert loaded.log_folder.resolve() == REPO / "logs"


def test_relative_paths_resolve_against_the_config_folder(tmp_path: pathlib.Path) -> None:
    sub = tmp_path / "cfgdir"
    sub.mkdir()
    (sub / "ref.csv").write_text("time_s,angle_deg\n0,5\n10,25\n")
    data = minimal(tmp_path)
    data["reference"] = {"kind": "csv", "csv": "ref.csv"}
    data["log"] = {"folder": "runs"}
    loaded = load_daemon_config(write(sub, data))
    assert loaded.mcu_port == str(sub / "mcu-link")
    assert loaded.log_folder == sub / "runs"
    assert loaded.reference().angle_deg(5.0) == pytest.approx(15.0)


@pytest.mark.parametrize(
    ("patch", "key", "why"),
    [
        ({"bogus": 1}, "bogus", "unknown key"),
        ({"loop": {"rate_hz": "fast"}}, "loop.rate_hz", "expected a number"),
        ({"loop": {"rate_hz": 0}}, "loop.rate_hz", ">= 1"),
        ({"loop": {"gc_freez": True}}, "loop.gc_freez", "unknown key"),
        ({"tracker": {"port": 70000}}, "tracker.port", "<= 65535"),
        ({"tracker": {"kind": "ndi"}}, "tracker.kind", "must be one of"),
        ({"tracker": {"tip_device": "BaseToTracker"}}, "tracker.tip_device", "must differ"),
        ({"tracker": {"geometry": {"tangent_axis": [1, 0]}}}, "tracker.geometry.tangent_axis",
         "3 items"),
        ({"tracker": {"geometry": {"normal_axis": [1, 0, 0]}}}, "tracker.geometry",
         "perpendicular"),
        ({"mcu": {"port": "x", "baud": 9.5}}, "mcu.baud", "expected an integer"),
        ({"mcu": {"port": "x", "supply_volts": -5}}, "mcu.supply_volts", "> 0"),
        ({"mcu": {"port": "x", "command_timeout_ms": 5}}, "mcu.command_timeout_ms", ">= 20"),
        ({"safety": {"max_stale_cycles": -1}}, "safety.max_stale_cycles", ">= 0"),
        ({"safety": {"rearm": "sometimes"}}, "safety.rearm", "must be one of"),
        ({"safety": {"angle_min_deg": 70}}, "safety.angle_min_deg", "must be <"),
        ({"safety": {"max_jump_deg": True}}, "safety.max_jump_deg", "expected a number"),
        ({"reference": {"kind": "csv"}}, "reference.csv", "required"),
        ({"reference": {"low_deg": 30, "high_deg": 20}}, "reference.low_deg", "<="),
        ({"reference": {"high_deg": 80}}, "reference.high_deg", "outside the safety angle"),
        ({"reference": {"freq_hz": 0}}, "reference.freq_hz", "> 0"),
        ({"controller": {"kind": "pid"}}, "controller.kind", "must be one of"),
        ({"controller": {"kind": "pi", "v_max_volts": 6.0}}, "controller.v_max_volts",
         "exceeds mcu.supply_volts"),
        ({"log": {"compression": "gzip"}}, "log.compression", "must be one of"),
        ({"sim": {"mcu": "qemu"}}, "sim.mcu", "must be one of"),
    ],
)
def test_bad_config_names_file_and_key(tmp_path: pathlib.Path, patch: dict, key: str,
                                       why: str) -> None:
    data = minimal(tmp_path)
    for section, values in patch.items():
        if isinstance(values, dict) and isinstance(data.get(section), dict):
            data[section] = {**data[section], **values}
        else:
            data[section] = values
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_daemon_config(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {key}"), msg
    assert why in msg, msg


def test_missing_model_file_is_named(tmp_path: pathlib.Path) -> None:
    path = write(tmp_path, {"controller": {"kind": "iismc", "hrnn_model": "nope.json"}})
    with pytest.raises(ConfigError, match=r"controller\.hrnn_model: file not found: .*nope\.json"):
        load_daemon_config(path)


def test_missing_file_and_bad_yaml(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_daemon_config(tmp_path / "absent.yaml")
    p = tmp_path / "broken.yaml"
    p.write_text("loop: [rate_hz: 50\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_daemon_config(p)


def test_cli_exits_2_with_the_message(tmp_path: pathlib.Path) -> None:
    path = write(tmp_path, {"loop": {"rate_hz": -3}})
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "run", "--config", str(path)],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )
    assert proc.returncode == 2
    assert f"{path}: loop.rate_hz: must be >= 1" in proc.stderr
