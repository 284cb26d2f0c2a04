"""PX4 link over MAVSDK 4.x (the native binding)."""

from drivers.px4.link import Px4Link

__all__ = ["Px4Link"]
