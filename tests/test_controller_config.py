"""The controller section of a config: both kinds, model path resolution, clear errors."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from smactl.controller.config import configfile
from smactl.controller.config.controller_config import (
    ControllerConfig,
    build_controller,
    resolve_model_path,
)
from smactl.controller.core import hrnn
from smactl.controller.core.controllers import Iismc, Pi
from smactl.controller.core.pi import PiGains
from tests.fixtures_control import make_model


def _tiny_model() -> hrnn.HrnnModel:
    return make_model([0.5, 0.8], [0.3, 0.6], [0.25, 0.75], chi=50.0)


def test_build_pi() -> None:
    c = build_controller(ControllerConfig(kind="pi", v_max_volts=3.5, pi=PiGains(kp=2.0, ki=1.0)))
    assert isinstance(c, Pi)
    assert c.v_max_volts == 3.5 and c.gains.kp == 2.0 and c.gains.ki == 1.0


def test_build_iismc_from_model_file(tmp_path: pathlib.Path) -> None:
    hrnn.save(_tiny_model(), tmp_path / "m.json")
    cfg = ControllerConfig(kind="iismc", hrnn_model="m.json", observer_l=1500.0, v_max_volts=3.0)
    c = build_controller(cfg, config_dir=tmp_path)
    assert isinstance(c, Iismc)
    assert c.gain_l == 1500.0 and c.v_max_volts == 3.0
    np.testing.assert_array_equal(c.model.weights_sq, [0.25, 0.75])
    assert c.gains.k_switch == 24.0 and c.gains.phi == 40.0 and c.gains.lambda_i == 3.0


def test_model_override() -> None:
    cfg = ControllerConfig(kind="iismc", hrnn_model="/nonexistent/never.json")
    c = build_controller(cfg, model=_tiny_model())
    assert isinstance(c, Iismc) and c.model.n_neurons == 2


def test_relative_and_absolute_model_paths(tmp_path: pathlib.Path) -> None:
    assert resolve_model_path(ControllerConfig(hrnn_model="a/m.json"), tmp_path) == (
        tmp_path / "a" / "m.json"
    )
    assert resolve_model_path(ControllerConfig(hrnn_model="/x/m.json"), tmp_path) == (
        pathlib.Path("/x/m.json")
    )


def test_missing_model_file_is_a_config_error(tmp_path: pathlib.Path) -> None:
    cfg = ControllerConfig(kind="iismc", hrnn_model="missing.json")
    with pytest.raises(configfile.ConfigError) as exc:
        build_controller(cfg, config_dir=tmp_path, source="smactl.yaml")
    msg = str(exc.value)
    assert msg.startswith("smactl.yaml: controller.hrnn_model: ")
    assert str(tmp_path / "missing.json") in msg and "not found" in msg


def test_bad_model_file_is_a_config_error(tmp_path: pathlib.Path) -> None:
    (tmp_path / "m.json").write_text('{"format": "smactl-hrnn", "version": 9}')
    cfg = ControllerConfig(kind="iismc", hrnn_model="m.json")
    with pytest.raises(configfile.ConfigError, match=r"controller\.hrnn_model: .*version"):
        build_controller(cfg, config_dir=tmp_path)


def test_yaml_section_validated(tmp_path: pathlib.Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("kind: iismc\nsmc: {k_switch: 30, phi: 20}\nobserver_l: 1000\n")
    cfg = configfile.load(ControllerConfig, p)
    assert cfg.smc.k_switch == 30.0 and cfg.smc.phi == 20.0 and cfg.observer_l == 1000.0
    p.write_text("kind: fuzzy\n")
    with pytest.raises(configfile.ConfigError, match="kind"):
        configfile.load(ControllerConfig, p)
    p.write_text("smc: {phi: 0}\n")
    with pytest.raises(configfile.ConfigError, match=r"smc\.phi"):
        configfile.load(ControllerConfig, p)


@pytest.mark.parametrize(
    ("data", "key", "why"),
    [
        ({"smc": {"k_switch": float("inf")}}, "controller.smc.k_switch", "finite"),
        ({"smc": {"k_switch": 1e308}}, "controller.smc.k_switch", "<= 10000"),
        ({"smc": {"tr_dot_tau_s": 1e9}}, "controller.smc.tr_dot_tau_s", "<= 3600"),
        ({"thermal": {"h_per_s": float("nan")}}, "controller.thermal.h_per_s", "finite"),
        ({"pi": {"ki": 1e300}}, "controller.pi.ki", "<= 10000"),
        ({"observer_l": float("-inf")}, "controller.observer_l", "finite"),
    ],
)
def test_non_finite_and_huge_gains_rejected(data: dict, key: str, why: str) -> None:
    with pytest.raises(configfile.ConfigError) as err:
        configfile.from_mapping(ControllerConfig, data, source="c.yaml", prefix="controller")
    assert str(err.value).startswith(f"c.yaml: {key}: ") and why in str(err.value), err.value


def test_string_chi_in_the_model_is_a_config_error(tmp_path: pathlib.Path) -> None:
    d = hrnn.to_dict(_tiny_model())
    d["chi"] = "300"
    p = tmp_path / "m.json"
    p.write_text(__import__("json").dumps(d))
    with pytest.raises(configfile.ConfigError) as err:
        build_controller(ControllerConfig(hrnn_model=str(p)), source="d.yaml")
    expect = f"d.yaml: controller.hrnn_model: {p}: chi: expected a number, got str '300'"
    assert str(err.value) == expect
