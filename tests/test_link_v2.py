"""Protocols v2 and v3 on the host side: version refusal, board identity, freshness (STALE)."""

from __future__ import annotations

import itertools
import struct
import time
from collections.abc import Callable, Iterator

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.link import (
    LinkState,
    McuLink,
    McuLinkConfig,
    WrongBoardError,
    WrongFirmwareError,
)
from smactl.drivers.mcu.machine import LinkMachine
from smactl.sim.devices.virtual_mcu import McuConfig, McuModel, VirtualMcu
from tests.link_harness import Wire, applied, command, connect

PERIOD_S = 0.020
BOARD_A = 0x1A2B3C4D
BOARD_B = 0x5E6F7081


@pytest.fixture
def links() -> Iterator[list[McuLink]]:
    made: list[McuLink] = []
    yield made
    for link in made:
        link.close()


def paced(link: McuLink, duty: float, seconds: float) -> list[LinkState]:
    states = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        t0 = time.monotonic()
        link.command(duty)
        states.append(link.state)
        time.sleep(max(0.0, PERIOD_S - (time.monotonic() - t0)))
    return states


# --- protocol version ---------------------------------------------------------------------


@pytest.mark.parametrize("old", [
    struct.pack("<BBBBHHB", 1, 0, 1, 1, 200, 10000, 1),  # v1: 9 bytes
    struct.pack("<BBBBHHBI", 2, 0, 2, 1, 200, 10000, 1, 0x5EED0001),  # v2: 13 bytes
], ids=["v1", "v2"])
def test_older_firmware_is_refused_with_what_to_flash(old: bytes) -> None:
    """A v1 or v2 firmware answers HELLO with its shorter IDENT: refused by its version byte,
    not a silent 'no reply' (nor a v2 board armed by a v3 host)."""
    m = LinkMachine(McuLinkConfig(), "/dev/ttyACM0")
    m.start(0.0)
    step = m.recover(0.05, 0.0)
    seq = step.send[2]
    with pytest.raises(WrongFirmwareError) as err:
        m.receive(fr.encode(seq, fr.MsgType.IDENT, old), 0.001)
    msg = str(err.value)
    assert f"protocol version {old[0]}" in msg and f"version {fr.PROTOCOL_VERSION}" in msg
    assert "make -C firmware upload PORT=/dev/ttyACM0" in msg


def test_other_protocol_version_refused_over_pty(
    virtual_mcu_factory: Callable[..., VirtualMcu],
) -> None:
    mcu = virtual_mcu_factory(McuConfig(protocol_version=fr.PROTOCOL_VERSION + 1))
    link = McuLink(mcu.link_path)
    other = fr.PROTOCOL_VERSION + 1
    with pytest.raises(WrongFirmwareError, match=rf"protocol version {other}.*flash"):
        link.connect()
    assert link.state is LinkState.CLOSED and not mcu.status().armed


# --- board identity -----------------------------------------------------------------------


def test_configured_board_id_refuses_another_board_at_connect(
    virtual_mcu_factory: Callable[..., VirtualMcu],
) -> None:
    mcu = virtual_mcu_factory(McuConfig(board_id=BOARD_B))
    link = McuLink(mcu.link_path, McuLinkConfig(board_id=BOARD_A))
    with pytest.raises(WrongBoardError) as err:
        link.connect()
    assert f"0x{BOARD_B:08x}" in str(err.value) and f"0x{BOARD_A:08x}" in str(err.value)
    assert "mcu.board_id" in str(err.value)
    assert not mcu.status().armed and link.state is LinkState.CLOSED


def test_configured_board_id_matches(
    virtual_mcu_factory: Callable[..., VirtualMcu], links: list[McuLink]
) -> None:
    mcu = virtual_mcu_factory(McuConfig(board_id=BOARD_A))
    link = McuLink(mcu.link_path, McuLinkConfig(board_id=BOARD_A))
    links.append(link)
    assert link.connect().board_id == BOARD_A
    assert link.command(0.2).ok


