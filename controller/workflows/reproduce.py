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

Any plant (``plant_spec``, ``smactl reproduce --plant SPEC --model HRNN.json --tuned A.yaml
[B.yaml]``): SPEC is a plant YAML (HEM parameters; ``perturbation`` still applies) or
``module:factory`` (``controller.workflows.simrun.load_plant``, as commissioning reads it). Then
only the tuned gains run (rows ``<kind>-tuned``, one kind or both): the paper's gains come with
the shipped thermal model, which is not that plant's; and the model's quality and bound (8),
computed on the shipped plant's data, are left out (None). Each worker loads the factory from
the spec itself, so a process pool needs nothing but the string.

Seeds (``seeds``): every (reference, controller) runs once per tracker-noise seed; the seeds
are config/sim.yaml's ``sim.seed`` + 0, 1, …, N − 1 (:func:`noise_seeds`), so the first seed is
the single-seed run and a rerun draws the same noise. Each seed seeds its own generator
(``numpy.random.default_rng(seed)``, through ``SeedSequence``: distinct seeds give independent
streams), and one seed gives every controller the same noise realisation, so the runs of two
controllers are paired by seed. :func:`statistics` reports every figure as its mean over the
seeds ± a 95 % Student-t interval and, for the pairs of :data:`PAIRS`, the t interval of the
per-seed ratio with its verdict (``controller.core.stats``; docs/tuning.md, "Statistics over
seeds"). Runs go through ``map_fn`` (``controller.workflows.tune.process_map``) when given.
"""

from __future__ import annotations

import functools
import pathlib
from collections.abc import Callable, Iterator, Sequence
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
from smactl.controller.core import stats as st
from smactl.controller.core.hrnn import HrnnModel
from smactl.controller.core.robustness import gain_bound, inverse_error
from smactl.controller.ident.hrnn_train import Dataset
from smactl.controller.runtime.lockstep import RunResult
from smactl.controller.workflows import models
from smactl.controller.workflows.scoring import second_period

REFERENCES: tuple[tuple[str, float], ...] = tuple(defaults.TABLE2)
TUNED_GAINS = shipped.data_dir() / "tuned-gains.yaml"
TUNED_KINDS = ("pi", "iismc")
# (numerator, denominator) of the ratios :func:`statistics` reports, where both rows ran
PAIRS: tuple[tuple[str, str], ...] = (("iismc", "pi"), ("iismc-tuned", "pi-tuned"),
                                      ("iismc", "pi-tuned"))


def gain_documents(paths: Sequence[pathlib.Path]) -> Iterator[tuple[str, dict[str, Any]]]:
    """(where, document) of every YAML document of ``paths`` (what ``smactl tune -o`` writes),
    in order; ``where`` names the file and the document. A file that is not YAML, or a
    document without a ``controller:`` mapping, is a ``ConfigError`` naming it."""
    import yaml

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
            yield where, doc


def load_tuned(paths: list[pathlib.Path], base: Any,
               require: tuple[str, ...] = TUNED_KINDS) -> dict[str, tuple[Any, dict[str, Any]]]:
    """kind → (the ``base`` controller config with the file's tuned gains, its provenance),
    from the YAML documents of ``paths`` (module docstring). A bad file or key, a kind of
    ``require`` missing, or no gains at all, is a ``ConfigError`` naming the file and the
    key."""
    from smactl.controller.ident.tune import merge_fragment

    out: dict[str, tuple[Any, dict[str, Any]]] = {}
    for where, doc in gain_documents(paths):
        kind = doc["controller"].get("kind")
        if kind not in TUNED_KINDS:
            raise ConfigError(f"{where}: controller.kind: one of {', '.join(TUNED_KINDS)}"
                              f" expected, got {kind!r}")
        merged = merge_fragment({"controller": to_mapping(base)}, doc)["controller"]
        cfg = from_mapping(ControllerConfig, merged, source=str(where), prefix="controller")
        out[kind] = (cfg, dict(doc.get("tuning") or {}))
    missing = [k for k in require if k not in out]
    if missing or not out:
        missing = missing or list(TUNED_KINDS)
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
    seed: int | None = None  # the tracker-noise seed; None: config/sim.yaml's


def noise_seeds(n: int = 1, first: int | None = None) -> list[int]:
    """``n`` tracker-noise seeds ``first``, ``first`` + 1, …; ``first`` None: config/sim.yaml's
    ``sim.seed`` (module docstring)."""
    if n < 1:
        raise ValueError(f"seeds: at least 1 expected, got {n}")
    if first is None:
        from smactl.controller.workflows.simrun import load_sim_config

        first = int(load_sim_config().config.sim.seed)
    return [first + i for i in range(n)]


def run_reference(
    kind: str,
    freq_hz: float,
    controller_cfg: ControllerConfig,
    model: HrnnModel,
    plant_params: Any,
    tracker_noise: float = 1.0,
    latency_s: float = 0.0,
    plant: Any = None,
    seed: int | None = None,
) -> RunResult:
    """One reference, two periods from cold. ``plant``: a factory of any plant with the
    lockstep plant protocol (``controller.workflows.simrun.SimOptions.plant``); it replaces the HEM
    plant of ``plant_params``. ``seed``: the tracker's noise seed (None: config/sim.yaml's)."""
    from smactl.controller.workflows.simrun import SimOptions, run_sim

    ref = references.Reference(kind, freq_hz)  # type: ignore[arg-type]
    ctrl = build_controller(controller_cfg, model=model)
    opts = SimOptions(plant_params=plant_params, noise=tracker_noise, latency_s=latency_s,
                      plant=plant, seed=seed)
    return run_sim(ctrl, ref, 2.0 * ref.period_s, opts)[0]


def score(result: RunResult, kind: str, freq_hz: float, label: str | None = None,
          seed: int | None = None) -> RunRow:
    """The run's row: its second-period score (``controller.workflows.scoring``)."""
    s = second_period(result, freq_hz)
    return RunRow(kind, freq_hz, label or result.controller, s.rms_error_deg, s.rms_volts, seed)


@dataclass(frozen=True)
class RunJob:
    """One run of :func:`reproduce`; picklable (paths and numbers) for a process pool."""

    kind: str
    freq_hz: float
    controller: str  # the row's label
    cfg: ControllerConfig
    model_path: str
    plant_params: Any
    tracker_noise: float
    latency_s: float
    seed: int
    keep: bool  # return the RunResult (the plots' seed)
    plant_spec: str | None = None  # a ``module:factory`` plant, loaded in the worker


@functools.lru_cache(maxsize=4)
def _factory(spec: str) -> Any:
    from smactl.controller.workflows.simrun import load_plant

    return load_plant(spec)[0]


def run_job(job: RunJob) -> tuple[RunRow, float, RunResult | None]:
    """The job's row, its largest |u_eq| (NaN for a controller without one) and, if
    ``job.keep``, its RunResult."""
    model = models.load_model(job.model_path)
    plant = _factory(job.plant_spec) if job.plant_spec else None
    res = run_reference(job.kind, job.freq_hz, job.cfg, model, job.plant_params,
                        job.tracker_noise, job.latency_s, plant=plant, seed=job.seed)
    u_eq = res.diagnostics.get("u_eq")
    u_eq_max = float(np.nanmax(np.abs(u_eq))) if u_eq is not None and np.size(u_eq) else np.nan
    return score(res, job.kind, job.freq_hz, job.controller, job.seed), u_eq_max, \
        (res if job.keep else None)


def _label(kind: str, freq_hz: float) -> str:
    return f"{kind} {freq_hz:g} Hz"


def _figure(values: list[float], confidence: float) -> dict[str, Any]:
    return {**st.t_interval(values, confidence).as_dict(), "per_seed": [float(v) for v in values]}


def statistics(rows: list[RunRow], confidence: float = st.CONFIDENCE) -> dict[str, Any]:
    """Every figure of ``rows`` over their seeds (module docstring), JSON-ready:

    ``{"seeds", "confidence", "controllers": {c: {"references": [{reference, freq_hz,
    rms_error_deg, rms_volts}], "mean": {rms_error_deg, rms_volts}}}, "ratios": [{"pair",
    "numerator", "denominator", "references": [{reference, freq_hz, ratio, verdict}],
    "mean": {ratio, verdict}}]}``, each figure an interval (``controller.core.stats.Interval``
    as a dict) with its ``per_seed`` values. The mean's figures are, per seed, the mean over
    the references (for a ratio: the ratio of the two means), then the interval over seeds."""
    seeds = sorted({r.seed for r in rows}, key=lambda s: -1 if s is None else s)
    controllers = list(dict.fromkeys(r.controller for r in rows))
    by = {(r.reference, r.freq_hz, r.controller, r.seed): r for r in rows}

    def vals(c: str, kind: str, f: float, attr: str) -> list[float]:
        return [float(getattr(by[(kind, f, c, s)], attr)) for s in seeds]

    def means(c: str, attr: str) -> list[float]:
        return [float(np.mean([getattr(by[(k, f, c, s)], attr) for k, f in REFERENCES]))
                for s in seeds]

    out: dict[str, Any] = {"seeds": seeds, "confidence": confidence,
                           "interval": "Student t over seeds", "controllers": {}, "ratios": []}
    for c in controllers:
        out["controllers"][c] = {
            "references": [{"reference": k, "freq_hz": f,
                            "rms_error_deg": _figure(vals(c, k, f, "rms_error_deg"), confidence),
                            "rms_volts": _figure(vals(c, k, f, "rms_volts"), confidence)}
                           for k, f in REFERENCES],
            "mean": {a: _figure(means(c, a), confidence) for a in ("rms_error_deg", "rms_volts")},
        }
    for a, b in PAIRS:
        if a not in controllers or b not in controllers:
            continue

        def ratio(num: list[float], den: list[float]) -> dict[str, Any]:
            r = st.paired_ratios(num, den)
            iv = st.t_interval(r, confidence)
            return {"ratio": {**iv.as_dict(), "per_seed": [float(x) for x in r]},
                    "verdict": st.verdict(iv)}

        out["ratios"].append({
            "pair": f"{a}/{b}", "numerator": a, "denominator": b,
            "references": [{"reference": k, "freq_hz": f,
                            **ratio(vals(a, k, f, "rms_error_deg"),
                                    vals(b, k, f, "rms_error_deg"))}
                           for k, f in REFERENCES],
            "mean": ratio(means(a, "rms_error_deg"), means(b, "rms_error_deg")),
        })
    return out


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
    ran = {c for _, _, c in results}
    num, den = next(((n, d) for n, d in (("iismc", "pi"), ("iismc-tuned", "pi-tuned"))
                     if n in ran), (None, None))
    if num is None:
        return written
    # Figure 10: IISMC on the 0.05 Hz sine, with the plant's true temperature.
    r = results[("sine", 0.05, num)]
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
    if den not in ran:
        return written
    for kind, fig_no in (("sine", 13), ("ramp", 14)):
        freqs = [f for k, f in REFERENCES if k == kind]
        fig, grid = plt.subplots(len(freqs), 1, figsize=(9, 9), squeeze=False)
        axes = grid[:, 0]
        for a, f in zip(axes, freqs, strict=True):
            ri, rp = results[(kind, f, num)], results[(kind, f, den)]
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
    rows: list[RunRow]  # one per (reference, controller, seed)
    summary: dict[str, Any]  # what ``--json`` writes
    model: HrnnModel
    inverse: Any  # controller.core.robustness.InverseError on the nominal plant's test data
    bound: Any  # controller.core.robustness bound (8); both None with a plant_spec
    u_eq_max: float
    plots: list[pathlib.Path] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)  # :func:`statistics` of the rows

    def rows_of(self, seed: int | None = None) -> list[RunRow]:
        """The rows of one seed (default: the first)."""
        s = self.seeds[0] if seed is None and self.seeds else seed
        return [r for r in self.rows if r.seed == s]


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
    seeds: int | list[int] = 1,
    map_fn: Callable[..., Any] | None = None,
    confidence: float = st.CONFIDENCE,
    plant_spec: str | None = None,
) -> Reproduction:
    """Table 2 (module docstring). ``seeds``: a number of tracker-noise seeds
    (:func:`noise_seeds`) or the seeds themselves. ``on_run(done, total, what)`` as each run
    ends; with ``progress`` a progress display (``controller.runtime.progress``); ``map_fn``
    (``map``-like) runs the jobs, e.g. on a process pool. ``plant_spec``: score on that plant,
    the tuned rows only (module docstring); a spec that cannot be used is a ValueError."""
    from smactl.controller.runtime.progress import progress_iter
    from smactl.sim.plant.hem import load_plant_params, parse_perturbation, perturb
    from smactl.sim.plant.hrnn_data import plant_datasets

    seed_list = noise_seeds(seeds) if isinstance(seeds, int) else [int(x) for x in seeds]
    if not seed_list or len(set(seed_list)) != len(seed_list):
        raise ValueError(f"seeds: distinct seeds expected, got {seed_list}")
    factory_spec: str | None = None
    if plant_spec is None:
        nominal = load_plant_params()
    else:
        from smactl.controller.workflows.simrun import load_plant

        if not tuned:
            raise ValueError(f"--plant {plant_spec}: give the gains to score (--tuned A.yaml)")
        factory, nominal = load_plant(plant_spec)
        if factory is not None:
            if perturbation:
                raise ValueError(f"--plant {plant_spec}: --perturb changes a HEM plant (a plant "
                                 "YAML), not a module:factory plant")
            factory_spec = plant_spec
    plant_params = (perturb(nominal, **parse_perturbation(perturbation))
                    if perturbation and nominal is not None else nominal)
    model = models.load_model(model_path)
    cfg = controller_cfg or ControllerConfig()
    configs: dict[str, Any] = ({} if plant_spec is not None else
                               {c: replace(cfg, kind=c) for c in ("iismc", "pi")})
    for c, (tcfg, _) in (tuned or {}).items():
        configs[f"{c}-tuned"] = tcfg
    jobs = [RunJob(k, f, c, configs[c], str(model_path), plant_params, tracker_noise, latency_s,
                   s, plots and s == seed_list[0], factory_spec)
            for s in seed_list for k, f in REFERENCES for c in configs]
    results: dict[tuple[str, float, str], RunResult] = {}
    rows: list[RunRow] = []
    u_eq_max = 0.0
    done = (map_fn or map)(run_job, jobs)
    for n, (bar, (row, u_eq, res)) in enumerate(progress_iter(done, "reproduce", "run",
                                                               total=len(jobs),
                                                               enabled=progress)):
        what = f"{row.controller} {row.reference} {row.freq_hz} Hz seed {row.seed}"
        bar.note(what)
        if on_run is not None:
            on_run(n, len(jobs), what)
        rows.append(row)
        if res is not None:
            results[(row.reference, row.freq_hz, row.controller)] = res
        if row.controller == "iismc" and np.isfinite(u_eq):
            u_eq_max = max(u_eq_max, u_eq)
    # Model quality on the nominal plant's data (the model is the controller's nominal model);
    # not for another plant (module docstring).
    inv = bound = data = None
    if plant_spec is None:
        dt_s = float(model.training.get("sample_period_s", 0.02))
        data = plant_datasets(nominal, dt_s=dt_s)
        inv = inverse_error(model, data[1], cfg.inverse_tol_norm)
        bound = gain_bound(cfg.thermal, inv.max_k, u_eq_max, cfg.smc.k_switch)
    fit = model.training.get("fit", {})
    stat = statistics(rows, confidence)
    summary: dict[str, Any] = {
        "runs": [
            {
                "reference": r.reference,
                "freq_hz": r.freq_hz,
                "controller": r.controller,
                "seed": r.seed,
                "rms_error_deg": r.rms_error_deg,
                "rms_volts": r.rms_volts,
            }
            for r in rows
        ],
        "seeds": seed_list,
        "statistics": stat,
        "hrnn": {
            "neurons": model.n_neurons,
            "train_cost": fit.get("train_cost"),
            "test_cost": fit.get("test_cost"),
            "test_rms_deg": fit.get("test_rms_deg"),
            "constraint_sum": model.constraint_sum,
            "method": fit.get("method"),
        },
        "inverse_error": None if inv is None else {"max_k": inv.max_k, "rms_k": inv.rms_k},
        "switching_gain_bound": None if bound is None else bound.as_dict(),
        "plant": plant_spec,
        "perturbation": perturbation or None,
        "tracker_noise": tracker_noise,
        "tracker_latency_s": latency_s,
        **({"tuned": {f"{c}-tuned": {"gains": _gains(tcfg, c), "tuning": prov}
                      for c, (tcfg, prov) in tuned.items()}} if tuned else {}),
        "loop": "the daemon's cycle, simulated devices of config/sim.yaml",
    }
    written = _plots(out_dir, results, model, data) if plots else []
    return Reproduction(rows, summary, model, inv, bound, u_eq_max, written, seed_list, stat)


def _gains(cfg: Any, kind: str) -> dict[str, float]:
    from smactl.controller.ident.tune import TUNABLE, get_path

    return {p.path: float(get_path(cfg, p.path)) for p in TUNABLE[kind]}
