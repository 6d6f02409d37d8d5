#!/usr/bin/env python3
"""Writes firmware/vectors.txt (protocol v4) from the scenarios below.

    python firmware/make_vectors.py > firmware/vectors.txt

The requests are encoded with drivers/mcu/frame.py; the expectations are written here by hand
from PROTOCOL.md (never computed by a model). Every exchange scenario runs on a freshly booted
MCU (board id 0x5EED0001, the virtual MCU's default) whose EEPROM epoch was erased: epoch 0.
Sessions are written here by their HELLO's number in the scenario ("session=2": the session
the second HELLO begins, `fr.session_number(BOARD_ID, 0, 2)`); session 0 is "none".
A step is (name, request, expectation); a request is one of
  ("hello",)                        HELLO (a new session: the counter starts again)
  (TYPE, ARGS)                      a command of the current session, the next counter
  (TYPE, ARGS, {"session": s, "ctr": c})
                                    with the session and/or counter given
  ("raw", TYPE, PAYLOAD)            a frame with exactly this payload (wrong lengths, unknown)
  ("reply", TYPE, PAYLOAD)          a reply-typed frame (an echo)
"""

from __future__ import annotations

import pathlib
import re
import struct
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from smactl.drivers.mcu import frame as fr

BOARD_ID = 0x5EED0001
H, D, S, A, T, X = (fr.MsgType.HELLO, fr.MsgType.SET_DUTY, fr.MsgType.GET_STATUS,
                    fr.MsgType.ARM, fr.MsgType.SET_TIMEOUT, fr.MsgType.DISARM)
D2 = fr.MsgType.SET_DUTY2  # v4: both channels of the pair


def u16(v: int) -> bytes:
    return struct.pack("<H", v)


def u16x2(a: int, b: int) -> bytes:
    return struct.pack("<HH", a, b)


