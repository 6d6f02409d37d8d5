"""Differential test: the virtual MCU (McuModel) against the firmware's own code, byte for byte.

- host build: `firmware/build/host/diff_proto` (proto.c driven as smactl_fw.c drives it) and the
  model get the same seeded steps with exact times (boundaries of the inter-byte timeout and
  of the command watchdog included, full TX ring included); replies must be identical.
- simavr: the release ELF, lock-step (`smactl-simavr --script`), with the robust generator
  (timing decisions clear of their boundaries) and STATUS uptime masked.
See sim/devices/mcu_diff.py for the generator and what each side models.
"""

from __future__ import annotations

import shutil
import subprocess
from collections import Counter

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.sim.devices import mcu_diff
from smactl.sim.devices.virtual_mcu import McuConfig

BOARD_ID = 0x5EED0003


@pytest.fixture(scope="module")
def diff_driver(repo_root) -> None:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed (apt-get install gcc)")
    out = subprocess.run(["make", "-s", "-C", str(repo_root / "firmware"), "diff-driver"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stdout + out.stderr


def reply_census(outputs: list[bytes]) -> tuple[Counter[str], fr.Status | None]:
    census: Counter[str] = Counter()
    last = None
    for out in outputs:
        for f in fr.FrameParser().feed(out, 0.0):
            reply = fr.decode_reply(f)
            if isinstance(reply, fr.ErrorReply):
                census[fr.code_name(fr.ErrorCode, reply.code)] += 1
            elif isinstance(reply, fr.Status):
                census["STATUS"] += 1
                last = reply
            else:
                census["IDENT"] += 1
    return census, last


@pytest.mark.parametrize("seed", [1, 2])
def test_host_build_and_model_agree_byte_for_byte(diff_driver: None, seed: int) -> None:
    config = McuConfig(board_id=BOARD_ID)
    steps = mcu_diff.generate(seed, 2500, config=config)
    firmware = mcu_diff.run_host_build(steps, config)
    model = mcu_diff.run_model(steps, config)
    bad = mcu_diff.compare(steps, model, firmware)
    assert not bad, f"{len(bad)} mismatches:\n" + "\n".join(str(b) for b in bad[:10])
    # The steps reached what they are meant to: a generator that missed these would prove little.
    census, last = reply_census(firmware)
    for what in ("STATUS", "IDENT", "STALE", "NOT_ARMED", "BAD_ARG", "BAD_LENGTH", "UNKNOWN_CMD"):
        assert census[what] > 10, census
    assert last is not None
    assert last.tx_dropped > 10 and last.cmd_timeouts > 10, last
    assert last.crc_errors > 100 and last.framing_errors > 100, last
    kinds = Counter(k for s in steps for k in s.what.split("+"))
    assert kinds["reply-typed"] > 50 and kinds["duplicate"] > 50 and kinds["replayed"] > 50


@pytest.mark.parametrize(
    "change", [{"tx_ring_bytes": 62}, {"baud": 230400}, {"timeout_ms": 201}],
    ids=["ring", "baud", "timeout"],
)
def test_the_comparison_sees_a_one_step_divergence(diff_driver: None, change: dict) -> None:
    """A model one notch off the firmware (TX ring one byte smaller, byte time 8 % shorter,
    watchdog 1 ms longer) is caught: the differential can fail."""
    config = McuConfig(board_id=BOARD_ID)
    steps = mcu_diff.generate(3, 1500, config=config)
    firmware = mcu_diff.run_host_build(steps, config)
    model = mcu_diff.run_model(steps, McuConfig(board_id=BOARD_ID, **change))
    assert mcu_diff.compare(steps, model, firmware)


def test_mask_uptime_refuses_junk() -> None:
    good = fr.encode_reply(1, fr.Status(1, 0, 0, 1234, 1, 0, 0, 0, 1))
    assert mcu_diff.mask_uptime(good) != good
    with pytest.raises(ValueError):
        mcu_diff.mask_uptime(good + b"\x00")


@pytest.mark.simavr
def test_simavr_firmware_and_model_agree(simavr_build: dict) -> None:
    config = McuConfig(board_id=BOARD_ID)
    steps = mcu_diff.generate(seed=2, n_steps=1000, robust=True, config=config)
    firmware = mcu_diff.run_simavr_script(
        steps, simavr_build["elf"], simavr_build["harness"], BOARD_ID
    )
    model = mcu_diff.run_model(steps, config)
    bad = mcu_diff.compare(steps, model, firmware, mask=True)
    assert not bad, f"{len(bad)} mismatches:\n" + "\n".join(str(b) for b in bad[:10])
    census, last = reply_census(firmware)
    assert census["STATUS"] > 300 and census["STALE"] > 30, census
    assert last is not None and last.cmd_timeouts > 5, last


def _pair_exercised(accepted: list[fr.Frame], outputs: list[bytes]) -> tuple[int, int]:
    """(SET_DUTY2 commands accepted, STATUS replies with channel B on): v4's second channel
    has to be driven under the same timing as the first."""
    duty2 = sum(1 for f in accepted if f.type == fr.MsgType.SET_DUTY2)
    b_on = 0
    for out in outputs:
        for f in fr.FrameParser().feed(out, 0.0):
            reply = fr.decode_reply(f)
            b_on += isinstance(reply, fr.Status) and reply.duty_b > 0
    return duty2, b_on


def _replays_applied(steps: list[mcu_diff.Step], accepted: list[fr.Frame]) -> int:
    """Commands accepted more than once by (session, counter): a replay applied. With the
    generator's replayed and far-replayed frames there are plenty of chances."""
    seen = Counter(fr.split_auth(f)[0] for f in accepted)
    return sum(n - 1 for n in seen.values() if n > 1)


@pytest.mark.parametrize("seed", [11, 12])
def test_host_build_and_model_agree_under_hostile_timing(diff_driver: None, seed: int) -> None:
    """Bursts of up to 24 frames, writes cut into pieces 0-10 ms apart (the inter-byte timeout
    on both sides of its boundary), replays from any earlier session, forged sessions."""
    config = McuConfig(board_id=BOARD_ID)
    steps = mcu_diff.generate(seed, 3000, config=config, hostile=True)
    firmware = mcu_diff.run_host_build(steps, config)
    model, accepted = mcu_diff.run_model_accepting(steps, config)
    bad = mcu_diff.compare(steps, model, firmware)
    assert not bad, f"{len(bad)} mismatches:\n" + "\n".join(str(b) for b in bad[:10])
    census, last = reply_census(firmware)
    for what in ("STATUS", "IDENT", "STALE", "BAD_SESSION", "NOT_ARMED", "BAD_LENGTH"):
        assert census[what] > 10, census
    assert last is not None and last.framing_errors > 100 and last.tx_dropped > 10, last
    kinds = Counter(k for s in steps for k in s.what.split("+"))
    assert kinds["replayed"] > 50 and kinds["replayed-far"] > 50, kinds
    assert _replays_applied(steps, accepted) == 0
    duty2, b_on = _pair_exercised(accepted, firmware)
    assert duty2 > 50 and b_on > 20, (duty2, b_on)


@pytest.mark.simavr
def test_simavr_firmware_and_model_agree_under_hostile_timing(simavr_build: dict) -> None:
    """The real ELF, frames cut into pieces 0-10 ms apart and writes 0-10 ms apart, replays and
    forged sessions (at most two requests a write, nothing at a watchdog boundary or within
    30 us of a clock tick): the whole reply stream identical to the model's."""
    config = McuConfig(board_id=BOARD_ID)
    steps = mcu_diff.generate(seed=5, n_steps=1500, robust=True, hostile=True, config=config)
    firmware = mcu_diff.run_simavr_script(
        steps, simavr_build["elf"], simavr_build["harness"], BOARD_ID
    )
    model, accepted = mcu_diff.run_model_accepting(steps, config)
    assert mcu_diff.compare_streams(model, firmware) is None
    census, last = reply_census(firmware)
    assert census["STATUS"] > 100 and census["STALE"] > 10 and census["BAD_SESSION"] > 10, census
    assert last is not None and last.framing_errors > 20, last
    assert _replays_applied(steps, accepted) == 0
    duty2, b_on = _pair_exercised(accepted, firmware)
    assert duty2 > 10 and b_on > 5, (duty2, b_on)
