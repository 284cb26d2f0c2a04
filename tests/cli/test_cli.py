"""The field CLI as a user runs it: subprocesses, real sockets, exit codes, a log that survives
``kill -9``."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


def _free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: these tests are about the command line, not the failsafes' timing: the world or simulator process
#: on two busy cores (the other test worker beside it) stalls for half a second now and then
_TOLERANT = ("--set", "failsafe.telemetry_stale_s=2.0", "--set", "failsafe.video_stale_s=1.5")
# the plan's latency excitation before engage (~3.5 s of hover) is tested in
# tests/flight/test_latency_excitation.py; these flights test the command line
_NO_EXCITE = ("--set", "flight.excite_before_engage=false")


def _gs(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "groundstation.cli", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


@pytest.mark.alone  # the world process must keep real time: on busy cores its attitude stamps lag
# and the flow goes `no_attitude` (issue 14 §6), so it runs with the machine to itself
def test_fly_a_plan_against_the_world_command(tmp_path):
    """`groundstation world` is the vehicle; `groundstation fly --plan auto` flies it and reports."""
    mav, vid = _free_port(), _free_port(socket.SOCK_STREAM)
    world = _gs("world", "--scenario", "flat", "--mavlink", f"udpin:127.0.0.1:{mav}",
                "--video-port", str(vid), "--duration", "120")
    try:
        time.sleep(3.0)
        report = tmp_path / "report.json"
        fly = subprocess.run(
            [sys.executable, "-m", "groundstation.cli", "fly", "--vehicle", f"udpout:127.0.0.1:{mav}",
             "--video", f"http://127.0.0.1:{vid}/video.mjpg", "--plan", "auto", "--no-web",
             "--set", "flight.follow_time_s=10", *_TOLERANT, *_NO_EXCITE, "--report", str(report),
             "--log-dir", str(tmp_path)],
            cwd=ROOT, capture_output=True, text=True, timeout=240)
        out = fly.stdout + fly.stderr
        assert "pre-flight checks:" in out and "=> READY" in out, out
        assert fly.returncode == 0, out
        rep = json.loads(report.read_text())
        assert rep["exit_reason"] == "completed" and rep["following_s"] >= 10.0
        assert rep["collided"] is None  # no truth on a "real" vehicle
        assert rep["frames_processed"] > 300
    finally:
        world.send_signal(signal.SIGTERM)
        world.wait(20)


def test_bad_configuration_is_exit_code_2():
    p = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "--scenario", "flat",
                        "--lockstep", "--set", "control.kpp=3"], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and "unknown key 'control.kpp'" in p.stderr
    p = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "--scenario", "nowhere"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "unknown scenario" in p.stderr


def test_web_token_on_the_command_line_is_refused():
    """A secret in argv shows in ps and the shell history: the flag is gone, the message says
    where the token goes instead."""
    for cmd in ("sim", "fly"):
        p = subprocess.run([sys.executable, "-m", "groundstation.cli", cmd, "--scenario", "flat",
                            "--web-token", "s3cret"], cwd=ROOT, capture_output=True, text=True,
                           timeout=120)
        assert p.returncode == 2 and "GS_WEB_TOKEN" in p.stderr and "web.token_file" in p.stderr


def _wait_following(log_dir: Path, timeout_s: float = 120.0) -> Path:
    """The run folder once its flight has reached FOLLOWING."""
    from groundstation.logs.recorder import read_signals

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        time.sleep(1.0)
        runs = [p for p in log_dir.iterdir() if (p / "signals.jsonl").exists()]
        if runs and any(r.get("type") == "transition" and r.get("new") == "FOLLOWING"
                        for r in read_signals(runs[0])):
            return runs[0]
    raise AssertionError("the flight did not reach FOLLOWING")


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[0] != "Z"


def test_ctrl_c_mid_flight_stops_in_order(tmp_path):
    """Ctrl-C at the terminal (SIGINT to the whole foreground process group) reaches the ground
    station only: it ends the flight as interrupted (exit 130), prints its summary, and stops the
    video, the link and then the simulator's process -- which must not have died first."""
    sim = _gs("sim", "--scenario", "flat", "--headless", *_TOLERANT, *_NO_EXCITE, "--log-dir", str(tmp_path),
              start_new_session=True)
    try:
        folder = _wait_following(tmp_path)
        kids = _children(sim.pid)
        assert kids, "the simulator runs in a child process"
        os.killpg(sim.pid, signal.SIGINT)
        out, _ = sim.communicate(timeout=60)
    finally:
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGKILL)
    assert sim.returncode == 130, out
    assert "exit interrupted" in out, out
    assert "lost" not in out, out  # neither video nor link went before the ground station stopped
    assert not any(_alive(k) for k in kids)
    assert (folder / "config.toml").exists() and (folder / "flight.tlog").stat().st_size > 0


