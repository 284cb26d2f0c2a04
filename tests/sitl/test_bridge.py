"""The backend on real loopback sockets, driven by a fake SITL that speaks the exact protocol:
lock-step replies, resends, restarts, bad datagrams, 32 channels, pacing, the MJPEG camera, and the
backend as a child process."""

from __future__ import annotations

import socket
import time
import urllib.request

import cv2
import numpy as np
import pytest

from drivers.sitl.bridge import BridgeOptions, JsonBridge
from drivers.sitl.protocol import build_servo_packet, parse_like_sitl
from drivers.sitl.remote import BridgeProcess, BridgeProcessOptions
from groundstation.config import load_scenario

IDLE16 = [1000] * 16


@pytest.fixture(scope="module")
def cfg():
    return load_scenario("paper-experiment")


class FakeSitl:
    """SITL's side: send from an ephemeral port, wait for the reply, parse it like SIM_JSON."""

    def __init__(self, port: int) -> None:
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(5.0)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def frame(self, n: int, pwm=IDLE16, rate: int = 1200) -> dict:
        self.send(build_servo_packet(n, pwm, rate))
        data, _ = self.sock.recvfrom(65000)
        return parse_like_sitl(data)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def bridge(cfg):
    b = JsonBridge(cfg, BridgeOptions(udp_port=0, pace=False, warm_up=False))
    b.start()
    sitl = FakeSitl(b.udp_port)
    yield b, sitl
    sitl.close()
    b.stop()


def test_lockstep_replies_advance_one_tick_per_frame(bridge):
    b, sitl = bridge
    t = [sitl.frame(n)["timestamp"] for n in range(5)]
    dt = 1.0 / 1200.0
    assert t == pytest.approx([dt * k for k in range(1, 6)])
    st = b.status()
    assert st["steps"] == 5 and st["replies"] == 5 and st["channels"] == 16


def test_resent_frame_gets_the_same_reply_without_a_step(bridge):
    b, sitl = bridge
    for n in range(3):
        sitl.frame(n)
    sitl.send(build_servo_packet(3, IDLE16))
    first, _ = sitl.sock.recvfrom(65000)
    sitl.send(build_servo_packet(3, IDLE16))  # SITL resends after ~1 s without a reply
    again, _ = sitl.sock.recvfrom(65000)
    assert again == first
    assert b.physics.steps == 4 and b.status()["resends"] == 1
    assert sitl.frame(4)["timestamp"] == pytest.approx(5 / 1200.0)


def test_restart_resets_the_physics(bridge):
    b, sitl = bridge
    for n in range(100, 700):
        r = sitl.frame(n, [1700] * 4 + [0] * 12)  # climbing
    assert r["position"][2] < 0.0
    r = sitl.frame(0)  # a new SITL starts counting at 0
    assert r["timestamp"] == pytest.approx(1 / 1200.0)
    assert r["position"] == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert r["velocity"] == (0.0, 0.0, 0.0)
    st = b.status()
    assert st["restarts"] == 1 and st["resets"] == 1


def test_bad_datagrams_are_ignored_and_counted(bridge):
    b, sitl = bridge
    sitl.send(b"hello")
    sitl.send(build_servo_packet(0, IDLE16)[:-2])
    r = sitl.frame(0)  # the next good packet is still answered
    assert r["timestamp"] > 0.0
    st = b.status()
    assert st["bad_packets"] == 2 and st["replies"] == 1 and "bytes" in st["last_error"]


def test_32_channel_packets(bridge):
    b, sitl = bridge
    r = sitl.frame(0, [1000] * 32)
    assert r["timestamp"] > 0 and b.status()["channels"] == 32


def test_frame_gap_still_steps_once(bridge):
    b, sitl = bridge
    sitl.frame(0)
    sitl.frame(10)
    st = b.status()
    assert st["gaps"] == 1 and st["frames_missed"] == 9 and b.physics.steps == 2


def test_camera_frames_are_served_as_mjpeg(bridge, cfg):
    b, sitl = bridge
    # 0.3 s of simulated time: frames captured every 40 ms, delivered 80 ms later
    for n in range(360):
        sitl.frame(n)
    deadline = time.monotonic() + 10.0
    while b.counters.frames_published < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    # at most 8 frames are due after 0.3 s (captures at 0, 40, ..., 200 ms + 80 ms latency)
    assert 5 <= b.counters.frames_published <= 8
    cap = cv2.VideoCapture(b.mjpeg_url)  # opens on the newest frame
    try:
        ok, img = cap.read()
    finally:
        cap.release()
    assert ok and img.shape[:2] == (cfg.camera.height_px, cfg.camera.width_px)
    assert 60.0 < float(img.mean()) < 200.0 and float(img.std()) > 5.0  # textured ground
    with urllib.request.urlopen(b.mjpeg_url.replace("video.mjpg", "snapshot.jpg"), timeout=5) as r:
        assert r.headers["Content-Type"] == "image/jpeg" and len(r.read()) > 1000
    truth = b.latest_truth()
    assert truth is not None and truth.truth.landed


def test_pacing_keeps_simulated_time_behind_the_wall_clock(cfg):
    b = JsonBridge(cfg, BridgeOptions(udp_port=0, pace=True, warm_up=False, mjpeg=False))
    b.start()
    sitl = FakeSitl(b.udp_port)
    try:
        t0 = time.monotonic()
        for n in range(600):  # 0.5 s of simulated time
            r = sitl.frame(n)
        wall = time.monotonic() - t0
        assert r["no_time_sync"] == 1.0  # SITL must not pace on top of us
        assert r["timestamp"] <= wall + 0.005  # never ahead of the wall clock
        assert b.wall_time_of(r["timestamp"]) == pytest.approx(t0 + r["timestamp"], abs=0.05)
    finally:
        sitl.close()
        b.stop()


def test_stop_frees_the_ports(cfg):
    b = JsonBridge(cfg, BridgeOptions(udp_port=0, pace=False, warm_up=False))
    b.start()
    udp, http = b.udp_port, b.mjpeg.port
    b.stop()
    for kind, port in ((socket.SOCK_DGRAM, udp), (socket.SOCK_STREAM, http)):
        s = socket.socket(socket.AF_INET, kind)
        s.bind(("127.0.0.1", port))
        s.close()


def test_backend_as_a_child_process():
    """python -m drivers.sitl.serve: READY with its URLs, answers SITL, streams TRUTH lines,
    stops when asked."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    opts = BridgeProcessOptions("flat", ("sim.camera.noise_std=0",), udp_port=port,
                                extra_args=("--status-period", "0.2"))
    with BridgeProcess(opts) as bp:
        assert bp.mjpeg_url and bp.mjpeg_url.startswith("http://127.0.0.1:")
        assert bp.hover_throttle == pytest.approx(0.36)
        sitl = FakeSitl(port)
        try:
            for n in range(1300):  # ~1.1 s simulated, paced: ~1.1 s wall
                r = sitl.frame(n)
        finally:
            sitl.close()
        deadline = time.monotonic() + 10.0
        while (len(bp.history()) < 20 or bp.status.get("steps", 0) < 1300) and \
                time.monotonic() < deadline:
            time.sleep(0.05)
        assert r["no_time_sync"] == 1.0
        hist = bp.history()
        assert len(hist) >= 20 and hist[-1].truth.landed
        assert np.all(np.diff([h.t_mono_s for h in hist]) > 0)
        assert bp.status["steps"] == 1300 and bp.status["bad_packets"] == 0
        pid = bp.proc.pid
    assert bp.returncode == 0 and not bp.running
    with pytest.raises(ProcessLookupError):
        import os

        os.kill(pid, 0)
