"""Replay of logged runs (controller/runtime/replay.py) on the MCAP fixtures in tests/fixtures/.

The fixtures were recorded through the daemon's cycle in lockstep (tests/fixtures/
make_fixtures.py). Replaying them feeds the logged inputs through the same cycle and must
reproduce the logged volts and safety modes bit for bit (tolerance 0): a change that alters a
controller's output or a safety decision on a fixture fails here.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest

from controller import cli
from controller.cli.simrun import run_sim
from controller.config.controller_config import ControllerConfig, build_controller
from controller.core.openloop import OpenLoop, StepProfile
from controller.core.pi import PiGains
from controller.core.references import Reference
from controller.runlog.reader import read_run
from controller.runtime import replay

FIXTURES = pathlib.Path(__file__).parent / "fixtures"
IISMC = FIXTURES / "iismc-sine-0.1hz.mcap"
PI = FIXTURES / "pi-sine-0.1hz.mcap"
FAULT = FIXTURES / "iismc-fault-rearm.mcap"


@pytest.mark.parametrize("path", [IISMC, PI, FAULT], ids=["iismc", "pi", "fault-rearm"])
def test_fixture_replays_bit_identically(path: pathlib.Path) -> None:
    assert path.stat().st_size < 500_000
    rep = replay.replay(path, tolerance_volts=0.0)
    assert rep.cycles == 500 and rep.dt_s == 0.02
    assert rep.config_source == "attachment" and rep.mode == "cycle"
    assert rep.identical, rep.summary()
    assert rep.max_abs_diff_volts == 0.0 and rep.mode_mismatches == 0
    assert cli.main(["replay", str(path), "--tolerance", "0"]) == 0


def test_fault_fixture_has_a_fault_and_a_rearm_that_replay_reproduces() -> None:
    run = read_run(FAULT)
    modes = run.safety
    first_fault = modes.index("fault")
    rearmed = modes.index("armed", first_fault)
    assert 3.0 <= run.t_s[first_fault] <= 3.3  # the tracker dropout at 3.0-3.3 s, held first
    assert rearmed > first_fault + 25  # rearm_clear_cycles after the tracker came back
    assert np.all(run.volts[first_fault:rearmed] == 0.0)  # zero duty in the fault
    assert np.nanmax(run.volts[rearmed:]) > 0.5  # controlling again afterwards
    rep = replay.replay(FAULT, tolerance_volts=0.0)
    assert rep.reinits == 2  # arming at start, and the re-arm


def test_fixture_controllers_are_the_logged_ones() -> None:
    assert replay.replay(IISMC).controller == "iismc"
    assert replay.replay(IISMC).model_source == "attachment"
    assert replay.replay(PI).controller == "pi"


def _pi_log(tmp_path: pathlib.Path, logged_cfg: ControllerConfig | None, seconds: float,
            name: str) -> pathlib.Path:
    cfg = ControllerConfig(kind="pi")
    _, path = run_sim(build_controller(cfg), Reference("sine", 0.1), seconds,
                      log_folder=tmp_path, name_prefix=name,
                      controller_section=None if logged_cfg is None
                      else dataclasses.asdict(logged_cfg))
    assert path is not None
    return path


def test_a_changed_gain_is_reported_as_different(tmp_path: pathlib.Path) -> None:
    # The same PI run logged with a config whose gain differs from the one that ran.
    cfg = ControllerConfig(kind="pi")
    changed = dataclasses.replace(cfg, pi=dataclasses.replace(cfg.pi, kp=cfg.pi.kp * 1.01))
    path = _pi_log(tmp_path, changed, 4.0, "pi")
    rep = replay.replay(path)
    assert not rep.identical and rep.max_abs_diff_volts > 1e-3
    assert rep.first_diff_cycle is not None
    assert cli.main(["replay", str(path)]) == 1
    assert cli.main(["replay", str(path), "--tolerance", "10"]) == 0
    assert PiGains().kp == cfg.pi.kp  # the default itself is untouched


def test_openloop_log_replays(tmp_path: pathlib.Path) -> None:
    from controller.cli.identify import run_sim as identify_sim

    prof = StepProfile(3.0, 1.0, 1.0)
    result, path = identify_sim(prof, log_folder=tmp_path)
    assert path is not None and result.volts.max() > 2.9
    rep = replay.replay(path, tolerance_volts=0.0)
    assert rep.controller == "openloop" and rep.identical, rep.summary()
    assert isinstance(OpenLoop(prof).step(OpenLoop(prof).initial_state(), 0, 0, 0.02)[1].volts,
                      float)


def test_cli_json_and_bad_file(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["replay", str(PI), "--json", "-"]) == 0
    assert '"identical": true' in capsys.readouterr().out
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap")
    assert cli.main(["replay", str(bad)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err  # the reader names the cause
