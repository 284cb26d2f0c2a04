"""The forwarder (drivers/mavlink/forward.py) on real sockets: what passes, what is refused, the
pilot's mode change, a forward that never reads, bad URLs; the CLI's --forward."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from drivers.clock import MonotonicClock
from drivers.mavlink import ArduPilotLink
from drivers.mavlink.codec import MavCodec, mav
from drivers.mavlink.forward import Forwarder, Kind, PilotSwitch, classify, requested_copter_mode
from drivers.sim.autopilot import make_emulator
from drivers.sim.runner import RunnerClock, SimRunner
from drivers.sim.world import World
from drivers.transport import TcpServerTransport, pipe_pair
from groundstation.cli.session import make_link
from groundstation.cli.sim import forward_overrides
from groundstation.config import ConfigError, build_config
from groundstation.config.link import LinkConfig
from groundstation.core.types import FlightMode
from tests.links.lockrig import LockRig

GCS2 = MavCodec(254, 1)
"""the second ground station's encoder"""


def _msg(name: str, *args):
    return GCS2._mav.decode(bytearray(GCS2.encode(name, *args)))


@pytest.mark.parametrize("name,args,kind", [
    ("set_attitude_target", (0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5), Kind.SETPOINT),
    ("set_position_target_local_ned", (0, 1, 1, 1, 0, 0, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0), Kind.SETPOINT),
    ("set_position_target_global_int", (0, 1, 1, 5, 0, 0, 0, 10, 0, 0, 0, 0, 0, 0, 0, 0), Kind.SETPOINT),
    ("request_data_stream", (1, 1, 0, 4, 1), Kind.RATE_REQUEST),
    ("command_long", (1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 250000, 0, 0, 0, 0, 0),
     Kind.RATE_REQUEST),
    ("command_long", (1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 9, 0, 0, 0, 0, 0), Kind.MODE_CHANGE),
    ("set_mode", (1, 1, 9), Kind.MODE_CHANGE),
    ("command_long", (1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0), Kind.OTHER),
    ("manual_control", (1, 0, 0, 500, 0, 0), Kind.OTHER),  # the pilot's sticks pass
    ("param_request_list", (1, 1), Kind.OTHER),
])
def test_classify(name, args, kind):
    assert classify(_msg(name, *args)) is kind


def test_requested_mode_of_both_forms_and_of_nonsense():
    assert requested_copter_mode(_msg("set_mode", 1, 1, 9)) is FlightMode.LAND
    assert requested_copter_mode(_msg("command_long", 1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 2,
                                      0, 0, 0, 0, 0)) is FlightMode.ALT_HOLD
    nan = float("nan")
    assert requested_copter_mode(_msg("command_long", 1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, nan,
                                      0, 0, 0, 0, 0)) is FlightMode.UNKNOWN


def test_pilot_switch_holds_targets_until_we_ask_for_a_mode():
    p = PilotSwitch()
    assert not p.holds_targets and p.since(0.0) is None
    p.ours(1.0)
    p.pilot(FlightMode.LAND, 2.0)
    assert p.holds_targets and p.since(1.5) is FlightMode.LAND and p.since(2.5) is None
    p.ours(3.0)
    assert not p.holds_targets
    p.pilot(FlightMode.GUIDED_NOGPS, 4.0)  # the pilot handing it back to us holds nothing
    assert not p.holds_targets
    p.pilot(FlightMode.UNKNOWN, 5.0)  # a mode number the vehicle will refuse
    assert p.holds_targets and not p.seen(FlightMode.GUIDED_NOGPS, 5.5)  # not yet: its answer
    assert not p.seen(FlightMode.LAND, 6.5) and p.holds_targets
    assert p.seen(FlightMode.GUIDED_NOGPS, 6.5) and not p.holds_targets  # refused: ours again