HELLO = ("hello",)
SC: dict[str, list[tuple[str, tuple, str]]] = {
    "boot": [
        ("1_status_before_hello", (S, b"", {"session": 0, "ctr": 1}),
         "ERROR code=6 request_type=3"),
        ("2_hello", HELLO, "IDENT protocol_version=4 channels=2 timeout_ms=200 session=1 fault=0"),
        ("3_status", (S, b""), "STATUS flags=0 fault=0 duty=0 duty_b=0"),
        ("4_duty_disarmed", (D, u16(5000)), "ERROR code=4 request_type=2"),
        ("5_duty0_disarmed", (D, u16(0)), "STATUS duty=0"),
    ],
    "arm": [
        ("1_arm", (A, b""), "STATUS flags=1 fault=0 duty=0"),
        ("2_duty", (D, u16(2500)), "STATUS flags=1 duty=2500"),
        ("3_too_big", (D, u16(10001)), "ERROR code=3 request_type=2"),
        ("4_unchanged", (S, b""), "STATUS duty=2500"),
        ("5_disarm", (X, b""), "STATUS flags=0 duty=0"),
    ],
    "timeout": [
        ("1_low", (T, u16(19)), "ERROR code=3 request_type=5"),
        ("2_high", (T, u16(2001)), "ERROR code=3 request_type=5"),
        ("3_ok", (T, u16(500)), "STATUS fault=0"),
        ("4_ident", HELLO, "IDENT timeout_ms=500 session=2"),
    ],
    "bad": [
        ("1_unknown", ("raw", 0x33, b""), "ERROR code=1 request_type=51"),
        ("2_len", ("raw", D, b"\x01"), "ERROR code=2 request_type=2"),
        ("3_len_hello", ("raw", H, b"\x00"), "ERROR code=2 request_type=1"),
        ("4_reply_type_ignored", ("reply", 0x82, b""), "NONE"),
        ("5_duty_without_args", (D, b""), "ERROR code=2 request_type=2"),
        ("6_status_with_an_arg", (S, b"\x00"), "ERROR code=2 request_type=3"),
    ],
    "edge": [
        ("1_timeout_20", (T, u16(20)), "STATUS fault=0"),
        ("2_timeout_2000", (T, u16(2000)), "STATUS fault=0"),
        ("3_ident", HELLO, "IDENT timeout_ms=2000"),
        ("4_arm", (A, b""), "STATUS flags=1"),
        ("5_duty_10001", (D, u16(10001)), "ERROR code=3 request_type=2"),
        ("6_duty_1_rounds_to_off", (D, u16(1)), "STATUS flags=1 duty=0"),
        ("7_set_timeout_len3", (T, b"\x14\x00\x00"), "ERROR code=2 request_type=5"),
        ("8_unchanged", (S, b""), "STATUS flags=1 duty=0"),
        ("9_disarm_len1", (X, b"\x00"), "ERROR code=2 request_type=6"),
        ("10_duty0_armed", (D, u16(0)), "STATUS flags=1 duty=0"),
    ],
    "counters": [
        ("1_status", (S, b""), "STATUS frames_ok=2 crc_errors=0 framing_errors=0 cmd_timeouts=0"),
        ("2_status", (S, b""), "STATUS frames_ok=3"),
    ],
    "hang": [
        ("1_len1", ("raw", 0x7F, b"\x00"), "ERROR request_type=127"),
    ],
    "rearm": [
        ("1_arm", (A, b""), "STATUS flags=1 duty=0"),
        ("2_duty", (D, u16(2500)), "STATUS flags=1 duty=2500"),
        ("3_arm_again_zeroes", (A, b""), "STATUS flags=1 fault=0 duty=0"),
        ("4_disarm", (X, b""), "STATUS flags=0 duty=0"),
        ("5_duty_after_disarm", (D, u16(100)), "ERROR code=4 request_type=2"),
        ("6_hello_does_not_arm", HELLO, "IDENT protocol_version=4 session=2"),
        ("7_still_disarmed", (S, b""), "STATUS flags=0 fault=0 duty=0"),
    ],
    "range": [
        ("1_arm", (A, b""), "STATUS flags=1"),
        ("2_duty", (D, u16(5000)), "STATUS flags=1 duty=5000"),
        ("3_duty_10001", (D, u16(10001)), "ERROR code=3 request_type=2"),
        ("4_duty_65535", (D, u16(65535)), "ERROR code=3 request_type=2"),
        ("5_set_duty_len3", (D, b"\x10\x00\x00"), "ERROR code=2 request_type=2"),
        ("6_unchanged", (S, b""), "STATUS flags=1 duty=5000"),
        ("7_duty_full_accepted", (D, u16(10000)), "STATUS fault=0"),
    ],
    # v3: the freshness rule. Within a session the counter must rise (any step up is fine); a
    # duplicate or a lower one is STALE and changes nothing, at any distance; a command answered
    # ERROR still uses its counter; HELLO begins a new session and every frame of the old one
    # is BAD_SESSION from then on.
    "fresh": [
        ("1_arm", (A, b"", {"ctr": 10}), "STATUS flags=1"),
        ("2_duty", (D, u16(2500), {"ctr": 11}), "STATUS flags=1 duty=2500"),
        ("3_duplicate", (D, u16(5000), {"ctr": 11}), "ERROR code=5 request_type=2"),
        ("4_unchanged", (S, b"", {"ctr": 12}), "STATUS flags=1 duty=2500"),
        ("5_old_replayed", (D, u16(7000), {"ctr": 5}), "ERROR code=5 request_type=2"),
        ("6_far_ahead_is_fresh", (S, b"", {"ctr": 0x80000000}), "STATUS flags=1 duty=2500"),
        ("7_one_below", (D, u16(7000), {"ctr": 0x7FFFFFFF}), "ERROR code=5 request_type=2"),
        ("8_bad_arg_counts", (D, u16(10001), {"ctr": 0x80000001}), "ERROR code=3 request_type=2"),
        ("9_after_bad_arg", (D, u16(5000), {"ctr": 0x80000001}), "ERROR code=5 request_type=2"),
        ("10_wrong_session", (D, u16(5000), {"session": 2, "ctr": 0x80000002}),
         "ERROR code=6 request_type=2"),
        ("11_session_0", (D, u16(5000), {"session": 0, "ctr": 0x80000003}),
         "ERROR code=6 request_type=2"),
        ("12_wrong_session_used_no_ctr", (S, b"", {"ctr": 0x80000002}), "STATUS duty=2500"),
        ("13_unknown_no_ctr", ("raw", 0x33, b""), "ERROR code=1 request_type=51"),
        ("14_last_ctr", (S, b"", {"ctr": 0xFFFFFFFF}), "STATUS flags=1"),
        ("15_nothing_after_it", (S, b"", {"ctr": 0xFFFFFFFF}), "ERROR code=5 request_type=3"),
        ("16_hello_new_session", HELLO, "IDENT protocol_version=4 session=2"),
        ("17_hello_disarmed", (S, b"", {"ctr": 1}), "STATUS flags=0 duty=0"),
        ("18_old_session_replayed", (D, u16(2500), {"session": 1, "ctr": 0xFFFFFFFF}),
         "ERROR code=6 request_type=2"),
        ("19_old_arm_replayed", (A, b"", {"session": 1, "ctr": 10}), "ERROR code=6 request_type=4"),
        ("20_still_disarmed", (S, b"", {"ctr": 2}), "STATUS flags=0 duty=0"),
    ],
    # v3: a reply-typed frame (an echo of the MCU's own output) gets no reply and is not counted
    "echo": [
        ("1_status", (S, b""), "STATUS frames_ok=2"),
        ("2_status_echoed", ("reply", 0x82, fr.Status(1, 0, 0, 5, 1, 0, 0, 0, 1).payload()),
         "NONE"),
        ("3_ident_echoed", ("reply", 0x81, fr.Ident(4, 0, 4, 2, 200, 10000, 1, 7, 0, 1).payload()),
         "NONE"),
        ("4_error_echoed", ("reply", 0xFF, b"\x01\x33"), "NONE"),
        ("5_counted", (S, b""), "STATUS frames_ok=3 crc_errors=0 framing_errors=0"),
    ],
    # STATUS reports the applied duty (10-bit PWM: round(round(d*1024/10000)*10000/1024))
    "quant": [
        ("1_arm", (A, b""), "STATUS flags=1 tx_dropped=0 rx_errors=0"),
        ("2_duty_3000", (D, u16(3000)), "STATUS duty=2998"),
        ("3_duty_4", (D, u16(4)), "STATUS duty=0"),
        ("4_duty_5", (D, u16(5)), "STATUS duty=10"),
        ("5_duty_4000", (D, u16(4000)), "STATUS duty=4004"),
    ],
    # v4: SET_DUTY2 drives both channels of an antagonistic pair in one frame, under the rules
    # of SET_DUTY per channel; SET_DUTY drives channel A and turns B off (a single tendon)
    "pair": [
        ("1_duty2_disarmed", (D2, u16x2(0, 100)), "ERROR code=4 request_type=7"),
        ("2_duty2_zero_disarmed", (D2, u16x2(0, 0)), "STATUS flags=0 duty=0 duty_b=0"),
        ("3_arm", (A, b""), "STATUS flags=1 duty=0 duty_b=0"),
        ("4_duty2", (D2, u16x2(2500, 1250)), "STATUS flags=1 fault=0 duty=2500 duty_b=1250"),
        ("5_status", (S, b""), "STATUS flags=1 duty=2500 duty_b=1250"),
        ("6_set_duty_zeroes_b", (D, u16(3000)), "STATUS flags=1 duty=2998 duty_b=0"),
        ("7_b_only", (D2, u16x2(0, 5000)), "STATUS flags=1 duty=0 duty_b=5000"),
        ("8_b_too_big", (D2, u16x2(100, 10001)), "ERROR code=3 request_type=7"),
        ("9_a_too_big", (D2, u16x2(65535, 0)), "ERROR code=3 request_type=7"),
        ("10_unchanged", (S, b""), "STATUS flags=1 duty=0 duty_b=5000"),
        ("11_len10", (D2, u16(100)), "ERROR code=2 request_type=7"),
        ("12_len13", (D2, u16x2(100, 100) + b"\x00"), "ERROR code=2 request_type=7"),
        ("13_quant", (D2, u16x2(4, 5)), "STATUS flags=1 duty=0 duty_b=10"),
        ("14_disarm_both_off", (X, b""), "STATUS flags=0 duty=0 duty_b=0"),
        ("15_arm", (A, b""), "STATUS flags=1"),
        ("16_duty2", (D2, u16x2(1250, 2500)), "STATUS duty=1250 duty_b=2500"),
        ("17_arm_both_off", (A, b""), "STATUS flags=1 duty=0 duty_b=0"),
        ("18_duty2", (D2, u16x2(1250, 2500)), "STATUS duty=1250 duty_b=2500"),
        ("19_hello", HELLO, "IDENT protocol_version=4 channels=2 session=2"),
        ("20_hello_both_off", (S, b""), "STATUS flags=0 duty=0 duty_b=0"),
    ],
    # v4: the freshness rule holds for SET_DUTY2 as for every command
    "pair_fresh": [
        ("1_arm", (A, b"", {"ctr": 10}), "STATUS flags=1"),
        ("2_duty2", (D2, u16x2(2500, 1250), {"ctr": 11}), "STATUS duty=2500 duty_b=1250"),
        ("3_duplicate", (D2, u16x2(5000, 5000), {"ctr": 11}), "ERROR code=5 request_type=7"),
        ("4_replayed", (D2, u16x2(5000, 5000), {"ctr": 3}), "ERROR code=5 request_type=7"),
        ("5_wrong_session", (D2, u16x2(5000, 5000), {"session": 2, "ctr": 12}),
         "ERROR code=6 request_type=7"),
        ("6_unchanged", (S, b"", {"ctr": 12}), "STATUS flags=1 duty=2500 duty_b=1250"),
        ("7_hello", HELLO, "IDENT session=2"),
        ("8_old_session_replayed", (D2, u16x2(5000, 5000), {"session": 1, "ctr": 13}),
         "ERROR code=6 request_type=7"),
        ("9_off", (S, b"", {"ctr": 1}), "STATUS flags=0 duty=0 duty_b=0"),
    ],
    "ident": [
        ("1_hello", HELLO, "IDENT protocol_version=4 fw_major=0 fw_minor=4 channels=2 session=1"),
        ("2_hello_again", HELLO, "IDENT session=2"),
    ],
}


