"""Does the IISMC's edge over a tuned PI grow with the lag it faces? (a study, not a command)

    python benchmarks/lag_study.py [--budget 40] [--json F] [--plot P]

The paper's argument for the IISMC (sections 1 and 4) is that its model accounts for the delay
between voltage and actuation. This study tests it on the simulated plant, varying the lag the
way a bench would: the PTFE sleeve's heat capacity (``sleeve.lag_scale`` × 0.5, 1, 2, 4 on the
0.127 mm wire) and the wire's diameter (0.127 / 0.25 / 0.38 mm inside the sleeve; thicker wires
heat and cool 3.4× / 6.6× slower, docs/plant.md). For each variant, exactly what a lab would do
and nothing it could not:

1. commission it (``smactl commission --sim --plant VARIANT --until train``: step pair and
   ramp → h, γ (nominal γ, no material data); the paper's excitations → HRNN). The excitations
   are slowed by the wire's published cooling-time ratio (a lab knows its wire's datasheet);
2. build the twin from that: the thermal model commissioning identified (eq 13, or the
   two-node tendon + sleeve model where the data chose it, docs/commissioning.md), the trained
   HRNN, the tracker of config/sim.yaml with its own noise seed (commissioning's ``TwinScore``:
   the twin its tune stage would use);
3. tune the PI and the IISMC (with its options on, ``--options all``, as in
   config/tuned-gains.yaml) on the twin with the **same budget** (``--budget`` candidates, six
   references each; differential evolution, the paper's gains in the first population);
4. score both on the variant plant itself (Table 2's six references, second period, mean RMS
   error), which neither was tuned on, over ``--noise-seeds`` tracker-noise seeds: every figure
   is a mean ± 95 % interval over them, and the ratio's interval is the paired one of
   ``controller.core.stats`` (a "win" only where it lies below 1).

The IISMC is tuned from commissioning's own starting point (``commission.tune_base``: the
options on, the identified model with the sleeve where chosen, the h/γ estimate off with two
nodes) when ``--options all``; another option variant takes the same thermal model.

Reported per variant: the identified h, γ, the HRNN's test RMS, both tuned scores on the twin
and on the plant, and the ratio IISMC-tuned / PI-tuned (< 1: the IISMC is better). ``--json``
writes the table, ``--plot`` the ratio against the lag (docs/tuning.md shows both).

Every step's output is kept in ``--out``/VARIANT and reused when the command is rerun with the
same settings (delete a variant's folder to redo it), so an interrupted study resumes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys
import time
from dataclasses import dataclass
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

from smactl.controller.config.configfile import ConfigError
from smactl.sim.plant.variants import VARIANTS, variant_params, write_plant

DEFAULT_BUDGET = 40


@dataclass(frozen=True)
class VariantResult:
    name: str
    varied: str
    value: float
    h_per_s: float
    gamma_k_per_s_v2: float
    plant_h_apparent_per_s: float
    thermal_model: str  # what commissioning identified: one-node | two-node
    hrnn_test_rms_deg: float
    excitation_stretch: float
    pi_gains: dict[str, float]
    iismc_gains: dict[str, float]
    pi_twin_deg: float
    iismc_twin_deg: float
    pi_rms_deg: list[list[float]]  # [seed][reference] on the plant, Table 2's order
    iismc_rms_deg: list[list[float]]
    noise_seeds: list[int]

    def _means(self, kind: str) -> list[float]:  # the mean over the references, per seed
        return [float(np.mean(r)) for r in getattr(self, f"{kind}_rms_deg")]

    @property
    def pi_mean_deg(self) -> float:
        return float(np.mean(self._means("pi")))

    @property
    def iismc_mean_deg(self) -> float:
        return float(np.mean(self._means("iismc")))

    @property
    def ratio(self) -> float:
        return self.iismc_mean_deg / self.pi_mean_deg

    def statistics(self) -> dict[str, Any]:
        """Mean ± 95 % interval of each controller's mean error, and the paired ratio's
        interval over the noise seeds (``controller.core.stats``)."""
        from smactl.controller.core import stats as st

        pi, ii = self._means("pi"), self._means("iismc")
        ratio = st.ratio_interval(ii, pi)
        return {"pi": st.t_interval(pi).as_dict(), "iismc": st.t_interval(ii).as_dict(),
                "ratio": ratio.as_dict(), "verdict": st.verdict(ratio)}

    def as_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "pi_mean_deg": self.pi_mean_deg,
                "iismc_mean_deg": self.iismc_mean_deg, "ratio": self.ratio,
                "statistics": self.statistics()}


def _stretch(params: Any) -> float:
    from smactl.sim.plant import thermal

    return round(thermal.time_scale(params.wire), 2)


def _commission(name: str, folder: pathlib.Path, plant_yaml: pathlib.Path, stretch: float,
                progress: bool) -> dict[str, Any]:
    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows.simrun import SIM_CONFIG

    ctx = cc.Context(out=folder / "commission", config=SIM_CONFIG, sim=True,
                     plant_spec=str(plant_yaml), stretch=stretch, show_progress=progress,
                     echo=print)
    ctx.plant_factory, ctx.plant_params = cc.load_plant(str(plant_yaml))
    cc.commission(ctx, until="train")
    return ctx.results


def _tune(kind: str, twin: pathlib.Path, base_cfg: Any, budget: int, seed: int,
          out: pathlib.Path, map_fn: Any, progress: bool) -> Any:
    """Tune on the twin (a ``TuneResult``), or reuse ``out`` (its JSON) from an earlier run with
    the same budget and seed."""
    from smactl.controller.ident import tune as tn
    from smactl.controller.workflows.tune import tune_on_twin

    if out.is_file():
        d = json.loads(out.read_text(encoding="utf-8"))
        if d.get("budget") == budget and d.get("seed") == seed:
            return tn.TuneResult(kind, d["gains"], d["score"], evaluations=d["evaluations"],
                                 budget=budget, seed=seed)
    res = tune_on_twin(kind, twin, budget, seed, base_cfg=base_cfg, map_fn=map_fn,
                       progress=progress, provenance={"twin": str(twin),
                                                      "command": "lag_study"})
    out.with_suffix(".yaml").write_text(res.to_yaml(), encoding="utf-8")
    out.write_text(json.dumps({"gains": res.gains, "score": res.score, "budget": budget,
                               "seed": seed, "evaluations": res.evaluations}, indent=2),
                   encoding="utf-8")
    return res


def _score_one(job: tuple[str, float, Any, str, str, int]) -> float:
    """One reference on the variant plant (a process-pool job: paths and configs only)."""
    from smactl.controller.core import hrnn
    from smactl.controller.workflows.reproduce import run_reference, score
    from smactl.sim.plant.params import load_plant_params

    kind, f, cfg, model_path, plant_yaml, seed = job
    res = run_reference(kind, f, cfg, hrnn.load(model_path), load_plant_params(plant_yaml),
                        seed=seed)
    return float(score(res, kind, f).rms_error_deg)


def run_variant(name: str, out: pathlib.Path, budget: int, seed: int, map_fn: Any,
                progress: bool, say: Any = print, options: str = "all",
                noise_seeds: int = 5) -> VariantResult:
    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows.iismc_variants import controller_config
    from smactl.controller.workflows.reproduce import noise_seeds as seeds_of
    from smactl.controller.workflows.simrun import SIM_CONFIG
    from smactl.controller.workflows.tune import REFERENCES

    folder = out / name
    params = variant_params(name)
    plant_yaml = folder / "plant.yaml"
    write_plant(params, plant_yaml)
    stretch = _stretch(params)
    t0 = time.monotonic()
    results = _commission(name, folder, plant_yaml, stretch, progress)
    ident = results["identify"]["outputs"]
    train = results["train"]["outputs"]
    th = ident["thermal"]
    kind_model = str(ident.get("thermal_model", "one-node"))
    model_path = str(pathlib.Path(train["model"]).resolve())
    say(f"{name}: identified {kind_model}, h {th['h_per_s']:.4g} 1/s, γ "
        f"{th['gamma_k_per_s_v2']:.4g} K/(s V²) (plant's apparent h "
        f"{params.h_apparent_per_s:.4g}); HRNN test RMS "
        f"{train['fit']['test_rms_deg']:.3f}° ({time.monotonic() - t0:.0f} s)")
    twin = folder / "twin.yaml"
    cc.TwinScore(SIM_CONFIG, cc.model_of(results["identify"]), model_path).write(
        twin, f"lag_study {name}: commissioned on the variant plant ({kind_model})")
    if options == "all":
        base = cc.tune_base(results["identify"])
    else:
        thermal, sleeve = cc.controller_thermal(results["identify"])
        base = dataclasses.replace(controller_config(options, {}), thermal=thermal,
                                   thermal_sleeve=sleeve)
        if sleeve is not None:
            base = dataclasses.replace(base, iismc=dataclasses.replace(
                base.iismc, estimate_thermal=False))
    tag = f"{options}-{kind_model}"
    tuned = {kind: _tune(kind, twin, base, budget, seed,
                         folder / (f"{kind}-{kind_model}-tuned.json" if kind == "pi"
                                   else f"{kind}-{tag}-tuned.json"), map_fn, progress)
             for kind in ("pi", "iismc")}
    seeds = seeds_of(noise_seeds, first=seed)
    scores_path = folder / f"scores-{tag}.json"
    scores: dict[str, Any] = {}
    if scores_path.is_file():
        scores = json.loads(scores_path.read_text(encoding="utf-8"))
    if (scores.get("budget"), scores.get("seed"), scores.get("noise_seeds")) != (
            budget, seed, seeds):
        jobs = [(k, f, tuned[c].config(base), model_path, str(plant_yaml), ns)
                for c in ("pi", "iismc") for ns in seeds for k, f in REFERENCES]
        mapped = list(map_fn(_score_one, jobs)) if map_fn is not None else [
            _score_one(j) for j in jobs]
        n, m = len(REFERENCES), len(seeds)
        rows = [mapped[i * n:(i + 1) * n] for i in range(2 * m)]
        scores = {"budget": budget, "seed": seed, "noise_seeds": seeds, "pi": rows[:m],
                  "iismc": rows[m:]}
        scores_path.write_text(json.dumps(scores, indent=2), encoding="utf-8")
    _, varied, value = VARIANTS[name]
    r = VariantResult(
        name, varied, value, th["h_per_s"], th["gamma_k_per_s_v2"], params.h_apparent_per_s,
        kind_model, float(train["fit"]["test_rms_deg"]), stretch, tuned["pi"].gains,
        tuned["iismc"].gains, tuned["pi"].score, tuned["iismc"].score, list(scores["pi"]),
        list(scores["iismc"]), seeds)
    say(f"{name}: plant mean RMS error pi-tuned {r.pi_mean_deg:.3f}°, iismc-tuned "
        f"{r.iismc_mean_deg:.3f}° → ratio {r.ratio:.2f} ({time.monotonic() - t0:.0f} s)")
    return r


def _num(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def format_table(rows: list[VariantResult]) -> str:
    lines = ["| variant | identified model | h (1/s) | γ (K/(s V²)) | HRNN test RMS (°) "
             "| pi-tuned (°) | iismc-tuned (°) | iismc / pi [95 %] | on the twin: pi / iismc (°) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        st = r.statistics()
        pi, ii, ra = st["pi"], st["iismc"], st["ratio"]
        lines.append(f"| {r.name} | {r.thermal_model} | {r.h_per_s:.3f} | "
                     f"{r.gamma_k_per_s_v2:.3f} | {r.hrnn_test_rms_deg:.3f} | "
                     f"{pi['mean']:.3f} ± {_num(pi['half_width'], 3)} | "
                     f"{ii['mean']:.3f} ± {_num(ii['half_width'], 3)} | "
                     f"**{ra['mean']:.2f}** [{_num(ra['low'])}, {_num(ra['high'])}] | "
                     f"{r.pi_twin_deg:.3f} / {r.iismc_twin_deg:.3f} |")
    return "\n".join(lines)


def plot(rows: list[VariantResult], path: pathlib.Path) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, varied, label in ((axes[0], "lag_scale", "sleeve heat capacity × (0.127 mm wire)"),
                              (axes[1], "wire_mm", "wire diameter, mm (sleeve × 1)")):
        sel = [r for r in rows if r.varied == varied or (varied == "wire_mm"
                                                         and r.name == "sleeve-x1")]
        xs = [r.value if r.varied == varied else 0.127 for r in sel]
        order = np.argsort(xs)
        ax.plot(np.asarray(xs)[order], np.asarray([r.ratio for r in sel])[order], "o-",
                color="tab:blue", label="iismc-tuned / pi-tuned")
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xlabel(label)
        if varied == "lag_scale":
            ax.set_xscale("log", base=2)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("mean RMS error ratio (< 1: IISMC better)")
    axes[0].legend()
    fig.suptitle("IISMC vs PI, both tuned on the commissioned twin, scored on the plant")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python benchmarks/lag_study.py",
        description="IISMC vs PI (both tuned alike) against sleeve lag and wire diameter")
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help=f"comma-separated subset of {', '.join(VARIANTS)}")
    p.add_argument("--budget", type=int, default=DEFAULT_BUDGET,
                   help=f"tuning candidates per controller (default {DEFAULT_BUDGET})")
    p.add_argument("--seed", type=int, default=0,
                   help="tuning seed, and the first tracker-noise seed")
    p.add_argument("--noise-seeds", type=int, default=5,
                   help="tracker-noise seeds the scores are taken over (default 5)")
    p.add_argument("--options", default="all", metavar="VARIANT",
                   help="the IISMC's options while tuning (a variant of benchmarks/iismc_study.py; "
                   "default all, as config/tuned-gains.yaml; paper: the paper's law)")
    p.add_argument("--workers", type=int, default=None,
                   help="local processes for tuning and scoring (default: all cores)")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("logs/lag-study"),
                   help="folder for the study's files")
    p.add_argument("--json", type=pathlib.Path, default=None,
                   help="write the results as JSON to this file")
    p.add_argument("--plot", type=pathlib.Path, default=None, help="PNG of the ratio")
    p.add_argument("--no-progress", action="store_true", help="no progress display")
    return p


def _cli(args: argparse.Namespace) -> int:
    import os

    from smactl.controller.workflows.commission import StageError
    from smactl.controller.workflows.tune import REFERENCES, process_map

    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown or not names:
        print(f"lag_study: --variants: unknown {', '.join(unknown) or '(none given)'}; "
              f"known: {', '.join(VARIANTS)}", file=sys.stderr)
        return 2
    if args.budget < 1:
        print("lag_study: --budget must be >= 1", file=sys.stderr)
        return 2
    from smactl.controller.workflows.iismc_variants import VARIANTS as OPTION_VARIANTS

    if args.options not in OPTION_VARIANTS:
        print(f"lag_study: --options: one of {', '.join(OPTION_VARIANTS)}, got "
              f"{args.options!r}", file=sys.stderr)
        return 2
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    map_fn, pool = process_map(workers)
    rows: list[VariantResult] = []
    t0 = time.monotonic()
    try:
        for name in names:
            rows.append(run_variant(name, args.out, args.budget, args.seed, map_fn,
                                    not args.no_progress, options=args.options,
                                    noise_seeds=args.noise_seeds))
    except (StageError, ConfigError, ValueError) as exc:
        print(f"lag_study: {exc}", file=sys.stderr)
        return 1
    finally:
        if pool is not None:
            pool.shutdown()
    print(format_table(rows))
    wall = time.monotonic() - t0
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "budget": args.budget, "seed": args.seed, "wall_s": wall, "options": args.options,
            "references": [list(r) for r in REFERENCES],
            "variants": [r.as_dict() for r in rows]}, indent=2), encoding="utf-8")
        print(f"wrote {args.json}")
    if args.plot is not None:
        print(f"wrote {plot(rows, args.plot)}")
    finite = all(math.isfinite(r.ratio) for r in rows)
    return 0 if finite else 1


def main(argv: list[str] | None = None) -> int:
    return _cli(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
