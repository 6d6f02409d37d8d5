"""The antagonistic pair's fair fight: a bidirectional Table 2, both controllers tuned alike.

**References** (:func:`pair_reference`): Table 2's six (sine and ramp at 0.05, 0.067 and
0.1 Hz, ``controller.core.defaults.TABLE2``), scaled to ±20° about 0°: the sine is
0 + 20 sin(2π f t) (−20…+20°), the ramp the triangle between −20° and +20° starting at its
bottom. Each runs two periods from the cold, straight beam; the second is scored (RMS of
reference − true angle, and the mean Σ V² over it), in the lockstep loop of
``controller.workflows.pair_loop`` (50 Hz, the tracker model of config/sim.yaml, no link).
The power is Σ V²/R summed over the tendons; the plant files carry no wire resistance, so it
is reported per ohm (V²): both tendons are the same wire, the comparison holds.

**Controllers** (:class:`PairControllerConfig`, :func:`build_controller`): the antagonistic
IISMC (``controller.core.antagonistic.PairIismc``, the shipped per-tendon HRNNs
config/hrnn-pair-a/-b.json and the *nominal* pair's thermal models) and the PI pair
(``PairPi``). The controllers always keep their nominal models; only the plant changes.

**Tuning** (:func:`tune_pair`, decision): the same search for both — ``controller.ident.tune``'s
differential evolution, population 2 per gain, then a compass search with 40 % of the budget
(``controller.workflows.tune.ENSEMBLE_SEARCH``), the same budget of candidates and so the same
number of plant runs. The tunable gains (:data:`PAIR_TUNABLE`): the IISMC's five
(``smc.k_switch``, ``smc.phi``, ``smc.lambda_p``, ``smc.lambda_i``, ``observer_l``, the single
tendon's bounds, λP's ×5) and its bias temperature ``bias_temp_c`` (20–56 °C); the PI's
``pi.kp``, ``pi.ki`` (the single PI's bounds ×10) and ``bias_volts`` over the same
co-contraction range (0 V to the steady voltage of 56 °C in the nominal thermal model, 3.05 V).
``assist`` stays 1 (the bandwidth study found it barely matters). The score of a candidate is
the mean RMS error of six runs on three **tuning plants** (:data:`DEFAULT_TUNING_PLANTS`), each
reference once, none the scoring plant: an asymmetric pair (A h ×1.03 γ ×0.97, B h ×0.97 γ
×1.03), T∞ +2 K and T∞ −2 K, each with its own tracker-noise seed (1001–1003, never a scoring
seed). The perturbations are small because the pair has little heating headroom: 4 V holds 24.5°
on the nominal plant, 19.9° with h ×1.05 γ ×0.95, so larger ones make the ±20° references
infeasible.

**Scoring** (:func:`fight`): on the nominal config/plant-pair.yaml over N tracker-noise seeds
(config/sim.yaml's ``sim.seed`` + 0 … N − 1, ``controller.workflows.reproduce.noise_seeds``),
paired by seed; :func:`statistics`: per reference and for the mean over the six, mean ± 95 %
Student-t interval of each controller's RMS error and mean Σ V², the interval of the paired
ratio IISMC/PI with its verdict (``controller.core.stats``: a win only where the interval lies
below 1), and the issue's target (ratio ≤ :data:`TARGET_RATIO`) judged the same way.
"""

from __future__ import annotations

import functools
import math
import pathlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from smactl.controller.config import shipped
from smactl.controller.config.configfile import ConfigError, from_mapping
from smactl.controller.core import defaults, hrnn, references
from smactl.controller.core import stats as st
from smactl.controller.core.antagonistic import DEFAULT_BIAS_TEMP_C, PairIismc, PairPi
from smactl.controller.core.pi import PiGains
from smactl.controller.core.smc import SmcGains
from smactl.controller.ident import tune as tn
from smactl.controller.workflows.pair_loop import SAMPLE_PERIOD_S, run_pair
from smactl.controller.workflows.tune import ENSEMBLE_SEARCH

