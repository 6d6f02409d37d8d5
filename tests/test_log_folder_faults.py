"""A run log that cannot be written is a clear fault: zero duty, exit 2, one line, no traceback.

`smactl sim` + `smactl run` as two processes (tests/test_daemon_e2e.py's bench); the daemon's
log folder is a real small tmpfs (we are root in CI; skipped where `mount` is not allowed) that
fills up under the running daemon or is read-only at start, a file size limit (RLIMIT_FSIZE)
hit mid-run, or a folder deleted under it
(Linux keeps writing to the unlinked file: the writer must notice, not lose the run silently).
The simulator's CSV of the plant's true duty shows the output at zero after the daemon exits.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import time
from collections.abc import Iterator

import pytest

from tests.test_daemon_e2e import Bench, start_bench

pytestmark = [pytest.mark.slow, pytest.mark.realtime]


def _mount_tmpfs(folder: pathlib.Path, size: str) -> bool:
    folder.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                       capture_output=True)
    return r.returncode == 0


@pytest.fixture
def bench(tmp_path: pathlib.Path) -> Iterator[Bench]:
    b = start_bench(tmp_path)
    yield b
    b.sim.stop()
    logs = tmp_path / "logs"
    if os.path.ismount(logs):
        subprocess.run(["umount", "-l", str(logs)], check=False)


def _tmpfs_logs(bench: Bench, size: str = "1m") -> pathlib.Path:
    logs = bench.folder / "logs"
    if not _mount_tmpfs(logs, size):
        pytest.skip("cannot mount a tmpfs here (needs root and mount)")
    return logs


def _running(daemon: object, timeout_s: float = 60.0) -> None:
    """Wait for the daemon's "running" line (stderr), then two seconds of cycles."""
    deadline = time.monotonic() + timeout_s
    while not any("running " in x for x in daemon.err):  # type: ignore[attr-defined]
        assert daemon.p.poll() is None, daemon.text()[-3000:]  # type: ignore[attr-defined]
        assert time.monotonic() < deadline, daemon.text()[-3000:]  # type: ignore[attr-defined]
        time.sleep(0.05)
    time.sleep(2.0)
    assert daemon.p.poll() is None, daemon.text()[-3000:]  # type: ignore[attr-defined]


def _ends_cleanly(bench: Bench, daemon: object, cause: str) -> None:
    p = daemon.p  # type: ignore[attr-defined]
    try:
        code = p.wait(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        raise AssertionError("the daemon did not stop on a failing log: "
                             + daemon.text()[-3000:]) from None  # type: ignore[attr-defined]
    err = "".join(daemon.err)  # type: ignore[attr-defined]
    assert code == 2, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    line = next((x for x in err.splitlines() if "cannot write the run log" in x), err[-2000:])
    assert cause in line and "zero duty" in line, line
    time.sleep(0.3)  # the simulator's CSV rows after the exit
    rows = bench.truth()
    assert rows[-1, 2] == 0.0, rows[-5:]


def test_a_full_log_folder_is_exit_2_with_zero_duty(bench: Bench) -> None:
    logs = _tmpfs_logs(bench)
    # leave ~200 kB: the file header and attachments fit, a few seconds of cycles do not
    (logs / "filler").write_bytes(b"\0" * (1024 * 1024 - 200 * 1024))
    daemon = bench.daemon()
    _ends_cleanly(bench, daemon, "No space left on device")


def test_a_file_size_limit_hit_mid_run_is_exit_2(bench: Bench) -> None:
    """RLIMIT_FSIZE set on the running daemon (EFBIG: Python ignores SIGXFSZ). A tmpfs cannot
    be remounted read-only while the log is open for writing (EBUSY), so a read-only folder
    is checked at start-up only (the next test)."""
    daemon = bench.daemon()
    _running(daemon)
    files = sorted((bench.folder / "logs").glob("*.mcap"))
    size = max(f.stat().st_size for f in files)
    subprocess.run(["prlimit", f"--pid={daemon.p.pid}", f"--fsize={size + 4096}"], check=True)
    _ends_cleanly(bench, daemon, "File too large")


def test_a_read_only_log_folder_at_start_is_exit_2(bench: Bench) -> None:
    logs = _tmpfs_logs(bench)
    subprocess.run(["mount", "-o", "remount,ro", str(logs)], check=True)
    daemon = bench.daemon()
    code = daemon.p.wait(timeout=60)
    err = "".join(daemon.err)
    assert code == 2 and "Traceback" not in err, err[-3000:]
    assert "log.folder" in err and "Read-only file system" in err, err[-3000:]


def test_a_log_folder_removed_under_the_daemon_is_exit_2(bench: Bench) -> None:
    daemon = bench.daemon()
    _running(daemon)
    shutil.rmtree(bench.folder / "logs")
    _ends_cleanly(bench, daemon, "was removed")
