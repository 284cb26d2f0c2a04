"""The PX4-like emulator (the MAVSDK offboard path) with a bare pymavlink client, in lockstep."""

import math
import struct

import pytest

from drivers.mavlink.codec import mav
from drivers.mavlink.modes import Px4AutoSub, Px4Main, px4_custom_mode, px4_split
from tests.sim.mavclient import LEVEL, GcsClient

ACCEPTED, TEMP_REJECTED = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED
ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM
PX4 = ["sim.autopilot.personality=px4"]


def px4(*extra: str) -> GcsClient:
    return GcsClient([*PX4, *extra])


def mode_of(c: GcsClient) -> tuple[int, int]:
    c.send("command_long", 1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
    c.run(0.05)
    return px4_split(c.last("HEARTBEAT").custom_mode)


def test_identity_custom_mode_and_capabilities():
    c = px4()
    msgs = c.run(1.5)
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"][-1]
    assert (hb.type, hb.autopilot) == (2, mav.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert px4_split(hb.custom_mode) == (Px4Main.MANUAL, 0)
    assert {"SYS_STATUS", "EXTENDED_SYS_STATE"} <= {m.get_type() for m in msgs}  # default streams
    assert c.ack(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ACCEPTED
    v = c.last("AUTOPILOT_VERSION")
    assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert (v.flight_sw_version >> 24, (v.flight_sw_version >> 16) & 0xFF) == (1, 15)
    assert c.ack(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == ACCEPTED
    # set message interval keeps microseconds
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 105, 1e6 / 15, float("nan")) == ACCEPTED
    n = sum(m.get_type() == "HIGHRES_IMU" for m in c.run(4.0))
    assert n == pytest.approx(60, abs=2)


def test_integer_parameters_are_bytewise():
    c = px4()
    p = c.param("COM_OBL_RC_ACT")
    assert p.param_type == mav.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", p.param_value))[0] == 0
    wire = struct.unpack("<f", struct.pack("<i", 4))[0]
    r = c.set_param("COM_OBL_RC_ACT", wire, mav.MAV_PARAM_TYPE_INT32)
    assert struct.unpack("<i", struct.pack("<f", r.param_value))[0] == 4
    assert c.set_param("MPC_THR_HOVER", 0.42).param_value == pytest.approx(0.42)


def test_arming_refused_until_ready_and_offboard_needs_setpoints():
    c = px4("sim.autopilot.estimator_ready_s=3")
    c.run(0.5)
    t0 = c.t
    assert c.ack(ARM, 1) == TEMP_REJECTED
    assert "Preflight Fail: ekf2 missing data" in c.texts(t0)
    c.run(3.0)
    assert c.ack(ARM, 1) == ACCEPTED
    # no setpoint stream yet: OFFBOARD refused
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 129, Px4Main.OFFBOARD, 0) == TEMP_REJECTED
    c.run(0.5, each=lambda: c.target(LEVEL, 0.2))
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 129, Px4Main.OFFBOARD, 0) == ACCEPTED
    assert mode_of(c) == (Px4Main.OFFBOARD, 0)


def _offboard_flying(c: GcsClient, h: float = 4.0) -> None:
    c.run(2.1)
    assert c.ack(ARM, 1) == ACCEPTED
    c.run(0.3, each=lambda: c.target(LEVEL, 0.1))
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 129, Px4Main.OFFBOARD, 0) == ACCEPTED
    hover = c.world.hover_throttle

    def step() -> None:
        e = h - c.height()
        c.target(LEVEL, hover * (1.0 + min(max(0.8 * e - 1.2 * c.vz_up(), -0.5), 0.5)))

    c.run(12.0, step=0.05, each=step)
    assert c.height() == pytest.approx(h, abs=0.3)


@pytest.mark.parametrize("action,expect", [(1, (Px4Main.ALTCTL, 0)),
                                           (4, (Px4Main.AUTO, Px4AutoSub.LAND)),
                                           (0, (Px4Main.POSCTL, 0))])
