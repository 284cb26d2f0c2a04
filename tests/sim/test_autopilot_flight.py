"""The ArduPilot-like emulator in flight: arming, spool-up, auto-disarm, SET_ATTITUDE_TARGET thrust
semantics (GUID_OPTIONS bit 3, angle boost), GUID_TIMEOUT, take-off, LAND, GCS failsafe and the
scripted pilot, against the real simulated world in lockstep."""

import math

import pytest

from drivers.mavlink.codec import mav
from groundstation.core.frames import euler_to_quat, quat_to_rot
from tests.sim.mavclient import LEVEL, GcsClient, arm_guided_nogps, climb_to

ACCEPTED, FAILED = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_FAILED
ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM


def armed(c: GcsClient) -> bool:
    c.send("command_long", 1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
    c.run(0.05)
    return bool(c.last("HEARTBEAT").base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def test_arming_refused_with_reasons_until_the_estimator_is_ready():
    c = GcsClient(["sim.autopilot.estimator_ready_s=3.0"])
    c.run(0.5)
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 20) == ACCEPTED
    t0 = c.t
    assert c.ack(ARM, 1) == FAILED
    texts = c.texts(t0)
    assert texts and all(t.startswith("Arm: ") for t in texts)
    assert "Arm: AHRS: EKF3 still initialising" in texts
    assert not armed(c)
    c.run(3.0 - c.vehicle_t + 0.1)
    assert c.ack(ARM, 1) == ACCEPTED
    assert armed(c)
    assert c.ack(ARM, 0) == ACCEPTED and not armed(c)


def test_force_arm_skips_the_checks():
    c = GcsClient(["sim.autopilot.estimator_ready_s=30"])
    c.run(0.5)
    assert c.ack(ARM, 1, 2989) == ACCEPTED and armed(c)


def test_spool_up_then_auto_disarm_after_disarm_delay():
    c = GcsClient(["sim.autopilot.disarm_delay_s=4"])
    c.run(2.1)
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 20) == ACCEPTED
    c.set_param("GUID_OPTIONS", 8.0, mav.MAV_PARAM_TYPE_INT32)
    assert c.ack(ARM, 1) == ACCEPTED
    t_arm = c.t
    c.run(1.8, each=lambda: c.target(LEVEL, 1.0))
    assert c.height() < 0.005  # motors at minimum for the spool-up, whatever the demand
    c.run(1.2, each=lambda: c.target(LEVEL, 1.0))
    assert c.height() > 0.3  # full thrust once spooled
    c2 = GcsClient(["sim.autopilot.disarm_delay_s=4"])
    c2.run(2.1)
    assert c2.ack(mav.MAV_CMD_DO_SET_MODE, 1, 20) == ACCEPTED
    assert c2.ack(ARM, 1) == ACCEPTED
    t_arm = c2.t
    c2.run(3.5)  # armed, on the ground, no positive demand
    assert armed(c2)
    c2.run(1.0)
    assert not armed(c2)
    disarm_t = next(t for t, m in c2.log if m.get_type() == "STATUSTEXT"
                    and "DISARM_DELAY" in m.text)
    assert disarm_t - t_arm == pytest.approx(4.0, abs=0.1)


def test_thrust_is_a_climb_rate_when_guid_options_bit3_is_clear():
    c = GcsClient()
    arm_guided_nogps(c, thrust_mode=False)
    c.run(5.0, each=lambda: c.target(LEVEL, 0.75))
    assert c.vz_up() == pytest.approx((0.75 - 0.5) * 2 * 2.5, abs=0.1)  # 1.25 m/s (SITL: 1.23)
    c.run(4.0, each=lambda: c.target(LEVEL, 0.5))
    assert abs(c.vz_up()) < 0.1
    h = c.height()
    c.run(3.0, each=lambda: c.target(LEVEL, 0.5))
    assert c.height() == pytest.approx(h, abs=0.1)
    c.run(4.0, each=lambda: c.target(LEVEL, 0.3))
    assert c.vz_up() == pytest.approx(-(0.5 - 0.3) * 2 * 1.5, abs=0.1)


def test_thrust_as_thrust_hover_throttle_parameter_is_not_the_truth():
    c = GcsClient()
    param = c.param("MOT_THST_HOVER").param_value  # before flight (it is learned in flight)
    arm_guided_nogps(c)
    climb_to(c, 5.0)
    true_hover = c.world.hover_throttle
    v0 = c.vz_up()
    c.run(3.0, each=lambda: c.target(LEVEL, true_hover))
    assert abs(c.vz_up() - v0) < 0.1  # no vertical acceleration at the TRUE hover throttle
    assert param == pytest.approx(0.39, abs=1e-6) and true_hover == pytest.approx(0.36)
    c.run(3.0, each=lambda: c.target(LEVEL, param))
    assert c.vz_up() - v0 > 1.0  # MOT_THST_HOVER climbs: the ground station must estimate
    # MOT_HOVER_LEARN = 2: the parameter drifts towards the throttle actually flown
    learned = c.param("MOT_THST_HOVER").param_value
    assert true_hover < learned < param


