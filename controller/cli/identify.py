"""``smactl identify``: open-loop identification and training runs (paper 2.7, 2.8, 3.1).

    smactl identify step   --volts 3.4 --hold 20 [--off 20] [--pair 3.6] [--heating-curve CSV]
    smactl identify ramp   --rate 0.0245 --until-deg 20 [--temp-ss-c T] [--h H]
    smactl identify excite [--which train|test]

Each runs an :class:`controller.core.openloop.OpenLoop` profile through the daemon's cycle —
in lockstep with the simulated plant, tracker and MCU of config/sim.yaml on a simulated clock
(``--sim``, the default; ``controller.cli.simrun``) — logs it to MCAP with the daemon's writer
(``/angle``, ``/control``, ``/temperature`` with ``true_c``, ...) under ``--logs``, shows a
progress bar, and (step, ramp) reads the log back and identifies h and γ with
``controller.ident.identification``. The analysis uses only the log's voltage and angle, so
``--from-log FILE`` analyses a hardware log the same way.

What the lab supplies for the accurate methods (``identification``'s docstring):

- ``--heating-curve CSV``: the material's heating branch on this beam's load line, columns
  ``temp_c,angle_deg`` (a header line, then one row per temperature, temperature increasing,
  angle non-decreasing): from isothermal stress–strain tests intersected with the load line
  (eqs 27, 28). With it, a step gives h (heating-transient fit) and γ (eq 26 at the steady
  angle). In simulation, when not given, the curve is made from a thermally slow copy of the
  plant's material ("simulated lab data").
- ``--pair V2``: a second step from cold at another voltage; h from the pair needs no material
  data at all (equal angles ⇒ equal temperatures).
- ramp: ``--temp-ss-c`` (the temperature at which the beam reaches ``--until-deg`` on heating:
  one point of the heating branch, or the curve itself) and ``--h`` (from a step).
- ``--t-inf-c``: the room temperature (thermometer).

Hardware (or the simulated bench, ``smactl sim``): ``--config FILE`` runs the same profile
through the real daemon loop —
``controller.runtime.daemon.run_daemon(FILE, controller=OpenLoop(...),
extra_attachments={"openloop.yaml": ...})``, its tracker and MCU drivers, its safety supervisor
and its MCAP log — and the loop stops when the profile has played out. The analysis then reads
that log alone, exactly as for ``--sim``. The configured HRNN model is not needed; the profile
(``openloop:`` section) is attached to the log as ``openloop.yaml``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import pathlib
import sys
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from controller.cli import argtypes
from controller.config.configfile import ConfigError
from controller.core import defaults
from controller.core.openloop import (
    OpenLoop,
    Profile,
    RampProfile,
    StepProfile,
    TableProfile,
)
from controller.core.references import Reference
from controller.ident import identification as ide
from controller.runlog.datasets import EXCITATION_ATTACHMENT, LoggedRun, read_run
from controller.runtime.lockstep import RunResult

DT_S = 0.02  # the 50 Hz loop


# --- running ---------------------------------------------------------------------------------


def profile_yaml(profile: Profile, dt_s: float = DT_S) -> str:
    """Config YAML for the log: the open-loop profile (``openloop:``) and the loop rate."""
    kind = {StepProfile: "step", RampProfile: "ramp", TableProfile: "table"}[type(profile)]
    body = dataclasses.asdict(profile)
    for k, v in body.items():
        if isinstance(v, tuple):
            body[k] = list(v)
    return yaml.safe_dump({"openloop": {"kind": kind, **body}, "loop": {"rate_hz": 1.0 / dt_s}},
                          sort_keys=False)


def profile_from_mapping(data: dict[str, Any]) -> Profile:
    """Inverse of :func:`profile_yaml`'s ``openloop:`` section (ValueError if malformed)."""
    body = dict(data)
    kind = body.pop("kind", None)
    cls = {"step": StepProfile, "ramp": RampProfile, "table": TableProfile}.get(str(kind))
    if cls is None:
        raise ValueError(f"openloop.kind must be step, ramp or table, got {kind!r}")
    try:
        if cls is TableProfile:
            body["times_s"] = tuple(float(x) for x in body["times_s"])
            body["volts"] = tuple(float(x) for x in body["volts"])
        return cls(**body)  # type: ignore[arg-type]
    except (TypeError, KeyError) as exc:
        raise ValueError(f"openloop: {exc}") from None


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
) -> tuple[RunResult, pathlib.Path | None]:
    """Run ``profile`` through the daemon's cycle in lockstep with the simulated devices (noisy
    tracker, seeded); the run ends when the profile has played out. With ``log_folder`` it is
    logged (the profile attached as the ``openloop:`` section). ``plant``: a factory of any
    plant with the lockstep plant protocol (``controller.cli.simrun.SimOptions.plant``); it
    replaces the HEM plant of ``params``."""
    from controller.cli.simrun import SimOptions
    from controller.cli.simrun import run_sim as simrun

    ref = Reference("constant", 0.1)  # ignored by the open loop
    return simrun(OpenLoop(profile), ref, profile.duration_s + dt_s,
                  SimOptions(plant_params=params, seed=seed, plant=plant), dt_s=dt_s,
                  progress=progress, log_folder=log_folder, name_prefix=name_prefix,
                  extra_config=yaml.safe_load(profile_yaml(profile, dt_s)), metadata=metadata,
                  log_true_temp=log_true_temp, attachments=attachments)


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
) -> pathlib.Path:
    """Run in simulation with a progress bar and write the MCAP log; returns its path.
    ``extra_metadata["excitation"]`` (train / test) is also attached as ``excitation.yaml``,
    as the daemon path does."""
    from controller.cli.progress import Progress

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
                          log_true_temp=log_true_temp)
    finally:
        bar.close()
    assert path is not None
    return path


