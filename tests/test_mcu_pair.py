"""Protocol v4's antagonistic pair on the host link: `McuLink.command_pair` (SET_DUTY2) against
the firmware's model, in virtual time (`sim.devices.inprocess_mcu`), and the handshake's refusal
of a board that cannot drive a pair."""

from __future__ import annotations

import pytest

from smactl.drivers.mcu import frame as fr
from smactl.drivers.mcu.errors import McuLinkError, WrongFirmwareError
from smactl.drivers.mcu.machine import McuLinkConfig
from smactl.drivers.mcu.status import LinkState
from smactl.sim.devices.inprocess_mcu import InProcessMcu
from smactl.sim.devices.virtual_mcu import McuConfig, McuModel


class Clock:
    def __init__(self) -> None:
        self.t_s = 0.0

    def now(self) -> float:
        return self.t_s


def pair_link(mcu: McuConfig | None = None, channels: int = 2,
              **cfg: object) -> tuple[InProcessMcu, McuModel, Clock]:
    clock = Clock()
    model = McuModel(mcu or McuConfig(), 0.0)
    link = InProcessMcu(model, clock.now, config=McuLinkConfig(
        watchdog_timeout_ms=200, channels=channels, **cfg))  # type: ignore[arg-type]
    return link, model, clock


def test_command_pair_drives_both_channels() -> None:
    link, model, clock = pair_link()
    ident = link.connect()
    assert ident.protocol_version == 4 and ident.channels == 2
    st = link.command_pair(0.25, 0.125)
    assert st.ok and st.fresh and st.link_state is LinkState.OK, st
    assert (st.duty, st.duty_b) == (0.25, 0.125)
    assert (model.duty, model.duty_b) == (2500, 1250)
    assert link.applied_duties(clock.t_s) == (0.25, 0.125)
    # the one-channel command drives A and turns B off (a single tendon, as with v3)
    clock.t_s += 0.02
    st = link.command(0.3)
    assert st.ok and st.duty_b == 0.0 and model.duty_b == 0, st
    assert model.duty == fr.applied_duty(3000)


def test_command_pair_quantises_and_clamps_per_channel() -> None:
    link, model, clock = pair_link(McuConfig(duty_max=6000))
    link.connect()
    st = link.command_pair(1.0, 0.3)
    ceiling = fr.applied_duty(10000, 6000)
    assert st.ok and st.clamped, st
    assert model.duty == ceiling and model.duty_b == fr.applied_duty(3000), (model.duty,
                                                                             model.duty_b)
    clock.t_s += 0.02
    st = link.command_pair(0.3, 1.0)
    assert st.ok and st.clamped and model.duty_b == ceiling <= 6000, st
    assert st.duty_b == ceiling / fr.DUTY_FULL


def test_command_pair_deactivated_sends_zero_on_both() -> None:
    link, model, clock = pair_link()
    link.connect()
    link.command_pair(0.2, 0.2)
    link.deactivate()
    clock.t_s += 0.02
    st = link.command_pair(0.4, 0.5)
    assert not st.ok and "deactivated" in (st.error or "") and "0.5000" in (st.error or "")
    assert (model.duty, model.duty_b) == (0, 0)


def test_command_watchdog_turns_both_off_and_the_link_rearms() -> None:
    link, model, clock = pair_link()
    link.connect()
    assert link.command_pair(0.2, 0.4).ok
    clock.t_s += 0.5  # silence: the MCU's 200 ms command watchdog expires
    assert link.applied_duties(clock.t_s) == (0.0, 0.0)
    assert model.fault == fr.FaultCode.COMM_TIMEOUT
    st = link.command_pair(0.2, 0.4)
    assert not st.ok and st.fault_name == "COMM_TIMEOUT", st  # the fault is seen once
    clock.t_s += 0.02
    st = link.command_pair(0.2, 0.4)
    assert st.ok and st.link_state is LinkState.OK, st  # re-armed within the call
    assert (model.duty, model.duty_b) == (fr.applied_duty(2000), fr.applied_duty(4000))


def test_close_turns_both_off() -> None:
    link, model, _clock = pair_link()
    link.connect()
    link.command_pair(0.3, 0.6)
    link.close()
    assert (model.duty, model.duty_b) == (0, 0) and not model.armed


def test_pair_link_refuses_a_v3_board() -> None:
    link, model, _clock = pair_link(McuConfig(protocol_version=3, channels=1, fw_minor=3))
    with pytest.raises(WrongFirmwareError,
                       match=r"protocol version 3.*tendon pair needs protocol 4"):
        link.connect()
    assert not model.armed and model.duty_b == 0


def test_pair_link_refuses_a_one_channel_board() -> None:
    link, model, _clock = pair_link(McuConfig(channels=1))
    with pytest.raises(WrongFirmwareError, match="tendon pair needs 2 PWM channels, the MCU "
                                                 "reports 1"):
        link.connect()
    assert not model.armed


def test_single_link_accepts_v4_and_refuses_v3() -> None:
    link, model, _clock = pair_link(channels=1)
    assert link.connect().channels == 2
    assert link.command(0.5).ok and model.duty_b == 0
    with pytest.raises(McuLinkError, match="channels=2"):
        link.command_pair(0.1, 0.1)  # a one-channel link never checked for two channels
    old, _, _ = pair_link(McuConfig(protocol_version=3, channels=1), channels=1)
    with pytest.raises(WrongFirmwareError, match="speaks protocol version 3"):
        old.connect()


@pytest.mark.parametrize("bad", [(-0.1, 0.0), (0.0, 1.5), (float("nan"), 0.0)])
def test_command_pair_validates(bad: tuple[float, float]) -> None:
    link, _, _ = pair_link()
    link.connect()
    with pytest.raises(ValueError, match=r"outside 0\.\.1"):
        link.command_pair(*bad)


def test_channels_config_is_checked() -> None:
    with pytest.raises(ValueError, match="channels=3"):
        McuLinkConfig(channels=3)
