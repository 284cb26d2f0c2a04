"""The small interfaces the application needs from the outside world (STYLE.md "Layers").

Drivers implement these Protocols (``drivers/``); the flight loop (``groundstation/flight``) uses only
them, so it cannot tell the simulator from a real vehicle. Every sample is stamped on the ground's
monotonic clock, given by a :class:`Clock` (the real one, or the simulator's tick clock in lockstep).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from groundstation.core.control import ControlLimits
from groundstation.core.types import (
    AttitudeCommand,
    AttitudeSample,
    BatterySample,
    FlightMode,
    ImuSample,
    LandedStateSample,
    PositionSample,
    StatusText,
    VehicleStatus,
    VelocitySample,
)


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One whole MAVLink message as sent or received (for the .tlog flight log)."""

    outgoing: bool
    t_s: float
    """ground time it was written or read"""
    raw: bytes


@dataclass(frozen=True, slots=True)
class SendTiming:
    """How long sending one attitude target took in the driver (perf-counter durations)."""

    encode_s: float
    """packing the message"""
    write_s: float
    """handing the bytes to the transport"""
    gate_violations: tuple[str, ...] = ()
    """the output gate's checks that failed (``core.gate``): the safe hold was sent instead"""


@runtime_checkable
class Clock(Protocol):
    """Ground time in seconds (monotonic). The only source of "now" in the application."""

    def now(self) -> float: ...

    def sleep(self, dt_s: float) -> None: ...


# --- errors -----------------------------------------------------------------------------------------


class LinkError(Exception):
    """Base of the vehicle-link errors."""


class LinkLost(LinkError):
    """No heartbeat from the autopilot within the timeout, or the transport failed."""


class CommandRejected(LinkError):
    """The autopilot refused a command; ``reasons`` holds its STATUSTEXT explanations."""

    def __init__(self, message: str, reasons: Sequence[str] = (), result: int | None = None):
        super().__init__(message)
        self.reasons = tuple(reasons)
        self.result = result


class VideoLost(Exception):
    """The video source cannot deliver frames (after its reconnection attempts)."""


# --- vehicle link ----------------------------------------------------------------------------------


class AutopilotKind(enum.Enum):
    ARDUPILOT = "ardupilot"
    PX4 = "px4"
    OTHER = "other"


@dataclass(frozen=True)
class VehicleIdentity:
    system_id: int
    component_id: int
    autopilot: AutopilotKind
    vehicle_type: int
    """MAV_TYPE (2 = quadrotor)"""
    firmware: str = ""


class LinkEventKind(enum.Enum):
    """Things that happen to the link or the vehicle, reported in :meth:`VehicleLink.poll`."""

    LINK_LOST = "link_lost"
    """no message from the autopilot within the link timeout"""
    LINK_RESTORED = "link_restored"
    VEHICLE_REBOOT = "vehicle_reboot"
    """vehicle time went backwards: the clock sync restarts, message rates are requested again"""
    MODE_CHANGED = "mode_changed"
    """``commanded`` False = a change we did not ask for (the pilot's switch, a failsafe)"""
    ARMED = "armed"
    DISARMED = "disarmed"
    """``commanded`` False = the vehicle disarmed itself (DISARM_DELAY, landing, failsafe)"""
    RATE_LOW = "rate_low"
    """a requested stream arrives below (1 - tolerance) x its requested rate (``detail``: which)"""
    IMU_FALLBACK = "imu_fallback"
    """HIGHRES_IMU never came: SCALED_IMU or RAW_IMU requested instead (``detail``)"""
    SECOND_AUTOPILOT = "second_autopilot"
    """once locked on the vehicle, another system/component sent an autopilot HEARTBEAT
    (``detail``: its ids and address); reported once per intruder, counted every time"""
    SPOOFED_HEARTBEAT = "spoofed_heartbeat"
    """a HEARTBEAT with the vehicle's own ids from another source address: refused (``detail``)"""


