"""A damage-tolerant linear scan of an MCAP file: every intact record, and what was lost.

`mcap`'s `StreamReader(validate_crcs=True)` raises at the first bad chunk CRC, so a reader that
stops there keeps only the part before the damage (one flipped bit in a 2000-cycle log kept 956
cycles and the rest was silently dropped). This scan parses the record framing itself and:

- checks each chunk (header structure, decompression, `uncompressed_crc`) and each attachment's
  CRC; a bad one is reported as `Damage` and skipped, and the scan goes on with the next record;
- counts what a damaged chunk held from the message index records the writer puts right after
  it (per channel, with the time range): the loss is named, not guessed;
- when the framing itself is hit (a flipped opcode or length), searches forward for the next
  chunk whose structure and CRC check out and resumes there (CRC-32 makes a false resync
  practically impossible); the skipped bytes are reported with the time range they lie in;
- stops at a cut (a crashed file's unfinished tail), which is *not* damage: `ScanEnd` says where;
- checks the data section CRC at `DataEnd` (damage outside chunks and attachments: metadata or
  index records, which carry no CRC of their own);
- takes schemas and channels from the summary section first when the file is complete, so that
  a damaged first chunk (where the writer put the channel records) does not orphan the rest.
  A crashed file has no summary: if its first chunk is damaged, the messages of later chunks
  cannot be interpreted and are reported as lost (documented limit).

A file whose first bytes are not the MCAP magic raises `NotMcapError`; an empty file, or one cut
inside the magic, is an MCAP file that was never flushed (no records).
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import breakup_chunk

__all__ = ["MAGIC", "Damage", "DamagedLogError", "NotMcapError", "ScanEnd", "scan"]

MAGIC = b"\x89MCAP0\r\n"
_FRAME = struct.Struct("<BQ")  # opcode, record length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_COMPRESSIONS = (b"", b"zstd", b"lz4")
_FOOTER_LEN = 9 + 20


class NotMcapError(ValueError):
    """The file does not start with the MCAP magic."""


@dataclass(frozen=True)
class Damage:
    """A damaged region: a chunk (or other record) whose CRC or structure failed."""

    offset: int  # byte offset of the damaged record (or of the skipped bytes)
    length: int  # bytes skipped
    what: str  # "chunk", "attachment", "records", "data section"
    reason: str
    start_ns: int | None = None  # log-time range of what was lost (None: unknown)
    end_ns: int | None = None
    messages: int | None = None  # messages lost (None: unknown)
    by_channel: dict[int, int] = field(default_factory=dict)

    def describe(self, topics: dict[int, str] | None = None) -> str:
        n = "an unknown number of" if self.messages is None else str(self.messages)
        when = ""
        if self.start_ns is not None and self.end_ns is not None:
            when = f" between log times {self.start_ns / 1e9:.3f} and {self.end_ns / 1e9:.3f} s"
        per = ""
        if self.by_channel:
            names = topics or {}
            per = " (" + ", ".join(f"{names.get(c, f'channel {c}')} {k}"
                                   for c, k in sorted(self.by_channel.items())) + ")"
        return (f"damaged {self.what} at byte {self.offset} ({self.length} bytes, {self.reason}): "
                f"{n} messages lost{when}{per}")


class DamagedLogError(ValueError):
    """A log with damaged records; `damage` says what was lost."""

    def __init__(self, path: str, damage: list[Damage], topics: dict[int, str] | None = None):
        self.path = path
        self.damage = damage
        lines = "; ".join(d.describe(topics) for d in damage)
        super().__init__(f"{path}: {len(damage)} damaged region(s): {lines} "
                         f"(`smactl log recover {path}` keeps every intact chunk)")


@dataclass(frozen=True)
class ScanEnd:
    """The last item of a scan: how it ended."""

    reached_end: bool  # the data section was read to DataEnd
    truncated_at: int | None  # byte offset of an unfinished tail (a crash), if any
    detail: str  # "" or what ended the scan early


def _u64(buf: Any, pos: int) -> int:
    return int(struct.unpack_from("<Q", buf, pos)[0])


def _chunk_at(buf: Any, pos: int, size: int) -> tuple[list[Any], int, int, int] | str:
    """Parse and check the chunk record at `pos`: (records, start_ns, end_ns, record_end) or a
    string saying why it is not a sound chunk."""
    if pos + 9 + _CHUNK_HEAD.size > size:
        return "cut"
    op, length = _FRAME.unpack_from(buf, pos)
    if op != Opcode.CHUNK:
        return "not a chunk"
    end = pos + 9 + length
    if end > size:
        return "cut"
    start_ns, end_ns, usize, crc, clen = _CHUNK_HEAD.unpack_from(buf, pos + 9)
    p = pos + 9 + _CHUNK_HEAD.size
    comp = bytes(buf[p:p + clen]) if clen <= 4 else b"?"
    if comp not in _COMPRESSIONS:
        return "bad chunk header (compression)"
    p += clen
    if p + 8 > end or _u64(buf, p) != end - p - 8:
        return "bad chunk header (length)"
    data = bytes(buf[p + 8:end])
    try:
        chunk = Chunk(compression=comp.decode(), data=data, message_start_time=start_ns,
                      message_end_time=end_ns, uncompressed_crc=crc, uncompressed_size=usize)
        records = breakup_chunk(chunk, validate_crc=True)
    except Exception as exc:  # decompression error, CRC mismatch, bad inner record
        return f"{type(exc).__name__}: {exc}"[:200]
    return records, start_ns, end_ns, end


def _resync(buf: Any, pos: int, size: int) -> int | None:
    """The offset of the next sound chunk after `pos`, or None."""
    q = pos
    while True:
        q = buf.find(b"\x06", q + 1)
        if q < 0 or q + 9 > size:
            return None
        if isinstance(_chunk_at(buf, q, size), tuple):
            return q


def _summary_channels(buf: Any, size: int) -> tuple[dict[int, Schema], dict[int, Channel]]:
    """Schemas and channels repeated in a complete file's summary section (empty if none)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    if size < len(MAGIC) * 2 + _FOOTER_LEN or bytes(buf[size - 8:size]) != MAGIC:
        return schemas, channels
    f = size - 8 - _FOOTER_LEN
    try:
        op, _ = _FRAME.unpack_from(buf, f)
        if op != Opcode.FOOTER:
            return schemas, channels
        pos = _u64(buf, f + 9)
        while 0 < pos < f:
            op, length = _FRAME.unpack_from(buf, pos)
            body = bytes(buf[pos + 9:pos + 9 + length])
            if op == Opcode.SCHEMA:
                s = Schema.read(ReadDataStream(BytesIO(body)))
                schemas[s.id] = s
            elif op == Opcode.CHANNEL:
                c = Channel.read(ReadDataStream(BytesIO(body)))
                channels[c.id] = c
            elif op not in (Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX, Opcode.METADATA_INDEX,
                            Opcode.STATISTICS, Opcode.SUMMARY_OFFSET):
                break
            pos += 9 + length
    except Exception:  # a damaged summary: the data section's own records still count
        return {}, {}
    return schemas, channels


