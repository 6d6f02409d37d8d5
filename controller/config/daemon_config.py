"""The daemon's config file (`smactl run --config FILE`, `smactl sim --config FILE`).

One YAML file, validated by `controller.config.configfile` before anything starts: an unknown key, a
wrong type or an out-of-range value is a `ConfigError` whose message starts with
``"<file>: <dotted.key>: "``. Relative paths (the HRNN model, a CSV reference, the log folder,
the sim's plant file, the MCU port) resolve against the config file's folder.

Sections (every key optional; defaults in the dataclasses below, the shipped examples are
`config/sim.yaml` and `config/hardware.yaml`)::

    controller: {kind: iismc, hrnn_model: hrnn-default.json, ...}   # ControllerConfig
    reference:  {kind: sine, freq_hz: 0.1, low_deg: 5, high_deg: 25, duration_s: 0}
    loop:       {rate_hz: 50, gc_freeze: true, spin_s: 0}
    tracker:    {kind: igtl, host: 127.0.0.1, port: 18944, base_device: BaseToTracker,
                 tip_device: TipToTracker, max_age_s: 0.1, geometry: {tangent_axis: [1,0,0]}}
    mcu:        {port: /dev/serial/by-id/..., baud: 115200, reply_timeout_s: 0.008,
                 command_timeout_ms: 200, supply_volts: 5.0}
    safety:     {max_stale_cycles: 3, angle_min_deg: -10, angle_max_deg: 60, max_jump_deg: 10,
                 max_rate_deg_per_s: 200, noise_deg: 1, rebaseline_cycles: 5, max_gap_s: 0.25,
                 temp_obs_max_c: 110, v_max_volts: 4.5, rearm: auto, rearm_clear_cycles: 25,
                 rearm_ramp_s: 0}
    log:        {folder: logs, flush_period_s: 1.0}
    live:       {enabled: false, host: 127.0.0.1, port: 8765}   # Foxglove WebSocket view
    sim:        {plant: plant.yaml, step_s: 0.004, ...}   # only read by `smactl sim`
"""

from __future__ import annotations

import os
import pathlib
import tempfile
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from controller.config.configfile import (
    ConfigError,
    check_instance,
    from_mapping,
    load_yaml_and_text,
)
from controller.config.controller_config import ControllerConfig, resolve_model_path
from controller.core import references
from controller.core.geometry import BeamConvention
from drivers.tracker.registry import TRACKERS

TRACKER_KINDS = tuple(TRACKERS)

__all__ = [
    "ConfigError",
    "DaemonConfig",
    "LoadedConfig",
    "load_daemon_config",
    "require_writable_log_folder",
]

# Upper bounds for keys that are times (project decision): a start-up wait or a period beyond an
# hour is a typo (or `.inf`), and waiting that long prints nothing; a run lasts at most 30 days.
HOUR_S = 3600.0
DAY_S = 86400.0
MAX_RUN_S = 30 * DAY_S
# Axis components: directions, normalised by BeamConvention; a huge component is a typo.
AXIS_LIMITS: dict[str, Any] = {"min": -1000, "max": 1000}
# A host name (labels of 1-63 characters, as DNS and Python's idna codec require), an IPv4 or an
# IPv6 address; internationalised names are not supported (write the punycode form).
HOST_RULE: dict[str, Any] = {
    "max_len": 253,
    "pattern": r"(?:[A-Za-z0-9_-]{1,63}\.)*[A-Za-z0-9_-]{1,63}|[0-9A-Fa-f:.]{2,45}",
    "pattern_doc": "must be a host name (ASCII labels of 1-63 characters) or an IP address",
}
# OpenIGTLink's header holds the device name in 20 bytes; printable ASCII, no space at the ends.
IGTL_NAME_RULE: dict[str, Any] = {
    "pattern": r"[!-~](?:[ -~]{0,18}[!-~])?",
    "pattern_doc": "must be an OpenIGTLink device name: 1-20 printable ASCII characters",
}


