"""Byte transports: connection strings as pymavlink/MAVProxy accept them, real loopback sockets."""

import socket

import pytest

from drivers.px4.convert import mavsdk_url
from drivers.transport import (
    Endpoint,
    TcpClientTransport,
    TcpServerTransport,
    UdpTransport,
    open_transport,
    parse_url,
    pipe_pair,
)


@pytest.mark.parametrize("url,ep", [
    ("udpin:0.0.0.0:14550", Endpoint("udpin", "0.0.0.0", 14550)),
    ("udp:127.0.0.1:14551", Endpoint("udpin", "127.0.0.1", 14551)),
    ("udpout:10.0.0.2:14550", Endpoint("udpout", "10.0.0.2", 14550)),
    ("udpin://0.0.0.0:14540", Endpoint("udpin", "0.0.0.0", 14540)),
    ("tcp:127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
    ("tcpin:0.0.0.0:5760", Endpoint("tcpin", "0.0.0.0", 5760)),
    ("/dev/ttyUSB0,57600", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
    ("/dev/ttyACM0:921600", Endpoint("serial", device="/dev/ttyACM0", baud=921600)),
    ("/dev/ttyAMA0", Endpoint("serial", device="/dev/ttyAMA0", baud=115200)),
    ("COM3,115200", Endpoint("serial", device="COM3", baud=115200)),
    ("serial:/dev/ttyS1:19200", Endpoint("serial", device="/dev/ttyS1", baud=19200)),
])
def test_parse_url(url, ep):
    assert parse_url(url, default_baud=115200) == ep


@pytest.mark.parametrize("bad", ["", "udpin:14550", "bogus:1.2.3.4:5", "tcp:host:99999"])
def test_parse_url_rejects(bad):
    with pytest.raises(ValueError):
        parse_url(bad)


def test_mavsdk_url_translation():
    assert mavsdk_url("udpin:0.0.0.0:14540") == "udpin://0.0.0.0:14540"
    assert mavsdk_url("udpout:127.0.0.1:14580") == "udpout://127.0.0.1:14580"
    assert mavsdk_url("tcp:127.0.0.1:5760") == "tcpout://127.0.0.1:5760"
    assert mavsdk_url("/dev/ttyUSB0,57600") == "serial:///dev/ttyUSB0:57600"
    assert mavsdk_url("udpin://0.0.0.0:1") == "udpin://0.0.0.0:1"


def test_udp_in_and_out_reply_to_the_peer():
    server = UdpTransport(bind=("127.0.0.1", 0))
    client = open_transport(f"udpout:127.0.0.1:{server.local_port}")
    try:
        client.write(b"hello")
        assert server.wait(2.0)
        assert server.read() == b"hello"
        server.write(b"back")  # to every peer heard from
        assert client.wait(2.0) and client.read() == b"back"
        assert not server.wait(0.01) and server.read() == b""
    finally:
        client.close()
        server.close()
    assert server.read() == b""  # closed: nothing, no exception


def test_tcp_client_and_server_many_clients():
    server = TcpServerTransport("127.0.0.1", 0)
    a = TcpClientTransport("127.0.0.1", server.local_port)
    b = open_transport(f"tcp:127.0.0.1:{server.local_port}")
    try:
        a.write(b"from-a")
        b.write(b"from-b")
        got = b""
        for _ in range(100):
            server.wait(0.05)
            got += server.read()
            if len(got) >= 12:
                break
        assert sorted([got[:6], got[6:]]) == [b"from-a", b"from-b"] or b"from-a" in got
        assert server.client_count == 2
        server.write(b"all")
        assert a.wait(2.0) and a.read() == b"all"
        assert b.wait(2.0) and b.read() == b"all"
    finally:
        a.close()
        b.close()
        server.close()


def test_tcp_refused_and_port_freed_after_close():
    server = TcpServerTransport("127.0.0.1", 0)
    port = server.local_port
    server.close()
    with pytest.raises(OSError):
        TcpClientTransport("127.0.0.1", port, connect_timeout_s=0.5)
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", port))  # the port is free again
    s.close()


def test_memory_pipe():
    a, b = pipe_pair()
    assert a.read() == b"" and not a.wait(0.0)
    a.write(b"x" * 10)
    b.write(b"y")
    assert b.wait(0.0) and b.read() == b"x" * 10 and b.read() == b""
    assert a.read() == b"y"


class PtyMaster:
    """The other end of a pseudo-terminal, as a byte transport (stands where a radio would be)."""

    def __init__(self) -> None:
        import os
        import tty

        self.fd, slave = os.openpty()
        tty.setraw(slave)
        self.slave_name = os.ttyname(slave)
        self._slave = slave
        os.set_blocking(self.fd, False)
        self.url = "pty"

    def read(self) -> bytes:
        import os

        try:
            return os.read(self.fd, 65536)
        except (BlockingIOError, OSError):
            return b""

    def write(self, data: bytes) -> None:
        import os

        try:
            os.write(self.fd, data)
        except OSError:
            pass

    def wait(self, timeout_s: float) -> bool:
        import select

        return bool(select.select([self.fd], [], [], timeout_s)[0])

    def close(self) -> None:
        import os

        os.close(self.fd)
        os.close(self._slave)


def test_serial_transport_over_a_pty():
    pty = PtyMaster()
    ser = open_transport(f"{pty.slave_name},57600")
    try:
        ser.write(b"\xfe\xfd hello")
        assert pty.wait(2.0) and pty.read() == b"\xfe\xfd hello"
        pty.write(b"back")
        assert ser.wait(2.0) and ser.read() == b"back"
        assert ser.url == f"{pty.slave_name},57600"
    finally:
        ser.close()
        pty.close()


def test_ardupilot_link_over_serial():
    from drivers.clock import MonotonicClock
    from drivers.mavlink import ArduPilotLink
    from drivers.sim.autopilot import make_emulator
    from drivers.sim.runner import SimRunner
    from drivers.sim.world import World
    from groundstation.config import load_config

    cfg = load_config(None, ["sim.camera.rate_hz=1"])
    world = World(cfg)
    pty = PtyMaster()
    runner = SimRunner(world, make_emulator(world, cfg, pty))
    runner.start_realtime()
    link = ArduPilotLink(f"serial:{pty.slave_name}:115200", MonotonicClock(), cfg.link)
    try:
        assert link.connect(5.0).system_id == 1
        assert link.params.get("GUID_TIMEOUT") == pytest.approx(3.0)
    finally:
        link.close()
        runner.stop()
        pty.close()


def test_unreachable_vehicle_is_link_lost():
    from drivers.clock import MonotonicClock
    from drivers.mavlink import ArduPilotLink
    from groundstation.ports import LinkLost

    server = TcpServerTransport("127.0.0.1", 0)
    port = server.local_port
    server.close()
    with pytest.raises(LinkLost, match="cannot open"):
        ArduPilotLink(f"tcp:127.0.0.1:{port}", MonotonicClock()).connect(1.0)
    silent = UdpTransport(bind=("127.0.0.1", 0))
    try:
        with pytest.raises(LinkLost, match="no autopilot HEARTBEAT"):
            ArduPilotLink(f"udpout:127.0.0.1:{silent.local_port}", MonotonicClock()).connect(0.5)
    finally:
        silent.close()
    import threading

    assert not [t for t in threading.enumerate() if t.name == "mavlink-reader"]  # cleaned up
