"""controller.config.daemon_config: the shipped configs load; bad configs name key and file."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest
import yaml

from smactl.controller.config.daemon_config import ConfigError, DaemonConfig, load_daemon_config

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
        [sys.executable, "-m", "smactl", "run", "--config", str(path)],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )
    assert proc.returncode == 2
    assert f"{path}: loop.rate_hz: must be >= 1" in proc.stderr


# --- hostile input: every bad value is a clear error naming file and key ----------------------

@pytest.mark.parametrize(
    ("text", "key", "why"),
    [
        ("tracker:\n  connect_timeout_s: .inf\n", "tracker.connect_timeout_s", "finite"),
        ("tracker:\n  connect_timeout_s: 1e308\n", "tracker.connect_timeout_s", "<= 3600"),
        ("mcu:\n  connect_timeout_s: 7200\n", "mcu.connect_timeout_s", "<= 3600"),
        ("controller:\n  smc:\n    k_switch: .inf\n", "controller.smc.k_switch", "finite"),
        ("controller:\n  smc:\n    k_switch: 1e12\n", "controller.smc.k_switch", "<= 10000"),
        ("controller:\n  smc:\n    phi: .nan\n", "controller.smc.phi", "finite"),
        ("controller:\n  observer_l: 1e300\n", "controller.observer_l", "<="),
        ("reference:\n  duration_s: .inf\n", "reference.duration_s", "finite"),
        ("loop:\n  status_period_s: 1e308\n", "loop.status_period_s", "<= 3600"),
        ("tracker:\n  geometry:\n    tangent_axis: [1e308, 0, 0]\n",
         "tracker.geometry.tangent_axis[0]", "<= 1000"),
        ("sim:\n  seed: -1\n", "sim.seed", ">= 0"),
        ("tracker:\n  host: " + "a" * 64 + "\n", "tracker.host", "host name"),
        ("tracker:\n  host: 'exa mple'\n", "tracker.host", "host name"),
        ("tracker:\n  base_device: BaseToTrackerIsTooLong\n", "tracker.base_device",
         "1-20 printable ASCII"),
        ("tracker:\n  tip_device: 'Tip\u00e9'\n", "tracker.tip_device", "1-20 printable ASCII"),
        ("log:\n  name_prefix: ../escape\n", "log.name_prefix", "file-name prefix"),
        ("mcu:\n  port: \"/dev/tty\\0\"\n", "mcu.port", "control character"),
        ("loop:\n  rate_hz: 50\nloop:\n  rate_hz: 60\n", "loop", "duplicate key (lines 2 and 4)"),
    ],
)
def test_hostile_values_name_file_and_key(tmp_path: pathlib.Path, text: str, key: str,
                                          why: str) -> None:
    path = tmp_path / "d.yaml"
    path.write_text("controller: {kind: pi}\n" + text if "controller" not in text else text)
    with pytest.raises(ConfigError) as info:
        load_daemon_config(path, check_files=False)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {key}: "), msg
    assert why in msg, msg


def test_yaml_12_floats_accepted_in_the_daemon_config(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "d.yaml"
    path.write_text("controller: {kind: pi}\nsim:\n  position_noise_m: 4e-3\n"
                    "mcu:\n  reply_timeout_s: 8E-3\n  baud: 115200\n")
    cfg = load_daemon_config(path, check_files=False).config
    assert cfg.sim.position_noise_m == 0.004 and cfg.mcu.reply_timeout_s == 0.008
    assert type(cfg.mcu.baud) is int


def _numeric_leaves(cls: type, prefix: str = "") -> list[tuple[str, dict]]:
    import dataclasses
    import typing

    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out += _numeric_leaves(tp, f"{prefix}{f.name}.")
            continue
        args = set(typing.get_args(tp)) | {tp}
        if args & {int, float} and typing.get_origin(tp) is not typing.Literal:
            out.append((f"{prefix}{f.name}", dict(f.metadata)))
    return out


@pytest.mark.parametrize("cls_name", ["DaemonConfig", "PlantParams"])
def test_every_number_has_both_bounds(cls_name: str) -> None:
    """A number without an upper bound is how `.inf` and 1e308 got in: every key needs both."""
    from smactl.sim.plant.params import PlantParams

    cls = {"DaemonConfig": DaemonConfig, "PlantParams": PlantParams}[cls_name]
    leaves = _numeric_leaves(cls)
    assert len(leaves) > 20
    lower, upper = {"min", "exclusive_min"}, {"max", "exclusive_max"}
    unbounded = [k for k, m in leaves if not (lower & m.keys() and upper & m.keys())]
    assert unbounded == []


def test_duration_override_is_validated(tmp_path: pathlib.Path) -> None:
    from smactl.controller.config.daemon_config import with_overrides

    loaded = load_daemon_config(write(tmp_path, minimal(tmp_path)))
    assert with_overrides(loaded, reference={"duration_s": 2.0}).config.reference.duration_s == 2
    for bad in (float("inf"), float("nan"), -1.0):
        with pytest.raises(ConfigError, match=r"reference\.duration_s: must be"):
            with_overrides(loaded, reference={"duration_s": bad})


def test_unusable_file_names_are_config_errors(tmp_path: pathlib.Path) -> None:
    data = {"controller": {"kind": "iismc", "hrnn_model": "m" * 300 + ".json"}}
    with pytest.raises(ConfigError, match=r"controller\.hrnn_model: cannot use: File name too"):
        load_daemon_config(write(tmp_path, data))
    data = {"controller": {"kind": "iismc", "hrnn_model": str(tmp_path)}}
    with pytest.raises(ConfigError, match=r"controller\.hrnn_model: not a file"):
        load_daemon_config(write(tmp_path, data))
    data = minimal(tmp_path) | {"sim": {"plant": "nope.yaml"}}
    with pytest.raises(ConfigError, match=r"sim\.plant: file not found: .*nope\.yaml"):
        load_daemon_config(write(tmp_path, data))


def test_csv_reference_checked(tmp_path: pathlib.Path) -> None:
    (tmp_path / "high.csv").write_text("time_s,angle_deg\n0,5\n10,75\n")
    data = minimal(tmp_path) | {"reference": {"kind": "csv", "csv": "high.csv"}}
    with pytest.raises(ConfigError, match=r"reference\.csv: angles \[5, 75\] deg lie outside"):
        load_daemon_config(write(tmp_path, data))
    (tmp_path / "latin.csv").write_bytes(b"# r\xe9f\ntime_s,angle_deg\n0,5\n10,25\n")
    data["reference"]["csv"] = "latin.csv"
    with pytest.raises(ConfigError, match=r"latin\.csv: not UTF-8 text \(byte 0xe9"):
        load_daemon_config(write(tmp_path, data))
    data["reference"]["csv"] = "."
    with pytest.raises(ConfigError, match=r"^.*d\.yaml: reference\.csv: "):
        load_daemon_config(write(tmp_path, data))


def test_log_folder_checked(tmp_path: pathlib.Path) -> None:
    from smactl.controller.config.daemon_config import require_writable_log_folder

    (tmp_path / "afile").write_text("")
    data = minimal(tmp_path) | {"log": {"folder": "runs/new"}}
    loaded = load_daemon_config(write(tmp_path, data))
    assert require_writable_log_folder(loaded) == tmp_path / "runs" / "new"
    assert list((tmp_path / "runs" / "new").iterdir()) == []  # the probe leaves nothing
    for folder in ("afile", "afile/logs", "x" * 300):
        data = minimal(tmp_path) | {"log": {"folder": folder}}
        loaded = load_daemon_config(write(tmp_path, data))
        with pytest.raises(ConfigError) as info:
            require_writable_log_folder(loaded)
        assert str(info.value).startswith(
            f"{loaded.path}: log.folder: {loaded.log_folder}: not writable ("), info.value


@pytest.mark.skipif(sys.platform != "linux" or __import__("os").geteuid() == 0,
                    reason="root may write into a read-only-mode folder")
def test_log_folder_without_permission(tmp_path: pathlib.Path) -> None:
    from smactl.controller.config.daemon_config import require_writable_log_folder

    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    loaded = load_daemon_config(write(tmp_path, minimal(tmp_path) | {"log": {"folder": "locked"}}))
    with pytest.raises(ConfigError, match=r"log\.folder: .*locked: not writable \(Permission"):
        require_writable_log_folder(loaded)


@pytest.mark.parametrize(
    ("content", "expect"),
    [
        (b"# r\xe9glage\nloop: {rate_hz: 50}\n", "not UTF-8 text (byte 0xe9 at offset 3, line 1)"),
        ("loop: {rate_hz: 50}\n".encode("utf-16"), "not UTF-8 text (byte 0xff at offset 0"),
        (b"controller: {kind: pi}\nlog:\n  folder: afile/logs\n", "log.folder: "),
        (b"", "the file is empty or only comments"),
        (b"# all commented out\n# loop: {rate_hz: 50}\n\n", "the file is empty or only comments"),
    ],
)
def test_cli_run_exits_2_naming_the_file(tmp_path: pathlib.Path, content: bytes,
                                         expect: str) -> None:
    (tmp_path / "afile").write_text("")
    path = tmp_path / "d.yaml"
    path.write_bytes(content)
    proc = subprocess.run(
        [sys.executable, "-m", "smactl", "run", "--config", str(path)],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )
    assert proc.returncode == 2, proc.stderr
    assert f"{path}: {expect}" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_an_empty_mapping_is_every_default_on_purpose(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "d.yaml"
    path.write_text("{}\n")
    assert load_daemon_config(path, check_files=False).config == DaemonConfig()
    path.write_text("# nothing\n")
    with pytest.raises(ConfigError, match=r"d\.yaml: the file is empty or only comments"):
        load_daemon_config(path, check_files=False)
