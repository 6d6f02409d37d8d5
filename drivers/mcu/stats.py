"""Statistics of the MCU link: counters, round-trip times, the nearest-rank percentile."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from smactl.drivers.mcu.status import LinkState, McuStatus


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile, q in 0..100."""
    ordered = sorted(values)
    rank = max(1, math.ceil(q / 100.0 * len(ordered)))
    return ordered[rank - 1]


@dataclass
class LinkCounters:
    """The link's running counts (mutable; `LinkStats` is the frozen snapshot)."""

    commands: int = 0
    replies: int = 0
    misses: int = 0
    consecutive_misses: int = 0
    stale_replies: int = 0
    error_replies: int = 0
    reconnects: int = 0
    mcu_resets: int = 0
    retries: int = 0  # tries that got no reply (a new SEQ followed)
    losses: int = 0  # LOST: silence past lost_after_s, or the port failed
    stale_errors: int = 0  # ERROR STALE: a replayed or duplicated frame reached the MCU
    wrong_board: int = 0  # IDENTs of another board refused
    session_losses: int = 0  # ERROR BAD_SESSION: the MCU left our session (reset, another HELLO)
    rtts: deque[float] = field(default_factory=deque)


@dataclass(frozen=True)
class LinkStats:
    state: LinkState
    commands: int
    replies: int
    misses: int
    consecutive_misses: int
    stale_replies: int
    error_replies: int
    crc_errors: int  # host-side parser
    framing_errors: int  # host-side parser
    reconnects: int
    mcu_resets: int
    retries: int
    losses: int
    stale_errors: int
    wrong_board: int
    rtt_last_s: float | None
    rtt_p50_s: float | None
    rtt_p99_s: float | None
    rtt_max_s: float | None
    mcu: McuStatus | None  # the last STATUS (MCU counters, uptime, reset cause)
    session_losses: int = 0


def snapshot(
    c: LinkCounters, state: LinkState, crc_errors: int, framing_errors: int,
    mcu: McuStatus | None,
) -> LinkStats:
    rtts = list(c.rtts)
    return LinkStats(
        state=state, commands=c.commands, replies=c.replies, misses=c.misses,
        consecutive_misses=c.consecutive_misses, stale_replies=c.stale_replies,
        error_replies=c.error_replies, crc_errors=crc_errors, framing_errors=framing_errors,
        reconnects=c.reconnects, mcu_resets=c.mcu_resets, retries=c.retries, losses=c.losses,
        stale_errors=c.stale_errors, wrong_board=c.wrong_board,
        rtt_last_s=rtts[-1] if rtts else None,
        rtt_p50_s=percentile(rtts, 50) if rtts else None,
        rtt_p99_s=percentile(rtts, 99) if rtts else None,
        rtt_max_s=max(rtts) if rtts else None, mcu=mcu, session_losses=c.session_losses,
    )
