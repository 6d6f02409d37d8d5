"""McuLink against the virtual MCU over a real pty."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator

import pytest
import serial

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.link import (
    LinkState,
    McuLink,
    McuLinkConfig,
    NoReplyError,
    PortBusyError,
    PortNotFoundError,
    WrongFirmwareError,
    percentile,
)
from smactl.sim.devices.virtual_mcu import McuConfig, VirtualMcu
from tests.link_harness import applied

PERIOD_S = 0.020


def run_until(link: McuLink, duty: float, cond: Callable[[], bool], max_cycles: int) -> int:
    """Command `duty` at 50 Hz until `cond()`; returns the cycles it took (fails if never)."""
    for i in range(max_cycles):
        t0 = time.monotonic()
        link.command(duty)
        if cond():
            return i + 1
        time.sleep(max(0.0, PERIOD_S - (time.monotonic() - t0)))
    raise AssertionError(f"condition not met in {max_cycles} cycles; stats {link.stats()}")


@pytest.fixture
def link_to() -> Iterator[Callable[..., McuLink]]:
    links: list[McuLink] = []

    def make(mcu: VirtualMcu, **cfg: object) -> McuLink:
        link = McuLink(mcu.link_path, McuLinkConfig(**cfg))  # type: ignore[arg-type]
        links.append(link)
        return link

    yield make
    for link in links:
        link.close()


def test_handshake_arms(virtual_mcu: VirtualMcu, link_to: Callable[..., McuLink]) -> None:
    link = link_to(virtual_mcu)
    assert link.state is LinkState.CLOSED
    ident = link.connect()
    assert ident.protocol_version == fr.PROTOCOL_VERSION and ident.channels == fr.CHANNELS == 2
    assert link.state is LinkState.OK
    assert virtual_mcu.status().armed and virtual_mcu.duty == 0.0


def test_commands_at_50hz_reach_the_mcu(
    virtual_mcu: VirtualMcu, link_to: Callable[..., McuLink]
) -> None:
    link = link_to(virtual_mcu)
    link.connect()
    duties = [round(0.01 * (i % 90) + 0.05, 4) for i in range(50)]
    for duty in duties:
        t0 = time.monotonic()
        st = link.command(duty)
        assert st.ok and st.fresh and st.armed, st
        assert st.duty == applied(duty) and virtual_mcu.duty == applied(duty)
        assert st.rtt_s is not None and st.rtt_s <= link.config.command_budget_s
        time.sleep(max(0.0, PERIOD_S - (time.monotonic() - t0)))
    s = link.stats()
    assert s.misses == 0 and s.state is LinkState.OK and s.commands == 50
    assert s.rtt_p50_s is not None and s.rtt_p99_s is not None and s.rtt_p50_s <= s.rtt_p99_s
    assert s.mcu is not None and s.mcu.frames_ok >= 50
    assert [e.duty for e in virtual_mcu.events] == [applied(d) for d in duties]


def test_set_timeout_and_ceiling(
    virtual_mcu_factory: Callable[..., VirtualMcu], link_to: Callable[..., McuLink]
) -> None:
    mcu = virtual_mcu_factory(McuConfig(duty_max=5000))
    link = link_to(mcu, watchdog_timeout_ms=500)
    assert link.connect().duty_max == 5000
    assert mcu.model.timeout_ms == 500
    st = link.command(0.8)
    assert st.ok and st.clamped and st.duty == applied(0.5) and mcu.duty == applied(0.5)


def test_command_watchdog_expiry_is_not_armed_until_allowed(
    virtual_mcu: VirtualMcu, link_to: Callable[..., McuLink]
) -> None:
    """Regression: after the MCU's command watchdog fired (a 0.3 s host stall) the link said OK
    while 584 SET_DUTY in a row got NOT_ARMED and nothing re-armed. Now the state is
    NOT_ARMED, the status says why, and the link re-arms as soon as the caller allows it."""
    link = link_to(virtual_mcu)
    link.connect()
    assert link.command(0.3).ok and virtual_mcu.duty == applied(0.3)
    time.sleep(0.3)  # host stall longer than the MCU's 200 ms command watchdog
    assert virtual_mcu.duty == 0.0
    link.deactivate()
    for _ in range(5):
        st = link.command(0.3)
        assert link.state is LinkState.NOT_ARMED and st.link_state is LinkState.NOT_ARMED
        assert not st.ok and st.fresh and st.duty == 0.0 and virtual_mcu.duty == 0.0
        assert st.fault_name == "COMM_TIMEOUT" and st.cmd_timeouts == 1
        assert st.error is not None and "COMM_TIMEOUT" in st.error
        time.sleep(PERIOD_S)
    link.activate()
    st = link.command(0.3)
    assert st.ok and st.armed and st.fault == 0 and virtual_mcu.duty == applied(0.3)
    assert link.state is LinkState.OK


def test_explicit_arm_after_expiry(
    virtual_mcu: VirtualMcu, link_to: Callable[..., McuLink]
) -> None:
    link = link_to(virtual_mcu, allow_arm=False)
    link.connect()
    assert link.command(0.3).ok
    time.sleep(0.3)
    assert not link.command(0.3).ok and link.state is LinkState.NOT_ARMED
    st = link.arm()
    assert st.armed and st.fault == 0 and link.state is LinkState.OK
    assert link.command(0.3).ok and virtual_mcu.duty == applied(0.3)


def test_command_never_blocks_past_its_budget(
    virtual_mcu_factory: Callable[..., VirtualMcu], link_to: Callable[..., McuLink]
) -> None:
    mcu = virtual_mcu_factory(McuConfig(test_build=True, hw_watchdog_s=30.0))
    link = link_to(mcu, lost_after_s=30.0)
    link.connect()
    link.send_test_hang()
    worst = 0.0
    t_hang = time.monotonic()
    for _ in range(15):
        t0 = time.monotonic()
        st = link.command(0.1)
        worst = max(worst, time.monotonic() - t0)
        assert not st.ok and not st.fresh
        silent_s = time.monotonic() - t_hang
        if silent_s > 0.15:
            assert link.state is LinkState.DEGRADED
        elif silent_s < 0.09:
            assert link.state is LinkState.OK
    assert worst < link.config.command_budget_s + 0.015  # plus scheduling slack
    assert link.stats().misses == 15
    assert 15 * 2 <= link.stats().retries <= 15 * link.config.max_tries  # tries cut by time


def test_hardware_watchdog_reset_and_rehandshake(
    virtual_mcu_factory: Callable[..., VirtualMcu], link_to: Callable[..., McuLink]
) -> None:
    mcu = virtual_mcu_factory(McuConfig(test_build=True))
    link = link_to(mcu)
    link.connect()
    assert link.command(0.2).ok
    link.send_test_hang()
    run_until(link, 0.2, lambda: link.state is LinkState.DEGRADED, 15)
    run_until(link, 0.2, lambda: mcu.resets != [] or mcu.model.reset_cause == 8, 30)
    n = run_until(link, 0.2, lambda: link.command(0.2).ok, 20)
    assert n >= 1 and mcu.duty == applied(0.2)
    assert link.stats().mcu_resets == 1
    assert mcu.model.reset_cause == fr.ResetCause.WDRF


def test_reconnect_after_mcu_restart(
    virtual_mcu: VirtualMcu, link_to: Callable[..., McuLink]
) -> None:
    link = link_to(virtual_mcu)
    link.connect()
    assert link.command(0.4).ok
    virtual_mcu.restart()  # unplug + plug: the old pty vanishes, a new one behind the link
    st = link.command(0.4)
    assert not st.ok and link.state is LinkState.LOST
    cycles = run_until(link, 0.4, lambda: link.state is LinkState.OK, 100)
    assert link.command(0.4).ok and virtual_mcu.duty == applied(0.4)
    assert link.stats().reconnects == 1
    assert cycles < 50


def test_reconnect_after_port_gone_for_a_while(
    virtual_mcu: VirtualMcu, link_to: Callable[..., McuLink]
) -> None:
    link = link_to(virtual_mcu, backoff_max_s=0.4)
    link.connect()
    virtual_mcu.stop()
    for _ in range(30):  # 0.6 s with no port at all: back-off, never an exception
        st = link.command(0.4)
        assert not st.ok
        time.sleep(PERIOD_S)
    assert link.state is LinkState.LOST
    virtual_mcu.reset(fr.ResetCause.PORF)
    virtual_mcu.start()
    run_until(link, 0.4, lambda: link.state is LinkState.OK, 100)
    assert link.command(0.4).ok


def test_mcu_reset_on_same_port_is_detected(
    virtual_mcu: VirtualMcu, link_to: Callable[..., McuLink]
) -> None:
    link = link_to(virtual_mcu)
    link.connect()
    assert link.command(0.5).ok
    time.sleep(0.05)
    virtual_mcu.reset(fr.ResetCause.EXTRF)
    assert virtual_mcu.duty == 0.0
    link.deactivate()
    st = link.command(0.5)
    assert not st.ok and link.state is LinkState.NOT_ARMED and virtual_mcu.duty == 0.0
    assert link.stats().mcu_resets == 1
    link.activate()
    run_until(link, 0.5, lambda: link.state is LinkState.OK, 3)  # re-armed once allowed
    assert link.command(0.5).ok and virtual_mcu.duty == applied(0.5)
    assert link.stats().mcu_resets == 1


def test_connect_polls_hello_through_bootloader(
    virtual_mcu_factory: Callable[..., VirtualMcu], link_to: Callable[..., McuLink]
) -> None:
    mcu = virtual_mcu_factory(McuConfig(boot_delay_s=1.0))
    mcu.reset(fr.ResetCause.EXTRF)  # as if DTR had just reset it
    t0 = time.monotonic()
    link = link_to(mcu)
    link.connect()
    assert time.monotonic() - t0 >= 0.9
    assert link.command(0.1).ok


def test_close_zeroes_and_disarms(virtual_mcu: VirtualMcu) -> None:
    link = McuLink(virtual_mcu.link_path)
    link.connect()
    assert link.command(0.7).ok
    link.close()
    assert virtual_mcu.duty == 0.0 and not virtual_mcu.status().armed
    assert virtual_mcu.status().fault == 0
    assert link.state is LinkState.CLOSED


def test_bad_duty_is_refused(virtual_mcu: VirtualMcu, link_to: Callable[..., McuLink]) -> None:
    link = link_to(virtual_mcu)
    link.connect()
    for bad in (float("nan"), -0.1, 1.5, float("inf")):
        with pytest.raises(ValueError, match="duty"):
            link.command(bad)


def test_error_port_not_found(tmp_path) -> None:
    link = McuLink(str(tmp_path / "no-such-port"))
    with pytest.raises(PortNotFoundError, match=r"not found.*serial ports present"):
        link.connect()


def test_error_dangling_symlink_is_not_found(virtual_mcu: VirtualMcu) -> None:
    path = virtual_mcu.link_path
    virtual_mcu.stop()
    os.symlink("/dev/pts/999999", path)
    with pytest.raises(PortNotFoundError):
        McuLink(path).connect()
    os.unlink(path)


def test_error_port_busy(virtual_mcu: VirtualMcu) -> None:
    other = serial.Serial(virtual_mcu.link_path, 115200, exclusive=True)
    try:
        with pytest.raises(PortBusyError, match=r"busy.*ModemManager"):
            McuLink(virtual_mcu.link_path).connect()
    finally:
        other.close()


def test_error_wrong_protocol_version(virtual_mcu_factory: Callable[..., VirtualMcu]) -> None:
    mcu = virtual_mcu_factory(McuConfig(protocol_version=1))
    link = McuLink(mcu.link_path)
    with pytest.raises(WrongFirmwareError, match=r"wrong firmware or protocol version.*1"):
        link.connect()
    assert link.state is LinkState.CLOSED
    assert not mcu.status().armed


def test_error_no_reply(tmp_path) -> None:
    master, slave = os.openpty()  # a port nobody answers on
    try:
        path = tmp_path / "mute"
        os.symlink(os.ttyname(slave), path)
        link = McuLink(str(path), McuLinkConfig(connect_timeout_s=0.3))
        t0 = time.monotonic()
        with pytest.raises(NoReplyError, match="no reply to HELLO"):
            link.connect()
        assert time.monotonic() - t0 < 1.0
    finally:
        os.close(master)
        os.close(slave)


def test_error_permission_denied(virtual_mcu: VirtualMcu) -> None:
    """As an unprivileged user (root bypasses file permissions), opening the pty is denied."""
    if os.geteuid() != 0:
        pytest.skip("needs root to switch to an unprivileged user")
    os.chmod(virtual_mcu.slave_path, 0o600)
    code = (
        "import os, sys\n"
        "from smactl.drivers.mcu.link import McuLink, PortPermissionError\n"
        "os.setgid(65534); os.setuid(65534)\n"
        "try:\n"
        f"    McuLink({virtual_mcu.slave_path!r}).connect()\n"
        "except PortPermissionError as e:\n"
        "    print(e); sys.exit(0)\n"
        "sys.exit(1)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=30, cwd="/")
    if "Permission denied" in out.stderr and "drivers" not in out.stderr:
        pytest.skip(f"unprivileged user cannot run the venv: {out.stderr[-200:]}")
    assert out.returncode == 0, out.stderr
    assert "dialout" in out.stdout


def test_percentile() -> None:
    assert percentile([3.0, 1.0, 2.0], 50) == 2.0
    assert percentile(list(map(float, range(1, 101))), 99) == 99.0
    assert percentile([5.0], 99) == 5.0


def test_bench_link_virtual_runs() -> None:
    from benchmarks.bench_link import bench_link

    result = bench_link("virtual", n=25)
    assert result["kind"] == "virtual" and result["n"] == 25
    assert result["replies"] + result["misses"] == 25
    assert result["rtt_p50_ms"] <= result["rtt_p99_ms"] <= result["rtt_max_ms"]
