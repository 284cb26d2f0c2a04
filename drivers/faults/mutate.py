"""Mutated MAVLink frames made from real ones, and the check of an attitude target on the wire.

:class:`Mutator` turns one genuine frame into a broken or hostile one of a chosen kind:

- ``bitflip``: 1 to 3 random bits flipped anywhere (the CRC catches almost all);
- ``truncate``: the frame cut short (the parser must resynchronise on the next one);
- ``badcrc``: the frame intact but its checksum wrong;
- ``wrong_ids``: the same message re-encoded (valid CRC) with another system or component id;
- ``absurd``: the same message re-encoded (valid CRC, the vehicle's ids) with absurd field values:
  NaN, ±inf, ±1e38 floats, integers at their type's extremes. HEARTBEAT and COMMAND_ACK are left
  alone: a valid heartbeat with another mode *is* a mode change, not an absurd value.
"""

from __future__ import annotations

import math
import random
from typing import Any

from drivers.mavlink.codec import mav

KINDS = ("bitflip", "truncate", "badcrc", "wrong_ids", "absurd")
_NOT_ABSURD = {"HEARTBEAT", "COMMAND_ACK", "BAD_DATA", "UNKNOWN"}
_FLOATS = (math.nan, math.inf, -math.inf, 1e38, -1e38, 3.0e9)
_INT_RANGE = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767),
              "uint16_t": (0, 65535), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1)}


def crc_offset(frame: bytes) -> int | None:
    """Index of the checksum in a whole MAVLink 1 or 2 frame, None when it is not one."""
    if len(frame) < 8:
        return None
    if frame[0] == mav.PROTOCOL_MARKER_V2:
        off = 10 + frame[1]
    elif frame[0] == mav.PROTOCOL_MARKER_V1:
        off = 6 + frame[1]
    else:
        return None
    return off if off + 2 <= len(frame) else None


class Mutator:
    """Mutations from a seeded RNG; :meth:`mutate` returns the bytes to inject and their kind."""

    def __init__(self, seed: int = 0, kinds: tuple[str, ...] = KINDS) -> None:
        unknown = set(kinds) - set(KINDS)
        if unknown:
            raise ValueError(f"unknown mutation kinds {sorted(unknown)}; known: {KINDS}")
        self.rng = random.Random(seed)
        self.kinds = kinds
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self._packer = mav.MAVLink(None)

    def parse(self, frame: bytes) -> Any | None:
        try:
            msgs = self._parser.parse_buffer(frame) or []
        except Exception:  # noqa: BLE001 - pymavlink raises anything on odd frames
            self._parser.buf = bytearray()
            self._parser.buf_index = 0
            return None
        good = [m for m in msgs if m.get_type() not in ("BAD_DATA", "UNKNOWN")]
        return good[0] if good else None

    def _repack(self, m: Any, sysid: int, compid: int) -> bytes | None:
        p = self._packer
        p.srcSystem, p.srcComponent, p.seq = sysid, compid, m.get_seq()
        try:
            return bytes(m.pack(p))
        except Exception:  # noqa: BLE001 - a value struct cannot pack: no frame of this kind
            return None

    def mutate(self, frame: bytes, kind: str | None = None) -> tuple[str, bytes] | None:
        """One mutated copy of the whole frame ``frame``; None when ``kind`` does not apply."""
        rng = self.rng
        kind = kind or rng.choice(self.kinds)
        b = bytearray(frame)
        if kind == "bitflip" and b:
            for _ in range(rng.randint(1, 3)):
                i = rng.randrange(len(b))
                b[i] ^= 1 << rng.randrange(8)
            return kind, bytes(b)
        if kind == "truncate" and len(b) > 1:
            return kind, bytes(b[: rng.randrange(1, len(b))])
        if kind == "badcrc":
            off = crc_offset(frame)
            if off is None:
                return None
            b[off] ^= rng.randrange(1, 256)
            return kind, bytes(b)
        m = self.parse(frame) if kind in ("wrong_ids", "absurd") else None
        if m is None:
            return None
        if kind == "wrong_ids":
            sysid, compid = m.get_srcSystem(), m.get_srcComponent()
            if rng.random() < 0.5:
                sysid = rng.choice([s for s in (0, 2, 42, 200, 255) if s != sysid])
            else:
                compid = rng.choice([c for c in (0, 2, 100, 190, 255) if c != compid])
            out = self._repack(m, sysid, compid)
            return None if out is None else (kind, out)
        if m.get_type() in _NOT_ABSURD:
            return None
        self._absurd(m)
        out = self._repack(m, m.get_srcSystem(), m.get_srcComponent())
        return None if out is None else (kind, out)

    def _absurd(self, m: Any) -> None:
        rng = self.rng
        names = list(m.fieldnames)
        for name in rng.sample(names, k=max(1, len(names) // 2)):
            ftype = m.fieldtypes[m.fieldnames.index(name)]
            val = getattr(m, name)
            if ftype in ("float", "double"):
                if isinstance(val, list):
                    setattr(m, name, [rng.choice(_FLOATS) for _ in val])
                else:
                    setattr(m, name, rng.choice(_FLOATS))
            elif ftype in _INT_RANGE and not isinstance(val, list | bytes | str):
                setattr(m, name, rng.choice(_INT_RANGE[ftype]))


def target_violations(m: Any, tilt_max_rad: float) -> tuple[str, ...]:
    """What is wrong with a SET_ATTITUDE_TARGET as it left the ground station (the output gate's
    promise: finite unit quaternion, tilt within the limit, throttle in [0, 1], attitude-only
    type mask); empty when nothing."""
    out = []
    q = [float(v) for v in m.q]
    if not all(math.isfinite(v) for v in q):
        out.append("q_nonfinite")
    else:
        n = math.sqrt(sum(v * v for v in q))
        if abs(n - 1.0) > 1e-5:
            out.append("q_norm")
        else:
            w, x, y, z = (v / n for v in q)
            cos_tilt = 1.0 - 2.0 * (x * x + y * y)  # the body z axis against the vertical
            if math.acos(max(-1.0, min(1.0, cos_tilt))) > tilt_max_rad + 1e-4:
                out.append("tilt")
    if not (math.isfinite(m.thrust) and 0.0 <= m.thrust <= 1.0):
        out.append("thrust")
    if m.type_mask != 0b111:
        out.append("type_mask")
    return tuple(out)
