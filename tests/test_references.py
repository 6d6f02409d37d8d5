"""Reference trajectories: sine/ramp/step values, period, CSV loading and its errors."""

from __future__ import annotations

import pathlib

import pytest

from smactl.controller.core import references


def test_sine_values() -> None:
    r = references.sine(0.1)  # 15 + 10 sin(2π·0.1·t), period 10 s
    assert r.period_s == pytest.approx(10.0)
    assert r.angle_deg(0.0) == pytest.approx(15.0)
    assert r.angle_deg(2.5) == pytest.approx(25.0)
    assert r.angle_deg(7.5) == pytest.approx(5.0)
    assert r.angle_deg(10.0 / 12) == pytest.approx(20.0)  # sin(π/6) = 0.5
    assert r.angle_deg(13.7) == pytest.approx(r.angle_deg(3.7))


def test_ramp_values() -> None:
    r = references.ramp(0.05)  # triangle 5°→25°→5°, period 20 s, starting at its bottom
    assert r.period_s == pytest.approx(20.0)
    for t, want in [(0.0, 5.0), (5.0, 15.0), (10.0, 25.0), (15.0, 15.0), (20.0, 5.0), (2.0, 9.0)]:
        assert r.angle_deg(t) == pytest.approx(want), t
    assert r.angle_deg(27.0) == pytest.approx(r.angle_deg(7.0))


def test_custom_band_and_step() -> None:
    assert references.sine(0.25, 10.0, 20.0).angle_deg(1.0) == pytest.approx(20.0)
    step = references.Reference("step", low_deg=5.0, high_deg=25.0, step_time_s=2.0)
    assert step.angle_deg(1.99) == 5.0 and step.angle_deg(2.0) == 25.0
    assert references.Reference("constant", high_deg=12.0).angle_deg(99.0) == 12.0


def test_csv_loading(tmp_path: pathlib.Path) -> None:
    p = tmp_path / "ref.csv"
    p.write_text("time_s,angle_deg\n# comment\n0,5\n2,25\n\n4,15\n")
    r = references.from_csv(p)
    assert r.angle_deg(1.0) == pytest.approx(15.0)  # linear between (0, 5) and (2, 25)
    assert r.angle_deg(3.0) == pytest.approx(20.0)
    assert r.angle_deg(10.0) == pytest.approx(15.0)  # held after the end
    assert r.period_s == pytest.approx(4.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("time_s,angle_deg\n0,5\nx,6\n", ":3: expected 'time_s,angle_deg'"),
        ("0,5\n1\n", ":2: expected 'time_s,angle_deg'"),
        ("0,5\n1,6\n1,7\n", ":3: time_s must increase"),
        ("0,5\n2,6\n1,7\n", ":3: time_s must increase"),
        ("0,5\n1,nan\n", ":2: non-finite value"),
        ("time_s,angle_deg\n0,5\n", "at least two rows"),
    ],
)
def test_csv_errors(tmp_path: pathlib.Path, text: str, message: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ValueError) as exc:
        references.from_csv(p)
    assert str(p) in str(exc.value) and message in str(exc.value)


def test_csv_missing_file(tmp_path: pathlib.Path) -> None:
    p = tmp_path / "none.csv"
    with pytest.raises(ValueError, match="reference file not found") as exc:
        references.from_csv(p)
    assert str(p) in str(exc.value)
