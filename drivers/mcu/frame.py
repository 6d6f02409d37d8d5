"""Frame codec of the smactl serial protocol v4 (the spec is `firmware/PROTOCOL.md`).

Wire format: ``0x7E | LEN | SEQ | TYPE | PAYLOAD[LEN] | CRC_HI | CRC_LO``. Multi-byte payload
fields are little-endian; the CRC-16/CCITT-FALSE over LEN..PAYLOAD is big-endian.

Pure code, no I/O: `encode` builds frames, `FrameParser` turns a byte stream into frames, and
the typed messages (`Ident`, `Status`, `ErrorReply`) have encoders and decoders for both sides.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

PROTOCOL_VERSION = 4  # v4: two PWM channels (SET_DUTY2, STATUS duty_b); the host speaks v4 only
CHANNELS = 2  # PWM channels of the v4 firmware (IDENT `channels`): A on pin 9, B on pin 10
DEFAULT_BAUD = 250000  # exact at 16 MHz with U2X (115200 is +2.1 % off: a build option only)
START = 0x7E
REPLY_BIT = 0x80  # TYPE >= 0x80 is a reply; the MCU ignores reply-typed frames (echo loops)
MAX_PAYLOAD = 32
HEADER_LEN = 4  # START, LEN, SEQ, TYPE
CRC_LEN = 2
MIN_FRAME_LEN = HEADER_LEN + CRC_LEN
MAX_FRAME_LEN = MIN_FRAME_LEN + MAX_PAYLOAD
INTER_BYTE_TIMEOUT_S = 0.005
INTER_BYTE_TIMEOUT_MS = 5  # the MCU: dropped when its 1 ms clock has advanced by more than 5
DUTY_FULL = 10000  # SET_DUTY / STATUS duty units: 0.01 %
PWM_STEPS = 1024  # the firmware's PWM: the pin is high for `ticks` of 1024 clocks
TIMEOUT_MIN_MS = 20
TIMEOUT_MAX_MS = 2000
IDENT_LEN = 18  # the IDENT payload (v3)
AUTH_LEN = 8  # v3: every command but HELLO starts with session u32 and counter u32
CTR_MAX = 0xFFFFFFFF  # the last counter of a session: a host that gets there says HELLO


class MsgType(IntEnum):
    HELLO = 0x01
    SET_DUTY = 0x02
    GET_STATUS = 0x03
    ARM = 0x04
    SET_TIMEOUT = 0x05
    DISARM = 0x06
    SET_DUTY2 = 0x07  # v4: duty_a and duty_b (an antagonistic pair) in one frame
    TEST_HANG = 0x7F
    IDENT = 0x81
    STATUS = 0x82
    ERROR = 0xFF


class ErrorCode(IntEnum):
    UNKNOWN_CMD = 1
    BAD_LENGTH = 2
    BAD_ARG = 3
    NOT_ARMED = 4
    STALE = 5  # the counter is not above the last accepted command's (a replay, a duplicate)
    BAD_SESSION = 6  # not the MCU's current session (an older one, or no HELLO since boot)


class FaultCode(IntEnum):
    NONE = 0
    COMM_TIMEOUT = 1
    WATCHDOG_RESET = 2
    BROWNOUT = 3  # the MCU booted after a brown-out: the host re-arms only on an explicit ARM


class ResetCause(IntEnum):
    """Bits of MCUSR as reported in IDENT/STATUS `reset_cause`."""

    PORF = 0x01
    EXTRF = 0x02
    BORF = 0x04
    WDRF = 0x08


FLAG_ARMED = 0x01
FLAG_FAULT = 0x02
FLAG_CLAMPED = 0x04

# Payload length of every command, the session and counter included (requests with another
# LEN get ERROR BAD_LENGTH).
COMMAND_PAYLOAD_LEN: dict[int, int] = {
    MsgType.HELLO: 0,
    MsgType.SET_DUTY: AUTH_LEN + 2,
    MsgType.GET_STATUS: AUTH_LEN,
    MsgType.ARM: AUTH_LEN,
    MsgType.SET_TIMEOUT: AUTH_LEN + 2,
    MsgType.DISARM: AUTH_LEN,
    MsgType.SET_DUTY2: AUTH_LEN + 4,
    MsgType.TEST_HANG: AUTH_LEN,
}


class FrameError(ValueError):
    """A frame or payload that does not follow PROTOCOL.md."""


def pwm_ticks(duty: int, duty_max: int = DUTY_FULL) -> int:
    """PWM high ticks (of 1024) the firmware applies for a commanded duty (0.01 %).

    min(duty, duty_max) rounded to the nearest tick, then lowered to the most ticks whose duty
    does not exceed `duty_max` (floor(duty_max * 1024 / 10000)). Duty 1..4 gives 0 (off)."""
    duty = min(max(duty, 0), duty_max, DUTY_FULL)
    ticks = (duty * PWM_STEPS + DUTY_FULL // 2) // DUTY_FULL
    return min(ticks, duty_max * PWM_STEPS // DUTY_FULL)


def ticks_duty(ticks: int) -> int:
    """The duty (0.01 %) that `ticks` of 1024 give, rounded: what STATUS reports."""
    return (ticks * DUTY_FULL + PWM_STEPS // 2) // PWM_STEPS


def applied_duty(duty: int, duty_max: int = DUTY_FULL) -> int:
    """The duty STATUS reports after SET_DUTY `duty` (ceiling and quantisation applied); never
    above `duty_max`. The host compares a STATUS with this, not with what it sent."""
    return ticks_duty(pwm_ticks(duty, duty_max))


def mix32(x: int) -> int:
    """The firmware's 32-bit finaliser (xorshift-multiply), a bijection on u32."""
    x &= 0xFFFFFFFF
    x ^= x >> 16
    x = (x * 0x7FEB352D) & 0xFFFFFFFF
    x ^= x >> 15
    x = (x * 0x846CA68B) & 0xFFFFFFFF
    x ^= x >> 16
    return x


