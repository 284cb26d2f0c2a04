"""The vehicle-link contract, one suite over both drivers (issue 4 item 4): ArduPilotLink
(pymavlink)
against the ArduPilot-like emulator and Px4Link (MAVSDK 4.x) against the PX4-like one, over real
UDP sockets on loopback, the world stepping in real time. One rig per driver, the tests in order
(connect → rates → clock → parameters → arming → hover → target timeout → pilot → link loss)."""

from __future__ import annotations

import math
import time

import pytest

from drivers.sim.world import PilotEvent
from groundstation.core.types import FlightMode
from groundstation.ports import AutopilotKind, CommandRejected, LinkEventKind, LinkLost
from tests.links.rig import Rig, make_rig

pytestmark = pytest.mark.slow

ESTIMATOR_READY_S = 14.0


@pytest.fixture(scope="module", params=["ardupilot", "px4"])
def rig(request):
    r = make_rig(request.param, (f"sim.autopilot.estimator_ready_s={ESTIMATOR_READY_S}",
                                 "sim.autopilot.guid_timeout_s=1.0"))
    try:
        r.link.connect(10.0)
        ok = r.link.request_rates(r.cfg.link.rates_hz())
        assert all(ok.values()), ok
        r.t_rates_s = time.monotonic()
        yield r
    finally:
        r.link.close()
        r.runner.stop()
        r.transport.close()


def test_identify(rig: Rig):
    ident = rig.link.identity
    kind = AutopilotKind.ARDUPILOT if rig.kind == "ardupilot" else AutopilotKind.PX4
    assert ident.autopilot is kind and ident.system_id == 1 and ident.vehicle_type == 2
    assert ident.firmware.startswith("4.7" if rig.kind == "ardupilot" else "1.15")
    assert rig.wait(lambda: rig.link.status is not None, 3.0)


def test_raw_messages_for_the_flight_log(rig: Rig):
    msgs = rig.link.take_messages()
    if rig.kind == "ardupilot":  # both directions since connect(), nothing dropped yet
        assert {m.outgoing for m in msgs} == {True, False}
    else:  # MAVSDK hands out no raw bytes on a UDP connection
        assert msgs == []
    assert rig.link.health().counters["raw_dropped"] == 0


def test_rates_within_ten_percent(rig: Rig):
    time.sleep(max(0.0, rig.t_rates_s + rig.cfg.link.rate_window_s + 1.0 - time.monotonic()))
    h = rig.link.health()
    assert h.requested_hz
    for name, want in h.requested_hz.items():
        got = h.rates_hz.get(name, 0.0)
        assert abs(got - want) <= 0.1 * want, (name, got, want)
    imu = "HIGHRES_IMU"
    assert h.requested_hz[imu] == pytest.approx(15.0, rel=0.02)  # the paper's 15 Hz IMU path


def test_clock_offset_within_2ms_on_loopback(rig: Rig):
    assert rig.wait(lambda: rig.link.health().clock_offset_s is not None, 5.0)
    time.sleep(1.0)
    est = rig.link.health()
    with rig.runner.lock:
        true = rig.runner.realtime_epoch_s + rig.world.t_s - rig.emu.time_boot_s
    assert abs(est.clock_offset_s - true) < 0.002, (est.clock_offset_s - true)
    assert est.rtt_s is not None and est.rtt_s < 0.05
    # telemetry is stamped on the ground clock: measured before it arrived, not long before
    samples = [s for s in rig.poll() if hasattr(s, "t_meas_s")]
    assert samples and all(0.0 <= s.t_recv_s - s.t_meas_s < 0.1 for s in samples)


def test_parameter_round_trip(rig: Rig):
    link = rig.link
    if rig.kind == "ardupilot":
        assert link.params.set("GUID_TIMEOUT", 1.0) == pytest.approx(1.0)
        assert link.params.get("GUID_TIMEOUT") == pytest.approx(1.0)
        assert link.params.set("DISARM_DELAY", 12) == 12.0
        assert link.params.get("MOT_THST_HOVER") == pytest.approx(0.39, abs=1e-6)
    else:
        assert link.params.set("COM_OF_LOSS_T", 1.0) == pytest.approx(1.0)
        assert link.params.set("COM_OBL_RC_ACT", 1) == 1.0
        assert link.params.get("MPC_THR_HOVER") == pytest.approx(0.39, abs=1e-6)
    with pytest.raises(CommandRejected):
        link.params.get("NO_SUCH_PARAM", timeout_s=1.5)
    setup = link.params.prepare_attitude_control()
    assert setup.thrust_is_thrust and not setup.angle_boost and setup.target_timeout_ok
    assert setup.hover_throttle_param == pytest.approx(0.39, abs=1e-6)
    if rig.kind == "ardupilot":
        assert int(link.params.get("GUID_OPTIONS")) & 8 and link.params.get("ATC_ANGLE_BOOST") == 0


