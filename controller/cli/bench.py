"""``smactl bench loop``: does this PC keep the 50 Hz loop's timing? (``runtime/bench_loop.py``)

The one benchmark that is a lab's job: the daemon against the simulated bench, timed from its
own log (lateness, overruns, per-cycle CPU, memory). The project's other benchmarks and studies
(the control core's speed, the serial link, the live view's cost, the IISMC options, the lag
study) are scripts in the repository's ``benchmarks/`` folder, not installed commands.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from typing import Any

from smactl.controller.cli import argtypes
from smactl.controller.cli.jsonout import JSON_HELP, write_json


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "bench", help="check this PC: the 50 Hz daemon loop against the simulated bench"
    )
    p.add_argument("what", choices=("loop",),
                   help="loop: the daemon's cycle timing beside the simulated bench")
    p.add_argument("--minutes", type=argtypes.positive, default=10.0,
                   help="minutes of daemon run")
    p.add_argument("--config", type=pathlib.Path, default=None,
                   help="daemon config (default: the shipped config/sim.yaml)")
    p.add_argument("--fifo-priority", type=argtypes.positive_int, default=None,
                   metavar="PRIO", dest="fifo_priority",
                   help="run the daemon under SCHED_FIFO at PRIO (1-99), as the unit's "
                        "CPUSchedulingPolicy=fifo does; needs root or CAP_SYS_NICE")
    p.add_argument("--json", type=pathlib.Path, default=None, help=JSON_HELP)
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    from smactl.controller.runtime.bench_loop import DEFAULT_CONFIG, bench_loop, format_loop

    try:
        result = bench_loop(args.minutes, args.config or DEFAULT_CONFIG,
                            fifo_priority=args.fifo_priority)
    except (RuntimeError, ValueError, OSError) as exc:
        print(f"smactl bench loop: {exc}", file=sys.stderr)
        return 1
    print(format_loop(result))
    if args.json is not None:
        write_json(args.json, result)
        if str(args.json) != "-":
            print(f"wrote {args.json}", file=sys.stderr)
    return 0
