"""Gain tuning by optimisation: the orchestration, with no plant in it.

``tune(kind, base_cfg, evaluate, budget, seed, map_fn)`` searches the tunable gains of one
controller kind (:data:`TUNABLE`) with ``scipy.optimize.differential_evolution`` (bounded,
seeded), minimising ``evaluate(cfg)``: the caller's score of one candidate ``ControllerConfig``
(in ``smactl tune``: the mean RMS tracking error over Table 2's six references on a *twin* plant,
plus optional voltage/chatter penalties; ``controller.workflows.tune``). This module never imports a
plant or sim/: it only maps parameter vectors to configs and back, which is what keeps the rule
"tuning never touches the plant it is scored on" checkable — the plant is inside ``evaluate``.

The parameter set is data: :data:`TUNABLE` maps a controller kind to a tuple of :class:`Param`
(dotted config path, bounds, log scale). Adding a gain is one line there (or
:func:`with_params` for a caller's own set). Log-scale parameters are searched in log10 space,
so a decade costs the optimiser the same whatever the gain's magnitude.

Budget (decision): ``budget`` is the number of candidate evaluations (each is one
``evaluate`` call, i.e. six plant runs in ``smactl tune``). Both controllers get the same
budget whatever their number of parameters: the population is ``popsize_per_param × n``
(default 4, at least 5) and the number of generations is what the budget then allows; DE's final
L-BFGS polish is off (it would spend evaluations outside the budget, serially), and
``tol = 0`` so a run uses its budget. The base config's gains (the paper's) are one member of
the first population (Latin hypercube for the rest). ``TuneResult.evaluations`` reports what
was spent.

Convergence within the budget (decision, for tuning over an ensemble of twins): with
``refine_fraction f > 0`` DE gets the first ``(1 − f) × budget`` evaluations (whole
generations) and a compass search (a parallel pattern search, deterministic) spends the rest
around DE's best: each step evaluates the 2n points ``x ± s_i e_i`` in one ``map_fn`` call
(clipped to the bounds), moves to the best one if it improves, else halves the steps; the
first steps are a tenth of each bound's width. With a smaller population
(``popsize_per_param`` 2: PI 5, IISMC 10) the IISMC's five gains then get several DE
generations *and* a local search in the same budget as the PI's two. ``TuneResult.convergence``
holds (evaluations done, best score so far) after every ``map_fn`` call, the curve a lab
plots.

Parallelism: the candidates of a generation are independent. ``map_fn(func, iterable)`` (any
``map``-like: ``ProcessPoolExecutor.map``, :func:`dask_map` of a ``distributed.Client``, or
the builtin ``map``) evaluates them; ``updating="deferred"`` always, so that a serial and a
parallel run with the same seed give the same result. With a process pool or Dask, ``evaluate``
and ``base_cfg`` must pickle (module-level classes, frozen dataclasses).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Evaluate = Callable[[Any], float]
MapFn = Callable[[Callable[[Any], Any], Iterable[Any]], Iterable[Any]]


@dataclass(frozen=True)
class Param:
    """One tunable gain: its dotted path in the ``controller:`` config section (``pi.kp``,
    ``smc.k_switch``, ``observer_l``), bounds in its own units, and whether it is searched on a
    log scale (then ``low`` must be > 0)."""

    path: str
    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"{self.path}: bounds must be finite with low < high")
        if self.log and self.low <= 0:
            raise ValueError(f"{self.path}: a log-scale parameter needs low > 0")

    @property
    def name(self) -> str:
        return self.path

    def bounds_x(self) -> tuple[float, float]:
        """Bounds in the optimiser's coordinate (log10 of the value for a log parameter)."""
        return (math.log10(self.low), math.log10(self.high)) if self.log else (self.low,
                                                                               self.high)

    def to_x(self, value: float) -> float:
        return math.log10(value) if self.log else float(value)

    def from_x(self, x: float) -> float:
        lo, hi = self.bounds_x()
        if x <= lo:  # exact at the bounds (10**log10(b) need not give b back)
            return self.low
        if x >= hi:
            return self.high
        v = 10.0 ** float(x) if self.log else float(x)
        return min(max(v, self.low), self.high)


