"""The built-in downward camera for PX4 SIH, drawn from PX4's own state.

SIH simulates the vehicle inside PX4 and has no camera. This renders the simulator's camera
(:class:`drivers.sim.render.Renderer`, the scenario's terrain and texture, the same calibration the
ground station loads) at ``sim.camera.rate_hz`` from the newest pose PX4 reports on its GCS link
(:class:`drivers.px4.observer.Px4Observer`: LOCAL_POSITION_NED + ATTITUDE_QUATERNION, 50 Hz there),
and serves it as MJPEG over HTTP like the ArduPilot SITL bridge (drivers/sitl/bridge.py) does.

    cam = Px4Camera(cfg, observer).start()    # cam.url: http://127.0.0.1:PORT/
    ...
    cam.stop()

Differences from the ArduPilot bridge, where the physics is ours: the pose is PX4's estimate, not
the truth (SIH keeps that inside), it is 0-20 ms old at each capture (50 Hz stream), and the frame
has no scripted latency (``sim.camera.latency_s`` is not applied: the video delay is the
renderer's and the MJPEG path's). PX4's local frame has its origin where the EKF started (the
vehicle at rest on the ground): the terrain is placed as the simulator places it for a vehicle
resting at the origin.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from drivers.px4.observer import Px4Observer
from drivers.sim.mjpeg import MjpegServer
from drivers.sim.world import World
from groundstation.config import Config

log = logging.getLogger(__name__)


class Px4Camera:
    """See the module docstring."""

    def __init__(self, cfg: Config, observer: Px4Observer, host: str = "127.0.0.1",
                 port: int = 0):
        world = World(cfg)  # the scenario's terrain, texture and true camera, at rest at the origin
        self._renderer = world.renderer
        self._p_rest_ned = np.array(world.truth.p_ned, dtype=float)
        self._rate_hz = float(cfg.sim.camera.rate_hz)
        self._observer = observer
        self._mjpeg = MjpegServer(host, port, quality=cfg.sim.camera.jpeg_quality)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.frames = 0
        self.skipped = 0
        """captures without a pose from PX4 yet"""

    @property
    def url(self) -> str:
        return self._mjpeg.url

    def start(self) -> Px4Camera:
        self._thread = threading.Thread(target=self._run, name="px4-camera", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        period = 1.0 / self._rate_hz
        nxt = time.monotonic()
        while not self._stop.is_set():
            pose = self._observer.pose()
            if pose is None:
                self.skipped += 1
            else:
                img = self._renderer.render(self._p_rest_ned + pose.p_ned, pose.R_ned_frd)
                self._mjpeg.publish(img)
                self.frames += 1
            nxt += period
            delay = nxt - time.monotonic()
            if delay < -period:  # fell behind (load): start the schedule again from now
                nxt, delay = time.monotonic(), 0.0
            self._stop.wait(max(0.0, delay))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._mjpeg.stop()

    def __enter__(self) -> Px4Camera:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
