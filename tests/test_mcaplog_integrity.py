"""Damaged and foreign files: a flipped bit in a chunk, a broken record length, a damaged
attachment, a PNG, an empty file. Real files written by RunLogger, damaged byte by byte."""

from __future__ import annotations

import argparse
import math
import warnings
from pathlib import Path

import pytest
from mcap.reader import make_reader

from smactl.controller.cli.logs import add_cli
from smactl.controller.runlog.mcaplog import CONFIG_ATTACHMENT, RunLogger, Topics
from smactl.controller.runlog.mcapread import (
    DamagedLogError,
    LogDamageWarning,
    NotMcapError,
    info,
    is_complete,
    read_attachment,
    read_messages,
)
from smactl.controller.runlog.mcaprecover import recover, recover_folder
from smactl.controller.runtime.clock import SimClock

N_CYCLES = 2000
PER_CHUNK = 10  # cycles per chunk: flushed every 0.2 s at 50 Hz
PNG = b"\x89PNG\r\n\x1a\n" + b"\x00" * 64


def write_run(folder: Path, compression: str = "zstd") -> Path:
    clock = SimClock()
    with RunLogger(folder, clock=clock, flush_period_s=1.0, fsync_period_s=None,
                   compression=compression) as lg:
        lg.attach_config("period_s: 0.02\n")
        nxt = clock.now()
        for i in range(N_CYCLES):
            t = clock.now()
            lg.log(Topics.ANGLE, {"t_s": t, "cycle": i, "measured_deg": math.sin(t),
                                  "reference_deg": 0.0, "valid": True}, sequence=i)
            lg.log(Topics.TIMING, {"cycle": i, "lateness_ms": 0.1}, sequence=i)
            nxt += 0.02
            clock.sleep_until(nxt)
            lg.maybe_flush((i + 1) // PER_CHUNK)  # a "time" that ticks once per chunk
    return lg.path


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list[tuple[int, int, int]]]:
    """The bytes of a 2000-cycle log and its chunks: (offset, length, first log time)."""
    path = write_run(tmp_path_factory.mktemp("good"))
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = [(c.chunk_start_offset, c.chunk_length, c.message_start_time)
              for c in summary.chunk_indexes]
    assert len(chunks) == N_CYCLES // PER_CHUNK
    return path.read_bytes(), chunks


def damaged_copy(tmp_path: Path, data: bytes, offset: int, bit: int = 3) -> Path:
    b = bytearray(data)
    b[offset] ^= 1 << bit
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(b))
    return p


def cycles(path: Path, on_damage: str = "ignore") -> list[int]:
    return [p["cycle"] for _, _, p in read_messages(path, [Topics.ANGLE], on_damage=on_damage)]


