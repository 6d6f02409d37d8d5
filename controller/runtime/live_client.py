"""A small Foxglove WebSocket client (the ``websockets`` package, protocol
``foxglove.sdk.v1``): connects, reads ``serverInfo`` and the ``advertise``d channels, subscribes
and collects the binary ``messageData`` frames (opcode 1: u32 subscription id, u64 log time
in ns, payload; little-endian) by topic. It runs its own asyncio loop on a thread, so a test
or a benchmark can drive a blocking run meanwhile. Used by ``tests/test_live.py`` and
``python benchmarks/bench_live.py``; it needs ``websockets`` (the ``test`` extra), the server
does not."""

from __future__ import annotations

import asyncio
import contextlib
import json
import struct
import threading
import time
from collections import defaultdict
from typing import Any

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


class FoxgloveClient:
    def __init__(self, url: str, topics: set[str] | None = None, connect_timeout_s: float = 20.0,
                 keep: bool = True) -> None:
        self.url = url
        self.keep = keep  # False: count the messages only (long benchmarks)
        self.counts: defaultdict[str, int] = defaultdict(int)
        self.first_cycle: int | None = None  # of the first /angle message (with keep or not)
        self.want = topics  # None: every advertised topic
        self.connect_timeout_s = connect_timeout_s
        self.server_info: dict[str, Any] = {}
        self.channels: dict[int, dict[str, Any]] = {}  # channel id -> advertised channel
        self.subscribed: dict[int, str] = {}  # subscription id -> topic
        self.messages: defaultdict[str, list[tuple[int, bytes]]] = defaultdict(list)
        self.subprotocol: str | None = None
        self.error: BaseException | None = None
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._main, daemon=True)

    def start(self) -> FoxgloveClient:
        if not self._thread.is_alive() and self._thread.ident is None:
            self._thread.start()
        return self

    def __enter__(self) -> FoxgloveClient:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10.0)

    def wait_subscribed(self, timeout_s: float = 20.0) -> None:
        if not self._ready.wait(timeout_s):
            raise AssertionError(f"no subscription within {timeout_s} s: {self.error!r}")
        if self.error is not None:
            raise AssertionError(f"client failed: {self.error!r}")

    def wait_for(self, pred: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if pred(self):
                    return True
            time.sleep(0.05)
        return False

    def json_of(self, topic: str) -> list[dict[str, Any]]:
        with self._lock:
            return [json.loads(p) for _, p in self.messages.get(topic, [])]

    def count(self, topic: str) -> int:
        return self.counts.get(topic, 0)

    # --- the protocol ----------------------------------------------------------------------

    def _main(self) -> None:
        try:
            asyncio.run(self._session())
        except BaseException as exc:  # reported through wait_subscribed / error
            self.error = exc
            self._ready.set()

    async def _connect(self) -> Any:
        deadline = time.monotonic() + self.connect_timeout_s
        while True:
            try:
                return await websockets.connect(self.url, subprotocols=[SUBPROTOCOL],
                                                max_size=None)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)

    async def _session(self) -> None:
        ws = await self._connect()
        try:
            self.subprotocol = ws.subprotocol
            next_id = 1
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.1)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "serverInfo":
                        self.server_info = msg
                    elif msg.get("op") == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            self.channels[ch["id"]] = ch
                            if self.want is None or ch["topic"] in self.want:
                                subs.append({"id": next_id, "channelId": ch["id"]})
                                self.subscribed[next_id] = ch["topic"]
                                next_id += 1
                        if subs:
                            await ws.send(json.dumps({"op": "subscribe",
                                                      "subscriptions": subs}))
                        self._ready.set()
                    continue
                if frame and frame[0] == MESSAGE_DATA:
                    sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
                    topic = self.subscribed.get(sub_id)
                    if topic is not None:
                        with self._lock:
                            self.counts[topic] += 1
                            if self.first_cycle is None and topic == "/angle":
                                self.first_cycle = int(json.loads(frame[13:])["cycle"])
                            if self.keep:
                                self.messages[topic].append((log_ns, bytes(frame[13:])))
        finally:
            with contextlib.suppress(Exception):
                await ws.close()


def main(argv: list[str]) -> int:
    """``python -m smactl.controller.runtime.live_client URL``: subscribe to every channel until
    SIGINT/SIGTERM, then print the message counts by topic as one JSON line."""
    import signal

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with FoxgloveClient(argv[0], connect_timeout_s=60.0, keep=False) as client:
        client.wait_subscribed(60.0)
        stop.wait()
    print(json.dumps(dict(client.counts)), flush=True)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
