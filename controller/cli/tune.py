"""``smactl tune`` and ``smactl twin``: gains tuned on a twin, never on the plant scored.

``smactl twin --from-sim -o twin.yaml`` commissions a twin the way a lab would, on the simulated
bench: a 3.4 V step run through the daemon's cycle on the simulated plant (``smactl identify
step --sim``), h and γ identified from its log-equivalent (tracker angle and applied volts,
with the simulated bench's heating curve as the material data), the HRNN trained from the
simulated excitation runs (the shipped ``config/hrnn-default.json``, whose ``training`` block
records exactly that: ``smactl identify excite --sim`` + ``smactl train``), and the tracker's
noise as config/sim.yaml states it (``--latency-ms`` adds a latency). ``smactl twin --from-log
STEP.mcap`` does the same from a logged step run (hardware or sim), with ``--model``.

``smactl tune --controller pi|iismc --twin TWIN.yaml -o gains.yaml`` then searches the gains on
the twin (``controller.workflows.tune``: Table 2's six references through the daemon's cycle,
the second period scored, plus optional voltage/chatter penalties ``--penalty-volts W_v``,
``--penalty-chatter W_c``). Candidates run in parallel on local processes (``--workers``,
default all cores) or on a Dask cluster (``--dask ADDRESS``). ``--budget N`` candidate
evaluations (6 N plant runs), the same for both controllers.

``--ensemble SPEC`` (``default``, or an ensemble YAML file) scores each candidate over an
ensemble of twins made from the twin file (``controller.workflows.ensemble``: h, γ, T∞, latency,
lag, noise seed and angle-model error varied; mean + CVaR of the members' errors) and searches
with DE then a compass search (``--popsize-per-param``, ``--refine-fraction`` override it).

Argparse and printing around ``controller.workflows.tune`` and ``controller.workflows.twin``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pathlib
import shlex
import sys
import time
from typing import Any

from smactl.controller.cli import argtypes
from smactl.controller.config.configfile import ConfigError
from smactl.controller.config.controller_config import DEFAULT_MODEL
from smactl.controller.core import defaults
from smactl.controller.ident import tune as tn
from smactl.controller.workflows.tune import DEFAULT_BUDGET, candidate_map, tune_on_twin
from smactl.controller.workflows.twin import build_twin_from_log, build_twin_from_sim

PAIR_KINDS = ("pair-iismc", "pair-pi")


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "tune", help="tune a controller's gains on a twin plant (differential evolution)")
    p.add_argument("--controller", choices=[*sorted(tn.TUNABLE), *PAIR_KINDS], required=True,
                   help="controller whose gains to tune (pair-iismc, pair-pi: the antagonistic "
                        "pair, on its tuning plants; no twin)")
    src = p.add_mutually_exclusive_group()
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
                   help="iismc: tune with these IISMC options on (a variant of "
                   "smactl.controller.workflows.iismc_variants: paper, +1, +2, +1+2, +3, +4, all); "
                   "written into the YAML")
    p.add_argument("--ensemble", default=None, metavar="SPEC",
                   help="score over an ensemble of twins made from the twin: 'default' or an "
                   "ensemble YAML file (docs/tuning.md, 'Tuning over an ensemble')")
    p.add_argument("--popsize-per-param", type=argtypes.positive_int, default=None,
                   help="DE population per gain (default 4; 2 with --ensemble)")
    p.add_argument("--refine-fraction", type=float, default=None,
                   help="share of the budget for the compass search after DE, 0..0.9 "
                   "(default 0; 0.4 with --ensemble)")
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
    if args.controller in PAIR_KINDS:
        return _cmd_tune_pair(args)
    if args.twin is None and not args.twin_from_sim:
        print("smactl tune: one of --twin, --twin-from-sim is required", file=sys.stderr)
        return 2
    if args.refine_fraction is not None and not 0.0 <= args.refine_fraction <= 0.9:
        print("smactl tune: --refine-fraction must be in 0..0.9", file=sys.stderr)
        return 2
    base_cfg = None
    if args.options is not None:
        from smactl.controller.workflows import iismc_variants

        if args.controller != "iismc" or args.options not in iismc_variants.VARIANTS:
            print(f"smactl tune: --options: an IISMC variant "
                  f"({', '.join(iismc_variants.VARIANTS)})"
                  f" with --controller iismc, got {args.options!r} for {args.controller}",
                  file=sys.stderr)
            return 2
        base_cfg = iismc_variants.controller_config(args.options, {})
    twin_path = args.twin
    if args.twin_from_sim:
        twin_path = args.output.with_suffix(".twin.yaml")
        build_twin_from_sim(twin_path, args.latency_ms / 1e3)
        print(f"wrote {twin_path}", file=sys.stderr)
    try:
        with candidate_map(args.workers, args.dask) as (map_fn, where):
            t0 = time.monotonic()
            res = tune_on_twin(
                args.controller, twin_path, args.budget, args.seed, base_cfg=base_cfg,
                penalty_volts=args.penalty_volts, penalty_chatter=args.penalty_chatter,
                map_fn=map_fn, progress=not args.no_progress, ensemble=args.ensemble,
                popsize_per_param=args.popsize_per_param, refine_fraction=args.refine_fraction,
                provenance={"twin": str(twin_path),
                            "command": "smactl " + shlex.join(sys.argv[1:]),
                            "penalty_volts": args.penalty_volts,
                            "penalty_chatter": args.penalty_chatter, "parallel": where,
                            "options": args.options or "paper",
                            "score_definition": _score_definition(args.ensemble)})
            wall = time.monotonic() - t0
    except (ValueError, ConfigError) as exc:
        print(f"smactl tune: {exc}", file=sys.stderr)
        return 2
    res = dataclasses.replace(res, provenance={**res.provenance, "wall_s": round(wall, 1)})
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(res.to_yaml())
    gains = ", ".join(f"{k} {v:.4g} (was {res.base_gains[k]:g})" for k, v in res.gains.items())
    runs = int(res.provenance.get("plant_runs_per_candidate", 6))
    over = (f" over {res.provenance['ensemble_members']} twins ({args.ensemble})"
            if args.ensemble else "")
    print(f"{args.controller}: score {res.score:.4f}{over} after {res.evaluations} candidates "
          f"({runs * res.evaluations} plant runs, {wall:.0f} s on {where}); {gains}; "
          f"wrote {args.output}")
    return 0


def _score_definition(ensemble: str | None) -> str:
    if ensemble is None:
        return ("mean RMS error (deg) over Table 2's six references, second period, on the twin"
                " (+ penalties)")
    return ("ensemble objective (docs/tuning.md, 'Tuning over an ensemble'): (1 - b) mean + b "
            "CVaR_q of the members' weighted RMS errors (deg, + penalties), ensemble "
            f"{ensemble}")


def _cmd_tune_pair(args: argparse.Namespace) -> int:
    """``--controller pair-iismc|pair-pi``: ``controller.workflows.pair_fight.tune_pair`` on
    its tuning plants (no twin; the search is fixed, the same for both)."""
    from smactl.controller.runtime.progress import Progress
    from smactl.controller.workflows import pair_fight as pf

    unused = [name for name, given in (
        ("--twin", args.twin is not None), ("--twin-from-sim", args.twin_from_sim),
        ("--ensemble", args.ensemble is not None), ("--options", args.options is not None),
        ("--popsize-per-param", args.popsize_per_param is not None),
        ("--refine-fraction", args.refine_fraction is not None),
        ("--penalty-volts", args.penalty_volts != 0.0),
        ("--penalty-chatter", args.penalty_chatter != 0.0)) if given]
    if unused:
        print(f"smactl tune: --controller {args.controller} tunes on the pair's own tuning "
              f"plants with one search for both pair controllers: {', '.join(unused)} "
              "cannot be used with it", file=sys.stderr)
        return 2
    bar = Progress(args.budget, f"tune {args.controller}", "cand",
                   enabled=not args.no_progress)

    def on_gen(done: int, best: float) -> None:
        bar.set(done)
        bar.note(f"best {best:.4f}")

    try:
        with candidate_map(args.workers, args.dask) as (map_fn, where):
            t0 = time.monotonic()
            res = pf.tune_pair(args.controller, args.budget, args.seed, map_fn,
                               progress=on_gen,
                               provenance={"command": "smactl " + shlex.join(sys.argv[1:]),
                                           "parallel": where})
            wall = time.monotonic() - t0
    except (ValueError, ConfigError) as exc:
        print(f"smactl tune: {exc}", file=sys.stderr)
        return 2
    finally:
        bar.close()
    res = dataclasses.replace(res, provenance={**res.provenance, "wall_s": round(wall, 1)})
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(res.to_yaml())
    gains = ", ".join(f"{k} {v:.4g} (was {res.base_gains[k]:g})" for k, v in res.gains.items())
    runs = int(res.provenance["plant_runs_per_candidate"])
    print(f"{args.controller}: score {res.score:.4f} after {res.evaluations} candidates "
          f"({runs * res.evaluations} plant runs, {wall:.0f} s on {where}); {gains}; "
          f"wrote {args.output}")
    return 0
