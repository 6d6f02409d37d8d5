"""Speed of the control core (a benchmark, not a command; the serial link: bench_link.py).

    python benchmarks/bench_core.py [--quick] [--repeat N] [--steps-only] [--json PATH]

Measured, never asserted in tests (the machines are shared and noisy):
- IISMC step time (observer + inverse + SMC; inverse and observer by safeguarded Newton) in a
  closed loop through the daemon's cycle with the shipped model, p50/p99/max in µs, its CPU
  time, the fastest of N re-timings (``--repeat``) and the HRNN probes; the same for the PI;
- the antagonistic pair IISMC's step (``controller.core.antagonistic.PairIismc``: two observers,
  one inverse, two eq-10 laws; the shipped pair HRNNs) in the pair's lockstep loop
  (``controller.workflows.pair_loop``) on a 0.1 Hz ±20° sine, and its ratio to the single
  IISMC's step (issue 16's target: within 2×);
- plant speed, × real time;
- HRNN training time and final cost for LM and for NNLS on the plant's data.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from dataclasses import dataclass, field
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

from smactl.controller.config.controller_config import (
    DEFAULT_MODEL,
    ControllerConfig,
    build_controller,
)
from smactl.controller.core import hrnn, references


@dataclass
class _Timed:
    """A controller whose steps are timed (delegates everything to ``inner``): wall time, this
    thread's CPU time, the HRNN probes of each step, and (for ``repeat``) the step's inputs."""

    inner: Any
    keep_inputs: bool = False
    times_s: list[float] = field(default_factory=list)
    cpu_s: list[float] = field(default_factory=list)
    inverse_probes: list[float] = field(default_factory=list)
    observer_probes: list[float] = field(default_factory=list)
    inputs: list[tuple[Any, float, float, float]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return str(self.inner.name)

    def initial_state(self) -> Any:
        return self.inner.initial_state()

    def step(self, state: Any, measurement: float, reference: float, dt: float) -> Any:
        if self.keep_inputs:
            self.inputs.append((state, measurement, reference, dt))
        c0 = time.thread_time()
        t0 = time.perf_counter()
        new_state, result = self.inner.step(state, measurement, reference, dt)
        self.times_s.append(time.perf_counter() - t0)
        self.cpu_s.append(time.thread_time() - c0)
        self.inverse_probes.append(float(getattr(result.diagnostics, "inverse_probes", 0.0)))
        observer = getattr(new_state, "observer", None)
        self.observer_probes.append(float(getattr(observer, "probes", 0)))
        return new_state, result


def _pcts_us(seconds: Any) -> dict[str, float]:
    us = np.asarray(seconds) * 1e6
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()), "steps": int(us.size)}


def step_times_us(
    controller: Any, seconds: float = 60.0, dt_s: float = 0.02, repeat: int = 1
) -> dict[str, float]:
    """Time controller.step, and the whole cycle around it, in a lockstep run through the
    daemon's cycle (``controller.workflows.simrun``: plant, tracker model, MCU model) on a 0.1 Hz
    sine. ``cycle_*`` = geometry + safety + step + supervisor + duty; ``cpu_*`` the step's CPU
    time on this thread; ``min_*`` (with ``repeat`` > 1) the fastest of ``repeat`` re-timings of
    each recorded step from its own input state."""
    from smactl.controller.workflows.simrun import run_sim

    timed = _Timed(controller, keep_inputs=repeat > 1)
    result, _ = run_sim(timed, references.sine(0.1), seconds, dt_s=dt_s)
    out = _pcts_us(timed.times_s)
    cpu = _pcts_us(timed.cpu_s)
    out.update({"cpu_p50_us": cpu["p50_us"], "cpu_p99_us": cpu["p99_us"]})
    assert result.cycle_s is not None
    out.update({f"cycle_{k}": v for k, v in _pcts_us(result.cycle_s).items() if k != "steps"})
    inv, obs = np.asarray(timed.inverse_probes), np.asarray(timed.observer_probes)
    out.update({
        "inverse_probes_mean": float(inv.mean()), "inverse_probes_max": int(inv.max()),
        "observer_probes_mean": float(obs.mean()), "observer_probes_max": int(obs.max()),
    })
    if repeat > 1:
        out.update(_min_of_repeats_us(controller, timed.inputs, repeat))
    return out


def _min_of_repeats_us(
    controller: Any, recorded: list[tuple[Any, float, float, float]], repeat: int
) -> dict[str, float]:
    """Each recorded step re-timed ``repeat`` times from its own input state, the fastest kept.

    On a shared machine a step's wall time is its own cost plus whatever preemption hit it;
    the minimum over repeats strips the latter, so its distribution over the run's steps is
    the controller's intrinsic cost (the steps differ in probes and branches).
    """
    best = np.full(len(recorded), np.inf)
    for _ in range(repeat):
        for k, (state, angle, reference, dt_s) in enumerate(recorded):
            t0 = time.perf_counter()
            controller.step(state, angle, reference, dt_s)
            best[k] = min(best[k], time.perf_counter() - t0)
    us = best * 1e6
    return {
        "min_of_repeats": repeat,
        "min_p50_us": float(np.percentile(us, 50)),
        "min_p99_us": float(np.percentile(us, 99)),
        "min_max_us": float(us.max()),
    }


def pair_step_times_us(seconds: float = 60.0, repeat: int = 1) -> dict[str, float]:
    """The antagonistic IISMC's step times in the pair's lockstep loop (module docstring):
    p50/p99/max of the step, its CPU time and (``repeat`` > 1) the fastest of the re-timings."""
    from smactl.controller.workflows import pair_fight as pf
    from smactl.controller.workflows.pair_loop import SAMPLE_PERIOD_S, run_pair

    controller = pf.build_controller(pf.PairControllerConfig())
    timed = _Timed(controller, keep_inputs=repeat > 1)
    ref = pf.pair_reference("sine", 0.1)
    run_pair(timed, lambda k: ref.angle_deg(k * SAMPLE_PERIOD_S), round(seconds / SAMPLE_PERIOD_S))
    out = _pcts_us(timed.times_s)
    cpu = _pcts_us(timed.cpu_s)
    out.update({"cpu_p50_us": cpu["p50_us"], "cpu_p99_us": cpu["p99_us"]})
    if repeat > 1:
        out.update(_min_of_repeats_us(controller, timed.inputs, repeat))
    return out


def bench_core(
    model_path: pathlib.Path = DEFAULT_MODEL,
    quick: bool = False,
    train: bool = True,
    repeat: int = 1,
) -> dict[str, Any]:
    model = hrnn.load(model_path)
    cfg = ControllerConfig()
    out: dict[str, Any] = {"neurons": model.n_neurons}
    seconds = 20.0 if quick else 120.0
    out["iismc_step"] = step_times_us(build_controller(cfg, model=model), seconds, repeat=repeat)
    out["pi_step"] = step_times_us(
        build_controller(ControllerConfig(kind="pi")), seconds, repeat=repeat
    )
    out["pair_iismc_step"] = pair_step_times_us(seconds, repeat=repeat)
    single, pair = out["iismc_step"], out["pair_iismc_step"]
    out["pair_over_single"] = {k: pair[k] / single[k] for k in
                               ("p50_us", "p99_us", "cpu_p50_us", "min_p50_us") if k in pair}
    if not train:
        return out
    from smactl.controller.workflows.train import train as train_model
    from smactl.sim.plant.hem import benchmark_plant
    from smactl.sim.plant.hrnn_data import plant_datasets

    out["plant_x_realtime"] = float(benchmark_plant(5.0 if quick else 20.0))
    train_data, test_data = plant_datasets(dt_s=0.02)
    for method in ("nnls", "lm"):
        t0 = time.perf_counter()
        _, rep = train_model(train_data, test_data, method)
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
        " target p99 ≤ 150 µs)",
        f"  CPU time of the step (this thread only, not counting time the OS gave to other"
        f" processes): p50 {i['cpu_p50_us']:.0f} µs  p99 {i['cpu_p99_us']:.0f} µs",
        *(
            [
                f"  fastest of {i['min_of_repeats']} repeats per step (intrinsic cost): p50"
                f" {i['min_p50_us']:.0f} µs  p99 {i['min_p99_us']:.0f} µs  max"
                f" {i['min_max_us']:.0f} µs"
            ]
            if "min_of_repeats" in i
            else []
        ),
        f"  HRNN probes per step: inverse mean {i['inverse_probes_mean']:.2f} max"
        f" {i['inverse_probes_max']}, observer mean {i['observer_probes_mean']:.2f} max"
        f" {i['observer_probes_max']}",
        f"  the whole cycle around it (geometry, safety, step, supervisor, duty): p50"
        f" {i['cycle_p50_us']:.0f} µs  p99 {i['cycle_p99_us']:.0f} µs",
        f"PI step: p50 {p['p50_us']:.1f} µs  p99 {p['p99_us']:.1f} µs",
    ]
    if "pair_iismc_step" in r:
        q, x = r["pair_iismc_step"], r["pair_over_single"]
        lines.append(
            f"pair IISMC step (two observers, one inverse, two eq-10 laws; pair lockstep, 0.1 Hz"
            f" ±20° sine): p50 {q['p50_us']:.0f} µs  p99 {q['p99_us']:.0f} µs  CPU p50"
            f" {q['cpu_p50_us']:.0f} µs ({q['steps']} steps); pair/single p50 {x['p50_us']:.2f}×"
            f"  p99 {x['p99_us']:.2f}×  CPU p50 {x['cpu_p50_us']:.2f}×"
            + (f"  fastest-of-repeats p50 {x['min_p50_us']:.2f}×" if "min_p50_us" in x else "")
            + " (target ≤ 2×)")
    if "plant_x_realtime" not in r:
        return "\n".join(lines)
    lines.append(f"plant: {r['plant_x_realtime']:.0f}× real time (target ≥ 100×)")
    for m in ("nnls", "lm"):
        t = r[f"train_{m}"]
        lines.append(
            f"HRNN training {m}: {t['seconds']:.1f} s, {t['epochs']} epochs, cost train"
            f" {t['train_cost']:.3g} test {t['test_cost']:.3g}, test RMS {t['test_rms_deg']:.3f}°,"
            f" Σw² {t['constraint_sum']:.4f} (target < 30 s)"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python benchmarks/bench_core.py",
                                description="speed of the control core")
    p.add_argument("--model", type=pathlib.Path, default=DEFAULT_MODEL)
    p.add_argument("--quick", action="store_true", help="shorter runs")
    p.add_argument("--repeat", type=int, default=1,
                   help="also re-time every step N times from its input state and report"
                        " the fastest (the intrinsic cost on a shared machine)")
    p.add_argument("--steps-only", action="store_true",
                   help="only the controller step times (no plant speed, no training)")
    p.add_argument("--json", type=pathlib.Path, default=None)
    args = p.parse_args(argv)
    result = bench_core(args.model, args.quick, train=not args.steps_only, repeat=args.repeat)
    print(format_core(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2))
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
