"""MCAP run logs: round trip, info, crash recovery (truncation, real kill -9), CLI."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from smactl.controller.cli.logs import add_cli
from smactl.controller.runlog.mcaplog import (
    CONFIG_ATTACHMENT,
    MODEL_ATTACHMENT,
    RunLogger,
    Topics,
    encode_json,
    run_file_name,
)
from smactl.controller.runlog.mcapread import info, is_complete, read_attachment, read_messages
from smactl.controller.runlog.mcaprecover import recover, recover_folder
from smactl.controller.runtime.clock import SimClock

REPO = Path(__file__).resolve().parent.parent


def write_run(folder: Path, n_cycles: int = 200, flush_every_s: float = 0.5,
              clock: SimClock | None = None) -> Path:
    clock = clock or SimClock()
    with RunLogger(folder, clock=clock, flush_period_s=flush_every_s, fsync_period_s=None) as lg:
        lg.attach_config("controller: iismc\nperiod_s: 0.02\n")
        lg.attach_model({"weights": [0.1, 0.2], "kind": "hrnn"})
        lg.metadata("run", {"mode": "test", "cycles": n_cycles})
        lg.event("info", "start", "run started")
        nxt = clock.now()
        for i in range(n_cycles):
            t = clock.now()
            lg.log(Topics.ANGLE, {"t_s": t, "cycle": i, "measured_deg": math.sin(t),
                                  "reference_deg": math.sin(t), "valid": True}, sequence=i)
            lg.log(Topics.TIMING, {"cycle": i, "lateness_ms": 0.1, "overruns": 0}, sequence=i)
            lg.log_frame_transform(Topics.TRACKER_BASE, "tracker", "base", (0.1, 0.2, 0.3),
                                   (1.0, 0.0, 0.0, 0.0), sequence=i)
            lg.maybe_flush(clock.now())
            nxt += 0.02
            clock.sleep_until(nxt)
        lg.event("info", "stop", "run finished")
        path = lg.path
    return path


def test_file_name_is_utc_date_time(tmp_path: Path) -> None:
    assert run_file_name("smactl", 1_765_620_900_000_000_000) == "smactl-20251213T101500Z.mcap"
    clock = SimClock(wall_epoch_ns=1_765_620_900_000_000_000)
    a = RunLogger(tmp_path, clock=clock, fsync_period_s=None)
    b = RunLogger(tmp_path, clock=clock, fsync_period_s=None)  # same second: no clobbering
    a.close()
    b.close()
    assert a.path.name == "smactl-20251213T101500Z.mcap"
    assert b.path.name == "smactl-20251213T101500Z-1.mcap"


def test_round_trip_and_info(tmp_path: Path) -> None:
    path = write_run(tmp_path, n_cycles=200)
    assert is_complete(path)
    # the standard indexed reader opens it
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 200 * 3 + 2 * 2
        assert summary.statistics.chunk_count >= 7  # 4 s of data, flushed every 0.5 s
        schemas = {s.name for s in summary.schemas.values()}
        assert "foxglove.FrameTransform" in schemas

    angles = [(t, p) for topic, t, p in read_messages(path, [Topics.ANGLE])]
    assert [p["cycle"] for _, p in angles] == list(range(200))
    assert angles[10][1]["measured_deg"] == pytest.approx(math.sin(0.2))
    assert angles[1][0] - angles[0][0] == 20_000_000  # log time = SimClock wall time
    tf = next(p for topic, _, p in read_messages(path, [Topics.TRACKER_BASE]))
    assert set(tf) == {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}
    assert tf["rotation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    assert set(tf["timestamp"]) == {"sec", "nsec"}
    events = [p for _, _, p in read_messages(path, [Topics.EVENTS])]
    assert [e["cause"] for e in events] == ["start", "stop"]

    d = info(path)
    assert d["complete"] and d["readable_to_end"]
    assert d["messages"] == 604  # the 2 events also on /log
    assert d["channels"][Topics.ANGLE]["messages"] == 200
    assert d["channels"][Topics.TRACKER_BASE]["schema"] == "foxglove.FrameTransform"
    assert d["channels"][Topics.CONTROL]["messages"] == 0  # registered, unused
    assert d["duration_s"] == pytest.approx(200 * 0.02)  # start event .. stop event
    names = {a["name"] for a in d["attachments"]}
    assert names == {CONFIG_ATTACHMENT, MODEL_ATTACHMENT}
    assert d["metadata"]["run"] == {"mode": "test", "cycles": "200"}
    assert read_attachment(path, CONFIG_ATTACHMENT) == b"controller: iismc\nperiod_s: 0.02\n"
    assert b'"hrnn"' in (read_attachment(path, MODEL_ATTACHMENT) or b"")


def test_nan_is_written_as_null(tmp_path: Path) -> None:
    import numpy as np

    assert encode_json({"a": math.nan, "b": [math.inf, 1.0], "c": np.float64(2.5)}) == (
        b'{"a":null,"b":[null,1.0],"c":2.5}'
    )
    with RunLogger(tmp_path, clock=SimClock(), fsync_period_s=None) as lg:
        lg.log(Topics.ANGLE, {"measured_deg": math.nan, "reference_deg": 1.0, "valid": False})
    (_, _, p), = read_messages(lg.path)
    assert p["measured_deg"] is None


def test_unknown_topic_is_an_error(tmp_path: Path) -> None:
    with RunLogger(tmp_path, clock=SimClock(), fsync_period_s=None) as lg:
        with pytest.raises(KeyError, match="/nope"):
            lg.log("/nope", {})
        cid = lg.register("/custom", "my.Thing", {"type": "object"})
        assert lg.register("/custom", "my.Thing", {"type": "object"}) == cid
        lg.log("/custom", {"x": 1})
    assert [t for t, _, _ in read_messages(lg.path)] == ["/custom"]


def test_maybe_flush_is_timed(tmp_path: Path) -> None:
    clock = SimClock()
    with RunLogger(tmp_path, clock=clock, flush_period_s=1.0, fsync_period_s=None) as lg:
        assert not lg.maybe_flush(0.5)
        assert lg.maybe_flush(1.0)
        assert not lg.maybe_flush(1.9)
        assert lg.maybe_flush(2.0)
    assert lg.flushes == 2  # done by the writer thread; close() waited for them


def test_writer_thread_fsyncs_and_stops(tmp_path: Path) -> None:
    lg = RunLogger(tmp_path, fsync_period_s=0.05)
    time.sleep(0.3)
    lg.close()
    assert lg.fsyncs >= 2
    assert not lg._thread.is_alive()
    lg.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        lg.log(Topics.ANGLE, {"cycle": 0})


def test_unflushed_file_recovers_to_empty_valid_file(tmp_path: Path) -> None:
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    r = recover(p)
    assert r.recovered and r.total_messages == 0 and is_complete(p)
    assert Path(str(p) + ".partial").stat().st_size == 0


def test_recover_complete_file_is_noop(tmp_path: Path) -> None:
    path = write_run(tmp_path, n_cycles=20)
    before = path.read_bytes()
    r = recover(path)
    assert r.was_complete and not r.recovered and r.messages[Topics.ANGLE] == 20
    assert path.read_bytes() == before


_REFERENCE: list[bytes] = []


def reference_bytes(tmp_path: Path) -> bytes:
    """A 3 s run flushed every 0.2 s (15 chunks), written once per session."""
    if not _REFERENCE:
        path = write_run(tmp_path / "ref", n_cycles=150, flush_every_s=0.2)
        _REFERENCE.append(path.read_bytes())
    return _REFERENCE[0]


def check_cut(tmp_path: Path, data: bytes, cut: int, name: str, flipped: bool = False) -> int:
    p = tmp_path / name
    p.write_bytes(data[:cut])
    r = recover(p, keep_partial=False, force=True)  # force: a flipped byte may keep the magic
    assert is_complete(p)
    with open(p, "rb") as f:  # the indexed reader accepts the result
        msgs = list(make_reader(f).iter_messages())
    assert len(msgs) == r.total_messages
    seq = [m.sequence for _, ch, m in msgs if ch.topic == Topics.ANGLE]
    if not flipped or not r.damage:
        assert seq == list(range(len(seq)))  # a prefix of what was written, in order
    else:  # a damaged chunk is skipped, the ones after it are kept, in order
        assert seq == sorted(set(seq)) and set(seq) <= set(range(150))
    p.unlink()
    return len(seq)


def test_recover_file_cut_anywhere_loop(tmp_path: Path) -> None:
    data, n = reference_bytes(tmp_path), 150
    kept = [check_cut(tmp_path, data, cut, "cut.mcap") for cut in range(0, len(data) + 1, 211)]
    assert kept == sorted(kept)  # more bytes never keep fewer messages
    assert kept[0] == 0
    assert check_cut(tmp_path, data, len(data) - 8, "cut.mcap") == n  # only the magic missing
    assert max(kept) >= n - 10  # only the last ~0.2 s chunk is at risk


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frac=st.floats(0.0, 1.0), flip=st.booleans())
def test_recover_file_cut_or_corrupted_hypothesis(tmp_path: Path, frac: float, flip: bool) -> None:
    data = reference_bytes(tmp_path)
    cut = int(frac * len(data))
    mutated = bytearray(data[:cut])
    if flip and len(mutated) > 40:
        mutated[len(mutated) // 2] ^= 0xFF  # a damaged byte mid-file, not just a cut
    check_cut(tmp_path, bytes(mutated), len(mutated), "hyp.mcap", flipped=flip)


def test_recover_keeps_partial_and_folder_scan(tmp_path: Path) -> None:
    path = write_run(tmp_path, n_cycles=100, flush_every_s=0.2)
    good = write_run(tmp_path / "other", n_cycles=10)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    reports = recover_folder(tmp_path)
    assert [Path(r.path) for r in reports] == [path]
    r = reports[0]
    assert r.partial_path == str(path) + ".partial"
    assert Path(r.partial_path).read_bytes() == data[: len(data) // 2]
    assert is_complete(path) and is_complete(good)
    assert 0 < r.messages[Topics.ANGLE] < 100
    assert r.attachments == 2  # config and model survive: the log still replays
    assert read_attachment(path, CONFIG_ATTACHMENT) is not None
    assert "recovered" in r.summary()
    assert recover_folder(tmp_path) == []  # second start: nothing left to do
    assert "smactl.recovered" in info(path)["metadata"]


def test_info_on_crashed_file(tmp_path: Path) -> None:
    path = write_run(tmp_path, n_cycles=100, flush_every_s=0.2)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.4)])  # inside the data section
    d = info(path)
    assert not d["complete"] and d["error"]
    assert 0 < d["channels"][Topics.ANGLE]["messages"] < 100


CHILD = r"""
import sys
from smactl.controller.runtime.clock import MonotonicClock
from smactl.controller.runlog.mcaplog import RunLogger, Topics
clock = MonotonicClock()
lg = RunLogger(sys.argv[1], clock=clock, flush_period_s=1.0, fsync_period_s=5.0)
lg.attach_config("period_s: 0.02\n")
print(lg.path, flush=True)
nxt = clock.now()
i = 0
while True:
    t = clock.now()
    lg.log(Topics.ANGLE, {"t_s": t, "cycle": i, "measured_deg": 1.0, "reference_deg": 1.0,
                          "valid": True}, sequence=i)
    lg.log(Topics.TIMING, {"t_s": t, "cycle": i, "lateness_ms": 0.0}, sequence=i)
    lg.log_frame_transform(Topics.TRACKER_TIP, "tracker", "tip", (0, 0, 0), (1, 0, 0, 0),
                           sequence=i)
    lg.maybe_flush(clock.now())
    print(i, flush=True)
    i += 1
    nxt += 0.02
    clock.sleep_until(nxt)
