#!/usr/bin/env python3
"""Measure the firmware under a byte flood, in simavr lock-step (simulated time: exact and the
same on any machine load).

    make -C firmware && make -C sim/simavr
    python benchmarks/measure_fw_flood.py [--elf firmware/build/smactl_fw.elf] [--pattern 7e20 ...]

Per pattern (hex bytes repeated):
1. per-byte cost: bursts of the pattern that fit the RX ring, one every 20 ms; the CPU's awake
   cycles in a burst's step minus an idle step's (Timer0), per byte. The wire gives 640 cycles
   a byte at 250000 baud.
2. starvation: HELLO, ARM, SET_TIMEOUT 20, SET_DUTY 5000, then the pattern back to back at line
   rate for 2 s: when the output went off after the last accepted command, and how many
   hardware-watchdog resets the flood caused.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from smactl.drivers.mcu import frame as fr
from smactl.sim.devices import mcu_diff

BOARD_ID = 0x5EED0003
DEFAULT_PATTERNS = ["7e20", "7e10", fr.encode_get_status(9, fr.Auth(1, 9)).hex()]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--elf", type=pathlib.Path, default=REPO / "firmware/build/smactl_fw.elf")
    ap.add_argument("--harness", type=pathlib.Path,
                    default=REPO / "sim/simavr/build/smactl-simavr")
    ap.add_argument("--pattern", nargs="*", default=DEFAULT_PATTERNS)
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    commands = mcu_diff.flood_session(BOARD_ID)
    for hexpat in args.pattern:
        pattern = bytes.fromhex(hexpat)
        cost = mcu_diff.per_byte_cycles(args.elf, args.harness, BOARD_ID, pattern)
        res = mcu_diff.run_flood(args.elf, args.harness, BOARD_ID, commands, pattern,
                                 args.seconds)
        print(f"{hexpat}: {cost:.0f} cycles a byte (wire 640); flood {args.seconds:g} s after "
              f"SET_TIMEOUT 20: output off {res.off_after_ms:.2f} ms after the last accepted "
              f"command, {res.resets} resets")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