def scan(path: str | os.PathLike[str]) -> Iterator[Any]:
    """Yield Schema, Channel, Message, Attachment, Metadata records in file order, `Damage` for
    each damaged region, and a final `ScanEnd`. Raises NotMcapError, OSError."""
    p = Path(path)
    with open(p, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size == 0:
            yield ScanEnd(False, 0, "empty file (never flushed)")
            return
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            yield from _scan(buf, size, str(p))


def _scan(buf: Any, size: int, name: str) -> Iterator[Any]:
    head = bytes(buf[:min(size, len(MAGIC))])
    if head != MAGIC[:len(head)]:
        raise NotMcapError(f"{name}: not an MCAP file (it does not start with the MCAP magic)")
    if size < len(MAGIC):
        yield ScanEnd(False, 0, "cut inside the magic (never flushed)")
        return
    schemas, channels = _summary_channels(buf, size)
    yield from schemas.values()
    yield from channels.values()
    pos = len(MAGIC)
    last_ns: int | None = None  # log time of the last intact message (for resync ranges)
    pending: Damage | None = None  # a damaged chunk waiting for its message index records
    pending_idx: dict[int, list[int]] = {}

    damaged = False

    def settle() -> Iterator[Damage]:
        nonlocal pending, pending_idx, damaged
        if pending is None:
            return
        d = pending
        if pending_idx:
            times = [t for ts in pending_idx.values() for t in ts]
            d = Damage(d.offset, d.length, d.what, d.reason, min(times), max(times),
                       len(times), {c: len(ts) for c, ts in pending_idx.items()})
        pending, pending_idx = None, {}
        damaged = True
        yield d

    while True:
        if pos + 9 > size:
            yield from settle()
            yield ScanEnd(False, pos, "" if pos == size else f"cut at byte {pos}")
            return
        op, length = _FRAME.unpack_from(buf, pos)
        end = pos + 9 + length
        if op == Opcode.MESSAGE_INDEX and pending is not None and end <= size:
            try:
                idx = MessageIndex.read(ReadDataStream(BytesIO(bytes(buf[pos + 9:end]))))
                pending_idx.setdefault(idx.channel_id, []).extend(t for t, _ in idx.records)
                pos = end
                continue
            except Exception:
                pass  # fall through: treated like any bad record below
        if op != Opcode.MESSAGE_INDEX:
            yield from settle()
        bad: str | None = None
        if op == Opcode.CHUNK:
            got = _chunk_at(buf, pos, size)
            if isinstance(got, tuple):
                records, _s, _e, end = got
                for rec in records:
                    if isinstance(rec, Message):
                        last_ns = rec.log_time
                    yield rec
                pos = end
                continue
            if got == "cut" and _resync(buf, pos, size) is None:
                yield ScanEnd(False, pos, f"cut inside the chunk at byte {pos}")
                return
            if end <= size and not got.startswith("bad chunk header"):
                # framing intact: skip exactly this chunk, count it from its message index
                s_ns, e_ns = _u64(buf, pos + 9), _u64(buf, pos + 17)
                pending = Damage(pos, end - pos, "chunk", got, s_ns, e_ns)
                pos = end
                continue
            bad = got
        elif end > size:
            nxt = _resync(buf, pos, size)
            if nxt is None:
                yield ScanEnd(False, pos, f"cut inside a record at byte {pos}")
                return
            bad = f"record length {length} runs past the end of the file"
        elif op == Opcode.DATA_END:
            crc = struct.unpack_from("<I", buf, pos + 9)[0] if length >= 4 else 0
            if crc and not damaged and _crc32(buf, pos) != crc:
                yield Damage(0, 0, "data section", "data section CRC mismatch (damage outside "
                             "the chunks is possible: metadata or index records)")
            yield ScanEnd(True, None, "")
            return
        elif op == Opcode.FOOTER:
            yield ScanEnd(True, None, "")
            return
        else:
            body = bytes(buf[pos + 9:end])
            try:
                rec = _plain_record(op, body)
            except Exception as exc:
                bad = f"{type(exc).__name__}: {exc}"[:200]
            else:
                if rec == _BAD_ATTACHMENT:  # framing intact: skip exactly this record
                    damaged = True
                    yield Damage(pos, end - pos, "attachment", "CRC mismatch", messages=0)
                    pos = end
                    continue
                if isinstance(rec, str):
                    bad = rec
                else:
                    if isinstance(rec, Message):
                        last_ns = rec.log_time
                    if rec is not None:
                        yield rec
                    pos = end
                    continue
        # the framing cannot be trusted: find the next sound chunk
        nxt = _resync(buf, pos, size)
        if nxt is None:
            damaged = True
            yield Damage(pos, size - pos, "records", bad or "unreadable", last_ns, None)
            yield ScanEnd(False, None, f"unreadable from byte {pos} to the end")
            return
        next_ns = _u64(buf, nxt + 9)
        damaged = True
        yield Damage(pos, nxt - pos, "records", bad or "unreadable", last_ns, next_ns)
        pos = nxt


_BAD_ATTACHMENT = "attachment CRC mismatch"


def _crc32(buf: Any, end: int, step: int = 1 << 24) -> int:
    """CRC-32 of buf[:end], read in slices (no copy of a whole large file)."""
    crc = 0
    for a in range(0, end, step):
        crc = zlib.crc32(buf[a:min(a + step, end)], crc)
    return crc


def _plain_record(op: int, body: bytes) -> Any:
    """A non-chunk data-section record (None for ones a reader does not need)."""
    stream = ReadDataStream(BytesIO(body))
    if op == Opcode.ATTACHMENT:
        crc = struct.unpack_from("<I", body, len(body) - 4)[0]
        if crc and zlib.crc32(body[:-4]) != crc:
            return _BAD_ATTACHMENT
        return Attachment.read(stream)
    if op == Opcode.METADATA:
        return Metadata.read(stream)
    if op == Opcode.SCHEMA:
        return Schema.read(stream)
    if op == Opcode.CHANNEL:
        return Channel.read(stream)
    if op == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    if op in (Opcode.HEADER, Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
              Opcode.METADATA_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET):
        return None
    if op == 0 or op > 0x7F:  # 0 is reserved; 0x80+ are user opcodes we never write
        return f"unknown opcode {op:#x}"
    return None
