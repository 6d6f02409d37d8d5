"""Commissioning an antagonistic tendon pair (``smactl commission`` on a pair config, issue 16).

Chosen by the config's controller, not a flag: a ``controller.kind`` that drives two channels
(``pair-iismc``, ``pair-pi``; ``controller.core.registry``) commissions the pair, and the result
is always a ``pair-iismc`` config (what the models and thermal models are for). With ``--sim``
on the config's own pair plant (``sim.plant``: a pair file; no ``--plant``); without, on the
bench: the open-loop runs and the validation go through the daemon.

The stages run the single tendon's stage functions (``controller.workflows.commission``) on a
view of the context for one tendon (:func:`tendon_view`: its profiles drive that tendon through
``controller.core.openloop.PairOpenLoop``, the other held; its logs read as that tendon's volts
and the bend towards it, ``LoggedRun.tendon``), with the same files, resuming and settings:

1. ``identify-a``, ``identify-b``  the step pair (3.3 V, 3.6 V) and the 24.5 mV/s ramp on the
   tendon, the other cold (0 V): h from the step pair, γ (nominal without a heating curve),
   T∞; one node or two. The ramp aims at 10° short of the supervisor's limit on its side, up to
   the controller's ``v_max_volts``; a tendon of the pair pulls against the antagonist's spring
   and usually stops short (the shipped pair: ≈ 24.5° at 4 V), and then the excitations'
   ceiling is ``v_max_volts``.
2. ``excite-a``, ``excite-b``  the training and testing excitations, × ``PAIR_VOLT_SCALE``
   (peak 4 V, as the shipped per-tendon models were made), times × ``--excitation-stretch``
   (0.1 for a quick look: ~10 % of the length), on the tendon, the other held at its bias
   voltage: ``bias_temp_c`` (``controller.pair_iismc``) in the *other tendon's identified*
   thermal model (``controller.core.antagonistic.bias_volts``) — what the antagonistic IISMC
   will hold it at.
3. ``train-a``, ``train-b``  the tendon's HRNN on eq-13 temperatures of its identified model
   against the bend towards it, max(0, s θ): the semantics ``PairIismc`` expects.
4. ``tune``  skipped: pair tuning is built separately. Writes ``DIR/commissioned.yaml``: the
   input config as a ``pair-iismc`` with both model files, ``controller.thermal`` (A's),
   ``controller.pair_iismc.thermal_b`` (B's), and the input's gains.
5. ``validate``  a bidirectional closed loop (0.05 Hz sine −20…+20°, two periods, the second
   scored) through ``run_sim`` with the commissioned config (loaded and built as the daemon
   would), and the shipped pair config (config/sim-pair.yaml: its models and gains) on the same
   run as the baseline; the tracking verdict as one tendon's; the safety window check as one
   tendon's (the pair IISMC's model check: ``PairIismc.predicted_change_deg``).
6. ``report``  ``DIR/report.md`` with per-tendon identification and HRNN figures and the
   validation figure.

Left out (docs/commissioning.md, "An antagonistic pair"): the inverse HRNN's bound (8) (the
pair controller logs no u_eq), tuning; on the bench, the shipped pair as a validation baseline
(it is the simulator's). A tendon
where two nodes were chosen gets its two-node model in the commissioned config, the one its
HRNN's training temperatures came from.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from collections.abc import Callable
from typing import Any

import numpy as np

from smactl.controller.core import references
from smactl.controller.core.antagonistic import bias_volts
from smactl.controller.ident import commission as cm
from smactl.controller.workflows import commission as co
from smactl.controller.workflows.commission import Context, Flow, StageError, StageFn

TENDONS = ("a", "b")
PAIR_STAGES = ("identify-a", "identify-b", "excite-a", "excite-b", "train-a", "train-b",
               "tune", "validate", "report")
VALIDATION = ("sine", 0.05, -20.0, 20.0)  # kind, Hz, low, high: two periods, the second scored
SHIPPED_PAIR_CONFIG = "sim-pair.yaml"  # the baseline (shipped models and gains)


def is_pair_config(config: pathlib.Path) -> bool:
    """Does the daemon config's controller drive a tendon pair (two channels)?"""
    from smactl.controller.config.daemon_config import load_daemon_config
    from smactl.controller.core import registry

    kind = load_daemon_config(config, check_files=False).config.controller.kind
    return registry.entry(kind).channels == 2


