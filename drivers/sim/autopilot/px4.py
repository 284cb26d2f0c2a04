"""An autopilot emulator that behaves like PX4 (v1.15) for the MAVSDK offboard path.

- HEARTBEAT: quadrotor, MAV_AUTOPILOT_PX4; ``custom_mode`` packs main mode (bits 16-23) and sub mode
  (bits 24-31), e.g. OFFBOARD = main 6, AUTO_LOITER = main 4 / sub 3; base_mode has
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (+128 armed).
- MAVSDK's handshake: REQUEST_MESSAGE(AUTOPILOT_VERSION) and REQUEST_AUTOPILOT_CAPABILITIES answered
  with capabilities including MAVLINK2 and PARAM_ENCODE_BYTEWISE (integer parameters travel
  byte-wise in the float field), PING answered, the parameter protocol, SET_MESSAGE_INTERVAL in µs.
- default streams at modest rates (PX4 streams without being asked, unlike ArduPilot); ATTITUDE,
  ATTITUDE_QUATERNION and GLOBAL_POSITION_INT only once the estimator is ready (PX4's EKF publishes
  vehicle_attitude and vehicle_global_position only once aligned: v1.15 SIH, 30-35 s after boot;
  requested or not, nothing of them before).
- TIMESYNC answered as v1.15 answers it (mavlink_timesync.cpp: the reply's ``target_system`` /
  ``target_component`` are left uninitialised; measured 200 / 111 on SIH): a client that drops
  messages addressed to another system (MAVSDK 4.x does) never sees the reply.
- offboard: SET_ATTITUDE_TARGET (quaternion + normalised thrust 0..1, no angle boost) is stored in
  any mode; switching to OFFBOARD is refused (TEMPORARILY_REJECTED) unless setpoints arrived in the
  last 0.5 s; in OFFBOARD, setpoints missing 0.5 s + COM_OF_LOSS_T trigger the COM_OBL_RC_ACT
  failsafe (position/altitude hold, land, hold).
- arming refused until the estimator is ready ("Preflight Fail: ..."), auto-disarm
  COM_DISARM_PRFLT after arming without take-off and COM_DISARM_LAND after landing; NAV_TAKEOFF
  (AUTO_TAKEOFF to MIS_TAKEOFF_ALT, then AUTO_LOITER), NAV_LAND, data-link loss (NAV_DLL_ACT),
  scripted pilot mode switches ("ALT_HOLD" = ALTCTL).
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np

from drivers.mavlink.codec import mav
from drivers.mavlink.modes import PX4_MODES, Px4AutoSub, Px4Main, px4_custom_mode, px4_mode_name
from drivers.sim.autopilot.base import EmulatorBase
from drivers.sim.autopilot.flight import Demand, DemandKind
from drivers.sim.autopilot.params import ParamTable, px4_params
from groundstation.core.types import FlightMode

OFFBOARD_STALE_S = 0.5
ESTIMATOR_STREAMS = frozenset({mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                               mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT})
PX4_TIMESYNC_TARGET_GARBAGE = (200, 111)
TIMESYNC_CRC_EXTRA = 34
FORCE_MAGIC = 21196.0
NOT_ARMABLE = {(Px4Main.AUTO, Px4AutoSub.LAND), (Px4Main.AUTO, Px4AutoSub.RTL)}
DEFAULT_STREAMS_HZ = {
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0, mav.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5, mav.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    mav.MAVLINK_MSG_ID_VFR_HUD: 4.0, mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}


class Px4Emulator(EmulatorBase):
    AUTOPILOT = mav.MAV_AUTOPILOT_PX4
    FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0 release
    CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
    NAME = "PX4 (emulated)"

    def __init__(self, world: Any, cfg: Any, transport: Any):
        super().__init__(world, cfg, transport)
        self._on_reboot()

    def _on_reboot(self) -> None:
        self.main, self.sub = int(Px4Main.MANUAL), 0
        self.setpoint: tuple[np.ndarray, float] | None = None
        self.setpoint_t: float | None = None
        self.setpoints_received = 0
        self.offboard_failsafe = False
        self.dl_failsafe = False
        self.takeoff_goal_m: float | None = None
        self._announced_ready = False
        t = self.time_boot_s
        for mid, hz in DEFAULT_STREAMS_HZ.items():
            if mid == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED and not self.apc.gps:
                continue
            self.ep.set_interval(mid, 1.0 / hz, t)

    # --- identity -----------------------------------------------------------------------------

    def _make_params(self, hover: float) -> ParamTable:
        a = self.apc
        return px4_params(hover=hover, of_loss_t_s=a.px4_of_loss_t_s, obl_rc_act=a.px4_obl_rc_act,
                          dl_loss_act=a.px4_dl_loss_act, sysid=a.system_id)

    def _heartbeat_fields(self) -> tuple[int, int, int]:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED \
            | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.main in (Px4Main.AUTO, Px4Main.OFFBOARD):
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        status = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        if self.offboard_failsafe or self.dl_failsafe:
            status = mav.MAV_STATE_CRITICAL
        return base, px4_custom_mode(self.main, self.sub), status

    @property
    def flight_mode(self) -> FlightMode:
        for mode, (m, s) in PX4_MODES.items():
            if m == self.main and (self.main != Px4Main.AUTO or s == self.sub):
                return mode
        return FlightMode.UNKNOWN

    def hover_param(self) -> float:
        return self.params.get("MPC_THR_HOVER")

    def speed_up_mps(self) -> float:
        return self.params.get("MPC_Z_VEL_MAX_UP")

    def speed_dn_mps(self) -> float:
        return self.params.get("MPC_Z_VEL_MAX_DN")

    def land_speed_mps(self) -> float:
        return self.params.get("MPC_LAND_SPEED")

    def land_alt_low_m(self) -> float:
        return 1.0

    # --- streams and TIMESYNC as v1.15 has them ---------------------------------------------------

    def withheld(self, msg_id: int) -> bool:
        return msg_id in ESTIMATOR_STREAMS and not self.estimator_ready

    def _timesync_reply(self, tc1_ns: int, ts1: int) -> None:
        """The MAVLink 2 reply with PX4's stack garbage in the target fields (module docstring);
        the plain one when signing (the emulator's signed links are not PX4's)."""
        if self.ep.signing:
            super()._timesync_reply(tc1_ns, ts1)
            return
        from pymavlink.mavutil import x25crc

        codec = self.ep.codec
        with codec._lock:  # noqa: SLF001 - the sequence number is the codec's
            seq = codec._mav.seq  # noqa: SLF001
            codec._mav.seq = (seq + 1) % 256  # noqa: SLF001
            codec.sent += 1
        payload = struct.pack("<qqBB", tc1_ns, ts1, *PX4_TIMESYNC_TARGET_GARBAGE)
        head = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, self.ep.system_id, 1,
                           111 & 0xFFFF, 111 >> 16)
        crc = x25crc(head[1:] + payload)
        crc.accumulate(bytes([TIMESYNC_CRC_EXTRA]))
        if not self.ep.muted:
            self.ep.transport.write(head + payload + struct.pack("<H", crc.crc))

    # --- message intervals (PX4 keeps microseconds) -------------------------------------------

    def _set_message_interval(self, p: list[float], t: float) -> int:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return mav.MAV_RESULT_DENIED
        mid, interval_us = int(p[0]), int(p[1])
        from drivers.sim.autopilot.telemetry import BUILDERS

        if mid not in BUILDERS and mid != mav.MAVLINK_MSG_ID_HEARTBEAT:
            return mav.MAV_RESULT_DENIED
        if mid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return mav.MAV_RESULT_ACCEPTED
        if interval_us == -1:
            self.ep.set_interval(mid, 0.0, t)
        elif interval_us == 0:
            hz = DEFAULT_STREAMS_HZ.get(mid, 0.0)
            self.ep.set_interval(mid, 1.0 / hz if hz else 0.0, t)
        elif interval_us < 0:
            return mav.MAV_RESULT_DENIED
        else:
            self.ep.set_interval(mid, max(interval_us, 1000) * 1e-6, t)
        return mav.MAV_RESULT_ACCEPTED

    # --- arming and modes ---------------------------------------------------------------------

    def _arm_disarm(self, p: list[float], t: float) -> int:
        if p[0] == 1.0:
            if self.armed:
                return mav.MAV_RESULT_ACCEPTED
            if p[1] != FORCE_MAGIC:
                fails = []
                if not self.estimator_ready:
                    fails.append("Preflight Fail: ekf2 missing data")
                if (self.main, self.sub) in NOT_ARMABLE:
                    fails.append("Arming denied: not in a manual or auto-armable mode")
                if fails:
                    for text in fails + ["Arming denied: Resolve system health failures first"]:
                        self.statustext(mav.MAV_SEVERITY_CRITICAL, text)
                    return mav.MAV_RESULT_TEMPORARILY_REJECTED
            self.flight.arm(t)
            self.statustext(mav.MAV_SEVERITY_INFO, "Armed by external command")
            return mav.MAV_RESULT_ACCEPTED
        if p[0] == 0.0:
            if not self.armed:
                return mav.MAV_RESULT_ACCEPTED
            if p[1] != FORCE_MAGIC and not self.flight.s.landed:
                self.statustext(mav.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                return mav.MAV_RESULT_DENIED
            self._disarm("external command")
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _disarm(self, why: str) -> None:
        if self.armed:
            self.flight.disarm()
            self.takeoff_goal_m = None
            self.statustext(mav.MAV_SEVERITY_INFO, f"Disarmed by {why}")

    def _set_mode(self, base_mode: float, custom: float, t: float, sub: float | None) -> int:
        """DO_SET_MODE: param1 base mode, param2 main mode, param3 sub mode. SET_MODE:
        custom_mode."""
        if not (math.isfinite(base_mode) and math.isfinite(custom)):
            return mav.MAV_RESULT_DENIED
        if int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED == 0:
            return mav.MAV_RESULT_DENIED
        if sub is None:  # SET_MODE carries the packed custom_mode
            c = int(custom)
            main, sb = (c >> 16) & 0xFF, (c >> 24) & 0xFF
        else:
            main, sb = int(custom), int(sub) if math.isfinite(sub) else 0
        return self.change_mode(main, sb, t)

    def change_mode(self, main: int, sub: int, t: float) -> int:
        if main not in {int(m) for m in Px4Main}:
            return mav.MAV_RESULT_DENIED
        if main != Px4Main.AUTO:
            sub = 0
        if (main, sub) == (self.main, self.sub):
            return mav.MAV_RESULT_ACCEPTED
        if main == Px4Main.OFFBOARD and not self._offboard_fresh(t):
            self.statustext(mav.MAV_SEVERITY_CRITICAL,
                            "Switching to Offboard is currently not available")
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        if main == Px4Main.POSCTL and not self.apc.gps and self.armed:
            self.statustext(mav.MAV_SEVERITY_CRITICAL,
                            "Switching to Position is currently not available")
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        self.main, self.sub = main, sub
        if main == Px4Main.OFFBOARD:
            self.offboard_failsafe = False
        if (main, sub) != (Px4Main.AUTO, Px4AutoSub.TAKEOFF):
            self.takeoff_goal_m = None
        return mav.MAV_RESULT_ACCEPTED

    def _pilot_event(self, ev: Any, t: float) -> None:
        kind = getattr(ev, "kind", "")
        if kind == "arm":
            self._arm_disarm([1.0, 0.0], t)
            return
        if kind == "disarm":
            self._arm_disarm([0.0, 0.0], t)
            return
        if kind != "mode":
            return
        try:
            mode = FlightMode(str(ev.value).upper())
            main, sub = PX4_MODES[mode]
        except (ValueError, KeyError):
            self.statustext(mav.MAV_SEVERITY_WARNING, f"RC: unknown mode {ev.value!r}")
            return
        self.change_mode(int(main), int(sub), t)

    # --- offboard setpoints -------------------------------------------------------------------

    def _offboard_fresh(self, t: float) -> bool:
        return self.setpoint_t is not None and t - self.setpoint_t <= OFFBOARD_STALE_S

    def _attitude_target(self, m: Any, t: float) -> None:
        q = np.array(m.q, dtype=float)
        tm = int(m.type_mask)
        if tm & mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE or not np.all(np.isfinite(q)):
            return
        n = float(np.linalg.norm(q))
        thrust = float(m.thrust)
        if not 0.9 < n < 1.1 or not math.isfinite(thrust):
            return
        self.setpoints_received += 1
        self.setpoint = (q / n, min(max(thrust, 0.0), 1.0))
        self.setpoint_t = t

    # --- what to fly --------------------------------------------------------------------------

    def _demand(self, t: float) -> Demand:
        main, sub = self.main, self.sub
        if main == Px4Main.OFFBOARD and self.setpoint is not None:
            q, thrust = self.setpoint
            return Demand(DemandKind.ATT_THRUST, q, thrust)
        if main == Px4Main.AUTO:
            if sub == Px4AutoSub.TAKEOFF and self.takeoff_goal_m is not None:
                return Demand(DemandKind.TAKEOFF, h_goal_m=self.takeoff_goal_m)
            if sub in (Px4AutoSub.LAND, Px4AutoSub.RTL):
                return Demand(DemandKind.LAND)
            return Demand(DemandKind.POS_HOLD if self.apc.gps else DemandKind.ALT_HOLD)
        if main == Px4Main.POSCTL and self.apc.gps:
            return Demand(DemandKind.POS_HOLD)
        return Demand(DemandKind.ALT_HOLD)

    def _flight_event(self, name: str, t: float) -> None:
        if name == "crash":
            self.statustext(mav.MAV_SEVERITY_EMERGENCY, "Critical failure detected: lockdown")
            self._disarm("crash")
        elif name == "landed":
            self.statustext(mav.MAV_SEVERITY_INFO, "Landing detected")
        elif name == "takeoff_done" and self.takeoff_goal_m is not None:
            self.takeoff_goal_m = None
            self.change_mode(int(Px4Main.AUTO), int(Px4AutoSub.LOITER), t)

    def _personality_command(self, cmd: int, p: list[float], t: float, m: Any) -> int | None:
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                self.statustext(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied! Please arm first")
                return mav.MAV_RESULT_DENIED
            goal = self.params.get("MIS_TAKEOFF_ALT")
            if math.isfinite(p[6]):
                goal = max(float(p[6]) - self.apc.home_alt_m, 0.5)
            self.takeoff_goal_m = goal
            self.main, self.sub = int(Px4Main.AUTO), int(Px4AutoSub.TAKEOFF)
            return mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_NAV_LAND:
            return self.change_mode(int(Px4Main.AUTO), int(Px4AutoSub.LAND), t)
        if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self.change_mode(int(Px4Main.AUTO), int(Px4AutoSub.RTL), t)
        if cmd == mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and p[0] == 1.0:
            if self.armed:
                return mav.MAV_RESULT_DENIED
            self.ack(cmd, mav.MAV_RESULT_ACCEPTED, m)
            self.reboot()
            return None
        if cmd == mav.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            self.ep.send(self.ep.mav.protocol_version_encode(200, 100, 200, [0] * 8, [0] * 8))
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    # --- periodic: auto-disarm, offboard loss, data-link loss ---------------------------------

    def _periodic(self, t: float) -> None:
        s = self.flight.s
        if self.armed and s.landed:
            limit = self.params.get("COM_DISARM_LAND" if s.took_off else "COM_DISARM_PRFLT")
            if limit > 0 and s.ground_idle_s >= limit:
                self._disarm("auto disarm")
        if self.estimator_ready and not self._announced_ready:
            self._announced_ready = True
            self.statustext(mav.MAV_SEVERITY_INFO, "[ekf2] tilt alignment complete")
        if self.main == Px4Main.OFFBOARD and not self.offboard_failsafe:
            last = self.setpoint_t
            if last is None or t - last > OFFBOARD_STALE_S + self.params.get("COM_OF_LOSS_T"):
                self._offboard_lost(t)
        self._datalink(t)

    def _offboard_lost(self, t: float) -> None:
        self.offboard_failsafe = True
        act = int(self.params.get("COM_OBL_RC_ACT"))
        target = {0: FlightMode.POSCTL, 1: FlightMode.ALT_HOLD, 2: FlightMode.ALT_HOLD,
                  3: FlightMode.RTL, 4: FlightMode.LAND, 5: FlightMode.HOLD}.get(act,
                                                                              FlightMode.ALT_HOLD)
        if target is FlightMode.POSCTL and not self.apc.gps:
            target = FlightMode.ALT_HOLD
        main, sub = PX4_MODES[target]
        self.main, self.sub = int(main), int(sub)
        name = px4_mode_name(px4_custom_mode(main, sub))
        self.statustext(mav.MAV_SEVERITY_CRITICAL,
                        f"Failsafe activated: Offboard signal lost, switching to {name}")

    def _datalink(self, t: float) -> None:
        last = self.ep.gcs_heartbeat_s
        act = int(self.params.get("NAV_DLL_ACT"))
        if last is None:
            return
        lost = t - last > self.params.get("COM_DL_LOSS_T")
        if lost and not self.dl_failsafe and act != 0 and self.armed:
            self.dl_failsafe = True
            target = {1: FlightMode.HOLD, 2: FlightMode.RTL, 3: FlightMode.LAND}.get(act,
                                                                                  FlightMode.HOLD)
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "Failsafe activated: No connection to "
                                                        "ground control station")
            main, sub = PX4_MODES[target]
            self.main, self.sub = int(main), int(sub)
        elif not lost and self.dl_failsafe:
            self.dl_failsafe = False
            self.statustext(mav.MAV_SEVERITY_INFO, "Data link regained")
