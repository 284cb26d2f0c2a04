"""MAVLink links: the ArduPilot driver (pymavlink) and the shared codec, modes and decoding."""

from drivers.mavlink.ardupilot import ArduPilotLink

__all__ = ["ArduPilotLink"]
