"""Constant-curvature bending angle of the beam from tracker poses (pure functions, numpy).

The paper computes the bending angle "assuming constant-curvature deflection" from trakSTAR
sensors at the base and the tip of the beam (Hannen 2012, section 2.4). A constant-curvature
(planar circular) arc of length L and total bend θ, starting at the base with unit tangent t and
bending towards the in-plane direction d, has its tip at

    p_tip = p_base + (L/θ) · (sin θ · t + (1 − cos θ) · d)        (θ → 0: p_tip = p_base + L·t)

so the chord p_tip − p_base = (2 L/θ) sin(θ/2) · (cos(θ/2) t + sin(θ/2) d) makes exactly half the
bend with the base tangent, and the tip tangent is the base tangent turned by θ.

Conventions (all vectors are in the *sensor's own* frame and come from `BeamConvention`):

- `tangent_axis`: the base sensor's local axis that lies along the beam at the base. Default
  +x: trakSTAR/Aurora sensors are cylinders whose local +x runs along the cable/sensor body, and
  they are mounted with that axis along the beam.
- `tip_tangent_axis`: the same for the tip sensor (default +x, mounted the same way).
- `normal_axis`: the bending-plane normal in the base sensor's frame. Given: the angle is
  *signed*, positive for a right-handed rotation about it (the tip tangent turns from t towards
  d = n × t). `None` (default): the angle is unsigned, in [0°, 180°].

Methods:

(a) `chord`: base orientation + tip position: θ = 2 · angle(base tangent, chord).
(b) `tangents`: base and tip orientations: θ = angle(base tangent, tip tangent). When both are
    available this is the reported angle (it does not depend on the position noise) and
    |θ_a − θ_b| is returned as `disagreement_deg`, a quality figure.
(c) positions only: impossible. Through two points there is a constant-curvature arc for *every*
    curvature (a straight chord, a half circle, ...), so without the base tangent the angle is
    undetermined. The paper's bench clamps the base, so its tangent is fixed in the tracker
    frame: pass that fixed orientation (a calibration) as the base rotation and method (a)
    applies.

Invalid data never raises: a sample that cannot give an angle (NaN, coincident base and tip,
a non-rotation matrix, a zero or far-from-unit quaternion) returns `AngleResult(valid=False,
angle_deg=nan, detail=...)`; the safety supervisor treats it as a tracker dropout. Bad
*configuration* (a zero axis, a normal not perpendicular to the tangent) raises ValueError at
construction, because it is a programming/config error, not a measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: A quaternion whose norm differs from 1 by more than this is treated as corrupt, not rescaled.
QUAT_NORM_TOL = 0.1
#: Tolerance on ‖RᵀR − I‖ (max abs entry) and on det R for a rotation matrix (float32 on the wire).
ROTATION_TOL = 1e-3
#: Chords shorter than this (base and tip coincide) give no direction.
MIN_CHORD_M = 1e-4


def _unit_axis(name: str, v: ArrayLike) -> FloatArray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 3-vector, got {v!r}")
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        raise ValueError(f"{name} must be non-zero, got {v!r}")
    return a / n


@dataclass(frozen=True)
class BeamConvention:
    """How the sensors sit on the beam (see the module docstring)."""

    tangent_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    tip_tangent_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    normal_axis: tuple[float, float, float] | None = None
    #: Active beam length (paper Table 1: 88.0 mm); when given, the chord length is checked
    #: against the arc's and the misfit returned as `chord_error_m`.
    length_m: float | None = None

    def __post_init__(self) -> None:
        t = _unit_axis("tangent_axis", self.tangent_axis)
        object.__setattr__(self, "_t", t)  # unit vectors cached: bending_angle runs at 50 Hz
        object.__setattr__(self, "_t_tip", _unit_axis("tip_tangent_axis", self.tip_tangent_axis))
        object.__setattr__(self, "_n", None)
        if self.normal_axis is not None:
            n = _unit_axis("normal_axis", self.normal_axis)
            object.__setattr__(self, "_n", n)
            if abs(float(t @ n)) > 1e-6:
                raise ValueError(
                    f"normal_axis {self.normal_axis} must be perpendicular to tangent_axis "
                    f"{self.tangent_axis}"
                )
        if self.length_m is not None and not (self.length_m > 0 and math.isfinite(self.length_m)):
            raise ValueError(f"length_m must be a positive number, got {self.length_m!r}")

    @property
    def t(self) -> FloatArray:
        return self._t  # type: ignore[attr-defined, no-any-return]

    @property
    def t_tip(self) -> FloatArray:
        return self._t_tip  # type: ignore[attr-defined, no-any-return]

    @property
    def n(self) -> FloatArray | None:
        return self._n  # type: ignore[attr-defined, no-any-return]


@dataclass(frozen=True)
class AngleResult:
    """One bending-angle estimate. `angle_deg` is NaN whenever `valid` is False."""

    angle_deg: float
    valid: bool
    method: str  # "tangents" | "chord" | "none"
    chord_angle_deg: float = math.nan  # method (a), NaN if not computable
    tangent_angle_deg: float = math.nan  # method (b), NaN if no tip orientation
    disagreement_deg: float = math.nan  # |(a) − (b)| when both exist
    out_of_plane_deg: float = math.nan  # elevation of chord off the bending plane (signed mode)
    chord_error_m: float = math.nan  # |chord| − arc chord for this θ (needs length_m)
    detail: str = ""


def invalid(detail: str) -> AngleResult:
    return AngleResult(angle_deg=math.nan, valid=False, method="none", detail=detail)


# --- rotations -------------------------------------------------------------------------------


def quat_wxyz_to_matrix(q: ArrayLike) -> FloatArray | None:
    """Rotation matrix of quaternion (w, x, y, z); None if non-finite, zero or far from unit.

    Slightly non-unit quaternions (|‖q‖ − 1| ≤ QUAT_NORM_TOL, e.g. float32 round-off) are
    renormalised.
    """
    a = np.asarray(q, dtype=float).reshape(-1)
    if a.shape != (4,) or not np.all(np.isfinite(a)):
        return None
    norm = float(np.linalg.norm(a))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        return None
    w, x, y, z = a / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat_wxyz(R: ArrayLike) -> FloatArray:
    """Unit quaternion (w, x, y, z) with w ≥ 0 of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float)[:3, :3]
    tr = float(np.trace(m))
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 0.0))
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 0.0))
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0 else out


