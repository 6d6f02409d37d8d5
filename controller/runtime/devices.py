"""The daemon's devices through interfaces and factories (never by class name in the loop).

- ``McuPort``: what the loop uses of an MCU link (``connect``, ``activate``/``deactivate``,
  ``command(duty) -> McuStatus``, ``state``, ``stats``, ``close``). ``activate()``: from now on
  the link may ARM the MCU when it finds it not armed (after its identity check);
  ``deactivate()``: it must not arm and sends duty 0. The runner calls them when the
  supervisor's decision (``cycle.link_may_arm``) changes. ``drivers.mcu.link.McuLink`` is
  the one implementation, over a transport: a serial port here (``SerialTransport``), the
  virtual-time wire in lockstep runs (``sim.devices.inprocess_mcu.InProcessMcu``).
- :func:`open_mcu`: the configured MCU port (the serial link on ``mcu.port``).
- :func:`open_tracker`: the configured tracker, by ``tracker.kind`` through
  ``drivers.tracker.registry``.
"""

from __future__ import annotations

from typing import Any, Protocol

from smactl.controller.config.daemon_config import LoadedConfig
from smactl.drivers.mcu.link import LinkState, McuStatus
from smactl.drivers.tracker import registry as trackers
from smactl.drivers.tracker.base import Tracker


class McuPort(Protocol):
    def connect(self) -> Any: ...

    def activate(self) -> None: ...

    def deactivate(self) -> None: ...

    def command(self, duty: float) -> McuStatus: ...

    def command_pair(self, duty_a: float, duty_b: float) -> McuStatus: ...

    @property
    def state(self) -> LinkState: ...

    def stats(self) -> Any: ...

    def close(self) -> None: ...


def open_mcu(loaded: LoadedConfig) -> McuPort:
    """The serial link to the MCU of ``loaded``'s ``mcu`` section (not yet connected)."""
    from smactl.controller.config.controller_config import channels
    from smactl.drivers.mcu import link

    mc = loaded.config.mcu
    # a tendon pair's controller drives two channels: the handshake then refuses a board
    # without two (protocol v4), so a pair is never driven on one channel
    return link.McuLink(loaded.mcu_port, link.McuLinkConfig(
        baud=mc.baud, reply_timeout_s=mc.reply_timeout_s,
        connect_timeout_s=mc.connect_timeout_s, watchdog_timeout_ms=mc.command_timeout_ms,
        board_id=mc.board_id, channels=channels(loaded.config.controller)))


def open_tracker(loaded: LoadedConfig) -> Tracker:
    """The tracker of ``loaded``'s ``tracker`` section, by its kind."""
    return trackers.open_tracker(loaded.config.tracker)
