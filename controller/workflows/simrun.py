"""Lockstep runs: the one cycle composed with the simulated devices of sim/.

The workflows (reproduce, identify … --sim, commission --sim), ``smactl demo``, the
benchmarks and the test fixtures run here: the daemon's cycle (``controller.runtime.cycle``)
with the HEM plant, the in-process tracker (``sim.devices.tracker_model``) and the in-process
MCU port (``sim.devices.inprocess_mcu`` over the virtual MCU's firmware model), on a
``SimClock``.

The devices are set up from a daemon config, by default ``config/sim.yaml`` — the file
``smactl sim`` and ``smactl run`` read for the simulated bench — so a lockstep run sees what the
daemon sees there: its ``safety`` limits, ``mcu.supply_volts`` and ``command_timeout_ms``,
``tracker.max_age_s`` and ``tracker.geometry``, and the ``sim`` section's tracker rate, position
and orientation noise and seed (config/sim.yaml: 100 Hz, 1.4 mm, 0.1°, seed 0). ``noise`` scales
the tracker's noise (1: the config's, 0: none; a documented option for comparisons, never the
default). It imports sim/ lazily, inside functions.

Any plant: ``SimOptions(plant=factory)`` runs a user's plant model instead of the HEM plant —
``factory()`` returns a fresh object with the plant protocol of ``controller.runtime.lockstep``
(``step(volts, dt_s)``, ``temp_c``, ``angle_deg``), called once per run so that every run starts
from the plant's initial state. The tracker then takes the beam length of the config's
``tracker.geometry.length_m`` (the HEM plant's own length otherwise). Every lockstep entry
point passes this through (``reproduce``, ``identify``, ``commission --sim``); see
docs/commissioning.md and sim/plant/example_user_plant.py. :func:`load_plant` reads the command
line's ``--plant SPEC`` (a plant YAML or ``module:factory``) for all of them.
"""

from __future__ import annotations

import importlib
import pathlib
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from smactl.controller.config import shipped
from smactl.controller.config.daemon_config import LoadedConfig, load_daemon_config
from smactl.controller.core import hrnn
from smactl.controller.core.controllers import Controller
from smactl.controller.core.defaults import ACTIVE_LENGTH_M
from smactl.controller.core.references import Reference
from smactl.controller.runtime import cycle as cy
from smactl.controller.runtime.clock import SimClock
from smactl.controller.runtime.lockstep import LockstepDevices, PlantLike, RunResult, run_lockstep

SIM_CONFIG = shipped.data_file("sim.yaml")  # package data: an installed smactl finds it too


@dataclass(frozen=True)
class SimOptions:
    config: pathlib.Path = SIM_CONFIG
    plant_params: Any = None  # sim.plant.params.PlantParams; None: the config's / shipped
    noise: float = 1.0  # scale of the config's tracker noise
    seed: int | None = None  # tracker noise seed; None: sim.seed of the config
    dropout_at: Callable[[float], Iterable[str]] | None = None  # tracker dropouts (tests)
    latency_s: float = 0.0
    plant: Callable[[], PlantLike] | None = None  # a user's plant (module docstring)
    # the config's reference.start_within_deg (the daemon's start gate); off by default, so
    # the workflows' scored references run on the loop's clock as they always have
    start_gate: bool = False