class SigningState(enum.Enum):
    """MAVLink 2 message signing on the link, as the ground station sees it."""

    OFF = "off"
    """no key: nothing signed, nothing verified"""
    WAITING = "waiting"
    """we sign and refuse unsigned messages, but no correctly signed message came back yet"""
    ON = "on"
    """we sign, and the vehicle's messages arrive correctly signed"""


@dataclass(frozen=True)
class LinkEvent:
    t_recv_s: float
    kind: LinkEventKind
    detail: str = ""
    mode: FlightMode | None = None
    """the mode now (MODE_CHANGED)"""
    previous_mode: FlightMode | None = None
    commanded: bool = False
    """True when this follows our own command (set_mode, arm, disarm)"""


LinkSample = (
    AttitudeSample | ImuSample | VelocitySample | PositionSample | BatterySample | VehicleStatus
    | StatusText | LinkEvent | LandedStateSample
)


@dataclass(frozen=True)
class AttitudeControlSetup:
    """What pre-flight must know about the attitude-target path (from the vehicle's parameters).

    ArduPilot: GUID_OPTIONS bit 3 set (thrust is normalised thrust, not a climb rate); the angle
    boost (ATC_ANGLE_BOOST: ArduPilot divides the thrust by cos(tilt) of its current attitude)
    disabled, or compensated by the driver; GUID_TIMEOUT; FS_GCS_ENABLE. PX4: offboard attitude
    thrust is always normalised thrust; MPC_THR_HOVER; COM_OF_LOSS_T; COM_OBL_RC_ACT.
    """

    thrust_is_thrust: bool
    """targets' thrust is collective thrust (else ArduPilot reads it as a climb rate: do not fly)"""
    hover_throttle_param: float
    """MOT_THST_HOVER / MPC_THR_HOVER: the vehicle's hover throttle estimate (a starting value)"""
    target_timeout_s: float
    """GUID_TIMEOUT / COM_OF_LOSS_T: targets missing this long = the vehicle's own fallback"""
    target_timeout_ok: bool
    """within the configured range (LinkConfig.guid_timeout_lo_s .. hi_s)"""
    angle_boost: bool = False
    """the autopilot boosts thrust by 1/cos(tilt) (ATC_ANGLE_BOOST = 1)"""
    angle_boost_compensated: bool = False
    """the driver multiplies the thrust it sends by cos(tilt) to undo the boost"""
    gcs_failsafe: int = 0
    """FS_GCS_ENABLE (ArduPilot) / NAV_DLL_ACT (PX4); 0 = off"""
    options_raw: int = 0
    """GUID_OPTIONS as read back (ArduPilot)"""
    parameters: Mapping[str, float] = field(default_factory=dict)
    """every parameter read or written during the set-up, as confirmed by the vehicle"""
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class CommandResult:
    accepted: bool
    result: int | None = None
    """MAV_RESULT when known"""
    reasons: tuple[str, ...] = ()
    """the autopilot's explanations (pre-arm STATUSTEXT), newest last"""


@dataclass(frozen=True)
class LinkHealth:
    """Link statistics, ground time."""

    t_s: float
    connected: bool
    heartbeat_age_s: float
    """since the vehicle's last HEARTBEAT (its mode and armed state)"""
    message_age_s: float = math.inf
    """since the last valid message from the vehicle, any type (decoded, plausible, from the locked
    system and component, signed when signing is on): the link's liveness (``failsafe.link_lost_s``)"""
    rates_hz: Mapping[str, float] = field(default_factory=dict)
    """achieved rate per message name over the last few seconds"""
    rtt_s: float | None = None
    """round-trip time from TIMESYNC (or the driver's equivalent)"""
    clock_offset_s: float | None = None
    """t_ground = t_vehicle + offset"""
    messages_received: int = 0
    invalid_messages: int = 0
    """samples dropped for NaN/inf, values beyond the physical bounds (``core.plausibility``), bad
    shapes, wrong source or time going backwards"""
    bad_bytes: int = 0
    """bytes or frames the parser rejected"""
    reboots_detected: int = 0
    targets_sent: int = 0
    counters: Mapping[str, int] = field(default_factory=dict)
    """breakdown of the counts (e.g. "foreign_system", "nonfinite", "out_of_order", "bad_frames",
    "unknown_messages", "statustext")"""
    requested_hz: Mapping[str, float] = field(default_factory=dict)
    """rates asked for (after the vehicle's rounding: ArduPilot stores whole milliseconds)"""
    signing: SigningState = SigningState.OFF
    other_autopilots: tuple[str, ...] = ()
    """every other autopilot heard since we locked on the vehicle ("sysid 7 compid 1 from
    127.0.0.1:5760"); sticky for the session: not empty = pre-flight FAIL"""
    spoofed: int = 0
    """messages carrying the vehicle's ids from another source address (refused)"""
    packets_seen: int = 0
    """frames from the vehicle counted by their sequence numbers (MAVLink ``seq``)"""
    packets_lost: int | None = None
    """frames missing in the vehicle's sequence numbers since connecting (lost on the way or
    corrupted); None: the driver cannot tell (no sequence numbers, e.g. through MAVSDK)"""


