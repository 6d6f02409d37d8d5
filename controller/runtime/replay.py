"""``smactl replay FILE``: re-run a logged run's measurements through its controller offline.

The controller is rebuilt from the log alone: the config attachment's ``controller:`` section
(``ControllerConfig`` via ``configfile.from_mapping``) and the HRNN model attachment
(``hrnn.from_dict``); an open-loop identification log (``controller: openloop``) is rebuilt from
its ``openloop:`` section (a pair's, ``pair-openloop``, with its ``pair_openloop:`` section).
A log without a config (``smactl demo``'s, for now) falls back to ``ControllerConfig(kind=<the
/control controller field>)`` with a warning.

Replay runs the logged inputs through the same cycle the run used
(``controller.runtime.cycle``): per cycle the logged angle (``/angle measured_deg``, ``valid``,
``/tracker detail``: the geometry's output, so the poses are not recomputed from the logged
quaternions), the logged reference, the logged ``dt_s`` and manual re-arm request
(``/control``), and after the cycle the logged MCU reply (``/mcu link_state``, ``fault``,
``fresh``) folded back as the run did. The safety filter, the supervisor (with the run's
``safety:`` config from the attachment) and its re-arms and controller re-initialisations are
therefore reproduced, not approximated. The recomputed requested volts, allowed volts and
safety mode are compared with the logged ones: the replay agrees when max |Δ| ≤ the tolerance
(default 1e-9 V) and every mode agrees.

What the verdict says depends on where the log was written. The cycle is deterministic, but its
floats' last bits follow the numerical platform (numpy's SIMD dispatch, the OpenBLAS kernels the
CPU selects: a dot product's summation order), which every log records as its
``smactl.platform`` metadata (``controller.runlog.fingerprint``). Replayed under the same
fingerprint with max |Δ| = 0 the verdict is "bit-identical on the machine that wrote the log"
(``--tolerance 0`` holds there); otherwise it is "within tolerance T" with the max |Δ| and, for
another platform, the fingerprint keys that differ. On other CPUs the IISMC fixtures differ by
about 1e-12 V (measured: 1.4e-12 and 1.8e-12 V on an AVX2 EPYC, from cycle 40): the default
1e-9 V keeps a margin of ~500x over that and lies more than six orders of magnitude below one
step of the firmware's 10-bit duty (4.9 mV at 5 V; docs/logging.md). Safety modes are compared
exactly.

Logs written before the one cycle (no ``/control dt_s`` or no ``/mcu link_state``) are replayed
the old way: the controller alone on ``/angle used_deg`` (else ``measured_deg``), dt the loop
period (``loop.rate_hz``, else the median spacing of ``t_s``) or the actual spacing after an
overrun, 0 V without a step where ``used_deg`` is null.
"""

from __future__ import annotations

import json
import math
import pathlib
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import yaml

