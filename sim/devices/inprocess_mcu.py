"""`InProcessMcu`: the daemon's MCU port over the virtual MCU's model, in process, no pty.

Lockstep runs (``smactl reproduce``, ``demo``, ``identify --sim``, the replay fixtures) talk to
the MCU through this adapter: every call encodes real protocol-v1 frames
(``drivers.mcu.frame``), hands them to ``sim.devices.virtual_mcu.McuModel.receive(bytes, now)``
at the run's clock time and decodes the reply frames, so the duty quantisation (0.01 % steps),
the firmware's duty ceiling and its command watchdog are in the loop exactly as on the bench.
There is no transport, so every request is answered at once (``rtt_s`` 0) and the link is OK
from ``connect()`` to ``close()``.

It implements what the daemon uses of a port (``connect()``, ``command(duty) -> McuStatus``,
``state``, ``stats()``, ``close()``) with the link's own ``McuStatus``/``LinkState`` types. An
MCU that disarmed itself (its command watchdog, a reset) answers NOT_ARMED to a non-zero duty:
that is reported as a not-ok status with the MCU's fault, as the serial link does; this adapter
does not re-arm by itself (nor does the link after a watchdog expiry, by default).

``applied_duty(now)`` is what the plant sees: the model's duty after its watchdogs ran to
``now`` (the lockstep runner calls it at every integration boundary).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from drivers.mcu import frame as fr
from drivers.mcu.link import LinkState, LinkStats, McuStatus
from sim.devices.virtual_mcu import McuModel


class InProcessMcu:
    def __init__(self, model: McuModel, now: Callable[[], float],
                 watchdog_timeout_ms: int | None = 200) -> None:
        self.model = model
        self.now = now
        self.watchdog_timeout_ms = watchdog_timeout_ms
        self._parser = fr.FrameParser()
        self._seq = 0
        self._connected = False
        self._last: McuStatus | None = None
        self.ident: fr.Ident | None = None
        self.commands = 0
        self.replies = 0
        self.error_replies = 0

    # -- transport: real frames into the model, reply frames back --------------------------

    def _request(self, data_of_seq: Callable[[int], bytes]) -> fr.Reply | None:
        self._seq = (self._seq + 1) & 0xFF
        seq = self._seq
        now = self.now()
        out = self.model.receive(data_of_seq(seq), now)
        for f in self._parser.feed(out, now):
            if f.seq == seq and f.type >= 0x80:
                self.replies += 1
                return fr.decode_reply(f)
        return None

    def _status(self, reply: fr.Reply | None, *, expected: int | None, what: str) -> McuStatus:
        state = self.state
        if isinstance(reply, fr.Status):
            ok = reply.fault == fr.FaultCode.NONE and (expected is None or reply.duty == expected)
            error = None
            if reply.fault:
                error = fr.code_name(fr.FaultCode, reply.fault)
            elif not ok:
                error = f"MCU applies duty {reply.duty}, commanded {expected}"
            st = McuStatus.from_status(reply, ok=ok, rtt_s=0.0, seq=self._seq, state=state,
                                       error=error)
            self._last = st
            return st
        if isinstance(reply, fr.ErrorReply):
            self.error_replies += 1
            name = fr.code_name(fr.ErrorCode, reply.code)
            base = self._last or McuStatus.unknown(state, name)
            if reply.code == fr.ErrorCode.NOT_ARMED:
                # the MCU disarmed itself: its status says why (as the link's probe learns)
                probe = self._request(fr.encode_get_status)
                if isinstance(probe, fr.Status):
                    base = McuStatus.from_status(probe, ok=False, rtt_s=0.0, seq=self._seq,
                                                 state=state, error=f"MCU error {name}")
                    self._last = base
            return replace(base, ok=False, error=f"MCU error {name}", link_state=state)
        return McuStatus.unknown(state, f"no reply to {what}")

    # -- the port interface ------------------------------------------------------------------

    def connect(self) -> fr.Ident:
        reply = self._request(fr.encode_hello)
        if not isinstance(reply, fr.Ident):
            raise RuntimeError(f"in-process MCU: no IDENT for HELLO (got {reply!r})")
        self.ident = reply
        if self.watchdog_timeout_ms is not None:
            self._request(lambda s: fr.encode_set_timeout(s, int(self.watchdog_timeout_ms or 0)))
        self._connected = True
        self._status(self._request(fr.encode_arm), expected=None, what="ARM")
        return reply

    def command(self, duty: float) -> McuStatus:
        if not 0.0 <= duty <= 1.0:
            raise ValueError(f"duty {duty!r} outside 0..1")
        self.commands += 1
        raw = round(duty * fr.DUTY_FULL)
        expected = min(raw, self.ident.duty_max if self.ident else fr.DUTY_FULL)
        return self._status(self._request(lambda s: fr.encode_set_duty(s, raw)),
                            expected=expected, what="SET_DUTY")

    @property
    def state(self) -> LinkState:
        return LinkState.OK if self._connected else LinkState.CLOSED

    def stats(self) -> LinkStats:
        return LinkStats(
            state=self.state, commands=self.commands, replies=self.replies, misses=0,
            consecutive_misses=0, stale_replies=0, error_replies=self.error_replies,
            crc_errors=self._parser.counters.crc_errors,
            framing_errors=self._parser.counters.framing_errors, reconnects=0, mcu_resets=0,
            rtt_last_s=0.0, rtt_p50_s=0.0, rtt_p99_s=0.0, rtt_max_s=0.0, mcu=self._last)

    def close(self) -> None:
        if self._connected:
            self._request(lambda s: fr.encode_set_duty(s, 0))
            self._request(fr.encode_disarm)
        self._connected = False

    def applied_duty(self, now_s: float) -> float:
        """The duty the MCU applies at ``now_s`` (its watchdogs run first), 0..1."""
        self.model.tick(now_s)
        return self.model.duty / fr.DUTY_FULL
