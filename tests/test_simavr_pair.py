"""Protocol v4's second channel on the real firmware ELF in simavr: channel B (OC1B, Uno pin 10,
PB2) driven low from the first instructions, both outputs under SET_DUTY2, the command watchdog,
DISARM and a watchdog reset turning both off, and the host's `command_pair` reaching both pins."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.link import McuLink, McuLinkConfig
from smactl.sim.devices import mcu_diff
from smactl.sim.devices.simavr_mcu import SimavrMcu
from smactl.sim.devices.virtual_mcu import NS_PER_MS, McuConfig
from tests.fixtures_link import exchange, hello_session, open_port

pytestmark = [pytest.mark.simavr]

PERIOD_S = 0.020
BOARD_ID = 0x5EED0004


@pytest.fixture
def links() -> Iterator[list[McuLink]]:
    made: list[McuLink] = []
    yield made
    for link in made:
        link.close()


@pytest.mark.realtime
def test_both_pins_low_from_the_first_instructions_and_after_a_reset(
    simavr_factory: Callable[..., SimavrMcu],
) -> None:
    sim = simavr_factory(test_build=True)
    port = open_port(sim.link_path)
    try:
        _ident, s = hello_session(port)
        assert exchange(port, s.arm(1)) is not None
        reply = exchange(port, s.set_duty2(2, 3000, 6000))
        st = fr.decode_reply(reply) if reply is not None else None
        assert isinstance(st, fr.Status) and (st.duty, st.duty_b) == (2998, 5996), st
        assert sim.wait_for(lambda: bool(sim.history_b) and sim.history_b[-1].duty_raw > 0, 0.5)
        port.write(s.test_hang(3))  # a watchdog reset: both pins float again, briefly
        assert sim.wait_for(lambda: len(sim.driven_b) >= 2, 1.5), (sim.driven_b, sim.resets)
        # off after the reset (the harness reports a change once two samples agree)
        assert sim.wait_for(lambda: sim.duty_b_raw == 0 and sim.duty_raw == 0, 0.5)
    finally:
        port.close()
    assert len(sim.driven_b) == len(sim.driven) == 1 + len(sim.resets)
    for d in sim.driven_b:
        assert d.level == "low" and d.cycles < 32, d  # .init1, after PB1's two instructions
    floats = [e for e in sim.history_b if e.floating]
    assert [e.t_us for e in floats] == [0], floats  # only the power-up state, before any code
    assert any(abs(e.duty_raw - 5996) <= 5 for e in sim.history_b), sim.history_b


@pytest.mark.realtime
def test_command_pair_reaches_both_pins_and_the_watchdog_turns_both_off(
    simavr_factory: Callable[..., SimavrMcu], links: list[McuLink]
) -> None:
    sim = simavr_factory()
    link = McuLink(sim.link_path, McuLinkConfig(channels=2, allow_arm=False,
                                                reply_timeout_s=0.018, command_budget_s=0.054))
    links.append(link)
    assert link.connect().channels == 2
    ok = 0
    for a, b in [(0.1, 0.6), (0.5, 0.2), (0.0, 0.9), (0.3, 0.3)]:
        t0 = time.monotonic()
        st = link.command_pair(a, b)
        ok += st.ok
        ra, rb = round(a * fr.DUTY_FULL), round(b * fr.DUTY_FULL)
        assert sim.wait_for(lambda ra=ra, rb=rb: abs(sim.duty_raw - ra) <= 5
                            and abs(sim.duty_b_raw - rb) <= 5, 0.3), (a, b, sim.history[-2:],
                                                                      sim.history_b[-2:])
        time.sleep(max(0.0, PERIOD_S - (time.monotonic() - t0)))
    assert ok >= 3, link.stats()
    # SET_DUTY (one channel) turns B off
    link.command(0.4)
    assert sim.wait_for(lambda: sim.duty_b_raw == 0 and abs(sim.duty_raw - 4000) <= 5, 0.3)
    link.command_pair(0.2, 0.7)
    assert sim.wait_for(lambda: abs(sim.duty_b_raw - 7000) <= 5, 0.3)
    on = sim.history_b[-1]
    assert sim.wait_for(lambda: sim.duty_b_raw == 0 and sim.duty_raw == 0, 1.0)  # silence
    off = sim.history_b[-1]
    assert 0.195 <= (off.t_us - on.t_us) / 1e6 <= 0.200 + PERIOD_S
    st = link.get_status()
    assert st.fault_name == "COMM_TIMEOUT" and st.duty_b == 0.0 and st.duty == 0.0


def test_set_duty2_on_the_pins_follows_the_model(simavr_build: dict) -> None:
    """Lock-step: SET_DUTY2s at exact times, the pins' duties (the harness's trace of Timer1)
    against the model's applied duties; DISARM and the watchdog turn both off."""
    s = fr.HostSession(fr.session_number(BOARD_ID, 0, 1))
    t = 100 * NS_PER_MS
    plan = [fr.encode_hello(1), s.arm(2), s.set_duty2(3, 2500, 7500), s.set_duty2(4, 10000, 5),
            s.set_duty(5, 1000), s.set_duty2(6, 0, 4000), s.disarm(7), s.arm(8),
            s.set_duty2(9, 6000, 3000)]
    steps = []
    for data in plan:
        steps.append(mcu_diff.Step(t, data, "cmd"))
        t += 20 * NS_PER_MS
    tr = mcu_diff.run_simavr_trace(steps, simavr_build["elf"], simavr_build["harness"], BOARD_ID,
                                   tail_ns=400 * NS_PER_MS)  # the watchdog expires in the tail
    model = mcu_diff.run_model(steps, McuConfig(board_id=BOARD_ID))
    assert mcu_diff.compare(steps, model, tr.replies, mask=True) == []
    assert tr.duty_b is not None

    def settled(trace: list[tuple[int, int]]) -> list[int]:
        """The duty on the pin at the end of each step (simavr writes a 16-bit OCR1x one byte
        at a time: the trace may see a half-written value for a few cycles)."""
        ends = [st.t_ns for st in steps[1:]] + [steps[-1].t_ns + 150 * NS_PER_MS]
        return [next((d for tn, d in reversed(trace) if tn < end), 0) for end in ends]

    # channel B: 7500, then 10 (5 rounds up to one tick), 0 (SET_DUTY), 4004, 0 (DISARM),
    # 2998; channel A 2500, 10000, 996 (SET_DUTY 1000), 0, 5996
    assert settled(tr.duty_b) == [0, 0, 7500, 10, 0, 4004, 0, 0, 2998], settled(tr.duty_b)
    assert settled(tr.duty) == [0, 0, 2500, 10000, 996, 0, 0, 0, 5996], settled(tr.duty)
    # the command watchdog turns both off 200-201 ms after the last command
    off_b, off_a = tr.duty_b[-1], tr.duty[-1]
    assert off_b[1] == 0 and off_a[1] == 0, (off_a, off_b)
    for tn, _ in (off_a, off_b):
        assert 200 * NS_PER_MS < tn - steps[-1].t_ns < 203 * NS_PER_MS, tn - steps[-1].t_ns
