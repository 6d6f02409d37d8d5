"""The gain tuner (controller.ident.tune), its twin plant and ``smactl tune``'s evaluator."""

from __future__ import annotations

import math
import pathlib
import pickle
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from smactl.controller.config.controller_config import DEFAULT_MODEL, ControllerConfig
from smactl.controller.config.daemon_config import load_daemon_config
from smactl.controller.ident import tune as tn

REPO = pathlib.Path(__file__).resolve().parent.parent
TWIN = REPO / "config" / "twin-sim.yaml"


def quadratic(cfg: ControllerConfig) -> float:
    """A known optimum in log space: kp 40, ki 80 (the grid's corner in the brief)."""
    return (math.log10(cfg.pi.kp / 40.0)) ** 2 + (math.log10(cfg.pi.ki / 80.0)) ** 2


def iismc_bowl(cfg: ControllerConfig) -> float:
    s = cfg.smc
    return (math.log10(s.k_switch / 50.0) ** 2 + math.log10(s.phi / 20.0) ** 2
            + ((s.lambda_p - 2.0) / 10.0) ** 2 + math.log10(s.lambda_i / 5.0) ** 2
            + math.log10(cfg.observer_l / 4000.0) ** 2)


def test_finds_the_optimum_of_a_quadratic() -> None:
    r = tn.tune("pi", ControllerConfig(), quadratic, budget=200, seed=3)
    assert r.evaluations <= 200
    assert r.gains["pi.kp"] == pytest.approx(40.0, rel=0.02)
    assert r.gains["pi.ki"] == pytest.approx(80.0, rel=0.02)
    assert r.score == pytest.approx(min(e.score for e in r.history))


def test_finds_the_optimum_in_five_dimensions() -> None:
    r = tn.tune("iismc", ControllerConfig(), iismc_bowl, budget=2000, seed=0)
    assert r.score < 2e-3
    assert r.gains["smc.k_switch"] == pytest.approx(50.0, rel=0.15)
    assert r.gains["observer_l"] == pytest.approx(4000.0, rel=0.15)


def first_order_pi_cost(cfg: ControllerConfig) -> float:
    """A first-order plant y' = −y + u under PI with a 10-unit actuator limit, step to 1: the
    integral squared error falls with both gains until the actuator saturates, so the best PI
    within bounds is known analytically only as 'as fast as the limit allows'; here we check the
    tuner's answer against a dense grid of the same cost."""
    kp, ki = cfg.pi.kp, cfg.pi.ki
    dt, y, integ, cost = 0.01, 0.0, 0.0, 0.0
    for _ in range(300):
        e = 1.0 - y
        integ += e * dt
        u = min(max(kp * e + ki * integ, 0.0), 10.0)
        y += dt * (-y + u)
        cost += e * e * dt
    return cost


def test_matches_a_grid_on_a_first_order_plant() -> None:
    params = (tn.Param("pi.kp", 0.1, 20.0, log=True), tn.Param("pi.ki", 0.1, 20.0, log=True))
    r = tn.tune("pi", ControllerConfig(), first_order_pi_cost, 240, seed=1, params=params)
    grid = [first_order_pi_cost(replace(ControllerConfig(), pi=replace(
        ControllerConfig().pi, kp=kp, ki=ki)))
        for kp in np.geomspace(0.1, 20, 40) for ki in np.geomspace(0.1, 20, 40)]
    assert r.score <= min(grid) * 1.02


@given(st.sampled_from([p for ps in tn.TUNABLE.values() for p in ps]),
       st.floats(0.0, 1.0))
def test_bounds_and_log_scale_round_trip(p: tn.Param, u: float) -> None:
    lo, hi = p.bounds_x()
    x = lo + u * (hi - lo)
    v = p.from_x(x)
    assert p.low <= v <= p.high
    assert p.to_x(v) == pytest.approx(x, abs=1e-9)
    if p.log:
        assert (lo, hi) == (math.log10(p.low), math.log10(p.high))
    assert p.from_x(hi + 5) == p.high and p.from_x(lo - 5) == p.low


def test_param_rejects_bad_bounds() -> None:
    with pytest.raises(ValueError, match="low > 0"):
        tn.Param("pi.kp", 0.0, 10.0, log=True)
    with pytest.raises(ValueError, match="low < high"):
        tn.Param("pi.kp", 5.0, 1.0)


def test_every_tunable_path_is_a_config_key() -> None:
    cfg = ControllerConfig()
    for kind, ps in tn.TUNABLE.items():
        for p in ps:
            assert isinstance(tn.get_path(cfg, p.path), float), (kind, p.path)
    with pytest.raises(KeyError, match="no such config key"):
        tn.set_path(cfg, "smc.no_such_gain", 1.0)


