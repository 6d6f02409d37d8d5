"""One daemon per log folder: an flock'd lock file `.smactl.lock` in the folder.

Without it a second `smactl run` on the same folder "recovered" the first one's live log at
start-up (cut it to a copy of its first seconds, and the real run ended as `.partial`). The lock
is `flock(LOCK_EX | LOCK_NB)` on `<folder>/.smactl.lock`, held for the life of the process (the
kernel drops it when the process dies, even on `kill -9`, so a stale file never blocks a
restart). The file holds who has it (pid, start time, config path, host) for the error message;
it is not deleted on release (deleting a lock file races with a newcomer opening it).

Each log file is also locked by its writer (`RunLogger` holds `flock(LOCK_EX)` on the open
file), and recovery takes the same lock before touching a file, so recovery never rewrites a file
another process has open for writing, whether or not that process holds the folder lock.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import json
import os
import socket
from collections.abc import Iterator
from pathlib import Path

__all__ = ["LOCK_NAME", "FileInUseError", "FolderLock", "FolderLockedError", "holder",
           "locked_file"]

LOCK_NAME = ".smactl.lock"


class FolderLockedError(RuntimeError):
    """Another process holds the folder's lock."""


class FileInUseError(RuntimeError):
    """Another process has the log file open for writing (it holds its lock)."""


def holder(folder: str | os.PathLike[str]) -> str:
    """Who holds (or last held) the folder's lock, as text for a person ("" if unknown)."""
    try:
        d = json.loads((Path(folder) / LOCK_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    if not isinstance(d, dict):
        return ""
    return (f"pid {d.get('pid', '?')} on {d.get('host', '?')} (smactl run --config "
            f"{d.get('config', '?')}, since {d.get('started', '?')})")


class FolderLock:
    """The folder's lock, held until `release()` (or the process ends)."""

    def __init__(self, folder: Path, fd: int) -> None:
        self.folder = folder
        self.path = folder / LOCK_NAME
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, folder: str | os.PathLike[str],
                config_path: str | os.PathLike[str] = "") -> FolderLock:
        """Take the lock or raise FolderLockedError naming the holder. Creates the folder."""
        d = Path(folder)
        d.mkdir(parents=True, exist_ok=True)
        fd = os.open(d / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            who = holder(d) or "another process"
            raise FolderLockedError(
                f"log folder {d} is in use by {who}: one daemon per log folder "
                f"(stop it, or give this one another log.folder)") from None
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "started": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                "config": str(config_path)}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        return cls(d, fd)

    @staticmethod
    def is_held(folder: str | os.PathLike[str]) -> bool:
        """True if some process (this one included, through another open) holds the lock."""
        try:
            fd = os.open(Path(folder) / LOCK_NAME, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        finally:
            os.close(fd)
        return False

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


@contextlib.contextmanager
def locked_file(path: str | os.PathLike[str]) -> Iterator[int]:
    """Hold `flock(LOCK_EX | LOCK_NB)` on a log file while recovering it; FileInUseError if its
    writer (a `RunLogger` in any process) still has it open."""
    fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FileInUseError(f"{path}: open for writing by another process "
                                 f"(a running daemon's live log): left alone") from None
        yield fd
    finally:
        os.close(fd)