def session_number(board_id: int, epoch: int, hellos: int) -> int:
    """The session HELLO number `hellos` (1..65535) of boot epoch `epoch` begins on a board:
    mix32((epoch << 16 | hellos) ^ board_id). Never the same twice on one board (until its
    epoch wraps after 65536 boots), unrelated between boards. The MCU skips 0 ("none")."""
    return mix32((((epoch & 0xFFFF) << 16) | (hellos & 0xFFFF)) ^ board_id)


@dataclass(frozen=True)
class Auth:
    """The freshness fields every command but HELLO begins with (v3): the session the MCU
    announced in its IDENT and a counter strictly above the last accepted one in it."""

    session: int
    ctr: int

    def payload(self) -> bytes:
        return _AUTH.pack(self.session, self.ctr)


def split_auth(frame: Frame) -> tuple[Auth, bytes]:
    """(auth, arguments) of a command frame (MCU side); FrameError when it is too short."""
    if len(frame.payload) < AUTH_LEN:
        raise FrameError(f"payload has {len(frame.payload)} bytes, fewer than {AUTH_LEN}")
    session, ctr = _AUTH.unpack(frame.payload[:AUTH_LEN])
    return Auth(session, ctr), frame.payload[AUTH_LEN:]


def crc16(body: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout)."""
    return binascii.crc_hqx(body, 0xFFFF)


@dataclass(frozen=True)
class Frame:
    seq: int
    type: int
    payload: bytes = b""

    def encode(self) -> bytes:
        return encode(self.seq, self.type, self.payload)


def encode(seq: int, type: int, payload: bytes = b"") -> bytes:
    """Encode one frame; raises FrameError for fields out of range."""
    if not 0 <= seq <= 0xFF:
        raise FrameError(f"seq {seq} outside 0..255")
    if not 0 <= type <= 0xFF:
        raise FrameError(f"type {type} outside 0..255")
    if len(payload) > MAX_PAYLOAD:
        raise FrameError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes((len(payload), seq, type)) + bytes(payload)
    return bytes((START,)) + body + crc16(body).to_bytes(2, "big")


# --- incremental parser -------------------------------------------------------------------


@dataclass
class ParserCounters:
    frames_ok: int = 0
    crc_errors: int = 0
    framing_errors: int = 0  # LEN > 32 and inter-byte timeouts


class FrameParser:
    """Byte-by-byte receive state machine of PROTOCOL.md ("Receiving").

    `feed(data, now_s)` returns the frames completed by `data`. All bytes of one call share the
    timestamp `now_s`; a gap of more than `inter_byte_timeout_s` between two bytes of one frame
    drops the half frame (framing error). A CRC mismatch, LEN > 32 or (v2) that timeout rescans
    from the byte after the false start, so a real frame that began inside the broken one is
    still found.

    `on_frame`, if given, is called with each frame the moment it is found, with the counters
    as they are then (what the firmware's callback sees: the MCU model replies from it).
    """

    def __init__(
        self, inter_byte_timeout_s: float = INTER_BYTE_TIMEOUT_S,
        on_frame: Callable[[Frame], None] | None = None,
    ) -> None:
        self.inter_byte_timeout_s = inter_byte_timeout_s
        self.on_frame = on_frame
        self.counters = ParserCounters()
        self._buf = bytearray()  # bytes of the frame in progress, from its 0x7E on
        self._last_s: float | None = None

    @property
    def in_frame(self) -> bool:
        return bool(self._buf)

    def reset(self) -> None:
        self._buf.clear()
        self._last_s = None

    def expire(self, now_s: float) -> list[Frame]:
        """Drop a half frame whose next byte is overdue (call when idle) and rescan the bytes
        held after its false 0x7E (protocol v2): returns the frames that completes. What is
        left is as old, so a half frame behind it is dropped too (one framing error each)."""
        frames: list[Frame] = []
        while (
            self._buf
            and self._last_s is not None
            and now_s - self._last_s > self.inter_byte_timeout_s
        ):
            self.counters.framing_errors += 1
            held = bytes(self._buf[1:])
            self._buf.clear()
            frames += self._scan(bytearray(held))
        return frames

    def feed(self, data: bytes, now_s: float) -> list[Frame]:
        """The frames completed by `data` (received at `now_s`), after any the inter-byte
        timeout's rescan completes first. The clock's unit is the caller's, the same as
        `inter_byte_timeout_s`: seconds on the host, integer milliseconds in the MCU model."""
        frames = self.expire(now_s)
        if data:
            self._last_s = now_s
        frames += self._scan(bytearray(data))
        return frames

    def _scan(self, pending: bytearray) -> list[Frame]:
        frames: list[Frame] = []
        pos = 0
        while pos < len(pending):
            byte = pending[pos]
            pos += 1
            buf = self._buf
            if not buf:
                if byte == START:
                    buf.append(byte)
                continue
            buf.append(byte)
            if len(buf) == 2 and byte > MAX_PAYLOAD:
                # LEN > 32: framing error, rescan from the byte after the 0x7E (the LEN byte).
                self.counters.framing_errors += 1
                pending[pos:pos] = buf[1:]
                buf.clear()
                continue
            if len(buf) >= 2 and len(buf) == MIN_FRAME_LEN + buf[1]:
                body = bytes(buf[1:-CRC_LEN])
                if crc16(body) == int.from_bytes(buf[-CRC_LEN:], "big"):
                    self.counters.frames_ok += 1
                    f = Frame(seq=buf[2], type=buf[3], payload=bytes(buf[4:-CRC_LEN]))
                    frames.append(f)
                    buf.clear()
                    if self.on_frame is not None:
                        self.on_frame(f)
                else:
                    self.counters.crc_errors += 1
                    pending[pos:pos] = buf[1:]
                    buf.clear()
        return frames


# --- typed messages -----------------------------------------------------------------------

_IDENT = struct.Struct("<BBBBHHBIBI")
_AUTH = struct.Struct("<II")
_STATUS = struct.Struct("<BBHIHHHHBHHH")  # v4: 23 bytes, duty_b last
_ERROR = struct.Struct("<BB")
_U16 = struct.Struct("<H")
_U16X2 = struct.Struct("<HH")


@dataclass(frozen=True)
class Ident:
    protocol_version: int
    fw_major: int
    fw_minor: int
    channels: int
    timeout_ms: int
    duty_max: int
    reset_cause: int
    board_id: int = 0  # u32 from the MCU's EEPROM, never 0 or 0xFFFFFFFF on real firmware
    fault: int = 0  # v3: the latched fault (FaultCode), as in STATUS
    session: int = 0  # v3: the session this HELLO began; every command carries it

    def payload(self) -> bytes:
        return _IDENT.pack(
            self.protocol_version, self.fw_major, self.fw_minor, self.channels,
            self.timeout_ms, self.duty_max, self.reset_cause, self.board_id, self.fault,
            self.session,
        )


@dataclass(frozen=True)
class Status:
    flags: int
    fault: int
    duty: int  # applied (ceiling and PWM quantisation), 0..duty_max
    uptime_ms: int
    frames_ok: int  # CRC-valid command frames (reply-typed ones are not counted)
    crc_errors: int
    framing_errors: int
    cmd_timeouts: int
    reset_cause: int
    tx_dropped: int = 0  # replies dropped because the MCU's TX ring was full (wraps)
    rx_errors: int = 0  # UART framing/overrun errors (FE0/DOR0, RX ring full) (wraps)
    duty_b: int = 0  # v4: channel B's applied duty, as `duty` (0 after SET_DUTY)

    @property
    def armed(self) -> bool:
        return bool(self.flags & FLAG_ARMED)

    @property
    def fault_latched(self) -> bool:
        return bool(self.flags & FLAG_FAULT)

    @property
    def clamped(self) -> bool:
        return bool(self.flags & FLAG_CLAMPED)

    def payload(self) -> bytes:
        return _STATUS.pack(
            self.flags, self.fault, self.duty, self.uptime_ms, self.frames_ok,
            self.crc_errors, self.framing_errors, self.cmd_timeouts, self.reset_cause,
            self.tx_dropped, self.rx_errors, self.duty_b,
        )


@dataclass(frozen=True)
class ErrorReply:
    code: int
    request_type: int

    def payload(self) -> bytes:
        return _ERROR.pack(self.code, self.request_type)


Reply = Ident | Status | ErrorReply

_REPLY_TYPES: dict[type, int] = {
    Ident: MsgType.IDENT,
    Status: MsgType.STATUS,
    ErrorReply: MsgType.ERROR,
}


def code_name(enum: type[IntEnum], code: int) -> str:
    """Name of a code, or 'UNKNOWN(n)' for a value the spec does not define."""
    try:
        return enum(code).name
    except ValueError:
        return f"UNKNOWN({code})"


def encode_reply(seq: int, reply: Reply) -> bytes:
    return encode(seq, _REPLY_TYPES[type(reply)], reply.payload())


def decode_reply(frame: Frame) -> Reply:
    """Decode an IDENT, STATUS or ERROR frame; FrameError for anything else."""
    layouts: dict[int, tuple[struct.Struct, type]] = {
        MsgType.IDENT: (_IDENT, Ident),
        MsgType.STATUS: (_STATUS, Status),
        MsgType.ERROR: (_ERROR, ErrorReply),
    }
    if frame.type not in layouts:
        raise FrameError(f"type 0x{frame.type:02x} is not a reply")
    layout, cls = layouts[frame.type]
    if len(frame.payload) != layout.size:
        raise FrameError(
            f"{MsgType(frame.type).name} payload has {len(frame.payload)} bytes, "
            f"expected {layout.size}"
        )
    return cls(*layout.unpack(frame.payload))


# Command encoders (host side). Every command but HELLO carries `auth` (v3).


def encode_hello(seq: int) -> bytes:
    return encode(seq, MsgType.HELLO)


def encode_command(seq: int, type_: int, auth: Auth, args: bytes = b"") -> bytes:
    return encode(seq, type_, auth.payload() + args)


def encode_set_duty(seq: int, duty: int, auth: Auth) -> bytes:
    """`duty` in protocol units 0..10000 (0.01 %)."""
    if not 0 <= duty <= 0xFFFF:
        raise FrameError(f"duty {duty} does not fit u16")
    return encode_command(seq, MsgType.SET_DUTY, auth, _U16.pack(duty))


def encode_set_duty2(seq: int, duty_a: int, duty_b: int, auth: Auth) -> bytes:
    """SET_DUTY2 (v4): channel A's and channel B's duty in one frame, protocol units 0..10000
    (0.01 %) each."""
    for name, duty in (("duty_a", duty_a), ("duty_b", duty_b)):
        if not 0 <= duty <= 0xFFFF:
            raise FrameError(f"{name} {duty} does not fit u16")
    return encode_command(seq, MsgType.SET_DUTY2, auth, _U16X2.pack(duty_a, duty_b))


def encode_get_status(seq: int, auth: Auth) -> bytes:
    return encode_command(seq, MsgType.GET_STATUS, auth)


def encode_arm(seq: int, auth: Auth) -> bytes:
    return encode_command(seq, MsgType.ARM, auth)


def encode_set_timeout(seq: int, timeout_ms: int, auth: Auth) -> bytes:
    if not 0 <= timeout_ms <= 0xFFFF:
        raise FrameError(f"timeout_ms {timeout_ms} does not fit u16")
    return encode_command(seq, MsgType.SET_TIMEOUT, auth, _U16.pack(timeout_ms))


def encode_disarm(seq: int, auth: Auth) -> bytes:
    return encode_command(seq, MsgType.DISARM, auth)


def encode_test_hang(seq: int, auth: Auth) -> bytes:
    return encode_command(seq, MsgType.TEST_HANG, auth)


class HostSession:
    """The host's side of one session: the number from the MCU's IDENT and the counter, one up
    for every request (a retry is a new request). Tests use it to speak v4 by hand."""

    def __init__(self, session: int, ctr: int = 0) -> None:
        self.session = session
        self.ctr = ctr

    @classmethod
    def from_ident(cls, ident: Ident) -> HostSession:
        return cls(ident.session)

    def next(self) -> Auth:
        self.ctr += 1
        return Auth(self.session, self.ctr)

    def set_duty(self, seq: int, duty: int) -> bytes:
        return encode_set_duty(seq, duty, self.next())

    def set_duty2(self, seq: int, duty_a: int, duty_b: int) -> bytes:
        return encode_set_duty2(seq, duty_a, duty_b, self.next())

    def get_status(self, seq: int) -> bytes:
        return encode_get_status(seq, self.next())

    def arm(self, seq: int) -> bytes:
        return encode_arm(seq, self.next())

    def disarm(self, seq: int) -> bytes:
        return encode_disarm(seq, self.next())

    def set_timeout(self, seq: int, timeout_ms: int) -> bytes:
        return encode_set_timeout(seq, timeout_ms, self.next())

    def test_hang(self, seq: int) -> bytes:
        return encode_test_hang(seq, self.next())

    def command(self, seq: int, type_: int, args: bytes = b"") -> bytes:
        return encode_command(seq, type_, self.next(), args)


def decode_u16_arg(frame: Frame) -> int:
    """The u16 argument of SET_DUTY / SET_TIMEOUT after the auth (MCU side); FrameError on a
    bad length."""
    _auth, args = split_auth(frame)
    if len(args) != _U16.size:
        raise FrameError(f"arguments have {len(args)} bytes, expected 2")
    return int(_U16.unpack(args)[0])



def decode_u16x2_args(frame: Frame) -> tuple[int, int]:
    """(duty_a, duty_b) of SET_DUTY2 after the auth (MCU side); FrameError on a bad length."""
    _auth, args = split_auth(frame)
    if len(args) != _U16X2.size:
        raise FrameError(f"arguments have {len(args)} bytes, expected 4")
    a, b = _U16X2.unpack(args)
    return int(a), int(b)
