"""One daemon per log folder, and recovery never touches a file another process writes.

Real processes: a writer child (folder lock + RunLogger, writing at 50 Hz), a real
`smactl run` on the same folder (must exit 2 naming the holder), a real `smactl log recover`
on the folder and on the live file (must leave it alone), then kill -9 of the writer (the
kernel drops its locks: the next recovery handles the file)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from smactl.controller.runlog.folderlock import FolderLock, FolderLockedError, holder
from smactl.controller.runlog.mcaplog import FileInUseError, RunLogger, Topics
from smactl.controller.runlog.mcapread import is_complete, read_messages
from smactl.controller.runlog.mcaprecover import recover, recover_folder

REPO = Path(__file__).resolve().parent.parent

WRITER = r"""
import sys
from smactl.controller.runlog.folderlock import FolderLock
from smactl.controller.runlog.mcaplog import RunLogger, Topics
from smactl.controller.runtime.clock import MonotonicClock
lock = FolderLock.acquire(sys.argv[1], "writer-child.yaml")
clock = MonotonicClock()
lg = RunLogger(sys.argv[1], clock=clock, flush_period_s=0.2)
print(lg.path, flush=True)
nxt, i = clock.now(), 0
while True:
    lg.log(Topics.TIMING, {"cycle": i, "lateness_ms": 0.0}, sequence=i)
    lg.maybe_flush(clock.now())
    i += 1
    nxt += 0.02
    clock.sleep_until(nxt)
"""


def smactl(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "smactl", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout_s)


def test_lock_in_process(tmp_path: Path) -> None:
    with FolderLock.acquire(tmp_path, "a.yaml"):
        assert FolderLock.is_held(tmp_path)
        with pytest.raises(FolderLockedError, match=rf"pid {os.getpid()}.*a\.yaml"):
            FolderLock.acquire(tmp_path, "b.yaml")
    assert not FolderLock.is_held(tmp_path)
    FolderLock.acquire(tmp_path, "b.yaml").release()  # free again after release
    assert "b.yaml" in holder(tmp_path)


def test_recovery_skips_a_file_open_for_writing(tmp_path: Path) -> None:
    lg = RunLogger(tmp_path, fsync_period_s=None)
    lg.log(Topics.TIMING, {"cycle": 0})
    lg.flush()
    with pytest.raises(FileInUseError, match="open for writing"):
        recover(lg.path)
    (report,) = recover_folder(tmp_path)
    assert report.skipped and not report.recovered
    assert not is_complete(lg.path) and not Path(str(lg.path) + ".partial").exists()
    lg.close()
    assert is_complete(lg.path)


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_second_daemon_exits_2_and_recovery_leaves_the_live_log_alone(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(logs)], cwd=REPO,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout is not None
        live = Path(writer.stdout.readline().strip())
        time.sleep(1.0)
        # a real daemon on the same folder: refuses before touching anything, exit 2
        cfg = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
        cfg["controller"]["hrnn_model"] = str(REPO / "config" / "hrnn-default.json")
        cfg["sim"]["plant"] = str(REPO / "config" / "plant.yaml")
        cfg["log"]["folder"] = str(logs)
        cfg["mcu"]["port"] = str(tmp_path / "no-mcu")
        config = tmp_path / "second.yaml"
        config.write_text(yaml.safe_dump(cfg))
        second = smactl("run", "--config", str(config), "--duration", "1")
        assert second.returncode == 2, second.stderr
        assert f"pid {writer.pid}" in second.stderr and "writer-child.yaml" in second.stderr
        # recovery from another process, of the folder and of the file: the live log is kept
        rec = smactl("log", "recover", str(logs))
        assert rec.returncode == 0, rec.stderr
        assert "in use by" in rec.stderr and "left untouched" in rec.stdout
        assert smactl("log", "recover", str(live)).returncode == 2
        assert sorted(p.name for p in logs.iterdir()) == [".smactl.lock", live.name]
        size = live.stat().st_size
        time.sleep(0.6)
        assert live.stat().st_size > size  # still the writer's file, still growing
    finally:
        writer.send_signal(signal.SIGKILL)
        writer.wait()
        if writer.stdout is not None:
            writer.stdout.close()
    # the writer is gone (kill -9): its locks went with it, recovery now does its job
    rec = smactl("log", "recover", str(logs))
    assert rec.returncode == 0 and "recovered" in rec.stdout, rec.stdout + rec.stderr
    cycles = [p["cycle"] for _, _, p in read_messages(live, [Topics.TIMING])]
    assert len(cycles) > 50 and cycles == list(range(len(cycles)))
    assert not FolderLock.is_held(logs)
