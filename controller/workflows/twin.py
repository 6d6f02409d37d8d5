"""Twins: a plant model from identification data, and the one runner of a controller on it.

A twin (``sim.plant.twin``) is what a lab knows of its beam: the identified eq-13 model, the
HRNN trained from its logs and its tracker's noise and latency. :func:`build_twin_from_sim`
commissions one on the simulated bench (a 3.4 V step through the daemon's cycle, h and γ from
its tracker angle and applied volts with the simulated heating curve, the shipped HRNN, the
tracker of config/sim.yaml); :func:`build_twin_from_log` does the same from a logged step run.

:func:`run_on_twin` is the one way a controller runs on a twin, for ``smactl tune`` and for
commissioning's tune stage alike: the reference through the daemon's cycle (safety, duty
quantisation, the in-process MCU) with the limits of a daemon config (default the shipped
config/sim.yaml) and the twin's own tracker (its noise, seed, rate and latency; the tracker's
age limit widened by that latency).
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

from smactl.controller.config.controller_config import (
    DEFAULT_MODEL,
    ControllerConfig,
    build_controller,
)
from smactl.controller.core import defaults, hrnn, references
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal
from smactl.controller.runtime.lockstep import RunResult
from smactl.controller.workflows.simrun import SIM_CONFIG, cycle_config, load_sim_config


def run_on_twin(twin: Any, cfg: ControllerConfig, reference: references.Reference, *,
                config: pathlib.Path = SIM_CONFIG,
                controller_model: hrnn.HrnnModel | None = None,
                periods: float = 2.0, angle_error: Any = None) -> RunResult:
    """``periods`` of ``reference`` with the controller ``cfg`` (its HRNN: ``controller_model``,
    else the twin's) on ``twin``'s plant (module docstring); ``angle_error``
    (``sim.plant.twin.AngleError``) makes the plant's angle model differ from the twin's HRNN
    (tuning over an ensemble, ``controller.workflows.ensemble``)."""
    from smactl.controller.runtime.clock import SimClock
    from smactl.controller.runtime.lockstep import LockstepDevices, run_lockstep
    from smactl.sim.devices.inprocess_mcu import InProcessMcu
    from smactl.sim.devices.tracker_model import SimTracker, TrackerModel
    from smactl.sim.devices.virtual_mcu import McuModel
    from smactl.sim.plant.twin import TwinPlant

    loaded = load_sim_config(config)
    c = loaded.config
    geo = c.tracker.geometry
    tw = twin.config.tracker
    clock = SimClock(wall_epoch_ns=0)
    model = TrackerModel(
        length_m=geo.length_m or defaults.ACTIVE_LENGTH_M, tangent_axis=geo.tangent_axis,
        normal_axis=geo.normal_axis or (0.0, 0.0, 1.0), position_noise_m=tw.position_noise_m,
        orientation_noise_deg=tw.orientation_noise_deg, seed=tw.seed)
    tracker = SimTracker(model, clock.now, sample_period_s=1.0 / tw.rate_hz,
                         latency_s=tw.latency_s, max_age_s=c.tracker.max_age_s + tw.latency_s)
    mcu = InProcessMcu(McuModel(now_s=clock.now()), clock.now,
                       watchdog_timeout_ms=c.mcu.command_timeout_ms)
    devs = LockstepDevices(TwinPlant(twin.config.thermal, twin.model, angle_error), tracker,
                           mcu, clock)
    ctrl = build_controller(cfg, model=controller_model or twin.model)
    return run_lockstep(cycle_config(loaded, ctrl, reference), devs,
                        periods * reference.period_s, 1.0 / c.loop.rate_hz)


def twin_config_of(thermal: ThermalModel | TwoNodeThermal, model_path: str | pathlib.Path,
                   tracker: Any, source: str = "") -> Any:
    """The twin config (``sim.plant.twin.TwinConfig``) of an identified model — eq 13, or the
    two-node model as ``thermal.sleeve`` (``sim.plant.twin.twin_thermal``) — an HRNN file and
    a tracker (``TwinTracker``)."""
    from smactl.sim.plant.twin import TwinConfig, twin_thermal

    return TwinConfig(twin_thermal(thermal), str(model_path), tracker, source=source)


def twin_of(thermal: ThermalModel | TwoNodeThermal, model_path: str | pathlib.Path,
            tracker: Any) -> Any:
    """An in-memory twin (``sim.plant.twin.Twin``) of an identified model (eq 13 or two
    nodes), an HRNN file and a tracker (``TwinTracker``); the model comes from the workflows'
    cache."""
    from smactl.controller.workflows.models import load_model
    from smactl.sim.plant.twin import Twin

    return Twin(twin_config_of(thermal, model_path, tracker), load_model(model_path),
                str(model_path))


def tracker_of_sim_config(latency_s: float, config: pathlib.Path = SIM_CONFIG) -> Any:
    """The tracker of a daemon config's ``sim`` section (noise, rate) with ``latency_s``."""
    from smactl.sim.plant.twin import TwinTracker

    sc = load_sim_config(config).config.sim
    return TwinTracker(latency_s, sc.position_noise_m, sc.orientation_noise_deg,
                       sc.tracker_rate_hz)


def write_twin(out: pathlib.Path, cfg: Any, twin_yaml: Any = None) -> Any:
    """Write the twin config ``cfg`` to ``out``; returns ``cfg``."""
    if twin_yaml is None:
        from smactl.sim.plant.twin import twin_yaml
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("# smactl twin: a plant model from identification data (sim/plant/twin.py)\n"
                   + twin_yaml(cfg))
    return cfg


def _rel(path: pathlib.Path, folder: pathlib.Path) -> str:
    """``path`` relative to ``folder`` when it lies inside it, else absolute."""
    try:
        return str(path.resolve().relative_to(folder.resolve()))
    except ValueError:
        return str(path.resolve())


def build_twin_from_sim(out: pathlib.Path, latency_s: float = 0.0,
                        model_path: pathlib.Path = DEFAULT_MODEL, volts: float = 3.4,
                        seed: int = 0) -> Any:
    """Commission a twin on the simulated bench (module docstring); writes ``out``."""
    from smactl.controller.core.openloop import StepProfile
    from smactl.controller.ident.identification import identify_step
    from smactl.controller.workflows.identify import run_sim, sim_heating_curve
    from smactl.sim.plant.twin import TwinConfig, TwinThermal

    res, _ = run_sim(StepProfile(volts, 20.0, 20.0), seed=seed)
    ok = np.isfinite(res.measured_deg)
    t_inf = defaults.T_INF_C
    ident = identify_step(res.time_s[ok], res.volts[ok], res.measured_deg[ok], t_inf_c=t_inf,
                          branch=sim_heating_curve())
    if ident.gamma_k_per_s_v2 is None:
        raise ValueError("the step run gave no γ")
    return write_twin(out, TwinConfig(
        TwinThermal(ident.h_per_s, ident.gamma_k_per_s_v2, t_inf),
        _rel(model_path, out.parent), tracker_of_sim_config(latency_s),
        source=(f"smactl twin --from-sim: {volts:g} V step (seed {seed}) on the simulated plant"
                f" through the daemon's cycle, h by {ident.h_method}, γ by eq 26 with the"
                f" simulated heating curve; HRNN {model_path.name}"
                f" ({hrnn.load(model_path).training.get('source', '?')}); tracker noise of"
                f" config/sim.yaml, latency {latency_s * 1e3:g} ms")))


def build_twin_from_log(out: pathlib.Path, log: pathlib.Path, model_path: pathlib.Path,
                        heating_curve: pathlib.Path | None, latency_s: float,
                        t_inf_c: float) -> Any:
    """A twin from a logged step run (``smactl identify step``); writes ``out``."""
    from smactl.controller.workflows.identify import analyse_step, load_heating_curve
    from smactl.sim.plant.twin import TwinConfig, TwinThermal

    branch = load_heating_curve(heating_curve) if heating_curve else None
    ident = analyse_step(log, branch, t_inf_c)
    if ident.gamma_k_per_s_v2 is None:
        raise ValueError(f"{log}: γ needs the heating curve (--heating-curve CSV)")
    return write_twin(out, TwinConfig(
        TwinThermal(ident.h_per_s, ident.gamma_k_per_s_v2, t_inf_c),
        _rel(model_path, out.parent), tracker_of_sim_config(latency_s),
        source=f"smactl twin --from-log {log}: h by {ident.h_method}, γ by eq 26"))
