"""HRNN datasets from logged excitation runs (``smactl train LOG…``).

Logs are read by the one reader, ``controller.runlog.reader.read_run`` (re-exported here with
``LoggedRun``); lockstep and daemon runs are written by the one writer
(``controller.runtime.cyclelog``).

Datasets (:func:`datasets_from_logs`): the HRNN maps temperature to angle (paper 2.8). The angle
is ``/angle measured_deg``. The temperature is

- ``/temperature true_c`` when every cycle has it (simulated runs: the plant's true temperature);
- otherwise (or always, with ``temperature="eq13"``: what a hardware log gives, and what
  ``smactl commission`` uses on the simulator too) the temperature **computed with eq 13 from the
  logged voltage** (the paper's experimental procedure, 2.9: "SMA tendon temperature was
  calculated using (13)"), starting at T∞ (the run must start cold).

No silent defaults for identified quantities: eq 13 needs h, γ and T∞, and they are taken from
the ``thermal`` argument (``smactl train --thermal h,gamma,t_inf``) or else from the log's config
attachment (``controller.thermal``); when neither has them the dataset is refused with an error
that says how to supply them — never the paper's values behind the user's back. The values used
are in :class:`LoggedDataset` (``thermal``, ``thermal_source``) and in :func:`describe_sources`.
The HRNN must be trained on temperatures computed with the *same* h, γ the controller uses
(its ``controller.thermal``): the temperature axis is then consistent between the two, whatever
the true scale (``controller.ident.commission``, "γ without a heating curve").

Which log is for testing: a log marked ``excitation: test`` — in its ``run`` metadata (lockstep
runs) or in its ``excitation.yaml`` attachment (:data:`EXCITATION_ATTACHMENT`, which the daemon
path ``smactl identify excite --config`` attaches, since the daemon writes its own ``run``
metadata); the others train. With several logs and none marked, the last one tests.
One log alone is split at the cold rest (0 V, angle near its minimum)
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

from smactl.controller.config.configfile import from_mapping
from smactl.controller.core.eq13 import eq13_temperature
from smactl.controller.core.hrnn import Dataset
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal
from smactl.controller.runlog.mcapread import read_attachment
from smactl.controller.runlog.reader import LoggedRun, read_run
from smactl.controller.runlog.schema import CONFIG_ATTACHMENT

__all__ = ["EXCITATION_ATTACHMENT", "LoggedRun", "ThermalModelMissingError",
           "controller_config_yaml", "datasets_from_logs", "eq13_temperature", "read_run"]

EXCITATION_ATTACHMENT = "excitation.yaml"  # {excitation: train|test, profile: name}
TEMPERATURE_SOURCES = ("auto", "eq13")


class ThermalModelMissingError(ValueError):
    """Eq 13 needs h, γ, T∞ and neither the caller nor the log's config gave them."""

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
    thermal: ThermalModel | TwoNodeThermal | None = None  # the eq-13 model used (None for true_c)
    thermal_source: str = ""  # "given" (command line / caller) or "<log>:config.yaml"


def thermal_model_of(run: LoggedRun) -> ThermalModel | None:
    """The config attachment's ``controller.thermal`` (validated), or None when it has none."""
    cfg = run.config()
    section = (cfg or {}).get("controller") or {}
    thermal = section.get("thermal") if isinstance(section, dict) else None
    if thermal is None:
        return None
    return from_mapping(ThermalModel, thermal, source=f"{run.path}:{CONFIG_ATTACHMENT}",
                        prefix="controller.thermal")


def format_thermal(th: ThermalModel | TwoNodeThermal) -> str:
    if isinstance(th, TwoNodeThermal):
        return (f"two nodes: h_ws = {th.h_ws_per_s:.4g} 1/s, μ = {th.mu:.4g}, h_sa = "
                f"{th.h_sa_per_s:.4g} 1/s, γ_w = {th.gamma_w_k_per_s_v2:.4g} K/(s V²), "
                f"T∞ = {th.t_inf_c:.4g} °C (lag {th.lag_s:.2f} s)")
    return (f"h = {th.h_per_s:.4g} 1/s, γ = {th.gamma_k_per_s_v2:.4g} K/(s V²), "
            f"T∞ = {th.t_inf_c:.4g} °C")


