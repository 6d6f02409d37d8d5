"""sd_notify over real AF_UNIX datagram sockets (filesystem path and abstract namespace)."""

from __future__ import annotations

import os
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from smactl.controller.runtime import sdnotify
from smactl.controller.runtime.sdnotify import Notifier, watchdog_interval_s


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    p = tmp_path / "notify.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(p))
    s.settimeout(2.0)
    yield str(p), s
    s.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"smactl-test-{uuid.uuid4().hex}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(b"\0" + name.encode())
    s.settimeout(2.0)
    yield "@" + name, s
    s.close()


@pytest.mark.parametrize("which", ["path_socket", "abstract_socket"])
def test_messages_arrive(which: str, request: pytest.FixtureRequest) -> None:
    env, server = request.getfixturevalue(which)
    n = Notifier(env)
    assert n.enabled
    assert n.ready("link up, tracker up")
    assert server.recv(4096) == b"READY=1\nSTATUS=link up, tracker up"
    assert n.watchdog()
    assert server.recv(4096) == b"WATCHDOG=1"
    assert n.status("cycles=10 overruns=0")
    assert server.recv(4096) == b"STATUS=cycles=10 overruns=0"
    assert n.stopping()
    assert server.recv(4096) == b"STOPPING=1"
    n.close()


def test_module_functions_use_environment(
    path_socket: tuple[str, socket.socket], monkeypatch: pytest.MonkeyPatch
) -> None:
    env, server = path_socket
    monkeypatch.setenv("NOTIFY_SOCKET", env)
    monkeypatch.setattr(sdnotify, "_default", None)
    assert sdnotify.notify(READY=1, MAINPID=os.getpid())
    assert server.recv(4096) == f"READY=1\nMAINPID={os.getpid()}".encode()
    monkeypatch.setattr(sdnotify, "_default", None)


def test_noop_without_systemd(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    n = Notifier()
    assert not n.enabled
    assert not n.ready()
    assert not n.watchdog()


def test_send_error_returns_false(tmp_path: Path) -> None:
    n = Notifier(str(tmp_path / "nobody-listens.sock"))
    assert n.enabled
    assert n.watchdog() is False  # ENOENT is swallowed: the loop must not die for systemd


def test_multiline_value_rejected(path_socket: tuple[str, socket.socket]) -> None:
    with pytest.raises(ValueError, match="STATUS"):
        Notifier(path_socket[0]).status("a\nb")


def test_watchdog_interval() -> None:
    me = str(os.getpid())
    assert watchdog_interval_s({}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000"}) == 2.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": me}) == 2.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "junk"}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "0"}) is None
