"""An open-loop profile as a log carries it: the ``openloop:`` config section and its attachment.

The identification runs (``controller.workflows.identify``) write the profile into the run's
config YAML (lockstep) or attach it as ``openloop.yaml`` (through the daemon, which keeps its own
config); replay (``controller.runtime.replay``) reads it back to rebuild the open-loop
controller. Both directions live here so that neither side imports the other.

A tendon pair's run (``controller.core.openloop.PairOpenLoop``) adds a ``pair_openloop:``
section (``tendon``, ``hold_volts``) beside ``openloop:``; :func:`openloop_controller` rebuilds
whichever the sections describe.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import yaml

from smactl.controller.core.openloop import (
    OpenLoop,
    PairDrive,
    PairOpenLoop,
    Profile,
    RampProfile,
    StepProfile,
    TableProfile,
)

OPENLOOP_ATTACHMENT = "openloop.yaml"
DT_S = 0.02  # the 50 Hz loop


def profile_yaml(profile: Profile, dt_s: float = DT_S, drive: PairDrive | None = None) -> str:
    """Config YAML for the log: the open-loop profile (``openloop:``), the loop rate, and for a
    tendon pair the driven tendon and the other's voltage (``pair_openloop:``)."""
    kind = {StepProfile: "step", RampProfile: "ramp", TableProfile: "table"}[type(profile)]
    body = dataclasses.asdict(profile)
    for k, v in body.items():
        if isinstance(v, tuple):
            body[k] = list(v)
    data: dict[str, Any] = {"openloop": {"kind": kind, **body}, "loop": {"rate_hz": 1.0 / dt_s}}
    if drive is not None:
        data["pair_openloop"] = {"tendon": drive.tendon, "hold_volts": float(drive.hold_volts)}
    return yaml.safe_dump(data, sort_keys=False)


def openloop_controller(openloop: dict[str, Any], pair: dict[str, Any] | None = None
                        ) -> OpenLoop | PairOpenLoop:
    """The open-loop controller of a log's ``openloop:`` section and, for a pair, its
    ``pair_openloop:`` section (ValueError if either is malformed)."""
    profile = profile_from_mapping(openloop)
    if pair is None:
        return OpenLoop(profile)
    try:
        drive = PairDrive(str(pair["tendon"]), float(pair.get("hold_volts", 0.0)))
    except (KeyError, TypeError) as exc:
        raise ValueError(f"pair_openloop: {exc}") from None
    return PairOpenLoop(profile, drive)


def profile_from_mapping(data: dict[str, Any]) -> Profile:
    """Inverse of :func:`profile_yaml`'s ``openloop:`` section (ValueError if malformed)."""
    body = dict(data)
    kind = body.pop("kind", None)
    cls = {"step": StepProfile, "ramp": RampProfile, "table": TableProfile}.get(str(kind))
    if cls is None:
        raise ValueError(f"openloop.kind must be step, ramp or table, got {kind!r}")
    try:
        if cls is TableProfile:
            body["times_s"] = tuple(float(x) for x in body["times_s"])
            body["volts"] = tuple(float(x) for x in body["volts"])
        return cls(**body)  # type: ignore[arg-type]
    except (TypeError, KeyError) as exc:
        raise ValueError(f"openloop: {exc}") from None
