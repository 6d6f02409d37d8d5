"""Protocols v2 and v3 against the real firmware ELF in simavr: an echoing line, board identity,
sessions across a reset, the pin at reset, the TX ring's drop counter (the differential test is
test_mcu_differential.py)."""

from __future__ import annotations

import os
import select
import termios
import time
import tty
from collections.abc import Callable, Iterator

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.sim.devices.simavr_mcu import SimavrMcu
from tests.fixtures_link import exchange, hello_session, open_port

pytestmark = [pytest.mark.simavr, pytest.mark.realtime]

ECHO_MARGIN_US = 2000  # the target: output off within timeout_ms + 2 ms of the last command
# One Timer1 period (10-bit fast PWM at 16 MHz: 1024 clocks). A new duty is double-buffered and
# shows on the pin at the next period's start, while the watchdog's off disconnects the pin at
# once: the measured on-to-off time may fall short of the timeout by up to one period (CI saw
# 199 942 us). Two periods of slack still catch a watchdog that fires a millisecond tick early.
PWM_PERIOD_US = 1024 / 16


@pytest.fixture
def raw_fd(request: pytest.FixtureRequest) -> Iterator[Callable[[str], int]]:
    opened: list[int] = []

    def open_raw(path: str) -> int:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        termios.tcflush(fd, termios.TCIOFLUSH)
        time.sleep(0.05)  # as tests.fixtures_link.open_port: let simavr's uart_pty settle
        opened.append(fd)
        return fd

    yield open_raw
    for fd in opened:
        os.close(fd)


def raw_hello(fd: int, seq: int = 1) -> fr.HostSession:
    """HELLO over a raw fd: the session (v3) the later commands carry."""
    os.write(fd, fr.encode_hello(seq))
    frames = fr.FrameParser().feed(read_for(fd, 0.05), 0.0)
    assert frames, "no IDENT for HELLO"
    ident = fr.decode_reply(frames[0])
    assert isinstance(ident, fr.Ident) and ident.session != 0, ident
    return fr.HostSession.from_ident(ident)


def read_for(fd: int, seconds: float) -> bytes:
    got = bytearray()
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            got += os.read(fd, 4096)
    return bytes(got)


def test_echoing_line_turns_the_output_off(
    simavr_factory: Callable[..., SimavrMcu], raw_fd: Callable[[str], int]
) -> None:
    """The host sends ARM and one SET_DUTY, then vanishes while the line loops every byte the
    MCU sends back into it. v1 kept the heater on for ever (each echo fed the watchdog and drew
    an ERROR that was echoed again); v2 ignores reply-typed frames."""
    sim = simavr_factory(test_build=False)
    fd = raw_fd(sim.link_path)
    s = raw_hello(fd)
    os.write(fd, s.arm(2))
    got = read_for(fd, 0.05)
    assert fr.FrameParser().feed(got, 0.0), "no STATUS for ARM"
    os.write(fd, s.set_duty(3, 5000))  # the host's last word
    echoed = 0
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:  # the loop-back: every byte out goes back in
        ready, _, _ = select.select([fd], [], [], 0.005)
        if ready:
            data = os.read(fd, 4096)
            echoed += len(data)
            os.write(fd, data)
    assert echoed >= 27  # the SET_DUTY's STATUS was looped back at least
    on = [e for e in sim.history if e.duty_raw == 5000]
    assert on, sim.history
    off = [e for e in sim.history if e.t_us > on[0].t_us and e.duty_raw == 0]
    assert off, f"output still on with an echoing line: {sim.history[-3:]}"
    # pwm lines carry the simulation slice's time (250 us) and need two agreeing samples;
    # both edges carry the same delay, so the difference is the MCU's: <= 200 ms + 2 ms (and
    # not short of 200 ms by more than the PWM's double buffering, PWM_PERIOD_US above).
    delay_us = off[0].t_us - on[0].t_us
    assert 200_000 - 2 * PWM_PERIOD_US < delay_us <= 200_000 + ECHO_MARGIN_US, delay_us


def test_two_instances_report_their_own_board_ids(
    simavr_factory: Callable[..., SimavrMcu],
) -> None:
    ids = {}
    for name, board_id in (("a", 0x5EED0001), ("b", 0x5EED0002)):
        sim = simavr_factory(test_build=False, name=name, board_id=board_id)
        port = open_port(sim.link_path)
        try:
            got = exchange(port, fr.encode_hello(7))
        finally:
            port.close()
        assert got is not None
        ident = fr.decode_reply(got)
        assert isinstance(ident, fr.Ident) and ident.protocol_version == fr.PROTOCOL_VERSION
        ids[name] = ident.board_id
    assert ids == {"a": 0x5EED0001, "b": 0x5EED0002}