def check_pair(ctx: Context) -> None:
    """The pair's inputs (StageError for a person): with ``--sim``, the config's own plant, and
    that plant a pair (on the bench the runs go through the daemon to the config's MCU and
    tracker, whose two PWM channels the pair controller's link checks at the handshake)."""
    from smactl.controller.workflows.simrun import load_sim_config
    from smactl.sim.plant.pair_params import is_pair_file

    if not ctx.sim:
        return
    if ctx.plant_factory is not None or ctx.plant_params is not None:
        raise StageError("commissioning a tendon pair uses the config's own pair plant "
                         "(sim.plant); --plant is not supported for a pair")
    loaded = load_sim_config(ctx.config)
    if not (loaded.plant_path and is_pair_file(loaded.plant_path)):
        raise StageError(
            f"{ctx.config}: controller.kind {loaded.config.controller.kind!r} drives a tendon "
            f"pair but sim.plant ({loaded.plant_path or 'the default'}) is one tendon: give a "
            "pair plant (sim.plant: plant-pair.yaml), or a one-tendon controller.kind")


# --- one tendon's view -----------------------------------------------------------------------


def other(tendon: str) -> str:
    return TENDONS[1 - TENDONS.index(tendon)]


def tendon_view(ctx: Context, tendon: str, hold_volts: float = 0.0) -> Context:
    """The context as one tendon's commissioning sees it: its profiles drive ``tendon``, the
    other held at ``hold_volts``; ``results`` keyed by the single tendon's stage names."""
    results = {base: ctx.results[f"{base}-{tendon}"] for base in ("identify", "excite", "train")
               if f"{base}-{tendon}" in ctx.results}
    return dataclasses.replace(ctx, tendon=tendon, hold_volts=hold_volts, results=results)


def _bias_temp_c(ctx: Context) -> float:
    from smactl.controller.config.daemon_config import load_daemon_config

    return float(load_daemon_config(ctx.config, check_files=False).config.controller
                 .pair_iismc.bias_temp_c)


def bias_hold_volts(ctx: Context, tendon: str) -> float:
    """The other tendon's hold while ``tendon`` is excited: ``bias_temp_c`` in the other's
    identified model (its first-order summary with two nodes), at most ``v_max_volts``."""
    thermal, _ = co.controller_thermal(ctx.results[f"identify-{other(tendon)}"])
    return bias_volts(thermal, _bias_temp_c(ctx), co.controller_v_max_volts(ctx))


