"""ArduPilot SITL's JSON physics protocol (libraries/SITL/SIM_JSON.cpp), bytes in and bytes out.

SITL → physics, one UDP datagram per physics frame, little-endian, packed:

- 16 channels: ``<HHI16H`` (40 bytes): magic 18458, frame_rate (Hz, the step SITL wants),
  frame_count (increments per frame; SITL resends the same count after ~1 s without a reply; a
  smaller count is a restarted SITL), pwm[16] (µs).
- 32 channels (SERVO_32_ENABLE = 1): ``<HHI32H`` (72 bytes), magic 29569.

Physics → SITL: one ASCII JSON object per datagram, preceded and followed by ``"\\n"``. SITL's
parser is not a JSON parser: per key it ``strstr``-s the section, then the key, skips ``len(key) +
2`` characters (the closing quote and the colon) and reads a number with ``atof`` or a vector with
``sscanf("[%f, %f, %f]")``. So the text must be compact (no space after a colon), keys must be
quoted, and a key must not occur inside an earlier key of its section. :func:`encode_state` writes
exactly that; :func:`parse_like_sitl` re-implements SITL's parser for the tests.

Pure: no sockets, no clock.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass

MAGIC_16 = 18458
MAGIC_32 = 29569
_FMT_16 = struct.Struct("<HHI16H")
_FMT_32 = struct.Struct("<HHI32H")
SIZE_16 = _FMT_16.size  # 40
SIZE_32 = _FMT_32.size  # 72
_HEAD = struct.Struct("<H")


class ProtocolError(ValueError):
    """A datagram that is not a SITL servo packet (wrong size or magic)."""


@dataclass(frozen=True, slots=True)
class ServoPacket:
    magic: int
    frame_rate_hz: int
    """the physics step SITL asks for (SIM_RATE_HZ; 1200 by default)"""
    frame_count: int
    pwm_us: tuple[int, ...]
    """16 or 32 PWM values in µs (motor outputs: channels 1-4 for a quad)"""

    @property
    def channels(self) -> int:
        return len(self.pwm_us)


def parse_servo_packet(data: bytes) -> ServoPacket:
    """Decode one datagram; :class:`ProtocolError` when its size or magic is wrong."""
    n = len(data)
    if n == SIZE_16:
        fields = _FMT_16.unpack(data)
        expected = MAGIC_16
    elif n == SIZE_32:
        fields = _FMT_32.unpack(data)
        expected = MAGIC_32
    else:
        magic = _HEAD.unpack_from(data)[0] if n >= 2 else None
        raise ProtocolError(f"servo packet of {n} bytes (magic {magic}); expected {SIZE_16} "
                            f"(magic {MAGIC_16}) or {SIZE_32} (magic {MAGIC_32})")
    if fields[0] != expected:
        raise ProtocolError(f"servo packet of {n} bytes with magic {fields[0]}, "
                            f"expected {expected}")
    return ServoPacket(fields[0], fields[1], fields[2], tuple(fields[3:]))


def build_servo_packet(frame_count: int, pwm_us: Sequence[int], frame_rate_hz: int = 1200) -> bytes:
    """What SITL sends (16 values → 40 bytes, 32 values → 72 bytes); for tests and a fake SITL."""
    if len(pwm_us) == 16:
        return _FMT_16.pack(MAGIC_16, frame_rate_hz, frame_count, *pwm_us)
    if len(pwm_us) == 32:
        return _FMT_32.pack(MAGIC_32, frame_rate_hz, frame_count, *pwm_us)
    raise ValueError(f"SITL sends 16 or 32 PWM values, not {len(pwm_us)}")


@dataclass(frozen=True, slots=True)
class PhysicsState:
    """One reply: what SITL's simulated sensors are built from."""

    timestamp_s: float
    """absolute physics time, increasing (going back = a physics reset)"""
    gyro_frd: tuple[float, float, float]
    """body rates p, q, r (rad/s)"""
    accel_body_frd: tuple[float, float, float]
    """specific force, body FRD (m/s²); level at rest ≈ (0, 0, -9.81)"""
    position_ned: tuple[float, float, float]
    """m from home"""
    velocity_ned: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]
    """body → NED"""
    rangefinder_m: float | None = None
    """rng_1 (RNGFND1_TYPE = 100), None = not sent"""
    no_time_sync: bool = False
    """True: SITL does not pace itself to the wall clock (the physics does; SIM_JSON's
    ``use_time_sync = !no_time_sync``)"""


