"""The host link against the real firmware ELF running in simavr, paced to real time."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest
import serial

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.link import LinkState, McuLink, McuLinkConfig
from smactl.drivers.mcu.vectors import VECTORS_BOARD_ID, load_vectors
from smactl.sim.devices.simavr_mcu import SimavrMcu
from tests.fixtures_link import (
    NO_REPLY_WAIT_S,
    REPLY_WAIT_S,
    exchange,
    hello_session,
    open_port,
    reply_mismatches,
)

pytestmark = [pytest.mark.simavr, pytest.mark.realtime]

VECTORS = load_vectors()
PERIOD_S = 0.020
PWM_TOLERANCE = 5  # 10-bit PWM: the harness reports the quantised duty, |error| <= 5 (0.05 %)


@pytest.fixture
def links() -> Iterator[list[McuLink]]:
    made: list[McuLink] = []
    yield made
    for link in made:
        link.close()


def connect(sim: SimavrMcu, links: list[McuLink], **cfg: object) -> McuLink:
    # These tests check behaviour, not latency (`python benchmarks/bench_link.py` measures
    # that): a reply
    # that a loaded CI machine delivers after the daemon's 8 ms bound still counts here.
    cfg.setdefault("reply_timeout_s", 0.018)
    cfg.setdefault("command_budget_s", 0.054)
    link = McuLink(sim.link_path, McuLinkConfig(**cfg))  # type: ignore[arg-type]
    links.append(link)
    link.connect()
    return link


def paced(link: McuLink, duty: float, cycles: int) -> list:
    out = []
    for _ in range(cycles):
        t0 = time.monotonic()
        out.append(link.command(duty))
        time.sleep(max(0.0, PERIOD_S - (time.monotonic() - t0)))
    return out


def near(raw: int) -> Callable[[int], bool]:
    return lambda d: abs(d - raw) <= PWM_TOLERANCE


def test_handshake(simavr_factory: Callable[..., SimavrMcu], links: list[McuLink]) -> None:
    sim = simavr_factory(test_build=False)
    link = connect(sim, links)
    assert link.ident is not None and link.ident.protocol_version == fr.PROTOCOL_VERSION
    assert link.ident.channels == 2 and link.ident.timeout_ms == 200  # v4: A and B
    assert link.ident.reset_cause & fr.ResetCause.PORF
    assert link.state is LinkState.OK and sim.duty_raw == 0


@pytest.mark.parametrize("scenario", sorted(VECTORS.scenarios()))
def test_exchange_vectors(simavr_factory: Callable[..., SimavrMcu], scenario: str) -> None:
    sim = simavr_factory(test_build=False, board_id=VECTORS_BOARD_ID)  # the vectors' sessions
    port = open_port(sim.link_path)
    try:
        for step in VECTORS.scenarios()[scenario]:
            got = exchange(port, step.data, NO_REPLY_WAIT_S if step.reply_type == "NONE"
                           else REPLY_WAIT_S)
            assert reply_mismatches(step.reply_type, step.fields, got) == [], step.name
    finally:
        port.close()


def test_duty_at_50hz_reaches_the_pwm_output(
    simavr_factory: Callable[..., SimavrMcu], links: list[McuLink]
) -> None:
    sim = simavr_factory()
    link = connect(sim, links)
    duties = [0.05 + 0.9 * (i % 10) / 9 for i in range(50)]
    ok = 0
    for duty in duties:
        t0 = time.monotonic()
        st = link.command(duty)
        raw = round(duty * fr.DUTY_FULL)
        if st.ok:
            ok += 1
            assert st.duty == fr.applied_duty(raw) / fr.DUTY_FULL  # v2: the applied duty
        assert sim.wait_duty(near(raw), 0.2), (duty, sim.history[-3:], link.stats())
        time.sleep(max(0.0, PERIOD_S - (time.monotonic() - t0)))
    # A reply later than the 8 ms bound (simavr lagging on a busy machine) is a miss; a few are
    # tolerated here, the output check above is the point. The benchmark measures the tail.
    assert ok >= 45, link.stats()
    sent = {round(d * fr.DUTY_FULL) for d in duties} | {0}
    for event in sim.history:
        assert any(abs(event.duty_raw - s) <= PWM_TOLERANCE for s in sent), event


def test_command_watchdog_zeroes_output_and_refuses_until_arm(
    simavr_factory: Callable[..., SimavrMcu], links: list[McuLink]
) -> None:
    sim = simavr_factory()
    link = connect(sim, links, allow_arm=False)  # re-arming is the caller's decision
    assert link.command(0.6).ok
    assert sim.wait_duty(near(6000), 0.1)
    on = sim.history[-1]
    assert sim.wait_duty(lambda d: d == 0, 1.0)  # the host went silent
    off = sim.history[-1]
    # Simulated time from the last frame (the SET_DUTY that set 0.6) to the output off.
    # (pwm lines carry the time of the simulation slice they were seen in: +-0.5 ms)
    assert 0.195 <= (off.t_us - on.t_us) / 1e6 <= 0.200 + PERIOD_S
    for st in paced(link, 0.6, 5):
        assert not st.ok and link.state is LinkState.NOT_ARMED
    assert sim.duty_raw == 0 and sim.history[-1] is off
    st = link.get_status()
    assert st.fault_name == "COMM_TIMEOUT" and not st.armed and st.cmd_timeouts == 1
    assert link.arm().armed
    assert link.command(0.6).ok and sim.wait_duty(near(6000), 0.1)


def test_hardware_watchdog_resets_hung_mcu_and_link_recovers(
    simavr_factory: Callable[..., SimavrMcu], links: list[McuLink]
) -> None:
    sim = simavr_factory(test_build=True)
    link = connect(sim, links)
    paced(link, 0.3, 3)
    assert sim.wait_duty(near(3000), 0.1)
    link.send_test_hang()
    assert sim.wait_for(lambda: bool(sim.resets), 1.0), sim.stderr
    assert sim.wait_duty(lambda d: d == 0, 0.5)
    recovered = False
    for _ in range(100):
        paced(link, 0.3, 1)
        if link.state is LinkState.OK and link.command(0.3).ok:
            recovered = True
            break
    assert recovered, link.stats()
    assert link.stats().mcu_resets == 1
    assert link.ident is not None and link.ident.reset_cause & fr.ResetCause.WDRF
    assert sim.wait_duty(near(3000), 0.1)


def test_normal_build_refuses_test_hang(simavr_factory: Callable[..., SimavrMcu]) -> None:
    sim = simavr_factory(test_build=False)
    port = open_port(sim.link_path)
    try:
        _ident, s = hello_session(port)
        got = exchange(port, s.test_hang(3))  # unknown in a normal build: checked first
        assert got is not None
        assert fr.decode_reply(got) == fr.ErrorReply(fr.ErrorCode.UNKNOWN_CMD, 0x7F)
    finally:
        port.close()


def bad_frames() -> list[bytes]:
    good = fr.encode_set_duty(40, 9000, fr.Auth(0x600DF00D, 40))
    out = [r.data for r in VECTORS.rejects]
    out += [good[:n] for n in range(1, len(good))]  # truncations
    for pos in range(1, len(good)):  # every single bit flip of a SET_DUTY 9000
        for bit in range(8):
            out.append(good[:pos] + bytes((good[pos] ^ (1 << bit),)) + good[pos + 1 :])
    for n in (33, 64, 200, 255):  # oversized
        out.append(bytes((0x7E, n, 41, fr.MsgType.SET_DUTY)) + bytes(40))
    # Garbage, 0x7E included. In bursts of at most 256 bytes: a single write of ~512 bytes or
    # more leaves simavr 1.6's uart_pty deaf for good (its FIFO), which is not the firmware.
    out += [bytes(range(256)), bytes(reversed(range(256)))]
    return out


def test_garbage_truncated_oversized_frames_never_change_output(
    simavr_factory: Callable[..., SimavrMcu],
) -> None:
    sim = simavr_factory()
    port = open_port(sim.link_path)
    try:
        _ident, s = hello_session(port)
        assert exchange(port, s.arm(1)) is not None
        assert exchange(port, s.set_duty(2, 3000)) is not None
        assert sim.wait_duty(near(3000), 0.1)
        before = len(sim.history)
        before_st = fr.decode_reply(exchange(port, s.get_status(3)))  # type: ignore[arg-type]
        seq = 3  # every request a new SEQ (and, v3, the next counter)
        for i, bad in enumerate(bad_frames()):
            port.write(bad)
            # Wire time, then > 5 ms: the MCU drops a half frame before the next one comes.
            time.sleep(len(bad) * 10 / fr.DEFAULT_BAUD + 0.008)
            if i % 10 == 9:  # keep the command watchdog fed with a good frame
                seq = (seq + 1) & 0xFF
                got = exchange(port, s.get_status(seq))
                assert got is not None
                st = fr.decode_reply(got)
                assert isinstance(st, fr.Status) and st.duty == fr.applied_duty(3000) and st.armed
        st = fr.decode_reply(exchange(port, s.get_status((seq + 1) & 0xFF)))  # type: ignore[arg-type]
    finally:
        port.close()
    assert isinstance(st, fr.Status) and isinstance(before_st, fr.Status)
    assert st.duty == fr.applied_duty(3000) and st.armed and st.fault == 0
    assert st.crc_errors > before_st.crc_errors + 50
    assert st.framing_errors > before_st.framing_errors + 4
    assert len(sim.history) == before  # the PWM output never changed


def test_host_survives_harness_killed_and_restarted(
    simavr_factory: Callable[..., SimavrMcu], links: list[McuLink]
) -> None:
    sim = simavr_factory()
    link = connect(sim, links, backoff_max_s=0.5)
    paced(link, 0.4, 3)
    sim.kill()
    for st in paced(link, 0.4, 20):  # no exception, just not ok
        assert not st.ok
    assert link.state is LinkState.LOST
    sim.start()
    recovered = False
    for _ in range(150):
        paced(link, 0.4, 1)
        if link.state is LinkState.OK and link.command(0.4).ok:
            recovered = True
            break
    assert recovered, link.stats()
    assert sim.wait_duty(near(4000), 0.1)
    assert link.stats().reconnects >= 1


def test_busy_port_is_reported(simavr_factory: Callable[..., SimavrMcu]) -> None:
    from smactl.drivers.mcu.link import PortBusyError

    sim = simavr_factory(test_build=False)
    other = serial.Serial(sim.link_path, fr.DEFAULT_BAUD, exclusive=True)
    try:
        with pytest.raises(PortBusyError):
            McuLink(sim.link_path).connect()
    finally:
        other.close()


def test_wrapper_reports_harness_errors(simavr_build: dict, link_dir) -> None:
    from smactl.sim.devices.simavr_mcu import SimavrError

    bad_elf = link_dir / "not-an-elf"
    bad_elf.write_text("hello")
    with pytest.raises(SimavrError, match="exited"):
        SimavrMcu(bad_elf, link_dir / "x", simavr_build["harness"]).start()
    with pytest.raises(SimavrError, match="not found"):
        SimavrMcu(link_dir / "missing.elf", link_dir / "x", simavr_build["harness"]).start()


def test_wrapper_stop_is_clean(simavr_factory: Callable[..., SimavrMcu]) -> None:
    import os

    sim = simavr_factory(test_build=False)
    assert sim.is_running and sim.pty_path and os.path.islink(sim.link_path)
    assert sim.history and sim.history[0].duty_raw == 0
    assert sim.stop() == 0
    assert not sim.is_running and not os.path.lexists(sim.link_path)


@pytest.mark.slow
def test_real_firmware_under_1_percent_corruption(
    simavr_factory: Callable[..., SimavrMcu], fault_proxy_factory: Callable[..., object],
    links: list[McuLink],
) -> None:
    """The C parser and CRC end to end: through 1 % bit flips both ways, every duty the PWM
    output ever showed is one the host sent (duties are multiples of 100, the PWM is within 5)."""
    import random

    from smactl.sim.devices.fault_proxy import HOST_TO_MCU, FaultConfig, FaultProxy

    sim = simavr_factory()
    proxy = fault_proxy_factory(sim.link_path, FaultConfig(corrupt=0.01, seed=4242))
    assert isinstance(proxy, FaultProxy)
    # A generous reply wait: this test is about corrupted bytes, not scheduling, so a reply
    # that a busy machine delivers late must not count as lost (the 8 ms bound is benchmarked).
    link = McuLink(proxy.host_link, McuLinkConfig(lost_after_s=30.0, reply_timeout_s=0.05,
                                                     command_budget_s=0.15))
    links.append(link)
    link.connect()
    rng = random.Random(5)
    ok = 0
    for _ in range(600):
        raw = 100 * rng.randrange(1, 101)
        st = link.command(raw / fr.DUTY_FULL)
        ok += st.ok
        if st.fresh and not st.armed and link.state is LinkState.OK:
            link.arm()
    for event in sim.history:
        r = event.duty_raw % 100
        assert r <= PWM_TOLERANCE or r >= 100 - PWM_TOLERANCE, event
    assert proxy.stats[HOST_TO_MCU].corrupted > 20
    # About 0.99^31 ≈ 73 % of exchanges (8 + 23 bytes at 1 % flips) cross intact: ~440 of 600.
    assert ok > 350 and len(sim.history) > 300
    for _ in range(10):  # the reply itself crosses the proxy: try until one arrives intact
        st = link.get_status()
        if st.fresh:
            break
    assert st.fresh and st.crc_errors + st.framing_errors > 10  # the firmware saw the flips
