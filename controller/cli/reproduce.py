"""``smactl reproduce``: the paper's Table 2 on the simulated plant, IISMC against PI.

Six references (sine and ramp at 0.05, 0.067 and 0.1 Hz, 5°–25°), two periods each from a cold
beam, each run through the daemon's own cycle (geometry, safety filter and supervisor, duty
quantised by the in-process MCU model) with the simulated tracker of config/sim.yaml
(``controller.cli.simrun``: 1.4 mm position and 0.1° orientation noise at 100 Hz, seed 0;
``--tracker-noise 0`` turns it off for comparison); the RMS tracking error (reference − true
angle) and RMS voltage are taken over the second
period. The controllers keep their nominal model while ``--perturb`` changes the plant (the
paper's robustness claim). Prints the table beside the paper's hardware figures, writes PNG
plots in the style of Figures 9, 10, 13 and 14, and optionally a JSON summary.

``--tuned [GAINS.yaml ...]`` adds the rows ``pi-tuned`` and ``iismc-tuned``: the controllers
with the gains ``smactl tune`` found on a twin (``controller.cli.tune``; default file
config/tuned-gains.yaml, both controllers tuned with the same budget on the twin commissioned
from simulated identification runs). The gains are read, never tuned here: tuning takes
minutes, and a reproduce run must not see the plant it is scored on while tuning anyway.
``--perturb`` changes the scored plant only; the gains (and the twin they came from) stay.
A gains file holds one or more YAML documents, each what ``smactl tune -o`` writes
(``controller: {kind, pi/smc/observer_l...}`` and ``tuning:`` provenance); the last document
of a kind wins.

This module is part of the imperative shell: it composes the simulated plant (sim/) with the
controllers, so it imports sim lazily, inside functions.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from controller.cli import argtypes
from controller.config import shipped
from controller.config.configfile import (
    ConfigError,
    from_mapping,
    parse_yaml,
    read_text,
    to_mapping,
)
from controller.config.controller_config import DEFAULT_MODEL, ControllerConfig, build_controller
from controller.core import defaults, hrnn, references
from controller.core.hrnn import HrnnModel
from controller.core.robustness import gain_bound, inverse_error
from controller.ident.hrnn_train import Dataset
from controller.runtime.lockstep import RunResult

REFERENCES: tuple[tuple[str, float], ...] = tuple(defaults.TABLE2)
TUNED_GAINS = shipped.data_dir() / "tuned-gains.yaml"
TUNED_KINDS = ("pi", "iismc")


def load_tuned(paths: list[pathlib.Path], base: Any) -> dict[str, tuple[Any, dict[str, Any]]]:
    """kind → (the ``base`` controller config with the file's tuned gains, its provenance),
    from the YAML documents of ``paths`` (module docstring). A bad file or key is a
    ``ConfigError`` naming the file and the key."""
    import yaml

    from controller.ident.tune import merge_fragment

    out: dict[str, tuple[Any, dict[str, Any]]] = {}
    for path in paths:
        text = read_text(path)
        try:
            docs = list(yaml.safe_load_all(text))
        except yaml.YAMLError:
            parse_yaml(text, str(path))  # raises the project's ConfigError, with the line
            raise
        for i, doc in enumerate(docs):
            where = f"{path} (document {i + 1})"
            if not isinstance(doc, dict) or not isinstance(doc.get("controller"), dict):
                raise ConfigError(f"{where}: controller: a mapping is required")
            kind = doc["controller"].get("kind")
            if kind not in TUNED_KINDS:
                raise ConfigError(f"{where}: controller.kind: one of {', '.join(TUNED_KINDS)}"
                                  f" expected, got {kind!r}")
            merged = merge_fragment({"controller": to_mapping(base)}, doc)["controller"]
            cfg = from_mapping(ControllerConfig, merged, source=str(where), prefix="controller")
            out[kind] = (cfg, dict(doc.get("tuning") or {}))
    missing = [k for k in TUNED_KINDS if k not in out]
    if missing:
        raise ConfigError(f"{', '.join(map(str, paths))}: no tuned gains for "
                          f"{', '.join(missing)}")
    return out


@dataclass(frozen=True)
class RunRow:
    reference: str
    freq_hz: float
    controller: str
    rms_error_deg: float
    rms_volts: float


def run_reference(
    kind: str,
    freq_hz: float,
    controller_cfg: ControllerConfig,
    model: HrnnModel,
    plant_params: Any,
    tracker_noise: float = 1.0,
    latency_s: float = 0.0,
    plant: Any = None,
) -> RunResult:
    """One reference, two periods from cold. ``plant``: a factory of any plant with the
    lockstep plant protocol (``controller.cli.simrun.SimOptions.plant``); it replaces the HEM
    plant of ``plant_params``."""
    from controller.cli.simrun import SimOptions, run_sim

    ref = references.Reference(kind, freq_hz)  # type: ignore[arg-type]
    ctrl = build_controller(controller_cfg, model=model)
    opts = SimOptions(plant_params=plant_params, noise=tracker_noise, latency_s=latency_s,
                      plant=plant)
    return run_sim(ctrl, ref, 2.0 * ref.period_s, opts)[0]


def score(result: RunResult, kind: str, freq_hz: float, label: str | None = None) -> RunRow:
    period = 1.0 / freq_hz
    return RunRow(
        kind,
        freq_hz,
        label or result.controller,
        result.rms_error_deg(period, 2 * period),
        result.rms_volts(period, 2 * period),
    )


def format_table(rows: list[RunRow]) -> str:
    by = {(r.reference, r.freq_hz, r.controller): r for r in rows}
    lines = [
        "reference        |  IISMC err  PI err  ratio | IISMC V  PI V |"
        " paper: IISMC err  PI err  IISMC V  PI V",
        "-" * 108,
    ]
    for kind, f in REFERENCES:
        i, p = by[(kind, f, "iismc")], by[(kind, f, "pi")]
        pe = defaults.TABLE2[(kind, f)]
        lines.append(
            f"{kind:5s} {f:5.3f} Hz     |  {i.rms_error_deg:8.3f}  {p.rms_error_deg:6.3f}"
            f"  {i.rms_error_deg / p.rms_error_deg:5.2f} | {i.rms_volts:7.2f} {p.rms_volts:5.2f} |"
            f"        {pe[0]:5.2f}     {pe[1]:5.2f}    {pe[2]:5.2f}  {pe[3]:5.2f}"
        )
    ratios = [
        by[(k, f, "iismc")].rms_error_deg / by[(k, f, "pi")].rms_error_deg for k, f in REFERENCES
    ]
    lines.append(
        f"IISMC error is {100 * (1 - np.mean(ratios)):.1f} ± {100 * np.std(ratios):.1f} % below"
        " PI's (paper: 33.2 ± 5.3 %)"
    )
    if any(r.controller == "pi-tuned" for r in rows):
        lines += ["", format_tuned(by)]
    return "\n".join(lines)


def format_tuned(by: dict[tuple[str, float, str], RunRow]) -> str:
    """All four controllers: RMS error (deg) and RMS volts, and the ratio to the tuned PI."""
    cs = ("iismc", "pi", "iismc-tuned", "pi-tuned")
    lines = ["RMS error (deg)  | " + "  ".join(f"{c:>11s}" for c in cs)
             + " | iismc-tuned/pi-tuned  iismc/pi-tuned | RMS V: "
             + " ".join(f"{c:>11s}" for c in cs), "-" * 159]
    ratios_t, ratios_p = [], []
    for kind, f in REFERENCES:
        r = {c: by[(kind, f, c)] for c in cs}
        rt = r["iismc-tuned"].rms_error_deg / r["pi-tuned"].rms_error_deg
        rp = r["iismc"].rms_error_deg / r["pi-tuned"].rms_error_deg
        ratios_t.append(rt)
        ratios_p.append(rp)
        lines.append(f"{kind:5s} {f:5.3f} Hz     | "
                     + "  ".join(f"{r[c].rms_error_deg:11.3f}" for c in cs)
                     + f" | {rt:20.2f}  {rp:14.2f} |        "
                     + " ".join(f"{r[c].rms_volts:11.2f}" for c in cs))
    mean = {c: float(np.mean([by[(k, f, c)].rms_error_deg for k, f in REFERENCES])) for c in cs}
    lines.append("mean RMS error   | " + "  ".join(f"{mean[c]:11.3f}" for c in cs))
    lines.append(f"tuned IISMC error vs tuned PI: {100 * (np.mean(ratios_t) - 1):+.1f} ± "
                 f"{100 * np.std(ratios_t):.1f} % (negative: the IISMC is better); the paper's "
                 f"IISMC vs tuned PI: {100 * (np.mean(ratios_p) - 1):+.1f} %")
    return "\n".join(lines)


def _plots(
    out_dir: pathlib.Path,
    results: dict[tuple[str, float, str], RunResult],
    model: HrnnModel,
    data: tuple[Dataset, Dataset] | None,
) -> list[pathlib.Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    # Figure 9: HRNN prediction against training and testing data.
    if data is not None:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
        for ax, d, title in zip(axes, data, ("(a) training data", "(b) testing data"), strict=True):
            ax.plot(d.temp_c, d.angle_deg, color="0.6", lw=2.5, label="plant")
            ax.plot(d.temp_c, hrnn.predict_deg(model, d.temp_c), "C3", lw=0.9, label="HRNN")
            ax.set_xlabel("tendon temperature (°C)")
            ax.set_title(title)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("bending angle (°)")
        axes[0].legend()
        fig.suptitle(f"HRNN ({model.n_neurons} neurons) vs simulated plant (cf. paper Figure 9)")
        fig.tight_layout()
        written.append(out_dir / "fig09-hrnn.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    # Figure 10: IISMC on the 0.05 Hz sine, with the plant's true temperature.
    r = results[("sine", 0.05, "iismc")]
    d = r.diagnostics
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(r.time_s, r.reference_deg, "k--", label="reference")
    ax[0].plot(r.time_s, r.true_deg, "C0", label="plant")
    ax[0].set_ylabel("(a) angle (°)")
    ax[1].plot(r.time_s, r.volts, "C1")
    ax[1].set_ylabel("(b) voltage (V)")
    ax[2].plot(r.time_s, d["temp_ref_c"], "k--", label="reference Tr")
    ax[2].plot(r.time_s, d["temp_obs_c"], "C2", label="observed To")
    ax[2].plot(r.time_s, r.temp_true_c, "C3", lw=0.8, label="plant T")
    ax[2].set_ylabel("(c) temperature (°C)")
    ax[3].plot(r.time_s, d["u_eq"], "C4", label="u_eq")
    ax[3].plot(r.time_s, d["u_sw"], "C5", label="u_sw")
    ax[3].set_ylim(-30, 40)
    ax[3].set_ylabel("(d) control terms (V²)")
    ax[3].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=8)
    fig.suptitle("Simulated IISMC, 0.05 Hz sine (cf. paper Figure 10)")
    fig.tight_layout()
    written.append(out_dir / "fig10-iismc-sine-0.05.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)
    # Figures 13 and 14: IISMC vs PI, three frequencies each.
    for kind, fig_no in (("sine", 13), ("ramp", 14)):
        freqs = [f for k, f in REFERENCES if k == kind]
        fig, axes = plt.subplots(len(freqs), 1, figsize=(9, 9))
        for a, f in zip(axes, freqs, strict=True):
            ri, rp = results[(kind, f, "iismc")], results[(kind, f, "pi")]
            a.plot(ri.time_s, ri.reference_deg, "k--", lw=1, label="reference")
            a.plot(ri.time_s, ri.true_deg, "C0", label="IISMC")
            a.plot(rp.time_s, rp.true_deg, "C3", label="PI")
            a.axvspan(1 / f, 2 / f, color="0.93", zorder=0)
            a.set_title(f"{kind} {f} Hz (shaded: scored period)", fontsize=9)
            a.set_ylabel("angle (°)")
            a.grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(f"IISMC vs PI, {kind} references (cf. paper Figure {fig_no})")
        fig.tight_layout()
        written.append(out_dir / f"fig{fig_no}-{kind}.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    return written


def reproduce(
    model_path: pathlib.Path = DEFAULT_MODEL,
    perturbation: str = "",
    out_dir: pathlib.Path = pathlib.Path("logs/reproduce"),
    json_path: pathlib.Path | None = None,
    controller_cfg: ControllerConfig | None = None,
    plots: bool = True,
    progress: bool = True,
    out: Any = sys.stdout,
    tracker_noise: float = 1.0,
    tuned: dict[str, tuple[Any, dict[str, Any]]] | None = None,
    latency_s: float = 0.0,
) -> dict[str, Any]:
    from controller.cli.progress import progress_iter
    from sim.plant.hem import load_plant_params, parse_perturbation, perturb
    from sim.plant.hrnn_data import plant_datasets

    nominal = load_plant_params()
    plant_params = perturb(nominal, **parse_perturbation(perturbation)) if perturbation else nominal
    model = hrnn.load(model_path)
    cfg = controller_cfg or ControllerConfig()
    results: dict[tuple[str, float, str], RunResult] = {}
    rows: list[RunRow] = []
    configs: dict[str, Any] = {c: replace(cfg, kind=c) for c in ("iismc", "pi")}
    for c, (tcfg, _) in (tuned or {}).items():
        configs[f"{c}-tuned"] = tcfg
    jobs = [(k, f, c) for k, f in REFERENCES for c in configs]
    for bar, (kind, f, c) in progress_iter(jobs, "reproduce", "run", enabled=progress):
        bar.note(f"{c} {kind} {f} Hz")
        res = run_reference(kind, f, configs[c], model, plant_params, tracker_noise, latency_s)
        results[(kind, f, c)] = res
        rows.append(score(res, kind, f, c))
    # Model quality on the nominal plant's data (the model is the controller's nominal model).
    dt_s = float(model.training.get("sample_period_s", 0.02))
    data = plant_datasets(nominal, dt_s=dt_s)
    inv = inverse_error(model, data[1], cfg.inverse_tol_norm)
    u_eq_max = max(float(np.nanmax(np.abs(r.diagnostics["u_eq"]))) for r in _iismc(results))
    bound = gain_bound(cfg.thermal, inv.max_k, u_eq_max, cfg.smc.k_switch)
    fit = model.training.get("fit", {})
    summary: dict[str, Any] = {
        "runs": [
            {
                "reference": r.reference,
                "freq_hz": r.freq_hz,
                "controller": r.controller,
                "rms_error_deg": r.rms_error_deg,
                "rms_volts": r.rms_volts,
            }
            for r in rows
        ],
        "hrnn": {
            "neurons": model.n_neurons,
            "train_cost": fit.get("train_cost"),
            "test_cost": fit.get("test_cost"),
            "test_rms_deg": fit.get("test_rms_deg"),
            "constraint_sum": model.constraint_sum,
            "method": fit.get("method"),
        },
        "inverse_error": {"max_k": inv.max_k, "rms_k": inv.rms_k},
        "switching_gain_bound": bound.as_dict(),
        "perturbation": perturbation or None,
        "tracker_noise": tracker_noise,
        "tracker_latency_s": latency_s,
        **({"tuned": {f"{c}-tuned": {"gains": _gains(tcfg, c), "tuning": prov}
                      for c, (tcfg, prov) in tuned.items()}} if tuned else {}),
        "loop": "the daemon's cycle, simulated devices of config/sim.yaml",
    }
    print(format_table(rows), file=out)
    print(
        f"HRNN: {model.n_neurons} neurons ({fit.get('method', '?')}), cost (19) train"
        f" {_fmt(fit.get('train_cost'))} / test {_fmt(fit.get('test_cost'))}, test RMS"
        f" {_fmt(fit.get('test_rms_deg'))}°, Σw² = {model.constraint_sum:.4f}",
        file=out,
    )
    print(
        f"inverse HRNN vs plant temperature on testing data: max {inv.max_k:.2f} K,"
        f" RMS {inv.rms_k:.2f} K (paper, hardware: max 11.3 K)",
        file=out,
    )
    print(
        f"switching gain bound (8): k ≥ {bound.k_min_v2:.2f} V² (F = h·ΔT = "
        f"{bound.big_f_k_per_s:.2f} K/s, G = {bound.big_g}, η = {bound.eta_k_per_s} K/s,"
        f" |u_eq| ≤ {u_eq_max:.1f} V²); k = {bound.k_used_v2:g} V²"
        f" {'satisfies' if bound.satisfied else 'VIOLATES'} it",
        file=out,
    )
    if plots:
        for p in _plots(out_dir, results, model, data):
            print(f"wrote {p}", file=out)
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(summary, indent=2))
        print(f"wrote {json_path}", file=out)
    return summary


def _gains(cfg: Any, kind: str) -> dict[str, float]:
    from controller.ident.tune import TUNABLE, get_path

    return {p.path: float(get_path(cfg, p.path)) for p in TUNABLE[kind]}


def _iismc(results: dict[tuple[str, float, str], RunResult]) -> list[RunResult]:
    return [r for (_, _, c), r in results.items() if c == "iismc"]


def _fmt(x: Any) -> str:
    return "?" if x is None else f"{x:.3g}"


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "reproduce", help="the paper's Table 2 in simulation: IISMC vs PI on six references"
    )
    p.add_argument("--model", type=pathlib.Path, default=DEFAULT_MODEL, help="HRNN model file")
    p.add_argument(
        "--perturb", default="", help="scale/shift the plant, e.g. h=0.8,gamma=1.2,t_inf=+2"
    )
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("logs/reproduce"),
                   help="folder for the runs' logs and plots")
    p.add_argument("--json", type=pathlib.Path, default=None, help="write a JSON summary")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument(
        "--no-anti-windup", action="store_true", help="IISMC/PI integrators without anti-windup"
    )
    p.add_argument("--tracker-noise", type=argtypes.nonnegative, default=1.0, dest="tracker_noise",
                   help="scale of config/sim.yaml's tracker noise (default 1; 0: none)")
    p.add_argument("--tracker-latency-ms", type=argtypes.nonnegative, default=0.0,
                   dest="latency_ms",
                   help="latency of the simulated tracker (default 0)")
    p.add_argument("--tuned", nargs="*", type=pathlib.Path, default=None, metavar="GAINS.yaml",
                   help="add pi-tuned and iismc-tuned rows with gains from smactl tune "
                        "(default file: config/tuned-gains.yaml)")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    cfg = ControllerConfig()
    if args.no_anti_windup:
        cfg = replace(
            cfg,
            smc=replace(cfg.smc, anti_windup=False),
            pi=replace(cfg.pi, anti_windup=False),
        )
    tuned = None
    if args.tuned is not None:
        tuned = load_tuned(args.tuned or [TUNED_GAINS], cfg)
    reproduce(args.model, args.perturb, args.out, args.json, cfg, plots=not args.no_plots,
              tracker_noise=args.tracker_noise, tuned=tuned, latency_s=args.latency_ms / 1e3)
    return 0