PAIR_LOW_DEG, PAIR_HIGH_DEG = -20.0, 20.0
REFERENCES: tuple[tuple[str, float], ...] = tuple(defaults.TABLE2)
KINDS = ("pair-iismc", "pair-pi")
PAIR_MODELS = ("hrnn-pair-a.json", "hrnn-pair-b.json")
TUNED_GAINS_PAIR = shipped.data_dir() / "tuned-gains-pair.yaml"
TARGET_RATIO = 0.8  # issue 16: the antagonistic IISMC's mean error ≤ 0.8 × the tuned PI pair's
BIAS_TEMP_MAX_C = 56.0
#: (popsize_per_param, refine_fraction): the one search both controllers get
PAIR_SEARCH = ENSEMBLE_SEARCH
SCORE_DEFINITION = ("mean RMS error (deg) of Table 2's six references at +-20 deg about 0, "
                    "second period, one run each on the tuning plants (not the scoring plant)")


def bias_volts_of(temp_c: float, h_per_s: float = defaults.H_PER_S,
                  gamma_k_per_s_v2: float = defaults.GAMMA_K_PER_S_V2,
                  t_inf_c: float = defaults.T_INF_C) -> float:
    """The steady voltage of ``temp_c`` in eq 13 (0 at or below T∞)."""
    return math.sqrt(max(h_per_s * (temp_c - t_inf_c) / gamma_k_per_s_v2, 0.0))


#: the tunable gains per pair controller (module docstring); the bias ranges match. The
#: single tendon's bounds (``controller.ident.tune.TUNABLE``), widened where a first tuning at
#: budget 60 put a pair optimum at (or next to) a bound: the PI's kp and ki ×10 (the
#: antagonist's spring cuts the pair's angle per kelvin to about a quarter, so its PI needs
#: higher gains: kp 357 of 400, ki 1000 of 1000) and the IISMC's λP ×5 (9.4 of 10)
PAIR_TUNABLE: dict[str, tuple[tn.Param, ...]] = {
    "pair-iismc": (*(tn.Param(p.path, p.low, 50.0) if p.path == "smc.lambda_p" else p
                     for p in tn.TUNABLE["iismc"]),
                   tn.Param("bias_temp_c", defaults.T_INF_C, BIAS_TEMP_MAX_C)),
    "pair-pi": (tn.Param("pi.kp", 0.5, 4000.0, log=True),
                tn.Param("pi.ki", 0.5, 10000.0, log=True),
                tn.Param("bias_volts", 0.0, round(bias_volts_of(BIAS_TEMP_MAX_C), 3))),
}


def pair_reference(kind: str, freq_hz: float) -> references.Reference:
    """Table 2's reference ``kind`` at ``freq_hz``, between −20° and +20° (module docstring)."""
    if kind not in ("sine", "ramp"):
        raise ValueError(f"reference kind {kind!r}: sine or ramp expected")
    return references.Reference(kind, freq_hz, PAIR_LOW_DEG, PAIR_HIGH_DEG)  # type: ignore[arg-type]


@dataclass(frozen=True)
class PairControllerConfig:
    """A pair controller's settings: the ``controller:`` section of a pair gains file."""

    kind: Literal["pair-iismc", "pair-pi"] = field(default="pair-iismc",
                                                   metadata={"doc": "pair-iismc | pair-pi"})
    smc: SmcGains = field(default_factory=SmcGains, metadata={"doc": "pair-iismc: eq 10"})
    observer_l: float = field(default=defaults.L_OBSERVER,
                              metadata={"min": 0, "max": 1e6, "doc": "pair-iismc: L"})
    bias_temp_c: float = field(default=DEFAULT_BIAS_TEMP_C,
                               metadata={"min": -50, "max": 90, "unit": "degC",
                                         "doc": "pair-iismc: the idle tendon's temperature"})
    assist: float = field(default=1.0, metadata={"min": 0, "max": 100})
    pi: PiGains = field(default_factory=PiGains, metadata={"doc": "pair-pi: the signed PI"})
    bias_volts: float = field(default=0.0, metadata={"min": 0, "max": 24, "unit": "V",
                                                     "doc": "pair-pi: the idle tendon's volts"})
    v_max_volts: float = field(default=4.0, metadata={"exclusive_min": 0, "max": 24,
                                                      "unit": "V"})


