"""A client the live view refuses (it offers the older foxglove.websocket.v1 subprotocol): the
daemon's log says which subprotocol is accepted. A real server and a real WebSocket client."""

from __future__ import annotations

import asyncio
import logging
import time

import pytest

websockets = pytest.importorskip("websockets")

from smactl.controller.runtime.live import HANDSHAKE_HINT, SUBPROTOCOL, LivePublisher  # noqa: E402


async def _connect(port: int, subprotocol: str) -> str | None:
    try:
        async with websockets.connect(f"ws://127.0.0.1:{port}",
                                      subprotocols=[subprotocol], open_timeout=10) as ws:
            return ws.subprotocol
    except websockets.exceptions.InvalidStatus as exc:
        return f"HTTP {exc.response.status_code}"


def _refused(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if "handshake failed" in r.getMessage()]


def test_an_old_subprotocol_is_refused_and_the_log_says_why(
        caplog: pytest.LogCaptureFixture) -> None:
    pub = LivePublisher(port=0)
    try:
        with caplog.at_level(logging.INFO, logger="foxglove"):
            assert asyncio.run(_connect(pub.port, "foxglove.websocket.v1")) == "HTTP 400"
            assert asyncio.run(_connect(pub.port, SUBPROTOCOL)) == SUBPROTOCOL
            deadline = time.monotonic() + 5.0  # the SDK logs from its own thread
            while time.monotonic() < deadline and not _refused(caplog):
                time.sleep(0.05)
    finally:
        pub.close()
    refused = _refused(caplog)
    assert len(refused) == 1, caplog.text
    assert HANDSHAKE_HINT in refused[0] and SUBPROTOCOL in refused[0]
