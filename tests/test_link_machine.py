"""`LinkMachine` against `McuModel` in virtual time: the protocol logic without any pty."""

from __future__ import annotations

import random
from collections.abc import Callable

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.errors import WrongFirmwareError
from smactl.drivers.mcu.machine import LinkMachine, McuLinkConfig
from smactl.drivers.mcu.status import LinkState
from smactl.sim.devices.fault_proxy import (
    HOST_TO_MCU,
    MCU_TO_HOST,
    FaultConfig,
    _Lane,
    apply_faults,
)
from smactl.sim.devices.virtual_mcu import McuConfig, McuModel
from tests.link_harness import Wire, applied, command, connect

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
    assert st.ok and st.fresh and st.duty == applied(0.42)
    assert wire.model.duty == fr.applied_duty(4200)
    assert st.rtt_s == pytest.approx(wire.latency_s)
    assert m.stats().replies >= 3 and m.stats().misses == 0


def test_set_timeout_at_handshake() -> None:
    wire, m = make(watchdog_timeout_ms=500)
    connect(wire, m)
    assert wire.model.timeout_ms == 500


def test_lost_replies_degrade_on_time_then_lose_the_link() -> None:
    """Replies lost, commands still arriving: DEGRADED after half the MCU timeout of silence,
    LOST after 2.5 timeouts (SET_DUTY 0 and DISARM sent first), back by itself afterwards."""
    wire, m = make()
    connect(wire, m)
    assert m.degraded_after_s == pytest.approx(0.1) and m.lost_after_s == pytest.approx(0.5)
    assert command(wire, m, 0.3).ok
    wire.to_host = lambda data: b""
    t0 = wire.now_s
    seen: dict[LinkState, float] = {}
    for _ in range(40):
        wire.advance(PERIOD_S)
        st = command(wire, m, 0.3)
        assert not st.ok and not st.fresh
        seen.setdefault(m.state, wire.now_s - t0)
        if m.state is LinkState.OK:
            assert wire.model.duty == fr.applied_duty(3000)  # commands arrive: the MCU applies them
    assert 0.08 <= seen[LinkState.DEGRADED] <= 0.14, seen
    assert 0.5 <= seen[LinkState.LOST] <= 0.56, seen
    assert wire.model.duty == 0 and not wire.model.armed  # zeroed and disarmed on LOST
    assert m.stats().losses == 1
    wire.to_host = lambda data: data
    wire.advance(PERIOD_S)
    assert command(wire, m, 0.3).ok  # HELLO, ARM, SET_DUTY within one call's budget
    assert m.state is LinkState.OK and wire.model.duty == fr.applied_duty(3000)


def test_one_lost_reply_is_retried_with_a_new_seq() -> None:
    wire, m = make()
    connect(wire, m)
    drops = iter([True, False])
    wire.to_host = lambda data: b"" if next(drops, False) else data
    n_sent = len(wire.sent)
    st = command(wire, m, 0.25)
    assert st.ok and m.state is LinkState.OK
    tries = [fr.FrameParser().feed(b, 0.0)[0] for b in wire.sent[n_sent:]]
    assert [f.type for f in tries] == [fr.MsgType.SET_DUTY] * 2
    assert tries[1].seq == (tries[0].seq + 1) & 0xFF
    assert m.stats().retries == 1 and m.stats().misses == 0


def test_command_stays_within_its_budget_when_nothing_answers() -> None:
    wire, m = make()
    connect(wire, m)
    wire.to_host = lambda data: b""
    t0 = wire.now_s
    st = command(wire, m, 0.25)
    assert not st.ok and wire.now_s - t0 <= m.config.command_budget_s + 1e-9
    assert m.stats().retries == m.config.max_tries and m.stats().misses == 1


