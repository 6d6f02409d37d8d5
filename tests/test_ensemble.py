"""Tuning over an ensemble of twins (controller.workflows.ensemble, smactl tune --ensemble) and
the search's compass refinement (controller.ident.tune)."""

from __future__ import annotations

import dataclasses
import functools
import importlib
import math
import pathlib
import pickle
from concurrent.futures import ProcessPoolExecutor

import pytest

from smactl.controller.config.configfile import ConfigError
from smactl.controller.config.controller_config import ControllerConfig
from smactl.controller.ident import tune as tn
from smactl.controller.workflows import ensemble as en
from smactl.controller.workflows import models
from smactl.sim.plant.twin import AngleError, TwinPlant
from tests.test_tune import iismc_bowl, quadratic

REPO = pathlib.Path(__file__).resolve().parent.parent
TWIN = REPO / "config" / "twin-sim.yaml"
UNIT_WEIGHTS = {label: 1.0 for label in en.TABLE2_LABELS}
# a tiny ensemble on the shortest reference (20 s simulated per run)
TINY = en.EnsembleSpec((en.Member(("sine 0.1",), "nominal"),
                        en.Member(("sine 0.1",), "latency 30 ms", latency_s=0.03)), name="tiny")
PI_PARAMS = (tn.Param("pi.kp", 5.0, 300.0, log=True),)


# --- the spec -----------------------------------------------------------------------------------


def test_default_spec_covers_every_reference_twice_and_round_trips(tmp_path: pathlib.Path) -> None:
    spec = en.load_spec("default")
    assert len(spec.members) == 12
    count = {label: 0 for label in en.TABLE2_LABELS}
    for m in spec.members:
        for r in m.references:
            count[r] += 1
    assert set(count.values()) == {2}
    assert len({m.noise_seed for m in spec.members}) == 12  # each its own noise realisation
    path = tmp_path / "ens.yaml"
    path.write_text(en.spec_yaml(spec))
    assert en.load_spec(path) == spec


