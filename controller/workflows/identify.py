"""Open-loop identification runs (paper 2.7, 2.8, 3.1): running them, lab data, analysis.

Each run plays a :class:`controller.core.openloop.OpenLoop` profile through the daemon's cycle —
in lockstep with the simulated plant, tracker and MCU of config/sim.yaml on a simulated clock
(``controller.workflows.simrun``), or through the real daemon loop with a daemon config
(``controller.runtime.daemon.run_daemon`` with an open-loop controller: hardware, or
``smactl sim``) — and logs it to MCAP with the daemon's writer. The analysis reads only the
log's voltage and angle (``controller.ident.identification``), so a hardware log is analysed
the same way. :func:`identify_step`, :func:`identify_ramp` and :func:`excite` are the
``smactl identify`` workflows; the CLI (``controller.cli.identify``) prints their results.

What the lab supplies for the accurate methods (``identification``'s docstring): the heating
curve (a ``temp_c,angle_deg`` CSV; in simulation made from a thermally slow copy of the plant
when not given), a second step for h without material data, Tss and h for a ramp, and T∞.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pathlib
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from smactl.controller.core import defaults
from smactl.controller.core.openloop import (
    OpenLoop,
    PairDrive,
    PairOpenLoop,
    Profile,
    RampProfile,
    StepProfile,
)
from smactl.controller.core.references import Reference
from smactl.controller.ident import identification as ide
from smactl.controller.ident.excitation import excitation_profile
from smactl.controller.runlog.datasets import EXCITATION_ATTACHMENT, LoggedRun, read_run
from smactl.controller.runtime.lockstep import RunResult
from smactl.controller.runtime.openloop_log import DT_S, OPENLOOP_ATTACHMENT, profile_yaml

__all__ = ["DT_S", "OPENLOOP_ATTACHMENT", "excitation_profile", "profile_yaml"]


def ramp_profile(rate_v_per_s: float, until_deg: float, hold_s: float = 5.0,
                 max_volts: float = 4.0) -> RampProfile:
    """A ramp from 0 V that gives up (holds) 5 % after it would reach ``max_volts``."""
    return RampProfile(rate_v_per_s, until_deg, hold_s=hold_s, max_volts=max_volts,
                       max_ramp_s=1.05 * max_volts / rate_v_per_s)


def excitation_yaml(which: str, profile: Profile) -> bytes:
    """The ``excitation.yaml`` attachment that marks a run's role (train / test) for
    ``smactl train``: the daemon writes its own ``run`` metadata, so the daemon path carries
    the role this way (``controller.runlog.datasets.EXCITATION_ATTACHMENT``)."""
    name = getattr(profile, "name", "")
    return yaml.safe_dump({"excitation": which, "profile": name}, sort_keys=False).encode()


def run_sim(
    profile: Profile,
    *,
    seed: int = 0,
    params: Any = None,
    dt_s: float = DT_S,
    progress: Any = None,
    log_folder: pathlib.Path | None = None,
    name_prefix: str = "smactl-identify",
    metadata: dict[str, Any] | None = None,
    log_true_temp: bool = True,
    plant: Any = None,
    attachments: dict[str, bytes] | None = None,
    drive: PairDrive | None = None,
    config: pathlib.Path | None = None,
) -> tuple[RunResult, pathlib.Path | None]:
    """Run ``profile`` through the daemon's cycle in lockstep with the simulated devices (noisy
    tracker, seeded); the run ends when the profile has played out. With ``log_folder`` it is
    logged (the profile attached as the ``openloop:`` section). ``plant``: a factory of any
    plant with the lockstep plant protocol (``controller.workflows.simrun.SimOptions.plant``); it
    replaces the HEM plant of ``params``. ``drive``: a tendon pair's run (``PairOpenLoop``: the
    profile on ``drive.tendon``, the other at ``drive.hold_volts``), on the pair plant of
    ``config`` (a daemon config whose ``sim.plant`` is a pair; default config/sim.yaml)."""
    from smactl.controller.workflows.simrun import SIM_CONFIG, SimOptions
    from smactl.controller.workflows.simrun import run_sim as simrun

    ref = Reference("constant", 0.1)  # ignored by the open loop
    ctrl = OpenLoop(profile) if drive is None else PairOpenLoop(profile, drive)
    opts = SimOptions(config=config or SIM_CONFIG, plant_params=params, seed=seed, plant=plant)
    return simrun(ctrl, ref, profile.duration_s + dt_s, opts, dt_s=dt_s,
                  progress=progress, log_folder=log_folder, name_prefix=name_prefix,
                  extra_config=yaml.safe_load(profile_yaml(profile, dt_s, drive)),
                  metadata=metadata, log_true_temp=log_true_temp, attachments=attachments)


def run_and_log(
    profile: Profile,
    folder: pathlib.Path,
    kind: str,
    *,
    seed: int = 0,
    params: Any = None,
    show_progress: bool = True,
    extra_metadata: dict[str, Any] | None = None,
    plant: Any = None,
    log_true_temp: bool = True,
    drive: PairDrive | None = None,
    config: pathlib.Path | None = None,
) -> pathlib.Path:
    """Run in simulation with a progress bar and write the MCAP log; returns its path.
    ``extra_metadata["excitation"]`` (train / test) is also attached as ``excitation.yaml``,
    as the daemon path does. ``drive``, ``config``: a tendon pair's run (:func:`run_sim`)."""
    from smactl.controller.runtime.progress import Progress

    total = round(profile.duration_s / DT_S)
    bar = Progress(total, f"identify {kind} (sim)", "cycle", enabled=show_progress)

    def progress(done: int, n: int) -> None:
        bar.set(done)

    meta = {"kind": f"identify-{kind}", "sim": True, "seed": seed, **(extra_metadata or {})}
    which = meta.get("excitation")
    att = {EXCITATION_ATTACHMENT: excitation_yaml(str(which), profile)} if which else None
    try:
        _, path = run_sim(profile, seed=seed, params=params, progress=progress,
                          log_folder=folder, name_prefix=f"smactl-identify-{kind}",
                          metadata=meta, plant=plant, attachments=att,
                          log_true_temp=log_true_temp, drive=drive, config=config)
    finally:
        bar.close()
    assert path is not None
    return path