def render() -> list[str]:
    out = []
    for scenario, steps in SC.items():
        hellos = 0
        ctr = 0
        seq = 0
        first_is_hello = steps[0][1] == HELLO or scenario == "boot"
        if not first_is_hello:
            steps = [("0_hello", HELLO, "IDENT session=1"), *steps]
        for name, req, expect in steps:
            seq = (seq + 1) & 0xFF
            if req == HELLO:
                hellos += 1
                ctr = 0
                data = fr.encode_hello(seq)
            elif req[0] in ("raw", "reply"):
                data = fr.encode(seq, req[1], req[2])
            else:
                type_, args = req[0], req[1]
                given = req[2] if len(req) > 2 else {}
                n = given.get("session", hellos)
                session = fr.session_number(BOARD_ID, 0, n) if n else 0
                if "ctr" in given:
                    c = given["ctr"]
                    if "session" not in given:
                        ctr = c
                else:
                    ctr += 1
                    c = ctr
                data = fr.encode_command(seq, type_, fr.Auth(session, c), args)
            expect = re.sub(r"session=(\d+)",
                            lambda m: f"session={fr.session_number(BOARD_ID, 0, int(m[1]))}",
                            expect)
            out.append(f"exchange | {scenario}.{name} | {data.hex()} | {expect}")
    return out