OPENLOOP_ATTACHMENT = "openloop.yaml"
DAEMON_MARGIN_S = 10.0  # backstop on the daemon's run time beyond the profile's length


def run_daemon_and_log(
    profile: Profile,
    config: pathlib.Path,
    kind: str,
    *,
    show_progress: bool = True,
    excitation: str | None = None,
) -> pathlib.Path:
    """Run ``profile`` through the daemon loop (``smactl run``'s) with the devices of
    ``config``; returns the MCAP log's path. ConfigError for a bad config, ValueError (for a
    person) if the run failed. ``excitation`` (train / test) is attached as
    ``excitation.yaml`` so that ``smactl train`` keeps the run's role."""
    from controller.cli.progress import Progress
    from controller.config.daemon_config import load_daemon_config
    from controller.runtime.daemon import EXIT_OK, Daemon, run_daemon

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
            controller=OpenLoop(profile), on_started=started.append,
            extra_attachments={
                OPENLOOP_ATTACHMENT: profile_yaml(profile, dt_s).encode(),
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
    from sim.plant.hem import load_plant_params, simulate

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


# --- reporting -------------------------------------------------------------------------------


@dataclass(frozen=True)
class TruePlant:
    h_per_s: float
    gamma_k_per_s_v2: float


def _vs(value: float | None, true: float | None) -> str:
    if value is None or true is None:
        return ""
    return f"   [plant {true:.4g}: {100 * (value - true) / true:+.1f} %]"


def _plant(args: argparse.Namespace) -> Any:
    from sim.plant.hem import load_plant_params

    return load_plant_params(args.plant)


# --- CLI -------------------------------------------------------------------------------------


def _common(p: argparse.ArgumentParser) -> None:
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--sim", action="store_true", default=True,
                      help="lockstep against the simulated plant on a simulated clock (default)")
    mode.add_argument("--config", type=pathlib.Path, default=None,
                      help="run through the daemon loop with this daemon config (hardware, or "
                      "`smactl sim` with config/sim.yaml); its log folder is used")
    mode.add_argument("--from-log", type=pathlib.Path, default=None, dest="from_log",
                      help="do not run: analyse an existing log (e.g. a hardware run)")
    p.add_argument("--logs", type=pathlib.Path, default=pathlib.Path("logs"),
                   help="folder for the MCAP log (default logs/)")
    p.add_argument("--seed", type=argtypes.nonnegative_int, default=0,
                   help="tracker-noise seed of the simulation")
    p.add_argument("--plant", type=pathlib.Path, default=None,
                   help="plant YAML for the simulation (default config/plant.yaml)")
    p.add_argument("--t-inf-c", type=argtypes.finite, default=defaults.T_INF_C, dest="t_inf_c",
                   help="room temperature T∞, °C")
    p.add_argument("--json", type=pathlib.Path, default=None, help="also write the results here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "identify", help="open-loop identification runs: step, ramp (h, γ), excite (HRNN data)")
    sub = p.add_subparsers(dest="identify_command", required=True)

    s = sub.add_parser("step", help="voltage step from cold, then off: h and γ (eqs 22-26)")
    s.add_argument("--volts", type=argtypes.positive, default=3.4, help="step voltage, V")
    s.add_argument("--hold", type=argtypes.positive, default=20.0, help="seconds on")
    s.add_argument("--off", type=argtypes.nonnegative, default=20.0,
                   help="seconds off afterwards (cooling)")
    s.add_argument("--pair", type=argtypes.positive, default=None, metavar="V2",
                   help="also a second step at V2 from cold: h without material data")
    s.add_argument("--from-log-b", type=pathlib.Path, default=None, dest="from_log_b",
                   help="with --from-log: the second step log of a pair")
    s.add_argument("--heating-curve", type=pathlib.Path, default=None, dest="heating_curve",
                   help="CSV temp_c,angle_deg: the lab's heating branch (sim: made if absent)")
    _common(s)
    s.set_defaults(func=_cmd_step)

    r = sub.add_parser("ramp", help="slow voltage ramp until an angle: γ (eq 26, paper 2.7)")
    r.add_argument("--rate", type=argtypes.positive, default=0.0245, help="V/s (paper: 24.5 mV/s)")
    r.add_argument("--until-deg", type=argtypes.finite, default=20.0, dest="until_deg",
                   help="stop rising when the measured angle reaches this (θss)")
    r.add_argument("--hold", type=argtypes.positive, default=5.0,
                   help="seconds held after reaching it")
    r.add_argument("--temp-ss-c", type=argtypes.finite, default=None, dest="temp_ss_c",
                   help="Tss at which heating reaches --until-deg (lab data)")
    r.add_argument("--h", type=argtypes.positive, default=None, dest="h_per_s",
                   help="h, 1/s (from `identify step`; default: the paper's 0.637)")
    r.add_argument("--heating-curve", type=pathlib.Path, default=None, dest="heating_curve",
                   help="CSV temp_c,angle_deg: Tss from the curve if --temp-ss-c is not given")
    _common(r)
    r.set_defaults(func=_cmd_ramp)

    e = sub.add_parser("excite", help="the Figure-6 piecewise-linear excitation (HRNN data)")
    e.add_argument("--which", choices=("train", "test"), default="train",
                   help="the training or the test excitation of Figure 6")
    _common(e)
    e.set_defaults(func=_cmd_excite)


def _run(args: argparse.Namespace, profile: Profile, kind: str, plant: Any,
         seed: int, extra_metadata: dict[str, Any] | None = None) -> pathlib.Path:
    """Run a profile: through the daemon with ``--config``, else in lockstep (``--sim``)."""
    if args.config is not None:
        return run_daemon_and_log(profile, args.config, kind,
                                  show_progress=not args.no_progress,
                                  excitation=(extra_metadata or {}).get("excitation"))
    return run_and_log(profile, args.logs, kind, seed=seed, params=plant,
                       show_progress=not args.no_progress, extra_metadata=extra_metadata)


def _branch(args: argparse.Namespace, sim: bool) -> tuple[ide.HeatingBranch | None, str]:
    if args.heating_curve is not None:
        return load_heating_curve(args.heating_curve), str(args.heating_curve)
    if sim:
        return sim_heating_curve(_plant(args)), "simulated lab data (slow plant sweep)"
    return None, "none"


def _write_json(args: argparse.Namespace, data: dict[str, Any]) -> None:
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=2, default=str))


