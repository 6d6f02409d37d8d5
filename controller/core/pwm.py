"""Voltage ↔ PWM duty of the tendon's switch: one definition for the loop and the simulator.

The tendon heats with the mean power V²/R, so a PWM duty d on supply Vs is worth the steady
voltage V = Vs·√d, and a voltage V asks for d = V²/Vs² (clamped to [0, 1]). A non-finite or
non-positive voltage asks for zero duty (safe output).
"""

from __future__ import annotations

import math


def volts_to_duty(volts: float, supply_volts: float) -> float:
    """Duty for a mean-power-equivalent voltage: V²/Vs² in [0, 1]; 0 for V ≤ 0 or non-finite."""
    if not supply_volts > 0:
        raise ValueError(f"supply_volts must be > 0, got {supply_volts}")
    if not math.isfinite(volts) or volts <= 0.0:
        return 0.0
    return min(1.0, (volts / supply_volts) ** 2)


def duty_to_volts(duty: float, supply_volts: float) -> float:
    """Mean-power-equivalent voltage of duty ``duty`` (clamped to [0, 1]) on ``supply_volts``."""
    if not supply_volts > 0:
        raise ValueError(f"supply_volts must be > 0, got {supply_volts}")
    if not math.isfinite(duty):
        return 0.0
    return math.sqrt(min(1.0, max(0.0, duty))) * supply_volts