def test_bad_forward_urls_and_px4_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="unknown connection scheme"):
        Forwarder(["bogus:1.2.3.4:5"], LinkConfig())
    with pytest.raises(ValueError, match="memory"):
        Forwarder(["memory"], LinkConfig())
    cfg = build_config({}, ['link.forward=["udpout:nowhere:99999"]'])
    with pytest.raises(ConfigError, match="link.forward.*port 99999"):
        make_link(cfg, "udpin:127.0.0.1:0", None)
    px4 = build_config({}, ["link.autopilot=px4", 'link.forward=["udpout:127.0.0.1:14551"]'])
    with pytest.raises(ConfigError, match="not available with the PX4 driver"):
        make_link(px4, "udpin://0.0.0.0:14540", None)


def test_cli_forward_flags_become_link_forward():
    import argparse

    from groundstation.cli import sim

    p = argparse.ArgumentParser()
    sim.register(p)
    args = p.parse_args(["--scenario", "flat", "--forward", "udpout:127.0.0.1:14551",
                         "--forward", "tcpin:0.0.0.0:5763"])
    cfg = build_config({}, forward_overrides(args))
    assert cfg.link.forward == ("udpout:127.0.0.1:14551", "tcpin:0.0.0.0:5763")
    assert forward_overrides(p.parse_args(["--scenario", "flat"])) == []


def test_a_forward_that_never_reads_is_counted_not_waited_for():
    server = TcpServerTransport("127.0.0.1", 0)
    fw = Forwarder([], LinkConfig(), transports=[server])
    fw.open()
    stuck = socket.create_connection(("127.0.0.1", server.local_port))  # connects, never reads
    stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    try:
        deadline = time.monotonic() + 5.0
        while server.client_count == 0 and time.monotonic() < deadline:
            server.read()  # accepts
        raw = MavCodec(1, 1).encode("attitude", 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) * 25
        for _ in range(50000):  # ~50 MB: far beyond the socket buffers
            fw.from_vehicle(raw)
        c = fw.counters()
        assert c["forward_out"] > 0 and c["forward_write_errors"] > 0
        assert c["forward_out"] + c["forward_write_errors"] == 50000
    finally:
        stuck.close()
        fw.close()


def _rig_with_forward(port: int) -> tuple[LockRig, Forwarder]:
    cfg = build_config({}, ["sim.camera.rate_hz=1"])
    world = World(cfg)
    gs_end, vehicle_end = pipe_pair()
    emu = make_emulator(world, cfg, vehicle_end)
    runner = SimRunner(world, emu)
    clock = RunnerClock(runner, 1000.0)
    fw = Forwarder([f"udpout:127.0.0.1:{port}"], cfg.link)
    link = ArduPilotLink(gs_end, clock, cfg.link, threaded=False, forward=fw)
    return LockRig(cfg, world, emu, runner, clock, link, vehicle_end), fw


