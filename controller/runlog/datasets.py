"""Logged runs ↔ arrays: read a run log into per-cycle arrays, write a lockstep run to a log,
and build HRNN datasets from logged excitation runs (``smactl train LOG…``).

Reading (:func:`read_run`) works on any run log with the daemon's channels (``Topics``): the
``/angle``, ``/control`` and ``/temperature`` messages are matched by their ``cycle`` field.
The angle the controller saw is ``/angle used_deg`` when the daemon logged it (the safety filter
may hold a sample), else ``measured_deg`` (lockstep logs: the held measurement). The voltage the
controller asked for is ``/control requested_volts`` when logged (the daemon: before the safety
supervisor), else ``volts``.

Datasets (:func:`datasets_from_logs`): the HRNN maps temperature to angle (paper 2.8). The angle
is ``/angle measured_deg``. The temperature is

- ``/temperature true_c`` when every cycle has it (simulated runs: the plant's true temperature);
- otherwise the temperature **computed with eq 13 from the logged voltage** (the paper's
  experimental procedure, 2.9: "SMA tendon temperature was calculated using (13)"), starting at
  T∞ (the run must start cold), with the thermal model of the log's config attachment
  (``controller.core.thermal``) or the paper's defaults. :class:`LoggedDataset` says which was used.

Which log is for testing: a log whose ``run`` metadata has ``excitation: test`` (written by
``smactl identify excite --which test``); the others train. With several logs and none marked,
the last one tests. One log alone is split at the cold rest (0 V, angle near its minimum)
nearest to 60 % of the run, so that the testing part starts, as the network does, from cold.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from controller.config.configfile import ConfigError, from_mapping, parse_yaml
from controller.core import hrnn
from controller.core.thermal import ThermalModel
from controller.ident.hrnn_train import Dataset
from controller.runlog.mcaplog import RunLogger, info, read_attachment, read_messages
from controller.runlog.schema import CONFIG_ATTACHMENT, Topics
from controller.runtime.clock import SimClock
from controller.runtime.lockstep import RunResult

FloatArray = np.ndarray


@dataclass(frozen=True)
class LoggedRun:
    """One run log as per-cycle arrays (NaN where a value was not logged or was null)."""

    path: str
    cycle: np.ndarray  # int
    t_s: FloatArray
    measured_deg: FloatArray  # /angle measured_deg
    used_deg: FloatArray  # what the controller saw (used_deg, else measured_deg)
    reference_deg: FloatArray
    volts: FloatArray  # /control volts (applied)
    requested_volts: FloatArray  # the controller's output (requested_volts, else volts)
    true_c: FloatArray  # /temperature true_c (simulation)
    observed_c: FloatArray
    controller: str  # /control controller of the first cycle ("" if absent)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    config_text: str | None = None

    @property
    def n(self) -> int:
        return int(self.t_s.size)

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


def _num(v: Any) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def read_run(path: str | os.PathLike[str]) -> LoggedRun:
    """Read a run log's angle, control and temperature channels into arrays (by cycle).

    Raises ValueError naming the file if it has no /angle or no /control messages.
    """
    p = pathlib.Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    rows: dict[str, dict[int, dict[str, Any]]] = {
        Topics.ANGLE: {}, Topics.CONTROL: {}, Topics.TEMPERATURE: {},
    }
    for topic, _t_ns, payload in read_messages(p, rows):
        c = payload.get("cycle")
        if isinstance(c, int) and not payload.get("final"):
            rows[topic].setdefault(c, payload)
    for topic in (Topics.ANGLE, Topics.CONTROL):
        if not rows[topic]:
            raise ValueError(f"{p}: no {topic} messages with a cycle number: not a run log")
    cycles = np.array(sorted(set(rows[Topics.ANGLE]) & set(rows[Topics.CONTROL])), dtype=int)
    if cycles.size == 0:
        raise ValueError(f"{p}: the /angle and /control messages share no cycle")

    def col(topic: str, key: str, fallback: str | None = None) -> FloatArray:
        out = np.full(cycles.size, math.nan)
        for i, c in enumerate(cycles.tolist()):
            row = rows[topic].get(c)
            if row is None:
                continue
            if key in row:
                out[i] = _num(row[key])
            elif fallback is not None:
                out[i] = _num(row.get(fallback))
        return out

    first = rows[Topics.CONTROL][int(cycles[0])]
    cfg = read_attachment(p, CONFIG_ATTACHMENT)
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
    )


# --- writing ---------------------------------------------------------------------------------


def controller_config_yaml(cfg: Any, extra: Mapping[str, Any] | None = None) -> str:
    """YAML text with a ``controller:`` section from a ControllerConfig (what replay reads)."""
    data: dict[str, Any] = {"controller": dataclasses.asdict(cfg)}
    data.update(extra or {})
    return yaml.safe_dump(data, sort_keys=False)


def write_lockstep_log(
    result: RunResult,
    folder: str | os.PathLike[str],
    *,
    name_prefix: str,
    config_yaml: str | None = None,
    model: hrnn.HrnnModel | None = None,
    metadata: Mapping[str, Any] | None = None,
    wall_epoch_ns: int | None = None,
    compression: str = "zstd",
) -> pathlib.Path:
    """Write a lockstep run to MCAP on a simulated clock, with the daemon's channels.

    ``/angle`` measured_deg is the (held) measurement the controller saw; ``/temperature``
    true_c the plant's temperature; ``/control`` volts the command. The config YAML and the HRNN
    model are attached when given, so that the log alone replays the run.
    """
    clock = SimClock(wall_epoch_ns=time.time_ns() if wall_epoch_ns is None else wall_epoch_ns)
    logger = RunLogger(folder, name_prefix=name_prefix, clock=clock, fsync_period_s=None,
                       compression=compression)
    try:
        if config_yaml is not None:
            logger.attach_config(config_yaml)
        if model is not None:
            logger.attach_model(hrnn.to_dict(model))
        if metadata:
            logger.metadata("run", {k: str(v) for k, v in metadata.items()})
        d = result.diagnostics

        def at(key: str, q: int) -> float | None:
            return float(d[key][q]) if key in d else None

        for q, t in enumerate(result.time_s.tolist()):
            clock.sleep_until(t)
            ns = clock.wall_time_ns()
            base = {"t_s": t, "cycle": q}
            logger.log(Topics.ANGLE, {**base, "measured_deg": float(result.measured_deg[q]),
                                      "reference_deg": float(result.reference_deg[q]),
                                      "valid": True}, ns, q)
            logger.log(Topics.TEMPERATURE, {**base, "observed_c": at("temp_obs_c", q),
                                            "reference_c": at("temp_ref_c", q),
                                            "true_c": float(result.temp_true_c[q])}, ns, q)
            control = {**base, "u_eq": at("u_eq", q), "u_sw": at("u_sw", q), "s": at("s", q),
                       "u": at("u", q), "volts": float(result.volts[q]), "duty": None,
                       "controller": result.controller}
            if "phase" in d:
                control["phase"] = at("phase", q)
            logger.log(Topics.CONTROL, control, ns, q)
    finally:
        logger.close()
    return logger.path


# --- datasets --------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoggedDataset:
    dataset: Dataset
    path: str
    temperature_source: str  # "true_c" or "eq13"
    role: str  # "train", "test" or "" (unmarked)


def thermal_model_of(run: LoggedRun) -> ThermalModel:
    """The config attachment's ``controller.core.thermal``, or the paper's defaults."""
    cfg = run.config()
    section = (cfg or {}).get("controller") or {}
    thermal = section.get("thermal") if isinstance(section, dict) else None
    if thermal is None:
        return ThermalModel()
    return from_mapping(ThermalModel, thermal, source=f"{run.path}:{CONFIG_ATTACHMENT}",
                        prefix="controller.core.thermal")


def eq13_temperature(
    t_s: FloatArray, volts: FloatArray, thermal: ThermalModel
) -> FloatArray:
    """Eq 13 integrated exactly under zero-order hold from T∞: T[k] at t_k, V[k] held to t_k+1."""
    temp = np.empty(t_s.size)
    temp[0] = thermal.t_inf_c
    for k in range(1, t_s.size):
        temp[k] = thermal.step_exact(float(temp[k - 1]), float(volts[k - 1]),
                                     float(t_s[k] - t_s[k - 1]))
    return temp


def dataset_from_log(path: str | os.PathLike[str]) -> LoggedDataset:
    """One log's (temperature, angle) sequence; ValueError if the channels are missing."""
    run = read_run(path)
    angle = run.measured_deg
    if not np.all(np.isfinite(angle)):
        bad = int(np.count_nonzero(~np.isfinite(angle)))
        raise ValueError(f"{run.path}: /angle measured_deg is missing or null in {bad} of "
                         f"{run.n} cycles")
    if np.all(np.isfinite(run.true_c)):
        temp, source = run.true_c, "true_c"
    else:
        if not (np.all(np.isfinite(run.volts)) and np.all(np.isfinite(run.t_s))):
            raise ValueError(
                f"{run.path}: no /temperature true_c, and /control volts or /angle t_s are "
                "missing, so the eq-13 temperature cannot be computed")
        if np.any(np.diff(run.t_s) <= 0):
            raise ValueError(f"{run.path}: /angle t_s is not strictly increasing")
        temp, source = eq13_temperature(run.t_s, run.volts, thermal_model_of(run)), "eq13"
    role = run.metadata.get("run", {}).get("excitation", "")
    return LoggedDataset(Dataset(np.asarray(temp, float), np.asarray(angle, float)),
                         run.path, source, role if role in ("train", "test") else "")


