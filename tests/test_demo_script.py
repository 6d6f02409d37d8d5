"""The README's first command, `scripts/demo`, end to end: the simulated bench and the daemon
as two processes, a log, its summary and its plot — the exit status and the files, not the
figures (they depend on the machine's timing). It once exited 141 without a plot: a `| head`
under `set -o pipefail` cut the log summary short once the summary grew past its 20 lines."""

from __future__ import annotations

import os
import pathlib
import subprocess

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

REPO = pathlib.Path(__file__).resolve().parent.parent


def test_scripts_demo_writes_a_log_and_its_plot() -> None:
    logs = REPO / "logs"
    before = set(logs.glob("smactl-2*.mcap")) if logs.is_dir() else set()
    env = {**os.environ, "SMACTL_NO_APT": "1"}
    r = subprocess.run(["bash", str(REPO / "scripts" / "demo"), "3"], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=300)
    new = sorted(set(logs.glob("smactl-2*.mcap")) - before)
    try:
        assert r.returncode == 0, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
        assert len(new) == 1, new
        png = new[0].with_suffix(".png")
        assert png.is_file() and png.stat().st_size > 10_000
        assert "integrity: every chunk's CRC checks out" in r.stdout
    finally:
        for log in new:
            log.unlink(missing_ok=True)
            log.with_suffix(".png").unlink(missing_ok=True)
