"""Tuned gains scored on plants the tuner never saw: the ensemble-tuned PI and IISMC
(benchmarks/tune_convergence.py's KIND-seedS.yaml) and, for comparison, the single-twin tuned
gains of config/tuned-gains.yaml, each pair on the simulated HEM plant (not a twin) and five
perturbations of it, over tracker-noise seeds, scored as ``smactl reproduce --tuned`` scores
(Table 2's six references, second period; mean ± 95 % t interval over the noise seeds; the
IISMC/PI ratio per seed, paired).

    python benchmarks/ensemble_holdout.py --tuned-dir /work/tc --tuning-seeds 0 1 2 \\
        --noise-seeds 5 --workers 2 --json /tmp/holdout.json
    python benchmarks/ensemble_holdout.py --shipped ...   # config/tuned-gains.yaml as well

The cases (``CASES``): nominal, h × 0.75 γ × 1.25, h × 1.25 γ × 0.75, T∞ + 3 K, T∞ − 3 K,
and 20 ms of tracker latency. None of them is a twin: the plant is the HEM model with its own
hysteresis (the twins' angle model is the HRNN), so every case is "a plant the tuner never
saw". Targets (issue 18): ratio ≤ 0.8 on the mean, ≤ 1.0 per reference, the IISMC's own error
≤ 1.3 × its nominal.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

#: (name, --perturb string, tracker latency s)
CASES: tuple[tuple[str, str, float], ...] = (
    ("nominal", "", 0.0),
    ("h x0.75 gamma x1.25", "h=0.75,gamma=1.25", 0.0),
    ("h x1.25 gamma x0.75", "h=1.25,gamma=0.75", 0.0),
    ("T_inf +3 K", "t_inf=+3", 0.0),
    ("T_inf -3 K", "t_inf=-3", 0.0),
    ("latency 20 ms", "", 0.020),
)


def gain_sets(args: argparse.Namespace) -> list[tuple[str, list[pathlib.Path]]]:
    sets = []
    if args.shipped:
        sets.append(("single twin (config/tuned-gains.yaml)",
                     [REPO_ROOT / "config" / "tuned-gains.yaml"]))
    for s in args.tuning_seeds:
        paths = [args.tuned_dir / f"{k}-seed{s}.yaml" for k in ("pi", "iismc")]
        missing = [p for p in paths if not p.is_file()]
        if missing:
            raise SystemExit(f"missing {', '.join(map(str, missing))}: run "
                             "benchmarks/tune_convergence.py first")
        sets.append((f"ensemble, tuning seed {s}", paths))
    return sets


def score_case(label: str, paths: list[pathlib.Path], case: tuple[str, str, float],
               seeds: list[int], map_fn: Any) -> dict[str, Any]:
    from smactl.controller.config.controller_config import ControllerConfig
    from smactl.controller.workflows.reproduce import (
        DEFAULT_MODEL,
        REFERENCES,
        RunJob,
        load_tuned,
        run_job,
        statistics,
    )
    from smactl.sim.plant.hem import load_plant_params, parse_perturbation, perturb

    name, pert, latency_s = case
    tuned = load_tuned(paths, ControllerConfig())
    params = load_plant_params()
    if pert:
        params = perturb(params, **parse_perturbation(pert))
    jobs = [RunJob(k, f, f"{c}-tuned", tuned[c][0], str(DEFAULT_MODEL), params, 1.0, latency_s,
                   s, False) for s in seeds for k, f in REFERENCES for c in ("pi", "iismc")]
    rows = [r for r, _u, _res in map_fn(run_job, jobs)]
    stat = statistics(rows)
    ratio = next(r for r in stat["ratios"] if r["pair"] == "iismc-tuned/pi-tuned")
    mean = {c: stat["controllers"][c]["mean"]["rms_error_deg"] for c in ("pi-tuned",
                                                                         "iismc-tuned")}
    return {"gains": label, "case": name, "perturbation": pert, "latency_s": latency_s,
            "pi_mean": mean["pi-tuned"], "iismc_mean": mean["iismc-tuned"],
            "ratio_mean": ratio["mean"]["ratio"], "verdict": ratio["mean"]["verdict"],
            "ratio_refs": ratio["references"],
            "iismc_refs": stat["controllers"]["iismc-tuned"]["references"],
            "pi_refs": stat["controllers"]["pi-tuned"]["references"]}


def fmt(iv: dict[str, Any], digits: int = 3) -> str:
    return f"{iv['mean']:.{digits}f} [{iv['low']:.{digits}f}, {iv['high']:.{digits}f}]"


def table(rows: list[dict[str, Any]]) -> str:
    out = ["| gains | plant | PI-tuned mean (deg) | IISMC-tuned mean (deg) | ratio (mean) | "
           "verdict | refs ≤ 1.0 | IISMC / its nominal |", "|---|---|---|---|---|---|---|---|"]
    nominal = {r["gains"]: r["iismc_mean"]["mean"] for r in rows if r["case"] == "nominal"}
    for r in rows:
        below = sum((x["ratio"]["high"] or x["ratio"]["mean"]) <= 1.0 for x in r["ratio_refs"])
        own = r["iismc_mean"]["mean"] / nominal[r["gains"]] if r["gains"] in nominal else float(
            "nan")
        out.append(f"| {r['gains']} | {r['case']} | {fmt(r['pi_mean'])} | "
                   f"{fmt(r['iismc_mean'])} | {fmt(r['ratio_mean'], 2)} | "
                   f"{r['verdict']} | "
                   f"{below}/6 | {own:.2f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python benchmarks/ensemble_holdout.py",
                                description="tuned gains on plants the tuner never saw")
    p.add_argument("--tuned-dir", type=pathlib.Path, default=pathlib.Path("/tmp/tune-convergence"))
    p.add_argument("--tuning-seeds", type=int, nargs="*", default=[0])
    p.add_argument("--shipped", action="store_true", help="also config/tuned-gains.yaml")
    p.add_argument("--noise-seeds", type=int, default=5)
    p.add_argument("--cases", nargs="*", default=None, help="case names (default all)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=pathlib.Path, default=None)
    args = p.parse_args(argv)
    from smactl.controller.workflows.reproduce import noise_seeds

    seeds = noise_seeds(args.noise_seeds)
    cases = [c for c in CASES if args.cases is None or c[0] in args.cases]
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for label, paths in gain_sets(args):
            for case in cases:
                r = score_case(label, paths, case, seeds, pool.map)
                rows.append(r)
                print(f"{label}: {case[0]}: PI {fmt(r['pi_mean'])}, IISMC "
                      f"{fmt(r['iismc_mean'])}, ratio {fmt(r['ratio_mean'], 2)} "
                      f"({r['verdict']})", flush=True)
                if args.json is not None:
                    args.json.write_text(json.dumps(rows, indent=1))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
