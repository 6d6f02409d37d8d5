"""The fault-injection proxy, and McuLink through it (1 % byte corruption, 10 000 commands)."""

from __future__ import annotations

import bisect
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.link import LinkState, McuLink, McuLinkConfig
from smactl.drivers.mcu.vectors import load_vectors
from smactl.sim.devices.fault_proxy import (
    HOST_TO_MCU,
    MCU_TO_HOST,
    FaultConfig,
    FaultProxy,
    _Lane,
    apply_faults,
)
from smactl.sim.devices.virtual_mcu import VirtualMcu
from tests.fixtures_link import exchange, open_port, reply_mismatches
from tests.link_harness import applied

SCENARIOS = load_vectors().scenarios()


def run_lane(data: bytes, cfg: FaultConfig, now_s: float = 0.0) -> tuple[_Lane, bytes]:
    lane = _Lane(HOST_TO_MCU, True)
    apply_faults(data, now_s, lane, cfg, random.Random(cfg.seed))
    return lane, bytes(b for _, b in lane.queue)


def test_no_faults_is_identity() -> None:
    data = bytes(range(256)) * 4
    lane, out = run_lane(data, FaultConfig())
    assert out == data and lane.stats.bytes_in == len(data)


def test_faults_are_seeded_and_near_their_rates() -> None:
    data = bytes(20000)
    cfg = FaultConfig(drop=0.02, corrupt=0.05, duplicate=0.03, seed=7)
    lane1, out1 = run_lane(data, cfg)
    _, out2 = run_lane(data, cfg)
    assert out1 == out2
    _, out3 = run_lane(data, FaultConfig(drop=0.02, corrupt=0.05, duplicate=0.03, seed=8))
    assert out3 != out1
    st = lane1.stats
    assert 300 <= st.dropped <= 500 and 850 <= st.corrupted <= 1150 and 480 <= st.duplicated <= 720
    # A corrupted zero byte has exactly one bit set.
    assert all(bin(b).count("1") == 1 for b in out1 if b)
    assert len(out1) == len(data) - st.dropped + st.duplicated


def test_delay_keeps_order() -> None:
    data = bytes(range(200))
    lane, out = run_lane(data, FaultConfig(delay=0.1, delay_s=0.01, seed=3), now_s=1.0)
    assert out == data
    times = [t for t, _ in lane.queue]
    assert times == sorted(times) and times[-1] == pytest.approx(1.01)
    assert lane.stats.delayed > 5


def test_inactive_direction_passes_untouched() -> None:
    lane = _Lane(MCU_TO_HOST, False)
    apply_faults(bytes(1000), 0.0, lane, FaultConfig(drop=1.0), random.Random(0))
    assert len(lane.queue) == 1000


def test_bad_rates_rejected() -> None:
    with pytest.raises(ValueError, match="drop"):
        FaultConfig(drop=1.5)
    with pytest.raises(ValueError, match="direction"):
        FaultConfig(directions=("sideways",))


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_vectors_through_a_clean_proxy(
    virtual_mcu_factory: Callable[..., VirtualMcu],
    fault_proxy_factory: Callable[..., FaultProxy],
    scenario: str,
) -> None:
    mcu = virtual_mcu_factory()
    proxy = fault_proxy_factory(mcu.link_path)
    port = open_port(proxy.host_link)
    try:
        for step in SCENARIOS[scenario]:
            got = exchange(port, step.data)
            assert reply_mismatches(step.reply_type, step.fields, got) == [], step.name
    finally:
        port.close()


def test_duplicate_and_delay_reach_the_other_side(
    virtual_mcu: VirtualMcu, fault_proxy_factory: Callable[..., FaultProxy]
) -> None:
    cfg = FaultConfig(duplicate=1.0, directions=(MCU_TO_HOST,))
    proxy = fault_proxy_factory(virtual_mcu.link_path, cfg)
    port = open_port(proxy.host_link)
    try:
        port.write(fr.encode_hello(5))
        n = 2 * (len(fr.encode_hello(5)) + fr.IDENT_LEN)
        deadline = time.monotonic() + 1.0
        got = b""
        while len(got) < n and time.monotonic() < deadline:
            got += port.read(100)
        expected = fr.encode_reply(5, virtual_mcu.model.ident())  # the session HELLO began
        assert got == bytes(b for b in expected for _ in range(2))
    finally:
        port.close()


@pytest.mark.realtime  # wall-clock bounds: seen at 0.5+ s on a loaded 2-core machine
def test_link_degrades_when_replies_are_dropped(
    virtual_mcu: VirtualMcu, fault_proxy_factory: Callable[..., FaultProxy]
) -> None:
    proxy = fault_proxy_factory(virtual_mcu.link_path)
    link = McuLink(proxy.host_link, McuLinkConfig(lost_after_s=30.0))
    link.connect()
    try:
        assert link.command(0.25).ok
        proxy.set_config(FaultConfig(drop=1.0, directions=(MCU_TO_HOST,)))
        t0 = time.monotonic()
        while link.state is LinkState.OK and time.monotonic() - t0 < 5.0:
            st = link.command(0.3)
            time.sleep(0.02)
        # DEGRADED after half the MCU's 200 ms command timeout of silence, not per miss (the
        # upper bound is generous: a loaded machine delays the loop, not the rule)
        assert not st.ok and link.state is LinkState.DEGRADED
        assert 0.09 <= time.monotonic() - t0 <= 1.5
        assert virtual_mcu.duty == applied(0.3)  # commands still arrive; only the replies are lost
    finally:
        link.close()


