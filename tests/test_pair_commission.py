"""Commissioning an antagonistic pair (issue 16, item 4): the two-channel open-loop profile,
one tendon's view of a pair's log, and ``smactl commission`` on config/sim-pair.yaml.

The commission itself (``controller.workflows.commission_pair``) runs in lockstep on ~10 %
length excitations (``stretch`` 0.1), once per module, slow: it trains two HRNNs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import shutil
from typing import Any

import numpy as np
import pytest
import yaml

from smactl.controller import cli
from smactl.controller.config import shipped
from smactl.controller.config.controller_config import build_controller
from smactl.controller.config.daemon_config import load_daemon_config
from smactl.controller.core import hrnn, registry
from smactl.controller.core.openloop import PairDrive, PairOpenLoop, RampProfile, StepProfile
from smactl.controller.core.references import Reference
from smactl.controller.core.thermal import ThermalModel
from smactl.controller.runlog.datasets import dataset_from_log
from smactl.controller.runlog.reader import read_run
from smactl.controller.runtime.replay import replay
from smactl.controller.workflows import commission as co
from smactl.controller.workflows import commission_pair as cp
from smactl.controller.workflows import identify, simrun
from smactl.sim.plant.pair import load_pair_params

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


# --- bad inputs: clear errors before anything runs ---------------------------------------------


def test_the_bench_is_not_refused_for_a_pair() -> None:
    """Without --sim the pair's runs go through the daemon (tests/test_pair_identify_daemon.py
    runs one against `smactl sim`): the input check has nothing of the simulator to check."""
    import types

    assert cp.check_pair(types.SimpleNamespace(sim=False)) is None  # type: ignore[arg-type]


def _config(tmp_path: pathlib.Path, kind: str, plant: str) -> pathlib.Path:
    data = yaml.safe_load(PAIR_CONFIG.read_text(encoding="utf-8"))
    data["controller"]["kind"] = kind
    data["sim"]["plant"] = str(shipped.data_file(plant))
    path = tmp_path / f"{kind}-{plant}"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


@pytest.mark.parametrize(("kind", "plant", "sim", "message"), [
    ("pair-iismc", "plant.yaml", True, "drives a tendon pair but sim.plant"),
    ("pair-pi", "plant.yaml", True, "is one tendon"),
    ("iismc", "plant-pair.yaml", True, "set controller.kind: pair-iismc"),
])
def test_a_mismatched_config_is_a_clear_error(tmp_path: pathlib.Path, kind: str, plant: str,
                                              sim: bool, message: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _config(tmp_path, kind, plant)
    out = tmp_path / "out"
    args = ["commission", "--config", str(cfg), "--out", str(out), "--no-progress"]
    assert cli.main([*args, "--sim"] if sim else args) == 1
    assert message in capsys.readouterr().err
    assert not (out / "stages").exists()  # refused before any stage ran


def test_a_stage_name_of_the_other_flow_is_refused(tmp_path: pathlib.Path) -> None:
    ctx = co.Context(out=tmp_path, config=PAIR_CONFIG, sim=True, show_progress=False)
    with pytest.raises(co.StageError, match=r"not a stage of this commissioning.*identify-a"):
        co.commission(ctx, restart_from="identify")
    ctx = co.Context(out=tmp_path, config=shipped.data_file("sim.yaml"), sim=True)
    with pytest.raises(co.StageError, match="--until train-b: not a stage"):
        co.commission(ctx, until="train-b")


# --- a short pair commission (lockstep, ~10 % excitations) ------------------------------------

STRETCH = 0.1  # the excitations at a tenth of their length: a test, not a figure


@pytest.fixture(scope="module")
def commissioned(tmp_path_factory: pytest.TempPathFactory) -> tuple[co.Context, dict[str, Any]]:
    out = tmp_path_factory.mktemp("paircomm")
    ctx = co.Context(out=out, config=PAIR_CONFIG, sim=True, stretch=STRETCH,
                     show_progress=False)
    return ctx, co.commission(ctx)


def _stage(ctx: co.Context, name: str) -> dict[str, Any]:
    path = co.stage_path(ctx.out, name, cp.PAIR_STAGES)
    return json.loads(path.read_text(encoding="utf-8"))  # type: ignore[no-any-return]


@pytest.mark.slow
def test_a_short_pair_commission_identifies_and_trains_each_tendon(
        commissioned: tuple[co.Context, dict[str, Any]]) -> None:
    ctx, summary = commissioned
    assert summary["pair"] and [s["name"] for s in summary["stages"]] == list(cp.PAIR_STAGES)
    plant = load_pair_params()
    models = {}
    for x, tendon in zip(cp.TENDONS, plant.tendons, strict=True):
        th = _stage(ctx, f"identify-{x}")["outputs"]["thermal"]
        assert th["h_per_s"] == pytest.approx(tendon.h_per_s, rel=0.05)  # the step pair
        excite = _stage(ctx, f"excite-{x}")["outputs"]
        other = _stage(ctx, f"identify-{cp.other(x)}")["outputs"]["thermal"]
        bias = load_daemon_config(PAIR_CONFIG).config.controller.pair_iismc.bias_temp_c
        want = math.sqrt(other["h_per_s"] * (bias - other["t_inf_c"]) / other["gamma_k_per_s_v2"])
        assert excite["hold_volts"] == pytest.approx(want, rel=1e-9)  # the other's bias
        run = read_run(excite["logs"]["train"])
        held = run.volts_b if x == "a" else run.volts
        assert held is not None and np.nanmax(np.abs(held[5:] - want)) < 0.01
        driven = run.tendon(x)
        assert np.nanmax(driven.volts) == pytest.approx(4.0, abs=0.01)  # × PAIR_VOLT_SCALE
        assert np.nanmax(driven.measured_deg) > 10.0  # bends towards the tendon
        train = _stage(ctx, f"train-{x}")["outputs"]
        models[x] = hrnn.load(train["model"])
        assert train["fit"]["test_rms_deg"] < 0.1 * train["angle_range_deg"]
        assert pathlib.Path(train["model"]).name == f"hrnn-commissioned-{x}.json"
    assert not np.array_equal(models["a"].weights_sq, models["b"].weights_sq)


@pytest.mark.slow
def test_the_commissioned_pair_config_loads_and_tracks_both_ways(
        commissioned: tuple[co.Context, dict[str, Any]]) -> None:
    ctx, summary = commissioned
    assert _stage(ctx, "tune")["verdict"]["level"] == "skipped"
    path = pathlib.Path(summary["config"])
    loaded = load_daemon_config(path)  # model files checked
    cfg = loaded.config.controller
    assert cfg.kind == "pair-iismc"
    assert dataclasses.asdict(cfg.thermal) == _stage(ctx, "identify-a")["outputs"]["thermal"]
    assert (dataclasses.asdict(cfg.pair_iismc.thermal_b)
            == _stage(ctx, "identify-b")["outputs"]["thermal"])
    assert loaded.path.parent / cfg.hrnn_model == ctx.out / "hrnn-commissioned-a.json"
    ctrl = build_controller(cfg, loaded.path.parent)
    ref = Reference("sine", 0.05, low_deg=-20.0, high_deg=20.0)
    res, _ = simrun.run_sim(ctrl, ref, 20.0, simrun.SimOptions(config=path))
    assert res.faults == 0
    assert np.max(res.true_deg) > 10.0 and np.min(res.true_deg) < -10.0  # both ways
    val = _stage(ctx, "validate")["outputs"]
    assert val["baseline_rms_error_deg"] < 2.0  # the shipped pair (docs/results.md: 0.12°)
    assert math.isfinite(val["rms_error_deg"]) and val["rms_error_deg"] < 10.0
    report = replay(val["logs"]["commissioned"])  # the log alone rebuilds both tendons' models
    assert report.identical and report.controller == "pair-iismc", report.summary()
    assert (ctx.out / "report.md").is_file() and (ctx.out / "fig-hrnn-b.png").is_file()


@pytest.mark.slow
def test_a_pair_commission_resumes(commissioned: tuple[co.Context, dict[str, Any]],
                                   tmp_path: pathlib.Path,
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    ctx0, _ = commissioned
    out = tmp_path / "copy"
    shutil.copytree(ctx0.out, out)
    calls: list[str] = []
    real = co.run_profile
    interrupt = [True]

    def recorded(ctx: co.Context, profile: object, kind: str, stage: str, seed: int,
                 excitation: str | None = None) -> pathlib.Path:
        calls.append(f"{kind}-{ctx.tendon}")
        if kind == "excite-test" and interrupt[0]:  # Ctrl-C in the middle of excite-b
            interrupt[0] = False
            raise KeyboardInterrupt
        return real(ctx, profile, kind, stage, seed, excitation)

    monkeypatch.setattr(co, "run_profile", recorded)

    def ctx() -> co.Context:
        return co.Context(out=out, config=PAIR_CONFIG, sim=True, stretch=STRETCH,
                          show_progress=False)

    mtime = co.stage_path(out, "excite-a", cp.PAIR_STAGES).stat().st_mtime_ns
    with pytest.raises(KeyboardInterrupt):
        co.commission(ctx(), restart_from="excite-b", until="excite-b")
    assert calls == ["excite-train-b", "excite-test-b"]
    assert not co.stage_path(out, "excite-b", cp.PAIR_STAGES).is_file()
    assert not co.stage_path(out, "train-a", cp.PAIR_STAGES).is_file()  # after it: discarded
    calls.clear()
    co.commission(ctx(), until="excite-b")  # continues with excite-b only
    assert calls == ["excite-train-b", "excite-test-b"]
    assert co.stage_path(out, "excite-a", cp.PAIR_STAGES).stat().st_mtime_ns == mtime
    with pytest.raises(co.StageError, match="excitation_stretch"):
        co.commission(dataclasses.replace(ctx(), stretch=0.2), until="excite-b")
