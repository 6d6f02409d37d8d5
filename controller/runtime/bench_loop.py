"""``smactl bench loop``: the 50 Hz daemon against the simulated bench, timed from its own log.

    smactl bench loop [--minutes 10] [--config config/sim.yaml] [--json PATH]

Starts ``smactl sim`` and ``smactl run`` as two processes (as on the bench: a real pty, a real
loopback socket), on a private copy of the config (its own pty path, a free tracker port, a
temporary log folder; relative paths resolved against the original file). While the daemon runs,
``/proc/<pid>/status`` (VmRSS, VmHWM) and ``/proc/<pid>/stat`` (utime + stime) are sampled once a
second. Afterwards the figures come from the MCAP log alone:

- cycles (``/timing`` messages), overruns (the last ``/timing.overruns``), lateness p50/p99/max;
- per-cycle CPU: ``/timing.cpu_ms``, the loop thread's CPU time (``time.thread_time``) from
  wake-up to the end of the log hand-off, i.e. read + control + write + log without any wait
  (the MCU's reply, the GIL held by the tracker or writer thread, another process on the core).
  Cycle k's figure is in cycle k+1's message. This is the target's figure;
- beside it the wall-clock sections (read + control + write − MCU reply wait + log, where the
  log time of cycle k is the ``log_ms`` field of cycle k+1 and the wait is ``/mcu.rtt_ms``):
  the same work plus every wait inside it, so the difference says how much of the cycle's
  wall time is spent waiting for the GIL or a core. The process CPU time from ``/proc`` (all
  threads, per cycle, mean) bounds the whole daemon's cost;
- peak RSS (VmHWM, and the largest VmRSS sample) and the log size per hour.

Targets: lateness p99 ≤ 0.5 ms and no overruns over 10 minutes; per-cycle CPU p99 ≤ 1 ms (the
log's encoding, compression, flush and fsync run on the RunLogger's writer thread, so the loop's
``log_ms`` is only the hand-off); RSS ≤ 150 MB. Measured, never asserted (the machine is
shared): the load average is reported. Progress goes through ``controller.runtime.progress``;
the command (``controller.cli.bench``) prints.
"""

from __future__ import annotations

import math
import os
import pathlib
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from smactl.controller.config import shipped
from smactl.controller.runlog.mcapread import info
from smactl.controller.runlog.reader import read_cycles
from smactl.controller.runlog.schema import Topics
from smactl.controller.runtime.progress import Progress

REPO = shipped.source_root()  # None for an installed smactl (the children then run from anywhere)
DEFAULT_CONFIG = shipped.data_file("sim.yaml")
TARGETS = {"lateness_p99_ms": 0.5, "overruns": 0, "cpu_p99_ms": 1.0, "rss_mb": 150.0}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def private_config(config: pathlib.Path, folder: pathlib.Path,
                   overrides: dict[str, dict[str, Any]] | None = None) -> pathlib.Path:
    """A copy of ``config`` in ``folder`` with its own pty, tracker port and log folder (and
    ``overrides``: section → {key: value}, e.g. ``{"log": {"compression": "none"}}``)."""
    src = config.resolve()
    cfg = yaml.safe_load(src.read_text(encoding="utf-8")) or {}

    def absolute(section: str, key: str) -> None:
        value = (cfg.get(section) or {}).get(key)
        if isinstance(value, str) and value and not pathlib.Path(value).is_absolute():
            cfg[section][key] = str((src.parent / value).resolve())

    absolute("controller", "hrnn_model")
    absolute("reference", "csv")
    absolute("sim", "plant")
    cfg.setdefault("tracker", {})["port"] = _free_port()
    cfg.setdefault("mcu", {})["port"] = str(folder / "mcu")
    cfg.setdefault("log", {})["folder"] = str(folder / "logs")
    cfg.setdefault("reference", {})["duration_s"] = 0
    for section, values in (overrides or {}).items():
        cfg.setdefault(section, {}).update(values)
    out = folder / src.name
    out.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
    return out


@dataclass
class ProcSampler:
    """Samples a process's memory and CPU time from /proc once every ``period_s`` (a thread)."""

    pid: int
    period_s: float = 1.0
    rss_kb: list[int] = field(default_factory=list)
    hwm_kb: int = 0
    cpu_s: float = 0.0
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def sample(self) -> None:
        try:
            status = pathlib.Path(f"/proc/{self.pid}/status").read_text()
            stat = pathlib.Path(f"/proc/{self.pid}/stat").read_text()
        except OSError:
            return
        for line in status.splitlines():
            if line.startswith("VmRSS:"):
                self.rss_kb.append(int(line.split()[1]))
            elif line.startswith("VmHWM:"):
                self.hwm_kb = max(self.hwm_kb, int(line.split()[1]))
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) "
        ticks = os.sysconf("SC_CLK_TCK")
        self.cpu_s = (int(fields[11]) + int(fields[12])) / ticks  # utime, stime

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def start(self) -> None:
        self.sample()
        self._thread = threading.Thread(target=self._run, name="proc-sampler", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2 * self.period_s)


