"""HRNN datasets from logged excitation runs (``smactl train LOG…``).

Logs are read by the one reader, ``controller.runlog.reader.read_run`` (re-exported here with
``LoggedRun``); lockstep and daemon runs are written by the one writer
(``controller.runlog.cyclelog``).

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
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from controller.config.configfile import from_mapping
from controller.core.thermal import ThermalModel
from controller.ident.hrnn_train import Dataset
from controller.runlog.reader import LoggedRun, read_run
from controller.runlog.schema import CONFIG_ATTACHMENT

__all__ = ["LoggedRun", "controller_config_yaml", "datasets_from_logs", "read_run"]

FloatArray = np.ndarray


# --- writing ---------------------------------------------------------------------------------


def controller_config_yaml(cfg: Any, extra: Mapping[str, Any] | None = None) -> str:
    """YAML text with a ``controller:`` section from a ControllerConfig (what replay reads)."""
    data: dict[str, Any] = {"controller": dataclasses.asdict(cfg)}
    data.update(extra or {})
    return yaml.safe_dump(data, sort_keys=False)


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
    if any(run.safety):
        # a run through the cycle: the dataset starts where the profile did (the first cycle
        # only arms the supervisor; the controller does not run in it)
        ran = np.flatnonzero(np.isfinite(run.used_deg))
        if ran.size and ran[0] > 0:
            run = _from(run, int(ran[0]))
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


def _from(run: LoggedRun, k: int) -> LoggedRun:
    """The run from cycle index ``k`` on (arrays only; what datasets use)."""
    return dataclasses.replace(
        run, cycle=run.cycle[k:], t_s=run.t_s[k:], measured_deg=run.measured_deg[k:],
        used_deg=run.used_deg[k:], reference_deg=run.reference_deg[k:], volts=run.volts[k:],
        requested_volts=run.requested_volts[k:], true_c=run.true_c[k:],
        observed_c=run.observed_c[k:])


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
