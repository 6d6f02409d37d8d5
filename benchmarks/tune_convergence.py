"""Tuning over the default ensemble: convergence (best score vs evaluations) and wall time vs
workers, for the PI and the IISMC (its options on, as shipped), with the same budget.

    python benchmarks/tune_convergence.py --out /tmp/tc --budget 40 --seeds 0 1 2 --workers 2 \\
        --plot docs/figures/tune_convergence.png
    python benchmarks/tune_convergence.py --out /tmp/tc --timing --timing-budget 10

Each tune (``controller.workflows.tune.tune_on_twin`` with ``ensemble="default"`` on
config/twin-sim.yaml) writes ``--out``/KIND-seedS.yaml (``smactl tune -o``'s format, for
``smactl reproduce --tuned``) and KIND-seedS.json (convergence, wall time, gains); a rerun reuses
what is there, so the seeds can be run in several calls. The reference weights (six yardstick
runs) are computed once and kept in ``--out``/weights.json. ``--timing`` tunes the PI with a
small budget on 1 and 2 local processes (4 is not measurable on a 2-core machine: pass
``--timing-workers`` to try) and writes ``--out``/timing.json. The plot and the table use every
KIND-seedS.json in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

TWIN = REPO_ROOT / "config" / "twin-sim.yaml"
KINDS = ("pi", "iismc")


def base_config(kind: str) -> Any:
    from smactl.controller.config.controller_config import ControllerConfig
    from smactl.controller.workflows import iismc_variants

    return iismc_variants.controller_config("all", {}) if kind == "iismc" else ControllerConfig()


def weights(out: pathlib.Path) -> dict[str, float]:
    from smactl.controller.workflows.ensemble import reference_weights

    path = out / "weights.json"
    if path.is_file():
        return {k: float(v) for k, v in json.loads(path.read_text()).items()}
    w = reference_weights(TWIN)
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(w, indent=1))
    return w


def tune_one(kind: str, seed: int, budget: int, workers: int, out: pathlib.Path,
             w: dict[str, float], tag: str = "") -> dict[str, Any]:
    """One ensemble tune (reused from ``out`` when its JSON is there with the same budget)."""
    from smactl.controller.workflows.tune import process_map, tune_on_twin

    stem = out / f"{kind}-seed{seed}{tag}"
    js = stem.with_suffix(".json")
    if js.is_file():
        got = json.loads(js.read_text())
        if got["budget"] == budget and got["workers"] == workers:
            return dict(got)
    map_fn, pool = process_map(workers)
    t0 = time.monotonic()
    try:
        res = tune_on_twin(
            kind, TWIN, budget, seed, base_cfg=base_config(kind), map_fn=map_fn,
            progress=False, ensemble="default", weights=w,
            provenance={"twin": "config/twin-sim.yaml",
                        "command": f"python benchmarks/tune_convergence.py (seed {seed}, "
                                   f"budget {budget}, {workers} processes)",
                        "options": "all" if kind == "iismc" else "paper",
                        "parallel": f"{workers} local process(es)",
                        "score_definition": "ensemble objective (docs/tuning.md, 'Tuning over "
                                            "an ensemble'): 0.5 mean + 0.5 CVaR25 of the "
                                            "members' weighted RMS errors (deg)"})
    finally:
        if pool is not None:
            pool.shutdown()
    wall = time.monotonic() - t0
    import dataclasses

    res = dataclasses.replace(res, provenance={**res.provenance, "wall_s": round(wall, 1)})
    out.mkdir(parents=True, exist_ok=True)
    stem.with_suffix(".yaml").write_text(res.to_yaml())
    row = {"kind": kind, "seed": seed, "budget": budget, "workers": workers,
           "evaluations": res.evaluations, "score": res.score, "gains": res.gains,
           "wall_s": wall, "convergence": [list(c) for c in res.convergence],
           "best_so_far": res.best_so_far(), "load_avg": os.getloadavg()[0]}
    js.write_text(json.dumps(row, indent=1))
    return row


def load_rows(out: pathlib.Path) -> list[dict[str, Any]]:
    rows = []
    for kind in KINDS:
        for p in sorted(out.glob(f"{kind}-seed*.json")):
            if "-w" not in p.stem:
                rows.append(json.loads(p.read_text()))
    return rows


def plot(rows: list[dict[str, Any]], path: pathlib.Path) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    colours = {"pi": "tab:orange", "iismc": "tab:blue"}
    seen: set[str] = set()
    for r in rows:
        best = r["best_so_far"]
        label = None if r["kind"] in seen else f"{r['kind']} (seeds as lines)"
        seen.add(r["kind"])
        ax.plot(range(1, len(best) + 1), best, color=colours[r["kind"]], lw=1.2, alpha=0.85,
                label=label)
    ax.set_xlabel("candidate evaluations (12 twin runs each)")
    ax.set_ylabel("best ensemble objective so far, deg")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    ax.set_title("Tuning over the default ensemble: DE (population 2/param), then compass")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| controller | seed | objective (deg) | gains | candidates | wall (s) | load |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        g = ", ".join(f"{k.split('.')[-1]} {v:.4g}" for k, v in r["gains"].items())
        lines.append(f"| {r['kind']} | {r['seed']} | {r['score']:.4f} | {g} | "
                     f"{r['evaluations']} | {r['wall_s']:.0f} | {r.get('load_avg', 0):.1f} |")
    return "\n".join(lines)


def timing(out: pathlib.Path, budget: int, workers_list: list[int],
           w: dict[str, float]) -> list[dict[str, Any]]:
    rows = []
    cores = os.cpu_count() or 1
    for nw in workers_list:
        r = tune_one("pi", 0, budget, nw, out, w, tag=f"-w{nw}-b{budget}")
        rows.append({"workers": nw, "cores": cores, "wall_s": r["wall_s"], "score": r["score"],
                     "load_avg": r["load_avg"],
                     **({"note": f"{nw} processes on {cores} cores"} if nw > cores else {})})
    (out / "timing.json").write_text(json.dumps(rows, indent=1))
    return rows


def plot_timing(rows: list[dict[str, Any]], path: pathlib.Path) -> pathlib.Path:
    """Wall time against worker processes, with the ideal 1/n from one process."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted((r for r in rows if r.get("wall_s")), key=lambda r: r["workers"])
    n = [r["workers"] for r in rows]
    wall = [r["wall_s"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(n, wall, "o-", label="measured")
    if rows and rows[0]["workers"] == 1:
        ax.plot(n, [wall[0] / k for k in n], "k--", lw=0.8, label="ideal (1 process / n)")
    cores = rows[0].get("cores") if rows else None
    if cores:
        ax.axvline(cores, color="grey", lw=0.8, ls=":", label=f"{cores} cores")
    ax.set_xlabel("worker processes")
    ax.set_ylabel("wall time (s)")
    ax.set_xticks(n)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Ensemble tuning of the PI: wall time against workers")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python benchmarks/tune_convergence.py",
                                description="ensemble tuning: convergence and wall time")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("/tmp/tune-convergence"))
    p.add_argument("--budget", type=int, default=40, help="candidates per tune (default 40)")
    p.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    p.add_argument("--kinds", nargs="*", default=list(KINDS), choices=KINDS)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--plot", type=pathlib.Path, default=None, help="PNG of best vs evaluations")
    p.add_argument("--timing", action="store_true", help="wall time vs workers (PI)")
    p.add_argument("--timing-budget", type=int, default=10)
    p.add_argument("--timing-workers", type=int, nargs="*", default=[1, 2, 4],
                   help="process counts (more than the cores: measured oversubscribed)")
    p.add_argument("--timing-plot", type=pathlib.Path, default=None,
                   help="PNG of wall time against workers")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    w = weights(args.out)
    if args.timing:
        rows = timing(args.out, args.timing_budget, args.timing_workers, w)
        for r in rows:
            print(r, flush=True)
        if args.timing_plot is not None:
            print(f"wrote {plot_timing(rows, args.timing_plot)}")
        return 0
    for seed in args.seeds:
        for kind in args.kinds:
            r = tune_one(kind, seed, args.budget, args.workers, args.out, w)
            print(f"{kind} seed {seed}: {r['score']:.4f} after {r['evaluations']} in "
                  f"{r['wall_s']:.0f} s", flush=True)
    rows = load_rows(args.out)
    print(table(rows))
    if args.plot is not None and rows:
        print(f"wrote {plot(rows, args.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