@pytest.mark.parametrize("boost", [1, 0])
def test_angle_boost_divides_thrust_by_cos_tilt(boost):
    c = GcsClient([f"sim.autopilot.angle_boost={boost}"])
    arm_guided_nogps(c)
    climb_to(c, 8.0, settle_s=1.0)
    q = euler_to_quat(math.radians(20.0), 0.0, 0.0)
    c.run(1.5, each=lambda: c.target(q, 0.3))
    tilt = math.acos(quat_to_rot(c.world.truth.q_ned_frd)[2, 2])
    assert math.degrees(tilt) == pytest.approx(20.0, abs=1.0)
    expect = 0.3 * c.world.thrust_max_n / (math.cos(tilt) if boost else 1.0)
    assert c.world.truth.thrust_n == pytest.approx(expect, rel=0.02)


def test_guid_timeout_levels_and_holds_altitude_still_armed():
    c = GcsClient(["sim.autopilot.guid_timeout_s=1.0"])
    arm_guided_nogps(c)
    climb_to(c, 5.0, settle_s=1.0)
    q = euler_to_quat(math.radians(5.0), 0.0, math.radians(30.0))
    hover = c.world.hover_throttle
    c.run(1.5, each=lambda: c.target(q, hover * 1.15))  # climbing and tilted when targets stop
    assert c.vz_up() > 0.8
    c.run(0.9)
    assert c.vz_up() > 0.5  # still flying the last target before GUID_TIMEOUT
    c.run(4.0)
    assert abs(c.vz_up()) < 0.15
    h = c.height()
    c.run(3.0)
    assert c.height() == pytest.approx(h, abs=0.15)
    r, p, y = [math.degrees(a) for a in __import__("groundstation.core.frames", fromlist=["x"])
               .quat_to_euler(c.world.truth.q_ned_frd)]
    assert abs(r) < 2.0 and abs(p) < 2.0 and y == pytest.approx(30.0, abs=2.0)  # level, yaw kept
    assert armed(c) and c.last("HEARTBEAT").custom_mode == 20
    # a new target takes over again
    c.run(2.0, each=lambda: c.target(LEVEL, hover * 1.2))
    assert c.vz_up() > 0.5


def test_invalid_targets_and_targets_outside_guided_are_ignored():
    c = GcsClient()
    arm_guided_nogps(c)
    climb_to(c, 4.0, settle_s=0.5)
    n = c.emu.invalid_targets
    c.run(0.5, each=lambda: c.target(LEVEL, 0.9, type_mask=0b111 | 64))  # throttle ignored
    c.run(0.5, each=lambda: c.target((0.9, 0.0, 0.0, 0.0), 0.9))  # not unit length
    c.run(0.5, each=lambda: c.target(LEVEL, 0.9, type_mask=0b001))  # some rates only
    assert c.emu.invalid_targets - n >= 30
    assert abs(c.vz_up()) < 0.5  # it stopped instead of climbing at thrust 0.9
    c.send("set_mode", 1, 1, 2)  # ALT_HOLD
    c.run(0.2)
    before = c.emu.targets_received
    c.run(1.0, each=lambda: c.target(LEVEL, 1.0))
    assert c.emu.targets_received == before


def test_takeoff_in_guided_and_land_with_disarm():
    c = GcsClient(["sim.autopilot.land_alt_low_m=4"])
    c.run(2.1)
    assert c.ack(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6) == FAILED  # not armed/not GUIDED
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 4) == ACCEPTED
    assert c.ack(ARM, 1) == ACCEPTED
    assert c.ack(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 8) == ACCEPTED
    c.run(10.0)
    assert c.height() == pytest.approx(8.0, abs=0.3)
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 9) == ACCEPTED
    c.run(2.5)
    assert c.vz_up() == pytest.approx(-1.5, abs=0.1)  # WPNAV_SPEED_DN
    c.run(5.0)
    assert c.height() < 4.0 and c.vz_up() == pytest.approx(-0.5, abs=0.1)  # LAND_SPEED
    c.run(10.0)
    assert c.world.truth.landed and not c.world.truth.collided
    assert not armed(c)


def test_gcs_failsafe_lands_when_the_ground_station_goes_silent():
    c = GcsClient(["sim.autopilot.fs_gcs_enable=5", "sim.autopilot.fs_gcs_timeout_s=2"])
    arm_guided_nogps(c)
    climb_to(c, 5.0, settle_s=0.5)
    c.heartbeat = False
    t0 = c.t
    c.run(1.5)
    assert "GCS Failsafe" not in c.texts(t0)
    # a heartbeat from another GCS system id does not count (ArduPilot: SYSID_MYGCS only)
    other = GcsClient.__new__(GcsClient)
    c.gs.write(__import__("drivers.mavlink.codec", fromlist=["x"]).MavCodec(7, 190).encode(
        "heartbeat", 6, 8, 0, 0, 4))
    del other
    c.run(1.5)
    assert "GCS Failsafe" in c.texts(t0)
    assert c.last("HEARTBEAT").custom_mode == 9  # LAND (FS_GCS_ENABLE 5)
    c.heartbeat = True
    c.run(1.5)
    assert "GCS Failsafe Cleared" in c.texts(t0)


