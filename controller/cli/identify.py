"""``smactl identify``: open-loop identification and training runs (paper 2.7, 2.8, 3.1).

Argparse and printing around ``controller.workflows.identify``.

    smactl identify step   --volts 3.4 --hold 20 [--off 20] [--pair 3.6] [--heating-curve CSV]
    smactl identify ramp   --rate 0.0245 --until-deg 20 [--temp-ss-c T] [--h H]
    smactl identify excite [--which train|test]

Each runs an :class:`controller.core.openloop.OpenLoop` profile through the daemon's cycle —
in lockstep with the simulated plant, tracker and MCU of config/sim.yaml on a simulated clock
(``--sim``, the default; ``controller.workflows.simrun``) — logs it to MCAP with the daemon's writer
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
import pathlib
import sys
from typing import Any

from smactl.controller.cli import argtypes
from smactl.controller.cli.jsonout import JSON_HELP, write_json
from smactl.controller.config.configfile import ConfigError
from smactl.controller.core import defaults
from smactl.controller.workflows import identify as wf


def _vs(value: float | None, true: float | None) -> str:
    if value is None or true is None:
        return ""
    return f"   [plant {true:.4g}: {100 * (value - true) / true:+.1f} %]"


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
    p.add_argument("--json", type=pathlib.Path, default=None, help=JSON_HELP)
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


def _write_json(args: argparse.Namespace, data: dict[str, Any]) -> None:
    if args.json is not None:
        write_json(args.json, data, default=str)


def _target(args: argparse.Namespace) -> wf.RunTarget:
    plant = wf.sim_plant(args.plant) if args.config is None and args.from_log is None else None
    return wf.RunTarget(args.logs, args.config, plant, not args.no_progress)


def _wrote(what: str, path: pathlib.Path) -> None:
    print(f"{what}: wrote {path}")


def _cmd_step(args: argparse.Namespace) -> int:
    req = wf.StepRequest(args.volts, args.hold, args.off, args.pair, args.heating_curve,
                         args.t_inf_c, args.seed, args.from_log, args.from_log_b)
    try:
        o = wf.identify_step(req, _target(args), on_log=_wrote)
    except ConfigError as exc:
        print(f"smactl identify step: config error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"smactl identify step: {exc}", file=sys.stderr)
        return 1
    res = o.step
    out: dict[str, Any] = {"log": str(o.log), "h_per_s": res.h_per_s,
                           "h_method": res.h_method, "gamma_k_per_s_v2":
                           res.gamma_k_per_s_v2, "h_eq25_per_s": res.h_eq25_per_s,
                           "heating_curve": o.heating_curve_source}
    t_h = o.true.h_per_s if o.true else None
    t_g = o.true.gamma_k_per_s_v2 if o.true else None
    print(f"heating curve: {o.heating_curve_source}")
    print(f"h = {res.h_per_s:.4g} 1/s  ({res.h_method}){_vs(res.h_per_s, t_h)}")
    if res.gamma_k_per_s_v2 is not None:
        print(f"γ = {res.gamma_k_per_s_v2:.4g} K/(s V²)  (eq 26 at θss = "
              f"{res.angle_ss_deg:.2f}°, Tss = {res.temp_ss_c:.2f} °C)"
              f"{_vs(res.gamma_k_per_s_v2, t_g)}")
    else:
        print("γ: needs the heating curve (--heating-curve CSV) or a ramp run")
    print(f"paper eq 25 (angle decay; biased on a hysteretic tendon): h = "
          f"{res.h_eq25_per_s:.4g} 1/s{_vs(res.h_eq25_per_s, t_h)}")
    if o.pair is not None:
        out["h_pair_per_s"] = o.pair.h_per_s
        print(f"h = {o.pair.h_per_s:.4g} 1/s  (step pair {o.pair.volts[0]:.3g} V / "
              f"{o.pair.volts[1]:.3g} V, no material data){_vs(o.pair.h_per_s, t_h)}")
    if o.true is not None:
        out["true"] = dataclasses.asdict(o.true)
    _write_json(args, out)
    return 0


def _cmd_ramp(args: argparse.Namespace) -> int:
    req = wf.RampRequest(args.rate, args.until_deg, args.hold, args.temp_ss_c, args.h_per_s,
                         args.heating_curve, args.t_inf_c, args.seed, args.from_log)
    try:
        o = wf.identify_ramp(req, _target(args), on_log=_wrote)
    except ConfigError as exc:
        print(f"smactl identify ramp: config error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"smactl identify ramp: {exc}", file=sys.stderr)
        return 1
    res = o.ramp
    t_g = o.true.gamma_k_per_s_v2 if o.true else None
    print(f"Tss = {o.temp_ss_c:.2f} °C at θss = {args.until_deg:g}° from {o.temp_ss_source}; "
          f"h = {o.h_per_s:.4g} 1/s from {o.h_source}")
    print(f"γ = {res.gamma_k_per_s_v2:.4g} K/(s V²)  (eq 26, ramp with lag correction; "
          f"crossing at {res.t_cross_s:.2f} s, {res.volts_cross:.3f} V)"
          f"{_vs(res.gamma_k_per_s_v2, t_g)}")
    print(f"γ naive eq 26 at the crossing voltage: {res.gamma_naive_k_per_s_v2:.4g}"
          f"{_vs(res.gamma_naive_k_per_s_v2, t_g)}")
    _write_json(args, {"log": str(o.log), "gamma_k_per_s_v2": res.gamma_k_per_s_v2,
                       "gamma_naive_k_per_s_v2": res.gamma_naive_k_per_s_v2,
                       "temp_ss_c": o.temp_ss_c, "h_per_s": o.h_per_s,
                       "t_cross_s": res.t_cross_s,
                       "true": None if o.true is None else dataclasses.asdict(o.true)})
    return 0


def _cmd_excite(args: argparse.Namespace) -> int:
    if args.from_log is not None:
        print("smactl identify excite: nothing to analyse; train with `smactl train LOG…`",
              file=sys.stderr)
        return 2
    try:
        prof, path = wf.excite(args.which, _target(args), args.seed)
    except ConfigError as exc:
        print(f"smactl identify excite: config error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"smactl identify excite: {exc}", file=sys.stderr)
        return 1
    print(f"{prof.name} excitation, {prof.duration_s:g} s "
          f"({round(prof.duration_s / wf.DT_S)} cycles): wrote {path}")
    _write_json(args, {"log": str(path), "which": args.which})
    return 0
