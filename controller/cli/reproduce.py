"""``smactl reproduce``: the paper's Table 2 on the simulated plant, IISMC against PI.

Argparse and printing around ``controller.workflows.reproduce`` (whose docstring says how the
runs are made and scored): the table beside the paper's hardware figures, the HRNN's quality,
bound (8), the PNG plots, and optionally a JSON summary (``--json``). ``--tuned [GAINS.yaml
...]`` adds the rows ``pi-tuned`` and ``iismc-tuned`` (default file config/tuned-gains.yaml);
``--perturb`` changes the scored plant only. ``--seeds N`` (default 5 with ``--tuned``, else 1)
runs everything over N tracker-noise seeds and prints every figure as mean ± 95 % interval and
each ratio's verdict (win / loss / no difference shown); with one seed the single-run tables.
``--workers`` runs the runs on local processes. ``--plant SPEC --model HRNN.json --tuned A.yaml
[B.yaml]`` scores those gains (either kind or both, rows ``<kind>-tuned``) on any plant: a plant
YAML or ``module:factory``, as ``smactl commission --plant``. ``--pair``: the antagonistic
pair's bidirectional Table 2, tuned vs tuned (``controller.cli.pair_fight``).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from dataclasses import replace
from typing import Any

import numpy as np

from smactl.controller.cli import argtypes
from smactl.controller.cli.jsonout import JSON_HELP, write_json
from smactl.controller.config.controller_config import DEFAULT_MODEL, ControllerConfig
from smactl.controller.core import defaults
from smactl.controller.workflows.reproduce import (
    REFERENCES,
    TUNED_GAINS,
    TUNED_KINDS,
    Reproduction,
    RunRow,
    load_tuned,
    reproduce,
)
from smactl.controller.workflows.tune import process_map


def format_table(rows: list[RunRow]) -> str:
    by = {(r.reference, r.freq_hz, r.controller): r for r in rows}
    lines = [
        "reference        |  IISMC err  PI err  ratio | IISMC V  PI V |"
        " paper: IISMC err  PI err  IISMC V  PI V",
        "-" * 108,
    ]
    for kind, f in REFERENCES:
        i, p = by[(kind, f, "iismc")], by[(kind, f, "pi")]
        pe = defaults.TABLE2[(kind, f)]
        lines.append(
            f"{kind:5s} {f:5.3f} Hz     |  {i.rms_error_deg:8.3f}  {p.rms_error_deg:6.3f}"
            f"  {i.rms_error_deg / p.rms_error_deg:5.2f} | {i.rms_volts:7.2f} {p.rms_volts:5.2f} |"
            f"        {pe[0]:5.2f}     {pe[1]:5.2f}    {pe[2]:5.2f}  {pe[3]:5.2f}"
        )
    ratios = [
        by[(k, f, "iismc")].rms_error_deg / by[(k, f, "pi")].rms_error_deg for k, f in REFERENCES
    ]
    lines.append(
        f"IISMC error is {100 * (1 - np.mean(ratios)):.1f} ± {100 * np.std(ratios):.1f} % below"
        " PI's (paper: 33.2 ± 5.3 %)"
    )
    if any(r.controller == "pi-tuned" for r in rows):
        lines += ["", format_tuned(by)]
    return "\n".join(lines)


def format_tuned(by: dict[tuple[str, float, str], RunRow]) -> str:
    """All four controllers: RMS error (deg) and RMS volts, and the ratio to the tuned PI."""
    cs = ("iismc", "pi", "iismc-tuned", "pi-tuned")
    lines = ["RMS error (deg)  | " + "  ".join(f"{c:>11s}" for c in cs)
             + " | iismc-tuned/pi-tuned  iismc/pi-tuned | RMS V: "
             + " ".join(f"{c:>11s}" for c in cs), "-" * 159]
    ratios_t, ratios_p = [], []
    for kind, f in REFERENCES:
        r = {c: by[(kind, f, c)] for c in cs}
        rt = r["iismc-tuned"].rms_error_deg / r["pi-tuned"].rms_error_deg
        rp = r["iismc"].rms_error_deg / r["pi-tuned"].rms_error_deg
        ratios_t.append(rt)
        ratios_p.append(rp)
        lines.append(f"{kind:5s} {f:5.3f} Hz     | "
                     + "  ".join(f"{r[c].rms_error_deg:11.3f}" for c in cs)
                     + f" | {rt:20.2f}  {rp:14.2f} |        "
                     + " ".join(f"{r[c].rms_volts:11.2f}" for c in cs))
    mean = {c: float(np.mean([by[(k, f, c)].rms_error_deg for k, f in REFERENCES])) for c in cs}
    lines.append("mean RMS error   | " + "  ".join(f"{mean[c]:11.3f}" for c in cs))
    lines.append(f"tuned IISMC error vs tuned PI: {100 * (np.mean(ratios_t) - 1):+.1f} ± "
                 f"{100 * np.std(ratios_t):.1f} % (negative: the IISMC is better); the paper's "
                 f"IISMC vs tuned PI: {100 * (np.mean(ratios_p) - 1):+.1f} %")
    return "\n".join(lines)


def _pm(fig: dict[str, Any], digits: int = 3) -> str:
    hw = fig.get("half_width")
    return f"{fig['mean']:.{digits}f} ± " + ("—" if hw is None else f"{hw:.{digits}f}")


def _ci(fig: dict[str, Any]) -> str:
    lo, hi = fig.get("low"), fig.get("high")
    span = "[—]" if lo is None or hi is None else f"[{lo:.3f}, {hi:.3f}]"
    return f"{fig['mean']:.3f} {span}"


def format_stats(stat: dict[str, Any]) -> str:
    """The figures of ``controller.workflows.reproduce.statistics``: per controller mean ± 95 %
    interval over the seeds, then each ratio with its interval and verdict."""
    seeds, cs = stat["seeds"], list(stat["controllers"])
    conf = round(100 * stat["confidence"])
    first = stat["controllers"][cs[0]]["references"]
    refs = [f"{r['reference']:5s} {r['freq_hz']:5.3f} Hz" for r in first]
    mean = f"mean of {len(refs)}"
    lines = [f"{len(seeds)} tracker-noise seed{'s' if len(seeds) != 1 else ''} "
             f"({', '.join(map(str, seeds))}): mean ± {conf} % "
             "interval (Student t over seeds)",
             "RMS error (deg)  | " + " ".join(f"{c:>15s}" for c in cs), "-" * (19 + 16 * len(cs))]
    for i, label in enumerate(refs):
        lines.append(f"{label:16s} | " + " ".join(
            f"{_pm(stat['controllers'][c]['references'][i]['rms_error_deg']):>15s}" for c in cs))
    lines.append(f"{mean:16s} | " + " ".join(
        f"{_pm(stat['controllers'][c]['mean']['rms_error_deg']):>15s}" for c in cs))
    lines.append(f"{'RMS volts, mean':16s} | " + " ".join(
        f"{_pm(stat['controllers'][c]['mean']['rms_volts'], 2):>15s}" for c in cs))
    for rt in stat["ratios"]:
        lines += ["", f"{rt['pair']} (RMS error ratio, paired by seed; {conf} % interval)",
                  f"{'reference':16s} | {'ratio [interval]':>23s} | verdict", "-" * 63]
        for label, r in zip(refs, rt["references"], strict=True):
            lines.append(f"{label:16s} | {_ci(r['ratio']):>23s} | {r['verdict']}")
        m = rt["mean"]
        lines.append(f"{mean:16s} | {_ci(m['ratio']):>23s} | {m['verdict']}")
        wins = sum(r["verdict"] == "win" for r in rt["references"])
        losses = sum(r["verdict"] == "loss" for r in rt["references"])
        lines.append(f"{rt['numerator']} wins {wins}, loses {losses}, no difference shown on "
                     f"{len(refs) - wins - losses} of {len(refs)} references")
    return "\n".join(lines)


def print_reproduction(r: Reproduction, out: Any = None) -> None:
    out = sys.stdout if out is None else out
    model, fit, inv, bound = r.model, r.model.training.get("fit", {}), r.inverse, r.bound
    if len(r.seeds) > 1 or not {"iismc", "pi"} <= {x.controller for x in r.rows}:
        print(format_stats(r.stats), file=out)
    else:
        print(format_table(r.rows), file=out)
    print(
        f"HRNN: {model.n_neurons} neurons ({fit.get('method', '?')}), cost (19) train"
        f" {_fmt(fit.get('train_cost'))} / test {_fmt(fit.get('test_cost'))}, test RMS"
        f" {_fmt(fit.get('test_rms_deg'))}°, Σw² = {model.constraint_sum:.4f}",
        file=out,
    )
    if inv is None or bound is None:  # another plant than the shipped one: no data of it here
        for p in r.plots:
            print(f"wrote {p}", file=out)
        return
    print(
        f"inverse HRNN vs plant temperature on testing data: max {inv.max_k:.2f} K,"
        f" RMS {inv.rms_k:.2f} K (paper, hardware: max 11.3 K)",
        file=out,
    )
    print(
        f"switching gain bound (8): k ≥ {bound.k_min_v2:.2f} V² (F = h·ΔT = "
        f"{bound.big_f_k_per_s:.2f} K/s, G = {bound.big_g}, η = {bound.eta_k_per_s} K/s,"
        f" |u_eq| ≤ {r.u_eq_max:.1f} V²); k = {bound.k_used_v2:g} V²"
        f" {'satisfies' if bound.satisfied else 'VIOLATES'} it",
        file=out,
    )
    for p in r.plots:
        print(f"wrote {p}", file=out)


def _fmt(x: Any) -> str:
    return "?" if x is None else f"{x:.3g}"


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "reproduce", help="the paper's Table 2 in simulation: IISMC vs PI on six references"
    )
    p.add_argument("--model", type=pathlib.Path, default=DEFAULT_MODEL, help="HRNN model file")
    p.add_argument(
        "--perturb", default="", help="scale/shift the plant, e.g. h=0.8,gamma=1.2,t_inf=+2"
    )
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("logs/reproduce"),
                   help="folder for the runs' logs and plots")
    p.add_argument("--json", type=pathlib.Path, default=None, help=JSON_HELP)
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument(
        "--no-anti-windup", action="store_true", help="IISMC/PI integrators without anti-windup"
    )
    p.add_argument("--tracker-noise", type=argtypes.nonnegative, default=1.0, dest="tracker_noise",
                   help="scale of config/sim.yaml's tracker noise (default 1; 0: none)")
    p.add_argument("--tracker-latency-ms", type=argtypes.nonnegative, default=0.0,
                   dest="latency_ms",
                   help="latency of the simulated tracker (default 0)")
    p.add_argument("--tuned", nargs="*", type=pathlib.Path, default=None, metavar="GAINS.yaml",
                   help="add pi-tuned and iismc-tuned rows with gains from smactl tune "
                        "(default file: config/tuned-gains.yaml)")
    p.add_argument("--seeds", type=argtypes.positive_int, default=None, metavar="N",
                   help="run everything over N tracker-noise seeds (config/sim.yaml's sim.seed + "
                        "0..N-1) and report mean ± 95 %% interval and win/loss per reference "
                        "(default 5 with --tuned, else 1)")
    p.add_argument("--plant", default=None, metavar="SPEC",
                   help="score the --tuned gains on this plant: a plant YAML or module:factory "
                        "(as commission --plant); rows <kind>-tuned only")
    p.add_argument("--workers", type=argtypes.positive_int, default=1,
                   help="local processes for the runs (default 1)")
    p.add_argument("--pair", action="store_true",
                   help="the antagonistic pair's bidirectional Table 2 (+-20 deg about 0): the "
                        "tuned pair IISMC vs the tuned PI pair on config/plant-pair.yaml "
                        "(--tuned default: config/tuned-gains-pair.yaml; --seeds default 5)")
    p.add_argument("--with-default", action="store_true", dest="with_default",
                   help="with --pair: also score the untuned antagonistic IISMC")
    p.add_argument("--no-progress", action="store_true", help="no progress display")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    if args.pair:
        from smactl.controller.cli import pair_fight

        return pair_fight.run(args)
    if args.with_default:
        print("smactl reproduce: --with-default needs --pair", file=sys.stderr)
        return 2
    cfg = ControllerConfig()
    if args.no_anti_windup:
        cfg = replace(
            cfg,
            smc=replace(cfg.smc, anti_windup=False),
            pi=replace(cfg.pi, anti_windup=False),
        )
    tuned = None
    if args.plant is not None and not args.tuned:
        print("smactl reproduce: --plant needs the gains to score: --tuned A.yaml [B.yaml]",
              file=sys.stderr)
        return 2
    if args.tuned is not None:
        tuned = load_tuned(args.tuned or [TUNED_GAINS], cfg,
                           require=() if args.plant is not None else TUNED_KINDS)
    seeds = args.seeds if args.seeds is not None else (5 if tuned is not None else 1)
    map_fn, pool = process_map(args.workers)
    try:
        r = reproduce(args.model, args.perturb, args.out, cfg, plots=not args.no_plots,
                      progress=not args.no_progress,
                      tracker_noise=args.tracker_noise, tuned=tuned,
                      latency_s=args.latency_ms / 1e3, seeds=seeds, map_fn=map_fn,
                      plant_spec=args.plant)
    except ValueError as exc:
        print(f"smactl reproduce: {exc}", file=sys.stderr)
        return 2
    finally:
        if pool is not None:
            pool.shutdown()
    print_reproduction(r)
    if args.json is not None:
        write_json(args.json, r.summary)
        if str(args.json) != "-":
            print(f"wrote {args.json}")
    return 0