_TEMPLATE = ('\n{"timestamp":%r,"imu":{"gyro":[%r,%r,%r],"accel_body":[%r,%r,%r]},'
             '"position":[%r,%r,%r],"velocity":[%r,%r,%r],"quaternion":[%r,%r,%r,%r]')


def encode_state(s: PhysicsState) -> bytes:
    """The reply datagram: ``\\n{...}\\n``, compact, keys in SITL's order. Numbers are written
    with ``repr`` of Python floats (shortest round-trip form, e.g. ``-9.80665``, ``1e-05``: both
    readable by atof/sscanf); a non-finite value raises ValueError (SITL would read garbage)."""
    g, a, p, v, q = s.gyro_frd, s.accel_body_frd, s.position_ned, s.velocity_ned, s.quaternion_wxyz
    vals = (float(s.timestamp_s), float(g[0]), float(g[1]), float(g[2]), float(a[0]), float(a[1]),
            float(a[2]), float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
            float(v[2]), float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    if not math.isfinite(sum(vals)):
        bad = [x for x in vals if not math.isfinite(x)]
        raise ValueError(f"non-finite value {bad[0] if bad else 'overflow'!r} in a SITL state")
    text = _TEMPLATE % vals
    if s.rangefinder_m is not None:
        r = float(s.rangefinder_m)
        if not math.isfinite(r):
            raise ValueError(f"non-finite rangefinder distance {r!r}")
        text += ',"rng_1":' + repr(r)
    if s.no_time_sync:
        text += ',"no_time_sync":1'
    return (text + "}\n").encode("ascii")


# --- SITL's parser, re-implemented (SIM_JSON.cpp: JSON::parse_sensors, the keytable) ---------

#: (section, key, kind, required) in SIM_JSON.h's keytable order
KEYTABLE: tuple[tuple[str, str, str, bool], ...] = (
    ("", "timestamp", "double", True),
    ("imu", "gyro", "vec3", True),
    ("imu", "accel_body", "vec3", True),
    ("", "position", "vec3", True),
    ("", "attitude", "vec3", False),
    ("", "quaternion", "quat", False),
    ("", "velocity", "vec3", True),
    ("", "rng_1", "float", False),
    ("", "rng_2", "float", False),
    ("", "rng_3", "float", False),
    ("", "rng_4", "float", False),
    ("", "rng_5", "float", False),
    ("", "rng_6", "float", False),
    ("windvane", "direction", "float", False),
    ("windvane", "speed", "float", False),
    ("", "airspeed", "float", False),
    ("", "no_time_sync", "bool", False),
)

_FLOAT = r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
_VEC3 = re.compile(r"\[" + _FLOAT + r",\s*" + _FLOAT + r",\s*" + _FLOAT + r"\]")
_VEC4 = re.compile(r"\[" + _FLOAT + r",\s*" + _FLOAT + r",\s*" + _FLOAT + r",\s*" + _FLOAT + r"\]")
_NUM = re.compile(_FLOAT)


def parse_like_sitl(datagram: bytes) -> dict[str, object]:
    """Parse a reply the way SIM_JSON.cpp does: split at "\\n", take the last complete line, look
    every key up with strstr, read values right after ``key":``. Raises ValueError where SITL would
    reject the packet ("Failed to find ...", "Failed to parse Vector3f ...", no attitude)."""
    text = datagram.decode("ascii")
    lines = text.split("\n")
    if len(lines) < 3:
        raise ValueError("a reply must be framed by newlines on both sides")
    line = lines[-2]  # between the last two newlines
    out: dict[str, object] = {}
    for section, key, kind, required in KEYTABLE:
        p = line.find(section)
        if p < 0:
            if required:
                raise ValueError(f"Failed to find {section}")
            continue
        p += len(section) + 1
        q = line.find(key, p)
        if q < 0:
            if required:
                raise ValueError(f"Failed to find key {section}/{key}")
            continue
        rest = line[q + len(key) + 2:]
        name = f"{section}.{key}" if section else key
        if kind in ("vec3", "quat"):
            m = (_VEC3 if kind == "vec3" else _VEC4).match(rest)
            if m is None:
                raise ValueError(f"Failed to parse vector for {name}: {rest[:30]!r}")
            out[name] = tuple(float(g) for g in m.groups())
        else:
            m = _NUM.match(rest)
            out[name] = float(m.group(1)) if m else 0.0  # atof gives 0 on garbage
    if "attitude" not in out and "quaternion" not in out:
        raise ValueError("Did not receive attitude or quaternion")
    return out
