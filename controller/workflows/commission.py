"""Commissioning: from nothing to a tuned controller for a new beam (``smactl commission``).

:func:`commission` runs the stages on a :class:`Context` and returns the summary; messages go
through ``Context.echo`` (the CLI prints them) and into each stage's log file.

The stages, in order (each one's outputs in ``DIR/stages/NN-name.json``, its messages in
``DIR/stages/NN-name.log``, its run logs under ``DIR/logs/name/``):

1. ``identify``  two voltage steps from cold (3.3 V, 3.6 V; 20 s on, 20 s off) and the paper's
   24.5 mV/s ramp up to 10° below the safety supervisor's ``safety.angle_max_deg`` (at most
   50°; its voltage there caps the excitations, so that they never trip the supervisor — the
   paper's excitation reaches ≈ 70° on the default plant, past the shipped configs' 60°):
   h from the step pair (no material data), γ from the heating curve if the lab has one
   (``--heating-curve``), else the nominal γ (``controller.ident.commission``: the temperature
   scale is carried consistently into the HRNN), T∞ from ``--t-inf-c`` (a thermometer).
   Then one node or two (``controller.ident.two_node.identify_two_node`` on the same runs:
   tendon + sleeve where ΔBIC and the noise floor support it). Verdict: which model and why
   (both residuals, ΔBIC, the consistency across rates with each). Where two nodes are chosen
   the later stages use them: the HRNN's temperatures, the twin (``thermal.sleeve``), and the
   commissioned config's ``controller.thermal_sleeve`` (observer eq 15, u_eq eq 10, Tr limits).
2. ``excite``    the paper's training and testing excitations (train/test roles kept in the
   logs), optionally stretched in time (``--excitation-stretch``).
3. ``train``     the HRNN on eq-13 temperatures computed with the identified model (its tendon
   node with two nodes; as on the hardware, also on the simulator); the model file. Verdict:
   test RMS against the angle range, the remedy from the evidence (``fit_evidence``: the
   residual against the temperature's rate, the thermal consistency).
4. ``tune``      the IISMC's gains, its options on, on the twin (the identified model as a
   plant, ``sim.plant.twin.TwinPlant``) through ``controller.ident.tune``, candidates on a
   local process pool (all cores). Writes the commissioned config (options included) and the
   twin it tuned on, ``DIR/twin.yaml`` (``smactl twin -o``'s format: ``smactl tune --twin``
   reads it).
5. ``validate``  a short closed loop (0.1 Hz sine, 5°–25°, two periods, the second scored) with
   the commissioned config; on the simulator also the shipped model and gains on the same run
   (the baseline). Verdicts: tracking, and the inverse HRNN's error against bound (8).
6. ``report``    ``DIR/report.md`` with figures (identification fits, HRNN train/test, inverse
   error, validation tracking: cf. the paper's Figures 9–14).

Bench or simulator: with ``--sim`` every run is a lockstep run
(``controller.workflows.simrun``) of the
config's simulated devices — the HEM plant of its ``sim.plant``, or any plant (``--plant``: a
plant YAML, or ``module:factory`` returning an object with the lockstep plant protocol). Without
it the open-loop runs go through the daemon and its safety supervisor
(``controller.runtime.daemon.run_daemon`` with an open-loop controller, as ``smactl identify
--config``), with a ``--cool-s`` wait before each run, and the validation runs the daemon with
the commissioned config.

Resuming: a stage whose file exists is not run again (its outputs are read back), so a rerun
after an interruption (Ctrl-C, a crash, a power cut) continues with the first unfinished stage;
``--restart-from STAGE`` discards that stage and the later ones. The settings that shape the
results (mode, config, plant, heating curve, T∞, stretch, seed; the tune stage's ensemble and
budget) are stored in ``DIR/commission.json``; a rerun with other settings is refused (naming
them) unless it restarts from the first stage they shape (``identify``; ``tune`` for the tune
stage's own two).

Bench time (reported): the open-loop and validation runs' durations plus the cool-down waits, as
a bench would take them (on the simulator they run faster than real time).

An antagonistic pair: a config whose ``controller.kind`` drives two channels runs the pair's
sequence (:func:`flow_for`; ``controller.workflows.commission_pair``): per-tendon stages that
call these stage functions on a one-tendon view of the :class:`Context` (``tendon``,
``hold_volts``), through the same :func:`commission` (a :class:`Flow`: stages, functions, the
inputs' check, the summary).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from smactl.controller.config.controller_config import (
    DEFAULT_MODEL,
    ControllerConfig,
    build_controller,
)
from smactl.controller.core import defaults, hrnn, references
from smactl.controller.core.iismc_options import IismcOptions
from smactl.controller.core.openloop import PairDrive, StepProfile
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal
from smactl.controller.ident import commission as cm
from smactl.controller.ident.excitation import PAIR_VOLT_SCALE, excitation_profile
from smactl.controller.runtime.lockstep import RunResult
from smactl.controller.workflows.simrun import load_plant  # noqa: F401  (its old home)

STAGES = ("identify", "excite", "train", "tune", "validate", "report")
STEP_A_V, STEP_B_V, STEP_HOLD_S, STEP_OFF_S = 3.3, 3.6, 20.0, 20.0
RAMP_UNTIL_MAX_DEG, RAMP_SAFETY_MARGIN_DEG, RAMP_HOLD_S, RAMP_OFF_S = 50.0, 10.0, 5.0, 20.0
VALIDATION = ("sine", 0.1, 5.0, 25.0)  # kind, Hz, low, high: two periods, the second scored
MODEL_FILE = "hrnn-commissioned.json"
CONFIG_FILE = "commissioned.yaml"
TWIN_FILE = "twin.yaml"  # the twin the tune stage tuned on (``smactl twin -o``'s format)


class StageError(RuntimeError):
    """A stage could not complete (message for a person)."""


@dataclass
class Context:
    out: pathlib.Path
    config: pathlib.Path
    sim: bool
    plant_spec: str | None = None
    heating_curve: pathlib.Path | None = None
    t_inf_c: float = defaults.T_INF_C
    stretch: float = 1.0
    seed: int = 0
    cool_s: float = 10.0
    show_progress: bool = True
    plant_factory: Callable[[], Any] | None = None
    plant_params: Any = None
    log_file: Any = None
    bench_s: float = 0.0
    # one tendon of an antagonistic pair (``controller.workflows.commission_pair``'s view of
    # the context): the profiles drive ``tendon``, the other is held at ``hold_volts``
    tendon: str | None = None
    hold_volts: float = 0.0
    # the tune stage: tune over this ensemble of twins around the commissioned one
    # (``controller.workflows.ensemble``: "default" or a YAML file; None: the twin alone), with
    # this many candidates (None: TUNE_BUDGET, or TUNE_BUDGET_ENSEMBLE with an ensemble)
    tune_ensemble: str | None = None
    tune_budget: int | None = None
    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    echo: Callable[[str], None] = field(default=lambda _msg: None, repr=False)

    def say(self, msg: str) -> None:
        """A message for a person: echoed, and written to the running stage's log file."""
        self.echo(msg)
        if self.log_file is not None:
            self.log_file.write(msg + "\n")
            self.log_file.flush()

    def folder(self, stage: str) -> str:
        """A stage's folder name under ``DIR/logs`` (a pair's tendon: ``stage-a``, ``stage-b``)."""
        return stage if self.tendon is None else f"{stage}-{self.tendon}"

    @property
    def model_file(self) -> str:
        """The trained HRNN's file name in ``DIR`` (a pair: one per tendon)."""
        return MODEL_FILE if self.tendon is None else MODEL_FILE.replace(".json",
                                                                          f"-{self.tendon}.json")

    def settings(self) -> dict[str, Any]:
        return {"sim": self.sim, "config": str(self.config), "plant": self.plant_spec,
                "heating_curve": None if self.heating_curve is None else str(self.heating_curve),
                "t_inf_c": self.t_inf_c, "excitation_stretch": self.stretch, "seed": self.seed,
                "tune_ensemble": self.tune_ensemble, "tune_budget": self.budget()}

    def budget(self) -> int:
        """The tune stage's number of candidates."""
        if self.tune_budget is not None:
            return self.tune_budget
        return TUNE_BUDGET if self.tune_ensemble is None else TUNE_BUDGET_ENSEMBLE


