"""The paper's Table 2 on the simulated plant, IISMC against PI (``smactl reproduce``).

Six references (sine and ramp at 0.05, 0.067 and 0.1 Hz, 5°–25°), two periods each from a cold
beam, each run through the daemon's own cycle (geometry, safety filter and supervisor, duty
quantised by the in-process MCU model) with the simulated tracker of config/sim.yaml
(``controller.workflows.simrun``: 1.4 mm position and 0.1° orientation noise at 100 Hz, seed 0;
``tracker_noise=0`` turns it off for comparison), scored over the second period
(``controller.workflows.scoring``). The controllers keep their nominal model while
``perturbation`` changes the plant (the paper's robustness claim). :func:`reproduce` returns the
rows, the model's quality and bound (8), and writes PNG plots in the style of Figures 9, 10, 13
and 14.

Tuned gains (:func:`load_tuned`) add the rows ``pi-tuned`` and ``iismc-tuned``: the gains
``smactl tune`` found on a twin (default file config/tuned-gains.yaml). They are read, never
tuned here: a reproduce run must not see the plant it is scored on while tuning. A gains file
holds one or more YAML documents, each what ``smactl tune -o`` writes (``controller: {kind,
pi/smc/observer_l...}`` and ``tuning:`` provenance); the last document of a kind wins.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from smactl.controller.config import shipped
from smactl.controller.config.configfile import (
    ConfigError,
    from_mapping,
    parse_yaml,
    read_text,
    to_mapping,
)
from smactl.controller.config.controller_config import (
    DEFAULT_MODEL,
    ControllerConfig,
    build_controller,
)
from smactl.controller.core import defaults, hrnn, references
from smactl.controller.core.hrnn import HrnnModel
from smactl.controller.core.robustness import gain_bound, inverse_error
from smactl.controller.ident.hrnn_train import Dataset
from smactl.controller.runtime.lockstep import RunResult
from smactl.controller.workflows.scoring import second_period

REFERENCES: tuple[tuple[str, float], ...] = tuple(defaults.TABLE2)
TUNED_GAINS = shipped.data_dir() / "tuned-gains.yaml"
TUNED_KINDS = ("pi", "iismc")


def load_tuned(paths: list[pathlib.Path], base: Any) -> dict[str, tuple[Any, dict[str, Any]]]:
    """kind → (the ``base`` controller config with the file's tuned gains, its provenance),
    from the YAML documents of ``paths`` (module docstring). A bad file or key is a
    ``ConfigError`` naming the file and the key."""
    import yaml

    from smactl.controller.ident.tune import merge_fragment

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
    lockstep plant protocol (``controller.workflows.simrun.SimOptions.plant``); it replaces the HEM
    plant of ``plant_params``."""
    from smactl.controller.workflows.simrun import SimOptions, run_sim

    ref = references.Reference(kind, freq_hz)  # type: ignore[arg-type]
    ctrl = build_controller(controller_cfg, model=model)
    opts = SimOptions(plant_params=plant_params, noise=tracker_noise, latency_s=latency_s,
                      plant=plant)
    return run_sim(ctrl, ref, 2.0 * ref.period_s, opts)[0]


def score(result: RunResult, kind: str, freq_hz: float, label: str | None = None) -> RunRow:
    """The run's row: its second-period score (``controller.workflows.scoring``)."""
    s = second_period(result, freq_hz)
    return RunRow(kind, freq_hz, label or result.controller, s.rms_error_deg, s.rms_volts)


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


@dataclass(frozen=True)
class Reproduction:
    rows: list[RunRow]
    summary: dict[str, Any]  # what ``--json`` writes
    model: HrnnModel
    inverse: Any  # controller.core.robustness.InverseError on the nominal plant's test data
    bound: Any  # controller.core.robustness bound (8)
    u_eq_max: float
    plots: list[pathlib.Path] = field(default_factory=list)


def reproduce(
    model_path: pathlib.Path = DEFAULT_MODEL,
    perturbation: str = "",
    out_dir: pathlib.Path = pathlib.Path("logs/reproduce"),
    controller_cfg: ControllerConfig | None = None,
    plots: bool = True,
    progress: bool = True,
    tracker_noise: float = 1.0,
    tuned: dict[str, tuple[Any, dict[str, Any]]] | None = None,
    latency_s: float = 0.0,
    on_run: Callable[[int, int, str], None] | None = None,
) -> Reproduction:
    """Table 2 (module docstring). ``on_run(done, total, what)`` before each run; with
    ``progress`` a progress display (``controller.runtime.progress``)."""
    from smactl.controller.runtime.progress import progress_iter
    from smactl.sim.plant.hem import load_plant_params, parse_perturbation, perturb
    from smactl.sim.plant.hrnn_data import plant_datasets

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
    for n, (bar, (kind, f, c)) in enumerate(progress_iter(jobs, "reproduce", "run",
                                                           enabled=progress)):
        bar.note(f"{c} {kind} {f} Hz")
        if on_run is not None:
            on_run(n, len(jobs), f"{c} {kind} {f} Hz")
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
    written = _plots(out_dir, results, model, data) if plots else []
    return Reproduction(rows, summary, model, inv, bound, u_eq_max, written)


def _gains(cfg: Any, kind: str) -> dict[str, float]:
    from smactl.controller.ident.tune import TUNABLE, get_path

    return {p.path: float(get_path(cfg, p.path)) for p in TUNABLE[kind]}


def _iismc(results: dict[tuple[str, float, str], RunResult]) -> list[RunResult]:
    return [r for (_, _, c), r in results.items() if c == "iismc"]
