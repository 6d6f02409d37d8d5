"""Issue 15: no replay is ever applied, and no board but ours is ever armed (protocol v3).

Replays: a frame replayed 1, 129, 255 or 1000 commands after it was sent, any frame of an
earlier session after a HELLO, any frame from before a reboot. Protocol v2's 8-bit SEQ window
took a replay at distance 129, 255 or 1000 as fresh (the distance mod 256 fell in 1..127), and
a HELLO reopened the window for every old frame; v3's session and 32-bit counter refuse them
all. The same scripts run on the Python model, on proto.c (the host build the differential test
uses) and, lock-step, on the real ELF in simavr: their replies must be identical.

Swaps: a board swapped behind an open port (no reopen, its COMM_TIMEOUT latched, its uptime
not lower than the last one seen) was armed by v2's PROBE path (an unexpected NOT_ARMED, a
STATUS, back to RUN, ARM). Every way back to RUN now goes through HELLO and the IDENT's board
check; a board that reset on the same path is re-identified the same way before it is armed.
"""

from __future__ import annotations

import shutil
import subprocess
from collections import Counter
from collections.abc import Callable

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.machine import LinkMachine, McuLinkConfig
from smactl.drivers.mcu.status import LinkState
from smactl.sim.devices import mcu_diff
from smactl.sim.devices.mcu_diff import NS_PER_MS, Step
from smactl.sim.devices.virtual_mcu import McuConfig, McuModel
from tests.link_harness import Wire, applied, command, connect

BOARD = 0x5EED0A15
OTHER = 0x0BAD0B0D
DISTANCES = (1, 129, 255, 1000)
PERIOD_S = 0.020
# between writes: a v4 STATUS reply (29 bytes, 1.2 ms at 250000 baud) after a 14-byte command
# ends within it, and the 200 ms command watchdog stays fed
GAP_NS = 4 * NS_PER_MS