def axis_angle_matrix(axis: ArrayLike, angle_rad: float) -> FloatArray:
    """Rotation by `angle_rad` about unit `axis` (Rodrigues)."""
    k = _unit_axis("axis", axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * (K @ K)


def pose_matrix(position_m: ArrayLike, rotation: ArrayLike | None = None) -> FloatArray:
    """4×4 homogeneous transform from a position and a 3×3 matrix or a (w,x,y,z) quaternion."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(position_m, dtype=float).reshape(3)
    if rotation is not None:
        R = as_rotation(rotation)
        if R is None:
            raise ValueError(f"not a rotation: {rotation!r}")
        T[:3, :3] = R
    return T


def as_rotation(rot: ArrayLike) -> FloatArray | None:
    """A 3×3 rotation from a 3×3/4×4 matrix or a (w,x,y,z) quaternion; None if not a rotation."""
    a = np.asarray(rot, dtype=float)
    if a.shape == (4,):
        return quat_wxyz_to_matrix(a)
    if a.shape == (4, 4):
        a = a[:3, :3]
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        return None
    if float(np.max(np.abs(a.T @ a - np.eye(3)))) > ROTATION_TOL:
        return None
    if abs(float(_cross(a[:, 0], a[:, 1]) @ a[:, 2]) - 1.0) > ROTATION_TOL:  # det R
        return None
    return a


# --- the angle -------------------------------------------------------------------------------


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    """3-vector cross product (np.cross costs ~60 µs of generic axis handling per call)."""
    return np.array([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                     u[0] * v[1] - u[1] * v[0]])


def _angle_between(u: FloatArray, v: FloatArray, n: FloatArray | None) -> float:
    """Angle from u to v in radians: signed about n (in n's plane) or unsigned in [0, π]."""
    c = _cross(u, v)
    if n is None:
        return math.atan2(float(np.linalg.norm(c)), float(u @ v))
    # u ⟂ n (checked in BeamConvention), so c·n and u·v only see v's in-plane part.
    return math.atan2(float(c @ n), float(u @ v))


def arc_chord_length_m(angle_rad: float, length_m: float) -> float:
    """Chord of a constant-curvature arc: 2 (L/θ) sin(θ/2) = L · sinc(θ/2)."""
    half = 0.5 * angle_rad
    return length_m * (math.sin(half) / half if abs(half) > 1e-8 else 1.0 - half * half / 6.0)


def bending_angle(
    base_position_m: ArrayLike,
    base_rotation: ArrayLike | None,
    tip_position_m: ArrayLike | None,
    tip_rotation: ArrayLike | None = None,
    convention: BeamConvention = BeamConvention(),
    min_chord_m: float = MIN_CHORD_M,
) -> AngleResult:
    """Bending angle of a constant-curvature beam from base and tip poses (module docstring).

    Rotations are 3×3 (or 4×4) matrices or (w, x, y, z) quaternions mapping the sensor frame to
    the tracker frame. Never raises on bad data: returns an invalid result naming the problem.
    """
    if base_rotation is None:
        return invalid("no base orientation: the angle needs the base tangent (method c)")
    R_b = as_rotation(base_rotation)
    if R_b is None:
        return invalid(
            "base orientation is not a rotation (NaN, non-orthonormal or bad quaternion)"
        )
    n = convention.n
    t = convention.t

    # (a) chord, in the base sensor's frame
    chord_rad = math.nan
    out_of_plane = math.nan
    chord_err = math.nan
    chord_detail = ""
    chord_local: FloatArray | None = None
    if tip_position_m is not None:
        p_b = np.asarray(base_position_m, dtype=float).reshape(-1)
        p_t = np.asarray(tip_position_m, dtype=float).reshape(-1)
        if p_b.shape != (3,) or p_t.shape != (3,):
            return invalid("positions must be 3-vectors")
        if not (np.all(np.isfinite(p_b)) and np.all(np.isfinite(p_t))):
            chord_detail = "non-finite position"
        else:
            chord_local = R_b.T @ (p_t - p_b)
            length = float(np.linalg.norm(chord_local))
            if length < min_chord_m:
                chord_detail = f"base and tip coincide (chord {length * 1e3:.3f} mm)"
                chord_local = None
            else:
                chord_rad = 2.0 * _angle_between(t, chord_local, n)
                if n is not None:
                    sin_elev = min(1.0, abs(float(chord_local @ n)) / length)
                    out_of_plane = math.degrees(math.asin(sin_elev))
                if convention.length_m is not None:
                    chord_err = length - arc_chord_length_m(chord_rad, convention.length_m)

    # (b) tangents
    tan_rad = math.nan
    tan_detail = ""
    if tip_rotation is not None:
        R_t = as_rotation(tip_rotation)
        if R_t is None:
            tan_detail = "tip orientation is not a rotation"
        else:
            tip_tangent = R_b.T @ (R_t @ convention.t_tip)
            tan_rad = _angle_between(t, tip_tangent, n)

    chord_deg = math.degrees(chord_rad)
    tan_deg = math.degrees(tan_rad)
    disagreement = abs(chord_deg - tan_deg)  # NaN unless both exist
    common = dict(
        chord_angle_deg=chord_deg,
        tangent_angle_deg=tan_deg,
        disagreement_deg=disagreement,
        out_of_plane_deg=out_of_plane,
        chord_error_m=chord_err,
    )
    if math.isfinite(tan_deg):
        return AngleResult(angle_deg=tan_deg, valid=True, method="tangents", detail=chord_detail,
                           **common)
    if math.isfinite(chord_deg):
        return AngleResult(angle_deg=chord_deg, valid=True, method="chord", detail=tan_detail,
                           **common)
    why = "; ".join(s for s in (chord_detail, tan_detail) if s) or "no tip pose"
    return AngleResult(angle_deg=math.nan, valid=False, method="none", detail=why, **common)


def beam_tip_pose(
    angle_deg: float,
    length_m: float,
    base_pose: ArrayLike,
    tangent_axis: ArrayLike = (1.0, 0.0, 0.0),
    normal_axis: ArrayLike = (0.0, 0.0, 1.0),
) -> FloatArray:
    """Tip pose (4×4) of a constant-curvature arc: the inverse of `bending_angle`.

    `base_pose` is the base sensor's 4×4 transform; the axes are in the base sensor's frame.
    The tip sensor's frame is the base sensor's frame rotated by θ about the normal and moved to
    the arc's end (so a tip sensor mounted like the base one, `tip_tangent_axis = tangent_axis`).
    """
    if not (math.isfinite(angle_deg) and math.isfinite(length_m) and length_m > 0):
        raise ValueError(f"need a finite angle and a positive length, got {angle_deg}, {length_m}")
    T_b = np.asarray(base_pose, dtype=float)
    if T_b.shape != (4, 4):
        raise ValueError(f"base_pose must be 4x4, got shape {T_b.shape}")
    t = _unit_axis("tangent_axis", tangent_axis)
    n = _unit_axis("normal_axis", normal_axis)
    if abs(float(t @ n)) > 1e-6:
        raise ValueError("normal_axis must be perpendicular to tangent_axis")
    d = np.cross(n, t)
    theta = math.radians(angle_deg)
    if abs(theta) < 1e-9:
        p_local = length_m * t
    else:
        r = length_m / theta
        p_local = r * (math.sin(theta) * t + (1.0 - math.cos(theta)) * d)
    T_local = np.eye(4)
    T_local[:3, :3] = axis_angle_matrix(n, theta)
    T_local[:3, 3] = p_local
    return T_b @ T_local