@functools.lru_cache(maxsize=1)
def _models() -> tuple[hrnn.HrnnModel, hrnn.HrnnModel]:
    a, b = (hrnn.load(shipped.data_file(n)) for n in PAIR_MODELS)
    return a, b


@functools.lru_cache(maxsize=1)
def nominal_params() -> Any:
    """config/plant-pair.yaml (cached per process)."""
    from smactl.sim.plant.pair import load_pair_params

    return load_pair_params()


def build_controller(cfg: PairControllerConfig) -> PairIismc | PairPi:
    """The controller of ``cfg`` with the shipped models and the nominal thermal models."""
    if cfg.kind == "pair-pi":
        return PairPi(cfg.pi, cfg.v_max_volts, min(cfg.bias_volts, cfg.v_max_volts))
    from smactl.controller.core.thermal import ThermalModel

    th = [ThermalModel(p.h_per_s, p.gamma_k_per_s_v2, p.t_inf_c)
          for p in nominal_params().tendons]
    ma, mb = _models()
    return PairIismc(ma, mb, th[0], th[1], gains=cfg.smc, gain_l=cfg.observer_l,
                     v_max_volts=cfg.v_max_volts, bias_temp_c=cfg.bias_temp_c,
                     assist=cfg.assist)


@dataclass(frozen=True)
class PairRun:
    reference: str
    freq_hz: float
    controller: str  # the row's label
    seed: int
    rms_error_deg: float
    mean_v2: float  # Σ V² over the scored period (power × R)


def run_reference(cfg: PairControllerConfig, kind: str, freq_hz: float, params: Any = None,
                  seed: int = 0, label: str | None = None) -> PairRun:
    """One reference, two periods from cold, the second scored (module docstring).
    ``params``: a ``PairParams`` (None: the nominal plant); ``seed``: the tracker's noise."""
    ref = pair_reference(kind, freq_hz)
    n = round(ref.period_s / SAMPLE_PERIOD_S)
    trace = run_pair(build_controller(cfg), lambda k: ref.angle_deg(k * SAMPLE_PERIOD_S), 2 * n,
                     nominal_params() if params is None else params, seed)
    rms, v2 = trace.window(n, 2 * n)
    return PairRun(kind, freq_hz, label or cfg.kind, seed, rms, v2)


# --- tuning plants and the tuning ----------------------------------------------------------------


@dataclass(frozen=True)
class TuningPlant:
    """The nominal pair with h, γ scaled per tendon (A, B) and T∞ shifted, running
    ``references`` with the tracker noise of ``tracker_seed``."""

    name: str
    references: tuple[tuple[str, float], ...]
    tracker_seed: int
    h_scale: tuple[float, float] = (1.0, 1.0)
    gamma_scale: tuple[float, float] = (1.0, 1.0)
    t_inf_shift_k: float = 0.0

    def params(self, nominal: Any) -> Any:
        from smactl.sim.plant.pair_params import validated
        from smactl.sim.plant.params import perturb

        a, b = (perturb(p, h, g, self.t_inf_shift_k)
                for p, h, g in zip(nominal.tendons, self.h_scale, self.gamma_scale,
                                   strict=True))
        return validated(replace(nominal, tendon_a=a, tendon_b=b), f"tuning plant {self.name}")

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "references": [f"{k} {f:g}" for k, f in self.references],
                "tracker_seed": self.tracker_seed, "h_scale": list(self.h_scale),
                "gamma_scale": list(self.gamma_scale), "t_inf_shift_k": self.t_inf_shift_k}


