"""OpenIGTLink wire format, the parts the tracker client reads: header, extended header,
metadata and the TRANSFORM body. Pure functions over bytes; no I/O.

Layout (all big-endian), from the OpenIGTLink protocol description (v1, v2, v3):

- header, 58 bytes: version u16 | type char[12] | device name char[20] | time stamp u64
  (upper 32 bits: Unix seconds, lower 32 bits: fraction of a second in units of 2^-32) |
  body size u64 | CRC-64 (ECMA-182) of the body u64. Text fields are NUL-padded.
- version >= 2: the body starts with a 12-byte extended header: its own size u16 |
  metadata header size u16 | metadata size u32 | message id u32; then the content; then the
  metadata header (entry count u16, then per entry key size u16 | value encoding u16 (IANA
  MIBenum) | value size u32) and the keys and values, back to back.
- TRANSFORM content, 48 bytes: 12 float32, the rotation column by column (R11 R21 R31, R12 R22
  R32, R13 R23 R33) then the translation (TX TY TZ).

Why our own parser (pyigtl's `MessageBase.parse_header` / `unpack` were used before): pyigtl
decodes the device name and type as UTF-8 (a non-UTF-8 name in *any* message raised and dropped
the connection) and raises a bare `TypeError` for metadata that is not ASCII/UTF-8 (e.g.
ISO-8859-1, MIBenum 4), which ended the old client's receive thread. Here the name and type stay
bytes (compared against the configured names' bytes), metadata is decoded per its declared
encoding, and every malformation is a `WireError` naming the cause, so the caller can skip the
one message. The CRC-64 is still pyigtl's function.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pyigtl.messages import CRC64

HEADER_SIZE = 58
EXT_HEADER_SIZE = 12
TRANSFORM_SIZE = 48
SUPPORTED_VERSIONS = (1, 2, 3)

_HEADER = struct.Struct(">H12s20sIIQQ")
_EXT_HEADER = struct.Struct(">HHII")
_META_ENTRY = struct.Struct(">HHI")
_TRANSFORM = struct.Struct(">12f")

#: IANA MIBenum -> Python codec, for metadata values (the ones OpenIGTLink senders use)
MIB_CODECS = {3: "ascii", 4: "latin-1", 106: "utf-8", 1013: "utf-16-be", 1014: "utf-16-le",
              1015: "utf-16"}


class WireError(ValueError):
    """A message that cannot be decoded; the text names the field and the cause."""


class StreamError(WireError):
    """A header that cannot be an OpenIGTLink header: the stream is out of step."""


@dataclass(frozen=True)
class Header:
    version: int
    type_raw: bytes  # NUL padding stripped, not decoded
    name_raw: bytes
    timestamp_s: float  # sender's Unix time; 0.0 means "no time stamp"
    body_size: int
    crc: int

    @property
    def type_text(self) -> str:
        return self.type_raw.decode("ascii", "replace")

    @property
    def name_text(self) -> str:
        """For logs only: undecodable bytes shown as escapes."""
        return self.name_raw.decode("utf-8", "backslashreplace")


def parse_header(data: bytes, max_body_bytes: int) -> Header:
    """The 58-byte header. `StreamError` if it cannot be one (unknown version, a type that is
    not printable ASCII, a body over `max_body_bytes`): then nothing after it can be trusted."""
    if len(data) != HEADER_SIZE:
        raise StreamError(f"header of {len(data)} bytes, expected {HEADER_SIZE}")
    version, type_raw, name_raw, sec, frac, body_size, crc = _HEADER.unpack(data)
    type_raw = type_raw.rstrip(b"\0")
    if version not in SUPPORTED_VERSIONS:
        raise StreamError(f"header version {version} (supported: 1, 2, 3)")
    if not type_raw or not all(0x20 < b < 0x7F for b in type_raw):
        raise StreamError(f"message type {type_raw!r} is not printable ASCII")
    if body_size > max_body_bytes:
        raise StreamError(f"body of {body_size} bytes (limit {max_body_bytes})")
    return Header(version, type_raw, name_raw.rstrip(b"\0"), sec + frac / 2**32, body_size, crc)


def crc_ok(header: Header, body: bytes) -> bool:
    return int(CRC64(body)) == header.crc


def split_body(header: Header, body: bytes,
               errors: list[str] | None = None) -> tuple[bytes, dict[str, str]]:
    """(content, metadata) of a body; version 1 has no metadata. `WireError` if malformed.
    With an ``errors`` list, a metadata value (or key) that cannot be decoded (an unknown
    MIBenum, bytes not in the declared encoding) is decoded with replacement characters and
    its cause appended there instead of raising: the message stays usable."""
    if header.version < 2:
        return body, {}
    if len(body) < EXT_HEADER_SIZE:
        raise WireError(f"body of {len(body)} bytes has no room for the extended header")
    ext_size, meta_header_size, meta_size, _msg_id = _EXT_HEADER.unpack_from(body)
    if ext_size < EXT_HEADER_SIZE:
        raise WireError(f"extended header size {ext_size} < {EXT_HEADER_SIZE}")
    meta_total = meta_header_size + meta_size
    if ext_size + meta_total > len(body):
        raise WireError(f"extended header ({ext_size}) + metadata ({meta_total}) exceed the "
                        f"body ({len(body)} bytes)")
    content = body[ext_size:len(body) - meta_total]
    meta = body[len(body) - meta_total:]
    return content, parse_metadata(meta, meta_header_size, errors)


def parse_metadata(meta: bytes, meta_header_size: int,
                   errors: list[str] | None = None) -> dict[str, str]:
    """Metadata header + keys/values. Keys are ASCII/UTF-8 by the protocol; values are
    decoded by their MIBenum. `WireError` for an unknown encoding or undecodable text, unless
    an ``errors`` list is given (``split_body``): then the text is decoded with replacement
    characters (U+FFFD) and the cause appended to it. Sizes that do not add up always raise."""
    if not meta:
        return {}
    if meta_header_size < 2:
        raise WireError(f"metadata header size {meta_header_size} < 2")
    (count,) = struct.unpack_from(">H", meta)
    if 2 + count * _META_ENTRY.size != meta_header_size:
        raise WireError(f"metadata header of {meta_header_size} bytes for {count} entries")
    out: dict[str, str] = {}
    pos = meta_header_size
    for i in range(count):
        key_size, encoding, value_size = _META_ENTRY.unpack_from(meta, 2 + i * _META_ENTRY.size)
        key_raw = meta[pos:pos + key_size]
        value_raw = meta[pos + key_size:pos + key_size + value_size]
        pos += key_size + value_size
        if pos > len(meta):
            raise WireError(f"metadata entry {i} runs past the end of the body")
        codec = MIB_CODECS.get(encoding)
        if codec is None:
            cause = f"metadata entry {i}: unknown value encoding (MIBenum {encoding})"
            if errors is None:
                raise WireError(cause)
            errors.append(cause)
            out[key_raw.decode("utf-8", "replace")] = value_raw.decode("ascii", "replace")
            continue
        try:
            key = key_raw.decode("utf-8")
            out[key] = value_raw.decode(codec)
        except UnicodeDecodeError as exc:
            if errors is None:
                raise WireError(f"metadata entry {i}: not {codec}: {exc}") from None
            key = key_raw.decode("utf-8", "replace")
            errors.append(f"metadata entry {i} ({key}): not {codec}: {exc}")
            out[key] = value_raw.decode(codec, "replace")
    return out


def transform_matrix(content: bytes) -> NDArray[np.float64]:
    """4×4 homogeneous matrix (sender's units) from the 48-byte TRANSFORM content."""
    if len(content) != TRANSFORM_SIZE:
        raise WireError(f"TRANSFORM content of {len(content)} bytes, expected {TRANSFORM_SIZE}")
    v = _TRANSFORM.unpack(content)
    T = np.eye(4)
    T[:3, :3] = np.array(v[:9], dtype=float).reshape(3, 3).T  # sent column by column
    T[:3, 3] = v[9:]
    return T