def test_proxy_reopens_a_restarted_mcu(
    virtual_mcu: VirtualMcu, fault_proxy_factory: Callable[..., FaultProxy]
) -> None:
    proxy = fault_proxy_factory(virtual_mcu.link_path)
    link = McuLink(proxy.host_link)
    link.connect()
    try:
        virtual_mcu.restart()
        ok = False
        for _ in range(100):
            if link.command(0.2).ok:
                ok = True
                break
            time.sleep(0.02)
        assert ok and proxy.mcu_reopens >= 1 and virtual_mcu.duty == applied(0.2)
        assert link.stats().session_losses == 1  # v3: the rebooted MCU has no session
    finally:
        link.close()


STAMP_SLACK_S = 0.02


@pytest.mark.slow
def test_10000_commands_under_1_percent_corruption(
    virtual_mcu: VirtualMcu, fault_proxy_factory: Callable[..., FaultProxy]
) -> None:
    """Bit flips at 1 % of bytes both ways: the MCU never applies a duty the host did not send,
    and the host never reports a status for a duty other than the one it sent."""
    proxy = fault_proxy_factory(virtual_mcu.link_path, FaultConfig(corrupt=0.01, seed=12345))
    link = McuLink(proxy.host_link, McuLinkConfig(reply_timeout_s=0.003, lost_after_s=30.0))
    link.connect()
    rng = random.Random(99)
    sent: list[tuple[float, float]] = []  # (time.monotonic() before the send, duty)
    ok = 0
    try:
        for _ in range(10_000):
            duty = rng.randrange(1, fr.DUTY_FULL + 1) / fr.DUTY_FULL
            sent.append((time.monotonic(), duty))
            st = link.command(duty)
            if st.ok:
                ok += 1
                assert st.fresh and st.duty == applied(duty)
            if not st.armed and st.fresh and link.state is LinkState.OK:
                link.arm()  # a corrupted stream may starve the command watchdog: re-arm
    finally:
        link.close()
    # Every duty the MCU applied is one of the last few the host had sent by then (a corrupted
    # frame accepted would show a value never sent, or sent long before: 3 in 10 000 chances).
    times = [t for t, _ in sent]
    applied_events = [e for e in virtual_mcu.events if e.duty != 0.0]
    # The virtual MCU stamps the bytes of a read with the time select() woke it, before the
    # read: on a loaded machine bytes sent just after that instant are in the same read, so the
    # window reaches STAMP_SLACK_S past the event's stamp (seen in CI with another pytest
    # session busy beside this one: a duty applied at a stamp before its command was sent).
    for event in applied_events:
        i = bisect.bisect_right(times, event.t_s)
        j = bisect.bisect_right(times, event.t_s + STAMP_SLACK_S)
        recent = {applied(d) for _, d in sent[max(0, i - 3) : j]}
        assert event.duty in recent, (event, sent[max(0, i - 3) : j])
    mcu_status = virtual_mcu.status()
    stats = link.stats()
    h2m, m2h = proxy.stats[HOST_TO_MCU], proxy.stats[MCU_TO_HOST]
    assert h2m.corrupted > 500 and m2h.corrupted > 1000  # the test really corrupted things
    assert mcu_status.crc_errors + mcu_status.framing_errors > 300
    assert stats.crc_errors + stats.framing_errors > 500
    assert ok > 6000  # ~0.99**32 of the exchanges survive intact
    assert len(applied_events) > 5000


def test_cli_main_runs_and_stops(virtual_mcu: VirtualMcu, link_dir) -> None:
    host = str(link_dir / "cli-host")
    proc = subprocess.Popen(
        [sys.executable, "-m", "smactl", "proxy", "--mcu", virtual_mcu.link_path,
         "--link", host, "--corrupt", "0", "--seed", "1"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith("proxy ")
        link = McuLink(host)
        link.connect()
        assert link.command(0.1).ok
        link.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=5)
    assert proc.returncode == 0
    assert "host_to_mcu" in out and not os.path.exists(host)


@pytest.mark.slow
def test_heavy_noise_then_clean_recovers_by_itself(
    virtual_mcu: VirtualMcu, fault_proxy_factory: Callable[..., FaultProxy]
) -> None:
    """5 % of bytes corrupted both ways for 3 s: commands often cannot get through; the link
    says so (DEGRADED/LOST, never OK for a duty the MCU does not apply) and, once the noise
    stops, is OK again by itself within a second."""
    proxy = fault_proxy_factory(virtual_mcu.link_path)
    link = McuLink(proxy.host_link)
    link.connect()
    try:
        proxy.set_config(FaultConfig(corrupt=0.05, seed=5))
        seen: set[LinkState] = set()
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            t0 = time.monotonic()
            st = link.command(0.35)
            seen.add(link.state)
            if st.ok:
                assert st.fresh and virtual_mcu.duty == applied(0.35)
            time.sleep(max(0.0, 0.02 - (time.monotonic() - t0)))
        assert seen - {LinkState.OK}, seen  # the noise was heavy enough to show
        proxy.set_config(FaultConfig())
        t_clean = time.monotonic()
        while link.state is not LinkState.OK or not link.command(0.35).ok:
            assert time.monotonic() - t_clean < 1.0, link.stats()
            link.command(0.35)
            time.sleep(0.02)
        assert virtual_mcu.duty == applied(0.35)
    finally:
        link.close()
