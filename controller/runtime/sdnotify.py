"""systemd notify protocol (sd_notify(3)) without dependencies.

One datagram of newline-separated `KEY=value` lines to the AF_UNIX socket named in
`$NOTIFY_SOCKET` (a leading `@` names the abstract namespace). Every function is a no-op that
returns False when the variable is unset (not under systemd, or `Type=` is not notify), and
never raises into the control loop: a send error returns False.
"""

from __future__ import annotations

import os
import socket

__all__ = ["Notifier", "notify", "ready", "status", "stopping", "watchdog", "watchdog_interval_s"]


def _address(env: str) -> str | bytes:
    if env.startswith("@"):
        return b"\0" + env[1:].encode()
    return env


class Notifier:
    """Holds one unbound datagram socket; reuse it every cycle (cheap, no per-call socket())."""

    def __init__(self, notify_socket: str | None = None) -> None:
        env = os.environ.get("NOTIFY_SOCKET") if notify_socket is None else notify_socket
        self.address: str | bytes | None = _address(env) if env else None
        self._sock: socket.socket | None = None

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def notify(self, **fields: object) -> bool:
        """Send `KEY=value` lines, e.g. notify(READY=1, STATUS="running")."""
        if self.address is None or not fields:
            return False
        lines = []
        for key, value in fields.items():
            text = str(value)
            if "\n" in text:
                raise ValueError(f"sd_notify field {key} must be one line, got {text!r}")
            lines.append(f"{key}={text}")
        data = "\n".join(lines).encode()
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(data, self.address)
        except OSError:
            return False
        return True

    def ready(self, status_text: str | None = None) -> bool:
        if status_text is None:
            return self.notify(READY=1)
        return self.notify(READY=1, STATUS=status_text)

    def watchdog(self) -> bool:
        return self.notify(WATCHDOG=1)

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)

    def stopping(self) -> bool:
        return self.notify(STOPPING=1)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def watchdog_interval_s(environ: dict[str, str] | None = None) -> float | None:
    """The watchdog timeout from `WATCHDOG_USEC` in seconds, or None if no watchdog applies.

    As sd_watchdog_enabled(3): if `WATCHDOG_PID` is set it must be our pid. Send WATCHDOG=1 at
    about half this interval.
    """
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid:
        try:
            if int(pid) != os.getpid():
                return None
        except ValueError:
            return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 1e6 if value > 0 else None


_default: Notifier | None = None


def _notifier() -> Notifier:
    global _default
    if _default is None:
        _default = Notifier()
    return _default


def notify(**fields: object) -> bool:
    return _notifier().notify(**fields)


def ready(status_text: str | None = None) -> bool:
    return _notifier().ready(status_text)


def watchdog() -> bool:
    return _notifier().watchdog()


def status(text: str) -> bool:
    return _notifier().status(text)


def stopping() -> bool:
    return _notifier().stopping()
