"""Crash-safe MCAP run logs: the writer (`RunLogger`).

Writing (`RunLogger`): one file per run, `<prefix>-YYYYmmddTHHMMSSZ.mcap` (UTC), JSON messages
with jsonschema schemas (topics and schemas in `controller.runlog.schema`). The caller's thread
only validates and queues (a tuple append); a writer thread does the JSON encoding, the mcap
records, chunk compression, flushes and fsyncs (see `RunLogger`). Crash safety:

- `maybe_flush(now_s)`, called at the end of each cycle, wakes the writer and queues a chunk
  flush at most every `flush_period_s` (1 s), so a `kill -9` loses about a second. The chunk
  size is large (8 MiB) so chunks close only on these timed flushes.
- The writer `fsync`s the file every `fsync_period_s` (5 s), bounding the loss on a power cut.
- `close()` drains the queue and writes the summary, the index and the closing magic.
- The file is `flock`ed while open, so that recovery (in any process) leaves it alone.

Why a thread: with the synchronous writer, the 1 s flush (closing a chunk of ~450 messages:
message index records in Python plus zstd) ran inside a cycle and put the per-cycle CPU p99 of
`smactl bench loop` at 2.2-2.4 ms. zstd's one-shot compression releases the GIL (checked: a
second thread kept ticking through a 49 ms `zstandard.compress`); the JSON encoding and mcap's
record building do not, which is why the writer runs right after the cycle (woken by
`maybe_flush`) and not at arbitrary times. The encoding itself is kept cheap: the C encoder is
built once, a payload is cleaned (NaN -> null, numpy scalars -> numbers) only when the encoder
rejects it, and frame transforms are formatted directly (byte-identical output). The log of a
simulated run is ~100-115 MB/h with zstd, ~175 MB/h with lz4, ~400 MB/h uncompressed
(`log.compression` in the daemon config chooses).

Reading is `controller.runlog.mcapread` (every chunk's CRC checked), recovery of a crashed or
damaged file `controller.runlog.mcaprecover`, the `smactl log` commands `controller.cli.logs`.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import errno
import fcntl
import json
import math
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from smactl.controller.runlog.fingerprint import PLATFORM_METADATA, fingerprint
from smactl.controller.runlog.folderlock import FileInUseError
from smactl.controller.runlog.mcapscan import MAGIC
from smactl.controller.runlog.records import LOG_LEVELS, LogRecord, Time, to_payload
from smactl.controller.runlog.schema import (
    CONFIG_ATTACHMENT,
    MODEL_ATTACHMENT,
    MODEL_B_ATTACHMENT,
    SCHEMAS,
    Topics,
)
from smactl.controller.runtime.clock import Clock, MonotonicClock, SimClock

__all__ = [
    "CONFIG_ATTACHMENT",
    "MAGIC",
    "MODEL_ATTACHMENT",
    "FileInUseError",
    "RunLogger",
    "Topics",
    "encode_json",
    "run_file_name",
]

PARTIAL_SUFFIX = ".partial"  # recovery keeps a crashed file's bytes as <name>.mcap.partial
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


# queue items: (kind, ...) tuples; the loop only builds the tuple and appends it
_MSG, _TF, _FLUSH, _ATTACH, _META, _REG, _STOP = range(7)
SWITCH_INTERVAL_S = 0.0005  # see RunLogger ("The GIL")
QUEUE_BOUND = 20_000
"""Queue bound in messages: 40 s of the daemon's ~9 channels at 50 Hz (~450 messages/s), about
20 MB of queued payload dicts at most. The writer normally keeps the queue under one cycle's worth
(it drains right after every cycle); only a stalled disk can fill it."""


class LogWriteError(OSError):
    """The run log could not be written (disk full, a read-only or removed log folder, a file
    size limit): the writer thread's I/O error, naming the file. Raised in the caller by the
    first `log`/`event`/`maybe_flush`/`flush` after the failure, and by `close()`; the logger
    accepts nothing after it (the daemon stops with zero duty and reports it on stderr, never
    through this logger)."""


def _log_error(exc: BaseException, path: Path) -> LogWriteError:
    if isinstance(exc, LogWriteError):
        return exc
    if isinstance(exc, OSError):
        reason = exc.strerror or str(exc)
        err = LogWriteError(exc.errno or 0, f"cannot write the run log {path}: {reason}")
    else:
        err = LogWriteError(0, f"cannot write the run log {path}: {type(exc).__name__}: {exc}")
    err.__cause__ = exc
    return err


class RunLogger:
    """One MCAP file for one run, written by a writer thread (the caller never does I/O).

    `log`, `log_frame_transform`, `event`, `attach*`, `metadata` and `register` validate their
    arguments in the caller's thread (an unknown topic is a KeyError at once) and append a tuple
    to a bounded queue (~1 µs); a writer thread ("mcap-writer") encodes the JSON, builds the
    records, closes chunks (compression), flushes and fsyncs. They may be called from any thread;
    messages are written in the order they were queued. A payload must not be mutated after
    `log()` (the daemon builds a fresh dict per message).

    - **When the writer runs.** `maybe_flush()` (the loop calls it at the end of each cycle) wakes
      the writer, so the encoding runs in the cycle's slack, not during the next cycle: JSON
      encoding holds the GIL (zstd compression releases it), and a writer busy when the loop
      wakes would delay the loop by up to the interpreter's switch interval. Without
      `maybe_flush` calls the writer wakes every `poll_s` by itself.
    - **Flushes.** `maybe_flush(now_s)` queues a flush marker at most every `flush_period_s`
      (clock time), so chunk boundaries fall exactly where the caller asked (deterministic on a
      `SimClock`). The writer also flushes by itself if `flush_period_s` of real time passed
      with data pending (a caller that never calls `maybe_flush` keeps the crash bound).
      A `kill -9` loses what was not flushed: about `flush_period_s` plus the queue (~1 cycle).
    - **fsync** every `fsync_period_s` (None or 0: never) from the writer thread.
    - **Full queue** (`on_full`): "drop" discards the new message, counts it in `dropped` and the
      writer writes a warning event `log_dropped` on `/events` with the count once it catches
      up: the loop never blocks. "block" waits for room (nothing is ever lost). The default
      (None) is "block" on a `SimClock` (offline producers, faster than real time, must lose
      nothing) and "drop" otherwise (a real-time loop must never wait on the disk).
      Control records (flush, attachments, metadata, registrations) are never dropped.
    - **Errors.** If the writer fails (disk full, read-only folder, file size limit), the next
      `log()` (or `event`, `maybe_flush`, `flush`, `close`) raises a `LogWriteError` naming the
      file and the cause in the caller, one cycle later; the daemon then stops with zero duty
      and exit 2. A log file removed under the writer (its folder deleted: Linux keeps writing
      to the unlinked inode, silently) is found at the next flush (`st_nlink` 0) and is the
      same error. A payload that is not JSON-able is raised once, as its own exception.
    - **The GIL.** On a real-time clock (not a `SimClock`) the logger lowers the interpreter's
      switch interval to `SWITCH_INTERVAL_S` (0.5 ms; CPython's default is 5 ms) unless it was
      already lower: if the writer still holds the GIL when the loop wakes (it was descheduled
      on a loaded machine, or a flush ran long), the loop then waits at most about that long
      for it instead of up to 5 ms. A process-wide setting, made deliberately: the process that
      runs a real-time RunLogger is the daemon.
    - **`close()`** writes everything queued before it, finishes the file (chunk, summary,
      indexes, closing magic), fsyncs it and closes it, then returns; idempotent. It re-raises a
      writer failure after closing the file.
    """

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
        queue_bound: int = QUEUE_BOUND,
        on_full: str | None = None,
        poll_s: float = 0.1,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(
                f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}"
            )
        if on_full not in (None, "drop", "block"):
            raise ValueError(f"on_full must be 'drop' or 'block', got {on_full!r}")
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        if on_full is None:
            on_full = "block" if isinstance(self.clock, SimClock) else "drop"
        self.on_full = on_full
        self.queue_bound = int(queue_bound)
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        name = run_file_name(name_prefix, self.clock.wall_time_ns())
        path = self.folder / name
        n = 1
        while path.exists() or Path(str(path) + PARTIAL_SUFFIX).exists():
            path = self.folder / f"{name[:-5]}-{n}.mcap"
            n += 1
        self.path = path
        self._file: IO[bytes] = open(path, "xb")  # noqa: SIM115 - closed by the writer thread
        # the file itself is locked while open, so that recovery in another process skips it
        fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=_COMPRESSION[compression], enable_data_crcs=True)
        self._writer.start(profile="", library="smactl")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._reg_lock = threading.Lock()
        self.flush_period_s = flush_period_s
        self.fsync_period_s = fsync_period_s if fsync_period_s and fsync_period_s > 0 else None
        self.poll_s = poll_s
        self._last_flush_s = self.clock.now()
        self._q: deque[tuple[Any, ...]] = deque()
        self._wake = threading.Event()
        self._failure: BaseException | None = None  # the writer died (I/O): raised on
        self._bad_payload: Exception | None = None  # a payload JSON rejected: raised once
        self._closed = False
        # figures (written by the writer thread; read them after close() or as a snapshot)
        self.messages_written = 0
        self.dropped = 0
        self.bad_payloads = 0
        self.max_queued = 0
        self.flushes = 0
        self.fsyncs = 0
        self.last_flush_ms = 0.0
        self.max_flush_ms = 0.0
        if not isinstance(self.clock, SimClock) and sys.getswitchinterval() > SWITCH_INTERVAL_S:
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()
        if register_defaults:
            for topic, (schema_name, schema) in SCHEMAS.items():
                self.register(topic, schema_name, schema)
        # what decides a float result's last bits, for replay's verdict (runlog.fingerprint)
        self.metadata(PLATFORM_METADATA, fingerprint())

    @property
    def failure(self) -> LogWriteError | None:
        """The writer's failure, if it failed (nothing is written after it)."""
        f = self._failure
        return f if isinstance(f, LogWriteError) else None

    # --- the caller's side: validate, enqueue ------------------------------------------------

    def _put(self, item: tuple[Any, ...], control: bool = False) -> bool:
        if self._failure is not None:
            raise self._failure
        if self._bad_payload is not None:  # raised once, in the caller, then cleared
            exc, self._bad_payload = self._bad_payload, None
            raise exc
        if self._closed:
            raise RuntimeError(f"{self.path}: the log is closed")
        q = self._q
        if len(q) >= self.queue_bound and not control:
            if self.on_full == "drop":
                self.dropped += 1
                return False
            self._wake.set()
            while len(q) >= self.queue_bound and self._thread.is_alive():
                time.sleep(0.0005)
            if self._failure is not None:
                raise self._failure
        q.append(item)
        return True

    def register(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        """Register a JSON channel (idempotent per topic); returns the channel id."""
        with self._reg_lock:
            if topic in self._channels:
                return self._channels[topic]
            new_schema = schema_name not in self._schemas
            if new_schema:
                self._schemas[schema_name] = len(self._schemas) + 1  # as mcap numbers them
            cid = len(self._channels) + 1
            self._channels[topic] = cid
            self._put((_REG, topic, schema_name, json.dumps(schema).encode() if new_schema
                       else None, self._schemas[schema_name], cid), control=True)
            return cid

    def log(
        self,
        topic: str,
        payload: Mapping[str, Any],
        log_time_ns: int | None = None,
        sequence: int = 0,
        publish_time_ns: int | None = None,
    ) -> bool:
        """Queue one message; `log_time_ns` defaults to the clock's wall time now. False if it
        was dropped (queue full, `on_full="drop"`)."""
        cid = self._channels.get(topic)
        if cid is None:
            raise KeyError(f"topic {topic!r} is not registered (known: {sorted(self._channels)})")
        t = self.clock.wall_time_ns() if log_time_ns is None else log_time_ns
        item = (_MSG, cid, payload, t, publish_time_ns, sequence)
        q = self._q
        if (len(q) < self.queue_bound and self._failure is None and self._bad_payload is None
                and not self._closed):
            q.append(item)  # the common case, inline: this is the loop's whole cost
            return True
        return self._put(item)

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
    ) -> bool:
        """A `foxglove.FrameTransform` (translation in metres, rotation as x, y, z, w)."""
        cid = self._channels.get(topic)
        if cid is None:
            raise KeyError(f"topic {topic!r} is not registered (known: {sorted(self._channels)})")
        t = self.clock.wall_time_ns() if log_time_ns is None else log_time_ns
        xyz = _floats(position_m, 3, "position_m")
        wxyz = _floats(quat_wxyz, 4, "quat_wxyz")
        return self._put((_TF, cid, (t if stamp_ns is None else stamp_ns, parent_frame_id,
                                     child_frame_id, xyz, wxyz), t, None, sequence))

    def event(self, level: str, cause: str, message: str, log_time_ns: int | None = None,
              sequence: int = 0, **extra: Any) -> bool:
        """An event on `/events` (level: debug | info | warning | error), and the same as a
        `foxglove.Log` on `/log` (Foxglove's Log panel). False if the queue dropped it."""
        t = self.clock.wall_time_ns() if log_time_ns is None else int(log_time_ns)
        ok = self.log(Topics.EVENTS, {"level": level, "cause": cause, "message": message,
                                      **extra}, log_time_ns=t, sequence=sequence)
        if Topics.LOG in self._channels:
            ok = self.log(Topics.LOG, to_payload(LogRecord(
                Time.from_ns(t), LOG_LEVELS.get(level, 2), f"{cause}: {message}",
                name=f"smactl.{cause}")), log_time_ns=t, sequence=sequence) and ok
        return ok

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        self._put((_ATTACH, name, bytes(data), media_type, self.clock.wall_time_ns()),
                  control=True)

    def attach_config(self, yaml_text: str) -> None:
        """The run's config (YAML text) as attachment `config.yaml`."""
        self.attach(CONFIG_ATTACHMENT, yaml_text.encode(), "application/yaml")

    def attach_model(self, model: bytes | Mapping[str, Any]) -> None:
        """The HRNN model (JSON bytes or a JSON-able dict) as attachment `hrnn_model.json`."""
        data = model if isinstance(model, bytes) else encode_json(model)
        self.attach(MODEL_ATTACHMENT, data, "application/json")

    def attach_model_b(self, model: bytes | Mapping[str, Any]) -> None:
        """A tendon pair's tendon B HRNN as attachment `hrnn_model_b.json` (A's is
        `attach_model`'s)."""
        data = model if isinstance(model, bytes) else encode_json(model)
        self.attach(MODEL_B_ATTACHMENT, data, "application/json")

    def metadata(self, name: str, data: Mapping[str, Any]) -> None:
        self._put((_META, name, {str(k): str(v) for k, v in data.items()}), control=True)

    # --- crash safety ------------------------------------------------------------------------

    def maybe_flush(self, now_s: float | None = None) -> bool:
        """End of a cycle: wake the writer; queue a flush if `flush_period_s` has passed since
        the last one (True then). Never waits."""
        now = self.clock.now() if now_s is None else now_s
        flush = now - self._last_flush_s >= self.flush_period_s
        if flush:
            self._last_flush_s = now
            self._put((_FLUSH, None), control=True)
        self._wake.set()
        return flush

    def flush(self, timeout_s: float | None = 30.0) -> None:
        """Write everything queued so far and close the open chunk (no fsync); waits for it.
        For callers outside the loop (the loop uses `maybe_flush`)."""
        done = threading.Event()
        self._put((_FLUSH, done), control=True)
        self._wake.set()
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not done.wait(0.05):
            if not self._thread.is_alive() or (deadline and time.monotonic() > deadline):
                break
        if self._failure is not None:
            raise self._failure

    def close(self) -> None:
        """Write what is queued, finish the file (summary, indexes, closing magic), fsync and
        close it. Idempotent. Re-raises a writer failure (after closing the file)."""
        if self._closed:
            return
        if self._failure is None:
            self._put((_STOP,), control=True)
        self._closed = True
        self._wake.set()
        self._thread.join()
        if not self._file.closed:  # the writer failed before finishing: close what we have
            with contextlib.suppress(OSError):
                self._file.close()
        if self._failure is not None:
            raise self._failure

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the writer thread -------------------------------------------------------------------

    def _run(self) -> None:
        now = time.monotonic
        last_flush = last_fsync = now()
        pending = False  # messages since the last flush
        reported_drops = 0
        poll = self.poll_s
        if self.fsync_period_s is not None:
            poll = min(poll, self.fsync_period_s)
        last_kick = -math.inf
        try:
            while True:
                # woken after each cycle by maybe_flush: no timed wake-ups then (each would
                # take the GIL in the middle of a cycle); `poll` only for callers that never kick
                kicked = self._wake.wait(poll if now() - last_kick >= 1.0 else 1.0)
                self._wake.clear()
                t = now()
                if kicked:
                    last_kick = t
                elif t - last_kick < 1.0:
                    # the caller wakes us after each cycle: do not start encoding in the middle
                    # of one (it would contend for the GIL); only the fsync timer runs here
                    if self.fsync_period_s is not None and t - last_fsync >= self.fsync_period_s:
                        os.fsync(self._file.fileno())
                        self.fsyncs += 1
                        last_fsync = t
                    continue
                stop, flushed, wrote = self._drain()
                pending = (pending or wrote) and not flushed
                t = now()
                if flushed:
                    last_flush = t
                if self.dropped != reported_drops and Topics.EVENTS in self._channels:
                    n, reported_drops = self.dropped, self.dropped
                    self._write_json(self._channels[Topics.EVENTS], {
                        "level": "warning", "cause": "log_dropped",
                        "message": f"log queue full: {n} messages dropped so far",
                        "dropped": n}, self.clock.wall_time_ns(), None, 0)
                    pending = True
                if stop:
                    self._finish()
                    return
                if pending and t - last_flush >= self.flush_period_s:
                    self._do_flush()
                    last_flush, pending = t, False
                if self.fsync_period_s is not None and t - last_fsync >= self.fsync_period_s:
                    os.fsync(self._file.fileno())
                    self.fsyncs += 1
                    last_fsync = t
        except BaseException as exc:  # handed to the caller's next call
            self._failure = _log_error(exc, self.path)
            with contextlib.suppress(Exception):
                self._file.close()

    def _drain(self) -> tuple[bool, bool, bool]:
        """Write every queued item; (stop seen, flushed at the end, any message written)."""
        q, w = self._q, self._writer
        flushed = wrote = False
        self.max_queued = max(self.max_queued, len(q))
        while True:
            try:
                item = q.popleft()
            except IndexError:
                return False, flushed, wrote
            kind = item[0]
            if kind == _MSG:
                _, cid, payload, t, pub, seq = item
                self._write_json(cid, payload, t, pub, seq)
                wrote, flushed = True, False
            elif kind == _TF:
                _, cid, (stamp, parent, child, xyz, wxyz), t, _pub, seq = item
                qw, qx, qy, qz = wxyz
                data = _frame_transform_json(int(stamp), str(parent), str(child), xyz,
                                             (qx, qy, qz, qw))
                t = int(t)
                w.add_message(cid, t, data, t, int(seq) & 0xFFFFFFFF)
                self.messages_written += 1
                wrote, flushed = True, False
            elif kind == _FLUSH:
                self._do_flush()
                flushed = True
                if item[1] is not None:
                    item[1].set()
            elif kind == _REG:
                _, topic, schema_name, schema_data, sid, cid = item
                if schema_data is not None:
                    got = w.register_schema(name=schema_name, encoding="jsonschema",
                                            data=schema_data)
                    assert got == sid, (got, sid)
                got = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
                assert got == cid, (got, cid)
            elif kind == _ATTACH:
                _, name, data, media_type, t = item
                w.add_attachment(create_time=t, log_time=t, name=name, media_type=media_type,
                                 data=data)
            elif kind == _META:
                w.add_metadata(item[1], item[2])
            elif kind == _STOP:
                return True, flushed, wrote

    def _write_json(self, cid: int, payload: Mapping[str, Any], t: int, pub: int | None,
                    seq: int) -> None:
        try:
            data = encode_json(payload)
        except (TypeError, ValueError, RecursionError) as exc:  # a caller's bug, not the disk's
            self.bad_payloads += 1
            self._bad_payload = type(exc)(f"payload not written: {exc}")
            return
        t = int(t)
        self._writer.add_message(cid, t, data, t if pub is None else int(pub),
                                 int(seq) & 0xFFFFFFFF)
        self.messages_written += 1

    def _do_flush(self) -> None:
        t0 = time.perf_counter()
        self._writer.flush()
        if os.fstat(self._file.fileno()).st_nlink == 0:
            raise LogWriteError(errno.ENOENT, f"cannot write the run log {self.path}: the file "
                                              f"was removed (log folder deleted?)")
        self.last_flush_ms = (time.perf_counter() - t0) * 1e3
        self.max_flush_ms = max(self.max_flush_ms, self.last_flush_ms)
        self.flushes += 1

    def _finish(self) -> None:
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