@dataclass(frozen=True)
class ReferenceConfig:
    kind: Literal["sine", "ramp", "step", "constant", "csv"] = field(
        default="sine", metadata={"doc": "reference shape"})
    freq_hz: float = field(default=0.1, metadata={"exclusive_min": 0, "max": 10, "unit": "Hz"})
    low_deg: float = field(default=5.0, metadata={"min": -90, "max": 90, "unit": "deg"})
    high_deg: float = field(default=25.0, metadata={"min": -90, "max": 90, "unit": "deg"})
    step_time_s: float = field(default=1.0, metadata={"min": 0, "max": DAY_S, "unit": "s"})
    csv: str | None = field(default=None, metadata={"doc": "CSV time_s,angle_deg (kind csv)"})
    duration_s: float = field(
        default=0.0, metadata={"min": 0, "max": MAX_RUN_S, "unit": "s",
                               "doc": "0: run until stopped"})


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = field(default=50.0, metadata={"min": 1, "max": 1000, "unit": "Hz"})
    gc_freeze: bool = field(default=True, metadata={"doc": "gc.freeze() after start-up"})
    spin_s: float = field(
        default=0.0, metadata={"min": 0, "max": 0.01, "unit": "s", "doc": "busy-wait tail"})
    warn_period_s: float = field(
        default=1.0, metadata={"exclusive_min": 0, "max": HOUR_S, "unit": "s",
                               "doc": "overrun warning rate"})
    status_period_s: float = field(
        default=1.0, metadata={"exclusive_min": 0, "max": HOUR_S, "unit": "s",
                               "doc": "sd_notify STATUS="})


@dataclass(frozen=True)
class GeometryConfig:
    tangent_axis: tuple[float, float, float] = field(
        default=(1.0, 0.0, 0.0), metadata=AXIS_LIMITS)
    tip_tangent_axis: tuple[float, float, float] = field(
        default=(1.0, 0.0, 0.0), metadata=AXIS_LIMITS)
    normal_axis: tuple[float, float, float] | None = field(
        default=None, metadata={**AXIS_LIMITS,
                                "doc": "bending-plane normal (signed angle); null: unsigned"})
    length_m: float | None = field(
        default=None, metadata={"exclusive_min": 0, "max": 10, "unit": "m",
                                "doc": "active beam length"})

    def convention(self) -> BeamConvention:
        return BeamConvention(self.tangent_axis, self.tip_tangent_axis, self.normal_axis,
                              self.length_m)


@dataclass(frozen=True)
class TrackerConfig:
    kind: Literal[tuple(TRACKER_KINDS)] = field(  # type: ignore[valid-type]
        default="igtl", metadata={"doc": "tracker driver (drivers.tracker.registry)"})
    host: str = field(default="127.0.0.1", metadata=HOST_RULE)
    port: int = field(default=18944, metadata={"min": 1, "max": 65535})
    base_device: str = field(default="BaseToTracker", metadata=IGTL_NAME_RULE)
    tip_device: str = field(default="TipToTracker", metadata=IGTL_NAME_RULE)
    max_age_s: float = field(default=0.1, metadata={"exclusive_min": 0, "max": 10, "unit": "s"})
    max_pair_skew_s: float = field(
        default=0.025, metadata={"min": 0, "max": 1, "unit": "s",
                                 "doc": "base/tip sender time stamps paired within this"})
    position_scale: float = field(
        default=1e-3, metadata={"exclusive_min": 0, "max": 1000,
                                "doc": "sender units to m (PLUS: mm, 1e-3)"})
    connect_timeout_s: float = field(
        default=10.0, metadata={"exclusive_min": 0, "max": HOUR_S, "unit": "s",
                                "doc": "start-up wait for the first valid sample"})
    geometry: GeometryConfig = field(default_factory=GeometryConfig)


