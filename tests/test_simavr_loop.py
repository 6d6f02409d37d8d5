"""The firmware's loop under hostile input, in simavr lock-step (simulated time, exact on any
machine load): a byte stream at line rate cannot starve the command watchdog or the hardware
watchdog; bytes are judged by the time they arrived; a brown-out latches a fault."""

from __future__ import annotations

import random

import pytest

from smactl.sim.devices import mcu_diff

pytestmark = pytest.mark.simavr

BOARD_ID = 0x5EED0003
TIMEOUT_MS = 20
MARGIN_MS = 2.0  # the target: output off within timeout + 2 ms of the last accepted command


def _random_garbage(seed: int) -> bytes:
    rng = random.Random(seed)
    return bytes(rng.choice([0x7E, 0x20, rng.randrange(256)]) for _ in range(1999))


def _nested_false_starts() -> bytes:
    # every 0x7E claims a frame that ends where the others do: the most CRC work per byte
    out = bytearray()
    for k in range(16):
        out += bytes((0x7E, 32 - 2 * k))
    return bytes(out)


@pytest.mark.parametrize(
    "pattern",
    [b"\x7e\x20", b"\x7e\x10", _nested_false_starts(), _random_garbage(1)],
    ids=["7e20", "7e10", "nested", "garbage"],
)
def test_flood_at_line_rate_cannot_keep_the_output_on(simavr_build: dict, pattern: bytes) -> None:
    res = mcu_diff.run_flood(simavr_build["elf"], simavr_build["harness"], BOARD_ID,
                             mcu_diff.flood_session(BOARD_ID), pattern, seconds=0.6)
    assert res.resets == 0, f"the flood reset the MCU {res.resets} times"
    assert TIMEOUT_MS <= res.off_after_ms <= TIMEOUT_MS + MARGIN_MS, res.off_after_ms


def _split_after_burst(gap_ns: int, phase_ns: int) -> tuple[list[mcu_diff.Step], int]:
    """Per phase: HELLO, then a burst of garbage that keeps the loop busy for ms, the first half
    of a GET_STATUS at its tail, and `gap_ns` after the half's last byte the other half."""
    from smactl.drivers.mcu import frame as fr

    steps = []
    t = 100 * NS_PER_MS + phase_ns
    burst = bytes([0x7E, 0x20]) * 30  # 60 bytes: ~3.8 ms of CRC work in the loop
    for k in range(10):
        # HELLO number k + 1 of the harness's first boot (epoch 0) begins this session
        req = fr.encode_get_status(7, fr.Auth(fr.session_number(BOARD_ID, 0, k + 1), 1))
        steps.append(mcu_diff.Step(t, fr.encode_hello(1), "hello"))
        t += 10 * NS_PER_MS + k * 130_000
        first = burst + req[:3]
        steps.append(mcu_diff.Step(t, first, "burst+half"))
        t += len(first) * mcu_diff.UART_BYTE_NS + gap_ns
        steps.append(mcu_diff.Step(t, req[3:], "rest"))
        t += 30 * NS_PER_MS
    return steps, len(req)


NS_PER_MS = mcu_diff.NS_PER_MS


@pytest.mark.parametrize("gap_ms, kept", [(4.6, True), (6.4, False)])
def test_inter_byte_timeout_counts_from_the_bytes_arrival(
    simavr_build: dict, gap_ms: float, kept: bool
) -> None:
    """The loop is still busy with a burst when the half frame's bytes arrive: judged by when
    they arrived (the ISR's stamp), a 4.6 ms gap keeps the frame and a 6.4 ms one drops it,
    in every phase against the 1 ms tick."""
    from smactl.drivers.mcu import frame as fr

    steps, _ = _split_after_burst(round(gap_ms * NS_PER_MS), 0)
    replies = mcu_diff.run_simavr_script(steps, simavr_build["elf"], simavr_build["harness"],
                                         BOARD_ID)
    for step, out in zip(steps, replies, strict=True):
        if step.what != "rest":
            continue
        frames = fr.FrameParser().feed(out, 0.0)
        got_status = any(f.type == fr.MsgType.STATUS for f in frames)
        assert got_status == kept, (step.t_ns, out.hex())
