"""The built-in simulated vehicle as a process: ``python -m drivers.sim.serve --scenario NAME ...``.

The world steps in real time with its autopilot emulator on a MAVLink endpoint and its camera as an
MJPEG stream, like ``groundstation world``, and reports on stdout for the parent
(:class:`drivers.sim.childproc.ChildProcess`, protocol there):

- ``READY {"mavlink_url", "ground_url", "mjpeg_url", "hover_throttle", "mass_kg", "pid"}``;
- ``TRUTH {...}`` at each camera capture, stamped on the monotonic clock;
- ``STATUS {"t_s", "slips", "lag_s", "frames_captured", "frames_dropped"}`` once a second;
- ``ERROR {"message"}`` when the simulation stopped.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from typing import Any

from drivers.sim.autopilot import make_emulator
from drivers.sim.childproc import LineOut, stop_on_stdin_eof, truth_to_dict
from drivers.sim.mjpeg import MjpegServer
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import TcpServerTransport, UdpTransport, parse_url
from groundstation.config.root import load_scenario

log = logging.getLogger("drivers.sim.serve")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m drivers.sim.serve", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", required=True, help="scenario name or TOML path")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    p.add_argument("--mavlink", default="udpin:127.0.0.1:0",
                   help="vehicle-side endpoint: udpin:HOST:PORT or tcpin:HOST:PORT (0 = a free port)")
    p.add_argument("--mjpeg-port", type=int, default=0, help="0 = a free port")
    p.add_argument("--host", default="127.0.0.1", help="address of the video server")
    p.add_argument("--status-period", type=float, default=1.0, help="s between STATUS lines")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    out = LineOut(sys.stdout)
    cfg = load_scenario(args.scenario, args.set)
    ep = parse_url(args.mavlink)
    if ep.kind == "udpin":
        transport: Any = UdpTransport(bind=(ep.host, ep.port))
        ground = f"udpout:{ep.host}:{transport.local_port}"
    elif ep.kind == "tcpin":
        transport = TcpServerTransport(ep.host, ep.port)
        ground = f"tcp:{ep.host}:{transport.local_port}"
    else:
        out.send("ERROR", {"message": f"{args.mavlink}: serve udpin: or tcpin: endpoints"})
        return 2
    world = World(cfg)
    emulator = make_emulator(world, cfg, transport)
    mjpeg = MjpegServer(args.host, args.mjpeg_port, quality=cfg.sim.camera.jpeg_quality)
    runner: SimRunner

    def on_frame(frame: Any) -> None:
        mjpeg.publish(frame)
        d = truth_to_dict(frame.truth)
        d["t_mono_s"] = float(frame.t_capture_s) + (runner.realtime_epoch_s or 0.0)
        d["seq"] = int(frame.seq)
        out.send("TRUTH", d)

    runner = SimRunner(world, emulator, on_frame)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    def on_command(kind: str, data: dict[str, Any]) -> None:
        if kind != "FAULT":
            raise ValueError(f"unknown command {kind}")
        t_s = runner.inject_fault(str(data["kind"]), float(data["duration_s"]))
        epoch = runner.realtime_epoch_s or 0.0
        out.send("FAULTED", {"kind": data["kind"], "t_s": t_s, "t_mono_s": t_s + epoch})

    stop_on_stdin_eof(stop, on_command)
    code = 0
    try:
        c = cfg.control
        top = 3.0 * max(cfg.flight.takeoff_height_m, abs(c.v_star_mps) / max(c.omega_star, 1e-6))
        log.info("texture levels to %.1f m built in %.2f s", top, world.warm_textures(top))
        runner.start_realtime()
        out.send("READY", {"mavlink_url": transport.url, "ground_url": ground, "mjpeg_url": mjpeg.url,
                           "hover_throttle": float(world.hover_throttle),
                           "mass_kg": float(world.mass_kg), "pid": os.getpid()})
        while not stop.wait(args.status_period):
            out.send("STATUS", status(runner))
            if runner.error is not None:
                out.send("ERROR", {"message": repr(runner.error)})
                code = 1
                break
    finally:
        runner.stop()
        out.send("STATUS", status(runner))
        mjpeg.stop()
        transport.close()
    return code


def status(runner: SimRunner) -> dict[str, Any]:
    w = runner.world
    col = w.collision
    return {"t_s": float(w.t_s), "slips": runner.slips, "lag_s": float(runner.lag_s),
            "frames_captured": int(w.frames_captured), "frames_dropped": int(w.frames_dropped),
            "collision": None if col is None else {"t_s": col.t_s, "reason": col.reason,
                                                   "speed_mps": col.speed_mps}}


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    # the texture cache may still run a prefetch thread inside OpenCV: skip the interpreter teardown
    # that would abort on it (everything of ours is stopped and flushed)
    os._exit(code)
