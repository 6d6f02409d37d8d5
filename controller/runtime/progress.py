"""One progress display for every long-running command (reproduce, identify, bench loop, demo).

`Progress(total, desc, unit)` draws a tqdm bar when stderr is a terminal. Otherwise (a log file,
journald, CI, a pipe) a bar's carriage returns make one unreadable line, so it writes plain
lines instead, at most one every `interval_s` (default 10 s) plus a last one at `close()`:

    bench loop: 30/60 s (50%), 30.0 s elapsed, ~30 s left

Updates are `update(n)` (relative), `set(done)` (absolute) and `note(text)` (what is being
done, shown after the count). The last line says "done" only when the work finished: closed
while Ctrl-C propagates (a ``finally:`` or a with-block) it ends with "interrupted", while
another exception propagates with "stopped". `enabled=False` shows nothing. Use it as a
context manager or call `close()`. Safe to update from one thread other than the one that
made it (not from several at once).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any, TypeVar

__all__ = ["Progress", "progress_iter"]

T = TypeVar("T")
DEFAULT_INTERVAL_S = 10.0


class Progress:
    def __init__(self, total: float | None, desc: str, unit: str = "it", *,
                 enabled: bool = True, file: IO[str] | None = None,
                 interval_s: float = DEFAULT_INTERVAL_S, tty: bool | None = None) -> None:
        self.total = total
        self.desc = desc
        self.unit = unit
        self.done = 0.0
        self.enabled = enabled
        self.file: IO[str] = file if file is not None else sys.stderr
        self.interval_s = interval_s
        self._text = ""
        self._t0 = time.monotonic()
        self._last_line = -float("inf")
        self._closed = False
        self._bar: Any = None
        if tty is None:
            isatty = getattr(self.file, "isatty", None)
            tty = bool(isatty and isatty())
        if enabled and tty:
            from tqdm import tqdm  # only when drawing a bar

            self._bar = tqdm(total=total, desc=desc, unit=unit, file=self.file,
                             dynamic_ncols=True)

    # --- updates ---------------------------------------------------------------------------

    def update(self, n: float = 1) -> None:
        self.set(self.done + n)

    def set(self, done: float) -> None:
        if self.total is not None:
            done = min(done, self.total)
        if done == self.done:
            return
        step = done - self.done
        self.done = done
        if self._bar is not None:
            self._bar.update(step)
        elif self.enabled and time.monotonic() - self._last_line >= self.interval_s:
            self._line()

    def note(self, text: str) -> None:
        self._text = text
        if self._bar is not None:
            self._bar.set_postfix_str(text)

    def close(self, outcome: str | None = None) -> None:
        """The last line ends with `outcome`: by default "done", or, when called while an
        exception propagates (a ``finally:`` or a with-block it leaves), "interrupted" for
        Ctrl-C and "stopped" for anything else: never "done" for work that did not finish."""
        if self._closed:
            return
        self._closed = True
        if outcome is None:
            outcome = _outcome(sys.exc_info()[0])
        if self._bar is not None:
            if outcome != "done":
                self._bar.set_postfix_str(outcome)
            self._bar.close()
        elif self.enabled:
            self._line(final=True, outcome=outcome)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *_: object) -> None:
        self.close(_outcome(exc_type))

    # --- plain lines -----------------------------------------------------------------------

    def _line(self, final: bool = False, outcome: str = "done") -> None:
        now = time.monotonic()
        self._last_line = now
        elapsed = now - self._t0
        count = f"{self.done:g}"
        left = ""
        if self.total:
            frac = self.done / self.total
            count = f"{self.done:g}/{self.total:g} {self.unit} ({100 * frac:.0f}%)"
            if 0 < frac < 1 and not final:
                left = f", ~{elapsed * (1 - frac) / frac:.0f} s left"
        else:
            count += f" {self.unit}"
        what = f" [{self._text}]" if self._text else ""
        end = f", {outcome}" if final else ""
        print(f"{self.desc}: {count}{what}, {elapsed:.1f} s elapsed{left}{end}",
              file=self.file, flush=True)


def _outcome(exc_type: type[BaseException] | None) -> str:
    """How a with-block ended: done (no exception), interrupted (Ctrl-C), or stopped."""
    if exc_type is None:
        return "done"
    if issubclass(exc_type, KeyboardInterrupt):
        return "interrupted"
    return "stopped"


def progress_iter(items: Iterable[T], desc: str, unit: str = "it", *,
                  total: float | None = None, enabled: bool = True,
                  file: IO[str] | None = None) -> Iterator[tuple[Progress, T]]:
    """(progress, item) for each item, counting one per item; closes at the end."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with Progress(total, desc, unit, enabled=enabled, file=file) as bar:
        for item in items:
            yield bar, item
            bar.update(1)