def test_flipped_bit_in_a_chunk_is_reported_and_the_rest_is_kept(
        tmp_path: Path, good: tuple[bytes, list[tuple[int, int, int]]]) -> None:
    data, chunks = good
    off, length, t0 = chunks[len(chunks) // 2]
    p = damaged_copy(tmp_path, data, off + length - 40)  # inside the compressed records
    assert is_complete(p)  # the closing magic is intact: only the CRC tells

    d = info(p)
    assert not d["intact"] and len(d["damage"]) == 1
    dmg = d["damage"][0]
    assert dmg["what"] == "chunk" and ("crc" in dmg["reason"] or "corrupt" in dmg["reason"])
    assert dmg["messages_lost"] == 2 * PER_CHUNK  # counted from the chunk's message index
    assert dmg["by_topic"] == {Topics.ANGLE: PER_CHUNK, Topics.TIMING: PER_CHUNK}
    assert dmg["start_ns"] == t0
    assert d["channels"][Topics.ANGLE]["messages"] == N_CYCLES - PER_CHUNK

    with pytest.raises(DamagedLogError, match=r"damaged chunk.*20 messages lost"):
        list(read_messages(p))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        kept = cycles(p, on_damage="warn")
    assert any(issubclass(w.category, LogDamageWarning) for w in caught)
    lost = sorted(set(range(N_CYCLES)) - set(kept))
    assert len(kept) == N_CYCLES - PER_CHUNK and lost == list(range(lost[0], lost[0] + 10))

    r = recover(p)  # complete but damaged: rewritten, the original kept
    assert r.was_complete and r.recovered and r.messages_lost == 2 * PER_CHUNK
    assert r.messages[Topics.ANGLE] == N_CYCLES - PER_CHUNK
    assert "DAMAGED" in r.summary() and "20 messages lost" in r.summary()
    assert Path(r.partial_path or "").read_bytes()[off + length - 40] != data[off + length - 40]
    assert cycles(p, on_damage="raise") == kept  # the new file is intact
    assert info(p)["intact"] and "20" in info(p)["metadata"]["smactl.recovered"]["messages_lost"]


def test_uncompressed_chunk_is_checked_by_its_crc(tmp_path: Path) -> None:
    path = write_run(tmp_path / "raw", compression="none")
    data = path.read_bytes()
    at = data.index(b'"cycle":505,')  # inside chunk 50's records
    p = damaged_copy(tmp_path, data, at + 9, bit=0)  # "505" -> "504": valid JSON, wrong data
    d = info(p)
    assert [x["reason"] for x in d["damage"]] and "crc validation failed" in d["damage"][0][
        "reason"]
    assert d["damage"][0]["by_topic"] == {Topics.ANGLE: PER_CHUNK, Topics.TIMING: PER_CHUNK}
    assert 505 not in cycles(p) and len(cycles(p)) == N_CYCLES - PER_CHUNK


def test_broken_record_length_resyncs_at_the_next_chunk(
        tmp_path: Path, good: tuple[bytes, list[tuple[int, int, int]]]) -> None:
    data, chunks = good
    off, _length, _t0 = chunks[50]
    p = damaged_copy(tmp_path, data, off + 1 + 6, bit=0)  # a high byte of the record length
    d = info(p)
    assert not d["intact"]
    assert d["damage"][0]["what"] == "records"
    kept = cycles(p)
    assert len(kept) >= N_CYCLES - 2 * PER_CHUNK  # the framing is lost for one chunk at most
    assert kept[-1] == N_CYCLES - 1  # everything after the damage is read
    r = recover(p, keep_partial=False)
    assert r.messages[Topics.ANGLE] == len(kept) and info(p)["intact"]


def test_damage_in_a_crashed_file_is_kept_apart_from_the_cut(
        tmp_path: Path, good: tuple[bytes, list[tuple[int, int, int]]]) -> None:
    data, chunks = good
    off, length, _ = chunks[20]
    cut_at = chunks[100][0] + 17  # a crash while writing chunk 100
    b = bytearray(data[:cut_at])
    b[off + length // 2] ^= 0x10
    p = tmp_path / "crashed.mcap"
    p.write_bytes(bytes(b))
    d = info(p)
    assert not d["complete"] and "cut" in d["error"]
    assert len(d["damage"]) == 1 and d["damage"][0]["messages_lost"] == 2 * PER_CHUNK
    reports = recover_folder(tmp_path)
    assert len(reports) == 1 and reports[0].recovered
    assert reports[0].messages[Topics.ANGLE] == 100 * PER_CHUNK - PER_CHUNK


def test_damaged_attachment_is_named(tmp_path: Path,
                                     good: tuple[bytes, list[tuple[int, int, int]]]) -> None:
    data, _ = good
    at = data.index(b"period_s: 0.02")
    p = damaged_copy(tmp_path, data, at + 2)
    d = info(p)
    assert [x["what"] for x in d["damage"]] == ["attachment"]
    assert d["messages"] == 2 * N_CYCLES  # no message lost
    with pytest.raises(DamagedLogError, match="attachment"):
        read_attachment(p, CONFIG_ATTACHMENT)


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="smactl")
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_not_mcap_is_refused_and_left_untouched(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "picture.mcap"
    p.write_bytes(PNG)
    for call in (lambda: info(p), lambda: list(read_messages(p)), lambda: recover(p)):
        with pytest.raises(NotMcapError, match="not an MCAP file"):
            call()
    assert p.read_bytes() == PNG
    assert run_cli(["log", "recover", str(p)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert run_cli(["log", "info", str(p)]) == 2
    assert run_cli(["log", "recover", str(tmp_path)]) == 2  # the folder scan says so too
    assert "not an MCAP file" in capsys.readouterr().out
    assert p.read_bytes() == PNG and not Path(str(p) + ".partial").exists()
    reports = recover_folder(tmp_path)  # daemon start-up: reported, never raised
    assert reports[0].skipped and p.read_bytes() == PNG


def test_cli_info_names_the_damage(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                   good: tuple[bytes, list[tuple[int, int, int]]]) -> None:
    data, chunks = good
    off, length, _ = chunks[3]
    p = damaged_copy(tmp_path, data, off + length - 30)
    assert run_cli(["log", "info", str(p)]) == 0
    out = capsys.readouterr().out
    assert "DAMAGED" in out and "20 messages lost" in out and "/angle 10" in out
    assert run_cli(["log", "recover", str(p)]) == 0
    assert "DAMAGED" in capsys.readouterr().out
    assert run_cli(["log", "info", str(p)]) == 0
    assert "every chunk's CRC checks out" in capsys.readouterr().out
