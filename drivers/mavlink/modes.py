"""Flight-mode numbers of ArduPilot Copter and PX4, and their mapping to :class:`FlightMode`.

ArduPilot: ``custom_mode`` is the Copter mode number (shared/MAVLINK.md). PX4: ``custom_mode`` packs
``main_mode`` in bits 16..23 and ``sub_mode`` in bits 24..31 (px4_custom_mode.h; the MAVLink
dialects do not define them); ``base_mode`` has MAV_MODE_FLAG_CUSTOM_MODE_ENABLED set. Shared by the
drivers and the autopilot emulator. MAVLink's own constants (MAV_MODE_FLAG_*, MAV_AUTOPILOT_*,
MAV_RESULT_*, MAV_CMD_*) come from pymavlink's dialect, :data:`drivers.mavlink.codec.mav`.
"""

from __future__ import annotations

import enum

from drivers.mavlink.codec import mav
from groundstation.core.types import FlightMode

#: ArduPilot Copter custom modes (pymavlink's COPTER_MODE enum)
COPTER_MODES: dict[FlightMode, int] = {
    FlightMode.STABILIZE: mav.COPTER_MODE_STABILIZE,
    FlightMode.ACRO: mav.COPTER_MODE_ACRO,
    FlightMode.ALT_HOLD: mav.COPTER_MODE_ALT_HOLD,
    FlightMode.AUTO: mav.COPTER_MODE_AUTO,
    FlightMode.GUIDED: mav.COPTER_MODE_GUIDED,
    FlightMode.LOITER: mav.COPTER_MODE_LOITER,
    FlightMode.RTL: mav.COPTER_MODE_RTL,
    FlightMode.LAND: mav.COPTER_MODE_LAND,
    FlightMode.POSHOLD: mav.COPTER_MODE_POSHOLD,
    FlightMode.BRAKE: mav.COPTER_MODE_BRAKE,
    FlightMode.GUIDED_NOGPS: mav.COPTER_MODE_GUIDED_NOGPS,
    FlightMode.FLOWHOLD: mav.COPTER_MODE_FLOWHOLD,
}
COPTER_MODE_OF: dict[int, FlightMode] = {v: k for k, v in COPTER_MODES.items()}

#: ArduPilot's own names of those modes (ModeX::name(), used in its STATUSTEXT): pymavlink's
#: enum entry names without the prefix
COPTER_MODE_NAMES: dict[int, str] = {
    n: str(mav.enums["COPTER_MODE"][n].name).removeprefix("COPTER_MODE_") for n in COPTER_MODE_OF
}


def copter_mode(custom_mode: int) -> FlightMode:
    return COPTER_MODE_OF.get(int(custom_mode), FlightMode.UNKNOWN)


class Px4Main(enum.IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class Px4AutoSub(enum.IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """``custom_mode`` of a PX4 (main, sub) mode."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def px4_split(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 ``custom_mode``."""
    c = int(custom_mode)
    return (c >> 16) & 0xFF, (c >> 24) & 0xFF


PX4_MODES: dict[FlightMode, tuple[int, int]] = {
    FlightMode.MANUAL: (Px4Main.MANUAL, 0),
    FlightMode.ALT_HOLD: (Px4Main.ALTCTL, 0),
    FlightMode.POSCTL: (Px4Main.POSCTL, 0),
    FlightMode.OFFBOARD: (Px4Main.OFFBOARD, 0),
    FlightMode.STABILIZE: (Px4Main.STABILIZED, 0),
    FlightMode.ACRO: (Px4Main.ACRO, 0),
    FlightMode.HOLD: (Px4Main.AUTO, Px4AutoSub.LOITER),
    FlightMode.TAKEOFF: (Px4Main.AUTO, Px4AutoSub.TAKEOFF),
    FlightMode.LAND: (Px4Main.AUTO, Px4AutoSub.LAND),
    FlightMode.RTL: (Px4Main.AUTO, Px4AutoSub.RTL),
    FlightMode.AUTO: (Px4Main.AUTO, Px4AutoSub.MISSION),
}


def px4_mode(custom_mode: int) -> FlightMode:
    main, sub = px4_split(custom_mode)
    if main == Px4Main.AUTO:
        for mode, (m, s) in PX4_MODES.items():
            if m == main and s == sub:
                return mode
        return FlightMode.UNKNOWN
    for mode, (m, _s) in PX4_MODES.items():
        if m == main:
            return mode
    return FlightMode.UNKNOWN


def px4_mode_name(custom_mode: int) -> str:
    main, sub = px4_split(custom_mode)
    try:
        name = Px4Main(main).name
    except ValueError:
        return f"main {main}"
    if main == Px4Main.AUTO:
        try:
            return f"AUTO_{Px4AutoSub(sub).name}"
        except ValueError:
            return f"AUTO_{sub}"
    return name
