"""The ArduPilot driver in lockstep (threaded=False): one process, simulated time, MAVLink bytes
over an in-memory pipe; commands that wait advance the simulation through the clock's sleep."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from drivers.mavlink.codec import mav
from drivers.sim.autopilot import ArduPilotEmulator
from groundstation.core.types import (
    AttitudeSample,
    FlightMode,
    ImuSample,
    PositionSample,
    StatusText,
    VehicleStatus,
)
from groundstation.ports import CommandRejected, LinkEventKind
from tests.links.lockrig import make_lockrig


def test_connect_rates_and_clock_in_lockstep():
    r = make_lockrig()
    assert not [t for t in threading.enumerate() if t.name == "mavlink-reader"]
    ident = r.link.connect(5.0)
    assert ident.firmware == "4.7.0-dev" and ident.system_id == 1
    assert all(r.link.request_rates(r.cfg.link.rates_hz()).values())
    r.idle(5.0)
    h = r.link.health()
    assert h.rates_hz["ATTITUDE"] == pytest.approx(1000 / 66, rel=0.01)  # whole milliseconds
    assert h.rates_hz["HIGHRES_IMU"] == pytest.approx(1000 / 66, rel=0.01)
    assert h.requested_hz["HIGHRES_IMU"] == pytest.approx(1000 / 66)
    # ground = vehicle + offset; the lockstep clock runs 1000 s ahead of the vehicle's
    assert h.clock_offset_s == pytest.approx(1000.0, abs=0.003)
    kinds = {type(s) for s in r.samples}
    assert {AttitudeSample, ImuSample, PositionSample, VehicleStatus, StatusText} <= kinds
    imu = [s for s in r.samples if isinstance(s, ImuSample)]
    assert all(s.t_meas_s <= s.t_recv_s < s.t_meas_s + 0.051 for s in imu)  # polled at 20 Hz
    assert imu[-1].accel_frd[2] == pytest.approx(-9.81, abs=0.3)
    assert r.link.to_ground_time(10.0) == pytest.approx(1010.0, abs=0.003)


def test_arm_refused_then_accepted_and_mode_confirmed():
    r = make_lockrig(("sim.autopilot.estimator_ready_s=5",))
    r.link.connect()
    res = r.link.commands.arm()
    assert not res.accepted and res.result == mav.MAV_RESULT_FAILED
    assert "Arm: AHRS: EKF3 still initialising" in res.reasons
    assert r.link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted
    assert r.link.status.mode is FlightMode.GUIDED_NOGPS
    assert not r.link.commands.set_mode(FlightMode.HOLD).accepted  # not an ArduPilot mode
    r.idle(5.0)
    assert r.link.commands.arm().accepted and r.link.status.armed
    r.poll()
    assert [e.commanded for e in r.events if e.kind is LinkEventKind.MODE_CHANGED] == [True]
    assert r.link.commands.disarm().accepted and not r.link.status.armed


def test_hover_target_timeout_and_scripted_pilot_takeover():
    r = make_lockrig(("sim.autopilot.guid_timeout_s=1.0",),
                     data={"sim": {"pilot_events": [{"t_s": 40.0, "kind": "mode",
                                                     "value": "ALT_HOLD"}]}})
    r.link.connect()
    r.ready_to_fly()
    r.settle_at(3.0)
    mg = r.world.hover_thrust_n
    hs = []
    for _ in range(200):  # 10 s at the true hover thrust
        r.fly(0.05, lambda: mg)
        hs.append(r.height())
    assert max(hs) - min(hs) < 0.3
    # targets stop: GUID_TIMEOUT, then ArduPilot's own altitude hold, still armed, same mode
    r.idle(4.0)
    assert abs(r.world.truth.v_ned[2]) < 0.15 and r.link.status.armed
    assert r.link.status.mode is FlightMode.GUIDED_NOGPS
    # the scripted pilot switches to ALT_HOLD at t = 40 s
    assert r.world.t_s < 39.0
    n = len(r.events)
    r.fly(41.2 - r.world.t_s, lambda: mg)
    ev = [e for e in r.events[n:] if e.kind is LinkEventKind.MODE_CHANGED]
    assert ev and ev[0].mode is FlightMode.ALT_HOLD and not ev[0].commanded
    assert ev[0].t_recv_s - (r.clock.epoch_s + 40.0) <= 1.0  # within one heartbeat


def test_angle_boost_compensated_when_left_on():
    r = make_lockrig(("link.disable_angle_boost=false",))
    r.link.connect()
    r.ready_to_fly()
    setup = r.link.params.prepare_attitude_control()
    assert setup.angle_boost and setup.angle_boost_compensated
    r.settle_at(5.0)
    from groundstation.core.frames import euler_to_quat

    q = euler_to_quat(np.radians(15.0), 0.0, 0.0)
    for _ in range(40):
        r.target(10.0, q)
        r.clock.sleep(0.02)
        r.poll()
    # ArduPilot boosts by 1/cos(tilt); the driver sent cos(tilt) x: the collective is what we asked
    assert r.world.truth.thrust_n == pytest.approx(10.0, rel=0.03)


def test_vehicle_reboot_detected_rates_requested_again():
    r = make_lockrig()
    r.link.connect()
    r.link.request_rates({"ATTITUDE": 10.0, "HIGHRES_IMU": 15.0})
    r.idle(4.0)
    r.runner.advance_to(r.world.t_s)  # nothing pending
    r.emu.reboot()
    r.idle(4.0)
    assert any(e.kind is LinkEventKind.VEHICLE_REBOOT for e in r.events)
    h = r.link.health()
    assert h.reboots_detected == 1
    assert h.rates_hz["ATTITUDE"] == pytest.approx(10.0, rel=0.05)  # re-requested by the driver
    # re-synced on TIMESYNC; polled at 20 Hz here, so the reply waits up to 50 ms in the pipe and
    # the midpoint assumption is off by up to half of that
    assert h.clock_offset_s == pytest.approx(1000.0 + (r.world.t_s - r.emu.time_boot_s), abs=0.028)
    att = [s for s in r.samples if isinstance(s, AttitudeSample)]
    assert np.all(np.diff([s.t_meas_s for s in att]) > 0)  # ground time keeps increasing


class SilentImuEmulator(ArduPilotEmulator):
    """A vehicle that accepts HIGHRES_IMU and ATTITUDE requests but sends no HIGHRES_IMU and
    ATTITUDE at half the rate (firmware quirks the driver must notice)."""

    def _set_message_interval(self, p, t):
        res = super()._set_message_interval(p, t)
        if int(p[0]) == mav.MAVLINK_MSG_ID_HIGHRES_IMU:
            self.ep.set_interval(int(p[0]), 0.0, t)
        elif int(p[0]) == mav.MAVLINK_MSG_ID_ATTITUDE and self.ep.interval_of(30) > 0:
            self.ep.set_interval(30, 2.0 * self.ep.interval_of(30), t)
        return res


def test_imu_fallback_and_low_rate_reported():
    r = make_lockrig(emulator_cls=SilentImuEmulator)
    r.link.connect()
    assert all(r.link.request_rates({"ATTITUDE": 20.0, "HIGHRES_IMU": 15.0}).values())
    r.idle(8.0)
    kinds = {e.kind: e for e in r.events}
    assert "SCALED_IMU" in kinds[LinkEventKind.IMU_FALLBACK].detail
    assert "ATTITUDE" in kinds[LinkEventKind.RATE_LOW].detail
    imu = [s for s in r.samples if isinstance(s, ImuSample)]
    assert imu and imu[-1].accel_frd[2] == pytest.approx(-9.81, abs=0.3)  # from SCALED_IMU
    assert r.link.health().rates_hz.get("SCALED_IMU", 0) == pytest.approx(15.15, rel=0.05)


def test_parameters_and_refusals_in_lockstep():
    r = make_lockrig()
    r.link.connect()
    assert r.link.params.set("GUID_OPTIONS", 8) == 8.0
    assert r.link.params.set("DISARM_DELAY", 300) == 127.0  # int8 clamp, confirmed value returned
    assert r.link.params.set("FORMAT_VERSION", 3) == 120.0  # read-only: unchanged
    with pytest.raises(CommandRejected):
        r.link.params.get("NOPE", timeout_s=1.0)
    with pytest.raises(CommandRejected):
        r.link.params.set("GUID_TIMEOUT", float("nan"))
    with pytest.raises(CommandRejected):  # no hover map yet
        r.target(5.0)
    assert not r.link.commands.takeoff(5.0).accepted  # NAV_TAKEOFF needs GUIDED and armed


def _run(seed: int) -> np.ndarray:
    r = make_lockrig((f"sim.seed={seed}",))
    r.link.connect()
    r.link.request_rates(r.cfg.link.rates_hz())
    r.ready_to_fly()
    r.fly(3.0, lambda: 1.1 * r.world.hover_thrust_n)
    return np.concatenate([r.world.truth.p_ned, r.world.truth.v_ned,
                           [s.t_meas_s for s in r.samples if isinstance(s, ImuSample)][-5:]])


def test_lockstep_is_deterministic():
    a, b = _run(3), _run(3)
    assert np.array_equal(a, b)
    assert -a[2] > 0.5  # it flew
