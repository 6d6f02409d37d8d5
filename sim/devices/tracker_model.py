"""The simulated tracker's poses, without transport: angle → noisy base and tip poses.

One model serves both simulated trackers: the OpenIGTLink server of ``smactl sim``
(``sim.devices.tracker_server``) and the in-process tracker of lockstep runs
(:class:`SimTracker`), so a lockstep run sees what the daemon sees, geometry included.

:class:`TrackerModel` makes, for a beam bent to θ, the base sensor's fixed pose and the tip pose
of a constant-curvature arc (``controller.core.geometry.beam_tip_pose``) with seeded Gaussian
noise: ``position_noise_m`` per axis on each sensor's position (default 1.4 mm, the trakSTAR's
static position accuracy, RMS), and a random rotation of RMS angle ``orientation_noise_deg`` per
sensor (default 0, as the server has always had; ``config/sim.yaml`` sets 0.1°).

:class:`SimTracker` is the ``drivers.tracker.base.Tracker`` of lockstep runs. The caller (the
lockstep runner) calls ``observe(t_s, angle_deg)`` at every sample instant (multiples of
``sample_period_s``) with the plant's true angle then; a sample becomes readable
``latency_s`` later (default 0). ``read()`` at the clock's time gives the newest readable sample;
like the OpenIGTLink client it is invalid when a device has not reported within ``max_age_s``
(``dropout_at(t) -> {"base", "tip"}`` drops devices on a schedule, as the server's does).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smactl.controller.core.defaults import ACTIVE_LENGTH_M
from smactl.controller.core.geometry import axis_angle_matrix, beam_tip_pose
from smactl.drivers.tracker.base import Pose, TrackerSample

DEFAULT_BASE_POSE_M = np.array([
    [1.0, 0.0, 0.0, 0.10],
    [0.0, 1.0, 0.0, -0.05],
    [0.0, 0.0, 1.0, 0.20],
    [0.0, 0.0, 0.0, 1.0],
])
DEFAULT_POSITION_NOISE_M = 1.4e-3
DEFAULT_ORIENTATION_NOISE_DEG = 0.0


class TrackerModel:
    """Noisy base/tip 4×4 poses (metres) of a constant-curvature beam (module docstring)."""

    def __init__(
        self,
        *,
        length_m: float = ACTIVE_LENGTH_M,  # paper Table 1: active beam length 88.0 mm
        base_pose_m: ArrayLike = DEFAULT_BASE_POSE_M,
        tangent_axis: ArrayLike = (1.0, 0.0, 0.0),
        normal_axis: ArrayLike = (0.0, 0.0, 1.0),
        position_noise_m: float = DEFAULT_POSITION_NOISE_M,
        orientation_noise_deg: float = DEFAULT_ORIENTATION_NOISE_DEG,
        seed: int = 0,
    ) -> None:
        if not (position_noise_m >= 0 and orientation_noise_deg >= 0):
            raise ValueError("tracker noise must be non-negative")
        self.length_m = float(length_m)
        self.base_pose_m = np.asarray(base_pose_m, dtype=float)
        self.tangent_axis = np.asarray(tangent_axis, dtype=float)
        self.normal_axis = np.asarray(normal_axis, dtype=float)
        self.position_noise_m = float(position_noise_m)
        self.orientation_noise_deg = float(orientation_noise_deg)
        self.rng = np.random.default_rng(seed)

    def poses_m(self, angle_deg: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Noisy (base, tip) 4×4 poses in metres for a beam bent to ``angle_deg``."""
        tip = beam_tip_pose(angle_deg, self.length_m, self.base_pose_m,
                            self.tangent_axis, self.normal_axis)
        return self._noisy(self.base_pose_m), self._noisy(tip)

    def _noisy(self, T: NDArray[np.float64]) -> NDArray[np.float64]:
        out = T.copy()
        if self.position_noise_m > 0:
            out[:3, 3] += self.rng.normal(scale=self.position_noise_m, size=3)
        if self.orientation_noise_deg > 0:
            axis = self.rng.normal(size=3)
            angle = math.radians(self.rng.normal(scale=self.orientation_noise_deg))
            out[:3, :3] = axis_angle_matrix(axis, angle) @ out[:3, :3]
        return out


@dataclass
class _Reported:
    pose: Pose
    t_s: float  # when it was measured


@dataclass
class SimTracker:
    """In-process ``Tracker`` over a :class:`TrackerModel` for lockstep runs (module docstring).

    ``now`` is the run's clock (``SimClock.now``)."""

    model: TrackerModel
    now: Callable[[], float]
    sample_period_s: float = 0.01  # config/sim.yaml: tracker_rate_hz 100
    latency_s: float = 0.0
    max_age_s: float = 0.1  # as tracker.max_age_s
    dropout_at: Callable[[float], Iterable[str]] | None = None
    _pending: deque[tuple[float, str, Pose]] = field(default_factory=deque)
    _latest: dict[str, _Reported] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.sample_period_s > 0 or not self.latency_s >= 0:
            raise ValueError("sample_period_s must be > 0 and latency_s >= 0")

    def observe(self, t_s: float, angle_deg: float) -> None:
        """The beam's true angle at sample instant ``t_s``: one noisy sample of each device
        (noise drawn even for a dropped device, so the random stream does not depend on
        dropouts)."""
        base, tip = self.model.poses_m(angle_deg)
        dropped = frozenset(self.dropout_at(t_s)) if self.dropout_at is not None else frozenset()
        for key, T in (("base", base), ("tip", tip)):
            if key not in dropped:
                self._pending.append((t_s, key, Pose.from_matrix(T)))

    def read(self) -> TrackerSample:
        now = self.now()
        while self._pending and self._pending[0][0] + self.latency_s <= now + 1e-12:
            t, key, pose = self._pending.popleft()
            self._latest[key] = _Reported(pose, t)
        base, tip = self._latest.get("base"), self._latest.get("tip")
        if base is None or tip is None:
            missing = [k for k, v in (("base", base), ("tip", tip)) if v is None]
            return TrackerSample(None if base is None else base.pose,
                                 None if tip is None else tip.pose, math.nan, False,
                                 f"no pose yet from {' and '.join(missing)}")
        t_old = min(base.t_s, tip.t_s)
        age = now - t_old
        valid = age <= self.max_age_s + 1e-12
        detail = "" if valid else f"stale: {age * 1e3:.0f} ms since the last pose"
        return TrackerSample(base.pose, tip.pose, t_old, valid, detail, age_s=age,
                             source_time_s=t_old)

    def close(self) -> None:
        pass