HEADER = """\
# smactl serial protocol v4 test vectors (see PROTOCOL.md). Read by the C and Python tests.
# Written by firmware/make_vectors.py (the exchanges); edit that, not this file.
"""


def main() -> int:
    here = pathlib.Path(__file__).resolve().parent
    old = (here / "vectors.txt").read_text().splitlines()
    made = ("ident_reply", "status_reply", "set_duty2")  # written below, not kept
    keep = [line for line in old if line.startswith(("frame |", "reject |"))
            and line.split(" | ")[1] not in made]
    ident = fr.encode_reply(1, fr.Ident(4, 0, 4, 2, 200, 10000, 8, 0x12345678, 2, 0x00010002))
    # v4 STATUS: 23 bytes, channel B's applied duty (1250) last
    status = fr.encode_reply(9, fr.Status(1, 0, 2500, 123456, 10, 0, 0, 0, 1, 3, 2, 1250))
    duty2 = fr.encode_set_duty2(11, 2500, 1250, fr.Auth(0x12345678, 1))
    frames = [line for line in keep if line.startswith("frame")]
    rejects = [line for line in keep if line.startswith("reject")]
    frames.append(f"frame | status_reply | {status.hex()} | 0x82 9 {status[4:-2].hex()}")
    frames.append(f"frame | ident_reply | {ident.hex()} | 0x81 1 {ident[4:-2].hex()}")
    frames.append(f"frame | set_duty2 | {duty2.hex()} | 0x07 11 {duty2[4:-2].hex()}")
    print(HEADER, end="")
    print("# frame | name | hex | type seq payload  (the codec only: any TYPE, any payload)")
    print("\n".join(frames))
    print("# reject | name | hex | reason")
    print("\n".join(rejects))
    print("# exchange | scenario.step | hex | reply-type field=value ... or NONE (steps of one "
          "scenario run in order on a fresh MCU)")
    print("\n".join(render()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