def _cmd_step(args: argparse.Namespace) -> int:
    sim = args.from_log is None and args.config is None  # lockstep: the plant is known
    try:
        if args.from_log is None:
            plant = _plant(args) if sim else None
            prof = StepProfile(args.volts, args.hold, args.off)
            path = _run(args, prof, "step", plant, args.seed)
            print(f"step {args.volts:g} V for {args.hold:g} s, off {args.off:g} s: wrote {path}")
            path_b = None
            if args.pair is not None:
                prof_b = StepProfile(args.pair, args.hold, args.off)
                path_b = _run(args, prof_b, "step", plant, args.seed + 1)
                print(f"step {args.pair:g} V for {args.hold:g} s, off {args.off:g} s: "
                      f"wrote {path_b}")
            true = None if plant is None else TruePlant(plant.h_per_s, plant.gamma_k_per_s_v2)
        else:
            path, path_b, true = args.from_log, args.from_log_b, None
        branch, branch_src = _branch(args, sim)
        res = analyse_step(path, branch, args.t_inf_c)
        out: dict[str, Any] = {"log": str(path), "h_per_s": res.h_per_s,
                               "h_method": res.h_method, "gamma_k_per_s_v2":
                               res.gamma_k_per_s_v2, "h_eq25_per_s": res.h_eq25_per_s,
                               "heating_curve": branch_src}
        t_h = true.h_per_s if true else None
        t_g = true.gamma_k_per_s_v2 if true else None
        print(f"heating curve: {branch_src}")
        print(f"h = {res.h_per_s:.4g} 1/s  ({res.h_method}){_vs(res.h_per_s, t_h)}")
        if res.gamma_k_per_s_v2 is not None:
            print(f"γ = {res.gamma_k_per_s_v2:.4g} K/(s V²)  (eq 26 at θss = "
                  f"{res.angle_ss_deg:.2f}°, Tss = {res.temp_ss_c:.2f} °C)"
                  f"{_vs(res.gamma_k_per_s_v2, t_g)}")
        else:
            print("γ: needs the heating curve (--heating-curve CSV) or a ramp run")
        print(f"paper eq 25 (angle decay; biased on a hysteretic tendon): h = "
              f"{res.h_eq25_per_s:.4g} 1/s{_vs(res.h_eq25_per_s, t_h)}")
        if path_b is not None:
            pair = analyse_step_pair(path, path_b)
            out["h_pair_per_s"] = pair.h_per_s
            print(f"h = {pair.h_per_s:.4g} 1/s  (step pair {pair.volts[0]:.3g} V / "
                  f"{pair.volts[1]:.3g} V, no material data){_vs(pair.h_per_s, t_h)}")
        if true is not None:
            out["true"] = dataclasses.asdict(true)
    except ConfigError as exc:
        print(f"smactl identify step: config error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"smactl identify step: {exc}", file=sys.stderr)
        return 1
    _write_json(args, out)
    return 0


def _cmd_ramp(args: argparse.Namespace) -> int:
    sim = args.from_log is None and args.config is None  # lockstep: the plant is known
    try:
        if args.from_log is None:
            plant = _plant(args) if sim else None
            prof = ramp_profile(args.rate, args.until_deg, args.hold)
            path = _run(args, prof, "ramp", plant, args.seed)
            print(f"ramp {1000 * args.rate:g} mV/s until {args.until_deg:g}°: wrote {path}")
            true: TruePlant | None = (
                None if plant is None else TruePlant(plant.h_per_s, plant.gamma_k_per_s_v2))
        else:
            path, true = args.from_log, None
        temp_ss, src = args.temp_ss_c, "--temp-ss-c"
        if temp_ss is None:
            branch, b_src = _branch(args, sim)
            if branch is None:
                raise ValueError("γ needs Tss at --until-deg: give --temp-ss-c or "
                                 "--heating-curve CSV")
            temp_ss, src = float(branch.temp_at_angle(args.until_deg)), f"heating curve ({b_src})"
        h, h_src = args.h_per_s, "--h"
        if h is None:
            h, h_src = defaults.H_PER_S, "the paper's default (give --h from `identify step`)"
        res = analyse_ramp(path, target_angle_deg=args.until_deg, temp_ss_c=temp_ss,
                           h_per_s=h, t_inf_c=args.t_inf_c)
        t_g = true.gamma_k_per_s_v2 if true else None
        print(f"Tss = {temp_ss:.2f} °C at θss = {args.until_deg:g}° from {src}; "
              f"h = {h:.4g} 1/s from {h_src}")
        print(f"γ = {res.gamma_k_per_s_v2:.4g} K/(s V²)  (eq 26, ramp with lag correction; "
              f"crossing at {res.t_cross_s:.2f} s, {res.volts_cross:.3f} V)"
              f"{_vs(res.gamma_k_per_s_v2, t_g)}")
        print(f"γ naive eq 26 at the crossing voltage: {res.gamma_naive_k_per_s_v2:.4g}"
              f"{_vs(res.gamma_naive_k_per_s_v2, t_g)}")
        out = {"log": str(path), "gamma_k_per_s_v2": res.gamma_k_per_s_v2,
               "gamma_naive_k_per_s_v2": res.gamma_naive_k_per_s_v2, "temp_ss_c": temp_ss,
               "h_per_s": h, "t_cross_s": res.t_cross_s,
               "true": None if true is None else dataclasses.asdict(true)}
    except ConfigError as exc:
        print(f"smactl identify ramp: config error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"smactl identify ramp: {exc}", file=sys.stderr)
        return 1
    _write_json(args, out)
    return 0


def excitation_profile(which: str) -> TableProfile:
    from controller.ident.excitation import TESTING, TRAINING

    exc = TRAINING if which == "train" else TESTING
    return TableProfile(exc.times_s, exc.volts, exc.name)


def _cmd_excite(args: argparse.Namespace) -> int:
    if args.from_log is not None:
        print("smactl identify excite: nothing to analyse; train with `smactl train LOG…`",
              file=sys.stderr)
        return 2
    prof = excitation_profile(args.which)
    try:
        path = _run(args, prof, f"excite-{args.which}",
                    _plant(args) if args.config is None else None, args.seed,
                    extra_metadata={"excitation": args.which})
    except ConfigError as exc:
        print(f"smactl identify excite: config error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"smactl identify excite: {exc}", file=sys.stderr)
        return 1
    print(f"{prof.name} excitation, {prof.duration_s:g} s "
          f"({round(prof.duration_s / DT_S)} cycles): wrote {path}")
    _write_json(args, {"log": str(path), "which": args.which})
    return 0


def relative_error(value: float, true: float) -> float:
    return abs(value - true) / true if true else math.inf
