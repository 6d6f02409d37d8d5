"""`smactl commission`: the verdicts and their thresholds, γ without a heating curve, the thermal
self-consistency check, the plant spec, resuming after an interruption, and (slow) the whole
sequence on the simulator with a user's plant model."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np
import pytest
import yaml

from smactl.controller import cli
from smactl.controller.core.robustness import gain_bound
from smactl.controller.core.thermal import ThermalModel
from smactl.controller.ident import commission as cm

USER_PLANT = "smactl.sim.plant.example_user_plant:make_plant"


# --- verdicts (every path) -------------------------------------------------------------------


def _cons(spread_k: float, rise_k: float = 40.0) -> cm.Consistency:
    return cm.Consistency((10.0, 20.0), ((50.0, 55.0), (50.0 + spread_k, 55.0)), spread_k,
                          rise_k)


@pytest.mark.parametrize(("spread", "level"), [(0.4, "good"), (2.0, "fair"), (4.0, "poor")])
def test_thermal_verdict(spread: float, level: str) -> None:
    v = cm.thermal_verdict(_cons(spread))
    assert v.level == level
    assert ("identify_two_node" in v.text) == (level != "good")


@pytest.mark.parametrize(("rms", "level"), [(0.5, "good"), (1.1, "fair"), (1.7, "poor")])
def test_hrnn_verdict(rms: float, level: str) -> None:
    v = cm.hrnn_verdict(rms, 60.0)  # 1 % of 60° = 0.6°, 2 % = 1.2°
    assert v.level == level and f"HRNN test RMS {rms:.2f}°" in v.text
    assert ("check the thermal verdict" in v.text) == (level != "good")  # no evidence given
    assert cm.hrnn_verdict(0.1, 0.0).level == "poor"  # no range: never good


def _rate_evidence(growth: float, seed: int = 0) -> cm.RateResidual:
    """Residuals whose spread grows linearly from 1 to ``growth`` over the rates 0…10 K/s."""
    rng = np.random.default_rng(seed)
    rate = rng.uniform(0.0, 10.0, 4000)
    resid = rng.standard_normal(4000) * (1.0 + (growth - 1.0) * rate / 10.0)
    return cm.residual_by_rate(rate, resid)


def test_residual_by_rate_bins() -> None:
    rr = cm.residual_by_rate(np.array([4.0, -1.0, 3.0, 2.0] * 4), np.array([4, 1, 3, 2.0] * 4),
                             n_bins=4)
    assert rr.rate_k_per_s == (1.0, 2.0, 3.0, 4.0) and rr.rms_deg == (1.0, 2.0, 3.0, 4.0)
    assert rr.growth == 4.0
    assert _rate_evidence(5.0).growth > 2.5 and _rate_evidence(1.0).growth < 1.3
    with pytest.raises(ValueError):
        cm.residual_by_rate(np.ones(5), np.ones(5))


def test_hrnn_remedy_lag_from_the_rate() -> None:
    """A residual that grows with the rate: lag → the two-node model, and once the training
    temperatures come from it, a slower excitation."""
    ev = cm.FitEvidence(thermal_fraction=0.01, by_rate=_rate_evidence(5.0))
    v = cm.hrnn_verdict(1.7, 60.0, evidence=ev)
    assert v.level == "poor" and "identify_two_node" in v.text and "stretch" not in v.text
    ev2 = cm.FitEvidence(thermal_fraction=0.01, by_rate=_rate_evidence(5.0), two_node=True)
    assert "--excitation-stretch 2" in cm.hrnn_remedy(ev2)


def test_hrnn_remedy_lag_from_the_thermal_consistency() -> None:
    ev = cm.FitEvidence(thermal_fraction=0.19, by_rate=_rate_evidence(1.0))
    text = cm.hrnn_remedy(ev)
    assert "identify_two_node" in text
    assert "not consistent across rates" in text and "moves fastest" not in text  # the why


def test_hrnn_remedy_uniform_residual() -> None:
    """Uniform in the rate and a consistent thermal model: more data / grid / γ, not lag."""
    ev = cm.FitEvidence(thermal_fraction=0.01, by_rate=_rate_evidence(1.0))
    text = cm.hrnn_remedy(ev)
    assert "more data" in text and "γ" in text
    assert "identify_two_node" not in text and "stretch" not in text
    assert cm.hrnn_verdict(0.3, 60.0, evidence=ev).level == "good"  # good: no remedy
    assert "more data" not in cm.hrnn_verdict(0.3, 60.0, evidence=ev).text


def test_inverse_verdict_against_bound_8() -> None:
    th = ThermalModel()
    bound = gain_bound(th, 10.0, 16.0, 24.0)  # k_min from eq (8) for ΔT = 10 K
    assert bound.k_min_v2 > 0
    ample = dataclasses.replace(bound, k_used_v2=2.0 * bound.k_min_v2)
    assert cm.inverse_verdict(10.0, ample).level == "good"
    tight = dataclasses.replace(bound, k_used_v2=1.05 * bound.k_min_v2)
    assert cm.inverse_verdict(10.0, tight).level == "fair"
    low = dataclasses.replace(bound, k_used_v2=0.5 * bound.k_min_v2)
    v = cm.inverse_verdict(10.0, low)
    assert v.level == "poor" and "VIOLATES" in v.text and "smc.k_switch" in v.text


@pytest.mark.parametrize(("rms", "base", "level"), [
    (0.85, 0.80, "good"), (1.0, 0.80, "fair"), (1.3, 0.80, "poor"),
    (0.9, None, "good"), (1.9, None, "fair"), (2.5, None, "poor")])
def test_validation_verdict(rms: float, base: float | None, level: str) -> None:
    assert cm.validation_verdict(rms, base, 20.0).level == level


def test_nominal_gamma_keeps_the_papers_steady_rise() -> None:
    g = cm.nominal_gamma(0.4)
    assert g / 0.4 == pytest.approx(2.47 / 0.637)
    with pytest.raises(ValueError):
        cm.nominal_gamma(0.0)


# --- the thermal model's consistency ---------------------------------------------------------


def _first_order_run(volts: np.ndarray, dt: float, lag_s: float = 0.0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A plant whose heating branch is a logistic of the tendon temperature; with ``lag_s``
    the tendon follows eq 13's temperature through a first-order lag (a second thermal node)."""
    th = ThermalModel(0.5, 2.0, 20.0)
    t = dt * np.arange(volts.size)
    temp, tw = th.t_inf_c, th.t_inf_c
    ang = np.empty(volts.size)
    for k, v in enumerate(volts):
        ang[k] = 60.0 / (1.0 + math.exp(-(tw - 55.0) / 3.0))
        temp = th.step_exact(temp, float(v), dt)
        tw = tw + (temp - tw) * (1.0 - math.exp(-dt / lag_s)) if lag_s > 0 else temp
    return t, volts, ang


