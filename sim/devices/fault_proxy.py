"""A fault-injection byte proxy between a host and an MCU serial port (pty to pty).

The proxy makes a new pty, symlinks it at `host_link` for the host to open, opens the MCU's
port (`mcu_path`: a pty of the virtual MCU or the simavr harness, or a real serial device), and
copies bytes both ways, dropping, corrupting (one random bit flipped), duplicating and delaying
bytes at configured per-byte rates from a seeded generator. Order is kept: a delayed byte holds
back the bytes behind it. When the MCU side vanishes the proxy keeps trying to reopen it.

Library: ``with FaultProxy(mcu_path, host_link, FaultConfig(corrupt=0.01, seed=1)) as p: ...``
Command line (controller.cli.simulate):
``smactl proxy --mcu /tmp/mcu --link /tmp/host --corrupt 0.01``.
"""

from __future__ import annotations

import contextlib
import os
import random
import select
import threading
import time
import tty
from dataclasses import dataclass, field

HOST_TO_MCU = "host_to_mcu"
MCU_TO_HOST = "mcu_to_host"


@dataclass(frozen=True)
class FaultConfig:
    """Per-byte probabilities (0..1) and the delay applied to a delayed byte."""

    drop: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.010
    seed: int = 0
    directions: tuple[str, ...] = (HOST_TO_MCU, MCU_TO_HOST)

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt", "duplicate", "delay"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"fault rate {name}={value} outside 0..1")
        if self.delay_s < 0:
            raise ValueError(f"delay_s={self.delay_s} is negative")
        for d in self.directions:
            if d not in (HOST_TO_MCU, MCU_TO_HOST):
                raise ValueError(f"direction {d!r} not in {HOST_TO_MCU!r}, {MCU_TO_HOST!r}")


@dataclass
class DirectionStats:
    bytes_in: int = 0
    bytes_out: int = 0
    dropped: int = 0
    corrupted: int = 0
    duplicated: int = 0
    delayed: int = 0


@dataclass
class _Lane:
    """One direction: bytes waiting for their release time, in order."""

    name: str
    active: bool
    stats: DirectionStats = field(default_factory=DirectionStats)
    queue: list[tuple[float, int]] = field(default_factory=list)
    last_release_s: float = 0.0


def apply_faults(
    data: bytes, now_s: float, lane: _Lane, cfg: FaultConfig, rng: random.Random
) -> None:
    """Append `data` to `lane.queue` with the configured faults (pure but for the RNG)."""
    lane.stats.bytes_in += len(data)
    for byte in data:
        if not lane.active:
            release = max(now_s, lane.last_release_s)
            lane.queue.append((release, byte))
            lane.last_release_s = release
            continue
        if cfg.drop and rng.random() < cfg.drop:
            lane.stats.dropped += 1
            continue
        if cfg.corrupt and rng.random() < cfg.corrupt:
            byte ^= 1 << rng.randrange(8)
            lane.stats.corrupted += 1
        release = max(now_s, lane.last_release_s)
        if cfg.delay and rng.random() < cfg.delay:
            release = max(release, now_s + cfg.delay_s)
            lane.stats.delayed += 1
        copies = 1
        if cfg.duplicate and rng.random() < cfg.duplicate:
            copies = 2
            lane.stats.duplicated += 1
        for _ in range(copies):
            lane.queue.append((release, byte))
        lane.last_release_s = release


class FaultProxy:
    def __init__(self, mcu_path: str, host_link: str, config: FaultConfig | None = None) -> None:
        self.mcu_path = mcu_path
        self.host_link = host_link
        self.config = config or FaultConfig()
        self._rng = random.Random(self.config.seed)
        dirs = self.config.directions
        self.lanes = {
            HOST_TO_MCU: _Lane(HOST_TO_MCU, HOST_TO_MCU in dirs),
            MCU_TO_HOST: _Lane(MCU_TO_HOST, MCU_TO_HOST in dirs),
        }
        self._master: int | None = None
        self._slave: int | None = None
        self._mcu_fd: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.mcu_reopens = 0

    def set_config(self, config: FaultConfig) -> None:
        """Change the fault rates while running (the generator keeps its state)."""
        self.config = config
        for name, lane in self.lanes.items():
            lane.active = name in config.directions

    @property
    def stats(self) -> dict[str, DirectionStats]:
        return {name: lane.stats for name, lane in self.lanes.items()}

    def start(self) -> FaultProxy:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        tmp = f"{self.host_link}.tmp{os.getpid()}"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(os.ttyname(self._slave), tmp)
        os.replace(tmp, self.host_link)
        self._open_mcu()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave, self._mcu_fd):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = self._mcu_fd = None
        with contextlib.suppress(FileNotFoundError):
            if os.path.islink(self.host_link):
                os.unlink(self.host_link)

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _open_mcu(self) -> bool:
        try:
            fd = os.open(self.mcu_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            self._mcu_fd = None
            return False
        with contextlib.suppress(OSError):
            tty.setraw(fd)
        self._mcu_fd = fd
        return True

    def _close_mcu(self) -> None:
        if self._mcu_fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._mcu_fd)
        self._mcu_fd = None
        self.lanes[HOST_TO_MCU].queue.clear()

    def _run(self) -> None:
        assert self._master is not None
        host = self._master
        next_reopen_s = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self._mcu_fd is None and now >= next_reopen_s:
                if self._open_mcu():
                    self.mcu_reopens += 1
                else:
                    next_reopen_s = now + 0.05
            timeout = 0.05
            for lane in self.lanes.values():
                if lane.queue:
                    timeout = min(timeout, max(0.0, lane.queue[0][0] - now))
            fds = [host] + ([self._mcu_fd] if self._mcu_fd is not None else [])
            try:
                ready, _, _ = select.select(fds, [], [], timeout)
            except (OSError, ValueError):
                self._close_mcu()
                continue
            now = time.monotonic()
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                if not data:
                    if fd == self._mcu_fd:
                        self._close_mcu()  # the MCU's pty vanished: reopen by path later
                        next_reopen_s = now + 0.05
                    else:
                        time.sleep(0.005)  # no host: wait
                    continue
                lane = self.lanes[HOST_TO_MCU if fd == host else MCU_TO_HOST]
                apply_faults(data, now, lane, self.config, self._rng)
            self._flush(self.lanes[HOST_TO_MCU], self._mcu_fd, now)
            self._flush(self.lanes[MCU_TO_HOST], host, now)

    def _flush(self, lane: _Lane, fd: int | None, now_s: float) -> None:
        n = 0
        while n < len(lane.queue) and lane.queue[n][0] <= now_s:
            n += 1
        if n == 0:
            return
        out = bytes(b for _, b in lane.queue[:n])
        del lane.queue[:n]
        if fd is None:
            return  # nobody to deliver to: lost, like on a cut wire
        try:
            lane.stats.bytes_out += os.write(fd, out)
        except BlockingIOError:
            pass
        except OSError:
            if fd == self._mcu_fd:
                self._close_mcu()