def _refs(*labels: str) -> tuple[tuple[str, float], ...]:
    return tuple((k, f) for k, f in REFERENCES if f"{k} {f:g}" in labels)


DEFAULT_TUNING_PLANTS: tuple[TuningPlant, ...] = (
    TuningPlant("asymmetric: A h x1.03 gamma x0.97, B h x0.97 gamma x1.03",
                _refs("sine 0.05", "ramp 0.067"), 1001, (1.03, 0.97), (0.97, 1.03)),
    TuningPlant("T_inf +2 K", _refs("sine 0.067", "ramp 0.1"), 1002, t_inf_shift_k=2.0),
    TuningPlant("T_inf -2 K", _refs("sine 0.1", "ramp 0.05"), 1003, t_inf_shift_k=-2.0),
)


@dataclass(frozen=True)
class PairEvaluator:
    """``evaluate(cfg) -> mean RMS error`` over the tuning plants' runs; picklable (frozen,
    numbers and strings), each process builds its plants itself."""

    plants: tuple[TuningPlant, ...] = DEFAULT_TUNING_PLANTS

    def runs(self, cfg: PairControllerConfig) -> list[PairRun]:
        nominal = nominal_params()
        return [run_reference(cfg, k, f, p.params(nominal), p.tracker_seed)
                for p in self.plants for k, f in p.references]

    def __call__(self, cfg: PairControllerConfig) -> float:
        try:
            return float(np.mean([r.rms_error_deg for r in self.runs(cfg)]))
        except (ValueError, FloatingPointError, ArithmeticError):
            return math.inf

    def runs_per_candidate(self) -> int:
        return sum(len(p.references) for p in self.plants)


def tune_pair(kind: str, budget: int, seed: int = 0, map_fn: tn.MapFn | None = None, *,
              plants: tuple[TuningPlant, ...] = DEFAULT_TUNING_PLANTS,
              progress: Callable[[int, float], None] | None = None,
              provenance: dict[str, Any] | None = None) -> tn.TuneResult:
    """Tune ``kind`` (``pair-iismc`` or ``pair-pi``) on the tuning plants (module docstring):
    the same search and, for a given ``budget``, the same number of plant runs for both."""
    if kind not in KINDS:
        raise ValueError(f"pair controller {kind!r}: one of {', '.join(KINDS)} expected")
    evaluate = PairEvaluator(plants)
    pop, refine = PAIR_SEARCH
    prov = {"tuning_plants": [p.as_dict() for p in plants],
            "plant_runs_per_candidate": evaluate.runs_per_candidate(),
            "score_definition": SCORE_DEFINITION, **(provenance or {})}
    return tn.tune(kind, PairControllerConfig(kind=kind), evaluate,  # type: ignore[arg-type]
                   budget, seed, map_fn, params=PAIR_TUNABLE[kind], popsize_per_param=pop,
                   refine_fraction=refine, progress=progress, provenance=prov)


def load_tuned(paths: Sequence[pathlib.Path], require: Iterable[str] = KINDS
               ) -> dict[str, tuple[PairControllerConfig, dict[str, Any]]]:
    """kind → (config, provenance) from the YAML documents of ``paths`` (what ``smactl tune
    --controller pair-iismc|pair-pi -o`` writes; the last document of a kind wins). A bad
    file or key, or a kind of ``require`` missing, is a ``ConfigError`` naming the file."""
    from smactl.controller.workflows.reproduce import gain_documents

    out: dict[str, tuple[PairControllerConfig, dict[str, Any]]] = {}
    for where, doc in gain_documents(paths):
        cfg = from_mapping(PairControllerConfig, doc["controller"], source=where,
                           prefix="controller")
        if "kind" not in doc["controller"]:
            raise ConfigError(f"{where}: controller.kind: one of {', '.join(KINDS)} "
                              "is required")
        out[cfg.kind] = (cfg, dict(doc.get("tuning") or {}))
    missing = [k for k in require if k not in out]
    if missing:
        raise ConfigError(f"{', '.join(map(str, paths))}: no tuned gains for "
                          f"{', '.join(missing)}")
    return out


