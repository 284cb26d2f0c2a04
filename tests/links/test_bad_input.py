"""Bad input on the link (issue 4 item 5): random bytes, truncated frames, another system id, NaN
and infinite fields, vehicle time going backwards. Nothing escapes the driver; everything is
counted."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from drivers.clock import MonotonicClock
from drivers.mavlink import ArduPilotLink
from drivers.mavlink.codec import MavCodec
from drivers.sim.autopilot import make_emulator
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import TcpServerTransport, UdpTransport
from groundstation.config import load_config
from groundstation.core.types import AttitudeSample, StatusText, VehicleStatus
from groundstation.ports import LinkEventKind
from tests.links.lockrig import make_lockrig


@pytest.fixture
def r():
    rig = make_lockrig()
    rig.link.connect()
    rig.link.request_rates({"ATTITUDE": 20.0, "HIGHRES_IMU": 20.0})
    rig.idle(1.0)
    return rig


def spoof(r, sysid: int = 1) -> MavCodec:
    return MavCodec(sysid, 1)


def test_random_bytes_and_truncated_frames(r):
    rng = np.random.default_rng(11)
    good = spoof(r)
    for _ in range(200):
        junk = rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
        r.vehicle_end.write(junk)
        f = good.encode("attitude", int(r.emu.time_boot_s * 1000), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        r.vehicle_end.write(f[: int(rng.integers(1, len(f)))])
        r.clock.sleep(0.005)
        r.poll()
    r.idle(1.0)
    h = r.link.health()
    assert h.bad_bytes > 2000 and h.counters["bad_frames"] > 50
    assert h.connected
    n = len(r.samples)
    r.idle(1.0)
    assert sum(isinstance(s, AttitudeSample) for s in r.samples[n:]) >= 18  # still flowing


def test_other_system_ids_ignored_and_counted(r):
    other = spoof(r, 42)
    for _ in range(10):
        r.vehicle_end.write(other.encode("heartbeat", 2, 3, 217, 9, 4))
        r.vehicle_end.write(other.encode("attitude", 1, 1.0, 1.0, 1.0, 0, 0, 0))
        r.vehicle_end.write(MavCodec(1, 100).encode("heartbeat", 30, 8, 0, 0, 4))  # a camera
        r.clock.sleep(0.02)
        r.poll()
    r.idle(1.1)
    h = r.link.health()
    assert h.counters["foreign_system"] == 20 and h.counters["other_component"] == 10
    st = r.link.status
    assert st.custom_mode == 0 and not st.armed  # nothing from system 42 was believed
    att = [s for s in r.samples if isinstance(s, AttitudeSample)]
    assert all(abs(s.q_ned_frd[0]) > 0.99 for s in att)


def test_nan_and_inf_fields_dropped(r):
    v = spoof(r)
    t = int(r.emu.time_boot_s * 1000) + 1
    n0 = r.link.health().counters["nonfinite"]
    r.vehicle_end.write(v.encode("attitude", t, float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0))
    r.vehicle_end.write(v.encode("highres_imu", t * 1000, float("inf"), 0, -9.8, 0, 0, 0, 0, 0, 0,
                                 0, 0, 0, 0, 0))
    r.vehicle_end.write(v.encode("local_position_ned", t, 0.0, float("nan"), 0.0, 0.0, 0.0, 0.0))
    r.vehicle_end.write(v.encode("param_value", b"GUID_TIMEOUT", float("nan"), 9, 10, 1))
    r.vehicle_end.write(v.encode("statustext", 4, b"\xff\xfe broken utf-8"))
    r.idle(0.2)
    h = r.link.health()
    assert h.counters["nonfinite"] - n0 == 4
    for s in r.samples:
        for name in ("q_ned_frd", "omega_frd", "gyro_frd", "accel_frd", "p_ned", "v_ned"):
            val = getattr(s, name, None)
            if val is not None:
                assert np.all(np.isfinite(val))
    assert any(isinstance(s, StatusText) and "broken" in s.text for s in r.samples)


def test_time_going_backwards_out_of_order_and_reboot(r):
    v = spoof(r)
    t = int(r.emu.time_boot_s * 1000)
    n0 = r.link.health().counters["out_of_order"]
    r.vehicle_end.write(v.encode("highres_imu", (t - 200) * 1000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0,
                                 0, 0, 0, 0))
    r.idle(0.1)
    assert r.link.health().counters["out_of_order"] == n0 + 1
    # far back, twice on a clock that advances: the vehicle rebooted (once is a bad frame)
    r.vehicle_end.write(v.encode("attitude", 50, 0, 0, 0, 0, 0, 0))
    r.vehicle_end.write(v.encode("attitude", 60, 0, 0, 0, 0, 0, 0))
    r.idle(0.5)
    assert r.link.health().reboots_detected >= 1
    assert any(e.kind is LinkEventKind.VEHICLE_REBOOT for e in r.events)


def test_chunked_statustext_reassembled(r):
    r.link.request_rates({"NO_SUCH_MESSAGE": 1.0})
    r.emu.statustext(6, "x" * 60 + " end of a long text")
    r.idle(0.2)
    texts = [s.text for s in r.samples if isinstance(s, StatusText)]
    assert "x" * 60 + " end of a long text" in texts


def test_threaded_driver_over_tcp_one_reader_thread():
    cfg = load_config(None, ["sim.camera.rate_hz=1"])
    world = World(cfg)
    server = TcpServerTransport("127.0.0.1", 0)
    emu = make_emulator(world, cfg, server)
    runner = SimRunner(world, emu)
    runner.start_realtime()
    link = ArduPilotLink(f"tcp:127.0.0.1:{server.local_port}", MonotonicClock(), cfg.link)
    try:
        link.connect(5.0)
        readers = [t for t in threading.enumerate() if t.name == "mavlink-reader"]
        assert len(readers) == 1
        assert link.params.set("GUID_OPTIONS", 8) == 8.0
        assert all(link.request_rates({"ATTITUDE": 25.0}).values())
        time.sleep(1.5)
        got = [s for s in link.poll() if isinstance(s, AttitudeSample)]
        assert 25 <= len(got) <= 45
    finally:
        link.close()
        runner.stop()
        server.close()
    assert not [t for t in threading.enumerate() if t.name == "mavlink-reader"]


def test_vehicle_pushing_to_a_listening_ground_station_udpin():
    """As SITL/MAVProxy --out: the vehicle sends to our port, we listen (udpin)."""
    probe = UdpTransport(bind=("127.0.0.1", 0))
    port = probe.local_port
    probe.close()
    cfg = load_config(None, ["sim.camera.rate_hz=1"])
    world = World(cfg)
    out = UdpTransport(remote=("127.0.0.1", port))
    emu = make_emulator(world, cfg, out)
    runner = SimRunner(world, emu)
    link = ArduPilotLink(f"udpin:127.0.0.1:{port}", MonotonicClock(), cfg.link)
    runner.start_realtime()
    try:
        ident = link.connect(5.0)
        assert ident.system_id == 1
        assert link.params.get("MOT_THST_HOVER") == pytest.approx(0.39, abs=1e-6)
        time.sleep(0.5)
        assert any(isinstance(s, VehicleStatus) for s in link.poll())
        assert math.isfinite(link.health().heartbeat_age_s)
    finally:
        link.close()
        runner.stop()
        out.close()


def test_nothing_escapes_poll_under_garbage(r):
    rng = np.random.default_rng(5)
    good = spoof(r)
    for i in range(300):
        kind = i % 4
        if kind == 0:
            r.vehicle_end.write(rng.bytes(int(rng.integers(1, 300))))
        elif kind == 1:
            r.vehicle_end.write(good.encode("attitude", int(rng.integers(0, 2**32)),
                                            *rng.normal(0, 1e30, 6)))
        elif kind == 2:
            r.vehicle_end.write(good.encode("command_ack", 400, int(rng.integers(0, 255)), 0, 0,
                                            255, 190))
        else:
            r.vehicle_end.write(good.encode("timesync", int(rng.integers(-2**62, 2**62)),
                                            int(rng.integers(-2**62, 2**62))))
        r.poll()  # must never raise
    h = r.link.health()
    assert h.messages_received > 150 and h.bad_bytes > 10000
    assert h.counters["handler_errors"] == 0  # garbage is dropped by design, not by accident