from smactl.controller.config.configfile import ConfigError, from_mapping
from smactl.controller.config.controller_config import (
    ControllerConfig,
    build_controller,
    needs_model,
)
from smactl.controller.config.daemon_config import McuConfig, SafetyConfig
from smactl.controller.core import hrnn, registry
from smactl.controller.core.controllers import Controller
from smactl.controller.core.geometry import AngleResult, BeamConvention
from smactl.controller.runlog import fingerprint as fpr
from smactl.controller.runlog.mcapread import read_attachment
from smactl.controller.runlog.reader import LoggedRun, read_run
from smactl.controller.runlog.schema import (
    CONFIG_ATTACHMENT,
    MODEL_ATTACHMENT,
    MODEL_B_ATTACHMENT,
)
from smactl.controller.runtime import cycle as cy
from smactl.drivers.mcu.status import LinkState, McuFault
from smactl.drivers.tracker.base import TrackerSample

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
    mode: str = "cycle"  # "cycle" (through the one cycle) or "legacy" (older logs)
    mode_mismatches: int = 0  # cycles whose recomputed safety mode differs from the logged
    reinits: int = 0  # controller re-initialisations reproduced (arming, re-arms)
    # the log's platform fingerprint against this process's: True same, False other, None the
    # log records none (written before fingerprints); the differing keys when False
    same_platform: bool | None = None
    platform_differences: tuple[str, ...] = ()

    @property
    def identical(self) -> bool:
        """The replay agrees: max |Δ| within the tolerance and every safety mode the same."""
        return self.max_abs_diff_volts <= self.tolerance_volts and self.mode_mismatches == 0

    @property
    def bit_identical(self) -> bool:
        """Bit-identical on the machine that wrote the log: same platform fingerprint, Δ = 0."""
        # exact zero on purpose: this is the bit-identity claim, not a tolerance
        return (self.same_platform is True and self.max_abs_diff_volts == 0.0
                and self.mode_mismatches == 0)

    @property
    def verdict(self) -> str:
        if not self.identical:
            return "DIFFERENT"
        if self.bit_identical:
            return "bit-identical on the machine that wrote the log"
        return f"within tolerance {self.tolerance_volts:g} V"

    def platform_note(self) -> str:
        if self.same_platform is None:
            return "the log records no platform fingerprint"
        if self.same_platform:
            return "written on this platform"
        return f"written on another platform ({', '.join(self.platform_differences)} differ)"

    def summary(self) -> str:
        first = "" if self.first_diff_cycle is None else f", first at cycle {self.first_diff_cycle}"
        return (f"{self.path}: {self.controller}, {self.cycles} cycles at dt {self.dt_s:g} s: "
                f"{self.verdict} (max |Δ| {self.max_abs_diff_volts:.3g} V, RMS Δ "
                f"{self.rms_diff_volts:.3g} V, tolerance {self.tolerance_volts:g} V{first}; "
                f"{self.mode_mismatches} safety-mode mismatches, {self.reinits} controller "
                f"re-inits; {self.mode} replay); {self.platform_note()}; config from "
                f"{self.config_source}, model from {self.model_source}")

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "identical": self.identical, "bit_identical": self.bit_identical,
                "verdict": self.verdict, "warnings": list(self.warnings),
                "platform_differences": list(self.platform_differences)}


def rebuild_controller(run: LoggedRun) -> tuple[Controller, str, str, list[str]]:
    """The run's controller from its attachments: (controller, config source, model source,
    warnings). Raises ConfigError for a malformed config attachment."""
    notes: list[str] = []
    source = f"{run.path}:{CONFIG_ATTACHMENT}"
    cfg_map = run.config()
    if run.controller in ("openloop", "pair-openloop"):
        from smactl.controller.runtime.openloop_log import OPENLOOP_ATTACHMENT, openloop_controller

        sections = cfg_map or {}
        if not isinstance(sections.get("openloop"), dict):
            # The daemon keeps its own config.yaml and attaches the profile separately.
            extra = read_attachment(run.path, OPENLOOP_ATTACHMENT)
            if extra is not None:
                sections = yaml.safe_load(extra) or {}
                source = f"{run.path}:{OPENLOOP_ATTACHMENT}"
        section, pair = sections.get("openloop"), sections.get("pair_openloop")
        if not isinstance(section, dict):
            raise ConfigError(f"{source}: openloop: missing (an open-loop log needs its profile)")
        if run.controller == "pair-openloop" and not isinstance(pair, dict):
            raise ConfigError(f"{source}: pair_openloop: missing (a pair's open-loop log names "
                              "the driven tendon)")
        try:
            ctrl = openloop_controller(section, pair if run.controller == "pair-openloop"
                                       else None)
        except ValueError as exc:
            raise ConfigError(f"{source}: {exc}") from None
        return ctrl, "attachment", "none", notes
    if cfg_map is not None and "controller" in cfg_map:
        cfg = from_mapping(ControllerConfig, cfg_map["controller"] or {}, source=source,
                           prefix="controller")
        cfg_source = "attachment"
    else:
        known = registry.configurable_kinds()
        kind = run.controller if run.controller in known else known[0]
        cfg = ControllerConfig(kind=kind)  # type: ignore[arg-type]
        cfg_source = "default"
        notes.append(f"no controller config attached: replaying with ControllerConfig(kind="
                     f"{kind!r}), the defaults")
    model = None
    model_source = "none"
    if needs_model(cfg):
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
    model_b = None
    if registry.entry(cfg.kind).model_b is not None:  # a tendon pair: tendon B's HRNN
        data = read_attachment(run.path, MODEL_B_ATTACHMENT)
        if data is not None:
            try:
                model_b = hrnn.from_dict(json.loads(data),
                                         source=f"{run.path}:{MODEL_B_ATTACHMENT}")
            except (ValueError, hrnn.HrnnModelError) as exc:
                raise ConfigError(f"{run.path}:{MODEL_B_ATTACHMENT}: {exc}") from None
            model_source += f", tendon B's from {MODEL_B_ATTACHMENT}"
        else:
            notes.append("no tendon-B HRNN attached: using the config's file")
    ctrl = build_controller(cfg, None, model=model, source=source, model_b=model_b)
    return ctrl, cfg_source, model_source, notes


