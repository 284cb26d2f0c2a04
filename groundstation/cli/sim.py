"""Fly a scenario on the built-in simulator, over real MAVLink and video (or in lockstep)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from groundstation.cli.exits import ExitCode
from groundstation.cli.session import close_run, fly_sim
from groundstation.config import Config, load_scenario
from groundstation.flight.types import ExitReason
from groundstation.logs.storage import check_log_dir

OK_EXITS = {ExitReason.COMPLETED.value}


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--forward", action="append", default=[], metavar="URL",
                   help="a second ground station on the vehicle's link (repeatable): "
                        "udpout:127.0.0.1:14551 for QGroundControl, tcpin:0.0.0.0:5763, ... "
                        "(link.forward; ArduPilot only)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value (dotted key), repeatable")
    p.add_argument("--log-dir", type=Path, help="write the flight log into a new folder under DIR")
    p.add_argument("--report", type=Path, help="write the run report (JSON) here")
    p.add_argument("--web", default=None, metavar="HOST:PORT",
                   help="dashboard address (default from config: 127.0.0.1:8080)")
    p.add_argument("--web-token", nargs="?", action=_RemovedWebToken, help=argparse.SUPPRESS)


class _RemovedWebToken(argparse.Action):
    """``--web-token`` is gone: a secret on the command line shows in ``ps`` and shell history."""

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        parser.error(
            "--web-token was removed (a token on the command line shows in ps and the shell "
            "history): set the environment variable GS_WEB_TOKEN, or name a file with "
            "--set web.token_file=PATH; with neither, a token is made for the run and printed"
        )


def forward_overrides(args: argparse.Namespace) -> list[str]:
    """``--forward URL`` (repeatable) as the ``link.forward`` override; a URL that does not parse
    is a ``ConfigError`` here, before anything starts."""
    from drivers.urls import parse_url
    from groundstation.config import ConfigError

    urls = list(getattr(args, "forward", None) or [])
    for u in urls:
        try:
            parse_url(u)
        except ValueError as exc:
            raise ConfigError(f"link.forward (--forward): {exc}") from exc
    return [f"link.forward={json.dumps(urls)}"] if urls else []


def dashboard_banner(d: Any) -> str:
    """The dashboard's line on the terminal. A token made for this run is shown in the URL (as
    Jupyter does): opening that URL unlocks the browser. A configured one is not repeated."""
    if d.token.generated:
        return f"dashboard: {d.login_url}   (operator token made for this run)"
    return f"dashboard: {d.url}   (operator token from {d.token.source})"


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="configs/scenarios/NAME.toml or a path")
    add_common(p)
    p.add_argument("--headless", action="store_true", help="no dashboard")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: the plan's)")
    p.add_argument("--lockstep", action="store_true",
                   help="one process on the simulated clock (still MAVLink encode/decode)")
    p.add_argument("--seed", type=int, help="simulator seed (sim.seed)")


def raise_priority(increment: int = -10) -> None:
    """Run the flight (and the simulated vehicle, a stand-in for separate hardware) ahead of
    whatever else shares the CPU, e.g. a browser rendering the dashboard without a GPU. Needs the
    privilege to lower niceness; without it the run goes on at normal priority."""
    try:
        os.nice(increment)
    except (PermissionError, OSError) as exc:
        logging.getLogger(__name__).info("could not raise the process priority: %s", exc)


def run_dir(base: Path | None, name: str, cfg: Config | None = None) -> Path | None:
    """A new run folder's path under ``base`` (``--log-dir``), after checking that ``base`` can be
    created and written and has ``flight.log_min_free_mb`` free (a :class:`LogDirError` otherwise:
    exit code 2 with the reason, before anything starts)."""
    if base is None:
        return None
    check_log_dir(base, int(cfg.flight.log_min_free_mb * 1e6) if cfg is not None else 0)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    folder = base / f"{stamp}-{name}"
    k = 1
    while folder.exists():
        folder = base / f"{stamp}-{name}-{k}"
        k += 1
    return folder


def parse_web(text: str | None, cfg_host: str, cfg_port: int) -> tuple[str, int]:
    if not text:
        return cfg_host, cfg_port
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise SystemExit(f"--web: expected HOST:PORT, got {text!r}")
    return host, int(port)


def summary_text(rep: dict) -> str:
    def f(v: object, fmt: str = ".3f") -> str:
        return "-" if v is None else format(v, fmt) if isinstance(v, float) else str(v)

    lines = [
        f"scenario {rep['scenario']}: exit {rep['exit_reason']}, collided {rep['collided']}",
        f"  d* expected {f(rep['d_star_m'])} m (nominal {f(rep.get('d_star_nominal_m'))} m, window tilt "
        f"{f(rep['window_tilt_deg'], '.1f')}°), final mean d {f(rep['d_final_mean_m'])} m, "
        f"rel. error {f(rep['d_final_rel_error'], '+.3f')}",
        f"  min clearance {f(rep.get('min_clearance_following_m'))} m while following "
        f"({f(rep['min_clearance_m'])} m airborne, take-off and landing included), "
        f"RMS error {f(rep['d_rms_error_m'])} m, "
        f"settled after {f(rep['settle_time_s'], '.1f')} s",
        f"  frames {rep['frames_processed']} processed, {rep['frames_dropped']} dropped; loop p50 "
        f"{f(rep['loop_ms_p50'], '.2f')} ms, p99 {f(rep['loop_ms_p99'], '.2f')} ms",
        f"  hover throttle estimated {f(rep.get('hover_throttle_final'))}"
        + (f" (true {f(rep.get('hover_throttle_true'))})" if rep.get("hover_throttle_true") else ""),
        f"  velocity source: {(rep.get('velocity_bias') or {}).get('status', '-')}",
        f"  video latency: {(rep.get('video_latency') or {}).get('text', '-')}",
    ]
    if rep.get("plan_detail") and rep["exit_reason"] != ExitReason.COMPLETED.value:
        lines.append(f"  plan: {rep['plan_detail']}")  # e.g. why take-off or engage was not ready
    fl = rep.get("flight_log")
    if fl and not fl["ok"]:
        lines.append(f"  FLIGHT LOG INCOMPLETE: {fl['write_errors']} write errors, {fl['records_dropped']} "
                     f"records dropped, {fl['records_not_written']} not written; last error: "
                     f"{fl['last_error']}")
    for fs in rep["failsafes"]:
        lines.append(f"  failsafe at {fs['t_s']:.2f} s: {fs['kind']} -> {fs['action']} ({fs['reason']})")
    return "\n".join(lines)


def finish_report(rep: dict, log_dir: Path | None, report_path: Path | None) -> int:
    """Print the summary, write the report JSON; the exit code of the run."""
    if log_dir is not None:
        rep["log_dir"] = str(log_dir)
    print(summary_text(rep), flush=True)
    if report_path:
        report_path.parent.mkdir(parents=True, exist_ok=True)
        report_path.write_text(json.dumps(rep, indent=2))
    if rep["exit_reason"] == ExitReason.INTERRUPTED.value:
        return ExitCode.INTERRUPTED
    return ExitCode.OK if rep["exit_reason"] in OK_EXITS and not rep["collided"] else ExitCode.FAILED


def run(args: argparse.Namespace) -> int:
    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"sim.seed={args.seed}")
    overrides += forward_overrides(args)
    cfg = load_scenario(args.scenario, overrides)
    if not args.lockstep:
        raise_priority()  # inherited by the simulator's process
    log_dir = run_dir(args.log_dir, cfg.name, cfg)
    headless = args.headless or args.lockstep
    dash = {}
    stop = threading.Event()

    def on_ready(app: object) -> None:
        if not args.lockstep:  # let the live checks (rates, clock sync, video) come in
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and not app.preflight.ok:  # type: ignore[attr-defined]
                time.sleep(0.1)
        print(app.preflight.text(), flush=True)  # type: ignore[attr-defined]
        if not headless:
            from web import start_dashboard

            host, port = parse_web(args.web, cfg.web.host, cfg.web.port)
            d = start_dashboard(app, cfg.web, host, port)
            dash["d"] = d
            print(dashboard_banner(d), flush=True)

    old = signal.getsignal(signal.SIGINT)
    if not args.lockstep:
        signal.signal(signal.SIGINT, lambda *_: stop.set())
    run_ = sim = None
    try:
        rep, run_, sim = fly_sim(cfg, lockstep=args.lockstep, log_dir=log_dir, duration_s=args.duration,
                                 scenario=cfg.name, on_ready=on_ready, stop=stop)
        code = finish_report(rep, log_dir, args.report)
        if "d" in dash and not stop.is_set():
            print("flight finished; dashboard still up at", dash["d"].url, "- Ctrl-C to quit", flush=True)
            while not stop.is_set():
                stop.wait(0.5)
        return code
    finally:
        signal.signal(signal.SIGINT, old)
        if "d" in dash:
            dash["d"].stop()
        close_run(run_, sim)
        if log_dir is not None:
            print(f"log: {log_dir}", file=sys.stderr)
