"""The vehicle-link contract, one suite over both drivers (issue 4 item 4): ArduPilotLink
(pymavlink)
against the ArduPilot-like emulator and Px4Link (MAVSDK 4.x) against the PX4-like one, over real
UDP sockets on loopback, the world stepping in real time. One rig per driver, the tests in order
(connect → rates → clock → parameters → arming → hover → target timeout → pilot → link loss).

With ``PX4_SITL`` naming a PX4 SITL build directory (``build/px4_sitl_default``) the same tests
also run Px4Link against real PX4 v1.15 SIH (``px4-sitl``: tests/links/px4rig.py); skipped with
the reason otherwise."""

from __future__ import annotations

import math
import time

import pytest

from groundstation.core.types import FlightMode
from groundstation.ports import AutopilotKind, CommandRejected, LinkEventKind, LinkLost
from tests.links.px4rig import PX4_SITL_PARAM, make_px4_sitl_rig
from tests.links.rig import Rig, make_rig

pytestmark = pytest.mark.slow

ESTIMATOR_READY_S = 14.0


@pytest.fixture(scope="module", params=["ardupilot", "px4", PX4_SITL_PARAM])
def rig(request):
    if request.param == "px4-sitl":
        r = make_px4_sitl_rig()
    else:
        r = make_rig(request.param, (f"sim.autopilot.estimator_ready_s={ESTIMATOR_READY_S}",
                                     "sim.autopilot.guid_timeout_s=1.0"))
    try:
        r.link.connect(10.0 if not r.real else 30.0)
        ok = r.link.request_rates(r.cfg.link.rates_hz())
        assert all(ok.values()), ok
        r.t_rates_s = time.monotonic()
        yield r
    finally:
        r.close()


def test_identify(rig: Rig):
    ident = rig.link.identity
    kind = AutopilotKind.ARDUPILOT if rig.autopilot == "ardupilot" else AutopilotKind.PX4
    assert ident.autopilot is kind and ident.system_id == rig.system_id and ident.vehicle_type == 2
    assert ident.firmware.startswith(rig.firmware_prefix), ident.firmware
    assert rig.wait(lambda: rig.link.status is not None, 3.0)


def test_raw_messages_for_the_flight_log(rig: Rig):
    # both directions since connect(), nothing dropped yet (PX4: MAVSDK's forwarding, tap.py)
    msgs = rig.link.take_messages()
    assert {m.outgoing for m in msgs} == {True, False}
    assert all(m.raw[0] in (0xFD, 0xFE) for m in msgs)
    assert rig.link.health().counters["raw_dropped"] == 0


def _assert_rates(rig: Rig, names: set[str]) -> None:
    h = rig.link.health()
    for name, want in h.requested_hz.items():
        if name in names:
            got = h.rates_hz.get(name, 0.0)
            assert abs(got - want) <= 0.1 * want, (name, got, want)


def test_rates_within_ten_percent(rig: Rig):
    """PX4 sends ATTITUDE(_QUATERNION) and GLOBAL_POSITION_INT only once its EKF is aligned (so
    does the emulated PX4): those are checked in the arming test, which waits for that."""
    time.sleep(max(0.0, rig.t_rates_s + rig.cfg.link.rate_window_s + 1.0 - time.monotonic()))
    h = rig.link.health()
    assert h.requested_hz
    early = set(h.requested_hz) - set(rig.estimator_streams)
    _assert_rates(rig, early)
    imu = "HIGHRES_IMU"
    assert h.requested_hz[imu] == pytest.approx(15.0, rel=0.02)  # the paper's 15 Hz IMU path
    # under the application's names, which the pre-flight report reads ("attitude rate")
    assert h.requested_hz["ATTITUDE"] == pytest.approx(rig.cfg.link.attitude_rate_hz, rel=0.02)
    if "ATTITUDE" in early:
        assert h.rates_hz.get("ATTITUDE", 0.0) >= 0.8 * rig.cfg.link.attitude_rate_hz
    else:
        assert h.rates_hz.get("ATTITUDE", 0.0) == 0.0  # none before the estimator is ready


def test_clock_offset_within_2ms_on_loopback(rig: Rig):
    assert rig.wait(lambda: rig.link.health().clock_offset_s is not None, 5.0)
    time.sleep(1.0)
    est = rig.link.health()
    true = rig.true_clock_offset_s()
    assert abs(est.clock_offset_s - true) < 0.002, (est.clock_offset_s - true)
    assert est.rtt_s is not None and est.rtt_s < 0.05
    # telemetry is stamped on the ground clock: measured before it arrived, not long before
    samples = [s for s in rig.poll() if hasattr(s, "t_meas_s")]
    assert samples and all(0.0 <= s.t_recv_s - s.t_meas_s < 0.1 for s in samples)


