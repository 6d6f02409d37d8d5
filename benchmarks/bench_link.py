"""Benchmark of the serial link: SET_DUTY -> STATUS round trip, 50 Hz pacing.

`bench_link("virtual")` runs against the Python virtual MCU on a pty, `bench_link("simavr")`
against the real firmware ELF in the simavr harness (built first if needed). Target for the
real firmware: p99 <= 10 ms. ``python benchmarks/bench_link.py --kind simavr``.

`bench_link_noise(corrupt)` runs the link as the daemon does (retries, windows) through the
fault proxy at a per-byte corruption rate, both ways, and counts what the daemon would see:
ok cycles, cycles per link state, the longest run of cycles without an ok, and how often the
MCU's command watchdog fired (zero duty within its timeout when commands cannot get through).
``python benchmarks/bench_link.py --corrupt 0.01``.
"""

from __future__ import annotations

import json
import math
import pathlib
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

from smactl.drivers.mcu.link import LinkState, McuLink, McuLinkConfig, percentile

TARGET_P99_S = 0.010


def _measure(port: str, n: int, period_s: float, reply_timeout_s: float) -> dict[str, Any]:
    # One try per command with the whole wait: the round trip is measured, not retried.
    link = McuLink(port, McuLinkConfig(reply_timeout_s=reply_timeout_s, max_tries=1,
                                       command_budget_s=reply_timeout_s, lost_after_s=3600.0))
    link.connect()
    rtts: list[float] = []
    misses = 0
    try:
        next_s = time.monotonic()
        for i in range(n):
            duty = 0.5 * (1.0 + math.sin(2.0 * math.pi * i / 50.0)) * 0.9
            st = link.command(duty)
            if st.ok and st.rtt_s is not None:
                rtts.append(st.rtt_s)
            else:
                misses += 1
            next_s += period_s
            time.sleep(max(0.0, next_s - time.monotonic()))
    finally:
        link.close()
    out: dict[str, Any] = {"n": n, "replies": len(rtts), "misses": misses}
    if rtts:
        out.update(
            rtt_p50_ms=1e3 * percentile(rtts, 50), rtt_p99_ms=1e3 * percentile(rtts, 99),
            rtt_max_ms=1e3 * max(rtts),
            over_8ms=sum(1 for r in rtts if r > 0.008),
        )
    return out


def bench_link(
    kind: str = "virtual", n: int = 500, period_s: float = 0.020,
    reply_timeout_s: float = 0.018,
) -> dict[str, Any]:
    """Round-trip statistics of `n` paced SET_DUTY commands. The wait per reply is
    `reply_timeout_s` (longer than the link's default 8 ms, so the tail is measured, not cut);
    `over_8ms` counts replies that the default bound would have missed."""
    if kind not in ("virtual", "simavr"):
        raise ValueError(f"kind {kind!r}: expected 'virtual' or 'simavr'")
    with tempfile.TemporaryDirectory(prefix="smactl-bench-") as tmp:
        link_path = str(Path(tmp) / "mcu")
        if kind == "virtual":
            from smactl.sim.devices.virtual_mcu import VirtualMcu

            with VirtualMcu(link_path):
                result = _measure(link_path, n, period_s, reply_timeout_s)
        else:
            from smactl.sim.devices import simavr_mcu

            if not (simavr_mcu.HARNESS.exists() and simavr_mcu.FIRMWARE_ELF.exists()):
                problem = simavr_mcu.toolchain_problem()
                if problem:
                    raise simavr_mcu.SimavrError(problem)
                simavr_mcu.build_all()
            with simavr_mcu.SimavrMcu(simavr_mcu.FIRMWARE_ELF, link_path):
                result = _measure(link_path, n, period_s, reply_timeout_s)
    result.update(kind=kind, baud=McuLinkConfig().baud, period_s=period_s,
                  target_p99_ms=1e3 * TARGET_P99_S)
    if "rtt_p99_ms" in result:
        result["meets_target"] = result["rtt_p99_ms"] <= 1e3 * TARGET_P99_S
    return result


