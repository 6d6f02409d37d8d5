"""A minimal OpenIGTLink server transport for the simulated tracker: one client at a time.

Replaces `pyigtl.OpenIGTLinkServer` in the simulator, which printed a traceback from its
thread every time the daemon disconnected, installed its own SIGTERM/SIGINT handlers, and
could only be built in the main thread. Messages are still pyigtl's (`message.pack()`); only
the socket handling is here.

Behaviour: listens on loopback (SO_REUSEADDR, so a restarted simulator gets its port back); a
new client replaces the current one (a restarted daemon is served at once); bytes the client
sends are read and dropped (so its end-of-file is noticed even when nothing is being sent);
a send that fails or blocks past `send_timeout_s` drops the client. Every connect and
disconnect is one line through `on_event` (default: the module's logger at INFO), never a
traceback.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import select
import socket
import threading
from collections.abc import Callable
from typing import Protocol

log = logging.getLogger(__name__)


class Packable(Protocol):
    def pack(self) -> bytes: ...


class IgtlServerTransport:
    def __init__(self, port: int, host: str = "127.0.0.1", *, send_timeout_s: float = 0.5,
                 on_event: Callable[[str], None] | None = None) -> None:
        self.host = host
        self.port = int(port)
        self.send_timeout_s = send_timeout_s
        self.on_event = on_event or log.info
        self._lock = threading.Lock()
        self._conn: socket.socket | None = None
        self._peer = ""
        self._stop = threading.Event()
        self._listen: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self.clients = 0
        self.sent_bytes = 0

    def start(self) -> IgtlServerTransport:
        if self._thread is not None:
            return self
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.port))
            s.listen(2)
        except OSError as exc:
            s.close()
            if exc.errno == errno.EADDRINUSE:
                raise OSError(exc.errno, f"tracker address {self.host}:{self.port} is already in "
                              "use: another `smactl sim` (or a PLUS Server) is probably running "
                              "there; stop it or change tracker.port") from None
            raise
        self._listen = s
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="igtl-server", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._drop("server stopped", quiet=True)
        if self._listen is not None:
            self._listen.close()
            self._listen = None

    def is_connected(self) -> bool:
        return self._conn is not None

    def send_message(self, message: Packable) -> bool:
        """Send one message to the client, if any; False if there is none or it went away."""
        return self.send_messages([message])

    def send_messages(self, messages: list[Packable]) -> bool:
        """Send messages in one write (one TCP segment for a tracker frame: with TCP_NODELAY
        set, a write per message would wake the client once per message)."""
        if not messages:
            return False
        with self._lock:
            conn = self._conn
            if conn is None:
                return False
            data = b"".join(m.pack() for m in messages)
            try:
                conn.sendall(data)
            except OSError as exc:  # includes the send timeout
                self._drop_locked(f"{type(exc).__name__}: {exc}", conn=conn)
                return False
            self.sent_bytes += len(data)
            return True

    # --- internals -------------------------------------------------------------------------

    def _drop(self, reason: str, quiet: bool = False, conn: socket.socket | None = None) -> None:
        with self._lock:
            self._drop_locked(reason, quiet, conn)

    def _drop_locked(self, reason: str, quiet: bool = False,
                     conn: socket.socket | None = None) -> None:
        """Close the current client (or only `conn`, if it still is the current one)."""
        if conn is not None and conn is not self._conn:
            with contextlib.suppress(OSError):
                conn.close()
            return
        conn, self._conn = self._conn, None
        if conn is None:
            return
        with contextlib.suppress(OSError):
            conn.close()
        if not quiet:
            self.on_event(f"tracker client {self._peer} disconnected ({reason})")

    def _serve(self) -> None:
        listen = self._listen
        assert listen is not None
        while not self._stop.is_set():
            conn = self._conn
            watch = [listen] if conn is None else [listen, conn]
            try:
                ready, _, _ = select.select(watch, [], [], 0.1)
            except (OSError, ValueError):  # the client socket was closed under us: loop
                continue
            if listen in ready:
                try:
                    new, addr = listen.accept()
                except OSError:
                    continue
                new.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                new.settimeout(self.send_timeout_s)
                with self._lock:
                    if self._conn is not None:
                        self._drop_locked("replaced by a new client")
                    self._conn = new
                    self._peer = f"{addr[0]}:{addr[1]}"
                    self.clients += 1
                self.on_event(f"tracker client {self._peer} connected")
            if conn is not None and conn in ready and conn is self._conn:
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                except OSError as exc:
                    self._drop(f"{type(exc).__name__}: {exc}", conn=conn)
                    continue
                if not data:
                    self._drop("closed by the client", conn=conn)