def test_parameter_round_trip(rig: Rig):
    link = rig.link
    if rig.autopilot == "ardupilot":
        assert link.params.set("GUID_TIMEOUT", 1.0) == pytest.approx(1.0)
        assert link.params.get("GUID_TIMEOUT") == pytest.approx(1.0)
        assert link.params.set("DISARM_DELAY", 12) == 12.0
        assert link.params.get("MOT_THST_HOVER") == pytest.approx(rig.hover_param, abs=1e-6)
    else:
        assert link.params.set("COM_OF_LOSS_T", 1.0) == pytest.approx(1.0)
        assert link.params.set("COM_OBL_RC_ACT", 1) == 1.0
        assert link.params.get("MPC_THR_HOVER") == pytest.approx(rig.hover_param, abs=1e-6)
    with pytest.raises(CommandRejected):
        link.params.get("NO_SUCH_PARAM", timeout_s=1.5)
    setup = link.params.prepare_attitude_control()
    assert setup.thrust_is_thrust and not setup.angle_boost and setup.target_timeout_ok
    assert setup.hover_throttle_param == pytest.approx(rig.hover_param, abs=1e-6)
    if rig.autopilot == "ardupilot":
        assert int(link.params.get("GUID_OPTIONS")) & 8 and link.params.get("ATC_ANGLE_BOOST") == 0


def test_arming_refused_with_reason_then_accepted(rig: Rig):
    assert not rig.estimator_ready(), "rig set-up slower than the estimator start (machine load)"
    if rig.autopilot == "ardupilot":
        assert rig.link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted
        assert rig.link.status.mode is FlightMode.GUIDED_NOGPS
    res = rig.link.commands.arm()
    assert not res.accepted and res.reasons
    assert any(w in r for r in res.reasons for w in rig.estimator_words), res.reasons
    assert not rig.link.status.armed
    assert rig.wait(rig.estimator_ready, rig.estimator_wait_s, 0.1)
    if rig.estimator_streams:  # streaming now, at the requested rates (a whole rate window)
        t_ready = time.monotonic()
        rig.wait(lambda: time.monotonic() - t_ready > rig.cfg.link.rate_window_s + 0.5, 10.0, 0.1)
        _assert_rates(rig, set(rig.estimator_streams))
    res = rig.link.commands.arm()
    assert res.accepted, res
    assert rig.link.status.armed
    rig.poll()
    assert any(e.kind is LinkEventKind.ARMED and e.commanded for e in rig.events)


def test_hover_thrust_holds_height(rig: Rig):
    mg = rig.hover_thrust_n
    rig.link.set_hover_throttle(rig.hover_throttle, mg)  # the TRUE hover (or learned), for this test
    rig.fly(0.3, lambda: 0.2 * mg)
    if rig.autopilot == "px4":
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
    if rig.autopilot == "ardupilot":  # GUID_TIMEOUT: same mode, own altitude controller
        assert rig.link.status.mode is FlightMode.GUIDED_NOGPS
    else:  # the driver's offboard watchdog stopped MAVSDK's setpoint repeat: PX4 holds
        ev = [e for e in rig.events[n_events:] if e.kind is LinkEventKind.MODE_CHANGED]
        assert ev and not ev[0].commanded and ev[0].mode is FlightMode.HOLD
        assert ev[0].t_recv_s - t_stop < 2.5


def test_pilot_takeover_reported_within_one_heartbeat(rig: Rig):
    mg = rig.hover_thrust_n
    rig.fly(1.0, lambda: mg)
    if rig.autopilot == "px4":
        assert rig.link.commands.set_mode(FlightMode.OFFBOARD).accepted
    rig.fly(1.0, lambda: mg)
    n = len(rig.events)
    mode, t_switch = rig.pilot_switch()
    found = []

    def seen() -> bool:
        rig.target(mg)  # the ground station keeps streaming: the vehicle must ignore it
        found[:] = [e for e in rig.events[n:] if e.kind is LinkEventKind.MODE_CHANGED]
        return bool(found)

    assert rig.wait(seen, 3.0, 0.05)
    ev = found[0]
    assert ev.mode is mode and not ev.commanded
    assert ev.t_recv_s - t_switch <= 1.0 + 0.2  # one heartbeat period
    h = rig.height()
    rig.fly(2.0, lambda: 1.6 * mg)  # ignored in the pilot's mode
    assert abs(rig.height() - h) < 0.5


def test_link_loss_reported_within_2s(rig: Rig):
    n = len(rig.events)
    # alive: the newest valid message (the streams, ~100 a second) is younger than the 1 Hz
    # heartbeat; both drivers report both ages
    rig.poll()
    h = rig.link.health()
    assert h.message_age_s < 0.5 and h.message_age_s <= h.heartbeat_age_s + 1e-6, h
    rig.cut_link()
    t_stop = time.monotonic()
    assert rig.wait(lambda: not rig.link.health().connected, 3.0, 0.02)
    assert time.monotonic() - t_stop <= 2.0
    assert any(e.kind is LinkEventKind.LINK_LOST for e in rig.events[n:] + rig.poll())
    assert rig.link.health().message_age_s >= time.monotonic() - t_stop - 0.1  # nothing since
    with pytest.raises(LinkLost):
        rig.link.commands.arm(timeout_s=1.0)
