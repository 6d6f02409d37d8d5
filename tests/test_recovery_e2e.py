"""The daemon survives a host stall and resumes by itself: `smactl sim` + `smactl run` as two
processes (real pty, real socket), the daemon SIGSTOPped and SIGCONTed by real signals.

Finding: a 0.3 s SIGSTOP let the MCU's 200 ms command watchdog disarm it (COMM_TIMEOUT); the
daemon stayed in fault (`mcu_fault`) until restarted, SIGUSR1 did not help, the plant sat at
20 °C. Now: the supervisor re-arms the link and the controller (warm) by itself with
`rearm: auto`, and only after SIGUSR1 with `rearm: manual`. Timing is measured by
benchmarks/measure_recovery.py; these tests check the behaviour with generous bounds.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import signal
import time

import numpy as np
import pytest
import yaml

from smactl.controller.runlog.mcaplog import Topics
from smactl.controller.runlog.mcapread import is_complete
from tests.test_daemon_e2e import Bench, by_topic, start_bench

pytestmark = [pytest.mark.slow, pytest.mark.realtime]


def daemon_config(b: Bench, **safety: object) -> Bench:
    """The bench's config with the MCU's watchdog at the shipped 200 ms (the e2e default is
    1 s) and `safety` overrides, for the daemon only."""
    cfg = yaml.safe_load(b.config.read_text())
    cfg["mcu"]["command_timeout_ms"] = 200
    cfg["safety"].update(safety)
    path = b.folder / "daemon.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return dataclasses.replace(b, config=path)


def stall(b: Bench, seconds: float, run_s: float, before_s: float = 7.0,
          after: object = None) -> dict[str, list[dict]]:
    daemon = b.daemon("--duration", str(run_s))
    time.sleep(before_s)
    assert daemon.p.poll() is None, daemon.text()[-3000:]
    daemon.p.send_signal(signal.SIGSTOP)
    time.sleep(seconds)
    daemon.p.send_signal(signal.SIGCONT)
    if callable(after):
        after(daemon)
    code = daemon.p.wait(timeout=run_s + 60)
    assert code == 0, daemon.text()[-3000:]
    # the log is complete (its SIGTERM/final-reply checks are test_daemon_e2e's; on a loaded
    # host the final reply may miss its 12 ms budget)
    assert is_complete(b.log_file())
    msgs = by_topic(b.log_file())
    assert len(msgs[Topics.CONTROL]) > 0.3 * run_s * 50
    return msgs


def fault_and_rearm(msgs: dict[str, list[dict]]) -> tuple[dict, dict]:
    events = msgs[Topics.EVENTS]
    fault = next(e for e in events if e.get("level") == "error")
    rearm = next(e for e in events if e["cause"] == "rearm" and e["cycle"] > fault["cycle"])
    return fault, rearm


def armed_stretches(rearms: list[int], faults: list[int]) -> list[tuple[float, float]]:
    """(re-arm, next fault) cycle pairs: the stretches in which the daemon should be armed.
    A re-arm that falls inside a stretch already open (a repeated event) starts none."""
    out: list[tuple[float, float]] = []
    for r in sorted(rearms):
        if out and r < out[-1][1]:
            continue
        end = next((c for c in sorted(faults) if c > r), math.inf)
        out.append((r, end))
    return out


def test_armed_stretches_run_from_each_rearm_to_the_next_fault() -> None:
    assert armed_stretches([351], []) == [(351, math.inf)]
    assert armed_stretches([351, 420], [399]) == [(351, 399), (420, math.inf)]
    assert armed_stretches([351, 360], [399]) == [(351, 399)]


@pytest.mark.parametrize("seconds", [0.3, 3.0])
def test_a_host_stall_disarms_the_mcu_and_the_daemon_rearms_by_itself(
        tmp_path: pathlib.Path, seconds: float) -> None:
    b = daemon_config(start_bench(tmp_path))
    try:
        msgs = stall(b, seconds, run_s=16.0)
    finally:
        b.sim.stop()
    fault, rearm = fault_and_rearm(msgs)
    causes = {e["cause"] for e in msgs[Topics.EVENTS] if e.get("level") in ("error", "warning")
              and e["cycle"] >= fault["cycle"]}
    print(f"stall {seconds} s: causes {sorted(causes)}; fault at cycle {fault['cycle']}, "
          f"re-armed at {rearm['cycle']}")
    # the MCU's watchdog expired during the stall: the reply said so (or the link went silent)
    assert "loop_stall" in causes and causes & {"mcu_not_armed", "mcu_fault", "mcu_link"}
    modes = [m["safety"] for m in msgs[Topics.CONTROL]]
    assert "rearming" in modes  # the link was allowed to ARM the MCU again
    ctrl = {m["cycle"]: m for m in msgs[Topics.CONTROL]}
    for c in range(fault["cycle"], rearm["cycle"] + 1):
        assert ctrl[c]["volts"] == 0.0
    # control resumed: armed and heating from each re-arm until the end or the next fault (on
    # a loaded 2-core host the link can be starved again soon after; CI once saw a second
    # fault 48 cycles after the first re-arm), and every later fault was recovered as well
    events = msgs[Topics.EVENTS]
    later = [e["cycle"] for e in events if e.get("level") == "error"
             and e["cycle"] > rearm["cycle"]]
    rearms = [e["cycle"] for e in events if e["cause"] == "rearm"
              and e["cycle"] >= rearm["cycle"]]
    assert all(any(r > c for r in rearms) for c in later), (later, rearms)
    stretches = armed_stretches(rearms, later)
    after = [m for m in msgs[Topics.CONTROL]
             if any(lo < m["cycle"] < hi for lo, hi in stretches)]
    assert len(after) > 50 and all(m["safety"] == "armed" for m in after)
    assert max(m["duty"] for m in after) > 0.05
    mcu = [m for m in msgs[Topics.MCU] if not m.get("final")
           and any(lo + 5 < m.get("cycle", -1) < hi for lo, hi in stretches)]
    assert mcu and np.mean([m["armed"] for m in mcu]) > 0.95
    # the re-arm starts warm: no cold-observer burst above the reference
    angle = {m["cycle"]: m for m in msgs[Topics.ANGLE]}
    err = [angle[c]["measured_deg"] - angle[c]["reference_deg"]
           for c in range(rearm["cycle"], rearm["cycle"] + 300) if c in angle]
    assert max(err) < 4.0, max(err)  # measured: < 2° (benchmarks/measure_recovery.py)


def test_manual_mode_rearms_only_after_sigusr1(tmp_path: pathlib.Path) -> None:
    b = daemon_config(start_bench(tmp_path), rearm="manual")

    def after(daemon: object) -> None:
        time.sleep(2.0)  # the causes have cleared: it waits for the request
        assert daemon.p.poll() is None  # type: ignore[attr-defined]
        daemon.p.send_signal(signal.SIGUSR1)  # type: ignore[attr-defined]

    try:
        msgs = stall(b, 0.3, run_s=14.0, after=after)
    finally:
        b.sim.stop()
    fault, rearm = fault_and_rearm(msgs)
    ctrl = msgs[Topics.CONTROL]
    requested = next(m["cycle"] for m in ctrl if m.get("rearm_request"))
    assert rearm["cycle"] >= requested > fault["cycle"] + 50  # nothing before the request
    events = [e["cause"] for e in msgs[Topics.EVENTS]]
    assert "rearm_ready" in events
    # until the request the MCU stayed disarmed: the link was not allowed to arm it
    mcu = {m["cycle"]: m for m in msgs[Topics.MCU] if not m.get("final")}
    waiting = [mcu[c]["armed"] for c in range(fault["cycle"] + 5, requested) if c in mcu]
    assert waiting and not any(waiting)
    later = [e["cycle"] for e in msgs[Topics.EVENTS] if e.get("level") == "error"
             and e["cycle"] > rearm["cycle"]]
    end = later[0] if later else math.inf
    tail = [m for m in ctrl if rearm["cycle"] < m["cycle"] < end]
    assert len(tail) > 50 and all(m["safety"] == "armed" for m in tail)
    assert max(m["duty"] for m in tail) > 0.05