def load_plant(spec: str | None) -> tuple[Callable[[], Any] | None, Any]:
    """``--plant``: None (the config's), a plant YAML (HEM parameters), or ``module:factory``
    (a callable returning a fresh object with the lockstep plant protocol). Returns
    (factory or None, HEM params or None); ValueError naming the spec if unusable."""
    if spec is None:
        return None, None
    path = pathlib.Path(spec)
    if path.suffix in (".yaml", ".yml") or path.is_file():
        from smactl.sim.plant.hem import load_plant_params

        return None, load_plant_params(path)
    mod_name, _, attr = spec.partition(":")
    if not mod_name or not attr:
        raise ValueError(f"--plant {spec!r}: give a plant YAML or module:factory")
    try:
        factory = getattr(importlib.import_module(mod_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"--plant {spec!r}: cannot load it: {exc}") from None
    if not callable(factory):
        raise ValueError(f"--plant {spec!r}: {attr} is not callable")
    probe = factory()
    for name in ("step", "temp_c", "angle_deg"):
        if not hasattr(probe, name):
            raise ValueError(f"--plant {spec!r}: the plant has no {name!r} (the lockstep plant "
                             "protocol: step(volts, dt_s), temp_c, angle_deg)")
    return factory, None


def load_sim_config(path: pathlib.Path = SIM_CONFIG) -> LoadedConfig:
    return load_daemon_config(path, check_files=False)


def devices(loaded: LoadedConfig, opts: SimOptions, clock: SimClock) -> LockstepDevices:
    from smactl.drivers.mcu.machine import McuLinkConfig
    from smactl.sim.devices.inprocess_mcu import InProcessMcu
    from smactl.sim.devices.tracker_model import SimTracker, TrackerModel
    from smactl.sim.devices.virtual_mcu import McuModel
    from smactl.sim.plant.hem import Plant, load_plant_params
    from smactl.sim.plant.pair import PairPlant
    from smactl.sim.plant.pair_params import is_pair_file, load_pair_params

    cfg = loaded.config
    sc, tc, geo = cfg.sim, cfg.tracker, cfg.tracker.geometry
    plant: PlantLike
    if opts.plant is not None:
        plant = opts.plant()
        length_m = getattr(plant, "length_m", None) or geo.length_m or ACTIVE_LENGTH_M
    elif opts.plant_params is None and loaded.plant_path and is_pair_file(loaded.plant_path):
        pair_params = load_pair_params(loaded.plant_path)  # a tendon pair (sim.plant)
        plant, length_m = PairPlant(pair_params), pair_params.length_m
    else:
        params = opts.plant_params
        if params is None:
            params = (load_plant_params(loaded.plant_path) if loaded.plant_path
                      else load_plant_params())
        plant, length_m = Plant(params), params.length_m
    model = TrackerModel(
        length_m=length_m, tangent_axis=geo.tangent_axis,
        normal_axis=geo.normal_axis or (0.0, 0.0, 1.0),
        position_noise_m=sc.position_noise_m * opts.noise,
        orientation_noise_deg=sc.orientation_noise_deg * opts.noise,
        seed=sc.seed if opts.seed is None else opts.seed)
    tracker = SimTracker(model, clock.now, sample_period_s=1.0 / sc.tracker_rate_hz,
                         latency_s=opts.latency_s, max_age_s=tc.max_age_s,
                         dropout_at=opts.dropout_at)
    pair = isinstance(plant.temp_c, tuple)
    mcu = InProcessMcu(McuModel(now_s=clock.now()), clock.now, config=McuLinkConfig(
        watchdog_timeout_ms=cfg.mcu.command_timeout_ms, channels=2 if pair else 1))
    return LockstepDevices(plant, tracker, mcu, clock)


def config_yaml(loaded: LoadedConfig, controller_section: Mapping[str, Any] | None = None,
                extra: Mapping[str, Any] | None = None) -> str:
    """The YAML attached to a lockstep log (``run_sim``)."""
    import yaml

    data = yaml.safe_load(loaded.text) or {}
    if controller_section is not None:
        data["controller"] = dict(controller_section)
    data.update(extra or {})
    return yaml.safe_dump(data, sort_keys=False)


def cycle_config(loaded: LoadedConfig, controller: Controller,
                 reference: Reference | None, start_gate: bool = False) -> cy.CycleConfig:
    cfg = loaded.config
    return cy.CycleConfig(controller, cfg.safety, cfg.tracker.geometry.convention(),
                          cfg.mcu.supply_volts, reference,
                          start_within_deg=cfg.reference.start_within_deg if start_gate else 0.0)


def run_sim(
    controller: Controller,
    reference: Reference,
    duration_s: float,
    opts: SimOptions | None = None,
    *,
    dt_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    log_folder: pathlib.Path | None = None,
    name_prefix: str = "smactl-sim",
    controller_section: Mapping[str, Any] | None = None,
    extra_config: Mapping[str, Any] | None = None,
    model: hrnn.HrnnModel | None = None,
    metadata: Mapping[str, Any] | None = None,
    attachments: Mapping[str, bytes] | None = None,
    wall_epoch_ns: int | None = None,
    log_true_temp: bool = True,
) -> tuple[RunResult, pathlib.Path | None]:
    """One lockstep run (module docstring); with ``log_folder``, logged to MCAP like the daemon
    (its channels without ``/timing``), with the HRNN model and the config attached so that the
    log alone replays: the sim config with its ``controller:`` section replaced by
    ``controller_section`` (the controller that ran) and ``extra_config``'s sections added (an
    open-loop profile). Returns (result, log path)."""
    opts = opts or SimOptions()
    loaded = load_sim_config(opts.config)
    period = dt_s if dt_s is not None else 1.0 / loaded.config.loop.rate_hz
    clock = SimClock(wall_epoch_ns=time.time_ns() if wall_epoch_ns is None else wall_epoch_ns)
    devs = devices(loaded, opts, clock)
    cfg = cycle_config(loaded, controller, reference, opts.start_gate)
    if log_folder is None:
        return run_lockstep(cfg, devs, duration_s, period, progress), None

    from smactl.controller.runlog.mcaplog import RunLogger
    from smactl.controller.runtime.cyclelog import mcu_record, write_cycle

    logger = RunLogger(log_folder, name_prefix=name_prefix, clock=clock, fsync_period_s=None)
    try:
        logger.attach_config(config_yaml(loaded, controller_section, extra_config))
        model_b = getattr(controller, "model_b", None)
        if model is None and model_b is not None:
            model = getattr(controller, "model_a", None)
        if model is not None:
            logger.attach_model(hrnn.to_dict(model))
        if model_b is not None:  # a tendon pair: tendon B's HRNN too, so the log replays
            logger.attach_model_b(hrnn.to_dict(model_b))
        for name, data in (attachments or {}).items():
            logger.attach(name, data)
        logger.metadata("run", {"controller": controller.name, "lockstep": True,
                                "sim_config": str(opts.config), "tracker_noise": opts.noise,
                                **{k: str(v) for k, v in (metadata or {}).items()}})

        def on_cycle(rec: cy.CycleRecord, status: Any, temp_c: float) -> None:
            ns = clock.wall_time_ns()
            mcu = mcu_record(status, devs.mcu.state.value, 0, rec.cycle, rec.t_s,
                             pair=rec.pair)
            write_cycle(logger, rec, mcu, wall_ns=ns, true_c=temp_c if log_true_temp else None)

        result = run_lockstep(cfg, devs, duration_s, period, progress, on_cycle)
    finally:
        logger.close()
    return result, logger.path
