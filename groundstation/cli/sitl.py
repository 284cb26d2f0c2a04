"""Fly a scenario through real ArduPilot SITL: our physics, terrain and camera, its firmware.

    groundstation sitl --arducopter PATH --scenario NAME [--set K=V ...] [--headless]
                       [--report FILE.json] [--log-dir DIR] [--ap-param NAME=VALUE ...]

Starts the JSON physics backend (drivers/sitl, its own process) and ``arducopter --model
JSON:127.0.0.1 --speedup 1 -I N --defaults <configs/ardupilot/x4-flyer.parm + scenario lines>`` in
a temporary directory, connects the flight application to SITL's MAVLink port
(tcp:127.0.0.1:5760 + 10 N) and to the physics' MJPEG camera, and runs the scripted plan (arm, take
off, GUIDED_NOGPS terrain following with GUID_OPTIONS bit 3, land). Writes the same report as
``groundstation sim``. ArduPilot and the physics process are always stopped at the end, also on
failure or Ctrl-C.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.clock import MonotonicClock
from drivers.sim.state import TruthState
from drivers.sitl.process import DEFAULT_PARM, SitlError
from drivers.sitl.stack import SitlStack, SitlStackOptions
from groundstation.cli.exits import ExitCode
from groundstation.cli.session import FlightRun, open_app, plan_duration_s
from groundstation.cli.sim import (
    add_common,
    dashboard_banner,
    finish_report,
    forward_overrides,
    parse_web,
    run_dir,
)
from groundstation.cli.simvehicle import SimTruth, truth_point
from groundstation.config import Config, ConfigError, load_scenario
from groundstation.config.root import scenario_path
from groundstation.config.spec import is_secret_key
from groundstation.flight.fsm import FlightState
from groundstation.flight.plan import Plan, PlanStep
from groundstation.flight.types import ExitReason
from groundstation.logs.report import TruthPoint
from groundstation.ports import LinkError

log = logging.getLogger(__name__)

OK_EXITS = {ExitReason.COMPLETED.value}
ENV_BINARY = "ARDUPILOT_SITL"

#: SITL needs ~25-45 s (EKF, GPS) before it accepts arming; these defaults apply unless --set
#: gives the key
SITL_DEFAULTS: dict[str, str] = {
    "flight.arm_timeout_s": "240",
}
#: WAIT_READY of the plan: pre-flight needs the EKF's position (LOCAL_POSITION_NED) in SITL
READY_TIMEOUT_S = 240.0


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arducopter", type=Path, default=None,
                   help=f"ArduPilot SITL copter binary (default: ${ENV_BINARY}); build it with "
                        "ArduPilot's ./waf configure --board sitl && ./waf copter")
    p.add_argument("--scenario", required=True, help="configs/scenarios/NAME.toml or a path")
    add_common(p)
    p.add_argument("--headless", action="store_true", help="no dashboard")
    p.add_argument("--duration", type=float,
                   help="stop after this many seconds (default: the plan's)")
    p.add_argument("--ap-param", action="append", default=[], metavar="NAME=VALUE",
                   help="extra ArduPilot parameter for this run (appended to the parameter file)")
    p.add_argument("--parm", type=Path, default=DEFAULT_PARM, help="ArduPilot parameter file")
    p.add_argument("--instance", type=int, default=None,
                   help="SITL instance (ports 5760/9002 + 10 N); default: the first free one")
    p.add_argument("--rangefinder", action="store_true",
                   help="simulate a downward rangefinder (rng_1, RNGFND1_TYPE 100)")


def parse_ap_params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise ConfigError(f"--ap-param: expected NAME=NUMBER, got {item!r}") from None
    return out


def sitl_overrides(user: list[str]) -> list[str]:
    """The user's overrides, after the SITL defaults for keys they do not set."""
    given = {s.partition("=")[0].strip() for s in user}
    return [f"{k}={v}" for k, v in SITL_DEFAULTS.items() if k not in given] + list(user)


class SitlVehicle:
    """The SITL stack seen as FlightRun's ``sim`` (simvehicle.SimulatedVehicle): truth for the report,
    collision for the end."""

    def __init__(self, stack: SitlStack) -> None:
        self.stack = stack

    def _status(self) -> dict[str, Any]:
        b = self.stack.bridge
        return {} if b is None else dict(b.status)

    def current_truth(self) -> TruthState | None:
        return self.stack.truth()

    def truth_points(self) -> list[TruthPoint]:
        return [truth_point(tt.t_mono_s, tt.truth) for tt in self.stack.truth_history()]

    @property
    def collided(self) -> bool:
        b = self.stack.bridge
        return b is not None and b.collision is not None

    @property
    def hover_throttle_true(self) -> float:
        b = self.stack.bridge
        v = None if b is None else b.hover_throttle
        return float("nan") if v is None else float(v)

    @property
    def frames_dropped(self) -> int:
        return int(self._status().get("frames_dropped", 0))

    @property
    def collision(self) -> dict[str, Any] | None:
        b = self.stack.bridge
        col = self._status().get("collision")
        if col is None and b is not None and b.collision is not None:
            tt = b.collision
            return {"t_s": tt.t_mono_s, "reason": "collision (details not reported yet)",
                    "speed_mps": float(sum(x * x for x in tt.truth.v_ned) ** 0.5)}
        if col is None:
            return None
        t = col.get("t_mono_s")
        return {"t_s": float(t if t is not None else col["t_sim_s"]), "reason": str(col["reason"]),
                "speed_mps": float(col["speed_mps"])}


