"""``smactl demo``: a simulated closed-loop IISMC run in lockstep, logged to MCAP and plotted.

The quickest look at the whole control core: the shipped HRNN model, the IISMC with the paper's
gains and the HEM plant on a simulated clock (no wall-clock waiting), through the daemon's own
cycle with the simulated tracker and MCU of config/sim.yaml (``controller.workflows.simrun``), every
cycle logged to an MCAP file by the daemon's writer, then ``smactl plot``'s Figure-12-style PNG.
``--controller pair-iismc`` (or ``pair-pi``) runs the antagonistic pair instead: the bench,
models and settings of config/sim-pair.yaml, the reference over −20…+20°.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
from typing import Any

from smactl.controller.cli import argtypes
from smactl.controller.cli.jsonout import JSON_HELP, write_json
from smactl.controller.config import shipped
from smactl.controller.config.controller_config import (
    DEFAULT_MODEL,
    ControllerConfig,
    build_controller,
)
from smactl.controller.core import hrnn, references, registry

PAIR_CONFIG = "sim-pair.yaml"  # the pair's simulated bench (--controller pair-iismc | pair-pi)
PAIR_RANGE_DEG = (-20.0, 20.0)


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "demo", help="simulated closed-loop run (lockstep): prints the error, writes MCAP + PNG"
    )
    p.add_argument("--controller", choices=registry.configurable_kinds(), default="iismc",
                   help="controller to run")
    p.add_argument("--reference", choices=("sine", "ramp"), default="sine",
                   help="reference shape, 5°–25°")
    p.add_argument("--freq", type=argtypes.positive, default=0.05, help="reference frequency, Hz")
    p.add_argument("--periods", type=argtypes.positive, default=2.0,
                   help="run length in reference periods (the RMS is over the last one; "
                        "under 2, over the whole run)")
    p.add_argument("--model", type=pathlib.Path, default=DEFAULT_MODEL, help="HRNN model file")
    p.add_argument("--logs", type=pathlib.Path, default=pathlib.Path("logs"),
                   help="folder for the MCAP log and its PNG")
    p.add_argument("--json", type=pathlib.Path, default=None, help=JSON_HELP)
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    from smactl.controller.runlog.plot import plot_run
    from smactl.controller.runtime.progress import Progress
    from smactl.controller.workflows.simrun import run_sim

    pair = registry.entry(args.controller).channels == 2
    if pair:  # a tendon pair: config/sim-pair.yaml's bench, models and settings, ±20°
        from smactl.controller.workflows.simrun import SimOptions, load_sim_config

        loaded = load_sim_config(shipped.data_file(PAIR_CONFIG))
        cfg = dataclasses.replace(loaded.config.controller, kind=args.controller)
        ctrl = build_controller(cfg, loaded.path.parent)
        model = getattr(ctrl, "model_a", None)
        opts = SimOptions(config=loaded.path)
        ref = references.Reference(args.reference, args.freq, *PAIR_RANGE_DEG)
    else:
        model = hrnn.load(args.model)
        cfg = ControllerConfig(kind=args.controller)
        ctrl = build_controller(cfg, model=model)
        opts = None
        ref = references.Reference(args.reference, args.freq)
    duration = args.periods * ref.period_s
    bar = Progress(round(duration / 0.02), "simulating", "cycle")

    def progress(done: int, total: int) -> None:
        bar.set(done)

    note: dict[str, Any] = {"controller": args.controller, "reference": args.reference,
                            "freq_hz": args.freq}
    result, mcap_path = run_sim(
        ctrl, ref, duration, opts, progress=progress, log_folder=args.logs,
        name_prefix="smactl-demo",
        controller_section=dataclasses.asdict(cfg), model=model, metadata=note)
    assert mcap_path is not None
    bar.close()
    t0 = (args.periods - 1.0) * ref.period_s if args.periods >= 2 else 0.0
    rms = result.rms_error_deg(t0, duration)
    rms_v = result.rms_volts(t0, duration)
    note.update(rms_error_deg=rms, rms_volts=rms_v, log=str(mcap_path))
    png = mcap_path.with_suffix(".png")
    plot_run(mcap_path, png)
    print(
        f"{args.controller} tracking a {args.freq} Hz {args.reference} "
        f"({'−20…+20' if pair else '5–25'}°): RMS error"
        f" {rms:.3f}° over {'the last period' if t0 > 0 else 'the whole run'},"
        f" RMS voltage {rms_v:.2f} V"
    )
    print(f"wrote {mcap_path}\nwrote {png}")
    if args.json is not None:
        write_json(args.json, note)
    return 0
