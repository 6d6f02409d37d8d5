"""Identification of the two-node thermal model and its model-selection verdict: on synthetic
runs (a known model and heating branch, with tracker-like noise) and, slow, on the simulated
plant (nominal, sleeve × 2 and × 4, a 0.25 mm wire without a sleeve)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from smactl.controller.core.thermal import ThermalModel, TwoNodeThermal, two_node_temperatures
from smactl.controller.ident import two_node as tn

DT_S = 0.02
SLEEVE_X2 = TwoNodeThermal(2.7266, 24.64, 0.2298, 7.136)


def _branch_deg(temp_c: np.ndarray) -> np.ndarray:
    """A heating branch: 0° below 35 °C, 60° above 75 °C, smooth between."""
    x = np.clip((temp_c - 35.0) / 40.0, 0.0, 1.0)
    return 60.0 * x * x * (3.0 - 2.0 * x)


def _runs(model: ThermalModel | TwoNodeThermal, noise_deg: float = 0.05,
          seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Commissioning's runs: 3.3 V and 3.6 V steps (20 s on, 20 s off) and a 24.5 mV/s ramp,
    from cold; the angle is the heating branch of the tendon temperature, plus noise."""
    rng = np.random.default_rng(seed)
    out = []
    t_step = np.arange(0.0, 40.0, DT_S)
    t_ramp = np.arange(0.0, 170.0, DT_S)
    for t, v in ((t_step, np.where(t_step < 20.0, 3.3, 0.0)),
                 (t_step, np.where(t_step < 20.0, 3.6, 0.0)),
                 (t_ramp, np.minimum(0.0245 * t_ramp, 3.6))):
        if isinstance(model, TwoNodeThermal):
            temp, _ = two_node_temperatures(model, t, v)
        else:
            temp = np.empty(t.size)
            temp[0] = model.t_inf_c
            for k in range(1, t.size):
                temp[k] = model.step_exact(temp[k - 1], v[k - 1], DT_S)
        out.append((t, v, _branch_deg(temp) + noise_deg * rng.standard_normal(t.size)))
    return out


def test_select_model_rule() -> None:
    # n = 48 residuals: ΔBIC = 48 ln(SSE1/SSE2) − 2 ln 48 = 48 ln 9 − 7.74 = 97.7
    choice, dbic = tn.select_model(9.0, 1.0, 48)
    assert choice == "two-node" and dbic == pytest.approx(48 * math.log(9) - 2 * math.log(48))
    # a large ΔBIC alone is not enough: the one-node residual must exceed 2 × the noise floor
    assert tn.select_model(3.9, 1.0, 1000)[0] == "one-node"  # rms ratio 1.97
    assert tn.select_model(4.1, 1.0, 1000)[0] == "two-node"
    # a small improvement on few residuals: ΔBIC below 10
    assert tn.select_model(1.3, 1.0, 30)[0] == "one-node"
    with pytest.raises(ValueError):
        tn.select_model(1.0, 1.0, 3)


def test_one_node_data_choose_one_node() -> None:
    th = ThermalModel(0.637, 2.47, 20.0)
    r = tn.identify_two_node(_runs(th))
    assert r.choice == "one-node", r.verdict
    assert r.lag_s is None and r.model == r.one_node
    assert r.one_node.h_per_s == pytest.approx(0.637, rel=0.03)
    assert "one-node" in r.verdict.text and "do not support" in r.verdict.text


def test_sleeve_data_choose_two_node_and_recover_the_lag() -> None:
    r = tn.identify_two_node(_runs(SLEEVE_X2))
    assert r.choice == "two-node", r.verdict
    assert r.rms_one > 10 * r.rms_two and r.delta_bic > 100
    assert r.lag_s == pytest.approx(SLEEVE_X2.lag_s, rel=0.10)
    assert r.two_node.poles_per_s()[1] == pytest.approx(SLEEVE_X2.poles_per_s()[1], rel=0.15)
    assert r.two_node.steady_gain_k_per_v2 == pytest.approx(tn.PAPER_RISE_K_PER_V2, rel=1e-9)
    assert "two-node" in r.verdict.text and "lag" in r.verdict.text


def test_noise_alone_does_not_make_two_nodes() -> None:
    """Heavy tracker noise (0.3°) on one-node data: still one node."""
    r = tn.identify_two_node(_runs(ThermalModel(0.637, 2.47, 20.0), noise_deg=0.3, seed=4))
    assert r.choice == "one-node", r.verdict


def test_bad_input() -> None:
    runs = _runs(ThermalModel())
    with pytest.raises(ValueError, match="two runs"):
        tn.identify_two_node(runs[:1])
    with pytest.raises(ValueError, match="steady_gain"):
        tn.identify_two_node(runs, steady_gain_k_per_v2=-1.0)
    flat = [(t, v, np.zeros_like(a)) for t, v, a in runs]
    with pytest.raises(ValueError, match="common range"):
        tn.identify_two_node(flat)


# ---------------------------------------------------------------- the simulated plant (slow)
def _plant_runs(params: object) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Commissioning's identify stage on the simulated plant (steps 3.3/3.6 V, the ramp)."""
    import pathlib
    import tempfile

    from smactl.controller.workflows import commission as cc
    from smactl.controller.workflows.simrun import SIM_CONFIG
    from smactl.sim.plant.variants import write_plant

    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp)
        write_plant(params, out / "plant.yaml")
        ctx = cc.Context(out=out / "c", config=SIM_CONFIG, sim=True,
                         plant_spec=str(out / "plant.yaml"), show_progress=False)
        ctx.plant_factory, ctx.plant_params = cc.load_plant(str(out / "plant.yaml"))
        res, _ = cc.stage_identify(ctx)
        return [cc._arrays(res["logs"][k]) for k in ("step_a", "step_b", "ramp")]


def _variant(name: str) -> object:
    from smactl.sim.plant.params import load_plant_params
    from smactl.sim.plant.variants import variant_params

    if name == "nominal":
        return load_plant_params()
    if name == "wire-0.25mm-bare":
        return dataclasses.replace(load_plant_params(), wire="0.25mm")
    return variant_params(name)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "two"), [("nominal", False), ("sleeve-x2", True),
                                           ("sleeve-x4", True), ("wire-0.25mm-bare", False)])
def test_on_the_simulated_plant(name: str, two: bool) -> None:
    """Measured (this commit): nominal one-node (ΔBIC −1.5); sleeve × 2 two-node, lag 4.58 s
    against the plant's 4.55 s; sleeve × 4 two-node, 7.30 s against 7.31 s; the bare 0.25 mm
    wire one-node. Tolerance on the lag: 10 %."""
    params = _variant(name)
    r = tn.identify_two_node(_plant_runs(params))
    assert (r.choice == "two-node") == two, r.verdict
    if two:
        p_slow = float(params.thermal.poles_per_s()[0])  # type: ignore[attr-defined]
        assert r.lag_s == pytest.approx(1.0 / p_slow, rel=0.10)