"""


@pytest.mark.realtime
@pytest.mark.timeout(60)
@pytest.mark.parametrize("run_s", [2.5, 3.7])
def test_kill9_loses_at_most_about_one_second(tmp_path: Path, run_s: float) -> None:
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)], stdout=subprocess.PIPE,
                            text=True, cwd=REPO)
    assert proc.stdout is not None
    path = Path(proc.stdout.readline().strip())
    t_end = time.monotonic() + run_s
    last = -1
    while time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line:
            break
        last = int(line)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    for line in proc.stdout:  # whatever the child reported before it died
        last = int(line)
    proc.stdout.close()
    assert last > 100
    assert not is_complete(path)
    r = recover(path)
    seqs = [p["cycle"] for _, _, p in read_messages(path, [Topics.ANGLE])]
    assert seqs == list(range(len(seqs)))
    lost_s = (last + 1 - len(seqs)) * 0.02
    print(f"kill -9 after {last + 1} cycles: kept {len(seqs)}, lost {lost_s:.2f} s")
    assert lost_s <= 1.0 + 0.15  # one flush period plus scheduling margin
    assert r.messages[Topics.TIMING] == len(seqs)
    assert read_attachment(path, CONFIG_ATTACHMENT) == b"period_s: 0.02\n"


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="smactl")
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_cli_info_and_recover(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_run(tmp_path, n_cycles=50, flush_every_s=0.2)
    assert run_cli(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "/angle" in out and "config.yaml" in out
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])
    assert run_cli(["log", "info", str(path)]) == 0
    assert "NOT complete" in capsys.readouterr().out
    assert run_cli(["log", "recover", str(path)]) == 0
    assert "recovered" in capsys.readouterr().out
    assert is_complete(path)
    assert run_cli(["log", "recover", str(tmp_path)]) == 0
    assert "no unfinished logs" in capsys.readouterr().out
    assert run_cli(["log", "info", str(tmp_path / "missing.mcap")]) == 2
    assert run_cli(["log", "info", "--json", "-", str(path)]) == 0
    assert '"channels"' in capsys.readouterr().out
    assert run_cli(["log", "info", "--json", str(tmp_path / "info.json"), str(path)]) == 0
    assert "channels" in json.loads((tmp_path / "info.json").read_text())


def test_logging_cost_benchmark(tmp_path: Path) -> None:
    """Benchmark (reported, not asserted): the caller's cost of a 50 Hz cycle's log calls (the
    hand-off to the writer thread), paced like the loop so the writer works in the slack."""
    n = 150
    per_cycle_us: list[float] = []
    with RunLogger(tmp_path, fsync_period_s=None, flush_period_s=1.0) as lg:
        nxt = time.monotonic()
        for i in range(n):
            t0 = time.perf_counter()
            for topic in (Topics.ANGLE, Topics.TEMPERATURE, Topics.CONTROL, Topics.MCU,
                          Topics.TIMING, Topics.TRACKER):
                lg.log(topic, {"cycle": i, "t_s": i * 0.02, "a": 1.0, "b": 2.0, "c": 3.0,
                               "valid": True}, sequence=i)
            lg.log_frame_transform(Topics.TRACKER_BASE, "tracker", "base", (1, 2, 3), (1, 0, 0, 0))
            lg.log_frame_transform(Topics.TRACKER_TIP, "tracker", "tip", (1, 2, 3), (1, 0, 0, 0))
            lg.maybe_flush()
            per_cycle_us.append((time.perf_counter() - t0) * 1e6)
            nxt += 0.02
            time.sleep(max(0.0, nxt - time.monotonic()))
    v = np.array(per_cycle_us)
    print(f"log (caller side, 8 messages + maybe_flush): p50 {np.percentile(v, 50):.0f} µs, "
          f"p99 {np.percentile(v, 99):.0f} µs per cycle; writer: max flush "
          f"{lg.max_flush_ms:.2f} ms, max queued {lg.max_queued}")
    assert lg.messages_written == n * 8 and lg.dropped == 0


# The fast encode path (C encoder first, cleaning only on rejection) must give exactly the bytes
# of the plain recursive clean + compact dumps, for every kind of value the daemon logs.
_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**40), 2**40),
    st.booleans(),
    st.none(),
    st.text(max_size=8),
    st.floats(allow_nan=True, allow_infinity=True).map(np.float64),
    st.integers(-1000, 1000).map(np.int64),
)


@given(st.dictionaries(st.text(min_size=1, max_size=6), _values, max_size=8),
       st.lists(_values, max_size=3))
def test_encode_json_fast_path_matches_plain_clean_and_dump(flat: dict, nested: list) -> None:
    from smactl.controller.runlog.mcaplog import _clean, encode_json

    for payload in (flat, {**flat, "nested": {"list": nested}}):
        expected = json.dumps(_clean(payload), separators=(",", ":"), allow_nan=False).encode()
        assert encode_json(payload) == expected


def test_full_queue_drops_with_a_counter_and_an_event(tmp_path: Path) -> None:
    # poll_s long and no maybe_flush: the writer sleeps, so exactly `queue_bound` fit
    lg = RunLogger(tmp_path, fsync_period_s=None, queue_bound=40, on_full="drop", poll_s=30.0)
    queued = sum(lg.log(Topics.TIMING, {"cycle": i}, sequence=i) for i in range(100))
    assert lg.dropped == 100 - queued and lg.dropped > 0
    lg.close()
    timing = [p["cycle"] for _, _, p in read_messages(lg.path, [Topics.TIMING])]
    assert timing == list(range(len(timing))) and len(timing) == queued
    (ev,) = [p for _, _, p in read_messages(lg.path, [Topics.EVENTS])]
    assert ev["cause"] == "log_dropped" and ev["dropped"] == lg.dropped


def test_block_mode_loses_nothing(tmp_path: Path) -> None:
    lg = RunLogger(tmp_path, fsync_period_s=None, queue_bound=8, on_full="block", poll_s=30.0)
    with RunLogger(tmp_path / "sim", clock=SimClock(), fsync_period_s=None) as offline:
        assert offline.on_full == "block"  # offline producers never lose a message
    for i in range(500):
        assert lg.log(Topics.TIMING, {"cycle": i}, sequence=i)
    lg.close()
    assert lg.dropped == 0
    assert [p["cycle"] for _, _, p in read_messages(lg.path, [Topics.TIMING])] == list(range(500))


def test_a_bad_payload_is_raised_in_the_caller_and_the_file_still_finishes(tmp_path: Path) -> None:
    lg = RunLogger(tmp_path, fsync_period_s=None)
    lg.log(Topics.TIMING, {"cycle": 0, "bad": object()})
    lg.flush()  # the writer has met it
    with pytest.raises(TypeError, match="payload not written"):
        lg.log(Topics.TIMING, {"cycle": 1})
    lg.log(Topics.TIMING, {"cycle": 2})
    lg.close()
    assert is_complete(lg.path) and lg.bad_payloads == 1
    assert [p["cycle"] for _, _, p in read_messages(lg.path, [Topics.TIMING])] == [2]
