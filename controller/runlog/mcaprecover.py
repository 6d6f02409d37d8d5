"""Recovering crashed or damaged MCAP run logs (`smactl log recover`).

A crashed file lacks the closing magic and does not open with the indexed reader; a damaged one
has a chunk whose CRC fails. Every intact record (all intact chunks, also those after a damaged
one) is rewritten into a new, indexed, valid file, and what was lost is reported (messages per
topic, time range) and stored as metadata `smactl.recovered`.
**Choice:** the recovered file takes the original name (atomically, by `os.replace` of a fully
written and fsynced temporary) and the original bytes are kept beside it as
`<name>.mcap.partial` (`.partial-N` if that exists: an earlier copy is never overwritten; a
hard link made before the replace, so the original name always holds either the old or the new
file). `keep_partial=False` drops the original instead. A file that is not MCAP is refused and
left untouched; a file another process has open for writing is skipped.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from smactl.controller.runlog.folderlock import FileInUseError, locked_file
from smactl.controller.runlog.mcaplog import PARTIAL_SUFFIX
from smactl.controller.runlog.mcapread import LogScan, is_complete, walk
from smactl.controller.runlog.mcapscan import MAGIC, NotMcapError

__all__ = [
    "PARTIAL_SUFFIX",
    "FileInUseError",
    "NotMcapError",
    "RecoverReport",
    "recover",
    "recover_folder",
]


@dataclass(frozen=True)
class RecoverReport:
    path: str
    was_complete: bool
    recovered: bool  # a new file was written
    partial_path: str | None  # where the original bytes were kept, if any
    messages: dict[str, int]  # kept per topic
    start_ns: int
    end_ns: int
    attachments: int
    original_size_bytes: int
    error: str  # what stopped the scan ("" if it read to the end)
    damage: tuple[str, ...] = ()  # what was lost in damaged chunks, one line each
    messages_lost: int = 0  # known count (see `damage` for regions of unknown size)
    skipped: str = ""  # why the file was left untouched ("" if it was handled)

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def summary(self) -> str:
        if self.skipped:
            return f"{self.path}: left untouched: {self.skipped}"
        lost = "".join(f"\n  {line}" for line in self.damage)
        if self.was_complete and not self.recovered:
            return f"{self.path}: complete, every chunk intact, nothing to do"
        kept = ", ".join(f"{t} {n}" for t, n in sorted(self.messages.items())) or "none"
        state = ("complete but DAMAGED: rewritten with every intact chunk" if self.was_complete
                 else "recovered")
        return (
            f"{self.path}: {state}: {self.total_messages} messages kept over "
            f"{self.duration_s:.2f} s ({kept}); {self.attachments} attachments; "
            f"scan ended at: {self.error or 'end of data'}"
            + (f"; {len(self.damage)} damaged region(s), {self.messages_lost} messages lost"
               f"{lost}" if self.damage else "")
            + (f"\n  original kept as {self.partial_path}" if self.partial_path else "")
        )


def _free_name(p: Path) -> Path:
    """`<p>.partial`, or `<p>.partial-N` if that exists (an earlier recovery's copy stays)."""
    q = Path(str(p) + PARTIAL_SUFFIX)
    n = 1
    while q.exists():
        q = Path(f"{p}{PARTIAL_SUFFIX}-{n}")
        n += 1
    return q


def _check_magic(p: Path) -> None:
    with open(p, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC[:len(head)]:
        raise NotMcapError(f"{p}: not an MCAP file (it does not start with the MCAP magic); "
                           f"left untouched")


def _report(p: Path, s: LogScan, complete: bool, recovered: bool, partial: str | None,
            size: int, kept: dict[str, int] | None = None) -> RecoverReport:
    topics = s.topics()
    damage = s.all_damage()
    counts = kept if kept is not None else {topics[c]: n for c, n in s.counts.items()}
    return RecoverReport(str(p), complete, recovered, partial, counts, s.start_ns, s.end_ns,
                         len(s.attachments), size, s.end.detail,
                         tuple(d.describe(topics) for d in damage),
                         sum(d.messages or 0 for d in damage))


def recover(path: str | os.PathLike[str], keep_partial: bool = True,
            force: bool = False) -> RecoverReport:
    """Rewrite a crashed or damaged MCAP file into a valid indexed one (module docstring).

    Every intact chunk and message is kept; damaged chunks are reported (messages lost, time
    range). A complete file with every chunk intact is left alone unless `force`. Raises
    NotMcapError (the file is left untouched) for a file that is not MCAP, FileInUseError for a
    file another process is writing, OSError for I/O errors.
    """
    p = Path(path)
    _check_magic(p)
    with locked_file(p):
        size = p.stat().st_size
        complete = is_complete(p)
        if complete and not force:
            s = walk(p, LogScan())
            if not s.all_damage():
                return _report(p, s, True, False, None, size)
        s = LogScan()
        tmp = p.with_name(p.name + ".recovering")
        try:
            kept = _rewrite(p, tmp, s, size)
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
        partial: str | None = None
        if keep_partial:
            partial_path = _free_name(p)
            os.link(p, partial_path)
            partial = str(partial_path)
        os.replace(tmp, p)
        with contextlib.suppress(OSError):  # make the rename durable
            dfd = os.open(p.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
    return _report(p, s, complete, True, partial, size, kept)


def _rewrite(p: Path, tmp: Path, s: LogScan, size: int) -> dict[str, int]:
    """Stream every intact record of `p` into a new file `tmp`; returns messages kept per
    topic (`s` is filled as the scan goes)."""
    kept: dict[str, int] = {}
    with open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start(profile="", library="smactl recover")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}

        def on_record(rec: Any) -> None:
            if isinstance(rec, Schema):
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                channel_ids[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0),
                    dict(rec.metadata))
            elif isinstance(rec, Attachment):
                w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type,
                                 rec.data)
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))

        def on_message(msg: Message, ch: Channel) -> None:
            w.add_message(channel_ids[msg.channel_id], msg.log_time, msg.data, msg.publish_time,
                          msg.sequence)
            kept[ch.topic] = kept.get(ch.topic, 0) + 1

        walk(p, s, on_message, on_record)
        damage = s.all_damage()
        w.add_metadata("smactl.recovered", {
            "original_size_bytes": str(size),
            "stopped_at": s.end.detail or "end of data",
            "damaged_regions": str(len(damage)),
            "messages_lost": str(sum(d.messages or 0 for d in damage)),
            "damage": " | ".join(d.describe(s.topics()) for d in damage)[:4000],
            "recovered_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        })
        w.finish()
        f.flush()
        os.fsync(f.fileno())
    return kept


def recover_folder(
    folder: str | os.PathLike[str], keep_partial: bool = True
) -> list[RecoverReport]:
    """Recover every `*.mcap` in `folder` that is not complete (for daemon start-up, before
    its own RunLogger opens). Returns one report per file recovered or left untouched (a file
    another process is writing, or one that is not MCAP: `skipped` says why); never raises
    for one file's sake. Complete files are not scanned (start-up stays fast): `smactl log
    info` or `recover FILE` checks their chunks."""
    out: list[RecoverReport] = []
    d = Path(folder)
    if not d.is_dir():
        return out
    for p in sorted(d.glob("*.mcap")):
        if not p.is_file() or is_complete(p):
            continue
        try:
            out.append(recover(p, keep_partial=keep_partial))
        except (NotMcapError, FileInUseError) as exc:
            out.append(RecoverReport(str(p), False, False, None, {}, 0, 0, 0,
                                     p.stat().st_size, "", skipped=str(exc)))
    return out

