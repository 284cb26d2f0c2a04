"""The fault-injection campaign (issue 12 §8), shared by benchmarks/bench_faults.py and the quick
test: each case is a short real-time flight on the simulator in its own process, the ground station
here, through the UDP fault proxy (its own process, :mod:`drivers.faults.udp`) and, for the video
cases, the MJPEG relay (:mod:`drivers.faults.video`) or the simulator's scripted camera faults. The
kill -9 cases run the ground station as a process (``groundstation sim``) and read its log after.
"""

from __future__ import annotations

import json
import os
import random
import resource
import signal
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
        recs = read_signals(log_dir / _only_child(log_dir)) if _only_child(log_dir) else read_signals(log_dir)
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


def _only_child(folder: Path) -> str | None:
    subs = [p for p in folder.iterdir() if p.is_dir()] if folder.is_dir() else []
    return subs[0].name if len(subs) == 1 else None


# --- disk full -----------------------------------------------------------------------------------


def run_disk_full(follow_s: float, log_root: Path, size_mb: int = 12) -> Outcome:
    """The flight log on a small tmpfs (as root) or under RLIMIT_FSIZE: the disk fills in flight."""
    case = Case("disk full", must_complete=True)
    if os.geteuid() == 0:
        mnt = Path(tempfile.mkdtemp(prefix="fault-tmpfs-", dir=log_root))
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(mnt)], check=True)
        try:
            out = run_flight(case, follow_s, log_root, log_dir=mnt, extra=["flight.log_min_free_mb=4"])
            out.name = f"disk full (tmpfs {size_mb} MB)"
        finally:
            subprocess.run(["umount", "-l", str(mnt)], check=False)
        return out
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (size_mb << 20, hard))
    try:
        out = run_flight(case, follow_s, log_root)
        out.name = f"file size limit (RLIMIT_FSIZE {size_mb} MB)"
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    return out


# --- kill -9 -------------------------------------------------------------------------------------


def kill9_once(log_root: Path, at_s: float, follow_s: float = 30.0) -> dict[str, Any]:
    """``groundstation sim`` as a process, SIGKILL ``at_s`` after its log's first record; how far
    the log reads."""
    base = Path(tempfile.mkdtemp(prefix="kill9-", dir=log_root))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation.cli", "sim", "--scenario", SCENARIO, "--headless",
         "--log-dir", str(base), "--set", f"flight.follow_time_s={follow_s}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT, env=env, start_new_session=True)
    try:
        started = _wait_log_start(base, proc, 60.0)
        time.sleep(at_s)
        t_kill, wall_kill = time.monotonic(), time.time()
        alive = proc.poll() is None
        if alive:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10.0)
    finally:
        time.sleep(0.5)
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the simulator child, if it has not stopped itself
        except ProcessLookupError:
            pass
    res: dict[str, Any] = {"at_s": at_s, "alive_at_kill": alive, "log_started": started}
    folder = base / (_only_child(base) or "")
    try:
        recs = read_signals(folder)
        ts = [r["t"] for r in recs if isinstance(r.get("t"), int | float)]
        res["signals"] = len(recs)
        res["signals_gap_s"] = t_kill - max(ts) if ts else None
    except OSError as exc:
        res["error"] = f"signals.jsonl: {exc}"
    try:
        res["tlog_gap_s"] = wall_kill - last_tlog_time(folder / "flight.tlog")
    except (OSError, ValueError) as exc:
        res["error"] = f"flight.tlog: {exc}"
    gaps = [g for g in (res.get("signals_gap_s"), res.get("tlog_gap_s")) if g is not None]
    res["gap_s"] = max(gaps) if len(gaps) == 2 else None
    res["ok"] = alive and started and "error" not in res and res["gap_s"] is not None and res["gap_s"] <= 1.0
    return res


def _wait_log_start(base: Path, proc: subprocess.Popen[bytes], timeout_s: float) -> bool:
    """Until the flight log has its first record (the flight application started: before, the
    connection's messages wait in memory and are written then)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        child = _only_child(base)
        sig = base / child / "signals.jsonl" if child else None
        if sig is not None and sig.exists() and sig.stat().st_size > 0:
            return True
        time.sleep(0.05)
    return False


def last_tlog_time(path: Path) -> float:
    """Unix time of the last whole message of a tlog, read with pymavlink (as mavlogdump does)."""
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    last = None
    while True:
        m = mlog.recv_match()
        if m is None:
            break
        if m.get_type() != "BAD_DATA":
            last = float(m._timestamp)
    mlog.close()
    if last is None:
        raise ValueError("no message in the tlog")
    return last


def kill9_campaign(log_root: Path, n: int, seed: int, lo_s: float = 0.5, hi_s: float = 12.0) -> Outcome:
    """``n`` kills at random times after the log's start (one whose flight had already ended, a
    failsafe on a loaded machine, is run again at a new time, at most twice)."""
    rng = random.Random(seed)
    out = Outcome(f"kill -9 × {n}")
    results = []
    for _ in range(n):
        for _attempt in range(3):
            r = kill9_once(log_root, rng.uniform(lo_s, hi_s))
            if r["alive_at_kill"]:
                break
        results.append(r)
    gaps = sorted(r["gap_s"] for r in results if r.get("gap_s") is not None)
    bad = [r for r in results if not r["ok"]]
    out.detail["runs"] = results
    out.failsafe = "n/a (process killed)"
    out.records_lost = (f"≤ {gaps[-1]:.2f} s before the kill (median {gaps[len(gaps) // 2]:.2f} s)"
                        if gaps else "?")
    out.outcome = f"{n - len(bad)}/{n} logs readable to ≤ 1 s before the kill"
    for r in bad:
        out.fail(f"kill at {r['at_s']:.1f} s: {r}")
    return out