DAEMON_MARGIN_S = 10.0  # backstop on the daemon's run time beyond the profile's length


def run_daemon_and_log(
    profile: Profile,
    config: pathlib.Path,
    kind: str,
    *,
    show_progress: bool = True,
    excitation: str | None = None,
    drive: PairDrive | None = None,
) -> pathlib.Path:
    """Run ``profile`` through the daemon loop (``smactl run``'s) with the devices of
    ``config``; returns the MCAP log's path. ConfigError for a bad config, ValueError (for a
    person) if the run failed. ``excitation`` (train / test) is attached as
    ``excitation.yaml`` so that ``smactl train`` keeps the run's role. ``drive``: a tendon
    pair's run (``PairOpenLoop``: the profile on ``drive.tendon``, the other held at
    ``drive.hold_volts``), for a config whose controller drives a pair (two PWM channels)."""
    from smactl.controller.config.daemon_config import load_daemon_config
    from smactl.controller.runtime.daemon import EXIT_OK, Daemon, run_daemon
    from smactl.controller.runtime.progress import Progress

    rate_hz = load_daemon_config(config, check_files=False).config.loop.rate_hz  # ConfigError
    dt_s = 1.0 / rate_hz
    bar = Progress(round(profile.duration_s / dt_s), f"identify {kind}", "cycle",
                   enabled=show_progress)
    started: list[Daemon] = []
    done = threading.Event()

    def watch() -> None:  # progress from a thread: the loop itself never waits on the bar
        while not done.wait(0.5):
            if started:
                bar.set(started[0].cycle)

    if not logging.getLogger().handlers:  # the daemon's messages (as `smactl run` shows them)
        logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                            format="%(asctime)s %(name)s %(levelname)s %(message)s")
    watcher = threading.Thread(target=watch, name="identify-progress", daemon=True)
    watcher.start()
    try:
        code = run_daemon(
            config, duration_s=profile.duration_s + DAEMON_MARGIN_S,
            controller=OpenLoop(profile) if drive is None else PairOpenLoop(profile, drive),
            on_started=started.append,
            extra_attachments={
                OPENLOOP_ATTACHMENT: profile_yaml(profile, dt_s, drive).encode(),
                **({EXCITATION_ATTACHMENT: excitation_yaml(excitation, profile)}
                   if excitation else {})})
    finally:
        done.set()
        watcher.join(timeout=2.0)
        bar.close()
    logger = started[0].logger if started else None
    if logger is None:
        raise ValueError(f"the daemon did not open a log (exit code {code})")
    if code != EXIT_OK:
        raise ValueError(f"the daemon stopped with exit code {code} (see its messages above); "
                         f"log: {logger.path}")
    return logger.path


