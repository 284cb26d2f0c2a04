"""Flight-mode numbers of ArduPilot Copter and PX4, and their mapping to :class:`FlightMode`.

ArduPilot: ``custom_mode`` is the Copter mode number (shared/MAVLINK.md). PX4: ``custom_mode`` packs
``main_mode`` in bits 16..23 and ``sub_mode`` in bits 24..31 (px4_custom_mode.h); ``base_mode`` has
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED set. Shared by the drivers and the autopilot emulator.
"""

from __future__ import annotations

import enum

from groundstation.core.types import FlightMode

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GCS = 6

#: ArduPilot Copter custom modes (pymavlink's mode_mapping_acm agrees)
COPTER_MODES: dict[FlightMode, int] = {
    FlightMode.STABILIZE: 0,
    FlightMode.ACRO: 1,
    FlightMode.ALT_HOLD: 2,
    FlightMode.AUTO: 3,
    FlightMode.GUIDED: 4,
    FlightMode.LOITER: 5,
    FlightMode.RTL: 6,
    FlightMode.LAND: 9,
    FlightMode.POSHOLD: 16,
    FlightMode.BRAKE: 17,
    FlightMode.GUIDED_NOGPS: 20,
    FlightMode.FLOWHOLD: 22,
}
COPTER_MODE_OF: dict[int, FlightMode] = {v: k for k, v in COPTER_MODES.items()}

#: ArduPilot's own names (ModeX::name()), used in its STATUSTEXT
COPTER_MODE_NAMES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    9: "LAND", 16: "POSHOLD", 17: "BRAKE", 20: "GUIDED_NOGPS", 22: "FLOWHOLD",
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
