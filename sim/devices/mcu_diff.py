"""Differential testing of the virtual MCU (`McuModel`) against the real firmware code.

One seeded generator makes a script of steps (bytes written at a time), the same script goes
into the model and into the firmware, and the replies of every step are compared byte for byte.
Two firmware sides:

- `run_host_build`: `firmware/build/host/diff_proto`, the firmware's own `proto.c` driven as
  `smactl_fw.c` drives it, with exact times (bulk runs: thousands of steps in seconds; any
  timing, including the 5/6 ms inter-byte boundary, watchdog expiries to the millisecond and a
  full TX ring).
- `run_simavr_script`: the release ELF in simavr, lock-step (`smactl-simavr --script`): each
  byte injected into UART0 at its exact simulated time, flat out, deterministic on any machine
  load. The whole firmware runs (ISRs, rings, the real UART model), so its timing differs from
  the model's by microseconds: the main loop handles a byte some cycles after it arrived and
  batches bytes that arrive meanwhile, simavr's UART pacing, a reply written to UDR0 byte by
  byte. So this run uses `generate(robust=True)`, which keeps every timing decision clear of its
  boundary (gaps >= 15 ms, nothing within 12 ms of a watchdog expiry, at most two requests per
  write so the TX ring never fills), and masks STATUS `uptime_ms` (a reply can fall either side
  of a millisecond tick); the CRCs of both sides are still checked.

Step kinds: valid commands (fresh SEQ; v4's two-channel SET_DUTY2 among them), duplicates
and replayed older SEQs, multi-frame writes, corrupted and truncated frames, reply-typed frames
(echoes), unknown TYPEs and wrong lengths, garbage, false starts with a frame behind them, frames
split across a gap, and gaps long enough for the command watchdog.
"""

from __future__ import annotations

import pathlib
import random
import subprocess
from dataclasses import dataclass, replace

from smactl.drivers.mcu import frame as fr
from smactl.sim.devices.virtual_mcu import NS_PER_MS, McuConfig, McuModel

REPO = pathlib.Path(__file__).resolve().parent.parent.parent
DIFF_DRIVER = REPO / "firmware" / "build" / "host" / "diff_proto"
ROBUST_MIN_GAP_NS = 15 * NS_PER_MS
ROBUST_GUARD_NS = 12 * NS_PER_MS


@dataclass(frozen=True)
class Step:
    t_ns: int  # when the bytes are written (ns since the MCU booted)
    data: bytes
    what: str  # for messages


@dataclass(frozen=True)
class Mismatch:
    index: int
    step: Step
    model: bytes
    firmware: bytes

    def __str__(self) -> str:
        return (f"step {self.index} ({self.step.what}, t={self.step.t_ns / 1e6:.3f} ms, "
                f"{self.step.data.hex()}): model {self.model.hex() or '-'} "
                f"firmware {self.firmware.hex() or '-'}")


# --- generator ----------------------------------------------------------------------------


