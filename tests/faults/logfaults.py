"""The campaign's faults of the flight log (issue 12 §8): the disk filling in flight, and the ground
station killed with SIGKILL (``groundstation sim`` as a process) and its log read back."""

from __future__ import annotations

import os
import random
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from groundstation.logs.recorder import read_signals
from tests.faults.campaign import ROOT, SCENARIO, Case, Outcome, only_child, run_flight

# --- disk full -----------------------------------------------------------------------------------


def run_disk_full(follow_s: float, log_root: Path, size_mb: int = 12) -> Outcome:
    """The flight log on a small tmpfs (as root) or under RLIMIT_FSIZE: the disk fills in flight."""
    case = Case("disk full", must_complete=True)
    mnt = Path(tempfile.mkdtemp(prefix="fault-tmpfs-", dir=log_root))
    # root in a container without CAP_SYS_ADMIN cannot mount: the file size limit then
    if os.geteuid() == 0 and subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(mnt)],
            capture_output=True).returncode == 0:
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
    folder = base / (only_child(base) or "")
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
        child = only_child(base)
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