# --- lab data --------------------------------------------------------------------------------


def load_heating_curve(path: str | pathlib.Path) -> ide.HeatingBranch:
    """A ``temp_c,angle_deg`` CSV (header line first) as a HeatingBranch; ValueError if bad."""
    p = pathlib.Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read the heating curve: {exc}") from None
    header = [h.strip() for h in lines[0].split(",")] if lines else []
    if header[:2] != ["temp_c", "angle_deg"]:
        raise ValueError(f"{p}: the first line must be 'temp_c,angle_deg', got {lines[:1]}")
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            t, a = (float(x) for x in line.split(",")[:2])
        except ValueError:
            raise ValueError(f"{p}:{n}: expected two numbers, got {line!r}") from None
        rows.append((t, a))
    if len(rows) < 2:
        raise ValueError(f"{p}: needs at least two rows")
    arr = np.array(rows)
    try:
        return ide.HeatingBranch(arr[:, 0], arr[:, 1])
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def sim_heating_curve(params: Any = None) -> ide.HeatingBranch:
    """Simulated lab data: the plant material's heating branch, from a thermally slow copy of
    the plant (h = 0.005 1/s, ≤ 0.5 K/s) so the h and γ under test play no part in it."""
    from smactl.sim.plant.hem import load_plant_params, simulate

    p = load_plant_params() if params is None else params
    slow = dataclasses.replace(p, h_per_s=0.005, gamma_k_per_s_v2=0.005 * 100.0 / 16.0)
    temp, ang, _ = simulate(slow, np.full(3000, 4.0), 0.1)
    grid = np.arange(p.t_inf_c + 1.0, 95.0, 0.5)
    return ide.HeatingBranch(grid, np.maximum.accumulate(np.interp(grid, temp, ang)))


# --- analysis from logs ----------------------------------------------------------------------


def _arrays(run: LoggedRun) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ok = np.isfinite(run.t_s) & np.isfinite(run.volts) & np.isfinite(run.measured_deg)
    if np.count_nonzero(ok) < 20:
        raise ValueError(f"{run.path}: fewer than 20 cycles with t_s, volts and measured_deg")
    return run.t_s[ok], run.volts[ok], run.measured_deg[ok]


def analyse_step(
    path: str | pathlib.Path,
    branch: ide.HeatingBranch | None = None,
    t_inf_c: float = defaults.T_INF_C,
) -> ide.StepIdentification:
    """h (and γ with a heating branch) from a logged step run."""
    t, v, a = _arrays(read_run(path))
    return ide.identify_step(t, v, a, t_inf_c=t_inf_c, branch=branch)


def analyse_step_pair(
    path_a: str | pathlib.Path, path_b: str | pathlib.Path
) -> ide.StepPairIdentification:
    """h from two logged step runs from cold (no material data)."""
    return ide.identify_step_pair(_arrays(read_run(path_a)), _arrays(read_run(path_b)))


