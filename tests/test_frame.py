"""Frame codec: vectors.txt, round trip, corruption, truncation and resync (hypothesis)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.vectors import VectorFileError, load_vectors, parse_vectors

VECTORS = load_vectors()

seqs = st.integers(0, 255)
types = st.integers(0, 255)
payloads = st.binary(min_size=0, max_size=fr.MAX_PAYLOAD)
frames = st.builds(fr.Frame, seq=seqs, type=types, payload=payloads)


def parse(data: bytes, now_s: float = 0.0) -> list[fr.Frame]:
    return fr.FrameParser().feed(data, now_s)


def test_crc_check_value() -> None:
    assert fr.crc16(b"123456789") == 0x29B1


def test_vectors_file_has_every_kind() -> None:
    assert VECTORS.frames and VECTORS.rejects and VECTORS.exchanges
    assert {r.reason for r in VECTORS.rejects} == {"crc", "len", "truncated"}


@pytest.mark.parametrize("vec", VECTORS.frames, ids=lambda v: v.name)
def test_frame_vector_decodes_and_encodes(vec) -> None:
    assert parse(vec.data) == [fr.Frame(vec.seq, vec.type, vec.payload)]
    assert fr.encode(vec.seq, vec.type, vec.payload) == vec.data


@pytest.mark.parametrize("vec", VECTORS.rejects, ids=lambda v: v.name)
def test_reject_vector_yields_no_frame_then_recovers(vec) -> None:
    parser = fr.FrameParser()
    assert parser.feed(vec.data, 0.0) == []
    good = fr.encode_hello(42)
    assert parser.feed(good, 0.0) == [fr.Frame(42, fr.MsgType.HELLO)]
    counters = parser.counters
    if vec.reason == "crc":
        assert counters.crc_errors >= 1
    elif vec.reason == "len":
        assert counters.framing_errors >= 1


@pytest.mark.parametrize("vec", VECTORS.rejects, ids=lambda v: v.name)
def test_reject_vector_then_frame_after_a_pause(vec) -> None:
    """A half frame is dropped after the 5 ms inter-byte timeout; the next frame is accepted."""
    parser = fr.FrameParser()
    assert parser.feed(vec.data, 0.0) == []
    arm = fr.encode_arm(7, fr.Auth(1, 2))
    assert parser.feed(arm, 0.010) == [fr.Frame(7, fr.MsgType.ARM, fr.Auth(1, 2).payload())]


def test_exhaustive_single_byte_corruption_of_vectors() -> None:
    """Every position x every other byte value of every frame vector: never a frame."""
    for vec in VECTORS.frames:
        for pos in range(len(vec.data)):
            for value in range(256):
                if value == vec.data[pos]:
                    continue
                bad = vec.data[:pos] + bytes((value,)) + vec.data[pos + 1 :]
                assert parse(bad) == [], (vec.name, pos, value)


@given(frames)
def test_round_trip(f: fr.Frame) -> None:
    data = f.encode()
    assert len(data) == fr.MIN_FRAME_LEN + len(f.payload)
    assert parse(data) == [f]


@given(st.lists(frames, max_size=8))
def test_stream_of_frames_split_anywhere(fs: list[fr.Frame]) -> None:
    data = b"".join(f.encode() for f in fs)
    parser = fr.FrameParser()
    out: list[fr.Frame] = []
    for i in range(0, len(data), 3):
        out += parser.feed(data[i : i + 3], 0.0)
    assert out == fs


@given(frames, st.data())
def test_single_byte_corruption_rejected(f: fr.Frame, data: st.DataObject) -> None:
    raw = f.encode()
    pos = data.draw(st.integers(0, len(raw) - 1))
    value = data.draw(st.integers(0, 255).filter(lambda v: v != raw[pos]))
    bad = raw[:pos] + bytes((value,)) + raw[pos + 1 :]
    got = parse(bad)
    # Never a frame made from the corrupted one; the only frame that may appear is one held
    # verbatim inside it (a payload may itself contain a valid frame).
    for g in got:
        assert g.encode() in bad[1:]


@given(frames, st.data())
def test_single_byte_corruption_then_resync(f: fr.Frame, data: st.DataObject) -> None:
    raw = f.encode()
    pos = data.draw(st.integers(1, len(raw) - 1))
    bit = data.draw(st.integers(0, 7))
    bad = raw[:pos] + bytes((raw[pos] ^ (1 << bit),)) + raw[pos + 1 :]
    parser = fr.FrameParser()
    assert parser.feed(bad, 0.0) == []
    follow = fr.Frame(1, fr.MsgType.GET_STATUS)
    # Sent after the inter-byte timeout (a LEN grown by the flip would swallow it otherwise).
    assert parser.feed(follow.encode(), 0.010) == [follow]


@given(frames, st.data())
def test_truncation_rejected(f: fr.Frame, data: st.DataObject) -> None:
    raw = f.encode()
    cut = data.draw(st.integers(0, len(raw) - 1))
    parser = fr.FrameParser()
    assert parser.feed(raw[:cut], 0.0) == []
    # The rest arriving after the inter-byte timeout must not complete the frame.
    assert parser.feed(raw[cut:], 0.010) == [] or cut == 0


@given(st.binary(max_size=200), frames)
def test_resync_after_garbage(garbage: bytes, f: fr.Frame) -> None:
    parser = fr.FrameParser()
    parser.feed(garbage, 0.0)
    assert parser.feed(f.encode(), 0.010) == [f]


@given(st.binary(max_size=200), frames)
def test_resync_after_garbage_without_pause(garbage: bytes, f: fr.Frame) -> None:
    """Back to back with garbage, the frame is still found (unless the garbage ends in what
    the parser takes for a frame that swallows it; then a 0x7E-free tail makes it certain)."""
    garbage = garbage.replace(b"\x7e", b"\x00")
    parser = fr.FrameParser()
    assert parser.feed(garbage, 0.0) == []
    assert parser.feed(f.encode(), 0.0) == [f]


@settings(max_examples=300)
@given(st.binary(min_size=1, max_size=80))
def test_random_bytes_never_yield_a_bad_crc_frame(noise: bytes) -> None:
    for g in parse(noise):
        assert g.encode() in noise


def test_len_over_32_is_a_framing_error_at_once() -> None:
    parser = fr.FrameParser()
    assert parser.feed(bytes([0x7E, 33]), 0.0) == []
    assert parser.counters.framing_errors == 1
    assert not parser.in_frame


def test_len_7e_rescans_from_it() -> None:
    """A 0x7E in the LEN position is > 32: it is rescanned as a possible start byte."""
    f = fr.Frame(5, fr.MsgType.ARM)
    assert parse(b"\x7e" + f.encode()) == [f]


def test_inter_byte_timeout_drops_half_frame() -> None:
    auth = fr.Auth(0x00010002, 77)
    raw = fr.encode_set_duty(3, 5000, auth)
    parser = fr.FrameParser()
    assert parser.feed(raw[:4], 0.0) == []
    assert parser.feed(raw[4:], 0.006) == []
    assert parser.counters.framing_errors == 1
    # Within the timeout it is fine.
    parser = fr.FrameParser()
    assert parser.feed(raw[:4], 0.0) == []
    assert parser.feed(raw[4:], 0.004) == [
        fr.Frame(3, fr.MsgType.SET_DUTY, auth.payload() + b"\x88\x13")]
    assert fr.split_auth(fr.Frame(3, fr.MsgType.SET_DUTY, auth.payload() + b"\x88\x13")) == (
        auth, b"\x88\x13")


def test_frame_starting_inside_a_broken_one_is_found() -> None:
    good = fr.encode_arm(9, fr.Auth(1, 1))
    broken = bytes([0x7E, 0x05, 0x01, 0x02]) + good  # claims 5 payload bytes, swallows `good`
    parser = fr.FrameParser()
    want = [fr.Frame(9, fr.MsgType.ARM, fr.Auth(1, 1).payload())]
    assert parser.feed(broken + b"\x00" * 6, 0.0) == want
    assert parser.counters.crc_errors == 1


def test_encode_rejects_bad_fields() -> None:
    with pytest.raises(fr.FrameError):
        fr.encode(256, 1)
    with pytest.raises(fr.FrameError):
        fr.encode(0, 1, bytes(33))
    with pytest.raises(fr.FrameError):
        fr.encode_set_duty(0, 70000, fr.Auth(1, 1))
    with pytest.raises(fr.FrameError):
        fr.split_auth(fr.Frame(0, fr.MsgType.ARM, bytes(7)))


def test_typed_replies_round_trip() -> None:
    ident = fr.Ident(1, 0, 1, 1, 200, 10000, 8)
    status = fr.Status(fr.FLAG_ARMED | fr.FLAG_CLAMPED, 0, 9000, 123456, 10, 1, 2, 3, 1)
    err = fr.ErrorReply(fr.ErrorCode.NOT_ARMED, fr.MsgType.SET_DUTY)
    for reply in (ident, status, err):
        frames_out = parse(fr.encode_reply(17, reply))
        assert len(frames_out) == 1 and frames_out[0].seq == 17
        assert fr.decode_reply(frames_out[0]) == reply
    assert status.armed and status.clamped and not status.fault_latched


def test_status_vector_decodes_to_fields() -> None:
    vec = next(v for v in VECTORS.frames if v.name == "status_reply")
    status = fr.decode_reply(parse(vec.data)[0])
    assert isinstance(status, fr.Status)
    assert (status.flags, status.duty, status.uptime_ms, status.frames_ok) == (1, 2500, 123456, 10)
    assert (status.tx_dropped, status.rx_errors, status.duty_b) == (3, 2, 1250)  # v4: duty_b


def test_set_duty2_vector_round_trips() -> None:
    """v4: SET_DUTY2 carries the session, the counter, duty_a and duty_b (12 bytes)."""
    vec = next(v for v in VECTORS.frames if v.name == "set_duty2")
    f = parse(vec.data)[0]
    assert f.type == fr.MsgType.SET_DUTY2 == 0x07
    assert len(f.payload) == fr.COMMAND_PAYLOAD_LEN[fr.MsgType.SET_DUTY2] == 12
    assert fr.split_auth(f)[0] == fr.Auth(0x12345678, 1)
    assert fr.decode_u16x2_args(f) == (2500, 1250)
    assert fr.encode_set_duty2(11, 2500, 1250, fr.Auth(0x12345678, 1)) == vec.data
    with pytest.raises(fr.FrameError):
        fr.encode_set_duty2(1, 0, 0x10000, fr.Auth(1, 1))
    with pytest.raises(fr.FrameError):
        fr.decode_u16x2_args(fr.Frame(0, fr.MsgType.SET_DUTY2, bytes(10)))


def test_decode_reply_rejects_wrong_length_and_type() -> None:
    with pytest.raises(fr.FrameError):
        fr.decode_reply(fr.Frame(0, fr.MsgType.STATUS, bytes(16)))
    with pytest.raises(fr.FrameError):
        fr.decode_reply(fr.Frame(0, fr.MsgType.SET_DUTY, bytes(2)))


def test_vector_parser_names_the_line() -> None:
    with pytest.raises(VectorFileError, match=r"x\.txt:2"):
        parse_vectors("# ok\nframe | a | zz | 0x01 1 -\n", source="x.txt")