def test_board_id_and_epoch_survive_a_watchdog_reset(
    simavr_factory: Callable[..., SimavrMcu],
) -> None:
    """The id and the boot epoch live in EEPROM: after a reset the first HELLO begins a session
    never used before (the epoch went up), so a frame from before the reset, the ARM included,
    is BAD_SESSION for good, and one replayed after the new HELLO too (v3)."""
    sim = simavr_factory(test_build=True)  # erased EEPROM: the firmware makes its id
    port = open_port(sim.link_path)
    try:
        first, s1 = hello_session(port, 1)
        old_arm = s1.arm(2)
        assert isinstance(fr.decode_reply(exchange(port, old_arm)), fr.Status)  # type: ignore[arg-type]
        old_duty = s1.set_duty(3, 4000)
        assert isinstance(fr.decode_reply(exchange(port, old_duty)), fr.Status)  # type: ignore[arg-type]
        port.write(s1.test_hang(4))
        assert sim.wait_for(lambda: bool(sim.resets), 1.0)
        time.sleep(0.05)
        before_hello = fr.decode_reply(exchange(port, old_arm))  # type: ignore[arg-type]
        second, s2 = hello_session(port, 5)
        replies = [fr.decode_reply(exchange(port, f)) for f in (old_arm, old_duty)]  # type: ignore[arg-type]
        st = fr.decode_reply(exchange(port, s2.get_status(6)))  # type: ignore[arg-type]
    finally:
        port.close()
    assert first.board_id == second.board_id and first.board_id not in (0, 0xFFFFFFFF)
    assert second.reset_cause & fr.ResetCause.WDRF
    assert first.session != second.session
    assert second.session == fr.session_number(first.board_id, 1, 1)  # epoch 0 -> 1 at the reset
    assert before_hello == fr.ErrorReply(fr.ErrorCode.BAD_SESSION, fr.MsgType.ARM)
    assert replies == [fr.ErrorReply(fr.ErrorCode.BAD_SESSION, fr.MsgType.ARM),
                       fr.ErrorReply(fr.ErrorCode.BAD_SESSION, fr.MsgType.SET_DUTY)]
    assert isinstance(st, fr.Status) and not st.armed and st.duty == 0
    assert sim.duty_raw == 0


def test_pin_never_floats_after_the_firmware_starts(
    simavr_factory: Callable[..., SimavrMcu],
) -> None:
    """PB1 is an input only from power-up (or a reset) to the firmware's first instructions:
    .init1 drives it low within a few cycles, before the C runtime. A firmware that left it
    for setup() would float for the C runtime's start (and ~1 s of Optiboot on a real Uno)."""
    sim = simavr_factory(test_build=True)
    port = open_port(sim.link_path)
    try:
        _ident, s = hello_session(port)
        assert exchange(port, s.arm(1)) is not None
        assert exchange(port, s.set_duty(2, 4000)) is not None
        port.write(s.test_hang(3))  # a watchdog reset: the pin floats again, briefly
        assert sim.wait_for(lambda: len(sim.driven) >= 2, 1.5), (sim.driven, sim.resets)
    finally:
        port.close()
    assert len(sim.driven) == 1 + len(sim.resets)
    for d in sim.driven:
        assert d.level == "low" and d.cycles < 32, d  # the reset vector's jmp + 2 instructions
    floats = [e for e in sim.history if e.floating]
    assert [e.t_us for e in floats] == [0], floats  # only the power-up state, before any code
    assert any(e.duty_raw > 0 for e in sim.history)  # the PWM did run in between


def test_tx_ring_overflow_is_counted(
    simavr_factory: Callable[..., SimavrMcu], raw_fd: Callable[[str], int]
) -> None:
    """Ten GET_STATUS in one write: each 14-byte request draws a 27-byte reply, the 63-byte TX
    ring overflows, and every reply that was dropped is counted in STATUS tx_dropped."""
    sim = simavr_factory(test_build=False)
    fd = raw_fd(sim.link_path)
    s = raw_hello(fd)
    burst = b"".join(s.get_status(seq) for seq in range(1, 11))
    os.write(fd, burst)
    got = fr.FrameParser().feed(read_for(fd, 0.1), 0.0)
    os.write(fd, s.get_status(11))
    final = fr.FrameParser().feed(read_for(fd, 0.1), 0.0)
    assert len(final) == 1
    st = fr.decode_reply(final[0])
    assert isinstance(st, fr.Status)
    assert 0 < st.tx_dropped == 10 - len(got), (st, len(got))
    assert st.frames_ok == 12 and st.rx_errors == 0  # HELLO and 11 GET_STATUS


def test_dead_clock_interrupt_lets_the_hardware_watchdog_reset(
    simavr_build: dict, link_dir,
) -> None:
    """loop() feeds the hardware watchdog only when the 1 ms tick has advanced: with Timer0's
    interrupt dead (the harness clears TIMSK0 at 300 ms) the MCU is reset ~250 ms later and
    reports WDRF, instead of running on with a frozen clock (and a frozen command watchdog).
    Bytes keep arriving meanwhile, so loop() keeps waking: a loop that fed the watchdog at every
    pass (v1) would never be reset."""
    sim = SimavrMcu(simavr_build["elf"], link_dir / "clock", simavr_build["harness"],
                    env={"SMACTL_SIMAVR_STOP_TIMER0_MS": "300"})
    sim.start()
    try:
        port = open_port(sim.link_path)
        try:
            deadline = time.monotonic() + 2.0
            while not sim.resets and time.monotonic() < deadline:
                # wakes loop() (no session: BAD_SESSION, and the replies are ignored)
                port.write(fr.encode_get_status(0, fr.Auth(0, 0)))
                time.sleep(0.01)
        finally:
            port.close()
        assert sim.resets, sim.stderr
        reset = sim.resets[0]
        assert 300_000 + 200_000 <= reset.t_us <= 300_000 + 320_000, reset
        time.sleep(0.05)
        port = open_port(sim.link_path)
        try:
            ident = None
            for seq in range(1, 6):  # the firmware reboots; poll as a host does
                got = exchange(port, fr.encode_hello(seq), 0.2)
                if got is not None:
                    ident = fr.decode_reply(got)
                    break
        finally:
            port.close()
        assert isinstance(ident, fr.Ident) and ident.reset_cause & fr.ResetCause.WDRF
    finally:
        sim.stop()
