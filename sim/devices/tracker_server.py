"""Simulated tracker: an OpenIGTLink server on loopback publishing base and tip TRANSFORMs.

It stands in for PLUS Server + trakSTAR: at `rate_hz` it sends the base sensor's fixed pose and
the tip pose of a constant-curvature beam at the current angle, positions in millimetres as PLUS
does, with seeded Gaussian noise; the poses come from `sim.devices.tracker_model.TrackerModel`
(shared with the lockstep runs' in-process tracker). The angle
comes from `angle_deg_at(t)` (t = seconds since start) or from `set_angle()`.

Noise: `position_noise_m` is the per-axis standard deviation added independently to each
sensor's position (default 1.4 mm, the trakSTAR's static position accuracy, RMS);
`orientation_noise_deg` a random rotation of that RMS angle per sensor (default 0).
Dropouts: `set_dropout({"tip"})` (or "base", or both) stops sending those devices, like a
sensor out of range; `dropout_at(t) -> set of devices` does it on a schedule.

Transport: `sim.devices.igtl_transport.IgtlServerTransport` on loopback, one client at a time
(which is all the daemon needs), messages packed by pyigtl. (`pyigtl.OpenIGTLinkServer` was
used before: it printed a traceback at every client disconnect and took over SIGTERM/SIGINT.)
A client's connect and disconnect are one line each through `on_event` (default: logging).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable

import numpy as np
import pyigtl
from numpy.typing import ArrayLike, NDArray

from smactl.controller.core.defaults import ACTIVE_LENGTH_M
from smactl.sim.devices.igtl_transport import IgtlServerTransport
from smactl.sim.devices.tracker_model import (
    DEFAULT_BASE_POSE_M,
    DEFAULT_ORIENTATION_NOISE_DEG,
    DEFAULT_POSITION_NOISE_M,
    TrackerModel,
)

log = logging.getLogger(__name__)


class TrackerServer:
    def __init__(
        self,
        port: int = 18944,
        *,
        angle_deg_at: Callable[[float], float] | None = None,
        rate_hz: float = 50.0,
        length_m: float = ACTIVE_LENGTH_M,  # paper Table 1: active beam length 88.0 mm
        base_pose_m: ArrayLike = DEFAULT_BASE_POSE_M,
        tangent_axis: ArrayLike = (1.0, 0.0, 0.0),
        normal_axis: ArrayLike = (0.0, 0.0, 1.0),
        position_noise_m: float = DEFAULT_POSITION_NOISE_M,
        orientation_noise_deg: float = DEFAULT_ORIENTATION_NOISE_DEG,
        seed: int = 0,
        base_device: str = "BaseToTracker",
        tip_device: str = "TipToTracker",
        dropout_at: Callable[[float], Iterable[str]] | None = None,
        on_event: Callable[[str], None] | None = None,
        start: bool = True,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.port = int(port)
        self.angle_deg_at = angle_deg_at
        self.period_s = 1.0 / rate_hz
        self.model = TrackerModel(length_m=length_m, base_pose_m=base_pose_m,
                                  tangent_axis=tangent_axis, normal_axis=normal_axis,
                                  position_noise_m=position_noise_m,
                                  orientation_noise_deg=orientation_noise_deg, seed=seed)
        self.base_device = base_device
        self.tip_device = tip_device
        self.dropout_at = dropout_at
        self._angle_deg = 0.0
        self._dropped: frozenset[str] = frozenset()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.on_event = on_event or log.info
        self._server: IgtlServerTransport | None = None
        self._t0 = time.monotonic()
        self.sent = 0
        self.last_true_angle_deg = math.nan
        if start:
            self.start()

    # --- control ---------------------------------------------------------------------------

    def set_angle(self, angle_deg: float) -> None:
        with self._lock:
            self._angle_deg = float(angle_deg)

    def set_dropout(self, devices: Iterable[str] = ()) -> None:
        """Stop sending these devices ("base", "tip"); `set_dropout()` resumes all."""
        names = frozenset(devices)
        unknown = names - {"base", "tip"}
        if unknown:
            raise ValueError(f"unknown devices {sorted(unknown)}: use 'base' and/or 'tip'")
        with self._lock:
            self._dropped = names

    def start(self) -> None:
        if self._thread is not None:
            return
        self._server = IgtlServerTransport(self.port, on_event=self.on_event).start()
        self._t0 = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-tracker", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    def __enter__(self) -> TrackerServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def client_connected(self) -> bool:
        return self._server is not None and self._server.is_connected()

    # --- poses -----------------------------------------------------------------------------

    def poses_m(self, angle_deg: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Noisy (base, tip) 4×4 poses in metres for a beam bent to `angle_deg`."""
        return self.model.poses_m(angle_deg)

    def _run(self) -> None:
        nxt = time.monotonic()
        while not self._stop.is_set():
            t = time.monotonic() - self._t0
            with self._lock:
                angle = self._angle_deg
                dropped = self._dropped
            if self.angle_deg_at is not None:
                angle = float(self.angle_deg_at(t))
            if self.dropout_at is not None:
                dropped = dropped | frozenset(self.dropout_at(t))
            self.last_true_angle_deg = angle
            base, tip = self.poses_m(angle)
            server = self._server
            if server is not None and server.is_connected():
                stamp = time.time()
                frame = []
                for key, name, T in (("base", self.base_device, base),
                                     ("tip", self.tip_device, tip)):
                    if key in dropped:
                        continue
                    mm = T.copy()
                    mm[:3, 3] *= 1e3  # PLUS sends millimetres
                    frame.append(pyigtl.TransformMessage(mm, timestamp=stamp, device_name=name))
                if server.send_messages(frame):  # one write per frame, as PLUS does
                    self.sent += len(frame)
            nxt += self.period_s
            delay = nxt - time.monotonic()
            if delay < 0:  # overrun: skip missed slots
                nxt = time.monotonic()
                continue
            self._stop.wait(delay)
