"""Reading MCAP run logs: messages, attachments and a file's summary, every chunk's CRC checked.

Every reader goes through `controller.runlog.mcapscan`, which checks each chunk's CRC, skips a
damaged chunk and says what it held; readers raise `DamagedLogError` (or warn with
`LogDamageWarning`) rather than silently truncating, and `NotMcapError` for a file that is not
MCAP. `is_complete` tells whether a file was closed properly (the closing magic). The typed view
of a run (cycles as arrays) is `controller.runlog.reader`, built on `read_messages`.
"""

from __future__ import annotations

import json
import os
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema

from smactl.controller.runlog.mcapscan import (
    MAGIC,
    Damage,
    DamagedLogError,
    NotMcapError,
    ScanEnd,
    scan,
)
from smactl.controller.runlog.schema import Topics

__all__ = [
    "DamagedLogError",
    "LogDamageWarning",
    "LogScan",
    "NotMcapError",
    "Topics",
    "info",
    "is_complete",
    "read_attachment",
    "read_messages",
    "walk",
]


def is_complete(path: str | os.PathLike[str]) -> bool:
    """True if the file ends with the MCAP magic (it was closed properly; says nothing about
    damage inside: `info()` checks every chunk)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size < 2 * len(MAGIC):
            return False
        with open(p, "rb") as f:
            f.seek(-len(MAGIC), os.SEEK_END)
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


class LogDamageWarning(UserWarning):
    """A reader met damaged chunks and went on with the intact ones (`on_damage="warn"`)."""


@dataclass
class LogScan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    attachments: list[Attachment] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    damage: list[Damage] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)  # messages per channel id
    orphans: dict[int, int] = field(default_factory=dict)  # messages whose channel is unknown
    start_ns: int = 0
    end_ns: int = 0
    end: ScanEnd = field(default_factory=lambda: ScanEnd(False, None, ""))

    def topics(self) -> dict[int, str]:
        return {cid: ch.topic for cid, ch in self.channels.items()}

    def all_damage(self) -> list[Damage]:
        """The damaged regions, plus messages lost because their channel record was lost."""
        if not self.orphans:
            return list(self.damage)
        n = sum(self.orphans.values())
        return [*self.damage, Damage(0, 0, "channel records", "in a damaged chunk", None, None,
                                     n, dict(self.orphans))]

    def error(self, path: Path) -> DamagedLogError | None:
        dmg = self.all_damage()
        return DamagedLogError(str(path), dmg, self.topics()) if dmg else None


def walk(path: Path, s: LogScan, on_message: Callable[[Message, Channel], None] | None = None,
          on_record: Callable[[Any], None] | None = None) -> LogScan:
    """One pass over the file filling `s`; calls `on_message` for each interpretable message
    and `on_record` for schemas, channels, attachments and metadata, in file order."""
    for _ in _steps(path, s, on_message, on_record):
        pass
    return s


def _steps(path: Path, s: LogScan, on_message: Callable[[Message, Channel], None] | None = None,
           on_record: Callable[[Any], None] | None = None) -> Iterator[None]:
    """`walk`, one step per scanned record (lets `read_messages` stream)."""
    first = True
    for rec in scan(path):
        if isinstance(rec, Message):
            ch = s.channels.get(rec.channel_id)
            if ch is None:
                s.orphans[rec.channel_id] = s.orphans.get(rec.channel_id, 0) + 1
                continue
            s.counts[rec.channel_id] = s.counts.get(rec.channel_id, 0) + 1
            if first:
                s.start_ns = s.end_ns = rec.log_time
                first = False
            elif rec.log_time < s.start_ns:
                s.start_ns = rec.log_time
            elif rec.log_time > s.end_ns:
                s.end_ns = rec.log_time
            if on_message is not None:
                on_message(rec, ch)
        elif isinstance(rec, Damage):
            s.damage.append(rec)
        elif isinstance(rec, ScanEnd):
            s.end = rec
        else:
            if isinstance(rec, Schema):
                if rec.id in s.schemas:
                    continue
                s.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                if rec.id in s.channels:
                    continue
                s.channels[rec.id] = rec
            elif isinstance(rec, Attachment):
                s.attachments.append(rec)
            elif isinstance(rec, Metadata):
                s.metadata.append(rec)
            if on_record is not None:
                on_record(rec)
        yield None


def _on_damage(err: DamagedLogError | None, on_damage: str) -> None:
    if err is None or on_damage == "ignore":
        return
    if on_damage == "raise":
        raise err
    warnings.warn(LogDamageWarning(str(err)), stacklevel=3)


def read_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None, *,
    on_damage: str = "raise",
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, payload) in file order. Messages that are not JSON are skipped.

    A crashed (unfinished) file yields what was flushed before the crash (its cut tail is not
    damage). Damaged chunks are never silently skipped: every intact message is yielded, then
    `on_damage` decides: "raise" (default) raises `DamagedLogError` naming what was lost, "warn"
    issues a `LogDamageWarning` with the same text, "ignore" does neither. A file that is not
    MCAP raises `NotMcapError` (both are ValueErrors naming the file).
    """
    if on_damage not in ("raise", "warn", "ignore"):
        raise ValueError(f"on_damage must be raise | warn | ignore, got {on_damage!r}")
    p = Path(path)
    wanted = None if topics is None else set(topics)
    s = LogScan()
    out: deque[tuple[str, int, dict[str, Any]]] = deque()

    def on_message(rec: Message, ch: Channel) -> None:
        if (wanted is not None and ch.topic not in wanted) or ch.message_encoding != "json":
            return
        try:
            out.append((ch.topic, rec.log_time, json.loads(rec.data)))
        except ValueError:
            return

    # the walk is a generator underneath: drain `out` as it fills, so memory stays small
    for _ in _steps(p, s, on_message):
        while out:
            yield out.popleft()
    while out:
        yield out.popleft()
    _on_damage(s.error(p), on_damage)