class VehicleCommands(Protocol):
    """``link.commands``: the blocking commands (run on the flight's command worker, never on the loop)."""

    def arm(self, timeout_s: float = 5.0) -> CommandResult: ...

    def disarm(self, force: bool = False, timeout_s: float = 5.0) -> CommandResult: ...

    def set_mode(self, mode: FlightMode, timeout_s: float = 5.0) -> CommandResult:
        """Change mode, confirmed from the heartbeat."""
        ...

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> CommandResult:
        """The vehicle's own take-off (ArduPilot: NAV_TAKEOFF in GUIDED)."""
        ...


class VehicleParams(Protocol):
    """``link.params``: the parameter protocol and the pre-flight set-up that rests on it."""

    def get(self, name: str, timeout_s: float = 3.0) -> float: ...

    def set(self, name: str, value: float, timeout_s: float = 3.0) -> float:
        """Set and return the value the vehicle confirmed."""
        ...

    def prepare_attitude_control(self, timeout_s: float = 10.0) -> AttitudeControlSetup:
        """Pre-flight: read and set the parameters the attitude-target path depends on (ArduPilot:
        GUID_OPTIONS bit 3, ATC_ANGLE_BOOST, MOT_THST_HOVER, GUID_TIMEOUT, FS_GCS_ENABLE) and load
        the hover throttle parameter as the starting newton-to-throttle map."""
        ...


class VehicleLink(Protocol):
    """One autopilot over MAVLink (ArduPilot via pymavlink, PX4 via MAVSDK), composed like
    MAVSDK's plugins: the link itself (connection, samples, targets, health), ``link.commands`` and
    ``link.params``.

    Nothing raises out of the reader: bad input is dropped and counted in :meth:`health`. Commands
    return :class:`CommandResult` or raise :class:`LinkLost` when the link is gone.
    """

    @property
    def commands(self) -> VehicleCommands: ...

    @property
    def params(self) -> VehicleParams: ...

    def connect(self, timeout_s: float = 10.0) -> VehicleIdentity:
        """Open the transport, wait for the autopilot's heartbeat, start heartbeats and clock sync."""
        ...

    def close(self) -> None: ...

    @property
    def identity(self) -> VehicleIdentity | None:
        """The autopilot found by :meth:`connect` (None before)."""
        ...

    def poll(self) -> list[LinkSample]:
        """Every sample received since the last call, oldest first (non-blocking)."""
        ...

    def take_messages(self) -> list[RawMessage]:
        """Every whole MAVLink message sent or received since the last call, oldest first, for the
        flight log (the loop drains it each iteration). Bounded: when nobody takes them the oldest
        are dropped and counted in ``health().counters["raw_dropped"]``. Drivers without raw access
        (MAVSDK) return what they have (possibly nothing)."""
        ...

    def request_rates(self, rates_hz: Mapping[str, float]) -> dict[str, bool]:
        """Ask for message rates by MAVLink message name; returns which requests were accepted."""
        ...

    def set_hover_throttle(self, hover_throttle: float, hover_thrust_n: float) -> None:
        """Newton-to-throttle map for targets: throttle = hover_throttle * thrust_n / hover_thrust_n."""
        ...

    def set_output_limits(self, limits: ControlLimits) -> None:
        """The tilt and thrust limits of the output gate (the control law's own limits); until set,
        the widest the configuration allows (60 deg, 0 .. 4 x hover thrust)."""
        ...

    def send_attitude_target(self, cmd: AttitudeCommand) -> SendTiming:
        """Attitude + thrust target (ArduPilot SET_ATTITUDE_TARGET with GUID_OPTIONS bit 3; PX4
        offboard attitude). Never blocks on the network. Every target goes through the output gate
        (``core.gate``) as the last step before encoding: a violation sends the safe hold instead,
        is counted in ``health().counters["gate_violations"]`` and named in the result's
        ``gate_violations``. Returns how long encoding and writing took."""
        ...

    def to_ground_time(self, t_vehicle_s: float) -> float:
        """Vehicle boot time (s) to ground monotonic time, with the current clock offset."""
        ...

    @property
    def status(self) -> VehicleStatus | None:
        """Latest heartbeat-derived status."""
        ...

    def health(self) -> LinkHealth: ...


