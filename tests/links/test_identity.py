"""Who the vehicle is (issue 12 item 1): the link locks on one autopilot; a second autopilot on the
link and a HEARTBEAT spoofing the vehicle's ids from another UDP address are refused, counted,
reported as events and fail the pre-flight checks. Real UDP sockets on loopback; the fake vehicles
are pymavlink encoders behind their own sockets."""

from __future__ import annotations

import time

import pytest

from drivers.clock import MonotonicClock
from drivers.mavlink import ArduPilotLink
from drivers.mavlink.codec import MavCodec, mav
from drivers.transport import UdpTransport
from groundstation.config import load_config
from groundstation.flight.preflight import PreflightReport, link_identity_checks, live_checks
from groundstation.ports import LinkEvent, LinkEventKind, VideoHealth

ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


class FakeAutopilot:
    """An autopilot-looking MAVLink sender on its own UDP socket (its own source port)."""

    def __init__(self, gs_port: int, sysid: int, compid: int = 1):
        self.sock = UdpTransport(remote=("127.0.0.1", gs_port))
        self.codec = MavCodec(sysid, compid)

    def heartbeat(self, custom_mode: int = 0, base_mode: int = 0) -> None:
        self.sock.write(self.codec.encode("heartbeat", mav.MAV_TYPE_QUADROTOR,
                                          mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode, custom_mode,
                                          mav.MAV_STATE_STANDBY))

    def close(self) -> None:
        self.sock.close()


def _link(*overrides: str) -> tuple[ArduPilotLink, UdpTransport]:
    cfg = load_config(None, list(overrides))
    gs = UdpTransport(bind=("127.0.0.1", 0))
    return ArduPilotLink(gs, MonotonicClock(), cfg.link), gs


def _until(link: ArduPilotLink, pred, senders, timeout_s: float = 10.0) -> list:
    """Keep the fake vehicles talking (10 Hz) and poll until ``pred()``; returns what was polled."""
    got: list = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for send in senders:
            send()
        got += link.poll()
        if pred():
            return got
        time.sleep(0.1)
    raise AssertionError("condition not met in time")


def _events(samples, kind: LinkEventKind) -> list[LinkEvent]:
    return [s for s in samples if isinstance(s, LinkEvent) and s.kind is kind]


def _report(link: ArduPilotLink, cfg) -> PreflightReport:
    video = VideoHealth(t_s=0.0, fps=25.0, frames=100, dropped=0, stalls=0, reconnects=0,
                        last_frame_age_s=0.0, connected=True)
    return live_checks(PreflightReport(), link.health(), video, 0.0, cfg, 0.0)


@pytest.mark.parametrize("target", [0, 1])
def test_stranger_first_then_vehicle_is_a_second_autopilot_not_a_switch(target):
    link, gs = _link(f"link.target_system={target}")
    stranger = FakeAutopilot(gs.local_port, 7)
    vehicle = FakeAutopilot(gs.local_port, 1)
    try:
        stranger.heartbeat()  # the stranger speaks first
        time.sleep(0.05)
        vehicle.heartbeat()
        ident = link.connect(5.0)
        locked = 7 if target == 0 else 1  # 0: the first heard; 1: the configured one
        assert ident.system_id == locked
        got = _until(link, lambda: link.health().other_autopilots,
                     [stranger.heartbeat, vehicle.heartbeat])
        h = link.health()
        assert link.identity is not None and link.identity.system_id == locked  # never switched
        assert link.session.target_system == locked
        other = 1 if locked == 7 else 7
        assert len(h.other_autopilots) == 1 and f"sysid {other} compid 1" in h.other_autopilots[0]
        assert h.counters["second_autopilot"] >= 1
        # reported once, counted every time
        got += _until(link, lambda: link.health().counters["second_autopilot"] >= 3,
                      [stranger.heartbeat, vehicle.heartbeat])
        assert len(_events(got, LinkEventKind.SECOND_AUTOPILOT)) == 1
        checks = {c.name: c for c in link_identity_checks(link.health(), load_config(None, []))}
        assert checks["single autopilot"].ok is False and checks["single autopilot"].critical
        report = _report(link, load_config(None, []))
        assert not report.ok and "single autopilot" in [c.name for c in report.failing()]
    finally:
        link.close()
        stranger.close()
        vehicle.close()