def excitation_role(run: LoggedRun) -> str:
    """"train", "test" or "": the run metadata's ``excitation``, else the attachment's."""
    role = run.metadata.get("run", {}).get("excitation", "")
    if role not in ("train", "test"):
        raw = read_attachment(run.path, EXCITATION_ATTACHMENT)
        if raw is not None:
            try:
                data = yaml.safe_load(raw.decode("utf-8", errors="replace"))
            except yaml.YAMLError:
                data = None
            role = data.get("excitation", "") if isinstance(data, dict) else ""
    return role if role in ("train", "test") else ""


def dataset_from_log(path: str | os.PathLike[str],
                     thermal: ThermalModel | TwoNodeThermal | None = None,
                     temperature: str = "auto", tendon: str | None = None) -> LoggedDataset:
    """One log's (temperature, angle) sequence (module docstring); ValueError if the channels
    are missing, :class:`ThermalModelMissingError` if eq 13 is needed and no thermal model is known.
    ``thermal`` (the caller's, e.g. ``--thermal``) wins over the log's config. ``tendon``
    (``"a"``/``"b"``): one tendon of a pair's run (``LoggedRun.tendon``: its voltage and
    temperature, the bend towards it); tendon B's eq-13 temperature needs ``thermal``."""
    if temperature not in TEMPERATURE_SOURCES:
        raise ValueError(f"temperature must be one of {TEMPERATURE_SOURCES}, got {temperature!r}")
    run = read_run(path)
    if tendon is not None:
        run = run.tendon(tendon)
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
    role = excitation_role(run)
    if temperature == "auto" and np.all(np.isfinite(run.true_c)):
        return LoggedDataset(Dataset(np.asarray(run.true_c, float), np.asarray(angle, float)),
                             run.path, "true_c", role)
    if not (np.all(np.isfinite(run.volts)) and np.all(np.isfinite(run.t_s))):
        raise ValueError(
            f"{run.path}: no /temperature true_c, and /control volts or /angle t_s are "
            "missing, so the eq-13 temperature cannot be computed")
    if np.any(np.diff(run.t_s) <= 0):
        raise ValueError(f"{run.path}: /angle t_s is not strictly increasing")
    th, th_src = thermal, "given"
    if th is None and tendon != "b":  # the config's controller.thermal is tendon A's
        th, th_src = thermal_model_of(run), f"{run.path}:{CONFIG_ATTACHMENT}"
    if th is None:
        raise ThermalModelMissingError(
            f"{run.path}: the temperature must be computed with eq 13, but the log's config "
            "has no controller.thermal section and no thermal model was given; identify it "
            "(smactl identify step ..., or smactl commission) and pass it as "
            "--thermal h,gamma,t_inf (e.g. --thermal 0.637,2.47,20)")
    temp = eq13_temperature(run.t_s, run.volts, th)
    return LoggedDataset(Dataset(np.asarray(temp, float), np.asarray(angle, float)),
                         run.path, "eq13", role, th, th_src)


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
    thermal: ThermalModel | TwoNodeThermal | None = None,
    temperature: str = "auto",
    tendon: str | None = None,
) -> tuple[Dataset, Dataset]:
    """(training, testing) datasets from logged excitation runs (module docstring); ``tendon``:
    one tendon of a pair's runs (:func:`dataset_from_log`)."""
    logged = [dataset_from_log(p, thermal, temperature, tendon) for p in paths]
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


def describe_sources(paths: Iterable[str | os.PathLike[str]],
                     thermal: ThermalModel | TwoNodeThermal | None = None,
                     temperature: str = "auto", tendon: str | None = None) -> list[str]:
    """One line per log: its role and which temperature it gives, with the eq-13 values."""
    out = []
    for p in paths:
        d = dataset_from_log(p, thermal, temperature, tendon)
        src = d.temperature_source
        if d.thermal is not None:
            src += f" ({format_thermal(d.thermal)}; from {d.thermal_source})"
        out.append(f"{d.path}: {d.dataset.temp_c.size} samples, role {d.role or 'unmarked'}, "
                   f"temperature from {src}")
    return out