@pytest.mark.slow
def test_another_board_behind_the_same_path_is_never_armed(
    virtual_mcu_factory: Callable[..., VirtualMcu], links: list[McuLink],
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Regression: after a reconnect the link armed whatever protocol responder was behind the
    port path (a reused pty number behind a stale symlink armed another program's MCU)."""
    ours = virtual_mcu_factory(McuConfig(board_id=BOARD_A), name="mcu")
    link = McuLink(ours.link_path, McuLinkConfig(backoff_max_s=0.4))
    links.append(link)
    link.connect()
    assert link.command(0.3).ok
    ours.stop()  # our board goes; another program's MCU appears behind the same path
    other = VirtualMcu(ours.link_path, McuConfig(board_id=BOARD_B)).start()
    try:
        states = paced(link, 0.3, 1.5)
        assert LinkState.WRONG_BOARD in states
        assert LinkState.OK not in states[states.index(LinkState.WRONG_BOARD):]
        assert not other.status().armed and other.events == []  # never armed, never driven
        st = link.command(0.3)
        assert not st.ok and st.error is not None
        assert f"0x{BOARD_A:08x}" in st.error and f"0x{BOARD_B:08x}" in st.error
        assert link.stats().wrong_board >= 1
        assert any("refusing to arm" in r.getMessage() for r in caplog.records)
    finally:
        other.close()
    ours.start()  # our board is back
    states = paced(link, 0.3, 3.0)
    assert states[-1] is LinkState.OK and ours.duty == applied(0.3)


def test_wrong_board_in_virtual_time() -> None:
    wire = Wire(McuModel(McuConfig(), 0.0))
    m = LinkMachine(McuLinkConfig())
    connect(wire, m)
    first = m.board_id
    assert first is not None
    other = McuModel(McuConfig(board_id=first ^ 0x00FF00FF), wire.now_s)
    wire.model = other
    wire.port_ok = False
    command(wire, m, 0.3)  # the port fails: LOST
    wire.port_ok = True
    for _ in range(30):
        wire.advance(PERIOD_S)
        st = command(wire, m, 0.3)
        assert not other.armed and other.duty == 0
    assert m.state is LinkState.WRONG_BOARD and "refusing to arm" in (st.error or "")


# --- SEQ freshness ------------------------------------------------------------------------


def test_every_request_has_a_new_seq_under_noise() -> None:
    from tests.test_link_machine import noisy, run_noisy

    wire = Wire(McuModel(McuConfig(), 0.0))
    m = LinkMachine(McuLinkConfig())
    connect(wire, m)
    wire.to_mcu, wire.to_host = noisy(0.03, 11)
    start = len(wire.sent)
    run_noisy(wire, m, 4.0)
    seqs = [w[2] for w in wire.sent[start:]]
    assert len(seqs) > 200
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs)), seqs[:40]


def test_stale_is_counted_and_retried_without_hello() -> None:
    """v3: STALE (a replayed or duplicated frame reached the MCU) is counted and the request
    retried with a new counter, never answered with HELLO (which would begin a new session
    and, in v2, reopened the freshness window)."""
    wire = Wire(McuModel(McuConfig(), 0.0))
    m = LinkMachine(McuLinkConfig())
    connect(wire, m)
    replaced = []

    def stale_once(data: bytes) -> bytes:
        if not replaced and data[3] == fr.MsgType.STATUS:
            replaced.append(data)
            return fr.encode_reply(data[2], fr.ErrorReply(fr.ErrorCode.STALE,
                                                           fr.MsgType.SET_DUTY))
        return data

    wire.to_host = stale_once
    start = len(wire.sent)
    st = command(wire, m, 0.4)
    assert st.ok and wire.model.duty == fr.applied_duty(4000) and m.state is LinkState.OK
    types = [w[3] for w in wire.sent[start:]]
    assert types == [fr.MsgType.SET_DUTY, fr.MsgType.SET_DUTY]
    assert m.stats().stale_errors == 1


# --- config -------------------------------------------------------------------------------


@pytest.mark.parametrize("text, expected", [
    ("board_id: 0x1a2b3c4d", BOARD_A),  # YAML reads an unquoted 0x... as an int
    ("board_id: '0x1A2B3C4D'", BOARD_A),
    ("board_id: '1a2b3c4d'", BOARD_A),
    ("board_id: 439041101", BOARD_A),
    ("board_id: null", None),
])
def test_config_board_id(text: str, expected: int | None) -> None:
    import yaml

    from smactl.controller.config.daemon_config import parse_daemon_config

    cfg = parse_daemon_config({"mcu": yaml.safe_load(text)}, "d.yaml")
    assert cfg.mcu.board_id == expected


@pytest.mark.parametrize("value", ["0xzz", "board A", 0, 0xFFFFFFFF])
def test_config_bad_board_id_names_the_key(value: object) -> None:
    from smactl.controller.config.configfile import ConfigError
    from smactl.controller.config.daemon_config import parse_daemon_config

    with pytest.raises(ConfigError, match=r"^d\.yaml: mcu\.board_id: "):
        parse_daemon_config({"mcu": {"board_id": value}}, "d.yaml")
