"""The ``safety:`` section of the daemon config, owned by the supervisor beside it
(``controller.runtime.safety`` says what each key does; Klipper's way: each module reads and
validates its own section, ``controller.config.daemon_config`` only composes).

YAML (every key optional; errors name the file and ``safety.<key>``)::

    safety: {max_stale_cycles: 3, angle_min_deg: -10, angle_max_deg: 60, max_jump_deg: 10,
             max_rate_deg_per_s: 200, noise_deg: 1, rebaseline_cycles: 5, max_gap_s: 0.25,
             temp_obs_max_c: 110, v_max_volts: 4.5, rearm: auto, rearm_clear_cycles: 25,
             rearm_ramp_s: 0}
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from smactl.controller.config import configfile
from smactl.controller.config.configfile import HOUR_S, ConfigError

SECTION = "safety"


@dataclass(frozen=True)
class SafetyConfig:
    """``safety:`` (``controller.runtime.safety`` says what each key does).

    Defaults measured on the simulated plant (config/plant.yaml, ``benchmarks/measure_*.py``):
    the fastest angle rate it reaches is 109 deg/s heating at the full 5 V and 130 deg/s
    cooling freely from full heat, so ``max_rate_deg_per_s`` 200 is that with a 1.5x margin
    (4 deg per 50 Hz cycle); the simulated tracker's angle noise is 0.08 deg RMS, 0.35 deg at
    most in 1000 cycles, so ``noise_deg`` 1 is about 3x the worst sample. ``max_gap_s`` 0.25:
    just over the MCU's default 200 ms command watchdog, so a hiccup the MCU rides out (on a
    loaded 2-core host, overruns of ~100 ms were seen) keeps control, and a stall the MCU would
    have timed out is a fault even where ``mcu.command_timeout_ms`` is set longer.
    ``rearm_ramp_s`` 0: with the IISMC's warm start (integral held until To reaches Tr) the
    largest overshoot over nine lockstep re-arms of the 0.1 Hz sine was 1.9 deg without a
    ramp and 2.9, 4.8, 2.2 deg with 1, 2, 4 s ramps (a ramp moves the reference away from the
    measured angle while the tendon is still re-heating through its hysteresis).
    """

    max_stale_cycles: int = field(
        default=3, metadata={"min": 0, "max": 1000,
                             "doc": "bad tracker samples (invalid, out of range or rejected as "
                                    "a jump) held before zero duty"})
    angle_min_deg: float = field(default=-10.0, metadata={"min": -180, "max": 180, "unit": "deg"})
    angle_max_deg: float = field(default=60.0, metadata={"min": -180, "max": 180, "unit": "deg"})
    max_jump_deg: float = field(
        default=10.0, metadata={"exclusive_min": 0, "max": 360, "unit": "deg",
                                "doc": "the most the angle may move between two accepted "
                                       "samples, however long apart (cap on the rate bound)"})
    max_rate_deg_per_s: float = field(
        default=200.0, metadata={"exclusive_min": 0, "max": 1e5, "unit": "deg/s",
                                 "doc": "fastest physical angle rate: a sample further from "
                                        "the last accepted one is rejected"})
    noise_deg: float = field(
        default=1.0, metadata={"min": 0, "max": 90, "unit": "deg",
                               "doc": "tracker noise allowance on top of the rate bound"})
    model_noise_deg: float = field(
        default=3.0, metadata={"min": 0, "max": 90, "unit": "deg",
                               "doc": "model check: how far a sample may be from the angle the "
                                      "controller's model predicts (the angle it used, moved "
                                      "as the observer says) one cycle after an accepted "
                                      "sample; 0: model check off"})
    model_rate_deg_per_s: float = field(
        default=12.5, metadata={"min": 0, "max": 1e4, "unit": "deg/s",
                                "doc": "model check: growth of that tolerance with the time "
                                       "since the last accepted sample"})
    drift_allowance_deg: float = field(
        default=0.5, metadata={"min": 0, "max": 90, "unit": "deg",
                               "doc": "model check (CUSUM): per-cycle innovation tolerated "
                                      "before it accumulates"})
    drift_limit_deg: float = field(
        default=13.0, metadata={"exclusive_min": 0, "max": 360, "unit": "deg",
                                "doc": "model check (CUSUM): accumulated innovation beyond the "
                                       "allowance at which samples are rejected (a walking "
                                       "bias); 13: above the 11.2 deg the model's own error "
                                       "reaches on the lagged plant (docs/control.md)"})
    drift_window_cycles: int = field(
        default=50, metadata={"min": 2, "max": 1000,
                              "doc": "model check (window): accepted samples over which the "
                                     "innovations are summed"})
    drift_window_limit_deg: float = field(
        default=0.0, metadata={"min": 0, "max": 360, "unit": "deg",
                               "doc": "model check (window): |sum of the innovations| over the "
                                      "window at which a sample is rejected (a slow walking "
                                      "bias); 0: off. Set by `smactl commission` from the "
                                      "largest sum its validation run measured (docs/control.md)"})
    rebaseline_cycles: int = field(
        default=5, metadata={"min": 1, "max": 1000,
                             "doc": "consecutive mutually consistent samples that make a new "
                                    "baseline (start-up, after a tracker fault)"})
    max_gap_s: float = field(
        default=0.25, metadata={"exclusive_min": 0, "max": HOUR_S, "unit": "s",
                                "doc": "a cycle later than this after the previous one (a host "
                                       "stall) is a fault: zero duty, warm re-arm"})
    temp_obs_max_c: float = field(default=110.0, metadata={"min": 0, "max": 500, "unit": "C"})
    v_max_volts: float = field(default=4.5, metadata={"min": 0, "max": 48, "unit": "V"})
    cocontraction_max_volts: float = field(
        default=3.0, metadata={"min": 0, "max": 48, "unit": "V",
                               "doc": "a tendon pair: never both tendons above this; the "
                                      "smaller is cut to it (0: the pair never co-contracts)"})
    rearm: Literal["auto", "manual"] = field(
        default="auto", metadata={"doc": "manual: re-arm on SIGUSR1 once the cause cleared"})
    rearm_clear_cycles: int = field(
        default=25, metadata={"min": 1, "max": 100000,
                              "doc": "clean cycles before re-arming"})
    rearm_ramp_s: float = field(
        default=0.0, metadata={"min": 0, "max": HOUR_S, "unit": "s",
                               "doc": "after arming, the reference ramps in from the measured "
                                      "angle over this time (0: none)"})


def from_mapping(mapping: Mapping[str, Any], path: str) -> SafetyConfig:
    """The validated ``safety:`` section; ``ConfigError`` naming ``path`` and the key."""
    s = configfile.from_mapping(SafetyConfig, mapping, source=path, prefix=SECTION)
    if s.angle_min_deg >= s.angle_max_deg:
        raise ConfigError(f"{path}: {SECTION}.angle_min_deg: must be < {SECTION}.angle_max_deg "
                          f"({s.angle_min_deg} >= {s.angle_max_deg})")
    return s