def test_scripted_pilot_switch_to_alt_hold_holds_altitude_and_ignores_targets():
    c = GcsClient(data={"sim": {"pilot_events": [{"t_s": 14.0, "kind": "mode",
                                                  "value": "ALT_HOLD"}]}})
    arm_guided_nogps(c)
    climb_to(c, 5.0, settle_s=0.5)
    assert c.t < 14.0
    hover = c.world.hover_throttle
    c.run(14.0 - c.t + 0.05, each=lambda: c.target(LEVEL, hover))
    c.run(1.05)
    assert c.last("HEARTBEAT").custom_mode == 2
    h = c.height()
    c.run(5.0, each=lambda: c.target(LEVEL, 1.0))  # full thrust targets: ignored in ALT_HOLD
    assert c.height() == pytest.approx(h, abs=0.3) and armed(c)


def vz_trace(c: GcsClient, duration_s: float, each=None) -> list[float]:
    """The true climb rate every 0.1 s for ``duration_s`` (targets from ``each`` at 20 Hz)."""
    out = []
    for _ in range(round(duration_s / 0.1)):
        c.run(0.1, step=0.05, each=each)
        out.append(c.vz_up())
    return out


@pytest.mark.parametrize("phases", [[(0.5, 6.0)], [(0.5, 3.0), (0.15, 3.0)]],
                         ids=["climbing-14mps", "descending-8mps"])
def test_clearing_guid_options_in_flight_makes_thrust_05_hold_at_once(phases):
    # SITL contract (MAVLINK.md): thrust-as-thrust far from hover, then GUID_OPTIONS 0 while armed
    # in GUIDED_NOGPS: 0.5 is now "climb rate 0": ArduPilot re-initialises its altitude
    # controller and brakes with the overspeed gain, holding within 4 s from any climb rate
    c = GcsClient()
    arm_guided_nogps(c)
    for thr, dur in phases:
        c.run(dur, step=0.05, each=lambda thr=thr: c.target(LEVEL, thr))
    vz0 = c.vz_up()
    assert abs(vz0) > 7.0  # far from a hold when the option is cleared
    pv = c.set_param("GUID_OPTIONS", 0.0, mav.MAV_PARAM_TYPE_INT32)
    assert pv is not None and pv.param_value == 0.0 and armed(c)
    trace = vz_trace(c, 4.0, each=lambda: c.target(LEVEL, 0.5))
    assert abs(trace[9]) < abs(vz0) - 3.0  # braking within 1 s: the switch took effect at once
    assert abs(trace[-1]) < 0.3, trace
    h = c.height()
    c.run(2.0, step=0.05, each=lambda: c.target(LEVEL, 0.5))
    assert c.height() == pytest.approx(h, abs=0.3) and abs(c.vz_up()) < 0.3
    assert c.last("HEARTBEAT").custom_mode == 20


@pytest.mark.parametrize("phases", [[(1.25, 1.5)], [(0.5 / 0.36, 3.0), (0.5, 2.0)]],
                         ids=["climbing", "descending"])
def test_guid_timeout_brakes_to_a_hold_without_overshoot(phases):
    # SITL contract: targets stop with the vehicle moving (thrust mode); after GUID_TIMEOUT it
    # levels, brakes and holds its altitude (|climb| < 0.3 m/s), never sinking back after a climb
    # (nor rising after a descent): the old emulator overshot to -0.4 m/s after braking a climb
    c = GcsClient(["sim.autopilot.guid_timeout_s=1.0"])
    arm_guided_nogps(c)
    hover = c.world.hover_throttle
    for f, dur in phases:
        c.run(dur, step=0.05, each=lambda f=f: c.target(LEVEL, hover * f))
    c.run(1.0)  # GUID_TIMEOUT: still flying the last target
    vz0 = c.vz_up()
    assert abs(vz0) > 1.5
    trace = vz_trace(c, 4.0)
    sign = 1.0 if vz0 > 0 else -1.0
    assert min(sign * v for v in trace) > -0.3, trace  # no overshoot through zero
    assert max(abs(v) for v in trace[20:]) < 0.3, trace  # holding 2 s after the timeout
    h = c.height()
    c.run(2.0)
    assert c.height() == pytest.approx(h, abs=0.2) and not c.world.truth.on_ground
    assert armed(c) and c.last("HEARTBEAT").custom_mode == 20
