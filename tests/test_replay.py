"""Replay of logged runs (controller/replay.py) on the MCAP fixtures in tests/fixtures/.

The fixtures were recorded from the simulator (tests/fixtures/make_fixtures.py). Replaying them
must reproduce the logged volts exactly: a change that alters a controller's output on a
fixture fails here.
"""

from __future__ import annotations

import dataclasses
import pathlib

import pytest

from controller import cli
from controller.config.controller_config import ControllerConfig, build_controller
from controller.core.openloop import OpenLoop, StepProfile
from controller.core.pi import PiGains
from controller.core.references import Reference
from controller.runlog.datasets import write_lockstep_log
from controller.runtime import replay
from controller.runtime.lockstep import run_lockstep
from sim.plant.hem import Plant

FIXTURES = pathlib.Path(__file__).parent / "fixtures"
IISMC = FIXTURES / "iismc-sine-0.1hz.mcap"
PI = FIXTURES / "pi-sine-0.1hz.mcap"


@pytest.mark.parametrize("path", [IISMC, PI], ids=["iismc", "pi"])
def test_fixture_replays_identically(path: pathlib.Path) -> None:
    assert path.stat().st_size < 300_000
    rep = replay.replay(path)
    assert rep.cycles == 500 and rep.dt_s == 0.02
    assert rep.config_source == "attachment"
    assert rep.identical, rep.summary()
    assert rep.max_abs_diff_volts <= 1e-9


def test_fixture_controllers_are_the_logged_ones() -> None:
    assert replay.replay(IISMC).controller == "iismc"
    assert replay.replay(IISMC).model_source == "attachment"
    assert replay.replay(PI).controller == "pi"


def test_a_changed_gain_is_reported_as_different(tmp_path: pathlib.Path) -> None:
    # The same PI run logged with a config whose gain differs from the one that ran.
    cfg = ControllerConfig(kind="pi")
    result = run_lockstep(build_controller(cfg), Plant(seed=1), Reference("sine", 0.1), 4.0)
    changed = dataclasses.replace(cfg, pi=dataclasses.replace(cfg.pi, kp=cfg.pi.kp * 1.01))
    from controller.runlog.datasets import controller_config_yaml

    path = write_lockstep_log(result, tmp_path, name_prefix="pi",
                              config_yaml=controller_config_yaml(changed))
    rep = replay.replay(path)
    assert not rep.identical and rep.max_abs_diff_volts > 1e-3
    assert rep.first_diff_cycle is not None
    assert cli.main(["replay", str(path)]) == 1
    assert cli.main(["replay", str(path), "--tolerance", "10"]) == 0
    assert PiGains().kp == cfg.pi.kp  # the default itself is untouched


def test_missing_config_defaults_with_a_warning(tmp_path: pathlib.Path) -> None:
    result = run_lockstep(build_controller(ControllerConfig(kind="pi")), Plant(seed=2),
                          Reference("sine", 0.1), 2.0)
    path = write_lockstep_log(result, tmp_path, name_prefix="noconfig")
    with pytest.warns(UserWarning, match="no controller config attached"):
        rep = replay.replay(path)
    assert rep.config_source == "default" and rep.identical


def test_openloop_log_replays(tmp_path: pathlib.Path) -> None:
    from controller.cli.identify import profile_yaml

    prof = StepProfile(3.0, 1.0, 1.0)
    result = run_lockstep(OpenLoop(prof), Plant(seed=0), Reference("constant"), 2.0)
    path = write_lockstep_log(result, tmp_path, name_prefix="ol", config_yaml=profile_yaml(prof))
    rep = replay.replay(path)
    assert rep.controller == "openloop" and rep.identical


def test_cli_json_and_bad_file(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["replay", str(PI), "--json"]) == 0
    assert '"identical": true' in capsys.readouterr().out
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap")
    assert cli.main(["replay", str(bad)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err  # the reader names the cause