@dataclass(frozen=True)
class McuConfig:
    port: str = field(default="/dev/smactl-mcu", metadata={
        "pattern": r".+", "pattern_doc": "must not be empty", "doc": "serial port (stable name)"})
    baud: int = field(default=250000, metadata={"min": 1200, "max": 4_000_000})
    reply_timeout_s: float = field(
        default=0.004, metadata={"exclusive_min": 0, "max": 0.1, "unit": "s",
                                 "doc": "wait per try; up to 3 tries within 12 ms"})
    connect_timeout_s: float = field(
        default=5.0, metadata={"exclusive_min": 0, "max": HOUR_S, "unit": "s"})
    command_timeout_ms: int | None = field(
        default=200, metadata={"min": 20, "max": 2000, "unit": "ms",
                               "doc": "MCU command watchdog (SET_TIMEOUT); null: keep"})
    supply_volts: float = field(
        default=5.0, metadata={"exclusive_min": 0, "max": 48, "unit": "V",
                               "doc": "PWM supply: duty = V^2 / Vs^2"})
    board_id: int | None = field(
        default=None, metadata={"min": 1, "max": 0xFFFFFFFE,
                                "doc": "the MCU's board id (IDENT), int or hex string; null: the "
                                       "board seen at start-up"})


@dataclass(frozen=True)
class SafetyConfig:
    """``safety:`` (``controller.runtime.safety`` says what each key does).

    Defaults measured on the simulated plant (config/plant.yaml, ``scripts/measure_*.py``):
    the fastest angle rate it reaches is 109 deg/s heating at the full 5 V and 130 deg/s
    cooling freely from full heat, so ``max_rate_deg_per_s`` 200 is that with a 1.5x margin
    (4 deg per 50 Hz cycle); the simulated tracker's angle noise is 0.08 deg RMS, 0.35 deg at
    most in 1000 cycles, so ``noise_deg`` 1 is about 3x the worst sample. ``max_gap_s`` 0.25:
    just over the MCU's default 200 ms command watchdog, so a hiccup the MCU rides out (on a
    loaded 2-core host, overruns of ~100 ms were seen) keeps control, and a stall the MCU would
    have timed out is a fault even where ``mcu.command_timeout_ms`` is set longer.
    ``rearm_ramp_s`` 0: with the IISMC's warm start (integral held until To reaches Tr) the
    largest overshoot over nine lockstep re-arms of the 0.1 Hz sine was 1.9 deg without a
    ramp and 2.9, 4.8, 2.2 deg with 1, 2, 4 s ramps (a ramp moves the reference away from the
    measured angle while the tendon is still re-heating through its hysteresis).
    """

    max_stale_cycles: int = field(
        default=3, metadata={"min": 0, "max": 1000,
                             "doc": "bad tracker samples (invalid, out of range or rejected as "
                                    "a jump) held before zero duty"})
    angle_min_deg: float = field(default=-10.0, metadata={"min": -180, "max": 180, "unit": "deg"})
    angle_max_deg: float = field(default=60.0, metadata={"min": -180, "max": 180, "unit": "deg"})
    max_jump_deg: float = field(
        default=10.0, metadata={"exclusive_min": 0, "max": 360, "unit": "deg",
                                "doc": "the most the angle may move between two accepted "
                                       "samples, however long apart (cap on the rate bound)"})
    max_rate_deg_per_s: float = field(
        default=200.0, metadata={"exclusive_min": 0, "max": 1e5, "unit": "deg/s",
                                 "doc": "fastest physical angle rate: a sample further from "
                                        "the last accepted one is rejected"})
    noise_deg: float = field(
        default=1.0, metadata={"min": 0, "max": 90, "unit": "deg",
                               "doc": "tracker noise allowance on top of the rate bound"})
    model_noise_deg: float = field(
        default=3.0, metadata={"min": 0, "max": 90, "unit": "deg",
                               "doc": "model check: how far a sample may be from the angle the "
                                      "controller's model predicts (the angle it used, moved "
                                      "as the observer says) one cycle after an accepted "
                                      "sample; 0: model check off"})
    model_rate_deg_per_s: float = field(
        default=12.5, metadata={"min": 0, "max": 1e4, "unit": "deg/s",
                                "doc": "model check: growth of that tolerance with the time "
                                       "since the last accepted sample"})
    drift_allowance_deg: float = field(
        default=0.5, metadata={"min": 0, "max": 90, "unit": "deg",
                               "doc": "model check (CUSUM): per-cycle innovation tolerated "
                                      "before it accumulates"})
    drift_limit_deg: float = field(
        default=13.0, metadata={"exclusive_min": 0, "max": 360, "unit": "deg",
                                "doc": "model check (CUSUM): accumulated innovation beyond the "
                                       "allowance at which samples are rejected (a walking "
                                       "bias); 13: above the 11.2 deg the model's own error "
                                       "reaches on the lagged plant (docs/control.md)"})
    rebaseline_cycles: int = field(
        default=5, metadata={"min": 1, "max": 1000,
                             "doc": "consecutive mutually consistent samples that make a new "
                                    "baseline (start-up, after a tracker fault)"})
    max_gap_s: float = field(
        default=0.25, metadata={"exclusive_min": 0, "max": HOUR_S, "unit": "s",
                                "doc": "a cycle later than this after the previous one (a host "
                                       "stall) is a fault: zero duty, warm re-arm"})
    temp_obs_max_c: float = field(default=110.0, metadata={"min": 0, "max": 500, "unit": "C"})
    v_max_volts: float = field(default=4.5, metadata={"min": 0, "max": 48, "unit": "V"})
    rearm: Literal["auto", "manual"] = field(
        default="auto", metadata={"doc": "manual: re-arm on SIGUSR1 once the cause cleared"})
    rearm_clear_cycles: int = field(
        default=25, metadata={"min": 1, "max": 100000,
                              "doc": "clean cycles before re-arming"})
    rearm_ramp_s: float = field(
        default=0.0, metadata={"min": 0, "max": HOUR_S, "unit": "s",
                               "doc": "after arming, the reference ramps in from the measured "
                                      "angle over this time (0: none)"})


