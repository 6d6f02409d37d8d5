"""Constant-curvature bending angle: exact arcs, properties, noise and degenerate inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.controller.core.geometry import (
    BeamConvention,
    arc_chord_length_m,
    axis_angle_matrix,
    beam_tip_pose,
    bending_angle,
    matrix_to_quat_wxyz,
    pose_matrix,
    quat_wxyz_to_matrix,
)

SIGNED = BeamConvention(normal_axis=(0.0, 0.0, 1.0))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    R = quat_wxyz_to_matrix(q / np.linalg.norm(q))
    assert R is not None
    return R


def analytic_arc_tip(theta_rad: float, L: float, R_b: np.ndarray, p_b: np.ndarray):
    """Independent closed form: a circle of radius L/θ in the base's x-y plane, bending to +y."""
    if abs(theta_rad) < 1e-12:
        local = np.array([L, 0.0, 0.0])
    else:
        r = L / theta_rad
        local = np.array([r * math.sin(theta_rad), r * (1 - math.cos(theta_rad)), 0.0])
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    R_local = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return p_b + R_b @ local, R_b @ R_local


@pytest.mark.parametrize("angle_deg", [-170, -90, -45, -10, -1, 0, 0.5, 5, 30, 60, 90, 135, 179])
@pytest.mark.parametrize("L", [0.01, 0.088, 0.5])
def test_exact_arcs_both_methods(angle_deg: float, L: float) -> None:
    rng = np.random.default_rng(int(angle_deg * 10 + L * 1000) % 2**32)
    for _ in range(5):
        R_b = random_rotation(rng)
        p_b = rng.normal(size=3)
        p_t, R_t = analytic_arc_tip(math.radians(angle_deg), L, R_b, p_b)
        conv = BeamConvention(normal_axis=(0, 0, 1), length_m=L)
        res = bending_angle(p_b, R_b, p_t, R_t, conv)
        assert res.valid and res.method == "tangents"
        assert res.angle_deg == pytest.approx(angle_deg, abs=1e-7)
        assert res.chord_angle_deg == pytest.approx(angle_deg, abs=1e-6)
        assert res.disagreement_deg < 1e-6
        assert res.out_of_plane_deg < 1e-6
        assert abs(res.chord_error_m) < 1e-9
        # unsigned mode gives |θ|, chord only gives the same
        un = bending_angle(p_b, R_b, p_t, None)
        assert un.valid and un.method == "chord"
        assert un.angle_deg == pytest.approx(abs(angle_deg), abs=1e-6)


def test_beam_tip_pose_matches_analytic_arc() -> None:
    rng = np.random.default_rng(1)
    for angle_deg in np.linspace(-150, 150, 31):
        R_b = random_rotation(rng)
        p_b = rng.normal(size=3)
        T = beam_tip_pose(float(angle_deg), 0.088, pose_matrix(p_b, R_b))
        p_t, R_t = analytic_arc_tip(math.radians(angle_deg), 0.088, R_b, p_b)
        np.testing.assert_allclose(T[:3, 3], p_t, atol=1e-12)
        np.testing.assert_allclose(T[:3, :3], R_t, atol=1e-12)


def test_other_axis_conventions() -> None:
    # sensor with the beam along its local +z and bending about local +x
    conv = BeamConvention(tangent_axis=(0, 0, 1), tip_tangent_axis=(0, 0, 1), normal_axis=(1, 0, 0))
    q = np.array([0.9, 0.1, -0.3, 0.2])
    T_b = pose_matrix([0.1, 0.2, 0.3], q / np.linalg.norm(q))
    T_t = beam_tip_pose(-37.0, 0.088, T_b, tangent_axis=(0, 0, 1), normal_axis=(1, 0, 0))
    res = bending_angle(T_b[:3, 3], T_b, T_t[:3, 3], T_t, conv)
    assert res.angle_deg == pytest.approx(-37.0, abs=1e-9)
    assert res.chord_angle_deg == pytest.approx(-37.0, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(
    angle_deg=st.floats(-175, 175),
    L=st.floats(1e-3, 2.0),
    q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda v: np.linalg.norm(v) > 0.1
    ),
    p=st.lists(st.floats(-10, 10), min_size=3, max_size=3),
)
def test_property_round_trip(angle_deg: float, L: float, q: list[float], p: list[float]) -> None:
    qa = np.asarray(q) / np.linalg.norm(q)
    T_b = pose_matrix(p, qa)
    T_t = beam_tip_pose(angle_deg, L, T_b)
    res = bending_angle(T_b[:3, 3], qa, T_t[:3, 3], matrix_to_quat_wxyz(T_t), SIGNED)
    assert res.valid
    assert res.angle_deg == pytest.approx(angle_deg, abs=1e-6)
    # chord method loses precision as the chord shrinks relative to |p|; 1e-4 deg is plenty
    assert res.chord_angle_deg == pytest.approx(angle_deg, abs=1e-4)
    # |chord| = L sinc(θ/2)
    chord = np.linalg.norm(T_t[:3, 3] - T_b[:3, 3])
    assert chord == pytest.approx(arc_chord_length_m(math.radians(angle_deg), L), rel=1e-6)


