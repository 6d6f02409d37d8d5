"""Commissioning an antagonistic pair (issue 16, item 4): the two-channel open-loop profile,
one tendon's view of a pair's log, and ``smactl commission`` on config/sim-pair.yaml.

The commission itself (``controller.workflows.commission_pair``) runs in lockstep on ~10 %
length excitations (``stretch`` 0.1), once per module, slow: it trains two HRNNs.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

from smactl.controller.config import shipped
from smactl.controller.core import registry
from smactl.controller.core.openloop import PairDrive, PairOpenLoop, RampProfile, StepProfile
from smactl.controller.core.thermal import ThermalModel
from smactl.controller.runlog.datasets import dataset_from_log
from smactl.controller.runlog.reader import read_run
from smactl.controller.runtime.replay import replay
from smactl.controller.workflows import identify

PAIR_CONFIG = shipped.data_file("sim-pair.yaml")


@pytest.mark.parametrize("tendon", ["a", "b"])
def test_the_pair_profile_drives_only_the_chosen_tendon(tendon: str) -> None:
    ctrl = PairOpenLoop(StepProfile(3.3, 0.1, 0.1), PairDrive(tendon, 2.5))
    state = ctrl.initial_state()
    volts, finished = [], []
    for _ in range(12):
        state, res = ctrl.step(state, 0.0, 0.0, 0.02)
        volts.append(res.volts)
        finished.append(res.finished)
    driven = np.array([v[0 if tendon == "a" else 1] for v in volts])
    held = np.array([v[1 if tendon == "a" else 0] for v in volts])
    assert np.all(driven[:5] == 3.3) and np.all(driven[5:] == 0.0)
    assert np.all(held == 2.5)
    assert finished.index(True) == 9 and registry.entry(ctrl.name).channels == ctrl.channels == 2


def test_the_pair_ramp_stops_on_the_bend_towards_its_tendon() -> None:
    # B bends the beam to negative angles: its ramp must see −θ, or it would never stop
    ctrl = PairOpenLoop(RampProfile(1.0, 5.0, hold_s=0.04), PairDrive("b"))
    state = ctrl.initial_state()
    state, res = ctrl.step(state, -4.0, 0.0, 0.02)
    assert res.diagnostics.phase == 2.0 and res.volts[0] == 0.0  # ramping, A cold
    state, res = ctrl.step(state, -6.0, 0.0, 0.02)
    assert res.diagnostics.phase == 3.0  # reached 5° towards B: holds


def test_bad_drives_are_refused() -> None:
    with pytest.raises(ValueError, match="tendon"):
        PairDrive("c")
    with pytest.raises(ValueError, match="hold_volts"):
        PairDrive("a", -1.0)


@pytest.fixture(scope="module")
def b_step_log(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    prof = StepProfile(3.6, 3.0, 1.0)
    return identify.run_and_log(prof, tmp_path_factory.mktemp("pairstep"), "step", seed=3,
                                show_progress=False, drive=PairDrive("b", 0.0),
                                config=PAIR_CONFIG)


def test_a_pair_step_logs_on_the_pair_plant_and_replays(b_step_log: pathlib.Path) -> None:
    run = read_run(b_step_log)
    assert run.pair and run.controller == "pair-openloop"
    assert run.volts_b is not None and np.nanmax(run.volts_b) == pytest.approx(3.6, abs=0.01)
    assert np.nanmax(run.volts) == 0.0  # A cold
    assert np.nanmin(run.measured_deg) < -1.0  # B heats: the beam bends towards B
    report = replay(b_step_log)
    assert report.identical and report.controller == "pair-openloop", report.summary()


def test_one_tendons_view_of_a_pair_log(b_step_log: pathlib.Path) -> None:
    run = read_run(b_step_log)
    b = run.tendon("b")
    assert b.volts_b is run.volts_b and np.array_equal(b.volts, run.volts_b)
    ok = np.isfinite(run.measured_deg)
    np.testing.assert_array_equal(b.measured_deg[ok], np.maximum(0.0, -run.measured_deg[ok]))
    assert np.nanmax(run.tendon("a").measured_deg) < 1.0  # A's bend: only noise
    th = ThermalModel(0.637, 2.47, 20.0)
    d = dataset_from_log(b_step_log, th, "eq13", tendon="b")
    assert d.dataset.temp_c.max() > 60.0 and d.dataset.angle_deg.max() > 5.0
    with pytest.raises(ValueError, match="one-tendon run"):
        read_run(identify.run_and_log(StepProfile(3.0, 0.2, 0.1), b_step_log.parent, "step",
                                      show_progress=False)).tendon("a")
    assert math.isfinite(float(np.nanmax(b.true_c)))