@dataclass(frozen=True)
class LogConfig:
    folder: str = field(default="logs", metadata={"doc": "relative to the config's folder"})
    name_prefix: str = field(
        default="smactl", metadata={"pattern": r"[A-Za-z0-9._-]{1,64}",
                                    "pattern_doc": "must be 1-64 of A-Z a-z 0-9 . _ - "
                                                   "(a file-name prefix)"})
    flush_period_s: float = field(
        default=1.0, metadata={"exclusive_min": 0, "max": 60, "unit": "s"})
    fsync_period_s: float = field(
        default=5.0, metadata={"min": 0, "max": 600, "unit": "s", "doc": "0: off"})
    compression: Literal["none", "lz4", "zstd"] = "zstd"


@dataclass(frozen=True)
class LiveConfig:
    """The Foxglove WebSocket server of `smactl run` (``controller.runtime.live``): off by
    default; read-only (clients can subscribe, not publish or set anything), so a host other
    than loopback only exposes the telemetry, and the daemon says so at start-up."""

    enabled: bool = field(default=False, metadata={"doc": "serve the run live to Foxglove"})
    host: str = field(default="127.0.0.1", metadata=HOST_RULE)
    port: int = field(default=8765, metadata={"min": 1, "max": 65535})


@dataclass(frozen=True)
class SimConfig:
    """Only `smactl sim` reads this section; the daemon ignores it."""

    plant: str | None = field(default=None, metadata={"doc": "plant YAML; null: shipped"})
    step_s: float = field(default=0.004, metadata={"min": 0.0005, "max": 0.02, "unit": "s"})
    tracker_rate_hz: float = field(
        default=100.0, metadata={"min": 1, "max": 1000, "unit": "Hz"})
    position_noise_m: float = field(default=1.4e-3, metadata={"min": 0, "max": 0.1, "unit": "m"})
    orientation_noise_deg: float = field(
        default=0.0, metadata={"min": 0, "max": 20, "unit": "deg"})
    seed: int = field(default=0, metadata={"min": 0, "max": 2**63 - 1})
    mcu: Literal["virtual", "simavr"] = "virtual"
    board_id: int | None = field(default=None, metadata={
        "min": 1, "max": 0xFFFFFFFE,
        "doc": "the simulated board's IDENT board_id; null: the stand-in's own"})


