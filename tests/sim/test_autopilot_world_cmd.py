"""`groundstation world`: the simulated vehicle alone in real time, as a real subprocess;
pymavlink's
own mavutil connection (what MAVProxy uses) and OpenCV connect to it as to a real vehicle."""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[2]


def free_port(kind: str) -> int:
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if kind == "udp" else socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@contextlib.contextmanager
def world(*extra: str, duration_s: float = 20.0):
    """`groundstation world` as a subprocess, up to its "video:" line: (proc, lines, udp, tcp)."""
    udp, tcp = free_port("udp"), free_port("tcp")
    cmd = [sys.executable, "-m", "groundstation.cli", "world", "--scenario", "flat",
           "--duration", str(duration_s), "--video-port", "0", "--mavlink",
           f"udpin:127.0.0.1:{udp}", "--mavlink", f"tcpin:127.0.0.1:{tcp}", "--status-every", "0",
           *extra]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env)
    lines = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any(line.startswith("video:") for line in lines):
        line = p.stdout.readline()
        if not line:
            break
        lines.append(line.strip())
    try:
        yield p, lines, udp, tcp
    finally:
        p.terminate()
        p.wait(timeout=10)


@pytest.fixture
def world_proc():
    with world() as w:
        yield w


def test_world_prints_endpoints_and_serves_mavlink_and_video(world_proc):
    p, lines, udp, tcp = world_proc
    text = "\n".join(lines)
    assert f"udpin:127.0.0.1:{udp}" in text and f"ground station: udpout:127.0.0.1:{udp}" in text
    assert f"tcp:127.0.0.1:{tcp}" in text
    video = re.search(r"video: (\S+)", text).group(1)
    for url in (f"udpout:127.0.0.1:{udp}", f"tcp:127.0.0.1:{tcp}"):
        m = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        m.mav.heartbeat_send(6, 8, 0, 0, 4)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb is not None and hb.autopilot == 3 and hb.type == 2, url
        m.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
        pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert pv is not None and pv.param_value == pytest.approx(3.0)
        m.close()
    cap = cv2.VideoCapture(video)
    try:
        ok, img = cap.read()
        assert ok and img.shape[:2] == (240, 320)
    finally:
        cap.release()
    assert p.poll() is None  # still running


def test_world_rejects_a_bad_endpoint_and_unknown_keys():
    base = [sys.executable, "-m", "groundstation.cli", "world", "--scenario", "flat",
            "--duration", "1", "--video-port", "0"]
    r = subprocess.run(base + ["--mavlink", "tcp:127.0.0.1:1"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "udpout:, udpin: or tcpin:" in r.stderr
    r = subprocess.run(base + ["--set", "sim.autopilot.nope=1"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "sim.autopilot.nope" in r.stderr


class _Gcs:
    """pymavlink against the real process: targets at 20 Hz, the newest climb rate and mode."""

    def __init__(self, url: str):
        self.m = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.vz_up = 0.0
        self.hb = None
        self._next_target = 0.0

    def pump(self, duration_s: float, thrust: float | None = None) -> list[float]:
        """Receive for ``duration_s`` (sending level targets at ``thrust`` unless None); the
        climb rates (LOCAL_POSITION_NED, m/s up) received meanwhile."""
        out = []
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            now = time.monotonic()
            if thrust is not None and now >= self._next_target:
                self._next_target = now + 0.05
                self.m.mav.set_attitude_target_send(0, 1, 1, 0b111, [1.0, 0.0, 0.0, 0.0],
                                                    0, 0, 0, thrust)
            msg = self.m.recv_match(blocking=True, timeout=0.02)
            if msg is None:
                continue
            if msg.get_type() == "LOCAL_POSITION_NED":
                self.vz_up = -float(msg.vz)
                out.append(self.vz_up)
            elif msg.get_type() == "HEARTBEAT":
                self.hb = msg
        return out

    def set_param(self, name: str, value: float, thrust: float | None) -> float | None:
        self.m.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            self.pump(0.05, thrust)
            pv = self.m.messages.get("PARAM_VALUE")
            if pv is not None and pv.param_id == name and pv.param_value == value:
                return float(pv.param_value)
        return None


def test_world_guided_nogps_contract_over_udp():
    # the two SITL contract checks the emulator failed, against the real process in real time:
    # GUID_OPTIONS cleared in flight -> thrust 0.5 holds within 4 s; GUID_TIMEOUT -> a hold
    with world("--set", "sim.autopilot.guid_timeout_s=1.0", "--set", "sim.autopilot.spool_up_s=0.5",
               "--set", "sim.camera.rate_hz=1", duration_s=40.0) as (p, _lines, udp, _tcp):
        g = _Gcs(f"udpout:127.0.0.1:{udp}")
        try:
            g.m.mav.heartbeat_send(6, 8, 0, 0, 4)
            assert g.m.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
            g.m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000,
                                      0, 0, 0, 0, 0)
            g.pump(2.5)  # the estimator gets ready (2 s of vehicle time)
            g.m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 20,
                                      0, 0, 0, 0, 0)
            assert g.set_param("GUID_OPTIONS", 8.0, None) == 8.0
            g.m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                      0, 0, 0, 0, 0, 0)
            g.pump(3.5, thrust=0.5)  # thrust-as-thrust, well above hover: climbing fast
            vz0 = g.vz_up
            assert vz0 > 4.0, vz0
            assert g.set_param("GUID_OPTIONS", 0.0, 0.5) == 0.0
            trace = g.pump(4.0, thrust=0.5)
            assert trace and abs(trace[-1]) < 0.3, (vz0, trace[::5])
            assert g.set_param("GUID_OPTIONS", 8.0, 0.5) == 8.0
            g.pump(1.0, thrust=0.45)  # thrust mode again: climbing when the targets stop
            v_stop = g.vz_up
            assert v_stop > 0.5, v_stop
            trace = g.pump(4.0)  # no targets: GUID_TIMEOUT (1 s), then its own hold
            assert min(trace) > -0.3, trace[::5]  # no sinking after the brake
            assert max(abs(v) for v in trace[-20:]) < 0.3, trace[::5]  # the last second
            assert g.hb is not None and g.hb.custom_mode == 20
            assert g.hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            assert p.poll() is None
        finally:
            g.m.close()