#: The tunable gains per controller kind. Bounds (decision): about a decade or more either side
#: of the paper's value (PI kp 4.5 V/rad, ki 10 V/(rad s); IISMC k 24 V², φ 40 K, λP 0, λI 3 1/s,
#: L 2000), wide enough that an optimum at a bound is a finding, not an artefact; λP is linear
#: because the paper's value is 0.
TUNABLE: dict[str, tuple[Param, ...]] = {
    "pi": (
        Param("pi.kp", 0.5, 400.0, log=True),
        Param("pi.ki", 0.5, 1000.0, log=True),
    ),
    "iismc": (
        Param("smc.k_switch", 1.0, 400.0, log=True),
        Param("smc.phi", 1.0, 1000.0, log=True),
        Param("smc.lambda_p", 0.0, 10.0),
        Param("smc.lambda_i", 0.1, 50.0, log=True),
        Param("observer_l", 50.0, 50000.0, log=True),
    ),
}


def with_params(kind: str, *extra: Param) -> tuple[Param, ...]:
    """``TUNABLE[kind]`` plus ``extra`` (a caller's added gains; a path already there is
    replaced by the extra one)."""
    paths = {p.path for p in extra}
    return tuple(p for p in params_of(kind) if p.path not in paths) + tuple(extra)


def params_of(kind: str) -> tuple[Param, ...]:
    try:
        return TUNABLE[kind]
    except KeyError:
        raise KeyError(f"no tunable gains for controller kind {kind!r} (tunable: "
                       f"{', '.join(TUNABLE)})") from None


# --- config paths ------------------------------------------------------------------------------


def get_path(cfg: Any, path: str) -> Any:
    obj = cfg
    for part in path.split("."):
        if not hasattr(obj, part):
            raise KeyError(f"controller.{path}: no such config key ({part!r})")
        obj = getattr(obj, part)
    return obj


def set_path(cfg: Any, path: str, value: Any) -> Any:
    """A copy of the frozen dataclass ``cfg`` with the dotted ``path`` set (nested replace)."""
    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(cfg) or head not in {f.name for f in dataclasses.fields(cfg)}:
        raise KeyError(f"controller.{path}: no such config key ({head!r})")
    if rest:
        value = set_path(getattr(cfg, head), rest, value)
    return dataclasses.replace(cfg, **{head: value})


def changed_paths(cfg: Any, default: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted path → value of every leaf of the dataclass ``cfg`` that differs from
    ``default`` (same type); plain YAML values (numbers, bools, strings)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        a, b = getattr(cfg, f.name), getattr(default, f.name)
        path = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b):
            out.update(changed_paths(a, b, path + "."))
        elif dataclasses.is_dataclass(a) and not isinstance(a, type):
            # set where the default has none (an optional section, e.g. thermal_sleeve): every
            # leaf of it, so the fragment stays plain YAML
            out.update(_leaves(a, path + "."))
        elif a != b:
            out[path] = float(a) if isinstance(a, float) else a
    return out


