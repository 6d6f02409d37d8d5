"""Figure-12-style plot of a run log: full log, missing topics, crashed log, CLI."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from smactl.controller.cli.logs import add_cli
from smactl.controller.runlog.mcaplog import RunLogger, Topics
from smactl.controller.runlog.plot import load_series, plot_run, rms_error_deg
from smactl.controller.runtime.clock import SimClock


def synthetic_run(folder: Path, seconds: float = 40.0, with_control: bool = True,
                  with_temperature: bool = True) -> Path:
    clock = SimClock()
    with RunLogger(folder, clock=clock, fsync_period_s=None) as lg:
        n = int(seconds / 0.02)
        for i in range(n):
            t = i * 0.02
            ref = 20.0 + 15.0 * math.sin(2 * math.pi * 0.05 * t)
            meas = 20.0 + 15.0 * math.sin(2 * math.pi * 0.05 * (t - 0.5)) + 0.3 * math.sin(7 * t)
            lg.log(Topics.ANGLE, {"t_s": t, "cycle": i, "measured_deg": meas,
                                  "reference_deg": ref, "valid": not (900 <= i < 910)},
                   sequence=i)
            if with_temperature:
                lg.log(Topics.TEMPERATURE, {"t_s": t, "cycle": i, "observed_c": 40 + ref,
                                            "reference_c": 40 + ref + 1.0,
                                            "true_c": 40 + ref - 0.5}, sequence=i)
            if with_control:
                u_eq = 2.0 + 0.05 * ref
                u_sw = 0.4 * math.tanh(ref - meas)
                lg.log(Topics.CONTROL, {"t_s": t, "cycle": i, "u_eq": u_eq, "u_sw": u_sw,
                                        "s": ref - meas, "u": u_eq + u_sw,
                                        "volts": max(0.0, u_eq + u_sw), "duty": 0.3,
                                        "controller": "iismc"}, sequence=i)
            if i == 900:
                lg.event("warning", "tracker_dropout", "tip stale for 10 cycles")
            clock.sleep_until((i + 1) * 0.02)
            lg.maybe_flush()
        return lg.path


def non_trivial_png(path: Path) -> None:
    assert path.stat().st_size > 20_000
    img = mpimg.imread(path)
    assert img.shape[0] > 800 and img.shape[1] > 600
    assert float(np.std(img[..., :3])) > 0.05  # not a blank canvas


def test_full_plot(tmp_path: Path) -> None:
    log = synthetic_run(tmp_path)
    out = plot_run(log, tmp_path / "fig12.png")
    non_trivial_png(out)
    series, events = load_series(log)
    assert len(series[Topics.ANGLE]["t"]) == 2000
    assert events[0][1]["cause"] == "tracker_dropout"
    assert events[0][0] == pytest.approx(18.0)
    # measured lags by 0.5 s on a 15° 0.05 Hz sine: RMS ≈ 15·2·sin(π·0.05·0.5)/√2 ≈ 1.67°
    assert rms_error_deg(series) == pytest.approx(1.68, abs=0.1)


def test_missing_topics_degrade_gracefully(tmp_path: Path) -> None:
    log = synthetic_run(tmp_path, seconds=5.0, with_control=False, with_temperature=False)
    out = plot_run(log, tmp_path / "partial.png")
    non_trivial_png(out)
    empty = tmp_path / "empty"
    with RunLogger(empty, clock=SimClock(), fsync_period_s=None) as lg:
        lg.event("info", "start", "events only")
    with pytest.raises(ValueError, match="no cycles"):  # not an empty figure
        plot_run(lg.path, tmp_path / "empty.png")
    assert not (tmp_path / "empty.png").exists()


def test_crashed_log_plots_readable_part(tmp_path: Path) -> None:
    log = synthetic_run(tmp_path, seconds=10.0)
    data = log.read_bytes()
    log.write_bytes(data[: len(data) * 2 // 3])
    non_trivial_png(plot_run(log, tmp_path / "crashed.png"))


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = synthetic_run(tmp_path, seconds=3.0)
    parser = argparse.ArgumentParser(prog="smactl")
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["plot", str(log)])
    assert args.func(args) == 0
    assert log.with_suffix(".png").is_file()
    args = parser.parse_args(["plot", str(tmp_path / "nope.mcap")])
    assert args.func(args) == 2


def test_cli_bad_input_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="smactl")
    add_cli(parser.add_subparsers(dest="command", required=True))
    png = tmp_path / "figure.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 100)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    for path, text in ((png, "not an MCAP file"), (empty, "no cycles")):
        args = parser.parse_args(["plot", str(path), "-o", str(tmp_path / "out.png")])
        assert args.func(args) == 2
        err = capsys.readouterr().err
        assert str(path) in err and text in err
    assert not (tmp_path / "out.png").exists()


def test_damaged_log_plots_intact_chunks_and_says_what_was_lost(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.reader import make_reader

    log = synthetic_run(tmp_path, seconds=10.0)
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 3
    c = summary.chunk_indexes[2]
    data = bytearray(log.read_bytes())
    data[c.chunk_start_offset + c.chunk_length - 50] ^= 0x04
    log.write_bytes(bytes(data))
    parser = argparse.ArgumentParser(prog="smactl")
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["plot", str(log)])
    assert args.func(args) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "messages lost" in err
    non_trivial_png(log.with_suffix(".png"))