def test_consistency_is_tight_on_a_first_order_plant_and_flags_a_lag() -> None:
    dt = 0.02
    step_a = np.r_[np.full(1000, 3.3), np.zeros(1000)]
    step_b = np.r_[np.full(1000, 3.6), np.zeros(1000)]
    ramp = np.minimum(0.0245 * dt * np.arange(8000), 3.8)
    th = ThermalModel(0.5, 2.0, 20.0)
    good = cm.thermal_consistency([_first_order_run(v, dt) for v in (step_a, step_b, ramp)], th)
    assert good.fraction < 0.01 and cm.thermal_verdict(good).level == "good"
    lagged = cm.thermal_consistency(
        [_first_order_run(v, dt, lag_s=3.0) for v in (step_a, step_b, ramp)], th)
    assert lagged.fraction > 0.06 and cm.thermal_verdict(lagged).level == "poor"
    with pytest.raises(ValueError, match="at least two runs"):
        cm.thermal_consistency([_first_order_run(step_a, dt)], th)


# --- the plant spec --------------------------------------------------------------------------


def test_plant_spec() -> None:
    from smactl.controller.workflows.commission import load_plant

    factory, params = load_plant(USER_PLANT)
    assert params is None and factory is not None
    p = factory()
    p.step(4.0, 20.0)
    assert p.angle_deg > 50.0 and factory().angle_deg < 0.1  # fresh plant per call
    _, params = load_plant("config/plant.yaml")
    assert params is not None and factory is not None
    for bad, msg in (("nomodule", "module:factory"), ("no.such.module:f", "cannot load"),
                     ("math:pi", "not callable"), ("builtins:object", "no 'step'")):
        with pytest.raises(ValueError, match=msg):
            load_plant(bad)