def resolve_binary(arg: Path | None) -> Path:
    env = os.environ.get(ENV_BINARY)
    path = arg if arg is not None else (Path(env) if env else None)
    if path is None:
        raise ConfigError(f"no ArduPilot SITL binary: give --arducopter PATH or set {ENV_BINARY}")
    if not path.is_file() or not os.access(path, os.X_OK):
        raise ConfigError(f"--arducopter {path}: not an executable file")
    return path


@dataclass
class SitlRun:
    """One flight through SITL; :meth:`close` stops everything (also after a failed :meth:`fly`)."""

    cfg: Any
    options: SitlStackOptions
    log_dir: Path | None = None
    stack: SitlStack | None = None
    run: FlightRun | None = None

    def fly(self, duration_s: float | None = None, on_ready: Any = None,
            stop: threading.Event | None = None) -> dict[str, Any]:
        """Start the stack, fly the plan, return the report."""
        cfg = self.cfg
        t0 = time.monotonic()
        self.stack = stack = SitlStack(cfg, self.options)
        stack.start()
        t_up = time.monotonic() - t0
        app = open_app(cfg, stack.mavlink_url, stack.video_url, MonotonicClock(),
                       log_dir=self.log_dir, truth=SimTruth(cfg, stack.truth))
        plan = Plan(cfg.flight, ready_timeout_s=READY_TIMEOUT_S)
        self.run = run = FlightRun(app, cfg, cfg.name, sim=SitlVehicle(stack),
                                   plan=plan, on_tick=lambda a: _end_plan_when_disarmed(a, plan))
        app.connect(cfg.link.connect_timeout_s)
        app.start()
        if on_ready is not None:
            on_ready(app)
        limit = duration_s if duration_s is not None else plan_duration_s(cfg) + READY_TIMEOUT_S
        run.run_realtime(limit, stop)
        rep = run.report()
        rep["sitl"] = {"arducopter": str(self.options.binary), "instance": stack.instance,
                       "mavlink_url": stack.mavlink_url, "video_url": stack.video_url,
                       "stack_start_s": round(t_up, 2), "armed_after_s": _armed_after(run, t0),
                       "physics": dict(stack.bridge.status) if stack.bridge else {},
                       "ap_params": dict(self.options.ap_params)}
        rt = rep["sitl"]["physics"].get("realtime_factor")
        if rt is not None and not 0.9 <= rt <= 1.1:
            # the vehicle's clock drift is tracked (drivers/clocksync.py), but what it reports
            # (speeds, rates) is per its own second: a flight that fell this far behind the wall
            # clock measures the machine's load as much as the ground station
            rep["sitl"]["warning"] = (f"SITL ran at {rt:.2f}x real time over the flight (the "
                                      "machine could not keep up)")
            log.warning("%s", rep["sitl"]["warning"])
        return rep

    def close(self) -> None:
        try:
            if self.run is not None:
                self.run.app.stop()
        finally:
            if self.stack is not None:
                self.stack.stop()

    def __enter__(self) -> SitlRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _end_plan_when_disarmed(app: Any, plan: Plan) -> None:
    """DISARMED lasts only until the next loop (then READY), so a plan polled every 50 ms can miss
    it and wait for its time limit: end the plan at the first disarm after being armed."""
    if plan.step_name is PlanStep.DONE:
        return
    seen_armed = False
    for tr in app.fsm.transitions:
        if tr.new is FlightState.ARMED:
            seen_armed = True
        elif seen_armed and tr.new is FlightState.DISARMED:
            landed = tr.old is FlightState.LANDING
            plan.finish(ExitReason.COMPLETED if landed else ExitReason.FAILSAFE, tr.reason)
            plan.step_name = PlanStep.DONE
            return


def _armed_after(run: FlightRun, t0: float) -> float | None:
    """Seconds from starting the stack to the first transition into ARMED."""
    for tr in run.app.fsm.transitions:
        if tr.new is FlightState.ARMED:
            return round(tr.t_s - t0, 2)
    return None


def run(args: argparse.Namespace) -> int:
    binary = resolve_binary(args.arducopter)
    scenario_path(args.scenario)  # unknown scenario: a clear error before anything starts
    overrides = sitl_overrides(list(args.overrides)) + forward_overrides(args)
    cfg = load_scenario(args.scenario, overrides)
    ap_params = parse_ap_params(args.ap_param)
    log_dir = run_dir(args.log_dir, cfg.name, cfg)
    public = tuple(o for o in overrides if not is_secret_key(Config, o.partition("=")[0]))
    opts = SitlStackOptions(binary, args.scenario, public, parm=args.parm,  # no secret in its argv
                            ap_params=ap_params, instance=args.instance,
                            rangefinder=args.rangefinder, log_dir=log_dir)
    dash: dict[str, Any] = {}
    stop = threading.Event()

    def on_ready(app: Any) -> None:
        print(app.preflight.text(), flush=True)
        if not args.headless:
            from web import start_dashboard

            host, port = parse_web(args.web, cfg.web.host, cfg.web.port)
            d = start_dashboard(app, cfg.web, host, port)
            dash["d"] = d
            print(dashboard_banner(d), flush=True)

    old = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    sitl = SitlRun(cfg, opts, log_dir)
    try:
        try:
            rep = sitl.fly(args.duration, on_ready, stop)
        except SitlError as exc:
            print(f"SITL: {exc}", file=sys.stderr)
            return ExitCode.NO_LINK
        except LinkError as exc:
            print(f"link to SITL: {exc}", file=sys.stderr)
            return ExitCode.NO_LINK
        return finish_report(rep, log_dir, args.report)
    finally:
        signal.signal(signal.SIGINT, old)
        if "d" in dash:
            dash["d"].stop()
        sitl.close()
        if log_dir is not None:
            print(f"log: {log_dir}", file=sys.stderr)
