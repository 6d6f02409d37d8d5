"""The one reader of run logs: channels → per-cycle rows and arrays (replay, train, plot, bench).

:func:`read_cycles` gives, per topic, the payloads by ``cycle`` (the shutdown's ``final``
message left out); :func:`read_series` every message of some topics with its log time (plot);
:func:`read_run` the per-cycle arrays of a run (:class:`LoggedRun`): the angle, control,
temperature, tracker and MCU channels matched by their ``cycle`` field (and a tendon pair's
``/tendon/b``: ``volts`` etc. are then tendon A's, the ``*_b`` arrays tendon B's). Fields a log
does not have (older logs, lockstep logs without ``/mcu``) read as NaN / defaults, as the
records of ``controller.runlog.records`` define them. The angle the controller saw is ``/angle
used_deg`` when logged, else ``measured_deg`` (logs older than the safety filter); the voltage
it asked for is ``/control requested_volts`` when logged, else ``volts``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smactl.controller.config.configfile import ConfigError, parse_yaml
from smactl.controller.runlog.mcapread import info, read_attachment, read_messages
from smactl.controller.runlog.schema import CONFIG_ATTACHMENT, Topics

FloatArray = np.ndarray


def read_cycles(path: str | os.PathLike[str],
                topics: Iterable[str]) -> dict[str, dict[int, dict[str, Any]]]:
    """topic -> cycle -> payload (the first message of each cycle; ``final`` ones skipped)."""
    rows: dict[str, dict[int, dict[str, Any]]] = {t: {} for t in topics}
    for topic, _t_ns, payload in read_messages(path, rows):
        c = payload.get("cycle")
        if isinstance(c, int) and not isinstance(c, bool) and not payload.get("final"):
            rows[topic].setdefault(c, payload)
    return rows


def read_series(path: str | os.PathLike[str], topics: Iterable[str],
                on_damage: str = "raise") -> list[tuple[str, int, dict[str, Any]]]:
    """(topic, log time ns, payload) of every message of ``topics``, in file order; a damaged
    chunk raises, warns or is ignored per ``on_damage`` (``mcapread.read_messages``)."""
    return list(read_messages(path, set(topics), on_damage=on_damage))


def _num(v: Any) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


@dataclass(frozen=True)
class LoggedRun:
    """One run log as per-cycle arrays (NaN where a value was not logged or was null)."""

    path: str
    cycle: np.ndarray  # int
    t_s: FloatArray
    measured_deg: FloatArray  # /angle measured_deg
    used_deg: FloatArray  # what the controller saw (used_deg, else measured_deg)
    reference_deg: FloatArray
    volts: FloatArray  # /control volts (allowed)
    requested_volts: FloatArray  # the controller's output (requested_volts, else volts)
    true_c: FloatArray  # /temperature true_c (simulation)
    observed_c: FloatArray
    controller: str  # /control controller of the first cycle ("" if absent)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    config_text: str | None = None
    # the cycle's inputs, for replay through the one cycle (absent in older logs)
    valid: tuple[bool, ...] = ()  # /angle valid
    detail: tuple[str, ...] = ()  # /tracker detail
    dt_s: FloatArray | None = None  # /control dt_s
    rearm_request: tuple[bool, ...] = ()  # /control rearm_request
    link_state: tuple[str, ...] = ()  # /mcu link_state ("" if absent)
    mcu_fault: tuple[str, ...] = ()  # /mcu fault
    mcu_fresh: tuple[bool, ...] = ()  # /mcu fresh
    safety: tuple[str, ...] = ()  # /control safety
    duty: FloatArray | None = None  # /control duty
    # a tendon pair's tendon B (/tendon/b; None for one tendon): allowed and requested volts,
    # duty, observed and true temperature
    volts_b: FloatArray | None = None
    requested_volts_b: FloatArray | None = None
    duty_b: FloatArray | None = None
    observed_b_c: FloatArray | None = None
    true_b_c: FloatArray | None = None

    @property
    def pair(self) -> bool:
        return self.volts_b is not None

    def tendon(self, which: str) -> LoggedRun:
        """One tendon of a pair's run as a one-tendon run: its volts and temperatures in
        ``volts`` etc., and the angles as the bend *towards* it, ``max(0, s θ)`` (s = +1 for
        ``"a"``, −1 for ``"b"``; θ > 0 bends towards A), what its HRNN maps its temperature to
        (``controller.core.antagonistic``). ValueError for a one-tendon run."""
        if which not in ("a", "b"):
            raise ValueError(f"tendon must be 'a' or 'b', got {which!r}")
        if not self.pair:
            raise ValueError(f"{self.path}: a one-tendon run has no tendon {which!r}")
        side = 1.0 if which == "a" else -1.0

        def bend(a: FloatArray) -> FloatArray:
            return np.where(np.isfinite(a), np.maximum(0.0, side * a), a)

        out = dataclasses.replace(self, measured_deg=bend(self.measured_deg),
                                  used_deg=bend(self.used_deg))
        if which == "a":
            return out
        assert self.volts_b is not None and self.requested_volts_b is not None
        return dataclasses.replace(
            out, volts=self.volts_b, requested_volts=self.requested_volts_b,
            duty=self.duty_b,
            true_c=self.true_b_c if self.true_b_c is not None else np.full(self.n, math.nan),
            observed_c=(self.observed_b_c if self.observed_b_c is not None
                        else np.full(self.n, math.nan)))

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    @property
    def has_cycle_inputs(self) -> bool:
        """Logged with everything the one cycle needs to be replayed exactly."""
        return (self.dt_s is not None and bool(np.all(np.isfinite(self.dt_s)))
                and len(self.link_state) == self.n and all(self.link_state))

    def config(self) -> dict[str, Any] | None:
        """The attached config YAML as a mapping (None if not attached)."""
        if self.config_text is None:
            return None
        # The daemon's own YAML dialect (YAML 1.2 floats such as 4e-3), so a config the daemon
        # accepted reads back the same.
        data = parse_yaml(self.config_text, f"{self.path}:{CONFIG_ATTACHMENT}")
        if not isinstance(data, dict):
            raise ConfigError(f"{self.path}:{CONFIG_ATTACHMENT}: top level must be a mapping")
        return data


def read_run(path: str | os.PathLike[str]) -> LoggedRun:
    """Read a run log into per-cycle arrays. ValueError naming the file if it has no /angle or
    no /control messages."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    rows = read_cycles(p, (Topics.ANGLE, Topics.CONTROL, Topics.TEMPERATURE, Topics.TRACKER,
                           Topics.MCU, Topics.TENDON_B))
    for topic in (Topics.ANGLE, Topics.CONTROL):
        if not rows[topic]:
            raise ValueError(f"{p}: no {topic} messages with a cycle number: not a run log")
    cycles = np.array(sorted(set(rows[Topics.ANGLE]) & set(rows[Topics.CONTROL])), dtype=int)
    if cycles.size == 0:
        raise ValueError(f"{p}: the /angle and /control messages share no cycle")
    cl = cycles.tolist()

    def col(topic: str, key: str, fallback: str | None = None) -> FloatArray:
        out = np.full(cycles.size, math.nan)
        for i, c in enumerate(cl):
            row = rows[topic].get(c)
            if row is None:
                continue
            if key in row:
                out[i] = _num(row[key])
            elif fallback is not None:
                out[i] = _num(row.get(fallback))
        return out

    def raw(topic: str, key: str, default: Any) -> tuple[Any, ...]:
        return tuple(rows[topic].get(c, {}).get(key, default) for c in cl)

    first = rows[Topics.CONTROL][int(cycles[0])]
    cfg = read_attachment(p, CONFIG_ATTACHMENT)
    has_dt = any("dt_s" in rows[Topics.CONTROL].get(c, {}) for c in cl)
    pair = bool(rows[Topics.TENDON_B])

    def col_b(key: str) -> FloatArray | None:
        return col(Topics.TENDON_B, key) if pair else None

    return LoggedRun(
        path=str(p),
        cycle=cycles,
        t_s=col(Topics.ANGLE, "t_s"),
        measured_deg=col(Topics.ANGLE, "measured_deg"),
        used_deg=col(Topics.ANGLE, "used_deg", "measured_deg"),
        reference_deg=col(Topics.ANGLE, "reference_deg"),
        volts=col(Topics.CONTROL, "volts"),
        requested_volts=col(Topics.CONTROL, "requested_volts", "volts"),
        true_c=col(Topics.TEMPERATURE, "true_c"),
        observed_c=col(Topics.TEMPERATURE, "observed_c"),
        controller=str(first.get("controller", "")),
        metadata=info(p)["metadata"],
        config_text=None if cfg is None else cfg.decode("utf-8", errors="replace"),
        valid=tuple(bool(v) for v in raw(Topics.ANGLE, "valid", True)),
        detail=tuple(str(v or "") for v in raw(Topics.TRACKER, "detail", "")),
        dt_s=col(Topics.CONTROL, "dt_s") if has_dt else None,
        rearm_request=tuple(bool(v) for v in raw(Topics.CONTROL, "rearm_request", False)),
        link_state=tuple(str(v or "") for v in raw(Topics.MCU, "link_state", "")),
        mcu_fault=tuple(str(v) for v in raw(Topics.MCU, "fault", "NONE")),
        mcu_fresh=tuple(bool(v) for v in raw(Topics.MCU, "fresh", False)),
        safety=tuple(str(v or "") for v in raw(Topics.CONTROL, "safety", "")),
        duty=col(Topics.CONTROL, "duty"),
        volts_b=col_b("volts"),
        requested_volts_b=col_b("requested_volts"),
        duty_b=col_b("duty"),
        observed_b_c=col_b("temp_obs_c"),
        true_b_c=col_b("true_c"),
    )
