"""``smactl demo``: a simulated closed-loop IISMC run in lockstep, logged to MCAP and plotted.

The quickest look at the whole control core: the shipped HRNN model, the IISMC with the paper's
gains and the HEM plant on a simulated clock (no wall-clock waiting), every cycle logged to an
MCAP file with the same channels the daemon writes, then ``smactl plot``'s Figure-12-style PNG.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from typing import Any

from controller import hrnn, references
from controller.clock import SimClock
from controller.controller_config import DEFAULT_MODEL, ControllerConfig, build_controller
from controller.lockstep import RunResult, run_lockstep
from controller.mcaplog import RunLogger
from controller.mcaplog_schemas import Topics


def log_result(
    result: RunResult,
    model: hrnn.HrnnModel,
    folder: pathlib.Path,
    dt_s: float,
    note: dict[str, Any],
) -> pathlib.Path:
    """Write a lockstep run to MCAP on its simulated clock."""
    clock = SimClock(wall_epoch_ns=time.time_ns())  # a real date in the name and viewers
    logger = RunLogger(folder, name_prefix="smactl-demo", clock=clock, fsync_period_s=None)
    logger.attach_model(hrnn.to_dict(model))
    logger.metadata("run", {k: str(v) for k, v in note.items()})
    d = result.diagnostics
    for q, t in enumerate(result.time_s):
        clock.sleep_until(float(t))
        ns = clock.wall_time_ns()
        base = {"t_s": float(t), "cycle": q}
        logger.log(
            Topics.ANGLE,
            {
                **base,
                "measured_deg": float(result.measured_deg[q]),
                "reference_deg": float(result.reference_deg[q]),
                "valid": True,
            },
            ns,
            q,
        )
        logger.log(
            Topics.TEMPERATURE,
            {
                **base,
                "observed_c": _at(d, "temp_obs_c", q),
                "reference_c": _at(d, "temp_ref_c", q),
                "true_c": float(result.temp_true_c[q]),
            },
            ns,
            q,
        )
        v = float(result.volts[q])
        logger.log(
            Topics.CONTROL,
            {
                **base,
                "u_eq": _at(d, "u_eq", q),
                "u_sw": _at(d, "u_sw", q),
                "s": _at(d, "s", q),
                "u": _at(d, "u", q),
                "volts": v,
                "duty": None,
                "controller": result.controller,
            },
            ns,
            q,
        )
    logger.close()
    return logger.path


def _at(d: dict[str, Any], key: str, q: int) -> float | None:
    return float(d[key][q]) if key in d else None


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "demo", help="simulated closed-loop run (lockstep): prints the error, writes MCAP + PNG"
    )
    p.add_argument("--controller", choices=("iismc", "pi"), default="iismc")
    p.add_argument("--reference", choices=("sine", "ramp"), default="sine")
    p.add_argument("--freq", type=float, default=0.05, help="reference frequency, Hz")
    p.add_argument("--periods", type=float, default=2.0)
    p.add_argument("--model", type=pathlib.Path, default=DEFAULT_MODEL)
    p.add_argument("--logs", type=pathlib.Path, default=pathlib.Path("logs"))
    p.add_argument("--json", type=pathlib.Path, default=None)
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from controller.plotlog import plot_run
    from sim.plant import Plant

    model = hrnn.load(args.model)
    ctrl = build_controller(ControllerConfig(kind=args.controller), model=model)
    ref = references.Reference(args.reference, args.freq)
    duration = args.periods * ref.period_s
    bar = tqdm(total=round(duration / 0.02), desc="simulating", unit="cycle", file=sys.stderr)

    def progress(done: int, total: int) -> None:
        bar.update(done - bar.n)

    result = run_lockstep(ctrl, Plant(seed=1), ref, duration, 0.02, progress)
    bar.close()
    t0 = (args.periods - 1.0) * ref.period_s if args.periods >= 2 else 0.0
    rms = result.rms_error_deg(t0, duration)
    rms_v = result.rms_volts(t0, duration)
    note = {
        "controller": args.controller,
        "reference": args.reference,
        "freq_hz": args.freq,
        "rms_error_deg": rms,
        "rms_volts": rms_v,
    }
    mcap_path = log_result(result, model, args.logs, 0.02, note)
    png = mcap_path.with_suffix(".png")
    plot_run(mcap_path, png)
    print(
        f"{args.controller} tracking a {args.freq} Hz {args.reference} (5°–25°): RMS error"
        f" {rms:.3f}° over the last period, RMS voltage {rms_v:.2f} V"
    )
    print(f"wrote {mcap_path}\nwrote {png}")
    if args.json is not None:
        args.json.write_text(json.dumps(note, indent=2))
    return 0
