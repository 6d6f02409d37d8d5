"""Crash-safe MCAP run logs: writing, recovery, inspection, and the `smactl log` CLI.

Writing (`RunLogger`): one file per run, `<prefix>-YYYYmmddTHHMMSSZ.mcap` (UTC), JSON messages
with jsonschema schemas (topics and schemas in `controller.runlog.schema`). Crash safety
follows daemon-and-logging.md:

- `maybe_flush(now_s)` closes the open chunk and writes it out at most every `flush_period_s`
  (1 s), so a `kill -9` loses at most about a second. Call it in the cycle's slack. The chunk
  size is large (8 MiB) so chunks close only on these timed flushes, never inside `log()`.
- A daemon thread `fsync`s the file every `fsync_period_s` (5 s), bounding the loss on a power
  cut; the loop itself never fsyncs.
- `close()` writes the summary and index and the closing magic.

Cost in the loop (measured on the 2-vCPU VM; `smactl bench loop` re-measures it in the daemon).
A message costs ~12 µs when the loop runs back to back but ~35 µs at 50 Hz, where each cycle
starts with cold caches after an 18 ms sleep; about half of it is `mcap`'s own `add_message`
(record building in Python), half the JSON encoding. The encoding is kept cheap: the C encoder
is built once (`json.dumps` with options builds two encoders per call), a payload is cleaned
(NaN → null, numpy scalars → numbers) only when the encoder rejects it, a flat one in one pass,
and `log_frame_transform` formats its fixed structure directly (byte-identical output). The
timed flush closes a chunk of ~400 messages: at 50 Hz it took (cold) ~1.1 ms with zstd,
~0.6 ms with lz4 and ~0.6 ms uncompressed (the message index records dominate then); the log
of a simulated run is ~115 MB/h with zstd, ~175 MB/h with lz4 and ~400 MB/h uncompressed
(`log.compression` in the daemon config chooses).

Recovery (`recover`): a crashed file lacks the closing magic and does not open with the
indexed reader. A linear `StreamReader` scan that stops at the first error keeps every record
written before it; these are rewritten into a new, indexed, valid file. **Choice:** the
recovered file takes the original name (atomically, by `os.replace` of a fully written and
fsynced temporary) and the original bytes are kept beside it as `<name>.mcap.partial` (a hard
link made before the replace, so the original name always holds either the old or the new
file). `keep_partial=False` drops the original instead.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import math
import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from controller.runlog.records import LOG_LEVELS, LogRecord, Time, to_payload
from controller.runlog.schema import (
    CONFIG_ATTACHMENT,
    MODEL_ATTACHMENT,
    SCHEMAS,
    Topics,
)
from controller.runtime.clock import Clock, MonotonicClock

__all__ = [
    "CONFIG_ATTACHMENT",
    "MAGIC",
    "MODEL_ATTACHMENT",
    "RecoverReport",
    "RunLogger",
    "Topics",
    "add_cli",
    "encode_json",
    "info",
    "is_complete",
    "read_attachment",
    "read_messages",
    "recover",
    "recover_folder",
]

MAGIC = b"\x89MCAP0\r\n"
PARTIAL_SUFFIX = ".partial"
_COMPRESSION = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
                "zstd": CompressionType.ZSTD}


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return _clean(value.item())
    return value


def _make_encode() -> Callable[[Any], str]:
    """Compact, NaN-rejecting JSON encoding with the C encoder made once.

    `json.dumps(..., separators=...)` builds a JSONEncoder and then a C encoder on every call;
    with the C encoder kept, a daemon payload costs about half. No circular-reference check
    (payloads are fresh dicts; a cycle would end in RecursionError, which the loop treats as a
    failure). Same output as `json.dumps(o, separators=(",", ":"), allow_nan=False)`.
    """
    py = json.JSONEncoder(separators=(",", ":"), allow_nan=False)
    make = getattr(json.encoder, "c_make_encoder", None)
    if make is None:  # a Python without the C accelerator
        return py.encode
    c_encode = make(None, py.default, json.encoder.encode_basestring_ascii, None, ":", ",",
                    False, False, False)
    join = "".join

    def encode(o: Any) -> str:
        if isinstance(o, str):
            return py.encode(o)
        return join(c_encode(o, 0))

    return encode


_encode = _make_encode()
_FLAT = (str, int, float, bool, type(None))


def _clean_flat(payload: Mapping[str, Any]) -> dict[str, Any] | None:
    """Non-finite floats → None in a flat dict of str/int/float/bool/None; None if not flat."""
    out: dict[str, Any] = {}
    for k, v in payload.items():
        if isinstance(v, float):  # numpy float64 too
            out[k] = float(v) if math.isfinite(v) else None
        elif isinstance(v, _FLAT):
            out[k] = v
        else:
            return None
    return out


def encode_json(payload: Mapping[str, Any]) -> bytes:
    """Compact JSON; NaN/inf become null (JSON has no NaN), numpy scalars become numbers.

    Fast path: the C encoder straight away (about 4 µs for a daemon payload). Only a payload it
    rejects (a NaN, or a numpy scalar) is cleaned: flat ones by one pass, others recursively.
    """
    try:
        return _encode(payload).encode()
    except (ValueError, TypeError):
        flat = _clean_flat(payload)
        return _encode(_clean(payload) if flat is None else flat).encode()


def _num(v: float) -> str:
    """A float as the JSON encoder writes it (repr), non-finite as null."""
    return float.__repr__(v) if math.isfinite(v) else "null"


def _frame_transform_json(stamp_ns: int, parent: str, child: str,
                          xyz: tuple[float, float, float],
                          xyzw: tuple[float, float, float, float]) -> bytes:
    """The `foxglove.FrameTransform` payload, byte for byte what `encode_json` writes for the
    same dict (same key order, separators, float repr, null for non-finite) in ~1/3 the time."""
    x, y, z = xyz
    qx, qy, qz, qw = xyzw
    return (
        f'{{"timestamp":{{"sec":{stamp_ns // 1_000_000_000},'
        f'"nsec":{stamp_ns % 1_000_000_000}}},'
        f'"parent_frame_id":{_encode(parent)},"child_frame_id":{_encode(child)},'
        f'"translation":{{"x":{_num(x)},"y":{_num(y)},"z":{_num(z)}}},'
        f'"rotation":{{"x":{_num(qx)},"y":{_num(qy)},"z":{_num(qz)},"w":{_num(qw)}}}}}'
    ).encode()


def _floats(values: Iterable[float], n: int, name: str) -> list[float]:
    seq = values.tolist() if hasattr(values, "tolist") else list(values)  # numpy: one call
    if len(seq) != n:
        raise ValueError(f"{name} needs {n} numbers, got {len(seq)}")
    return [float(v) for v in seq]


def run_file_name(prefix: str, wall_time_ns: int) -> str:
    stamp = dt.datetime.fromtimestamp(wall_time_ns / 1e9, dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return f"{prefix}-{stamp}.mcap"


class _Fsyncer(threading.Thread):
    """Non-real-time thread: fsync the log's fd every `period_s` (never in the loop)."""

    def __init__(self, fd: int, period_s: float) -> None:
        super().__init__(name="mcap-fsync", daemon=True)
        self.fd = fd
        self.period_s = period_s
        self.stop_event = threading.Event()
        self.count = 0

    def run(self) -> None:
        while not self.stop_event.wait(self.period_s):
            try:
                os.fsync(self.fd)
                self.count += 1
            except OSError:
                return


