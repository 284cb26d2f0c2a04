"""The small interfaces the application needs from the outside world (STYLE.md "Layers").

Drivers implement these Protocols (``drivers/``); the application (``groundstation/app``) uses only
them, so it cannot tell the simulator from a real vehicle. Every sample is stamped on the ground's
monotonic clock, given by a :class:`Clock` (the real one, or the simulator's tick clock in lockstep).
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from groundstation.core.types import (
    AttitudeCommand,
    AttitudeSample,
    BatterySample,
    FlightMode,
    ImuSample,
    PositionSample,
    StatusText,
    VehicleStatus,
    VelocitySample,
)

MessageTap = Callable[[bool, float, bytes], None]
"""``tap(outgoing, t_ground_s, raw_bytes)``: one whole MAVLink message as sent or received."""

LinkSample = (
    AttitudeSample | ImuSample | VelocitySample | PositionSample | BatterySample | VehicleStatus
    | StatusText
)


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


class StaleData(LinkError):
    """A value needed now is older than allowed."""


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
    rates_hz: Mapping[str, float] = field(default_factory=dict)
    """achieved rate per message name over the last few seconds"""
    rtt_s: float | None = None
    """round-trip time from TIMESYNC (or the driver's equivalent)"""
    clock_offset_s: float | None = None
    """t_ground = t_vehicle + offset"""
    messages_received: int = 0
    invalid_messages: int = 0
    """samples dropped for NaN/inf, bad shapes, wrong source or time going backwards"""
    bad_bytes: int = 0
    """bytes or frames the parser rejected"""
    reboots_detected: int = 0
    targets_sent: int = 0


class VehicleLink(Protocol):
    """One autopilot over MAVLink (ArduPilot via pymavlink, PX4 via MAVSDK).

    Nothing raises out of the reader: bad input is dropped and counted in :meth:`health`. Commands
    return :class:`CommandResult` or raise :class:`LinkLost` when the link is gone.
    """

    def connect(self, timeout_s: float = 10.0) -> VehicleIdentity:
        """Open the transport, wait for the autopilot's heartbeat, start heartbeats and clock sync."""
        ...

    def close(self) -> None: ...

    def poll(self) -> list[LinkSample]:
        """Every sample received since the last call, oldest first (non-blocking)."""
        ...

    def request_rates(self, rates_hz: Mapping[str, float]) -> dict[str, bool]:
        """Ask for message rates by MAVLink message name; returns which requests were accepted."""
        ...

    def arm(self, timeout_s: float = 5.0) -> CommandResult: ...

    def disarm(self, force: bool = False, timeout_s: float = 5.0) -> CommandResult: ...

    def set_mode(self, mode: FlightMode, timeout_s: float = 5.0) -> CommandResult:
        """Change mode, confirmed from the heartbeat."""
        ...

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> CommandResult:
        """The vehicle's own take-off (ArduPilot: NAV_TAKEOFF in GUIDED)."""
        ...

    def get_param(self, name: str, timeout_s: float = 3.0) -> float: ...

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> float:
        """Set and return the value the vehicle confirmed."""
        ...

    def set_hover_throttle(self, hover_throttle: float, hover_thrust_n: float) -> None:
        """Newton-to-throttle map for targets: throttle = hover_throttle * thrust_n / hover_thrust_n."""
        ...

    def send_attitude_target(self, cmd: AttitudeCommand) -> None:
        """Attitude + thrust target (ArduPilot SET_ATTITUDE_TARGET with GUID_OPTIONS bit 3; PX4
        offboard attitude). Never blocks on the network."""
        ...

    def set_message_tap(self, tap: MessageTap | None) -> None:
        """Register a callback receiving every raw MAVLink message in both directions (for the .tlog
        flight log): ``tap(outgoing, t_ground_s, raw_bytes)``. Called from the I/O thread; must not
        block. Drivers without raw access (MAVSDK) may call it for nothing."""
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
