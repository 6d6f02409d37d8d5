"""The firmware's C tests in CI: host unit tests, the fuzzer, the AVR build and the simavr harness.

- ``make -C firmware host-test`` / ``fuzz``: proto.c on the host under ASan/UBSan (needs gcc).
- ``make -C firmware``: the real firmware with avr-gcc, within 8 KB flash / 1 KB RAM (simavr).
- the harness smoke test: ``smactl-simavr`` starts, prints ``ready``, makes the link, answers a
  HELLO through the pty with a CRC-valid IDENT, and exits 0 on SIGTERM (simavr).
"""

from __future__ import annotations

import binascii
import os
import pathlib
import re
import select
import shutil
import signal
import struct
import subprocess
import time

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
FIRMWARE = REPO / "firmware"
HARNESS_DIR = REPO / "sim" / "simavr"
HARNESS = HARNESS_DIR / "build" / "smactl-simavr"
FLASH_LIMIT_BYTES = 8192
RAM_LIMIT_BYTES = 1024

needs_gcc = pytest.mark.skipif(
    shutil.which("gcc") is None, reason="gcc not installed (apt-get install gcc)"
)
needs_avr = pytest.mark.skipif(
    shutil.which("avr-gcc") is None or shutil.which("avr-size") is None,
    reason="avr toolchain missing (apt-get install gcc-avr avr-libc)",
)


