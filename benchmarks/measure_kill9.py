#!/usr/bin/env python3
"""How much of the run log a `kill -9` loses: `smactl sim` + `smactl run` as two processes
(real pty, real socket), the daemon killed with SIGKILL a random 2–6 s after it started logging,
RUNS times; the next start recovers the file. Loss = the kill's wall time − the last readable
/timing message's log time.

    PYTHONPATH=. .venv/bin/python benchmarks/measure_kill9.py [--runs 20] [--flush-period 1.0]

Prints each run's loss and the min / median / max and how many runs lost more than 0.3 s.
A measurement, not a test (tests/test_daemon_e2e.py checks the bound of one flush period).
"""

from __future__ import annotations

import argparse
import pathlib
import random
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from scripts.measure_recovery import config, wait_line

from smactl.controller.runlog.mcaplog import Topics
from smactl.controller.runlog.mcapread import read_messages


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--flush-period", type=float, default=None,
                    help="log.flush_period_s (default: config/sim.yaml's)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    losses = []
    with tempfile.TemporaryDirectory(prefix="smactl-kill9-") as tmp:
        folder = pathlib.Path(tmp)
        path = config(folder, {}, {})
        if args.flush_period is not None:
            data = yaml.safe_load(path.read_text())
            data["log"]["flush_period_s"] = args.flush_period
            path.write_text(yaml.safe_dump(data, sort_keys=False))
        sim = subprocess.Popen([sys.executable, "-m", "smactl", "sim", "--config",
                                str(path)], cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)
        try:
            wait_line(sim, "ready", 30)
            for i in range(args.runs):
                before = set((folder / "logs").glob("*.mcap"))
                run = subprocess.Popen([sys.executable, "-m", "smactl", "run",
                                        "--config", str(path)], cwd=REPO,
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                end = time.monotonic() + 60
                new: list[pathlib.Path] = []
                while not new and time.monotonic() < end:
                    time.sleep(0.05)
                    new = sorted(set((folder / "logs").glob("*.mcap")) - before)
                time.sleep(2.0 + 4.0 * rng.random())
                run.send_signal(signal.SIGKILL)
                kill_ns = time.time_ns()
                run.wait(timeout=10)
                times = [t for _, t, _ in read_messages(new[0], [Topics.TIMING])]
                loss = (kill_ns - max(times)) / 1e9
                losses.append(loss)
                print(f"run {i + 1}: {len(times)} cycles readable, {loss:.2f} s lost", flush=True)
        finally:
            sim.send_signal(signal.SIGTERM)
            sim.wait(timeout=10)
    a = np.array(losses)
    print(f"{a.size} runs: lost {a.min():.2f}-{a.max():.2f} s (median {np.median(a):.2f}); "
          f"{int((a > 0.3).sum())} over 0.3 s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
