"""The emulated autopilot's parameter table and its PARAM_SET semantics.

ArduPilot (GCS_Param.cpp, AP_Param::set_float): an unknown name, NaN or inf gets no answer at all;
a read-only parameter answers "Param write denied (NAME)" and its unchanged value; integer
parameters are rounded (+0.01 towards the sign) and clamped to their type's range; float parameters
take any finite value (ranges are documentation, enforced by ground stations, not by the vehicle).
Answers carry the value as a float (C-cast encoding). PX4 answers every set with the stored value
and encodes integers byte-wise in the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE),
which MAVSDK expects from PX4.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

from drivers.mavlink.codec import mav


class ParamType(enum.IntEnum):
    UINT8 = mav.MAV_PARAM_TYPE_UINT8
    INT8 = mav.MAV_PARAM_TYPE_INT8
    INT16 = mav.MAV_PARAM_TYPE_INT16
    INT32 = mav.MAV_PARAM_TYPE_INT32
    REAL32 = mav.MAV_PARAM_TYPE_REAL32


_INT_RANGE = {
    ParamType.UINT8: (0, 255),
    ParamType.INT8: (-128, 127),
    ParamType.INT16: (-32768, 32767),
    ParamType.INT32: (-2147483648, 2147483647),
}


@dataclass
class Param:
    name: str
    value: float
    type: ParamType = ParamType.REAL32
    readonly: bool = False


class SetOutcome(enum.Enum):
    SET = "set"
    DENIED = "denied"
    """read-only: answer with the old value (and a STATUSTEXT for ArduPilot)"""
    IGNORED = "ignored"
    """unknown name or non-finite value: no answer"""


class ParamTable:
    """Ordered parameters (PARAM_VALUE carries the index and the count)."""

    def __init__(self, params: list[Param], bytewise_ints: bool = False):
        self._list = list(params)
        self._by_name = {p.name: p for p in self._list}
        self.bytewise_ints = bytewise_ints

    def __len__(self) -> int:
        return len(self._list)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def get(self, name: str) -> float:
        return self._by_name[name].value

    def entry(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def index(self, name: str) -> int:
        return self._list.index(self._by_name[name])

    def at(self, index: int) -> Param | None:
        return self._list[index] if 0 <= index < len(self._list) else None

    def all(self) -> list[Param]:
        return list(self._list)

    def put(self, name: str, value: float) -> None:
        """Internal update (the autopilot changing its own parameter, e.g. hover learning)."""
        self._by_name[name].value = float(value)

    def set(self, name: str, value: float) -> SetOutcome:
        p = self._by_name.get(name)
        if p is None or not math.isfinite(value):
            return SetOutcome.IGNORED
        if p.readonly:
            return SetOutcome.DENIED
        if p.type is ParamType.REAL32:
            p.value = float(struct.unpack("<f", struct.pack("<f", value))[0])
        else:
            lo, hi = _INT_RANGE[p.type]
            v = value + (0.01 if value >= 0 else -0.01)
            p.value = float(int(min(max(v, lo), hi)))
        return SetOutcome.SET

    def wire_value(self, p: Param) -> float:
        """The float sent in PARAM_VALUE (C cast, or PX4's byte-wise integer encoding)."""
        if self.bytewise_ints and p.type is not ParamType.REAL32:
            return float(struct.unpack("<f", struct.pack("<i", int(p.value)))[0])
        return p.value

    def from_wire(self, name: str, value: float, wire_type: int) -> float:
        """Decode a PARAM_SET value (PX4 integers arrive byte-wise)."""
        p = self._by_name.get(name)
        if (self.bytewise_ints and p is not None and p.type is not ParamType.REAL32
                and wire_type != ParamType.REAL32):
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return value


PCK_MAGIC = 0x671B
"""ArduPilot's packed parameter file (AP_Filesystem_Param.cpp), without default values"""
_PCK_TYPE = {ParamType.INT8: (1, "<b"), ParamType.INT16: (2, "<h"), ParamType.INT32: (3, "<i"),
             ParamType.REAL32: (4, "<f")}


def param_pck(table: ParamTable) -> bytes:
    """ArduPilot's ``@PARAM/param.pck``: header ``<HHH`` (magic, count, total), then per parameter
    a type byte (1 int8, 2 int16, 3 int32, 4 float), a byte ``common | (suffix_len - 1) << 4``
    (name bytes shared with the previous name, at most 15; the rest, 1..16 bytes) and the value."""
    params = table.all()
    out = bytearray(struct.pack("<HHH", PCK_MAGIC, len(params), len(params)))
    last = b""
    for p in params:
        name = p.name.encode()
        common = 0
        while common < min(len(name) - 1, len(last), 15) and name[common] == last[common]:
            common += 1
        suffix = name[common:]
        if not 1 <= len(suffix) <= 16:
            raise ValueError(f"parameter name {p.name!r}: longer than ArduPilot's 16 characters")
        code, fmt = _PCK_TYPE.get(p.type, (4, "<f"))
        value = struct.pack(fmt, int(p.value) if code != 4 else p.value)
        out += bytes([code, common | (len(suffix) - 1) << 4]) + suffix + value
        last = name
    return bytes(out)


def ardupilot_params(*, hover: float, guid_timeout_s: float, guid_options: int, angle_boost: int,
                     fs_gcs_enable: int, fs_gcs_timeout_s: float, disarm_delay_s: float,
                     speed_up_cms: float, speed_dn_cms: float, land_speed_cms: float,
                     land_alt_low_m: float, gps: bool, sysid: int) -> ParamTable:
    I8, I16, I32, F = ParamType.INT8, ParamType.INT16, ParamType.INT32, ParamType.REAL32
    return ParamTable([
        Param("FORMAT_VERSION", 120, I16, readonly=True),
        Param("SYSID_THISMAV", sysid, I16),
        Param("SYSID_MYGCS", 255, I16),
        Param("ARMING_CHECK", 1, I32),
        Param("DISARM_DELAY", disarm_delay_s, I8),
        Param("ANGLE_MAX", 3000, I16),
        Param("ATC_ANGLE_BOOST", angle_boost, I8),
        Param("GUID_OPTIONS", guid_options, I32),
        Param("GUID_TIMEOUT", guid_timeout_s, F),
        Param("MOT_THST_HOVER", hover, F),
        Param("MOT_HOVER_LEARN", 2, I8),
        Param("MOT_THST_EXPO", 0.65, F),
        Param("MOT_SPIN_ARM", 0.10, F),
        Param("MOT_SPIN_MIN", 0.15, F),
        Param("MOT_SPOOL_TIME", 0.5, F),
        Param("FS_GCS_ENABLE", fs_gcs_enable, I8),
        Param("FS_GCS_TIMEOUT", fs_gcs_timeout_s, F),
        Param("WPNAV_SPEED", 1000, F),
        Param("WPNAV_SPEED_UP", speed_up_cms, F),
        Param("WPNAV_SPEED_DN", speed_dn_cms, F),
        Param("WPNAV_ACCEL_Z", 250, F),
        Param("PILOT_SPEED_UP", 250, I16),
        Param("LAND_SPEED", land_speed_cms, I16),
        Param("LAND_SPEED_HIGH", 0, I16),
        Param("LAND_ALT_LOW", land_alt_low_m * 100.0, I16),
        Param("RTL_ALT", 1500, I32),
        Param("SCHED_LOOP_RATE", 400, I16),
        Param("FRAME_CLASS", 1, I8),
        Param("FRAME_TYPE", 1, I8),
        Param("AHRS_EKF_TYPE", 3, I8),
        Param("EK3_ENABLE", 1, I8),
        Param("GPS1_TYPE", 1 if gps else 0, I8),
        Param("INS_GYRO_FILTER", 20, I16),
    ])


def px4_params(*, hover: float, of_loss_t_s: float, obl_rc_act: int, dl_loss_act: int,
               sysid: int) -> ParamTable:
    I32, F = ParamType.INT32, ParamType.REAL32
    return ParamTable([
        Param("SYS_AUTOSTART", 4001, I32),
        Param("MAV_SYS_ID", sysid, I32),
        Param("MPC_THR_HOVER", hover, F),
        Param("MPC_USE_HTE", 1, I32),
        Param("COM_OF_LOSS_T", of_loss_t_s, F),
        Param("COM_OBL_RC_ACT", obl_rc_act, I32),
        Param("NAV_DLL_ACT", dl_loss_act, I32),
        Param("COM_DL_LOSS_T", 10, I32),
        Param("COM_DISARM_PRFLT", 10.0, F),
        Param("COM_DISARM_LAND", 2.0, F),
        Param("COM_ARM_WO_GPS", 1, I32),
        Param("MPC_Z_VEL_MAX_UP", 3.0, F),
        Param("MPC_Z_VEL_MAX_DN", 1.5, F),
        Param("MPC_LAND_SPEED", 0.7, F),
        Param("MIS_TAKEOFF_ALT", 2.5, F),
        Param("MPC_TILTMAX_AIR", 45.0, F),
        Param("MC_AIRMODE", 0, I32),
    ], bytewise_ints=True)