# The stage a setting first shapes (a changed setting needs a restart from there); the others
# shape everything from ``identify`` on.
SETTING_STAGE = {"tune_ensemble": "tune", "tune_budget": "tune"}


# --- plants ----------------------------------------------------------------------------------


def _true_thermal(ctx: Context) -> dict[str, float] | None:
    """The simulated HEM plant's apparent h, γ (for the report; None for other plants)."""
    if not ctx.sim or ctx.plant_factory is not None:
        return None
    p = ctx.plant_params
    if p is None:
        from smactl.controller.workflows.simrun import load_sim_config
        from smactl.sim.plant.hem import load_plant_params
        from smactl.sim.plant.pair import load_pair_params

        loaded = load_sim_config(ctx.config)
        if ctx.tendon is not None:  # one tendon of the config's pair plant
            p = load_pair_params(loaded.plant_path).tendons[("a", "b").index(ctx.tendon)]
        else:
            p = load_plant_params(loaded.plant_path) if loaded.plant_path else load_plant_params()
    th = p.thermal
    return {"h_per_s": th.h_per_s, "gamma_k_per_s_v2": th.gamma_k_per_s_v2,
            "t_inf_c": p.t_inf_c, "thermal_model": p.thermal_model}


# --- running ---------------------------------------------------------------------------------


def run_profile(ctx: Context, profile: Any, kind: str, stage: str, seed: int,
                excitation: str | None = None) -> pathlib.Path:
    """One open-loop run: lockstep (``--sim``) or through the daemon; returns its log."""
    from smactl.controller.workflows import identify as ident

    if ctx.sim:
        folder = ctx.out / "logs" / ctx.folder(stage)
        meta = {"excitation": excitation} if excitation else None
        drive = None if ctx.tendon is None else PairDrive(ctx.tendon, ctx.hold_volts)
        path = ident.run_and_log(profile, folder, kind, seed=seed, params=ctx.plant_params,
                                 show_progress=ctx.show_progress, extra_metadata=meta,
                                 plant=ctx.plant_factory, drive=drive,
                                 config=None if drive is None else ctx.config)
    else:
        if ctx.cool_s > 0:
            ctx.say(f"  cooling {ctx.cool_s:g} s before the run")
            time.sleep(ctx.cool_s)
        drive = None if ctx.tendon is None else PairDrive(ctx.tendon, ctx.hold_volts)
        path = ident.run_daemon_and_log(profile, ctx.config, kind,
                                        show_progress=ctx.show_progress, excitation=excitation,
                                        drive=drive)
    from smactl.controller.runlog.reader import read_run

    run = read_run(path)
    ctx.bench_s += float(run.t_s[-1] - run.t_s[0]) + (0.0 if ctx.sim else ctx.cool_s)
    ctx.say(f"  {kind}: {run.n} cycles, wrote {path}")
    return path


def _arrays(path: str | pathlib.Path, tendon: str | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s, volts, angle_deg) of a logged open-loop run from the cycle its profile started;
    ``tendon``: that tendon of a pair's run (its volts, the bend towards it)."""
    from smactl.controller.runlog.reader import read_run

    run = read_run(path)
    if tendon is not None:
        run = run.tendon(tendon)
    ran = np.isfinite(run.used_deg)  # from the first cycle the profile ran
    k0 = int(np.argmax(ran)) if np.any(ran) else 0
    t, v, a = run.t_s[k0:], run.volts[k0:], run.measured_deg[k0:]
    ok = np.isfinite(t) & np.isfinite(v) & np.isfinite(a)
    return t[ok] - t[ok][0], v[ok], a[ok]


def thermal_of(res: dict[str, Any]) -> ThermalModel:
    """The identify stage's eq-13 model (the step pair's h, γ, T∞)."""
    return ThermalModel(**res["outputs"]["thermal"])


def sleeve_of(res: dict[str, Any]) -> TwoNodeThermal | None:
    """The identify stage's two-node model where the data chose it (else None)."""
    sl = res["outputs"].get("thermal_sleeve")
    return None if sl is None else TwoNodeThermal(**sl)


def model_of(res: dict[str, Any]) -> ThermalModel | TwoNodeThermal:
    """The thermal model the later stages use: the two-node model where the identify stage
    chose it (the HRNN's eq-13 temperatures are its tendon node's), else eq 13."""
    sl = sleeve_of(res)
    return thermal_of(res) if sl is None else sl


def controller_thermal(res: dict[str, Any]) -> tuple[ThermalModel, TwoNodeThermal | None]:
    """``controller.thermal`` and ``controller.thermal_sleeve`` of the commissioned config: with
    two nodes, ``thermal`` is the two-node model's first-order summary (same steady state, h
    the slow pole; for the places that need one h) and the sleeve is set; else eq 13 and None."""
    sl = sleeve_of(res)
    return (thermal_of(res), None) if sl is None else (sl.first_order(), sl)


# --- stages ----------------------------------------------------------------------------------


