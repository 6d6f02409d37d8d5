"""Replay of logged runs (controller/runtime/replay.py) on the MCAP fixtures in tests/fixtures/.

The fixtures were recorded through the daemon's cycle in lockstep (tests/fixtures/
make_fixtures.py) on another machine. Replaying them feeds the logged inputs through the same
cycle and must reproduce the logged safety modes exactly and the logged volts within the default
tolerance, 1e-9 V: their floats' last bits follow the platform that wrote them (numpy's SIMD
dispatch, OpenBLAS's kernels: measured 1.4e-12 and 1.8e-12 V on an AVX2 EPYC from cycle 40), so
a tolerance of 0 holds only where a log was written. That same-machine claim is checked on a log
written here, by the fixtures' own generator, replayed at tolerance 0. A change that alters a
controller's output or a safety decision by more than 1e-9 V fails here.
"""

from __future__ import annotations

import dataclasses
import pathlib
import platform

import numpy as np
import pytest

from smactl.controller import cli
from smactl.controller.config.controller_config import ControllerConfig, build_controller
from smactl.controller.core.openloop import OpenLoop, StepProfile
from smactl.controller.core.pi import PiGains
from smactl.controller.core.references import Reference
from smactl.controller.runlog import fingerprint
from smactl.controller.runlog.reader import read_run
from smactl.controller.runtime import replay
from smactl.controller.workflows.simrun import run_sim
from tests.fixtures import make_fixtures

FIXTURES = pathlib.Path(__file__).parent / "fixtures"
IISMC = FIXTURES / "iismc-sine-0.1hz.mcap"
PI = FIXTURES / "pi-sine-0.1hz.mcap"
FAULT = FIXTURES / "iismc-fault-rearm.mcap"


@pytest.mark.parametrize("path", [IISMC, PI, FAULT], ids=["iismc", "pi", "fault-rearm"])
def test_fixture_replays_within_the_default_tolerance(path: pathlib.Path) -> None:
    assert path.stat().st_size < 500_000
    rep = replay.replay(path)
    assert rep.tolerance_volts == replay.DEFAULT_TOLERANCE_V == 1e-9
    assert rep.cycles == 500 and rep.dt_s == 0.02
    assert rep.config_source == "attachment" and rep.mode == "cycle"
    assert rep.identical and rep.mode_mismatches == 0, rep.summary()
    # written before logs carried a platform fingerprint: never called bit-identical
    assert rep.same_platform is None and not rep.bit_identical
    assert "bit-identical" not in rep.summary() and "within tolerance 1e-09 V" in rep.summary()
    assert cli.main(["replay", str(path)]) == 0


@pytest.mark.slow
def test_a_log_written_here_replays_bit_identically_here(tmp_path: pathlib.Path) -> None:
    """The fault fixture regenerated on this machine (its own generator: IISMC, a tracker
    dropout, a fault and a re-arm) replays at tolerance 0, with the same platform."""
    path = make_fixtures.make("iismc-fault-rearm.mcap", tmp_path)
    assert fingerprint.PLATFORM_METADATA in read_run(path).metadata
    rep = replay.replay(path, tolerance_volts=0.0)
    assert rep.same_platform is True and rep.platform_differences == ()
    assert rep.max_abs_diff_volts == 0.0 and rep.mode_mismatches == 0 and rep.reinits == 2
    assert rep.bit_identical and rep.identical, rep.summary()
    assert "bit-identical on the machine that wrote the log" in rep.summary()
    assert cli.main(["replay", str(path), "--tolerance", "0"]) == 0


def test_another_platform_is_never_called_bit_identical(
        tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A log written here, replayed as if on another CPU (the one thing a test cannot have: the
    fingerprint replay compares against is changed), agrees at tolerance 0 but is reported
    "within tolerance 0 V", naming the keys that differ."""
    path = _pi_log(tmp_path, ControllerConfig(kind="pi"), 2.0, "pi")
    assert replay.replay(path, tolerance_volts=0.0).bit_identical
    other = {**fingerprint.fingerprint(), "cpu_model": "another CPU",
             "numpy_simd_dispatch": "X86_V3,X86_V4"}
    monkeypatch.setattr(fingerprint, "fingerprint", lambda: dict(other))
    rep = replay.replay(path, tolerance_volts=0.0)
    assert rep.identical and rep.max_abs_diff_volts == 0.0
    assert rep.same_platform is False and not rep.bit_identical
    assert rep.platform_differences == ("cpu_model", "numpy_simd_dispatch")
    assert rep.verdict == "within tolerance 0 V" and "bit-identical" not in rep.summary()
    assert "cpu_model, numpy_simd_dispatch differ" in rep.summary()


def test_fingerprint_records_the_numerical_stack() -> None:
    import numpy

    fp = fingerprint.fingerprint()
    assert fp["numpy"] == numpy.__version__ and fp["python"].endswith(platform.python_version())
    for key in ("cpu_model", "numpy_simd_baseline", "numpy_simd_dispatch", "blas", "blas_core"):
        assert fp[key], key
    assert fp["hash"] == fingerprint.digest(fp) and len(fp["hash"]) == 12
    assert fingerprint.digest({**fp, "numpy": "0"}) != fp["hash"]
    assert fingerprint.differences(fp, dict(fp)) == []
    assert fingerprint.differences(fp, {k: v for k, v in fp.items() if k != "blas"}) == ["blas"]


def test_fault_fixture_has_a_fault_and_a_rearm_that_replay_reproduces() -> None:
    run = read_run(FAULT)
    modes = run.safety
    first_fault = modes.index("fault")
    rearmed = modes.index("armed", first_fault)
    assert 3.0 <= run.t_s[first_fault] <= 3.3  # the tracker dropout at 3.0-3.3 s, held first
    assert rearmed > first_fault + 25  # rearm_clear_cycles after the tracker came back
    assert np.all(run.volts[first_fault:rearmed] == 0.0)  # zero duty in the fault
    assert np.nanmax(run.volts[rearmed:]) > 0.5  # controlling again afterwards
    rep = replay.replay(FAULT)
    assert rep.identical and rep.reinits == 2  # arming at start, and the re-arm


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
    from smactl.controller.workflows.identify import run_sim as identify_sim

    prof = StepProfile(3.0, 1.0, 1.0)
    result, path = identify_sim(prof, log_folder=tmp_path)
    assert path is not None and result.volts.max() > 2.9
    rep = replay.replay(path, tolerance_volts=0.0)
    assert rep.controller == "openloop" and rep.bit_identical, rep.summary()
    assert isinstance(OpenLoop(prof).step(OpenLoop(prof).initial_state(), 0, 0, 0.02)[1].volts,
                      float)


def test_cli_json_and_bad_file(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["replay", str(PI), "--json", "-"]) == 0
    out = capsys.readouterr().out
    assert '"identical": true' in out and '"bit_identical": false' in out
    assert '"same_platform": null' in out
    for bad_tol in ("-1", "nan", "x"):
        with pytest.raises(SystemExit) as exc:
            cli.main(["replay", str(PI), "--tolerance", bad_tol])
        assert exc.value.code == 2
        assert "--tolerance" in capsys.readouterr().err
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap")
    assert cli.main(["replay", str(bad)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err  # the reader names the cause
