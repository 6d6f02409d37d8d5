"""The commissioning report: ``report.md`` and its figures, from the stage files and the logs.

Figures (PNG, cf. the paper's Figures 9–14):

- ``fig-identification.png``: (a) the step and ramp runs (angle and voltage against time);
  (b) angle against the eq-13 temperature of the identified model for the three runs, with the
  levels of the consistency check — on a first-order plant the three heating curves coincide.
- ``fig-hrnn.png``: the HRNN against its training and testing data (cf. Figure 9).
- ``fig-inverse.png``: the inverse HRNN's temperature against the data's (eq 13) on the testing
  excitation, and its error with the ΔT used in bound (8) (cf. Figures 10c, 11).
- ``fig-validation.png``: the validation's tracking (reference, commissioned, shipped baseline)
  and voltage (cf. Figures 13, 14).
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from typing import Any

import numpy as np


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_identification(out: pathlib.Path, res: dict[str, Any], tendon: str | None = None
                       ) -> pathlib.Path:
    """The identification figure; ``tendon``: one tendon of a pair (its runs' volts and the
    bend towards it; ``fig-identification-a.png``)."""
    from smactl.controller.core.thermal import ThermalModel
    from smactl.controller.runlog.datasets import eq13_temperature
    from smactl.controller.workflows.commission import _arrays

    plt = _plt()
    o = res["identify"]["outputs"]
    th = ThermalModel(**o["thermal"])
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for (name, path), color in zip(o["logs"].items(), ("C0", "C1", "C2"), strict=True):
        t, v, a = _arrays(path, tendon)
        ax[0].plot(t, a, color, lw=1, label=f"{name} angle")
        ax[0].plot(t, 10 * v, color, lw=0.8, ls=":", label=f"{name} 10×V")
        ax[1].plot(eq13_temperature(t, v, th), a, color, lw=1, label=name)
    c = o["consistency"]
    for lv in c["levels_deg"]:
        ax[1].axhline(lv, color="0.85", lw=0.6, zorder=0)
    ax[0].set_xlabel("time (s)")
    ax[0].set_ylabel("angle (°), 10 × voltage (V)")
    ax[0].set_title("(a) identification runs" if tendon is None else
                    f"(a) identification runs, tendon {tendon.upper()} (bend towards it)")
    ax[0].legend(fontsize=7)
    ax[1].set_xlabel("eq-13 temperature of the identified model (°C)")
    ax[1].set_ylabel("angle (°)")
    ax[1].set_title(f"(b) h = {th.h_per_s:.3g} 1/s, γ = {th.gamma_k_per_s_v2:.3g}: spread "
                    f"{c['spread_k']:.1f} K at equal angles", fontsize=9)
    ax[1].legend(fontsize=7)
    for a_ in ax:
        a_.grid(alpha=0.3)
    fig.tight_layout()
    path = out / ("fig-identification.png" if tendon is None
                  else f"fig-identification-{tendon}.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _datasets(res: dict[str, Any]) -> tuple[Any, Any, Any]:
    from smactl.controller.runlog.datasets import datasets_from_logs
    from smactl.controller.workflows.commission import model_of

    th = model_of(res["identify"])  # the HRNN's training temperatures (two nodes if chosen)
    logs = res["excite"]["outputs"]["logs"]
    tr, te = datasets_from_logs([logs["train"], logs["test"]], th, "eq13")
    return th, tr, te


def fig_hrnn(out: pathlib.Path, res: dict[str, Any], model: Any, data: tuple[Any, Any],
             name: str = "fig-hrnn.png") -> pathlib.Path:
    from smactl.controller.core import hrnn

    plt = _plt()
    fit = res["train"]["outputs"]["fit"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, d, title, rms in zip(axes, data, ("(a) training", "(b) testing"),
                                 (fit["train_rms_deg"], fit["test_rms_deg"]), strict=True):
        ax.plot(d.temp_c, d.angle_deg, color="0.6", lw=2.5, label="measured")
        ax.plot(d.temp_c, hrnn.predict_deg(model, d.temp_c), "C3", lw=0.9, label="HRNN")
        ax.set_title(f"{title}: RMS {rms:.2f}°")
        ax.set_xlabel("eq-13 temperature (°C)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("bending angle (°)")
    axes[0].legend()
    fig.suptitle(f"HRNN ({model.n_neurons} neurons) vs the beam (cf. paper Figure 9)")
    fig.tight_layout()
    path = out / name
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_inverse(out: pathlib.Path, res: dict[str, Any], model: Any, test: Any) -> pathlib.Path:
    from smactl.controller.core import hrnn, hrnn_inverse

    plt = _plt()
    tab = hrnn_inverse.tables(model)
    f = model.initial_state()
    temps = np.empty(test.temp_c.size)
    for q, ang in enumerate(test.angle_deg):
        t_norm, _ = hrnn_inverse.inverse_temp_norm(tab, f, float(model.norm.angle_to_norm(ang)),
                                                   1e-4)
        f = hrnn.activation_step(model, f, t_norm)
        temps[q] = float(model.norm.norm_to_temp(t_norm))
    dt = float(model.training.get("sample_period_s", 0.02))
    t = dt * np.arange(test.temp_c.size)
    informative = test.angle_deg > 0.02 * model.norm.angle_span_deg
    err = np.where(informative, temps - test.temp_c, np.nan)
    v = res["validate"]["outputs"] if "validate" in res else None
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ax[0].plot(t, test.temp_c, "0.5", lw=2, label="eq 13 (data)")
    ax[0].plot(t, temps, "C2", lw=0.8, label="inverse HRNN")
    ax[0].set_ylabel("temperature (°C)")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, err, "C3", lw=0.8)
    if v is not None:
        dtk = v["bound"]["delta_t_k"]
        for s in (1, -1):
            ax[1].axhline(s * dtk, color="k", ls="--", lw=0.8)
        ax[1].set_title(f"max |error| {dtk:.1f} K → bound (8) k ≥ {v['bound']['k_min_v2']:.1f} "
                        f"V², k = {v['bound']['k_used_v2']:g} V²", fontsize=9)
    ax[1].set_ylabel("inverse error (K)")
    ax[1].set_xlabel("time in the testing excitation (s); blank: straight beam")
    for a_ in ax:
        a_.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "fig-inverse.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _validation_figure(out: pathlib.Path, res: dict[str, Any], title: str,
                       traces: Callable[[Any, Any, dict[str, Any]], None]) -> pathlib.Path | None:
    """``fig-validation.png`` from ``validation.npz``: the reference and the commissioned
    angle above, the voltage(s) below, the scored period shaded; ``traces(ax, data, outputs)``
    adds what differs (a baseline, a second tendon). None when the stage wrote no data."""
    npz = out / "validation.npz"
    if not npz.is_file():
        return None
    plt = _plt()
    d = np.load(npz)
    v = res["validate"]["outputs"]
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ax[0].plot(d["t_s"], d["reference_deg"], "k--", lw=1, label="reference")
    ax[0].plot(d["t_s"], d["angle_deg"], "C0", label=f"commissioned ({v['rms_error_deg']:.3f}°)")
    traces(ax, d, v)
    period = 1.0 / v["freq_hz"]
    ax[0].axvspan(period, 2 * period, color="0.93", zorder=0)
    ax[0].legend(fontsize=8)
    ax[0].set_title(title.format(**v), fontsize=9)
    ax[1].set_ylabel("voltage (V)")
    ax[1].set_xlabel("time (s)")
    for a_ in ax:
        a_.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "fig-validation.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_validation(out: pathlib.Path, res: dict[str, Any]) -> pathlib.Path | None:
    def traces(ax: Any, d: Any, v: dict[str, Any]) -> None:
        ax[1].plot(d["t_s"], d["volts"], "C0", lw=0.8)
        if "baseline_deg" in d:
            ax[0].plot(d["t_s"], d["baseline_deg"], "C3", lw=0.9,
                       label=f"shipped model and gains ({v['baseline_rms_error_deg']:.3f}°)")
            ax[1].plot(d["t_s"], d["baseline_volts"], "C3", lw=0.8)
        ax[0].set_ylabel("angle (°)")

    return _validation_figure(out, res, "validation: {reference} {freq_hz:g} Hz (shaded: "
                              "scored), RMS error (cf. paper Figures 13, 14)", traces)


def _report_head(title: str, config_line: str, bench_s: float,
                res: dict[str, Any]) -> list[str]:
    """The report's opening: the title, the config it wrote, the bench time and the stages'
    verdicts (a single tendon's report and a pair's)."""
    config = res.get("tune", {}).get("outputs", {}).get("config", "?")
    lines = [f"# {title}", "", f"Config: `{config}` {config_line}", "",
             f"Bench time: {bench_s:.0f} s of runs and cool-downs.", "",
             "| stage | seconds | verdict |", "|---|---:|---|"]
    for name, r in res.items():
        v = r["verdict"]
        lines.append(f"| {name} | {r['seconds']:.1f} | **{v['level']}**: {v['text']} |")
    return lines


def write_report(out: pathlib.Path, res: dict[str, Any],
                 bench_s: float) -> tuple[pathlib.Path, list[pathlib.Path]]:
    from smactl.controller.core import hrnn

    model = hrnn.load(res["train"]["outputs"]["model"])
    _, tr, te = _datasets(res)
    figs = [fig_identification(out, res), fig_hrnn(out, res, model, (tr, te)),
            fig_inverse(out, res, model, te)]
    fv = fig_validation(out, res)
    if fv is not None:
        figs.append(fv)
    idn = res["identify"]["outputs"]
    lines = _report_head("Commissioning report", "— load it with `smactl run --config` (it holds "
                        "the identified thermal model, the model file and the gains).",
                        bench_s, res)
    t = idn["thermal"]
    lines += [
        "", "## Thermal model (eq 13)", "",
        f"- h = {t['h_per_s']:.4g} 1/s — {idn['h_method']} (paper eq 25 on the same step: "
        f"{idn['h_eq25_per_s']:.4g} 1/s, biased on a hysteretic tendon)",
        f"- γ = {t['gamma_k_per_s_v2']:.4g} K/(s V²) — {idn['gamma_method']}",
        f"- T∞ = {t['t_inf_c']:g} °C (given)",
    ]
    if idn.get("true"):
        tt = idn["true"]
        lines.append(f"- simulated plant ({tt['thermal_model']}): apparent h "
                     f"{tt['h_per_s']:.4g} 1/s, γ {tt['gamma_k_per_s_v2']:.4g} K/(s V²)")
    sl = idn.get("thermal_sleeve")
    if sl:
        two = idn["two_node"]
        lines.append(f"- two-node model (tendon + sleeve, chosen: {two['verdict']}): h_ws "
                     f"{sl['h_ws_per_s']:.4g} 1/s, μ {sl['mu']:.4g}, h_sa {sl['h_sa_per_s']:.4g}"
                     f" 1/s, γ_w {sl['gamma_w_k_per_s_v2']:.4g} K/(s V²); the HRNN's "
                     "temperatures, the twin and `controller.thermal_sleeve` use it")
    lines += ["", "![identification](fig-identification.png)", "",
              "## HRNN", "", "![hrnn](fig-hrnn.png)", "", "![inverse](fig-inverse.png)", ""]
    if fv is not None:
        lines += ["## Validation", "", "![validation](fig-validation.png)", ""]
    lines += ["Thresholds: `controller/ident/commission.py` (module docstring).", ""]
    md = out / "report.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    return md, figs


# --- an antagonistic pair (controller.workflows.commission_pair) -----------------------------


def fig_pair_validation(out: pathlib.Path, res: dict[str, Any]) -> pathlib.Path | None:
    """The pair's validation: tracking both ways (reference, commissioned, and the shipped pair
    on the simulator; on the bench the measured angle, no baseline) and both tendons'
    voltages."""
    def traces(ax: Any, d: Any, v: dict[str, Any]) -> None:
        if "baseline_deg" in d:
            ax[0].plot(d["t_s"], d["baseline_deg"], "C3", lw=0.9,
                       label=f"shipped pair ({v['baseline_rms_error_deg']:.3f}°)")
        for key, style, label in (("volts", "C0", "commissioned A"), ("volts_b", "C0--", "B"),
                                  ("baseline_volts", "C3", "shipped A"),
                                  ("baseline_volts_b", "C3--", "B")):
            if key in d:
                ax[1].plot(d["t_s"], d[key], style, lw=0.8, label=label)
        ax[0].set_ylabel("angle (°; + towards A)")
        ax[1].legend(fontsize=7, ncol=4)

    return _validation_figure(out, res, "validation: {reference} {freq_hz:g} Hz, {low_deg:g}…"
                              "{high_deg:g}° (shaded: scored), RMS error", traces)


def _pair_tendon_lines(res: dict[str, Any], tendon: str) -> list[str]:
    idn = res[f"identify-{tendon}"]["outputs"]
    exc = res[f"excite-{tendon}"]["outputs"]
    fit = res[f"train-{tendon}"]["outputs"]["fit"]
    t = idn["thermal"]
    true = idn.get("true") or {}
    plant = (f"{true['h_per_s']:.4g}" if true else "—",
             f"{true['gamma_k_per_s_v2']:.4g}" if true else "—")
    cons = idn["consistency"]
    return [
        f"| {tendon.upper()} | {t['h_per_s']:.4g} | {plant[0]} | {t['gamma_k_per_s_v2']:.4g} | "
        f"{plant[1]} | {idn['thermal_model']} | {100 * cons['spread_k'] / cons['rise_k']:.1f} % "
        f"| {idn['excitation_cap_volts']:.3f} V | {exc['hold_volts']:.3f} V | "
        f"{fit['test_rms_deg']:.3f}° ({res[f'train-{tendon}']['outputs']['angle_range_deg']:.0f}° "
        "range) |"]


def write_pair_report(out: pathlib.Path, res: dict[str, Any],
                      bench_s: float) -> tuple[pathlib.Path, list[pathlib.Path]]:
    """``report.md`` of a pair's commissioning, with per-tendon identification and HRNN
    figures and the validation figure."""
    from smactl.controller.core import hrnn
    from smactl.controller.runlog.datasets import datasets_from_logs
    from smactl.controller.workflows.commission import model_of

    figs: list[pathlib.Path] = []
    for x in ("a", "b"):
        view = {"identify": res[f"identify-{x}"], "train": res[f"train-{x}"]}
        figs.append(fig_identification(out, view, x))
        logs = res[f"excite-{x}"]["outputs"]["logs"]
        data = datasets_from_logs([logs["train"], logs["test"]], model_of(view["identify"]),
                                  "eq13", x)
        model = hrnn.load(res[f"train-{x}"]["outputs"]["model"])
        figs.append(fig_hrnn(out, view, model, data, f"fig-hrnn-{x}.png"))
    fv = fig_pair_validation(out, res)
    if fv is not None:
        figs.append(fv)
    lines = _report_head("Commissioning report: an antagonistic pair", "(pair-iismc: both "
                        "tendons' models and thermal models; the input's gains).", bench_s, res)
    lines += [
        "", "## Per tendon", "",
        "| tendon | h (1/s) | plant h | γ (K/(s V²)) | plant γ | model | consistency | "
        "excitation ceiling | other held at | HRNN test RMS |",
        "|---|---:|---:|---:|---:|---|---:|---:|---:|---|",
        *_pair_tendon_lines(res, "a"), *_pair_tendon_lines(res, "b"), "",
        "γ is nominal (h × 3.88 K/V²) without a heating curve; the plant's are its apparent "
        "values. The tune stage is skipped for a pair (pair tuning is built separately).", "",
    ]
    for x in ("a", "b"):
        lines += [f"![identification {x}](fig-identification-{x}.png)", "",
                  f"![hrnn {x}](fig-hrnn-{x}.png)", ""]
    if fv is not None:
        lines += ["## Validation", "", "![validation](fig-validation.png)", ""]
    lines += ["Thresholds: `controller/ident/commission.py` (module docstring).", ""]
    md = out / "report.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    return md, figs