# --- the scoring ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class PairJob:
    """One scoring run; picklable for a process pool."""

    label: str
    cfg: PairControllerConfig
    kind: str
    freq_hz: float
    seed: int
    params: Any = None  # a PairParams; None: the nominal plant


def run_job(job: PairJob) -> PairRun:
    return run_reference(job.cfg, job.kind, job.freq_hz, job.params, job.seed, job.label)


def perturbed_params(perturbation: str) -> Any:
    """The nominal pair with ``perturbation`` (``smactl reproduce --perturb``'s syntax,
    ``"h=0.98,gamma=1.02,t_inf=-1"``) applied to both tendons; "" is the nominal plant."""
    if not perturbation:
        return nominal_params()
    from smactl.sim.plant.pair_params import validated
    from smactl.sim.plant.params import parse_perturbation, perturb

    kw = parse_perturbation(perturbation)
    nominal = nominal_params()
    a, b = (perturb(t, **kw) for t in nominal.tendons)
    return validated(replace(nominal, tendon_a=a, tendon_b=b), f"--perturb {perturbation}")


def _figure(values: Sequence[float], confidence: float) -> dict[str, Any]:
    return {**st.t_interval(values, confidence).as_dict(), "per_seed": [float(v) for v in values]}


def _ratio(num: Sequence[float], den: Sequence[float], confidence: float,
           threshold: float = 1.0) -> dict[str, Any]:
    r = st.paired_ratios(num, den)
    iv = st.t_interval(r, confidence)
    return {"ratio": {**iv.as_dict(), "per_seed": [float(x) for x in r]},
            "verdict": st.verdict(iv, threshold)}


def statistics(rows: Sequence[PairRun], numerator: str, denominator: str,
               confidence: float = st.CONFIDENCE) -> dict[str, Any]:
    """Every figure of ``rows`` over their seeds (module docstring), JSON-ready:
    ``{"seeds", "confidence", "controllers": {label: {"references": [{reference, freq_hz,
    rms_error_deg, mean_v2}], "mean": {rms_error_deg, mean_v2}}}, "ratio": {"pair",
    "references": [{reference, freq_hz, ratio, verdict}], "mean": {ratio, verdict,
    target_ratio, target_verdict}}}``; each figure an interval with its ``per_seed`` values, the
    mean's per seed the mean over the references (for the ratio: the ratio of the two means)."""
    seeds = sorted({r.seed for r in rows})
    labels = list(dict.fromkeys(r.controller for r in rows))
    by = {(r.reference, r.freq_hz, r.controller, r.seed): r for r in rows}
    refs = list(dict.fromkeys((r.reference, r.freq_hz) for r in rows))
    missing = [(k, f, c, s) for k, f in refs for c in labels for s in seeds
               if (k, f, c, s) not in by]
    if missing:
        raise ValueError(f"statistics: runs missing, e.g. {missing[0]}")

    def vals(c: str, k: str, f: float, attr: str) -> list[float]:
        return [float(getattr(by[(k, f, c, s)], attr)) for s in seeds]

    def means(c: str, attr: str) -> list[float]:
        return [float(np.mean([getattr(by[(k, f, c, s)], attr) for k, f in refs]))
                for s in seeds]

    attrs = ("rms_error_deg", "mean_v2")
    out: dict[str, Any] = {"seeds": seeds, "confidence": confidence,
                           "interval": "Student t over seeds", "controllers": {}}
    for c in labels:
        out["controllers"][c] = {
            "references": [{"reference": k, "freq_hz": f,
                            **{a: _figure(vals(c, k, f, a), confidence) for a in attrs}}
                           for k, f in refs],
            "mean": {a: _figure(means(c, a), confidence) for a in attrs}}
    if numerator in labels and denominator in labels:
        num, den = means(numerator, "rms_error_deg"), means(denominator, "rms_error_deg")
        mean = _ratio(num, den, confidence)
        target = _ratio(num, den, confidence, TARGET_RATIO)
        out["ratio"] = {
            "pair": f"{numerator}/{denominator}", "numerator": numerator,
            "denominator": denominator,
            "references": [{"reference": k, "freq_hz": f,
                            **_ratio(vals(numerator, k, f, "rms_error_deg"),
                                     vals(denominator, k, f, "rms_error_deg"), confidence)}
                           for k, f in refs],
            "mean": {**mean, "target_ratio": TARGET_RATIO,
                     "target_verdict": {st.WIN: "met", st.LOSS: "missed"}.get(
                         target["verdict"], "not shown either way")}}
    return out


