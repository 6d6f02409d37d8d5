"""What the link reports each call: its state and the MCU's last status.

`LinkState` and `McuFault` are the typed seam to the runtime: the cycle (`CycleState`,
`McuFeedback`) and the safety supervisor (`safety.Inputs`) carry them as enums; the run log
writes their `value` (the strings it always wrote), and replay turns the logged strings back
with `LinkState.parse` / `McuFault.parse` (an unknown string is a ValueError naming it).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from smactl.drivers.mcu import frame as fr


class LinkState(enum.Enum):
    CLOSED = "closed"
    OK = "ok"
    DEGRADED = "degraded"
    LOST = "lost"
    NOT_ARMED = "not_armed"  # handshaken and answering, but the MCU is not armed
    WRONG_BOARD = "wrong_board"  # another board (IDENT board_id) answers: never armed

    @classmethod
    def parse(cls, value: str) -> LinkState:
        """The state of a logged ``/mcu link_state`` string (ValueError naming an unknown one)."""
        try:
            return cls(value)
        except ValueError:
            known = ", ".join(s.value for s in cls)
            raise ValueError(f"unknown MCU link state {value!r} (known: {known})") from None


class McuFault(enum.Enum):
    """The MCU's latched fault (firmware/PROTOCOL.md, `frame.FaultCode`) as the supervisor
    judges it; the value is the name the status and the run log carry."""

    NONE = "NONE"
    COMM_TIMEOUT = "COMM_TIMEOUT"  # its command watchdog expired while armed
    WATCHDOG_RESET = "WATCHDOG_RESET"  # its hardware watchdog reset it
    BROWNOUT = "BROWNOUT"  # it booted after a brown-out
    UNKNOWN = "UNKNOWN"  # a code the protocol does not define (named 'UNKNOWN(n)')

    @classmethod
    def of_code(cls, code: int) -> McuFault:
        """The fault of a STATUS/IDENT fault code (a code the protocol lacks: UNKNOWN)."""
        try:
            return cls(fr.FaultCode(code).name)
        except ValueError:
            return cls.UNKNOWN

    @classmethod
    def parse(cls, name: str) -> McuFault:
        """The fault of a logged ``/mcu fault`` string: a `frame.code_name` of a FaultCode
        ('UNKNOWN(n)' included); ValueError naming any other string."""
        if name.startswith("UNKNOWN(") and name.endswith(")") and name[8:-1].isdigit():
            return cls.UNKNOWN
        try:
            return cls(name)
        except ValueError:
            known = ", ".join(f.value for f in cls if f is not cls.UNKNOWN)
            raise ValueError(f"unknown MCU fault {name!r} (known: {known}, UNKNOWN(n))") from None


@dataclass(frozen=True)
class McuStatus:
    """What the MCU reported (or, when `fresh` is False, the last thing it reported)."""

    ok: bool  # a fresh STATUS: no fault, the commanded duty (after the ceiling) is applied
    duty: float  # applied duty 0..1
    armed: bool
    fault: int
    fault_name: str
    clamped: bool
    uptime_ms: int
    frames_ok: int
    crc_errors: int
    framing_errors: int
    cmd_timeouts: int
    reset_cause: int
    rtt_s: float | None  # round trip of this call's request, None when no reply came
    seq: int | None
    fresh: bool  # the fields come from this call's reply
    error: str | None  # why `ok` is False, in words
    link_state: LinkState
    duty_b: float = 0.0  # v4: channel B's applied duty 0..1 (0 after a one-channel command)

    @property
    def mcu_fault(self) -> McuFault:
        """`fault` as the supervisor's enum."""
        return McuFault.of_code(self.fault)

    @classmethod
    def unknown(cls, state: LinkState, error: str) -> McuStatus:
        return cls(
            ok=False, duty=0.0, armed=False, fault=0, fault_name="NONE", clamped=False,
            uptime_ms=0, frames_ok=0, crc_errors=0, framing_errors=0, cmd_timeouts=0,
            reset_cause=0, rtt_s=None, seq=None, fresh=False, error=error, link_state=state,
        )

    @classmethod
    def from_status(
        cls, st: fr.Status, *, ok: bool, rtt_s: float | None, seq: int, state: LinkState,
        error: str | None = None,
    ) -> McuStatus:
        return cls(
            ok=ok, duty=st.duty / fr.DUTY_FULL, armed=st.armed, fault=st.fault,
            fault_name=fr.code_name(fr.FaultCode, st.fault), clamped=st.clamped,
            uptime_ms=st.uptime_ms, frames_ok=st.frames_ok, crc_errors=st.crc_errors,
            framing_errors=st.framing_errors, cmd_timeouts=st.cmd_timeouts,
            reset_cause=st.reset_cause, rtt_s=rtt_s, seq=seq, fresh=True, error=error,
            link_state=state, duty_b=st.duty_b / fr.DUTY_FULL,
        )