class _Gen:
    def __init__(self, seed: int, robust: bool, config: McuConfig, hostile: bool = False) -> None:
        self.rng = random.Random(seed)
        self.robust = robust
        self.hostile = hostile
        self.seq = self.rng.randrange(256)
        self.history: list[bytes] = []
        # The MCU as the generator expects it (its session, its watchdog deadline): commands
        # carry its session and a counter above its last, so most are fresh (v3).
        self.shadow = McuModel(config, 0.0)
        self.session = 0
        self.ctr = 0
        self.hellos_ahead = 0  # HELLOs written in this step, not yet seen by the shadow

    def sync(self) -> None:
        """A new write: take the session and counter from the shadow."""
        m = self.shadow
        if m.session != self.session:
            self.session, self.ctr = m.session, m.last_ctr
        self.ctr = max(self.ctr, m.last_ctr)
        self.hellos_ahead = 0

    def fresh(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def auth(self) -> fr.Auth:
        r = self.rng.random()
        if r < 0.03:  # a session that is not the MCU's (forged, or 0)
            return fr.Auth(self.rng.choice([0, self.session ^ 1, self.rng.randrange(1 << 32)]),
                           self.ctr + 1)
        if r < 0.05:  # a counter far ahead: fresh, and every lower one stale from then on
            self.ctr = min(fr.CTR_MAX - 1000, self.ctr + self.rng.randrange(1, 1 << 20))
            return fr.Auth(self.session, self.ctr)
        self.ctr += self.rng.choice([1, 1, 1, 2, 7])
        return fr.Auth(self.session, self.ctr)

    def command(self) -> bytes:
        r = self.rng.random()
        seq = self.fresh()
        if r < 0.35:
            duty = self._duty()
            if self.rng.random() < 0.4:  # v4: the pair's two duties in one frame
                out = fr.encode_set_duty2(seq, duty, self._duty(), self.auth())
            else:
                out = fr.encode_set_duty(seq, duty, self.auth())
        elif r < 0.5:
            out = fr.encode_get_status(seq, self.auth())
        elif r < 0.65:
            out = fr.encode_arm(seq, self.auth())
        elif r < 0.72:
            out = fr.encode_disarm(seq, self.auth())
        elif r < 0.8:
            low = 50 if self.robust else 0
            ms = self.rng.choice([0, 19, 20, 21, 40, 2000, 2001, 200, self.rng.randrange(2100)])
            out = fr.encode_set_timeout(seq, ms if ms >= low or ms < 20 else 200, self.auth())
        elif r < 0.86:
            out = fr.encode_hello(seq)
            self.hellos_ahead += 1  # the session it begins, if it arrives whole
            self.session = fr.session_number(self.shadow.config.board_id, self.shadow.epoch,
                                             self.shadow.hellos + self.hellos_ahead)
            self.ctr = 0
        elif r < 0.92:
            out = fr.encode(seq, self.rng.choice([0x00, 0x08, 0x33, 0x7E, 0x7F]),
                            self.auth().payload() if self.rng.random() < 0.5 else b"")
        else:
            t = self.rng.choice([1, 2, 3, 4, 5, 6, 7])
            out = fr.encode(seq, t, bytes(self.rng.choice([0, 1, 3, 7, 9, 11, 12, 13, 32])))
        self.history.append(out)
        return out

    def _duty(self) -> int:
        return self.rng.choice(
            [0, 1, 4, 5, 100, 2500, 3000, 5000, 6005, 9999, 10000, 10001, 65535]
            + [self.rng.randrange(10001) for _ in range(4)]
        )

    def reply_frame(self) -> bytes:
        seq = self.rng.randrange(256)
        kind = self.rng.randrange(4)
        if kind == 0:
            st = fr.Status(1, 0, 5000, self.rng.randrange(1 << 32), 3, 0, 0, 0, 1)
            return fr.encode_reply(seq, st)
        if kind == 1:
            return fr.encode_reply(seq, fr.Ident(2, 0, 2, 1, 200, 10000, 1, 77))
        if kind == 2:
            return fr.encode_reply(seq, fr.ErrorReply(1, 0x33))
        return fr.encode(seq, 0x80 + self.rng.randrange(0x80), bytes(self.rng.randrange(4)))

    def corrupt(self, frame: bytes) -> bytes:
        b = bytearray(frame)
        k = self.rng.randrange(4)
        if k == 0:
            pos = self.rng.randrange(1, len(b))
            b[pos] ^= 1 << self.rng.randrange(8)
        elif k == 1:
            return bytes(b[: self.rng.randrange(1, len(b))])
        elif k == 2:
            b[1] = self.rng.choice([33, 0x7E, 255, self.rng.randrange(33)])
        else:
            b.insert(self.rng.randrange(1, len(b)), self.rng.randrange(256))
        return bytes(b)

    def item(self) -> tuple[bytes, str]:
        r = self.rng.random()
        if r < 0.5:
            return self.command(), "cmd"
        if r < 0.58 and self.history:
            return self.history[-1], "duplicate"
        if r < 0.61 and len(self.history) > 2:
            return self.rng.choice(self.history[-40:-1]), "replayed"
        if r < 0.64 and len(self.history) > 2:  # any distance, older sessions included
            return self.rng.choice(self.history[:-1]), "replayed-far"
        if r < 0.72:
            return self.reply_frame(), "reply-typed"
        if r < 0.84:
            return self.corrupt(self.command()), "corrupt"
        if r < 0.90:
            n = self.rng.randrange(1, 24)
            garbage = bytes(self.rng.choice([0x7E, self.rng.randrange(256)]) for _ in range(n))
            return garbage, "garbage"
        # a false start claiming a long LEN with a whole frame behind it
        return bytes((0x7E, self.rng.randrange(8, 33))) + self.command(), "false-start"

    def gap_ns(self) -> int:
        if self.robust:
            r = self.rng.random()
            if r < 0.8:
                return self.rng.randrange(ROBUST_MIN_GAP_NS, 40 * NS_PER_MS)
            if r < 0.95:
                return self.rng.randrange(40 * NS_PER_MS, 150 * NS_PER_MS)
            return self.rng.randrange(200 * NS_PER_MS, 450 * NS_PER_MS)
        r = self.rng.random()
        if r < 0.3:
            return self.rng.randrange(50_000, 2 * NS_PER_MS)
        if r < 0.5:  # around the inter-byte timeout's boundary
            return self.rng.choice([4, 5, 6, 7]) * NS_PER_MS + self.rng.randrange(-200_000, 200_000)
        if r < 0.9:
            return self.rng.randrange(2 * NS_PER_MS, 60 * NS_PER_MS)
        return self.rng.randrange(60 * NS_PER_MS, 450 * NS_PER_MS)

    def clear_of_deadlines(self, t_ns: int) -> int:
        """Robust mode: move `t_ns` out of the window around the shadow's watchdog expiry."""
        m = self.shadow
        if not m.armed:
            return t_ns
        expiry = m.boot_ns + (m.last_rx_ms + m.timeout_ms + 1) * NS_PER_MS
        if abs(t_ns - expiry) < ROBUST_GUARD_NS:
            return expiry + ROBUST_GUARD_NS
        return t_ns


# simavr 1.6's UART model takes a little longer per byte than the wire (measured at 250000
# baud: the last byte of an n-byte write is stamped about 15 us + n x 3.4..4.2 us after the
# model's arrival time, firmware/README.md), so a long write drifts behind the model's clock.
SIMAVR_UART_LAG_PER_BYTE_NS = 4_500


def _edge_clear(t_ns: int, n_bytes: int, byte_ns: int, guard_ns: int = 30_000,
                lag_per_byte_ns: int = SIMAVR_UART_LAG_PER_BYTE_NS) -> int:
    """`t_ns` moved later (by < 1 ms) so that the first and the last byte of a write starting
    there arrive at least `guard_ns` from a tick of the 1 ms clock (simavr: an ISR stamps a byte
    some cycles after it arrived; a byte that close to a tick could be stamped either side), in
    the model's timing and in simavr's, which lags by up to `lag_per_byte_ns` a byte."""
    for shift in range(0, NS_PER_MS, 10_000):
        ok = True
        for k in (1, n_bytes):
            at = t_ns + shift + k * byte_ns
            lo, hi = at - guard_ns, at + k * lag_per_byte_ns + guard_ns
            if lo // NS_PER_MS != hi // NS_PER_MS:
                ok = False
        if ok:
            return t_ns + shift
    return t_ns


def generate(
    seed: int, n_steps: int, robust: bool = False, config: McuConfig | None = None,
    start_ns: int = 100 * NS_PER_MS, hostile: bool = False,
) -> list[Step]:
    """`n_steps` steps from a seeded generator (see the module docstring). `hostile`: bursty,
    fragmented timing: writes of up to 24 frames (2 with `robust`), cut into up to 5 pieces
    with random gaps of 0-10 ms, the next write 0-10 ms after (sometimes much later)."""
    config = config or McuConfig()
    g = _Gen(seed, robust, config, hostile)
    steps: list[Step] = []
    t = start_ns
    split_rest: bytes | None = None
    while len(steps) < n_steps:
        if split_rest is not None:
            data, what, split_rest = split_rest, "split-rest", None
        else:
            g.sync()
            n_items = 1
            r = g.rng.random()
            if r < 0.15:
                n_items = 2 if robust else g.rng.randrange(2, 9)  # multi-frame write
            elif hostile and r < 0.25 and not robust:
                n_items = g.rng.randrange(9, 25)  # a burst
            parts = [g.item() for _ in range(n_items)]
            if robust:  # at most two requests that get a reply: the TX ring never fills
                parts = parts[:2]
            data = b"".join(p for p, _ in parts)
            what = "+".join(w for _, w in parts)
            if not robust and not hostile and g.rng.random() < 0.06 and len(data) > 3:
                cut = g.rng.randrange(1, len(data))
                data, split_rest, what = data[:cut], data[cut:], what + " (split)"
        pieces = [data]
        if hostile and len(data) > 1 and g.rng.random() < 0.5:
            cuts = sorted(g.rng.sample(range(1, len(data)), min(len(data) - 1,
                                                                g.rng.randrange(1, 5))))
            pieces = [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True)]
        for k, piece in enumerate(pieces):
            if len(steps) >= n_steps:
                break
            if robust:
                t = g.clear_of_deadlines(t)
            if robust and hostile:
                t = _edge_clear(t, len(piece), config.byte_ns)
            label = what if len(pieces) == 1 else f"{what} [piece {k + 1}/{len(pieces)}]"
            steps.append(Step(t, piece, label))
            g.shadow.receive_ns(piece, t)
            wire_ns = (len(piece) + 1) * config.byte_ns
            if hostile and k + 1 < len(pieces):
                gap = g.rng.randrange(0, 10 * NS_PER_MS)  # a gap inside a frame: 0-10 ms
            elif hostile and g.rng.random() < 0.85:
                gap = g.rng.randrange(0, 10 * NS_PER_MS)
            else:
                gap = g.gap_ns()
            # the next write starts after this one is on the wire (steps never overlap; robust:
            # nor in simavr, whose UART lags the wire a little)
            if robust and hostile:
                wire_ns += len(piece) * SIMAVR_UART_LAG_PER_BYTE_NS
            t += max(gap, wire_ns) if not hostile else wire_ns + gap
            if robust:
                g.shadow.advance_ns(t - 1)
    return steps


