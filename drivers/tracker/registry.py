"""Tracker drivers by kind: ``tracker.kind`` in the daemon config → a factory.

A factory takes the config's ``tracker`` section (``drivers.tracker.config.TrackerConfig``:
host, port, device names, max_age_s, position_scale, ...) and returns a
``drivers.tracker.base.Tracker``. ``igtl`` (OpenIGTLink: PLUS Server, or ``smactl sim``) is the
one kind today. Adding a driver: its module under drivers/tracker/ and one line in ``TRACKERS``.
(The simulated in-process tracker of lockstep runs is composed by the CLI with sim/, and is not
a daemon driver: drivers/ does not import sim/.)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from smactl.drivers.tracker.base import Tracker


def _igtl(tc: Any) -> Tracker:
    from smactl.drivers.tracker.igtl import IgtlTracker

    return IgtlTracker.from_config(tc)


TRACKERS: Mapping[str, Callable[[Any], Tracker]] = {
    "igtl": _igtl,
}


def open_tracker(tc: Any) -> Tracker:
    """The tracker for config section ``tc`` (KeyError naming the known kinds)."""
    try:
        factory = TRACKERS[tc.kind]
    except KeyError:
        raise KeyError(f"unknown tracker kind {tc.kind!r} (known: {', '.join(TRACKERS)})") \
            from None
    return factory(tc)
