"""``smactl tune`` and ``smactl twin``: gains tuned on a twin, never on the plant scored.

``smactl twin --from-sim -o twin.yaml`` commissions a twin the way a lab would, on the simulated
bench: a 3.4 V step run through the daemon's cycle on the simulated plant (``smactl identify
step --sim``), h and γ identified from its log-equivalent (tracker angle and applied volts,
with the simulated bench's heating curve as the material data), the HRNN trained from the
simulated excitation runs (the shipped ``config/hrnn-default.json``, whose ``training`` block
records exactly that: ``smactl identify excite --sim`` + ``smactl train``), and the tracker's
noise as config/sim.yaml states it (``--latency-ms`` adds a latency). ``smactl twin --from-log
STEP.mcap`` does the same from a logged step run (hardware or sim), with ``--model``.

``smactl tune --controller pi|iismc --twin TWIN.yaml -o gains.yaml`` then searches the gains
(``controller.ident.tune``) on :class:`sim.plant.twin.TwinPlant`: each candidate runs Table 2's
six references (two periods each from cold, the second period scored, as ``smactl reproduce``)
through the daemon's cycle with the twin's tracker, and scores

    mean RMS error (deg) + W_v · mean RMS volts + W_c · mean RMS Δvolts per cycle

(``--penalty-volts W_v``, ``--penalty-chatter W_c``; both 0 by default). A run the safety
supervisor faults scores its error plus 10° (a candidate that trips the safety is not a
candidate). Candidates run in parallel on local processes (``--workers``, default all cores)
or on a Dask cluster (``--dask ADDRESS``). ``--budget N`` candidate evaluations (6 N plant
runs), the same for both controllers.

The evaluator (:class:`TwinEvaluator`) holds only the twin file's path and the penalties: the
scored plant (``sim.plant.hem``) is never built while tuning.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
import pathlib
import shlex
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.cli import argtypes
from controller.config.configfile import ConfigError
from controller.config.controller_config import DEFAULT_MODEL, ControllerConfig, build_controller
from controller.core import defaults, hrnn, references
from controller.ident import tune as tn

REFERENCES: tuple[tuple[str, float], ...] = tuple(defaults.TABLE2)
FAULT_PENALTY_DEG = 10.0
DEFAULT_BUDGET = 60


# --- running a candidate on the twin ------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def _twin(path: str) -> Any:
    from sim.plant.twin import load_twin

    return load_twin(path)


@functools.lru_cache(maxsize=8)
def _model(path: str) -> hrnn.HrnnModel:
    return hrnn.load(path)


def run_on_twin(twin: Any, cfg: Any, kind: str, freq_hz: float,
                controller_model: hrnn.HrnnModel | None = None) -> Any:
    """One reference run (two periods) of the controller ``cfg`` on ``twin``'s plant, through
    the daemon's cycle with the twin's tracker and the in-process MCU of config/sim.yaml."""
    from controller.cli.simrun import cycle_config, load_sim_config
    from controller.runtime.clock import SimClock
    from controller.runtime.lockstep import LockstepDevices, run_lockstep
    from sim.devices.inprocess_mcu import InProcessMcu
    from sim.devices.tracker_model import SimTracker, TrackerModel
    from sim.devices.virtual_mcu import McuModel
    from sim.plant.twin import TwinPlant

    loaded = load_sim_config()
    c = loaded.config
    geo = c.tracker.geometry
    tw = twin.config.tracker
    clock = SimClock(wall_epoch_ns=0)
    model = TrackerModel(
        length_m=defaults.ACTIVE_LENGTH_M, tangent_axis=geo.tangent_axis,
        normal_axis=geo.normal_axis or (0.0, 0.0, 1.0), position_noise_m=tw.position_noise_m,
        orientation_noise_deg=tw.orientation_noise_deg, seed=tw.seed)
    tracker = SimTracker(model, clock.now, sample_period_s=1.0 / tw.rate_hz,
                         latency_s=tw.latency_s, max_age_s=c.tracker.max_age_s + tw.latency_s)
    mcu = InProcessMcu(McuModel(now_s=clock.now()), clock.now,
                       watchdog_timeout_ms=c.mcu.command_timeout_ms)
    devs = LockstepDevices(TwinPlant(twin.config.thermal, twin.model), tracker, mcu, clock)
    ref = references.Reference(kind, freq_hz)  # type: ignore[arg-type]
    ctrl = build_controller(cfg, model=controller_model or twin.model)
    return run_lockstep(cycle_config(loaded, ctrl, ref), devs, 2.0 * ref.period_s,
                        1.0 / c.loop.rate_hz)


def score_result(result: Any, freq_hz: float) -> tuple[float, float, float]:
    """(RMS error deg, RMS volts, RMS Δvolts per cycle) over the second period."""
    p = 1.0 / freq_hz
    w = result.window(p, 2 * p)
    dv = np.diff(result.volts[w])
    chatter = float(np.sqrt(np.mean(dv * dv))) if dv.size else 0.0
    return result.rms_error_deg(p, 2 * p), result.rms_volts(p, 2 * p), chatter


@dataclass(frozen=True)
class TwinEvaluator:
    """``evaluate(cfg) -> score`` on the twin file ``twin_path`` (module docstring). Picklable:
    it carries paths and numbers; each process loads (and caches) the twin itself."""

    twin_path: str
    penalty_volts: float = 0.0
    penalty_chatter: float = 0.0
    controller_model: str | None = None  # the controller's HRNN file; None: the twin's

    def twin(self) -> Any:
        return _twin(self.twin_path)

    def runs(self, cfg: Any) -> list[tuple[float, float, float, int]]:
        tw = self.twin()
        cm = _model(self.controller_model) if self.controller_model else None
        out = []
        for kind, f in REFERENCES:
            r = run_on_twin(tw, cfg, kind, f, cm)
            out.append((*score_result(r, f), r.faults))
        return out

    def __call__(self, cfg: Any) -> float:
        try:
            runs = self.runs(cfg)
        except (ValueError, FloatingPointError, ArithmeticError):
            return math.inf
        err = [e + (FAULT_PENALTY_DEG if faults else 0.0) for e, _, _, faults in runs]
        return float(np.mean(err) + self.penalty_volts * np.mean([v for _, v, _, _ in runs])
                     + self.penalty_chatter * np.mean([c for _, _, c, _ in runs]))


# --- parallel maps ----------------------------------------------------------------------------


def process_map(workers: int) -> tuple[tn.MapFn | None, Any]:
    """A ``map_fn`` over a local process pool of ``workers`` (None: serial), and the pool."""
    if workers <= 1:
        return None, None
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(max_workers=workers)
    return pool.map, pool


def dask_client(address: str) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--dask needs dask.distributed: pip install 'smactl[dask]'") from None
    return Client(address)


# --- the commands ------------------------------------------------------------------------------


def tune_on_twin(kind: str, twin_path: str | pathlib.Path, budget: int, seed: int = 0, *,
                 base_cfg: Any = None, penalty_volts: float = 0.0, penalty_chatter: float = 0.0,
                 map_fn: tn.MapFn | None = None, progress: bool = True,
                 provenance: dict[str, Any] | None = None) -> tn.TuneResult:
    from controller.cli.progress import Progress

    ev = TwinEvaluator(str(twin_path), penalty_volts, penalty_chatter)
    ev.twin()  # a bad twin file fails here, once, with its ConfigError
    bar = Progress(budget, f"tune {kind}", "cand", enabled=progress)

    def on_gen(done: int, best: float) -> None:
        bar.set(done)
        bar.note(f"best {best:.4f}")

    try:
        return tn.tune(kind, base_cfg if base_cfg is not None else ControllerConfig(), ev,
                       budget, seed, map_fn, progress=on_gen, provenance=provenance)
    finally:
        bar.close()


def build_twin_from_sim(out: pathlib.Path, latency_s: float = 0.0,
                        model_path: pathlib.Path = DEFAULT_MODEL, volts: float = 3.4,
                        seed: int = 0) -> Any:
    """Commission a twin on the simulated bench (module docstring); writes ``out``."""
    from controller.cli.identify import run_sim, sim_heating_curve
    from controller.core.openloop import StepProfile
    from controller.ident.identification import identify_step
    from sim.plant.twin import TwinConfig, TwinThermal, twin_yaml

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
                f" config/sim.yaml, latency {latency_s * 1e3:g} ms")),
        twin_yaml)


def build_twin_from_log(out: pathlib.Path, log: pathlib.Path, model_path: pathlib.Path,
                        heating_curve: pathlib.Path | None, latency_s: float,
                        t_inf_c: float) -> Any:
    from controller.cli.identify import analyse_step, load_heating_curve
    from sim.plant.twin import TwinConfig, TwinThermal, twin_yaml

    branch = load_heating_curve(heating_curve) if heating_curve else None
    ident = analyse_step(log, branch, t_inf_c)
    if ident.gamma_k_per_s_v2 is None:
        raise ValueError(f"{log}: γ needs the heating curve (--heating-curve CSV)")
    return write_twin(out, TwinConfig(
        TwinThermal(ident.h_per_s, ident.gamma_k_per_s_v2, t_inf_c),
        _rel(model_path, out.parent), tracker_of_sim_config(latency_s),
        source=f"smactl twin --from-log {log}: h by {ident.h_method}, γ by eq 26"),
        twin_yaml)


def tracker_of_sim_config(latency_s: float) -> Any:
    from controller.cli.simrun import load_sim_config
    from sim.plant.twin import TwinTracker

    sc = load_sim_config().config.sim
    return TwinTracker(latency_s, sc.position_noise_m, sc.orientation_noise_deg,
                       sc.tracker_rate_hz)


def write_twin(out: pathlib.Path, cfg: Any, twin_yaml: Any) -> Any:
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


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "tune", help="tune a controller's gains on a twin plant (differential evolution)")
    p.add_argument("--controller", choices=sorted(tn.TUNABLE), required=True,
                   help="controller whose gains to tune")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--twin", type=pathlib.Path, help="twin file (smactl twin)")
    src.add_argument("--twin-from-sim", action="store_true",
                     help="commission a twin on the simulated bench first (smactl twin --from-sim)")
    p.add_argument("--latency-ms", type=argtypes.nonnegative, default=0.0,
                   help="with --twin-from-sim: the twin's tracker latency")
    p.add_argument("--budget", type=argtypes.positive_int, default=DEFAULT_BUDGET,
                   help=f"candidate evaluations, 6 plant runs each (default {DEFAULT_BUDGET})")
    p.add_argument("--seed", type=argtypes.nonnegative_int, default=0,
                   help="differential-evolution seed")
    p.add_argument("--penalty-volts", type=argtypes.nonnegative, default=0.0, dest="penalty_volts",
                   help="score += W x mean RMS volts")
    p.add_argument("--penalty-chatter", type=argtypes.nonnegative, default=0.0,
                   dest="penalty_chatter",
                   help="score += W x mean RMS of the per-cycle voltage change")
    par = p.add_mutually_exclusive_group()
    par.add_argument("--workers", type=argtypes.positive_int, default=os.cpu_count() or 1,
                     help="local processes (default: all cores; 1: serial)")
    par.add_argument("--dask", metavar="ADDRESS", help="run candidates on a Dask scheduler")
    p.add_argument("--options", default=None, metavar="VARIANT",
                   help="iismc: tune with these IISMC options on (a variant of smactl "
                   "iismc-study: paper, +1, +2, +1+2, +3, +4, all); written into the YAML")
    p.add_argument("-o", "--output", type=pathlib.Path, required=True, help="gains YAML")
    p.add_argument("--no-progress", action="store_true", help="no progress display")
    p.set_defaults(func=_cmd_tune)

    t: argparse.ArgumentParser = subparsers.add_parser(
        "twin", help="commission a twin plant model from identification data")
    g = t.add_mutually_exclusive_group(required=True)
    g.add_argument("--from-sim", action="store_true",
                   help="identify on the simulated bench (a step run; the shipped HRNN)")
    g.add_argument("--from-log", type=pathlib.Path, metavar="STEP.mcap",
                   help="identify from a logged step run (smactl identify step)")
    t.add_argument("--model", type=pathlib.Path, default=DEFAULT_MODEL,
                   help="HRNN trained from the lab's logs (smactl train)")
    t.add_argument("--heating-curve", type=pathlib.Path, default=None,
                   help="with --from-log: the material's heating curve CSV (for γ)")
    t.add_argument("--t-inf-c", type=argtypes.finite, default=defaults.T_INF_C,
                   help="room temperature T∞, °C")
    t.add_argument("--latency-ms", type=argtypes.nonnegative, default=0.0, help="tracker latency")
    t.add_argument("-o", "--output", type=pathlib.Path, required=True, help="twin file to write")
    t.set_defaults(func=_cmd_twin)


def _cmd_twin(args: argparse.Namespace) -> int:
    try:
        if args.from_sim:
            cfg = build_twin_from_sim(args.output, args.latency_ms / 1e3, args.model)
        else:
            cfg = build_twin_from_log(args.output, args.from_log, args.model, args.heating_curve,
                                      args.latency_ms / 1e3, args.t_inf_c)
    except (ValueError, OSError) as exc:
        print(f"smactl twin: {exc}", file=sys.stderr)
        return 2
    th = cfg.thermal
    print(f"twin: h = {th.h_per_s:.4g} 1/s, γ = {th.gamma_k_per_s_v2:.4g} K/(s V²), "
          f"T∞ = {th.t_inf_c:g} °C, tracker latency {cfg.tracker.latency_s * 1e3:g} ms; "
          f"wrote {args.output}")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    if args.budget < 1:
        print("smactl tune: --budget must be >= 1", file=sys.stderr)
        return 2
    base_cfg = None
    if args.options is not None:
        from controller.cli import iismc_study

        if args.controller != "iismc" or args.options not in iismc_study.VARIANTS:
            print(f"smactl tune: --options: an IISMC variant ({', '.join(iismc_study.VARIANTS)})"
                  f" with --controller iismc, got {args.options!r} for {args.controller}",
                  file=sys.stderr)
            return 2
        base_cfg = iismc_study.controller_config(args.options, {})
    twin_path = args.twin
    if args.twin_from_sim:
        twin_path = args.output.with_suffix(".twin.yaml")
        build_twin_from_sim(twin_path, args.latency_ms / 1e3)
        print(f"wrote {twin_path}", file=sys.stderr)
    client = pool = None
    try:
        if args.dask:
            client = dask_client(args.dask)
            map_fn: tn.MapFn | None = tn.dask_map(client)
            where = f"dask {args.dask}"
        else:
            map_fn, pool = process_map(args.workers)
            where = f"{args.workers} local process(es)"
        t0 = time.monotonic()
        res = tune_on_twin(
            args.controller, twin_path, args.budget, args.seed, base_cfg=base_cfg,
            penalty_volts=args.penalty_volts, penalty_chatter=args.penalty_chatter,
            map_fn=map_fn, progress=not args.no_progress,
            provenance={"twin": str(twin_path), "command": "smactl " + shlex.join(sys.argv[1:]),
                        "penalty_volts": args.penalty_volts,
                        "penalty_chatter": args.penalty_chatter, "parallel": where,
                        "options": args.options or "paper",
                        "score_definition": "mean RMS error (deg) over Table 2's six references,"
                                            " second period, on the twin (+ penalties)"})
        wall = time.monotonic() - t0
    except (ValueError, ConfigError) as exc:
        print(f"smactl tune: {exc}", file=sys.stderr)
        return 2
    finally:
        if pool is not None:
            pool.shutdown()
        if client is not None:
            client.close()
    res = dataclasses.replace(res, provenance={**res.provenance, "wall_s": round(wall, 1)})
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(res.to_yaml())
    gains = ", ".join(f"{k} {v:.4g} (was {res.base_gains[k]:g})" for k, v in res.gains.items())
    print(f"{args.controller}: score {res.score:.4f} after {res.evaluations} candidates "
          f"({6 * res.evaluations} plant runs, {wall:.0f} s on {where}); {gains}; "
          f"wrote {args.output}")
    return 0