def test_budget_below_one_population_is_an_error() -> None:
    with pytest.raises(ValueError, match="below one population"):
        tn.tune("iismc", ControllerConfig(), iismc_bowl, budget=10)


def test_the_fragment_loads_in_the_daemon_config(tmp_path: pathlib.Path) -> None:
    r = tn.tune("iismc", ControllerConfig(), iismc_bowl, budget=40, seed=0,
                provenance={"twin": "test"})
    frag = yaml.safe_load(r.to_yaml())
    assert frag["tuning"]["twin"] == "test" and frag["tuning"]["evaluations"] == 40
    base = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
    merged = tn.merge_fragment(base, frag)
    merged["controller"]["hrnn_model"] = str(DEFAULT_MODEL)
    path = tmp_path / "tuned.yaml"
    path.write_text(yaml.safe_dump(merged))
    c = load_daemon_config(path, check_files=False).config.controller
    assert c.kind == "iismc"
    assert c.smc.k_switch == pytest.approx(r.gains["smc.k_switch"])
    assert c.smc.lambda_p == pytest.approx(r.gains["smc.lambda_p"])
    assert c.observer_l == pytest.approx(r.gains["observer_l"])
    assert r.config(ControllerConfig()).smc.phi == pytest.approx(r.gains["smc.phi"])


def test_parallel_matches_serial() -> None:
    serial = tn.tune("pi", ControllerConfig(), quadratic, budget=48, seed=7)
    with ProcessPoolExecutor(max_workers=2) as pool:
        par = tn.tune("pi", ControllerConfig(), quadratic, budget=48, seed=7, map_fn=pool.map)
    assert par.gains == serial.gains and par.score == serial.score
    assert [e.score for e in par.history] == [e.score for e in serial.history]


@pytest.mark.slow
def test_dask_local_cluster_matches_serial() -> None:
    distributed = pytest.importorskip("distributed")
    serial = tn.tune("pi", ControllerConfig(), quadratic, budget=32, seed=5)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dk = tn.tune("pi", ControllerConfig(), quadratic, budget=32, seed=5,
                     map_fn=tn.dask_map(client))
    assert dk.gains == serial.gains and dk.score == serial.score


# --- the twin ---------------------------------------------------------------------------------


def test_twin_loads_and_its_plant_heats_and_bends() -> None:
    from smactl.sim.plant.twin import TwinPlant, load_twin

    tw = load_twin(TWIN)
    th = tw.config.thermal
    assert 0.5 < th.h_per_s < 0.8 and 2.0 < th.gamma_k_per_s_v2 < 3.0
    plant = TwinPlant(th, tw.model)
    a0 = plant.angle_deg
    for _ in range(2000):
        plant.step(3.4, 0.02)
    t_ss = th.t_inf_c + th.gamma_k_per_s_v2 * 3.4 ** 2 / th.h_per_s  # eq 13 at rest
    assert plant.temp_c == pytest.approx(t_ss, rel=1e-6)
    assert plant.angle_deg > a0 + 10
    for _ in range(2000):
        plant.step(0.0, 0.02)
    assert plant.temp_c == pytest.approx(th.t_inf_c, abs=1e-3)
    with pytest.raises(ValueError):
        plant.step(-1.0, 0.02)


def test_twin_file_errors_name_the_key(tmp_path: pathlib.Path) -> None:
    from smactl.controller.config.configfile import ConfigError
    from smactl.sim.plant.twin import load_twin

    p = tmp_path / "twin.yaml"
    p.write_text("thermal: {h_per_s: -1}\n")
    with pytest.raises(ConfigError, match=r"thermal\.h_per_s"):
        load_twin(p)
    p.write_text(f"hrnn_model: {tmp_path / 'missing.json'}\n")
    with pytest.raises(ConfigError, match="hrnn_model"):
        load_twin(p)


def test_evaluator_pickles_and_carries_no_plant() -> None:
    from smactl.controller.workflows.tune import TwinEvaluator

    ev = TwinEvaluator(str(TWIN), 0.1, 0.0)
    back = pickle.loads(pickle.dumps(ev))
    assert back == ev
    assert set(vars(ev)) == {"twin_path", "penalty_volts", "penalty_chatter",
                             "controller_model"}