# --- runners ------------------------------------------------------------------------------


def _ends(steps: list[Step], tail_ns: int) -> list[int]:
    return [s.t_ns - 1 for s in steps[1:]] + [steps[-1].t_ns + tail_ns]


def run_model(steps: list[Step], config: McuConfig | None = None,
              tail_ns: int = 50 * NS_PER_MS) -> list[bytes]:
    """The replies of each step from the Python model (booted at time 0)."""
    model = McuModel(config or McuConfig(), 0.0)
    out = []
    for step, end in zip(steps, _ends(steps, tail_ns), strict=True):
        got = model.receive_ns(step.data, step.t_ns) + model.advance_ns(end)
        out.append(got)
    return out


def run_model_accepting(steps: list[Step], config: McuConfig | None = None,
                        tail_ns: int = 50 * NS_PER_MS) -> tuple[list[bytes], list[fr.Frame]]:
    """`run_model`, and every command the model accepted (passed the session and counter
    checks), in order: a frame accepted twice would be a replay applied."""
    model = McuModel(config or McuConfig(), 0.0)
    model.accepted = []
    out = []
    for step, end in zip(steps, _ends(steps, tail_ns), strict=True):
        out.append(model.receive_ns(step.data, step.t_ns) + model.advance_ns(end))
    return out, model.accepted


