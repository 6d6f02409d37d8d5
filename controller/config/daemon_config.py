"""The daemon's config file (`smactl run --config FILE`, `smactl sim --config FILE`).

One YAML file, validated by `controller.config.configfile` before anything starts: an unknown key, a
wrong type or an out-of-range value is a `ConfigError` whose message starts with
``"<file>: <dotted.key>: "``. Relative paths (the HRNN model, a CSV reference, the log folder,
the sim's plant file, the MCU port) resolve against the config file's folder; one exception: a
shipped default (the package data, not a user's copy) puts its logs in $SMACTL_LOG_DIR or
./logs, and no log folder may lie inside the installed package (`controller.config.shipped`).

Each room owns its section (Klipper's way): one dataclass and one ``from_mapping(mapping,
path)`` beside the code that uses it, built on `controller.config.configfile`'s checks. This
module only composes them (:data:`SECTIONS`) and checks the rules across sections:

    controller  controller.config.controller_config   the controller's kind, gains and model
    tracker     drivers.tracker.config                the tracker driver and the beam geometry
    mcu         drivers.mcu.config                    the serial link to the MCU
    safety      controller.runtime.safety_config      the supervisor and the measurement filter
    log         controller.runlog.config              the run log
    reference, loop, live, sim                        the daemon's own (below)

Sections (every key optional; defaults in the owners' dataclasses, the shipped examples are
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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

from smactl.controller.config import configfile, controller_config, shipped
from smactl.controller.config.configfile import (
    DAY_S,
    HOST_RULE,
    HOUR_S,
    ConfigError,
    load_yaml_and_text,
    to_mapping,
)
from smactl.controller.config.controller_config import (
    ControllerConfig,
    needs_model,
    resolve_model_b_path,
    resolve_model_path,
)
from smactl.controller.core import references, registry
from smactl.controller.runlog import config as log_config
from smactl.controller.runlog.config import LogConfig
from smactl.controller.runtime import safety_config
from smactl.controller.runtime.safety_config import SafetyConfig
from smactl.drivers.mcu import config as mcu_config
from smactl.drivers.mcu.config import McuConfig
from smactl.drivers.tracker import config as tracker_config
from smactl.drivers.tracker.config import GeometryConfig, TrackerConfig

__all__ = [
    "ConfigError",
    "DaemonConfig",
    "GeometryConfig",
    "LoadedConfig",
    "LogConfig",
    "McuConfig",
    "SafetyConfig",
    "TrackerConfig",
    "load_daemon_config",
    "require_writable_log_folder",
]

# A run lasts at most 30 days (project decision, as the time bounds in configfile).
MAX_RUN_S = 30 * DAY_S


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
    start_within_deg: float = field(
        default=0.0, metadata={"min": 0, "max": 90, "unit": "deg",
                               "doc": "> 0: hold the reference's start until the beam is "
                                      "within this of it, then start its clock (0: off)"})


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


def reference_from_mapping(mapping: Mapping[str, Any], path: str) -> ReferenceConfig:
    """The validated ``reference:`` section (the daemon's own); ``ConfigError`` naming the key."""
    r = configfile.from_mapping(ReferenceConfig, mapping, source=path, prefix="reference")
    if r.low_deg > r.high_deg:
        raise ConfigError(f"{path}: reference.low_deg: must be <= reference.high_deg "
                          f"({r.low_deg} > {r.high_deg})")
    if r.kind == "csv" and not r.csv:
        raise ConfigError(f"{path}: reference.csv: required when reference.kind is csv")
    return r


def loop_from_mapping(mapping: Mapping[str, Any], path: str) -> LoopConfig:
    """The validated ``loop:`` section (the daemon's own)."""
    return configfile.from_mapping(LoopConfig, mapping, source=path, prefix="loop")


def live_from_mapping(mapping: Mapping[str, Any], path: str) -> LiveConfig:
    """The validated ``live:`` section (the daemon's Foxglove server)."""
    return configfile.from_mapping(LiveConfig, mapping, source=path, prefix="live")


def sim_from_mapping(mapping: Mapping[str, Any], path: str) -> SimConfig:
    """The validated ``sim:`` section (read by `smactl sim` only). It stays here, not in sim/:
    the daemon's config may not import the simulator, which sits above it."""
    return configfile.from_mapping(SimConfig, mapping, source=path, prefix="sim")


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


#: Each section's owner: its ``from_mapping(mapping, path)`` validates it and names the key in
#: every error. The order is DaemonConfig's (the order errors are found in).
SECTIONS: Mapping[str, Callable[[Mapping[str, Any], str], Any]] = {
    "controller": controller_config.from_mapping,
    "reference": reference_from_mapping,
    "loop": loop_from_mapping,
    "tracker": tracker_config.from_mapping,
    "mcu": mcu_config.from_mapping,
    "safety": safety_config.from_mapping,
    "log": log_config.from_mapping,
    "live": live_from_mapping,
    "sim": sim_from_mapping,
}
assert list(SECTIONS) == [f.name for f in fields(DaemonConfig)]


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
        """log.folder as an absolute path: relative to the config's folder, except in a shipped
        default, whose relative folder is $SMACTL_LOG_DIR or ./logs (controller.config.shipped
        says why)."""
        folder = pathlib.Path(self.config.log.folder).expanduser()
        if not folder.is_absolute() and shipped.is_shipped(self.path):
            return shipped.shipped_log_folder()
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
    """Rules across sections (each section checks its own when it is read)."""
    s, r = cfg.safety, cfg.reference

    def bad(key: str, why: str) -> ConfigError:
        return ConfigError(f"{source}: {key}: {why}")

    for key, v in (("reference.low_deg", r.low_deg), ("reference.high_deg", r.high_deg)):
        if r.kind != "csv" and not s.angle_min_deg <= v <= s.angle_max_deg:
            raise bad(key, f"{v} lies outside the safety angle range "
                           f"[{s.angle_min_deg}, {s.angle_max_deg}]")
    if cfg.controller.v_max_volts > cfg.mcu.supply_volts:
        raise bad("controller.v_max_volts", f"{cfg.controller.v_max_volts} V exceeds "
                                            f"mcu.supply_volts {cfg.mcu.supply_volts} V")


def parse_daemon_config(data: Mapping[str, Any], source: str) -> DaemonConfig:
    """Compose the sections: each is read by its owner (:data:`SECTIONS`); an absent section,
    or one written with nothing under it (YAML null), is all defaults."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: <top level>: expected a mapping, got {type(data).__name__}")
    configfile.check_keys(data, list(SECTIONS), source=source)
    cfg = DaemonConfig(**{
        name: read({} if data[name] is None else data[name], source)
        for name, read in SECTIONS.items() if name in data
    })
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
        if needs_model(cfg.controller):
            _require_file(p, "controller.hrnn_model", loaded.model_path)
        model_b = resolve_model_b_path(cfg.controller, p.parent)
        if model_b is not None:  # a tendon pair's tendon B
            e = registry.entry(cfg.controller.kind)
            _require_file(p, f"controller.{e.section}.{e.model_b}", model_b)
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
    package = shipped.inside_package(folder)
    if package is not None:
        raise ConfigError(f"{loaded.path}: log.folder: {folder}: inside the installed smactl "
                          f"package ({package}); copy the configs out with `smactl init DIR` "
                          f"or set ${shipped.LOG_DIR_ENV}")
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

    The result is validated as a file would be (types, ranges, finite numbers, each section's
    rules and the rules across them), so ``--duration inf`` is the same clear error as
    ``duration_s: .inf``.
    """
    cfg = loaded.config
    for name, values in sections.items():
        cfg = replace(cfg, **{name: replace(getattr(cfg, name), **values)})
    cfg = parse_daemon_config(to_mapping(cfg), str(loaded.path))
    return LoadedConfig(cfg, loaded.path, loaded.text)
