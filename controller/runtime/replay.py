"""``smactl replay FILE``: re-run a logged run's measurements through its controller offline.

The controller is rebuilt from the log alone: the config attachment's ``controller:`` section
(``ControllerConfig`` via ``configfile.from_mapping``) and the HRNN model attachment
(``hrnn.from_dict``); an open-loop identification log (``controller: openloop``) is rebuilt from
its ``openloop:`` section. A log without a config (``smactl demo``'s, for now) falls back to
``ControllerConfig(kind=<the /control controller field>)`` with a warning.

Per cycle the controller sees what it saw in the run: ``/angle used_deg`` (daemon logs; the
safety filter's held sample), else ``measured_deg``, and ``reference_deg``; dt is the loop
period (``loop.rate_hz`` of the config, else the median spacing of ``/angle t_s``), or the
actual spacing where that differs (an overrun skipped slots). A cycle where the daemon did not
run the controller (``used_deg`` null) is replayed as 0 V without a step. The recomputed volts
are compared with the logged command (``/control requested_volts``, else ``volts``):
"identical" when max |Δ| ≤ the tolerance (1e-9 V: the loop is deterministic). Known limit: a
controller re-initialised by the safety supervisor mid-run (a fault and re-arm) is not
reproduced; replay reports the difference from that cycle on.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import yaml

from controller.config.configfile import ConfigError, from_mapping
from controller.config.controller_config import ControllerConfig, build_controller
from controller.core import hrnn
from controller.core.controllers import Controller
from controller.runlog.datasets import LoggedRun, read_run
from controller.runlog.mcaplog import read_attachment
from controller.runlog.schema import CONFIG_ATTACHMENT, MODEL_ATTACHMENT
from controller.runtime.clock import SimClock

DEFAULT_TOLERANCE_V = 1e-9


@dataclass(frozen=True)
class ReplayReport:
    path: str
    controller: str
    cycles: int
    max_abs_diff_volts: float
    rms_diff_volts: float
    tolerance_volts: float
    first_diff_cycle: int | None  # first cycle with |Δ| > tolerance
    dt_s: float
    config_source: str  # "attachment" or "default"
    model_source: str  # "attachment", "file <path>" or "none"
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def identical(self) -> bool:
        return self.max_abs_diff_volts <= self.tolerance_volts

    def summary(self) -> str:
        verdict = "identical" if self.identical else "DIFFERENT"
        first = "" if self.first_diff_cycle is None else f", first at cycle {self.first_diff_cycle}"
        return (f"{self.path}: {self.controller}, {self.cycles} cycles at dt {self.dt_s:g} s: "
                f"{verdict} (max |Δ| {self.max_abs_diff_volts:.3g} V, RMS Δ "
                f"{self.rms_diff_volts:.3g} V, tolerance {self.tolerance_volts:g} V{first}); "
                f"config from {self.config_source}, model from {self.model_source}")

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "identical": self.identical, "warnings": list(self.warnings)}


def rebuild_controller(run: LoggedRun) -> tuple[Controller, str, str, list[str]]:
    """The run's controller from its attachments: (controller, config source, model source,
    warnings). Raises ConfigError for a malformed config attachment."""
    notes: list[str] = []
    source = f"{run.path}:{CONFIG_ATTACHMENT}"
    cfg_map = run.config()
    if run.controller == "openloop":
        from controller.cli.identify import OPENLOOP_ATTACHMENT, profile_from_mapping
        from controller.core.openloop import OpenLoop

        section = (cfg_map or {}).get("openloop")
        if not isinstance(section, dict):
            # The daemon keeps its own config.yaml and attaches the profile separately.
            extra = read_attachment(run.path, OPENLOOP_ATTACHMENT)
            if extra is not None:
                section = (yaml.safe_load(extra) or {}).get("openloop")
                source = f"{run.path}:{OPENLOOP_ATTACHMENT}"
        if not isinstance(section, dict):
            raise ConfigError(f"{source}: openloop: missing (an open-loop log needs its profile)")
        try:
            return OpenLoop(profile_from_mapping(section)), "attachment", "none", notes
        except ValueError as exc:
            raise ConfigError(f"{source}: {exc}") from None
    if cfg_map is not None and "controller" in cfg_map:
        cfg = from_mapping(ControllerConfig, cfg_map["controller"] or {}, source=source,
                           prefix="controller")
        cfg_source = "attachment"
    else:
        kind = run.controller if run.controller in ("iismc", "pi") else "iismc"
        cfg = ControllerConfig(kind=kind)  # type: ignore[arg-type]
        cfg_source = "default"
        notes.append(f"no controller config attached: replaying with ControllerConfig(kind="
                     f"{kind!r}), the defaults")
    model = None
    model_source = "none"
    if cfg.kind == "iismc":
        data = read_attachment(run.path, MODEL_ATTACHMENT)
        if data is not None:
            try:
                model = hrnn.from_dict(json.loads(data), source=f"{run.path}:{MODEL_ATTACHMENT}")
            except (ValueError, hrnn.HrnnModelError) as exc:
                raise ConfigError(f"{run.path}:{MODEL_ATTACHMENT}: {exc}") from None
            model_source = "attachment"
        else:
            model_source = f"file {cfg.hrnn_model}"
            notes.append(f"no HRNN model attached: using {cfg.hrnn_model}")
    ctrl = build_controller(cfg, None, model=model, source=source)
    return ctrl, cfg_source, model_source, notes


def _loop_period_s(run: LoggedRun) -> float | None:
    cfg = run.config() or {}
    loop = cfg.get("loop")
    rate = loop.get("rate_hz") if isinstance(loop, dict) else None
    if isinstance(rate, int | float) and not isinstance(rate, bool) and rate > 0:
        return 1.0 / float(rate)
    return None


def replay(path: str | pathlib.Path, tolerance_volts: float = DEFAULT_TOLERANCE_V) -> ReplayReport:
    """Replay one log (module docstring). Raises ValueError / ConfigError for unusable logs."""
    run = read_run(path)
    ctrl, cfg_source, model_source, notes = rebuild_controller(run)
    t = run.t_s
    if not np.all(np.isfinite(t)) or (t.size > 1 and np.any(np.diff(t) <= 0)):
        raise ValueError(f"{run.path}: /angle t_s is missing or not increasing")
    period = _loop_period_s(run)
    if period is None:
        # the median spacing, as the rate it was meant to be (0.02000000000000002 → 1/50 Hz)
        median = float(np.median(np.diff(t))) if t.size > 1 else 0.02
        period = 1.0 / round(1.0 / median, 3)
    clock = SimClock(start_s=float(t[0]))
    state = ctrl.initial_state()
    recomputed = np.zeros(run.n)
    prev_t = float(t[0]) - period
    for k in range(run.n):
        tk = float(t[k])
        clock.sleep_until(tk)
        gap = tk - prev_t
        dt = period if abs(gap - period) <= 1e-6 * period else gap
        prev_t = tk
        meas, ref = float(run.used_deg[k]), float(run.reference_deg[k])
        if not math.isfinite(meas):
            continue  # the daemon did not run the controller this cycle: 0 V
        state, volts, _ = ctrl.step(state, meas, ref, dt)
        recomputed[k] = volts
    logged = run.requested_volts
    diff = np.abs(recomputed - np.where(np.isfinite(logged), logged, np.inf))
    over = np.flatnonzero(diff > tolerance_volts)
    for msg in notes:
        warnings.warn(msg, stacklevel=2)
    return ReplayReport(
        path=run.path,
        controller=ctrl.name,
        cycles=run.n,
        max_abs_diff_volts=float(diff.max()) if diff.size else 0.0,
        rms_diff_volts=float(np.sqrt(np.mean(diff**2))) if diff.size else 0.0,
        tolerance_volts=float(tolerance_volts),
        first_diff_cycle=int(run.cycle[over[0]]) if over.size else None,
        dt_s=period,
        config_source=cfg_source,
        model_source=model_source,
        warnings=tuple(notes),
    )


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "replay", help="re-run a log's measurements through its controller; compare the volts")
    p.add_argument("file", type=pathlib.Path, help="an MCAP run log")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE_V,
                   help="max |Δ| in volts still called identical (default 1e-9)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_cmd_replay)


def _cmd_replay(args: argparse.Namespace) -> int:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the report carries them
            report = replay(args.file, args.tolerance)
    except (ValueError, ConfigError) as exc:
        print(f"smactl replay: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        for w in report.warnings:
            print(f"warning: {w}", file=sys.stderr)
        print(report.summary())
    return 0 if report.identical else 1
