"""Each room owns its config section: one dataclass and one ``from_mapping(mapping, path)``
beside its code; ``controller.config.daemon_config`` composes them (docs/architecture.md)."""

from __future__ import annotations

import dataclasses

import pytest

from smactl.controller.config import controller_config, daemon_config
from smactl.controller.config.configfile import ConfigError
from smactl.controller.runlog import config as log_config
from smactl.controller.runtime import safety_config
from smactl.drivers.mcu import config as mcu_config
from smactl.drivers.tracker import config as tracker_config

OWNERS = {
    "controller": controller_config,
    "tracker": tracker_config,
    "mcu": mcu_config,
    "safety": safety_config,
    "log": log_config,
}


def test_the_daemon_config_composes_the_owners_sections() -> None:
    assert list(daemon_config.SECTIONS) == [f.name for f in dataclasses.fields(
        daemon_config.DaemonConfig)]
    for name, owner in OWNERS.items():
        assert daemon_config.SECTIONS[name] is owner.from_mapping
        default = getattr(daemon_config.DaemonConfig(), name)
        assert owner.from_mapping({}, "f.yaml") == default


@pytest.mark.parametrize(("owner", "mapping", "message"), [
    (mcu_config, {"baud": 1}, "f.yaml: mcu.baud: must be >= 1200"),
    (mcu_config, {"board_id": "0xzz"}, "f.yaml: mcu.board_id: expected an integer or a hex"),
    (mcu_config, {"bawd": 1}, "f.yaml: mcu.bawd: unknown key (did you mean 'baud'?"),
    (tracker_config, {"tip_device": "BaseToTracker"}, "f.yaml: tracker.tip_device: must differ"),
    (tracker_config, {"geometry": {"tangent_axis": [0, 0, 0]}}, "f.yaml: tracker.geometry: "),
    (safety_config, {"angle_min_deg": 5, "angle_max_deg": 5},
     "f.yaml: safety.angle_min_deg: must be < safety.angle_max_deg"),
    (log_config, {"compression": "gzip"}, "f.yaml: log.compression: must be one of"),
    (controller_config, {"v_max_volts": -1}, "f.yaml: controller.v_max_volts: must be > 0"),
])
def test_an_owner_names_the_file_and_its_key(owner: object, mapping: dict, message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        owner.from_mapping(mapping, "f.yaml")  # type: ignore[attr-defined]
    assert str(exc.value).startswith(message), str(exc.value)


def test_hex_board_id_is_read_by_the_mcu_section() -> None:
    assert mcu_config.from_mapping({"board_id": "0x1a2b3c4d"}, "f.yaml").board_id == 0x1A2B3C4D


def test_rules_across_sections_stay_in_the_composer() -> None:
    with pytest.raises(ConfigError, match=r"^f\.yaml: controller\.v_max_volts: 6\.0 V exceeds"):
        daemon_config.parse_daemon_config(
            {"controller": {"v_max_volts": 6.0}, "mcu": {"supply_volts": 5.0}}, "f.yaml")
    with pytest.raises(ConfigError, match=r"^f\.yaml: reference\.high_deg: 70\.0 lies outside"):
        daemon_config.parse_daemon_config({"reference": {"high_deg": 70}}, "f.yaml")
    with pytest.raises(ConfigError, match=r"^f\.yaml: mcuu: unknown key \(did you mean 'mcu'"):
        daemon_config.parse_daemon_config({"mcuu": {}}, "f.yaml")
