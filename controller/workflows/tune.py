"""Gains tuned on a twin, never on the plant scored (``smactl tune``).

:func:`tune_on_twin` searches a controller's gains (``controller.ident.tune``: differential
evolution) on a twin file: each candidate runs Table 2's six references (two periods each from
cold, the second period scored, as ``reproduce`` scores; ``controller.workflows.scoring``)
through the one twin runner (``controller.workflows.twin.run_on_twin``) and scores

    mean RMS error (deg) + W_v · mean RMS volts + W_c · mean RMS Δvolts per cycle

(both penalties 0 by default). A run the safety supervisor faults scores its error plus
:data:`FAULT_PENALTY_DEG` (a candidate that trips the safety is not a candidate). Candidates run
in parallel through a ``map_fn`` (:func:`process_map` for local processes, or
``controller.ident.tune.dask_map`` on a Dask client from :func:`dask_client`).

The evaluator (:class:`TwinEvaluator`) holds only the twin file's path and the penalties: the
scored plant (``sim.plant.hem``) is never built while tuning.

With ``ensemble`` (an ``EnsembleSpec``, ``"default"`` or an ensemble YAML file;
``controller.workflows.ensemble``) each candidate is scored over an ensemble of twins made from
the twin file instead (``ensemble.EnsembleEvaluator``: mean + CVaR of the members' normalised
errors), and the search defaults to DE with population 2 per parameter, then a compass search
with 40 % of the budget (:data:`ENSEMBLE_SEARCH`), so both controllers converge in one budget.
"""

from __future__ import annotations

import contextlib
import math
import pathlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from smactl.controller.config.configfile import ConfigError
from smactl.controller.config.controller_config import ControllerConfig
from smactl.controller.core import defaults, references
from smactl.controller.ident import tune as tn
from smactl.controller.runtime.progress import Progress
from smactl.controller.workflows import models
from smactl.controller.workflows.scoring import second_period
from smactl.controller.workflows.twin import run_on_twin

REFERENCES: tuple[tuple[str, float], ...] = tuple(defaults.TABLE2)
FAULT_PENALTY_DEG = 10.0
DEFAULT_BUDGET = 60
#: (popsize_per_param, refine_fraction) of ``controller.ident.tune.tune``: one twin, and an
#: ensemble (docs/tuning.md, "Tuning over an ensemble")
TWIN_SEARCH = (4, 0.0)
ENSEMBLE_SEARCH = (2, 0.4)


def min_budget(kind: str, ensemble: bool) -> int:
    """The fewest candidates the search of ``kind`` can run: one DE population within the
    part of the budget DE gets (:data:`TWIN_SEARCH`, :data:`ENSEMBLE_SEARCH`)."""
    per_param, refine = ENSEMBLE_SEARCH if ensemble else TWIN_SEARCH
    return tn.min_budget(len(tn.params_of(kind)), per_param, refine)


@dataclass(frozen=True)
class TwinEvaluator:
    """``evaluate(cfg) -> score`` on the twin file ``twin_path`` (module docstring). Picklable:
    it carries paths and numbers; each process loads (and caches) the twin itself."""

    twin_path: str
    penalty_volts: float = 0.0
    penalty_chatter: float = 0.0
    controller_model: str | None = None  # the controller's HRNN file; None: the twin's

    def twin(self) -> Any:
        return models.load_twin(self.twin_path)

    def runs(self, cfg: Any) -> list[tuple[float, float, float, int]]:
        tw = self.twin()
        cm = models.load_model(self.controller_model) if self.controller_model else None
        out = []
        for kind, f in REFERENCES:
            r = run_on_twin(tw, cfg, references.Reference(kind, f),  # type: ignore[arg-type]
                            controller_model=cm)
            s = second_period(r, f)
            out.append((s.rms_error_deg, s.rms_volts, s.rms_dvolts, r.faults))
        return out

    def __call__(self, cfg: Any) -> float:
        try:
            runs = self.runs(cfg)
        except (ValueError, FloatingPointError, ArithmeticError):
            return math.inf
        err = [e + (FAULT_PENALTY_DEG if faults else 0.0) for e, _, _, faults in runs]
        return float(np.mean(err) + self.penalty_volts * np.mean([v for _, v, _, _ in runs])
                     + self.penalty_chatter * np.mean([c for _, _, c, _ in runs]))