def test_spec_errors_name_the_file_and_the_key(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "ens.yaml"
    path.write_text("members:\n  - references: [sine 0.05]\n    latncy_s: 0.02\n")
    with pytest.raises(ConfigError, match=r"ens\.yaml: members\[0\]\.latncy_s: unknown key"):
        en.load_spec(path)
    path.write_text("members:\n  - references: [sine 0.05, ramp 0.3]\n")
    with pytest.raises(ConfigError, match=r"ens\.yaml: members\[0\]\.references\[1\]: .*Table 2"):
        en.load_spec(path)
    path.write_text("members:\n  - references: [sine 0.05]\n    angle: {scale: -1}\n")
    with pytest.raises(ConfigError, match=r"members\[0\]\.angle\.scale"):
        en.load_spec(path)
    path.write_text("members: []\n")
    with pytest.raises(ConfigError, match="members: at least one"):
        en.load_spec(path)
    with pytest.raises(ConfigError, match="no such ensemble file"):
        en.load_spec(tmp_path / "missing.yaml")


# --- the members differ -------------------------------------------------------------------------


def test_members_twins_carry_their_changes() -> None:
    base = models.load_twin(TWIN)
    by_name = {m.name: m for m in en.default_spec().members}
    lat = en.member_twin(base, by_name["latency 30 ms"])
    assert lat.config.tracker.latency_s == 0.03
    assert lat.config.thermal == base.config.thermal
    hg = en.member_twin(base, by_name["h x0.75, gamma x1.25"]).config.thermal
    assert hg.h_per_s == pytest.approx(0.75 * base.config.thermal.h_per_s)
    assert hg.gamma_k_per_s_v2 == pytest.approx(1.25 * base.config.thermal.gamma_k_per_s_v2)
    warm = en.member_twin(base, by_name["T_inf +3 K"]).config.thermal
    assert warm.t_inf_c == pytest.approx(base.config.thermal.t_inf_c + 3.0)
    # the shipped twin identified no lag: lag x2 is an unmodelled lag of 2 x UNMODELLED_LAG_S
    assert base.config.thermal.lag_s == 0.0
    lag = en.member_twin(base, by_name["lag x2"]).config.thermal
    assert lag.lag_s == pytest.approx(2 * en.UNMODELLED_LAG_S)
    seeds = {en.member_twin(base, m).config.tracker.seed for m in by_name.values()}
    assert len(seeds) == 12 and base.config.tracker.seed not in seeds
    # a two-node twin: lag scales the sleeve's heat-capacity ratio
    from smactl.sim.plant.twin import TwinSleeve

    two = dataclasses.replace(base, config=dataclasses.replace(
        base.config, thermal=dataclasses.replace(base.config.thermal, sleeve=TwinSleeve())))
    sl = en.member_twin(two, en.Member(("sine 0.1",), lag_scale=0.5)).config.thermal
    assert sl.sleeve is not None and sl.sleeve.mu == pytest.approx(0.5 * TwinSleeve().mu)
    assert sl.lag_s == 0.0


def test_angle_error_changes_the_plant_not_the_model() -> None:
    tw = models.load_twin(TWIN)
    th = tw.config.thermal
    plain = TwinPlant(th, tw.model)
    scaled = TwinPlant(th, tw.model, AngleError(scale=1.1))
    shifted = TwinPlant(th, tw.model, AngleError(temp_shift_k=2.0))
    assert TwinPlant(th, tw.model, AngleError()).angle_error is None  # identity: the HRNN
    assert scaled.angle_deg == pytest.approx(plain.angle_deg)  # scaled about the cold angle
    cold = plain.angle_deg
    for _ in range(500):
        a, b, c = plain.step(3.4, 0.02), scaled.step(3.4, 0.02), shifted.step(3.4, 0.02)
    assert b - cold == pytest.approx(1.1 * (a - cold), rel=1e-9)
    assert c != pytest.approx(a, abs=1e-3)
    assert shifted.temp_c == plain.temp_c  # the temperature is the twin's


# --- the objective ------------------------------------------------------------------------------


def test_cvar_and_objective() -> None:
    v = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    assert en.cvar(v, 0.25) == pytest.approx(7.5)  # the worst 2 of 8
    assert en.cvar(v, 0.2) == pytest.approx(7.5)  # ceil(1.6) = 2
    assert en.cvar(v[:4], 0.25) == pytest.approx(4.0)  # at least one member
    assert en.cvar(v, 1.0) == pytest.approx(4.5)  # all: the mean
    assert en.objective(v, 0.25, 0.5) == pytest.approx(0.5 * 4.5 + 0.5 * 7.5)
    assert en.objective(v, 0.25, 0.0) == pytest.approx(4.5)
    assert en.cvar(list(reversed(v)), 0.25) == en.cvar(v, 0.25)  # order does not matter


def test_evaluator_scores_members_and_aggregates_them() -> None:
    w = dict(UNIT_WEIGHTS, **{"sine 0.1": 2.0})
    ev = en.ensemble_evaluator(TWIN, TINY, weights=w)
    assert pickle.loads(pickle.dumps(ev)) == ev
    assert ev.runs_per_candidate() == 2
    cfg = ControllerConfig(kind="pi", pi=dataclasses.replace(ControllerConfig().pi, kp=100.0,
                                                              ki=40.0))
    scores = ev.member_scores(cfg)
    # the weight applies, and the latency member is a different plant
    raw = en.run_member(models.load_twin(TWIN), TINY.members[0], cfg)[0].rms_error_deg
    assert scores[0] == pytest.approx(2.0 * raw)
    assert scores[1] > scores[0] * 1.05, "30 ms of latency costs a high-gain PI"
    assert ev(cfg) == pytest.approx(en.objective(scores, 0.25, 0.5))


# --- the search ---------------------------------------------------------------------------------


def test_compass_refinement_stays_in_budget_and_helps() -> None:
    de = tn.tune("iismc", ControllerConfig(), iismc_bowl, 60, seed=0, popsize_per_param=2)
    ref = tn.tune("iismc", ControllerConfig(), iismc_bowl, 60, seed=0, popsize_per_param=2,
                  refine_fraction=0.4)
    assert ref.evaluations == 60 and len(ref.history) == 60
    assert ref.score < de.score
    assert ref.score == pytest.approx(min(e.score for e in ref.history))
    n, best = zip(*ref.convergence, strict=True)
    assert n[-1] == 60 and list(n) == sorted(n) and list(best) == sorted(best, reverse=True)
    assert ref.best_so_far()[-1] == ref.score and len(ref.best_so_far()) == 60
    again = tn.tune("iismc", ControllerConfig(), iismc_bowl, 60, seed=0, popsize_per_param=2,
                    refine_fraction=0.4)
    assert again.gains == ref.gains  # deterministic per seed
    assert "compass" in ref.provenance["search"]
    assert ref.to_dict()["tuning"]["convergence"][-1] == [60, ref.score]
    with pytest.raises(ValueError, match="refine_fraction"):
        tn.tune("pi", ControllerConfig(), quadratic, 20, refine_fraction=1.0)


def test_refined_parallel_matches_serial() -> None:
    kw = {"popsize_per_param": 2, "refine_fraction": 0.5}
    serial = tn.tune("pi", ControllerConfig(), quadratic, 30, seed=4, **kw)  # type: ignore[arg-type]
    with ProcessPoolExecutor(max_workers=2) as pool:
        par = tn.tune("pi", ControllerConfig(), quadratic, 30, seed=4, map_fn=pool.map,
                      **kw)  # type: ignore[arg-type]
    assert par.gains == serial.gains and par.history == serial.history


# --- tuning over a tiny ensemble ----------------------------------------------------------------


def _tiny_tune(map_fn: tn.MapFn | None = None) -> tn.TuneResult:
    """One member (the latency one), one parameter, 6 candidates: DE's 5, then one compass
    point."""
    ev = en.ensemble_evaluator(TWIN, dataclasses.replace(TINY, members=TINY.members[1:]),
                               weights=UNIT_WEIGHTS)
    return tn.tune("pi", ControllerConfig(), ev, 6, seed=0, map_fn=map_fn, params=PI_PARAMS,
                   popsize_per_param=5, refine_fraction=1 / 6)


@functools.cache
def _tiny_serial() -> tn.TuneResult:
    return _tiny_tune()


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_ensemble_tune_serial_matches_process_pool() -> None:
    serial = _tiny_serial()
    with ProcessPoolExecutor(max_workers=2) as pool:
        par = _tiny_tune(pool.map)
    assert serial.evaluations == 6 and math.isfinite(serial.score)
    assert "compass" in serial.provenance["search"]
    assert par.gains == serial.gains and par.history == serial.history


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_ensemble_tune_on_a_local_dask_cluster() -> None:
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed "
                                      "(pip install 'smactl[dask]')")
    serial = _tiny_serial()
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dk = _tiny_tune(tn.dask_map(client))
    assert dk.gains == serial.gains and dk.score == serial.score


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_tune_on_twin_accepts_an_ensemble(tmp_path: pathlib.Path) -> None:
    from smactl.controller.workflows.tune import tune_on_twin

    path = tmp_path / "tiny.yaml"
    path.write_text(en.spec_yaml(dataclasses.replace(TINY, members=TINY.members[1:])))
    res = tune_on_twin("pi", TWIN, 5, 0, ensemble=path, weights=UNIT_WEIGHTS, progress=False,
                       refine_fraction=0.0, base_cfg=ControllerConfig())
    assert res.evaluations == 5 and res.provenance["ensemble_members"] == 1
    assert res.provenance["plant_runs_per_candidate"] == 1
    assert "population 5" in res.provenance["search"]  # the ensemble's 2 per gain (min 5)


