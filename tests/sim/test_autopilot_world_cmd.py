"""`groundstation world`: the simulated vehicle alone in real time, as a real subprocess;
pymavlink's
own mavutil connection (what MAVProxy uses) and OpenCV connect to it as to a real vehicle."""

from __future__ import annotations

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


@pytest.fixture
def world_proc():
    udp, tcp = free_port("udp"), free_port("tcp")
    cmd = [sys.executable, "-m", "groundstation.cli", "world", "--scenario", "flat",
           "--duration", "20", "--video-port", "0", "--mavlink", f"udpin:127.0.0.1:{udp}",
           "--mavlink", f"tcpin:127.0.0.1:{tcp}", "--status-every", "0"]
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
    yield p, lines, udp, tcp
    p.terminate()
    p.wait(timeout=10)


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
