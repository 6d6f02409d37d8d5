"""`LinkMachine` against `McuModel` in virtual time: the protocol logic without any pty."""

from __future__ import annotations

import pytest

from drivers.mcu import frame as fr
from drivers.mcu.errors import WrongFirmwareError
from drivers.mcu.machine import LinkMachine, McuLinkConfig, Phase
from drivers.mcu.status import LinkState
from sim.devices.virtual_mcu import McuConfig, McuModel
from tests.link_harness import Wire, command, connect

PERIOD_S = 0.020


def make(mcu: McuConfig | None = None, **cfg: object) -> tuple[Wire, LinkMachine]:
    wire = Wire(McuModel(mcu or McuConfig(), 0.0))
    return wire, LinkMachine(McuLinkConfig(**cfg))  # type: ignore[arg-type]


def test_handshake_then_duty() -> None:
    wire, m = make()
    assert m.state is LinkState.CLOSED
    connect(wire, m)
    assert m.ident is not None
    assert wire.model.armed and m.state is LinkState.OK
    st = command(wire, m, 0.42)
    assert st.ok and st.fresh and st.duty == 0.42 and wire.model.duty == 4200
    assert st.rtt_s == pytest.approx(wire.latency_s)
    assert m.stats().replies >= 3 and m.stats().misses == 0


def test_set_timeout_at_handshake() -> None:
    wire, m = make(watchdog_timeout_ms=500)
    connect(wire, m)
    assert wire.model.timeout_ms == 500


def test_lost_replies_degrade_then_lose_the_link() -> None:
    wire, m = make(degraded_after=3, lost_after=6)
    connect(wire, m)
    wire.to_host = lambda data: b""  # replies lost; commands still arrive
    states = []
    for _ in range(6):
        st = command(wire, m, 0.3)
        assert not st.ok and not st.fresh
        states.append(m.state)
        wire.advance(PERIOD_S)
    assert states[:2] == [LinkState.OK, LinkState.OK]
    assert states[2:5] == [LinkState.DEGRADED] * 3 and states[5] is LinkState.LOST
    # losing the link sent SET_DUTY 0 and DISARM first
    assert wire.model.duty == 0 and not wire.model.armed
    assert m.phase is Phase.CLOSED


def test_stale_reply_with_another_seq_is_not_taken() -> None:
    wire, m = make()
    connect(wire, m)
    old = fr.encode_reply(0x55, wire.model.status(wire.now_s))
    step = m.command(0.2, wire.now_s)
    assert m.receive(old, wire.now_s) is None  # not the reply to this request
    assert m.stats().stale_replies == 1
    st = wire.drive(m, step).result
    assert st is not None and st.ok


def test_wrong_protocol_version_raises() -> None:
    wire, m = make(McuConfig(protocol_version=fr.PROTOCOL_VERSION + 1))
    m.start(wire.now_s)
    with pytest.raises(WrongFirmwareError, match=r"protocol version"):
        wire.drive(m, m.recover(0.05, wire.now_s))
    assert m.state is LinkState.CLOSED and not wire.model.armed


def test_port_gone_then_back() -> None:
    wire, m = make(backoff_initial_s=0.1)
    connect(wire, m)
    wire.port_ok = False
    st = command(wire, m, 0.3)
    assert not st.ok and m.state is LinkState.LOST
    for _ in range(3):
        wire.advance(PERIOD_S)
        command(wire, m, 0.3)
    assert wire.opens == 0  # back-off: no reopen before 0.1 s
    wire.port_ok = True
    wire.model.boot(wire.now_s, fr.ResetCause.PORF)
    for _ in range(20):
        wire.advance(PERIOD_S)
        if command(wire, m, 0.3).ok:
            break
    assert m.state is LinkState.OK and wire.model.duty == 3000
    assert m.stats().reconnects == 1


def test_close_zeroes_and_disarms() -> None:
    wire, m = make()
    connect(wire, m)
    assert command(wire, m, 0.7).ok
    wire.drive(m, m.close(wire.now_s))
    assert wire.model.duty == 0 and not wire.model.armed and m.state is LinkState.CLOSED
