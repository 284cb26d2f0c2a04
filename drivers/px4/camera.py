"""The built-in downward camera for PX4 SIH, drawn from PX4's own state.

SIH simulates the vehicle inside PX4 and has no camera. This renders the simulator's camera
(:class:`drivers.sim.render.Renderer`, the scenario's terrain and texture, the same calibration the
ground station loads) at ``sim.camera.rate_hz`` from the newest pose PX4 reports on its GCS link
(:class:`drivers.px4.observer.Px4Observer`: LOCAL_POSITION_NED + ATTITUDE_QUATERNION, 50 Hz there),
and serves it as MJPEG over HTTP like the ArduPilot SITL bridge (drivers/sitl/bridge.py) does.

    cam = Px4Camera(cfg, observer).start()    # cam.url: http://127.0.0.1:PORT/
    ...
    cam.stop()

or in its own process (off the ground station's interpreter lock, as the ArduPilot bridge's physics
runs), with its own observer on PX4's GCS link:

    with camera_process(gcs_url, "flat", overrides) as child:   # python -m drivers.px4.camera
        child.ready["mjpeg_url"]

Differences from the ArduPilot bridge, where the physics is ours: the pose is PX4's estimate, not
the truth (SIH keeps that inside), it is 0-20 ms old at each capture (50 Hz stream), and the frame
has no scripted latency (``sim.camera.latency_s`` is not applied: the video delay is the
renderer's and the MJPEG path's). PX4's local frame has its origin where the EKF started (the
vehicle at rest on the ground): the terrain is placed as the simulator places it for a vehicle
resting at the origin.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from drivers.clock import MonotonicClock
from drivers.px4.observer import Px4Observer
from drivers.sim.childproc import ChildProcess, LineOut, stop_on_stdin_eof
from drivers.sim.mjpeg import MjpegServer
from drivers.sim.world import World
from groundstation.config import Config

log = logging.getLogger(__name__)


class Px4Camera:
    """See the module docstring."""

    def __init__(self, cfg: Config, observer: Px4Observer, host: str = "127.0.0.1",
                 port: int = 0, truth: bool = False):
        """``truth``: draw from SIH's true state (``observer`` on ``Px4Sitl.sih_url``), else from
        PX4's estimate (``observer`` on the GCS link)."""
        self._pose = observer.truth_pose if truth else observer.pose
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
            pose = self._pose()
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


def camera_process(url: str, scenario: str, overrides: Sequence[str] = (),
                   log_dir: Path | None = None, truth: bool = False) -> ChildProcess:
    """The camera in its own process (not started: use it as a context manager); ``url``: the
    GCS link, or with ``truth`` SIH's display link."""
    args = ["--sih-url" if truth else "--gcs-url", url, "--scenario", scenario]
    for o in overrides:
        args += ["--set", o]
    return ChildProcess("drivers.px4.camera", args, name="px4-camera", log_dir=log_dir,
                        log_name="px4-camera.log")


def main(argv: list[str] | None = None) -> int:
    from groundstation.config.root import load_scenario

    p = argparse.ArgumentParser(prog="python -m drivers.px4.camera", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gcs-url", help="PX4's GCS link (its estimate), e.g. udpout:127.0.0.1:18570")
    p.add_argument("--sih-url", help="SIH's display link (the true state), e.g. "
                                      "udpout:127.0.0.1:19450")
    p.add_argument("--scenario", required=True, help="terrain, texture and camera of this scenario")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--port", type=int, default=0, help="MJPEG port (0: a free one)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    out = LineOut(sys.stdout)
    cfg = load_scenario(args.scenario, args.set)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    stop_on_stdin_eof(stop)
    if bool(args.gcs_url) == bool(args.sih_url):
        p.error("give one of --gcs-url, --sih-url")
    observer = Px4Observer(args.sih_url or args.gcs_url, MonotonicClock(), system_id=253).start()
    if args.sih_url:  # 25 Hz by default there; a fresher pose at each 25 Hz capture
        observer.request_interval(115, 100.0)  # HIL_STATE_QUATERNION
    cam = Px4Camera(cfg, observer, port=args.port, truth=bool(args.sih_url)).start()
    try:
        out.send("READY", {"mjpeg_url": cam.url, "pid": os.getpid()})
        while not stop.wait(1.0):
            out.send("STATUS", {"frames": cam.frames, "skipped": cam.skipped})
    finally:
        cam.stop()
        observer.stop()
        out.send("STATUS", {"frames": cam.frames, "skipped": cam.skipped})
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    os._exit(code)  # as drivers/sitl/serve.py: OpenCV's texture threads may still run
