"""Does the pair IISMC gain from the two-node thermal model on a sleeved pair? (issue 16)

    python benchmarks/pair_two_node.py [--lags 1,4] [--seeds 1] [--json F]

The shipped pair (config/plant-pair.yaml) with both tendons in the PTFE sleeve of the single
tendon's plant (``sleeve.lag_scale`` × each of ``--lags``), driven by the tuned pair IISMC
(config/tuned-gains-pair.yaml, the shipped per-tendon HRNNs, which map the wire's temperature
to the angle and so hold with the sleeve) over the bidirectional Table 2 (±20°, the second
period scored, lockstep, ``controller.workflows.pair_loop``), with three thermal models per
tendon:

- ``two-node``: the plant's own tendon + sleeve model (``controller.core.thermal.TwoNodeThermal``
  with the sleeved plant's rates: what commissioning identifies where the data choose two nodes,
  here without the identification's error);
- ``eq 13, apparent``: the single node a first-order identification finds on that plant (the
  plant's apparent h, γ: what the pair controller could take before it took two nodes);
- ``eq 13, slow pole``: the two-node model's first-order summary (its slow pole as h, the same
  steady state), which ``smactl commission`` wrote for a two-node tendon of a pair before.

Mean RMS error of the six references (°), over ``--seeds`` tracker-noise seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # run from a checkout: `python benchmarks/NAME.py`
    sys.path.insert(0, str(REPO_ROOT))

import numpy as np

MODELS = ("two-node", "eq 13, apparent", "eq 13, slow pole")


def sleeved_pair(lag_scale: float) -> Any:
    """The nominal pair with both tendons in the sleeve, its lag × ``lag_scale``."""
    from smactl.controller.workflows import pair_fight as pf
    from smactl.sim.plant.pair_params import validated

    nominal = pf.nominal_params()
    a, b = (dataclasses.replace(p, thermal_model="sleeve",
                                sleeve=dataclasses.replace(p.sleeve, lag_scale=lag_scale))
            for p in nominal.tendons)
    return validated(dataclasses.replace(nominal, tendon_a=a, tendon_b=b),
                     f"the pair in the sleeve x {lag_scale:g}")


def tendon_models(tendon: Any) -> dict[str, Any]:
    """The three thermal models (module docstring) of one sleeved plant tendon."""
    from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal

    m = tendon.thermal
    two = TwoNodeThermal(m.h_ws_per_s, m.mu, m.h_sa_per_s, m.gamma_w_k_per_s_v2, tendon.t_inf_c)
    return {"two-node": two,
            "eq 13, apparent": ThermalModel(m.h_per_s, m.gamma_k_per_s_v2, tendon.t_inf_c),
            "eq 13, slow pole": two.first_order()}


def score(params: Any, model: str, references: Sequence[tuple[str, float]],
          seed: int) -> list[float]:
    """RMS error per reference of the tuned pair IISMC with thermal model ``model``."""
    from smactl.controller.core.antagonistic import PairIismc
    from smactl.controller.workflows import pair_fight as pf
    from smactl.controller.workflows.pair_loop import SAMPLE_PERIOD_S, run_pair

    cfg = pf.load_tuned([pf.TUNED_GAINS_PAIR], require=("pair-iismc",))["pair-iismc"][0]
    ma, mb = pf._models()
    th_a, th_b = (tendon_models(p)[model] for p in params.tendons)
    out = []
    for kind, freq in references:
        ref = pf.pair_reference(kind, freq)
        n = round(ref.period_s / SAMPLE_PERIOD_S)
        ctl = PairIismc(ma, mb, th_a, th_b, gains=cfg.smc, gain_l=cfg.observer_l,
                        v_max_volts=cfg.v_max_volts, bias_temp_c=cfg.bias_temp_c,
                        assist=cfg.assist)
        trace = run_pair(ctl, lambda k, r=ref: r.angle_deg(k * SAMPLE_PERIOD_S), 2 * n, params,
                         seed)
        out.append(trace.window(n, 2 * n)[0])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from smactl.controller.workflows import pair_fight as pf

    ap = argparse.ArgumentParser(prog="python benchmarks/pair_two_node.py",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--lags", default="1,4", help="sleeve lag scales, comma-separated")
    ap.add_argument("--seeds", type=int, default=1, help="tracker-noise seeds 0 … N − 1")
    ap.add_argument("--json", type=pathlib.Path, default=None)
    args = ap.parse_args(argv)
    try:
        lags = [float(x) for x in args.lags.split(",")]
        if not lags or any(not x > 0 for x in lags) or args.seeds < 1:
            raise ValueError
    except ValueError:
        print("pair_two_node: --lags: positive numbers; --seeds: at least 1", file=sys.stderr)
        return 2
    rows = []
    for lag in lags:
        params = sleeved_pair(lag)
        for model in MODELS:
            per_seed = [score(params, model, pf.REFERENCES, s) for s in range(args.seeds)]
            means = [float(np.mean(x)) for x in per_seed]
            rows.append({"lag_scale": lag, "model": model, "mean_deg": float(np.mean(means)),
                         "spread_deg": [min(means), max(means)],
                         "per_reference_deg": np.mean(per_seed, axis=0).tolist()})
            r = rows[-1]
            print(f"sleeve x {lag:g}, {model}: mean {r['mean_deg']:.3f}° "
                  f"(seeds {min(means):.3f}–{max(means):.3f}); per reference "
                  + " ".join(f"{e:.3f}" for e in r["per_reference_deg"]), flush=True)
    if args.json:
        args.json.write_text(json.dumps({"references": [f"{k} {f:g}" for k, f in pf.REFERENCES],
                                         "seeds": args.seeds, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
