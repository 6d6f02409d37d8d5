"""``smactl reproduce --pair``: the antagonistic pair's bidirectional Table 2, tuned vs tuned.

Printing and argument checks around ``controller.workflows.pair_fight`` (whose docstring says
how the references are scaled, how both controllers were tuned and how they are scored).
``--tuned FILE ...`` (default config/tuned-gains-pair.yaml) must hold gains for both
``pair-iismc`` and ``pair-pi`` (``smactl tune --controller pair-iismc|pair-pi -o``);
``--seeds N`` (default 5) tracker-noise seeds; ``--json F`` the summary; ``--perturb
h=..,gamma=..,t_inf=..`` scores on the pair with both tendons perturbed so (a held-out plant).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

#: options of ``smactl reproduce`` that change the single tendon's runs and mean nothing here
SINGLE_ONLY = (("--plant", "plant", None), ("--tracker-latency-ms", "latency_ms", 0.0),
               ("--tracker-noise", "tracker_noise", 1.0),
               ("--no-anti-windup", "no_anti_windup", False))


def _pm(fig: dict[str, Any], digits: int = 3) -> str:
    hw = fig.get("half_width")
    return f"{fig['mean']:.{digits}f} ± " + ("—" if hw is None else f"{hw:.{digits}f}")


def _ci(fig: dict[str, Any]) -> str:
    lo, hi = fig.get("low"), fig.get("high")
    return f"{fig['mean']:.3f} " + ("[—]" if lo is None or hi is None else f"[{lo:.3f}, {hi:.3f}]")


def format_fight(summary: dict[str, Any]) -> str:
    """Per reference: each controller's RMS error and mean Σ V² (mean ± 95 % interval over the
    seeds), the paired ratio with its interval and verdict; the mean row; the target."""
    stat = summary["statistics"]
    labels = list(stat["controllers"])
    conf = round(100 * stat["confidence"])
    seeds = stat["seeds"]
    lines = [f"bidirectional Table 2 (±20° about 0°) on {summary['plant']}, {len(seeds)} "
             f"tracker-noise seed(s) ({', '.join(map(str, seeds))}): mean ± {conf} % interval; "
             "ΣV² = mean Σ V² (W·Ω)",
             f"{'reference':15s} | " + " | ".join(f"{c + ' err (°)':>20s} {'ΣV²':>11s}"
                                                  for c in labels)
             + f" | {'ratio [interval]':>22s} | verdict"]
    lines.append("-" * len(lines[-1]))
    ratio = stat.get("ratio")
    first = stat["controllers"][labels[0]]["references"]
    for i, r in enumerate(first):
        cells = " | ".join(
            f"{_pm(stat['controllers'][c]['references'][i]['rms_error_deg']):>20s} "
            f"{_pm(stat['controllers'][c]['references'][i]['mean_v2'], 2):>11s}" for c in labels)
        tail = (f" | {_ci(ratio['references'][i]['ratio']):>22s} | "
                f"{ratio['references'][i]['verdict']}") if ratio else ""
        lines.append(f"{r['reference']:5s} {r['freq_hz']:5.3f} Hz | {cells}{tail}")
    cells = " | ".join(f"{_pm(stat['controllers'][c]['mean']['rms_error_deg']):>20s} "
                       f"{_pm(stat['controllers'][c]['mean']['mean_v2'], 2):>11s}"
                       for c in labels)
    tail = (f" | {_ci(ratio['mean']['ratio']):>22s} | {ratio['mean']['verdict']}"
            if ratio else "")
    lines.append(f"{'mean of 6':15s} | {cells}{tail}")
    if ratio:
        m = ratio["mean"]
        wins = sum(r["verdict"] == "win" for r in ratio["references"])
        losses = sum(r["verdict"] == "loss" for r in ratio["references"])
        lines.append(f"{ratio['pair']}: wins {wins}, loses {losses}, no difference shown on "
                     f"{len(first) - wins - losses} of {len(first)}; target mean ratio ≤ "
                     f"{m['target_ratio']:g}: {m['target_verdict']} (ratio {_ci(m['ratio'])})")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """``smactl reproduce --pair`` (module docstring); 2 on a usage error."""
    from smactl.controller.cli.jsonout import write_json
    from smactl.controller.config.configfile import ConfigError
    from smactl.controller.runtime.progress import Progress
    from smactl.controller.workflows import pair_fight as pf
    from smactl.controller.workflows.reproduce import noise_seeds
    from smactl.controller.workflows.tune import process_map

    given = [opt for opt, dest, default in SINGLE_ONLY if getattr(args, dest, default) != default]
    if given:
        print(f"smactl reproduce: --pair scores the pair on its nominal plant in lockstep: "
              f"{', '.join(given)} cannot be used with it", file=sys.stderr)
        return 2
    try:
        tuned = pf.load_tuned(args.tuned or [pf.TUNED_GAINS_PAIR])
        seeds = noise_seeds(args.seeds if args.seeds is not None else 5)
    except (ConfigError, ValueError) as exc:
        print(f"smactl reproduce: {exc}", file=sys.stderr)
        return 2
    map_fn, pool = process_map(args.workers)
    n_ctl = 3 if args.with_default else 2
    bar = Progress(n_ctl * len(pf.REFERENCES) * len(seeds), "reproduce --pair", "run",
                   enabled=not args.no_progress)

    def on_run(done: int, total: int, what: str) -> None:
        bar.set(done)
        bar.note(what)

    try:
        summary = pf.fight(tuned, seeds, map_fn, with_default=args.with_default, on_run=on_run,
                           perturbation=args.perturb)
    except ValueError as exc:
        print(f"smactl reproduce: {exc}", file=sys.stderr)
        return 2
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    print(format_fight(summary))
    if args.json is not None:
        write_json(args.json, summary)
        if str(args.json) != "-":
            print(f"wrote {args.json}")
    return 0