@pytest.fixture(scope="module")
def diff_driver(repo_root) -> None:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed (apt-get install gcc)")
    out = subprocess.run(["make", "-s", "-C", str(repo_root / "firmware"), "diff-driver"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stdout + out.stderr


# --- replays: scripts run on the model, proto.c and the ELF -------------------------------


def _replay_script() -> tuple[list[Step], dict[int, int], list[int]]:
    """HELLO, ARM, then SET_DUTY commands (a duty of their own each, so an applied replay would
    show), each followed by a GET_STATUS; at distances 1, 129, 255 and 1000 commands after a
    marked SET_DUTY that frame is written again, then a GET_STATUS. Then HELLO and every frame
    of the first session replayed. Returns the steps, {step index of a replay: the duty in
    force then}, and the step indexes of the replays after the HELLO."""
    s = fr.HostSession(fr.session_number(BOARD, 0, 1))  # the first session of a first boot
    t = 100 * NS_PER_MS
    steps: list[Step] = []
    old: list[bytes] = []  # every command frame of the first session

    def put(data: bytes, what: str) -> int:
        nonlocal t
        steps.append(Step(t, data, what))
        t += GAP_NS
        return len(steps) - 1

    seq = 0

    def nxt() -> int:
        nonlocal seq
        seq = (seq + 1) & 0xFF
        return seq

    put(fr.encode_hello(nxt()), "hello")
    old.append(s.arm(nxt()))
    put(old[-1], "arm")
    due: dict[int, list[bytes]] = {}  # command number -> replays to write after it
    replays: dict[int, int] = {}
    duty_now = 0
    n_commands = 1010 + max(DISTANCES)
    for k in range(1, n_commands + 1):
        duty = 1000 + (k * 37) % 8000  # never the same twice in a row
        frame = s.set_duty(nxt(), duty)
        old.append(frame)
        put(frame, f"duty {k}")
        duty_now = duty
        if k in (10, 500):  # marked frames: replayed at every distance from these
            for dist in DISTANCES:
                due.setdefault(k + dist, []).append(frame)
        for again in due.pop(k, []):
            replays[put(again, f"replay after command {k}")] = duty_now
        old.append(s.get_status(nxt()))
        put(old[-1], "status")
    put(fr.encode_hello(nxt()), "hello again")
    s2 = fr.HostSession(fr.session_number(BOARD, 0, 2))
    after_hello = [put(f, "old session replayed") for f in old]
    put(s2.get_status(nxt()), "status in the new session")
    return steps, replays, after_hello


def _check_replays(steps: list[Step], out: list[bytes], replays: dict[int, int],
                   after_hello: list[int]) -> Counter[str]:
    """Every replay refused (STALE inside the session, BAD_SESSION after the HELLO) and the
    duty in force unchanged by it. Returns a census of what the replays drew."""
    census: Counter[str] = Counter()
    for i, duty in replays.items():
        (err,) = [fr.decode_reply(f) for f in fr.FrameParser().feed(out[i], 0.0)]
        assert err == fr.ErrorReply(fr.ErrorCode.STALE, fr.MsgType.SET_DUTY), (i, steps[i], err)
        census["STALE"] += 1
        (st,) = [fr.decode_reply(f) for f in fr.FrameParser().feed(out[i + 1], 0.0)]
        assert isinstance(st, fr.Status) and st.armed
        assert st.duty == fr.applied_duty(duty), (steps[i].what, st)  # the replay changed nothing
    for i in after_hello:
        (err,) = [fr.decode_reply(f) for f in fr.FrameParser().feed(out[i], 0.0)]
        assert isinstance(err, fr.ErrorReply) and err.code == fr.ErrorCode.BAD_SESSION, (i, err)
        census["BAD_SESSION"] += 1
    (last,) = [fr.decode_reply(f) for f in fr.FrameParser().feed(out[-1], 0.0)]
    assert isinstance(last, fr.Status) and not last.armed and last.duty == 0
    return census


def test_replays_at_any_distance_and_after_hello_are_refused_by_the_model() -> None:
    steps, replays, after_hello = _replay_script()
    config = McuConfig(board_id=BOARD)
    out, accepted = mcu_diff.run_model_accepting(steps, config)
    census = _check_replays(steps, out, replays, after_hello)
    assert census["STALE"] == 2 * len(DISTANCES) and census["BAD_SESSION"] > 4000, census
    auths = Counter(fr.split_auth(f)[0] for f in accepted)
    assert max(auths.values()) == 1  # no command accepted twice: 0 replays applied


def test_replays_are_refused_by_proto_c_as_by_the_model(diff_driver: None) -> None:
    steps, replays, after_hello = _replay_script()
    config = McuConfig(board_id=BOARD)
    firmware = mcu_diff.run_host_build(steps, config)
    _check_replays(steps, firmware, replays, after_hello)
    assert mcu_diff.compare(steps, mcu_diff.run_model(steps, config), firmware) == []


@pytest.mark.simavr
def test_replays_are_refused_by_the_firmware_elf(simavr_build: dict) -> None:
    steps, replays, after_hello = _replay_script()
    firmware = mcu_diff.run_simavr_script(steps, simavr_build["elf"], simavr_build["harness"],
                                          BOARD)
    _check_replays(steps, firmware, replays, after_hello)
    model = mcu_diff.run_model(steps, McuConfig(board_id=BOARD))
    assert mcu_diff.compare_streams(model, firmware) is None


def test_frames_from_before_a_reboot_are_refused_after_it() -> None:
    """The boot epoch (EEPROM) goes up at every boot: the sessions of the next boot are new
    numbers, so even the first HELLO after a reboot (its hello count starts again at 1) does
    not make a frame of the last boot fresh, however it is replayed."""
    model = McuModel(McuConfig(board_id=BOARD), 0.0)

    def ask(data: bytes, t: float) -> fr.Reply:
        (f,) = fr.FrameParser().feed(model.receive(data, t), t)
        return fr.decode_reply(f)

    ident = ask(fr.encode_hello(1), 0.0)
    assert isinstance(ident, fr.Ident)
    s = fr.HostSession.from_ident(ident)
    frames = [s.arm(2), s.set_duty(3, 7000), s.set_timeout(4, 2000), s.get_status(5)]
    for i, f in enumerate(frames):
        assert isinstance(ask(f, 0.001 * (i + 1)), fr.Status)
    assert model.armed and model.duty == fr.applied_duty(7000)
    for n, cause in enumerate((fr.ResetCause.EXTRF, fr.ResetCause.WDRF, fr.ResetCause.PORF)):
        t = 1.0 + n
        model.boot(t, cause)
        for f in frames:  # before the first HELLO: no session at all
            assert ask(f, t + 0.01) == fr.ErrorReply(fr.ErrorCode.BAD_SESSION, f[3])
        new = ask(fr.encode_hello(9), t + 0.02)
        assert isinstance(new, fr.Ident) and new.session != s.session
        assert new.session == fr.session_number(BOARD, n + 1, 1)  # epoch n + 1, hello 1
        for f in frames:
            assert ask(f, t + 0.03) == fr.ErrorReply(fr.ErrorCode.BAD_SESSION, f[3])
        assert not model.armed and model.duty == 0


# --- swaps and resets behind an open port (the host's link machine, virtual time) ----------


def _foreign_board(now_s: float, uptime_s: float, board_id: int = OTHER) -> McuModel:
    """Another board, up for `uptime_s` at `now_s`, which another host armed and then left:
    its COMM_TIMEOUT is latched and it is disarmed."""
    boot_s = now_s - uptime_s
    b = McuModel(McuConfig(board_id=board_id), boot_s)
    (f,) = fr.FrameParser().feed(b.receive(fr.encode_hello(1), boot_s), boot_s)
    ident = fr.decode_reply(f)
    assert isinstance(ident, fr.Ident)
    s = fr.HostSession.from_ident(ident)
    b.receive(s.arm(2), boot_s + 0.001)
    b.receive(s.set_duty(3, 3000), boot_s + 0.002)
    b.tick(now_s)
    assert b.fault == fr.FaultCode.COMM_TIMEOUT and not b.armed and b.cmd_timeouts == 1
    return b


def _swap(wire: Wire, m: LinkMachine, collide: bool, uptime_extra_s: float = 5.0) -> McuModel:
    last = m._last_status
    assert last is not None
    b = _foreign_board(wire.now_s, last.uptime_ms / 1000 + uptime_extra_s)
    if collide:
        # Worst case: the other board's current session is, by a 1 in 2^32 chance, the number
        # ours holds, so our frames pass its freshness check: its refusal is NOT_ARMED.
        assert m._session is not None
        b.session, b.last_ctr = m._session.session, 0
    b.accepted = []
    wire.model = b
    return b


# How the host was when the board went: armed and driving; stalled past the watchdog (our
# board's COMM_TIMEOUT latched); holding NOT_ARMED after that with arming not allowed.
SITUATIONS = ["driving", "after_our_watchdog_expired", "holding_not_armed"]


@pytest.mark.parametrize("collide", [False, True], ids=["other_session", "same_session"])
@pytest.mark.parametrize("situation", SITUATIONS)
@pytest.mark.parametrize("configured", [False, True], ids=["first_seen_id", "mcu_board_id"])
def test_a_board_swapped_behind_the_open_port_is_never_armed(
    situation: str, collide: bool, configured: bool
) -> None:
    wire = Wire(McuModel(McuConfig(board_id=BOARD), 0.0))
    m = LinkMachine(McuLinkConfig(board_id=BOARD if configured else None))
    connect(wire, m)
    assert command(wire, m, 0.4).ok
    if situation == "after_our_watchdog_expired":
        wire.advance(0.3)  # the host stalled: our board's COMM_TIMEOUT latched
    elif situation == "holding_not_armed":
        wire.advance(0.3)
        m.deactivate()
        st = wire.drive(m, m.command(0.4, wire.now_s)).result
        assert st is not None and m.state is LinkState.NOT_ARMED
    b = _swap(wire, m, collide)  # the port stays open: no reopen, no port error
    opens = wire.opens
    states = []
    for i in range(50):
        wire.advance(PERIOD_S)
        if i == 5:
            m.activate()
        st = wire.drive(m, m.command(0.4, wire.now_s)).result
        assert st is not None and not st.ok
        states.append(m.state)
        assert not b.armed and b.duty == 0, (i, b.status(wire.now_s))
    assert m.state is LinkState.WRONG_BOARD and m.wrong_board is not None
    assert f"0x{OTHER:08x}" in m.wrong_board and f"0x{BOARD:08x}" in m.wrong_board
    assert LinkState.OK not in states
    assert b.accepted is not None
    # 0 ARMs got past its freshness check (a SET_DUTY may, with the same session: NOT_ARMED)
    assert not [f for f in b.accepted if f.type == fr.MsgType.ARM]
    assert wire.opens > opens  # refused: the port is closed and looked at again later
    assert m.stats().wrong_board >= 1


def test_our_board_back_after_a_swap_is_identified_then_armed() -> None:
    wire = Wire(McuModel(McuConfig(board_id=BOARD), 0.0))
    m = LinkMachine(McuLinkConfig(backoff_max_s=0.2))
    connect(wire, m)
    ours = wire.model
    assert command(wire, m, 0.4).ok
    _swap(wire, m, collide=False)
    for _ in range(10):
        wire.advance(PERIOD_S)
        command(wire, m, 0.4)
    assert m.state is LinkState.WRONG_BOARD
    wire.model = ours  # ours again behind the path (it kept running, its watchdog tripped)
    ours.tick(wire.now_s)
    start = len(wire.sent)
    for _ in range(60):
        wire.advance(PERIOD_S)
        if command(wire, m, 0.4).ok:
            break
    assert m.state is LinkState.OK and ours.duty == fr.applied_duty(4000)
    types = [f[3] for f in wire.sent[start:]]
    assert types.index(fr.MsgType.HELLO) < types.index(fr.MsgType.ARM)


RESETS: list[tuple[str, Callable[[McuModel, float], None]]] = [
    ("external_reset", lambda b, t: b.boot(t, fr.ResetCause.EXTRF)),
    ("watchdog_reset", lambda b, t: b.boot(t, fr.ResetCause.WDRF)),
    ("power_on", lambda b, t: b.boot(t, fr.ResetCause.PORF)),
    ("command_watchdog", lambda b, t: b.tick(t + 0.3)),  # no reset: its COMM_TIMEOUT
]


@pytest.mark.parametrize("name, event", RESETS, ids=[r[0] for r in RESETS])
def test_a_board_that_reset_on_the_same_path_is_identified_before_it_is_armed(
    name: str, event: Callable[[McuModel, float], None]
) -> None:
    wire = Wire(McuModel(McuConfig(board_id=BOARD), 0.0))
    m = LinkMachine(McuLinkConfig())
    connect(wire, m)
    assert command(wire, m, 0.5).ok
    wire.advance(PERIOD_S)
    event(wire.model, wire.now_s)
    if name == "command_watchdog":
        wire.advance(0.3)
    start = len(wire.sent)
    for _ in range(5):
        wire.advance(PERIOD_S)
        if command(wire, m, 0.5).ok:
            break
    assert m.state is LinkState.OK and wire.model.duty == fr.applied_duty(5000)
    types = [f[3] for f in wire.sent[start:]]
    arm = types.index(fr.MsgType.ARM)
    assert fr.MsgType.HELLO in types[:arm], types  # the IDENT was checked before the ARM
    assert m.ident is not None and m.ident.board_id == BOARD
    assert m.ident.session == wire.model.session


def test_a_board_that_browned_out_is_identified_and_held_disarmed() -> None:
    wire = Wire(McuModel(McuConfig(board_id=BOARD), 0.0))
    m = LinkMachine(McuLinkConfig())
    connect(wire, m)
    assert command(wire, m, 0.5).ok
    wire.advance(PERIOD_S)
    wire.model.boot(wire.now_s, fr.ResetCause.BORF)
    for _ in range(20):
        wire.advance(PERIOD_S)
        st = command(wire, m, 0.5)
        assert not st.ok and not wire.model.armed
    assert m.brownout_hold and m.state is LinkState.NOT_ARMED
    assert m.ident is not None and m.ident.fault == fr.FaultCode.BROWNOUT
    st = wire.drive(m, m.simple(fr.MsgType.ARM, wire.now_s)).result
    assert st is not None and st.armed and not m.brownout_hold  # only an explicit ARM
    wire.advance(PERIOD_S)
    assert command(wire, m, 0.5).ok and wire.model.duty == fr.applied_duty(5000)


def test_figures_replays_applied_and_wrong_boards_armed() -> None:
    """The issue's two figures over every scenario above, in one place: 0 and 0."""
    steps, replays, after_hello = _replay_script()
    _out, accepted = mcu_diff.run_model_accepting(steps, McuConfig(board_id=BOARD))
    applied_replays = sum(n - 1 for n in Counter(fr.split_auth(f)[0] for f in accepted).values())
    armed_wrong = 0
    for situation in SITUATIONS:
        for collide in (False, True):
            wire = Wire(McuModel(McuConfig(board_id=BOARD), 0.0))
            m = LinkMachine(McuLinkConfig())
            connect(wire, m)
            command(wire, m, 0.4)
            if situation != "driving":
                wire.advance(0.3)
            b = _swap(wire, m, collide)
            ever = False
            for _ in range(30):
                wire.advance(PERIOD_S)
                command(wire, m, 0.4)
                ever = ever or b.armed or b.duty > 0
            armed_wrong += ever
    assert (applied_replays, armed_wrong) == (0, 0)
    assert len(replays) + len(after_hello) > 4000
    assert applied(0.4) > 0