def test_watchdog_expiry_is_reported_not_armed_and_rearmed_when_allowed() -> None:
    """Regression: after a host stall the MCU's command watchdog disarmed it; the link went on
    reporting OK while every SET_DUTY got NOT_ARMED, and nothing re-armed it."""
    wire, m = make()
    connect(wire, m)
    assert command(wire, m, 0.3).ok
    wire.advance(0.3)  # the host stalls longer than the MCU's 200 ms watchdog
    assert wire.model.fault == fr.FaultCode.COMM_TIMEOUT and not wire.model.armed
    m.deactivate()  # the supervisor's FAULT: duty 0, no arming
    for i in range(5):
        st = wire.drive(m, m.command(0.0, wire.now_s)).result
        assert st is not None
        assert m.state is LinkState.NOT_ARMED and st.link_state is LinkState.NOT_ARMED
        assert not st.ok and st.fresh and not st.armed and st.fault_name == "COMM_TIMEOUT"
        # the first call's SET_DUTY 0 gets the fault in its STATUS; then GET_STATUS each call
        assert st.error is not None and "COMM_TIMEOUT" in st.error
        assert i == 0 or "not allowed" in st.error
        assert wire.model.duty == 0 and not wire.model.armed
        wire.advance(PERIOD_S)
    m.activate()
    st = wire.drive(m, m.command(0.3, wire.now_s)).result
    assert st is not None and st.ok and st.duty == applied(0.3) and m.state is LinkState.OK
    assert wire.model.armed and wire.model.duty == fr.applied_duty(3000)


def test_mcu_reset_is_rehandshaken_and_rearmed_when_allowed() -> None:
    wire, m = make()
    connect(wire, m)
    assert command(wire, m, 0.5).ok
    wire.advance(PERIOD_S)
    wire.model.boot(wire.now_s, fr.ResetCause.EXTRF)
    m.deactivate()
    st = wire.drive(m, m.command(0.5, wire.now_s)).result
    assert st is not None and not st.ok and m.state is LinkState.NOT_ARMED
    # v3: the rebooted MCU has no session: BAD_SESSION, a new handshake (identity checked)
    assert m.stats().session_losses == 1 and "reset" in (st.error or "")
    wire.advance(PERIOD_S)
    m.activate()
    assert command(wire, m, 0.5).ok and wire.model.duty == fr.applied_duty(5000)


def noisy(rate: float, seed: int) -> tuple[Callable[[bytes], bytes], Callable[[bytes], bytes]]:
    """Byte corruption as the fault proxy does it (one bit flipped per corrupted byte)."""
    cfg = FaultConfig(corrupt=rate, seed=seed)
    rng = random.Random(seed)

    def lane(name: str) -> Callable[[bytes], bytes]:
        lane_ = _Lane(name, True)

        def pass_(data: bytes) -> bytes:
            apply_faults(data, 0.0, lane_, cfg, rng)
            out = bytes(b for _, b in lane_.queue)
            lane_.queue.clear()
            return out

        return pass_

    return lane(HOST_TO_MCU), lane(MCU_TO_HOST)


def run_noisy(wire: Wire, m: LinkMachine, seconds: float) -> dict[LinkState, int]:
    counts: dict[LinkState, int] = {}
    for i in range(round(seconds / PERIOD_S)):
        t0 = wire.now_s
        command(wire, m, 0.2 + 0.1 * (i % 5))
        counts[m.state] = counts.get(m.state, 0) + 1
        wire.advance(max(0.0, PERIOD_S - (wire.now_s - t0)))
    return counts


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_one_percent_byte_corruption_never_degrades(seed: int) -> None:
    """Regression: at 0.5-1 % corrupted bytes a lost reply counted as a lost link (3 in a row:
    DEGRADED, a safety fault). 60 s at 50 Hz: never DEGRADED, never LOST."""
    wire, m = make()
    connect(wire, m)
    wire.latency_s = 0.002
    wire.to_mcu, wire.to_host = noisy(0.01, seed)
    counts = run_noisy(wire, m, 60.0)
    assert counts == {LinkState.OK: 3000}, counts
    assert m.stats().retries > 300  # the noise was real: ~1 exchange in 4 broken