def _leaves(cfg: Any, prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            out.update(_leaves(v, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = float(v) if isinstance(v, float) else v
    return out


def apply(base_cfg: Any, params: Sequence[Param], values: Sequence[float]) -> Any:
    """``base_cfg`` with each parameter's path set to its value."""
    cfg = base_cfg
    for p, v in zip(params, values, strict=True):
        cfg = set_path(cfg, p.path, float(v))
    return cfg


def values_from_x(params: Sequence[Param], x: Sequence[float]) -> tuple[float, ...]:
    return tuple(p.from_x(xi) for p, xi in zip(params, x, strict=True))


def x_from_values(params: Sequence[Param], values: Sequence[float]) -> tuple[float, ...]:
    return tuple(p.to_x(v) for p, v in zip(params, values, strict=True))


# --- the objective -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Objective:
    """x (optimiser coordinates) → ``evaluate(config)``; picklable when ``evaluate`` is.
    A non-finite or failing score becomes ``bad_score`` (DE needs finite energies)."""

    base_cfg: Any
    params: tuple[Param, ...]
    evaluate: Evaluate
    bad_score: float = 1e6

    def config(self, x: Sequence[float]) -> Any:
        return apply(self.base_cfg, self.params, values_from_x(self.params, x))

    def __call__(self, x: Sequence[float]) -> float:
        s = float(self.evaluate(self.config(x)))
        return s if math.isfinite(s) else self.bad_score


@dataclass(frozen=True)
class Evaluation:
    gains: dict[str, float]
    score: float


@dataclass(frozen=True)
class TuneResult:
    kind: str
    gains: dict[str, float]  # config path → value
    score: float
    history: tuple[Evaluation, ...] = ()
    evaluations: int = 0
    budget: int = 0
    seed: int = 0
    base_gains: dict[str, float] = field(default_factory=dict)  # the starting config's
    provenance: dict[str, Any] = field(default_factory=dict)  # the caller's (twin, command…)
    # settings of the base config that differ from its defaults and were not tuned (IISMC
    # options, an identified thermal model): part of what was tuned, so part of the fragment
    fixed: dict[str, Any] = field(default_factory=dict)
    # (evaluations done, best score so far) after each batch of candidates (a DE generation
    # or a compass step): the best-score-vs-evaluations curve
    convergence: tuple[tuple[int, float], ...] = ()

    def best_so_far(self) -> list[float]:
        """The best score after each evaluation of :attr:`history`, in order."""
        out: list[float] = []
        best = math.inf
        for e in self.history:
            best = min(best, e.score)
            out.append(best)
        return out

    def config(self, base_cfg: Any) -> Any:
        """``base_cfg`` with the tuned gains (and ``kind``) set."""
        cfg = set_path(base_cfg, "kind", self.kind)
        for path, v in {**self.fixed, **self.gains}.items():
            cfg = set_path(cfg, path, v)
        return cfg

    def fragment(self) -> dict[str, Any]:
        """The ``controller:`` section fragment the daemon config reads:
        ``{"controller": {"kind": ..., "smc": {...}, "observer_l": ..., "pi": {...}}}``."""
        section: dict[str, Any] = {"kind": self.kind}
        for path, v in {**self.fixed, **{k: float(g) for k, g in self.gains.items()}}.items():
            d = section
            *heads, last = path.split(".")
            for h in heads:
                d = d.setdefault(h, {})
            d[last] = v
        return {"controller": section}

    def to_dict(self) -> dict[str, Any]:
        return {**self.fragment(), "tuning": {
            "score": float(self.score), "evaluations": self.evaluations, "budget": self.budget,
            "seed": self.seed, "base_gains": {k: float(v) for k, v in self.base_gains.items()},
            **self.provenance,
            **({"convergence": [[int(n), float(b)] for n, b in self.convergence]}
               if self.convergence else {})}}

    def to_yaml(self) -> str:
        import yaml

        return yaml.safe_dump(self.to_dict(), sort_keys=False)


def merge_fragment(config: Mapping[str, Any], fragment: Mapping[str, Any]) -> dict[str, Any]:
    """A daemon config mapping with a tuned ``controller:`` fragment merged in (nested keys of
    the fragment win; ``tuning:`` provenance is dropped: the daemon config has no such key)."""
    def merge(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
        out = dict(a)
        for k, v in b.items():
            out[k] = merge(out[k], v) if isinstance(v, Mapping) and isinstance(
                out.get(k), Mapping) else v
        return out
    return merge(config, {k: v for k, v in fragment.items() if k != "tuning"})


# --- the search --------------------------------------------------------------------------------


def dask_map(client: Any) -> MapFn:
    """A ``map_fn`` over a ``distributed.Client`` (submitted, then gathered in order)."""
    def map_fn(func: Callable[[Any], Any], iterable: Iterable[Any]) -> list[Any]:
        futures = client.map(func, list(iterable), pure=False)
        return list(client.gather(futures))
    return map_fn


def population_size(n_params: int, popsize_per_param: int = 4) -> int:
    return max(5, popsize_per_param * n_params)


def min_budget(n_params: int, popsize_per_param: int = 4, refine_fraction: float = 0.0) -> int:
    """The fewest evaluations :func:`tune` accepts: one DE population within the part of
    the budget DE gets (the rest, ``refine_fraction`` of it rounded down, is the compass
    search's)."""
    pop = population_size(n_params, popsize_per_param)
    budget = pop
    while budget - math.floor(refine_fraction * budget) < pop:
        budget += 1
    return budget


def tune(
    kind: str,
    base_cfg: Any,
    evaluate: Evaluate,
    budget: int,
    seed: int = 0,
    map_fn: MapFn | None = None,
    *,
    params: Sequence[Param] | None = None,
    popsize_per_param: int = 4,
    refine_fraction: float = 0.0,
    progress: Callable[[int, float], None] | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> TuneResult:
    """Minimise ``evaluate`` over the gains of ``kind`` (module docstring) with at most
    ``budget`` evaluations: DE, then (``refine_fraction`` > 0) a compass search with the rest.
    ``progress(evaluations_done, best_score)`` after each generation or compass step."""
    from scipy.optimize import differential_evolution

    if not 0.0 <= refine_fraction < 1.0:
        raise ValueError(f"refine_fraction must be in [0, 1), got {refine_fraction}")
    ps = tuple(params) if params is not None else params_of(kind)
    n = len(ps)
    pop = population_size(n, popsize_per_param)
    if budget < min_budget(n, popsize_per_param, refine_fraction):
        raise ValueError(f"budget {budget} is below one population ({pop} candidates for "
                         f"{n} parameters)")
    de_budget = budget - math.floor(refine_fraction * budget)
    generations = de_budget // pop - 1
    base = set_path(base_cfg, "kind", kind)
    objective = Objective(base, ps, evaluate)
    history: list[Evaluation] = []
    convergence: list[tuple[int, float]] = []
    best = [math.inf]
    inner = map_fn if map_fn is not None else map

    def recorded_map(func: Callable[[Any], Any], iterable: Iterable[Any]) -> list[float]:
        xs = [np.asarray(x, dtype=float) for x in iterable]
        scores = [float(s) for s in inner(func, xs)]
        for x, s in zip(xs, scores, strict=True):
            history.append(Evaluation(dict(zip((p.path for p in ps), values_from_x(ps, x),
                                               strict=True)), s))
            best[0] = min(best[0], s)
        convergence.append((len(history), best[0]))
        if progress is not None:
            progress(len(history), best[0])
        return scores

    rng = np.random.default_rng(seed)
    bounds = [p.bounds_x() for p in ps]
    init = _latin_hypercube(rng, pop, bounds)
    # the starting config's gains (the paper's) are one member of the first population, so a
    # tuned result never scores worse than them on the evaluated plant
    init[0] = [p.to_x(min(max(float(get_path(base, p.path)), p.low), p.high)) for p in ps]
    res = differential_evolution(
        objective, bounds, maxiter=generations, popsize=1, init=init,
        tol=0.0, atol=0.0, polish=False, updating="deferred", workers=recorded_map, rng=rng)
    x_best, f_best = np.asarray(res.x, dtype=float), float(res.fun)
    if refine_fraction:
        x_best, f_best = compass_search(objective, x_best, f_best, bounds,
                                        budget - len(history), recorded_map)
    values = values_from_x(ps, x_best)
    return TuneResult(
        kind, dict(zip((p.path for p in ps), values, strict=True)), f_best,
        tuple(history), len(history), int(budget), int(seed),
        {p.path: float(get_path(base, p.path)) for p in ps},
        {"date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
         "search": (f"differential evolution, population {pop}"
                    + (f", then compass search ({budget - pop * (generations + 1)} of {budget})"
                       if refine_fraction else "")),
         **dict(provenance or {})},
        {k: v for k, v in changed_paths(base, type(base)()).items()
         if k != "kind" and k not in {p.path for p in ps}},
        tuple(convergence))


def compass_search(objective: Callable[[Any], float], x0: np.ndarray, f0: float,
                   bounds: Sequence[tuple[float, float]], budget: int, map_fn: MapFn,
                   first_step: float = 0.1, min_step: float = 1e-3
                   ) -> tuple[np.ndarray, float]:
    """A bounded compass (pattern) search from ``x0`` (score ``f0``) with at most ``budget``
    evaluations, each step's 2n points in one ``map_fn`` call (module docstring). Steps start
    at ``first_step`` × each bound's width and stop halving below ``min_step`` × it."""
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    step = first_step * (hi - lo)
    x, f = np.asarray(x0, dtype=float), float(f0)
    left = int(budget)
    while left > 0 and np.any(step >= min_step * (hi - lo)):
        trial: list[np.ndarray] = []
        for i in range(len(x)):
            for sign in (1.0, -1.0):
                y = x.copy()
                y[i] = min(max(y[i] + sign * step[i], lo[i]), hi[i])
                if y[i] != x[i] and not any(np.array_equal(y, t) for t in trial):
                    trial.append(y)
        if not trial:
            break
        trial = trial[:left]
        scores = list(map_fn(objective, trial))
        left -= len(trial)
        k = int(np.argmin(scores))
        if scores[k] < f:
            x, f = trial[k], float(scores[k])
        else:
            step = step / 2.0
    return x, f


def _latin_hypercube(rng: np.random.Generator, pop: int,
                     bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    """A seeded Latin hypercube of ``pop`` points within ``bounds`` (optimiser coordinates);
    explicit so the population size is ours, not scipy's ``popsize × n``."""
    n = len(bounds)
    u = (rng.permuted(np.tile(np.arange(pop), (n, 1)), axis=1).T + rng.random((pop, n))) / pop
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    return lo + u * (hi - lo)
