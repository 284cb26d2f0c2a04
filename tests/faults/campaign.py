"""The fault-injection campaign (issue 12 §8), shared by benchmarks/bench_faults.py and the quick
test: each case is a short real-time flight on the simulator in its own process, the ground station
here, through the UDP fault proxy (its own process, :mod:`drivers.faults.udp`) and, for the video
cases, the MJPEG relay (:mod:`drivers.faults.video`) or the simulator's scripted camera faults. The
kill -9 cases run the ground station as a process (``groundstation sim``) and read its log after.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.faults.udp import ProxySpec
from drivers.faults.video import VideoFaultRelay
from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_scenario
from groundstation.flight.fsm import FlightState
from groundstation.logs.recorder import read_signals

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = "flat"
FAULT_AT_S = 2.0
"""episodic faults start this long after the flight enters FOLLOWING"""


@dataclass
class Case:
    name: str
    spec: ProxySpec = field(default_factory=ProxySpec)
    video: str | None = None
    """relay fault: corrupt / resize"""
    camera: str | None = None
    """simulator camera fault: freeze / black / stall (a dropout)"""
    start: str = "following"
    """when the episodic faults start: "following" (+ FAULT_AT_S) or "connected" (at once)"""
    must_complete: bool = True
    """the flight must end COMPLETED (else only: no crash, nothing invalid, no silent loss)"""
    duration_s: float = 2.0


@dataclass
class Outcome:
    name: str
    crash: bool = False
    failsafe: str = "none"
    reaction_s: float | None = None
    records_lost: str = "0"
    outcome: str = ""
    ok: bool = True
    problems: list[str] = field(default_factory=list)
    detail: dict[str, Any] = field(default_factory=dict)

    def fail(self, why: str) -> None:
        self.ok = False
        self.problems.append(why)


# --- the UDP proxy as a process ------------------------------------------------------------------


class ProxyProcess:
    def __init__(self, upstream_url: str, spec: ProxySpec) -> None:
        host, port = upstream_url.split(":")[-2:]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "drivers.faults.udp", "--upstream", f"{host}:{port}",
             "--spec", json.dumps(spec.__dict__)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT, env=env)
        assert self.proc.stdout is not None and self.proc.stdin is not None
        line = self.proc.stdout.readline()
        if not line.startswith("READY "):
            self.proc.kill()
            raise RuntimeError(f"the fault proxy did not start: {line!r}")
        self.url = f"udpout:127.0.0.1:{json.loads(line[6:])['port']}"

    def start_faults(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write("start\n")
        self.proc.stdin.flush()

    def stop(self) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            out, _ = self.proc.communicate(timeout=10.0)  # closes stdin: the proxy reports and exits
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return {}
        for line in out.splitlines():
            if line.startswith("STATS "):
                return dict(json.loads(line[6:]))
        return {}


# --- one flight ----------------------------------------------------------------------------------


def flight_config(follow_s: float, extra: list[str] | None = None) -> Any:
    return load_scenario(SCENARIO, [f"flight.follow_time_s={follow_s}", *(extra or [])])


def run_flight(case: Case, follow_s: float, log_root: Path, camera_at_sim_s: float = 0.0,
               log_dir: Path | None = None, extra: list[str] | None = None) -> Outcome:
    out = Outcome(case.name)
    overrides = list(extra or [])
    if case.camera in ("freeze", "black"):
        overrides += [f"sim.camera.faults=[{{kind='{case.camera}', t_s={camera_at_sim_s}, "
                      f"duration_s={case.duration_s}}}]"]
    elif case.camera == "stall":
        overrides += [f"sim.camera.dropouts=[{{t_s={camera_at_sim_s}, duration_s={case.duration_s}}}]"]
    cfg = flight_config(follow_s, overrides)
    log_dir = log_dir or Path(tempfile.mkdtemp(prefix="fault-", dir=log_root))
    parts: dict[str, Any] = {}
    seen: dict[str, float] = {}
    started = threading.Event()

    def start_faults() -> None:
        if started.is_set():
            return
        started.set()
        seen["start"] = time.monotonic()
        parts["proxy"].start_faults()
        if "relay" in parts:
            parts["relay"].start_faults()

    def via(link: Any, video: Any) -> tuple[Any, Any]:
        parts["proxy"] = ProxyProcess(link, case.spec)
        if case.video:
            parts["relay"] = VideoFaultRelay(video, case.video, at_s=FAULT_AT_S, duration_s=case.duration_s,
                                             seed=case.spec.seed).start()
            video = parts["relay"].url
        return parts["proxy"].url, video

    def on_ready(app: Any) -> None:
        if case.start == "connected":
            start_faults()

    def on_tick(app: Any) -> None:
        now = time.monotonic()
        if app.fsm.state not in (FlightState.DISCONNECTED, FlightState.CONNECTED, FlightState.READY):
            seen.setdefault("armed", now)  # armed or beyond
        if app.fsm.state is FlightState.FOLLOWING:
            seen.setdefault("following", now)
            if now - seen["following"] >= (0.0 if case.camera else FAULT_AT_S) - 1e-9:
                start_faults()
        c = app.link.health()
        for key, n in (("second_autopilot", c.counters.get("second_autopilot", 0)),
                       ("spoofed_source", c.counters.get("spoofed_source", 0)),
                       ("reboot", c.reboots_detected)):
            if n and key not in seen:
                seen[key] = now
        fl = app.flight_log.health() if app.flight_log is not None else None
        if fl is not None and fl.write_errors and "log_error" not in seen:
            seen["log_error"] = now

    run = sim = None
    rep: dict[str, Any] = {}
    try:
        rep, run, sim = fly_sim(cfg, lockstep=False, log_dir=log_dir, scenario=case.name, on_ready=on_ready,
                                on_tick=on_tick, via=via)
    except Exception as exc:  # noqa: BLE001 - a crash is what this campaign looks for
        out.crash = True
        out.fail(f"crash: {exc!r}")
        out.detail["traceback"] = traceback.format_exc()
    finally:
        history = list(sim.child.history()) if sim is not None and sim.child is not None else []
        if sim is not None and sim.child is not None:
            out.detail["sim_status"] = sim.child.status
        t_start = run.app.t_start_s if run is not None else 0.0
        failsafes = list(run.app.supervisor.failsafes) if run is not None else []
        try:
            close_run(run, sim)
        finally:
            stats = parts["proxy"].stop() if "proxy" in parts else {}
            if "relay" in parts:
                parts["relay"].stop()
    _judge(out, case, rep, stats, parts.get("relay"), seen, failsafes, history, camera_at_sim_s, log_dir,
           t_start)
    return out


def _onset(case: Case, stats: dict[str, Any], relay: Any, seen: dict[str, float], history: list[Any],
           camera_at_sim_s: float) -> float | None:
    if case.camera:
        for h in history:
            if h.truth.t_s >= camera_at_sim_s:
                return float(h.t_mono_s)
        return None
    if relay is not None:
        return relay.t_onset
    ev = stats.get("events") or {}
    if ev:
        return float(min(ev.values()))
    return seen.get("log_error", seen.get("start"))


def _judge(out: Outcome, case: Case, rep: dict[str, Any], stats: dict[str, Any], relay: Any,
           seen: dict[str, float], failsafes: list[Any], history: list[Any], camera_at_sim_s: float,
           log_dir: Path, t_start: float) -> None:
    onset = _onset(case, stats, relay, seen, history, camera_at_sim_s)
    out.detail.update(proxy=stats, onset=onset, seen=seen, exit=rep.get("exit_reason"))
    if stats.get("targets_invalid"):
        out.fail(f"{stats['targets_invalid']} invalid attitude targets on the wire: "
                 f"{stats['invalid_examples']}")
    if stats.get("ground_bad_bytes"):
        out.fail(f"{stats['ground_bad_bytes']} bytes from the ground station are no valid MAVLink")
    if not stats and not out.crash:
        out.fail("no proxy statistics")
    after = [f for f in failsafes if onset is not None and f.t_s >= onset - 0.05]
    if onset is None and failsafes:
        f = failsafes[0]
        out.failsafe = f"(fault not reached: {f.kind.value} before it)"
        out.fail("the fault was not injected: the flight ended before")
    if after:
        f = after[0]
        out.failsafe = f"{f.kind.value} → {f.action}"
        out.reaction_s = f.t_s - onset if onset is not None else None
    for key, label in (("reboot", "reboot detected"), ("second_autopilot", "second autopilot counted"),
                       ("spoofed_source", "spoof refused")):
        if key in seen and onset is not None and seen[key] >= onset - 0.05:
            if out.failsafe == "none":
                out.failsafe = label
                out.reaction_s = seen[key] - onset
            else:
                out.failsafe += f"; {label}"
    fl = rep.get("flight_log") or {}
    lost = fl.get("records_dropped", 0) + fl.get("records_not_written", 0)
    errors = fl.get("write_errors", 0)
    out.records_lost = f"{lost}" + (f" (+{errors} write errors, counted)" if errors else "")
    if lost:
        out.fail(f"{lost} records lost")
    if rep and errors and fl.get("ok", True):
        out.fail("write errors but the log health says ok (silent loss)")
    try:
        recs = read_signals(log_dir / only_child(log_dir)) if only_child(log_dir) else read_signals(log_dir)
        out.detail["signals"] = len(recs)
        lags = sorted(r["sample"]["t_recv_s"] - r["sample"]["t_meas_s"] for r in recs
                      if r.get("type") == "sample" and r["sample"].get("stype") == "attitude")
        if lags:
            out.detail["attitude_lag_s"] = (lags[len(lags) // 2], lags[-1])
    except OSError as exc:
        out.fail(f"log unreadable: {exc}")
        recs = []
    if "log_error" in seen and recs:
        last = max(r["t"] for r in recs if "t" in r)
        gap = seen["log_error"] - last
        out.detail["log_gap_s"] = gap
        if gap > 1.0:
            out.fail(f"the log ends {gap:.2f} s before the disk filled")
    ex = rep.get("exit_reason")
    mut = sum((stats.get("mutated") or {}).values())
    bits = [f"exit {ex}" if ex else "no report"]
    if rep.get("collided"):
        bits.append("COLLIDED")
        out.fail("collision")
    if mut:
        bits.append(f"{mut} mutated frames injected")
    for key, label in (("lost", "lost"), ("duplicated", "dup"), ("reordered", "reord"),
                       ("burst_dropped", "in bursts")):
        if stats.get(key):
            bits.append(f"{stats[key]} {label}")
    if stats.get("targets") is not None:
        bits.append(f"{stats['targets']} targets checked, {stats.get('targets_invalid', 0)} invalid")
    if relay is not None:
        bits.append(f"{relay.faulty} JPEGs broken")
    out.outcome = ", ".join(bits)
    if case.must_complete and ex != "completed":
        out.fail(f"the flight did not complete ({ex})")
    out.detail["t_start"] = t_start
    if "following" in seen:
        after_f = [h for h in history if h.t_mono_s >= seen["following"]]
        if after_f:
            out.detail["following_sim_t"] = float(after_f[0].truth.t_s)


def only_child(folder: Path) -> str | None:
    subs = [p for p in folder.iterdir() if p.is_dir()] if folder.is_dir() else []
    return subs[0].name if len(subs) == 1 else None
