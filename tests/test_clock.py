"""Clocks: protocol conformance, absolute deadlines, determinism of SimClock."""

from __future__ import annotations

import time

import pytest

from smactl.controller.runtime.clock import Clock, MonotonicClock, SimClock


def test_both_clocks_satisfy_protocol() -> None:
    assert isinstance(MonotonicClock(), Clock)
    assert isinstance(SimClock(), Clock)


def test_sim_clock_advances_only_on_sleep() -> None:
    c = SimClock(start_s=10.0, wall_epoch_ns=1_000)
    assert c.now() == 10.0
    assert c.now() == 10.0
    c.sleep_until(10.02)
    assert c.now() == 10.02
    c.sleep_until(5.0)  # in the past: no change
    assert c.now() == 10.02
    c.advance(0.5)
    assert c.now() == pytest.approx(10.52)
    assert c.wall_time_ns() == 1_000 + round(0.52 * 1e9)
    with pytest.raises(ValueError):
        c.advance(-1)


def test_sim_clock_deterministic() -> None:
    def run() -> list[float]:
        c = SimClock()
        out = []
        nxt = c.now()
        for _ in range(100):
            nxt += 0.02
            c.sleep_until(nxt)
            out.append(c.now())
        return out

    assert run() == run()
    assert run()[-1] == pytest.approx(2.0)


@pytest.mark.realtime
@pytest.mark.parametrize("spin_s", [0.0, 0.001])
def test_monotonic_absolute_deadlines_do_not_drift(spin_s: float) -> None:
    c = MonotonicClock(spin_s=spin_s)
    period = 0.01
    t0 = c.now()
    nxt = t0
    lateness = []
    for _ in range(30):
        nxt += period
        time.sleep(0.002)  # "work" inside the period
        c.sleep_until(nxt)
        now = c.now()
        assert now >= nxt  # never early
        lateness.append(now - nxt)
    # absolute deadlines: total elapsed stays ~ n·period regardless of the work (no drift)
    assert c.now() - t0 == pytest.approx(30 * period, abs=0.02)
    print(f"spin={spin_s}: max lateness {max(lateness) * 1e3:.2f} ms")


def test_monotonic_past_deadline_returns_immediately() -> None:
    c = MonotonicClock()
    t = time.monotonic()
    c.sleep_until(t - 1.0)
    assert time.monotonic() - t < 0.01
    assert abs(c.wall_time_ns() - time.time_ns()) < 50_000_000


def test_bad_spin_rejected() -> None:
    with pytest.raises(ValueError):
        MonotonicClock(spin_s=0.5)