@settings(max_examples=100, deadline=None)
@given(
    q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1)
)
def test_quaternion_matrix_round_trip(q: list[float]) -> None:
    qa = np.asarray(q) / np.linalg.norm(q)
    R = quat_wxyz_to_matrix(qa)
    assert R is not None
    q2 = matrix_to_quat_wxyz(R)
    assert min(np.linalg.norm(q2 - qa), np.linalg.norm(q2 + qa)) < 1e-9


def test_rigid_motion_invariance() -> None:
    """Moving the whole bench (tracker frame change) does not change the angle."""
    rng = np.random.default_rng(7)
    T_b = pose_matrix(rng.normal(size=3), random_rotation(rng))
    T_t = beam_tip_pose(42.0, 0.088, T_b)
    G = pose_matrix(rng.normal(size=3), random_rotation(rng))
    a = bending_angle(T_b[:3, 3], T_b, T_t[:3, 3], T_t, SIGNED)
    b = bending_angle((G @ T_b)[:3, 3], G @ T_b, (G @ T_t)[:3, 3], G @ T_t, SIGNED)
    assert a.angle_deg == pytest.approx(b.angle_deg, abs=1e-9) == pytest.approx(42.0)


def test_out_of_plane_chord_is_reported_and_ignored_in_signed_mode() -> None:
    T_b = np.eye(4)
    T_t = beam_tip_pose(30.0, 0.088, T_b)
    tip = T_t[:3, 3] + np.array([0, 0, 0.005])  # 5 mm off the bending plane
    res = bending_angle(T_b[:3, 3], T_b, tip, None, SIGNED)
    assert res.angle_deg == pytest.approx(30.0, abs=1e-9)  # in-plane projection
    expected = math.degrees(math.asin(0.005 / np.linalg.norm(tip)))
    assert res.out_of_plane_deg == pytest.approx(expected)


def test_noise_1p4mm_on_88mm_beam() -> None:
    """trakSTAR static accuracy 1.4 mm RMS on both sensors, 88 mm beam (paper Table 1).

    Small-angle prediction for the chord method: the chord's perpendicular in-plane error has
    σ√2 (two sensors), its direction error σ√2/|c|, and θ = 2·direction:
    σ_θ ≈ 2√2 σ / |c| rad. The tangent method does not see position noise at all.
    """
    rng = np.random.default_rng(2024)
    sigma = 1.4e-3
    L = 0.088
    n = 4000
    for angle_deg in (0.0, 30.0, 60.0):
        T_b = pose_matrix([0.1, 0.0, 0.2], random_rotation(rng))
        T_t = beam_tip_pose(angle_deg, L, T_b)
        errs = []
        tan_errs = []
        for _ in range(n):
            pb = T_b[:3, 3] + rng.normal(scale=sigma, size=3)
            pt = T_t[:3, 3] + rng.normal(scale=sigma, size=3)
            res = bending_angle(pb, T_b, pt, T_t, SIGNED)
            errs.append(res.chord_angle_deg - angle_deg)
            tan_errs.append(res.angle_deg - angle_deg)
        std = float(np.std(errs))
        c = arc_chord_length_m(math.radians(angle_deg), L)
        predicted = math.degrees(2 * math.sqrt(2) * sigma / c)
        print(f"θ={angle_deg:5.1f}°: chord-method angle noise {std:.2f}° RMS "
              f"(predicted {predicted:.2f}°), mean {np.mean(errs):+.3f}°")
        assert std == pytest.approx(predicted, rel=0.1)
        assert abs(float(np.mean(errs))) < 0.15
        assert max(abs(e) for e in tan_errs) < 1e-9