def test_the_pilots_mode_change_on_a_forward_wins_at_once_and_holds_our_targets():
    gcs2 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs2.bind(("127.0.0.1", 0))
    gcs2.setblocking(False)
    rig, fw = _rig_with_forward(gcs2.getsockname()[1])
    link = rig.link
    try:
        link.connect(5.0)
        link.request_rates(rig.cfg.link.rates_hz())
        rig.ready_to_fly()
        rig.settle_at(1.0)
        got = MavCodec(0, 0)
        heard = []
        while True:  # the vehicle's messages reached the second GCS
            try:
                heard += [m.get_type() for m in got.decode(gcs2.recv(65535))]
            except BlockingIOError:
                break
        assert {"HEARTBEAT", "ATTITUDE", "COMMAND_ACK", "PARAM_VALUE"} <= set(heard)
        link.take_messages()
        gcs2.sendto(GCS2.encode("command_long", 1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1,
                                mav.COPTER_MODE_ALT_HOLD, 0, 0, 0, 0, 0), ("127.0.0.1", _port(fw)))
        deadline = time.monotonic() + 5.0  # the forward's thread reads in real time
        while fw.counters()["forward_passed"] == 0 and time.monotonic() < deadline:
            rig.fly(0.05, lambda: rig.world.hover_thrust_n)
        t_passed = rig.clock.now()
        held_before = link.health().counters["targets_held_for_pilot"]
        while (st := link.status) is None or st.mode is not FlightMode.ALT_HOLD:
            rig.fly(0.02, lambda: rig.world.hover_thrust_n, period_s=0.02)  # the loop keeps calling
            assert rig.clock.now() - t_passed < 2.0
        # the HEARTBEAT asked for at once shows it one round trip later, not at the next 1 Hz one
        assert rig.clock.now() - t_passed <= 0.2
        rig.fly(0.5, lambda: rig.world.hover_thrust_n)
        c = link.health().counters
        assert c["forward_mode_changes"] == 1 and c["targets_held_for_pilot"] >= held_before + 10
        codec = MavCodec(0, 0)
        wire = [m for r in link.take_messages() if r.outgoing for m in codec.decode(r.raw)]
        names = [(m.get_type(), m.get_srcSystem()) for m in wire]
        i_mode = names.index(("COMMAND_LONG", 254))
        assert ("SET_ATTITUDE_TARGET", 255) not in names[i_mode:]  # none of ours after it
        assert any(m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 255
                   and int(m.command) == mav.MAV_CMD_REQUEST_MESSAGE for m in wire[i_mode:])
        # our own mode change afterwards releases the hold: targets flow again
        assert link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted
        sent = link.health().targets_sent
        rig.fly(0.2, lambda: rig.world.hover_thrust_n)
        assert link.health().targets_sent > sent
        # a mode the vehicle refuses holds our targets only until a HEARTBEAT shows it did not take
        gcs2.sendto(GCS2.encode("command_long", 1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 77,
                                0, 0, 0, 0, 0), ("127.0.0.1", _port(fw)))
        deadline = time.monotonic() + 5.0
        while fw.counters()["forward_mode_changes"] < 2 and time.monotonic() < deadline:
            rig.fly(0.05, lambda: rig.world.hover_thrust_n)
        held = link.health().counters["targets_held_for_pilot"]
        rig.fly(2.5, lambda: rig.world.hover_thrust_n)
        h = link.health()
        assert h.counters["targets_held_for_pilot"] > held and h.targets_sent > sent + 10
        assert link.status is not None and link.status.mode is FlightMode.GUIDED_NOGPS
        assert link.status.armed
    finally:
        link.close()
        gcs2.close()


def _port(fw: Forwarder) -> int:
    """Where the udpout forward sends from (the second GCS answers there)."""
    return fw.forwards[0].transport.local_port  # type: ignore[attr-defined]


