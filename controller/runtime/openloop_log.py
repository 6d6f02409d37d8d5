"""An open-loop profile as a log carries it: the ``openloop:`` config section and its attachment.

The identification runs (``controller.workflows.identify``) write the profile into the run's
config YAML (lockstep) or attach it as ``openloop.yaml`` (through the daemon, which keeps its own
config); replay (``controller.runtime.replay``) reads it back to rebuild the open-loop
controller. Both directions live here so that neither side imports the other.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import yaml

from smactl.controller.core.openloop import Profile, RampProfile, StepProfile, TableProfile

OPENLOOP_ATTACHMENT = "openloop.yaml"
DT_S = 0.02  # the 50 Hz loop


def profile_yaml(profile: Profile, dt_s: float = DT_S) -> str:
    """Config YAML for the log: the open-loop profile (``openloop:``) and the loop rate."""
    kind = {StepProfile: "step", RampProfile: "ramp", TableProfile: "table"}[type(profile)]
    body = dataclasses.asdict(profile)
    for k, v in body.items():
        if isinstance(v, tuple):
            body[k] = list(v)
    return yaml.safe_dump({"openloop": {"kind": kind, **body}, "loop": {"rate_hz": 1.0 / dt_s}},
                          sort_keys=False)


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