def _loop_period_s(run: LoggedRun) -> float | None:
    cfg = run.config() or {}
    loop = cfg.get("loop")
    rate = loop.get("rate_hz") if isinstance(loop, dict) else None
    if isinstance(rate, int | float) and not isinstance(rate, bool) and rate > 0:
        return 1.0 / float(rate)
    return None


def _section(run: LoggedRun, cls: type, name: str) -> Any:
    data = (run.config() or {}).get(name) or {}
    return from_mapping(cls, data, source=f"{run.path}:{CONFIG_ATTACHMENT}", prefix=name)


def _period_s(run: LoggedRun) -> float:
    period = _loop_period_s(run)
    if period is None:
        # the median spacing, as the rate it was meant to be (0.02000000000000002 → 1/50 Hz)
        t = run.t_s
        median = float(np.median(np.diff(t))) if t.size > 1 else 0.02
        period = 1.0 / round(1.0 / median, 3)
    return period


def replay(path: str | pathlib.Path, tolerance_volts: float = DEFAULT_TOLERANCE_V) -> ReplayReport:
    """Replay one log (module docstring). Raises ValueError / ConfigError for unusable logs."""
    run = read_run(path)
    ctrl, cfg_source, model_source, notes = rebuild_controller(run)
    t = run.t_s
    if not np.all(np.isfinite(t)) or (t.size > 1 and np.any(np.diff(t) <= 0)):
        raise ValueError(f"{run.path}: /angle t_s is missing or not increasing")
    period = _period_s(run)
    if run.has_cycle_inputs:
        rec_req, rec_volts, mismatch, reinits, rec_b = _replay_cycle(run, ctrl)
        logged = np.maximum(np.abs(rec_req - run.requested_volts),
                            np.abs(rec_volts - run.volts))
        if rec_b is not None:  # a tendon pair: channel B's too
            if run.requested_volts_b is None or run.volts_b is None:
                raise ValueError(f"{run.path}: a pair controller's log without /tendon/b")
            logged = np.maximum(logged, np.maximum(np.abs(rec_b[0] - run.requested_volts_b),
                                                   np.abs(rec_b[1] - run.volts_b)))
        diff = np.where(np.isfinite(logged), logged, np.inf)
        mode = "cycle"
    else:
        notes.append("log without the one cycle's inputs (/control dt_s, /mcu link_state): "
                     "replaying the controller alone")
        recomputed = _replay_legacy(run, ctrl, period)
        logged = run.requested_volts
        diff = np.abs(recomputed - np.where(np.isfinite(logged), logged, np.inf))
        mismatch, reinits, mode = np.zeros(run.n, bool), 0, "legacy"
    over = np.flatnonzero((diff > tolerance_volts) | mismatch)
    same, differing = compare_platform(run)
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
        mode=mode,
        mode_mismatches=int(np.count_nonzero(mismatch)),
        reinits=reinits,
        same_platform=same,
        platform_differences=tuple(differing),
    )


