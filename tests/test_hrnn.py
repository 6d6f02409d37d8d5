"""HRNN (paper eq 16-18): hand-worked values, properties, grid, file format."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.controller.core import hrnn
from smactl.controller.core.hrnn import HrnnModelError
from tests.fixtures_control import NORM_20_80, activations_reference, loop_temps_norm, make_model

# σ(x) = 1 / (1 + e^-x), worked by hand: σ(0) = 0.5, σ(−1) = 0.2689414213699951,
# σ(1) = 0.7310585786300049, σ(2) = 0.8807970779778823, σ(4) = 0.9820137900379085.
SIG_M1, SIG_1 = 0.2689414213699951, 0.7310585786300049
SIG_2, SIG_4 = 0.8807970779778823, 0.9820137900379085


def two_neurons() -> hrnn.HrnnModel:
    # neuron 1: T_F 0.5, T_R 0.3; neuron 2: T_F 0.8, T_R 0.6; χ = 10; w² = (0.25, 0.75)
    return make_model([0.5, 0.8], [0.3, 0.6], [0.25, 0.75], chi=10.0)


# ---------------------------------------------------------------- eq 16 / 17, hand-worked
def test_eq16_step_from_mixed_states() -> None:
    m = two_neurons()
    f = hrnn.activation_step(m, np.array([0.0, 1.0]), 0.5)
    # neuron 1 (f_prev 0): 1·σ((0.5 − 0.5)·10) + 0 = σ(0) = 0.5
    # neuron 2 (f_prev 1): 0 + 1·σ((0.5 − 0.6)·10) = σ(−1) = 0.26894142
    np.testing.assert_allclose(f, [0.5, SIG_M1], rtol=0, atol=1e-15)
    # eq 17: θ̂ = 0.25·0.5 + 0.75·0.26894142 = 0.125 + 0.20170607 = 0.32670607
    assert hrnn.output(m, f) == pytest.approx(0.125 + 0.75 * SIG_M1, abs=1e-15)


def test_eq16_step_from_fractional_states() -> None:
    m = two_neurons()
    f = hrnn.activation_step(m, np.array([0.4, 0.2]), 0.7)
    # neuron 1: (1 − 0.4) σ((0.7 − 0.5)·10) + 0.4 σ((0.7 − 0.3)·10) = 0.6 σ(2) + 0.4 σ(4)
    #         = 0.52847825 + 0.39280552 = 0.92128376
    # neuron 2: (1 − 0.2) σ((0.7 − 0.8)·10) + 0.2 σ((0.7 − 0.6)·10) = 0.8 σ(−1) + 0.2 σ(1)
    #         = 0.21515314 + 0.14621172 = 0.36136485
    expected = [0.6 * SIG_2 + 0.4 * SIG_4, 0.8 * SIG_M1 + 0.2 * SIG_1]
    np.testing.assert_allclose(f, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(f, [0.9212837628018928, 0.36136485282199706], atol=1e-12)


def test_step_in_physical_units() -> None:
    m = two_neurons()
    # 50 °C on 20…80 °C is T̂ = 0.5; θ̂ = 0.32670607 of 0…70° is 22.8694246°
    f, angle = hrnn.step(m, np.array([0.0, 1.0]), 50.0)
    np.testing.assert_allclose(f, [0.5, SIG_M1], atol=1e-15)
    assert angle == pytest.approx(70.0 * (0.125 + 0.75 * SIG_M1), abs=1e-12)
    assert angle == pytest.approx(22.869424621924743, abs=1e-9)


def test_activations_match_neuron_by_neuron_reference() -> None:
    m = make_model([0.2, 0.5, 0.5, 0.9], [0.1, 0.5, 0.2, 0.4], [0.1, 0.2, 0.3, 0.4], chi=25.0)
    temps = loop_temps_norm([0.0, 0.8, 0.3, 0.6, 0.0], step=0.05)
    np.testing.assert_allclose(
        hrnn.activations(m, temps), activations_reference(m, temps), rtol=0, atol=1e-13
    )


def test_normalisation_maps() -> None:
    n = hrnn.Normalisation(20.0, 80.0, -10.0, 60.0)
    assert n.temp_to_norm(35.0) == pytest.approx(0.25)  # (35 − 20) / 60
    assert n.norm_to_temp(0.25) == pytest.approx(35.0)
    assert n.angle_to_norm(7.5) == pytest.approx(0.25)  # (7.5 + 10) / 70
    assert n.norm_to_angle(0.25) == pytest.approx(7.5)
    with pytest.raises(HrnnModelError, match="temp_max_c"):
        hrnn.Normalisation(80.0, 20.0, 0.0, 70.0)
    with pytest.raises(HrnnModelError, match="angle_max_deg"):
        hrnn.Normalisation(20.0, 80.0, 70.0, 70.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_normalisation_rejects_non_finite_angles(bad: float) -> None:
    with pytest.raises(HrnnModelError):
        hrnn.Normalisation(20.0, 80.0, 0.0, bad)


# ---------------------------------------------------------------- grid (section 3.2)
def test_default_grid_count_and_rule() -> None:
    # Rule: T_F = k/150, k = 0…150; T_R = T_F − 0.05 j, j = 0…20, kept if T_R > 0.
    # Count: Σ_j #{k ≤ 150 : k > 7.5 j} = 21·150 − Σ_j floor(7.5 j) = 3150 − 1570 = 1580.
    tf, tr = hrnn.neuron_grid()
    assert tf.size == tr.size == 1580
    assert np.all(tr > 0) and np.all(tr <= tf + 1e-12)
    assert np.unique(np.round(tf, 12)).size == 150  # T_F = 0 has no positive T_R
    steps = np.round((tf - tr) / 0.05, 9)
    # j = 20 (T_R = T_F − 1.0) survives only for T_F = 1, where T_R = 0 is dropped: max j is 19
    assert np.all(steps == np.round(steps)) and steps.max() == 19
    assert hrnn.initial_model(NORM_20_80).n_neurons == 1580


def test_small_grid_count() -> None:
    # T_F = 0.05 k (k = 0…20), T_R = T_F − 0.2 j (j = 0…4) > 0: k = 1…4 keep 1, 5…8 keep 2,
    # 9…12 keep 3, 13…16 keep 4, 17…20 keep 5 → 4 + 8 + 12 + 16 + 20 = 60.
    tf, tr = hrnn.neuron_grid(21, 5, 0.2)
    assert tf.size == 60
    assert np.all(tr > 0)


def test_initial_model_satisfies_eq18() -> None:
    m = hrnn.initial_model(NORM_20_80)
    assert m.constraint_sum == pytest.approx(1.0, abs=1e-12)


# ---------------------------------------------------------------- properties
small_grid = hrnn.neuron_grid(21, 5, 0.2)
unit = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    temps=st.lists(st.floats(-0.3, 1.3, allow_nan=False), min_size=1, max_size=30),
)
def test_output_in_unit_interval_when_weights_sum_to_one(seed: int, temps: list[float]) -> None:
    rng = np.random.default_rng(seed)
    c = rng.uniform(0, 1, small_grid[0].size) * (rng.uniform(size=small_grid[0].size) < 0.5)
    c[0] += 1e-3
    m = make_model(*small_grid, c / c.sum(), chi=float(rng.uniform(5, 500)))
    f = rng.uniform(0, 1, m.n_neurons)
    for t in temps:
        f = hrnn.activation_step(m, f, t)
        assert np.all((f >= 0) & (f <= 1))
        assert -1e-12 <= hrnn.output(m, f) <= 1 + 1e-12


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), t1=unit, t2=unit)
def test_output_monotone_in_temperature_for_fixed_states(seed: int, t1: float, t2: float) -> None:
    rng = np.random.default_rng(seed)
    m = make_model(*small_grid, rng.dirichlet(np.ones(small_grid[0].size)), chi=80.0)
    f_prev = rng.uniform(0, 1, m.n_neurons)
    lo, hi = min(t1, t2), max(t1, t2)
    f_lo, f_hi = hrnn.activation_step(m, f_prev, lo), hrnn.activation_step(m, f_prev, hi)
    assert np.all(f_hi >= f_lo)
    assert hrnn.output(m, f_hi) >= hrnn.output(m, f_lo) - 1e-15


def _outputs(m: hrnn.HrnnModel, temps: np.ndarray) -> np.ndarray:
    return hrnn.activations(m, temps) @ m.weights_sq


def test_heating_and_cooling_branches_differ() -> None:
    m = hrnn.initial_model(NORM_20_80)  # 1580 neurons, uniform w²
    up = np.linspace(0.0, 1.0, 201)
    out = _outputs(m, np.concatenate([up, up[::-1]]))
    heat, cool = out[:201], out[201:][::-1]
    mid = 100  # T̂ = 0.5
    # Cooling keeps neurons with T_R < 0.5 < T_F active: the down branch lies above.
    assert cool[mid] - heat[mid] > 0.1
    assert np.all(cool[20:-20] >= heat[20:-20] - 1e-9)
    # measured: 0.261 heating, 0.733 cooling at T̂ = 0.5; 0.9946 at the top, 0.0012 back at 0
    assert heat[-1] > 0.99 and cool[0] < 0.01 and heat[0] < 1e-3


def test_return_point_memory() -> None:
    m = hrnn.initial_model(NORM_20_80)
    # heat to the reversal point A = 0.6, minor loop down to 0.4 and back to A, then on to 0.8
    first = loop_temps_norm([0.0, 0.6], 0.005)
    loop = loop_temps_norm([0.6, 0.4, 0.6], 0.005)[1:]
    rest = loop_temps_norm([0.6, 0.8], 0.005)[1:]
    out = _outputs(m, np.concatenate([first, loop, rest]))
    at_a_before = out[first.size - 1]
    at_a_after = out[first.size + loop.size - 1]
    major = _outputs(m, loop_temps_norm([0.0, 0.8], 0.005))
    # Measured: θ̂(A) = 0.37032 before and 0.37267 after the loop, Δ = 2.35e-3 (the χ = 300
    # sigmoids creep over the 80 loop samples), against a loop depth of 0.048 and a gap of 0.47
    # between the major branches: the tolerance is 3e-3.
    depth = at_a_before - out[first.size + loop.size // 2]
    assert depth > 0.04
    assert abs(at_a_after - at_a_before) < 3e-3
    # ... and above A the major heating branch is rejoined (wiping out): measured Δ = 0
    assert abs(out[-1] - major[-1]) < 1e-6


# ---------------------------------------------------------------- file format
def test_save_load_round_trip(tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(3)
    tf, tr = hrnn.neuron_grid()
    c = rng.dirichlet(np.ones(tf.size))
    m = hrnn.HrnnModel(tf, tr, c, hrnn.Normalisation(19.5, 77.25, 0.0, 70.1), 123.4)
    m = m.with_weights(c, note="test", fit={"train_cost": 1.5e-4})
    path = tmp_path / "sub" / "model.json"
    hrnn.save(m, path)
    back = hrnn.load(path)
    for name in ("t_forward", "t_reverse", "weights_sq"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))
    assert back.norm == m.norm and back.chi == m.chi and back.training == m.training
    assert json.loads(path.read_text())["format"] == "smactl-hrnn"


def _write_model(tmp_path: pathlib.Path, **changes: object) -> pathlib.Path:
    d = hrnn.to_dict(make_model([0.5, 0.8], [0.3, 0.6], [0.25, 0.75]))
    for k, v in changes.items():
        if v is None:
            del d[k]
        else:
            d[k] = v
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"chi": None}, "missing key 'chi'"),
        ({"weights_sq": None}, "missing key 'weights_sq'"),
        ({"normalisation": {"temp_min_c": 20.0}}, "missing key 'normalisation.temp_max_c'"),
        ({"version": 2}, "unsupported model version 2"),
        ({"format": "other"}, "not an smactl HRNN model file"),
        ({"weights_sq": [0.5]}, "one length"),
        ({"n_neurons": 3}, "n_neurons: says 3 but the arrays hold 2"),
        ({"weights_sq": [1.25, -0.25]}, "non-negative"),
        ({"weights_sq": [float("nan"), 1.0]}, "weights_sq has non-finite values"),
        ({"t_forward": [0.5, float("inf")]}, "t_forward has non-finite values"),
        ({"t_reverse": [0.6, 0.6]}, "t_reverse <= t_forward"),
        ({"chi": -1.0}, "chi must be a positive"),
        ({"weights_sq": "abc"}, "bad.json"),
    ],
)
def test_bad_model_file_rejected(
    tmp_path: pathlib.Path, changes: dict[str, object], message: str
) -> None:
    p = _write_model(tmp_path, **changes)
    with pytest.raises(HrnnModelError) as exc:
        hrnn.load(p)
    assert str(p) in str(exc.value)
    assert message in str(exc.value)


def test_not_json_rejected(tmp_path: pathlib.Path) -> None:
    p = tmp_path / "model.json"
    p.write_text("{not json")
    with pytest.raises(HrnnModelError, match="not valid JSON") as exc:
        hrnn.load(p)
    assert str(p) in str(exc.value)


def test_missing_file_rejected(tmp_path: pathlib.Path) -> None:
    p = tmp_path / "nope.json"
    with pytest.raises(HrnnModelError, match="not found") as exc:
        hrnn.load(p)
    assert str(p) in str(exc.value)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"chi": "300"}, "chi: expected a number, got str '300'"),
        ({"chi": True}, "chi: expected a number, got bool True"),
        ({"chi": 1e9}, "chi: must be <= 1e+06"),
        ({"weights_sq": [0.0, 0.0]}, "weights_sq: all weights are zero"),
        ({"weights_sq": [0.1, 0.1]}, "weights_sq: sum of w² is 0.2; eq (18) asks 1"),
        ({"weights_sq": [0.25, "0.75"]}, "weights_sq[1]: expected a number, got str '0.75'"),
        ({"weights_sq": [[0.25], [0.75]]}, "weights_sq[0]: expected a number, got list"),
        ({"t_forward": {"a": 1}}, "t_forward: expected a list of numbers, got dict"),
        ({"normalisation": [1, 2]}, "normalisation: expected an object, got list"),
        ({"normalisation": {"temp_min_c": "20", "temp_max_c": 80, "angle_min_deg": 0,
                            "angle_max_deg": 70}},
         "normalisation.temp_min_c: expected a number, got str '20'"),
        ({"version": True}, "version: unsupported model version True"),
        ({"n_neurons": "2"}, "n_neurons: says '2' but the arrays hold 2"),
        ({"training": "notes"}, "training: expected an object, got str"),
        ({"chi": 10**400}, "chi: number too large"),
    ],
)
def test_bad_model_values_name_file_and_field(
    tmp_path: pathlib.Path, changes: dict[str, object], message: str
) -> None:
    p = _write_model(tmp_path, **changes)
    with pytest.raises(HrnnModelError) as exc:
        hrnn.load(p)
    assert str(exc.value).startswith(f"{p}: "), exc.value
    assert message in str(exc.value)


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (b'{"format": "smactl-hrnn", "note": "r\xe9glage"}',
         "not UTF-8 text (byte 0xe9 at offset 36, line 1)"),
        ('{"format": "smactl-hrnn"}'.encode("utf-16"), "not UTF-8 text (byte 0xff at offset 0"),
        (b'{"chi": 1, "chi": 2}', "chi: duplicate key in one JSON object"),
        (b"[" * 100_000 + b"]" * 100_000, "not valid JSON"),
    ],
)
def test_model_file_bytes_rejected(tmp_path: pathlib.Path, raw: bytes, message: str) -> None:
    p = tmp_path / "m.json"
    p.write_bytes(raw)
    with pytest.raises(HrnnModelError) as exc:
        hrnn.load(p)
    assert str(exc.value).startswith(f"{p}: ") and message in str(exc.value), exc.value


def test_model_file_a_folder_rejected(tmp_path: pathlib.Path) -> None:
    with pytest.raises(HrnnModelError, match="cannot read the HRNN model file"):
        hrnn.load(tmp_path)
