"""``smactl commission``: from nothing to a tuned controller for a new beam, in one command.

    smactl commission --config FILE [--sim] [--out DIR] [--json F] [--plant SPEC]
                      [--heating-curve CSV] [--t-inf-c T] [--excitation-stretch S]
                      [--restart-from STAGE] [--until STAGE]

Argparse and printing around ``controller.workflows.commission`` (whose docstring lists the
stages, resuming and the bench time). A config whose ``controller.kind`` drives a tendon pair
(``pair-iismc``, ``pair-pi``; e.g. config/sim-pair.yaml) commissions the pair, on the bench or
with ``--sim`` (``controller.workflows.commission_pair``: per-tendon stages).
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
from typing import Any

from smactl.controller.cli import argtypes
from smactl.controller.cli.jsonout import JSON_HELP, write_json
from smactl.controller.config.configfile import ConfigError
from smactl.controller.core import defaults
from smactl.controller.workflows.commission import (
    STAGES,
    Context,
    StageError,
    _jsonable,
    commission,
)
from smactl.controller.workflows.commission_pair import PAIR_STAGES
from smactl.controller.workflows.simrun import load_plant

ALL_STAGES = tuple(dict.fromkeys(STAGES + PAIR_STAGES))  # one tendon's, then a pair's


def _echo(msg: str) -> None:
    print(msg, flush=True)


# --- CLI -------------------------------------------------------------------------------------


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "commission", help="a new beam from nothing to a validated model and gains (guided)")
    p.add_argument("--config", type=pathlib.Path, default=None,
                   help="daemon config (the bench's; with --sim default config/sim.yaml)")
    p.add_argument("--sim", action="store_true",
                   help="lockstep on the simulated plant instead of the bench")
    p.add_argument("--plant", default=None, metavar="SPEC",
                   help="with --sim: a plant YAML, or module:factory returning any object with "
                   "the lockstep plant protocol "
                   "(e.g. smactl.sim.plant.example_user_plant:make_plant)")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("logs/commission"),
                   help="folder for stage files, logs, model, config, report")
    p.add_argument("--json", type=pathlib.Path, default=None, help=JSON_HELP)
    p.add_argument("--heating-curve", type=pathlib.Path, default=None, dest="heating_curve",
                   help="CSV temp_c,angle_deg: the lab's heating curve (γ from eq 26); "
                   "without it the nominal γ")
    p.add_argument("--t-inf-c", type=argtypes.finite, default=defaults.T_INF_C, dest="t_inf_c",
                   help=f"room temperature T∞, °C (default {defaults.T_INF_C:g}: measure it)")
    p.add_argument("--excitation-stretch", type=argtypes.positive, default=1.0, dest="stretch",
                   help="slow the training/testing excitations by this factor (a poor HRNN or "
                   "thermal verdict suggests 2; below 1 shortens them: 0.1 for a quick look)")
    p.add_argument("--seed", type=argtypes.nonnegative_int, default=0,
                   help="tracker-noise seed (simulator)")
    p.add_argument("--cool-s", type=argtypes.nonnegative, default=10.0, dest="cool_s",
                   help="bench: wait this long before each run so the beam starts cold")
    p.add_argument("--restart-from", choices=ALL_STAGES, default=None, dest="restart_from",
                   help="discard this stage and the later ones, then run them again (a pair: "
                   f"{', '.join(PAIR_STAGES)})")
    p.add_argument("--until", choices=ALL_STAGES, default=None,
                   help="stop after this stage (rerun later to continue)")
    p.add_argument("--tune-ensemble", default=None, metavar="SPEC", dest="tune_ensemble",
                   help="tune stage: tune over an ensemble of twins around the commissioned one "
                   "('default' or an ensemble YAML, as smactl tune --ensemble; docs/tuning.md) "
                   "instead of the twin alone")
    p.add_argument("--tune-budget", type=argtypes.positive_int, default=None, dest="tune_budget",
                   help="tune stage: candidates (default 20; 40 with --tune-ensemble)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    from smactl.controller.workflows.simrun import SIM_CONFIG

    config = args.config
    if config is None:
        if not args.sim:
            print("smactl commission: give --config FILE (the bench's daemon config), or --sim",
                  file=sys.stderr)
            return 2
        config = SIM_CONFIG
    if not config.is_file():
        print(f"smactl commission: {config}: no such file", file=sys.stderr)
        return 2
    if args.plant is not None and not args.sim:
        print("smactl commission: --plant needs --sim", file=sys.stderr)
        return 2
    if not (math.isfinite(args.stretch) and 0.1 <= args.stretch <= 10):
        print("smactl commission: --excitation-stretch must be within [0.1, 10]",
              file=sys.stderr)
        return 2
    from smactl.controller.workflows.tune import min_budget

    least = min_budget("iismc", args.tune_ensemble is not None)
    if args.tune_budget is not None and args.tune_budget < least:
        print(f"smactl commission: --tune-budget {args.tune_budget}: the tune stage's search "
              f"needs at least {least} candidates (one population)", file=sys.stderr)
        return 2
    try:
        ensemble = args.tune_ensemble
        if ensemble is not None:  # a bad file fails now, not after the bench stages
            from smactl.controller.workflows.ensemble import load_spec

            load_spec(ensemble)
            ensemble = ensemble if ensemble == "default" else str(pathlib.Path(ensemble).resolve())
        factory, params = load_plant(args.plant)
        ctx = Context(out=args.out.resolve(), config=config.resolve(), sim=args.sim,
                      plant_spec=args.plant, heating_curve=args.heating_curve,
                      t_inf_c=args.t_inf_c, stretch=args.stretch, seed=args.seed,
                      cool_s=args.cool_s, show_progress=not args.no_progress,
                      plant_factory=factory, plant_params=params, echo=_echo,
                      tune_ensemble=ensemble, tune_budget=args.tune_budget)
        result = commission(ctx, args.restart_from, args.until)
    except ConfigError as exc:
        print(f"smactl commission: config error: {exc}", file=sys.stderr)
        return 2
    except (StageError, ValueError) as exc:
        print(f"smactl commission: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("smactl commission: interrupted; rerun the same command to continue "
              "(finished stages are kept)", file=sys.stderr)
        return 130
    print(f"bench time {result['bench_time_s']:.0f} s; stages took "
          f"{result['stage_seconds_total']:.0f} s of wall time in all")
    if args.json is not None:
        write_json(args.json, result, default=_jsonable)
        if str(args.json) != "-":
            print(f"wrote {args.json}")
    return 0
