"""Pytest fixtures for the serial link: virtual MCU, fault proxy, real firmware in simavr.

Registered in tests/conftest.py (`pytest_plugins`).
"""

from __future__ import annotations

import pathlib
import time
from collections.abc import Callable, Iterator

import pytest
import serial

from smactl.drivers.mcu import frame as fr
from smactl.sim.devices import simavr_mcu
from smactl.sim.devices.fault_proxy import FaultConfig, FaultProxy
from smactl.sim.devices.virtual_mcu import McuConfig, VirtualMcu

REPLY_WAIT_S = 0.5


@pytest.fixture
def link_dir(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    # Short paths: pty symlinks end up in error messages and logs.
    return tmp_path_factory.mktemp("link")


@pytest.fixture
def virtual_mcu_factory(link_dir: pathlib.Path) -> Iterator[Callable[..., VirtualMcu]]:
    """Start virtual MCUs: `factory(config=McuConfig(...), name="mcu")`; all closed at the end."""
    made: list[VirtualMcu] = []

    def factory(config: McuConfig | None = None, name: str = "mcu") -> VirtualMcu:
        mcu = VirtualMcu(str(link_dir / name), config or McuConfig())
        made.append(mcu.start())
        return mcu

    yield factory
    for mcu in made:
        mcu.close()


@pytest.fixture
def virtual_mcu(virtual_mcu_factory: Callable[..., VirtualMcu]) -> VirtualMcu:
    return virtual_mcu_factory()


PTY_SETTLE_S = 0.05


def open_port(path: str) -> serial.Serial:
    """Open a pty port raw. It then settles PTY_SETTLE_S: simavr 1.6's uart_pty lost the first
    write right after the slave was opened in about 1 of 15 starts (0 of 25 with the pause)."""
    port = serial.Serial(path, fr.DEFAULT_BAUD, timeout=0, exclusive=True)
    port.reset_input_buffer()
    time.sleep(PTY_SETTLE_S)
    return port


NO_REPLY_WAIT_S = 0.05  # how long a step that expects no reply (NONE) listens


def exchange(port: serial.Serial, request: bytes, wait_s: float = REPLY_WAIT_S) -> fr.Frame | None:
    """Send one request and return the first frame that comes back with its SEQ (or None).
    The reader is lenient about gaps inside a reply (1 s, not the link's 5 ms): these tests
    judge the MCU, and a loaded machine delivers a simavr reply's bytes up to tens of ms apart
    (measured: 1 in 10 replies lost to a 5 ms host timeout at load 3 on 2 cores)."""
    parser = fr.FrameParser(inter_byte_timeout_s=1.0)
    seq = request[2]
    port.write(request)
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        data = port.read(256)
        if not data:
            time.sleep(0.0005)
            continue
        for f in parser.feed(data, time.monotonic()):
            if f.seq == seq:
                return f
    return None


def hello_session(port: serial.Serial, seq: int = 1,
                  wait_s: float = REPLY_WAIT_S) -> tuple[fr.Ident, fr.HostSession]:
    """HELLO: the IDENT and the session (v3) that every later command of a test carries."""
    got = exchange(port, fr.encode_hello(seq), wait_s)
    assert got is not None, "no IDENT for HELLO"
    ident = fr.decode_reply(got)
    assert isinstance(ident, fr.Ident) and ident.session != 0, ident
    return ident, fr.HostSession.from_ident(ident)


def reply_mismatches(expected_type: str, fields: dict[str, int], got: fr.Frame | None) -> list[str]:
    """Differences between an `exchange` vector's expectation and the reply frame got."""
    if expected_type == "NONE":
        return [] if got is None else [f"expected no reply, got {got}"]
    if got is None:
        return ["no reply"]
    try:
        reply = fr.decode_reply(got)
    except fr.FrameError as exc:
        return [str(exc)]
    names = {"IDENT": fr.Ident, "STATUS": fr.Status, "ERROR": fr.ErrorReply}
    if not isinstance(reply, names[expected_type]):
        return [f"expected {expected_type}, got {reply}"]
    return [
        f"{key}={getattr(reply, key, None)} (expected {value})"
        for key, value in fields.items()
        if getattr(reply, key, None) != value
    ]


@pytest.fixture
def fault_proxy_factory(link_dir: pathlib.Path) -> Iterator[Callable[..., FaultProxy]]:
    """`factory(mcu_path, FaultConfig(...), name="host")` -> a started proxy; stopped at the end."""
    made: list[FaultProxy] = []

    def factory(mcu_path: str, config: FaultConfig | None = None, name: str = "host") -> FaultProxy:
        proxy = FaultProxy(mcu_path, str(link_dir / name), config)
        made.append(proxy.start())
        return proxy

    yield factory
    for proxy in made:
        proxy.stop()


@pytest.fixture(scope="session")
def simavr_build(repo_root: pathlib.Path) -> dict[str, pathlib.Path]:
    """Build the firmware (release and TEST_HANG builds) and the harness, once per session;
    skip with the reason when the AVR toolchain or libsimavr is missing."""
    problem = simavr_mcu.toolchain_problem()
    if problem is not None:
        pytest.skip(f"simavr tests need the AVR toolchain and libsimavr: {problem}")
    if not (repo_root / "firmware" / "Makefile").exists():
        pytest.skip("firmware/Makefile not there yet")
    simavr_mcu.build_all(repo_root)
    return {
        "harness": simavr_mcu.HARNESS,
        "elf": simavr_mcu.FIRMWARE_ELF,
        "test_elf": simavr_mcu.FIRMWARE_TEST_ELF,
    }


@pytest.fixture
def simavr_factory(
    simavr_build: dict[str, pathlib.Path], link_dir: pathlib.Path
) -> Iterator[Callable[..., simavr_mcu.SimavrMcu]]:
    """`factory(test_build=True, name="sim", board_id=None)` -> a started harness on
    `link_dir/name` (`board_id`: preloaded into its EEPROM)."""
    made: list[simavr_mcu.SimavrMcu] = []

    def factory(
        test_build: bool = True, name: str = "sim", board_id: int | None = None
    ) -> simavr_mcu.SimavrMcu:
        elf = simavr_build["test_elf" if test_build else "elf"]
        mcu = simavr_mcu.SimavrMcu(
            elf, link_dir / name, simavr_build["harness"], board_id=board_id
        )
        made.append(mcu.start())
        return mcu

    yield factory
    for mcu in made:
        mcu.stop()