def analyse_ramp(
    path: str | pathlib.Path,
    *,
    target_angle_deg: float,
    temp_ss_c: float,
    h_per_s: float,
    t_inf_c: float = defaults.T_INF_C,
) -> ide.RampIdentification:
    """γ from a logged ramp run (eq 26 with the ramp's lag correction)."""
    t, v, a = _arrays(read_run(path))
    return ide.identify_ramp(t, v, a, target_angle_deg=target_angle_deg, temp_ss_c=temp_ss_c,
                             h_per_s=h_per_s, t_inf_c=t_inf_c)


@dataclass(frozen=True)
class TruePlant:
    h_per_s: float
    gamma_k_per_s_v2: float


def relative_error(value: float, true: float) -> float:
    return abs(value - true) / true if true else math.inf


# --- the workflows ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RunTarget:
    """Where the open-loop runs go: through the daemon with ``config`` (its devices and log
    folder), else in lockstep on the simulated plant ``plant`` (HEM parameters; None: the
    shipped one), logged under ``logs``."""

    logs: pathlib.Path = pathlib.Path("logs")
    config: pathlib.Path | None = None
    plant: Any = None  # sim.plant.params.PlantParams
    show_progress: bool = True

    @property
    def sim(self) -> bool:
        return self.config is None


def run_profile(target: RunTarget, profile: Profile, kind: str, seed: int,
                excitation: str | None = None) -> pathlib.Path:
    """Run a profile on ``target``; returns its log."""
    if target.config is not None:
        return run_daemon_and_log(profile, target.config, kind,
                                  show_progress=target.show_progress, excitation=excitation)
    meta = {"excitation": excitation} if excitation else None
    return run_and_log(profile, target.logs, kind, seed=seed, params=target.plant,
                       show_progress=target.show_progress, extra_metadata=meta)


def sim_plant(plant_path: pathlib.Path | None = None) -> Any:
    """The simulated HEM plant's parameters (``plant_path``; None: the shipped plant)."""
    from smactl.sim.plant.hem import load_plant_params

    return load_plant_params(plant_path)


def heating_branch(curve: pathlib.Path | None, sim_params: Any = None
                   ) -> tuple[ide.HeatingBranch | None, str]:
    """The lab's heating curve, else in simulation the plant's (``sim_params``), else none;
    with a description of where it came from."""
    if curve is not None:
        return load_heating_curve(curve), str(curve)
    if sim_params is not None:
        return sim_heating_curve(sim_params), "simulated lab data (slow plant sweep)"
    return None, "none"


def _true(params: Any) -> TruePlant | None:
    return None if params is None else TruePlant(params.h_per_s, params.gamma_k_per_s_v2)


@dataclass(frozen=True)
class StepRequest:
    volts: float = 3.4
    hold_s: float = 20.0
    off_s: float = 20.0
    pair_volts: float | None = None  # a second step from cold: h without material data
    heating_curve: pathlib.Path | None = None
    t_inf_c: float = defaults.T_INF_C
    seed: int = 0
    from_log: pathlib.Path | None = None  # do not run: analyse this log (and from_log_b)
    from_log_b: pathlib.Path | None = None


@dataclass(frozen=True)
class StepOutcome:
    log: pathlib.Path
    log_b: pathlib.Path | None
    step: ide.StepIdentification
    pair: ide.StepPairIdentification | None
    heating_curve_source: str
    true: TruePlant | None  # the simulated plant's h and γ (lockstep only)


