"""The safety filter's model check in the closed loop: the IISMC on the simulated plant
(lockstep, config/sim.yaml's safety section), the tracker's angle corrupted by a spike or a
walking bias (``run_lockstep(corrupt=...)``). benchmarks/measure_filter.py measures the same
filter's false faults over Table 2's references on nominal, perturbed and lagged plants.

What is held (measured, docs/control.md "The safety filter's model check"): a spike of 5° or
more lasting up to 30 cycles, on the rising or the falling half of the 0.1 Hz sine, is never
used by the controller (held, then a tracker fault); one that lasts longer than the
re-baseline rule's 0.68 s (safety module docstring) becomes the new baseline, as a real shift
would. A bias walking 4°/cycle is caught before a biased sample of 5° is used (the per-sample
tolerance, 3°). Slower walks are not caught by the per-sample tolerance or the CUSUM (its
limit is 13°: the model's own error accumulates to 11.2° on the lagged plant with the tuned
IISMC) — with those alone 2°/cycle is caught after 16–24° of bias or not at all (the xfail
tests below). The window check (the innovations' sum over the last 50 accepted samples against
``safety.drift_window_limit_deg``, off by default) catches them where the model fits: with the
limit `smactl commission` would set on this plant (twice the largest sum a run without bias
accepted, at least 2.5°), walks of ±0.5–2°/cycle and −0.1, −0.25°/cycle are caught before 5°;
+0.1 and +0.25°/cycle on the sine's falling half only after about 9–12° (the controller answers
the rising bias by cooling, and the model's prediction of that fall absorbs part of it).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import pytest

from smactl.controller.config import shipped
from smactl.controller.config.controller_config import ControllerConfig, build_controller
from smactl.controller.core import hrnn, references
from smactl.controller.core.geometry import AngleResult
from smactl.controller.runtime.clock import SimClock
from smactl.controller.runtime.cycle import CycleRecord
from smactl.controller.runtime.lockstep import RunResult, run_lockstep
from smactl.controller.runtime.safety import window_limit_deg
from smactl.controller.workflows.simrun import SimOptions, cycle_config, devices, load_sim_config

pytestmark = pytest.mark.slow

DT = 0.02
BAD_DEG = 5.0


def run(bias: Callable[[float], float], duration_s: float,
        window_limit_deg: float = 0.0) -> list[CycleRecord]:
    return run_result(bias, duration_s, window_limit_deg)[1]


def run_result(bias: Callable[[float], float], duration_s: float,
               window_limit_deg: float = 0.0) -> tuple[RunResult, list[CycleRecord]]:
    loaded = load_sim_config()
    model = hrnn.load(shipped.data_file("hrnn-default.json"))
    controller = build_controller(ControllerConfig(), model=model)
    clock = SimClock(wall_epoch_ns=0)
    devs = devices(loaded, SimOptions(), clock)
    cfg = cycle_config(loaded, controller, references.Reference("sine", 0.1))
    cfg = dataclasses.replace(cfg, safety=dataclasses.replace(
        cfg.safety, drift_window_limit_deg=window_limit_deg))

    def corrupt(t_s: float, angle: AngleResult) -> AngleResult:
        if not angle.valid:
            return angle
        return dataclasses.replace(angle, angle_deg=angle.angle_deg + bias(t_s))

    recs: list[CycleRecord] = []
    res = run_lockstep(cfg, devs, duration_s, DT, on_cycle=lambda rec, *_: recs.append(rec),
                       corrupt=corrupt)
    return res, recs


@functools.cache
def commissioned_window_limit() -> float:
    """The window limit as `smactl commission` sets it: from a run without bias."""
    res, _recs = run_result(lambda _t: 0.0, 20.0)
    assert res.window_peak_deg > 0, "the model check ran"
    return window_limit_deg(res.window_peak_deg)


def biased_samples_used(recs: list[CycleRecord], bias: Callable[[float], float],
                        until_s: float = float("inf")) -> list[tuple[float, float]]:
    """(t, bias) of every cycle whose controller ran on a fresh sample biased >= 5°."""
    return [(r.t_s, bias(r.t_s)) for r in recs
            if r.ran and not r.held and abs(bias(r.t_s)) >= BAD_DEG - 1e-9 and r.t_s < until_s]


@pytest.mark.parametrize("at_s", [6.0, 11.0])  # falling, rising half of the sine
@pytest.mark.parametrize("cycles", [1, 3, 10, 30])
@pytest.mark.parametrize("height", [5.0, 8.0, 15.0, -5.0, -10.0])
def test_a_spike_of_5_deg_or_more_is_never_used(height: float, cycles: int,
                                                at_s: float) -> None:
    def bias(t: float) -> float:
        k = round((t - at_s) / DT)
        return height if 0 <= k < cycles else 0.0

    recs = run(bias, at_s + 3.0)
    assert biased_samples_used(recs, bias) == []
    rejected = [e for r in recs for e in r.events if e.level == "warning"]
    assert rejected and rejected[0].cause in ("tracker_model", "tracker_jump"), rejected


def walk_used_before_fault(rate: float, window_limit_deg: float = 0.0
                           ) -> list[tuple[float, float]]:
    """A bias walking ``rate`` deg/cycle from 6 s (falling half of the sine), up to 30°: the
    biased samples of 5° or more the controller used before the fault (asserting a fault)."""
    at_s = 6.0

    def bias(t: float) -> float:
        k = round((t - at_s) / DT)
        return 0.0 if k < 0 else max(-30.0, min(30.0, rate * (k + 1)))

    recs = run(bias, at_s + 4.0, window_limit_deg)
    fault = next((r.t_s for r in recs if r.mode.value == "fault"), None)
    assert fault is not None, "the walk was never caught"
    return biased_samples_used(recs, bias, until_s=fault)


@pytest.mark.parametrize("rate", [4.0, -4.0])
def test_a_fast_walk_is_caught_before_5_deg(rate: float) -> None:
    assert walk_used_before_fault(rate) == []


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="the window check is off by default (module docstring); strict: an "
                          "XPASS means docs/control.md needs updating")
@pytest.mark.parametrize("rate", [2.0, -2.0, 1.0, 0.25])
def test_without_the_window_a_slow_walk_is_not_caught_before_5_deg(rate: float) -> None:
    assert walk_used_before_fault(rate) == []


@pytest.mark.parametrize("rate", [2.0, -2.0, 1.0, -1.0, 0.5, -0.5, -0.25, -0.1])
def test_with_the_commissioned_window_a_slow_walk_is_caught_before_5_deg(rate: float) -> None:
    assert walk_used_before_fault(rate, commissioned_window_limit()) == []


@pytest.mark.parametrize("rate", [0.25, 0.1])
def test_with_the_commissioned_window_a_rising_slow_walk_is_caught_late(rate: float) -> None:
    """Caught (a fault) but only after more than 5° of bias on the sine's falling half
    (module docstring): the biased samples used are bounded, not zero."""
    used = walk_used_before_fault(rate, commissioned_window_limit())
    assert max((abs(b) for _t, b in used), default=0.0) < 16.0


def test_no_false_fault_with_the_commissioned_window() -> None:
    recs = run(lambda _t: 0.0, 20.0, commissioned_window_limit())
    assert not [e for r in recs for e in r.events if e.level in ("warning", "error")]


def test_no_false_fault_on_the_nominal_plant() -> None:
    recs = run(lambda _t: 0.0, 20.0)
    assert not [e for r in recs for e in r.events if e.level in ("warning", "error")]