def process_map(workers: int) -> tuple[tn.MapFn | None, Any]:
    """A ``map_fn`` over a local process pool of ``workers`` (None: serial), and the pool."""
    if workers <= 1:
        return None, None
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(max_workers=workers)
    return pool.map, pool


def dask_client(address: str) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--dask needs dask.distributed: pip install 'smactl[dask]'") from None
    return Client(address)


@contextlib.contextmanager
def candidate_map(workers: int, dask_address: str | None = None
                  ) -> Iterator[tuple[tn.MapFn | None, str]]:
    """(``map_fn``, where it runs) for a search's candidates: a Dask scheduler at
    ``dask_address``, else a local pool of ``workers`` processes (serial for 1); the pool or
    client is closed on the way out."""
    client = pool = None
    try:
        if dask_address:
            client = dask_client(dask_address)
            yield tn.dask_map(client), f"dask {dask_address}"
        else:
            map_fn, pool = process_map(workers)
            yield map_fn, f"{workers} local process(es)"
    finally:
        if pool is not None:
            pool.shutdown()
        if client is not None:
            client.close()


def tune_on_twin(kind: str, twin_path: str | pathlib.Path, budget: int, seed: int = 0, *,
                 base_cfg: Any = None, penalty_volts: float = 0.0, penalty_chatter: float = 0.0,
                 map_fn: tn.MapFn | None = None, progress: bool = True,
                 provenance: dict[str, Any] | None = None,
                 ensemble: Any = None, popsize_per_param: int | None = None,
                 refine_fraction: float | None = None,
                 weights: dict[str, float] | None = None) -> tn.TuneResult:
    """Tune ``kind``'s gains on the twin file, or over ``ensemble`` made from it (an
    ``EnsembleSpec``, ``"default"`` or a YAML path; module docstring); a bad twin or ensemble
    file is a ``ConfigError`` before any candidate runs. ``weights``: the ensemble's reference
    weights if already computed (else six yardstick runs here)."""
    prov = dict(provenance or {})
    evaluate: Any
    if ensemble is None:
        evaluate = TwinEvaluator(str(twin_path), penalty_volts, penalty_chatter)
        evaluate.twin()  # a bad twin file fails here, once, with its ConfigError
        search = TWIN_SEARCH
    else:
        from smactl.controller.workflows import ensemble as en

        spec = ensemble if isinstance(ensemble, en.EnsembleSpec) else en.load_spec(ensemble)
        evaluate = en.ensemble_evaluator(twin_path, spec, penalty_volts=penalty_volts,
                                         penalty_chatter=penalty_chatter, weights=weights)
        search = ENSEMBLE_SEARCH
        prov.setdefault("ensemble", spec.name or str(ensemble))
        prov["ensemble_members"] = len(spec.members)
        prov["plant_runs_per_candidate"] = evaluate.runs_per_candidate()
        prov["cvar_fraction"] = spec.cvar_fraction
        prov["cvar_weight"] = spec.cvar_weight
        prov["reference_weights"] = {k: round(v, 4) for k, v in evaluate.weights}
    pop = popsize_per_param if popsize_per_param is not None else search[0]
    refine = refine_fraction if refine_fraction is not None else search[1]
    bar = Progress(budget, f"tune {kind}", "cand", enabled=progress)

    def on_gen(done: int, best: float) -> None:
        bar.set(done)
        bar.note(f"best {best:.4f}")

    try:
        return tn.tune(kind, base_cfg if base_cfg is not None else ControllerConfig(), evaluate,
                       budget, seed, map_fn, popsize_per_param=pop, refine_fraction=refine,
                       progress=on_gen, provenance=prov)
    finally:
        bar.close()