# --- the CLI ------------------------------------------------------------------------------------


def test_cli_passes_the_ensemble_and_prints(tmp_path: pathlib.Path,
                                            monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    cli_main = importlib.import_module("smactl.controller.cli.main")
    from smactl.controller.cli import tune as cli_tune

    seen: dict[str, object] = {}

    def fake(kind: str, twin: object, budget: int, seed: int, **kw: object) -> tn.TuneResult:
        seen.update(kw, kind=kind, budget=budget)
        return tn.TuneResult(kind, {"pi.kp": 50.0, "pi.ki": 20.0}, 0.3, (), budget, budget,
                             seed, {"pi.kp": 4.5, "pi.ki": 10.0},
                             {**kw["provenance"],  # type: ignore[dict-item]
                              "ensemble_members": 12, "plant_runs_per_candidate": 12})

    monkeypatch.setattr(cli_tune, "tune_on_twin", fake)
    out = tmp_path / "pi.yaml"
    assert cli_main.main(["tune", "--controller", "pi", "--twin", str(TWIN), "--ensemble",
                          "default", "--budget", "8", "--workers", "1", "--no-progress",
                          "-o", str(out)]) == 0
    assert seen["ensemble"] == "default" and seen["budget"] == 8
    assert seen["popsize_per_param"] is None and seen["refine_fraction"] is None
    printed = capsys.readouterr().out
    assert "over 12 twins (default)" in printed and "96 plant runs" in printed
    assert "ensemble objective" in out.read_text()


def test_cli_bad_ensemble_file_exits_2_naming_the_key(tmp_path: pathlib.Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    cli_main = importlib.import_module("smactl.controller.cli.main")

    bad = tmp_path / "ens.yaml"
    bad.write_text("members:\n  - references: [sine 0.05]\n    h_scal: 1.1\n")
    assert cli_main.main(["tune", "--controller", "pi", "--twin", str(TWIN), "--ensemble",
                          str(bad), "--workers", "1", "--no-progress",
                          "-o", str(tmp_path / "x.yaml")]) == 2
    assert "members[0].h_scal: unknown key" in capsys.readouterr().err