def read_attachment(path: str | os.PathLike[str], name: str) -> bytes | None:
    """The data of the first attachment called `name`, or None if there is none. Raises
    DamagedLogError if it is missing and an attachment was damaged (it may have been that one),
    NotMcapError if the file is not MCAP."""
    p = Path(path)
    damaged: list[Damage] = []
    for rec in scan(p):
        if isinstance(rec, Attachment) and rec.name == name:
            return bytes(rec.data)
        if isinstance(rec, Damage) and rec.what in ("attachment", "records"):
            damaged.append(rec)
    if damaged:
        raise DamagedLogError(str(p), damaged)
    return None


def _damage_dict(d: Damage, topics: dict[int, str]) -> dict[str, Any]:
    return {"offset": d.offset, "length": d.length, "what": d.what, "reason": d.reason,
            "start_ns": d.start_ns, "end_ns": d.end_ns, "messages_lost": d.messages,
            "by_topic": {topics.get(c, f"channel {c}"): n for c, n in d.by_channel.items()},
            "text": d.describe(topics)}


def info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Channels, message counts, time span, attachments, metadata, and damage: every chunk's CRC
    is checked; `damage` lists what was lost (messages, time range) and `intact` is False if
    anything was. Any file, complete or not. Raises NotMcapError for a file that is not MCAP."""
    p = Path(path)
    s = walk(p, LogScan())
    topics = s.topics()
    by_topic: dict[str, dict[str, Any]] = {}
    for cid, ch in s.channels.items():
        schema = s.schemas.get(ch.schema_id)
        by_topic[ch.topic] = {
            "schema": schema.name if schema else "",
            "message_encoding": ch.message_encoding,
            "messages": s.counts.get(cid, 0),
        }
    damage = s.all_damage()
    known = [d.messages for d in damage if d.messages is not None]
    return {
        "path": str(p),
        "size_bytes": p.stat().st_size,
        "complete": is_complete(p),
        "readable_to_end": s.end.reached_end,
        "error": s.end.detail,
        "intact": not damage,
        "damage": [_damage_dict(d, topics) for d in damage],
        "messages_lost": sum(known),
        "messages_lost_unknown": len(known) < len(damage),
        "channels": by_topic,
        "messages": sum(s.counts.values()),
        "start_ns": s.start_ns,
        "end_ns": s.end_ns,
        "duration_s": (s.end_ns - s.start_ns) / 1e9,
        "attachments": [
            {"name": a.name, "media_type": a.media_type, "size_bytes": len(a.data)}
            for a in s.attachments
        ],
        "metadata": {m.name: dict(m.metadata) for m in s.metadata},
    }