@dataclass(frozen=True)
class DaemonConfig:
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    mcu: McuConfig = field(default_factory=McuConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    log: LogConfig = field(default_factory=LogConfig)
    live: LiveConfig = field(default_factory=LiveConfig)
    sim: SimConfig = field(default_factory=SimConfig)


@dataclass(frozen=True)
class LoadedConfig:
    """A validated config with its paths resolved, plus what the log stores of it."""

    config: DaemonConfig
    path: pathlib.Path
    text: str  # the YAML as read (attached to the run log)

    @property
    def folder(self) -> pathlib.Path:
        return self.path.parent

    def resolve(self, p: str) -> pathlib.Path:
        q = pathlib.Path(p).expanduser()
        return q if q.is_absolute() else self.folder / q

    @property
    def model_path(self) -> pathlib.Path:
        return resolve_model_path(self.config.controller, self.folder)

    @property
    def log_folder(self) -> pathlib.Path:
        return pathlib.Path(os.path.normpath(self.resolve(self.config.log.folder)))

    @property
    def mcu_port(self) -> str:
        return str(self.resolve(self.config.mcu.port))

    @property
    def plant_path(self) -> pathlib.Path | None:
        p = self.config.sim.plant
        return None if p is None else self.resolve(p)

    def reference(self) -> references.Reference:
        r = self.config.reference
        if r.kind == "csv":
            assert r.csv is not None  # checked at load
            try:
                return references.from_csv(self.resolve(r.csv))
            except UnicodeDecodeError as exc:
                bad = exc.object[exc.start]  # offset within the chunk the reader decoded
                raise ConfigError(f"{self.path}: reference.csv: {self.resolve(r.csv)}: not UTF-8 "
                                  f"text (byte 0x{bad:02x})") from None
            except (OSError, ValueError) as exc:
                raise ConfigError(f"{self.path}: reference.csv: {exc}") from None
        return references.Reference(r.kind, r.freq_hz, r.low_deg, r.high_deg, r.step_time_s)


def _check(cfg: DaemonConfig, source: str) -> None:
    """Cross-field rules the per-field ranges cannot say."""
    s, r = cfg.safety, cfg.reference

    def bad(key: str, why: str) -> ConfigError:
        return ConfigError(f"{source}: {key}: {why}")

    if s.angle_min_deg >= s.angle_max_deg:
        raise bad("safety.angle_min_deg",
                  f"must be < safety.angle_max_deg ({s.angle_min_deg} >= {s.angle_max_deg})")
    if r.low_deg > r.high_deg:
        raise bad("reference.low_deg",
                  f"must be <= reference.high_deg ({r.low_deg} > {r.high_deg})")
    for key, v in (("reference.low_deg", r.low_deg), ("reference.high_deg", r.high_deg)):
        if r.kind != "csv" and not s.angle_min_deg <= v <= s.angle_max_deg:
            raise bad(key, f"{v} lies outside the safety angle range "
                           f"[{s.angle_min_deg}, {s.angle_max_deg}]")
    if r.kind == "csv" and not r.csv:
        raise bad("reference.csv", "required when reference.kind is csv")
    if cfg.tracker.base_device == cfg.tracker.tip_device:
        raise bad("tracker.tip_device", f"must differ from tracker.base_device "
                                        f"({cfg.tracker.tip_device!r})")
    try:
        cfg.tracker.geometry.convention()
    except ValueError as exc:
        raise bad("tracker.geometry", str(exc)) from None
    if cfg.controller.v_max_volts > cfg.mcu.supply_volts:
        raise bad("controller.v_max_volts", f"{cfg.controller.v_max_volts} V exceeds "
                                            f"mcu.supply_volts {cfg.mcu.supply_volts} V")


def _board_id_from_hex(data: dict[str, Any], source: str) -> dict[str, Any]:
    """`mcu.board_id` may be written as a hex string ("0x1a2b3c4d" or "1a2b3c4d"): to int."""
    mcu = data.get("mcu")
    if not (isinstance(mcu, dict) and isinstance(mcu.get("board_id"), str)):
        return data
    text = mcu["board_id"].strip()
    try:
        value = int(text, 16)
    except ValueError:
        raise ConfigError(f"{source}: mcu.board_id: expected an integer or a hex string like "
                          f"0x1a2b3c4d, got {text!r}") from None
    return {**data, "mcu": {**mcu, "board_id": value}}


def parse_daemon_config(data: dict[str, Any], source: str) -> DaemonConfig:
    cfg = from_mapping(DaemonConfig, _board_id_from_hex(data, source), source=source)
    _check(cfg, source)
    return cfg


def load_daemon_config(path: str | pathlib.Path, *, check_files: bool = True) -> LoadedConfig:
    """Read, validate and resolve a daemon config; `ConfigError` names the file and the key.

    With `check_files`, the files it names (the HRNN model for the IISMC, a CSV reference, the
    sim's plant file) must exist.
    """
    p = pathlib.Path(path).expanduser().resolve()
    data, text = load_yaml_and_text(p, allow_empty=False)
    loaded = LoadedConfig(parse_daemon_config(data, str(p)), p, text)
    if check_files:
        cfg = loaded.config
        if cfg.controller.kind == "iismc":
            _require_file(p, "controller.hrnn_model", loaded.model_path)
        if cfg.reference.kind == "csv":
            _check_csv_reference(loaded)
        if loaded.plant_path is not None:
            _require_file(p, "sim.plant", loaded.plant_path)
    return loaded


def _require_file(config: pathlib.Path, key: str, path: pathlib.Path) -> None:
    try:
        if path.is_file():
            return
        why = "not a file" if path.exists() else "file not found"
    except (OSError, ValueError) as exc:  # a name too long, a loop of symlinks, ...
        why = f"cannot use: {getattr(exc, 'strerror', None) or exc}"
    raise ConfigError(f"{config}: {key}: {why}: {path}")


def _check_csv_reference(loaded: LoadedConfig) -> None:
    """A CSV reference must stay inside the safety angle range, as the others must (_check)."""
    ref = loaded.reference()
    s = loaded.config.safety
    if ref.angles_deg is None:
        return
    lo, hi = float(ref.angles_deg.min()), float(ref.angles_deg.max())
    if lo < s.angle_min_deg or hi > s.angle_max_deg:
        raise ConfigError(f"{loaded.path}: reference.csv: angles [{lo:g}, {hi:g}] deg lie outside "
                          f"the safety angle range [{s.angle_min_deg:g}, {s.angle_max_deg:g}]")


def require_writable_log_folder(loaded: LoadedConfig) -> pathlib.Path:
    """Make sure the daemon can write its run log before anything starts; returns the folder.

    The folder is created if missing (the run log would create it a moment later anyway) and a
    temporary file is made and removed in it: a real write catches what a permission check
    cannot (a read-only file system, a name too long, a file where a folder should be).
    ConfigError: ``<file>: log.folder: <path>: not writable (<reason>)``.
    """
    folder = loaded.log_folder
    try:
        if folder.exists() and not folder.is_dir():
            raise NotADirectoryError(f"{folder} is not a folder")
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except (OSError, ValueError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise ConfigError(f"{loaded.path}: log.folder: {folder}: not writable ({why})") from None
    return folder


def with_overrides(loaded: LoadedConfig, **sections: dict[str, Any]) -> LoadedConfig:
    """A copy with some keys of some sections replaced (for the CLI's --duration and tests).

    The result is validated as a file would be (types, ranges, finite numbers, cross-field
    rules), so ``--duration inf`` is the same clear error as ``duration_s: .inf``.
    """
    cfg = loaded.config
    for name, values in sections.items():
        cfg = replace(cfg, **{name: replace(getattr(cfg, name), **values)})
    cfg = check_instance(cfg, str(loaded.path))
    _check(cfg, str(loaded.path))
    return LoadedConfig(cfg, loaded.path, loaded.text)
