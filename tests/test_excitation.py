"""controller.ident.excitation: the Figure-6-style HRNN training and testing inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from smactl.controller.ident.excitation import (
    SAMPLE_PERIOD_S,
    TESTING,
    TRAINING,
    V_MAX,
    Excitation,
    testing_volts,
    training_volts,
)
from smactl.sim.plant.hem import load_plant_params
from smactl.sim.plant.hrnn_data import excitation_data

# 20 ms plant steps: within ~0.3° of the 1 ms solution, plenty for coverage checks, and fast.
P20 = dataclasses.replace(load_plant_params(), dt_s=0.02)


@pytest.fixture(scope="module")
def runs() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    return {w: excitation_data(P20, w) for w in ("train", "test")}


def reversals(breakpoint_volts: tuple[float, ...]) -> np.ndarray:
    """Voltages at which a piecewise-linear excitation turns round (holds skipped)."""
    v = np.asarray(breakpoint_volts)
    levels = v[np.r_[True, np.diff(v) != 0]]
    slope = np.diff(levels)
    return levels[1:-1][slope[:-1] * slope[1:] < 0]


def test_sample_counts_match_the_paper() -> None:
    assert SAMPLE_PERIOD_S == 0.1
    assert len(training_volts()) == 2660 and len(testing_volts()) == 2900
    assert len(training_volts(0.02)) == 5 * 2660
    np.testing.assert_allclose(training_volts(0.02)[::5], training_volts(), atol=1e-12)


def test_voltage_limits_and_shape() -> None:
    for exc in (TRAINING, TESTING):
        v = exc.sample(0.02)
        assert v.min() == 0.0 and v.max() <= V_MAX
        assert v[0] == 0.0 and exc.volts[-1] == 0.0  # start and end cold
        rate = np.abs(np.diff(v)) / 0.02
        assert rate.max() <= 0.8 + 1e-9  # V/s
        assert rate[v[1:] > 2.6].max() <= 0.1 + 1e-9  # slow where the tendon transforms
    assert not np.array_equal(TRAINING.volts, TESTING.volts)


def test_turning_points_make_minor_loops() -> None:
    for exc in (TRAINING, TESTING):
        turns = reversals(exc.volts)
        inside = turns[(turns > 2.6) & (turns < 3.8)]  # inside the transformation band
        assert len(inside) >= 8, (exc.name, turns)
    # different excitations: different turning points
    assert set(reversals(TRAINING.volts)) != set(reversals(TESTING.volts))


def test_responses_cover_the_loop(runs) -> None:
    for name, (volts, temp, angle) in runs.items():
        assert len(volts) == len(temp) == len(angle)
        assert angle.min() < 0.05 and angle.max() > 40.0, name  # 0° … > 40°
        assert temp.min() < 25.0 and temp.max() > 70.0, name  # the whole transformation
        assert angle[-1] < 0.05  # ends straight
        # both heating and cooling through the control band (5°–25°)
        d = np.diff(angle)
        band = (angle[1:] > 5) & (angle[1:] < 25)
        assert np.sum(band & (d > 0.01)) > 50 and np.sum(band & (d < -0.01)) > 50, name


def test_hysteresis_in_the_data(runs) -> None:
    # the same temperature maps to different angles on different branches
    _, temp, angle = runs["train"]
    near = np.abs(temp - 58.0) < 0.3
    assert np.ptp(angle[near]) > 20.0


def test_bad_excitations_rejected() -> None:
    with pytest.raises(ValueError, match="increase"):
        Excitation("x", (0.0, 1.0, 1.0), (0.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="within"):
        Excitation("x", (0.0, 1.0), (0.0, V_MAX + 0.1))
    with pytest.raises(ValueError, match="which"):
        excitation_data(P20, "validation")