def run_host_build(steps: list[Step], config: McuConfig | None = None,
                   driver: pathlib.Path = DIFF_DRIVER,
                   tail_ns: int = 50 * NS_PER_MS) -> list[bytes]:
    """The replies of each step from proto.c in `diff_proto` (make -C firmware diff-driver)."""
    config = config or McuConfig()
    lines = [
        f"{s.t_ns} {s.data.hex() or '-'} {end}\n"
        for s, end in zip(steps, _ends(steps, tail_ns), strict=True)
    ]
    proc = subprocess.run(
        [str(driver), str(config.byte_ns), str(config.board_id)], input="".join(lines),
        capture_output=True, text=True, timeout=120, check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{driver} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    got = proc.stdout.splitlines()
    if len(got) != len(steps):
        raise RuntimeError(f"{driver}: {len(got)} reply lines for {len(steps)} steps")
    return [b"" if line == "-" else bytes.fromhex(line) for line in got]


def run_simavr_script(
    steps: list[Step], elf: pathlib.Path, harness: pathlib.Path, board_id: int,
    tail_ns: int = 50 * NS_PER_MS, timeout_s: float = 600.0,
) -> list[bytes]:
    """The replies of each step from the real firmware ELF in simavr, lock-step
    (`smactl-simavr --script`): every byte injected at its exact simulated time, so any timing
    is compared, on any machine load. Times count from the firmware's Timer0 start."""
    lines = [
        f"{s.t_ns} {s.data.hex() or '-'} {end}\n"
        for s, end in zip(steps, _ends(steps, tail_ns), strict=True)
    ]
    proc = subprocess.run(
        [str(harness), "--script", "--board-id", f"{board_id:#x}", str(elf)],
        input="".join(lines), capture_output=True, text=True, timeout=timeout_s, check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{harness} --script failed ({proc.returncode}): {proc.stderr[-2000:]}")
    got = proc.stdout.splitlines()
    if len(got) != len(steps):
        raise RuntimeError(f"{harness} --script: {len(got)} reply lines for {len(steps)} steps")
    return [b"" if line == "-" else bytes.fromhex(line) for line in got]


@dataclass(frozen=True)
class SimavrTrace:
    """What `SMACTL_SIMAVR_TRACE=1` reports of a lock-step run (times in ns from Timer0's start):
    every change of the applied duty, every reset, and the CPU's awake cycles per step."""

    replies: list[bytes]
    duty: list[tuple[int, int]]  # (t_ns, duty 0..10000)
    resets: list[int]  # t_ns
    awake_cycles: list[int]  # per step: cycles the CPU was not asleep
    cycles: list[int]  # per step: cycles simulated
    duty_b: list[tuple[int, int]] | None = None  # channel B (v4, OC1B): (t_ns, duty 0..10000)


def run_simavr_trace(
    steps: list[Step], elf: pathlib.Path, harness: pathlib.Path, board_id: int,
    tail_ns: int = 50 * NS_PER_MS, timeout_s: float = 600.0, mcusr: int | None = None,
) -> SimavrTrace:
    """`run_simavr_script` with the harness's trace: the duty on the pin, resets, CPU load.
    `mcusr`: MCUSR at power-up (e.g. 0x04, a boot after a brown-out)."""
    import os

    lines = [
        f"{s.t_ns} {s.data.hex() or '-'} {end}\n"
        for s, end in zip(steps, _ends(steps, tail_ns), strict=True)
    ]
    env = dict(os.environ, SMACTL_SIMAVR_TRACE="1")
    if mcusr is not None:
        env["SMACTL_SIMAVR_MCUSR"] = str(mcusr)
    proc = subprocess.run(
        [str(harness), "--script", "--board-id", f"{board_id:#x}", str(elf)],
        input="".join(lines), capture_output=True, text=True, errors="replace",
        timeout=timeout_s, check=False, env=env,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{harness} --script failed ({proc.returncode}): {proc.stderr[-2000:]}")
    duty: list[tuple[int, int]] = []
    duty_b: list[tuple[int, int]] = []
    resets: list[int] = []
    awake: list[int] = []
    cycles: list[int] = []
    for line in proc.stderr.splitlines():
        if not line.startswith("trace "):
            continue
        fields = dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)
        if "step" in fields:
            awake.append(int(fields["awake_cycles"]))
            cycles.append(int(fields["cycles"]))
        elif line.endswith(" reset"):
            resets.append(int(fields["t_ns"]))
        elif "duty" in fields:
            duty.append((int(fields["t_ns"]), int(fields["duty"])))
        elif "duty_b" in fields:
            duty_b.append((int(fields["t_ns"]), int(fields["duty_b"])))
    got = proc.stdout.splitlines()
    replies = [b"" if line == "-" else bytes.fromhex(line) for line in got]
    return SimavrTrace(replies, duty, resets, awake, cycles, duty_b)


# --- comparison ---------------------------------------------------------------------------


def mask_uptime(data: bytes) -> bytes:
    """`data` with every STATUS `uptime_ms` zeroed (CRC recomputed). Raises ValueError when the
    bytes are not a clean sequence of CRC-valid replies."""
    parser = fr.FrameParser()
    frames = parser.feed(data, 0.0)
    if b"".join(f.encode() for f in frames) != data:
        raise ValueError(f"not a clean sequence of valid frames: {data.hex()}")
    out = bytearray()
    for f in frames:
        if f.type == fr.MsgType.STATUS:
            st = fr.decode_reply(f)
            assert isinstance(st, fr.Status)
            f = fr.Frame(f.seq, f.type, replace(st, uptime_ms=0).payload())
        out += f.encode()
    return bytes(out)


def compare_streams(model: list[bytes], firmware: list[bytes]) -> str | None:
    """The whole reply streams (STATUS uptime masked) compared frame by frame; None when they
    are identical, else where they part. For runs whose replies may fall in the next step on
    the real firmware (writes closer together than a reply takes on the wire)."""
    a, b = mask_uptime(b"".join(model)), mask_uptime(b"".join(firmware))
    if a == b:
        return None
    fa, fb = fr.FrameParser().feed(a, 0.0), fr.FrameParser().feed(b, 0.0)
    for i, (x, y) in enumerate(zip(fa, fb, strict=False)):
        if x != y:
            return f"reply {i}: model {x} firmware {y}"
    return f"model {len(fa)} replies, firmware {len(fb)}"


def compare(
    steps: list[Step], model: list[bytes], firmware: list[bytes], mask: bool = False
) -> list[Mismatch]:
    """Steps whose replies differ (byte for byte; with `mask`, STATUS uptime ignored)."""
    bad = []
    for i, (step, a, b) in enumerate(zip(steps, model, firmware, strict=True)):
        if mask:
            try:
                a_cmp, b_cmp = mask_uptime(a), mask_uptime(b)
            except ValueError:
                a_cmp, b_cmp = a, b + b"!"  # not clean: a mismatch
        else:
            a_cmp, b_cmp = a, b
        if a_cmp != b_cmp:
            bad.append(Mismatch(i, step, a, b))
    return bad


# --- floods (the loop must not starve) ------------------------------------------------------

UART_BYTE_NS = 40_000  # 10 bits at 250000 baud


@dataclass(frozen=True)
class FloodResult:
    off_after_ms: float  # from the end of the last accepted command to the output off (inf: never)
    resets: int  # hardware-watchdog (or any) resets while the flood lasted
    trace: SimavrTrace


def flood_session(board_id: int) -> list[bytes]:
    """HELLO, ARM, SET_TIMEOUT 20, SET_DUTY 5000: the output on, the watchdog at its shortest
    (the session is the first of epoch 0: the harness boots with the epoch erased)."""
    s = fr.HostSession(fr.session_number(board_id, 0, 1))
    return [fr.encode_hello(1), s.arm(2), s.set_timeout(3, 20), s.set_duty(4, 5000)]


def run_flood(
    elf: pathlib.Path, harness: pathlib.Path, board_id: int, commands: list[bytes],
    pattern: bytes, seconds: float = 1.0,
) -> FloodResult:
    """`commands` (5 ms apart, the last one turning the output on), then `pattern` back to back
    at line rate for `seconds`: when the output went off after the last command, how many resets
    the flood caused."""
    t = 100 * NS_PER_MS
    steps = []
    for data in commands:
        steps.append(Step(t, data, "cmd"))
        t += 5 * NS_PER_MS
    last_end_ns = steps[-1].t_ns + len(steps[-1].data) * UART_BYTE_NS
    flood_start = t
    chunk = pattern * max(1, 2000 // len(pattern))
    while t - flood_start < seconds * 1e9:
        steps.append(Step(t, chunk, "flood"))
        t += len(chunk) * UART_BYTE_NS
    tr = run_simavr_trace(steps, elf, harness, board_id, tail_ns=len(chunk) * UART_BYTE_NS)
    on = [tn for tn, d in tr.duty if d > 0]
    off = [tn for tn, d in tr.duty if d == 0 and on and tn > on[0]]
    off_ms = (off[0] - last_end_ns) / 1e6 if off else float("inf")
    return FloodResult(off_ms, sum(1 for r in tr.resets if r >= flood_start), tr)


def per_byte_cycles(
    elf: pathlib.Path, harness: pathlib.Path, board_id: int, pattern: bytes,
    burst_len: int = 48, bursts: int = 20,
) -> float:
    """CPU cycles the firmware spends per received byte of `pattern` (ISRs included): bursts that
    fit the RX ring, one every 20 ms, against idle steps of the same length (Timer0 only)."""
    burst = (pattern * (burst_len // len(pattern) + 1))[:burst_len]
    steps = []
    t = 100 * NS_PER_MS
    for _ in range(bursts):
        steps.append(Step(t, b"", "idle"))
        t += 20 * NS_PER_MS
        steps.append(Step(t, burst, "burst"))
        t += 20 * NS_PER_MS
    tr = run_simavr_trace(steps, elf, harness, board_id, tail_ns=20 * NS_PER_MS - 1)
    idle = [a for st, a in zip(steps, tr.awake_cycles, strict=True) if st.what == "idle"]
    busy = [a for st, a in zip(steps, tr.awake_cycles, strict=True) if st.what == "burst"]
    return (sum(busy) - sum(idle)) / (len(busy) * len(burst))