def stage_identify(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    from smactl.controller.ident import identification as ide
    from smactl.controller.workflows import identify as ident

    step_a = run_profile(ctx, StepProfile(STEP_A_V, STEP_HOLD_S, STEP_OFF_S), "step", "identify",
                         ctx.seed)
    step_b = run_profile(ctx, StepProfile(STEP_B_V, STEP_HOLD_S, STEP_OFF_S), "step", "identify",
                         ctx.seed + 1)
    until_deg = _ramp_target_deg(ctx)
    ramp_prof = dataclasses.replace(
        ident.ramp_profile(defaults.RAMP_RATE_V_PER_S, until_deg, RAMP_HOLD_S,
                           max_volts=_ramp_max_volts(ctx)),
        off_s=RAMP_OFF_S)
    ramp = run_profile(ctx, ramp_prof, "ramp", "identify", ctx.seed + 2)
    runs = [_arrays(p, ctx.tendon) for p in (step_a, step_b, ramp)]
    v_cap, until_deg = _excitation_cap(ctx, runs[2], until_deg, ramp_prof.max_volts)
    pair = ide.identify_step_pair(runs[0], runs[1])
    h, h_method = pair.h_per_s, "step pair (no material data)"
    eq25 = ide.identify_step(*runs[0], t_inf_c=ctx.t_inf_c).h_eq25_per_s
    if ctx.heating_curve is not None:
        branch = ident.load_heating_curve(ctx.heating_curve)
        st = ide.identify_step(*runs[0], t_inf_c=ctx.t_inf_c, branch=branch)
        assert st.gamma_k_per_s_v2 is not None
        h, h_method = st.h_per_s, "heating transient on the lab's heating curve"
        gamma, g_method = st.gamma_k_per_s_v2, f"eq 26 on the heating curve {ctx.heating_curve}"
    else:
        gamma = cm.nominal_gamma(h)
        g_method = (f"nominal: h × {cm.PAPER_RISE_K_PER_V2:.3f} K/V² (no heating curve; the "
                    "temperature scale is carried into the HRNN)")
    thermal = ThermalModel(h, gamma, ctx.t_inf_c)
    cons = cm.thermal_consistency(runs, thermal)
    two, two_out, cons2 = _identify_two_node(runs, thermal)
    if two is not None and two.choice == "two-node":
        sleeve: TwoNodeThermal | None = two.two_node
        assert cons2 is not None
        v2 = cm.thermal_verdict(cons2)
        verdict = cm.Verdict(v2.level, (
            f"{two.verdict.text}; with it equal angles agree to {100 * cons2.fraction:.1f} % "
            f"of the rise across the steps and the ramp (one node: {100 * cons.fraction:.1f} "
            "%)"))
    else:
        sleeve = None
        v1 = cm.thermal_verdict(cons, remedy=(
            "and the two-node model does not explain the spread either (below): check that "
            "every run started cold, the tracker's noise and T∞"))
        why = (two.verdict.text if two is not None
               else f"two-node fit not possible ({two_out['error']})")
        verdict = cm.Verdict(v1.level, f"{v1.text}; {why}")
    ctx.say(f"  h = {h:.4g} 1/s ({h_method}; pair residual "
            f"{100 * pair.rms_relative_residual:.2f} %; paper eq 25: {eq25:.4g}, biased)")
    ctx.say(f"  γ = {gamma:.4g} K/(s V²) ({g_method})")
    ctx.say(f"  T∞ = {ctx.t_inf_c:g} °C (--t-inf-c; measure the room)")
    ctx.say(f"  thermal model: {'two nodes' if sleeve is not None else 'one node'} — "
            + (two.verdict.text if two is not None else f"two-node fit: {two_out['error']}"))
    true = _true_thermal(ctx)
    if true is not None:
        ctx.say(f"  [simulated plant: apparent h {true['h_per_s']:.4g}, γ "
                f"{true['gamma_k_per_s_v2']:.4g}, {true['thermal_model']}]")
    out = {"thermal": dataclasses.asdict(thermal), "h_method": h_method, "gamma_method": g_method,
           "h_pair_residual": pair.rms_relative_residual, "h_eq25_per_s": eq25,
           "logs": {"step_a": str(step_a), "step_b": str(step_b), "ramp": str(ramp)},
           "excitation_cap_volts": v_cap, "excitation_cap_deg": until_deg,
           "consistency": dataclasses.asdict(cons), "true": true,
           "thermal_model": "two-node" if sleeve is not None else "one-node",
           "thermal_sleeve": None if sleeve is None else dataclasses.asdict(sleeve),
           "two_node": two_out,
           "consistency_two_node": None if cons2 is None else dataclasses.asdict(cons2)}
    return out, verdict


def _ramp_target_deg(ctx: Context) -> float:
    """The identification ramp's target: 10° short of the supervisor's limit on the side the
    ramp bends (``angle_max_deg``; a pair's tendon B bends towards ``angle_min_deg``), at
    most ``RAMP_UNTIL_MAX_DEG``."""
    sa = _safety(ctx)
    limit = -sa.angle_min_deg if ctx.tendon == "b" else sa.angle_max_deg
    return min(RAMP_UNTIL_MAX_DEG, limit - RAMP_SAFETY_MARGIN_DEG)


def controller_v_max_volts(ctx: Context) -> float:
    """The config's ``controller.v_max_volts``: the most the commissioned controller applies."""
    from smactl.controller.config.daemon_config import load_daemon_config

    return float(load_daemon_config(ctx.config, check_files=False).config.controller.v_max_volts)


def _ramp_max_volts(ctx: Context) -> float:
    """The ramp's voltage ceiling: 4 V for one tendon; a pair's tendon: the controller's
    ``v_max_volts``."""
    return 4.0 if ctx.tendon is None else controller_v_max_volts(ctx)


PAIR_RAMP_MIN_DEG = 10.0  # a pair's tendon must bend at least this far on its ramp


def _excitation_cap(ctx: Context, ramp: tuple[np.ndarray, np.ndarray, np.ndarray],
                    until_deg: float, max_volts: float) -> tuple[float, float]:
    """The excitations' voltage ceiling and the bend it gives, from the ramp run: the voltage
    at which the (smoothed) angle passed 1° below ``until_deg`` (the ramp stops rising at the
    first noisy sample past it). One tendon must get there (else a StageError). A pair's
    tendon pulls against the antagonist's spring and may not reach it within ``max_volts``
    (the controller's limit): then the ceiling is ``max_volts``, given a bend of at least
    ``PAIR_RAMP_MIN_DEG``."""
    t, v, a = ramp
    t_c = cm.first_crossings(t, a, [until_deg - 1.0])[0]
    if math.isfinite(t_c):
        v_cap = float(np.interp(t_c, t, v))
        ctx.say(f"  ramp reached {until_deg:g}° at {v_cap:.3f} V: the excitations' ceiling")
        return v_cap, until_deg
    peak = float(np.max(cm.smooth(a)))
    if ctx.tendon is None or peak < PAIR_RAMP_MIN_DEG:
        need = until_deg if ctx.tendon is None else PAIR_RAMP_MIN_DEG
        raise StageError(f"the ramp never reached {need:g}° (up to {max_volts:g} V; at most "
                         f"{peak:.1f}°): check the tendon and the supply")
    ctx.say(f"  ramp: {peak:.1f}° towards tendon {ctx.tendon.upper()} at {max_volts:g} V "
            f"(short of {until_deg:g}°, against the antagonist): the excitations' ceiling is "
            f"{max_volts:g} V")
    return max_volts, peak


def _identify_two_node(runs: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                       thermal: ThermalModel) -> tuple[Any, dict[str, Any], Any]:
    """One node or two from the identify stage's runs (``controller.ident.two_node``), with the
    eq-13 model's steady rise per V² (γ/h: nominal, or eq 26 on a heating curve): the
    identification (None when the fit is not possible), its record for the stage's outputs,
    and the thermal consistency with the two-node model (None without one)."""
    from smactl.controller.ident.two_node import identify_two_node

    try:
        two = identify_two_node(runs, t_inf_c=thermal.t_inf_c,
                                steady_gain_k_per_v2=thermal.gamma_k_per_s_v2 / thermal.h_per_s)
    except ValueError as exc:
        return None, {"choice": "one-node", "error": str(exc)}, None
    rec = {"choice": two.choice, "verdict": two.verdict.text, "rms_one": two.rms_one,
           "rms_two": two.rms_two, "delta_bic": two.delta_bic,
           "n_residuals": two.n_residuals, "lag_s": two.lag_s,
           "one_node_fit": dataclasses.asdict(two.one_node),
           "two_node_fit": dataclasses.asdict(two.two_node), "error": None}
    return two, rec, cm.thermal_consistency(runs, two.two_node)


def _safety(ctx: Context) -> Any:
    from smactl.controller.config.daemon_config import load_daemon_config

    return load_daemon_config(ctx.config, check_files=False).config.safety


def stage_excite(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    from smactl.controller.runlog.reader import read_run

    cap = float(ctx.results["identify"]["outputs"]["excitation_cap_volts"])
    scale = 1.0 if ctx.tendon is None else PAIR_VOLT_SCALE  # a pair's: peaks at 4 V
    logs, faults = {}, 0
    for i, which in enumerate(("train", "test")):
        path = run_profile(ctx, excitation_profile(which, ctx.stretch, cap, scale),
                           f"excite-{which}", "excite", ctx.seed + 3 + i, excitation=which)
        logs[which] = str(path)
        faults += sum(1 for m in read_run(path).safety if m == "fault")
    text = (f"training and testing excitations recorded (time × {ctx.stretch:g}, at most "
            f"{cap:.3f} V), roles marked in the logs")
    if faults:
        return ({"logs": logs, "stretch": ctx.stretch, "fault_cycles": faults},
                cm.Verdict("poor", text + f"; the safety supervisor cut the power in {faults} "
                           "cycles: the data hold its interventions — check the log's events "
                           "and the safety limits, then --restart-from excite"))
    return ({"logs": logs, "stretch": ctx.stretch, "fault_cycles": 0},
            cm.Verdict("good", text + "; no safety intervention"))


def stage_train(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    from smactl.controller.core.robustness import inverse_error
    from smactl.controller.runlog.datasets import datasets_from_logs, describe_sources
    from smactl.controller.workflows.train import train

    thermal = model_of(ctx.results["identify"])  # the two-node model where chosen
    logs = ctx.results["excite"]["outputs"]["logs"]
    paths = [logs["train"], logs["test"]]
    for line in describe_sources(paths, thermal, "eq13", ctx.tendon):
        ctx.say("  " + line)
    train_data, test_data = datasets_from_logs(paths, thermal, "eq13", ctx.tendon)
    dt_s = 1.0 / _rate_hz(ctx)
    model, rep = train(train_data, test_data, "nnls", sample_period_s=dt_s,
                       source=f"smactl commission ({', '.join(paths)})")
    fo, sleeve = controller_thermal(ctx.results["identify"])
    extra = {} if sleeve is None else {"thermal_sleeve": dataclasses.asdict(sleeve)}
    model = model.with_weights(model.weights_sq, thermal=dataclasses.asdict(fo), **extra)
    path = ctx.out / ctx.model_file
    hrnn.save(model, path)
    inv = inverse_error(model, test_data)
    span = float(train_data.angle_deg.max() - train_data.angle_deg.min())
    ev = train_evidence(ctx.results["identify"], model, test_data, dt_s)
    verdict = cm.hrnn_verdict(rep.test_rms_deg, span, evidence=ev)
    ctx.say(f"  HRNN {rep.n_neurons} neurons: RMS train {rep.train_rms_deg:.3f}°, test "
            f"{rep.test_rms_deg:.3f}°; inverse max {inv.max_k:.2f} K, RMS {inv.rms_k:.2f} K; "
            f"wrote {path}")
    return ({"model": str(path), "fit": rep.as_dict(), "angle_range_deg": span,
             "inverse_error": dataclasses.asdict(inv),
             "evidence": dataclasses.asdict(ev)}, verdict)


def train_evidence(identify: dict[str, Any], model: hrnn.HrnnModel, test: hrnn.Dataset,
                   dt_s: float) -> cm.FitEvidence:
    """The evidence the HRNN verdict's remedy is chosen from (``controller.ident.commission.
    fit_evidence``): the testing residual against the training temperature's rate, the thermal
    consistency of the model the temperatures came from (the two-node model's where the
    identify stage chose it, else eq 13's), and whether that model has two nodes."""
    o = identify["outputs"]
    two = o.get("thermal_sleeve") is not None
    cons = o.get("consistency_two_node") if two else o.get("consistency")
    frac = None
    if cons and float(cons["rise_k"]) > 0:
        frac = float(cons["spread_k"]) / float(cons["rise_k"])
    return cm.fit_evidence(model, test.temp_c, test.angle_deg, dt_s, thermal_fraction=frac,
                           two_node=two)


def _rate_hz(ctx: Context) -> float:
    from smactl.controller.config.daemon_config import load_daemon_config

    return float(load_daemon_config(ctx.config, check_files=False).config.loop.rate_hz)


def _validation_reference() -> references.Reference:
    kind, f, lo, hi = VALIDATION
    return references.Reference(kind, f, low_deg=lo, high_deg=hi)  # type: ignore[arg-type]


# Evaluations on the twin: one differential-evolution population for the IISMC's 5 gains (a
# Latin hypercube of 20 that includes the shipped gains, so the result is never worse than them
# on the twin). Deliberately small, to keep commissioning within minutes; `smactl tune` on the
# commissioned twin searches further.
TUNE_BUDGET = 20
# With ``--tune-ensemble``: each candidate runs every member of the ensemble around the
# commissioned twin (12 runs for the default one), and the ensemble's search (a population of
# 2 per gain, then a compass search; docs/tuning.md) needs more candidates to converge: 40, the
# budget docs/tuning.md measured the ensemble results with (480 runs; ~7 min on 2 cores).
TUNE_BUDGET_ENSEMBLE = 40


@dataclass(frozen=True)
class TwinScore:
    """``evaluate`` for ``controller.ident.tune``: the validation reference's RMS error over its
    second period (``controller.workflows.scoring``), on the twin of the identified model and
    the trained HRNN through the one twin runner (``controller.workflows.twin.run_on_twin``)
    with the commissioning config's limits and its tracker (noise of its ``sim`` section, the
    twin's own seed). Picklable for a process pool: it carries paths and numbers."""

    config: pathlib.Path
    thermal: ThermalModel | TwoNodeThermal  # the identified model (two nodes: thermal.sleeve)
    model_path: str
    tracker_noise: bool = True

    def tracker(self) -> Any:
        from smactl.controller.workflows.twin import tracker_of_sim_config

        tracker = tracker_of_sim_config(0.0, self.config)
        if not self.tracker_noise:
            tracker = dataclasses.replace(tracker, position_noise_m=0.0,
                                          orientation_noise_deg=0.0)
        return tracker

    def twin(self) -> Any:
        from smactl.controller.workflows.twin import twin_of

        return twin_of(self.thermal, self.model_path, self.tracker())

    def write(self, path: pathlib.Path, source: str) -> pathlib.Path:
        """This twin as a twin file (``smactl twin -o``'s format, ``sim.plant.twin``), its
        HRNN path relative to the file's folder; ``smactl tune --twin PATH`` reads it."""
        from smactl.controller.workflows.twin import twin_config_of, write_twin

        rel = os.path.relpath(pathlib.Path(self.model_path).resolve(), path.parent.resolve())
        write_twin(path, twin_config_of(self.thermal, rel, self.tracker(), source))
        return path

    def run(self, cfg: Any) -> RunResult:
        from smactl.controller.workflows.twin import run_on_twin

        return run_on_twin(self.twin(), cfg, _validation_reference(), config=self.config)

    def __call__(self, cfg: Any) -> float:
        from smactl.controller.workflows.scoring import second_period

        return second_period(self.run(cfg), VALIDATION[1]).rms_error_deg


def stage_tune(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    _, sleeve = controller_thermal(ctx.results["identify"])
    model_path = ctx.results["train"]["outputs"]["model"]
    from smactl.controller.ident import tune as tn
    from smactl.controller.workflows.tune import candidate_map, tune_on_twin

    base = tune_base(ctx.results["identify"])
    score = TwinScore(ctx.config, model_of(ctx.results["identify"]), model_path)
    twin_path = write_commissioned_twin(ctx, score)
    base_score = score(base)
    budget = ctx.budget()
    with candidate_map(os.cpu_count() or 1) as (map_fn, _):  # candidates are independent
        if ctx.tune_ensemble is None:
            result = tn.tune("iismc", base, score, budget, ctx.seed, map_fn,
                             provenance={"twin": "smactl commission", "model": model_path})
        else:  # the ensemble around the commissioned twin, as `smactl tune --ensemble`
            result = tune_on_twin("iismc", twin_path, budget, ctx.seed, base_cfg=base,
                                  map_fn=map_fn, progress=ctx.show_progress,
                                  ensemble=ctx.tune_ensemble,
                                  provenance={"twin": str(twin_path), "model": model_path})
    cfg = result.config(base)
    # the score the twin's validation sine gives the tuned gains (with an ensemble the search's
    # own score is its objective over the members, another quantity)
    tuned_score = result.score if ctx.tune_ensemble is None else score(cfg)
    tuned = {"gains": result.gains, "score_deg": tuned_score, "base_score_deg": base_score,
             "evaluations": result.evaluations, "ensemble": ctx.tune_ensemble,
             "objective": result.score}
    gains = ", ".join(f"{k} {v:.3g}" for k, v in result.gains.items())
    where = ("on the twin" if ctx.tune_ensemble is None else
             f"over the ensemble {ctx.tune_ensemble!r} around the twin (objective "
             f"{result.score:.3f}°)")
    verdict = cm.Verdict("good", f"gains tuned {where} ({result.evaluations} "
                         f"evaluations): RMS {base_score:.3f}° → {tuned_score:.3f}° on the "
                         f"twin's validation sine; {gains}")
    cfg_path = write_config(ctx, cfg, pathlib.Path(model_path))
    ctx.say(f"  gains {dataclasses.asdict(cfg.smc)}, observer_l {cfg.observer_l:g}; "
            f"wrote {cfg_path} and the twin {twin_path}")
    return ({"smc": dataclasses.asdict(cfg.smc), "observer_l": cfg.observer_l,
             "iismc": dataclasses.asdict(cfg.iismc),
             "thermal_sleeve": None if sleeve is None else dataclasses.asdict(sleeve),
             "config": str(cfg_path), "twin": str(twin_path), "tuned": tuned}, verdict)


def write_commissioned_twin(ctx: Context, score: TwinScore) -> pathlib.Path:
    """``DIR/twin.yaml``: the twin the tune stage tuned on (the identified model, two nodes
    where chosen, the trained HRNN, the config's tracker noise), for ``smactl tune --twin``."""
    ident = ctx.results["identify"]["outputs"]
    kind = ident.get("thermal_model", "one-node")
    return score.write(ctx.out / TWIN_FILE, (
        f"smactl commission --out {ctx.out}: the twin the tune stage tuned on ({kind} thermal "
        f"model identified from the step pair and the ramp; h by {ident['h_method']}, γ "
        f"{ident['gamma_method']}; HRNN {MODEL_FILE} trained on the excitations; tracker "
        f"noise of {ctx.config}'s sim section, latency 0)"))


def tune_base(identify: dict[str, Any]) -> Any:
    """The controller the tune stage starts from, for the identify stage's result ``identify``.

    Decision: the IISMC with its options on (reference correction, h/γ estimation, soft start,
    Tr-rate filter): tuned alike, it beat the paper's law on the nominal and both perturbed
    plants (docs/tuning.md). The gains start from the paper's. With the two-node model
    (``controller.thermal_sleeve``) the online h/γ estimate is off: it estimates a single
    node's h and γ and cannot be combined with the sleeve (``controller.core.controllers``)."""
    from smactl.controller.workflows.iismc_variants import recommended

    thermal, sleeve = controller_thermal(identify)
    base = dataclasses.replace(recommended(), thermal=thermal, thermal_sleeve=sleeve)
    if sleeve is not None:
        base = dataclasses.replace(base, iismc=dataclasses.replace(base.iismc,
                                                                   estimate_thermal=False))
    return base


def write_config(ctx: Context, cfg: Any, model_path: pathlib.Path) -> pathlib.Path:
    """The input config with the identified thermal model, the model file and the gains."""
    data = input_config(ctx)
    section = dict(data.get("controller") or {})
    section["kind"] = "iismc"
    section["hrnn_model"] = os.path.relpath(model_path, ctx.out)
    section["thermal"] = {k: float(v) for k, v in dataclasses.asdict(cfg.thermal).items()}
    if cfg.thermal_sleeve is not None:  # the two-node model: the observer, u_eq, Tr limits
        section["thermal_sleeve"] = {k: float(v) for k, v in
                                     dataclasses.asdict(cfg.thermal_sleeve).items()}
    else:
        section.pop("thermal_sleeve", None)  # one node (an input's sleeve is not this beam's)
    section["smc"] = dataclasses.asdict(cfg.smc)
    section["observer_l"] = float(cfg.observer_l)
    section["iismc"] = dataclasses.asdict(cfg.iismc)
    data["controller"] = section
    return write_commissioned_yaml(ctx, data, (
        "controller.thermal (identified; with controller.thermal_sleeve where the data chose "
        "two nodes), controller.hrnn_model (trained), controller.smc (gains)"))


def input_config(ctx: Context) -> dict[str, Any]:
    """The input daemon config as a mapping (the commissioned config starts from it)."""
    return yaml.safe_load(ctx.config.read_text(encoding="utf-8")) or {}


def write_commissioned_yaml(ctx: Context, data: dict[str, Any], what: str) -> pathlib.Path:
    """``DIR/commissioned.yaml``: ``data`` (the input config with a new ``controller:``
    section), its relative paths kept pointing where the input's did, the log folder as the
    input's config resolves it (a shipped default's: ./logs or $SMACTL_LOG_DIR, never the
    package), a header naming the input and ``what`` was commissioned."""
    from smactl.controller.config.daemon_config import load_daemon_config

    log_section = dict(data.get("log") or {})
    log_section["folder"] = str(load_daemon_config(ctx.config, check_files=False).log_folder)
    data["log"] = log_section
    sec = data.get("sim")
    if isinstance(sec, dict):
        v = sec.get("plant")
        if isinstance(v, str) and not os.path.isabs(v):
            sec["plant"] = str((ctx.config.parent / v).resolve())
    header = f"# Written by `smactl commission` from {ctx.config}: {what}.\n"
    path = ctx.out / CONFIG_FILE
    path.write_text(header + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _run_validation(ctx: Context, cfg: Any, model: hrnn.HrnnModel,
                    label: str) -> RunResult:
    from smactl.controller.workflows.simrun import SimOptions, run_sim

    ref = _validation_reference()
    opts = SimOptions(config=ctx.config, plant_params=ctx.plant_params, plant=ctx.plant_factory,
                      seed=ctx.seed + 10)
    res, path = run_sim(build_controller(cfg, model=model), ref, 2 * ref.period_s, opts,
                        log_folder=ctx.out / "logs" / "validate", name_prefix=f"validate-{label}",
                        model=model, controller_section=_section(cfg, model))
    ctx.say(f"  {label}: wrote {path}")
    return res


def _section(cfg: Any, model: hrnn.HrnnModel) -> dict[str, Any]:
    d = dataclasses.asdict(cfg)
    return {k: d[k] for k in ("kind", "v_max_volts", "observer_l", "thermal", "thermal_sleeve",
                              "smc", "iismc")}


def stage_validate(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    from smactl.controller.core.robustness import gain_bound, inverse_error
    from smactl.controller.runlog.datasets import datasets_from_logs

    thermal, sleeve = controller_thermal(ctx.results["identify"])
    model = hrnn.load(ctx.results["train"]["outputs"]["model"])
    tuned = ctx.results["tune"]["outputs"]
    cfg = dataclasses.replace(ControllerConfig(), thermal=thermal, thermal_sleeve=sleeve,
                              smc=_smc(tuned["smc"]),
                              observer_l=float(tuned.get("observer_l", defaults.L_OBSERVER)),
                              iismc=IismcOptions(**tuned.get("iismc", {})))
    ref = _validation_reference()
    period = ref.period_s
    arrays: dict[str, np.ndarray] = {}
    baseline = None
    if ctx.sim:
        res = _run_validation(ctx, cfg, model, "commissioned")
        rms = res.rms_error_deg(period, 2 * period)
        ctx.bench_s += float(res.time_s[-1] + 0.02)
        base = _run_validation(ctx, ControllerConfig(), hrnn.load(DEFAULT_MODEL), "baseline")
        baseline = base.rms_error_deg(period, 2 * period)
        arrays = {"t_s": res.time_s, "reference_deg": res.reference_deg, "angle_deg": res.true_deg,
                  "volts": res.volts, "baseline_deg": base.true_deg, "baseline_volts": base.volts}
        u_eq = float(np.nanmax(np.abs(res.diagnostics["u_eq"])))
        peak = res.window_peak_deg
    else:
        rms, arrays, u_eq, peak = _bench_validation(ctx, cfg, model)
    window = set_window_limit(ctx, peak)
    logs = ctx.results["excite"]["outputs"]["logs"]
    _, test = datasets_from_logs([logs["train"], logs["test"]],
                                 model_of(ctx.results["identify"]), "eq13")
    inv = inverse_error(model, test)
    bound = gain_bound(thermal, inv.max_k, u_eq, cfg.smc.k_switch)
    v_track = cm.validation_verdict(rms, baseline, VALIDATION[3] - VALIDATION[2])
    v_inv = cm.inverse_verdict(inv.max_k, bound)
    ctx.say(f"  {v_track}")
    ctx.say(f"  {v_inv}")
    np.savez(ctx.out / "validation.npz", **arrays)
    worst = max((v_track, v_inv), key=lambda v: ("good", "fair", "poor").index(v.level))
    verdict = cm.Verdict(worst.level, f"{v_track.text}; {v_inv.text}")
    return ({"reference": VALIDATION[0], "freq_hz": VALIDATION[1], "rms_error_deg": rms,
             "baseline_rms_error_deg": baseline, "tracking": dataclasses.asdict(v_track),
             "inverse": dataclasses.asdict(v_inv), "bound": bound.as_dict(),
             "inverse_error": dataclasses.asdict(inv), "window_peak_deg": peak,
             "drift_window_limit_deg": window}, verdict)


def set_window_limit(ctx: Context, peak_deg: float) -> float:
    """The safety filter's window check (``safety.drift_window_limit_deg``) in the commissioned
    config, from the largest window sum of model innovations the validation run accepted:
    ``safety.window_limit_deg(peak)`` — twice it, at least 2.5°, and 0 (off) where the run made
    no model check or the sum exceeds 2° (the model does not fit this beam well enough for one
    run to set a limit that never fires on its own error). Decision: set per beam, never shipped
    on (docs/control.md, "The safety filter's model check")."""
    from smactl.controller.runtime.safety import WINDOW_FIT_MAX_DEG, window_limit_deg

    limit = window_limit_deg(peak_deg)
    path = pathlib.Path(ctx.results["tune"]["outputs"]["config"])
    text = path.read_text(encoding="utf-8")
    header = "".join(line for line in text.splitlines(keepends=True) if line.startswith("#"))
    data = yaml.safe_load(text) or {}
    sec = dict(data.get("safety") or {})
    sec["drift_window_limit_deg"] = round(limit, 3)
    data["safety"] = sec
    path.write_text(header + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    if not peak_deg > 0:
        ctx.say("  safety window check off: the validation run made no model check")
    elif limit == 0:
        ctx.say(f"  safety window check off: the model's innovations summed to {peak_deg:.2f}° "
                f"over the window (above {WINDOW_FIT_MAX_DEG:g}°: the model does not fit this "
                "beam closely enough to tell a slow tracker walk from its own error)")
    else:
        ctx.say(f"  safety window check: the model's innovations summed to at most "
                f"{peak_deg:.2f}° over the window; limit {limit:.2f}° written to {path}")
    return limit


def _smc(d: dict[str, Any]) -> Any:
    from smactl.controller.core.smc import SmcGains

    return SmcGains(**d)


def bench_validation_run(ctx: Context, config: pathlib.Path,
                         validation: tuple[str, float, float, float]) -> tuple[Any, float, float]:
    """The validation reference ``validation`` (kind, Hz, low, high; two periods) through the
    daemon with the commissioned ``config``, scored over the second period on the measured
    angle (no true angle on hardware): (the logged run, RMS, the window peak the filter saw).
    One tendon's and the pair's validate stage both use it."""
    from smactl.controller.runlog.reader import read_run
    from smactl.controller.runtime.daemon import EXIT_OK, Daemon, run_daemon

    kind, f, lo, hi = validation
    data = yaml.safe_load(config.read_text(encoding="utf-8"))
    data["reference"] = {"kind": kind, "freq_hz": f, "low_deg": lo, "high_deg": hi,
                         "duration_s": 2.0 / f}
    vpath = ctx.out / "validate.yaml"
    vpath.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    if ctx.cool_s > 0:
        ctx.say(f"  cooling {ctx.cool_s:g} s before the run")
        time.sleep(ctx.cool_s)
    started: list[Daemon] = []
    code = run_daemon(vpath, on_started=started.append)
    if code != EXIT_OK or not started or started[0].logger is None:
        raise StageError(f"the validation run through the daemon stopped with exit code {code}")
    run = read_run(started[0].logger.path)
    ctx.bench_s += float(run.t_s[-1] - run.t_s[0]) + ctx.cool_s
    ctx.say(f"  commissioned: wrote {run.path}")
    w = (run.t_s >= 1.0 / f) & np.isfinite(run.measured_deg)
    rms = float(np.sqrt(np.mean((run.reference_deg[w] - run.measured_deg[w]) ** 2)))
    return run, rms, started[0].safety_state.window_peak_deg


def _bench_validation(ctx: Context, cfg: Any, model: hrnn.HrnnModel
                      ) -> tuple[float, dict[str, np.ndarray], float, float]:
    """The closed loop through the daemon with the commissioned config
    (:func:`bench_validation_run`); |u_eq| for bound (8) from the same reference on the
    twin."""
    cfg_path = pathlib.Path(ctx.results["tune"]["outputs"]["config"])
    run, rms, peak = bench_validation_run(ctx, cfg_path, VALIDATION)
    twin = TwinScore(ctx.config, model_of(ctx.results["identify"]),
                     ctx.results["train"]["outputs"]["model"],
                     tracker_noise=False).run(cfg)
    u_eq = float(np.nanmax(np.abs(twin.diagnostics["u_eq"])))
    arrays = {"t_s": run.t_s, "reference_deg": run.reference_deg, "angle_deg": run.measured_deg,
              "volts": run.volts}
    return rms, arrays, u_eq, peak


def stage_report(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    from smactl.controller.workflows.commission_report import write_report

    return report_with(ctx, write_report)


def report_with(ctx: Context, write: Callable[..., tuple[pathlib.Path, list[pathlib.Path]]]
                ) -> tuple[dict[str, Any], cm.Verdict]:
    """The report stage with a report writer (one tendon's or the pair's)."""
    md, figs = write(ctx.out, ctx.results, ctx.bench_s)
    for p in figs:
        ctx.say(f"  wrote {p}")
    ctx.say(f"  wrote {md}")
    return {"report": str(md), "figures": [str(p) for p in figs]}, cm.Verdict(
        "good", f"report {md.name} with {len(figs)} figures")


STAGE_FUNCS: dict[str, Callable[[Context], tuple[dict[str, Any], cm.Verdict]]] = {
    "identify": stage_identify, "excite": stage_excite, "train": stage_train,
    "tune": stage_tune, "validate": stage_validate, "report": stage_report,
}


# --- the sequence ----------------------------------------------------------------------------


StageFn = Callable[[Context], tuple[dict[str, Any], cm.Verdict]]


@dataclass(frozen=True)
class Flow:
    """A commissioning sequence: its stages in order, what runs each, a check of the inputs
    before any stage runs (StageError for a person), and the summary."""

    stages: tuple[str, ...]
    funcs: dict[str, StageFn]
    check: Callable[[Context], None]
    summary: Callable[[Context, float], dict[str, Any]]


def check_single(ctx: Context) -> None:
    """One tendon: on the simulator the config's own plant must be one tendon (a pair's
    plant needs a pair controller, ``controller.kind: pair-iismc``)."""
    if not ctx.sim or ctx.plant_factory is not None or ctx.plant_params is not None:
        return
    from smactl.controller.workflows.simrun import load_sim_config
    from smactl.sim.plant.pair_params import is_pair_file

    loaded = load_sim_config(ctx.config)
    if loaded.plant_path and is_pair_file(loaded.plant_path):
        raise StageError(
            f"{ctx.config}: sim.plant {loaded.plant_path} is a tendon pair but controller.kind "
            f"is {loaded.config.controller.kind!r} (one tendon): set controller.kind: "
            "pair-iismc to commission the pair")


def flow_for(ctx: Context) -> Flow:
    """The pair's flow (``controller.workflows.commission_pair``) when the config's
    controller drives two channels (``controller.kind: pair-iismc | pair-pi``), else one
    tendon's."""
    from smactl.controller.workflows import commission_pair

    return commission_pair.PAIR_FLOW if commission_pair.is_pair_config(ctx.config) else SINGLE


def stage_path(out: pathlib.Path, name: str, stages: tuple[str, ...] = STAGES) -> pathlib.Path:
    return out / "stages" / f"{stages.index(name) + 1:02d}-{name}.json"


def _write_json(path: pathlib.Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_jsonable), encoding="utf-8")
    os.replace(tmp, path)


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _check_settings(ctx: Context, restart_from: str | None, stages: tuple[str, ...]) -> None:
    """Refuse a rerun whose settings differ from those the finished stages ran with, unless it
    restarts from (or before) the first stage a changed setting shapes (:data:`SETTING_STAGE`).
    A setting the stored file does not name (a folder from before it existed) had its default."""
    path = ctx.out / "commission.json"
    now = ctx.settings()
    if path.is_file():
        before = json.loads(path.read_text(encoding="utf-8")).get("settings", {})
        defaults_now = Context(out=ctx.out, config=ctx.config, sim=ctx.sim).settings()
        changed = [k for k in now if before.get(k, defaults_now[k]) != now[k]]
        start = stages.index(restart_from) if restart_from in stages else len(stages)
        first = min((stages.index(SETTING_STAGE[k]) if SETTING_STAGE.get(k) in stages else 0)
                    for k in changed) if changed else len(stages)
        if start > first and any(stage_path(ctx.out, s, stages).is_file()
                                 for s in stages[first:]):
            raise StageError(
                f"{ctx.out}: earlier stages ran with other settings ({', '.join(changed)}: "
                f"{[before.get(k, defaults_now[k]) for k in changed]} now "
                f"{[now[k] for k in changed]}); rerun with --restart-from {stages[first]}, "
                "or use another --out")
    _write_json(path, {"settings": now})


def _check_stage_names(flow: Flow, **given: str | None) -> None:
    for option, name in given.items():
        if name is not None and name not in flow.stages:
            raise StageError(f"--{option.replace('_', '-')} {name}: not a stage of this "
                             f"commissioning (its stages: {', '.join(flow.stages)})")


def commission(ctx: Context, restart_from: str | None = None,
               until: str | None = None, flow: Flow | None = None) -> dict[str, Any]:
    """Run the stages (module docstring; a pair's: ``controller.workflows.commission_pair``,
    chosen by :func:`flow_for` unless ``flow`` is given); returns the summary (the ``--json``
    content)."""
    flow = flow or flow_for(ctx)
    stages = flow.stages
    _check_stage_names(flow, restart_from=restart_from, until=until)
    flow.check(ctx)
    (ctx.out / "stages").mkdir(parents=True, exist_ok=True)
    _check_settings(ctx, restart_from, stages)
    if restart_from is not None:
        for name in stages[stages.index(restart_from):]:
            stage_path(ctx.out, name, stages).unlink(missing_ok=True)
    wall0 = time.perf_counter()
    last = stages.index(until) if until is not None else len(stages) - 1
    for name in stages[: last + 1]:
        sp = stage_path(ctx.out, name, stages)
        if sp.is_file():
            ctx.results[name] = json.loads(sp.read_text(encoding="utf-8"))
            ctx.bench_s += float(ctx.results[name].get("bench_s", 0.0))
            v = ctx.results[name]["verdict"]
            ctx.echo(f"[{name}] done earlier ({sp.name}): {v['level']}: {v['text']}")
            continue
        with open(sp.with_suffix(".log"), "a", encoding="utf-8") as lf:
            ctx.log_file = lf
            lf.write(f"--- {time.strftime('%Y-%m-%dT%H:%M:%S')} ---\n")
            ctx.say(f"[{name}] …")
            t0, b0 = time.perf_counter(), ctx.bench_s
            try:
                outputs, verdict = flow.funcs[name](ctx)
            except (ValueError, StageError) as exc:
                ctx.say(f"[{name}] failed: {exc}")
                raise StageError(f"stage {name} failed: {exc} (log: {sp.with_suffix('.log')})"
                                 ) from None
            finally:
                ctx.log_file = None
                lf.flush()
            seconds = time.perf_counter() - t0
            rec = {"name": name, "seconds": seconds, "bench_s": ctx.bench_s - b0,
                   "verdict": dataclasses.asdict(verdict), "outputs": outputs}
            lf.write(f"[{name}] {verdict} ({seconds:.1f} s)\n")
        _write_json(sp, rec)
        ctx.results[name] = rec
        ctx.echo(f"[{name}] {verdict} ({seconds:.1f} s)")
    return flow.summary(ctx, time.perf_counter() - wall0)


def summary(ctx: Context, wall_s: float) -> dict[str, Any]:
    stages = [{"name": n, "seconds": r["seconds"], "verdict": f"{r['verdict']['level']}: "
               f"{r['verdict']['text']}"} for n, r in ((n, ctx.results[n]) for n in STAGES
                                                      if n in ctx.results)]
    val = ctx.results.get("validate", {}).get("outputs")
    return {
        "stages": stages,
        "validation": None if val is None else {
            "reference": val["reference"], "freq_hz": val["freq_hz"],
            "rms_error_deg": val["rms_error_deg"]},
        "baseline_rms_error_deg": None if val is None else val["baseline_rms_error_deg"],
        "bench_time_s": sum(float(ctx.results[n].get("bench_s", 0.0)) for n in ctx.results),
        "stage_seconds_total": sum(s["seconds"] for s in stages),
        "wall_s_this_invocation": wall_s,
        "config": ctx.results.get("tune", {}).get("outputs", {}).get("config"),
        "thermal": ctx.results.get("identify", {}).get("outputs", {}).get("thermal"),
    }


SINGLE = Flow(STAGES, STAGE_FUNCS, check_single, summary)
