"""Benchmark of the serial link: SET_DUTY -> STATUS round trip at 115200 baud, 50 Hz pacing.

`bench_link("virtual")` runs against the Python virtual MCU on a pty, `bench_link("simavr")`
against the real firmware ELF in the simavr harness (built first if needed). Target for the
real firmware: p99 <= 10 ms. Command line: ``smactl bench link --kind simavr``.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

from drivers.mcu.link import McuLink, McuLinkConfig, percentile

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
            from sim.devices.virtual_mcu import VirtualMcu

            with VirtualMcu(link_path):
                result = _measure(link_path, n, period_s, reply_timeout_s)
        else:
            from sim.devices import simavr_mcu

            if not (simavr_mcu.HARNESS.exists() and simavr_mcu.FIRMWARE_ELF.exists()):
                problem = simavr_mcu.toolchain_problem()
                if problem:
                    raise simavr_mcu.SimavrError(problem)
                simavr_mcu.build_all()
            with simavr_mcu.SimavrMcu(simavr_mcu.FIRMWARE_ELF, link_path):
                result = _measure(link_path, n, period_s, reply_timeout_s)
    result.update(kind=kind, baud=115200, period_s=period_s, target_p99_ms=1e3 * TARGET_P99_S)
    if "rtt_p99_ms" in result:
        result["meets_target"] = result["rtt_p99_ms"] <= 1e3 * TARGET_P99_S
    return result