def _wait_ready(proc: subprocess.Popen[str], timeout_s: float) -> None:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if line.startswith("ready"):
                return
            if not line and proc.poll() is not None:
                break
    raise RuntimeError(f"`smactl sim` did not get ready within {timeout_s:g} s "
                       f"(exit code {proc.poll()})")


def _stop(proc: subprocess.Popen[str], timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _pcts(values: np.ndarray) -> dict[str, float]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}


def _col(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([math.nan if r.get(key) is None else float(r[key]) for r in rows])


def analyse_log(path: pathlib.Path) -> dict[str, Any]:
    """Cycle timing figures (ms) from a daemon log's /timing and /mcu channels."""
    rows = read_cycles(path, [Topics.TIMING, Topics.MCU])
    timing, mcu = rows[Topics.TIMING], rows[Topics.MCU]
    if len(timing) < 2:
        raise ValueError(f"{path}: fewer than two /timing messages")
    cycles = sorted(timing)
    rows = [timing[c] for c in cycles]
    read, ctrl, write = (_col(rows, k) for k in ("read_ms", "control_ms", "write_ms"))
    def of_next(key: str) -> np.ndarray:
        """A field the daemon knows only after the cycle: cycle k's value is in cycle k+1's
        message (the last cycle's is unknown)."""
        return np.array([_col([timing[c + 1]], key)[0] if c + 1 in timing else math.nan
                         for c in cycles])

    log_next = of_next("log_ms")
    rtt = np.array([math.nan if mcu.get(c, {}).get("rtt_ms") is None
                    else float(mcu[c]["rtt_ms"]) for c in cycles])
    wait = np.where(np.isfinite(rtt), rtt, 0.0)  # no reply: no round trip to subtract
    write_cpu = np.maximum(write - wait, 0.0)
    work = read + ctrl + write + log_next
    wall_cpu = read + ctrl + write_cpu + log_next
    thread_cpu = of_next("cpu_ms")  # the loop thread's own CPU time (time.thread_time)
    lateness = _col(rows, "lateness_ms")
    duration_s = float(rows[-1]["t_s"] - rows[0]["t_s"]) if rows[-1].get("t_s") is not None \
        else len(rows) / 50.0
    return {
        "cycles": len(rows),
        "duration_s": duration_s,
        "overruns": int(rows[-1].get("overruns") or 0),
        "lateness_ms": _pcts(lateness),
        "work_incl_mcu_wait_ms": _pcts(work),
        "cpu_ms": _pcts(thread_cpu),
        "wall_sections_excl_mcu_wait_ms": _pcts(wall_cpu),
        "read_ms": _pcts(read),
        "control_ms": _pcts(ctrl),
        "write_ms": _pcts(write),
        "write_excl_mcu_wait_ms": _pcts(write_cpu),
        "mcu_rtt_ms": _pcts(rtt),
        "log_ms": _pcts(log_next),
        "mcu_replies_missing": int(np.count_nonzero(~np.isfinite(rtt))),
    }


def _fifo(priority: int) -> Any:
    """A preexec_fn putting the child under SCHED_FIFO (the unit's CPUSchedulingPolicy=fifo)."""
    def set_policy() -> None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    return set_policy


def bench_loop(
    minutes: float = 10.0,
    config: pathlib.Path = DEFAULT_CONFIG,
    *,
    keep_folder: pathlib.Path | None = None,
    progress: bool = True,
    overrides: dict[str, dict[str, Any]] | None = None,
    fifo_priority: int | None = None,
) -> dict[str, Any]:
    """Run sim + daemon for ``minutes`` and return the figures (see the module docstring).

    With ``fifo_priority`` the daemon runs under SCHED_FIFO at that priority, as the unit's
    ``CPUSchedulingPolicy=fifo`` starts it (needs CAP_SYS_NICE, e.g. root); the simulator
    stays a normal process.

    The run's files (config copy, log, daemon stderr) stay in a new folder under
    ``keep_folder`` (default: the system's temporary folder)."""
    folder = pathlib.Path(tempfile.mkdtemp(prefix="smactl-bench-loop-", dir=keep_folder))
    cfg = private_config(pathlib.Path(config), folder, overrides)
    load_start = os.getloadavg()
    sim = subprocess.Popen([sys.executable, "-m", "smactl", "sim", "--config", str(cfg)],
                           cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    daemon_err = folder / "daemon.stderr"
    try:
        _wait_ready(sim, 30.0)
        sim_sampler = ProcSampler(sim.pid)
        sim_sampler.start()
        with daemon_err.open("w") as err:
            daemon = subprocess.Popen(
                [sys.executable, "-m", "smactl", "run", "--config", str(cfg),
                 "--duration", f"{60.0 * minutes:g}"],
                cwd=REPO, stdout=subprocess.DEVNULL, stderr=err, text=True,
                preexec_fn=None if fifo_priority is None else _fifo(fifo_priority))
            sampler = ProcSampler(daemon.pid)
            sampler.start()
            t0 = time.monotonic()
            cpu_at_start: float | None = None  # CPU time when the loop started (after imports)
            bar = Progress(round(60.0 * minutes), "bench loop", "s", enabled=progress)
            try:
                while daemon.poll() is None:
                    time.sleep(1.0)
                    if cpu_at_start is None and "running " in daemon_err.read_text():
                        sampler.sample()
                        cpu_at_start = sampler.cpu_s
                    bar.set(round(time.monotonic() - t0))
            finally:
                bar.close()
                _stop(daemon, 15.0)
                sampler.stop()
        sim_sampler.stop()
    finally:
        _stop(sim)
    load_end = os.getloadavg()
    if daemon.returncode != 0:
        raise RuntimeError(f"the daemon exited with {daemon.returncode}: "
                           f"{daemon_err.read_text()[-2000:]}")
    logs = sorted((folder / "logs").glob("*.mcap"))
    if len(logs) != 1:
        raise RuntimeError(f"expected one log in {folder / 'logs'}, found {logs}")
    log = logs[0]
    out = analyse_log(log)
    size = info(log)["size_bytes"]
    hours = max(out["duration_s"], 1e-9) / 3600.0
    out.update({
        "minutes": minutes,
        "scheduling": "other" if fifo_priority is None else f"fifo {fifo_priority}",
        "config": str(config),
        "overrides": overrides or {},
        "log": str(log),
        "log_bytes": size,
        "log_mb_per_hour": size / 1e6 / hours,
        "rss_peak_mb": sampler.hwm_kb / 1024.0,
        "rss_max_sampled_mb": max(sampler.rss_kb, default=0) / 1024.0,
        "rss_last_mb": (sampler.rss_kb[-1] / 1024.0) if sampler.rss_kb else math.nan,
        "daemon_cpu_s": sampler.cpu_s,
        "daemon_cpu_loop_s": sampler.cpu_s - (cpu_at_start or 0.0),
        "daemon_cpu_ms_per_cycle": 1e3 * (sampler.cpu_s - (cpu_at_start or 0.0))
        / max(out["cycles"], 1),
        "sim_cpu_s": sim_sampler.cpu_s,
        "loadavg_start": list(load_start),
        "loadavg_end": list(load_end),
        "cpus": os.cpu_count(),
        "targets": TARGETS,
    })
    return out


def format_loop(r: dict[str, Any]) -> str:
    def p(name: str, key: str) -> str:
        v = r[key]
        return f"  {name:<28} p50 {v['p50']:7.3f}  p99 {v['p99']:7.3f}  max {v['max']:7.3f} ms"

    ok = {
        "lateness": r["lateness_ms"]["p99"] <= TARGETS["lateness_p99_ms"],
        "overruns": r["overruns"] <= TARGETS["overruns"],
        "cpu": r["cpu_ms"]["p99"] <= TARGETS["cpu_p99_ms"],
        "rss": r["rss_peak_mb"] <= TARGETS["rss_mb"],
    }

    def mark(k: str) -> str:
        return "met" if ok[k] else "MISSED"

    la0, la1 = r["loadavg_start"], r["loadavg_end"]
    return "\n".join([
        f"bench loop: {r['minutes']:g} min, scheduling {r.get('scheduling', 'other')}, "
        f"{r['cycles']} cycles, {r['overruns']} overruns "
        f"(target 0: {mark('overruns')}); {r['mcu_replies_missing']} MCU replies missing",
        p("lateness", "lateness_ms")
        + f"   (target p99 ≤ {TARGETS['lateness_p99_ms']:g} ms: {mark('lateness')})",
        p("CPU, loop thread (thread_time)", "cpu_ms")
        + f"   (target p99 ≤ {TARGETS['cpu_p99_ms']:g} ms: {mark('cpu')})",
        p("wall, sections − MCU wait", "wall_sections_excl_mcu_wait_ms")
        + "   (incl. GIL waits and preemption)",
        p("  read", "read_ms"),
        p("  control", "control_ms"),
        p("  write excl. MCU wait", "write_excl_mcu_wait_ms"),
        p("  log", "log_ms"),
        p("MCU round trip (I/O)", "mcu_rtt_ms"),
        p("write incl. MCU wait", "write_ms"),
        p("work incl. MCU wait", "work_incl_mcu_wait_ms"),
        f"  daemon process CPU (all threads, /proc): {r['daemon_cpu_s']:.1f} s in all, "
        f"{r['daemon_cpu_ms_per_cycle']:.3f} ms per cycle once running (incl. other threads, "
        f"any busy-wait); simulator {r['sim_cpu_s']:.1f} s",
        f"RSS peak (VmHWM) {r['rss_peak_mb']:.1f} MB, last {r['rss_last_mb']:.1f} MB "
        f"(target ≤ 150 MB: {mark('rss')})",
        f"log {r['log_bytes'] / 1e6:.2f} MB = {r['log_mb_per_hour']:.1f} MB per hour ({r['log']})",
        f"load average {la0[0]:.2f} {la0[1]:.2f} {la0[2]:.2f} at start, "
        f"{la1[0]:.2f} {la1[1]:.2f} {la1[2]:.2f} at the end, {r['cpus']} CPUs",
    ])