def test_five_percent_corruption_recovers_by_itself() -> None:
    wire, m = make()
    connect(wire, m)
    wire.latency_s = 0.002
    wire.to_mcu, wire.to_host = noisy(0.05, 7)
    counts = run_noisy(wire, m, 20.0)
    assert counts.get(LinkState.OK, 0) > 0 and counts.get(LinkState.DEGRADED, 0) > 0
    wire.to_mcu = wire.to_host = lambda data: data
    wire.advance(PERIOD_S)
    run_noisy(wire, m, 0.1)
    assert m.state is LinkState.OK and command(wire, m, 0.4).ok
    assert wire.model.duty == fr.applied_duty(4000)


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
    assert m.state is LinkState.OK and wire.model.duty == fr.applied_duty(3000)
    assert m.stats().reconnects == 1


def test_close_zeroes_and_disarms() -> None:
    wire, m = make()
    connect(wire, m)
    assert command(wire, m, 0.7).ok
    wire.drive(m, m.close(wire.now_s))
    assert wire.model.duty == 0 and not wire.model.armed and m.state is LinkState.CLOSED


def test_a_host_stall_is_not_a_lost_link() -> None:
    """The host away for 0.6 s (past lost_after_s) between two calls: the link did not fail,
    the MCU's watchdog did its job; the next call finds NOT_ARMED, not LOST."""
    wire, m = make()
    connect(wire, m)
    assert command(wire, m, 0.3).ok
    wire.advance(0.6)
    st = wire.drive(m, m.command(0.3, wire.now_s)).result
    assert st is not None and st.fault_name == "COMM_TIMEOUT"
    assert m.state is LinkState.NOT_ARMED and m.stats().losses == 0
    wire.advance(PERIOD_S)
    assert command(wire, m, 0.3).ok and m.state is LinkState.OK


def test_late_replies_keep_the_link_out_of_degraded() -> None:
    """Replies that come after the call's budget (a slow, loaded line) are not taken for that
    call, but they show the commands get through: never DEGRADED."""
    wire, m = make()
    connect(wire, m)
    wire.latency_s = 0.015  # every reply after the 12 ms budget, before the next call
    for _ in range(50):
        st = command(wire, m, 0.3)
        assert not st.ok and m.state is LinkState.OK
        wire.advance(PERIOD_S)
    assert wire.model.duty == fr.applied_duty(3000) and m.stats().stale_replies >= 49


def test_expiry_before_the_first_command_is_rearmed_at_once() -> None:
    """connect() armed, then the caller took longer than the MCU timeout to send its first
    command (a slow start-up): nothing was lost (duty 0), so the same call re-arms."""
    wire, m = make()
    connect(wire, m)
    wire.advance(0.3)
    assert wire.model.fault == fr.FaultCode.COMM_TIMEOUT
    st = command(wire, m, 0.3)
    assert st.ok and m.state is LinkState.OK and wire.model.duty == fr.applied_duty(3000)


def test_deactivated_the_link_sends_zero_and_never_arms_until_activated() -> None:
    """activate()/deactivate(): the supervisor's arming decision as the port's lifecycle."""
    wire, m = make()
    connect(wire, m)
    assert command(wire, m, 0.3).ok and wire.model.duty == fr.applied_duty(3000)
    m.deactivate()
    wire.advance(PERIOD_S)
    st = command(wire, m, 0.3)  # a caller's bug: the port keeps zero anyway
    assert not st.ok and st.duty == 0.0 and wire.model.duty == 0 and "deactivated" in (st.error
                                                                                       or "")
    assert command(wire, m, 0.0).ok
    wire.advance(0.3)  # the MCU's watchdog expires: deactivated, it is not re-armed
    for _ in range(5):
        st = command(wire, m, 0.0)
        assert m.state is LinkState.NOT_ARMED and not wire.model.armed
        wire.advance(PERIOD_S)
    m.activate()
    st = command(wire, m, 0.3)
    assert st.ok and m.state is LinkState.OK and wire.model.duty == fr.applied_duty(3000)
