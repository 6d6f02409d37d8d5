"""What the live Foxglove view costs the 50 Hz loop (a benchmark, not a command).

    python benchmarks/bench_live.py [--minutes 1] [--rounds 2] [--config config/sim.yaml]
                                    [--json PATH]
    python benchmarks/bench_live.py --processes [--minutes 2] [--rounds 2]

Three cases, ``rounds`` times in turn (off, on, client, off, ...: a shared machine's load
drifts, so the cases interleave): ``off`` (no live server), ``on`` (the server runs, no
client), ``client`` (a real WebSocket client,
``python -m smactl.controller.runtime.live_client``, in its own process, subscribed to every
channel).

Default (in-process, paced): the daemon's cycle in real time at the config's rate against the
in-process simulated devices (``controller.runtime.lockstep`` with the monotonic clock): tracker
sample, the one cycle, the MCU write, ``write_cycle`` to a real MCAP log and the live hand-off.
Per cycle it takes the *loop thread's* CPU time (``time.thread_time``: CPU, so another
process's preemption on a loaded machine does not count, as it does in wall-clock figures)
for the whole cycle (including the in-process plant, the same in every case) and for the log
section (write_cycle + hand-off), the log section's wall time (where waiting for the GIL would
show), and the process's CPU per cycle (all threads: the live worker's encoding and the SDK's
sending are there); and the CPU of the hand-off call alone (``publish_cycle``). Target: a
subscribed client adds ≤ 0.1 ms to the loop's per-cycle CPU p99; no client adds nothing
measurable.

``--processes``: ``smactl bench loop`` (``smactl sim`` + ``smactl run``, the figures from the
daemon's own log, wall clock) in the three cases; on a loaded machine its p99 is dominated by
preemption, so it shows overruns and lateness with the view on, not a 0.1 ms effect.

Measured, never asserted; the load average is reported.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

from smactl.controller.runlog.reader import read_cycles
from smactl.controller.runlog.schema import Topics
from smactl.controller.runtime.bench_loop import DEFAULT_CONFIG, REPO, _pcts, bench_loop

CASES = ("off", "on", "client")
TARGET_ADDED_P99_MS = 0.1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cycle_figures(log: pathlib.Path, first_cycle: int = 0) -> dict[str, Any]:
    """Per-cycle CPU (as ``bench loop``), log section and lateness from ``first_cycle`` on."""
    rows = read_cycles(log, [Topics.TIMING, Topics.MCU])
    timing, mcu = rows[Topics.TIMING], rows[Topics.MCU]
    cycles = [c for c in sorted(timing) if c >= first_cycle and c + 1 in timing]

    def f(row: dict[str, Any], key: str) -> float:
        v = row.get(key)
        return math.nan if v is None else float(v)

    read = np.array([f(timing[c], "read_ms") for c in cycles])
    ctrl = np.array([f(timing[c], "control_ms") for c in cycles])
    write = np.array([f(timing[c], "write_ms") for c in cycles])
    log_next = np.array([f(timing[c + 1], "log_ms") for c in cycles])
    rtt = np.array([f(mcu.get(c, {}), "rtt_ms") for c in cycles])
    write_cpu = np.maximum(write - np.where(np.isfinite(rtt), rtt, 0.0), 0.0)
    return {"cycles": len(cycles), "cpu_ms": _pcts(read + ctrl + write_cpu + log_next),
            "log_ms": _pcts(log_next),
            "lateness_ms": _pcts(np.array([f(timing[c], "lateness_ms") for c in cycles]))}


def one_run(case: str, minutes: float, config: pathlib.Path) -> dict[str, Any]:
    port = _free_port()
    overrides = {"live": {"enabled": case != "off", "port": port}}
    client = None
    if case == "client":
        from smactl.controller.runtime.live_client import FoxgloveClient

        client = FoxgloveClient(f"ws://127.0.0.1:{port}", connect_timeout_s=120.0, keep=False)
        client.start()
    try:
        r = bench_loop(minutes, config, progress=False, overrides=overrides)
    finally:
        if client is not None:
            client.close()
    log = pathlib.Path(r["log"])
    first = 0
    if client is not None:
        if client.first_cycle is None:
            raise RuntimeError(f"the client received nothing ({client.error!r})")
        first = client.first_cycle
    out = {"case": case, **cycle_figures(log, first),
           "overruns": r["overruns"], "daemon_cpu_ms_per_cycle": r["daemon_cpu_ms_per_cycle"],
           "loadavg_start": r["loadavg_start"], "loadavg_end": r["loadavg_end"],
           "log": str(log)}
    stderr = (log.parent.parent / "daemon.stderr").read_text(errors="replace")
    m = re.search(r"live_published_cycles=(\d+), live_dropped_cycles=(\d+), "
                  r"live_messages_sent=(\d+)", stderr)
    if m:
        out.update(published_cycles=int(m[1]), dropped_cycles=int(m[2]),
                   messages_sent=int(m[3]))
    if client is not None:
        out["client_messages"] = dict(client.counts)
        out["client_first_cycle"] = first
    return out


class _ClientProcess:
    """``python -m smactl.controller.runtime.live_client URL`` in its own process (its decoding must
    not compete with the measured loop for this process's GIL)."""

    def __init__(self, port: int) -> None:
        self.p = subprocess.Popen(
            [sys.executable, "-m", "smactl.controller.runtime.live_client", f"ws://127.0.0.1:{port}"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def stop(self) -> dict[str, Any]:
        self.p.send_signal(signal.SIGINT)
        try:
            out, err = self.p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.p.kill()
            out, err = self.p.communicate()
        try:
            return dict(json.loads(out.strip().splitlines()[-1]))
        except (ValueError, IndexError):
            raise RuntimeError(f"the live client failed: {err[-2000:]}") from None


def paced_run(case: str, minutes: float, config: pathlib.Path) -> dict[str, Any]:
    """One in-process paced run (module docstring)."""
    from smactl.controller.config.controller_config import build_controller
    from smactl.controller.runlog.mcaplog import RunLogger
    from smactl.controller.runtime.clock import MonotonicClock
    from smactl.controller.runtime.cyclelog import mcu_record, write_cycle
    from smactl.controller.runtime.live import LivePublisher
    from smactl.controller.runtime.lockstep import run_lockstep
    from smactl.controller.workflows.simrun import (
        SimOptions,
        cycle_config,
        devices,
        load_sim_config,
    )

    loaded = load_sim_config(config)
    clock = MonotonicClock()
    devs = devices(loaded, SimOptions(), clock)  # type: ignore[arg-type]
    ctrl = build_controller(loaded.config.controller, loaded.folder)
    cfg = cycle_config(loaded, ctrl, loaded.reference())
    period = 1.0 / loaded.config.loop.rate_hz
    live = client = None
    if case != "off":
        live = LivePublisher("127.0.0.1", 0, convention=cfg.convention, name="bench live")
    if case == "client":
        assert live is not None
        client = _ClientProcess(live.port)
        deadline = time.monotonic() + 60
        while not live.subscribed:
            if time.monotonic() > deadline or client.p.poll() is not None:
                raise RuntimeError("the live client did not subscribe within 60 s")
            time.sleep(0.05)
        time.sleep(1.0)  # every channel's subscription, not just the first
    cycle_cpu: list[int] = []
    log_cpu: list[int] = []
    log_wall: list[int] = []
    handoff: list[int] = []  # the publish_cycle call alone (off: the empty branch)
    last = [time.thread_time_ns()]
    with tempfile.TemporaryDirectory(prefix="smactl-bench-live-") as tmp:
        logger = RunLogger(pathlib.Path(tmp), "bench-live", clock)

        def on_cycle(rec: Any, status: Any, _temp_c: float) -> None:
            c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
            ns = clock.wall_time_ns()
            mcu = mcu_record(status, devs.mcu.state.value, 0, rec.cycle, rec.t_s)
            write_cycle(logger, rec, mcu, wall_ns=ns)
            h0 = time.thread_time_ns()
            if live is not None:
                live.publish_cycle(rec, mcu, None, wall_ns=ns)
            handoff.append(time.thread_time_ns() - h0)
            logger.maybe_flush(clock.now())
            c1 = time.thread_time_ns()
            log_wall.append(time.perf_counter_ns() - w0)
            log_cpu.append(c1 - c0)
            cycle_cpu.append(c1 - last[0])  # since the end of the previous cycle's log
            last[0] = c1

        load0 = os.getloadavg()
        p0 = time.process_time()
        t0 = time.monotonic()
        run_lockstep(cfg, devs, 60.0 * minutes, period, on_cycle=on_cycle)
        elapsed = time.monotonic() - t0
        p1 = time.process_time()
        load1 = os.getloadavg()
        logger.close()
    out: dict[str, Any] = {"case": case, "cycles": len(cycle_cpu), "elapsed_s": elapsed}
    for name, v in (("cycle_cpu_ms", cycle_cpu[1:]), ("log_cpu_ms", log_cpu),
                    ("log_wall_ms", log_wall), ("handoff_cpu_ms", handoff)):
        out[name] = _pcts(np.asarray(v, dtype=float) / 1e6)
    out["process_cpu_ms_per_cycle"] = 1e3 * (p1 - p0) / max(len(cycle_cpu), 1)
    out["loadavg_start"], out["loadavg_end"] = list(load0), list(load1)
    if live is not None:
        live.close()
        out.update(live.stats())
    if client is not None:
        out["client_messages"] = client.stop()
    return out


def bench_live(minutes: float = 1.0, rounds: int = 2, config: pathlib.Path = DEFAULT_CONFIG,
               processes: bool = False) -> dict[str, Any]:
    runs = []
    for k in range(rounds):
        for case in CASES:
            print(f"bench live: round {k + 1} of {rounds}, {case} ({minutes:g} min)",
                  file=sys.stderr, flush=True)
            runs.append(one_run(case, minutes, config) if processes
                        else paced_run(case, minutes, config))
    return {"mode": "processes" if processes else "in-process", "minutes": minutes,
            "rounds": rounds, "config": str(config), "runs": runs, "cpus": os.cpu_count(),
            "target_added_p99_ms": TARGET_ADDED_P99_MS}


def format_paced(r: dict[str, Any]) -> str:
    lines = [f"bench live (in-process, paced): {r['rounds']} round(s) of {r['minutes']:g} min "
             f"per case, {r['cpus']} CPUs; loop-thread CPU per cycle (ms)"]
    for run in r["runs"]:
        c, lc, lw = run["cycle_cpu_ms"], run["log_cpu_ms"], run["log_wall_ms"]
        extra = ""
        if "live_dropped_cycles" in run:
            extra = (f"; published {run['live_published_cycles']}, dropped "
                     f"{run['live_dropped_cycles']}, sent {run['live_messages_sent']}")
        if "client_messages" in run:
            extra += f", client got {sum(run['client_messages'].values())}"
        lines.append(
            f"  {run['case']:<6} {run['cycles']:5d} cycles  cycle CPU p50 {c['p50']:.3f} p99 "
            f"{c['p99']:.3f}  log+hand-off CPU p50 {lc['p50']:.3f} p99 {lc['p99']:.3f}  "
            f"hand-off alone p50 {run['handoff_cpu_ms']['p50'] * 1e3:.1f} p99 "
            f"{run['handoff_cpu_ms']['p99'] * 1e3:.1f} µs  wall "
            f"p99 {lw['p99']:.3f}  process CPU {run['process_cpu_ms_per_cycle']:.3f}/cycle  "
            f"load {run['loadavg_start'][0]:.2f}→{run['loadavg_end'][0]:.2f}{extra}")
    base = {k: np.mean([x[k]["p99"] for x in r["runs"] if x["case"] == "off"])
            for k in ("cycle_cpu_ms", "log_cpu_ms", "log_wall_ms")}
    for case in CASES:
        sel = [x for x in r["runs"] if x["case"] == case]
        d = {k: np.mean([x[k]["p99"] for x in sel]) - base[k] for k in base}
        proc = np.mean([x["process_cpu_ms_per_cycle"] for x in sel])
        lines.append(f"  {case:<6} mean p99 minus off: cycle CPU {d['cycle_cpu_ms']:+.3f}, "
                     f"log+hand-off CPU {d['log_cpu_ms']:+.3f}, its wall "
                     f"{d['log_wall_ms']:+.3f} ms; process CPU {proc:.3f} ms/cycle")
    return "\n".join(lines)


def format_live(r: dict[str, Any]) -> str:
    if r.get("mode") == "in-process":
        return format_paced(r)
    lines = [f"bench live: {r['rounds']} round(s) of {r['minutes']:g} min per case, "
             f"{r['cpus']} CPUs (ms; client case from the first cycle the client received)"]
    for run in r["runs"]:
        c, lg, la = run["cpu_ms"], run["log_ms"], run["lateness_ms"]
        extra = ""
        if "dropped_cycles" in run:
            extra = (f"; published {run['published_cycles']}, dropped {run['dropped_cycles']}, "
                     f"{run['messages_sent']} messages")
        lines.append(
            f"  {run['case']:<6} {run['cycles']:6d} cycles  CPU p50 {c['p50']:.3f} p99 "
            f"{c['p99']:.3f}  log p50 {lg['p50']:.3f} p99 {lg['p99']:.3f}  lateness p99 "
            f"{la['p99']:.3f}  overruns {run['overruns']}  process CPU "
            f"{run['daemon_cpu_ms_per_cycle']:.3f}/cycle  load {run['loadavg_start'][0]:.2f}→"
            f"{run['loadavg_end'][0]:.2f}{extra}")
    for case in CASES:
        p99 = [x["cpu_ms"]["p99"] for x in r["runs"] if x["case"] == case]
        proc = [x["daemon_cpu_ms_per_cycle"] for x in r["runs"] if x["case"] == case]
        lines.append(f"  {case:<6} mean over rounds: CPU p99 {np.mean(p99):.3f} ms, process "
                     f"CPU {np.mean(proc):.3f} ms/cycle")
    return "\n".join(lines)


def run_cli(minutes: float, rounds: int, config: pathlib.Path | None,
            json_path: pathlib.Path | None, processes: bool = False) -> int:
    try:
        result = bench_live(minutes, rounds, config or DEFAULT_CONFIG, processes)
    except (RuntimeError, ValueError, OSError) as exc:
        print(f"bench_live: {exc}", file=sys.stderr)
        return 1
    print(format_live(result))
    if json_path is not None:
        json_path.write_text(json.dumps(result, indent=2))
        print(f"wrote {json_path}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python benchmarks/bench_live.py",
                                description="what the live view costs the 50 Hz loop")
    p.add_argument("--minutes", type=float, default=1.0, help="minutes per case and round")
    p.add_argument("--rounds", type=int, default=2, help="rounds of the three cases")
    p.add_argument("--config", type=pathlib.Path, default=None,
                   help="daemon config (default config/sim.yaml)")
    p.add_argument("--processes", action="store_true",
                   help="smactl sim + smactl run processes (wall clock) instead of the "
                        "in-process paced loop")
    p.add_argument("--json", type=pathlib.Path, default=None)
    a = p.parse_args(argv)
    return run_cli(a.minutes, a.rounds, a.config, a.json, a.processes)


if __name__ == "__main__":
    sys.exit(main())