@pytest.mark.parametrize(
    ("base_pos", "base_rot", "tip_pos", "tip_rot", "needle"),
    [
        ([0, 0, 0], np.eye(3), [0, 0, 0], None, "coincide"),
        ([0, 0, 0], np.eye(3), [1e-6, 0, 0], None, "coincide"),
        ([0, 0, 0], np.eye(3), [math.nan, 0, 0], None, "non-finite"),
        ([math.nan, 0, 0], np.eye(3), [0.08, 0, 0], None, "non-finite"),
        ([0, 0, 0], None, [0.08, 0, 0], None, "base tangent"),
        ([0, 0, 0], [0, 0, 0, 0], [0.08, 0, 0], None, "not a rotation"),
        ([0, 0, 0], [2.0, 0, 0, 0], [0.08, 0, 0], None, "not a rotation"),
        ([0, 0, 0], [math.nan, 0, 0, 1], [0.08, 0, 0], None, "not a rotation"),
        ([0, 0, 0], 2 * np.eye(3), [0.08, 0, 0], None, "not a rotation"),
        ([0, 0, 0], np.diag([1.0, 1.0, -1.0]), [0.08, 0, 0], None, "not a rotation"),
        ([0, 0, 0], np.eye(3), None, [0, 0, 0, 0], "tip orientation"),
        ([0, 0, 0], np.eye(3), None, None, "no tip pose"),
    ],
)
def test_degenerate_inputs_are_invalid_not_exceptions(base_pos, base_rot, tip_pos, tip_rot, needle):
    res = bending_angle(base_pos, base_rot, tip_pos, tip_rot, SIGNED)
    assert not res.valid
    assert math.isnan(res.angle_deg)
    assert needle in res.detail


def test_slightly_non_unit_quaternion_is_renormalised() -> None:
    q = np.array([math.cos(0.2), 0, 0, math.sin(0.2)]) * 1.05
    T_t = beam_tip_pose(20.0, 0.088, np.eye(4))
    res = bending_angle([0, 0, 0], [1.05, 0, 0, 0], T_t[:3, 3], q, SIGNED)
    assert res.valid
    assert res.angle_deg == pytest.approx(math.degrees(0.4), abs=1e-9)


def test_tangent_fallback_when_tip_position_bad() -> None:
    T_t = beam_tip_pose(25.0, 0.088, np.eye(4))
    res = bending_angle([0, 0, 0], np.eye(3), [0, 0, 0], T_t, SIGNED)
    assert res.valid and res.method == "tangents" and "coincide" in res.detail
    assert res.angle_deg == pytest.approx(25.0)


def test_bad_configuration_raises() -> None:
    with pytest.raises(ValueError, match="normal_axis"):
        BeamConvention(normal_axis=(1.0, 0.0, 0.0))  # parallel to the default tangent
    with pytest.raises(ValueError, match="tangent_axis"):
        BeamConvention(tangent_axis=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="length_m"):
        BeamConvention(length_m=0.0)
    with pytest.raises(ValueError):
        beam_tip_pose(10.0, 0.0, np.eye(4))
    with pytest.raises(ValueError):
        beam_tip_pose(math.nan, 0.088, np.eye(4))


def test_axis_angle_matrix_is_rotation() -> None:
    R = axis_angle_matrix([1, 2, 3], 0.7)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_bending_angle_cost_benchmark() -> None:
    """Benchmark (printed, not asserted): one bending_angle call, both methods."""
    import time

    T_t = beam_tip_pose(30.0, 0.088, np.eye(4))
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        res = bending_angle(np.zeros(3), np.eye(3), T_t[:3, 3], T_t, SIGNED)
    print(f"bending_angle: {(time.perf_counter() - t0) / n * 1e6:.1f} µs per call")
    assert res.valid