# --- video ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class VideoFrame:
    seq: int
    """increasing frame number of this source (gaps = frames dropped)"""
    t_recv_s: float
    """arrival on the ground monotonic clock"""
    image: NDArray[np.uint8]
    """(H, W) grey or (H, W, 3) BGR"""
    decode_s: float = 0.0
    """how long decoding the image took after its bytes arrived (perf-counter duration; 0 when the
    source cannot tell, e.g. an in-process renderer)"""


@dataclass(frozen=True)
class VideoHealth:
    t_s: float
    fps: float
    frames: int
    dropped: int
    """frames known lost (sequence gaps, decode failures)"""
    stalls: int
    """intervals without frames longer than the stall threshold"""
    reconnects: int
    last_frame_age_s: float
    connected: bool


class VideoSource(Protocol):
    """A camera stream with a latest-frame policy (no queue build-up)."""

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def latest(self, after_seq: int = -1) -> VideoFrame | None:
        """The newest frame with ``seq > after_seq``, or None."""
        ...

    def wait(self, after_seq: int, timeout_s: float) -> VideoFrame | None:
        """Block up to ``timeout_s`` for a frame newer than ``after_seq``."""
        ...

    def health(self) -> VideoHealth: ...


# --- simulation truth -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class TruthSample:
    """Simulation only: the simulator's truth now (for the ideal-rangefinder baseline, the KNOWN
    slope mode, the flight log and the dashboard). A real flight has none."""

    p_ned: NDArray[np.float64]
    """(3,) position of the centre of mass, m"""
    v_ned: NDArray[np.float64]
    """(3,) velocity, m/s"""
    q_ned_frd: NDArray[np.float64]
    """(4,) attitude, wxyz"""
    clearance_m: float
    """orthogonal distance to the terrain plane below"""
    normal_ned: NDArray[np.float64]
    """(3,) unit normal of that plane, into the terrain"""
    w_ned: NDArray[np.float64] | None = None
    """(3,) true translational flow v/d, 1/s"""
    collided: bool = False


@dataclass(frozen=True, slots=True, eq=False)
class TerrainFacet:
    """One bounded plane of the true terrain, ``X = origin + u axis_u + v axis_v`` (dashboard)."""

    normal_ned: NDArray[np.float64]
    origin_ned: NDArray[np.float64]
    axis_u_ned: NDArray[np.float64]
    """unit, in-plane, along the profile"""
    axis_v_ned: NDArray[np.float64]
    """unit, in-plane, across the profile"""
    u_min_m: float
    u_max_m: float

    @property
    def vertical(self) -> bool:
        return abs(float(self.normal_ned[2])) < 1e-9


class TruthSource(Protocol):
    """What a flight on a simulated vehicle knows of the truth (the simulator, the SITL bridge)."""

    def current(self) -> TruthSample | None:
        """The truth now (None until the simulator has reported one)."""
        ...

    def terrain(self) -> tuple[TerrainFacet, ...]:
        """The true terrain in the flight's frame (empty until it can be placed)."""
        ...
