"""Configuration of the vehicle link: connection, MAVLink rates, timeouts, retries, parameter
checks.

The facts behind the defaults are in ``shared/MAVLINK.md`` (verified against ArduPilot SITL): every
telemetry stream must be requested; the interval is stored in whole milliseconds (15 Hz reads
back as 66 ms = 15.15 Hz); the autopilot sends HEARTBEAT at 1 Hz; GUID_TIMEOUT defaults to 3 s.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from groundstation.config.spec import param


class AutopilotFlavour(enum.Enum):
    """Which driver talks to the vehicle."""

    ARDUPILOT = "ardupilot"
    """ArduPilot Copter over pymavlink (GUIDED_NOGPS + SET_ATTITUDE_TARGET)"""
    PX4 = "px4"
    """PX4 over MAVSDK (offboard attitude)"""


@dataclass(frozen=True)
class LinkConfig:
    # --- connection ---------------------------------------------------------------------------
    autopilot: AutopilotFlavour = param(
        AutopilotFlavour.ARDUPILOT, choices=tuple(AutopilotFlavour),
        doc="driver: ardupilot (pymavlink) or px4 (mavsdk)")
    url: str = param(
        "udpin:0.0.0.0:14550",
        doc="connection string as pymavlink/MAVProxy accept it: udpin:HOST:PORT, "
            "udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyUSB0,57600")
    baud: int = param(57600, lo=1200, hi=4000000, doc="serial baud rate when the URL gives none")
    system_id: int = param(
        255, lo=1, hi=255,
        doc="our MAVLink system id (ArduPilot's GCS failsafe counts only heartbeats from "
            "MAV_GCS_SYSID, 255 by default)")
    component_id: int = param(190, lo=1, hi=255,
                              doc="our component id (190 = MAV_COMP_ID_MISSIONPLANNER)")
    target_system: int = param(
        0, lo=0, hi=255,
        doc="autopilot system id; 0 = lock on the first autopilot HEARTBEAT heard (any other "
            "autopilot heard afterwards is a pre-flight FAIL, never a switch)")
    target_component: int = param(
        0, lo=0, hi=255,
        doc="autopilot component id; 0 = the component of the first autopilot HEARTBEAT heard")
    signing_key_file: str = param(
        "",
        doc="MAVLink 2 signing: file holding the 32-byte secret key (make one with "
            "`groundstation keygen PATH`); empty = no signing. With a key every message we send "
            "is signed and unsigned or wrongly signed messages are refused")
    signing_setup: bool = param(
        False,
        doc="send SETUP_SIGNING with the key to the vehicle after connecting (unsigned, so only "
            "over a link you trust: USB or a wired bench), then require signed traffic")
    connect_timeout_s: float = param(10.0, lo=0.5, hi=300.0, unit="s",
                                     doc="wait for the autopilot's first HEARTBEAT")
    forward: tuple[str, ...] = param(
        (),
        doc="second ground stations on the same link (`--forward URL`, repeatable): "
            "udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT. Every vehicle "
            "message goes to each unchanged; theirs go to the vehicle, but set-points "
            "(SET_ATTITUDE_TARGET, SET_POSITION_TARGET_*) are refused while we command and "
            "stream-rate requests always (ArduPilot only; drivers/mavlink/forward.py)")
    forward_guard_s: float = param(
        1.0, lo=0.0, hi=60.0, unit="s",
        doc="a forward's set-points are refused until this long after our last attitude target")

    # --- telemetry rates (SET_MESSAGE_INTERVAL) -------------------------------------------------
    imu_rate_hz: float = param(15.0, lo=1.0, hi=250.0, unit="Hz",
                               doc="IMU path rate (paper: 15 Hz)")
    attitude_rate_hz: float = param(15.0, lo=1.0, hi=250.0, unit="Hz", doc="ATTITUDE rate")
    local_position_rate_hz: float = param(10.0, lo=0.0, hi=100.0, unit="Hz",
                                          doc="LOCAL_POSITION_NED rate (velocity source); 0 = off")
    global_position_rate_hz: float = param(5.0, lo=0.0, hi=100.0, unit="Hz",
                                           doc="GLOBAL_POSITION_INT rate; 0 = off")
    sys_status_rate_hz: float = param(2.0, lo=0.0, hi=50.0, unit="Hz", doc="SYS_STATUS rate")
    battery_rate_hz: float = param(1.0, lo=0.0, hi=50.0, unit="Hz", doc="BATTERY_STATUS rate")
    landed_state_rate_hz: float = param(
        5.0, lo=0.0, hi=50.0, unit="Hz",
        doc="EXTENDED_SYS_STATE rate (the autopilot's land detector, a contact cue); 0 = off")
    imu_fallback_s: float = param(
        2.0, lo=0.2, hi=30.0, unit="s",
        doc="HIGHRES_IMU not seen this long after the request: fall back to SCALED_IMU, then "
            "RAW_IMU")
    rate_tolerance: float = param(
        0.1, lo=0.0, hi=1.0,
        doc="achieved rate below (1 - tolerance) x requested is reported low")
    rate_window_s: float = param(3.0, lo=0.5, hi=60.0, unit="s",
                                 doc="window of the achieved-rate meter")

    # --- liveness, heartbeat, clock sync --------------------------------------------------------
    heartbeat_period_s: float = param(1.0, lo=0.1, hi=5.0, unit="s", doc="our HEARTBEAT period")
    link_timeout_s: float = param(1.5, lo=0.2, hi=30.0, unit="s",
                                  doc="no message from the autopilot this long: link lost")
    timesync_period_s: float = param(1.0, lo=0.05, hi=60.0, unit="s",
                                     doc="TIMESYNC request period")
    timesync_drift_period_s: float = param(
        0.2, lo=0.05, hi=60.0, unit="s",
        doc="TIMESYNC request period while the vehicle's clock drifts against ours (a simulator "
            "behind real time): its offset is extrapolated between replies, so more of them")
    timesync_window: int = param(16, lo=1, hi=1000,
                                 doc="TIMESYNC samples kept; the lowest-RTT ones give the offset")
    reboot_backjump_s: float = param(
        1.0, lo=0.05, hi=60.0, unit="s",
        doc="vehicle time going back more than this = a reboot (less = an out-of-order sample, "
            "dropped)")
    duplicate_window_s: float = param(
        0.5, lo=0.01, hi=2.0, unit="s",
        doc="a frame with the (sysid, compid, seq, msgid, checksum) of one seen this recently is a "
            "duplicate: dropped and counted (\"duplicates\")")

    # --- commands, parameters, retries ----------------------------------------------------------
    command_timeout_s: float = param(1.0, lo=0.05, hi=30.0, unit="s",
                                     doc="wait for COMMAND_ACK before resending")
    command_retries: int = param(3, lo=0, hi=20, doc="resends of an unacknowledged COMMAND_LONG")
    param_timeout_s: float = param(1.0, lo=0.05, hi=30.0, unit="s", doc="wait for PARAM_VALUE")
    param_retries: int = param(3, lo=0, hi=20, doc="resends of PARAM_REQUEST_READ / PARAM_SET")
    mode_confirm_timeout_s: float = param(3.0, lo=0.1, hi=30.0, unit="s",
                                          doc="wait for the HEARTBEAT to show a commanded mode")
    arm_retry_period_s: float = param(2.5, lo=0.5, hi=30.0, unit="s",
                                      doc="application: retry a refused arm this often")
    arm_retries: int = param(10, lo=0, hi=100, doc="application: retries of a refused arm")
    statustext_grace_s: float = param(0.3, lo=0.0, hi=5.0, unit="s",
                                      doc="STATUSTEXT reasons collected this long after a refusal")
    lockstep_poll_s: float = param(
        0.005, lo=0.0005, hi=0.1, unit="s",
        doc="lockstep: simulated time advanced per wait step of a command")

    # --- attitude control set-up (pre-flight) ---------------------------------------------------
    thrust_as_thrust: bool = param(True,
                                   doc="ArduPilot: set GUID_OPTIONS bit 3 (keeping other bits)")
    disable_angle_boost: bool = param(
        True,
        doc="ArduPilot: set ATC_ANGLE_BOOST = 0 so the thrust we send is the collective thrust; "
            "when it stays 1 the driver divides ArduPilot's 1/cos(tilt) boost out itself")
    guid_timeout_lo_s: float = param(
        0.3, lo=0.1, hi=5.0, unit="s",
        doc="pre-flight: GUID_TIMEOUT / COM_OF_LOSS_T accepted range, low")
    guid_timeout_hi_s: float = param(
        3.0, lo=0.1, hi=30.0, unit="s",
        doc="pre-flight: GUID_TIMEOUT / COM_OF_LOSS_T accepted range, high")
    px4_target_stale_s: float = param(
        0.5, lo=0.1, hi=10.0, unit="s",
        doc="PX4: no attitude target this long = stop offboard (MAVSDK would repeat the last "
            "setpoint forever)")
    attitude_fresh_s: float = param(
        0.25, lo=0.01, hi=5.0, unit="s",
        doc="boost compensation uses the measured tilt when this fresh, else the commanded one")

    def rates_hz(self) -> dict[str, float]:
        """The telemetry rates to request, by MAVLink message name (zero rates left out)."""
        rates = {
            "ATTITUDE": self.attitude_rate_hz,
            "HIGHRES_IMU": self.imu_rate_hz,
            "LOCAL_POSITION_NED": self.local_position_rate_hz,
            "GLOBAL_POSITION_INT": self.global_position_rate_hz,
            "SYS_STATUS": self.sys_status_rate_hz,
            "BATTERY_STATUS": self.battery_rate_hz,
            "EXTENDED_SYS_STATE": self.landed_state_rate_hz,
        }
        return {k: v for k, v in rates.items() if v > 0.0}

    def __post_init__(self) -> None:
        if self.guid_timeout_lo_s >= self.guid_timeout_hi_s:
            raise ValueError(f"guid_timeout_lo_s ({self.guid_timeout_lo_s}) must be below "
                             f"guid_timeout_hi_s ({self.guid_timeout_hi_s})")