def _concat(parts: Sequence[Dataset]) -> Dataset:
    return Dataset(np.concatenate([d.temp_c for d in parts]),
                   np.concatenate([d.angle_deg for d in parts]))


def split_index(temp_c: FloatArray, angle_deg: FloatArray, fraction: float = 0.6) -> int:
    """Index of the cold rest (T near its minimum, angle near its minimum) nearest to
    ``fraction`` of the run; ``fraction`` of the run if there is none."""
    n = temp_c.size
    target = round(fraction * n)
    cold = (temp_c <= temp_c.min() + 1.0) & (angle_deg <= angle_deg.min() + 0.5)
    cand = np.flatnonzero(cold)
    cand = cand[(cand >= n // 5) & (cand <= n - n // 5)]
    if cand.size == 0:
        return target
    return int(cand[np.argmin(np.abs(cand - target))])


def datasets_from_logs(
    paths: Iterable[str | os.PathLike[str]],
) -> tuple[Dataset, Dataset]:
    """(training, testing) datasets from logged excitation runs (module docstring)."""
    logged = [dataset_from_log(p) for p in paths]
    if not logged:
        raise ValueError("datasets_from_logs: no logs given")
    if len(logged) == 1:
        d = logged[0].dataset
        k = split_index(d.temp_c, d.angle_deg)
        if k < 2 or d.temp_c.size - k < 2:
            raise ValueError(f"{logged[0].path}: too few samples ({d.temp_c.size}) to split")
        return (Dataset(d.temp_c[:k], d.angle_deg[:k]), Dataset(d.temp_c[k:], d.angle_deg[k:]))
    test = [x for x in logged if x.role == "test"]
    if not test:
        test = [logged[-1]]
    train = [x for x in logged if all(x is not y for y in test)]
    if not train:
        raise ValueError("datasets_from_logs: every log is marked as a testing run; give a "
                         "training run too (smactl identify excite --which train)")
    return _concat([x.dataset for x in train]), _concat([x.dataset for x in test])


def describe_sources(paths: Iterable[str | os.PathLike[str]]) -> list[str]:
    """One line per log: its role and which temperature it gives (for reports)."""
    out = []
    for p in paths:
        d = dataset_from_log(p)
        out.append(f"{d.path}: {d.dataset.temp_c.size} samples, role {d.role or 'unmarked'}, "
                   f"temperature from {d.temperature_source}")
    return out
