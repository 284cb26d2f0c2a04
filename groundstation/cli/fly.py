"""Fly a real vehicle: pre-flight report, then the dashboard and/or terminal commands, or a plan."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from groundstation.cli.exits import ExitCode
from groundstation.cli.sim import (
    add_common,
    dashboard_banner,
    finish_report,
    forward_overrides,
    parse_web,
    raise_priority,
    run_dir,
)
from groundstation.config import load_config
from groundstation.flight.fsm import AIRBORNE, FlightState
from groundstation.flight.plan import Plan
from groundstation.flight.readiness import Readiness, blocking
from groundstation.flight.requests import Request, RequestKind

HELP = """commands: arm | disarm [force] | takeoff [HEIGHT_M] | engage [override] | disengage |
          land | abort | gains KP KD [override] | setpoints OMEGA_STAR V_STAR | status | ready | quit
          (ready: every take-off and engage check; a refused take-off or engage names the failing ones)"""


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--vehicle",
        required=True,
        help="MAVLink connection, e.g. udpin:0.0.0.0:14550, tcp:127.0.0.1:5760, /dev/ttyUSB0,57600",
    )
    p.add_argument("--video", required=True, help="camera: device index, /dev/videoN, file, rtsp/http URL")
    p.add_argument("--config", type=Path, help="configuration TOML (defaults otherwise)")
    p.add_argument("--camera", type=Path, help="camera calibration TOML (camera.file)")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], help="driver (link.autopilot)")
    add_common(p)
    p.add_argument("--no-web", action="store_true", help="no dashboard")
    p.add_argument(
        "--plan", help="'auto' (arm, take off, engage, follow, land) or a plan TOML with a [flight] table"
    )
    p.add_argument("--duration", type=float, help="with --plan: stop after this many seconds")


def _parse(line: str) -> Request | str | None:
    words = line.split()
    if not words:
        return None
    w, args = words[0].lower(), words[1:]
    try:
        if w in ("arm", "disengage", "land", "abort"):
            return Request(RequestKind(w), source="terminal")
        if w == "disarm":
            return Request(RequestKind.DISARM, override="force" in args, source="terminal")
        if w == "takeoff":
            return Request(
                RequestKind.TAKEOFF, {"height_m": float(args[0])} if args else {}, source="terminal"
            )
        if w == "engage":
            return Request(RequestKind.ENGAGE, override="override" in args, source="terminal")
        if w == "gains":
            return Request(
                RequestKind.SET_GAINS,
                {"kp": float(args[0]), "kd": float(args[1])},
                override="override" in args,
                source="terminal",
            )
        if w == "setpoints":
            return Request(
                RequestKind.SET_SETPOINTS,
                {"omega_star": float(args[0]), "v_star_mps": float(args[1])},
                source="terminal",
            )
    except (IndexError, ValueError):
        return f"bad arguments for {w!r}\n{HELP}"
    if w in ("status", "ready", "quit", "help"):
        return w
    return f"unknown command {w!r}\n{HELP}"


def readiness_text(what: str, checks: Readiness) -> str:
    """``engage: not ready`` and one line per check (the same checks the supervisor refuses with)."""
    head = f"{what}: {'not ready' if blocking(checks) else 'ready'}"
    return "\n".join([head, *(f"  [{'ok' if c.ok else 'NO'}] {c.text()}" for c in checks)])


def _terminal(app: object, stop: threading.Event) -> None:
    print(HELP, flush=True)
    for line in sys.stdin:
        cmd = _parse(line)
        if cmd is None:
            continue
        if cmd == "quit":
            stop.set()
            return
        if cmd == "help":
            print(HELP)
        elif cmd == "status":
            s = app.snapshot()  # type: ignore[attr-defined]
            if s is not None:
                est = s.estimate
                mode = s.vehicle_mode.value if s.vehicle_mode else "-"
                d = f"{est.d_m:.2f} m" if est is not None and est.valid else (
                    f"— ({est.invalid_reason})" if est is not None else "—")
                print(
                    f"{s.state.value} ({s.state_reason}); mode {mode}"
                    f", armed {s.armed}; d {d}; "
                    f"heartbeat {s.link.heartbeat_age_s:.1f} s; video {s.video.fps:.1f} fps"
                )
        elif cmd == "ready":
            s = app.snapshot()  # type: ignore[attr-defined]
            if s is not None:
                print(readiness_text("take-off", s.takeoff_ready))
                print(readiness_text("engage", s.engage_ready), flush=True)
        elif isinstance(cmd, str):
            print(cmd)
        else:
            res = app.request(cmd)  # type: ignore[attr-defined]
            print(("ok: " if res.accepted else "refused: ") + res.reason, flush=True)


def run(args: argparse.Namespace) -> int:
    from drivers.clock import MonotonicClock
    from groundstation.cli.session import FlightRun, open_app
    from groundstation.ports import LinkError, VideoLost

    overrides = list(args.overrides)
    if args.camera:
        overrides.append(f"camera.file={json.dumps(str(args.camera))}")
    if args.autopilot:
        overrides.append(f"link.autopilot={args.autopilot}")
    overrides += forward_overrides(args)
    cfg = load_config(args.config, overrides)
    plan = None
    if args.plan:
        if args.plan != "auto":
            plan_cfg = load_config(Path(args.plan), [])
            plan = Plan(plan_cfg.flight)
        else:
            plan = Plan(cfg.flight)
    raise_priority()
    clock = MonotonicClock()
    log_dir = run_dir(args.log_dir, "flight", cfg)
    video_src: str | int = int(args.video) if args.video.isdigit() else args.video
    app = open_app(cfg, args.vehicle, video_src, clock, log_dir=log_dir)
    try:
        app.connect(cfg.link.connect_timeout_s)
    except (LinkError, VideoLost, OSError) as exc:
        print(f"cannot connect: {exc}", file=sys.stderr)
        app.stop()
        return ExitCode.NO_LINK
    app.start()
    stop = threading.Event()
    old = signal.signal(signal.SIGINT, lambda *_: stop.set())
    dash = None
    try:
        stop.wait(3.0)  # let rates, clock sync and video settle before the report
        if plan is not None and not app.preflight.ok:  # e.g. PX4 before its EKF is aligned
            print(f"pre-flight not ready yet: waiting up to {cfg.flight.preflight_wait_s:g} s",
                  flush=True)
            end = clock.now() + cfg.flight.preflight_wait_s
            while not app.preflight.ok and clock.now() < end and not stop.wait(0.5):
                pass
        print(app.preflight.text(), flush=True)
        if not app.preflight.ok and plan is not None:
            print("pre-flight checks failed: not flying the plan", file=sys.stderr)
            return ExitCode.PREFLIGHT
        if not args.no_web:
            from web import start_dashboard

            host, port = parse_web(args.web, cfg.web.host, cfg.web.port)
            try:
                dash = start_dashboard(app, cfg.web, host, port)
            except ValueError as exc:
                print(f"dashboard: {exc}", file=sys.stderr)
                return ExitCode.USAGE
            print(dashboard_banner(dash), flush=True)
        run_ = FlightRun(app, cfg, "flight", plan=plan)
        if plan is None:
            threading.Thread(target=_terminal, args=(app, stop), daemon=True).start()
            stop.wait()
            return ExitCode.OK
        run_.run_realtime(args.duration or 3600.0, stop)
        return finish_report(run_.report(), log_dir, args.report)
    finally:
        signal.signal(signal.SIGINT, old)
        if app.fsm.state in AIRBORNE and app.fsm.state is not FlightState.LANDING:
            # leaving while airborne: hand the vehicle to LAND rather than to GUID_TIMEOUT's hold
            res = app.request(Request(RequestKind.LAND, source="exit"))
            print(f"leaving while airborne: LAND {'requested' if res.accepted else 'refused: ' + res.reason}")
            threading.Event().wait(1.0)
        if dash is not None:
            dash.stop()
        app.stop()
