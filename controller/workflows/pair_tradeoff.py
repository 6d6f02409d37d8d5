"""The pair's co-contraction bias against its power: RMS error vs mean Σ V² (issue 16).

:func:`bias_sweep` runs the bidirectional Table 2 (``controller.workflows.pair_fight``: six
references at ±20° about 0°, second period scored, nominal config/plant-pair.yaml) for each
bias of a list, with the given IISMC gains and ``bias_temp_c`` set to each bias, and (if given)
the PI pair with ``bias_volts`` set to the *same* bias expressed as the steady voltage of that
temperature in the nominal eq-13 model (``pair_fight.bias_volts_of``; T∞ = 20 °C, i.e. no bias,
is 0 V). Each point is the mean over the references of the RMS error and of the mean Σ V² (the
power × R, the plant files carry no resistance), each with its Student-t interval over the
tracker-noise seeds (one seed: no interval).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from smactl.controller.core import stats as st
from smactl.controller.workflows.pair_fight import (
    REFERENCES,
    PairControllerConfig,
    PairJob,
    PairRun,
    bias_volts_of,
    run_job,
)


@dataclass(frozen=True)
class TradeoffPoint:
    controller: str  # pair-iismc | pair-pi
    bias_temp_c: float
    bias_volts: float  # the steady voltage of bias_temp_c (what the PI holds)
    rms_error_deg: st.Interval  # mean over the references, interval over the seeds
    mean_v2: st.Interval

    def as_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "bias_temp_c": self.bias_temp_c,
                "bias_volts": round(self.bias_volts, 4),
                "rms_error_deg": self.rms_error_deg.as_dict(),
                "mean_v2": self.mean_v2.as_dict()}


def sweep_configs(iismc: PairControllerConfig, pi: PairControllerConfig | None,
                  biases_c: Sequence[float]) -> list[tuple[float, PairControllerConfig]]:
    """(bias °C, config) per bias: the IISMC's ``bias_temp_c``, the PI's ``bias_volts``."""
    out = [(b, replace(iismc, bias_temp_c=float(b))) for b in biases_c]
    if pi is not None:
        out += [(b, replace(pi, bias_volts=min(bias_volts_of(b), pi.v_max_volts)))
                for b in biases_c]
    return out


def bias_sweep(iismc: PairControllerConfig, pi: PairControllerConfig | None,
               biases_c: Sequence[float], seeds: Sequence[int],
               map_fn: Callable[..., Iterable[PairRun]] | None = None,
               refs: Sequence[tuple[str, float]] = REFERENCES) -> list[TradeoffPoint]:
    """The points (module docstring), IISMC first, in the order of ``biases_c``."""
    if not biases_c or not seeds:
        raise ValueError("bias_sweep: at least one bias and one seed")
    cfgs = sweep_configs(iismc, pi, biases_c)
    jobs = [PairJob(str(i), cfg, k, f, s) for i, (_, cfg) in enumerate(cfgs)
            for s in seeds for k, f in refs]
    rows = list((map_fn or map)(run_job, jobs))
    out = []
    for i, (b, cfg) in enumerate(cfgs):
        mine = [r for r in rows if r.controller == str(i)]
        err = [float(np.mean([r.rms_error_deg for r in mine if r.seed == s])) for s in seeds]
        v2 = [float(np.mean([r.mean_v2 for r in mine if r.seed == s])) for s in seeds]
        out.append(TradeoffPoint(cfg.kind, float(b), bias_volts_of(b), st.t_interval(err),
                                 st.t_interval(v2)))
    return out


def plot(points: Sequence[TradeoffPoint], path: Any, title: str = "") -> None:
    """RMS error against mean Σ V², one line per controller, each point labelled by its bias."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for i, kind in enumerate(dict.fromkeys(p.controller for p in points)):
        ps = [p for p in points if p.controller == kind]
        x = [p.mean_v2.mean for p in ps]
        y = [p.rms_error_deg.mean for p in ps]
        yerr = [0.0 if np.isnan(p.rms_error_deg.half_width) else p.rms_error_deg.half_width
                for p in ps]
        ax.errorbar(x, y, yerr=yerr, fmt="o-", color=f"C{i}", capsize=3, label=kind)
        for p, xi, yi in zip(ps, x, y, strict=True):
            ax.annotate(f"{p.bias_temp_c:g} °C", (xi, yi), textcoords="offset points",
                        xytext=(4, 4), fontsize=7, color=f"C{i}")
    ax.set_xlabel("mean Σ V² over the scored periods (V², = W·Ω)")
    ax.set_ylabel("RMS error, mean of the six references (°)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title or "pair: co-contraction bias vs power (bidirectional Table 2)",
                 fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