@pytest.mark.slow
def test_tuning_never_touches_the_scored_plant(monkeypatch: pytest.MonkeyPatch) -> None:
    """While tuning, the simulated plant reproduce scores on (sim.plant.hem) is never built or
    stepped, and every lockstep run gets the twin's plant."""
    import smactl.controller.runtime.lockstep as lockstep
    import smactl.controller.workflows.tune as ct
    import smactl.sim.plant.hem as hem
    from smactl.sim.plant.twin import TwinPlant

    def forbidden(*_a: object, **_k: object) -> None:
        raise AssertionError("the scored plant was touched while tuning")

    monkeypatch.setattr(hem.Plant, "__init__", forbidden)
    monkeypatch.setattr(hem, "plant_step", forbidden)
    monkeypatch.setattr(hem, "load_plant_params", forbidden)
    plants: list[object] = []
    real = lockstep.run_lockstep

    def spy(cfg: object, devices: lockstep.LockstepDevices, *a: object) -> object:
        plants.append(devices.plant)
        return real(cfg, devices, *a)  # type: ignore[arg-type]

    monkeypatch.setattr(lockstep, "run_lockstep", spy)
    monkeypatch.setattr(ct, "REFERENCES", (("sine", 0.1),))
    params = (tn.Param("pi.kp", 1.0, 100.0, log=True),)
    r = tn.tune("pi", ControllerConfig(), ct.TwinEvaluator(str(TWIN)), 5, seed=0,
                params=params)
    assert r.evaluations == 5 and len(plants) == 5
    assert all(isinstance(p, TwinPlant) for p in plants)
    assert math.isfinite(r.score) and r.score < 5.0


# --- reproduce --tuned's gains file -----------------------------------------------------------


def test_reproduce_reads_tuned_gains(tmp_path: pathlib.Path) -> None:
    from smactl.controller.config.configfile import ConfigError
    from smactl.controller.workflows.reproduce import load_tuned

    pi = tn.tune("pi", ControllerConfig(), quadratic, budget=16, seed=0)
    ii = tn.tune("iismc", ControllerConfig(), iismc_bowl, budget=20, seed=0)
    path = tmp_path / "gains.yaml"
    path.write_text(pi.to_yaml() + "---\n" + ii.to_yaml())
    got = load_tuned([path], ControllerConfig())
    assert got["pi"][0].kind == "pi" and got["pi"][0].pi.kp == pytest.approx(pi.gains["pi.kp"])
    assert got["iismc"][0].smc.phi == pytest.approx(ii.gains["smc.phi"])
    assert got["iismc"][1]["evaluations"] == 20
    path.write_text(pi.to_yaml())
    with pytest.raises(ConfigError, match="no tuned gains for iismc"):
        load_tuned([path], ControllerConfig())
    path.write_text("controller: {kind: pi, pi: {kp: -3}}\n")
    with pytest.raises(ConfigError, match=r"document 1\): controller\.pi\.kp"):
        load_tuned([path], ControllerConfig())


def test_shipped_tuned_gains_load_in_the_daemon_config(tmp_path: pathlib.Path) -> None:
    docs = list(yaml.safe_load_all((REPO / "config" / "tuned-gains.yaml").read_text()))
    assert sorted(d["controller"]["kind"] for d in docs) == ["iismc", "pi"]
    base = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
    for d in docs:
        assert d["tuning"]["budget"] == docs[0]["tuning"]["budget"]  # the same budget for both
        merged = tn.merge_fragment(base, d)
        merged["controller"]["hrnn_model"] = str(DEFAULT_MODEL)
        path = tmp_path / "tuned.yaml"
        path.write_text(yaml.safe_dump(merged))
        c = load_daemon_config(path, check_files=False).config.controller
        assert c.kind == d["controller"]["kind"]
        for p in tn.TUNABLE[c.kind]:
            head, _, rest = p.path.partition(".")
            want = d["controller"][head][rest] if rest else d["controller"][head]
            assert tn.get_path(c, p.path) == pytest.approx(want)


def test_options_and_thermal_tuned_with_travel_in_the_fragment(tmp_path: pathlib.Path) -> None:
    """Gains tuned with IISMC options on (or an identified thermal model) only mean something
    with those settings: the fragment carries them, and reproduce --tuned gets them back."""
    from smactl.controller.core.thermal import ThermalModel
    from smactl.controller.workflows.iismc_variants import controller_config
    from smactl.controller.workflows.reproduce import load_tuned

    base = replace(controller_config("all", {}), thermal=ThermalModel(0.5, 2.0, 21.0))
    ii = tn.tune("iismc", base, iismc_bowl, budget=20, seed=0)
    assert ii.fixed["iismc.estimate_thermal"] is True
    assert ii.fixed["thermal.h_per_s"] == 0.5
    assert not set(ii.fixed) & set(ii.gains), "a tuned gain is not a fixed setting"
    assert "kind" not in ii.fixed
    pi = tn.tune("pi", ControllerConfig(), quadratic, budget=16, seed=0)
    assert pi.fixed == {}
    path = tmp_path / "gains.yaml"
    path.write_text(pi.to_yaml() + "---\n" + ii.to_yaml())
    got = load_tuned([path], ControllerConfig())["iismc"][0]
    assert got.iismc == base.iismc and got.thermal == base.thermal
    assert got.smc.tr_dot_tau_s == base.smc.tr_dot_tau_s
    assert got.smc.phi == pytest.approx(ii.gains["smc.phi"])
    assert ii.config(ControllerConfig()) == got



