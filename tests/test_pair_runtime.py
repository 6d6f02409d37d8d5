"""The antagonistic pair through the one cycle, in lockstep, in the log and in replay.

The same runtime as one tendon (controller.runtime.cycle, lockstep, cyclelog, replay) with a
two-channel controller: the supervisor judges the pair as one output, the co-contraction limit
never lets both tendons above ``safety.cocontraction_max_volts``, the MCU gets both duties in
one frame, the log has a channel per tendon and replays on both.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import pytest
import yaml

from smactl.controller.config import shipped
from smactl.controller.config.configfile import ConfigError
from smactl.controller.config.controller_config import build_controller
from smactl.controller.config.daemon_config import load_daemon_config
from smactl.controller.core.antagonistic import PairStepResult
from smactl.controller.core.geometry import AngleResult, BeamConvention
from smactl.controller.core.references import Reference
from smactl.controller.runlog.mcapread import read_attachment, read_messages
from smactl.controller.runlog.reader import read_run
from smactl.controller.runlog.schema import Topics
from smactl.controller.runtime import cycle as cy
from smactl.controller.runtime import safety
from smactl.controller.runtime.replay import _replay_cycle, rebuild_controller, replay
from smactl.controller.runtime.safety_config import SafetyConfig
from smactl.controller.workflows import simrun
from smactl.drivers.tracker.base import TrackerSample

PAIR_CONFIG = shipped.data_file("sim-pair.yaml")
NO_SAMPLE = TrackerSample(None, None, math.nan, False)


@dataclasses.dataclass(frozen=True)
class Fixed:
    """A two-channel stand-in controller asking fixed volts (and observed temperatures)."""

    volts_a: float
    volts_b: float
    temps: tuple[float, float] = (40.0, 40.0)
    name: str = "fixed-pair"
    channels = 2

    def initial_state(self) -> None:
        return None

    def step(self, state: None, measurement: float, reference: float, dt: float
             ) -> tuple[None, PairStepResult]:
        return None, PairStepResult(self.volts_a, self.volts_b, None, self.temps, self.temps)


def armed_cycles(ctrl: Fixed, n: int = 4, **safety_kw: float
                 ) -> list[cy.CycleRecord]:
    cfg = cy.CycleConfig(ctrl, SafetyConfig(angle_min_deg=-40, **safety_kw), BeamConvention(),
                         5.0, Reference("constant", 0.0, 0.0, 0.0))
    state = cy.initial_state(cfg)
    out = []
    for k in range(n):
        angle = AngleResult(0.0, True, "test")
        state, rec = cy.cycle(cfg, state, cy.CycleInputs(k * 0.02, 0.02, NO_SAMPLE, angle=angle))
        out.append(rec)
    return out


def test_both_channels_are_clamped_and_the_duty_is_per_channel() -> None:
    recs = armed_cycles(Fixed(5.0, 1.0))
    assert recs[0].mode is safety.Mode.ARMED and recs[0].volts == recs[0].volts_b == 0.0
    rec = recs[-1]
    assert rec.pair and rec.requested_volts == 5.0 and rec.requested_volts_b == 1.0
    assert rec.volts == pytest.approx(4.5) and rec.volts_b == pytest.approx(1.0)  # v_max 4.5
    assert rec.duty == pytest.approx(4.5**2 / 25) and rec.duty_b == pytest.approx(1 / 25)
    assert rec.temp_obs_c == 40.0 and rec.temp_obs_b_c == 40.0


@pytest.mark.parametrize(("va", "vb", "want"), [(4.0, 3.5, (4.0, 3.0)), (3.2, 4.2, (3.0, 4.2)),
                                                (3.5, 3.5, (3.5, 3.0)), (4.0, 2.9, (4.0, 2.9))])
def test_never_both_above_the_cocontraction_limit(va: float, vb: float,
                                                  want: tuple[float, float]) -> None:
    recs = armed_cycles(Fixed(va, vb))
    assert (recs[-1].volts, recs[-1].volts_b) == pytest.approx(want)
    causes = [e.cause for r in recs for e in r.events]
    assert ("cocontraction_limit" in causes) == (want != (va, vb))
    assert causes.count("cocontraction_limit") <= 1  # said once, not every cycle


def test_a_bad_output_or_a_hot_tendon_on_either_side_zeroes_both() -> None:
    for ctrl, cause in ((Fixed(2.0, math.nan), "controller_output"),
                        (Fixed(2.0, 2.0, (40.0, 150.0)), "temp_limit"),
                        (Fixed(2.0, 2.0, (math.nan, 40.0)), "temp_limit")):
        recs = armed_cycles(ctrl)
        last = recs[-1]
        assert last.mode is safety.Mode.FAULT and last.volts == 0.0 and last.volts_b == 0.0
        assert last.duty == 0.0 and last.duty_b == 0.0
        assert cause in {e.cause for r in recs for e in r.events}


def test_a_one_tendon_record_has_no_channel_b() -> None:
    rec = armed_cycles(Fixed(1.0, 1.0))[-1]
    single = dataclasses.replace(rec, requested_volts_b=math.nan, volts_b=math.nan,
                                 duty_b=math.nan)
    assert rec.pair and not single.pair


@pytest.fixture(scope="module")
def pair_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, object]:
    loaded = simrun.load_sim_config(PAIR_CONFIG)
    ctrl = build_controller(loaded.config.controller, loaded.path.parent)
    folder = tmp_path_factory.mktemp("pairlog")
    result, path = simrun.run_sim(ctrl, loaded.reference(), 12.0,
                                  simrun.SimOptions(config=PAIR_CONFIG), log_folder=folder)
    assert path is not None
    return path, result


def test_lockstep_pair_tracks_both_ways_and_logs_each_tendon(
        pair_log: tuple[pathlib.Path, object]) -> None:
    path, result = pair_log
    assert result.controller == "pair-iismc" and result.faults == 0  # type: ignore[attr-defined]
    assert result.volts_b is not None and result.temp_true_b_c is not None  # type: ignore
    # the 0.05 Hz sine −20…+20° rises from 0 to +20 by 5 s and is back at 0 at 10 s
    assert np.max(result.true_deg) > 15.0  # type: ignore[attr-defined]
    assert result.rms_error_deg(2.0, 12.0) < 2.0  # type: ignore[attr-defined]
    assert result.mean_power_v2(2.0, 12.0) > float(np.mean(result.volts[100:600] ** 2))  # type: ignore
    got = {t: [] for t in (Topics.TENDON_A, Topics.TENDON_B, Topics.MCU, Topics.CONTROL)}
    for topic, _t, payload in read_messages(path, set(got)):
        got[topic].append(payload)
    n = len(got[Topics.CONTROL])
    assert n == len(got[Topics.TENDON_A]) == len(got[Topics.TENDON_B]) == result.time_s.size  # type: ignore
    assert [m["duty"] for m in got[Topics.TENDON_A]] == [m["duty"] for m in got[Topics.CONTROL]]
    assert any(m["duty"] > 0.2 for m in got[Topics.TENDON_B])  # B holds its bias (~0.3)
    assert all(m["applied_duty_b"] is not None for m in got[Topics.MCU])
    tb = got[Topics.TENDON_B]
    assert all(m["true_c"] is not None and m["temp_obs_c"] is not None for m in tb[2:])
    assert read_attachment(path, "hrnn_model_b.json") is not None
    run = read_run(path)
    assert run.pair and run.volts_b is not None
    np.testing.assert_allclose(run.volts_b, result.volts_b, atol=1.0 / 1024 * 5)  # type: ignore


def test_pair_log_replays_on_both_channels_and_a_change_in_b_is_seen(
        pair_log: tuple[pathlib.Path, object]) -> None:
    path, _ = pair_log
    report = replay(path)
    assert report.identical and report.controller == "pair-iismc", report.summary()
    run = read_run(path)
    ctrl, *_ = rebuild_controller(run)
    # another co-contraction bias changes the idle tendon's hold: channel B differs
    other = dataclasses.replace(ctrl, bias_temp_c=40.0)  # type: ignore[type-var]
    *_, b = _replay_cycle(run, other)
    assert b is not None
    assert np.max(np.abs(b[1] - run.volts_b)) > 0.1  # type: ignore[operator]


def test_a_pair_controller_on_a_one_tendon_plant_is_refused() -> None:
    loaded = simrun.load_sim_config(PAIR_CONFIG)
    ctrl = build_controller(loaded.config.controller, loaded.path.parent)
    with pytest.raises(ValueError, match="drives 2 tendon"):
        simrun.run_sim(ctrl, loaded.reference(), 1.0, simrun.SimOptions())  # sim.yaml: 1


def test_the_pair_config_names_a_missing_model_b(tmp_path: pathlib.Path) -> None:
    cfg = yaml.safe_load(PAIR_CONFIG.read_text())
    cfg["controller"]["hrnn_model"] = str(shipped.data_file("hrnn-pair-a.json"))
    cfg["controller"]["pair_iismc"]["hrnn_model_b"] = "nowhere-b.json"
    cfg["sim"]["plant"] = str(shipped.data_file("plant-pair.yaml"))
    path = tmp_path / "pair.yaml"
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(ConfigError, match=r"controller\.pair_iismc\.hrnn_model_b: file not found"):
        load_daemon_config(path)
    cfg["controller"]["pair_iismc"]["bias_temp_c"] = "warm"
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(ConfigError, match=r"controller\.pair_iismc\.bias_temp_c"):
        load_daemon_config(path)


def test_the_daemon_opens_a_two_channel_link_for_a_pair() -> None:
    from smactl.controller.runtime.devices import open_mcu

    assert open_mcu(load_daemon_config(PAIR_CONFIG)).config.channels == 2
    assert open_mcu(load_daemon_config(shipped.data_file("sim.yaml"))).config.channels == 1


def test_a_re_armed_pair_starts_warm_from_its_observers_cooled_over_the_fault() -> None:
    """A tracker dropout faults the pair mid-run; at the re-arm each tendon's observer is its
    last estimate cooled at 0 V over the fault (``PairIismc.warm_state``), within a kelvin or
    two of the plant's true temperatures — not the ambient of a cold restart (14–20 K off on
    this run)."""
    loaded = simrun.load_sim_config(PAIR_CONFIG)
    ctrl = build_controller(loaded.config.controller, loaded.path.parent)
    opts = simrun.SimOptions(config=PAIR_CONFIG, dropout_at=lambda t: (
        ("base", "tip") if 12.0 <= t < 12.3 else ()))
    res, _ = simrun.run_sim(ctrl, loaded.reference(), 14.0, opts)
    modes = np.array(res.safety)
    assert "fault" in modes
    k = int(np.flatnonzero((modes[1:] == "armed") & (modes[:-1] != "armed"))[-1]) + 2
    assert res.time_s[k] > 12.3  # the re-arm, not the start
    obs = (res.diagnostics["temp_obs_a_c"][k], res.diagnostics["temp_obs_b_c"][k])
    true = (res.temp_true_c[k], res.temp_true_b_c[k])  # type: ignore[index]
    assert min(true) > 30.0  # both tendons warm (A was pulling, B at its bias)
    assert obs == pytest.approx(true, abs=2.0)
    cold = ctrl.initial_state()  # type: ignore[attr-defined]
    assert all(abs(o.temp_c - t) > 10.0 for o, t in zip(cold.obs, true, strict=True))