def test_offboard_loss_failsafe_after_com_of_loss_t(action, expect):
    c = px4(f"sim.autopilot.px4_obl_rc_act={action}", "sim.autopilot.px4_of_loss_t_s=1.0")
    _offboard_flying(c)
    t_last = c.t
    c.run(1.3)
    assert mode_of(c) == (Px4Main.OFFBOARD, 0)  # 0.5 s stale + COM_OF_LOSS_T not over yet
    c.run(0.5)
    assert mode_of(c) == expect
    assert any("Offboard signal lost" in t for t in c.texts(t_last))
    if expect[0] != Px4Main.AUTO:
        h = c.height()
        c.run(3.0)
        assert c.height() == pytest.approx(h, abs=0.5) and c.emu.armed


def test_pilot_switch_to_altitude_mode_and_auto_disarm_after_landing():
    c = GcsClient(data={"sim": {"autopilot": {"personality": "px4"},
                                "pilot_events": [{"t_s": 16.0, "kind": "mode",
                                                  "value": "ALT_HOLD"}]}})
    _offboard_flying(c)
    assert c.t < 16.0
    hover = c.world.hover_throttle
    c.run(16.0 - c.t + 0.05, each=lambda: c.target(LEVEL, hover))
    assert mode_of(c) == (Px4Main.ALTCTL, 0)
    h = c.height()
    c.run(3.0, each=lambda: c.target(LEVEL, 1.0))  # offboard setpoints ignored in ALTCTL
    assert c.height() == pytest.approx(h, abs=0.3)
    assert c.ack(mav.MAV_CMD_NAV_LAND) == ACCEPTED
    c.run(12.0)
    assert c.world.truth.landed
    assert not c.emu.armed  # COM_DISARM_LAND after the touchdown


def test_takeoff_to_mis_takeoff_alt_then_hold():
    c = px4()
    c.run(2.1)
    assert c.ack(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float("nan")) == mav.MAV_RESULT_DENIED
    assert c.ack(ARM, 1) == ACCEPTED
    assert c.ack(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float("nan")) == ACCEPTED
    c.run(8.0)
    assert c.height() == pytest.approx(2.5, abs=0.2)  # MIS_TAKEOFF_ALT
    assert mode_of(c) == (Px4Main.AUTO, Px4AutoSub.LOITER)
    assert math.isfinite(c.world.truth.p_ned[0])
    assert px4_custom_mode(Px4Main.AUTO, Px4AutoSub.LOITER) == (4 << 16) | (3 << 24)


def test_estimator_streams_only_once_ready_as_px4_v115():
    """PX4's EKF publishes vehicle_attitude / vehicle_global_position only once aligned (SIH:
    30-35 s): no ATTITUDE, ATTITUDE_QUATERNION or GLOBAL_POSITION_INT before, requested or not."""
    c = px4("sim.autopilot.estimator_ready_s=3")
    c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 1e6 / 15)
    early = {m.get_type() for m in c.run(2.5)}
    assert not early & {"ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT"}
    assert "LOCAL_POSITION_NED" in early
    late = [m.get_type() for m in c.run(2.0)]
    assert late.count("ATTITUDE_QUATERNION") >= 12 and "GLOBAL_POSITION_INT" in late  # 15 Hz


def test_timesync_reply_addressed_like_px4_v115():
    """v1.15 leaves the reply's target_system / target_component uninitialised (200 / 111 on SIH):
    a client that drops messages for another system (MAVSDK 4.x) never sees it."""
    c = px4()
    c.run(0.2)
    c.send("timesync", 0, 123456789)
    replies = [m for m in c.run(0.2) if m.get_type() == "TIMESYNC" and m.ts1 == 123456789]
    assert len(replies) == 1 and replies[0].tc1 > 0
    raw = bytes(replies[0].get_msgbuf())
    assert raw[0] == 0xFD and raw[1] == 18  # the MAVLink 2 extension fields are there
    assert tuple(raw[10 + 16:10 + 18]) == (200, 111)
