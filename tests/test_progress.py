"""The one progress helper: plain lines at a bounded rate off a terminal, tqdm on one."""

from __future__ import annotations

import io

import pytest

from smactl.controller.runtime.progress import Progress, progress_iter


class FakeTty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_off_a_terminal_are_rate_bounded() -> None:
    out = io.StringIO()
    with Progress(1000, "work", "cycle", file=out, interval_s=3600.0) as bar:
        for _ in range(1000):
            bar.update(1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2  # the first update, then the final line; no carriage returns
    assert "\r" not in out.getvalue()
    assert lines[0].startswith("work: 1/1000 cycle (0%)")
    assert lines[1].startswith("work: 1000/1000 cycle (100%)") and lines[1].endswith("done")


def test_every_update_after_the_interval_gives_a_line() -> None:
    out = io.StringIO()
    bar = Progress(None, "scan", "file", file=out, interval_s=0.0)
    bar.note("a.mcap")
    bar.set(3)
    bar.set(3)  # no change: no line
    bar.update(2)
    bar.close()
    bar.close()  # idempotent
    lines = out.getvalue().splitlines()
    assert len(lines) == 3 and "5 file [a.mcap]" in lines[-1]


def test_disabled_shows_nothing_and_a_terminal_gets_a_bar() -> None:
    out = io.StringIO()
    with Progress(10, "quiet", file=out, enabled=False) as bar:
        bar.update(10)
    assert out.getvalue() == ""
    tty = FakeTty()
    with Progress(10, "bar", "it", file=tty) as bar:
        bar.update(4)
    assert "\r" in tty.getvalue() and "bar" in tty.getvalue()  # tqdm redraws in place


def test_progress_iter_counts_items() -> None:
    out = io.StringIO()
    seen = [item for _bar, item in progress_iter(["a", "b", "c"], "jobs", "run", file=out)]
    assert seen == ["a", "b", "c"]
    assert "3/3 run (100%)" in out.getvalue().splitlines()[-1]


def test_an_interrupted_run_does_not_say_done() -> None:
    """Ctrl-C through a with-block or a finally: the last line says interrupted, not done."""
    out = io.StringIO()
    with pytest.raises(KeyboardInterrupt), Progress(10, "work", file=out) as bar:
        bar.update(3)
        raise KeyboardInterrupt
    assert out.getvalue().splitlines()[-1].endswith(", interrupted")

    out = io.StringIO()
    bar = Progress(10, "work", file=out)
    with pytest.raises(ValueError):
        try:
            bar.update(3)
            raise ValueError("bad input")
        finally:
            bar.close()
    last = out.getvalue().splitlines()[-1]
    assert last.endswith(", stopped") and "done" not in last
