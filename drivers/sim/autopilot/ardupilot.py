"""An autopilot emulator that behaves like ArduPilot Copter 4.7 for what the ground station uses.

Behaviour follows shared/MAVLINK.md (verified against SITL) and the ArduPilot source:

- HEARTBEAT: quadrotor, MAV_AUTOPILOT_ARDUPILOTMEGA, Copter custom modes, base_mode 89 (+128 armed).
- no telemetry until requested; SET_MESSAGE_INTERVAL stored in whole milliseconds, DENIED under 4
  ms, for param3 != 0 and for unknown ids (with ArduPilot's STATUSTEXT); REQUEST_DATA_STREAM works
  too.
- arming refused (COMMAND_ACK FAILED + "Arm: ..." STATUSTEXT) until the estimator is ready; motors
  at idle for the spool-up time; auto-disarm after DISARM_DELAY on the ground without a positive
  thrust or climb demand.
- SET_ATTITUDE_TARGET only in GUIDED / GUIDED_NOGPS (mode_guided.cpp, GCS_MAVLink_Copter.cpp): with
  GUID_OPTIONS bit 3 the thrust is normalised thrust, boosted by 1/cos(tilt of the current attitude)
  when ATC_ANGLE_BOOST = 1; otherwise a climb rate ((t - 0.5) * 2 * WPNAV_SPEED_UP/DN; 0.5 holds).
  The option is read per target, so clearing it in flight switches the next target to climb-rate
  semantics (ModeGuided::set_angle re-initialises the altitude controller at the current climb
  rate and throttle, and it brakes with AC_PosControl's overspeed gain: control.py). After
  GUID_TIMEOUT without targets it levels (keeping its yaw) and holds altitude with its own
  controller (the same re-initialisation), still armed and in the same mode; a new target resumes.
- NAV_TAKEOFF in GUIDED, LAND (WPNAV_SPEED_DN, then LAND_SPEED below LAND_ALT_LOW, disarm on
  touchdown), GCS failsafe (FS_GCS_ENABLE, FS_GCS_TIMEOUT; heartbeats from SYSID_MYGCS only),
  scripted pilot mode switches (ALT_HOLD then holds altitude and ignores attitude targets).
- MAVFTP: ``@PARAM/param.pck`` (the parameters in one file, what MAVProxy fetches first).

Simplifications: RTL lands where it is; STABILIZE/ACRO fly like ALT_HOLD with the sticks centred.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.mavlink.codec import mav
from drivers.mavlink.modes import COPTER_MODE_NAMES, COPTER_MODES, copter_mode
from drivers.sim.autopilot import telemetry
from drivers.sim.autopilot.base import EmulatorBase
from drivers.sim.autopilot.control import level_quat, yaw_of_quat
from drivers.sim.autopilot.flight import Demand, DemandKind
from drivers.sim.autopilot.params import ParamTable, ardupilot_params, param_pck
from groundstation.core.types import FlightMode

M = COPTER_MODES
GUIDED_MODES = {M[FlightMode.GUIDED], M[FlightMode.GUIDED_NOGPS]}
NEEDS_POSITION = {M[FlightMode.GUIDED], M[FlightMode.LOITER], M[FlightMode.AUTO],
                  M[FlightMode.RTL], M[FlightMode.POSHOLD], M[FlightMode.BRAKE]}
NOT_ARMABLE = {M[FlightMode.AUTO], M[FlightMode.RTL], M[FlightMode.LAND]}
FORCE_MAGIC = (2989.0, 21196.0)
BASE_MODE = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
             | mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
PREARM_TEXTS = ("AHRS: EKF3 still initialising", "Need Alt Estimate")


@dataclass
class AttTarget:
    q: np.ndarray
    value: float
    """normalised thrust (use_thrust) or climb rate, m/s up"""
    use_thrust: bool
    t_s: float


class ArduPilotEmulator(EmulatorBase):
    AUTOPILOT = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0  # 4.7.0-dev
    CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                    | mav.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
                    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    NAME = "ArduCopter (emulated)"
    SIGNING_AHEAD = 60 * 100_000  # GCS_Signing.cpp: key.timestamp + 60 s
    SIGNING_SETUP_DISARMED_ONLY = True  # "ERROR: Won't setup signing when armed"

    def __init__(self, world: Any, cfg: Any, transport: Any):
        super().__init__(world, cfg, transport)
        self._on_reboot()

    def _on_reboot(self) -> None:
        self.mode = M[FlightMode.STABILIZE]
        self.target: AttTarget | None = None
        self.invalid_targets = 0
        self.targets_received = 0
        self.takeoff_goal_m: float | None = None
        self.gcs_failsafe = False
        self._announced_ready = False

    # --- identity -----------------------------------------------------------------------------

    def _make_params(self, hover: float) -> ParamTable:
        a = self.apc
        return ardupilot_params(
            hover=hover, guid_timeout_s=a.guid_timeout_s, guid_options=a.guid_options,
            angle_boost=a.angle_boost, fs_gcs_enable=a.fs_gcs_enable,
            fs_gcs_timeout_s=a.fs_gcs_timeout_s, disarm_delay_s=a.disarm_delay_s,
            speed_up_cms=a.wpnav_speed_up_cms, speed_dn_cms=a.wpnav_speed_dn_cms,
            land_speed_cms=a.land_speed_cms, land_alt_low_m=a.land_alt_low_m, gps=a.gps,
            sysid=a.system_id)

    def _heartbeat_fields(self) -> tuple[int, int, int]:
        base = BASE_MODE | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        if self.time_boot_s < 1.0:
            status = mav.MAV_STATE_BOOT
        elif self.gcs_failsafe:
            status = mav.MAV_STATE_CRITICAL
        elif self.armed:
            status = mav.MAV_STATE_ACTIVE
        else:
            status = mav.MAV_STATE_STANDBY
        return base, self.mode, status

    @property
    def flight_mode(self) -> FlightMode:
        return copter_mode(self.mode)

    # --- parameters that drive behaviour ------------------------------------------------------

    def hover_param(self) -> float:
        return self.params.get("MOT_THST_HOVER")

    def _store_hover(self, value: float) -> None:
        self.params.put("MOT_THST_HOVER", value)

    def learns_hover(self) -> bool:
        return self.params.get("MOT_HOVER_LEARN") > 0

    def boost_enabled(self) -> bool:
        return self.params.get("ATC_ANGLE_BOOST") != 0

    def speed_up_mps(self) -> float:
        return self.params.get("WPNAV_SPEED_UP") * 0.01

    def speed_dn_mps(self) -> float:
        return abs(self.params.get("WPNAV_SPEED_DN")) * 0.01

    def land_speed_mps(self) -> float:
        return max(self.params.get("LAND_SPEED"), 30.0) * 0.01

    def land_alt_low_m(self) -> float:
        return self.params.get("LAND_ALT_LOW") * 0.01

    def guid_timeout_s(self) -> float:
        return max(self.params.get("GUID_TIMEOUT"), 0.1)

    def _ftp_file(self, path: str) -> bytes | None:
        # AP_Filesystem_Param: "@PARAM/param.pck" (query options such as ?withdefaults=1 are
        # accepted; this table has no defaults to add, so the file carries none)
        if path.split("?", 1)[0] == "@PARAM/param.pck":
            return param_pck(self.params)
        return None

    def _param_denied(self, name: str) -> None:
        self.statustext(mav.MAV_SEVERITY_WARNING, f"Param write denied ({name})")

    def _param_set_reply_index(self, name: str) -> int | None:
        return 65535  # ArduPilot answers a set with index -1

    # --- message intervals --------------------------------------------------------------------

    def _set_message_interval(self, p: list[float], t: float) -> int:
        if p[2] != 0.0 or not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return mav.MAV_RESULT_DENIED
        mid, interval_us = int(p[0]), int(p[1])
        if mid != mav.MAVLINK_MSG_ID_HEARTBEAT and mid not in telemetry.BUILDERS:
            self.statustext(mav.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({mid})")
            return mav.MAV_RESULT_DENIED
        if interval_us in (0, -1):
            interval_ms = 0  # 0 = default (none of these is sent by default), -1 = stop
        elif interval_us < 0:
            return mav.MAV_RESULT_DENIED
        elif interval_us < 1000:
            interval_ms = 1
        else:
            interval_ms = min(interval_us // 1000, 60000)
        if interval_ms != 0 and interval_ms < 4:
            self.statustext(mav.MAV_SEVERITY_INFO, f"Requested rate for message ID {mid} too fast. "
                                                   "Increase SCHED_LOOP_RATE")
            return mav.MAV_RESULT_DENIED
        if mid != mav.MAVLINK_MSG_ID_HEARTBEAT:
            self.ep.set_interval(mid, interval_ms * 1e-3, t)
        return mav.MAV_RESULT_ACCEPTED

    # --- arming and modes ---------------------------------------------------------------------

    def _arm_disarm(self, p: list[float], t: float) -> int:
        if p[0] == 1.0:
            if self.armed:
                return mav.MAV_RESULT_ACCEPTED
            forced = p[1] in FORCE_MAGIC
            if not forced and not self._arm_checks():
                return mav.MAV_RESULT_FAILED
            self.flight.arm(t)
            self.target = None
            return mav.MAV_RESULT_ACCEPTED
        if p[0] == 0.0:
            if not self.armed:
                return mav.MAV_RESULT_ACCEPTED
            if p[1] != 21196.0 and not self.flight.s.landed:
                self.statustext(mav.MAV_SEVERITY_CRITICAL, "Disarm: vehicle is flying")
                return mav.MAV_RESULT_FAILED
            self._disarm("MAVLink")
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _arm_checks(self) -> bool:
        if self.params.get("ARMING_CHECK") == 0:
            return True
        fails = []
        if not self.estimator_ready:
            fails += list(PREARM_TEXTS)
        if self.mode in NOT_ARMABLE:
            fails.append("Mode not armable")
        if self.mode in NEEDS_POSITION and not self.apc.gps:
            fails.append("Need Position Estimate")
        for text in fails:
            self.statustext(mav.MAV_SEVERITY_CRITICAL, f"Arm: {text}")
        return not fails

    def _disarm(self, why: str) -> None:
        if self.armed:
            self.flight.disarm()
            self.target = None
            self.takeoff_goal_m = None
            self.statustext(mav.MAV_SEVERITY_INFO, f"Disarming motors ({why})")

    def _set_mode(self, base_mode: float, custom: float, t: float, sub: float | None) -> int:
        if not (math.isfinite(base_mode) and math.isfinite(custom)):
            return mav.MAV_RESULT_DENIED
        if int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED == 0:
            return mav.MAV_RESULT_DENIED
        return mav.MAV_RESULT_ACCEPTED if self.change_mode(int(custom), t) else \
            mav.MAV_RESULT_FAILED

    def change_mode(self, mode: int, t: float) -> bool:
        if mode == self.mode:
            return True
        name = COPTER_MODE_NAMES.get(mode)
        if name is None:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"No such mode {mode}")
            return False
        if self.armed and mode in NEEDS_POSITION and not self.apc.gps:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Mode change to {name} failed: requires "
                                                      "position")
            return False
        self.mode = mode
        self.target = None
        self.takeoff_goal_m = None
        return True

    def _pilot_event(self, ev: Any, t: float) -> None:
        kind = getattr(ev, "kind", "")
        if kind == "arm":  # RC arming: the same checks as a MAVLink arm
            self._arm_disarm([1.0, 0.0], t)
            return
        if kind == "disarm":
            self._arm_disarm([0.0, 0.0], t)
            return
        if kind != "mode":
            return
        try:
            mode = M[FlightMode(str(ev.value).upper())]
        except (ValueError, KeyError):
            self.statustext(mav.MAV_SEVERITY_WARNING, f"RC: unknown mode {ev.value!r}")
            return
        self.change_mode(mode, t)

    # --- targets ------------------------------------------------------------------------------

    def _attitude_target(self, m: Any, t: float) -> None:
        if self.mode not in GUIDED_MODES:
            return
        self.targets_received += 1
        tm = int(m.type_mask)
        if tm & mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            self._invalid_target(t)
            return
        q = np.array(m.q, dtype=float)
        if tm & mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            q = level_quat(self.yaw_rad())  # body rates only: not modelled, hold the attitude
        elif not np.all(np.isfinite(q)) or abs(float(np.linalg.norm(q)) - 1.0) > 1e-3:
            self._invalid_target(t)
            return
        rates_ignored = tm & 0b111
        if rates_ignored not in (0, 0b111):
            self._invalid_target(t)
            return
        if not math.isfinite(m.thrust):
            self._invalid_target(t)
            return
        use_thrust = bool(int(self.params.get("GUID_OPTIONS")) & 8)
        if use_thrust:
            value = min(max(float(m.thrust), -1.0), 1.0)
        else:
            thr = min(max(float(m.thrust), 0.0), 1.0)
            if thr > 0.5:
                value = (thr - 0.5) * 2.0 * self.speed_up_mps()
            else:
                value = -(0.5 - thr) * 2.0 * self.speed_dn_mps()
        self.target = AttTarget(q, value, use_thrust, t)
        self.takeoff_goal_m = None

    def _invalid_target(self, t: float) -> None:
        self.invalid_targets += 1
        # mode_guided.init(true): stop (level, hold altitude)
        self.target = AttTarget(level_quat(self.yaw_rad()), 0.0, False, t)

    # --- what to fly --------------------------------------------------------------------------

    def _demand(self, t: float) -> Demand:
        mode = self.mode
        if mode in GUIDED_MODES:
            if self.takeoff_goal_m is not None:
                return Demand(DemandKind.TAKEOFF, h_goal_m=self.takeoff_goal_m)
            tg = self.target
            if tg is None:
                if mode == M[FlightMode.GUIDED] and self.apc.gps:
                    return Demand(DemandKind.POS_HOLD)
                return Demand(DemandKind.ATT_CLIMB, None, 0.0)
            if t - tg.t_s > self.guid_timeout_s():
                # level keeping the target's yaw; thrust mode hands over to the altitude controller
                tg.q = level_quat(yaw_of_quat(tg.q))
                tg.value, tg.use_thrust = 0.0, False
                return Demand(DemandKind.ATT_CLIMB, tg.q, 0.0)
            if tg.use_thrust:
                return Demand(DemandKind.ATT_THRUST, tg.q, tg.value)
            return Demand(DemandKind.ATT_CLIMB, tg.q, tg.value)
        if mode in (M[FlightMode.LAND], M[FlightMode.RTL]):
            return Demand(DemandKind.LAND)
        if mode in (M[FlightMode.LOITER], M[FlightMode.POSHOLD], M[FlightMode.BRAKE],
                    M[FlightMode.AUTO]) and self.apc.gps:
            return Demand(DemandKind.POS_HOLD)
        return Demand(DemandKind.ALT_HOLD)

    def _flight_event(self, name: str, t: float) -> None:
        if name == "crash":
            self.statustext(mav.MAV_SEVERITY_EMERGENCY, "Crash: Disarming")
            self._disarm("crash")
        elif name == "landed" and self.mode in (M[FlightMode.LAND], M[FlightMode.RTL]):
            self._disarm("landed")
        elif name == "takeoff_done" and self.takeoff_goal_m is not None:
            self.takeoff_goal_m = None

    def _personality_command(self, cmd: int, p: list[float], t: float, m: Any) -> int | None:
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            if self.mode != M[FlightMode.GUIDED] or not self.armed or not self.flight.s.landed \
                    or not math.isfinite(p[6]) or p[6] <= 0.0:
                return mav.MAV_RESULT_FAILED
            self.takeoff_goal_m = float(p[6])
            self.target = None
            return mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_NAV_LAND:
            return mav.MAV_RESULT_ACCEPTED if self.change_mode(M[FlightMode.LAND], t) else \
                mav.MAV_RESULT_FAILED
        if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return mav.MAV_RESULT_ACCEPTED if self.change_mode(M[FlightMode.RTL], t) else \
                mav.MAV_RESULT_FAILED
        if cmd == mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and p[0] == 1.0:
            if self.armed:
                return mav.MAV_RESULT_FAILED
            self.ack(cmd, mav.MAV_RESULT_ACCEPTED, m)
            self.reboot()
            return None
        return mav.MAV_RESULT_UNSUPPORTED

    # --- periodic: auto-disarm, failsafe, pre-arm texts ---------------------------------------

    def _periodic(self, t: float) -> None:
        s = self.flight.s
        delay = self.params.get("DISARM_DELAY")
        if self.armed and s.landed and delay > 0 and s.ground_idle_s >= delay:
            self._disarm("DISARM_DELAY")
        if self.estimator_ready and not self._announced_ready:
            self._announced_ready = True
            self.statustext(mav.MAV_SEVERITY_INFO, "EKF3 IMU0 initialised")
            self.statustext(mav.MAV_SEVERITY_INFO, "AHRS: EKF3 active")
        if not self.estimator_ready and not self.armed and self.ep.gcs_heartbeat_s is not None \
                and t >= self._prearm_next_s:
            self._prearm_next_s = t + 30.0
            self.statustext(mav.MAV_SEVERITY_CRITICAL, f"PreArm: {PREARM_TEXTS[0]}")
        self._gcs_failsafe(t)

    def _gcs_failsafe(self, t: float) -> None:
        last = self.ep.gcs_heartbeat_s
        if last is None:
            return
        lost = t - last > self.params.get("FS_GCS_TIMEOUT")
        if lost and not self.gcs_failsafe and self.armed and self.params.get("FS_GCS_ENABLE") != 0:
            self.gcs_failsafe = True
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "GCS Failsafe")
            if self.flight.s.landed:
                self._disarm("GCS failsafe")
            elif self.params.get("FS_GCS_ENABLE") == 5 or not self.apc.gps:
                self.change_mode(M[FlightMode.LAND], t)
            else:
                self.change_mode(M[FlightMode.RTL], t)
        elif not lost and self.gcs_failsafe:
            self.gcs_failsafe = False
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "GCS Failsafe Cleared")

    def _gcs_heartbeat(self, m: Any, t: float) -> None:
        # ArduPilot's failsafe timer only counts the configured ground station (SYSID_MYGCS)
        if m.get_srcSystem() == int(self.params.get("SYSID_MYGCS")):
            self.ep.gcs_heartbeat_s = t
