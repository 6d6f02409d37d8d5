"""The virtual MCU: the pure model, and the pty server through pyserial (the real path)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.vectors import load_vectors
from smactl.sim.devices.virtual_mcu import McuConfig, McuModel, VirtualMcu
from tests.fixtures_link import NO_REPLY_WAIT_S, REPLY_WAIT_S, exchange, open_port, reply_mismatches

SCENARIOS = load_vectors().scenarios()


def model_exchange(model: McuModel, request: bytes, now_s: float) -> fr.Reply | None:
    out = model.receive(request, now_s)
    frames = fr.FrameParser().feed(out, now_s)
    assert len(frames) <= 1
    return fr.decode_reply(frames[0]) if frames else None


def hello(model: McuModel, now_s: float = 0.0) -> fr.HostSession:
    """HELLO: the session every later command of the test carries (v3)."""
    ident = model_exchange(model, fr.encode_hello(0), now_s)
    assert isinstance(ident, fr.Ident) and ident.session != 0
    return fr.HostSession.from_ident(ident)


# --- pure model ---------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_model_passes_exchange_vectors(scenario: str) -> None:
    model = McuModel(now_s=0.0)
    for i, step in enumerate(SCENARIOS[scenario]):
        out = model.receive(step.data, 0.001 * (i + 1))
        frames = fr.FrameParser().feed(out, 0.0)
        got = frames[0] if frames else None
        assert got is None or got.seq == step.data[2]
        assert reply_mismatches(step.reply_type, step.fields, got) == [], step.name


def test_model_command_watchdog() -> None:
    model = McuModel(now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    st = model_exchange(model, s.set_duty(2, 4000), 0.010)
    assert isinstance(st, fr.Status) and st.duty == fr.applied_duty(4000) == 4004
    # As the firmware's 1 ms clock: the SET_DUTY landed in ms 10; the watchdog trips when the
    # clock has advanced by more than 200 ticks, i.e. at ms 211.
    model.tick(0.2109)
    assert model.duty == 4004 and model.armed
    model.tick(0.211)
    assert model.duty == 0 and not model.armed and model.fault == fr.FaultCode.COMM_TIMEOUT
    err = model_exchange(model, s.set_duty(3, 4000), 0.3)
    assert err == fr.ErrorReply(fr.ErrorCode.NOT_ARMED, fr.MsgType.SET_DUTY)
    st = model_exchange(model, s.get_status(4), 0.31)
    assert isinstance(st, fr.Status) and st.cmd_timeouts == 1 and st.fault_latched
    st = model_exchange(model, s.arm(5), 0.32)
    assert isinstance(st, fr.Status) and st.armed and st.fault == 0 and st.duty == 0


@pytest.mark.parametrize(
    "request_",
    [
        fr.encode(3, 0x33),  # UNKNOWN_CMD
        fr.encode(3, fr.MsgType.SET_DUTY, b"\x01"),  # BAD_LENGTH
        fr.encode_set_duty(3, 10001, fr.Auth(1, 3)),  # BAD_ARG
        fr.encode_set_duty(3, 500, fr.Auth(1, 2)),  # STALE (the counter of the last command)
        fr.encode_set_duty(3, 500, fr.Auth(2, 3)),  # BAD_SESSION
        fr.encode_reply(3, fr.Status(1, 0, 0, 1, 1, 0, 0, 0, 1)),  # an echoed reply
    ],
    ids=["unknown", "bad_length", "bad_arg", "stale", "bad_session", "echoed_reply"],
)
def test_model_only_accepted_commands_feed_watchdog(request_: bytes) -> None:
    model = McuModel(now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    model_exchange(model, s.set_duty(2, 100), 0.0)
    model.receive(request_, 0.15)
    model.tick(0.202)
    assert not model.armed and model.duty == 0 and model.fault == fr.FaultCode.COMM_TIMEOUT


def test_model_accepted_command_feeds_watchdog() -> None:
    model = McuModel(now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    model_exchange(model, s.set_duty(2, 100), 0.0)
    model_exchange(model, s.get_status(3), 0.15)
    model.tick(0.30)
    assert model.armed and model.duty == fr.applied_duty(100)


def test_model_echoing_line_turns_output_off() -> None:
    """Every reply looped back (an echoing line, no host): the output goes off on time."""
    model = McuModel(now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    pending = model.receive(s.set_duty(2, 5000), 0.001)
    t = 0.001
    while pending and t < 1.0:
        t += 0.001
        pending = model.receive(pending, t)
    model.tick(0.2019)  # the SET_DUTY landed in ms 1: off when the clock reaches 202
    assert model.duty == 5000
    model.tick(0.202)
    assert model.duty == 0 and model.fault == fr.FaultCode.COMM_TIMEOUT
    assert model.status(0.3).frames_ok == 3  # HELLO, ARM, SET_DUTY


def test_model_duplicate_and_replayed_seq_change_nothing() -> None:
    model = McuModel(now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    old = s.set_duty(2, 8000)
    model_exchange(model, old, 0.01)
    model_exchange(model, s.set_duty(3, 2000), 0.02)
    for t in (0.03, 0.04):
        assert model_exchange(model, old, t) == fr.ErrorReply(fr.ErrorCode.STALE, 2)
    assert model.duty == fr.applied_duty(2000)
    same_ctr = fr.encode_set_duty(3, 9000, fr.Auth(s.session, s.ctr))
    assert model_exchange(model, same_ctr, 0.05) == fr.ErrorReply(5, 2)
    assert model.duty == fr.applied_duty(2000)


def test_model_bad_crc_does_not_refresh_watchdog() -> None:
    model = McuModel(now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    bad = bytearray(s.get_status(2))
    bad[-1] ^= 1
    assert model.receive(bytes(bad), 0.15) == b""
    model.tick(0.201)
    assert not model.armed
    assert model.status(0.21).crc_errors == 1


def test_model_duty_ceiling_clamps() -> None:
    model = McuModel(McuConfig(duty_max=6000), now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    st = model_exchange(model, s.set_duty(2, 9000), 0.001)
    # 6000 is 614.4 of 1024 steps: 614 applied, 59.96 % reported, never above the ceiling
    assert isinstance(st, fr.Status) and st.duty == 5996 and st.clamped
    st = model_exchange(model, s.arm(3), 0.002)
    assert isinstance(st, fr.Status) and not st.clamped  # ARM clears CLAMPED
    model_exchange(model, s.set_duty(4, 9000), 0.003)
    st = model_exchange(model, s.set_duty(5, 5000), 0.004)
    assert isinstance(st, fr.Status) and st.duty == 5000 and not st.clamped


def test_model_ceiling_between_pwm_steps() -> None:
    model = McuModel(McuConfig(duty_max=6005), now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    st = model_exchange(model, s.set_duty(2, 6005), 0.001)
    assert isinstance(st, fr.Status) and st.duty == 5996 and not st.clamped
    st = model_exchange(model, s.set_duty(3, 3), 0.002)
    assert isinstance(st, fr.Status) and st.duty == 0 and model.ticks == 0


def test_model_disarm_keeps_latched_fault() -> None:
    model = McuModel(now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    model.tick(0.5)
    st = model_exchange(model, s.disarm(2), 0.6)
    assert isinstance(st, fr.Status) and st.fault == fr.FaultCode.COMM_TIMEOUT and not st.armed


def test_model_tx_ring_drops_and_counts() -> None:
    """Eight GET_STATUS in one write: replies (27 bytes) outgrow the requests (6 bytes) on a
    63-byte ring; what does not fit is dropped whole and counted."""
    model = McuModel(now_s=0.0)
    s = hello(model)
    burst = b"".join(s.get_status(k) for k in range(1, 9))
    out = model.receive(burst, 0.01)
    got = fr.FrameParser().feed(out, 0.0)
    st = model.status(0.1)
    assert st.tx_dropped > 0 and len(got) + st.tx_dropped == 8
    assert all(f.encode() in out for f in got) and len(out) == 29 * len(got)


def test_model_ident_board_id() -> None:
    model = McuModel(McuConfig(board_id=0xCAFE0001), now_s=0.0)
    s = hello(model)
    ident = model_exchange(model, fr.encode_hello(1), 0.0)
    assert isinstance(ident, fr.Ident) and ident.board_id == 0xCAFE0001
    assert ident.protocol_version == fr.PROTOCOL_VERSION == 4
    assert ident.session == fr.session_number(0xCAFE0001, 0, 2) != s.session
    assert ident.fault == 0


def test_model_timeout_rescan_finds_frame_behind_false_start() -> None:
    model = McuModel(now_s=0.0)
    out = model.receive(bytes((0x7E, 20)) + fr.encode_hello(9), 0.0)
    assert out == b""
    out = model.tick(0.010)
    frames = fr.FrameParser().feed(out, 0.0)
    assert [f.seq for f in frames] == [9] and model.status(0.01).framing_errors == 1


def test_model_test_hang_only_in_test_build() -> None:
    normal = McuModel(now_s=0.0)
    s = hello(normal)
    err = model_exchange(normal, s.test_hang(1), 0.0)
    assert err == fr.ErrorReply(fr.ErrorCode.UNKNOWN_CMD, fr.MsgType.TEST_HANG)


def test_model_hardware_watchdog_resets_hung_mcu() -> None:
    model = McuModel(McuConfig(test_build=True), now_s=0.0)
    s = hello(model)
    model_exchange(model, s.arm(1), 0.0)
    model_exchange(model, s.set_duty(2, 3000), 0.0)
    assert model_exchange(model, s.test_hang(3), 0.05) is None
    assert model_exchange(model, fr.encode_hello(4), 0.1) is None  # spinning: deaf
    model.tick(0.29)
    assert model.duty == fr.applied_duty(3000)  # the PWM keeps running until the reset
    model.tick(0.30)
    assert model.duty == 0 and not model.armed
    ident = model_exchange(model, fr.encode_hello(5), 0.31)
    assert isinstance(ident, fr.Ident) and ident.reset_cause == fr.ResetCause.WDRF
    # the reboot's epoch is one up: a session number never seen before the reset
    assert ident.fault == fr.FaultCode.WATCHDOG_RESET
    assert ident.session == fr.session_number(model.config.board_id, 1, 1) != s.session
    s = fr.HostSession.from_ident(ident)
    st = model_exchange(model, s.set_duty(6, 100), 0.32)
    assert st == fr.ErrorReply(fr.ErrorCode.NOT_ARMED, fr.MsgType.SET_DUTY)
    st = model_exchange(model, s.get_status(7), 0.33)
    assert isinstance(st, fr.Status) and st.fault == fr.FaultCode.WATCHDOG_RESET
    assert st.uptime_ms < 100


def test_model_uptime_and_boot_delay() -> None:
    model = McuModel(McuConfig(boot_delay_s=1.5), now_s=10.0)
    assert model_exchange(model, fr.encode_hello(1), 11.0) is None  # bootloader
    s = hello(model, 11.55)
    st = model_exchange(model, s.get_status(2), 11.6)
    assert isinstance(st, fr.Status) and 1599 <= st.uptime_ms <= 1600


# --- pty server through pyserial ----------------------------------------------------------


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_pty_passes_exchange_vectors(
    virtual_mcu_factory: Callable[..., VirtualMcu], scenario: str
) -> None:
    mcu = virtual_mcu_factory()
    port = open_port(mcu.link_path)
    try:
        for step in SCENARIOS[scenario]:
            wait_s = NO_REPLY_WAIT_S if step.reply_type == "NONE" else REPLY_WAIT_S
            got = exchange(port, step.data, wait_s)
            assert reply_mismatches(step.reply_type, step.fields, got) == [], step.name
    finally:
        port.close()


def test_pty_is_raw_and_symlinked(virtual_mcu: VirtualMcu) -> None:
    assert os.path.islink(virtual_mcu.link_path)
    assert os.path.realpath(virtual_mcu.link_path) == virtual_mcu.slave_path
    port = open_port(virtual_mcu.link_path)
    try:
        # Bytes with line-discipline meaning (CR, ^C, ^D, XON, XOFF, LF) must pass untouched,
        # and nothing may be echoed: exactly the two ERROR replies come back.
        requests = [fr.Frame(0x0D, 2, b"\x03\x04\x0d\x11\x13\x0a\x03\x04\x00\x00"),
                    fr.Frame(0x11, 2, b"\x13\x0a\x0d\x0d\x03\x04\x11\x13\x00\x00")]
        port.write(b"".join(f.encode() for f in requests))
        expected = b"".join(  # no HELLO yet: no session
            fr.encode_reply(f.seq, fr.ErrorReply(fr.ErrorCode.BAD_SESSION, 2)) for f in requests
        )
        got = b""
        deadline = time.monotonic() + 0.5
        while len(got) < len(expected) and time.monotonic() < deadline:
            got += port.read(100)
        time.sleep(0.02)
        got += port.read(100)
        assert got == expected
    finally:
        port.close()


def test_pty_duty_events_and_watchdog(virtual_mcu: VirtualMcu) -> None:
    seen: list[tuple[float, float]] = []
    virtual_mcu.on_duty = lambda t, d: seen.append((t, d))
    port = open_port(virtual_mcu.link_path)
    try:
        ident = exchange(port, fr.encode_hello(0))
        assert ident is not None
        s = fr.HostSession.from_ident(fr.decode_reply(ident))  # type: ignore[arg-type]
        assert exchange(port, s.arm(1)) is not None
        t0 = time.monotonic()
        assert exchange(port, s.set_duty(2, 2500)) is not None
        assert virtual_mcu.duty == 0.25
        event = virtual_mcu.duty_queue.get(timeout=1.0)
        assert event.duty == 0.25 and t0 <= event.t_s <= time.monotonic()
        off = virtual_mcu.duty_queue.get(timeout=1.0)  # the 200 ms command watchdog
        assert off.duty == 0.0
        assert 0.195 <= off.t_s - event.t_s <= 0.260
        assert [d for _, d in seen] == [0.25, 0.0]
        reply = exchange(port, s.set_duty(3, 2500))
        assert reply is not None
        assert fr.decode_reply(reply) == fr.ErrorReply(fr.ErrorCode.NOT_ARMED, 2)
    finally:
        port.close()


def test_pty_restart_makes_a_new_pty_behind_the_same_link(virtual_mcu: VirtualMcu) -> None:
    old = virtual_mcu.slave_path
    port = open_port(virtual_mcu.link_path)
    try:
        assert exchange(port, fr.encode_hello(1)) is not None
        virtual_mcu.restart()
        assert os.path.realpath(virtual_mcu.link_path) != old
        with pytest.raises(OSError):  # SerialException is an OSError subclass
            port.write(fr.encode_hello(2))
            time.sleep(0.05)
            port.read(100)
    finally:
        port.close()
    port = open_port(virtual_mcu.link_path)
    try:
        assert exchange(port, fr.encode_hello(3)) is not None
    finally:
        port.close()
