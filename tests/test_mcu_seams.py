"""The typed seam between the MCU link and the runtime: LinkState and McuFault through the
cycle, the log's strings back to the enums in replay (an unknown string named)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from smactl.controller.runtime import cycle as cy
from smactl.controller.runtime.replay import logged_feedback
from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.status import LinkState, McuFault, McuStatus


def test_every_firmware_fault_code_has_its_enum_and_name() -> None:
    for code in fr.FaultCode:
        fault = McuFault.of_code(code)
        assert fault.value == fr.code_name(fr.FaultCode, code) == code.name
        assert McuFault.parse(code.name) is fault
    assert McuFault.of_code(77) is McuFault.UNKNOWN
    assert McuFault.parse(fr.code_name(fr.FaultCode, 77)) is McuFault.UNKNOWN


def test_the_logged_strings_parse_back_and_unknown_ones_are_named() -> None:
    for s in LinkState:
        assert LinkState.parse(s.value) is s
    with pytest.raises(ValueError, match="'sleepy'"):
        LinkState.parse("sleepy")
    with pytest.raises(ValueError, match="'OVERCURRENT'"):
        McuFault.parse("OVERCURRENT")


def test_feedback_carries_the_enums() -> None:
    st = McuStatus.unknown(LinkState.LOST, "gone")
    st = McuStatus(**{**st.__dict__, "fault": int(fr.FaultCode.COMM_TIMEOUT),
                      "fault_name": "COMM_TIMEOUT", "fresh": True})
    fb = cy.feedback(st, LinkState.NOT_ARMED)
    assert fb == cy.McuFeedback(LinkState.NOT_ARMED, McuFault.COMM_TIMEOUT, True)


def test_replay_names_an_unknown_logged_string() -> None:
    run = types.SimpleNamespace(path="x.mcap", cycle=np.array([0, 1]),
                                link_state=("ok", "not_armed"), mcu_fault=("NONE", "BROWNOUT"))
    assert logged_feedback(run) == ([LinkState.OK, LinkState.NOT_ARMED],
                                    [McuFault.NONE, McuFault.BROWNOUT])
    run.mcu_fault = ("NONE", "MELTED")
    with pytest.raises(ValueError, match=r"x\.mcap: /mcu of cycle 1: unknown MCU fault 'MELTED'"):
        logged_feedback(run)


class _Port:
    def __init__(self) -> None:
        self.calls: list[str] = []

    def activate(self) -> None:
        self.calls.append("activate")

    def deactivate(self) -> None:
        self.calls.append("deactivate")


def test_arming_calls_the_port_only_when_the_decision_changes() -> None:
    from dataclasses import replace

    from smactl.controller.runtime import safety

    port, arming = _Port(), cy.Arming()
    base = cy.CycleState(controller=None)
    modes = [safety.Mode.STARTING, safety.Mode.ARMED, safety.Mode.FAULT, safety.Mode.FAULT,
             safety.Mode.REARMING, safety.Mode.ARMED]
    got = [arming.apply(replace(base, safety=safety.SafetyState(mode=m)), port) for m in modes]
    assert got == [True, True, False, False, True, True]
    assert port.calls == ["activate", "deactivate", "activate"]


def test_one_port_class_over_two_transports() -> None:
    from smactl.drivers.mcu.errors import NoReplyError
    from smactl.drivers.mcu.link import McuLink
    from smactl.drivers.mcu.port import SerialTransport
    from smactl.sim.devices.inprocess_mcu import InProcessMcu, Wire
    from smactl.sim.devices.virtual_mcu import McuModel

    assert isinstance(McuLink("/dev/smactl-none").transport, SerialTransport)
    t = [0.0]
    mcu = InProcessMcu(McuModel(), lambda: t[0])
    assert isinstance(mcu, McuLink) and isinstance(mcu.transport, Wire)
    mcu.connect()
    assert mcu.command(0.3).ok and mcu.applied_duty(0.0) == pytest.approx(0.3, abs=1e-3)
    mcu.deactivate()
    t[0] = 0.02
    st = mcu.command(0.3)
    assert not st.ok and st.duty == 0.0 and mcu.applied_duty(0.02) == 0.0
    mcu.close()
    assert mcu.state is LinkState.CLOSED

    deaf = InProcessMcu(McuModel(), lambda: 0.0)
    deaf.wire.to_host = lambda data: b""  # the model's replies never arrive
    with pytest.raises(NoReplyError, match="no reply to HELLO from the in-process MCU"):
        deaf.connect()