def test_a_two_node_base_travels_in_the_fragment(tmp_path: pathlib.Path) -> None:
    """Gains tuned on a two-node base (``thermal_sleeve`` set, None by default): the fragment
    holds the sleeve as plain YAML (it was a dataclass object yaml.safe_dump refused: the lag
    study failed there) and reproduce --tuned gets the same controller back."""
    from smactl.controller.core.thermal import TwoNodeThermal
    from smactl.controller.workflows.reproduce import load_tuned

    sleeve = TwoNodeThermal(2.6, 6.0, 0.5, 5.5, 21.0)
    base = replace(ControllerConfig(), thermal_sleeve=sleeve)
    pi = tn.tune("pi", base, quadratic, budget=16, seed=0)
    assert pi.fixed["thermal_sleeve.mu"] == 6.0 and pi.fixed["thermal_sleeve.t_inf_c"] == 21.0
    path = tmp_path / "gains.yaml"
    path.write_text(pi.to_yaml())
    got = load_tuned([path], ControllerConfig(), require=("pi",))["pi"][0]
    assert got.thermal_sleeve == sleeve and got == pi.config(base)

def test_changed_paths_lists_only_the_differences() -> None:
    from smactl.controller.core.thermal import ThermalModel

    cfg = replace(ControllerConfig(), thermal=ThermalModel(0.5), v_max_volts=3.0)
    assert tn.changed_paths(cfg, ControllerConfig()) == {"thermal.h_per_s": 0.5,
                                                         "v_max_volts": 3.0}
    assert tn.changed_paths(ControllerConfig(), ControllerConfig()) == {}


def test_lag_study_variants_are_the_sleeved_plant_with_one_change(tmp_path: pathlib.Path) -> None:
    from benchmarks import lag_study as ls
    from smactl.sim.plant.params import load_plant_params

    shipped = load_plant_params()
    for name, (change, varied, value) in ls.VARIANTS.items():
        p = ls.variant_params(name)
        assert p.thermal_model == "sleeve"
        if varied == "lag_scale":
            assert p.sleeve.lag_scale == value and p.wire == shipped.wire
        else:
            assert p.wire == change["wire"] and p.sleeve.lag_scale == shipped.sleeve.lag_scale
        path = tmp_path / f"{name}.yaml"
        ls.write_plant(p, path)
        assert load_plant_params(path) == p  # the file the commissioning reads is the variant
    slow = [ls.variant_params(n).h_apparent_per_s for n in ("sleeve-x1", "wire-0.25mm",
                                                            "wire-0.38mm")]
    assert slow[0] > slow[1] > slow[2], "thicker wires are slower"
    assert ls._stretch(ls.variant_params("wire-0.38mm")) > 6


def test_lag_study_table_and_plot(tmp_path: pathlib.Path) -> None:
    from benchmarks import lag_study as ls

    seeds = [0, 1, 2]
    rows = [ls.VariantResult(n, v, x, 0.6, 2.4, 0.6, "two-node", 0.6, 1.0, {}, {}, 0.2, 0.1,
                             [[0.3 + 0.01 * k] * 6 for k in seeds],
                             [[(0.3 + 0.01 * k) * r] * 6 for k in seeds], seeds)
            for (n, (_, v, x)), r in zip(ls.VARIANTS.items(), (0.8, 0.9, 1.0, 1.2, 1.1, 1.3),
                                         strict=True)]
    assert rows[3].ratio == pytest.approx(1.2)
    st = rows[3].statistics()
    assert st["ratio"]["mean"] == pytest.approx(1.2) and st["verdict"] == "loss"
    assert st["pi"]["low"] < 0.31 < st["pi"]["high"]
    assert rows[0].statistics()["verdict"] == "win"
    table = ls.format_table(rows)
    assert table.count("\n") == len(rows) + 1 and "**1.20** [1.20, 1.20]" in table
    assert "two-node" in table
    png = ls.plot(rows, tmp_path / "ratio.png")
    assert png.stat().st_size > 10_000


def test_the_timing_plot_draws_wall_time_against_workers(tmp_path: pathlib.Path) -> None:
    from benchmarks import tune_convergence as tc

    rows = [{"workers": 1, "cores": 2, "wall_s": 200.0}, {"workers": 2, "cores": 2,
                                                          "wall_s": 130.0},
            {"workers": 4, "cores": 2, "wall_s": 128.0, "note": "4 processes on 2 cores"}]
    path = tc.plot_timing(rows, tmp_path / "t.png")
    assert path.stat().st_size > 5_000
