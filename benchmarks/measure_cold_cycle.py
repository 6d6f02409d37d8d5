#!/usr/bin/env python3
"""The one cycle's cost hot and cold: lockstep (IISMC, 0.1 Hz sine, 20 s) with the cycle timed
(wall and ``time.thread_time``), once back to back and once after a 17 ms sleep before each
cycle, as the 50 Hz daemon sleeps between cycles.

    .venv/bin/python benchmarks/measure_cold_cycle.py

Why: `smactl bench loop` measures the daemon's per-cycle CPU at p50 ~1.3 ms, far above the
cycle's cost in a hot loop. This separates the cycle's own work from the cost of running it on
cold caches (and a CPU that clocked down) after each sleep.
"""

from __future__ import annotations

import pathlib
import sys
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import smactl.controller.runtime.lockstep as lockstep
from smactl.controller.config.controller_config import (
    DEFAULT_MODEL,
    ControllerConfig,
    build_controller,
)
from smactl.controller.core import hrnn, references
from smactl.controller.runtime import cycle as cy
from smactl.controller.workflows.simrun import SimOptions, run_sim


def main() -> int:
    model = hrnn.load(DEFAULT_MODEL)
    ref = references.Reference("sine", 0.1)
    orig = cy.cycle
    for sleep_s in (0.0, 0.017):
        wall: list[float] = []
        cpu: list[float] = []

        def timed(*a: object, _sleep: float = sleep_s, _w: list[float] = wall,
                  _c: list[float] = cpu, **k: object) -> object:
            if _sleep:
                time.sleep(_sleep)
            t0, c0 = time.perf_counter(), time.thread_time()
            r = orig(*a, **k)  # type: ignore[arg-type]
            _w.append(time.perf_counter() - t0)
            _c.append(time.thread_time() - c0)
            return r

        lockstep.cy.cycle = timed  # type: ignore[assignment]
        try:
            run_sim(build_controller(ControllerConfig(), model=model), ref, 20.0, SimOptions())
        finally:
            lockstep.cy.cycle = orig
        w, c = np.array(wall[50:]) * 1e3, np.array(cpu[50:]) * 1e3
        print(f"sleep {sleep_s * 1e3:4.0f} ms before each cycle: wall p50 "
              f"{np.percentile(w, 50):.3f} p99 {np.percentile(w, 99):.3f} ms; CPU p50 "
              f"{np.percentile(c, 50):.3f} p99 {np.percentile(c, 99):.3f} ms", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
