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

from controller.config.controller_config import DEFAULT_MODEL, ControllerConfig, build_controller
from controller.core import defaults, hrnn, references
from controller.core.hrnn import HrnnModel
from controller.core.robustness import gain_bound, inverse_error
from controller.ident.hrnn_train import Dataset
from controller.runtime.lockstep import RunResult

REFERENCES: tuple[tuple[str, float], ...] = tuple(defaults.TABLE2)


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
    plant: Any = None,
) -> RunResult:
    """One reference, two periods from cold. ``plant``: a factory of any plant with the
    lockstep plant protocol (``controller.cli.simrun.SimOptions.plant``); it replaces the HEM
    plant of ``plant_params``."""
    from controller.cli.simrun import SimOptions, run_sim

    ref = references.Reference(kind, freq_hz)  # type: ignore[arg-type]
    ctrl = build_controller(controller_cfg, model=model)
    opts = SimOptions(plant_params=plant_params, noise=tracker_noise, plant=plant)
    return run_sim(ctrl, ref, 2.0 * ref.period_s, opts)[0]


def score(result: RunResult, kind: str, freq_hz: float) -> RunRow:
    period = 1.0 / freq_hz
    return RunRow(
        kind,
        freq_hz,
        result.controller,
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
) -> dict[str, Any]:
    from tqdm import tqdm

    from sim.plant.hem import load_plant_params, parse_perturbation, perturb
    from sim.plant.hrnn_data import plant_datasets

    nominal = load_plant_params()
    plant_params = perturb(nominal, **parse_perturbation(perturbation)) if perturbation else nominal
    model = hrnn.load(model_path)
    cfg = controller_cfg or ControllerConfig()
    results: dict[tuple[str, float, str], RunResult] = {}
    rows: list[RunRow] = []
    jobs = [(k, f, c) for k, f in REFERENCES for c in ("iismc", "pi")]
    bar = tqdm(jobs, desc="reproduce", unit="run", disable=not progress, file=sys.stderr)
    for kind, f, c in bar:
        bar.set_postfix_str(f"{c} {kind} {f} Hz")
        res = run_reference(kind, f, replace(cfg, kind=c), model, plant_params, tracker_noise)
        results[(kind, f, c)] = res
        rows.append(score(res, kind, f))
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
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("logs/reproduce"))
    p.add_argument("--json", type=pathlib.Path, default=None, help="write a JSON summary")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument(
        "--no-anti-windup", action="store_true", help="IISMC/PI integrators without anti-windup"
    )
    p.add_argument("--tracker-noise", type=float, default=1.0, dest="tracker_noise",
                   help="scale of config/sim.yaml's tracker noise (default 1; 0: none)")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    cfg = ControllerConfig()
    if args.no_anti_windup:
        cfg = replace(
            cfg,
            smc=replace(cfg.smc, anti_windup=False),
            pi=replace(cfg.pi, anti_windup=False),
        )
    reproduce(args.model, args.perturb, args.out, args.json, cfg, plots=not args.no_plots,
              tracker_noise=args.tracker_noise)
    return 0
