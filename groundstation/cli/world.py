"""Run the simulated vehicle alone in real time: a MAVLink autopilot and a video stream to connect
to.

The world (physics, terrain, camera) steps in real time; its autopilot emulator (ArduPilot-like, or
PX4-like with ``--set sim.autopilot.personality=px4``) serves MAVLink 2 on the given endpoints, and
the camera is served as MJPEG over HTTP. Connect the field CLI, QGroundControl or MAVProxy to it
exactly as to a real vehicle. Endpoints, from the vehicle's side (repeatable):

  udpout:HOST:PORT   push to a ground station listening there (default udpout:127.0.0.1:14550:
                     QGroundControl, MAVProxy --master=udp:127.0.0.1:14550, our udpin:0.0.0.0:14550)
  udpin:HOST:PORT    listen; answer whoever sends (ground station: udpout:HOST:PORT)
  tcpin:HOST:PORT    listen for TCP clients, like SITL's 5760 (ground station: tcp:HOST:PORT)
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from typing import Any

from drivers.sim.autopilot import make_emulator
from drivers.sim.mjpeg import MjpegServer
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import (
    ByteTransport,
    MultiTransport,
    TcpServerTransport,
    UdpTransport,
    parse_url,
)
from groundstation.cli.exits import ExitCode
from groundstation.config import ConfigError, load_scenario

log = logging.getLogger(__name__)
DEFAULT_MAVLINK = "udpout:127.0.0.1:14550"


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="configs/scenarios/NAME.toml or a path")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value (dotted key), repeatable")
    p.add_argument("--mavlink", action="append", default=[], metavar="URL",
                   help=f"MAVLink endpoint, vehicle side (repeatable; default {DEFAULT_MAVLINK})")
    p.add_argument("--video-port", type=int, default=8554, help="MJPEG HTTP port (0 = any free)")
    p.add_argument("--host", default="127.0.0.1", help="address of the video server")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--duration", type=float, default=0.0,
                   help="stop after this many wall seconds (0 = until Ctrl-C)")
    p.add_argument("--status-every", type=float, default=5.0,
                   help="print a status line this often (s); 0 = never")


def open_endpoint(url: str) -> ByteTransport:
    """A vehicle-side endpoint (``ValueError`` for what a vehicle cannot serve)."""
    ep = parse_url(url)
    if ep.kind == "udpout":
        return UdpTransport(remote=(ep.host, ep.port))
    if ep.kind == "udpin":
        return UdpTransport(bind=(ep.host, ep.port))
    if ep.kind == "tcpin":
        return TcpServerTransport(ep.host, ep.port)
    raise ValueError(f"{url!r}: the simulated vehicle serves udpout:, udpin: or tcpin: endpoints")


def ground_side(url: str) -> str:
    """The connection string a ground station uses for a vehicle endpoint."""
    ep = parse_url(url)
    host = "127.0.0.1" if ep.host in ("0.0.0.0", "") else ep.host
    return {"udpout": f"udpin:0.0.0.0:{ep.port}", "udpin": f"udpout:{host}:{ep.port}",
            "tcpin": f"tcp:{host}:{ep.port}"}.get(ep.kind, url)


def run(args: argparse.Namespace) -> int:
    cfg = load_scenario(args.scenario, args.overrides)
    if args.speed <= 0:
        raise ConfigError(f"--speed {args.speed}: must be positive")
    urls = args.mavlink or [DEFAULT_MAVLINK]
    parts: list[ByteTransport] = []
    try:
        for url in urls:
            parts.append(open_endpoint(url))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    except OSError as exc:
        print(f"error: cannot open {url}: {exc}", file=sys.stderr)
        for p in parts:
            p.close()
        return ExitCode.NO_LINK
    transport: ByteTransport = parts[0] if len(parts) == 1 else MultiTransport(parts)
    world = World(cfg)
    emulator = make_emulator(world, cfg, transport)
    try:
        mjpeg = MjpegServer(args.host, args.video_port, quality=cfg.sim.camera.jpeg_quality)
    except OSError as exc:
        print(f"error: video port {args.video_port}: {exc}", file=sys.stderr)
        transport.close()
        return ExitCode.NO_LINK
    runner = SimRunner(world, emulator, mjpeg.publish)
    ap = cfg.sim.autopilot
    print(f"scenario {cfg.name}: {emulator.NAME}, system id {ap.system_id}, "
          f"estimator ready after {ap.estimator_ready_s:g} s")
    for p in parts:
        print(f"MAVLink endpoint: {p.url}   (ground station: {ground_side(p.url)})")
    print(f"video: {mjpeg.url}")
    sys.stdout.flush()

    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    old = signal.signal(signal.SIGTERM, on_signal)
    runner.start_realtime(args.speed)
    t0 = time.monotonic()
    next_status = t0 + args.status_every if args.status_every > 0 else float("inf")
    code = ExitCode.OK
    try:
        while not stop.is_set():
            now = time.monotonic()
            if args.duration and now - t0 >= args.duration:
                break
            if runner.error is not None:
                print(f"simulation stopped: {runner.error!r}", file=sys.stderr)
                code = ExitCode.FAILED
                break
            if now >= next_status:
                next_status += args.status_every
                print(status_line(runner, emulator), flush=True)
            stop.wait(0.1)
    except KeyboardInterrupt:
        code = ExitCode.INTERRUPTED
    finally:
        signal.signal(signal.SIGTERM, old)
        runner.stop()
        mjpeg.stop()
        transport.close()
    return code


def status_line(runner: SimRunner, emu: Any) -> str:
    with runner.lock:
        tr = runner.world.truth
        h = emu.health()
        mode = getattr(emu, "flight_mode", None)
        return (f"t {runner.world.t_s:7.1f} s  {getattr(mode, 'value', mode)}"
                f"{' ARMED' if emu.armed else ''}  h {-tr.p_ned[2]:6.2f} m  "
                f"v ({tr.v_ned[0]:+.2f}, {tr.v_ned[1]:+.2f}, {tr.v_ned[2]:+.2f}) m/s  "
                f"rx {h['messages']} bad {h['bad_bytes']} B  slips {runner.slips}")