def identify_step(req: StepRequest, target: RunTarget,
                  on_log: Callable[[str, pathlib.Path], None] | None = None) -> StepOutcome:
    """A voltage step from cold, then off (and a second one with ``pair_volts``), or the logs
    given: h and γ (eqs 22-26). ``on_log(description, path)`` after each run. ValueError for a
    person if the data cannot give them."""
    sim = req.from_log is None and target.sim  # lockstep: the plant is known
    params = (target.plant if target.plant is not None else sim_plant()) if sim else None
    if req.from_log is None:
        run_target = dataclasses.replace(target, plant=params)
        path = run_profile(run_target, StepProfile(req.volts, req.hold_s, req.off_s), "step",
                           req.seed)
        if on_log:
            on_log(f"step {req.volts:g} V for {req.hold_s:g} s, off {req.off_s:g} s", path)
        path_b = None
        if req.pair_volts is not None:
            path_b = run_profile(run_target, StepProfile(req.pair_volts, req.hold_s, req.off_s),
                                 "step", req.seed + 1)
            if on_log:
                on_log(f"step {req.pair_volts:g} V for {req.hold_s:g} s, off {req.off_s:g} s",
                       path_b)
    else:
        path, path_b = req.from_log, req.from_log_b
    branch, src = heating_branch(req.heating_curve, params)
    res = analyse_step(path, branch, req.t_inf_c)
    pair = analyse_step_pair(path, path_b) if path_b is not None else None
    return StepOutcome(path, path_b, res, pair, src, _true(params))


@dataclass(frozen=True)
class RampRequest:
    rate_v_per_s: float = defaults.RAMP_RATE_V_PER_S
    until_deg: float = 20.0
    hold_s: float = 5.0
    temp_ss_c: float | None = None  # Tss at which heating reaches until_deg (lab data)
    h_per_s: float | None = None  # from a step; None: the paper's
    heating_curve: pathlib.Path | None = None
    t_inf_c: float = defaults.T_INF_C
    seed: int = 0
    from_log: pathlib.Path | None = None


@dataclass(frozen=True)
class RampOutcome:
    log: pathlib.Path
    ramp: ide.RampIdentification
    temp_ss_c: float
    temp_ss_source: str
    h_per_s: float
    h_source: str
    true: TruePlant | None


def identify_ramp(req: RampRequest, target: RunTarget,
                  on_log: Callable[[str, pathlib.Path], None] | None = None) -> RampOutcome:
    """A slow voltage ramp until an angle (or the log given): γ (eq 26, paper 2.7)."""
    sim = req.from_log is None and target.sim
    params = (target.plant if target.plant is not None else sim_plant()) if sim else None
    if req.from_log is None:
        prof = ramp_profile(req.rate_v_per_s, req.until_deg, req.hold_s)
        path = run_profile(dataclasses.replace(target, plant=params), prof, "ramp", req.seed)
        if on_log:
            on_log(f"ramp {1000 * req.rate_v_per_s:g} mV/s until {req.until_deg:g}°", path)
    else:
        path = req.from_log
    temp_ss, src = req.temp_ss_c, "--temp-ss-c"
    if temp_ss is None:
        branch, b_src = heating_branch(req.heating_curve, params)
        if branch is None:
            raise ValueError("γ needs Tss at --until-deg: give --temp-ss-c or "
                             "--heating-curve CSV")
        temp_ss, src = float(branch.temp_at_angle(req.until_deg)), f"heating curve ({b_src})"
    h, h_src = req.h_per_s, "--h"
    if h is None:
        h, h_src = defaults.H_PER_S, "the paper's default (give --h from `identify step`)"
    res = analyse_ramp(path, target_angle_deg=req.until_deg, temp_ss_c=temp_ss, h_per_s=h,
                       t_inf_c=req.t_inf_c)
    return RampOutcome(path, res, temp_ss, src, h, h_src, _true(params))


def excite(which: str, target: RunTarget, seed: int = 0) -> tuple[Profile, pathlib.Path]:
    """The Figure-6 piecewise-linear excitation (``train`` or ``test``), its role marked in
    the log for ``smactl train``; returns (profile, log)."""
    prof = excitation_profile(which)
    params = (target.plant if target.plant is not None else sim_plant()) if target.sim else None
    path = run_profile(dataclasses.replace(target, plant=params), prof, f"excite-{which}", seed,
                       excitation=which)
    return prof, path
