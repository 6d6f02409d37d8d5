"""Bandwidth of the single tendon and of the antagonistic pair (issue 16's target), in lockstep.

The bandwidth is the highest sine frequency at which the RMS error (reference − true angle) over
the second period stays ≤ ``limit_deg`` (1°) for a sine of ``amplitude_deg`` (20°): the single
tendon about the middle of its range (``SINGLE_CENTRE_DEG`` = 35°, the middle of the shipped
HRNN's 0–70°; ``single_centre_deg`` to move it), the pair about 0°. Frequencies are tried in
rising order on a grid; the result is the last grid frequency before the first that fails (0 if
the first fails).

The loop (``controller.workflows.pair_loop.lockstep``, shared with the pair's fair fight
``controller.workflows.pair_fight``; one per plant, 50 Hz, no link or duty quantisation): the
plant is stepped with the voltages held over the period, the tracker model of config/sim.yaml
(1.4 mm position, 0.1° orientation noise per sensor, ``sim.devices.tracker_model``) gives noisy
base and tip poses of the true angle, ``controller.core.geometry`` the measured angle (signed,
the beam's normal axis given), and the controller steps on it. Each run first holds the
reference at the sine's centre for ``settle_s`` (from the cold, straight beam), then runs two
periods; the second is scored. The mean electrical power over the scored period is reported
beside the error as Σ V² (V², summed over the tendons; the power is Σ V²/R, and the plant files
carry no wire resistance, so it is left per ohm: both tendons are the same wire, the comparison
holds).

The single tendon runs the default IISMC (config/hrnn-default.json, the shipped controller
settings) on config/plant.yaml; the pair runs :class:`controller.core.antagonistic.PairIismc`
with config/hrnn-pair-a.json and -b.json on config/plant-pair.yaml, the same per-tendon voltage
limit. With ``tuned``, each runs its tuned gains instead: the single tendon the IISMC of
config/tuned-gains.yaml (tuned on the single tendon's twin, the fair fight's), the pair the
``pair-iismc`` of config/tuned-gains-pair.yaml (its bias too, unless ``bias_temp_c`` is given):
tuned against tuned, neither tuned on the sines it is scored on.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from smactl.controller.config import shipped
from smactl.controller.core import hrnn
from smactl.controller.core.antagonistic import DEFAULT_BIAS_TEMP_C, PairIismc
from smactl.controller.core.controllers import Iismc
from smactl.controller.workflows.pair_loop import (
    SAMPLE_PERIOD_S,
    StepFn,
    Tracker,
    lockstep,
    pair_step_fn,
)

SINGLE_CENTRE_DEG = 35.0
PAIR_CENTRE_DEG = 0.0
DEFAULT_FREQS_HZ = (0.02, 0.025, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.1, 0.12, 0.15, 0.2,
                    0.25, 0.3)


@dataclass(frozen=True)
class BandwidthOptions:
    freqs_hz: tuple[float, ...] = DEFAULT_FREQS_HZ
    amplitude_deg: float = 20.0
    limit_deg: float = 1.0
    v_max_volts: float = 4.0
    settle_s: float = 10.0
    bias_temp_c: float | None = None  # the pair's bias (None: 49 °C, or the tuned file's)
    assist: float = 1.0
    seed: int = 0
    single_centre_deg: float = SINGLE_CENTRE_DEG
    stop_after_fail: bool = True  # stop each sweep at its first failing frequency
    tuned: bool = False  # each plant's tuned gains (module docstring)


@dataclass(frozen=True)
class RunScore:
    freq_hz: float
    rms_error_deg: float
    mean_v2: float  # Σ V² over the scored period (power × R)


@dataclass(frozen=True)
class BandwidthResult:
    single_hz: float
    pair_hz: float
    single: tuple[RunScore, ...]
    pair: tuple[RunScore, ...]
    options: BandwidthOptions = field(default_factory=BandwidthOptions)

    def to_dict(self) -> dict[str, Any]:
        o = self.options

        def rows(rs: Sequence[RunScore]) -> list[dict[str, float]]:
            return [{"freq_hz": r.freq_hz, "rms_error_deg": round(r.rms_error_deg, 4),
                     "mean_v2": round(r.mean_v2, 4)}
                    for r in rs]

        return {"single_hz": self.single_hz, "pair_hz": self.pair_hz,
                "ratio": (self.pair_hz / self.single_hz) if self.single_hz > 0 else None,
                "amplitude_deg": o.amplitude_deg, "limit_deg": o.limit_deg,
                "v_max_volts": o.v_max_volts, "bias_temp_c": pair_bias_temp_c(o),
                "assist": o.assist, "tuned": o.tuned, "single_centre_deg": o.single_centre_deg,
                "pair_centre_deg": PAIR_CENTRE_DEG, "single": rows(self.single),
                "pair": rows(self.pair)}


def single_controller(opts: BandwidthOptions) -> Iismc:
    """The single tendon's IISMC: the default, or config/tuned-gains.yaml's with ``tuned``."""
    model = hrnn.load(shipped.data_file("hrnn-default.json"))
    if not opts.tuned:
        return Iismc(model, v_max_volts=opts.v_max_volts)
    from dataclasses import replace

    from smactl.controller.config.controller_config import ControllerConfig, build_controller
    from smactl.controller.workflows.reproduce import load_tuned

    cfg = load_tuned([shipped.data_file("tuned-gains.yaml")], ControllerConfig())["iismc"][0]
    return build_controller(replace(cfg, v_max_volts=opts.v_max_volts),  # type: ignore[return-value]
                            model=model)


def run_single(freq_hz: float, opts: BandwidthOptions,
               controller: Iismc | None = None) -> RunScore:
    """One sine on the single tendon with the default IISMC (module docstring)."""
    from smactl.sim.plant.hem import Plant, load_plant_params

    params = load_plant_params()
    plant = Plant(params)
    ctl = controller if controller is not None else single_controller(opts)
    tracker = Tracker(params.length_m, opts.seed)
    state = ctl.initial_state()

    def step(theta_m: float, ref: float) -> tuple[float, float]:
        nonlocal state
        state, res = ctl.step(state, theta_m, ref, SAMPLE_PERIOD_S)
        return plant.step(res.volts, SAMPLE_PERIOD_S), res.volts * res.volts

    return _sine_run(freq_hz, opts, opts.single_centre_deg, step, tracker)


def pair_bias_temp_c(opts: BandwidthOptions) -> float:
    """The pair's bias: ``bias_temp_c``, else the tuned file's (``tuned``) or 49 °C."""
    if opts.bias_temp_c is not None:
        return opts.bias_temp_c
    if opts.tuned:
        return _tuned_pair().bias_temp_c
    return DEFAULT_BIAS_TEMP_C


def _tuned_pair() -> Any:
    from smactl.controller.workflows import pair_fight as pf

    return pf.load_tuned([pf.TUNED_GAINS_PAIR], require=("pair-iismc",))["pair-iismc"][0]


def pair_controller(opts: BandwidthOptions) -> PairIismc:
    """The antagonistic IISMC with the shipped per-tendon models and the pair's thermal models
    (``pair_fight.build_controller``): the default gains, or config/tuned-gains-pair.yaml's
    with ``tuned``; the voltage limit, bias and assist of ``opts``."""
    from dataclasses import replace

    from smactl.controller.workflows import pair_fight as pf

    cfg = _tuned_pair() if opts.tuned else pf.PairControllerConfig()
    cfg = replace(cfg, v_max_volts=opts.v_max_volts, bias_temp_c=pair_bias_temp_c(opts),
                  assist=opts.assist)
    return pf.build_controller(cfg)  # type: ignore[return-value]


def run_pair(freq_hz: float, opts: BandwidthOptions, controller: Any = None) -> RunScore:
    """One sine on the pair with the antagonistic IISMC (or ``controller``, a pair controller)."""
    from smactl.sim.plant.pair import PairPlant, load_pair_params

    params = load_pair_params()
    ctl = controller if controller is not None else pair_controller(opts)
    step = pair_step_fn(ctl, PairPlant(params))
    return _sine_run(freq_hz, opts, PAIR_CENTRE_DEG, step, Tracker(params.length_m, opts.seed))


def _sine_run(freq_hz: float, opts: BandwidthOptions, centre_deg: float, step: StepFn,
              tracker: Tracker) -> RunScore:
    """The hold at the centre, then two periods (``controller.workflows.pair_loop.lockstep``);
    the second period scored."""
    n_settle = round(opts.settle_s / SAMPLE_PERIOD_S)
    n_period = round(1.0 / (freq_hz * SAMPLE_PERIOD_S))

    def ref_at(k: int) -> float:
        t = max(0, k - n_settle) * SAMPLE_PERIOD_S
        return centre_deg + (opts.amplitude_deg * math.sin(2.0 * math.pi * freq_hz * t)
                             if k >= n_settle else 0.0)

    trace = lockstep(ref_at, n_settle + 2 * n_period, step, tracker)
    rms, v2 = trace.window(n_settle + n_period, n_settle + 2 * n_period)
    return RunScore(freq_hz, rms, v2)


def _sweep(run: Callable[[float, BandwidthOptions], RunScore], opts: BandwidthOptions
           ) -> tuple[float, tuple[RunScore, ...]]:
    best, scores = 0.0, []
    failed = False
    for f in sorted(opts.freqs_hz):
        s = run(f, opts)
        scores.append(s)
        if s.rms_error_deg <= opts.limit_deg and not failed:
            best = f
        else:
            failed = True
            if opts.stop_after_fail:
                break
    return best, tuple(scores)


def bandwidth(opts: BandwidthOptions | None = None, single: bool = True,
              pair: bool = True) -> BandwidthResult:
    """Both sweeps (module docstring); a sweep not asked for reports 0 Hz and no runs."""
    o = opts if opts is not None else BandwidthOptions()
    s_hz, s_runs = _sweep(run_single, o) if single else (0.0, ())
    p_hz, p_runs = _sweep(run_pair, o) if pair else (0.0, ())
    return BandwidthResult(s_hz, p_hz, s_runs, p_runs, o)


def plot(result: BandwidthResult, path: Any) -> None:
    """RMS error over the second period against frequency, both plants, the 1° line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    gains = "tuned" if result.options.tuned else "default gains"
    for name, runs in ((f"single tendon (IISMC, {gains})", result.single),
                       (f"antagonistic pair (IISMC, {gains})", result.pair)):
        if runs:
            ax.plot([r.freq_hz for r in runs], [r.rms_error_deg for r in runs], "o-", label=name)
    ax.axhline(result.options.limit_deg, color="k", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_xlabel("sine frequency (Hz)")
    ax.set_ylabel("RMS error, second period (°)")
    ax.set_title(f"{result.options.amplitude_deg:g}° sine: single {result.single_hz:g} Hz, "
                 f"pair {result.pair_hz:g} Hz")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
