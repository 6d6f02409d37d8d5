"""A constant-voltage open-loop controller (``controller.kind: constant``).

It asks for ``controller.constant.volts`` every cycle, whatever the angle and the reference:
a bench check of the power path (supply, MCU duty, tendon heating) through the real loop, its
safety supervisor and its log. It has no observer (``temp_obs_c`` None, so the supervisor's
temperature limit does not apply) and never finishes by itself (``reference.duration_s`` or a
signal stops the run). Its volts are clamped to [0, ``controller.v_max_volts``] like every
controller's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from smactl.controller.core.controllers import StepResult


@dataclass(frozen=True)
class ConstantConfig:
    volts: float = field(default=0.0, metadata={"min": 0, "max": 48, "unit": "V",
                                                "doc": "the constant voltage asked for"})


@dataclass(frozen=True)
class ConstantDiagnostics:
    volts_cmd: float  # the configured volts before the v_max clamp


@dataclass(frozen=True)
class ConstantState:
    """Stateless; a type of its own so a re-initialisation is visible in tests."""


@dataclass(frozen=True)
class Constant:
    volts: float
    v_max_volts: float = 4.0
    name: str = "constant"

    def initial_state(self) -> ConstantState:
        return ConstantState()

    def step(
        self, state: ConstantState, measurement: float, reference: float, dt: float
    ) -> tuple[ConstantState, StepResult[ConstantDiagnostics]]:
        volts = min(max(self.volts, 0.0), self.v_max_volts)
        return state, StepResult(volts, ConstantDiagnostics(self.volts))