def per_tendon(fn: StageFn, tendon: str, hold: Callable[[Context, str], float] | None = None
               ) -> StageFn:
    """The single tendon's stage ``fn`` run on :func:`tendon_view` (the other held at
    ``hold(ctx, tendon)``, else 0 V); its bench time is the pair's."""

    def run(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
        hold_volts = 0.0 if hold is None else hold(ctx, tendon)
        view = tendon_view(ctx, tendon, hold_volts)
        if hold is not None:
            ctx.say(f"  tendon {tendon.upper()}; tendon {other(tendon).upper()} held at "
                    f"{hold_volts:.3f} V (its bias)")
        try:
            outputs, verdict = fn(view)
        finally:
            ctx.bench_s = view.bench_s
        outputs = {**outputs, "tendon": tendon, "hold_volts": hold_volts}
        return outputs, cm.Verdict(verdict.level, f"tendon {tendon.upper()}: {verdict.text}")

    return run


# --- tune (skipped): the commissioned config ---------------------------------------------------


def _floats(model: Any) -> dict[str, float]:
    return {k: float(v) for k, v in dataclasses.asdict(model).items()}


def tendon_thermal_sections(res: dict[str, Any]) -> tuple[dict[str, float],
                                                          dict[str, float] | None]:
    """A tendon's identified models for the pair controller: its eq-13 section (with two
    nodes, the two-node model's first-order summary) and its two-node section (None: one
    node), as the single tendon's ``controller.thermal`` and ``thermal_sleeve``."""
    thermal, sleeve = co.controller_thermal(res)
    return _floats(thermal), None if sleeve is None else _floats(sleeve)


def write_pair_config(ctx: Context) -> tuple[pathlib.Path, list[str]]:
    """``DIR/commissioned.yaml``: the input config as a pair-iismc with the trained models and
    the identified thermal models (A: ``controller.thermal`` and, with two nodes,
    ``controller.thermal_sleeve``; B: ``pair_iismc.thermal_b`` and ``thermal_sleeve_b``), the
    model each tendon's HRNN was trained on; the input's gains. Returns the path and the
    tendons with two nodes."""
    data = co.input_config(ctx)
    section = dict(data.get("controller") or {})
    pair = dict(section.get("pair_iismc") or {})
    (th_a, sl_a), (th_b, sl_b) = (tendon_thermal_sections(ctx.results[f"identify-{x}"])
                                  for x in TENDONS)
    models = {x: pathlib.Path(ctx.results[f"train-{x}"]["outputs"]["model"]) for x in TENDONS}
    section.update(kind="pair-iismc", hrnn_model=os.path.relpath(models["a"], ctx.out),
                   thermal=th_a)
    # an input's sleeve is not this beam's: only what was identified here
    section.pop("thermal_sleeve", None)
    pair.pop("thermal_sleeve_b", None)
    if sl_a is not None:
        section["thermal_sleeve"] = sl_a
    pair.update(hrnn_model_b=os.path.relpath(models["b"], ctx.out), thermal_b=th_b)
    if sl_b is not None:
        pair["thermal_sleeve_b"] = sl_b
    section["pair_iismc"] = pair
    data["controller"] = section
    path = co.write_commissioned_yaml(ctx, data, (
        "controller.kind pair-iismc, controller.thermal (tendon A's, identified; with "
        "controller.thermal_sleeve where two nodes were chosen), controller.pair_iismc."
        "thermal_b (tendon B's; thermal_sleeve_b likewise), controller.hrnn_model and "
        "pair_iismc.hrnn_model_b (trained); the gains are the input's (pair tuning skipped)"))
    return path, [x.upper() for x, sl in zip(TENDONS, (sl_a, sl_b), strict=True)
                  if sl is not None]


def stage_tune(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    path, two_node = write_pair_config(ctx)
    text = ("no tuning for a pair yet (pair tuning is built separately): the input config's "
            f"gains (smc, observer_l, pair_iismc.assist) kept; wrote {path.name}")
    if two_node:
        text += (f"; tendon {', '.join(two_node)}: the two-node model identified, written "
                 "for its observer, u_eq and Tr limits")
    ctx.say(f"  {text}")
    return {"config": str(path), "skipped": True,
            "two_node": two_node}, cm.Verdict("skipped", text)


# --- validate --------------------------------------------------------------------------------


def validation_reference() -> references.Reference:
    kind, f, lo, hi = VALIDATION
    return references.Reference(kind, f, low_deg=lo, high_deg=hi)  # type: ignore[arg-type]


def load_pair_controller(config: pathlib.Path) -> tuple[Any, dict[str, Any]]:
    """The controller of a pair config as the daemon builds it (its files checked), and its
    ``controller:`` section for the log."""
    from smactl.controller.config.controller_config import build_controller
    from smactl.controller.config.daemon_config import load_daemon_config

    loaded = load_daemon_config(config)
    cfg = loaded.config.controller
    return build_controller(cfg, loaded.path.parent), dataclasses.asdict(cfg)


def _run_validation(ctx: Context, config: pathlib.Path, label: str) -> tuple[Any, str]:
    from smactl.controller.workflows.simrun import SimOptions, run_sim

    ctrl, section = load_pair_controller(config)
    ref = validation_reference()
    res, path = run_sim(ctrl, ref, 2 * ref.period_s, SimOptions(config=ctx.config,
                                                                seed=ctx.seed + 10),
                        log_folder=ctx.out / "logs" / "validate",
                        name_prefix=f"validate-{label}", controller_section=section)
    ctx.say(f"  {label} ({config}): wrote {path}")
    return res, str(path)


def _bench_validation(ctx: Context, commissioned: pathlib.Path
                      ) -> tuple[float, float, str, dict[str, np.ndarray]]:
    """The validation reference through the daemon with the commissioned config
    (``commission.bench_validation_run``): (RMS, window peak, log, arrays)."""
    run, rms, peak = co.bench_validation_run(ctx, commissioned, VALIDATION)
    arrays = {"t_s": run.t_s, "reference_deg": run.reference_deg,
              "angle_deg": run.measured_deg, "volts": run.volts,
              "volts_b": run.volts_b if run.volts_b is not None else np.full_like(run.volts,
                                                                                 np.nan)}
    return rms, peak, str(run.path), arrays


def stage_validate(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    from smactl.controller.config import shipped

    period = validation_reference().period_s
    commissioned = pathlib.Path(ctx.results["tune"]["outputs"]["config"])
    if not ctx.sim:  # the bench: the commissioned config through the daemon, no baseline
        rms, peak, log, arrays = _bench_validation(ctx, commissioned)
        np.savez(ctx.out / "validation.npz", **arrays)
        window = co.set_window_limit(ctx, peak)
        verdict = cm.validation_verdict(rms, None, VALIDATION[3] - VALIDATION[2])
        ctx.say(f"  {verdict}")
        return ({"reference": VALIDATION[0], "freq_hz": VALIDATION[1], "low_deg": VALIDATION[2],
                 "high_deg": VALIDATION[3], "rms_error_deg": rms,
                 "baseline_rms_error_deg": None, "faults": None,
                 "tracking": dataclasses.asdict(verdict), "window_peak_deg": peak,
                 "drift_window_limit_deg": window, "logs": {"commissioned": log}}, verdict)
    res, log = _run_validation(ctx, commissioned, "commissioned")
    base, base_log = _run_validation(ctx, shipped.data_file(SHIPPED_PAIR_CONFIG), "baseline")
    ctx.bench_s += float(res.time_s[-1] + 0.02)
    rms = res.rms_error_deg(period, 2 * period)
    baseline = base.rms_error_deg(period, 2 * period)
    np.savez(ctx.out / "validation.npz", t_s=res.time_s, reference_deg=res.reference_deg,
             angle_deg=res.true_deg, volts=res.volts, volts_b=res.volts_b,
             baseline_deg=base.true_deg, baseline_volts=base.volts,
             baseline_volts_b=base.volts_b)
    window = co.set_window_limit(ctx, res.window_peak_deg)
    verdict = cm.validation_verdict(rms, baseline, VALIDATION[3] - VALIDATION[2])
    if res.faults:
        verdict = cm.Verdict("poor", f"{verdict.text}; the safety supervisor faulted in "
                             f"{res.faults} cycles")
    ctx.say(f"  {verdict}")
    return ({"reference": VALIDATION[0], "freq_hz": VALIDATION[1], "low_deg": VALIDATION[2],
             "high_deg": VALIDATION[3], "rms_error_deg": rms, "baseline_rms_error_deg": baseline,
             "faults": res.faults, "tracking": dataclasses.asdict(verdict),
             "window_peak_deg": res.window_peak_deg, "drift_window_limit_deg": window,
             "logs": {"commissioned": log, "baseline": base_log}}, verdict)


# --- report and summary ----------------------------------------------------------------------


def stage_report(ctx: Context) -> tuple[dict[str, Any], cm.Verdict]:
    from smactl.controller.workflows.commission_report import write_pair_report

    return co.report_with(ctx, write_pair_report)


def summary(ctx: Context, wall_s: float) -> dict[str, Any]:
    """The ``--json`` content: the single tendon's keys, per-tendon thermal models and fits."""
    stages = [{"name": n, "seconds": ctx.results[n]["seconds"],
               "verdict": f"{ctx.results[n]['verdict']['level']}: "
                          f"{ctx.results[n]['verdict']['text']}"}
              for n in PAIR_STAGES if n in ctx.results]
    val = ctx.results.get("validate", {}).get("outputs")

    def out(stage: str, key: str) -> Any:
        return ctx.results.get(stage, {}).get("outputs", {}).get(key)

    return {
        "pair": True, "stages": stages,
        "validation": None if val is None else {
            "reference": val["reference"], "freq_hz": val["freq_hz"],
            "rms_error_deg": val["rms_error_deg"]},
        "baseline_rms_error_deg": None if val is None else val["baseline_rms_error_deg"],
        "bench_time_s": sum(float(ctx.results[n].get("bench_s", 0.0)) for n in ctx.results),
        "stage_seconds_total": sum(s["seconds"] for s in stages),
        "wall_s_this_invocation": wall_s,
        "config": out("tune", "config"),
        "thermal": {x: out(f"identify-{x}", "thermal") for x in TENDONS},
        "hrnn_test_rms_deg": {x: (out(f"train-{x}", "fit") or {}).get("test_rms_deg")
                              for x in TENDONS},
    }


def _funcs() -> dict[str, StageFn]:
    funcs: dict[str, StageFn] = {}
    for x in TENDONS:
        funcs[f"identify-{x}"] = per_tendon(co.stage_identify, x)
        funcs[f"excite-{x}"] = per_tendon(co.stage_excite, x, bias_hold_volts)
        funcs[f"train-{x}"] = per_tendon(co.stage_train, x)
    funcs.update(tune=stage_tune, validate=stage_validate, report=stage_report)
    return funcs


PAIR_FLOW = Flow(PAIR_STAGES, _funcs(), check_pair, summary)