def test_vehicle_frames_reach_the_forward_byte_for_byte_signed_ones_included_strangers_not():
    def udp() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(2.0)
        return s

    vehicle, spoofer, gcs2, probe = udp(), udp(), udp(), udp()
    gs_port = probe.getsockname()[1]
    probe.close()
    plain, signed = MavCodec(1, 1), MavCodec(1, 1)
    signed.enable_signing(bytes(range(32)), 10**12)
    hb = plain.encode("heartbeat", 2, 3, 89, 20, 4)
    fw = Forwarder([f"udpout:127.0.0.1:{gcs2.getsockname()[1]}"], LinkConfig())
    link = ArduPilotLink(f"udpin:127.0.0.1:{gs_port}", MonotonicClock(), LinkConfig(), forward=fw)
    try:
        stop = threading.Event()

        def beat() -> None:  # the vehicle's heartbeat until the link has locked on it
            while not stop.wait(0.05):
                vehicle.sendto(hb, ("127.0.0.1", gs_port))

        threading.Thread(target=beat, daemon=True).start()
        link.connect(5.0)
        stop.set()
        frames = [plain.encode("attitude", 5, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
                  signed.encode("attitude", 6, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
                  signed.encode("statustext", 6, b"signed, forwarded as it is")]
        stranger = MavCodec(7, 1).encode("attitude", 7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        spoofed = plain.encode("attitude", 8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        time.sleep(0.2)
        gcs2.settimeout(0.1)
        try:
            while True:
                gcs2.recv(65535)  # what came before
        except TimeoutError:
            pass
        for f in frames:
            vehicle.sendto(f, ("127.0.0.1", gs_port))
        vehicle.sendto(stranger, ("127.0.0.1", gs_port))  # another system: not the vehicle
        spoofer.sendto(spoofed, ("127.0.0.1", gs_port))  # the vehicle's ids, another address
        vehicle.sendto(frames[0], ("127.0.0.1", gs_port))  # a duplicate: not forwarded twice
        got = []
        try:
            while True:
                got.append(gcs2.recv(65535))
        except TimeoutError:
            pass
        got = [g for g in got if g != hb]
        assert got == frames
        assert link.health().counters["spoofed_source"] >= 1
        # the other way (the forward's thread sends itself in real time): unchanged to the vehicle
        ask = GCS2.encode("param_request_read", 1, 1, b"MOT_THST_HOVER", -1)
        aim = GCS2.encode("set_attitude_target", 0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
        gcs2.sendto(ask + aim, ("127.0.0.1", _port(fw)))  # we do not command: the target passes
        at_vehicle = b""
        deadline = time.monotonic() + 3.0
        while (ask not in at_vehicle or aim not in at_vehicle) and time.monotonic() < deadline:
            try:
                at_vehicle += vehicle.recv(65535)
            except TimeoutError:
                pass
        assert ask in at_vehicle and aim in at_vehicle
        assert link.health().counters["forward_passed"] == 2
    finally:
        link.close()
        for s in (vehicle, spoofer, gcs2):
            s.close()


def test_our_unacknowledged_mode_change_is_not_resent_after_the_pilots():
    """The race: we asked for GUIDED_NOGPS (no ACK yet), the pilot switches on the second GCS; our
    DO_SET_MODE must not be re-sent after the pilot's, and set_mode says why it failed."""
    def udp() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.05)
        return s

    vehicle, gcs2, probe = udp(), udp(), udp()
    gs_port = probe.getsockname()[1]
    probe.close()
    hb = MavCodec(1, 1).encode("heartbeat", 2, 3, 89, mav.COPTER_MODE_STABILIZE, 4)
    cfg = LinkConfig(command_timeout_s=3.0, command_retries=2)
    fw = Forwarder([f"udpout:127.0.0.1:{gcs2.getsockname()[1]}"], cfg)
    link = ArduPilotLink(f"udpin:127.0.0.1:{gs_port}", MonotonicClock(), cfg, forward=fw)
    stop, heard = threading.Event(), bytearray()

    def vehicle_side() -> None:  # heartbeats; reads all, acknowledges nothing
        while not stop.is_set():
            vehicle.sendto(hb, ("127.0.0.1", gs_port))
            try:
                heard.extend(vehicle.recv(65535))
            except TimeoutError:
                pass

    side = threading.Thread(target=vehicle_side, daemon=True)
    side.start()
    try:
        link.connect(5.0)
        result: list = []
        t = threading.Thread(target=lambda: result.append(
            link.commands.set_mode(FlightMode.GUIDED_NOGPS)))
        t.start()
        time.sleep(0.3)
        land = GCS2.encode("command_long", 1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1,
                           mav.COPTER_MODE_LAND, 0, 0, 0, 0, 0)
        gcs2.sendto(land, ("127.0.0.1", _port(fw)))
        t.join(timeout=15.0)
        assert result and not result[0].accepted
        assert "the pilot switched to LAND" in result[0].reasons[0]
    finally:
        stop.set()
        side.join(timeout=2.0)
        link.close()
    msgs = MavCodec(0, 0).decode(bytes(heard))
    modes = [(m.get_srcSystem(), int(m.param2)) for m in msgs
             if m.get_type() == "COMMAND_LONG" and int(m.command) == mav.MAV_CMD_DO_SET_MODE]
    assert modes == [(255, mav.COPTER_MODE_GUIDED_NOGPS), (254, mav.COPTER_MODE_LAND)]
    for s in (vehicle, gcs2):
        s.close()