class RunLogger:
    """One MCAP file for one run. Not thread-safe: log from the loop's thread only."""

    def __init__(
        self,
        folder: str | os.PathLike[str],
        name_prefix: str = "smactl",
        clock: Clock | None = None,
        *,
        flush_period_s: float = 1.0,
        fsync_period_s: float | None = 5.0,
        compression: str = "zstd",
        chunk_size: int = 8 * 1024 * 1024,
        register_defaults: bool = True,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(
                f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}"
            )
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        name = run_file_name(name_prefix, self.clock.wall_time_ns())
        path = self.folder / name
        n = 1
        while path.exists() or Path(str(path) + PARTIAL_SUFFIX).exists():
            path = self.folder / f"{name[:-5]}-{n}.mcap"
            n += 1
        self.path = path
        self._file: IO[bytes] = open(path, "xb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=_COMPRESSION[compression])
        self._writer.start(profile="", library="smactl")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.flush_period_s = flush_period_s
        self._last_flush_s = self.clock.now()
        self.messages_written = 0
        self.flushes = 0
        self.last_flush_ms = 0.0
        self.max_flush_ms = 0.0
        self._closed = False
        self._fsyncer: _Fsyncer | None = None
        if fsync_period_s is not None and fsync_period_s > 0:
            self._fsyncer = _Fsyncer(self._file.fileno(), fsync_period_s)
            self._fsyncer.start()
        if register_defaults:
            for topic, (schema_name, schema) in SCHEMAS.items():
                self.register(topic, schema_name, schema)

    # --- registration and writing ----------------------------------------------------------

    def register(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        """Register a JSON channel (idempotent per topic); returns the channel id."""
        if topic in self._channels:
            return self._channels[topic]
        if schema_name not in self._schemas:
            self._schemas[schema_name] = self._writer.register_schema(
                name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
        cid = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=self._schemas[schema_name]
        )
        self._channels[topic] = cid
        return cid

    def log(
        self,
        topic: str,
        payload: Mapping[str, Any],
        log_time_ns: int | None = None,
        sequence: int = 0,
        publish_time_ns: int | None = None,
    ) -> None:
        """Write one message; `log_time_ns` defaults to the clock's wall time."""
        self._add(topic, encode_json(payload), log_time_ns, sequence, publish_time_ns)

    def _add(self, topic: str, data: bytes, log_time_ns: int | None, sequence: int,
             publish_time_ns: int | None) -> None:
        cid = self._channels.get(topic)
        if cid is None:
            known = sorted(self._channels)
            raise KeyError(f"topic {topic!r} is not registered (known: {known})")
        t = self.clock.wall_time_ns() if log_time_ns is None else int(log_time_ns)
        self._writer.add_message(cid, t, data, t if publish_time_ns is None
                                 else int(publish_time_ns), int(sequence) & 0xFFFFFFFF)
        self.messages_written += 1

    def log_frame_transform(
        self,
        topic: str,
        parent_frame_id: str,
        child_frame_id: str,
        position_m: Iterable[float],
        quat_wxyz: Iterable[float],
        log_time_ns: int | None = None,
        sequence: int = 0,
        stamp_ns: int | None = None,
    ) -> None:
        """A `foxglove.FrameTransform` (translation in metres, rotation as x, y, z, w)."""
        t = self.clock.wall_time_ns() if log_time_ns is None else int(log_time_ns)
        stamp = t if stamp_ns is None else int(stamp_ns)
        x, y, z = _floats(position_m, 3, "position_m")
        qw, qx, qy, qz = _floats(quat_wxyz, 4, "quat_wxyz")
        data = _frame_transform_json(stamp, str(parent_frame_id), str(child_frame_id),
                                     (x, y, z), (qx, qy, qz, qw))
        self._add(topic, data, t, sequence, None)

    def event(self, level: str, cause: str, message: str, log_time_ns: int | None = None,
              sequence: int = 0, **extra: Any) -> None:
        """An event on `/events` (level: debug | info | warning | error), and the same as a
        `foxglove.Log` on `/log` (Foxglove's Log panel)."""
        t = self.clock.wall_time_ns() if log_time_ns is None else int(log_time_ns)
        self.log(Topics.EVENTS, {"level": level, "cause": cause, "message": message, **extra},
                 log_time_ns=t, sequence=sequence)
        if Topics.LOG in self._channels:
            self.log(Topics.LOG, to_payload(LogRecord(
                Time.from_ns(t), LOG_LEVELS.get(level, 2), f"{cause}: {message}",
                name=f"smactl.{cause}")), log_time_ns=t, sequence=sequence)

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        t = self.clock.wall_time_ns()
        self._writer.add_attachment(create_time=t, log_time=t, name=name,
                                    media_type=media_type, data=bytes(data))

    def attach_config(self, yaml_text: str) -> None:
        """The run's config (YAML text) as attachment `config.yaml`."""
        self.attach(CONFIG_ATTACHMENT, yaml_text.encode(), "application/yaml")

    def attach_model(self, model: bytes | Mapping[str, Any]) -> None:
        """The HRNN model (JSON bytes or a JSON-able dict) as attachment `hrnn_model.json`."""
        data = model if isinstance(model, bytes) else encode_json(model)
        self.attach(MODEL_ATTACHMENT, data, "application/json")

    def metadata(self, name: str, data: Mapping[str, Any]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    # --- crash safety ------------------------------------------------------------------------

    def maybe_flush(self, now_s: float | None = None) -> bool:
        """Flush if `flush_period_s` has passed since the last flush; True if it flushed."""
        now = self.clock.now() if now_s is None else now_s
        if now - self._last_flush_s < self.flush_period_s:
            return False
        self._last_flush_s = now
        self.flush()
        return True

    def flush(self) -> None:
        """Close the open chunk and write everything out (no fsync)."""
        t0 = time.perf_counter()
        self._writer.flush()
        self.last_flush_ms = (time.perf_counter() - t0) * 1e3
        self.max_flush_ms = max(self.max_flush_ms, self.last_flush_ms)
        self.flushes += 1

    @property
    def fsyncs(self) -> int:
        return 0 if self._fsyncer is None else self._fsyncer.count

    def close(self) -> None:
        """Finish the file (summary, indexes, closing magic), fsync and close. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._fsyncer is not None:
            self._fsyncer.stop_event.set()
            self._fsyncer.join(timeout=5.0)
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- reading ---------------------------------------------------------------------------------


def is_complete(path: str | os.PathLike[str]) -> bool:
    """True if the file ends with the MCAP magic (it was closed properly)."""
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


@dataclass
class _Scan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    error: str = ""
    reached_end: bool = False


def _records(path: Path) -> Iterator[Any]:
    """Records of the data section in file order; stops quietly at the first error.

    Yields a final `str` describing the error, if any.
    """
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True, record_size_limit=256 * 2**20)
        it = iter(reader.records)
        while True:
            try:
                rec = next(it)
            except StopIteration:
                return
            except Exception as exc:  # any corruption or truncation ends the readable part
                yield f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                return
            if isinstance(rec, DataEnd | Footer):
                return
            yield rec


def _scan(path: Path, keep_messages: bool = True) -> tuple[_Scan, dict[int, int], list[int]]:
    s = _Scan()
    counts: dict[int, int] = {}
    span: list[int] = []  # [min, max] log time
    for rec in _records(path):
        if isinstance(rec, str):
            s.error = rec
        elif isinstance(rec, Schema):
            s.schemas.setdefault(rec.id, rec)
        elif isinstance(rec, Channel):
            s.channels.setdefault(rec.id, rec)
        elif isinstance(rec, Message):
            counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
            if span:
                span[0] = min(span[0], rec.log_time)
                span[1] = max(span[1], rec.log_time)
            else:
                span[:] = [rec.log_time, rec.log_time]
            if keep_messages:
                s.messages.append(rec)
        elif isinstance(rec, Attachment):
            s.attachments.append(rec)
        elif isinstance(rec, Metadata):
            s.metadata.append(rec)
    s.reached_end = not s.error
    return s, counts, span


def read_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, payload) in file order. Works on complete and crashed files alike
    (a crashed file yields what is readable). Messages that are not JSON are skipped."""
    wanted = None if topics is None else set(topics)
    channels: dict[int, Channel] = {}
    for rec in _records(Path(path)):
        if isinstance(rec, Channel):
            channels.setdefault(rec.id, rec)
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            if ch is None or (wanted is not None and ch.topic not in wanted):
                continue
            if ch.message_encoding != "json":
                continue
            try:
                payload = json.loads(rec.data)
            except ValueError:
                continue
            yield ch.topic, rec.log_time, payload


def read_attachment(path: str | os.PathLike[str], name: str) -> bytes | None:
    """The data of the first attachment called `name`, or None."""
    for rec in _records(Path(path)):
        if isinstance(rec, Attachment) and rec.name == name:
            return bytes(rec.data)
    return None


def info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Channels, message counts, time span, attachments and metadata (any file, complete or not)."""
    p = Path(path)
    s, counts, span = _scan(p, keep_messages=False)
    by_topic: dict[str, dict[str, Any]] = {}
    for cid, ch in s.channels.items():
        schema = s.schemas.get(ch.schema_id)
        by_topic[ch.topic] = {
            "schema": schema.name if schema else "",
            "message_encoding": ch.message_encoding,
            "messages": counts.get(cid, 0),
        }
    start, end = (span[0], span[1]) if span else (0, 0)
    return {
        "path": str(p),
        "size_bytes": p.stat().st_size,
        "complete": is_complete(p),
        "readable_to_end": s.reached_end,
        "error": s.error,
        "channels": by_topic,
        "messages": sum(counts.values()),
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) / 1e9,
        "attachments": [
            {"name": a.name, "media_type": a.media_type, "size_bytes": len(a.data)}
            for a in s.attachments
        ],
        "metadata": {m.name: dict(m.metadata) for m in s.metadata},
    }


# --- recovery --------------------------------------------------------------------------------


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

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def summary(self) -> str:
        if self.was_complete:
            return f"{self.path}: complete, nothing to do"
        kept = ", ".join(f"{t} {n}" for t, n in sorted(self.messages.items())) or "none"
        return (
            f"{self.path}: recovered {self.total_messages} messages over {self.duration_s:.2f} s "
            f"({kept}); {self.attachments} attachments; stopped at: {self.error or 'end of file'}"
            + (f"; original kept as {self.partial_path}" if self.partial_path else "")
        )


def recover(path: str | os.PathLike[str], keep_partial: bool = True,
            force: bool = False) -> RecoverReport:
    """Rewrite a crashed MCAP file into a valid indexed one (see the module docstring).

    A complete file is left alone unless `force`. Never raises for a damaged file (only for
    I/O errors such as a missing file or a read-only folder).
    """
    p = Path(path)
    size = p.stat().st_size
    complete = is_complete(p)
    if complete and not force:
        s, counts, span = _scan(p, keep_messages=False)
        return RecoverReport(str(p), True, False, None,
                             {s.channels[c].topic: n for c, n in counts.items() if c in s.channels},
                             span[0] if span else 0, span[1] if span else 0,
                             len(s.attachments), size, s.error)
    s, counts, span = _scan(p)
    tmp = p.with_name(p.name + ".recovering")
    with open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="smactl recover")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for sid, sc in s.schemas.items():
            schema_ids[sid] = w.register_schema(sc.name, sc.encoding, sc.data)
        for cid, ch in s.channels.items():
            channel_ids[cid] = w.register_channel(
                ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), dict(ch.metadata)
            )
        for a in s.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for m in s.metadata:
            w.add_metadata(m.name, dict(m.metadata))
        kept: dict[str, int] = {}
        for msg in s.messages:
            new_id = channel_ids.get(msg.channel_id)
            if new_id is None:  # message before its channel record: cannot be interpreted
                continue
            w.add_message(new_id, msg.log_time, msg.data, msg.publish_time, msg.sequence)
            topic = s.channels[msg.channel_id].topic
            kept[topic] = kept.get(topic, 0) + 1
        w.add_metadata("smactl.recovered", {
            "original_size_bytes": str(size), "stopped_at": s.error or "end of data",
            "recovered_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        })
        w.finish()
        f.flush()
        os.fsync(f.fileno())
    partial: str | None = None
    if keep_partial:
        partial_path = Path(str(p) + PARTIAL_SUFFIX)
        with contextlib.suppress(FileNotFoundError):
            partial_path.unlink()
        os.link(p, partial_path)
        partial = str(partial_path)
    os.replace(tmp, p)
    with contextlib.suppress(OSError):  # make the rename durable
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    return RecoverReport(str(p), complete, True, partial, kept,
                         span[0] if span else 0, span[1] if span else 0,
                         len(s.attachments), size, s.error)


def recover_folder(
    folder: str | os.PathLike[str], keep_partial: bool = True
) -> list[RecoverReport]:
    """Recover every `*.mcap` in `folder` that is not complete (for daemon start-up, before
    its own RunLogger opens). Returns one report per recovered file."""
    out = []
    d = Path(folder)
    if not d.is_dir():
        return out
    for p in sorted(d.glob("*.mcap")):
        if p.is_file() and not is_complete(p):
            out.append(recover(p, keep_partial=keep_partial))
    return out


# --- CLI -------------------------------------------------------------------------------------


def _cmd_recover(args: argparse.Namespace) -> int:
    target = Path(args.file)
    if not target.exists():
        print(f"smactl log recover: {target}: no such file")
        return 2
    reports = (recover_folder(target, keep_partial=not args.no_keep) if target.is_dir()
               else [recover(target, keep_partial=not args.no_keep)])
    if not reports:
        print(f"{target}: no unfinished logs")
    for r in reports:
        print(r.summary())
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    p = Path(args.file)
    if not p.is_file():
        print(f"smactl log info: {p}: no such file")
        return 2
    d = info(p)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    start_dt = dt.datetime.fromtimestamp(d["start_ns"] / 1e9, dt.UTC)
    start = start_dt.isoformat(timespec="milliseconds")
    print(f"file:      {d['path']} ({d['size_bytes']} bytes)")
    state = "complete" if d["complete"] else "NOT complete (run `smactl log recover`)"
    print(f"state:     {state}" + (f"; scan stopped: {d['error']}" if d["error"] else ""))
    print(f"start:     {start}")
    print(f"duration:  {d['duration_s']:.3f} s")
    print(f"messages:  {d['messages']}")
    for topic, c in sorted(d["channels"].items()):
        rate = c["messages"] / d["duration_s"] if d["duration_s"] > 0 else 0.0
        print(f"  {topic:<16} {c['messages']:>8}  {rate:7.1f} Hz  {c['schema']}")
    for a in d["attachments"]:
        print(f"attachment: {a['name']} ({a['media_type']}, {a['size_bytes']} bytes)")
    for name, md in d["metadata"].items():
        print(f"metadata:  {name}: {md}")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    """Add `log recover FILE|FOLDER` and `log info FILE` to the smactl CLI."""
    log = subparsers.add_parser("log", help="inspect and recover MCAP run logs")
    sub = log.add_subparsers(dest="log_command", required=True)
    rec = sub.add_parser("recover", help="rewrite an unfinished (crashed) log into a valid one")
    rec.add_argument("file", help="an .mcap file, or a folder: recover every unfinished log in it")
    rec.add_argument("--no-keep", action="store_true",
                     help="do not keep the original bytes as <file>.partial")
    rec.set_defaults(func=_cmd_recover)
    inf = sub.add_parser("info", help="channels, message counts, duration, attachments")
    inf.add_argument("file")
    inf.add_argument("--json", action="store_true", help="print the info as JSON")
    inf.set_defaults(func=_cmd_info)
    return log
