"""Measure the two-node thermal model against eq 13 on a lagged simulated plant.

For one lag-study variant (default ``sleeve-x4``): commission it as a lab would (``smactl
commission --sim --plant VARIANT --until train``: step pair and ramp → eq 13; the paper's
excitations); identify the two-node model from the same identify runs
(``controller.ident.two_node.identify_two_node``); train an HRNN on the excitation logs with
each model's temperatures (eq 13's: what commissioning did before it chose between the two);
then run the IISMC at the shipped gains (the
paper's law, ``ControllerConfig()``) with each (model, HRNN) pair in lockstep on the variant
plant over Table 2's six references (second period RMS error, ``smactl reproduce``'s scoring).

    python benchmarks/measure_two_node.py --variant sleeve-x4 --out /tmp/two-node

Every stage's output is kept in ``--out`` and reused on a rerun. Prints a table and writes
``--out``/VARIANT/measure.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))


def _score(job: tuple[str, float, Any, str, str]) -> float:
    from smactl.controller.core import hrnn
    from smactl.controller.workflows.reproduce import run_reference, score
    from smactl.sim.plant.params import load_plant_params

    kind, f, cfg, model_path, plant_yaml = job
    res = run_reference(kind, f, cfg, hrnn.load(model_path), load_plant_params(plant_yaml))
    return float(score(res, kind, f).rms_error_deg)


def measure(variant: str, out: pathlib.Path, workers: int) -> dict[str, Any]:
    import numpy as np

    from smactl.controller.config.controller_config import ControllerConfig
    from smactl.controller.core import hrnn
    from smactl.controller.core.thermal import ThermalModel
    from smactl.controller.ident import commission as cm
    from smactl.controller.ident.two_node import identify_two_node
    from smactl.controller.runlog.datasets import datasets_from_logs
    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows.simrun import SIM_CONFIG
    from smactl.controller.workflows.train import train
    from smactl.controller.workflows.tune import REFERENCES
    from smactl.sim.plant.variants import variant_params, write_plant

    folder = out / variant
    params = variant_params(variant)
    plant_yaml = folder / "plant.yaml"
    write_plant(params, plant_yaml)
    t0 = time.monotonic()
    ctx = cc.Context(out=folder / "commission", config=SIM_CONFIG, sim=True,
                     plant_spec=str(plant_yaml), show_progress=False)
    ctx.plant_factory, ctx.plant_params = cc.load_plant(str(plant_yaml))
    cc.commission(ctx, until="train")
    ident = ctx.results["identify"]["outputs"]
    one = ThermalModel(**ident["thermal"])
    runs = [cc._arrays(ident["logs"][k]) for k in ("step_a", "step_b", "ramp")]
    two_id = identify_two_node(runs, t_inf_c=one.t_inf_c,
                               steady_gain_k_per_v2=one.gamma_k_per_s_v2 / one.h_per_s)
    print(f"[{time.monotonic() - t0:.0f} s] {two_id.verdict}", flush=True)
    two = two_id.two_node
    logs = ctx.results["excite"]["outputs"]["logs"]
    paths = [logs["train"], logs["test"]]
    dt_s = 1.0 / 50.0
    # both HRNNs trained here: commissioning's own train stage now uses the two-node model
    # where its identify stage chooses it (issue 18), so its model is not the one-node side
    models: dict[str, str] = {}
    fits: dict[str, dict[str, Any]] = {}
    for name, th in (("one-node", one), ("two-node", two)):
        train_data, test_data = datasets_from_logs(paths, th, "eq13")
        mp = folder / f"hrnn-{name}.json"
        if not mp.is_file():
            m, _ = train(train_data, test_data, "nnls", sample_period_s=dt_s,
                         source=f"measure_two_node {variant}")
            hrnn.save(m, mp)
        models[name] = str(mp)
        m = hrnn.load(models[name])
        test_rms = float(np.sqrt(np.mean((hrnn.predict_deg(m, test_data.temp_c)
                                          - test_data.angle_deg) ** 2)))
        span = float(train_data.angle_deg.max() - train_data.angle_deg.min())
        ev = cm.fit_evidence(m, test_data.temp_c, test_data.angle_deg, dt_s,
                             ctx.results["identify"]["outputs"]["consistency"]["spread_k"]
                             / ctx.results["identify"]["outputs"]["consistency"]["rise_k"]
                             if name == "one-node" else None, two_node=name == "two-node")
        verdict = cm.hrnn_verdict(test_rms, span, evidence=ev)
        assert ev.by_rate is not None
        fits[name] = {"test_rms_deg": test_rms, "rate_bins_k_per_s": ev.by_rate.rate_k_per_s,
                      "rms_by_rate_deg": ev.by_rate.rms_deg, "verdict": str(verdict)}
        print(f"[{time.monotonic() - t0:.0f} s] HRNN on {name} temperatures: test RMS "
              f"{test_rms:.3f}°; {verdict}", flush=True)
    base = ControllerConfig()
    cfgs = {"one-node": dataclasses.replace(base, thermal=one),
            "two-node": dataclasses.replace(base, thermal=two.first_order(), thermal_sleeve=two)}
    scores_path = folder / "scores.json"
    if scores_path.is_file():
        scores = json.loads(scores_path.read_text(encoding="utf-8"))
    else:
        jobs = [(k, f, cfgs[n], models[n], str(plant_yaml)) for n in cfgs for k, f in REFERENCES]
        with ProcessPoolExecutor(workers) as pool:
            mapped = list(pool.map(_score, jobs))
        nref = len(REFERENCES)
        scores = {n: mapped[i * nref:(i + 1) * nref] for i, n in enumerate(cfgs)}
        scores_path.write_text(json.dumps(scores, indent=2), encoding="utf-8")
    result = {
        "variant": variant, "plant_slow_pole_per_s": float(params.thermal.poles_per_s()[0]),
        "identified": {"choice": two_id.choice, "lag_s": two.lag_s, "delta_bic": two_id.delta_bic,
                       "rms_one": two_id.rms_one, "rms_two": two_id.rms_two,
                       "two_node": dataclasses.asdict(two), "one_node": dataclasses.asdict(one)},
        "hrnn": fits, "references": [f"{k} {f:g} Hz" for k, f in REFERENCES],
        "iismc_rms_deg": scores,
        "iismc_mean_deg": {n: float(np.mean(v)) for n, v in scores.items()},
        "wall_s": time.monotonic() - t0,
    }
    (folder / "measure.json").write_text(json.dumps(result, indent=2), encoding="utf-8")
    print("| reference | IISMC, one-node model (°) | IISMC, two-node model (°) |")
    print("|---|---|---|")
    for i, (k, f) in enumerate(REFERENCES):
        print(f"| {k} {f:g} Hz | {scores['one-node'][i]:.3f} | {scores['two-node'][i]:.3f} |")
    print(f"| mean | {result['iismc_mean_deg']['one-node']:.3f} | "
          f"{result['iismc_mean_deg']['two-node']:.3f} |")
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="sleeve-x4")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("/tmp/two-node"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    measure(args.variant, args.out, args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