def test_target_component_config_locks_on_that_component():
    link, gs = _link("link.target_system=1", "link.target_component=2")
    comp1 = FakeAutopilot(gs.local_port, 1, 1)
    comp2 = FakeAutopilot(gs.local_port, 1, 2)
    try:
        comp1.heartbeat()
        comp2.heartbeat()
        ident = link.connect(5.0)
        assert (ident.system_id, ident.component_id) == (1, 2)
        _until(link, lambda: link.health().other_autopilots, [comp1.heartbeat, comp2.heartbeat])
        assert "sysid 1 compid 1" in link.health().other_autopilots[0]
    finally:
        link.close()
        comp1.close()
        comp2.close()


def test_one_autopilot_passes_the_identity_checks():
    link, gs = _link()
    vehicle = FakeAutopilot(gs.local_port, 1)
    try:
        vehicle.heartbeat()
        link.connect(5.0)
        _until(link, lambda: link.status is not None, [vehicle.heartbeat])
        checks = {c.name: c for c in link_identity_checks(link.health(), load_config(None, []))}
        assert checks["single autopilot"].ok and checks["spoofed heartbeat"].ok
        assert checks["signing"].ok is False and not checks["signing"].critical  # WARN: off
    finally:
        link.close()
        vehicle.close()


def test_spoofed_heartbeat_from_another_address_is_refused_and_counted():
    """The vehicle's own ids, LAND and armed, from another source port: not believed (it would
    read as the pilot's switch and trigger the pilot-override failsafe)."""
    link, gs = _link()
    vehicle = FakeAutopilot(gs.local_port, 1)
    spoofer = FakeAutopilot(gs.local_port, 1)  # same ids, different socket
    try:
        vehicle.heartbeat()
        link.connect(5.0)
        va = link.session.vehicle_address
        assert va is not None and va[1] == vehicle.sock.local_port

        def spoof() -> None:
            spoofer.heartbeat(mav.COPTER_MODE_LAND, ARMED)

        got = _until(link, lambda: link.health().spoofed >= 5, [vehicle.heartbeat, spoof])
        st = link.status
        assert st is not None and st.custom_mode == 0 and not st.armed
        assert not _events(got, LinkEventKind.MODE_CHANGED) and not _events(got, LinkEventKind.ARMED)
        spoofed = _events(got, LinkEventKind.SPOOFED_HEARTBEAT)
        assert len(spoofed) == 1 and str(spoofer.sock.local_port) in spoofed[0].detail
        h = link.health()
        assert h.counters["spoofed_source"] == h.spoofed and h.connected
        assert h.other_autopilots == ()  # same ids: a spoof, not a second autopilot
        checks = {c.name: c for c in link_identity_checks(h, load_config(None, []))}
        assert checks["spoofed heartbeat"].ok is False
    finally:
        link.close()
        vehicle.close()
        spoofer.close()


def test_signing_check_states():
    from groundstation.ports import LinkHealth, SigningState

    plain, keyed = load_config(None, []), load_config(None, ["link.signing_key_file=/k"])

    def check(h: LinkHealth, cfg) -> object:
        return {c.name: c for c in link_identity_checks(h, cfg)}["signing"]

    on = check(LinkHealth(0.0, True, 0.1, signing=SigningState.ON,
                          counters={"signed_accepted": 9}), keyed)
    assert on.ok and "9 signed accepted" in on.detail
    waiting = check(LinkHealth(0.0, True, 0.1, signing=SigningState.WAITING), keyed)
    assert waiting.ok is False and waiting.critical
    off = check(LinkHealth(0.0, True, 0.1), plain)
    assert off.ok is False and not off.critical  # WARN
    px4 = check(LinkHealth(0.0, True, 0.1), keyed)  # a driver that does not sign, key configured
    assert px4.ok is False and px4.critical
