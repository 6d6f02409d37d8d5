"""Smoke test of `smactl bench loop`: a few seconds of sim + daemon, figures read from the log.

Checks that the benchmark runs the real pair of processes and reads sane figures out of the
daemon's own log and /proc; the speed targets are reported by the benchmark, never asserted.
"""

from __future__ import annotations

import math
import pathlib

import pytest

from smactl.controller.runtime.bench_loop import bench_loop, format_loop

pytestmark = [pytest.mark.slow, pytest.mark.realtime]


def test_bench_loop_smoke(tmp_path: pathlib.Path) -> None:
    seconds = 6.0
    r = bench_loop(seconds / 60.0, keep_folder=tmp_path, progress=False)
    print(format_loop(r))
    assert r["cycles"] == pytest.approx(seconds * 50, abs=5)  # one /timing message a cycle
    assert r["duration_s"] == pytest.approx(seconds, abs=0.2)
    assert pathlib.Path(r["log"]).parent.parent.parent == tmp_path
    for key in ("lateness_ms", "cpu_ms", "read_ms", "control_ms", "write_ms", "log_ms",
                "write_excl_mcu_wait_ms", "mcu_rtt_ms", "wall_sections_excl_mcu_wait_ms"):
        v = r[key]
        assert math.isfinite(v["p99"]) and 0.0 <= v["p50"] <= v["p99"] <= v["max"], (key, v)
    # the parts add up; the MCU wait is inside the write time; the loop thread's CPU time is
    # part of its wall time (cpu_ms is time.thread_time over the same wake-up-to-log window)
    assert r["cpu_ms"]["p50"] <= r["work_incl_mcu_wait_ms"]["p50"]
    assert r["cpu_ms"]["max"] <= r["work_incl_mcu_wait_ms"]["max"] + 0.1
    assert r["write_excl_mcu_wait_ms"]["p50"] <= r["write_ms"]["p50"]
    assert r["mcu_replies_missing"] < 0.05 * r["cycles"]
    assert 10.0 < r["rss_peak_mb"] < 1000.0 and r["rss_peak_mb"] >= r["rss_last_mb"]
    assert r["daemon_cpu_s"] > 0.0 and r["log_mb_per_hour"] > 1.0
