#!/usr/bin/env python3
"""Measure how the daemon survives a host stall: `smactl sim` and `smactl run` as two processes
(real pty, real socket), the daemon SIGSTOPped for STALL s, then SIGCONTed.

    .venv/bin/python benchmarks/measure_recovery.py --stall 0.3 [--stall 3] [--rearm auto]

From the daemon's MCAP log: the time from SIGCONT to the first armed cycle with non-zero duty,
the overshoot max(measured - reference) over the 10 s after the re-arm, the RMS error over
the 5 s after it, and the plant's true duty (the simulator's CSV) to check the MCU zeroed.
A measurement, not a test (timing on a shared machine): tests/test_recovery_e2e.py checks the
behaviour without timing bounds.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from smactl.controller.runlog.mcaplog import Topics
from smactl.controller.runlog.mcapread import read_messages


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def config(folder: pathlib.Path, reference: dict, safety: dict) -> pathlib.Path:
    cfg = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
    cfg["controller"]["hrnn_model"] = str(REPO / "config" / "hrnn-default.json")
    cfg["tracker"]["port"] = free_port()
    cfg["mcu"]["port"] = str(folder / "mcu")
    cfg["log"]["folder"] = str(folder / "logs")
    cfg["sim"]["plant"] = str(REPO / "config" / "plant.yaml")
    cfg["reference"].update(reference)
    cfg["safety"].update(safety)
    path = folder / "measure.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def wait_line(p: subprocess.Popen, prefix: str, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    assert p.stdout is not None
    while time.monotonic() < end:
        line = p.stdout.readline()
        if line.startswith(prefix):
            return
        if not line and p.poll() is not None:
            break
    raise RuntimeError(f"no {prefix!r} from the simulator")


def measure(stall_s: float, at_s: float, total_s: float, rearm: str,
            reference: dict, sim_args: list[str] | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="smactl-measure-") as tmp:
        folder = pathlib.Path(tmp)
        path = config(folder, reference, {"rearm": rearm})
        sim = subprocess.Popen([sys.executable, "-m", "smactl", "sim", "--config",
                                str(path), "--csv", str(folder / "truth.csv"),
                                "--csv-period", "0.005", *(sim_args or [])], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            wait_line(sim, "ready", 30)
            run = subprocess.Popen([sys.executable, "-m", "smactl", "run", "--config",
                                    str(path), "--duration", str(total_s)], cwd=REPO,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            # wait until the daemon logs (its log file exists), then at_s more
            end = time.monotonic() + 30
            while not list((folder / "logs").glob("*.mcap")) and time.monotonic() < end:
                time.sleep(0.05)
            time.sleep(at_s)
            t_stop_ns, t_stop_mono = time.time_ns(), time.monotonic()
            if stall_s > 0:
                run.send_signal(signal.SIGSTOP)
                time.sleep(stall_s)
                run.send_signal(signal.SIGCONT)
            t_cont_ns = time.time_ns()
            if rearm == "manual":
                time.sleep(1.0)
                run.send_signal(signal.SIGUSR1)
            run.communicate(timeout=total_s + 60)
        finally:
            sim.send_signal(signal.SIGTERM)
            sim.wait(timeout=10)
        log = next((folder / "logs").glob("*.mcap"))
        keep = os.environ.get("SMACTL_MEASURE_KEEP")
        if keep:  # keep the log for a closer look
            shutil.copy(log, keep)
        return analyse(log, folder / "truth.csv", t_stop_ns, t_cont_ns, t_stop_mono, stall_s,
                       run.returncode)


def _err(m: dict) -> float:
    """measured − reference of an /angle message (NaN where the sample was invalid)."""
    if m.get("measured_deg") is None or m.get("reference_deg") is None:
        return float("nan")
    return float(m["measured_deg"]) - float(m["reference_deg"])


def analyse(log: pathlib.Path, truth_csv: pathlib.Path, t_stop_ns: int, t_cont_ns: int,
            t_stop_mono: float, stall_s: float, code: int) -> dict:
    ctrl: list[tuple[int, dict]] = []
    angle: dict[int, dict] = {}
    events = []
    for topic, t_ns, m in read_messages(log, [Topics.CONTROL, Topics.ANGLE, Topics.EVENTS]):
        if topic == Topics.CONTROL:
            ctrl.append((t_ns, m))
        elif topic == Topics.ANGLE:
            angle[m["cycle"]] = m
        else:
            events.append(m)
    after = [(t, m) for t, m in ctrl if t >= t_cont_ns]
    first_fault = next((t for t, m in ctrl if t >= t_stop_ns and m["safety"] != "armed"), None)
    resumed = next(((t, m) for t, m in after
                    if m["safety"] == "armed" and m["duty"] > 0
                    and (first_fault is None or t > first_fault)), None)
    errors = [e for e in events if e.get("level") == "error"]
    rearms = [e for e in events if e["cause"] == "rearm"]
    cyc_t = {m["cycle"]: t for t, m in ctrl}
    faults = []
    for e in errors:  # each fault episode: its first error, the re-arm after it
        if faults and faults[-1][1] is None:
            continue
        if faults and e["cycle"] <= (faults[-1][1] or -1):
            continue
        back = next((r["cycle"] for r in rearms if r["cycle"] > e["cycle"]), None)
        faults.append((e["cycle"], back, e["cause"]))
    episodes = []
    for c_fault, c_back, cause in faults:
        ep: dict = {"cause": cause, "fault_cycle": c_fault}
        if c_back is not None and c_back in cyc_t and c_fault in cyc_t:
            ep["fault_to_rearm_s"] = (cyc_t[c_back] - cyc_t[c_fault]) / 1e9
            cs = sorted(c for c in angle if c_back <= c < c_back + 500)
            e_ = np.array([_err(angle[c]) for c in cs])
            ep["overshoot_10s_deg"] = round(float(np.nanmax(e_)), 2)
            ep["rms_5s_deg"] = round(float(np.sqrt(np.nanmean(e_[:250] ** 2))), 2)
            ep["rms_5_10s_deg"] = round(float(np.sqrt(np.nanmean(e_[250:] ** 2))), 2)
        episodes.append(ep)
    out: dict = {"stall_s": stall_s, "exit_code": code, "episodes": episodes,
                 "faulted": first_fault is not None,
                 "causes": sorted({e["cause"] for e in events if e.get("level") == "error"})}
    if resumed is None:
        out["resumed"] = False
        return out
    t_res, m_res = resumed
    c0 = m_res["cycle"]
    cycles = sorted(c for c in angle if c >= c0)
    t0 = angle[c0]["t_s"]
    err = np.array([_err(angle[c]) for c in cycles])
    t = np.array([angle[c]["t_s"] - t0 for c in cycles])
    w10, w5 = t < 10.0, t < 5.0
    out.update(resumed=True, sigcont_to_control_s=(t_res - t_cont_ns) / 1e9,
               overshoot_deg=float(np.nanmax(err[w10])),
               rms_5s_deg=float(np.sqrt(np.nanmean(err[w5] ** 2))),
               rms_5_10s_deg=float(np.sqrt(np.nanmean(err[(t >= 5) & w10] ** 2))))
    # the plant's applied duty (the simulator's CSV: t_s, mono_s, duty, ...) after SIGSTOP
    with truth_csv.open() as f:
        rows = [r for r in csv.reader(f)][1:]
    data = np.array([[float(x) for x in r] for r in rows if len(r) == 6])
    mono, duty = data[:, 1], data[:, 2]
    after_stop = mono >= t_stop_mono
    if np.any(after_stop & (duty == 0.0)):
        out["stop_to_zero_duty_s"] = float(mono[after_stop & (duty == 0.0)][0] - t_stop_mono)
        out["duty_at_sigstop"] = float(duty[after_stop][0])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stall", type=float, action="append", default=None)
    ap.add_argument("--at", type=float, default=8.0, help="s after the daemon starts logging")
    ap.add_argument("--total", type=float, default=25.0)
    ap.add_argument("--rearm", choices=("auto", "manual"), default="auto")
    ap.add_argument("--constant", type=float, default=None, help="constant reference (deg)")
    ap.add_argument("--sim-args", default="", help="extra `smactl sim` arguments, e.g. "
                    "'--dropout 6:7 --unplug 11:12' (with --stall 0: no stall)")
    args = ap.parse_args()
    ref = {"kind": "sine"} if args.constant is None else {
        "kind": "constant", "low_deg": args.constant, "high_deg": args.constant}
    for stall in args.stall or [0.3]:
        print(json.dumps(measure(stall, args.at, args.total, args.rearm, ref,
                                 args.sim_args.split())), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