IISMC_LABEL, PI_LABEL = "pair-iismc-tuned", "pair-pi-tuned"
DEFAULT_LABEL = "pair-iismc-default"


def fight(tuned: dict[str, tuple[PairControllerConfig, dict[str, Any]]], seeds: Sequence[int],
          map_fn: Callable[..., Iterable[PairRun]] | None = None, *,
          with_default: bool = False, confidence: float = st.CONFIDENCE,
          on_run: Callable[[int, int, str], None] | None = None,
          refs: Sequence[tuple[str, float]] = REFERENCES,
          perturbation: str = "") -> dict[str, Any]:
    """The bidirectional Table 2 on the nominal pair (module docstring): the tuned IISMC and
    the tuned PI pair (``tuned``, from :func:`load_tuned`) over ``seeds``, and with
    ``with_default`` the untuned antagonistic IISMC (the bandwidth study's). The JSON-ready
    summary: ``runs``, ``statistics`` (:func:`statistics`), ``tuned`` (gains, provenance).
    ``refs``: a subset of Table 2's references (tests; the mean is then over those).
    ``perturbation``: score on the nominal pair perturbed so (:func:`perturbed_params`), a
    held-out plant; the controllers keep their nominal models."""
    seed_list = [int(s) for s in seeds]
    if not seed_list or len(set(seed_list)) != len(seed_list):
        raise ValueError(f"seeds: distinct seeds expected, got {seed_list}")
    for kind, (_, prov) in tuned.items():
        used = {int(p.get("tracker_seed", -1)) for p in prov.get("tuning_plants", [])}
        if used & set(seed_list):
            raise ValueError(f"{kind}: tuned with tracker seed(s) {sorted(used & set(seed_list))}"
                             " that the scoring uses: pick other --seeds")
    params = perturbed_params(perturbation)
    configs = {IISMC_LABEL: tuned["pair-iismc"][0], PI_LABEL: tuned["pair-pi"][0]}
    if with_default:
        configs[DEFAULT_LABEL] = PairControllerConfig()
    jobs = [PairJob(c, cfg, k, f, s, params) for s in seed_list for k, f in refs
            for c, cfg in configs.items()]
    rows: list[PairRun] = []
    for n, row in enumerate((map_fn or map)(run_job, jobs)):
        rows.append(row)
        if on_run is not None:
            on_run(n + 1, len(jobs), f"{row.controller} {row.reference} {row.freq_hz:g} Hz "
                                     f"seed {row.seed}")
    from smactl.controller.ident.tune import changed_paths

    return {
        "references": {"range_deg": [PAIR_LOW_DEG, PAIR_HIGH_DEG],
                       "table2": [f"{k} {f:g}" for k, f in refs]},
        "plant": "config/plant-pair.yaml" + (f", perturbed {perturbation} (both tendons)"
                                             if perturbation else " (nominal)"),
        "power": "mean sum of V^2 over the scored period, V^2 (= W x ohm: no resistance in "
                 "the plant files)",
        "runs": [vars(r) for r in rows],
        "statistics": statistics(rows, IISMC_LABEL, PI_LABEL, confidence),
        "tuned": {lab: {"gains": changed_paths(configs[lab], PairControllerConfig()),
                        "tuning": tuned[kind][1]}
                  for lab, kind in ((IISMC_LABEL, "pair-iismc"), (PI_LABEL, "pair-pi"))},
    }
