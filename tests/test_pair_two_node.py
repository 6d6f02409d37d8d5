"""The pair IISMC with the two-node thermal model (issue 16): the model's path through the
controller, and its effect on a sleeved pair (benchmarks/pair_two_node.py)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from benchmarks import pair_two_node as ptn
from smactl.controller.config import shipped
from smactl.controller.config.daemon_config import load_daemon_config
from smactl.controller.core import hrnn
from smactl.controller.core.antagonistic import PairIismc, bias_volts
from smactl.controller.core.registry import pair_thermals
from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal


def test_bias_volts_hold_the_bias_in_either_model() -> None:
    two = TwoNodeThermal()
    for th in (ThermalModel(), two):
        v = bias_volts(th, 49.0)
        assert th.steady_temp_c(v) == pytest.approx(49.0, abs=1e-9)
    assert bias_volts(two, 15.0) == 0.0 and bias_volts(two, 200.0, 4.0) == 4.0


def test_the_warm_start_cools_both_nodes() -> None:
    two = TwoNodeThermal()
    m = hrnn.load(shipped.data_file("hrnn-pair-a.json"))
    ctl = PairIismc(m, m, two, two)
    state = ctl.initial_state()
    for _ in range(200):  # heat A at 4 V for 4 s (the angle says nothing: L's term is small)
        state, _ = ctl.step(state, 0.0, 15.0, 0.02)
    obs = state.obs[0]
    assert obs.sleeve_c is not None and obs.temp_c > obs.sleeve_c > two.t_inf_c
    warm = ctl.warm_state(0.0, state, idle_s=2.0)
    want = two.free_response(obs.temp_c, obs.sleeve_c, 2.0)
    assert (warm.obs[0].temp_c, warm.obs[0].sleeve_c) == pytest.approx(want)


def test_the_config_gives_each_tendon_its_model() -> None:
    cfg = load_daemon_config(shipped.data_file("sim-pair.yaml")).config.controller
    a, b = pair_thermals(cfg)
    assert a == b == cfg.thermal  # the shipped symmetric pair: one eq-13 model
    two_a, two_b = TwoNodeThermal(), TwoNodeThermal(h_ws_per_s=3.0)
    one_b = ThermalModel(h_per_s=0.7)
    c = dataclasses.replace(cfg, thermal_sleeve=two_a)
    assert pair_thermals(c) == (two_a, two_a)  # B shares A's when it has none of its own
    c = dataclasses.replace(c, pair_iismc=dataclasses.replace(cfg.pair_iismc, thermal_b=one_b))
    assert pair_thermals(c) == (two_a, one_b)
    c = dataclasses.replace(c, pair_iismc=dataclasses.replace(c.pair_iismc,
                                                              thermal_sleeve_b=two_b))
    assert pair_thermals(c) == (two_a, two_b)


@pytest.mark.slow
def test_on_a_sleeved_pair_the_two_node_model_tracks_better() -> None:
    """Measured (seed 0, sleeve × 4; `python benchmarks/pair_two_node.py --lags 4`): sine
    0.05 / 0.1 Hz 0.225 / 1.07° with two nodes, 0.344 / 1.71° with the plant's apparent eq 13,
    5.9 / 9.3° with the two-node model's slow-pole summary (what commissioning wrote before)."""
    params = ptn.sleeved_pair(4.0)
    refs = [("sine", 0.05), ("sine", 0.1)]
    got = {m: ptn.score(params, m, refs, seed=0) for m in ptn.MODELS}
    print(got)
    for i in range(len(refs)):
        assert math.isfinite(got["two-node"][i])
        assert got["two-node"][i] < 0.8 * got["eq 13, apparent"][i]
        assert got["two-node"][i] < 0.3 * got["eq 13, slow pole"][i]


def test_a_pair_config_with_two_nodes_loads_and_builds(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import yaml

    from smactl.controller.config.configfile import ConfigError
    from smactl.controller.config.controller_config import build_controller

    src = shipped.data_file("sim-pair.yaml")
    doc = yaml.safe_load(src.read_text())
    ctl = doc["controller"]
    ctl["hrnn_model"] = str(src.parent / ctl["hrnn_model"])
    ctl["pair_iismc"]["hrnn_model_b"] = str(src.parent / ctl["pair_iismc"]["hrnn_model_b"])
    ctl["thermal_sleeve"] = dataclasses.asdict(TwoNodeThermal())
    ctl["pair_iismc"]["thermal_sleeve_b"] = dataclasses.asdict(TwoNodeThermal(mu=10.0))
    path = tmp_path / "pair-two-node.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    loaded = load_daemon_config(path, check_files=False)
    pair = build_controller(loaded.config.controller, loaded.path.parent)
    assert pair.thermals == (TwoNodeThermal(), TwoNodeThermal(mu=10.0))
    ctl["pair_iismc"]["thermal_sleeve_b"]["mu"] = -1.0
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ConfigError, match=r"controller\.pair_iismc\.thermal_sleeve_b\.mu"):
        load_daemon_config(path, check_files=False)


def test_commissioning_writes_a_two_node_tendon_as_two_nodes() -> None:
    from smactl.controller.workflows.commission_pair import tendon_thermal_sections

    two = TwoNodeThermal(h_ws_per_s=2.0)
    one = ThermalModel(h_per_s=0.6)
    res = {"outputs": {"thermal": dataclasses.asdict(one),
                       "thermal_sleeve": dataclasses.asdict(two)}}
    thermal, sleeve = tendon_thermal_sections(res)
    assert sleeve == dataclasses.asdict(two)
    assert thermal == dataclasses.asdict(two.first_order())  # for the places needing one h
    res = {"outputs": {"thermal": dataclasses.asdict(one), "thermal_sleeve": None}}
    assert tendon_thermal_sections(res) == (dataclasses.asdict(one), None)