def test_arming_refused_with_reason_then_accepted(rig: Rig):
    assert not rig.emu.estimator_ready, "rig set-up slower than the estimator start (machine load)"
    if rig.kind == "ardupilot":
        assert rig.link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted
        assert rig.link.status.mode is FlightMode.GUIDED_NOGPS
    res = rig.link.commands.arm()
    assert not res.accepted and res.reasons
    assert any("EKF3" in r or "ekf2" in r for r in res.reasons), res.reasons
    assert not rig.link.status.armed
    assert rig.wait(lambda: rig.emu.estimator_ready, ESTIMATOR_READY_S + 2.0, 0.1)
    res = rig.link.commands.arm()
    assert res.accepted, res
    assert rig.link.status.armed
    rig.poll()
    assert any(e.kind is LinkEventKind.ARMED and e.commanded for e in rig.events)


def test_hover_thrust_holds_height(rig: Rig):
    mg = rig.world.hover_thrust_n
    rig.link.set_hover_throttle(rig.world.hover_throttle, mg)  # the TRUE hover, for this test
    rig.fly(0.3, lambda: 0.2 * mg)
    if rig.kind == "px4":
        res = rig.link.commands.set_mode(FlightMode.OFFBOARD)
        assert res.accepted, res
    rig.fly(rig.cfg.sim.autopilot.spool_up_s, lambda: 0.2 * mg)  # ArduPilot: motors spooling
    rig.settle_at(2.0)
    heights = []
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        rig.target(mg)
        rig.poll()
        heights.append(rig.height())
        time.sleep(0.05)
    assert max(heights) - min(heights) < 0.3, (min(heights), max(heights))
    assert rig.link.status.armed
    assert rig.link.health().targets_sent > 200


def test_target_timeout_vehicle_holds_on_its_own(rig: Rig):
    h0 = rig.height()
    n_events = len(rig.events)
    t_stop = time.monotonic()
    assert rig.wait(lambda: False, 5.0, 0.05) is False  # no targets for 5 s
    tr = rig.truth()
    assert abs(tr.v_ned[2]) < 0.2 and abs(rig.height() - h0) < 1.0
    assert not tr.on_ground and rig.link.status.armed
    tilt = math.degrees(math.acos(min(1.0, abs(float(tr.R_ned_frd[2, 2])))))
    assert tilt < 3.0
    if rig.kind == "ardupilot":  # GUID_TIMEOUT: same mode, own altitude controller
        assert rig.link.status.mode is FlightMode.GUIDED_NOGPS
    else:  # the driver's offboard watchdog stopped MAVSDK's setpoint repeat: PX4 holds
        ev = [e for e in rig.events[n_events:] if e.kind is LinkEventKind.MODE_CHANGED]
        assert ev and not ev[0].commanded and ev[0].mode is FlightMode.HOLD
        assert ev[0].t_recv_s - t_stop < 2.5


def test_pilot_takeover_reported_within_one_heartbeat(rig: Rig):
    mg = rig.world.hover_thrust_n
    rig.fly(1.0, lambda: mg)
    if rig.kind == "px4":
        assert rig.link.commands.set_mode(FlightMode.OFFBOARD).accepted
    rig.fly(1.0, lambda: mg)
    n = len(rig.events)
    with rig.runner.lock:
        rig.emu.pilot_event(PilotEvent(rig.world.t_s, "mode", "ALT_HOLD"))
        t_switch = time.monotonic()
    found = []

    def seen() -> bool:
        rig.target(mg)  # the ground station keeps streaming: the vehicle must ignore it
        found[:] = [e for e in rig.events[n:] if e.kind is LinkEventKind.MODE_CHANGED]
        return bool(found)

    assert rig.wait(seen, 3.0, 0.05)
    ev = found[0]
    assert ev.mode is FlightMode.ALT_HOLD and not ev.commanded
    assert ev.t_recv_s - t_switch <= 1.0 + 0.2  # one heartbeat period
    h = rig.height()
    rig.fly(2.0, lambda: 1.6 * mg)  # ignored in ALT_HOLD
    assert abs(rig.height() - h) < 0.5


def test_link_loss_reported_within_2s(rig: Rig):
    n = len(rig.events)
    # alive: the newest valid message (the streams, ~100 a second) is younger than the 1 Hz
    # heartbeat; both drivers report both ages
    rig.poll()
    h = rig.link.health()
    assert h.message_age_s < 0.5 and h.message_age_s <= h.heartbeat_age_s + 1e-6, h
    rig.runner.stop()
    rig.transport.close()
    t_stop = time.monotonic()
    assert rig.wait(lambda: not rig.link.health().connected, 3.0, 0.02)
    assert time.monotonic() - t_stop <= 2.0
    assert any(e.kind is LinkEventKind.LINK_LOST for e in rig.events[n:] + rig.poll())
    assert rig.link.health().message_age_s >= time.monotonic() - t_stop - 0.1  # nothing since
    with pytest.raises(LinkLost):
        rig.link.commands.arm(timeout_s=1.0)