def test_kill_9_mid_flight_leaves_a_readable_log(tmp_path):
    from pymavlink import mavutil

    from groundstation.logs.recorder import read_frames, read_signals

    sim = _gs("sim", "--scenario", "flat", "--headless", *_TOLERANT, *_NO_EXCITE, "--log-dir", str(tmp_path),
              "--web", "127.0.0.1:0", start_new_session=True)
    try:
        folder = _wait_following(tmp_path)
        time.sleep(3.0)
        kids = _children(sim.pid)
        os.kill(sim.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        sim.wait(10)
        # the simulator's process sees its stdin close and stops: it never outlives the station
        while any(_alive(k) for k in kids) and time.monotonic() < t_kill + 10.0:
            time.sleep(0.1)
        assert kids and not any(_alive(k) for k in kids)
    finally:
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGKILL)
    recs = read_signals(folder)
    ticks = [r for r in recs if r["type"] == "tick"]
    assert ticks and {"sample", "command", "estimate", "transition"} <= {r["type"] for r in recs}
    frames = read_frames(folder)
    cap = cv2.VideoCapture(str(folder / "video.mkv"))
    n = 0
    while cap.read()[0]:
        n += 1
    # up to the last second: at most ~1 s of frames (25) missing from the video and the index
    assert len(frames) > 100 and n >= len(frames) - 30
    m = mavutil.mavlink_connection(str(folder / "flight.tlog"))
    count = 0
    while m.recv_match() is not None:
        count += 1
    assert count > 500
    # flushed at least once a second: the last record is less than ~1.5 s older than the kill
    # (records are stamped on the monotonic clock, the same for every process of the machine)
    assert 0.0 <= t_kill - recs[-1]["t"] < 1.5


def test_terminal_ready_command_lists_every_check():
    """`ready` in `groundstation fly`'s terminal: the checks the supervisor refuses with."""
    from groundstation.cli.fly import _parse, readiness_text
    from groundstation.config import load_config
    from groundstation.core.types import FlightMode, VehicleStatus
    from groundstation.flight.fsm import FlightState
    from groundstation.flight.readiness import engage_readiness
    from groundstation.flight.records import Setpoints
    from groundstation.flight.types import Observations

    assert _parse("ready") == "ready"
    cfg = load_config()
    c = cfg.control
    obs = Observations(t_s=1.0, status=VehicleStatus(1.0, FlightMode.GUIDED, True, 0, 3),
                       heartbeat_age_s=0.2, message_age_s=0.02, telemetry_age_s=0.05,
                       frame_age_s=0.04, valid_flow_age_s=0.04, height_m=1.0, clearance_m=1.0,
                       lyapunov=0.0, preflight_ok=True,
                       flow_valid_for_s=0.4, estimate_valid=True)
    sp = Setpoints(c.kp, c.kd, c.omega_star, c.v_star_mps)
    text = readiness_text("engage", engage_readiness(FlightState.HOVER, obs, sp, cfg))
    lines = text.splitlines()
    assert lines[0] == "engage: not ready" and len(lines) == 9
    assert "  [NO] flow: usable for 0.40 s of the 1 s needed" in lines
    assert sum(line.startswith("  [ok] ") for line in lines) == 7
