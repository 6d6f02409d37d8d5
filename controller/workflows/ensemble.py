"""Tuning over an ensemble of twins (``smactl tune --ensemble SPEC``).

One twin flatters the controller whose model it is (docs/tuning.md: the IISMC's HRNN *is* the
twin's angle model). An ensemble scores each candidate on a set of twins that differ from the
lab's own in what a lab does not know exactly: h and γ (±25 %), T∞ (±3 K), the tracker's
latency (0–30 ms), a lag the twin does not model (×0.5–×2), the noise realisation, and the angle
model (the plant's hysteresis is not the controller's HRNN).

**A member** (:class:`Member`) is the twin with some of those changed and one or two of
Table 2's references to run; the controller always keeps the *unperturbed* twin's HRNN (its
own model), so a member's angle error is model error the controller must live with.

- ``h_scale``, ``gamma_scale``: the twin's eq-13 h and γ scaled (with a two-node twin: the
  sleeve-to-air loss and the tendon's heating gain γ_w, and the first-order summary);
- ``t_inf_shift_k``: the room warmer or colder than the controller believes;
- ``latency_s``: the tracker's latency (None: the twin's);
- ``lag_scale``: the twin's lag scaled — the sleeve's heat-capacity ratio μ for a two-node twin,
  ``thermal.lag_s`` for an eq-13 twin with a lag, and for a twin with no identified lag (the
  shipped config/twin-sim.yaml) an *unmodelled* first-order lag of ``lag_scale`` ×
  :data:`UNMODELLED_LAG_S`;
- ``noise_seed``: the tracker noise's seed (None: the twin's);
- ``angle`` (``sim.plant.twin.AngleError``): the plant's HRNN sees the tendon temperature
  shifted by ``temp_shift_k`` and its angle is scaled about the cold angle by ``scale`` and
  offset by ``offset_deg``. Decision (cheap and honest): a perturbed copy of the HRNN rather than
  an HRNN trained on other data — a transformation temperature off by 2 K and a gain off by 5 %
  are the errors a retrained model makes, they cost nothing to run, and they are stated in the
  spec. The shipped models in config/ are the default HRNN and the antagonistic pair's
  (``hrnn-pair-a/b.json``: another beam, not a plausible model error of this one).

**Normalisation** (decision): members run different references, and the ramps at 0.1 Hz are
several times harder than the sine at 0.05 Hz for every controller, so a raw worst-quarter
would be "the hardest references". Each run's RMS error is weighted by w_r = s̄ / s_r, where
s_r is a fixed yardstick's error on reference r on the nominal twin and s̄ their mean over
Table 2: the yardstick is the PI of config/tuned-gains.yaml (kp 225.3 V/rad, ki 74.1
V/(rad s), :data:`YARDSTICK_PI`), the same for both controllers, so the two controllers' scores
stay comparable and stay in degrees (a member's weighted error is "degrees, at the difficulty of
the average reference"). The weights are computed once per tuning (six runs) and written into
the YAML's provenance.

**Objective** (decision): J = (1 − β) · mean_m(ê_m) + β · CVaR_q(ê), where ê_m is member m's
weighted error (mean over its references, + :data:`FAULT_PENALTY_DEG` for a run the safety
faulted, + the volts / chatter penalties), CVaR_q the mean of the worst ⌈q · M⌉ members, q = 0.25
and β = 0.5 by default: half the average member, half the worst quarter.

**Cost**: the default ensemble (:func:`default_spec`) has 12 members of one reference each,
every reference run by two members: 12 runs per candidate, twice ``smactl tune --twin``'s six.

The evaluator (:class:`EnsembleEvaluator`) is a frozen dataclass of paths and numbers: it
pickles to process pools and Dask workers, and builds its member twins where it runs.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smactl.controller.config.configfile import ConfigError, load
from smactl.controller.config.controller_config import ControllerConfig
from smactl.controller.core import defaults, references
from smactl.controller.core.pi import PiGains
from smactl.controller.workflows import models
from smactl.controller.workflows.scoring import second_period
from smactl.controller.workflows.tune import FAULT_PENALTY_DEG
from smactl.controller.workflows.twin import run_on_twin
from smactl.sim.plant.twin import AngleError

#: the lag of ``lag_scale`` 1 on a twin that identified none (first order, seconds)
UNMODELLED_LAG_S = 0.1
#: the normalisation's yardstick: config/tuned-gains.yaml's PI (kp V/rad, ki V/(rad s))
YARDSTICK_PI = (225.2655444210379, 74.10602716756998)
TABLE2_LABELS: tuple[str, ...] = tuple(f"{k} {f:g}" for k, f in defaults.TABLE2)
_REF_RE = re.compile(r"(sine|ramp) ([0-9.]+)")


@dataclass(frozen=True)
class Member:
    """One twin of the ensemble: the base twin with these changes, running ``references``
    (Table 2's, written ``"sine 0.05"``; module docstring)."""

    references: tuple[str, ...] = field(metadata={"doc": "Table 2 references, 'sine 0.05'"})
    name: str = field(default="", metadata={"doc": "a label for reports", "max_len": 80})
    h_scale: float = field(default=1.0, metadata={"min": 0.2, "max": 5.0, "unit": "1"})
    gamma_scale: float = field(default=1.0, metadata={"min": 0.2, "max": 5.0, "unit": "1"})
    t_inf_shift_k: float = field(default=0.0, metadata={"min": -30.0, "max": 30.0, "unit": "K"})
    latency_s: float | None = field(default=None, metadata={"min": 0.0, "max": 0.09,
                                                            "unit": "s"})
    lag_scale: float = field(default=1.0, metadata={"min": 0.0, "max": 20.0, "unit": "1"})
    noise_seed: int | None = field(default=None, metadata={"min": 0, "max": 2**63 - 1})
    angle: AngleError = field(default_factory=AngleError)

    @property
    def label(self) -> str:
        return self.name or ", ".join(self.references)


@dataclass(frozen=True)
class EnsembleSpec:
    """An ensemble: its members and the objective's CVaR fraction q and weight β."""

    members: tuple[Member, ...] = field(metadata={"doc": "the member twins"})
    cvar_fraction: float = field(default=0.25, metadata={"exclusive_min": 0.0, "max": 1.0})
    cvar_weight: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    name: str = field(default="", metadata={"max_len": 200})


def parse_reference(label: str) -> tuple[str, float]:
    """``"sine 0.05"`` → ("sine", 0.05), one of Table 2's (ValueError otherwise)."""
    m = _REF_RE.fullmatch(label.strip())
    if m is None:
        raise ValueError(f"{label!r} is not 'sine F' or 'ramp F'")
    kind, f = m.group(1), float(m.group(2))
    for k, f2 in defaults.TABLE2:
        if k == kind and math.isclose(f, f2, rel_tol=1e-9):
            return k, f2
    raise ValueError(f"{label!r} is not one of Table 2's references ({', '.join(TABLE2_LABELS)})")


def check_spec(spec: EnsembleSpec, source: str) -> EnsembleSpec:
    """ConfigError ``<source>: members[i].references[j]: …`` for a bad reference or an empty
    list; an empty ensemble is an error too."""
    if not spec.members:
        raise ConfigError(f"{source}: members: at least one member")
    for i, m in enumerate(spec.members):
        if not m.references:
            raise ConfigError(f"{source}: members[{i}].references: at least one reference")
        for j, r in enumerate(m.references):
            try:
                parse_reference(r)
            except ValueError as exc:
                raise ConfigError(f"{source}: members[{i}].references[{j}]: {exc}") from None
    return spec


def load_spec(spec: str | pathlib.Path) -> EnsembleSpec:
    """``"default"`` (:func:`default_spec`) or an ensemble YAML file (keys: :class:`EnsembleSpec`,
    each member's: :class:`Member`); a bad key is a ``ConfigError`` naming the file and key."""
    if str(spec) == "default":
        return default_spec()
    path = pathlib.Path(spec)
    if not path.is_file():
        raise ConfigError(f"{path}: no such ensemble file (or 'default')")
    return check_spec(load(EnsembleSpec, path), str(path))


def default_spec() -> EnsembleSpec:
    """The shipped ensemble: 12 members, one reference each, each reference run by two members
    (module docstring), each member with its own tracker-noise seed."""
    s05, s067, s1, r05, r067, r1 = TABLE2_LABELS
    rows: list[tuple[str, dict[str, Any], str]] = [
        ("nominal", {}, s05),
        ("h x0.75, gamma x1.25", {"h_scale": 0.75, "gamma_scale": 1.25}, s067),
        ("h x1.25", {"h_scale": 1.25}, s1),
        ("gamma x0.75", {"gamma_scale": 0.75}, r05),
        ("T_inf +3 K", {"t_inf_shift_k": 3.0}, r067),
        ("T_inf -3 K", {"t_inf_shift_k": -3.0}, r1),
        ("latency 30 ms", {"latency_s": 0.030}, r05),
        ("latency 15 ms", {"latency_s": 0.015}, r067),
        ("lag x0.5", {"lag_scale": 0.5}, r1),
        ("lag x2", {"lag_scale": 2.0}, s05),
        ("angle model: +2 K, x0.95", {"angle": AngleError(0.95, 0.0, 2.0)}, s067),
        ("angle model: -2 K, x1.05", {"angle": AngleError(1.05, 0.0, -2.0)}, s1),
    ]
    return EnsembleSpec(tuple(Member((ref,), name, noise_seed=101 + i, **kw)
                              for i, (name, kw, ref) in enumerate(rows)), name="default")


def spec_yaml(spec: EnsembleSpec) -> str:
    """The spec as the YAML :func:`load_spec` reads (e.g. to edit the default)."""
    import yaml

    from smactl.controller.config.configfile import to_mapping

    return yaml.safe_dump(to_mapping(spec), sort_keys=False)


# --- the member twins ---------------------------------------------------------------------------


def member_twin(twin: Any, member: Member) -> Any:
    """The base ``twin`` (``sim.plant.twin.Twin``) with ``member``'s thermal and tracker changes
    (the angle error is the plant's, :attr:`Member.angle`, given to the runner)."""
    from smactl.sim.plant.twin import Twin

    cfg = twin.config
    th = cfg.thermal
    sleeve = th.sleeve
    lag_s = th.lag_s
    if sleeve is not None:
        sleeve = dataclasses.replace(
            sleeve, mu=sleeve.mu * member.lag_scale if member.lag_scale > 0 else sleeve.mu,
            h_sa_per_s=sleeve.h_sa_per_s * member.h_scale,
            gamma_w_k_per_s_v2=sleeve.gamma_w_k_per_s_v2 * member.gamma_scale)
    elif member.lag_scale != 1.0:
        lag_s = (lag_s if lag_s > 0 else UNMODELLED_LAG_S) * member.lag_scale
    th = dataclasses.replace(th, h_per_s=th.h_per_s * member.h_scale,
                             gamma_k_per_s_v2=th.gamma_k_per_s_v2 * member.gamma_scale,
                             t_inf_c=th.t_inf_c + member.t_inf_shift_k, lag_s=lag_s,
                             sleeve=sleeve)
    tr = cfg.tracker
    tr = dataclasses.replace(
        tr, latency_s=tr.latency_s if member.latency_s is None else member.latency_s,
        seed=tr.seed if member.noise_seed is None else member.noise_seed)
    return Twin(dataclasses.replace(cfg, thermal=th, tracker=tr), twin.model, twin.path)


# --- the objective ------------------------------------------------------------------------------


def cvar(values: Sequence[float], fraction: float) -> float:
    """The mean of the worst (largest) ⌈fraction · n⌉ values."""
    v = np.sort(np.asarray(values, dtype=float))[::-1]
    k = max(1, math.ceil(fraction * len(v) - 1e-9))
    return float(np.mean(v[:k]))


def objective(values: Sequence[float], fraction: float, weight: float) -> float:
    """(1 − weight) · mean + weight · CVaR_fraction (module docstring)."""
    return float((1.0 - weight) * np.mean(values) + weight * cvar(values, fraction))


@dataclass(frozen=True)
class MemberRun:
    reference: str
    rms_error_deg: float
    rms_volts: float
    rms_dvolts: float
    faults: int


def run_member(twin: Any, member: Member, cfg: Any) -> list[MemberRun]:
    """``member``'s references with ``cfg`` on its twin; the controller keeps ``twin``'s HRNN."""
    tw = member_twin(twin, member)
    out = []
    for label in member.references:
        kind, f = parse_reference(label)
        r = run_on_twin(tw, cfg, references.Reference(kind, f),  # type: ignore[arg-type]
                        controller_model=twin.model, angle_error=member.angle)
        s = second_period(r, f)
        out.append(MemberRun(label, s.rms_error_deg, s.rms_volts, s.rms_dvolts, r.faults))
    return out


def reference_weights(twin_path: str | pathlib.Path,
                      yardstick: Any = None) -> dict[str, float]:
    """w_r = s̄ / s_r over Table 2 (module docstring): ``yardstick`` (default the PI of
    :data:`YARDSTICK_PI`) on the nominal twin."""
    if yardstick is None:
        yardstick = ControllerConfig(kind="pi", pi=PiGains(*YARDSTICK_PI))
    tw = models.load_twin(twin_path)
    errs = {}
    for label in TABLE2_LABELS:
        kind, f = parse_reference(label)
        r = run_on_twin(tw, yardstick, references.Reference(kind, f))  # type: ignore[arg-type]
        errs[label] = second_period(r, f).rms_error_deg
    mean = float(np.mean(list(errs.values())))
    return {k: mean / v for k, v in errs.items()}


@dataclass(frozen=True)
class EnsembleEvaluator:
    """``evaluate(cfg) -> J`` over the ensemble (module docstring). Picklable: paths and numbers;
    each process loads (and caches) the twin itself."""

    twin_path: str
    spec: EnsembleSpec
    weights: tuple[tuple[str, float], ...]  # reference label → w_r
    penalty_volts: float = 0.0
    penalty_chatter: float = 0.0

    def member_scores(self, cfg: Any) -> list[float]:
        """ê_m per member, in the spec's order."""
        tw = models.load_twin(self.twin_path)
        w = dict(self.weights)
        out = []
        for m in self.spec.members:
            runs = run_member(tw, m, cfg)
            out.append(float(np.mean([
                w[r.reference] * r.rms_error_deg + (FAULT_PENALTY_DEG if r.faults else 0.0)
                + self.penalty_volts * r.rms_volts + self.penalty_chatter * r.rms_dvolts
                for r in runs])))
        return out

    def __call__(self, cfg: Any) -> float:
        try:
            scores = self.member_scores(cfg)
        except (ValueError, FloatingPointError, ArithmeticError):
            return math.inf
        return objective(scores, self.spec.cvar_fraction, self.spec.cvar_weight)

    def runs_per_candidate(self) -> int:
        return sum(len(m.references) for m in self.spec.members)


def ensemble_evaluator(twin_path: str | pathlib.Path, spec: EnsembleSpec, *,
                       penalty_volts: float = 0.0, penalty_chatter: float = 0.0,
                       weights: dict[str, float] | None = None) -> EnsembleEvaluator:
    """The evaluator for ``spec`` on the twin file (its weights computed unless given)."""
    models.load_twin(twin_path)  # a bad twin file fails here with its ConfigError
    w = weights if weights is not None else reference_weights(twin_path)
    return EnsembleEvaluator(str(twin_path), spec, tuple(sorted(w.items())), penalty_volts,
                             penalty_chatter)