def _make(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        ["make", "--no-print-directory", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    assert proc.returncode == 0, f"make {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


@needs_gcc
def test_host_unit_tests_pass() -> None:
    out = _make("-C", str(FIRMWARE), "host-test").stdout
    summaries = re.findall(r"test_proto \(.*?\): .*?(\d+) checks, (\d+) failures", out)
    assert len(summaries) == 3, out  # release, test build (DUTY_MAX 6000), DUTY_MAX 6005
    for checks, failures in summaries:
        assert int(checks) > 100 and int(failures) == 0, out


@needs_gcc
def test_fuzzer_100k_frames_clean() -> None:
    out = _make("-C", str(FIRMWARE), "fuzz", "FUZZ_N=100000", "FUZZ_SEED=7").stdout
    m = re.search(r"fuzz_proto seed 7: (\d+) frames", out)
    assert m is not None and int(m.group(1)) >= 100_000, out
    assert "bad-CRC frames accepted 0" in out and "fuzz_proto: OK" in out, out


def _avr_size(elf: pathlib.Path) -> tuple[int, int]:
    """Flash (text + data) and static RAM (data + bss) in bytes, from avr-size."""
    out = subprocess.run(["avr-size", str(elf)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(x) for x in out.splitlines()[-1].split()[:3])
    return text + data, data + bss


@pytest.mark.simavr
@needs_avr
def test_firmware_builds_within_size_limits() -> None:
    out = _make("-C", str(FIRMWARE), "all", "test-build").stdout
    assert "flash" in out and "RAM" in out, out  # the build reports its size
    for name in ("smactl_fw", "smactl_fw_test"):
        elf = FIRMWARE / "build" / f"{name}.elf"
        assert (FIRMWARE / "build" / f"{name}.hex").stat().st_size > 0
        flash_bytes, ram_bytes = _avr_size(elf)
        assert flash_bytes < FLASH_LIMIT_BYTES, f"{name}: flash {flash_bytes} bytes"
        assert ram_bytes < RAM_LIMIT_BYTES, f"{name}: RAM {ram_bytes} bytes"


def _frame(seq: int, type_: int, payload: bytes = b"") -> bytes:
    body = bytes([len(payload), seq, type_]) + payload
    return b"\x7e" + body + struct.pack(">H", binascii.crc_hqx(body, 0xFFFF))


class _Lines:
    """Reads the harness's stdout lines without blocking past a deadline (raw fd, own buffer)."""

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        self._fd = proc.stdout.fileno()
        self._buf = b""

    def next(self, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._fd], [], [], max(left, 0.0))
            if not ready:
                raise AssertionError(f"no line from the harness within {timeout_s} s")
            chunk = os.read(self._fd, 4096)
            if not chunk:
                raise AssertionError("the harness closed stdout")
            self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        return line.decode().strip()


@pytest.fixture(scope="module")
def harness_build() -> pathlib.Path:
    if shutil.which("avr-gcc") is None:
        pytest.skip("avr toolchain missing (apt-get install gcc-avr avr-libc)")
    if subprocess.run(["pkg-config", "--exists", "simavr", "simavrparts"]).returncode != 0:
        pytest.skip("libsimavr missing (apt-get install libsimavr-dev libelf-dev pkg-config)")
    _make("-C", str(FIRMWARE), "all")
    _make("-C", str(HARNESS_DIR))
    return FIRMWARE / "build" / "smactl_fw.elf"


@pytest.mark.simavr
def test_harness_smoke(harness_build: pathlib.Path, tmp_path: pathlib.Path) -> None:
    link = tmp_path / "uart0"
    link.write_text("stale")  # an existing file is replaced
    proc = subprocess.Popen(
        [str(HARNESS), str(harness_build), str(link)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    lines = _Lines(proc)
    try:
        ready = lines.next(5.0)
        m = re.fullmatch(r"ready pty=(\S+) link=(\S+)", ready)
        assert m is not None, ready
        assert m.group(2) == str(link) and link.is_symlink()
        assert os.readlink(link) == m.group(1)
        # Power-up: PB1 is an input (the gate pull-down holds the MOSFET off) until .init1
        # drives it low, a few cycles in; then the harness reports it low.
        # v4: the same for PB2 (channel B, pin 10), two instructions after PB1.
        assert lines.next(2.0) == "pwm t_us=0 duty=0 drive=float"
        assert lines.next(2.0) == "pwm_b t_us=0 duty=0 drive=float"
        driven = lines.next(2.0)
        m = re.fullmatch(r"driven t_us=0 cycles=(\d+) level=low", driven)
        assert m is not None and int(m.group(1)) < 32, driven
        driven_b = lines.next(2.0)
        m_b = re.fullmatch(r"driven_b t_us=0 cycles=(\d+) level=low", driven_b)
        assert m_b is not None and int(m.group(1)) < int(m_b.group(1)) < 32, driven_b
        assert re.fullmatch(r"pwm t_us=\d+ duty=0 drive=low", lines.next(2.0))
        assert re.fullmatch(r"pwm_b t_us=\d+ duty=0 drive=low", lines.next(2.0))

        fd = os.open(link, os.O_RDWR | os.O_NOCTTY)
        try:
            import termios
            import tty

            tty.setraw(fd)
            termios.tcflush(fd, termios.TCIOFLUSH)
            os.write(fd, _frame(5, 0x01))
            reply = b""
            deadline = time.monotonic() + 2.0
            while len(reply) < 24 and time.monotonic() < deadline:
                r, _, _ = select.select([fd], [], [], 0.1)
                if r:
                    reply += os.read(fd, 64)
        finally:
            os.close(fd)
        # IDENT: LEN 18, SEQ echoed, CRC computed by avr-libc's _crc_xmodem_update on the MCU
        assert reply[:4] == bytes([0x7E, 18, 5, 0x81]), reply.hex()
        assert binascii.crc_hqx(reply[1:22], 0xFFFF) == struct.unpack(">H", reply[22:24])[0]
        assert reply[4] == 4 and reply[7] == 2  # protocol version 4, two channels
        board_id = struct.unpack("<I", reply[13:17])[0]
        # the first session of epoch 0 (the EEPROM was erased), as the host computes it
        from smactl.drivers.mcu import frame as fr

        assert struct.unpack("<I", reply[18:22])[0] == fr.session_number(board_id, 0, 1)
        board_id = struct.unpack("<I", reply[13:17])[0]
        assert board_id not in (0, 0xFFFFFFFF)  # made at first boot from an erased EEPROM
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5.0)
    assert rc == 0, proc.stderr.read().decode() if proc.stderr else ""
    assert not link.exists() and not link.is_symlink()


@pytest.mark.simavr
def test_harness_missing_elf_exits_2(harness_build: pathlib.Path, tmp_path: pathlib.Path) -> None:
    proc = subprocess.run(
        [str(HARNESS), str(tmp_path / "nope.elf"), str(tmp_path / "link")],
        capture_output=True,
        text=True,
        timeout=10.0,
    )
    assert proc.returncode == 2
    assert "nope.elf" in proc.stderr
