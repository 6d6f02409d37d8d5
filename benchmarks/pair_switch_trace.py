"""Why the antagonistic IISMC loses the pair's fastest sine to the tuned PI pair (issue 16).

    python benchmarks/pair_switch_trace.py [--kind sine] [--freq 0.1] [--perturb t_inf=-2] \\
        [--tuned config/tuned-gains-pair.yaml] [--seed 0] [--json F] [--plot P]

Both tuned pair controllers (config/tuned-gains-pair.yaml) on one bidirectional Table 2
reference (±20° about 0, two periods from the cold straight beam, the second scored), in the
pair's lockstep loop (``controller.workflows.pair_loop``: 50 Hz, the simulated tracker's noise,
no link), on the nominal pair or one perturbed as ``smactl reproduce --pair --perturb`` does.

Reported per controller: the RMS error over the second period, the fraction of its steps at
which the heating tendon (A for θr ≥ 0, B below) sat at the voltage limit, and at each zero
crossing of the reference in the second period the wire temperature of the tendon that heats
the next half and its mean voltage over the ``--before`` seconds (0.5) before it. The plot
shows the angles, the errors, both voltages and both wire temperatures.

What it shows is in docs/control.md, "Why the fastest sine is lost".
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from collections.abc import Sequence

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

SIDES = (1.0, -1.0)  # A heats for θ > 0, B for θ < 0 (controller.core.antagonistic)


def at_crossings(t_s: np.ndarray, reference_deg: np.ndarray, volts: np.ndarray,
                 temps_c: np.ndarray, before_s: float) -> list[dict[str, float]]:
    """Per zero crossing of ``reference_deg`` (samples at ``t_s``): the tendon that heats the
    next half (A for a crossing upwards, B downwards; columns 0 and 1 of ``volts`` and
    ``temps_c``), its wire temperature at the crossing (linear between samples) and its mean
    voltage over the ``before_s`` seconds before it (how hard it was heated in advance)."""
    t_s, ref = np.asarray(t_s, float), np.asarray(reference_deg, float)
    volts, temps_c = np.asarray(volts, float), np.asarray(temps_c, float)
    out = []
    for i in _crossings(ref):
        col = 0 if ref[i + 1] > ref[i] else 1
        frac = -ref[i] / (ref[i + 1] - ref[i])
        tc = t_s[i] + (t_s[i + 1] - t_s[i]) * frac
        temp = temps_c[i, col] + (temps_c[i + 1, col] - temps_c[i, col]) * frac
        window = (t_s > tc - before_s) & (t_s <= tc)
        v = float(np.mean(volts[window, col])) if window.any() else float("nan")
        out.append({"t_s": float(tc), "tendon": "AB"[col], "wire_c": float(temp),
                    "mean_volts_before": v})
    return out


def _crossings(ref: np.ndarray) -> np.ndarray:
    """Indices i where the sign class changes between i and i + 1 (θ ≥ 0 is A's, as the
    controller's choice of the active tendon)."""
    positive = ref >= 0.0
    return np.flatnonzero(positive[1:] != positive[:-1])


def _half_period_s(t_s: np.ndarray, ref: np.ndarray) -> float:
    crossings = _crossings(ref)
    if crossings.size >= 2:
        return float(np.median(np.diff(t_s[crossings])))
    return float(t_s[-1] - t_s[0])


def trace(cfg: object, kind: str, freq_hz: float, params: object, seed: int) -> np.ndarray:
    """Rows per step: t, reference of the step's end, true angle, V_A, V_B, T_A, T_B."""
    from smactl.controller.workflows import pair_fight as pf
    from smactl.controller.workflows.pair_loop import SAMPLE_PERIOD_S, Tracker
    from smactl.sim.plant.pair import PairPlant

    ref = pf.pair_reference(kind, freq_hz)
    n = round(ref.period_s / SAMPLE_PERIOD_S)
    ctl = pf.build_controller(cfg)  # type: ignore[arg-type]
    plant = PairPlant(params)  # type: ignore[arg-type]
    tracker = Tracker(plant.params.length_m, seed)
    state, true, rows = ctl.initial_state(), 0.0, []
    for k in range(2 * n):
        measured = tracker.angle_deg(true)
        state, res = ctl.step(state, measured, ref.angle_deg(k * SAMPLE_PERIOD_S),  # type: ignore[arg-type]
                              SAMPLE_PERIOD_S)
        true = plant.step(res.volts_a, res.volts_b, SAMPLE_PERIOD_S)
        rows.append([(k + 1) * SAMPLE_PERIOD_S, ref.angle_deg((k + 1) * SAMPLE_PERIOD_S), true,
                     res.volts_a, res.volts_b, *plant.temp_c])
    return np.asarray(rows)


def summary(rows: np.ndarray, v_max: float, before_s: float) -> dict[str, object]:
    second = rows[len(rows) // 2:]
    edge = rows[len(rows) // 2 - 1:]  # with the crossing at the second period's start
    err = second[:, 1] - second[:, 2]
    heating = np.where(second[:, 1] >= 0.0, second[:, 3], second[:, 4])
    return {"rms_error_deg": float(np.sqrt(np.mean(err * err))),
            "at_limit_fraction": float(np.mean(heating >= v_max - 1e-3)),
            "crossings": at_crossings(edge[:, 0], edge[:, 1], edge[:, 3:5], edge[:, 5:7],
                                      before_s)}


def plot(traces: dict[str, np.ndarray], title: str, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for (label, rows), ls in zip(traces.items(), ("-", "--"), strict=False):
        t = rows[:, 0]
        ax[0].plot(t, rows[:, 2], ls, label=label)
        ax[1].plot(t, rows[:, 1] - rows[:, 2], ls, label=label)
        ax[2].plot(t, rows[:, 3], ls, label=f"{label} A")
        ax[2].plot(t, rows[:, 4], ls, label=f"{label} B")
        ax[3].plot(t, rows[:, 5], ls, label=f"{label} A")
        ax[3].plot(t, rows[:, 6], ls, label=f"{label} B")
    first = next(iter(traces.values()))
    ax[0].plot(first[:, 0], first[:, 1], "k", lw=0.8, label="reference")
    for a, y in zip(ax, ("angle (°)", "reference − angle (°)", "volts (V)", "wire (°C)"),
                    strict=True):
        a.set_ylabel(y)
        a.grid(alpha=0.3)
        a.legend(fontsize=7, ncol=3)
    ax[-1].set_xlabel("time (s)")
    ax[0].set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


def main(argv: Sequence[str] | None = None) -> int:
    from smactl.controller.config.configfile import ConfigError
    from smactl.controller.workflows import pair_fight as pf

    ap = argparse.ArgumentParser(prog="python benchmarks/pair_switch_trace.py",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--tuned", nargs="+", type=pathlib.Path, default=[pf.TUNED_GAINS_PAIR])
    ap.add_argument("--kind", default="sine", choices=("sine", "ramp"))
    ap.add_argument("--freq", type=float, default=0.1, help="Hz")
    ap.add_argument("--perturb", default="", help="e.g. t_inf=-2 or h=0.98,gamma=1.02")
    ap.add_argument("--seed", type=int, default=0, help="tracker-noise seed")
    ap.add_argument("--before", type=float, default=0.5,
                    help="s before a crossing over which the next tendon's volts are averaged")
    ap.add_argument("--json", type=pathlib.Path, default=None)
    ap.add_argument("--plot", type=pathlib.Path, default=None)
    args = ap.parse_args(argv)
    try:
        tuned = pf.load_tuned(args.tuned)
        params = pf.perturbed_params(args.perturb)
        pf.pair_reference(args.kind, args.freq)
    except (ConfigError, ValueError) as exc:
        print(f"pair_switch_trace: {exc}", file=sys.stderr)
        return 2
    traces, out = {}, {}
    for kind, (cfg, _) in tuned.items():
        rows = trace(cfg, args.kind, args.freq, params, args.seed)
        traces[kind] = rows
        out[kind] = summary(rows, cfg.v_max_volts, args.before)
        s = out[kind]
        cross = "; ".join(f"{c['tendon']} {c['wire_c']:.1f} °C after {c['mean_volts_before']:.2f} V"
                          for c in s["crossings"])  # type: ignore[attr-defined]
        print(f"{kind}: RMS {s['rms_error_deg']:.3f}°, heating tendon at the limit "
              f"{100 * s['at_limit_fraction']:.0f} % of the period; at the crossing: {cross}")
    plant = args.perturb or "nominal"
    if args.json:
        args.json.write_text(json.dumps({"kind": args.kind, "freq_hz": args.freq,
                                         "plant": plant, "seed": args.seed, **out}, indent=1))
    if args.plot:
        plot(traces, f"{args.kind} {args.freq:g} Hz ±20°, {plant} pair, seed {args.seed}",
             args.plot)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