def test_cli_refuses_bad_input(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
                               ) -> None:
    assert cli.main(["commission", "--out", str(tmp_path)]) == 2
    assert "--config" in capsys.readouterr().err
    assert cli.main(["commission", "--config", "config/sim.yaml", "--plant", USER_PLANT]) == 2
    assert "--plant needs --sim" in capsys.readouterr().err
    assert cli.main(["commission", "--sim", "--plant", "nomodule", "--out", str(tmp_path)]) == 1
    assert "module:factory" in capsys.readouterr().err


# --- resume after an interruption (real lockstep runs) -----------------------------------------


@pytest.mark.slow
def test_resume_after_an_interruption(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    from smactl.controller.workflows import commission as cmd

    out = tmp_path / "c"
    # 10 %-length excitations: the resume logic is what is tested, not the data (CI time)
    args = ["commission", "--sim", "--plant", USER_PLANT, "--out", str(out), "--no-progress",
            "--until", "excite", "--excitation-stretch", "0.1"]
    real = cmd.run_profile
    calls: list[str] = []
    interrupt = [True]

    def interrupted(ctx: cmd.Context, profile: object, kind: str, stage: str, seed: int,
                    excitation: str | None = None) -> pathlib.Path:
        calls.append(kind)
        if kind == "excite-test" and interrupt[0]:  # Ctrl-C in the middle of the excite stage
            interrupt[0] = False
            raise KeyboardInterrupt
        return real(ctx, profile, kind, stage, seed, excitation)

    monkeypatch.setattr(cmd, "run_profile", interrupted)
    assert cli.main(args) == 130
    assert "rerun the same command" in capsys.readouterr().err
    ident = cmd.stage_path(out, "identify")
    assert ident.is_file() and not cmd.stage_path(out, "excite").is_file()
    rec = json.loads(ident.read_text())
    assert rec["verdict"]["level"] == "good" and rec["outputs"]["thermal"]["h_per_s"] > 0
    assert "[identify] good" in cmd.stage_path(out, "identify").with_suffix(".log").read_text()
    mtime = ident.stat().st_mtime_ns
    calls.clear()
    assert cli.main(args) == 0  # continues: identify is not run again
    assert calls == ["excite-train", "excite-test"]
    assert "[identify] done earlier" in capsys.readouterr().out
    assert ident.stat().st_mtime_ns == mtime and cmd.stage_path(out, "excite").is_file()
    # other settings on the same folder are refused, naming them
    assert cli.main([*args, "--t-inf-c", "25"]) == 1
    assert "t_inf_c" in capsys.readouterr().err
    # --restart-from excite runs excite again, keeps identify
    calls.clear()
    assert cli.main([*args, "--restart-from", "excite"]) == 0
    assert calls == ["excite-train", "excite-test"] and ident.stat().st_mtime_ns == mtime


# --- end to end ------------------------------------------------------------------------------


@pytest.mark.slow
def test_commission_sim_end_to_end_on_a_users_plant(tmp_path: pathlib.Path) -> None:
    """From nothing to a validated model and gains on a plant the project was never tuned on
    (sim/plant/example_user_plant.py: h 0.40, γ 1.80, T∞ 22 °C, its own hysteresis)."""
    out, js = tmp_path / "c", tmp_path / "c.json"
    assert cli.main(["commission", "--sim", "--plant", USER_PLANT, "--t-inf-c", "22",
                     "--out", str(out), "--json", str(js), "--no-progress"]) == 0
    data = json.loads(js.read_text())
    assert [s["name"] for s in data["stages"]] == list(cm_stages())
    for s in data["stages"]:
        assert s["seconds"] >= 0 and s["verdict"].split(":")[0] in ("good", "fair", "poor",
                                                                     "skipped")
    v = data["validation"]
    assert v["reference"] == "sine" and v["freq_hz"] == 0.1
    assert math.isfinite(v["rms_error_deg"]) and math.isfinite(data["baseline_rms_error_deg"])
    assert v["rms_error_deg"] < 2.0  # tracks the 5–25° sine (the baseline is another plant's)
    ident = json.loads((out / "stages" / "01-identify.json").read_text())["outputs"]
    assert ident["thermal"]["h_per_s"] == pytest.approx(0.40, rel=0.05)  # step pair
    assert ident["thermal"]["t_inf_c"] == 22.0
    cfg = yaml.safe_load((out / "commissioned.yaml").read_text())
    assert cfg["controller"]["thermal"] == ident["thermal"]
    assert (out / cfg["controller"]["hrnn_model"]).is_file()
    from smactl.controller.config.daemon_config import load_daemon_config

    loaded = load_daemon_config(out / "commissioned.yaml")  # a valid config, the model found
    assert loaded.config.controller.thermal.h_per_s == ident["thermal"]["h_per_s"]
    # the safety filter's window check, set from what the validation run's model check saw
    val = json.loads((out / "stages" / "05-validate.json").read_text())["outputs"]
    from smactl.controller.runtime.safety import window_limit_deg

    assert val["window_peak_deg"] > 0
    assert val["drift_window_limit_deg"] == window_limit_deg(val["window_peak_deg"])
    assert loaded.config.safety.drift_window_limit_deg == pytest.approx(
        window_limit_deg(val["window_peak_deg"]), abs=1e-3)
    assert (out / "commissioned.yaml").read_text().startswith("# Written by `smactl commission`")
    report = (out / "report.md").read_text()
    for fig in ("fig-identification.png", "fig-hrnn.png", "fig-inverse.png",
                "fig-validation.png"):
        assert (out / fig).stat().st_size > 10_000 and fig in report


def cm_stages() -> tuple[str, ...]:
    from smactl.controller.workflows.commission import STAGES

    return STAGES


# --- γ without a heating curve ---------------------------------------------------------------


SEEDS = (3, 4, 5)  # tracker-noise seeds of the validation runs


def _wrong_gamma_rms(tmp_path: pathlib.Path) -> dict[float, list[float]]:
    """Validation-sine RMS error (second period) per γ scale α and noise seed: the HRNN trained
    on eq-13 temperatures with γ' = αγ, the IISMC as commissioning tunes it (options on) at the
    paper's gains, on the example user plant (whose true h, γ, T∞ are known exactly)."""
    from smactl.controller.config.controller_config import build_controller
    from smactl.controller.ident.excitation import excitation_profile
    from smactl.controller.runlog.datasets import datasets_from_logs
    from smactl.controller.workflows import identify as ident
    from smactl.controller.workflows.commission import _validation_reference
    from smactl.controller.workflows.iismc_variants import recommended
    from smactl.controller.workflows.simrun import SimOptions, run_sim
    from smactl.controller.workflows.train import train
    from smactl.sim.plant.example_user_plant import ExampleParams, make_plant

    p = ExampleParams()
    logs = [ident.run_and_log(excitation_profile(w, 1.0, 3.1), tmp_path, f"excite-{w}",
                              seed=i, show_progress=False, extra_metadata={"excitation": w},
                              plant=make_plant)
            for i, w in enumerate(("train", "test"))]
    ref = _validation_reference()
    rms: dict[float, list[float]] = {}
    for alpha in (1.0, 0.7, 1.4):
        th = ThermalModel(p.h_per_s, alpha * p.gamma_k_per_s_v2, p.t_inf_c)
        tr, te = datasets_from_logs(logs, th, "eq13")
        model, _ = train(tr, te, "nnls")
        cfg = dataclasses.replace(recommended(), thermal=th)
        rms[alpha] = []
        for seed in SEEDS:
            r = run_sim(build_controller(cfg, model=model), ref, 2 * ref.period_s,
                        SimOptions(plant=make_plant, seed=seed))[0]
            rms[alpha].append(r.rms_error_deg(ref.period_s, 2 * ref.period_s))
    return rms


@pytest.mark.slow
def test_a_wrong_gamma_costs_little_with_the_options(tmp_path: pathlib.Path) -> None:
    """γ × 0.7 and × 1.4 (no heating curve: the nominal γ may be that far off) keep the
    validation sine within 1.3 × the true γ's error + 0.05°, mean over three noise seeds, and
    under 1°. Measured (docs/commissioning.md): true γ 0.56 ± 0.10°, × 0.7 0.61 ± 0.06°, × 1.4
    0.52 ± 0.04° (mean ± sd over seeds 3, 4, 5). The earlier one-seed claim (within 15 % +
    0.05°) failed on another CPU: one seed's error spans 0.45–0.69° at the true γ, so only the
    mean over seeds is a statement. The paper's law alone is 2–3.4° here (not absorbed)."""
    rms = _wrong_gamma_rms(tmp_path)
    mean = {a: float(np.mean(v)) for a, v in rms.items()}
    assert mean[1.0] < 1.0, rms
    for alpha in (0.7, 1.4):
        assert mean[alpha] <= 1.3 * mean[1.0] + 0.05, rms
        assert mean[alpha] < 1.0, rms


def test_fit_evidence_from_a_lagging_temperature() -> None:
    """An HRNN evaluated on temperatures that lag the ones that made the angles: the residual
    grows with the rate and the remedy is the two-node model; on the right temperatures it
    does not."""
    from smactl.controller.core import hrnn
    from tests.fixtures_control import make_model

    tf = np.linspace(0.3, 0.7, 12)
    m = make_model(tf, tf - 0.1, np.full(12, 1 / 12), chi=80.0)
    dt = 0.02
    t = np.arange(0.0, 60.0, dt)
    temp = 50.0 + 20.0 * np.sin(2 * np.pi * t / np.where(t < 30.0, 12.0, 4.0))
    angle = hrnn.predict_deg(m, temp)
    lagged = np.empty_like(temp)  # the model's temperature: a 0.8 s first-order lag behind
    lagged[0] = temp[0]
    for k in range(1, t.size):
        lagged[k] = lagged[k - 1] + dt / 0.8 * (temp[k - 1] - lagged[k - 1])
    ev = cm.fit_evidence(m, lagged, angle, dt)
    assert ev.by_rate is not None and ev.by_rate.growth > cm.RATE_GROWTH
    assert "identify_two_node" in cm.hrnn_remedy(ev)
    noisy = angle + 0.3 * np.random.default_rng(1).standard_normal(angle.size)
    ev_ok = cm.fit_evidence(m, temp, noisy, dt, thermal_fraction=0.01)
    assert ev_ok.by_rate is not None and ev_ok.by_rate.growth < 1.5
    assert "more data" in cm.hrnn_remedy(ev_ok)


# --- one thermal node or two (issue 18, item 1) ------------------------------------------------


def _sim_ctx(tmp_path: pathlib.Path, params: object | None) -> object:
    """A commissioning context on the simulator: the shipped plant (``params`` None), or
    ``params`` written as a plant YAML (``sim.plant.variants.write_plant``)."""
    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows.simrun import SIM_CONFIG
    from smactl.sim.plant.variants import write_plant

    spec = None
    if params is not None:
        spec = str(tmp_path / "plant.yaml")
        write_plant(params, pathlib.Path(spec))
    ctx = cc.Context(out=tmp_path / "c", config=SIM_CONFIG, sim=True, plant_spec=spec,
                     show_progress=False)
    if spec is not None:
        ctx.plant_factory, ctx.plant_params = cc.load_plant(spec)
    return ctx


@pytest.mark.slow
def test_identify_stays_one_node_on_the_shipped_plant(tmp_path: pathlib.Path) -> None:
    """The shipped single-node plant: the data do not support two nodes; the later stages get
    eq 13 as before (the step pair's h, the nominal γ), and no ``thermal_sleeve``."""
    from smactl.controller.workflows import commission as cc

    ctx = _sim_ctx(tmp_path, None)
    cc.commission(ctx, until="identify")  # type: ignore[arg-type]
    res = ctx.results["identify"]  # type: ignore[attr-defined]
    o = res["outputs"]
    assert o["thermal_model"] == "one-node" and o["thermal_sleeve"] is None
    assert o["two_node"]["choice"] == "one-node" and o["two_node"]["error"] is None
    th = ThermalModel(**o["thermal"])
    assert th.gamma_k_per_s_v2 == pytest.approx(cm.nominal_gamma(th.h_per_s))
    assert cc.model_of(res) == th and cc.controller_thermal(res) == (th, None)
    assert cc.tune_base(res).thermal_sleeve is None and cc.tune_base(res).iismc.estimate_thermal
    assert "one-node thermal model (eq 13)" in res["verdict"]["text"]
    assert res["verdict"]["level"] == "good"


@pytest.mark.slow
def test_a_lagged_plant_is_commissioned_with_two_nodes(tmp_path: pathlib.Path) -> None:
    """sleeve × 4 (a lag one h cannot follow): the identify stage chooses two nodes, the HRNN
    is trained on the two-node tendon temperatures, the twin runs the two-node model and the
    commissioned config loads with ``controller.thermal_sleeve`` (the observer, u_eq and Tr
    limits use it)."""
    from smactl.controller.config.controller_config import build_controller
    from smactl.controller.config.daemon_config import load_daemon_config
    from smactl.controller.core import hrnn
    from smactl.controller.core.controllers import Iismc
    from smactl.controller.core.thermal import TwoNodeThermal
    from smactl.controller.runlog.datasets import datasets_from_logs
    from smactl.controller.workflows import commission as cc
    from smactl.sim.plant.variants import variant_params

    params = variant_params("sleeve-x4")
    ctx = _sim_ctx(tmp_path, params)
    cc.commission(ctx, until="train")  # type: ignore[arg-type]
    res = ctx.results  # type: ignore[attr-defined]
    o = res["identify"]["outputs"]
    assert o["thermal_model"] == "two-node", res["identify"]["verdict"]
    two = TwoNodeThermal(**o["thermal_sleeve"])
    assert two.lag_s == pytest.approx(1.0 / params.thermal.poles_per_s()[0], rel=0.10)
    assert res["identify"]["verdict"]["text"].startswith("two-node thermal model")
    assert o["consistency_two_node"]["spread_k"] < o["consistency"]["spread_k"]
    # train: the HRNN's eq-13 temperatures are the two-node model's tendon node
    model = hrnn.load(res["train"]["outputs"]["model"])
    assert model.training["thermal_sleeve"] == o["thermal_sleeve"]
    logs = res["excite"]["outputs"]["logs"]
    _, test = datasets_from_logs([logs["train"], logs["test"]], two, "eq13")
    rms = float(np.sqrt(np.mean((hrnn.predict_deg(model, test.temp_c) - test.angle_deg) ** 2)))
    assert rms == pytest.approx(res["train"]["outputs"]["fit"]["test_rms_deg"], rel=1e-6)
    ev = res["train"]["outputs"]["evidence"]  # the HRNN verdict's evidence: two-node's
    assert ev["two_node"] and ev["thermal_fraction"] < cm.THRESHOLDS.thermal_good
    assert "stretch" not in res["train"]["verdict"]["text"]
    # tune: the twin runs the two-node model; the controller uses it (no h/γ estimate)
    score = cc.TwinScore(ctx.config, cc.model_of(res["identify"]),  # type: ignore[attr-defined]
                         res["train"]["outputs"]["model"])
    assert score.twin().config.thermal.two_node() == two
    from smactl.sim.plant.twin import load_twin

    assert load_twin(cc.write_commissioned_twin(ctx, score)).config.thermal.two_node() == two  # type: ignore[arg-type]
    base = cc.tune_base(res["identify"])
    assert base.thermal_sleeve == two and base.thermal == two.first_order()
    assert not base.iismc.estimate_thermal
    path = cc.write_config(ctx, base, pathlib.Path(res["train"]["outputs"]["model"]))  # type: ignore[arg-type]
    loaded = load_daemon_config(path).config.controller
    assert loaded.thermal_sleeve == two
    ctrl = build_controller(loaded, config_dir=path.parent)
    assert isinstance(ctrl, Iismc) and ctrl.model_thermal == two


def test_train_evidence_chooses_the_remedy_from_the_identify_stage() -> None:
    """The train stage's HRNN verdict: its remedy from ``fit_evidence`` with the consistency of
    the model the temperatures came from — one node and inconsistent: identify the two-node
    model; two nodes and consistent, the residual uniform in the rate: more data, not a
    slower excitation."""
    from smactl.controller.core import hrnn
    from smactl.controller.workflows.commission import train_evidence
    from tests.fixtures_control import make_model

    tf = np.linspace(0.3, 0.7, 12)
    m = make_model(tf, tf - 0.1, np.full(12, 1 / 12), chi=80.0)
    dt = 0.02
    t = np.arange(0.0, 60.0, dt)
    temp = 50.0 + 20.0 * np.sin(2 * np.pi * t / 8.0)
    noise = np.random.default_rng(0).normal(0.0, 1.0, t.size)
    test = hrnn.Dataset(temp, hrnn.predict_deg(m, temp) + noise)
    one = {"outputs": {"thermal_sleeve": None, "consistency": {"spread_k": 7.0, "rise_k": 40.0},
                       "consistency_two_node": {"spread_k": 0.1, "rise_k": 40.0}}}
    ev = train_evidence(one, m, test, dt)
    assert ev.thermal_fraction == pytest.approx(7.0 / 40.0) and not ev.two_node
    v = cm.hrnn_verdict(1.5, 50.0, evidence=ev)
    assert v.level == "poor" and "identify the two-node" in v.text and "stretch" not in v.text
    two = {"outputs": {**one["outputs"], "thermal_sleeve": {"mu": 12.0}}}
    ev = train_evidence(two, m, test, dt)
    assert ev.thermal_fraction == pytest.approx(0.1 / 40.0) and ev.two_node
    v = cm.hrnn_verdict(1.5, 50.0, evidence=ev)
    assert "more data" in v.text and "stretch" not in v.text


# --- the twin commissioning tuned on (issue 18, item 6) ----------------------------------------


def _twin_ctx(tmp_path: pathlib.Path, sleeve: dict[str, float] | None) -> tuple[object, object]:
    """A context whose identify stage found eq 13 (h 0.6) and, with ``sleeve``, two nodes; the
    trained model a copy of the shipped one; and the tune stage's twin score."""
    import shutil

    from smactl.controller.config.controller_config import DEFAULT_MODEL
    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows.simrun import SIM_CONFIG

    out = tmp_path / "c"
    out.mkdir()
    model = out / cc.MODEL_FILE
    shutil.copy(DEFAULT_MODEL, model)
    ctx = cc.Context(out=out, config=SIM_CONFIG, sim=True)
    th = ThermalModel(0.6, cm.nominal_gamma(0.6), 21.0)
    ctx.results["identify"] = {"outputs": {
        "thermal": dataclasses.asdict(th), "thermal_sleeve": sleeve,
        "thermal_model": "one-node" if sleeve is None else "two-node",
        "h_method": "step pair", "gamma_method": "nominal"}}
    score = cc.TwinScore(SIM_CONFIG, cc.model_of(ctx.results["identify"]), str(model))
    return ctx, score


@pytest.mark.parametrize("sleeve", [None, {"h_ws_per_s": 2.7, "mu": 24.0, "h_sa_per_s": 0.2,
                                           "gamma_w_k_per_s_v2": 7.0, "t_inf_c": 21.0}])
def test_commissioning_writes_the_twin_it_tuned_on(tmp_path: pathlib.Path,
                                                   sleeve: dict[str, float] | None) -> None:
    """``DIR/twin.yaml`` is the tune stage's twin: ``smactl tune --twin`` (its evaluator)
    loads the same thermal model (two nodes as ``thermal.sleeve``), HRNN and tracker, and its
    plant gives the same angles."""
    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows.tune import TwinEvaluator
    from smactl.sim.plant.twin import TwinPlant

    ctx, score = _twin_ctx(tmp_path, sleeve)
    path = cc.write_commissioned_twin(ctx, score)  # type: ignore[arg-type]
    assert path == ctx.out / "twin.yaml"  # type: ignore[attr-defined]
    text = path.read_text()
    assert text.startswith("# smactl twin") and "hrnn_model: hrnn-commissioned.json" in text
    got, want = TwinEvaluator(str(path)).twin(), score.twin()  # type: ignore[attr-defined]
    assert got.config.thermal == want.config.thermal
    assert got.config.tracker == want.config.tracker
    assert (got.config.thermal.two_node() is None) == (sleeve is None)
    assert np.array_equal(got.model.weights_sq, want.model.weights_sq)
    a, b = TwinPlant(got.config.thermal, got.model), TwinPlant(want.config.thermal, want.model)
    for v in (3.5, 3.5, 0.0, 2.0):
        assert a.step(v, 5.0) == b.step(v, 5.0)


@pytest.mark.slow
def test_the_commissioned_twin_tunes_the_baseline(tmp_path: pathlib.Path) -> None:
    """`smactl tune --controller pi --twin DIR/twin.yaml` runs on it (one population, budget 8)."""
    from smactl.controller.workflows import commission as cc

    ctx, score = _twin_ctx(tmp_path, {"h_ws_per_s": 2.7, "mu": 24.0, "h_sa_per_s": 0.2,
                                      "gamma_w_k_per_s_v2": 7.0, "t_inf_c": 21.0})
    path = cc.write_commissioned_twin(ctx, score)  # type: ignore[arg-type]
    out = tmp_path / "pi.yaml"
    assert cli.main(["tune", "--controller", "pi", "--twin", str(path), "--budget", "8",
                     "--workers", "1", "--no-progress", "-o", str(out)]) == 0
    tuning = yaml.safe_load(out.read_text())["tuning"]
    assert math.isfinite(tuning["score"]) and tuning["twin"] == str(path)


def test_a_tune_setting_needs_a_restart_from_tune_only(tmp_path: pathlib.Path) -> None:
    """The tune stage's own settings (ensemble, budget) invalidate only it: a rerun with
    another one is refused unless it restarts from ``tune``; the others still need
    ``identify``. A folder from before the tune settings existed reads as their defaults."""
    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows.simrun import SIM_CONFIG

    ctx = cc.Context(out=tmp_path, config=SIM_CONFIG, sim=True)
    cc._check_settings(ctx, None, cc.STAGES)
    (tmp_path / "stages").mkdir()
    for name in cc.STAGES[:cc.STAGES.index("tune") + 1]:
        cc.stage_path(tmp_path, name).write_text("{}")
    ens = dataclasses.replace(ctx, tune_ensemble="default")
    assert ens.budget() == cc.TUNE_BUDGET_ENSEMBLE and ctx.budget() == cc.TUNE_BUDGET
    with pytest.raises(cc.StageError, match=r"tune_ensemble.*--restart-from tune"):
        cc._check_settings(ens, None, cc.STAGES)
    with pytest.raises(cc.StageError, match="--restart-from tune"):
        cc._check_settings(ens, "validate", cc.STAGES)
    cc._check_settings(ens, "tune", cc.STAGES)  # accepted, and now the stored settings
    with pytest.raises(cc.StageError, match=r"seed.*--restart-from identify"):
        cc._check_settings(dataclasses.replace(ens, seed=1), "tune", cc.STAGES)
    cc._check_settings(dataclasses.replace(ens, seed=1), "identify", cc.STAGES)
    # an older folder's file, without the tune keys: the defaults, so nothing changed
    old = {k: v for k, v in ctx.settings().items() if not k.startswith("tune_")}
    (tmp_path / "commission.json").write_text(json.dumps({"settings": old}))
    cc._check_settings(ctx, None, cc.STAGES)


def test_the_cli_refuses_a_bad_tune_ensemble_before_any_stage(
        tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "ens.yaml"
    bad.write_text("members:\n  - references: [sine 0.05]\n    h_scal: 1.1\n")
    out = tmp_path / "c"
    assert cli.main(["commission", "--sim", "--out", str(out), "--no-progress",
                     "--tune-ensemble", str(bad)]) == 2
    assert "h_scal" in capsys.readouterr().err and not out.exists()
    assert cli.main(["commission", "--sim", "--out", str(out), "--no-progress",
                     "--tune-ensemble", "default", "--tune-budget", "15"]) == 2
    assert "at least 16" in capsys.readouterr().err and not out.exists()


@pytest.mark.slow
def test_the_tune_stage_tunes_over_an_ensemble_around_the_commissioned_twin(
        tmp_path: pathlib.Path) -> None:
    """``--tune-ensemble``: the stage writes the twin, tunes over the ensemble made from it
    (here one member, the fewest candidates its search can run) and records both the
    objective and the validation sine's
    score; the commissioned config holds the tuned gains."""
    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows import ensemble as en

    ctx, _ = _twin_ctx(tmp_path, None)
    spec = tmp_path / "one.yaml"
    spec.write_text(en.spec_yaml(en.EnsembleSpec((en.Member(("sine 0.1",), "latency 30 ms",
                                                            latency_s=0.03),), name="one")))
    from smactl.controller.workflows.tune import min_budget

    budget = min_budget("iismc", ensemble=True)
    assert budget == 16  # a population of 10 within the 60 % DE gets (16 − ⌊6.4⌋)
    ctx.tune_ensemble, ctx.tune_budget = str(spec), budget  # type: ignore[attr-defined]
    ctx.results["train"] = {"outputs": {"model": str(ctx.out / cc.MODEL_FILE)}}  # type: ignore
    out, verdict = cc.stage_tune(ctx)  # type: ignore[arg-type]
    tuned = out["tuned"]
    assert tuned["evaluations"] == budget and tuned["ensemble"] == str(spec)
    assert math.isfinite(tuned["objective"]) and math.isfinite(tuned["score_deg"])
    assert "over the ensemble" in verdict.text
    assert pathlib.Path(out["twin"]).is_file()
    cfg = yaml.safe_load(pathlib.Path(out["config"]).read_text())["controller"]
    for key, value in tuned["gains"].items():
        section, _, name = key.rpartition(".")
        got = cfg[section][name] if section else cfg[name]
        assert got == pytest.approx(value)
