"""The JSON physics backend as a process: ``python -m drivers.sitl.serve --scenario NAME ...``.

A separate process so that the physics (about 1200 replies per simulated second, each within a
fraction of a millisecond) never waits for the ground station's threads on the interpreter lock, and
the two use both cores. The parent (:mod:`drivers.sitl.remote`) reads this process's stdout, one
line per message, ``KIND {json}``:

- ``READY {"udp_port", "mjpeg_url", "frame_rate_hz", "hover_throttle", "mass_kg"}`` once bound;
- ``TRUTH {...}`` at each camera capture: the world's TruthState (arrays as lists) plus
  ``t_mono_s``, the wall time of that tick on the monotonic clock (CLOCK_MONOTONIC, the same in
  every process of this machine);
- ``STATUS {...}`` once a second and at the end: the bridge's counters;
- ``ERROR {"message"}`` when the physics thread died.

It stops on SIGTERM / SIGINT or when its stdin closes (so it never outlives its parent).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from typing import Any

from drivers.sim.childproc import LineOut, stop_on_stdin_eof, truth_to_dict
from drivers.sitl.bridge import JSON_PORT, BridgeOptions, JsonBridge, TruthSample
from drivers.sitl.mixer import MotorCurve, read_parm_file
from drivers.sitl.physics import SitlModel
from groundstation.config.root import load_scenario

log = logging.getLogger("drivers.sitl.serve")

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m drivers.sitl.serve", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", required=True, help="scenario name or TOML path")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--udp-port", type=int, default=JSON_PORT, help="9002 + 10 x SITL instance")
    p.add_argument("--mjpeg-port", type=int, default=0, help="0 = a free port")
    p.add_argument("--no-video", action="store_true", help="no MJPEG server")
    p.add_argument("--parm", help="the ArduPilot defaults file: motor curve read from it")
    p.add_argument("--rangefinder", action="store_true", help="send rng_1 (RNGFND1_TYPE 100)")
    p.add_argument("--frame-rate", type=float, default=1200.0, help="SIM_RATE_HZ expected")
    p.add_argument("--status-period", type=float, default=1.0, help="s between STATUS lines")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def model_from(cfg: Any, parm_text: str | None, rangefinder: bool) -> SitlModel:
    curve = MotorCurve.from_params(read_parm_file(parm_text)) if parm_text else MotorCurve()
    return SitlModel(curve=curve, home_alt_m=float(cfg.sim.autopilot.home_alt_m),
                     rangefinder=rangefinder)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    out = LineOut(sys.stdout)
    cfg = load_scenario(args.scenario, args.set)
    parm_text = open(args.parm).read() if args.parm else None
    model = model_from(cfg, parm_text, args.rangefinder)
    stop = threading.Event()

    def on_truth(sample: TruthSample) -> None:
        d = truth_to_dict(sample.truth)
        d["t_mono_s"] = sample.t_mono_s
        out.send("TRUTH", d)

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    stop_on_stdin_eof(stop)
    opts = BridgeOptions(host=args.host, udp_port=args.udp_port, frame_rate_hz=args.frame_rate,
                         mjpeg_port=args.mjpeg_port, mjpeg=not args.no_video, model=model)
    bridge = JsonBridge(cfg, opts, truth_sink=on_truth)
    code = 0
    try:
        bridge.start()
        out.send("READY", {"udp_port": bridge.udp_port, "mjpeg_url": bridge.mjpeg_url,
                           "frame_rate_hz": bridge.physics.frame_rate_hz,
                           "hover_throttle": bridge.physics.hover_throttle,
                           "mass_kg": float(bridge.physics.world.mass_kg), "pid": os.getpid()})
        while not stop.wait(args.status_period):
            out.send("STATUS", bridge.status())
            if bridge.error is not None:
                out.send("ERROR", {"message": bridge.counters.last_error})
                code = 1
                break
    finally:
        bridge.stop()
        out.send("STATUS", bridge.status())
    return code


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    # the simulator's texture cache may still run a prefetch thread inside OpenCV; skip the
    # interpreter teardown that would abort on it (everything of ours is stopped and flushed)
    os._exit(code)
