"""``smactl bench``: speed of the control core (and ``smactl bench link`` for the serial link).

Measured, never asserted in tests (the machines are shared and noisy):
- IISMC step time (observer + bisection inverse + SMC) in a closed loop with the shipped model,
  p50/p99/max in µs; the same for the PI step;
- plant speed, × real time;
- HRNN training time and final cost for LM and for NNLS on the plant's data.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from typing import Any

import numpy as np

from controller.config.controller_config import DEFAULT_MODEL, ControllerConfig, build_controller
from controller.core import hrnn, references


def step_times_us(controller: Any, seconds: float = 60.0, dt_s: float = 0.02) -> dict[str, float]:
    """Time controller.step in a lockstep loop against the plant on a 0.1 Hz sine."""
    from sim.plant.hem import Plant

    plant = Plant(seed=3)
    ref = references.sine(0.1)
    state = controller.initial_state()
    n = round(seconds / dt_s)
    times = np.empty(n)
    angle = plant.angle_deg
    for q in range(n):
        t0 = time.perf_counter()
        state, volts, _ = controller.step(state, angle, ref.angle_deg(q * dt_s), dt_s)
        times[q] = time.perf_counter() - t0
        plant.step(volts, dt_s)
        angle = plant.angle_deg
    us = times * 1e6
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "steps": n,
    }


def bench_core(model_path: pathlib.Path = DEFAULT_MODEL, quick: bool = False) -> dict[str, Any]:
    from controller.cli.train import train
    from sim.plant.hem import benchmark_plant
    from sim.plant.hrnn_data import plant_datasets

    model = hrnn.load(model_path)
    cfg = ControllerConfig()
    out: dict[str, Any] = {"neurons": model.n_neurons}
    seconds = 20.0 if quick else 120.0
    out["iismc_step"] = step_times_us(build_controller(cfg, model=model), seconds)
    out["pi_step"] = step_times_us(build_controller(ControllerConfig(kind="pi")), seconds)
    out["plant_x_realtime"] = float(benchmark_plant(5.0 if quick else 20.0))
    train_data, test_data = plant_datasets(dt_s=0.02)
    for method in ("nnls", "lm"):
        t0 = time.perf_counter()
        _, rep = train(train_data, test_data, method)
        out[f"train_{method}"] = {
            "seconds": time.perf_counter() - t0,
            "epochs": rep.epochs,
            "train_cost": rep.train_cost,
            "test_cost": rep.test_cost,
            "test_rms_deg": rep.test_rms_deg,
            "constraint_sum": rep.constraint_sum,
        }
    return out


def format_core(r: dict[str, Any]) -> str:
    i, p = r["iismc_step"], r["pi_step"]
    lines = [
        f"IISMC step ({r['neurons']} neurons, observer + inverse + SMC): p50 {i['p50_us']:.0f} µs"
        f"  p99 {i['p99_us']:.0f} µs  max {i['max_us']:.0f} µs  ({i['steps']} steps;"
        " target p99 ≤ 500 µs)",
        f"PI step: p50 {p['p50_us']:.1f} µs  p99 {p['p99_us']:.1f} µs",
        f"plant: {r['plant_x_realtime']:.0f}× real time (target ≥ 100×)",
    ]
    for m in ("nnls", "lm"):
        t = r[f"train_{m}"]
        lines.append(
            f"HRNN training {m}: {t['seconds']:.1f} s, {t['epochs']} epochs, cost train"
            f" {t['train_cost']:.3g} test {t['test_cost']:.3g}, test RMS {t['test_rms_deg']:.3f}°,"
            f" Σw² {t['constraint_sum']:.4f} (target < 30 s)"
        )
    return "\n".join(lines)


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "bench", help="benchmarks: control core (default) or the serial link"
    )
    p.add_argument("what", nargs="?", choices=("core", "link", "loop"), default="core")
    p.add_argument("--model", type=pathlib.Path, default=DEFAULT_MODEL)
    p.add_argument("--quick", action="store_true", help="shorter runs")
    p.add_argument("--kind", choices=("virtual", "simavr"), default="simavr", help="link: MCU")
    p.add_argument("-n", type=int, default=500, help="link: commands")
    p.add_argument("--corrupt", type=float, default=None,
                   help="link: per-byte corruption through the fault proxy (virtual MCU, 50 Hz)")
    p.add_argument("--seconds", type=float, default=60.0, help="link --corrupt: duration")
    p.add_argument("--minutes", type=float, default=10.0, help="loop: minutes of daemon run")
    p.add_argument("--config", type=pathlib.Path, default=None,
                   help="loop: daemon config (default config/sim.yaml)")
    p.add_argument("--json", type=pathlib.Path, default=None)
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    if args.what == "loop":
        from controller.runtime.bench_loop import run_cli

        return run_cli(args.minutes, args.config, args.json)
    if args.what == "link":
        from controller.cli.bench_link import bench_link, bench_link_noise

        if args.corrupt is not None:
            result: dict[str, Any] = bench_link_noise(args.corrupt, args.seconds)
        else:
            result = bench_link(kind=args.kind, n=args.n)
        print(json.dumps(result, indent=2))
    else:
        result = bench_core(args.model, args.quick)
        print(format_core(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2))
        print(f"wrote {args.json}", file=sys.stderr)
    return 0