def _noise_run(port: str, seconds: float, period_s: float) -> dict[str, Any]:
    link = McuLink(port, McuLinkConfig())
    link.connect()
    n = round(seconds / period_s)
    states: dict[str, int] = {}
    ok = worst_gap = gap = 0
    work: list[float] = []
    try:
        next_s = time.monotonic()
        for i in range(n):
            duty = 0.2 + 0.1 * (i % 5)
            t0 = time.monotonic()
            st = link.command(duty)
            work.append(time.monotonic() - t0)
            states[link.state.value] = states.get(link.state.value, 0) + 1
            if st.ok:
                ok += 1
                gap = 0
            else:
                gap += 1
                worst_gap = max(worst_gap, gap)
            next_s += period_s
            time.sleep(max(0.0, next_s - time.monotonic()))
        final_ok = link.state is LinkState.OK
        s = link.stats()
    finally:
        link.close()
    return {
        "cycles": n, "ok_pct": 100.0 * ok / n, "states": states,
        "longest_not_ok_cycles": worst_gap, "retries": s.retries, "losses": s.losses,
        "command_p99_ms": 1e3 * percentile(work, 99), "command_max_ms": 1e3 * max(work),
        "ok_at_end": final_ok,
    }


def bench_link_noise(
    corrupt: float, seconds: float = 60.0, period_s: float = 0.020, seed: int = 1
) -> dict[str, Any]:
    """The link at 50 Hz through the fault proxy with `corrupt` of the bytes bit-flipped."""
    from smactl.sim.devices.fault_proxy import FaultConfig, FaultProxy
    from smactl.sim.devices.virtual_mcu import VirtualMcu

    with tempfile.TemporaryDirectory(prefix="smactl-bench-") as tmp:
        mcu_path, host_path = str(Path(tmp) / "mcu"), str(Path(tmp) / "host")
        with VirtualMcu(mcu_path) as mcu, FaultProxy(
            mcu_path, host_path, FaultConfig(corrupt=corrupt, seed=seed)
        ) as proxy:
            result = _noise_run(host_path, seconds, period_s)
            timeout_s = mcu.model.timeout_ms / 1000.0
            # Expiries of the MCU's command watchdog: each one zeroed the duty within
            # timeout_ms of the last command that got through.
            result["mcu_cmd_timeouts"] = mcu.model.cmd_timeouts
            result["mcu_timeout_ms"] = 1e3 * timeout_s
            result["corrupted_bytes"] = sum(st.corrupted for st in proxy.stats.values())
    result.update(kind="virtual", corrupt=corrupt, seconds=seconds, period_s=period_s)
    return result


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python benchmarks/bench_link.py",
                                description="round trips of the serial link (or its noise run)")
    p.add_argument("--kind", choices=("virtual", "simavr"), default="simavr", help="the MCU")
    p.add_argument("-n", type=int, default=500, help="commands")
    p.add_argument("--corrupt", type=float, default=None,
                   help="per-byte corruption through the fault proxy (virtual MCU, 50 Hz)")
    p.add_argument("--seconds", type=float, default=60.0, help="with --corrupt: duration")
    p.add_argument("--json", type=pathlib.Path, default=None)
    a = p.parse_args(argv)
    if a.corrupt is not None:
        result = bench_link_noise(a.corrupt, a.seconds)
    else:
        try:
            result = bench_link(kind=a.kind, n=a.n)
        except (OSError, RuntimeError, ValueError) as exc:  # no simavr harness, a failed build
            print(f"bench_link: {exc}", file=sys.stderr)
            return 2
    print(json.dumps(result, indent=2))
    if a.json is not None:
        a.json.write_text(json.dumps(result, indent=2))
        print(f"wrote {a.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