def compare_platform(run: LoggedRun) -> tuple[bool | None, list[str]]:
    """The log's ``smactl.platform`` fingerprint against this process's: (same, differing
    keys); (None, []) for a log that records none."""
    recorded = run.metadata.get(fpr.PLATFORM_METADATA)
    if not recorded:
        return None, []
    differing = fpr.differences(recorded, fpr.fingerprint())
    return not differing, differing


def _replay_cycle(run: LoggedRun, ctrl: Controller
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int,
                             tuple[np.ndarray, np.ndarray] | None]:
    """The logged inputs through the one cycle: (requested volts, allowed volts, mode
    mismatch per cycle, controller re-inits, and for a tendon pair channel B's (requested,
    allowed); channel A's are the first two)."""
    assert run.dt_s is not None
    safety_cfg = _section(run, SafetyConfig, "safety")
    supply = _section(run, McuConfig, "mcu").supply_volts
    ccfg = cy.CycleConfig(ctrl, safety_cfg, BeamConvention(), supply, None)
    state = cy.initial_state(ccfg, link_state=LinkState.OK)
    req = np.zeros(run.n)
    volts = np.zeros(run.n)
    pair = cy.channels(ctrl) == 2
    req_b, volts_b = np.zeros(run.n), np.zeros(run.n)
    mismatch = np.zeros(run.n, bool)
    reinits = 0
    no_sample = TrackerSample(None, None, math.nan, False)
    link_states, faults = logged_feedback(run)
    for k in range(run.n):
        valid = run.valid[k] and math.isfinite(float(run.measured_deg[k]))
        angle = AngleResult(float(run.measured_deg[k]), valid, "logged", detail=run.detail[k])
        state, rec = cy.cycle(ccfg, state, cy.CycleInputs(
            float(run.t_s[k]), float(run.dt_s[k]), no_sample, angle=angle,
            reference_deg=float(run.reference_deg[k]), rearm_request=run.rearm_request[k]))
        req[k], volts[k] = rec.requested_volts, rec.volts
        req_b[k], volts_b[k] = rec.requested_volts_b, rec.volts_b
        reinits += rec.reinit
        mismatch[k] = bool(run.safety[k]) and rec.mode.value != run.safety[k]
        state = cy.after_write(state, cy.McuFeedback(link_states[k], faults[k],
                                                     run.mcu_fresh[k]))
    return req, volts, mismatch, reinits, (req_b, volts_b) if pair else None


def logged_feedback(run: LoggedRun) -> tuple[list[LinkState], list[McuFault]]:
    """The logged ``/mcu link_state`` and ``fault`` strings as the cycle's enums; ValueError
    naming the log, the cycle and the string for one the link does not know."""
    def parse(k: int, conv: Any, value: str) -> Any:
        try:
            return conv(value)
        except ValueError as exc:
            raise ValueError(f"{run.path}: /mcu of cycle {int(run.cycle[k])}: {exc}") from None
    return ([parse(k, LinkState.parse, v) for k, v in enumerate(run.link_state)],
            [parse(k, McuFault.parse, v) for k, v in enumerate(run.mcu_fault)])


def _replay_legacy(run: LoggedRun, ctrl: Controller, period: float) -> np.ndarray:
    t = run.t_s
    state = ctrl.initial_state()
    recomputed = np.zeros(run.n)
    prev_t = float(t[0]) - period
    for k in range(run.n):
        tk = float(t[k])
        gap = tk - prev_t
        dt = period if abs(gap - period) <= 1e-6 * period else gap
        prev_t = tk
        meas, ref = float(run.used_deg[k]), float(run.reference_deg[k])
        if not math.isfinite(meas):
            continue  # the daemon did not run the controller this cycle: 0 V
        state, step = ctrl.step(state, meas, ref, dt)
        recomputed[k] = step.volts
    return recomputed
